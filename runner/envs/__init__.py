"""envs layer: the Gymnasium environment ``tt3000/ArmTracking-v0`` and the controller-as-policy adapter.

``arm_tracking`` (imports gymnasium and MuJoCo) holds :class:`ArmTrackingEnv`, the plant, scenario
and loop of ``tt3000 run``; ``bridge`` (neither) holds :class:`ControllerPolicy`, any controller
plug-in as a policy.  The other direction, a policy as a controller, is ``tt3000.controllers.policy``
and ``tt3000.controllers.mlp_policy`` (numpy only).  Importing this package registers the
environment with Gymnasium (it imports gymnasium, not MuJoCo), as ``gymnasium.make("tt3000:...")``
and ``import tt3000`` after gymnasium do.  Uses sim, results and config; nothing below imports it.
docs/gym.md documents both directions.
"""

from __future__ import annotations

import importlib
from typing import Any

ENV_ID = "tt3000/ArmTracking-v0"
#: The id that resolves in any process, whatever was imported before (a fresh vector-env child
#: included): Gymnasium imports this package first, which registers.  The short form
#: "tt3000:tt3000/ArmTracking-v0" works where gymnasium was imported before tt3000 (a fresh process).
ENV_ID_ANYWHERE = "tt3000.runner.envs:" + ENV_ID
ENTRY_POINT = "tt3000.runner.envs.arm_tracking:ArmTrackingEnv"
#: Registered episode limit (gymnasium's TimeLimit): `paper`'s 10 s at one step per control period.
MAX_EPISODE_STEPS = 10_000

_EXPORTS = {"ArmTrackingEnv": "tt3000.runner.envs.arm_tracking", "ControllerPolicy": "tt3000.runner.envs.bridge"}

__all__ = ["ENTRY_POINT", "ENV_ID", "ENV_ID_ANYWHERE", "MAX_EPISODE_STEPS", "register", *_EXPORTS]


def register() -> None:
    """Register tt3000/ArmTracking-v0 with Gymnasium (once; the entry point is a string, nothing heavy is imported)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tt3000.runner.envs' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


register()
