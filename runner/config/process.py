"""Process lifetime helpers shared by the worker pool and the web viewer's server (no other imports)."""

from __future__ import annotations

import os
import signal
import sys


def die_with_parent(parent: int) -> None:
    """End this process when ``parent`` ends, even by SIGKILL (Linux's PR_SET_PDEATHSIG); exits at once if
    the parent is already gone.  Call it in the child, first thing."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)
