"""Recording the FMUs' outputs: the table they write into, the result, and its CSV file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from mwip_cosim.csvstream import format_rows
from mwip_cosim.files import atomic_write
from mwip_cosim.master.errors import LogRecord
from mwip_cosim.master.instance import Instance


@dataclass
class CosimResult:
    """The recorded trajectory of a co-simulation.

    Attributes
    ----------
    names : list of str
        ``"time"`` then every output as ``"instance.variable"``.
    units : list of str
        The unit of each column (``""`` for none).
    data : numpy.ndarray
        One row per communication point reached.
    completed : bool
        False if the run stopped early.
    message : str
        Why it stopped, if it did.
    log : list of LogRecord
        Every message the FMUs logged.
    wall_time : float
        Wall-clock time of the step loop [s].
    """

    names: list[str]
    units: list[str]
    data: np.ndarray
    completed: bool = True
    message: str = ""
    log: list[LogRecord] = field(default_factory=list)
    wall_time: float = 0.0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self.names.index(name)]

    def write_csv(self, path: str | Path) -> Path:
        """Write the result as CSV, atomically (see :func:`write_csv`).

        Parameters
        ----------
        path : str or pathlib.Path
            Destination.

        Returns
        -------
        pathlib.Path
            The written file.
        """
        return write_csv(path, self.names, self.data)


def write_csv(path: str | Path, names: Sequence[str], data: np.ndarray) -> Path:
    """Write a header and rows as CSV, atomically: a temp file beside ``path``, then a rename.

    A reader never sees a truncated file, and an interrupted write leaves the
    previous file in place.

    Parameters
    ----------
    path : str or pathlib.Path
        Destination.
    names : sequence of str
        Column names.
    data : numpy.ndarray
        Rows, full precision (``%.17g`` round-trips doubles).

    Returns
    -------
    pathlib.Path
        The written file.
    """

    def write(f: IO[str]) -> None:
        f.write(",".join(names) + "\n")
        f.write(format_rows(data.tolist(), len(names)))

    return atomic_write(path, write)


class Recorder:
    """The table the FMUs write their outputs into and read their inputs from, no copy in Python.

    One row per communication point: the time, then per instance its Real outputs (doubles), then
    every Boolean output (fmi2Boolean is a C int, so two of them share a double's place). One row
    holds both, so a single row address serves every FMI call of an exchange.

    Parameters
    ----------
    instances : mapping of str to Instance
        The instances, in result column order.
    rows : int
        Communication points to record.

    Attributes
    ----------
    names, units : list of str
        The columns of the result (see :class:`CosimResult`).
    reals : numpy.ndarray
        The Real part of the table, float64, ``(rows, 1 + Real outputs)``; column 0 is filled
        with the time by :meth:`result`.
    flags : numpy.ndarray
        The Boolean part, C int, ``(rows, >= Boolean outputs)``.
    base : int
        Address of row 0.
    stride : int
        Bytes from one row to the next.
    """

    def __init__(self, instances: Mapping[str, Instance], rows: int) -> None:
        self.names, self.units = ["time"], [""]
        self._real_column: dict[str, int] = {}
        self._flag_column: dict[str, int] = {}
        self._real_outputs: dict[str, list[str]] = {}
        # (is Real, column in reals or flags) of each result column, in order.
        self._layout = [(True, 0)]
        n_real, n_flag = 1, 0
        for name, inst in instances.items():
            self._real_column[name], self._flag_column[name] = n_real, n_flag
            self._real_outputs[name] = [v.name for v in inst.real_outputs]
            self.names += [f"{name}.{v.name}" for v in inst.real_outputs + inst.bool_outputs]
            self.units += [v.unit or "" for v in inst.real_outputs] + [""] * len(inst.bool_outputs)
            self._layout += [(True, n_real + i) for i in range(len(inst.real_outputs))]
            self._layout += [(False, n_flag + i) for i in range(len(inst.bool_outputs))]
            n_real += len(inst.real_outputs)
            n_flag += len(inst.bool_outputs)
        per_double = np.dtype(np.float64).itemsize // np.dtype(np.intc).itemsize
        table = np.zeros((rows, n_real + -(-n_flag // per_double)))
        self.reals = table[:, :n_real]
        self.flags = table[:, n_real:].view(np.intc)
        self.base, self.stride = table.ctypes.data, table.strides[0]
        self._flag_start = n_real * table.itemsize

    def column(self, instance: str, output: str) -> int:
        """The column of a Real output in :attr:`reals`.

        Parameters
        ----------
        instance : str
            The instance whose output it is.
        output : str
            One of its Real outputs (a connection's source).

        Returns
        -------
        int
            The column, counting the time as column 0.
        """
        return self._real_column[instance] + self._real_outputs[instance].index(output)

    def real_offset(self, column: int) -> int:
        """Byte offset in a row of a column of :attr:`reals`.

        Parameters
        ----------
        column : int
            The column.

        Returns
        -------
        int
            Its offset from the row's address.
        """
        return column * self.reals.itemsize

    def outputs_offset(self, instance: str, boolean: bool) -> int:
        """Byte offset in a row of an instance's first Real or Boolean output.

        Parameters
        ----------
        instance : str
            The instance, whose outputs are read in one call of each type.
        boolean : bool
            The Boolean outputs, rather than the Real ones.

        Returns
        -------
        int
            Bytes from the row's address to the first value that call writes.
        """
        if boolean:
            return self._flag_start + self._flag_column[instance] * self.flags.itemsize
        return self.real_offset(self._real_column[instance])

    def result(
        self, rows: int, t0: float, h: float, completed: bool, message: str, log: list[LogRecord], wall_time: float
    ) -> CosimResult:
        """The first ``rows`` rows as a result, with the time ``t0 + k h``.

        Parameters
        ----------
        rows : int
            Rows recorded whole.
        t0 : float
            Start time [s].
        h : float
            Communication step [s].
        completed : bool
            Whether the run reached its stop time.
        message : str
            Why it stopped, if it did.
        log : list of LogRecord
            The FMUs' messages.
        wall_time : float
            Wall-clock time of the step loop [s].

        Returns
        -------
        CosimResult
            The trajectory.
        """
        return CosimResult(self.names, self.units, self.rows(0, rows, t0, h), completed, message, log, wall_time)

    def rows(self, first: int, end: int, t0: float, h: float) -> np.ndarray:
        """Rows ``first`` to ``end - 1`` in the result's columns, with the time ``t0 + k h``.

        Parameters
        ----------
        first, end : int
            The rows.
        t0, h : float
            Start time and communication step [s].

        Returns
        -------
        numpy.ndarray
            ``(end - first, columns)``, float64.
        """
        reals, flags = self.reals[first:end], self.flags[first:end]
        reals[:, 0] = t0 + h * np.arange(first, end)
        data = np.empty((end - first, len(self._layout)))
        for j, (real, i) in enumerate(self._layout):
            data[:, j] = reals[:, i] if real else flags[:, i] != 0
        return data
