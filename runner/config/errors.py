"""The one error hierarchy for bad input.

Everything a user can get wrong (a scenario key, a controller name or parameter, a sweep, params or
index file, a flag, an output directory) raises an :class:`InputError`: the command line prints its
message as ``tt3000: error: ...`` and exits with 2, having written nothing.  The message names the
field and says what is allowed.  A controller's own ``ConfigError`` (tt3000.controllers.base) is
turned into an InputError naming the controller where the runner meets it.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from the user (exit code 2): the message names the field and the fix."""


class ScenarioError(InputError):
    """A scenario file or override is invalid."""


class RegistryError(InputError):
    """A controller cannot be found, loaded or constructed."""


class SuiteError(InputError):
    """A suite selector (``suite:GROUP``) names no group."""


class FileFormatError(InputError):
    """An input file (sweep, params, index, recording) is missing, unreadable or malformed."""


class OutputError(InputError):
    """An output directory cannot be created or written, or holds results that must not be overwritten."""


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP ended the command: handled as Ctrl-C is (what finished is kept, nothing is left
    half-written), with exit code 128 + the signal's number."""

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def signal_of(exc: BaseException | None) -> int:
    """The number of the signal behind an interruption: SIGINT (2) for a Ctrl-C's KeyboardInterrupt."""
    return int(getattr(exc, "signum", 2))


def interruption(exc: BaseException | None) -> str:
    """``Ctrl-C`` or the signal's name (``SIGTERM``), for messages."""
    import signal

    n = signal_of(exc)
    return "Ctrl-C" if n == signal.SIGINT else signal.Signals(n).name


class PluginExit(Exception):
    """Plug-in code called sys.exit() or raised KeyboardInterrupt itself (not a Ctrl-C) in this process:
    its run failed (exit code 1), the command does not exit with the plug-in's code."""


_SIGINT = {"ours": False, "seen": False}


def _sigint(signum: int, frame: object) -> None:
    _SIGINT["seen"] = True
    raise KeyboardInterrupt


def watch_sigint() -> object:
    """Install a SIGINT handler that remembers a real Ctrl-C (the command line does, in its main thread,
    where Python's default handler is installed); returns the handler it replaced, or None."""
    import signal

    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return None
    _SIGINT.update(ours=True, seen=False)
    return signal.signal(signal.SIGINT, _sigint)


def unwatch_sigint(previous: object) -> None:
    import signal

    if previous is not None:
        signal.signal(signal.SIGINT, previous)  # type: ignore[arg-type]
    _SIGINT.update(ours=False, seen=False)


def is_real_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is a real Ctrl-C or signal (True), or one a plug-in raised itself."""
    import signal

    if isinstance(exc, Terminated):
        return True
    if _SIGINT["ours"]:
        return bool(_SIGINT["seen"])
    try:
        return signal.getsignal(signal.SIGINT) != signal.SIG_IGN  # a worker ignores SIGINT: never a Ctrl-C
    except ValueError:
        return True


def plugin_exit(exc: BaseException, who: str) -> PluginExit:
    """The PluginExit for a plug-in's SystemExit or own KeyboardInterrupt, naming ``who`` (re-raises a real Ctrl-C)."""
    if isinstance(exc, KeyboardInterrupt):
        if is_real_interrupt(exc):
            raise exc
        return PluginExit(f"{who} raised KeyboardInterrupt itself (not a Ctrl-C)")
    code = getattr(exc, "code", None)
    return PluginExit(f"{who} called sys.exit({code!r})")


def safe_str(exc: BaseException) -> str:
    """``str(exc)``, or a stand-in when the exception's own ``__str__`` raises (plug-in code)."""
    try:
        return str(exc)
    except Exception:  # noqa: BLE001
        return f"<{type(exc).__name__} whose message cannot be printed: its __str__ raised>"
