"""Shared fixtures.  Nothing here (or in any test) spawns a rerun viewer."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "disable")


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory, monkeypatch):
    """rerun's CLI keeps analytics state in HOME; MuJoCo writes MUJOCO_LOG.TXT in the cwd."""
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
    monkeypatch.chdir(home)


class ConstantTorque:
    """A controller that applies a fixed torque, for plant tests."""

    name = "constant"

    def __init__(self, tau):
        self.tau = np.asarray(tau, dtype=float)

    def configure(self, arm):
        self.arm = arm

    def reset(self, t, state):
        pass

    def update(self, t, dt, state, ref):
        return self.tau.copy()

    def telemetry(self):
        return {}


@pytest.fixture
def constant_torque():
    return ConstantTorque


@pytest.fixture(autouse=True)
def _fail_on_mujoco_warning():
    """menagerie's lesson: every MuJoCo warning fails the test that caused it.

    simulate() installs its own hook while it runs (a warning there is a divergence, reported in
    the result) and restores this one afterwards; direct mj_step/mj_forward calls land here.
    """
    import mujoco

    seen: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda text: seen.append(str(text).strip()))
    try:
        yield seen
    finally:
        mujoco.set_mju_user_warning(previous)
    assert not seen, f"MuJoCo warned during this test: {seen}"
