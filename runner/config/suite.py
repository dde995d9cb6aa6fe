"""The benchmark's scenario suite: its version, its members and their groups (the robustness criteria).

The suite is a fixed, versioned set of built-in scenario files ``runner/scenarios/suite-*.toml``.
Each member pins every scenario key (it does not rely on the schema's defaults) and carries
``suite_version`` = :data:`tt3000.runner.config.scenario.SUITE_VERSION`; every run's metrics record it.  Any
change to a member's content is a new suite version: results of different versions are not
comparable.  ``docs/suite.md`` documents each member (what it tests and why).

``suite-nominal`` is the baseline; every other member changes one factor of it (``suite-study``,
the study's full set-up, changes several at once; so does ``suite-unmodelled-realistic``, every
unmodelled effect at its plausible level).  Suite 2.0 keeps the 32 members of 1.0 unchanged (their
runs are bit-identical) and adds the group ``unmodelled``.  The groups are the robustness criteria of
``tt3000 leaderboard``, as the perturbation families of the double-pendulum robustness board.

Names that ``sweep`` and ``tune`` accept in a scenario list: a member name, any built-in scenario or
``.toml`` path, ``suite`` (every member) or ``suite:GROUP`` (the members of one group).
"""

from __future__ import annotations

from dataclasses import dataclass

from tt3000.runner.config.errors import SuiteError
from tt3000.runner.config.scenario import SUITE_VERSION, load_scenario


@dataclass(frozen=True)
class Member:
    """One suite member: the built-in scenario ``name`` and its group (robustness criterion)."""

    name: str
    group: str


#: Groups in presentation order, each with what it perturbs.
GROUPS: dict[str, str] = {
    "nominal": "the baseline: the study's references, no disturbance, no payload, nominal plant",
    "payload": "payload steps up to the 2 kg rating, and a load-position offset",
    "disturbance": "the study's 100 N m external disturbance, scaled, and at an incommensurate frequency",
    "friction": "plant friction +-25 % against the identified table",
    "mismatch": "the plant's inertial parameters +-30 %, one at a time, nominal knowledge unchanged",
    "noise": "Gaussian measurement noise on q and qd (seeded)",
    "delay": "control delay of a few periods",
    "rate": "control rates 250 Hz to 5 kHz",
    "saturation": "torque saturation near the friction torque budget",
    "reference": "faster and larger reference trajectories",
    "study": "the study's full set-up, all stressors at once",
    "unmodelled": "the plant's unmodelled effects (suite 2.0): encoder, velocity estimate, current loop, torque ripple, "
                  "Stribeck friction, joint elasticity and backlash, one at a time (plausible and harsh), and all at once",
}

MEMBERS: tuple[Member, ...] = (
    Member("suite-nominal", "nominal"),
    Member("suite-payload-500g", "payload"),
    Member("suite-payload-1kg", "payload"),
    Member("suite-payload-2kg", "payload"),
    Member("suite-payload-2kg-offset", "payload"),
    Member("suite-disturbance-50pct", "disturbance"),
    Member("suite-disturbance-100pct", "disturbance"),
    Member("suite-disturbance-150pct", "disturbance"),
    Member("suite-disturbance-incommensurate", "disturbance"),
    Member("suite-friction-minus25", "friction"),
    Member("suite-friction-plus25", "friction"),
    Member("suite-mismatch-link1-inertia-minus30", "mismatch"),
    Member("suite-mismatch-link1-inertia-plus30", "mismatch"),
    Member("suite-mismatch-link2-mass-minus30", "mismatch"),
    Member("suite-mismatch-link2-mass-plus30", "mismatch"),
    Member("suite-mismatch-link2-com-minus30", "mismatch"),
    Member("suite-mismatch-link2-com-plus30", "mismatch"),
    Member("suite-mismatch-armature-minus30", "mismatch"),
    Member("suite-mismatch-armature-plus30", "mismatch"),
    Member("suite-noise-low", "noise"),
    Member("suite-noise-high", "noise"),
    Member("suite-delay-2", "delay"),
    Member("suite-delay-5", "delay"),
    Member("suite-rate-250hz", "rate"),
    Member("suite-rate-500hz", "rate"),
    Member("suite-rate-2khz", "rate"),
    Member("suite-rate-5khz", "rate"),
    Member("suite-saturation-60nm", "saturation"),
    Member("suite-saturation-50nm", "saturation"),
    Member("suite-reference-fast", "reference"),
    Member("suite-reference-large", "reference"),
    Member("suite-study", "study"),
    Member("suite-unmodelled-encoder", "unmodelled"),
    Member("suite-unmodelled-encoder-harsh", "unmodelled"),
    Member("suite-unmodelled-velocity", "unmodelled"),
    Member("suite-unmodelled-velocity-harsh", "unmodelled"),
    Member("suite-unmodelled-current-loop", "unmodelled"),
    Member("suite-unmodelled-current-loop-harsh", "unmodelled"),
    Member("suite-unmodelled-ripple", "unmodelled"),
    Member("suite-unmodelled-ripple-harsh", "unmodelled"),
    Member("suite-unmodelled-stribeck", "unmodelled"),
    Member("suite-unmodelled-stribeck-harsh", "unmodelled"),
    Member("suite-unmodelled-elasticity", "unmodelled"),
    Member("suite-unmodelled-elasticity-harsh", "unmodelled"),
    Member("suite-unmodelled-backlash", "unmodelled"),
    Member("suite-unmodelled-backlash-harsh", "unmodelled"),
    Member("suite-unmodelled-realistic", "unmodelled"),
)


def version() -> str:
    """The suite version every member carries and every result records."""
    return SUITE_VERSION


def names() -> list[str]:
    """Every member's scenario name, in suite order."""
    return [m.name for m in MEMBERS]


def group_of(name: str) -> str | None:
    """The group of a member, or None for a scenario outside the suite."""
    for m in MEMBERS:
        if m.name == name:
            return m.group
    return None


def groups() -> dict[str, list[str]]:
    """Group -> its members, in presentation order."""
    out: dict[str, list[str]] = {g: [] for g in GROUPS}
    for m in MEMBERS:
        out[m.group].append(m.name)
    return out


def expand(selectors: list[str]) -> list[str]:
    """Scenario selectors to scenario names/paths: ``suite`` and ``suite:GROUP`` expand, others pass.

    Order is kept and duplicates are dropped (first occurrence wins).
    """
    out: list[str] = []
    for sel in selectors:
        if sel == "suite":
            items = names()
        elif sel.startswith("suite:"):
            g = sel.split(":", 1)[1]
            if g not in GROUPS:
                from tt3000.runner.config.suggest import close_matches, hint

                raise SuiteError(f"scenario selector {sel[:100]!r}: no suite group '{g[:60]}'"
                                 f"{hint(f'suite:{h}' for h in close_matches(g, GROUPS))}; groups: {', '.join(GROUPS)}")
            items = groups()[g]
        else:
            items = [sel]
        for it in items:
            if it not in out:
                out.append(it)
    return out


def descriptions() -> dict[str, str]:
    """Member -> the description in its scenario file."""
    return {m.name: load_scenario(m.name).description for m in MEMBERS}


def markdown() -> str:
    """The suite as Markdown tables, one per group (the body of docs/suite.md)."""
    desc = descriptions()
    lines = []
    for g, members in groups().items():
        lines += [f"### {g}: {GROUPS[g]}", "", "| member | what it tests and why |", "|---|---|"]
        lines += [f"| `{n}` | {desc[n]} |" for n in members]
        lines.append("")
    return "\n".join(lines)
