"""Result CSV files: their rows' format, and a helper process that writes them while a run steps.

Formatting a 30001-row result at full precision (``%.17g``, which round-trips every double) takes
about as long as a third of the paper's co-simulation, all of it under the GIL. :class:`CsvStream`
hands the rows, as raw doubles, to a helper process as the run records them; the helper formats and
writes them on another core, and the file is renamed into place when the run ends, so a reader never
sees a truncated file. The bytes are those of :func:`format_rows`, which the in-process writer uses
too (:func:`mwip_cosim.master.write_csv`). If the helper cannot start or fails, the caller writes the
file itself: a result file is never lost to the helper.

This module imports nothing of the project and no third-party package: the helper runs it as a
script, ``python csvstream.py TEMP COLUMNS``, reading the header line and then the rows from stdin.
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

#: The format of every value: 17 significant digits read back as the same double.
VALUE_FORMAT = "%.17g"

#: Bytes the helper reads at a time.
_CHUNK = 1 << 16


def format_rows(rows: Iterable[Sequence[float]], columns: int) -> str:
    """The CSV lines of rows of floats, each value :data:`VALUE_FORMAT`, comma-separated, one line per row.

    Parameters
    ----------
    rows : iterable of sequence of float
        The rows, each of ``columns`` values.
    columns : int
        Values per row.

    Returns
    -------
    str
        The lines, each ending in a newline.
    """
    line = ",".join([VALUE_FORMAT] * columns) + "\n"
    return "".join([line % tuple(row) for row in rows])


class CsvStream:
    """A result CSV written by a helper process while the rows come in; renamed into place at :meth:`finish`.

    Parameters
    ----------
    path : str or pathlib.Path
        The destination; its directory is created if needed.
    names : sequence of str
        The column names (the header line).

    Raises
    ------
    OSError
        If the helper cannot be started (the caller writes the file itself).
    """

    def __init__(self, path: str | Path, names: Sequence[str]) -> None:
        import tempfile

        self.path = Path(path)
        self.columns = len(names)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.failed = False
        #: The helper's last words when it failed.
        self.error = ""
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
        self.tmp = Path(tmp)
        try:
            os.close(fd)
            self.process = subprocess.Popen(
                [sys.executable, str(Path(__file__).resolve()), tmp, str(self.columns)],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
            )
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        self._send((",".join(names) + "\n").encode())

    def _send(self, data: bytes) -> None:
        if self.failed:
            return
        try:
            self.process.stdin.write(data)
        except OSError:  # the helper is gone: finish() says so, the caller writes the file
            self.failed = True

    def feed(self, rows) -> None:
        """Hand over more rows, in order.

        Parameters
        ----------
        rows : numpy.ndarray
            Shape ``(n, columns)``, float64.
        """
        self._send(rows.astype("=f8", order="C", copy=False).tobytes())

    def finish(self) -> Path | None:
        """All rows handed over: wait for the helper, then put the file in place.

        Returns
        -------
        pathlib.Path or None
            The file; None if the helper failed (nothing is left behind, the caller writes the file).
        """
        try:
            try:
                self.process.stdin.close()
            except OSError:
                self.failed = True
            err = self.process.stderr.read()
            self.process.stderr.close()
            self.process.wait()
            if self.failed or self.process.returncode != 0:
                self.tmp.unlink(missing_ok=True)
                last = err.decode(errors="replace").strip().splitlines()
                self.error = last[-1] if last else f"exit status {self.process.returncode}"
                return None
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self.tmp, 0o666 & ~umask)
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Stop the helper and remove its file (the run produced no result)."""
        self.process.kill()  # nothing if it has exited
        for pipe in (self.process.stdin, self.process.stderr):
            try:
                pipe.close()
            except OSError:
                pass
        self.process.wait()
        self.tmp.unlink(missing_ok=True)


def _write(out, source, columns: int) -> None:
    """The helper's work: the header line as it is, then the doubles of ``source`` as CSV rows."""
    out.write(source.readline().decode())
    row_bytes = 8 * columns
    unpack = struct.Struct(f"={columns}d").iter_unpack
    pending = b""
    while chunk := source.read1(_CHUNK):
        pending += chunk
        whole = len(pending) - len(pending) % row_bytes
        out.write(format_rows(unpack(pending[:whole]), columns))
        pending = pending[whole:]
    if pending:
        raise ValueError(f"the input ended inside a row ({len(pending)} of {row_bytes} bytes)")


def main(argv: list[str] | None = None) -> int:
    """The helper: ``csvstream.py TEMP COLUMNS`` writes stdin's header and rows into ``TEMP``.

    Parameters
    ----------
    argv : list of str, optional
        ``[TEMP, COLUMNS]``; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        0 when every row is written.
    """
    # Ctrl-C is the run's to handle: it decides what to write (the rows recorded whole).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    tmp, columns = argv or sys.argv[1:]
    with open(tmp, "w", newline="") as out:
        _write(out, sys.stdin.buffer, int(columns))
    return 0


if __name__ == "__main__":
    sys.exit(main())
