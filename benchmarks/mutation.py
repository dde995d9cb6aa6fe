"""Mutation testing of controllers/ and runner/results/metrics.py with mutmut 3 (CONTRIBUTING.md).

    python benchmarks/mutation.py run [--max-children 2] [MUTANT ...]   # mutmut run, in the checkout
    python benchmarks/mutation.py results | show NAME | browse | ...    # any other mutmut command
    python benchmarks/mutation.py score [--json FILE]                   # killed / total per module

``run`` and the other commands are ``mutmut ARGS`` in the checkout with MUJOCO_GL and RERUN_ANALYTICS
set; ``mutmut run`` there does the same.  The checkout's ``tt3000/`` links its subpackages
(``tt3000/controllers`` -> ``controllers/``, ...), so mutmut's paths ``tt3000/controllers/iafc.py`` and the
import names ``tt3000.controllers.iafc`` agree, and its copy in ``build/mutants/`` (first on sys.path in its
test runs) shadows the editable install, whose finder comes after the path finder.

What is mutated, which tests run and the pytest options: ``[tool.mutmut]`` in pyproject.toml.
``score`` reads mutmut's results and prints, per module, killed / total (and apart, with the timeouts:
a mutant that made the tests 4x slower was detected too) and every survivor, marked with its reason when
``benchmarks/mutation_equivalent.toml`` lists it as equivalent.  Run on a shared machine as
``nice -n 19 python benchmarks/mutation.py run --max-children 2``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT = ROOT / "benchmarks" / "mutation_equivalent.toml"


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]


def mutants_dir() -> Path:
    """Where mutmut keeps its mutated copy and results ([tool.mutmut] mutants_dir)."""
    return ROOT / _config().get("mutants_dir", "mutants")


def _explained() -> tuple[dict[str, str], dict[str, str]]:
    """(equivalent survivors, survivors no test kills yet), each mutant name -> the reason."""
    if not EQUIVALENT.is_file():
        return {}, {}
    data = tomllib.loads(EQUIVALENT.read_text(encoding="utf-8"))
    return ({k: str(v) for k, v in data.get("equivalent", {}).items()},
            {k: str(v) for k, v in data.get("not_killed", {}).items()})


# exit codes of mutmut 3's workers (mutmut.stats.status_by_exit_code)
_KILLED = {1, 3}
_TIMEOUT = {36, -24, 24, 152, 255}


def score(json_path: str | None) -> int:
    """Print killed / total per mutated module and the survivors; 1 if no results are there."""
    import fnmatch

    patterns = _config().get("only_mutate", ["*"])
    equivalent, gaps = _explained()
    rows, survivors = [], []
    mutants = mutants_dir()
    for meta in sorted(mutants.rglob("*.py.meta")):
        rel = meta.relative_to(mutants).as_posix()[: -len(".meta")]
        if not any(fnmatch.fnmatch(rel, p) for p in patterns):
            continue
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        if not codes:
            continue
        killed = sum(1 for c in codes.values() if c in _KILLED)
        timeout = sum(1 for c in codes.values() if c in _TIMEOUT)
        surv = sorted(k for k, c in codes.items() if c == 0)
        other = len(codes) - killed - timeout - len(surv)
        eq = sum(1 for k in surv if k in equivalent)
        rows.append({"module": rel, "total": len(codes), "killed": killed, "timeout": timeout,
                     "survived": len(surv), "equivalent": eq, "other": other,
                     "score": killed / len(codes), "detected": (killed + timeout) / len(codes)})
        survivors += surv
    if not rows:
        print("no results: run `python benchmarks/mutation.py run` first", file=sys.stderr)
        return 1
    tot = {k: sum(r[k] for r in rows) for k in ("total", "killed", "timeout", "survived", "equivalent", "other")}
    tot.update(module="all", score=tot["killed"] / tot["total"],
               detected=(tot["killed"] + tot["timeout"]) / tot["total"])
    print(f"{'module':40s} {'total':>6s} {'killed':>7s} {'timeout':>8s} {'survived':>9s} {'(equiv.)':>9s} "
          f"{'other':>6s} {'score':>7s} {'+timeout':>9s}")
    for r in [*rows, tot]:
        print(f"{r['module']:40s} {r['total']:6d} {r['killed']:7d} {r['timeout']:8d} {r['survived']:9d} "
              f"{r['equivalent']:9d} {r['other']:6d} {100 * r['score']:6.1f}% {100 * r['detected']:8.1f}%")
    print("\nscore = killed / total; +timeout = (killed + timeout) / total; 'other': no tests, suspicious, not checked")
    print("\nsurvivors:")
    for k in survivors:
        why = (f"[equivalent: {equivalent[k]}]" if k in equivalent else
               f"[not killed: {gaps[k]}]" if k in gaps else "[NOT EXPLAINED]")
        print(f"  {k}  {why}")
    print(f"\n{sum(k in equivalent for k in survivors)} equivalent, {sum(k in gaps for k in survivors)} not killed "
          f"(a test could), {sum(k not in equivalent and k not in gaps for k in survivors)} not explained")
    stale = sorted((set(equivalent) | set(gaps)) - set(survivors))
    if stale:
        print("\nlisted as equivalent but not a survivor (killed now, or renumbered: check the list):")
        for k in stale:
            print(f"  {k}")
    if json_path:
        Path(json_path).write_text(json.dumps({"modules": rows, "all": tot, "survivors": survivors}, indent=1) + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["score"]:
        ap = argparse.ArgumentParser(prog="mutation.py score")
        ap.add_argument("--json", help="also write the table to this file")
        return score(ap.parse_args(argv[1:]).json)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    mutmut = shutil.which("mutmut", path=str(Path(sys.executable).parent)) or shutil.which("mutmut")
    if mutmut is None:
        print("mutmut is not installed: pip install mutmut (3.x)", file=sys.stderr)
        return 2
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "disable"), RERUN_ANALYTICS="0")
    return subprocess.run([mutmut, *argv], cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main())
