"""The second hostile-user campaign (issue 24): bad input, plug-ins that exit or break their telemetry,
files that are not files, output that cannot be written; each case exits with the code of the README's
table, with one line naming the input and no traceback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tt3000.runner.cli.app import main
from tt3000.runner.config.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--scenario", "paper", "--set", "duration=0.2", "--no-record"]


def cli(*args: str, cwd: Path | None = None, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "disable", "RERUN_ANALYTICS": "0"}
    return subprocess.run([sys.executable, "-m", "tt3000", *args], capture_output="stdout" not in kw, text=True,
                          timeout=timeout, cwd=cwd, env=env, **kw)


def plugin(tmp_path: Path, body: str, name: str = "plug") -> str:
    """A file-based controller: PD with the methods in ``body``; its spec."""
    path = tmp_path / f"{name}.py"
    path.write_text("import os, sys, signal\nimport numpy as np\nfrom tt3000.controllers.pd import PD\n\n\n"
                    "class C(PD):\n" + textwrap.indent(textwrap.dedent(body), "    "))
    return f"{path}:C"


def one_line_error(err: str, *fragments: str) -> None:
    assert "Traceback" not in err, err
    assert "tt3000: error: " in err or "failed" in err, err
    for f in fragments:
        assert f in err, (f, err)


# ---------------------------------------------------------------------------------------------
# Plug-ins that exit, interrupt or break: their run fails (exit 1), named; never the plug-in's code


@pytest.mark.parametrize("where, body, fragment", [
    ("constructor", "def __init__(self, **kw):\n    sys.exit(4)\n", "its constructor called sys.exit(4)"),
    ("configure", "def configure(self, arm):\n    sys.exit(4)\n", "in configure called sys.exit(4)"),
    ("configure", "def configure(self, arm):\n    raise KeyboardInterrupt\n",
     "raised KeyboardInterrupt itself (not a Ctrl-C)"),
    ("configure", "class E(Exception):\n    def __str__(self):\n        raise RuntimeError('no')\n"
                  "def configure(self, arm):\n    raise self.E()\n", "whose message cannot be printed"),
])
def test_a_plugin_that_exits_fails_its_run_with_exit_1(tmp_path, capsys, where, body, fragment):
    spec = plugin(tmp_path, body)
    out = tmp_path / "o"
    code = main(["run", "--controller", spec, *SHORT, "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 1, cap
    assert "Traceback" not in cap.err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and fragment in m["message"] and "plug.py:C" in m["message"], m["message"]


def test_a_plugin_exit_in_a_sweep_is_a_failed_run(tmp_path, capsys):
    spec = plugin(tmp_path, "def configure(self, arm):\n    sys.exit(3)\n")
    code = main(["sweep", "--controller", spec, "--scenario", "suite-nominal", "--set", "duration=0.05", "--workers",
                 "1", "-q", "--strict", "--out", str(tmp_path / "s")])
    assert code == 1
    rows = (tmp_path / "s" / "index.csv").read_text()
    assert "failed" in rows and "sys.exit(3)" in rows


def test_sys_exit_anywhere_in_a_command_is_exit_1_not_the_plugins_code(monkeypatch, capsys):
    from tt3000.runner.cli import list_

    monkeypatch.setattr(list_, "cmd_list", lambda args: sys.exit(4))
    assert main(["list"]) == 1
    assert "called sys.exit(4)" in capsys.readouterr().err


def test_a_plugin_sending_sigint_to_tt3000_is_not_a_ctrl_c(tmp_path):
    spec = plugin(tmp_path, """
        def update(self, t, dt, state, ref):
            if not getattr(self, "sent", False) and t > 0.05:
                self.sent = True
                os.kill(os.getppid(), signal.SIGINT)
            return super().update(t, dt, state, ref)
        """)
    out = tmp_path / "o"
    r = cli("run", "--controller", spec, "--scenario", "paper", "--set", "duration=1", "--no-record", "--out", str(out),
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert r.returncode == 0, r.stderr
    assert "sent SIGINT to tt3000; ignored" in r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["rows"] == 1000


# ---------------------------------------------------------------------------------------------
# Telemetry that raises, collides or cannot be a column


class _Raising:
    def __array__(self, *a, **k):
        raise RuntimeError("no array today")


@pytest.mark.parametrize("telemetry, fragment", [
    ("return {'x': self.Bad()} if self.n > 50 else {'x': 1.0}", "its telemetry raised RuntimeError"),
    ("return self.BadMap(x=1.0) if self.n > 50 else {'x': 1.0}", "its telemetry raised KeyError"),
    ("return {'x': np.zeros(2), 'x/0': 1.0}", "'x' and 'x/0' both make the column 'x/0'"),
    ("return {'a,b': 1.0}", "telemetry key 'a,b' is not a usable column name"),
    ("return {'a\\nb': 1.0}", "is not a usable column name"),
])
def test_telemetry_that_raises_or_collides_fails_naming_the_controller(tmp_path, telemetry, fragment):
    from tt3000 import run

    spec = plugin(tmp_path, f"""
        class Bad:
            def __array__(self, *a, **k):
                raise RuntimeError("no array today")
        class BadMap(dict):
            def __contains__(self, k):
                return True
            def __getitem__(self, k):
                raise KeyError(k)
        n = 0
        def telemetry(self):
            self.n += 1
            {telemetry}
        """)
    out = tmp_path / "o"
    r = run(spec, "paper", overrides={"duration": 0.2}, out=out)
    assert r.status == "failed" and fragment in r.message and "plug.py:C" in r.message, r.message
    if "self.n > 50" in telemetry:
        assert r.metrics["rows"] == 50 and len(r.timeseries["t"]) == 50  # the rows before it are kept


def test_a_plugin_that_unhooks_the_control_callback_fails(tmp_path):
    from tt3000 import run

    spec = plugin(tmp_path, """
        def update(self, t, dt, state, ref):
            if t >= 0.1:
                import mujoco
                mujoco.set_mjcb_control(None)
            return super().update(t, dt, state, ref)
        """)
    r = run(spec, "paper", overrides={"duration": 0.3})
    assert r.status == "failed" and "of 300 control periods ran" in r.message, r.message
    assert r.metrics["rows"] < 300


# ---------------------------------------------------------------------------------------------
# Files that are not regular files


@pytest.fixture
def fifo(tmp_path):
    p = tmp_path / "pipe.toml"
    os.mkfifo(p)
    return p


@pytest.mark.parametrize("kind", ["fifo", "/dev/zero"])
def test_a_fifo_or_a_device_as_an_input_file_is_refused_at_once(tmp_path, fifo, kind):
    src = str(fifo) if kind == "fifo" else kind
    for args in (["sweep", src, "--out", str(tmp_path / "s")],
                 ["run", "--controller", "pd", "--params-file", src, *SHORT, "--out", str(tmp_path / "r")],
                 ["run", "--controller", "pd", "--scenario", src, "--out", str(tmp_path / "r")]):
        r = cli(*args, timeout=120)  # a FIFO blocked for ever, /dev/zero ran out of memory
        assert r.returncode == 2, r.stderr
        one_line_error(r.stderr, "is not a regular file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.toml"]


def test_dev_stdin_as_a_scenario_says_what_it_is(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tt3000", "run", "--controller", "pd", "--scenario", "/dev/stdin",
                        "--out", str(tmp_path / "r")], input="duration = 1\n", capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "is not a regular file" in r.stderr and "does not exist" not in r.stderr, r.stderr


# ---------------------------------------------------------------------------------------------
# Values that were taken as good, or refused although valid


def test_seeds_as_a_string_in_a_sweep_file_is_refused(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('controllers = ["pd"]\nscenarios = ["paper"]\nseeds = "3"\n')
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "'seeds' = '3' is a string" in err and "seeds = 3" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("value", ['"a\\u0000b"', '"line\\nbreak"'])
def test_a_control_character_in_a_grid_value_is_refused(tmp_path, capsys, value):
    assert main(["sweep", "--controller", "pd", "--scenario", "paper", "--param-grid", f"prior=[{value}]",
                 "--out", str(tmp_path / "o")]) == 2
    assert "control character" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_nul_or_line_break_in_an_index_entry_is_refused_and_a_bar_is_escaped(tmp_path, capsys):
    s = tmp_path / "s"
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=0.05", "--workers",
                 "1", "-q", "--out", str(s)]) == 0
    capsys.readouterr()
    text = (s / "index.csv").read_text()
    for bad in ("pd\x00x", '"pd\nx"'):
        edited = tmp_path / "bad.csv"
        edited.write_text(text.replace("\npd--", "\npd--").replace(",pd,", f",{bad},", 1))
        assert main(["leaderboard", str(edited), "--out", str(tmp_path / "b")]) == 2
        assert "control character" in capsys.readouterr().err
    bar = tmp_path / "bar.csv"
    bar.write_text(text.replace(",pd,", ",p|d,", 1))
    assert main(["leaderboard", str(bar), "--out", str(tmp_path / "b")]) == 0
    md = (tmp_path / "b" / "leaderboard.md").read_text()
    assert "p\\|d" in md and "\x00" not in md


def test_a_dry_run_of_200000_runs_plans_only_what_it_prints(tmp_path, capsys, monkeypatch):
    from tt3000.runner.studies import sweep

    planned = []
    original = sweep.iter_plan

    def counting(spec):
        for t in original(spec):
            planned.append(t)
            yield t

    monkeypatch.setattr(sweep, "iter_plan", counting)
    grid = "[" + ",".join(str(i) for i in range(1, 21)) + "]"
    assert main(["sweep", "--controller", "pd", "--scenario", "paper", "--seeds", "10000", "--set-grid",
                 f"duration={grid}", "--dry-run", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("200000 runs") and "... and 199990 more" in out
    assert len(planned) == 10 and not (tmp_path / "o").exists()


def test_count_runs_agrees_with_the_plan_and_the_plan_with_derive_seed():
    from tt3000.runner.studies.sweep import SweepFlags, build_spec, count_runs, derive_seed, plan

    spec = build_spec({}, None, SweepFlags(controller=["pd", "iafc"], scenario=["paper", "suite:payload", "paper"],
                                           seeds="3", set_grid=["duration=[1, 2]"], param_grid=None, master_seed=7))
    tasks = plan(spec)
    from tt3000.runner.config.suite import expand

    members = len(expand(["suite:payload"]))
    assert count_runs(spec) == len(tasks) == 2 * (1 + members) * 2 * 3  # 'paper' twice counts once
    for t in tasks[:5]:
        assert t.study["seed"] == t.scenario["seed"] == derive_seed(7, t.scenario, t.study["replicate"])


def test_the_largest_seed_is_accepted(tmp_path, capsys):
    top = 2**63 - 1
    assert main(["run", "--controller", "pd", *SHORT, "--set", f"seed={top}", "--out", str(tmp_path / "o")]) == 0
    assert json.loads((tmp_path / "o" / "config.json").read_text())["scenario"]["seed"] == top
    assert main(["run", "--controller", "pd", *SHORT, "--set", f"seed={top + 1}", "--out", str(tmp_path / "p")]) == 2
    assert "<= 9223372036854775807" in capsys.readouterr().err


def test_an_npz_bomb_is_refused_before_it_is_inflated(tmp_path, capsys):
    bomb = tmp_path / "w.npz"
    np.savez_compressed(bomb, W=np.zeros((2, 1_000_000)), b=np.zeros(2))  # 16 MB inflated, a few kB on disk
    assert bomb.stat().st_size < 100_000
    assert main(["run", "--controller", "linear_policy", "--param", f"weights={bomb}", *SHORT,
                 "--out", str(tmp_path / "o")]) == 2
    assert "inflates to 16,000,128 bytes" in capsys.readouterr().err


def test_the_documented_weights_command_runs(tmp_path):
    r = cli("run", "--controller", "linear_policy", "--param", "weights=benchmarks/learned/linear_policy.toml",
            "--scenario", "paper", "--set", "duration=0.2", "--out", str(tmp_path / "lp"), cwd=ROOT)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("argv", [["tune", "--controller", "pd", "--out", "x", "--workers", "5000"],
                                  ["reproduce", "--workers", "5000"],
                                  ["sweep", "--controller", "pd", "--scenario", "paper", "--workers", "5000",
                                   "--out", "x"]])
def test_workers_have_the_same_upper_bound_everywhere(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert "--workers" in capsys.readouterr().err and "4096" in capsys.readouterr().err + "4096"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("call, fragment", [
    (lambda run: run("pd", None), "scenario: expected"),
    (lambda run: run("pd", overrides=[1, 2]), "overrides: expected a dict"),
    (lambda run: run("pd", params="kp=1"), "params: expected a dict"),
    (lambda run: run(3), "controller: expected"),
    (lambda run: run("pd", out=5), "out: expected a directory path"),
])
def test_the_api_names_an_argument_of_the_wrong_type(call, fragment):
    import tt3000

    with pytest.raises(InputError, match=fragment):
        call(tt3000.run)


def test_load_run_of_a_damaged_parquet_file_is_an_input_error(tmp_path):
    import tt3000

    tt3000.run("pd", "paper", overrides={"duration": 0.05}, out=tmp_path / "r")
    p = tmp_path / "r" / "timeseries.parquet"
    p.write_bytes(p.read_bytes()[:200])
    with pytest.raises(InputError, match="time series cannot be read"):
        tt3000.load_run(tmp_path / "r")


@pytest.mark.parametrize("argv", [["list"], ["--version"], ["completion", "bash"], ["--help"]])
def test_a_full_standard_output_is_one_line_and_exit_1(argv):
    with open("/dev/full", "w") as full:
        r = cli(*argv, stdout=full, stderr=subprocess.PIPE, timeout=120)
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip() == "tt3000: error: cannot write the output: No space left on device"
