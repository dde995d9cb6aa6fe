"""tt3000-bench: a MuJoCo benchmark for adaptive control of the SEIKO D-TRAN TT-3000 SCARA arm.

The public Python API (docs/api.md)::

    import tt3000
    result = tt3000.run("slotine_li", "paper", overrides={"duration": 5.0})
    result.status, result.metrics["t1"]["rms_error_deg"], result.timeseries["q_t1"]

The subpackages are the checkout's folders, linked into this one: ``tt3000.models`` (models/),
``tt3000.controllers`` (controllers/: the plug-in contract and the built-in controllers) and
``tt3000.runner`` (runner/: everything that touches MuJoCo, rerun and the file system).  Names are
imported on first use, so ``import tt3000`` stays light.

Gymnasium: ``tt3000/ArmTracking-v0`` (docs/gym.md) is registered by ``import tt3000`` when gymnasium
is imported already (``import tt3000`` never imports it), so ``gymnasium.make("tt3000:tt3000/ArmTracking-v0")``
works in any process; ``import tt3000.runner.envs`` registers it too.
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
# Gymnasium 1.4 loads no plug-in entry points: an environment exists once gymnasium.register() has run
# (docs/gym.md).  `import tt3000` never imports gymnasium itself (it would cost every command-line
# start ~0.2 s); when gymnasium is imported already, it registers: that is what makes the id
# "tt3000:tt3000/ArmTracking-v0" resolve in any process, a fresh vector-env child included
# (gymnasium.make imports the module before the colon).  `import tt3000.runner.envs` registers too.

if "gymnasium" in sys.modules:
    import tt3000.runner.envs  # noqa: E402, F401 - registers tt3000/ArmTracking-v0 (imports gymnasium, not MuJoCo)
