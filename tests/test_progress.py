"""The progress display of `evojax-rl train`: rich's bar on a terminal, the plain lines elsewhere, quiet start-up."""

from __future__ import annotations

import io
import re
import signal
import subprocess
import sys
import time
import warnings

import pytest
from fake_clock import OneSecondPerReading
from rich.console import Console

from evojax_rl import cli, runner
from evojax_rl.progress import Display, describe

CARTPOLE = {"task": "cartpole", "solver": "openai_es", "pop_size": 8, "hidden": [4], "generations": 4,
            "eval_every": 2, "eval_episodes": 2}
STATUS = {"generation": 2, "generations": 4, "max_return": 21.0, "mean_return": 12.25, "eval_mean": 9.5,
          "eval_std": 0.5, "eval_generation": 2, "steps_per_s": 1234.5, "eta_s": 3.4, "steady_eta_s": None,
          "seconds": 7.0, "seeds": 1, "scores": {}}
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def terminal() -> tuple[Console, io.StringIO]:
    screen = io.StringIO()
    return Console(file=screen, force_terminal=True, width=240), screen


class Terminal(io.StringIO):
    """A stdout that says it is a terminal, as a user's is."""

    def isatty(self) -> bool:
        return True


@pytest.fixture(scope="module")
def drawn():
    """`evojax-rl train` on a tiny cartpole run with a terminal for stdout: what the screen received, escapes
    removed."""
    patch = pytest.MonkeyPatch()
    screen = Terminal()
    patch.setattr(sys, "stdout", screen)
    patch.setenv("COLUMNS", "240")           # rich reads the width there when stdout has no real terminal
    patch.setenv("TERM", "xterm-256color")   # not a dumb terminal: the bar is redrawn in place
    try:
        flags = [f"--{key.replace('_', '-')}={','.join(map(str, value)) if isinstance(value, list) else value}"
                 for key, value in CARTPOLE.items()]
        assert cli.main(["train", *flags]) == 0
    finally:
        patch.undo()
    return ANSI.sub("", screen.getvalue())


def test_the_plain_line_is_as_before():
    # Log readers and the tests parse these lines: their format stays exactly this.
    assert runner.progress_line(STATUS, 2) == (
        "generation     2/4: max return      21.0, mean      12.2, centre on 2 fresh episodes       9.5 ± 0.5, "
        "1,234 steps/s, ETA 3 s   [7 s]")


def test_non_terminals_get_the_plain_lines_one_per_chunk(capsys):
    console = Console(file=io.StringIO(), force_terminal=False)
    with Display(2, console=console) as display:
        assert not display.live_wanted                        # no per-generation host callback for plain lines
        display.live(STATUS)                                  # drawn nowhere
        display.chunk(STATUS)
        display.print("evaluation: done")
    assert capsys.readouterr().out == runner.progress_line(STATUS, 2) + "\nevaluation: done\n"
    assert console.file.getvalue() == ""


def test_compiling_shows_until_the_first_generation_then_the_bar_fields(drawn):
    assert drawn.startswith("evojax_rl train: cartpole, openai_es pop 8")     # the header, then the display
    assert "compiling…" in drawn
    assert drawn.index("compiling…") < drawn.index("generation 1/4")
    assert "generation     2/4:" not in drawn                                # no plain lines on a terminal
    last = drawn[drawn.rindex("generation 4/4"):].splitlines()[0]
    for field in ("env steps/s", "max return", "mean return", "centre", "(eval at gen 4)", "ETA"):
        assert field in last, (field, last)
    assert "(eval at gen 2)" in drawn[drawn.index("generation 3/4"):]   # generation 3 shows generation 2's


def test_the_closing_lines_come_below_the_bar(drawn):
    closing = drawn[drawn.index("evaluation: mean return"):]
    assert drawn[drawn.index("evaluation: mean return") - 1] == "\n"
    assert "generation" not in closing.split("\n", 1)[1]                 # the bar was not drawn again


def test_a_stop_message_gets_its_own_line():
    console, screen = terminal()
    with pytest.raises(runner.Interrupted):
        with Display(2, console=console) as display:
            display.chunk(STATUS)
            raise runner.Interrupted("stopped by signal 2 after generation 2")
    console.print("evojax-rl: stopped")
    text = ANSI.sub("", screen.getvalue())
    assert "\nevojax-rl: stopped" in text and "generation 2/4" in text


def screen_rows(stream: str) -> list[str]:
    """The rows a terminal shows after receiving ``stream``: text, carriage returns, newlines, rich's erase-line
    and cursor-up (other escapes, colours and the cursor's visibility, change no character)."""
    rows, row, column = [""], 0, 0
    for token in re.findall(r"\x1b\[[0-9;?]*[A-Za-z]|\r|\n|[^\x1b\r\n]+", stream):
        if token == "\n":
            row, column = row + 1, 0
            rows.extend([""] * (row + 1 - len(rows)))
        elif token == "\r":
            column = 0
        elif token.startswith("\x1b["):
            argument, code = token[2:-1], token[-1]
            if code == "A":
                row = max(0, row - int(argument or 1))
            elif code == "K":
                rows[row] = "" if argument == "2" else rows[row][:column]
        else:
            line = rows[row].ljust(column)
            rows[row] = line[:column] + token + line[column + len(token):]
            column += len(token)
    return rows


def test_the_ctrl_c_acknowledgement_gets_a_line_of_its_own_above_the_bar(monkeypatch):
    """A SIGINT while the bar is drawn: StopRequest's acknowledgement lands on its own line above the bar, not
    after the bar's text on the bar's line, read off the screen a terminal would show (`evojax-rl train` routes
    it through the display; rich's redirection of sys.stdout got a plain print there too, checked on a pty)."""
    acknowledgement = ("evojax-rl: SIGINT received: stopping after the running chunk's checkpoint; Ctrl-C again "
                       "stops at once")
    screen = Terminal()

    def train(config, run_dir=None, *, stop, progress, **ignored):     # the run's part, without compiling it
        assert stop.begin()
        stop.phase = "training"
        progress(STATUS)                                               # the bar: generation 2/4
        signal.raise_signal(signal.SIGINT)
        deadline = time.time() + 10                                    # (the watcher thread may say it)
        while acknowledgement not in screen.getvalue() and time.time() < deadline:
            time.sleep(0.01)
        raise runner.Interrupted("stopped by SIGINT after generation 2", generation=2)

    monkeypatch.setattr(runner, "train", train)
    monkeypatch.setattr(sys, "stdout", screen)
    monkeypatch.setenv("COLUMNS", "240")
    monkeypatch.setenv("TERM", "xterm-256color")
    flags = ["--task", "cartpole", "--solver", "openai_es", "--pop-size", "8", "--hidden", "4", "--generations", "4"]
    assert cli.main(["train", *flags]) == 130
    rows = screen_rows(screen.getvalue())
    assert rows.count(acknowledgement) == 1, rows
    bar = next(row for row in rows if "generation 2/4" in row)
    assert "SIGINT" not in bar and rows.index(acknowledgement) < rows.index(bar), rows
    assert rows[rows.index(bar) + 1] == "evojax-rl: stopped by SIGINT after generation 2 (no --out: nothing was kept)"


def test_describe_says_what_is_not_known_yet_and_whose_mean_it_is():
    fresh = {**STATUS, "eval_mean": float("nan"), "eval_generation": None}
    assert describe(fresh).endswith("· centre — · ETA —")
    sweep = describe({**STATUS, "seeds": 3, "steady_eta_s": 61.2, "scores": {"test_accuracy": 0.871}})
    assert "mean return 12.2 (mean of 3 seeds)" in sweep
    assert "test accuracy 87.1 %" in sweep and sweep.endswith("ETA 61 s")


def test_steady_eta_leaves_the_compilation_out(monkeypatch):
    """On a clock that advances 1 s per reading: no steady ETA at the first generation (its report comes after
    the compilation), then the pace since it, and from the first chunk's report on the pace since that report
    (the evaluation compiled in between); without per-generation reports, none until the second chunk."""
    Clock = OneSecondPerReading
    Clock.now = -1.0

    monkeypatch.setattr(runner, "time", Clock)
    chunks, live = [], []
    runner.train({**CARTPOLE, "generations": 6}, log=lambda line: None, progress=chunks.append, live=live.append)
    assert [status["eval_generation"] for status in chunks] == [2, 4, 6]
    # Readings: began 0, generation 1 at 1, 2 at 2, the first chunk's report at 3; generation 3 at 4, 4 at 5,
    # the second report at 6, ...
    assert live[0]["steady_eta_s"] is None
    assert live[1]["steady_eta_s"] == pytest.approx((6 - 2) * (2 - 1) / (2 - 1))
    assert chunks[0]["steady_eta_s"] == pytest.approx((6 - 2) * (3 - 1) / (2 - 1))
    assert live[2]["steady_eta_s"] == pytest.approx((6 - 3) * (4 - 3) / (3 - 2))
    assert chunks[1]["steady_eta_s"] == pytest.approx((6 - 4) * (6 - 3) / (4 - 2))
    assert chunks[-1]["steady_eta_s"] == 0
    Clock.now, chunks = -1.0, []
    runner.train({**CARTPOLE, "generations": 6}, log=lambda line: None, progress=chunks.append)
    assert chunks[0]["steady_eta_s"] is None
    assert chunks[1]["steady_eta_s"] == pytest.approx((6 - 4) * (2 - 1) / (4 - 2))   # reports at 1 and 2


def test_brax_start_up_noise_is_dropped_by_its_text_only():
    code = ("from evojax_rl import cli\ncli.quiet_start_up('inverted_pendulum')\nimport mujoco.mjx\n"
            "print('imported', mujoco.mjx.__name__)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Failed to import" not in done.stdout and "imported mujoco.mjx" in done.stdout
    brax = {"__name__": "brax.io.mjcf"}       # the module that warns, as the warnings filter sees it
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cli.quiet_start_up("inverted_pendulum")
        exec("import warnings\nwarnings.warn('Brax System, piplines and environments are not actively being "
             "maintained. Please see MJX', UserWarning)\nwarnings.warn('something else', UserWarning)", brax)
        exec("import warnings\nwarnings.warn('Accessing `contact` directly from `Data` is deprecated. Access it "
             "via', DeprecationWarning)", {"__name__": "brax.mjx.pipeline"})
        exec("import warnings\nwarnings.warn('Brax System, piplines and environments are not actively being "
             "maintained.', UserWarning)", {"__name__": "mine"})
    assert [str(warning.message) for warning in caught] == [
        "something else", "Brax System, piplines and environments are not actively being maintained."]
