"""Files in and out: TOML input files, output directories, atomic writes, JSON values.

Light on purpose (no simulator imports): every layer and the command line use it.

CSV files a spreadsheet may open hold user text (labels, scenario names, messages): every cell
goes through :func:`csv_cell` (the OWASP rule against formula injection, reversible with
:func:`csv_value`).

Non-finite numbers in JSON have one rule, :func:`jsonable`: NaN (a value that does not exist, such
as the steady-state error of a run that diverged) becomes ``null``; +-inf (a value that is really
infinite, such as "no torque limit") becomes the string ``"inf"`` or ``"-inf"``.
"""

from __future__ import annotations

import atexit
import csv
import io
import json
import math
import os
import re
import tomllib
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tt3000.runner.config.errors import FileFormatError, OutputError

# ---------------------------------------------------------------------------------------------
# JSON values


def jsonable(x: Any) -> Any:
    """Plain JSON types (numpy arrays and scalars too); NaN -> None, +-inf -> "inf" / "-inf"."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, bool) or x is None or isinstance(x, (int, str)):
        return x
    if isinstance(x, float):
        if math.isfinite(x):
            return x
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    try:  # numpy scalars
        return jsonable(x.item())
    except AttributeError:
        return str(x)


def canonical(x: Any) -> str:
    """Canonical JSON text (sorted keys, no spaces): what identities and hashes are made of."""
    return json.dumps(jsonable(x), sort_keys=True, separators=(",", ":"), allow_nan=False)


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as indented JSON (through :func:`jsonable`), written atomically."""
    atomic_write_text(path, json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n")


# ---------------------------------------------------------------------------------------------
# CSV cells

#: A cell starting with one of these is a formula (or becomes one) when a spreadsheet opens the file.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
#: What marks a neutralised cell (and is itself escaped, so that the rule can be undone exactly).
CSV_ESCAPE = "'"
#: A number as the project writes it in a CSV cell (repr of a float, an int, inf, -inf, nan).
NUMBER_TEXT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?inf|nan")


def csv_cell(v: Any) -> str:
    """One value as CSV cell text, safe to open in a spreadsheet.

    None -> "", booleans -> "true"/"false", floats -> repr (round-trips), other values -> str.  Text
    that starts with ``= + - @``, a tab or a carriage return, and is not a plain number (``-1.5``,
    ``-inf`` stay as they are), gets a leading apostrophe, so no spreadsheet evaluates it (OWASP,
    "CSV injection"); text that already starts with an apostrophe gets one more.  :func:`csv_value`
    undoes it exactly.
    """
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    text = str(v)
    if text.startswith(CSV_ESCAPE) or (text.startswith(FORMULA_START) and not NUMBER_TEXT.fullmatch(text)):
        return CSV_ESCAPE + text
    return text


def csv_value(text: str) -> str:
    """The original text of a cell written by :func:`csv_cell` (one leading apostrophe removed)."""
    return text[1:] if text.startswith(CSV_ESCAPE) else text


def csv_text(header: list[str], rows: list[list[Any]]) -> str:
    """A CSV table (header and rows), every cell through :func:`csv_cell`, ``\\n`` line ends."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([csv_cell(h) for h in header])
    for r in rows:
        w.writerow([csv_cell(v) for v in r])
    return buf.getvalue()


# ---------------------------------------------------------------------------------------------
# Writing


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a file via a temporary name in the same folder and rename: no half-written file is left."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:  # named after the file meant, not the temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass


def atomic_write_text(path: Path, text: str) -> None:
    """Text (UTF-8) written atomically, as :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _nearest_existing(p: Path) -> Path:
    probe = p
    while not probe.exists() and not probe.is_symlink():
        if probe.parent == probe:
            break
        probe = probe.parent
    return probe


def out_path(path: str | Path) -> Path:
    """The directory ``path`` names, whatever its spelling: ``new/..``, ``./x/`` and a symbolic link are
    the directory they lead to.  The spelling is kept when it already is that directory's (a plain
    relative path stays relative, for the messages); otherwise the resolved absolute path."""
    p = Path(path)
    real = Path(os.path.realpath(p))
    norm = Path(os.path.normpath(p))
    return norm if Path(os.path.abspath(norm)) == real else real


def check_out_dir(path: str | Path, flag: str = "--out") -> Path:
    """An output directory that exists as a directory or can be created, and can be written.

    The path is resolved first (:func:`out_path`: ``new/..`` is the folder above, a link its target),
    and the resolved path is returned and checked.  Nothing is left behind: the check walks up to the
    nearest existing folder and proves that an entry can be made there (a temporary one, removed at
    once), so ``/proc/x``, a read-only file system or a file in the way are refused before any work.
    Raises OutputError naming the flag, the path and what is wrong.
    """
    if not isinstance(path, (str, Path)) or not str(path).strip():
        raise OutputError(f"{flag} {str(path)!r}: expected a directory path, e.g. {flag} runs/my-run")
    text = str(path)
    if "\x00" in text:
        raise OutputError(f"{flag} {text[:80]!r}: a path cannot hold a NUL character; choose another path")
    try:
        p = out_path(path)
        probe = _nearest_existing(p)
        if probe.exists() and not probe.is_dir():
            what = "the path itself" if probe == p else repr(str(probe))
            raise OutputError(f"{flag} {text!r}: {what} is a file, not a directory; choose another path")
        if not probe.exists():
            raise OutputError(f"{flag} {text!r}: {str(probe)!r} is a broken link; choose another path")
        if not os.access(probe, os.W_OK | os.X_OK):
            raise OutputError(f"{flag} {text!r}: {str(probe)!r} is not writable; choose another path")
        test = probe / f".tt3000-write-test-{uuid.uuid4().hex[:8]}"
        test.mkdir()
        test.rmdir()
    except OSError as exc:
        raise OutputError(f"{flag} {text!r} cannot be created or written: {exc.strerror or exc}; "
                          "choose another path") from None
    return p


#: The lock file of an output directory a command is writing (fcntl.flock; removed when it is done).
LOCK_NAME = ".tt3000.lock"
_HELD: dict[str, tuple[int, int]] = {}  # resolved directory -> (fd of its lock file, pid of the holder)


def _holds_files(p: Path) -> bool:
    """Whether directory ``p`` holds anything but this project's lock and probe files."""
    return any(e.name != LOCK_NAME and not e.name.startswith(".tt3000-write-test-") for e in p.iterdir())


def _lock(p: Path, flag: str) -> None:
    """Take the lock of output directory ``p`` (held until :func:`release_out_dir` or exit); OutputError
    when another command holds it: two commands never write one directory at once."""
    import fcntl

    key = os.path.realpath(p)
    if key in _HELD and _HELD[key][1] == os.getpid():
        return
    path = Path(key) / LOCK_NAME
    for _ in range(5):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            except OSError:
                holder = ""
            os.close(fd)
            raise OutputError(f"{flag} {str(p)!r}: another tt3000 command{f' (pid {holder})' if holder else ''} is "
                              "writing into it now; wait for it to end, or choose another directory") from None
        except OSError:
            os.close(fd)
            raise
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino  # not a file its last holder removed meanwhile
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            _HELD[key] = (fd, os.getpid())
            return
        os.close(fd)
    raise OutputError(f"{flag} {str(p)!r}: its lock file keeps changing (another command?); try again")


def release_out_dir(path: str | Path) -> None:
    """Release the lock :func:`prepare_out_dir` took on ``path`` (and remove its lock file)."""
    import fcntl

    key = os.path.realpath(path)
    held = _HELD.pop(key, None)
    if held is None or held[1] != os.getpid():  # a forked worker never releases its parent's lock
        return
    fd = held[0]
    try:
        os.unlink(Path(key) / LOCK_NAME)
    except OSError:
        pass
    try:
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def release_all_out_dirs() -> None:
    """Release every output directory this process locked (the end of a command)."""
    for key in list(_HELD):
        release_out_dir(key)


atexit.register(release_all_out_dirs)


def prepare_out_dir(path: str | Path, flag: str = "--out", *, fresh: bool = False, force: bool = False,
                    what: str = "earlier results", reuse: Callable[[Path], bool] | None = None) -> Path:
    """Create the output directory now (before any work), prove it can be written, and lock it.

    The path is resolved first (``new/..`` is the folder above).  The directory is locked
    (fcntl.flock on its ``.tt3000.lock``) until :func:`release_out_dir` or the end of the process: a
    second command writing into it is refused.  ``fresh``: the directory must be new or empty unless
    ``force`` or ``reuse(p)`` says its content is this command's own (a sweep resuming; it may raise
    OutputError itself); checked under the lock, so two commands cannot both find it empty.  A
    directory this call created is removed again if it is refused.  Raises OutputError naming the
    flag and the fix.
    """
    p = check_out_dir(path, flag)
    created = []
    probe = p
    while not probe.exists() and probe.parent != probe:
        created.append(probe)
        probe = probe.parent

    def undo() -> None:
        for d in created:
            try:
                d.rmdir()
            except OSError:
                pass

    try:
        p.mkdir(parents=True, exist_ok=True)
        test = p / f".tt3000-write-test-{uuid.uuid4().hex[:8]}"
        test.write_bytes(b"")
        test.unlink()
        _lock(p, flag)
    except OSError as exc:
        undo()
        raise OutputError(f"{flag} {str(p)!r} cannot be written: {exc.strerror or exc}; choose another path") from None
    except OutputError:
        undo()
        raise
    try:
        if fresh and not force and _holds_files(p) and not (reuse is not None and reuse(p)):
            raise OutputError(f"{flag} {str(p)!r} exists and holds {what}; choose a new directory, or pass --force "
                              "to overwrite them")
    except BaseException:
        release_out_dir(p)
        undo()
        raise
    return p


# ---------------------------------------------------------------------------------------------
# Reading


#: Largest TOML input file (scenario, sweep, params): far above any real one, far below memory trouble.
MAX_TOML_BYTES = 16_000_000


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """A TOML file's table; FileFormatError starting with ``what`` if it is missing, unreadable,
    not UTF-8 or not TOML."""
    p = Path(path)
    if "\x00" in str(p):
        raise FileFormatError(f"{what}: a path cannot hold a NUL character")
    try:
        if p.is_dir():
            raise FileFormatError(f"{what}: {str(p)!r} is a directory, not a TOML file")
        if not p.exists():
            raise FileFormatError(f"{what}: {str(p)!r} does not exist")
        if not p.is_file():  # a FIFO would block for ever, /dev/zero never ends
            raise FileFormatError(f"{what}: {str(p)!r} is not a regular file (a pipe, a device or standard input); "
                                  "save it to a file and give that file's path")
        if p.stat().st_size > MAX_TOML_BYTES:
            raise FileFormatError(f"{what}: {p.stat().st_size:,} bytes; an input file holds at most "
                                  f"{MAX_TOML_BYTES:,} bytes")
        with open(p, "rb") as f:  # at most the limit, even if the file grows meanwhile
            data = f.read(MAX_TOML_BYTES + 1)
        if len(data) > MAX_TOML_BYTES:
            raise FileFormatError(f"{what}: more than {MAX_TOML_BYTES:,} bytes; an input file holds at most "
                                  f"{MAX_TOML_BYTES:,} bytes")
        return tomllib.loads(data.decode("utf-8"))
    except FileFormatError:
        raise
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(f"{what}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{what}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except ValueError as exc:  # tomllib's own limits, e.g. an integer of more than 4300 digits
        raise FileFormatError(f"{what}: not valid TOML: {str(exc)[:200]}") from None
    except OSError as exc:
        raise FileFormatError(f"{what}: cannot be read: {exc.strerror or exc}") from None
    except RecursionError:
        raise FileFormatError(f"{what}: nested too deeply to read") from None


def read_toml_table(path: str | Path, what: str, allowed: Any, hint: str = "") -> dict[str, Any]:
    """A TOML file's top-level table with only ``allowed`` keys; FileFormatError otherwise."""
    p = Path(path)
    raw = read_toml(p, f"{what} {str(p)!r}")
    unknown = sorted(set(raw) - set(allowed))
    if unknown:
        from tt3000.runner.config.suggest import close_matches
        from tt3000.runner.config.suggest import hint as did_you_mean

        raise FileFormatError(f"{what} {str(p)!r}: unknown key {', '.join(map(repr, unknown))}"
                              f"{did_you_mean(close_matches(unknown[0], allowed))}; "
                              f"{hint or 'allowed: ' + ', '.join(allowed)}")
    return raw
