"""benchmarks/regenerate_readme.py: README's reproduction section replaced from a reproduction's files, nothing else."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "regenerate_readme.py"


@pytest.fixture
def script():
    if not SCRIPT.is_file():
        pytest.skip("benchmarks/ is not next to the tests (installed package without the checkout)")
    spec = importlib.util.spec_from_file_location("regenerate_readme", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_section_is_the_reproductions_and_the_rest_is_kept(script, tmp_path):
    out = tmp_path / "repro"
    out.mkdir()
    (out / "report.md").write_text("# t\n\n79 runs (52 of 10 s simulated each, 27 long ones of 38 s), in 900 s of wall "
                                   "time. Versions: {}.\n")
    (out / "verdicts.json").write_text(json.dumps({"mode": "full"}))
    (out / "readme_section.md").write_text("| claim | exact |\n|---|---|\n| x | **holds** |\n")
    readme = "# T\n\nintro\n\n## What the reproduction shows\n\nold table\n\nold text\n\n## Commands\n\nkeep me\n"
    body = script.section(out)
    assert "`tt3000 reproduce --full`, 79 runs (52 of 10 s simulated each, 27 long ones of 38 s), in 900 s of wall time)" in body
    new = script.splice(readme, body)
    assert new.startswith("# T\n\nintro\n\n## What the reproduction shows\n\n")
    assert "old table" not in new and "| x | **holds** |" in new and new.endswith("\n## Commands\n\nkeep me\n")
    assert script.main(["--from", str(tmp_path / "missing")]) == 2
