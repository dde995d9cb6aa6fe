"""The limits on a plug-in's calls: CPU time per call, a wall-clock hang limit, and the watchdog that applies them.

A limit that a loaded machine can trip would make results depend on the machine, so the per-call
limits count the CPU time of the thread that runs the plug-in (a plug-in waiting for a core uses
none); only a call that uses no CPU at all for a long time (it sleeps, or blocks) meets the
wall-clock hang limit, set far above anything a working plug-in needs.  The rules, their numbers
and how a run ended by a limit is marked: docs/limits.md.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, fields, replace
from typing import Any

from tt3000.runner.config.errors import InputError

#: metrics.json's ``ended_by`` of a run that a limit of the runner ended (docs/limits.md lists the others).
ENDED_BY_LIMIT = "limit"

#: Environment variable that overrides limits, e.g. ``TT3000_LIMITS="hang_s=60,load_cpu_s=30"``.
ENV = "TT3000_LIMITS"


@dataclass(frozen=True)
class Limits:
    """The limits of one run; see docs/limits.md.

    update_cpu_periods, update_cpu_min_s: CPU seconds one update may use (with its telemetry and the
    conversion of what both return): this many control periods, and at least update_cpu_min_s.
    load_cpu_s: CPU seconds for the calls that import and load: the controller's module import and
    constructor with its ``configure`` (together), ``reset``, and the first update.
    hang_s: wall-clock seconds any one call may take, whatever CPU it uses (a call that sleeps or blocks).
    """

    update_cpu_periods: float = 1000.0
    update_cpu_min_s: float = 1.0
    load_cpu_s: float = 120.0
    hang_s: float = 900.0

    def update_cpu(self, control_dt: float) -> float:
        """CPU seconds one update may use at this control period."""
        return max(self.update_cpu_min_s, self.update_cpu_periods * float(control_dt))

    @classmethod
    def from_env(cls, environ: Any = None) -> Limits:
        """The defaults, with the overrides of $TT3000_LIMITS (``key=seconds`` pairs, comma-separated).

        A malformed value raises InputError (exit 2) naming the variable, the key and the accepted keys.
        """
        text = (os.environ if environ is None else environ).get(ENV, "").strip()
        if not text:
            return cls()
        names = [f.name for f in fields(cls)]
        values: dict[str, float] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, value = part.partition("=")
            key = key.strip()
            if not sep or key not in names:
                raise InputError(f"${ENV}: {part!r} is not KEY=SECONDS with KEY one of {', '.join(names)}")
            try:
                v = float(value)
            except ValueError:
                v = float("nan")
            if not v > 0 or v == float("inf"):
                raise InputError(f"${ENV}: {key} = {value.strip()!r} must be a positive number of seconds")
            values[key] = v
        return replace(cls(), **values)


#: How often (wall-clock seconds) the watchdog looks at the running call, at most.
TICK_S = 0.25


class Stopped(BaseException):
    """Raised by the watchdog inside a call that exceeded a limit (the loop turns it into a Stop).

    A BaseException, as KeyboardInterrupt is: a plug-in's ``except Exception`` does not swallow it.
    """

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class Watchdog:
    """Stops a plug-in call that exceeds its CPU limit or the hang limit: a periodic SIGALRM, main thread only.

    ``call`` describes the call running now and is written by the caller around each call (cheap:
    list items): [perf_counter() at its start (0.0: none runs), its simulated time, its CPU limit (s),
    its name].  At each tick (every TICK_S of wall time, or less for a small limit) the handler reads
    the main thread's CPU clock: the first tick that sees a call takes it as that call's baseline,
    so a call is stopped once it has used its limit of CPU since then (at most one tick's CPU more
    than the limit in all).  The handler raises Stopped between bytecodes of the main thread, inside
    the plug-in's code (a call stuck in C code is stopped when it returns to Python).  Python runs
    signal handlers in the main thread only, so off it (or where another timer is running) the
    watchdog stays off (``active`` False) and the caller checks the CPU time when a call returns.
    """

    def __init__(self, limits: Limits, describe: Any) -> None:
        self.limits = limits
        self.describe = describe  # describe(call, kind, used) -> the message
        self.call: list[Any] = [0.0, 0.0, limits.load_cpu_s, "configure"]
        self.active = False
        self.tripped = ""  # the message of the last stop (a plug-in may catch it and return all the same)
        self._seen = 0.0
        self._cpu0 = 0.0
        self._previous: Any = None

    def check(self) -> None:
        """Raise Stopped if the running call exceeded a limit (what the handler does at each tick)."""
        call = self.call
        t0 = call[0]
        if not t0:
            self._seen = 0.0
            return
        cpu = time.thread_time()
        if t0 != self._seen:
            self._seen, self._cpu0 = t0, cpu
        used = cpu - self._cpu0
        if used > call[2]:
            self.tripped = self.describe(call, "cpu", used)
            raise Stopped(self.tripped)
        wall = time.perf_counter() - t0
        if wall > self.limits.hang_s:
            self.tripped = self.describe(call, "hang", wall)
            raise Stopped(self.tripped)

    def _handler(self, signum: int, frame: Any) -> None:
        self.check()

    def start(self, smallest_limit: float) -> None:
        import signal
        import threading

        if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
            return
        if signal.getitimer(signal.ITIMER_REAL)[0] > 0:  # somebody else's timer: leave it alone
            return
        self._previous = signal.signal(signal.SIGALRM, self._handler)
        interval = max(0.01, min(TICK_S, smallest_limit / 4))
        signal.setitimer(signal.ITIMER_REAL, interval, interval)
        self.active = True

    def stop(self) -> None:
        if not self.active:
            return
        import signal

        signal.setitimer(signal.ITIMER_REAL, 0.0, 0.0)
        signal.signal(signal.SIGALRM, self._previous if self._previous is not None else signal.SIG_DFL)
        self.active = False

    def __enter__(self) -> Watchdog:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def bounded(what: str, fn: Any, *args: Any, limits: Limits | None = None, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` under the load limits (CPU load_cpu_s, wall hang_s), in this process.

    For the plug-in code a command runs in its own process before any worker exists (a sweep's
    check that each controller constructs).  Raises Stopped with a message naming ``what`` when a
    limit is exceeded; off the main thread it runs unbounded.
    """
    limits = limits or Limits.from_env()

    def describe(call: list[Any], kind: str, used: float) -> str:
        if kind == "cpu":
            return f"{what} used over {call[2]:g} s of CPU time (the load limit; docs/limits.md)"
        return f"{what} did not return within {limits.hang_s:g} s (the hang limit; docs/limits.md)"

    dog = Watchdog(limits, describe)
    dog.call[:] = [time.perf_counter(), 0.0, limits.load_cpu_s, what]
    with dog:
        dog.start(min(limits.load_cpu_s, limits.hang_s))
        try:
            return fn(*args, **kwargs)
        finally:
            dog.call[0] = 0.0
