"""A progress bar for long work made of many runs (``fcoord experiment``, ``fcoord chaos``).

:class:`RunBar` draws a rich bar with the runs done of the total, the failures so far, the
elapsed time and an ETA, on standard error.  It draws only on a terminal: :func:`wanted`
says no with ``--quiet`` or when standard output or standard error is not a terminal (a
pipe, a file, a CI log), and a bar that is not wanted prints nothing at all.  The
command's own table still goes to standard output either way: :meth:`RunBar.print` puts a
line above a live bar, or prints it plainly.

The ETA is the measured throughput, not rich's default (a speed over the last 30 s, which
has no sample when one run takes minutes): elapsed time ÷ runs finished in this session
(resumed ones excluded) × runs left, so with ``--jobs`` in parallel it counts them all.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import TextIO

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, Task, TaskID
from rich.text import Text

__all__ = ["RunBar", "hms", "wanted"]


def wanted(quiet: bool, *streams: TextIO) -> bool:
    """A bar is wanted unless ``quiet`` or one of ``streams`` (default: standard output
    and standard error) is not a terminal."""
    if quiet:
        return False
    for s in streams or (sys.stdout, sys.stderr):
        isatty = getattr(s, "isatty", None)
        if isatty is None or not isatty():
            return False
    return True


def hms(seconds: float) -> str:
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


def eta_s(done: int, resumed: int, total: int, elapsed_s: float) -> float | None:
    """Seconds left at this session's throughput; None before a fresh run has finished."""
    fresh = done - resumed
    if fresh <= 0 or elapsed_s <= 0:
        return None
    return elapsed_s / fresh * (total - done)


class _Counts(ProgressColumn):
    """``failed N`` (red once any failed), ``resumed N`` when some were, elapsed, ETA."""

    def render(self, task: Task) -> Text:
        failed = int(task.fields.get("failed", 0))
        resumed = int(task.fields.get("resumed", 0))
        t0 = float(task.fields.get("t0", time.monotonic()))
        elapsed = time.monotonic() - t0
        text = Text("failed ")
        text.append(str(failed), style="bold red" if failed else "green")
        if resumed:
            text.append(f"  resumed {resumed}")
        eta = eta_s(int(task.completed), resumed, int(task.total or 0), elapsed)
        text.append(f"  elapsed {hms(elapsed)}  ETA {'?' if eta is None else hms(eta)}")
        return text


class RunBar:
    """``with RunBar(total, label, enabled=wanted(args.quiet)) as bar: … bar.advance(…)``."""

    def __init__(self, total: int, label: str, *, enabled: bool,
                 stream: TextIO | None = None) -> None:  # fmt: skip
        if total < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        self.total = total
        self.label = label
        self.enabled = enabled
        self.done = 0
        self.failed = 0
        self.resumed = 0
        self._stream = stream
        self._progress: Progress | None = None
        self._task: TaskID | None = None

    def __enter__(self) -> RunBar:
        if self.enabled:
            console = Console(file=self._stream or sys.stderr)
            self._progress = Progress(
                "[progress.description]{task.description}",
                BarColumn(),
                MofNCompleteColumn(),
                _Counts(),
                console=console,
                refresh_per_second=2,  # long work: the runs need the CPU more than the bar
            )
            self._progress.start()
            self._task = self._progress.add_task(
                self.label, total=self.total, failed=0, resumed=0, t0=time.monotonic()
            )
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

    def advance(self, *, failed: bool = False, resumed: bool = False) -> None:
        """One run finished (``failed``: it went wrong; ``resumed``: done in an earlier
        session, so it does not count toward the ETA's throughput)."""
        self.done += 1
        self.failed += failed
        self.resumed += resumed
        if self._progress is not None and self._task is not None:
            self._progress.update(self._task, completed=self.done, failed=self.failed,
                                  resumed=self.resumed)  # fmt: skip

    def print(self, line: str) -> None:
        """A line of the command's own output: above the bar when one is drawn, else on
        standard output as ``print`` would."""
        if self._progress is not None:
            # (a Text, not markup=False: that option would reach the bar's own columns too)
            self._progress.console.print(Text(line), highlight=False, soft_wrap=True)
        else:
            print(line, flush=True)
