"""The scenario suite: every member loads, is versioned, pins every key, changes one factor, runs; docs in sync."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from tt3000.runner.config import suite
from tt3000.runner.config.scenario import SCHEMA, SUITE_VERSION, builtin_dir, builtin_names, defaults, load_scenario
from tt3000.runner.execute.experiment import execute, prepare
from tt3000.runner.sim.plant import Plant

ROOT = Path(__file__).resolve().parents[1]

# What each group may change relative to suite-nominal (dotted keys), besides name and description.
GROUP_KEYS = {
    "payload": {"payload.schedule", "payload.offset"},
    "disturbance": {"disturbance.amplitude", "disturbance.frequency_hz"},
    "friction": {"plant.friction_scale"},
    "mismatch": {"plant.link1_inertia_scale", "plant.link2_mass_scale", "plant.link2_com_scale", "plant.armature_scale"},
    "noise": {"noise.q_std", "noise.qd_std"},
    "delay": {"limits.control_delay"},
    "rate": {"control_dt", "sim_dt"},
    "saturation": {"limits.torque"},
    "reference": {"reference.frequency_hz", "reference.amplitude_deg"},
    "study": {"disturbance.amplitude", "payload.schedule"},
    # one effect each (with the physics step that resolves it); suite-unmodelled-realistic combines them
    "unmodelled": {k.dotted for k in SCHEMA if k.section in ("sensing", "drive", "friction", "elasticity")} | {"sim_dt"},
}


def flat(data: dict) -> dict:
    out = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update({f"{k}.{s}": w for s, w in v.items()})
        else:
            out[k] = v
    return out


def raw(name: str) -> dict:
    return tomllib.loads((builtin_dir() / f"{name}.toml").read_text(encoding="utf-8"))


def test_members_are_builtins_versioned_and_complete():
    names = suite.names()
    assert len(names) == len(set(names)) >= 25
    files = {n for n in builtin_names() if n.startswith("suite-")}
    assert files == set(names), "every suite-*.toml is a member and every member has a file"
    schema_keys = set(flat(defaults()))
    for n in names:
        sc = load_scenario(n)
        assert sc.data["name"] == n
        assert sc.data["suite_version"] == SUITE_VERSION == suite.version()
        assert len(sc.data["description"]) > 40, f"{n}: describe what it tests and why"
        assert suite.group_of(n) in suite.GROUPS
        assert set(flat(raw(n))) == schema_keys, f"{n} must pin every scenario key"
        assert sc.data["duration"] == 10.0


def full(name: str) -> dict:
    """Every key of a scenario, the ones left out of its data at their default too."""
    d = flat(defaults())
    d.update(flat(load_scenario(name).data))
    return d


def test_each_member_changes_one_factor_of_nominal():
    nominal = full("suite-nominal")
    assert nominal["disturbance.amplitude"] == [0.0, 0.0] and nominal["payload.schedule"] == [[0.0, 0.0]]
    for n in suite.names():
        g = suite.group_of(n)
        if g == "nominal":
            continue
        diff = {k for k, v in full(n).items() if v != nominal[k]} - {"name", "description"}
        assert diff, f"{n} equals suite-nominal"
        assert diff <= GROUP_KEYS[g], f"{n} ({g}) changes {sorted(diff - GROUP_KEYS[g])}"
        if g == "mismatch":
            assert len(diff) == 1, f"{n}: one inertial parameter at a time"


def test_member_facts_against_the_issue():
    rating = Plant(load_scenario("suite-nominal")).arm_info().payload_rating
    assert rating == 2.0
    masses = {m for n in suite.groups()["payload"] for _, m in load_scenario(n).data["payload"]["schedule"]}
    assert max(masses) == rating and len(masses - {0.0}) >= 3
    assert any(load_scenario(n).data["payload"]["offset"] != [0.0, 0.0, 0.0] for n in suite.groups()["payload"])
    rates = sorted(round(1.0 / load_scenario(n).control_dt) for n in suite.groups()["rate"])
    assert rates[0] == 250 and rates[-1] == 5000
    for n in suite.names():
        sc = load_scenario(n)
        ratio = sc.control_dt / sc.sim_dt
        assert abs(ratio - round(ratio)) < 1e-9
    fr = sorted(load_scenario(n).data["plant"]["friction_scale"][0] for n in suite.groups()["friction"])
    assert fr == [0.75, 1.25]
    amps = sorted(load_scenario(n).data["disturbance"]["amplitude"][0] for n in suite.groups()["disturbance"])
    assert 100.0 in amps and min(amps) < 100.0 < max(amps)
    assert all(1 <= load_scenario(n).data["limits"]["control_delay"] <= 5 for n in suite.groups()["delay"])
    assert all(all(math.isfinite(v) for v in load_scenario(n).data["limits"]["torque"]) for n in suite.groups()["saturation"])


def test_study_member_is_the_paper_scenario():
    a, b = load_scenario("suite-study").data, load_scenario("paper").data
    for k in ("name", "description"):
        a.pop(k), b.pop(k)
    assert a == b, "paper.toml changed: update suite-study and bump SUITE_VERSION"


def test_every_member_runs_briefly_with_pd():
    for n in suite.names():
        sc = load_scenario(n, {"duration": 0.3})
        _result, m = execute(prepare("pd", {}, sc), None)
        assert m["status"] in ("ok", "diverged"), f"{n}: {m['message']}"
        assert m["suite_version"] == SUITE_VERSION and m["scenario"] == n
        assert m["rows"] > 0


def test_expand_selectors():
    assert suite.expand(["suite"]) == suite.names()
    assert suite.expand(["suite:noise", "suite-noise-low", "paper"]) == ["suite-noise-low", "suite-noise-high", "paper"]
    with pytest.raises(suite.SuiteError, match="no suite group 'nois'"):
        suite.expand(["suite:nois"])


def test_docs_list_every_member_with_its_description():
    doc = (ROOT / "docs" / "suite.md").read_text(encoding="utf-8")
    assert f"version {SUITE_VERSION}" in doc
    for n, d in suite.descriptions().items():
        assert f"`{n}`" in doc and d in doc, f"docs/suite.md is out of date for {n}: regenerate its tables"


def test_a_mistyped_suite_group_gets_close_matches_and_the_list():
    from tt3000.runner.config.errors import SuiteError

    with pytest.raises(SuiteError, match=r"no suite group 'payloads' \(did you mean 'suite:payload'\?\); groups: nominal"):
        suite.expand(["suite:payloads"])
    with pytest.raises(SuiteError, match="no suite group 'xyz'; groups: nominal, payload"):
        suite.expand(["suite:xyz"])
