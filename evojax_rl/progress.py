"""The progress display of ``evojax-rl train``: rich's Progress on a terminal, plain lines elsewhere.

On a terminal, "compiling…" with the elapsed time (the first generation's XLA compile takes 10–30 s on a CPU)
until the first generation reports, then one bar with the generation, env steps per second, the generation's
max and mean return, the latest evaluation of the deployed centre (with the generation it was made at: it
is not live) and the ETA at the pace of the generations after this process's first chunk (until it reports,
of its generations after the first: compilation excluded; after a resume, this process's generations only).
Lines printed meanwhile (:meth:`Display.print`) go above the bar; the bar stops at the last generation or
when the run stops, so a stop message has its own line.

Elsewhere (stdout not a terminal: logs, pipes, CI) each chunk prints :func:`evojax_rl.runner.progress_line`,
exactly the lines the tests and log readers rely on.

The status dicts come from :func:`evojax_rl.runner.train` (``progress`` after every chunk, ``live`` after every
generation); this module only draws them.
"""

from __future__ import annotations

import math
import sys

from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, SpinnerColumn, Task,
                           TimeRemainingColumn)
from rich.text import Text

from evojax_rl import runner


def _number(value: float, digits: int = 1) -> str:
    return "—" if value is None or math.isnan(value) else f"{value:,.{digits}f}"


def describe(status: dict) -> str:
    """The bar's fields: ``"48,123 env steps/s · max return 480.0 · mean return 312.5 · centre 500.0 (eval at
    gen 10) · ETA 4 s"``; a sweep's returns are means over its seeds, and say so. A dash: not known yet (no
    evaluation yet; no generation since the compilation yet)."""
    seeds = f" (mean of {status['seeds']} seeds)" if status.get("seeds", 1) > 1 else ""
    if status.get("eval_generation") is None:
        centre = "centre —"
    else:
        centre = f"centre {_number(status['eval_mean'])} (eval at gen {status['eval_generation']})"
    scores = runner.format_scores(status.get("scores") or {})
    eta = status.get("steady_eta_s")
    return " · ".join(
        [f"{status['steps_per_s']:,.0f} env steps/s", f"max return {_number(status['max_return'])}",
         f"mean return {_number(status['mean_return'])}{seeds}", centre] + ([scores] if scores else [])
        + [f"ETA {eta:,.0f} s" if eta is not None else "ETA —"])


class _Fields(ProgressColumn):
    """During compilation, the elapsed seconds; then the status fields (wrapped on a narrow terminal, never cut:
    the ETA comes last)."""

    def render(self, task: Task) -> Text:
        if task.total is None:
            return Text(f"{task.elapsed or 0.0:.0f} s", style="progress.elapsed")
        return Text(task.fields.get("line", ""), overflow="fold")


class Display:
    """``with Display(eval_episodes) as display: runner.train(..., progress=display.chunk, live=display.live,
    log=display.print)``.

    Args:
      eval_episodes: episodes per evaluation (the plain lines name them).
      console: where to draw (a ``rich.console.Console``); by default stdout, drawn with rich when stdout is a
        terminal and as plain lines otherwise. A given console is drawn with rich when it is a terminal
        (``Console(file=StringIO(), force_terminal=True)`` in the tests).
    """

    def __init__(self, eval_episodes: int, console: Console | None = None):
        self.eval_episodes = eval_episodes
        self.plain = not sys.stdout.isatty() if console is None else not console.is_terminal
        self.console = console
        self.progress: Progress | None = None
        self.task = None

    @property
    def live_wanted(self) -> bool:
        """Whether per-generation reports are worth their host callback (only the bar shows them)."""
        return not self.plain

    def __enter__(self) -> "Display":
        if not self.plain:
            self.progress = Progress(SpinnerColumn(), "{task.description}", BarColumn(bar_width=20), _Fields(),
                                     console=self.console or Console(), refresh_per_second=4)
            self.progress.start()
            self.task = self.progress.add_task("compiling…", total=None)
        return self

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False

    def stop(self) -> None:
        """Leaves the bar as last drawn and moves below it; later output starts on a line of its own."""
        if self.progress is not None:
            self.progress.stop()
            self.progress = None

    def print(self, line: str) -> None:
        """One line of the run's log: above the bar while it is drawn, on a line of its own.

        Also the acknowledgement of a Ctrl-C (``evojax-rl train`` gives it to :class:`evojax_rl.runner.StopRequest`
        while the bar is drawn), which may come from its watcher thread: rich's console takes a lock per print."""
        progress = self.progress         # read once: the main thread may stop the bar meanwhile
        if progress is not None:
            progress.console.print(line, markup=False, highlight=False, soft_wrap=True)
        elif self.console is not None and not self.plain:
            self.console.print(line, markup=False, highlight=False, soft_wrap=True)
        else:
            print(line, flush=True)

    def _draw(self, status: dict) -> None:
        if self.progress is None:
            return
        self.progress.update(self.task, description=f"generation {status['generation']}/{status['generations']}",
                             total=status["generations"], completed=status["generation"], line=describe(status))
        self.progress.refresh()

    def live(self, status: dict) -> None:
        """After every generation (from inside the compiled run: a host callback)."""
        self._draw(status)

    def chunk(self, status: dict) -> None:
        """After every chunk of ``eval_every`` generations, with its evaluation."""
        if self.plain:
            print(runner.progress_line(status, self.eval_episodes), flush=True)
            return
        self._draw(status)
        if status["generation"] >= status["generations"]:
            self.stop()


class StageBars:
    """``with StageBars() as bars: pipeline.run(..., log=bars.print, progress=bars.update)``: one bar per
    training stage of ``evojax-rl worldmodels`` (V's and M's Adam steps, with the ETA), drawn with rich on a
    terminal; elsewhere nothing is drawn and the stages' epoch lines are the log.

    ``console``: as :class:`Display`'s (default stdout; a given console is drawn when it is a terminal)."""

    def __init__(self, console: Console | None = None):
        self.plain = not sys.stdout.isatty() if console is None else not console.is_terminal
        self.console = console
        self.progress: Progress | None = None
        self.tasks: dict[str, object] = {}

    def __enter__(self) -> "StageBars":
        if not self.plain:
            self.progress = Progress("{task.description}", BarColumn(bar_width=30), MofNCompleteColumn(),
                                     "Adam steps", TimeRemainingColumn(), console=self.console or Console(),
                                     refresh_per_second=4)
            self.progress.start()
        return self

    def __exit__(self, *exc) -> bool:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None
        return False

    def update(self, stage: str, done: int, total: int) -> None:
        """``stage`` has taken ``done`` of its ``total`` steps."""
        if self.progress is None:
            return
        if stage not in self.tasks:
            self.tasks[stage] = self.progress.add_task(stage, total=total)
        self.progress.update(self.tasks[stage], completed=done, total=total)

    def print(self, line: str) -> None:
        """A log line, above the bars while they are drawn."""
        if self.progress is not None:
            self.progress.console.print(line, markup=False, highlight=False, soft_wrap=True)
        else:
            print(line, flush=True)
