"""Regenerate README.md's "What the reproduction shows" and docs/img's figures from a real reproduction.

    python benchmarks/regenerate_readme.py                 # runs tt3000 reproduce --full first
    python benchmarks/regenerate_readme.py --from DIR      # an existing reproduction's output folder

The section's body (everything between its heading and the next ``## `` heading) becomes: a
paragraph naming the mode, run count and wall time, the reproduction's ``readme_section.md`` (the
claim-by-condition table, under which conditions each claim holds, what separates the causes) and
the figures, which are copied from the reproduction's figures/ into docs/img/.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEADING = "## What the reproduction shows"
FIGURES = ("fig4_6_iafc_t1.png", "summary_steady_state_error.png", "torque_comparison.png")


def section(out: Path) -> str:
    report = (out / "report.md").read_text(encoding="utf-8")
    verdicts = json.loads((out / "verdicts.json").read_text(encoding="utf-8"))
    runs = re.search(r"^(\d+ runs .*?, in \d+ s of wall time)\.", report, flags=re.M)
    mode = "tt3000 reproduce --full" if verdicts.get("mode") == "full" else "tt3000 reproduce"
    body = (out / "readme_section.md").read_text(encoding="utf-8").strip()
    intro = (
        "`tt3000 reproduce` runs IAFC, Slotine-Li, computed torque and PD with the **protocol's gains** (each\n"
        "controller tuned by `tt3000 tune` with the same budget, objective and training members of the suite,\n"
        "none that a verdict reads: `runner/gains/`, [`docs/tune.md`](docs/tune.md)) on the study's scenario,\n"
        "on variants that separate the causes and on the suite's held-out payload members, and reads the\n"
        "study's claims under three conditions. The rules (a 5 % tie band, a 20 % margin for \"significantly\",\n"
        "duplicate evidence counted once, runs ended by a wall-clock limit never evidence) are written at the\n"
        "top of the report and in [`docs/reproduce.md`](docs/reproduce.md), and a test recomputes every verdict\n"
        "from the runs' files. Measured on this machine\n"
        f"(`{mode}`, {runs.group(1) if runs else 'see report.md'}); errors in degrees, T1 / T2:")
    figs = ("![IAFC, T1 axis, paper scenario (the study's Fig. 4.6 redone)](docs/img/fig4_6_iafc_t1.png)\n\n"
            "![Steady-state error of every run of the reproduction](docs/img/summary_steady_state_error.png)\n\n"
            "The study's own numbers cannot be compared: its figures are not in the source text, and its mass\n"
            "profile (Figure 4.2) is missing. `report.md` lists every assumption and the study's errata, and\n"
            "ranks every controller with gains (`--full`).")
    return f"{intro}\n\n{body}\n\n{figs}\n"


def splice(readme: str, new_body: str) -> str:
    start = readme.index(HEADING) + len(HEADING)
    end = readme.index("\n## ", start)
    return readme[:start] + "\n\n" + new_body + readme[end:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="source", help="an existing reproduction's output folder (default: run one)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    args = ap.parse_args(argv)
    if args.source:
        out = Path(args.source)
    else:
        out = Path(tempfile.mkdtemp(prefix="tt3000-readme-")) / "reproduce"
        cmd = [sys.executable, "-m", "tt3000", "reproduce", "--full", "--out", str(out), "--workers", str(args.workers), "-q"]
        print("running:", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
    if not (out / "readme_section.md").is_file():
        print(f"{out}: no readme_section.md (not a reproduction's output folder)", file=sys.stderr)
        return 2
    readme = ROOT / "README.md"
    readme.write_text(splice(readme.read_text(encoding="utf-8"), section(out)), encoding="utf-8")
    for name in FIGURES:
        if (out / "figures" / name).is_file():
            shutil.copyfile(out / "figures" / name, ROOT / "docs" / "img" / name)
    print(f"README.md's section and docs/img/ regenerated from {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
