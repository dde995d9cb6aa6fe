"""Packaging: one import package, tt3000, whose subpackages are the checkout's folders (linked into tt3000/).

The same tree for every consumer: setuptools' discovery and the wheel, the editable install, a process
started in the checkout, and mutmut's copy (docs/design.md, "Layout").
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from importlib.metadata import distribution
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: tt3000/<link> -> the checkout's folder
LINKS = {"models": "models", "controllers": "controllers", "runner": "runner"}
SKIP = ("__pycache__", ".egg-info")


def _package_files() -> dict[str, Path]:
    """Every file of the package as an installed path (tt3000/...) -> its file in the checkout."""
    out = {}
    for path in (ROOT / "tt3000").iterdir():
        if path.is_file() and not path.name.endswith(".pyc"):
            out[f"tt3000/{path.name}"] = path
    for link, folder in LINKS.items():
        for path in (ROOT / folder).rglob("*"):
            rel = path.relative_to(ROOT / folder)
            if path.is_file() and not any(part == SKIP[0] or part.endswith(SKIP[1]) for part in rel.parts):
                out[f"tt3000/{link}/{rel.as_posix()}"] = path
    return out


def test_the_subpackages_are_links_to_the_checkout_folders():
    """tt3000/models, tt3000/controllers, tt3000/runner are relative links, nothing else is in tt3000/."""
    for link, folder in LINKS.items():
        path = ROOT / "tt3000" / link
        assert path.is_symlink() and os.readlink(path) == f"../{folder}", path
        assert path.resolve() == (ROOT / folder).resolve()
    assert sorted(p.name for p in (ROOT / "tt3000").iterdir() if p.name != "__pycache__") == sorted(
        ["__init__.py", "__main__.py", *LINKS])
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "package-dir" not in cfg, "no mapping: the folders are where the import names say"
    assert cfg["packages"] == {"find": {"include": ["tt3000", "tt3000.*"]}}


def test_a_wheel_holds_the_linked_folders_as_files(tmp_path):
    """setuptools follows the links: the wheel's RECORD lists tt3000/models/..., tt3000/runner/... with the
    checkout's bytes, as plain files (no link entries), and every Python file and data file of the folders."""
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                        str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, PIP_NO_INDEX="1"))
    if r.returncode != 0 and "No module named pip" in r.stderr:
        pytest.skip("pip is not available in this interpreter")
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("*.whl")
    with zipfile.ZipFile(wheel) as z:
        record = z.read(next(n for n in z.namelist() if n.endswith(".dist-info/RECORD"))).decode()
        listed = {line.split(",")[0] for line in record.splitlines() if line}
        links = [i.filename for i in z.infolist() if (i.external_attr >> 16) & 0o170000 == 0o120000]
        assert not links
        data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
        data_files = {f"{pkg.replace('.', '/')}/{p.name}" for pkg, pats in data.items() for pat in pats
                      for p in (ROOT / pkg.replace(".", "/")).glob(pat)}
        expected = {k: v for k, v in _package_files().items() if v.suffix == ".py" or k in data_files}
        assert {"tt3000/models/tt3000.xml", "tt3000/controllers/base.py", "tt3000/runner/cli/app.py",
                "tt3000/runner/scenarios/paper.toml"} <= set(expected)
        missing = sorted(set(expected) - listed)
        assert not missing, f"not in the wheel: {missing}"
        for name, path in expected.items():
            assert z.read(name) == path.read_bytes(), name
    dist_info = "-".join(wheel.name.split("-")[:2]) + ".dist-info"
    assert {n.split("/")[0] for n in listed} == {"tt3000", dist_info}


def test_mutmut_walks_every_file_of_the_package():
    """mutmut 3 walks its source_paths with os.walk, which does not follow links: every linked folder is a
    source path of its own, so its copy holds every module the tests import (else they would import the
    unmutated checkout)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]
    walked = set()
    for source in cfg["source_paths"]:
        for root, _dirs, files in os.walk(ROOT / source):
            rel = Path(root).relative_to(ROOT).as_posix()
            walked |= {f"{rel}/{f}" for f in files if f.endswith(".py")}
    expected = {k for k in _package_files() if k.endswith(".py")}
    assert walked == expected
    assert all(p.startswith("tt3000/") for p in cfg["only_mutate"])
    assert not (ROOT / cfg["mutants_dir"]).resolve().is_relative_to((ROOT / "tt3000").resolve())


def test_the_checkout_and_the_installed_package_are_one_tree():
    """Imported from the checkout (its folder on sys.path) and through the install, from elsewhere: the same
    files, one search path, no second copy of a module."""
    code = ("import tt3000, tt3000.runner.config.scenario as s, tt3000.controllers.pd as p, tt3000.models as m; "
            "print(tt3000.__path__, s.__file__, p.__file__, m.MODEL_PATH.is_file())")
    out = []
    for cwd in (ROOT, Path("/")):
        r = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        out.append(r.stdout.strip())
    assert out[0].endswith("True") and out[1].endswith("True")
    assert out[0].startswith(f"[{str(ROOT / 'tt3000')!r}]")
    direct = json.loads(distribution("tt3000-bench").read_text("direct_url.json") or "{}")
    if direct.get("dir_info", {}).get("editable"):
        assert out[0] == out[1]  # an editable install is the checkout


def test_only_tt3000_is_installed_at_the_top_level():
    assert distribution("tt3000-bench").read_text("top_level.txt").split() == ["tt3000"]
    for generic in ("runner", "models", "controllers"):
        r = subprocess.run([sys.executable, "-c", f"import {generic}"], capture_output=True, text=True, cwd="/",
                           timeout=60)
        assert r.returncode != 0 and "No module named" in r.stderr, generic


def test_entry_points_name_the_package():
    eps = distribution("tt3000-bench").entry_points
    assert {ep.value for ep in eps.select(group="console_scripts")} == {"tt3000.runner.cli:main"}
    assert all(ep.value.startswith("tt3000.controllers.") for ep in eps.select(group="tt3000.controllers"))


def test_a_plugin_of_api_1_gets_told_what_to_change(tmp_path, capsys, monkeypatch):
    """A plug-in written for tt3000-bench < 0.2 imports `controllers.base`: the message says the fix."""
    from tt3000.runner.cli import main

    # as installed: the checkout's folders are not top-level modules (`python -m pytest` puts the cwd on sys.path)
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if Path(p or ".").resolve() != root])
    for name in [m for m in sys.modules if m.split(".")[0] in ("controllers", "runner", "models")]:
        monkeypatch.delitem(sys.modules, name)

    path = tmp_path / "old_plugin.py"
    path.write_text(textwrap.dedent("""
        from controllers.base import ControllerBase

        class Old(ControllerBase):
            def update(self, t, dt, state, ref):
                return state.q * 0.0
    """))
    code = main(["run", "--controller", f"{path}:Old", "--scenario", "paper", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert "from tt3000.controllers." in err and "API 1" in err and not (tmp_path / "o").exists()


def test_a_process_started_in_the_checkout_finds_the_subpackages():
    """With the checkout's folder on sys.path (python -m tt3000 there), its tt3000/ must not hide the rest."""
    r = subprocess.run([sys.executable, "-c", "import tt3000.runner.config.scenario, tt3000.controllers.pd, "
                        "tt3000.models; print('ok')"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    r = subprocess.run([sys.executable, "-m", "tt3000", "list"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "paper" in r.stdout, r.stderr
