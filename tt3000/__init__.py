"""tt3000-bench: a MuJoCo benchmark for adaptive control of the SEIKO D-TRAN TT-3000 SCARA arm.

The public Python API (docs/api.md)::

    import tt3000
    result = tt3000.run("slotine_li", "paper", overrides={"duration": 5.0})
    result.status, result.metrics["t1"]["rms_error_deg"], result.timeseries["q_t1"]

The subpackages are the checkout's folders, linked into this one: ``tt3000.models`` (models/),
``tt3000.controllers`` (controllers/: the plug-in contract and the built-in controllers) and
``tt3000.runner`` (runner/: everything that touches MuJoCo, rerun and the file system).  Names are
imported on first use, so ``import tt3000`` stays light.

Gymnasium: ``tt3000/ArmTracking-v0`` (docs/gym.md) is registered with Gymnasium when both are
imported, in either order, without ``import tt3000`` importing Gymnasium (or numpy): at once if
gymnasium is imported already, else right after its first import (a one-shot import hook).
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

__version__ = "0.2.0"

_EXPORTS = {
    "run": "tt3000.runner.execute.api",
    "load_run": "tt3000.runner.results.run",
    "RunResult": "tt3000.runner.results.run",
    "load_scenario": "tt3000.runner.config.scenario",
    "Scenario": "tt3000.runner.config.scenario",
    "InputError": "tt3000.runner.config.errors",
    "ControllerBase": "tt3000.controllers.base",
    "Param": "tt3000.controllers.base",
    "ArmInfo": "tt3000.controllers.base",
    "JointState": "tt3000.controllers.base",
    "Reference": "tt3000.controllers.base",
    "ConfigError": "tt3000.controllers.base",
    "ControllerError": "tt3000.controllers.base",
    "API_VERSION": "tt3000.controllers.base",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tt3000' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


# -- Gymnasium registration ------------------------------------------------------------------------
# Gymnasium 1.4 loads no plug-in entry points: an environment exists once gymnasium.register() has
# run.  Importing gymnasium here would cost every `import tt3000` (and every command-line start)
# numpy and gymnasium, ~0.2 s against ~4 ms (docs/gym.md); so registration waits for gymnasium.
# The entry point is a string: the environment's module (MuJoCo) is imported only by gymnasium.make.

GYM_ENV_ID = "tt3000/ArmTracking-v0"
_GYM_ENTRY_POINT = "tt3000.runner.envs.arm_tracking:ArmTrackingEnv"


def _register_gym_env(gymnasium: Any) -> None:
    """Register tt3000/ArmTracking-v0 with this gymnasium module (once)."""
    register, registry = getattr(gymnasium, "register", None), getattr(gymnasium, "registry", None)
    if register is None or registry is None or GYM_ENV_ID in registry:
        return
    register(id=GYM_ENV_ID, entry_point=_GYM_ENTRY_POINT)


# Plain classes, not importlib.abc's: importing importlib.abc costs ~6 ms (it imports importlib.resources).


class _GymnasiumLoader:
    """Gymnasium's own loader, then the registration; puts the original loader back on the module."""

    def __init__(self, loader: Any) -> None:
        self.loader = loader

    def create_module(self, spec: Any) -> Any:
        return self.loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        module.__loader__ = self.loader
        if getattr(module, "__spec__", None) is not None:
            module.__spec__.loader = self.loader
        self.loader.exec_module(module)
        _register_gym_env(module)


class _RegisterOnGymnasiumImport:
    """A one-shot meta-path finder: when ``gymnasium`` is first imported, register after it loads."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != "gymnasium":
            return None
        _remove_hook()
        spec = None
        for finder in list(sys.meta_path):  # the real spec, from the other finders, as the import system asks them
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find is not None else None
            if spec is not None:
                break
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        spec.loader = _GymnasiumLoader(spec.loader)
        return spec


def _remove_hook() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _RegisterOnGymnasiumImport)]


if "gymnasium" in sys.modules:
    _register_gym_env(sys.modules["gymnasium"])
elif not any(type(f).__name__ == "_RegisterOnGymnasiumImport" for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterOnGymnasiumImport())
