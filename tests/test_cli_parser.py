"""The command-line parser on public argparse only, and a command line that changes no environment at import."""

from __future__ import annotations

import argparse
import ast
import os
import subprocess
import sys
from pathlib import Path

from tt3000.runner.cli import app

APP = Path(app.__file__)


def test_the_parser_uses_no_private_argparse_api():
    """No argparse._Name, and no override of a private ArgumentParser method (their behaviour is not promised)."""
    tree = ast.parse(APP.read_text(encoding="utf-8"))
    private = [f"line {n.lineno}: argparse.{n.attr}" for n in ast.walk(tree)
               if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "argparse"
               and n.attr.startswith("_")]
    for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
        for fn in (f for f in cls.body if isinstance(f, ast.FunctionDef)):
            if fn.name.startswith("_") and not fn.name.startswith("__") and (
                    hasattr(argparse.ArgumentParser, fn.name) or hasattr(argparse.Action, fn.name)):
                private.append(f"line {fn.lineno}: {cls.name}.{fn.name} overrides argparse's private method")
    assert not private, "\n".join(private)


def test_importing_the_command_line_changes_no_environment_variable():
    env = {k: v for k, v in os.environ.items() if k not in app.COMMAND_ENV}
    code = ("import os, sys; before = dict(os.environ); import tt3000.runner.cli; "
            "print(dict(os.environ) == before, 'numpy' in sys.modules, 'mujoco' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    # unchanged, and nothing imported yet that would read them (numpy's BLAS pool, MuJoCo's GL probe)
    assert r.stdout.split() == ["True", "False", "False"]


def test_a_command_sets_its_process_defaults_only_where_unset_and_only_while_it_runs(monkeypatch):
    for k in app.COMMAND_ENV:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the caller's choice wins
    seen = {}

    def fake(argv):
        seen.update({k: os.environ.get(k) for k in app.COMMAND_ENV})
        return 0

    monkeypatch.setattr(app, "_main", fake)
    assert app.main(["list"]) == 0
    assert seen == {"MUJOCO_GL": "disable", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "3", "MKL_NUM_THREADS": "1"}
    assert {k: os.environ.get(k) for k in app.COMMAND_ENV} == {
        "MUJOCO_GL": None, "OPENBLAS_NUM_THREADS": None, "OMP_NUM_THREADS": "3", "MKL_NUM_THREADS": None}


def test_the_command_process_runs_with_single_threaded_blas():
    """`tt3000 ...` as a process: numpy is imported after main set the defaults, so its BLAS sees them."""
    env = {k: v for k, v in os.environ.items() if k not in app.COMMAND_ENV}
    code = ("import os, sys\n"
            "from tt3000.runner.cli import app\n"
            "def probe(argv):\n"
            "    import numpy  # noqa: F401\n"
            "    print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['MUJOCO_GL'])\n"
            "    return 0\n"
            "app._main = probe\n"
            "sys.exit(app.main([]))\n")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "disable"]


def test_version_is_a_plain_action_that_exits_0(capsys):
    parser = app.build_parser()
    try:
        parser.parse_args(["--version"])
    except SystemExit as exc:
        assert exc.code in (0, None)
    assert capsys.readouterr().out.strip() == app.version_text()


def test_a_bad_choice_names_the_flag_and_the_nearest_choice(capsys):
    assert app.main(["tune", "--controller", "pd", "--out", "o", "--method", "esx"]) == 2
    err = capsys.readouterr().err
    assert "tt3000: error: --method: invalid choice 'esx'; did you mean 'es'? (choose from es, random)" in err
    assert "Traceback" not in err


def test_an_unknown_command_without_a_near_one_lists_the_commands(capsys):
    assert app.main(["zzzzzz"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'zzzzzz'; the commands: run, list, reproduce" in err and "(tt3000 --help)" in err
