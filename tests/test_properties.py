"""Property-based tests of every file reader: arbitrary input gives a valid object or an InputError, never another exception.

The readers: scenarios (``from_dict``, ``load_scenario``, and ``--set`` through ``parse_overrides``),
sweep files (``spec_from_file`` + ``build_spec``), params files (``read_params_file``,
``load_params_file``) and sweep indexes (``read_index`` + the leaderboard's ``build`` and
``write``).  Inputs are arbitrary TOML or CSV, biased towards the real keys and columns so that
the checks behind the first one are reached too.  Derandomised (the same examples on every run)
and bounded, so that the file runs in a few seconds.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tt3000.runner.config.assign import parse_overrides
from tt3000.runner.config.errors import InputError
from tt3000.runner.config.files import FORMULA_START, NUMBER_TEXT, csv_cell
from tt3000.runner.config.params import load_params_file, read_params_file
from tt3000.runner.config.scenario import SCHEMA, SECTIONS, Scenario, from_dict, load_scenario
from tt3000.runner.studies.index import read_index
from tt3000.runner.studies.leaderboard import build, write
from tt3000.runner.studies.sweep import SweepFlags, SweepSpec, build_spec, spec_from_file

SETTINGS = settings(max_examples=100, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.filter_too_much])
FEW = settings(SETTINGS, max_examples=60)


# ---------------------------------------------------------------------------------------------
# TOML values and documents


def toml_text(v) -> str:
    """A Python value as TOML (inline tables for dicts), written independently of the project's writer."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_text(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k, ensure_ascii=False)} = {toml_text(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_document(d: dict) -> str:
    return "".join(f"{json.dumps(k, ensure_ascii=False)} = {toml_text(v)}\n" for k, v in d.items())


numbers = st.one_of(
    st.integers(min_value=-(2**64), max_value=2**64),
    st.integers(min_value=-(10**400), max_value=10**400),  # beyond a float
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2.0, max_value=2.0),
    st.sampled_from([0, 1, -1, 0.0, 1e-5, 1e-6, 0.001, 0.0005, 2**63 - 1, 2**63, 1e300, -1e-300, 5e-324]),
)
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=30),
                    st.sampled_from(["RK4", "Euler", "cosine", "hold", "", "suite", "suite:payload", "pd"]),
                    st.dates(), st.times())
toml_values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                            st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                           max_leaves=12)
#: Values close to what a key takes (a number, a pair of numbers, a schedule), so that later checks run.
near_valid = st.one_of(
    numbers, st.lists(numbers, min_size=1, max_size=3), st.lists(st.lists(numbers, min_size=2, max_size=2),
                                                                  min_size=1, max_size=4),
    st.sampled_from(["RK4", "implicit", "cosine", "hold", "x"]),
)
key_values = st.one_of(near_valid, toml_values)


def in_range(k):
    """Values a key accepts (mostly), from its declared range: what reaches the cross-key checks."""
    lo = -1e6 if k.low is None else k.low
    hi = 1e6 if k.high is None else k.high
    if k.choices:
        return st.sampled_from(k.choices)
    if k.kind == "str":
        return st.text(max_size=min(k.max_len, 30))
    if k.kind == "int":
        return st.integers(int(lo), int(min(hi, 2**63 - 1)))
    one = st.floats(lo, hi, allow_nan=False)
    if k.kind == "float":
        return one
    if k.kind == "vector":
        return st.one_of(one, st.lists(one, min_size=2, max_size=2))
    if k.kind == "vec3":
        return st.lists(one, min_size=3, max_size=3)
    times = st.lists(st.floats(0.0, 20.0), min_size=1, max_size=4, unique=True).map(sorted)
    return st.tuples(times, st.lists(st.floats(lo, hi), min_size=4, max_size=4)).map(
        lambda tm: [[t, m] for t, m in zip(tm[0], tm[1])])


def any_value(k):
    """Mostly in range (so that several keys together still validate), else anything."""
    return st.integers(0, 4).flatmap(lambda i: key_values if i == 0 else in_range(k))


@st.composite
def scenario_dicts(draw):
    """A partial scenario: real keys (and some unknown ones), values mostly in range, else arbitrary."""
    out: dict = {}
    for k in draw(st.lists(st.sampled_from(SCHEMA), max_size=6, unique_by=lambda k: k.dotted)):
        v = draw(any_value(k))
        if k.section:
            out.setdefault(k.section, {})[k.name] = v
        else:
            out[k.name] = v
    if draw(st.integers(0, 5)) == 0:
        out[draw(st.one_of(st.sampled_from([*SECTIONS, "duraton", "payload"]), st.text(max_size=10)))] = draw(toml_values)
    return out


def assert_valid_scenario(sc: Scenario) -> None:
    """A scenario that validates re-validates from its own data to the same data (and every number is finite or +inf)."""
    assert isinstance(sc, Scenario)
    again = from_dict(sc.data)
    assert again.data == sc.data
    assert 0 < sc.duration <= 3600 and sc.n_control >= 1 and sc.steps_per_control >= 1
    for v in (sc.duration, sc.sim_dt, sc.control_dt, sc.max_velocity, *sc.q0, *sc.qd0, *sc.limits.torque):
        assert not math.isnan(v)


# ---------------------------------------------------------------------------------------------
# Scenarios


@SETTINGS
@given(raw=scenario_dicts())
def test_from_dict_gives_a_scenario_or_an_input_error(raw):
    try:
        sc = from_dict(raw)
    except InputError as exc:
        assert str(exc).startswith(("key '", "a scenario")), exc
        return
    assert_valid_scenario(sc)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("properties")


@SETTINGS
@given(raw=scenario_dicts(), garbage=st.one_of(st.none(), st.text(max_size=60), st.binary(max_size=60)))
def test_load_scenario_reads_any_file_into_a_scenario_or_an_input_error(scratch, raw, garbage):
    path = scratch / "scenario.toml"
    if garbage is None:
        path.write_text(toml_document(raw), encoding="utf-8")
    elif isinstance(garbage, str):
        path.write_text(toml_document(raw) + garbage, encoding="utf-8")
    else:
        path.write_bytes(garbage)
    try:
        sc = load_scenario(str(path))
    except InputError as exc:
        assert "scenario" in str(exc)
        return
    assert_valid_scenario(sc)


#: Text that once escaped the readers (tomllib's 4300-digit limit, deep nesting, NUL, huge exponents).
nasty_texts = st.sampled_from(["1" + "0" * 5000, "-" + "9" * 4301, "[" * 3000 + "]" * 3000, "{a = " * 500 + "1" + "}" * 500,
                               '"\u0000"', "1e99999", "0x" + "f" * 5000, "nan", "-inf", "+inf", '"\uD800"', "''",
                               "[[0, 0], [1e400, 1]]", "[1, [2, [3]]]", "1979-05-27T07:32:00Z", "{}", "[]", "=", ""])


@SETTINGS
@given(data=st.data(), raw_text=st.one_of(st.none(), st.none(), st.text(max_size=40), nasty_texts))
def test_set_takes_any_value_for_every_key(data, raw_text):
    """--set KEY=VALUE with any TOML value (huge, tiny, negative, non-finite, wrong type, nested) or any text."""
    key = data.draw(st.sampled_from(SCHEMA))
    value = data.draw(any_value(key))
    text = toml_text(value) if raw_text is None else raw_text
    try:
        overrides = parse_overrides([f"{key.dotted}={text}"])
        sc = load_scenario("paper", overrides)
    except InputError as exc:
        assert key.dotted in str(exc) or "--set" in str(exc), exc
        return
    assert_valid_scenario(sc)
    assert sc.get(key.dotted) is not None


@FEW
@given(item=st.text(max_size=40))
def test_set_takes_any_item(item):
    try:
        load_scenario("paper", parse_overrides([item]))
    except InputError:
        pass


# ---------------------------------------------------------------------------------------------
# Sweep files

SWEEP_KEYS = ["name", "description", "controllers", "scenarios", "seeds", "master_seed", "seed_rule", "set",
              "set_grid", "record", "workers", "backend", "address"]
controller_items = st.one_of(
    st.sampled_from(["pd", "pdd", "computed_torque", "x.py:C", "mod:Cls"]),
    st.fixed_dictionaries({"spec": st.one_of(st.sampled_from(["pd", "iafc"]), scalars)},
                          optional={"label": st.one_of(st.text(max_size=12), scalars),
                                    "params": st.one_of(st.dictionaries(st.sampled_from(["kp", "kd", "k p"]), key_values,
                                                                        max_size=2), scalars),
                                    "param_grid": st.one_of(st.dictionaries(st.sampled_from(["kp", "kd"]),
                                                                            st.lists(numbers, max_size=3), max_size=2),
                                                            scalars),
                                    "params_file": st.one_of(st.text(max_size=10), scalars),
                                    "parms": scalars}),
    toml_values,
)
sweep_values = {
    "name": st.one_of(st.text(max_size=20), scalars), "description": st.one_of(st.text(max_size=20), scalars),
    "controllers": st.one_of(st.lists(controller_items, max_size=3), scalars),
    "scenarios": st.one_of(st.lists(st.sampled_from(["suite-nominal", "paper", "suite:payload", "suite:nope", "suite",
                                                     "x.toml", "nope"]), max_size=3), toml_values),
    "seeds": st.one_of(st.integers(-5, 20_000), st.integers(1, 5), st.lists(st.integers(-2, 2**64), max_size=4), scalars),
    "master_seed": st.one_of(numbers, scalars), "seed_rule": st.one_of(st.sampled_from(["derived", "literal"]), scalars),
    "set": st.one_of(st.dictionaries(st.sampled_from(["duration", "seed", "duraton"]), key_values, max_size=2), scalars),
    "set_grid": st.one_of(st.dictionaries(st.sampled_from(["duration", "limits.control_delay"]),
                                          st.one_of(st.lists(numbers, max_size=3), scalars), max_size=2), scalars),
    "record": st.one_of(st.booleans(), scalars), "workers": st.one_of(st.integers(-2, 10_000), scalars),
    "backend": st.one_of(st.sampled_from(["local", "dask", "foo"]), scalars),
    "address": st.one_of(st.text(max_size=12), scalars),
}


sweep_good = {
    "name": st.text(min_size=1, max_size=20).filter(str.isprintable), "description": st.text(max_size=20),
    "controllers": st.lists(st.sampled_from(["pd", "computed_torque", {"spec": "pd", "label": "p2"}]), min_size=1,
                            max_size=2, unique_by=str),
    "scenarios": st.lists(st.sampled_from(["suite-nominal", "paper", "suite:payload", "suite"]), min_size=1, max_size=2),
    "seeds": st.one_of(st.integers(1, 5), st.lists(st.integers(0, 2**63 - 1), min_size=1, max_size=3, unique=True)),
    "master_seed": st.integers(0, 2**63 - 1), "seed_rule": st.sampled_from(["derived", "literal"]),
    "set": st.fixed_dictionaries({"duration": st.floats(0.01, 10.0)}),
    "set_grid": st.fixed_dictionaries({"limits.control_delay": st.lists(st.integers(0, 3), min_size=1, max_size=3)}),
    "record": st.booleans(), "workers": st.integers(1, 8), "backend": st.just("local"),
    "address": st.just("tcp://127.0.0.1:8786"),
}


@st.composite
def sweep_dicts(draw):
    """Mostly a working sweep (controllers and scenarios) with a few keys drawn at random on top."""
    out = {"controllers": ["pd"], "scenarios": ["suite-nominal"]} if draw(st.booleans()) else {}
    keys = draw(st.lists(st.sampled_from(SWEEP_KEYS), max_size=4, unique=True))
    out.update({k: draw(st.integers(0, 2).flatmap(lambda i, k=k: sweep_values[k] if i == 0 else sweep_good[k]))
                for k in keys})
    if draw(st.integers(0, 9)) == 0:
        out[draw(st.text(max_size=8))] = draw(toml_values)
    return out


@SETTINGS
@given(raw=sweep_dicts(), seeds=st.one_of(st.none(), st.none(), st.text(max_size=8)),
       controllers=st.one_of(st.none(), st.none(), st.lists(st.text(max_size=10), max_size=2)))
def test_sweep_files_give_a_spec_or_an_input_error(scratch, raw, seeds, controllers):
    path = scratch / "sweep.toml"
    path.write_text(toml_document(raw), encoding="utf-8")
    try:
        table, base = spec_from_file(path)
        spec = build_spec(table, base, SweepFlags(seeds=seeds, controller=controllers))
    except InputError:
        return
    assert isinstance(spec, SweepSpec) and spec.controllers and spec.scenarios and spec.seeds
    assert all(isinstance(s, int) and s >= 0 for s in spec.seeds) and isinstance(spec.name, str)
    assert spec.backend in ("local", "dask") and spec.n_runs() <= 200_000


# ---------------------------------------------------------------------------------------------
# Params files


params_good = st.fixed_dictionaries(
    {"params": st.dictionaries(st.sampled_from(["kp", "kd", "gamma", "friction_ff"]),
                               st.one_of(numbers, st.booleans(), st.lists(numbers, max_size=2)), max_size=3)},
    optional={"controller": st.sampled_from(["pd", "x.py:C", "/abs/evil.py:C", "this:X", "./a/../x.py:C",
                                             "tt3000.controllers.pd:PD"]),
              "tune": st.dictionaries(st.sampled_from(["method", "budget"]), scalars, max_size=2)})
params_any = st.dictionaries(st.sampled_from(["controller", "params", "tune", "extra"]),
                             st.one_of(st.dictionaries(st.one_of(st.sampled_from(["kp", "kd"]), st.text(max_size=6)),
                                                       key_values, max_size=3),
                                       st.sampled_from(["pd", "x.py:C", "this:X"]), toml_values), max_size=3)


@SETTINGS
@given(raw=st.one_of(params_good, params_good, params_any),
       controller=st.sampled_from([None, "pd", "tt3000.controllers.pd:PD", "x.py:C", "iafc"]))
def test_params_files_give_params_or_an_input_error(scratch, raw, controller):
    path = scratch / "params.toml"
    path.write_text(toml_document(raw), encoding="utf-8")
    try:
        ctrl, params = read_params_file(path)
        loaded = load_params_file(path, controller)
    except InputError as exc:
        assert "params file" in str(exc)
        return
    assert ctrl is None or isinstance(ctrl, str)
    assert json.dumps(loaded, default=str) == json.dumps(params, default=str)  # (NaN != NaN, so as text)
    assert all(k.isidentifier() for k in params)


# ---------------------------------------------------------------------------------------------
# Sweep indexes and the leaderboard

COLUMNS = ["run_id", "entry", "case", "controller", "group", "suite_version", "replicate", "seed", "status", "message",
           "t_end", "t1.rms_error_deg_after_transient", "t2.rms_error_deg_after_transient", "t1.rms_torque",
           "t2.rms_torque", "t1.recovery_time_s", "t1.recovery_time_s_max", "t2.recovery_time_s_max"]
cell_values = st.one_of(
    st.sampled_from(["0", "1", "2", "ok", "ok", "diverged", "failed", "bogus", "", "inf", "-inf", "nan", "-1.5", "1e309",
                     "=HYPERLINK(\"x\")", "'quoted", "@a", "pd", "payload", "other", "[0.1,null]"]),
    numbers.map(lambda v: repr(v) if isinstance(v, float) else str(v)),
    st.text(max_size=12),
)


def good_cell(col: str):
    """A cell as tt3000 sweep writes it for a column (user text may start like a formula)."""
    if col in ("replicate", "seed"):
        return st.integers(0, 3).map(str)
    if col == "status":
        return st.sampled_from(["ok", "ok", "ok", "diverged", "failed"])
    if col in ("entry", "case"):
        return st.sampled_from(["pd", "=HYPERLINK(\"x\")", "b", "c1", "@c2", "-x"]).map(csv_cell)
    if col.endswith("recovery_time_s"):
        return st.sampled_from(["", "[0.1,null]"])
    if col.startswith(("t1.", "t2.")) or col == "t_end":
        return st.one_of(st.sampled_from(["", "inf", "nan", "-inf", "0.0"]),
                         st.floats(0.0, 1e6).map(repr), st.floats(allow_nan=False).map(repr))
    return st.one_of(st.text(max_size=10), st.sampled_from(["'q", "+1", "payload", ""])).map(csv_cell)


@st.composite
def index_texts(draw):
    header = draw(st.one_of(st.just(COLUMNS), st.just(COLUMNS), st.permutations(COLUMNS),
                            st.lists(st.sampled_from(COLUMNS), min_size=1, max_size=8, unique=True)))
    rows = []
    for _ in range(draw(st.integers(0, 6))):
        row = [draw(good_cell(c)) for c in header]
        if draw(st.integers(0, 6)) == 0:  # one bad cell
            row[draw(st.integers(0, len(row) - 1))] = draw(cell_values)
        if draw(st.integers(0, 15)) == 0:  # a row cut in the middle
            row = row[: draw(st.integers(0, len(row)))]
        rows.append(row)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    text = buf.getvalue()
    if draw(st.integers(0, 10)) == 0:
        text = text[: draw(st.integers(0, len(text)))]
    return text


#: Indexes the property run found (the leaderboard's statistics overflowed or warned on them).
FOUND_OVERFLOW = "run_id,entry,case,controller,group,suite_version,replicate,seed,status,message,t_end,t1.rms_error_deg_after_transient,t2.rms_error_deg_after_transient,t1.rms_torque,t2.rms_torque,t1.recovery_time_s,t1.recovery_time_s_max,t2.recovery_time_s_max\n" + ",'@c2,b,,,,0,0,ok,,,,,,0.0,,,\n,'@c2,b,,,,0,0,ok,,,,,,2.6815615859885194e+154,,,\n"
FOUND_INF_MINUS_INF = "run_id,entry,case,controller,group,suite_version,replicate,seed,status,message,t_end,t1.rms_error_deg_after_transient,t2.rms_error_deg_after_transient,t1.rms_torque,t2.rms_torque,t1.recovery_time_s,t1.recovery_time_s_max,t2.recovery_time_s_max\n" + ",pd,pd,,,,0,0,ok,,,,,,,,,inf\n,pd,pd,,,,0,0,ok,,,,,,,,,-inf\n"


@FEW
@given(text=index_texts(), garbage=st.one_of(st.none(), st.none(), st.none(), st.binary(max_size=40)))
@example(text=FOUND_OVERFLOW, garbage=None)
@example(text=FOUND_INF_MINUS_INF, garbage=None)
def test_indexes_give_a_leaderboard_or_an_input_error(scratch, text, garbage):
    d = scratch / "sweep"
    d.mkdir(exist_ok=True)
    (d / "index.csv").write_bytes(garbage if garbage is not None else text.encode("utf-8"))
    try:
        rows = read_index(d)
        board = build(rows)
    except InputError as exc:
        assert "index" in str(exc) or "--" in str(exc), exc
        return
    paths = write(board, scratch / "board", "index")
    for p in paths:
        if p.suffix != ".csv":
            continue
        with open(p, encoding="utf-8", newline="") as f:
            for row in csv.reader(f):
                for cell in row:
                    assert not cell.startswith(FORMULA_START) or NUMBER_TEXT.fullmatch(cell), (p.name, cell)
