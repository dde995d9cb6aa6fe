"""Suite 2.0: the 1.0 members unchanged, the group 'unmodelled' one effect per member, the realistic member."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tt3000.runner.config import suite
from tt3000.runner.config.scenario import SCHEMA, defaults, load_scenario

NEW_SECTIONS = ("sensing", "drive", "friction", "elasticity")
#: The keys each effect may set (its physics step aside).
EFFECT_KEYS = {
    "encoder": {"sensing.encoder_cpr", "sensing.encoder_side", "drive.gear_ratio"},
    "velocity": {"sensing.encoder_cpr", "sensing.encoder_side", "drive.gear_ratio", "sensing.velocity",
                 "sensing.velocity_filter_hz"},
    "current-loop": {"drive.current_bandwidth_hz"},
    "ripple": {"drive.ripple_fraction", "drive.ripple_nm", "drive.ripple_per_rev", "drive.gear_ratio"},
    "stribeck": {"friction.static_ratio", "friction.stribeck_velocity"},
    "elasticity": {"elasticity.stiffness", "elasticity.damping", "elasticity.rotor_inertia", "sensing.encoder_side"},
    "backlash": {"elasticity.stiffness", "elasticity.damping", "elasticity.rotor_inertia", "sensing.encoder_side",
                 "elasticity.backlash"},
}


def flat(name: str) -> dict:
    d = {}
    for src in (defaults(), load_scenario(name).data):
        for k, v in src.items():
            if isinstance(v, dict):
                d.update({f"{k}.{s}": w for s, w in v.items()})
            else:
                d[k] = v
    return d


def changed(name: str) -> dict:
    nominal = flat("suite-nominal")
    return {k: v for k, v in flat(name).items() if v != nominal[k] and k not in ("name", "description")}


def test_the_1_0_members_use_none_of_the_new_keys():
    """Every member of suite 1.0 keeps every new key at its (off) default: its runs are those of 1.0."""
    new = [k.dotted for k in SCHEMA if k.section in NEW_SECTIONS]
    assert new and all(k.omit_default for k in SCHEMA if k.section in NEW_SECTIONS)
    old = [n for n in suite.names() if suite.group_of(n) != "unmodelled"]
    assert len(old) == 32
    for n in old + ["paper"]:
        assert not set(load_scenario(n).data) & set(NEW_SECTIONS), n


def test_the_unmodelled_group_has_a_plausible_and_a_harsh_member_per_effect_and_the_realistic_one():
    members = suite.groups()["unmodelled"]
    expected = {f"suite-unmodelled-{e}{h}" for e in EFFECT_KEYS for h in ("", "-harsh")} | {"suite-unmodelled-realistic"}
    assert set(members) == expected
    for e, keys in EFFECT_KEYS.items():
        for name in (f"suite-unmodelled-{e}", f"suite-unmodelled-{e}-harsh"):
            diff = changed(name)
            assert diff, name
            assert set(diff) - {"sim_dt"} <= keys, (name, sorted(set(diff) - keys))


def test_harsh_is_harsher():
    def get(name, key):
        return flat(f"suite-unmodelled-{name}")[key]

    q = lambda n: 2 * math.pi / (get(n, "sensing.encoder_cpr") * (get(n, "drive.gear_ratio") if get(n, "sensing.encoder_side") == "motor" else 1))  # noqa: E731
    assert q("encoder-harsh") > 10 * q("encoder")
    assert get("velocity-harsh", "sensing.velocity_filter_hz") < get("velocity", "sensing.velocity_filter_hz")
    assert get("current-loop-harsh", "drive.current_bandwidth_hz") < get("current-loop", "drive.current_bandwidth_hz")
    assert get("ripple-harsh", "drive.ripple_fraction") > get("ripple", "drive.ripple_fraction")
    assert min(get("stribeck-harsh", "friction.static_ratio")) > max(get("stribeck", "friction.static_ratio"))
    assert max(get("elasticity-harsh", "elasticity.stiffness")) < min(get("elasticity", "elasticity.stiffness"))
    assert min(get("backlash-harsh", "elasticity.backlash")) > max(get("backlash", "elasticity.backlash"))


def test_realistic_combines_the_plausible_members():
    """suite-unmodelled-realistic sets exactly what the plausible members set, at their values."""
    merged: dict = {}
    for e in EFFECT_KEYS:
        for k, v in changed(f"suite-unmodelled-{e}").items():
            if k != "sim_dt":
                assert merged.get(k, v) == v, (e, k)
                merged[k] = v
    real = changed("suite-unmodelled-realistic")
    assert real.pop("sim_dt") == min(load_scenario(f"suite-unmodelled-{e}").sim_dt for e in EFFECT_KEYS)
    assert real == merged


@pytest.mark.parametrize("name, controllers", [
    ("suite-unmodelled-velocity-harsh", ("slotine_li", "iafc")),
    ("suite-unmodelled-current-loop-harsh", ("slotine_li", "iafc")),
    ("suite-unmodelled-realistic", ("pd",)),
    ("suite-unmodelled-elasticity-harsh", ("pd",)),
])
def test_a_member_runs_with_the_protocols_gains(name, controllers):
    """The protocol's gains (runner/gains) hold these members for 0.5 s.  (On the elastic members the adaptive
    controllers diverge within 0.3 s with default and protocol gains alike; docs/plant.md.)"""
    from tt3000.runner.config.params import load_params_file
    from tt3000.runner.execute.experiment import execute, prepare

    sc = load_scenario(name, {"duration": 0.5})
    gains = Path(__file__).resolve().parents[1] / "runner" / "gains"
    for c in controllers:
        _result, m = execute(prepare(c, load_params_file(gains / f"{c}.toml", c), sc), None)
        assert m["status"] == "ok", (c, m["message"])
        assert m["suite_version"] == "2.0"
