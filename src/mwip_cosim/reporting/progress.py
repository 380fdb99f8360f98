"""One progress display for every long job (simulate, paper, sweep, bench, crosscheck, verify): tqdm on stderr.

The jobs only call back (a fraction, a ``(done, total)`` count, or a line per finished piece of work); the
command line opens a bar with :func:`progress` and hands the job the matching method of :class:`Progress`.

- On a terminal the bar is redrawn in place, at most every :data:`TTY_INTERVAL` seconds.
- Elsewhere (a CI log, a pipe, a file) each redraw is a whole line of its own, at most one every
  :data:`LOG_INTERVAL` seconds plus the final one: a log gets a heartbeat (CI runners kill a job that
  stays silent too long), not thousands of carriage returns.
- ``enabled=False`` (``--quiet``) prints nothing.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO

from tqdm import tqdm

#: Seconds between two redraws on a terminal.
TTY_INTERVAL = 0.1
#: Seconds between two lines when stderr is not a terminal.
LOG_INTERVAL = 30.0
#: tqdm's cursor moves between stacked bars: meaningless in a log.
_CURSOR = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
#: Counts per whole, for a job that reports the fraction done (the bar shows a percentage).
_FRACTION_SCALE = 1000


class _Lines:
    """A text stream that turns tqdm's in-place redraws (``"\\r" + line + padding``) into whole lines.

    tqdm redraws a line by starting it with a carriage return; in a log every redraw would pile up on one
    line. Blank writes (tqdm's closing newline, its clearing redraws, cursor moves) are dropped.
    """

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream

    def write(self, text: str) -> None:
        line = _CURSOR.sub("", text).strip("\r\n ")
        if line:
            self.stream.write(line + "\n")

    def flush(self) -> None:
        self.stream.flush()


class Progress:
    """The callbacks a long job receives, all drawing the same bar.

    Parameters
    ----------
    bar : tqdm.tqdm
        The bar (disabled for ``--quiet``: every method is then nearly free).
    """

    def __init__(self, bar: tqdm) -> None:
        self.bar = bar

    def __call__(self, what: str) -> None:
        """Count one piece of work and show what it was; the total grows if a job does more than expected.

        Parameters
        ----------
        what : str
            One line about it, shown after the bar.
        """
        bar = self.bar
        if bar.total is not None and bar.n >= bar.total:
            bar.total = bar.n + 1  # a bisection may add runs
        # refresh=False: the redraw is left to update(), which honours the interval.
        bar.set_postfix_str(what, refresh=False)
        bar.update(1)

    def fraction(self, done: float) -> None:
        """Show the fraction done of a job of total 1; at 1 the bar is closed.

        Closing it at once lets the next bar of the same command (the paper's studies after its
        co-simulation) start on a line of its own instead of below a finished one.

        Parameters
        ----------
        done : float
            Fraction done, 0 to 1.
        """
        self.count(round(done * _FRACTION_SCALE), _FRACTION_SCALE)
        if done >= 1.0:
            self.bar.close()

    def count(self, done: int, total: int) -> None:
        """Show ``done`` of ``total``.

        Parameters
        ----------
        done : int
            Pieces of work done.
        total : int
            Pieces of work in all.
        """
        self.bar.total = total
        self.bar.update(done - self.bar.n)


@contextmanager
def progress(
    label: str, total: int | None = None, enabled: bool = True, fraction: bool = False, stream: IO[str] | None = None
) -> Iterator[Progress]:
    """A bar on stderr for one long job, closed (its last state printed) when the block ends.

    Parameters
    ----------
    label : str
        What runs, printed before the bar.
    total : int, optional
        Expected pieces of work (None: a counter without a bar, or a total given later by
        :meth:`Progress.count`).
    enabled : bool, optional
        False prints nothing (``--quiet``).
    fraction : bool, optional
        The job reports the fraction done (:meth:`Progress.fraction`): the bar shows a percentage.
    stream : file, optional
        Where to print (stderr by default); whether it is a terminal decides in place or line by line.

    Yields
    ------
    Progress
        The callbacks to hand the job.
    """
    stream = stream or sys.stderr
    tty = stream.isatty()
    bar = tqdm(
        total=_FRACTION_SCALE if fraction else total,
        desc=label,
        file=stream if tty else _Lines(stream),
        disable=not enabled,
        mininterval=TTY_INTERVAL if tty else LOG_INTERVAL,
        # miniters=1: the interval alone throttles. tqdm's adaptive miniters would let its monitor thread
        # force a redraw every maxinterval (10 s), more often than LOG_INTERVAL.
        miniters=1,
        maxinterval=max(TTY_INTERVAL, LOG_INTERVAL),
        dynamic_ncols=tty,
        ascii=not tty,
        unit="%" if fraction else "run",
        bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]" if fraction else None,
    )
    try:
        yield Progress(bar)
    finally:
        bar.close()


__all__ = ["LOG_INTERVAL", "TTY_INTERVAL", "Progress", "progress"]
