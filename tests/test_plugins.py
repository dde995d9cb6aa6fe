"""Plug-in authoring (issue 7): the contract kit over every discovered controller and against broken
ones, `tt3000 new-controller`, an out-of-tree package installed on a path and run from the command
line, discovery (`tt3000 list`: origin, name conflicts, broken imports) and fault isolation.

"Installing" a package here means what pip does for discovery: the package's source directory on
the path and a ``NAME-VERSION.dist-info`` with METADATA and entry_points.txt written from its own
pyproject.toml (tomllib).  ``test_real_pip_install`` also installs the generated package with pip
itself (``--no-index --no-build-isolation --no-deps --target``: never a download) where the test
environment can build wheels offline; set TT3000_BUILD_PYTHON to an interpreter with pip,
setuptools and wheel to run it elsewhere.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, ControllerBase, Param
from tt3000.runner import scaffold
from tt3000.runner.cli.app import main
from tt3000.runner.config import registry
from tt3000.runner.testing import CONTROL_DTS, check_controller, nominal_arm_info

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = "my_pid"  # the name the docs walk through


# -- helpers ------------------------------------------------------------------------------------


def write_dist(site: Path, dist: str, version: str, eps: dict[str, str]) -> Path:
    """A dist-info as pip writes it for discovery: METADATA and entry_points.txt (group tt3000.controllers)."""
    d = site / f"{dist.replace('-', '_')}-{version}.dist-info"
    d.mkdir(parents=True)
    (d / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = "".join(f"{k} = {v}\n" for k, v in eps.items())
    (d / "entry_points.txt").write_text(f"[{registry.GROUP}]\n{lines}")
    (d / "RECORD").write_text("")
    return d


def install_on_path(pkg: Path, site: Path) -> list[Path]:
    """'Install' a src-layout package: a dist-info from its pyproject.toml; the path entries to use."""
    meta = tomllib.loads((pkg / "pyproject.toml").read_text())["project"]
    write_dist(site, meta["name"], meta["version"], meta["entry-points"][registry.GROUP])
    return [site, pkg / "src"]


def env_with(paths: list[Path]) -> dict[str, str]:
    env = dict(os.environ)
    extra = [str(p) for p in paths]
    if env.get("PYTHONPATH"):
        extra.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(extra)
    env["MUJOCO_GL"] = "disable"
    return env


def tt3000(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tt3000", *args], capture_output=True, text=True, env=env, timeout=300)


def list_line(stdout: str, name: str) -> str:
    lines = [ln for ln in stdout.splitlines() if ln.split()[:1] == [name]]
    assert len(lines) == 1, f"'{name}' not listed once in:\n{stdout}"
    return lines[0]


# -- the contract kit over every discovered controller ---------------------------------------------


@pytest.mark.parametrize("name", registry.names())
def test_every_discovered_controller_passes_the_contract_kit(name):
    report = check_controller(name)
    assert report.registered_as[0] == name and name in str(report)
    assert report.updates > 1000 and math.isfinite(report.max_abs_tau)


def test_builtins_are_discovered():
    assert {"pd", "computed_torque"} <= set(registry.names())


def test_kit_arm_info_is_the_plants():
    """The kit's ArmInfo (no MuJoCo) against the plant's, which MuJoCo reads from the MJCF."""
    from tt3000.runner.config.scenario import load_scenario
    from tt3000.runner.sim.plant import Plant

    for dt in CONTROL_DTS:
        real = Plant(load_scenario("paper", {"control_dt": dt, "sim_dt": min(dt, 0.0002)})).arm_info()
        kit = nominal_arm_info(dt)
        assert kit.joint_names == real.joint_names and kit.control_dt == real.control_dt == dt
        np.testing.assert_array_equal(kit.torque_limit, real.torque_limit)
        np.testing.assert_allclose(kit.q_range, real.q_range, rtol=1e-12)
        np.testing.assert_array_equal(kit.qd_max, real.qd_max)
        assert kit.payload_rating == real.payload_rating and kit.n == real.n == 2
        kn, rn = kit.nominal, real.nominal
        assert (kn.a1, kn.a2, kn.a3, kn.a4) == (rn.a1, rn.a2, rn.a3, rn.a4)
        np.testing.assert_allclose(kn.link_lengths, rn.link_lengths, rtol=1e-12)
        for f in ("fv_minus", "fv_plus", "fc_minus", "fc_plus"):
            np.testing.assert_array_equal(getattr(kn.friction, f), getattr(rn.friction, f))


def test_kit_time_limit_is_the_runners():
    from tt3000.runner import testing
    from tt3000.runner.sim import loop

    assert testing.UPDATE_LIMIT_PERIODS == loop.UPDATE_TIMEOUT_PERIODS
    assert testing.MIN_UPDATE_LIMIT == loop.UPDATE_TIMEOUT_MIN_S
    assert testing.LOAD_ALLOWANCE == loop.Limits.load_cpu_s  # the first update's allowance


def test_kit_and_registry_import_no_simulator():
    code = ("import sys, tt3000.runner.testing, tt3000.runner.config.registry, tt3000.runner.scaffold, tt3000.controllers.base; "
            "print(sorted(m for m in ('mujoco', 'rerun', 'tt3000.runner.sim.plant', 'tt3000.runner.sim.loop') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# -- the kit finds each kind of violation ---------------------------------------------------------------


class Good(ControllerBase):
    """A valid PD with an integrator (the base of the broken variants below)."""

    name = "good"
    description = "PD with an integrator, for the kit's tests"
    params = {"kp": Param(100.0, "N m/rad", kind="vector", low=0.0), "ki": Param(10.0, "N m/(rad s)", low=0.0)}

    def configure(self, arm):
        super().configure(arm)
        self.kp = self.vector("kp", arm.n)
        self.z = np.zeros(arm.n)

    def reset(self, t, state):
        self.z = np.zeros_like(self.z)

    def update(self, t, dt, state, ref):
        e = ref.q_m - state.q
        self.z = self.z + e * dt
        return self.kp * e + self.p["ki"] * self.z + 2.0 * (ref.qd_m - state.qd)

    def telemetry(self):
        return {"z": self.z.copy(), "t": 1.0}


class NaNAtRest(Good):
    def update(self, t, dt, state, ref):
        tau = super().update(t, dt, state, ref)
        return np.full(2, np.nan) if np.all(state.qd == 0.0) else tau


class WrongShape(Good):
    def update(self, t, dt, state, ref):
        return np.append(super().update(t, dt, state, ref), 0.0)


class NotAnArray(Good):
    def update(self, t, dt, state, ref):
        return "torques"


class RaisesSometimes(Good):
    def update(self, t, dt, state, ref):
        if abs(state.q[1]) < 1e-9:
            raise ZeroDivisionError("q2 = 0")
        return super().update(t, dt, state, ref)


class GlobalRandom(Good):
    def update(self, t, dt, state, ref):
        return super().update(t, dt, state, ref) + np.random.normal(0.0, 1e-3, 2)  # noqa: NPY002


class ForgetsReset(Good):
    def reset(self, t, state):
        pass


class RejectsSlowRates(Good):
    def configure(self, arm):
        if arm.control_dt > 0.002:
            raise ConfigError("control_dt above 2 ms is not supported")
        super().configure(arm)


class TelemetryChanges(Good):
    def telemetry(self):
        return {"z": self.z.copy()} if self._t < 0.05 else {"z": self.z.copy(), "late": 1.0}

    def update(self, t, dt, state, ref):
        self._t = t
        return super().update(t, dt, state, ref)


class TelemetryNotNumeric(Good):
    def telemetry(self):
        return {"mode": "tracking"}


class MutatesArm(Good):
    def configure(self, arm):
        super().configure(arm)
        arm.torque_limit[:] = np.minimum(arm.torque_limit, 500.0)


class SlowOnce(Good):
    def update(self, t, dt, state, ref):
        if abs(t - 0.01) < 1e-12:
            c0 = time.thread_time()
            while time.thread_time() - c0 < 1.2:  # CPU time: the limit counts it, not waiting
                pass
        return super().update(t, dt, state, ref)


class UndocumentedParam(Good):
    params = {**Good.params, "kd": Param(2.0, "")}


class DefaultOutOfRange(Good):
    params = {**Good.params, "kd": Param(-1.0, "N m s/rad", low=0.0)}


class KwargsSink:
    """Takes any keyword (the robosuite mistake): a typo in a gain is silently ignored."""

    def __init__(self, **kwargs):
        self.kwargs = kwargs

    def configure(self, arm):
        self.n = arm.n

    def reset(self, t, state):
        pass

    def update(self, t, dt, state, ref):
        return np.zeros(self.n)

    def telemetry(self):
        return {}


class PlainTypeError(KwargsSink):
    def __init__(self, kp=1.0):
        self.kp = kp


VIOLATIONS = [
    (NaNAtRest, "returned non-finite torques"),
    (WrongShape, "shape (3,), expected (2,)"),
    (NotAnArray, "returned str 'torques', expected an array of 2 torques"),
    (RaisesSometimes, "update() raised ZeroDivisionError: q2 = 0 at sweep"),
    (GlobalRandom, "two fresh instances given the same inputs differ"),
    (ForgetsReset, "after a second reset() the same inputs give different outputs"),
    (RejectsSlowRates, "configure() with control_dt = 0.004 s raised ConfigError"),
    (TelemetryChanges, "telemetry() changed its keys or shapes"),
    (TelemetryNotNumeric, "telemetry() value of 'mode' is str"),
    (MutatesArm, "ArmInfo.torque_limit was modified in place"),
    (SlowOnce, "one update took"),
    (UndocumentedParam, "parameter 'kd' has no doc"),
    (DefaultOutOfRange, "every declared parameter at its own default raised ConfigError"),
    (KwargsSink, "'tt3000_no_such_parameter' was accepted"),
    (PlainTypeError, "raised TypeError"),
]


@pytest.mark.parametrize("cls, fragment", VIOLATIONS, ids=[c.__name__ for c, _ in VIOLATIONS])
def test_kit_reports_each_violation(cls, fragment):
    with pytest.raises(AssertionError) as info:
        check_controller(cls)
    msg = str(info.value)
    assert fragment in msg
    assert f"{cls.__module__}.{cls.__qualname__}" in msg  # names the controller


def test_kit_rejects_a_controller_module_that_imports_the_simulator(tmp_path):
    path = tmp_path / "sim_ctl.py"
    path.write_text(textwrap.dedent("""\
        import mujoco  # forbidden: a controller never touches the simulator
        import numpy as np
        from tt3000.controllers.base import ControllerBase

        class SimCtl(ControllerBase):
            def configure(self, arm): self.n = arm.n
            def reset(self, t, state): pass
            def update(self, t, dt, state, ref): return np.zeros(self.n)
            def telemetry(self): return {}
        """))
    with pytest.raises(AssertionError, match="imports mujoco"):
        check_controller(f"{path}:SimCtl")


def test_kit_passes_a_valid_class_and_checks_parameters():
    report = check_controller(Good, kp=[50.0, 20.0], ki=0.0)
    assert report.registered_as == () and "skipped (not registered" in str(report)
    with pytest.raises(AssertionError, match="constructing it with .*'kp': -1.0.*below the allowed minimum"):
        check_controller(Good, kp=-1.0)


def test_kit_names_an_uninstalled_name():
    with pytest.raises(AssertionError, match="'no_such_ctl' does not load by name.*pip install -e"):
        check_controller("no_such_ctl")


# -- tt3000 new-controller --------------------------------------------------------------------------------


def test_new_controller_writes_the_package(tmp_path, capsys):
    target = tmp_path / "pkg"
    assert main(["new-controller", PLUGIN, "--dir", str(target)]) == 0
    out = capsys.readouterr().out
    assert "pip install -e" in out and f"--controller {PLUGIN}" in out
    files = sorted(str(p.relative_to(target)) for p in target.rglob("*") if p.is_file())
    assert files == ["README.md", "pyproject.toml", f"src/tt3000_{PLUGIN}/__init__.py",
                     f"src/tt3000_{PLUGIN}/controller.py", f"tests/test_{PLUGIN}.py"]
    project = tomllib.loads((target / "pyproject.toml").read_text())
    assert project["project"]["entry-points"][registry.GROUP] == {PLUGIN: f"tt3000_{PLUGIN}.controller:MyPidController"}
    assert project["build-system"]["build-backend"] == "setuptools.build_meta"
    for py in target.rglob("*.py"):
        compile(py.read_text(), str(py), "exec")
    assert [p.name for p in tmp_path.iterdir()] == ["pkg"]  # no temporary left behind


def test_new_controller_default_dir_and_empty_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["new-controller", "sm_ctl"]) == 0
    assert (tmp_path / "tt3000-sm-ctl" / "src" / "tt3000_sm_ctl" / "controller.py").is_file()
    (tmp_path / "empty").mkdir()
    assert main(["new-controller", "other_ctl", "--dir", "empty"]) == 0
    assert (tmp_path / "empty" / "pyproject.toml").is_file()
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    assert main(["new-controller", "here_ctl", "--dir", "."]) == 0
    assert sorted(p.name for p in here.iterdir()) == ["README.md", "pyproject.toml", "src", "tests"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "here", "tt3000-sm-ctl"]  # no temporaries


@pytest.mark.parametrize(
    "name, fragment",
    [
        ("My-PID", "only lowercase letters, digits and '_'"),
        ("my-pid", "for example 'my_pid'"),
        ("2pid", "must start with a lowercase letter"),
        ("my pid", "' '"),
        ("", "NAME is empty"),
        ("x" * 41, "at most 40"),
        ("pd", "already registered by tt3000-bench"),
        ("x_", "the distribution would be named 'tt3000-x-', which is not a valid package name"),
        ("x_", "for example 'x'"),
        ("my__pid", "has '__'"),
        ("my__pid", "for example 'my_pid'"),
        ("bench", "would make the distribution 'tt3000-bench', which is already installed"),
        ("_x", "must start with a lowercase letter (a-z); for example 'x'"),
    ],
)
def test_new_controller_bad_name_exit_2_writes_nothing(tmp_path, capsys, name, fragment):
    assert main(["new-controller", name, "--dir", str(tmp_path / "pkg")]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_new_controller_refuses_an_existing_non_empty_dir(tmp_path, capsys):
    target = tmp_path / "pkg"
    target.mkdir()
    (target / "mine.txt").write_text("keep me")
    assert main(["new-controller", PLUGIN, "--dir", str(target)]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert [p.name for p in target.iterdir()] == ["mine.txt"] and (target / "mine.txt").read_text() == "keep me"
    (tmp_path / "file").write_text("x")
    assert main(["new-controller", PLUGIN, "--dir", str(tmp_path / "file")]) == 2
    assert "is not a directory" in capsys.readouterr().err
    assert main(["new-controller", PLUGIN, "--dir", str(tmp_path / "missing" / "pkg")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "pkg"]


def test_new_controller_leaves_nothing_half_written(tmp_path, monkeypatch, capsys):
    real = Path.write_text
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(self)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", failing)
    assert main(["new-controller", PLUGIN, "--dir", str(tmp_path / "pkg")]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_docs_walk_through_is_what_new_controller_writes():
    """docs/plugins.md shows the generated my_pid files verbatim; they must not drift apart."""
    doc = (ROOT / "docs" / "plugins.md").read_text()
    for rel, text in scaffold.render(PLUGIN).items():
        if rel.endswith(("controller.py", "pyproject.toml", f"test_{PLUGIN}.py")):
            assert text.strip() in doc, f"docs/plugins.md does not show the generated {rel} verbatim"


# -- an out-of-tree package from the command line -----------------------------------------------------------


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory):
    """The generated my_pid package 'installed' on a path, next to a broken plug-in and a name conflict."""
    root = tmp_path_factory.mktemp("plugins")
    pkg, _files = scaffold.write_plugin(PLUGIN, root / "tt3000-my-pid")
    site = root / "site"
    paths = install_on_path(pkg, site)
    mods = root / "mods"
    mods.mkdir()
    (mods / "twin_a.py").write_text("from tt3000_my_pid import MyPidController as Twin\n")
    (mods / "twin_b.py").write_text("from tt3000.controllers.pd import PD as Twin\n")
    write_dist(site, "twin-a", "1.0", {"twin": "twin_a:Twin"})
    write_dist(site, "twin-b", "2.0", {"twin": "twin_b:Twin"})
    write_dist(site, "broken-plugin", "0.3", {"broken_ctl": "tt3000_missing_module:Nope"})
    return {"pkg": pkg, "paths": [*paths, mods], "env": env_with([*paths, mods]), "root": root}


def test_out_of_tree_plugin_lists_and_runs_from_the_command_line(plugin_env, tmp_path):
    env = plugin_env["env"]
    r = tt3000(env, "list")
    assert r.returncode == 0, r.stderr
    line = list_line(r.stdout, PLUGIN)
    assert "tt3000-my-pid 0.1.0" in line and "joint PID with anti-windup" in line
    assert "tt3000-bench" in list_line(r.stdout, "pd") and "BROKEN" not in list_line(r.stdout, "pd")
    broken = list_line(r.stdout, "broken_ctl")
    assert "BROKEN" in broken and "ModuleNotFoundError" in broken and "tt3000_missing_module" in broken
    twin = list_line(r.stdout, "twin")
    assert "twin-a 1.0" in twin and "twin-b 2.0" in twin and "twin_a:Twin" in twin and "twin_b:Twin" in twin

    out = tmp_path / "run"
    r = tt3000(env, "run", "--controller", PLUGIN, "--scenario", "paper", "--set", "duration=1.5",
               "--out", str(out), "--no-record")
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    config = json.loads((out / "config.json").read_text())
    # it tracks: from an initial error of 28.6 deg and 57.3 deg to a small error by the end of the run
    assert metrics["status"] == "ok" and metrics["t1"]["rms_error_deg_last_period"] < 5.0
    assert metrics["t2"]["rms_error_deg_last_period"] < 5.0
    assert config["controller"]["origin"] == "tt3000-my-pid 0.1.0"
    assert config["controller"]["class"] == "tt3000_my_pid.controller.MyPidController"
    from tt3000.runner.results.timeseries import read_timeseries

    header = list(read_timeseries(out))
    assert "tel:i/0" in header and "tel:i/1" in header


def test_the_generated_plugin_tunes_out_of_the_box(plugin_env, tmp_path):
    """Issue 14.6: the template declares tune= ranges, so `tt3000 tune` works on it as generated."""
    out = tmp_path / "DIR"
    r = tt3000(plugin_env["env"], "tune", "--controller", PLUGIN, "--budget", "2", "--train", "suite-nominal",
               "--set", "duration=1.2", "--out", str(out))  # the default objective needs more than its 1 s transient
    assert r.returncode == 0, r.stdout + r.stderr
    text = (out / f"{PLUGIN}.toml").read_text()
    assert f'controller = "{PLUGIN}"' in text and 'tuned = ["kp", "ki", "kd"]' in text
    report = json.loads((out / f"{PLUGIN}.tune.json").read_text())
    assert len(report["history"]) == 2
    declared = {d["name"]: (d["low"], d["high"]) for d in report["dims"]}
    assert declared == {"kp": (50.0, 2e4), "ki": (100.0, 1e5), "kd": (1.0, 60.0)}
    cls = scaffold.render(PLUGIN)[f"src/tt3000_{PLUGIN}/controller.py"]
    assert len(re.findall(r"tune=\(\d", cls)) == 3


def test_out_of_tree_plugin_passes_its_own_generated_tests(plugin_env):
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(plugin_env["pkg"])],
                       capture_output=True, text=True, env=plugin_env["env"], timeout=300, cwd=plugin_env["pkg"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "5 passed" in r.stdout


def test_broken_and_conflicting_plugins_break_nothing_else(plugin_env, monkeypatch, capsys, tmp_path):
    for p in plugin_env["paths"]:
        monkeypatch.syspath_prepend(str(p))
    entries = registry.discover()
    assert entries["broken_ctl"].status == "broken" and entries["twin"].status == "conflict"
    assert entries[PLUGIN].status == "ok" and entries["pd"].status == "ok"
    assert main(["list"]) == 0
    capsys.readouterr()
    out = tmp_path / "o"
    assert main(["run", "--controller", "broken_ctl", "--scenario", "paper", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "controller 'broken_ctl' (broken-plugin 0.3) is broken" in err and "No module named" in err
    assert main(["run", "--controller", "twin", "--scenario", "paper", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "2 plug-ins register the name 'twin'" in err and "twin-a 1.0" in err and "twin-b 2.0" in err
    assert not out.exists()
    # resolving one name imports that plug-in only
    sys.modules.pop("tt3000_missing_module", None)
    cls, origin = registry.resolve(PLUGIN)
    assert cls.__name__ == "MyPidController" and origin == "tt3000-my-pid 0.1.0"
    assert registry.registered_names(cls) == [PLUGIN]  # twin_a's alias is a conflict, not a registration
    report = check_controller(PLUGIN)
    assert report.registered_as == (PLUGIN,)


def _can_build_wheels(python: str) -> bool:
    # setuptools first: probing pip before importing setuptools trips setuptools' distutils shim
    code = ("import setuptools, importlib.util as u, sys; "
            "ok = bool(u.find_spec('wheel') or u.find_spec('setuptools.command.bdist_wheel')); sys.exit(0 if ok else 1)")
    try:
        ok = subprocess.run([python, "-c", code], capture_output=True, timeout=60).returncode == 0
        return ok and subprocess.run([python, "-m", "pip", "--version"], capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


BUILD_PYTHON = os.environ.get("TT3000_BUILD_PYTHON", sys.executable)


@pytest.mark.skipif(not _can_build_wheels(BUILD_PYTHON),
                    reason="building a wheel offline needs pip, setuptools and wheel (or setuptools >= 70.1) in the "
                           "test environment (set TT3000_BUILD_PYTHON); this test never downloads")
def test_real_pip_install(tmp_path):
    pkg, _ = scaffold.write_plugin("pip_pid", tmp_path / "tt3000-pip-pid")
    target = tmp_path / "target"
    r = subprocess.run([BUILD_PYTHON, "-m", "pip", "install", "--quiet", "--no-index", "--no-build-isolation",
                        "--no-deps", "--target", str(target), str(pkg)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    eps = (next(target.glob("tt3000_pip_pid-0.1.0.dist-info")) / "entry_points.txt").read_text()
    assert "pip_pid = tt3000_pip_pid.controller:PipPidController" in eps
    env = env_with([target])
    r = tt3000(env, "list")
    assert "tt3000-pip-pid 0.1.0" in list_line(r.stdout, "pip_pid")
    r = tt3000(env, "run", "--controller", "pip_pid", "--scenario", "paper", "--set", "duration=0.3",
               "--out", str(tmp_path / "run"), "--no-record")
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["status"] == "ok"


# -- fault isolation: each fault ends its run as failed, naming the plug-in and the problem -------------------

FAULTS = textwrap.dedent("""\
    import time
    import numpy as np

    class _Base:
        name = ""
        def configure(self, arm): self.n = arm.n
        def reset(self, t, state): pass
        def update(self, t, dt, state, ref): return np.zeros(self.n)
        def telemetry(self): return {}

    class Raises(_Base):
        name = "fault_raises"
        def update(self, t, dt, state, ref):
            if t >= 0.02:
                raise RuntimeError("estimator diverged")
            return np.zeros(self.n)

    class ReturnsNaN(_Base):
        name = "fault_nan"
        def update(self, t, dt, state, ref):
            return np.array([0.0, np.nan]) if t >= 0.01 else np.zeros(self.n)

    class NaNFirst(_Base):
        name = "fault_nan_first"
        def update(self, t, dt, state, ref): return np.full(self.n, np.inf)

    class WrongShape(_Base):
        name = "fault_shape"
        def update(self, t, dt, state, ref): return np.zeros(3)

    class NotAnArray(_Base):
        name = "fault_type"
        def update(self, t, dt, state, ref): return {"tau": 0.0}

    class TooSlow(_Base):
        name = "fault_slow"
        def update(self, t, dt, state, ref):
            if abs(t - 0.01) < 1e-9:
                c0 = time.thread_time()
                while time.thread_time() - c0 < 1.5:  # CPU time: the limit counts it, not waiting
                    pass
            return np.zeros(self.n)

    class ResetRaises(_Base):
        name = "fault_reset"
        def reset(self, t, state): raise RuntimeError("reset failed")

    class ConfigureRaises(_Base):
        name = "fault_configure"
        def configure(self, arm): raise RuntimeError("no model")

    class ConstructorRaises(_Base):
        name = "fault_init"
        def __init__(self): raise RuntimeError("cannot allocate")
    """)

FAULT_CASES = [
    ("fault_raises", "Raises", "raised RuntimeError: estimator diverged"),
    ("fault_nan", "ReturnsNaN", "returned non-finite torques [0.0, nan] at t = 0.0100 s"),
    ("fault_nan_first", "NaNFirst", "returned non-finite torques [inf, inf] at t = 0.0000 s"),
    ("fault_shape", "WrongShape", "returned torques of shape (3,), expected (2,)"),
    ("fault_type", "NotAnArray", "returned dict, expected an array of 2 torques"),
    ("fault_slow", "TooSlow", "CPU time in one update at t = 0.0100 s"),
]


@pytest.fixture(scope="module")
def faults_site(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults")
    (root / "tt3000_faults.py").write_text(FAULTS)
    classes = ["Raises", "ReturnsNaN", "NaNFirst", "WrongShape", "NotAnArray", "TooSlow", "ResetRaises",
               "ConfigureRaises", "ConstructorRaises"]
    eps = {}
    for cls in classes:
        name = [n for n, c, _ in FAULT_CASES if c == cls]
        eps[name[0] if name else f"fault_{cls.lower()}"] = f"tt3000_faults:{cls}"
    write_dist(root, "tt3000-faults", "0.0.1", eps)
    return root


@pytest.mark.parametrize("name, cls, fragment", FAULT_CASES, ids=[n for n, _, _ in FAULT_CASES])
def test_each_fault_fails_its_run_via_the_cli_naming_the_plugin(faults_site, monkeypatch, capsys, tmp_path,
                                                                name, cls, fragment):
    monkeypatch.syspath_prepend(str(faults_site))
    out = tmp_path / "run"
    code = main(["run", "--controller", name, "--scenario", "paper", "--set", "duration=0.05", "--out", str(out),
                 "--no-record"])
    stdout = capsys.readouterr().out
    assert code == 1
    label = f"controller '{name}' (tt3000_faults.{cls})"
    assert f"{name} on paper: failed ({label}" in stdout and fragment in stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and label in metrics["message"] and fragment in metrics["message"]


def test_a_sweep_goes_on_after_each_fault(faults_site, monkeypatch):
    """The run-level API returns a failed result for every fault (it never raises), and the next run is clean."""
    from tt3000.runner.config.scenario import load_scenario
    from tt3000.runner.execute.experiment import execute, prepare

    monkeypatch.syspath_prepend(str(faults_site))
    scenario = load_scenario("paper", {"duration": 0.05})
    statuses = []
    for name, _cls, fragment in [*FAULT_CASES, ("pd", "PD", "")]:
        result, metrics = execute(prepare(name, {}, scenario), None, record=False)
        statuses.append(result.status)
        assert fragment in result.message and metrics["status"] == result.status
    assert statuses == ["failed"] * len(FAULT_CASES) + ["ok"]


def test_a_constructor_that_raises_is_reported_naming_the_plugin(faults_site, monkeypatch, capsys, tmp_path):
    monkeypatch.syspath_prepend(str(faults_site))
    assert main(["run", "--controller", "fault_constructorraises", "--scenario", "paper",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "'fault_constructorraises' (tt3000-faults 0.0.1): its constructor raised RuntimeError: cannot allocate" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["fault_resetraises", "fault_configureraises"])
def test_reset_or_configure_that_raises_fails_the_run(faults_site, monkeypatch, capsys, tmp_path, name):
    monkeypatch.syspath_prepend(str(faults_site))
    out = tmp_path / "run"
    code = main(["run", "--controller", name, "--scenario", "paper", "--set", "duration=0.05", "--out", str(out),
                 "--no-record"])
    assert code == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and f"controller '{name}'" in metrics["message"]


# -- registry details ----------------------------------------------------------------------------------------


def test_registry_entries_broken_in_every_way(tmp_path, monkeypatch):
    (tmp_path / "bad_mods.py").write_text(textwrap.dedent("""\
        import sys
        NOT_A_CLASS = 3
        class NoUpdate:
            def configure(self, arm): pass
            def reset(self, t, state): pass
            def telemetry(self): return {}
        """))
    (tmp_path / "raises_at_import.py").write_text("raise RuntimeError('boom at import')\n")
    (tmp_path / "exits_at_import.py").write_text("import sys\nsys.exit(3)\n")
    write_dist(tmp_path, "bad-plugins", "9.9", {
        "bad_notclass": "bad_mods:NOT_A_CLASS", "bad_noupdate": "bad_mods:NoUpdate",
        "bad_missing_attr": "bad_mods:Nope", "bad_raises": "raises_at_import:X", "bad_exits": "exits_at_import:X",
    })
    write_dist(tmp_path, "pd-clone", "1.0", {"pd": "tt3000.controllers.pd:PD"})
    garbled = write_dist(tmp_path, "garbled", "0.1", {})
    (garbled / "entry_points.txt").write_text(f"[{registry.GROUP}]\nthis line has no equals sign\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    e = registry.discover()
    assert e["<garbled>"].status == "broken" and "entry_points.txt cannot be read" in e["<garbled>"].error
    assert "is int 3, not a class" in e["bad_notclass"].error
    assert "missing method(s) update" in e["bad_noupdate"].error
    assert "AttributeError" in e["bad_missing_attr"].error
    assert "RuntimeError: boom at import" in e["bad_raises"].error
    assert "SystemExit: 3" in e["bad_exits"].error
    assert all(e[n].description.startswith("BROKEN: ") for n in e if n.startswith("bad_"))
    # the same class under the same name from another distribution is still two plug-ins with one name
    assert e["pd"].status == "conflict" and "tt3000-bench" in e["pd"].error and "pd-clone 1.0" in e["pd"].error
    assert e["computed_torque"].status == "ok"
    assert main(["list"]) == 0


def test_origin_of_path_and_module_specs(tmp_path):
    path = tmp_path / "ctl.py"
    path.write_text("from tt3000.controllers.pd import PD as Ctl\n")
    cls, origin = registry.resolve(f"{path}:Ctl")
    assert origin == str(path.resolve()) and cls.__name__ == "PD"
    cls, origin = registry.resolve("tt3000.controllers.pd:PD")
    assert origin.startswith("tt3000.controllers.pd (") and cls.name == "pd"
    with pytest.raises(registry.RegistryError, match="has no class 'Nope'"):
        registry.resolve(f"{path}:Nope")
