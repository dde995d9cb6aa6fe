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
