"""The verdict rules on hand-made metrics: margins, splits, counterexamples, unfinished runs."""

from __future__ import annotations

import math

from tt3000.runner.studies import verdicts as V


def metrics(status="ok", **per_joint):
    """A metrics.json with the given per-joint metrics (value or (t1, t2))."""
    m = {"status": status, "t1": {}, "t2": {}}
    for k, v in per_joint.items():
        a, b = v if isinstance(v, tuple) else (v, v)
        m["t1"][k], m["t2"][k] = a, b
    return m


def test_significant_needs_the_margin_on_both_joints():
    key = "rms_error_deg_last_period"
    for iafc, expected in (((0.8, 0.8), "holds"), ((0.8, 0.81), "does not hold"), ((0.5, 1.2), "does not hold"),
                           ((0.98, 1.0), "does not hold")):  # a tie is not a significant reduction
        runs = {"iafc__paper": metrics(**{key: iafc}), "slotine_li__paper": metrics(**{key: 1.0})}
        assert V.criterion(runs, key, "paper", significant=True).result == expected, iafc


def test_the_tie_band_makes_a_small_difference_neither_a_win_nor_a_loss():
    """5 % of the larger value: 53.1 against 53.7 N m (1.1 %) is a tie, 0.94 against 1.0 a win, 1.06 a loss."""
    key = "rms_torque_after_transient"
    cases = [((53.1, 53.1), 53.7, "tie"), ((0.94, 0.94), 1.0, "holds"), ((0.94, 1.06), 1.0, "does not hold"),
             ((0.94, 0.96), 1.0, "tie"), ((0.951, 0.951), 1.0, "tie"), ((0.949, 0.949), 1.0, "holds"),
             ((1.0, 1.0), 1.0, "tie"), ((0.0, 0.0), 0.0, "tie")]
    for iafc, sl, expected in cases:
        runs = {"iafc__paper": metrics(**{key: iafc}), "slotine_li__paper": metrics(**{key: sl})}
        assert V.criterion(runs, key, "paper").result == expected, (iafc, sl)
    assert V.outcome(1.0, 1.0 / 0.95) == "tie" and V.outcome(1.0, 1.0 / 0.95 + 1e-9) == "win"
    assert V.outcome(math.inf, math.inf) == "tie" and V.outcome(math.inf, 3.0) == "loss"


def test_claims_combine_their_criteria():
    assert V.combine(["holds", "does not hold"]) == "mixed"
    assert V.combine(["holds"]) == "holds" and V.combine(["does not hold"]) == "does not hold"
    assert V.combine(["does not hold", "does not hold"]) == "does not hold"
    assert V.combine(["tie", "tie"]) == "tie" and V.combine(["tie", "holds"]) == "mixed"
    assert V.combine(["holds", "not measured"]) == "not measured"


def test_settling_never_counts_as_infinitely_slow_and_unfinished_runs_are_not_measured():
    for key in ("settling_time_s", "startup_settling_time_s"):
        runs = {"iafc__paper": metrics(**{key: None}), "slotine_li__paper": metrics(**{key: 0.9})}
        c = V.criterion(runs, key, "paper")
        assert c.iafc == [math.inf, math.inf] and c.result == "does not hold"
        runs["iafc__paper"] = metrics(status="diverged", **{key: None})
        assert V.criterion(runs, key, "paper").result == "not measured"
    # a switch that never settles is "inf" in metrics.json; no switch at all (null) is not measured
    key = "switch_settling_time_max_s"
    runs = {"iafc__paper": metrics(**{key: "inf"}), "slotine_li__paper": metrics(**{key: 0.4})}
    assert V.criterion(runs, key, "paper").result == "does not hold"
    runs["iafc__paper"] = metrics(**{key: None})
    assert V.criterion(runs, key, "paper").result == "not measured"


def test_one_counterexample_refutes_the_universal_claim_and_is_listed():
    key = "rms_error_deg_last_period"
    runs = {f"iafc__{s}": metrics(**{key: 0.1 * (i + 1)}) for i, s in enumerate(("a", "b", "c"))}
    runs.update({f"slotine_li__{s}": metrics(**{key: 0.2 * (i + 1)}) for i, s in enumerate(("a", "b", "c"))})
    assert V.theorem_1(runs, ["a", "b", "c"]).verdict == "holds"
    runs["iafc__b"] = metrics(**{key: (0.2, 0.45)})  # worse on T2 beyond the band
    claim = V.theorem_1(runs, ["a", "b", "c"])
    assert claim.verdict == "does not hold" and claim.counterexamples == ["b T2: IAFC 0.45 > Slotine-Li 0.4 deg"]
    runs["iafc__b"] = metrics(**{key: (0.2, 0.41)})  # within the band on T2: a tie, not a counterexample
    claim = V.theorem_1(runs, ["a", "b", "c"])
    assert claim.verdict == "tie" and claim.ties == ["b T2: IAFC 0.41, Slotine-Li 0.4 deg"] and not claim.counterexamples
    runs["iafc__b"] = metrics(status="diverged")  # IAFC alone failed: a counterexample on both joints
    assert len(V.theorem_1(runs, ["a", "b", "c"]).counterexamples) == 2
    runs["slotine_li__b"] = metrics(status="diverged")  # both failed: not counted, not measured
    assert V.theorem_1(runs, ["a", "b", "c"]).verdict == "not measured"


def test_duplicate_pairs_count_once():
    """Scenario d repeats c's evidence (every metric of both controllers equal): counted once, listed."""
    key = "rms_error_deg_last_period"
    runs = {"iafc__c": metrics(**{key: (0.3, 0.1)}), "slotine_li__c": metrics(**{key: 0.2}),
            "iafc__d": metrics(**{key: (0.3, 0.1)}), "slotine_li__d": metrics(**{key: 0.2}),
            "iafc__e": metrics(**{key: (0.35, 0.5)}), "slotine_li__e": metrics(**{key: 0.2})}
    claim = V.theorem_1(runs, ["c", "d", "e"])
    assert claim.pairs == 4 and claim.duplicates == ["d T1 = c T1", "d T2 = c T2"]
    assert claim.counterexamples == ["c T1: IAFC 0.3 > Slotine-Li 0.2 deg", "e T1: IAFC 0.35 > Slotine-Li 0.2 deg",
                                     "e T2: IAFC 0.5 > Slotine-Li 0.2 deg"]
    # one metric differs: no longer a duplicate
    runs["slotine_li__d"]["t1"]["rms_torque"] = 1.0
    claim = V.theorem_1(runs, ["c", "d", "e"])
    assert claim.pairs == 5 and claim.duplicates == ["d T2 = c T2"]


def test_a_run_ended_by_a_wall_clock_limit_is_never_evidence():
    key = "rms_error_deg_last_period"
    limited = [metrics(status="failed", **{key: 0.1}) for _ in range(3)]
    limited[0]["message"] = "run stopped: wall-clock limit of 600 s reached"
    limited[1]["message"] = "the watchdog ended the run"
    limited[2]["ended_by"] = "limit"  # docs/limits.md
    for m in limited:
        assert V.ended_by_limit(m)
        runs = {"iafc__a": m, "slotine_li__a": metrics(**{key: 0.2})}
        claim = V.theorem_1(runs, ["a"])
        assert claim.verdict == "not measured" and not claim.counterexamples  # not IAFC's failure
    ok_marked = metrics(**{key: 0.1})
    ok_marked["ended_by"] = "limit"
    assert V.value(ok_marked, "t1", key) is None  # even marked ok, a limit's run is no evidence
    # the run's own end, its divergence and its controller's own failure are evidence; so is a failure whose
    # ended_by says it was not a limit, whatever its message says
    for natural in ({"ended_by": None}, {"status": "failed", "message": "ValueError: x"},
                    {"status": "diverged", "ended_by": "divergence"},
                    {"status": "failed", "message": "update raised", "ended_by": "controller"},
                    {"status": "failed", "message": "the plug-in's own timeout fired", "ended_by": "controller"}):
        assert not V.ended_by_limit({**metrics(), **natural}), natural


def test_better_tracking_at_more_than_twice_the_energy_says_so():
    runs = {"iafc__paper": metrics(rms_error_deg_transient=1.0, startup_settling_time_s=0.5,
                                   control_energy_transient=(110.0, 15.0)),
            "slotine_li__paper": metrics(rms_error_deg_transient=2.0, startup_settling_time_s=0.9,
                                         control_energy_transient=10.0)}
    claim = V.claims(runs, variants=["paper"], payload_members=())[0]
    assert claim.key == "transient" and claim.verdict == "holds"
    assert claim.note == "at 11.0x (T1) Slotine-Li's control energy in the first second"
    assert claim.verdict_line == "holds (at 11.0x (T1) Slotine-Li's control energy in the first second)"
    assert claim.energy == [[110.0, 10.0], [15.0, 10.0]]  # reported beside the error whatever the ratio
    runs["iafc__paper"]["t1"]["control_energy_transient"] = 19.0
    assert V.claims(runs, variants=["paper"], payload_members=())[0].note == ""


def test_numbers_are_printed_to_meaningful_precision():
    assert [V.fmt(v) for v in (1544.21, 57.3, 4.471, 0.2536, 0.01562, 0.0, None, math.inf)] == \
        ["1544", "57.3", "4.47", "0.254", "0.0156", "0", "n/a", "never"]
