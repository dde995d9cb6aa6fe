"""Hostile input, end to end: every case of the hostile-user campaign on the command line.

Each bad input must exit 2 with ``tt3000: error: ...`` naming the field and the fix, print no
traceback and write nothing; files that are data (params files, indexes) must never run code; the
CSV files a spreadsheet may open must never hold a formula.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tt3000.runner.cli.app import main
from tt3000.runner.config.errors import InputError
from tt3000.runner.config.files import csv_cell, csv_value

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "disable"}
    return subprocess.run([sys.executable, "-m", "tt3000", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd, env=env)


def tree(path: Path) -> list[str]:
    """Every file and directory under path (relative), to prove that nothing was written."""
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


def refused(capsys, argv: list[str], *fragments: str) -> str:
    """main(argv) exits 2, prints one 'tt3000: error:' naming every fragment, and no traceback."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "tt3000: error: " in err and "Traceback" not in err, err
    for f in fragments:
        assert f in err, (f, err)
    return err


def read_rows(path: Path) -> list[list[str]]:
    with open(path, encoding="utf-8", newline="") as f:
        return list(csv.reader(f))


# ---------------------------------------------------------------------------------------------
# CSV cells: no formula reaches a spreadsheet, and the index reads back what was written

FORMULAS = ['=HYPERLINK("http://evil.example","click")', "+1+cmd|' /C calc'!A0", "-2+3", "@SUM(1)",
            "\tTAB", "\rCR", "'quoted", "''twice"]


@pytest.mark.parametrize("text", FORMULAS)
def test_csv_cell_neutralises_formulas_and_round_trips(text):
    cell = csv_cell(text)
    assert cell.startswith("'") and cell[1:] == text
    assert csv_value(cell) == text


@pytest.mark.parametrize("value, text", [(-1.5, "-1.5"), ("-1.5", "-1.5"), (-3, "-3"), ("+2e-05", "+2e-05"),
                                         (float("-inf"), "-inf"), ("plain", "plain"), (None, ""), (True, "true"),
                                         ("a=b", "a=b")])
def test_csv_cell_keeps_numbers_and_plain_text(value, text):
    assert csv_cell(value) == text and csv_value(text) == (text if not isinstance(value, str) else value)


@pytest.fixture(scope="module")
def hostile_sweep(tmp_path_factory):
    """A sweep whose label, scenario name and grid value are formulas or negative numbers, and its leaderboard."""
    root = tmp_path_factory.mktemp("hostile")
    scen = root / "scen.toml"
    scen.write_text('name = "@SUM(1+1)"\nduration = 0.05\n')
    sweep = root / "s.toml"
    sweep.write_text(
        'scenarios = ["scen.toml"]\n'
        '[[controllers]]\nspec = "pd"\nlabel = "=HYPERLINK(\\"http://evil.example\\",\\"x\\")"\n'
        '[set_grid]\n"disturbance.phase_deg" = [-1.5]\n')
    out = root / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert main(["leaderboard", str(out)]) == 0
    return out


def test_index_and_leaderboard_csvs_hold_no_formula(hostile_sweep):
    for name in ("index.csv", "leaderboard.csv", "ranking.csv", "robustness.csv"):
        rows = read_rows(hostile_sweep / name)
        assert len(rows) > 1
        for row in rows:
            for cell in row:
                if cell[:1] in ("=", "+", "-", "@", "\t", "\r"):
                    float(cell)  # only a number may start so (e.g. -1.5); anything else is a formula
    index = read_rows(hostile_sweep / "index.csv")
    header, row = index[0], index[1]
    cells = dict(zip(header, row))
    assert cells["controller"] == "'=HYPERLINK(\"http://evil.example\",\"x\")"
    assert cells["scenario"] == "'@SUM(1+1)"
    assert cells["set:disturbance.phase_deg"] == "-1.5"  # a number stays a number
    lb = read_rows(hostile_sweep / "leaderboard.csv")
    assert any(c.startswith("'=HYPERLINK") for r in lb[1:] for c in r)


def test_index_reads_back_the_original_values(hostile_sweep):
    from tt3000.runner.studies.index import read_index

    rows = read_index(hostile_sweep)
    assert rows[0]["controller"] == '=HYPERLINK("http://evil.example","x")'
    assert rows[0]["scenario"] == "@SUM(1+1)" and rows[0]["set:disturbance.phase_deg"] == "-1.5"
    md = (hostile_sweep / "leaderboard.md").read_text(encoding="utf-8")
    assert '`=HYPERLINK("http://evil.example","x")`' in md and "@SUM(1+1)" in md


# ---------------------------------------------------------------------------------------------
# The sweep index as input: every cell checked, the line and column named


@pytest.fixture(scope="module")
def good_index(tmp_path_factory):
    out = tmp_path_factory.mktemp("index")
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--seeds", "2", "--set",
                 "duration=0.05", "--out", str(out), "--workers", "1", "--quiet"]) == 0
    return (out / "index.csv").read_text(encoding="utf-8")


def _edited(text: str, row: int, column: str, value: str) -> str:
    rows = list(csv.reader(text.splitlines()))
    rows[row][rows[0].index(column)] = value
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


@pytest.mark.parametrize("column, value, fragment", [
    ("replicate", "abc", "line 3, column 'replicate': 'abc' is not an integer >= 0"),
    ("seed", "-4", "line 3, column 'seed': '-4' is not an integer >= 0"),
    ("t1.rms_error_deg", "abc", "line 3, column 't1.rms_error_deg': 'abc' is not a number"),
    ("t_end", "1,5", "line 3, column 't_end'"),
    ("status", "bogus", "line 3, column 'status': 'bogus' is not a run status (ok, diverged, failed)"),
    ("entry", "", "line 3, column 'entry': empty"),
])
def test_leaderboard_names_the_line_and_column_of_a_bad_cell(good_index, tmp_path, capsys, column, value, fragment):
    (tmp_path / "index.csv").write_text(_edited(good_index, 2, column, value), encoding="utf-8")
    refused(capsys, ["leaderboard", str(tmp_path)], fragment, "index.csv")
    assert tree(tmp_path) == ["index.csv"]


def test_leaderboard_refuses_a_cut_row_non_utf8_and_a_huge_cell(good_index, tmp_path, capsys):
    cut = good_index[: len(good_index) - len(good_index.splitlines()[-1]) // 2 - 1]
    (tmp_path / "index.csv").write_text(cut, encoding="utf-8")
    refused(capsys, ["leaderboard", str(tmp_path)], "line 3:", "cells, the header has")
    (tmp_path / "index.csv").write_bytes(good_index.encode().replace(b"pd", b"p\xff", 1))
    refused(capsys, ["leaderboard", str(tmp_path)], "not a UTF-8 text file")
    (tmp_path / "index.csv").write_text(_edited(good_index, 2, "message", "x" * 1_200_000), encoding="utf-8")
    refused(capsys, ["leaderboard", str(tmp_path)], "line 3", "longer than 1,000,000 characters")
    (tmp_path / "index.csv").write_text(good_index.splitlines()[0] + "\n", encoding="utf-8")
    refused(capsys, ["leaderboard", str(tmp_path)], "has no runs")
    (tmp_path / "index.csv").write_text("a,b\n1,2\n", encoding="utf-8")
    refused(capsys, ["leaderboard", str(tmp_path)], "not a sweep index", "'entry'")
    assert tree(tmp_path) == ["index.csv"]


def test_a_200_kb_cell_is_read(good_index, tmp_path, capsys):
    """csv's own limit (131,072 characters) is below what an index may legitimately hold (a
    10,000-entry payload schedule in the overrides column); the reader takes cells up to 1 MB."""
    (tmp_path / "index.csv").write_text(_edited(good_index, 2, "message", "x" * 200_000), encoding="utf-8")
    assert main(["leaderboard", str(tmp_path), "--out", str(tmp_path / "lb")]) == 0
    assert (tmp_path / "lb" / "leaderboard.csv").is_file()
    assert csv.field_size_limit() == 131072  # the process-wide limit is restored


def test_an_index_row_keeps_a_long_message_short(tmp_path):
    from tt3000.runner.execute.task import Task
    from tt3000.runner.studies.index import MAX_MESSAGE, index_rows, read_index, write_index

    task = Task("r", "pd", {}, {}, "c", "c", identity={"x": 1},
                study={"entry": "e", "case": "c", "label": "e", "group": "other", "overrides": {}, "replicate": 0,
                       "seed": 1, "param_point": {}, "set_point": {}})
    d = tmp_path / "runs" / "r"
    d.mkdir(parents=True)
    (d / "run.json").write_text(json.dumps({"identity": {"x": 1}}))
    (d / "metrics.json").write_text(json.dumps({"status": "failed", "message": "boom " * 10_000}))
    rows = index_rows([task], tmp_path / "runs")
    assert len(rows[0]["message"]) < MAX_MESSAGE + 100 and "more characters in metrics.json" in rows[0]["message"]
    write_index(rows, tmp_path)
    assert read_index(tmp_path)[0]["message"] == rows[0]["message"]


# ---------------------------------------------------------------------------------------------
# A params file is data, never code

EVIL = """
from pathlib import Path
Path({marker!r}).write_text("executed")
from tt3000.controllers.pd import PD as C
"""


@pytest.fixture
def evil(tmp_path):
    """evil.py writes a marker file when imported; params files that name it (absolute, relative, module)."""
    marker = tmp_path / "MARKER"
    (tmp_path / "evil.py").write_text(EVIL.format(marker=str(marker)))
    files = {}
    for key, spec in (("abs", f"{tmp_path / 'evil.py'}:C"), ("rel", "evil.py:C"), ("dot", "./evil.py:C"),
                      ("module", "evil:C"), ("this", "this:X")):
        f = tmp_path / f"{key}.toml"
        f.write_text(f'controller = "{spec}"\n[params]\nkp = 100.0\n')
        files[key] = f
    return tmp_path, marker, files


@pytest.mark.parametrize("key", ["abs", "rel", "dot", "module", "this"])
def test_a_params_file_never_imports_its_controller(evil, capsys, monkeypatch, key):
    root, marker, files = evil
    monkeypatch.chdir(root)  # evil.py is importable as a module from here, and relative paths resolve
    monkeypatch.syspath_prepend(str(root))
    f = str(files[key])
    out = root / "out"
    cases = [
        ["run", "--controller", "pd", "--params-file", f, "--scenario", "paper", "--out", str(out)],
        ["sweep", "--params-file", f, "--scenario", "suite-nominal", "--out", str(out), "--workers", "1", "--quiet"],
        ["sweep", "--controller", "pd", "--params-file", f, "--scenario", "suite-nominal", "--out", str(out),
         "--workers", "1", "--quiet"],
        ["reproduce", "--params-file", f, "--out", str(out), "--workers", "1", "--no-progress"],
    ]
    sweep_file = root / "sweep.toml"
    sweep_file.write_text(f'scenarios = ["suite-nominal"]\n[[controllers]]\nspec = "pd"\nparams_file = "{files[key].name}"\n')
    cases.append(["sweep", str(sweep_file), "--out", str(out), "--workers", "1", "--quiet"])
    for argv in cases:
        refused(capsys, argv, files[key].name)
        assert not marker.exists(), f"{argv[0]} imported the params file's controller"
        assert not out.exists()


def test_this_module_is_not_imported_from_a_real_process(evil):
    root, _marker, files = evil
    r = run_cli("sweep", "--params-file", str(files["this"]), "--scenario", "suite-nominal", "--out", "o", cwd=root)
    assert r.returncode == 2 and "never chooses code" in r.stderr and "Traceback" not in r.stderr
    assert "The Zen of Python" not in r.stdout + r.stderr and not (root / "o").exists()


def test_a_registered_name_in_a_params_file_is_still_adopted(tmp_path):
    f = tmp_path / "pd.toml"
    f.write_text('controller = "pd"\n[params]\nkp = 700.0\n')
    from tt3000.runner.studies.sweep import SweepFlags, build_spec

    spec = build_spec({}, None, SweepFlags(params_file=[str(f)], scenario=["suite-nominal"]))
    assert [(e.spec, e.params_file) for e in spec.controllers] == [("pd", str(f))]


def test_relative_and_absolute_paths_to_one_controller_are_the_same_spec(tmp_path, monkeypatch, capsys):
    (tmp_path / "ctl").mkdir()
    (tmp_path / "ctl" / "mine.py").write_text("from tt3000.controllers.pd import PD as C\n")
    absolute = f"{tmp_path / 'ctl' / 'mine.py'}:C"
    (tmp_path / "abs.toml").write_text(f'controller = "{absolute}"\n[params]\nkp = 600.0\n')
    (tmp_path / "ctl" / "rel.toml").write_text('controller = "mine.py:C"\n[params]\nkp = 600.0\n')  # relative to the file
    (tmp_path / "cwd.toml").write_text('controller = "ctl/mine.py:C"\n[params]\nkp = 600.0\n')  # relative to it too
    monkeypatch.chdir(tmp_path)
    from tt3000.runner.config.params import load_params_file

    for f in ("abs.toml", "ctl/rel.toml", "cwd.toml"):
        for spec in (absolute, "ctl/mine.py:C", "./ctl/../ctl/mine.py:C"):
            assert load_params_file(f, spec) == {"kp": 600.0}, (f, spec)
    with pytest.raises(InputError, match="is for controller"):
        load_params_file("abs.toml", "pd")
    out = tmp_path / "r"
    assert main(["run", "--controller", "ctl/mine.py:C", "--params-file", "abs.toml", "--scenario", "paper",
                 "--set", "duration=0.05", "--out", str(out), "--no-record"]) == 0
    assert json.loads((out / "config.json").read_text())["controller"]["resolved_params"]["kp"] == 600.0


@pytest.mark.parametrize("text, fragment", [
    ('controller = 5\n[params]\nkp = 1.0\n', "'controller' must be a non-empty string"),
    ('controller = ""\n[params]\nkp = 1.0\n', "'controller' must be a non-empty string"),
    ('controller = "pd\\u0000x"\n[params]\nkp = 1.0\n', "printable characters"),
    ('[params]\nkp = { a = 1 }\n', "params.kp is a table"),
    ('[params]\nkp = [[1.0], [2.0]]\n', "params.kp is a nested list"),
    ('[params]\nkp = 1979-05-27\n', "params.kp is date"),
    ('[params]\n"k p" = 1.0\n', "'k p' is not a parameter name"),
    ('tune = 3\n[params]\nkp = 1.0\n', "'tune' must be a table"),
    ('params = 3\n', "no [params] table"),
    ('[params]\nkp = 1.0\n[extra]\n', "unknown key 'extra'"),
])
def test_params_file_keys_are_type_checked(tmp_path, capsys, text, fragment):
    f = tmp_path / "p.toml"
    f.write_text(text)
    out = tmp_path / "out"
    refused(capsys, ["run", "--controller", "pd", "--params-file", str(f), "--scenario", "paper", "--out", str(out)],
            fragment, "params file")
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# Scenario values: every number bounded, the key named


@pytest.mark.parametrize("item, fragment", [
    ("disturbance.phase_deg=inf", "key 'disturbance.phase_deg': inf deg is not allowed; expected a number >= -360 and <= 360"),
    ("disturbance.phase_deg=nan", "key 'disturbance.phase_deg': nan deg"),
    ("limits.control_delay=1000000000000", "key 'limits.control_delay': 1000000000000 periods is not allowed; expected "
                                           "an integer >= 0 and <= 1000"),
    ("reference.frequency_hz=1e300", "key 'reference.frequency_hz': 1e+300 Hz is not allowed; expected a number > 0 "
                                     "and <= 100"),
    ("duration=1" + "0" * 400, "key 'duration'"),  # an integer too large for a float
    ("duration=1" + "0" * 5000, "--set duration"),  # beyond Python's 4300-digit limit for int()
    ("payload.schedule=[[1" + "0" * 400 + ", 1.0]]", "key 'payload.schedule': entry 0 has time inf"),
    ("seed=-1", "key 'seed': -1 is not allowed; expected an integer >= 0 and <= 9223372036854775807"),
    ('name="a\\u0007b"', "key 'name': holds the control character '\\x07'"),
    ("q0=[1e308, 0]", "key 'q0'"),
    ("plant.friction_scale=[1, 11]", "key 'plant.friction_scale': entry 1 = 11"),
])
def test_out_of_range_values_exit_2_naming_the_key(tmp_path, capsys, item, fragment):
    out = tmp_path / "o"
    refused(capsys, ["run", "--controller", "pd", "--scenario", "paper", "--set", item, "--out", str(out)], fragment)
    assert not out.exists()


def test_every_key_states_an_upper_bound():
    from tt3000.runner.config.scenario import SCHEMA

    for k in SCHEMA:
        if k.kind == "str" and not k.choices:
            assert k.max_len > 0, k.dotted
        elif k.kind != "str":
            assert k.low is not None and k.high is not None and k.high < float("inf"), k.dotted
            assert "<=" in k.allowed() or "in [" in k.allowed(), k.dotted


def test_the_readme_scenario_table_is_rendered_from_the_schema():
    from tt3000.runner.config.scenario import SCHEMA, markdown_table

    table = markdown_table()
    assert len(table.splitlines()) == 2 + len(SCHEMA)
    for k in SCHEMA:
        assert f"| `{k.dotted}` |" in table and k.allowed().replace("|", "\\|") in table
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Scenario format"):readme.index("## The model")]
    shown = "\n".join(ln for ln in section.splitlines() if ln.startswith("|")) + "\n"
    assert shown == table, "README.md's scenario table is not markdown_table(); paste the rendered table"


def test_a_huge_toml_file_and_tomllib_limits_are_input_errors(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_text("duration = 1" + "0" * 5000 + "\n")
    refused(capsys, ["run", "--controller", "pd", "--scenario", str(big), "--out", str(tmp_path / "o")],
            "not valid TOML", "4300")
    from tt3000.runner.config import files

    huge = tmp_path / "huge.toml"
    huge.write_text("# " + "x" * (files.MAX_TOML_BYTES + 10) + "\n")
    refused(capsys, ["run", "--controller", "pd", "--scenario", str(huge), "--out", str(tmp_path / "o")],
            "an input file holds at most 16,000,000 bytes")
    assert tree(tmp_path) == ["big.toml", "huge.toml"]


def test_a_directory_as_scenario_or_recording_is_reported_as_a_directory(tmp_path, capsys):
    d = tmp_path / "scen.toml"
    d.mkdir()
    for arg in (str(tmp_path), str(d)):
        refused(capsys, ["run", "--controller", "pd", "--scenario", arg, "--out", str(tmp_path / "o")], "is a directory")
        refused(capsys, ["sweep", "--controller", "pd", "--scenario", arg, "--out", str(tmp_path / "o")], "is a directory")
        refused(capsys, ["replay", arg, "--summary"], "is a directory")
    assert tree(tmp_path) == ["scen.toml"]


# ---------------------------------------------------------------------------------------------
# Did you mean


@pytest.mark.parametrize("argv, fragment", [
    (["--controller", "slotine-li", "--scenario", "paper"], "unknown controller 'slotine-li' (did you mean 'slotine_li'?)"),
    (["--controller", "pdd", "--scenario", "paper"], "(did you mean 'pd'?)"),
    (["--controller", "pd", "--scenario", "papr"], "did you mean 'paper'?"),
    (["--controller", "pd", "--scenario", "suite-nomnal"], "did you mean 'suite-nominal'"),
    (["--controller", "pd", "--scenario", "paper", "--set", "duraton=1"], "key 'duraton': unknown key in the top level "
                                                                          "(did you mean 'duration'?)"),
    (["--controller", "pd", "--scenario", "paper", "--set", "frequency_hz=2"], "'reference.frequency_hz' or "
                                                                              "'disturbance.frequency_hz'"),
    (["--controller", "pd", "--scenario", "paper", "--set", "refrence.kind=hold"], "(did you mean 'reference'?)"),
    (["--controller", "pd", "--scenario", "paper", "--set", "payload.shedule=[[0, 0]]"],
     "(did you mean 'payload.schedule'?)"),
    (["--controller", "pd", "--scenario", "paper", "--set", "reference={kind = 'hold'}"],
     "key 'reference' is a section, not a key; set one of its keys, e.g. --set reference.kind=..."),
    (["--controller", "pd", "--scenario", "paper", "--set", "pd.kp=1"], "unknown section 'pd'"),
])
def test_mistyped_names_get_close_matches(tmp_path, capsys, argv, fragment):
    refused(capsys, ["run", *argv, "--out", str(tmp_path / "o")], fragment)


def test_an_unknown_scenario_does_not_list_every_built_in(tmp_path, capsys):
    from tt3000.runner.config.scenario import builtin_names

    err = refused(capsys, ["run", "--controller", "pd", "--scenario", "xyzzy", "--out", str(tmp_path / "o")],
                  "scenario 'xyzzy': no built-in scenario of that name", "tt3000 list shows the")
    assert sum(name in err for name in builtin_names()) == 0
    err = refused(capsys, ["run", "--controller", "pd", "--scenario", "suite-nomnal", "--out", str(tmp_path / "o")])
    assert sum(f"'{name}'" in err for name in builtin_names()) <= 3


# ---------------------------------------------------------------------------------------------
# Sweep files: every key type-checked; a bad run setting writes nothing

SWEEP_HEAD = 'scenarios = ["suite-nominal"]\ncontrollers = ["pd"]\n[set]\nduration = 0.05\n'


@pytest.mark.parametrize("top, fragment", [
    ('backend = "foo"', "'backend': 'foo'; expected one of local, dask"),
    ('backend = "dsk"', "(did you mean 'dask'?)"),
    ('address = "tcp://127.0.0.1:8786"', "'address' is for the dask backend only"),
    ("name = 5", "'name' must be a string, got 5"),
    ('name = ""', "'name' must not be empty"),
    ('name = "a\\u0000b"', "'name' holds the control character"),
    ("description = ['x']", "'description' must be a string"),
    ('workers = "many"', "'workers': 'many'; expected an integer from 1 to 4096"),
    ("workers = 0", "'workers': 0"),
    ("seeds = 1000000000", "'seeds': 1000000000 replicates"),
    ("seeds = [1, 1]", "replicate labels repeat"),
    ("seeds = [-1]", "'seeds': got [-1]"),
    ("seeds = 1.5", "'seeds': got 1.5"),
    ("master_seed = -3", "'master_seed': -3"),
    ("master_seed = 1e3", "'master_seed': 1000.0"),
    ('record = "yes"', "'record' must be true or false"),
    ("seed_rule = 5", "'seed_rule': 5"),
    ('backends = "local"', "unknown key 'backends' (did you mean 'backend'?)"),
    ("scenarios = 3", "'scenarios' must be a list"),
])
def test_sweep_file_keys_are_type_checked_and_nothing_is_written(tmp_path, capsys, top, fragment):
    f = tmp_path / "s.toml"
    f.write_text(top + "\n" + SWEEP_HEAD if not top.startswith("scenarios") else top + '\ncontrollers = ["pd"]\n')
    out = tmp_path / "out"
    workers = [] if top.startswith("workers") else ["--workers", "1"]  # the flag wins over the file
    refused(capsys, ["sweep", str(f), "--out", str(out), *workers, "--quiet"], fragment, "s.toml")
    assert tree(tmp_path) == ["s.toml"]  # not out/, out/runs/, out/sweep.json


@pytest.mark.parametrize("entry, fragment", [
    ('spec = "pd"\nparms = {}', "controllers[0]: unknown key 'parms' (did you mean 'params'"),
    ('spec = 5', "'spec' must be a string"),
    ('label = "x"', "no 'spec'"),
    ('spec = "pd"\nlabel = 3', "'label' must be a string"),
    ('spec = "pd"\nlabel = "' + "x" * 101 + '"', "'label' has 101 characters; at most 100"),
    ('spec = "pd"\nparams = { kp = { a = 1 } }', "params.kp is a table"),
    ('spec = "pd"\nparam_grid = { kp = 5 }', "param_grid.kp: expected a non-empty list"),
    ('spec = "pd"\nparam_grid = { "k p" = [1] }', "'k p' is not a parameter name"),
    ('spec = "pd"\nparams_file = 7', "'params_file' must be a string"),
    ('spec = "pdd"', "(did you mean 'pd'?)"),
])
def test_sweep_controller_entries_are_type_checked(tmp_path, capsys, entry, fragment):
    f = tmp_path / "s.toml"
    f.write_text(f'scenarios = ["suite-nominal"]\n[set]\nduration = 0.05\n[[controllers]]\n{entry}\n')
    refused(capsys, ["sweep", str(f), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"], fragment)
    assert tree(tmp_path) == ["s.toml"]


def test_dask_missing_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name.split(".")[0] in ("dask", "distributed") else real(name, *a))
    out = tmp_path / "out"
    refused(capsys, ["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--backend", "dask", "--out",
                     str(out)], "--backend dask needs dask.distributed", "tt3000-bench[dask]")
    f = tmp_path / "s.toml"
    f.write_text('backend = "dask"\n' + SWEEP_HEAD)
    refused(capsys, ["sweep", str(f), "--out", str(out)], "'backend' = 'dask'", "not installed")
    refused(capsys, ["sweep", str(f), "--out", str(out), "--backend", "local", "--address", "tcp://h:1"],
            "--address is for the dask backend only")
    assert tree(tmp_path) == ["s.toml"]


def test_a_sweep_too_large_to_plan_is_refused(tmp_path, capsys):
    from tt3000.runner.config import suite

    refused(capsys, ["sweep", "--controller", "pd", "--scenario", "suite", "--seeds", "10000", "--out",
                     str(tmp_path / "o")], f"{len(suite.names()) * 10000:,} runs; at most 200,000")
    assert tree(tmp_path) == []


def test_a_sweep_writes_only_into_a_new_empty_or_sweep_directory(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep")
    args = ["--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=0.05", "--workers", "1", "--quiet"]
    refused(capsys, ["sweep", *args, "--out", str(mine)], "no sweep.json", "--force")
    assert tree(mine) == ["thesis.tex"]
    out = tmp_path / "sw"
    assert main(["sweep", *args, "--out", str(out)]) == 0
    assert main(["sweep", *args, "--out", str(out)]) == 0  # its own directory: resumes
    assert "skipped 1 finished" in capsys.readouterr().out
    assert main(["sweep", *args, "--out", str(mine), "--force"]) == 0  # asked to
    assert (mine / "thesis.tex").read_text() == "keep" and (mine / "index.csv").is_file()


# ---------------------------------------------------------------------------------------------
# Output directories: every command that writes refuses what it cannot write, before any work

TUNE = ["tune", "--controller", "pd", "--budget", "1", "--train", "suite-nominal", "--test", "suite-noise-low",
        "--set", "duration=0.05", "--objective", "rms_error_deg", "--workers", "1", "--quiet"]
SWEEP = ["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=0.05", "--workers", "1",
         "--quiet"]


@pytest.fixture(scope="module")
def small_index(tmp_path_factory):
    out = tmp_path_factory.mktemp("small")
    assert main([*SWEEP, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("argv", [
    ["run", "--controller", "pd", "--scenario", "paper", "--set", "duration=0.05"],
    SWEEP, TUNE, ["reproduce", "--workers", "1", "--no-progress"], ["leaderboard", "SMALL"],
])
@pytest.mark.parametrize("bad, fragment", [("/proc/tt3000-x", "cannot be"), ("/proc/tt3000-x/deeper", "cannot be"),
                                           ("FILE/sub", "is a file, not a directory")])
def test_every_command_refuses_an_unwritable_out(small_index, tmp_path, capsys, argv, bad, fragment):
    (tmp_path / "FILE").write_text("")
    bad = bad.replace("FILE", str(tmp_path / "FILE"))
    argv = [str(small_index) if a == "SMALL" else a for a in argv]
    before = tree(small_index)
    refused(capsys, [*argv, "--out", bad], "--out", fragment)
    assert tree(tmp_path) == ["FILE"] and tree(small_index) == before
    assert not Path("/proc/tt3000-x").exists()


def test_new_controller_refuses_an_unwritable_or_empty_dir(tmp_path, capsys):
    refused(capsys, ["new-controller", "my_ctl", "--dir", "/proc/tt3000-x"], "--dir", "cannot be", "nothing was written")
    refused(capsys, ["new-controller", "my_ctl", "--dir", ""], "--dir ''", "expected a directory path")
    (tmp_path / "f").write_text("")
    refused(capsys, ["new-controller", "my_ctl", "--dir", str(tmp_path / "f" / "pkg")], "--dir")
    assert tree(tmp_path) == ["f"]


def test_run_and_sweep_refuse_an_empty_out(tmp_path, capsys):
    refused(capsys, ["run", "--controller", "pd", "--scenario", "paper", "--out", ""], "--out ''", "expected a directory")
    refused(capsys, [*SWEEP, "--out", ""], "--out ''", "expected a directory")
    assert tree(tmp_path) == []


def test_tune_does_not_overwrite_an_earlier_tuning(tmp_path, capsys):
    out = tmp_path / "tuned"
    assert main([*TUNE, "--out", str(out)]) == 0
    before = {p: p.read_bytes() for p in out.iterdir()}
    refused(capsys, [*TUNE, "--out", str(out)], "from an earlier tuning would be overwritten", "pd.toml")
    assert {p: p.read_bytes() for p in out.iterdir()} == before
    one = tmp_path / "one.toml"
    assert main([*TUNE, "--out", str(one)]) == 0
    refused(capsys, [*TUNE, "--out", str(one)], "one.toml")
    refused(capsys, [*TUNE, "--out", str(out / "x.toml"), "--budget", "0"], "--budget 0")
    d = tmp_path / "dir.toml"
    d.mkdir()
    refused(capsys, [*TUNE, "--out", str(d)], "is a directory")
    refused(capsys, [*TUNE, "--seed=-1", "--out", str(tmp_path / "s")], "--seed -1: expected an integer from 0")
    assert not (tmp_path / "s").exists() and not (out / "x.toml").exists()


def test_reproduce_refuses_a_directory_that_holds_files(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("keep")
    refused(capsys, ["reproduce", "--workers", "1", "--no-progress", "--out", str(tmp_path)], "exists and holds files")
    assert tree(tmp_path) == ["mine.txt"]


def test_tune_refuses_an_empty_out(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    refused(capsys, [*TUNE, "--out", ""], "--out ''", "expected a directory")
    assert tree(tmp_path) == []


def test_leaderboard_refuses_an_empty_out(small_index, capsys):
    before = tree(small_index)
    refused(capsys, ["leaderboard", str(small_index), "--out", ""], "--out ''", "expected a directory")
    assert tree(small_index) == before


def test_reproduce_refuses_an_empty_out(tmp_path, capsys, monkeypatch):
    from tt3000.runner.studies import reproduce

    def must_not_run(*args, **kwargs):
        raise AssertionError("reproduce ran with --out ''")

    monkeypatch.setattr(reproduce, "run", must_not_run)
    monkeypatch.chdir(tmp_path)
    refused(capsys, ["reproduce", "--workers", "1", "--no-progress", "--out", ""], "--out ''", "expected a directory")
    assert tree(tmp_path) == []
