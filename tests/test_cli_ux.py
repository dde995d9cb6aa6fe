"""The command line as users meet it: --version, suggestions, completion, examples, progress, closing lines.

Each claim is checked against an independent fact: the installed distributions' metadata and the
modules' own versions, the parser's own commands and flags, the library's allowed keys, files that
a run actually wrote, a real bash running the completion script, a real terminal (pty) for the
progress display.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import pty
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

from tt3000.runner.cli.app import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def long_flags(parser: argparse.ArgumentParser) -> set[str]:
    return {o for a in parser._actions for o in a.option_strings if o.startswith("--")}


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tt3000", *args], capture_output=True, text=True, timeout=300, **kw)


class FakeTTY(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def last_frame(text: str) -> str:
    """What a terminal shows last of a line redrawn with carriage returns."""
    frames = [f for f in re.split(r"[\r\n]+", text.replace("\x1b[A", "")) if f.strip()]
    return frames[-1] if frames else ""


#: The rate field of the progress line (progress._rate_text): which of its two forms a real run shows
#: depends on how fast the machine is, so tests of real runs accept either (never one unit's text).
RATE = re.compile(r"\| (?:\d+\.\d\d runs/s|\d+\.\d s/run|\? runs/s) \|")


# ---------------------------------------------------------------------------------------------
# --version


def test_version_names_the_installed_versions(capsys):
    import mujoco
    import rerun

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    text = capsys.readouterr().out.strip()
    py = ".".join(map(str, sys.version_info[:3]))
    assert text == (f"tt3000-bench {version('tt3000-bench')} (mujoco {version('mujoco')}, "
                    f"rerun-sdk {version('rerun-sdk')}, Python {py})")
    # ... which are the versions the modules themselves report, and the package's own.
    import tt3000

    assert f"mujoco {mujoco.__version__}," in text and f"rerun-sdk {rerun.__version__}," in text
    assert text.startswith(f"tt3000-bench {tt3000.__version__} ")


# ---------------------------------------------------------------------------------------------
# Suggestions and bad input


@pytest.mark.parametrize("argv, expected", [
    (["reproduc"], "unknown command 'reproduc'; did you mean 'reproduce'?"),
    (["leaderbord", "x"], "did you mean 'leaderboard'?"),
    (["--verison"], "unrecognized argument '--verison' for tt3000; did you mean '--version'?"),
    (["sweep", "--workrs", "2", "--out", "o"], "unrecognized argument '--workrs' for tt3000 sweep; did you mean '--workers'?"),
    # the mistyped flag is the cause of the missing required one: the message says so
    (["run", "--controler", "pd", "--scenario", "paper", "--out", "o"], "did you mean '--controller'?"),
    (["tune", "--controller", "pd", "--out", "o", "--method", "esx"], "--method: invalid choice 'esx'; did you mean 'es'?"),
    (["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--out", "o", "--backend", "dsak"], "did you mean 'dask'?"),
    (["completion", "zhs"], "did you mean 'zsh'?"),
    (["list", "suit"], "did you mean 'suite'?"),
    # suggestions made by the library, shown as they are
    (["run", "--controller", "pd", "--scenario", "papr", "--out", "o"], "did you mean 'paper'?"),
    (["run", "--controller", "pd", "--scenario", "paper", "--set", "duraton=2", "--out", "o"], "did you mean 'duration'?"),
])
def test_mistyped_names_get_a_suggestion_exit_2_and_nothing_written(argv, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("tt3000: error: ")
    assert list(tmp_path.iterdir()) == []


def test_unknown_command_without_a_close_match_lists_the_commands(capsys):
    assert main(["xyzzy"]) == 2
    err = capsys.readouterr().err
    assert "did you mean" not in err
    for name in subcommands(build_parser()):
        assert name in err


def test_a_flag_without_a_close_match_points_to_help(capsys):
    assert main(["list", "--qqqqqq"]) == 2
    assert "unrecognized argument '--qqqqqq' for tt3000 list; tt3000 list --help lists the options" in capsys.readouterr().err


def test_abbreviations_and_negative_numbers_are_not_mistaken_for_typos(capsys, tmp_path):
    # a unique prefix is argparse's own abbreviation and works
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--out", str(tmp_path / "o"), "--dry"]) == 0
    assert "1 runs" in capsys.readouterr().out
    # a negative number is a value: the library's own message, not "unrecognized argument"
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--out", str(tmp_path / "o"),
                 "--master-seed", "-1", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "--master-seed: -1; expected an integer in [0, " in err and "unrecognized" not in err


def test_no_command_and_bad_input_in_a_real_process_have_no_traceback():
    r = cli()
    assert r.returncode == 2 and "no command given" in r.stderr and "Traceback" not in r.stderr
    r = cli("reproduc")
    assert r.returncode == 2 and "did you mean 'reproduce'?" in r.stderr and "Traceback" not in r.stderr


def test_interrupt_exits_130(monkeypatch, capsys):
    from tt3000.runner.cli import list_

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(list_, "cmd_list", interrupted)
    assert main(["list"]) == 130
    assert "interrupted" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# Help pages: examples that parse, file formats explained


def help_text(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def examples_of(text: str) -> list[str]:
    block = text[text.rindex("examples:\n") + len("examples:\n"):]
    return [ln.strip() for ln in block.splitlines() if ln.strip()]


def test_every_help_page_ends_with_examples_that_parse(capsys):
    parser = build_parser()
    pages = {name: help_text([name], capsys) for name in subcommands(parser)}
    pages["(top)"] = help_text([], capsys)
    for name, text in pages.items():
        assert "examples:\n" in text, name
        lines = examples_of(text)
        assert 1 <= len(lines) <= (3 if name == "(top)" else 2), (name, lines)  # the page's last block
        assert text.rstrip().endswith(lines[-1])
        ran = 0
        for line in lines:
            if not line.startswith("tt3000 "):
                continue
            words = shlex.split(line.split(" #")[0].split(" > ")[0])
            if words[1] == "COMMAND":
                continue
            ns = build_parser().parse_args(words[1:])  # a valid command line (exit 2 would raise InputError)
            assert ns.command == words[1]
            ran += 1
        assert ran >= 1 or name == "(top)", name


def test_sweep_and_tune_help_explain_their_file_formats(capsys):
    from tt3000.runner.config.params import FILE_KEYS
    from tt3000.runner.studies import sweep

    text = help_text(["sweep"], capsys)
    for key in (*sweep._TOP_KEYS, *sweep._CONTROLLER_KEYS):  # every key the file reader accepts
        assert re.search(rf"(^|[\s\[,]){re.escape(key)}( =|\])", text, re.M), key
    assert "runner/sweep.py" not in text and "docs/sweep.md" in text
    text = help_text(["tune"], capsys)
    for key in FILE_KEYS:
        assert key in text
    assert "runner/tune.py" not in text and "docs/tune.md" in text and "budget" in text
    text = help_text(["leaderboard"], capsys)
    assert "runner/leaderboard.py" not in text and "docs/leaderboard.md" in text and "Student's t" in text


def test_the_parsers_copies_of_library_choices_agree_with_the_library():
    from tt3000.runner.cli import sweep as cli_sweep
    from tt3000.runner.cli import tune as cli_tune
    from tt3000.runner.execute.executor import BACKENDS
    from tt3000.runner.studies import reproduce, sweep, tune

    assert cli_sweep.SEED_RULES == sweep.SEED_RULES and cli_sweep.BACKENDS == BACKENDS == cli_tune.BACKENDS
    assert cli_tune.METHODS == tune.METHODS and cli_tune.DEFAULT_OBJECTIVE == tune.DEFAULT_OBJECTIVE
    assert cli_tune.DEFAULT_TRAIN == tune.DEFAULT_TRAIN
    assert set(cli_tune.REPRODUCED) == {e.controller for e in reproduce.ENTRIES}


def test_docs_pages_cover_every_key_of_the_sweep_file_and_the_params_file():
    from tt3000.runner.config.params import FILE_KEYS
    from tt3000.runner.studies import sweep

    page = (DOCS / "sweep.md").read_text()
    for key in (*sweep._TOP_KEYS, *sweep._CONTROLLER_KEYS):
        assert f"`{key}`" in page or f"`[{key}]`" in page, key
    tune_page = (DOCS / "tune.md").read_text()
    for key in FILE_KEYS:
        assert f"`{key}`" in tune_page or f"`[{key}]`" in tune_page, key
    for mod in ("sweep", "tune", "leaderboard"):  # the rules moved out of the module docstrings
        doc = __import__(f"tt3000.runner.studies.{mod}", fromlist=["x"]).__doc__
        assert f"docs/{mod}.md" in doc and len(doc.splitlines()) <= 8, mod


# ---------------------------------------------------------------------------------------------
# A small sweep, its closing lines, the index and leaderboard columns in the docs


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "out"
    buf = io.StringIO()
    from contextlib import redirect_stdout

    with redirect_stdout(buf):
        code = main(["sweep", "--controller", "pd", "--param-grid", "kp=[500.0, 1500.0]", "--scenario", "suite-nominal",
                     "--set-grid", "limits.control_delay=[0, 1]", "--set", "duration=0.2", "--workers", "1",
                     "--out", str(out)])
    assert code == 0
    return out, buf.getvalue()


def test_sweep_ends_with_its_outputs_and_the_leaderboard_command(small_sweep, capsys):
    out, text = small_sweep
    lines = text.strip().splitlines()
    listed = lines[-2]
    assert listed.startswith(f"outputs in {out}: ")
    for name in listed.split(": ", 1)[1].split(", "):
        assert (out / name.rstrip("/")).exists(), name
    assert lines[-1].split("#")[0].strip() == f"next: tt3000 leaderboard {out}"
    words = shlex.split(lines[-1][len("next: "):].split("#")[0])
    assert main(words[1:]) == 0  # the next step runs as printed
    assert (out / "leaderboard.md").is_file()
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(f"next: read {out / 'leaderboard.md'}")


def test_docs_name_every_index_and_leaderboard_column(small_sweep):
    from tt3000.runner.results.metrics import JOINT_METRICS

    out, _ = small_sweep
    sweep_page = (DOCS / "sweep.md").read_text()
    with open(out / "index.csv", encoding="utf-8") as f:
        header = next(csv.reader(f))
    assert any(h.startswith("param:") for h in header) and any(h.startswith("set:") for h in header)
    for col in header:
        if col.startswith(("param:", "set:")):
            assert f"`{col.split(':')[0]}:<key>`" in sweep_page
        elif col.startswith(("t1.", "t2.")):
            # the page says: every per-joint metric of JOINT_METRICS, and the recovery columns by name
            metric = col.split(".", 1)[1]
            assert (metric in JOINT_METRICS and "`t1.<metric>`" in sweep_page) or f"`t1.{metric}`" in sweep_page, col
        else:
            assert f"`{col}`" in sweep_page, col
    board_page = (DOCS / "leaderboard.md").read_text()
    if not (out / "leaderboard.csv").exists():
        assert main(["leaderboard", str(out)]) == 0
    for name in ("leaderboard.csv", "ranking.csv", "robustness.csv"):
        with open(out / name, encoding="utf-8") as f:
            cols = next(csv.reader(f))
        assert ", ".join(cols) in board_page, name


def test_dry_run_says_what_to_do_next(capsys):
    assert main(["sweep", "--controller", "pd", "--scenario", "suite:payload", "--out", "o", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("4 runs") and out.strip().endswith("next: the same command without --dry-run")


# ---------------------------------------------------------------------------------------------
# run: its closing lines


def test_run_ends_with_its_files_and_the_replay_command(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--controller", "pd", "--scenario", "paper", "--set", "duration=0.05", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-2] == f"outputs in {out}: " + ", ".join(sorted(p.name for p in out.iterdir()))
    nxt = shlex.split(lines[-1][len("next: "):].split("#")[0])
    assert lines[-1].startswith("next: tt3000 replay ")
    ns = build_parser().parse_args(nxt[1:])
    assert ns.command == "replay" and Path(ns.file) == out / "recording.rrd" and Path(ns.file).is_file()
    assert main(["run", "--controller", "pd", "--scenario", "paper", "--set", "duration=0.05", "--out", str(out),
                 "--force", "--no-record"]) == 0
    text = capsys.readouterr().out
    assert "recording.rrd" not in text and "next:" not in text  # nothing to replay


# ---------------------------------------------------------------------------------------------
# The progress display


def test_progress_is_silent_unless_the_stream_is_a_terminal():
    from tt3000.runner.execute.progress import Progress

    for stream, enabled in ((io.StringIO(), True), (FakeTTY(), False)):
        p = Progress(3, "sweep", stream=stream, enabled=enabled)
        for st in ("ok", "ok", "failed"):
            p.update({"status": st})
        p.close()
        assert stream.getvalue() == "" and p.counts == {"ok": 2, "failed": 1}


def test_progress_shows_runs_counts_rate_and_eta_on_a_terminal():
    """Runs finish every 0.5 s on a fake clock: 2 runs/s; 6 left after 4 of 10 is 3 s."""
    from tt3000.runner.execute.progress import Progress

    tty = FakeTTY()
    p = Progress(10, "sweep", stream=tty)
    now = [1000.0]
    bar = p._bar
    bar._time = lambda: now[0]
    bar.start_t = bar.last_print_t = now[0]
    for st in ("ok", "ok", "diverged", "ok"):
        now[0] += 0.5
        p.update({"status": st})
    frame = last_frame(tty.getvalue())
    assert frame.startswith("sweep 4/10 |")
    assert "| diverged 1, ok 3 |" in frame and "| 2.00 runs/s |" in frame
    assert frame.endswith("00:02 elapsed, eta 00:03")
    p.close()
    assert tty.getvalue().endswith("\n")


def test_the_rate_reads_runs_per_second_or_seconds_per_run():
    """Above one run a second the rate is runs/s, below it s/run (the case a loaded machine shows)."""
    from tt3000.runner.execute.progress import _rate_text

    assert _rate_text(2.0) == "2.00 runs/s" and _rate_text(1.0) == "1.00 runs/s"
    assert _rate_text(1 / 1.7) == "1.7 s/run" and _rate_text(0.0) == _rate_text(None) == "? runs/s"
    for rate in (0.01, 0.5, 0.999, 1.0, 3.0, 250.0):
        assert RATE.search(f"| {_rate_text(rate)} |"), rate


def test_a_resumed_sweep_counts_skipped_runs_as_done_but_not_in_the_rate():
    from tt3000.runner.execute.progress import Progress

    tty = FakeTTY()
    p = Progress(10, "sweep", skipped=4, stream=tty)
    now = [50.0]
    p._bar._time = lambda: now[0]
    p._bar.start_t = p._bar.last_print_t = now[0]
    for _ in range(2):
        now[0] += 0.5
        p.update({"status": "ok"})
    frame = last_frame(tty.getvalue())
    # 6 of 10 done; the rate is the 2 runs of this session in 1 s (not 6 in 1 s); 4 left at 2 runs/s
    assert frame.startswith("sweep 6/10 |") and "ok 2, skipped 4" in frame
    assert "| 2.00 runs/s |" in frame and frame.endswith("eta 00:02")
    p.close()


def _pty_run(argv: list[str], cwd: Path) -> tuple[int, str, str]:
    """Run tt3000 with standard error on a pseudo-terminal: (exit code, stdout, what the terminal got)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "tt3000", *argv], stdout=subprocess.PIPE, stderr=slave,
                            cwd=cwd, text=True)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the terminal's other end closed
            break
        if not data:
            break
        chunks.append(data)
    out, _ = proc.communicate(timeout=300)
    os.close(master)
    return proc.returncode, out, b"".join(chunks).decode(errors="replace")


def test_sweep_draws_progress_on_a_terminal_only_and_not_with_quiet(tmp_path):
    args = ["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--scenario", "suite-noise-low",
            "--set", "duration=0.1", "--workers", "1"]
    code, out, term = _pty_run([*args, "--out", "a"], tmp_path)
    assert code == 0
    frame = last_frame(term)
    assert frame.startswith("sweep 2/2 |") and "ok 2" in frame and RATE.search(frame) and "eta" in frame, frame
    assert not RATE.search(out) and " elapsed, eta " not in out
    assert out.strip().splitlines()[-1].startswith("next: tt3000 leaderboard")
    code, out, term = _pty_run([*args, "--out", "b", "--quiet"], tmp_path)
    assert code == 0 and term.strip() == ""
    # a pipe is not a terminal: nothing drawn, whatever the flags (CI logs)
    r = cli(*args, "--out", "c", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == ""


def test_tune_counts_runs_over_the_budget_with_the_one_display(tmp_path, monkeypatch, capsys):
    tty = FakeTTY()
    monkeypatch.setattr(sys, "stderr", tty)
    out = tmp_path / "tuned"
    assert main(["tune", "--controller", "pd", "--train", "suite-nominal", "--test", "suite-noise-low", "--budget", "3",
                 "--set", "duration=1.2", "--workers", "1", "--out", str(out)]) == 0
    runs = json.loads((out / "pd.tune.json").read_text())["runs"]  # what the evaluator actually ran
    assert 3 + 1 <= runs <= 3 + 2
    frame = last_frame(tty.getvalue())
    assert frame.startswith(f"tune pd {runs}/{runs} |") and RATE.search(frame) and "eta" in frame, frame
    text = capsys.readouterr().out.strip().splitlines()
    assert text[-3] == f"outputs in {out}: pd.toml, pd.tune.json, tune.md"
    sweep_cmd = shlex.split(text[-2][len("next: "):])
    ns = build_parser().parse_args(sweep_cmd[1:])
    assert ns.command == "sweep" and ns.controller == ["pd"] and ns.params_file == [str(out / "pd.toml")]
    repro = shlex.split(text[-1].strip())
    ns = build_parser().parse_args(repro[1:])
    assert ns.command == "reproduce" and ns.params_file == [str(out / "pd.toml")]
    assert tomllib.loads((out / "pd.toml").read_text())["controller"] == "pd"


def test_reproduce_quiet_aliases():
    for flag in ("-q", "--quiet", "--no-progress"):
        assert build_parser().parse_args(["reproduce", flag]).quiet is True
    assert build_parser().parse_args(["reproduce"]).quiet is False
    for cmd in (["sweep", "--out", "o"], ["tune", "--controller", "pd", "--out", "o"]):
        assert build_parser().parse_args([*cmd, "--quiet"]).quiet is True


def test_reproduce_shows_progress_and_ends_with_replay_and_the_report(tmp_path, monkeypatch, capsys):
    """Every run for real; the products (recording, figures, report: tests/test_reproduce.py) stubbed for time."""
    from tt3000.runner.studies import reproduce
    from tt3000.runner.studies.reproduce import ENTRIES, VARIANTS

    written = []
    monkeypatch.setattr(reproduce, "write_products", lambda out, specs, outcomes, *a: written.append(outcomes) or "")
    tty = FakeTTY()
    monkeypatch.setattr(sys, "stderr", tty)
    out = tmp_path / "repro"
    assert main(["reproduce", "--out", str(out), "--set", "duration=0.1", "--workers", "2"]) == 0
    total = len(reproduce.plan({"duration": 0.1}))
    assert total == sum(len(VARIANTS) if e.where == "variants" else 1 for e in ENTRIES) + sum(
        len(reproduce.PAYLOAD_MEMBERS) for e in ENTRIES if e.payload_members) + (2 if reproduce.realistic_source() else 0)
    assert len(written[0]) == total and len(list((out / "runs").iterdir())) == total
    frame = last_frame(tty.getvalue())
    assert frame.startswith(f"reproduce {total}/{total} |") and RATE.search(frame), frame
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-3] == f"outputs in {out}: report.md, verdicts.json, reproduce.rrd, figures/, runs/"
    replay = shlex.split(lines[-2][len("next: "):].split("#")[0])
    ns = build_parser().parse_args(replay[1:])
    assert ns.command == "replay" and ns.web and Path(ns.file) == out / "reproduce.rrd"
    assert lines[-1].split("#")[0].strip() == f"read {out / 'report.md'}"


# ---------------------------------------------------------------------------------------------
# Shell completion


def test_completion_scripts_name_every_command(capsys):
    from tt3000.runner.cli.completion import SHELLS

    commands = subcommands(build_parser())
    for shell in SHELLS:
        assert main(["completion", shell]) == 0
        text = capsys.readouterr().out
        assert len(text) > 1000, shell
        for name in commands:
            assert name in text, (shell, name)
    assert main(["completion", "bash"]) == 0
    text = capsys.readouterr().out
    for name, sub in commands.items():
        for flag in long_flags(sub):
            assert flag in text, (name, flag)


def bash_complete(script: Path, words: list[str], cwd: Path) -> list[str]:
    """What bash offers for the last word of ``words``, with the completion script sourced."""
    line = " ".join(shlex.quote(w) if w else "''" for w in words)
    prog = (f"source {shlex.quote(str(script))}\n"
            f"COMP_WORDS=({line}); COMP_CWORD={len(words) - 1}; COMP_LINE={shlex.quote(' '.join(words))}; "
            "COMP_POINT=${#COMP_LINE}; COMPREPLY=()\n"
            "_shtab_tt3000\nprintf '%s\\n' \"${COMPREPLY[@]}\"\n")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    r = subprocess.run(["bash", "--norc", "--noprofile", "-c", prog], capture_output=True, text=True, cwd=cwd,
                       env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    return sorted(x for x in r.stdout.splitlines() if x)


@pytest.mark.skipif(shutil.which("bash") is None, reason="no bash")
def test_bash_completes_commands_flags_names_and_files(tmp_path, capsys):
    from tt3000.runner.config.registry import names
    from tt3000.runner.config.suite import groups

    assert main(["completion", "bash"]) == 0
    script = tmp_path / "tt3000.bash"
    script.write_text(capsys.readouterr().out)
    commands = subcommands(build_parser())
    assert bash_complete(script, ["tt3000", ""], tmp_path) == sorted(commands)
    assert bash_complete(script, ["tt3000", "rep"], tmp_path) == sorted(c for c in commands if c.startswith("rep"))
    assert bash_complete(script, ["tt3000", "sweep", "--wor"], tmp_path) == ["--workers"]
    assert bash_complete(script, ["tt3000", "tune", "--method", ""], tmp_path) == ["es", "random"]
    # controller names come from the entry points at TAB time
    assert bash_complete(script, ["tt3000", "run", "--controller", ""], tmp_path) == sorted(names())
    assert bash_complete(script, ["tt3000", "sweep", "--scenario", "suite-pay"], tmp_path) == sorted(groups()["payload"])
    (tmp_path / "mine.toml").write_text("")
    (tmp_path / "other.txt").write_text("")
    (tmp_path / "rec.rrd").write_text("")
    assert "mine.toml" in bash_complete(script, ["tt3000", "run", "--scenario", "m"], tmp_path)
    assert bash_complete(script, ["tt3000", "sweep", "--params-file", "o"], tmp_path) == []
    assert bash_complete(script, ["tt3000", "replay", "r"], tmp_path) == ["rec.rrd"]


@pytest.mark.skipif(shutil.which("zsh") is None, reason="no zsh")
def test_zsh_script_is_valid_zsh(tmp_path, capsys):
    assert main(["completion", "zsh"]) == 0
    script = tmp_path / "_tt3000"
    script.write_text(capsys.readouterr().out)
    r = subprocess.run(["zsh", "-n", str(script)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    text = script.read_text()
    assert text.startswith("#compdef tt3000") and "suite:payload" in text and "_tt3000_controllers" in text


def test_list_names_are_the_registry_and_the_scenarios():
    from tt3000.runner.config.registry import names
    from tt3000.runner.config.scenario import builtin_names
    from tt3000.runner.config.suite import GROUPS

    r = cli("list", "controllers", "--names")
    assert r.returncode == 0 and r.stdout.split() == names()
    r = cli("list", "scenarios", "suite", "--names")
    assert r.stdout.split() == [*builtin_names(), "suite", *(f"suite:{g}" for g in GROUPS)]


def test_completion_and_the_progress_library_cost_help_nothing(tmp_path):
    code = ("import sys\nfrom tt3000.runner.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('shtab', 'tqdm', 'numpy', 'mujoco', 'rerun', 'tt3000.controllers.iafc') "
            "if m in sys.modules))\n")
    for argv, allowed in ((["--help"], []), (["sweep", "--help"], []), (["--version"], []),
                          (["list", "controllers", "--names"], [])):
        r = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert r.returncode == 0, r.stderr
        assert eval(r.stdout.strip().splitlines()[-1]) == allowed, argv  # noqa: S307 - our own printed list
