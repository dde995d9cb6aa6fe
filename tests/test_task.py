"""The run task: one frozen, checked dataclass that every study builds and every executor runs."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.execute.task import Task


def test_a_task_of_a_scenario_carries_its_data_source_and_name():
    sc = load_scenario("paper", {"duration": 0.5})
    t = Task.of("run-1", "pd", {"kp": 800.0}, sc, record=True)
    assert (t.scenario, t.scenario_source, t.scenario_name) == (sc.data, sc.source, "paper")
    assert t.record and not t.csv and not t.keep_result and t.identity is None and t.study == {}
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.run_id = "other"  # type: ignore[misc]
    assert pickle.loads(pickle.dumps(t)) == t  # what a worker receives


@pytest.mark.parametrize("field, value, message", [
    ("run_id", "", "Task.run_id: expected a non-empty directory name, got ''"),
    ("run_id", "a/b", "Task.run_id: expected a non-empty directory name, got 'a/b'"),
    ("run_id", "..", "Task.run_id: expected a non-empty directory name, got '..'"),
    ("run_id", 3, "Task.run_id: expected a non-empty directory name, got 3"),
    ("controller", "", "Task.controller: expected a controller name or spec, got ''"),
    ("scenario_name", None, "Task.scenario_name: expected a string, got NoneType"),
    ("params", [("kp", 1.0)], "Task.params: expected a dict, got list"),
    ("identity", "x", "Task.identity: expected a dict or None, got str"),
    ("record", 1, "Task.record: expected true or false, got 1"),
    ("study", None, "Task.study: expected a dict, got NoneType"),
])
def test_a_bad_field_is_named_when_the_task_is_built(field, value, message):
    good = {"run_id": "r", "controller": "pd", "params": {}, "scenario": {}, "scenario_source": "s",
            "scenario_name": "n"}
    with pytest.raises(ValueError) as e:
        Task(**{**good, field: value})
    assert str(e.value) == message
