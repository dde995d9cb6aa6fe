"""The ``tt3000`` command line (also ``python -m tt3000``): the parser, suggestions and the exit codes.

Exit codes: 0 ok, 1 a run diverged or failed, 2 bad input (a message naming the field, no
traceback, nothing written), 130 interrupted.  Each command lives in its own module here; the
library below never imports the command line.  docs/cli.md is the user's page.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

from tt3000.runner.config.errors import InputError

EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

#: The command's process settings, set by :func:`main` for its duration where the caller has not set them
#: (importing this module changes nothing).  MuJoCo probes OpenGL in a subprocess at import unless told
#: otherwise, and nothing here renders.  Runs are process-parallel and their linear algebra is 2 x 2: a BLAS
#: thread pool per process (numpy starts it at import, which main precedes) would only oversubscribe the cores.
COMMAND_ENV = {"MUJOCO_GL": "disable", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

_NUMBER = re.compile(r"^-\d+$|^-\d*\.\d+$|^-\d+(\.\d*)?[eE][-+]?\d+$")


def _did_you_mean(word: str, choices: Any) -> str:
    from tt3000.runner.config.suggest import did_you_mean

    return did_you_mean(word, [str(c) for c in choices])


class _Choice:
    """``type=`` of an argument with ``choices``: the value, or "invalid choice ...; did you mean ...?".

    argparse converts a value with ``type`` before it checks ``choices``, so this message is the one shown
    (as ``argument FLAG: ...``); ``choices`` stays on the argument for the help text and completion.
    """

    def __init__(self, choices: Any, convert: Any = None) -> None:
        self.choices = list(choices)
        self.convert = convert
        self.__name__ = getattr(convert, "__name__", "choice")  # argparse names a failed type in its message

    def __call__(self, text: str) -> Any:
        value = self.convert(text) if self.convert is not None else text
        if value not in self.choices:
            names = [str(c) for c in self.choices]
            raise argparse.ArgumentTypeError(
                f"invalid choice {text!r}{_did_you_mean(text, names)} (choose from {', '.join(names)})")
        return value


class _Parser(argparse.ArgumentParser):
    """argparse with ``tt3000: error: ...`` (exit 2) and "did you mean" for commands, choices and flags.

    Public argparse only: the parser records the flags and the command set it is given (``add_argument``,
    ``add_subparsers``), checks the command word before parsing, and gives each argument with ``choices`` a
    checking ``type``.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._flags: list[str] = []
        self._commands: Any = None  # the action add_subparsers returned
        self._tokens: list[str] = []
        super().__init__(*args, **kwargs)

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        if kwargs.get("choices") is not None and kwargs.get("action") in (None, "store", "append"):
            kwargs["type"] = _Choice(kwargs["choices"], kwargs.get("type"))
        action = super().add_argument(*args, **kwargs)
        self._flags += [a for a in args if isinstance(a, str) and a.startswith("-")]
        return action

    def add_subparsers(self, **kwargs: Any) -> Any:
        self._commands = super().add_subparsers(**kwargs)
        return self._commands

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        self._tokens = list(sys.argv[1:] if args is None else args)
        if self._commands is not None:
            self._check_command()
        ns, extras = super().parse_known_args(args, namespace)
        if extras and self._commands is None:
            # a subcommand's leftovers: report them here, where the flags they resemble are known
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns, extras

    def _check_command(self) -> None:
        """The first word that is not a flag is the command (this parser's own flags take no value)."""
        for tok in self._tokens:
            if tok == "--":
                return
            if tok.startswith("-") and tok != "-":
                if tok in ("-h", "--help"):
                    return  # help is printed whatever follows
                continue
            names = [str(c) for c in self._commands.choices]
            if tok not in names:
                hint = _did_you_mean(tok, names)
                self.print_usage(sys.stderr)
                raise InputError(f"unknown command {tok!r}" + (
                    hint or f"; the commands: {', '.join(names)} (tt3000 --help)"))
            return

    def _unknown_flags(self) -> list[str]:
        """The tokens given to this parser that look like flags it does not have."""
        longs = [o for o in self._flags if o.startswith("--")]
        out = []
        for tok in self._tokens:
            if tok == "--":
                break
            if not tok.startswith("-") or tok == "-" or _NUMBER.match(tok):
                if self._commands is not None:
                    break  # the command: what follows is its business
                continue
            name = tok.split("=", 1)[0]
            if name in self._flags:
                continue
            if self.allow_abbrev and name.startswith("--") and sum(o.startswith(name) for o in longs) == 1:
                continue
            out.append(name)
        return out

    def error(self, message: str) -> NoReturn:  # argparse's own errors: exit 2 with our prefix
        unknown = self._unknown_flags()
        if unknown:  # the likeliest cause of whatever argparse says (e.g. a required flag mistyped)
            command = self.prog  # "tt3000" or "tt3000 run"
            hint = _did_you_mean(unknown[0], [o for o in self._flags if o.startswith("--")])
            message = f"unrecognized argument {unknown[0]!r} for {command}" + (hint or f"; {command} --help lists the options")
        elif message.startswith("the following arguments are required: COMMAND"):
            message = "no command given; try tt3000 --help"
        else:  # a _Choice's message: "FLAG: invalid choice ..." (argparse prefixes "argument ")
            message = re.sub(r"^argument (\S+): invalid choice ", r"\1: invalid choice ", message)
        self.print_usage(sys.stderr)
        raise InputError(message)


class _Version(argparse.Action):
    """``--version``: tt3000-bench and the versions of the libraries its results depend on (no import of them)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, default: Any = argparse.SUPPRESS,
                 help: str | None = None) -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: Any, values: Any, option_string: Any = None) -> None:
        print(version_text())
        parser.exit()


@contextmanager
def command_env() -> Iterator[None]:
    """:data:`COMMAND_ENV` in ``os.environ`` where unset, for the duration of a command; put back after."""
    added = {k: v for k, v in COMMAND_ENV.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def version_text() -> str:
    """``tt3000-bench 0.2.0 (mujoco 4.1.0, rerun-sdk 0.46.1, Python 3.11.7)``, from the installed distributions'
    metadata (as every run's config.json records them); nothing is imported."""
    from importlib.metadata import PackageNotFoundError, version

    def v(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "not installed"

    py = ".".join(str(x) for x in sys.version_info[:3])
    return f"tt3000-bench {v('tt3000-bench')} (mujoco {v('mujoco')}, rerun-sdk {v('rerun-sdk')}, Python {py})"


def build_parser() -> argparse.ArgumentParser:
    from tt3000.runner.cli import (
        completion,
        leaderboard,
        list_,
        new_controller,
        replay,
        reproduce,
        run,
        sweep,
        tune,
    )

    p = _Parser(prog="tt3000", description="tt3000-bench: adaptive control of the SEIKO TT-3000 arm in MuJoCo",
                epilog="exit codes: 0 ok, 1 a run failed or diverged, 2 bad input, 130 interrupted; docs/cli.md\n"
                       "\n"
                       "examples:\n"
                       "  tt3000 reproduce                          # redo the study: report.md, reproduce.rrd\n"
                       "  tt3000 run --controller pd --scenario paper --out runs/pd\n"
                       "  tt3000 COMMAND --help                     # each command's options and examples",
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action=_Version, help="print the versions of tt3000-bench, mujoco and rerun-sdk")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for module in (run, list_, reproduce, replay, sweep, tune, leaderboard, new_controller, completion):
        module.register(sub)
    p.set_defaults(root_parser=p)  # for the commands that describe the command line itself (completion)
    return p


def _raise_terminated(signum: int, frame: Any) -> None:
    from tt3000.runner.config.errors import Terminated

    raise Terminated(signum)


def _signals() -> dict[int, Any]:
    """SIGTERM and SIGHUP end a command as Ctrl-C does (runs kept, nothing half-written); a signal that
    is ignored (nohup) stays ignored.  Returns the handlers replaced, to restore."""
    import signal
    import threading

    old: dict[int, Any] = {}
    if threading.current_thread() is not threading.main_thread():
        return old
    for sig in (signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(sig) == signal.SIG_DFL:
            old[sig] = signal.signal(sig, _raise_terminated)
    return old


class OutputLost(Exception):
    """Standard output cannot be written (a full disk, ``> /dev/full``)."""


class _GuardedStdout:
    """sys.stdout while a command runs: a write or flush that fails (full disk) raises OutputLost."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as exc:
            _to_devnull()
            raise OutputLost(f"cannot write the output: {exc.strerror or exc}") from None

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            _to_devnull()
            raise OutputLost(f"cannot write the output: {exc.strerror or exc}") from None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _to_devnull() -> None:
    """Point standard output at /dev/null (the text that could not be written is dropped there), so
    that Python's own flush at exit has nothing left to fail on."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.__stdout__.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


def _flush_stdout() -> None:
    """Flush standard output now; OutputLost (after pointing it at /dev/null, so that Python's own
    flush at exit has nothing left to fail on) when it cannot be written.  A closed pipe (``| head``)
    is BrokenPipeError, handled apart."""
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    with command_env():
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    import signal

    from tt3000.runner.config.errors import PluginExit, interruption, signal_of, unwatch_sigint, watch_sigint

    old = _signals()
    sigint = watch_sigint()
    stdout, sys.stdout = sys.stdout, _GuardedStdout(sys.stdout)
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)  # --help and --version exit here (SystemExit 0)
        except SystemExit:
            _flush_stdout()
            raise
        try:
            code = int(args.func(args))
        except SystemExit as exc:  # plug-in code in this process: a failed run, never the plug-in's exit code
            raise PluginExit(f"plug-in code called sys.exit({exc.code!r})") from None
        _flush_stdout()
        return code
    except OutputLost as exc:
        print(f"tt3000: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except InputError as exc:
        print(f"tt3000: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except PluginExit as exc:
        print(f"tt3000: error: {exc}; the run failed", file=sys.stderr)
        return EXIT_FAILED
    except BrokenPipeError:  # output piped into e.g. head
        sys.stderr.close()
        return EXIT_OK
    except OSError as exc:  # a full disk, a file-size limit, a read-only file system, a directory in the way
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"tt3000: error: cannot write {where}{exc.strerror or exc}; what finished before is kept (free space "
              "or choose another --out, then rerun)", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt as exc:
        how = interruption(exc)
        print("tt3000: interrupted" + ("" if how == "Ctrl-C" else f" ({how})"), file=sys.stderr)
        return 128 + signal_of(exc)
    finally:
        files = sys.modules.get("tt3000.runner.config.files")  # not imported: nothing was locked
        if files is not None:
            files.release_all_out_dirs()
        unwatch_sigint(sigint)
        sys.stdout = stdout
        for sig, handler in old.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    raise SystemExit(main())
