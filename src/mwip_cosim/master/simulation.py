"""The run of a co-simulation: check the setup, initialize, step, record.

:func:`simulate` owns the instances' lifetime; the run is in three parts: the plan (a
:class:`~mwip_cosim.master.recorder.Recorder` table and the exchange's
:class:`~mwip_cosim.master.algorithms.Transfer` list), the initialization, and the step loop.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

from mwip_cosim.csvstream import CsvStream
from mwip_cosim.master.algorithms import ALGORITHMS, Transfer, exchange, exchange_order, plan_exchange
from mwip_cosim.master.errors import CosimError, LogRecord
from mwip_cosim.master.instance import Instance
from mwip_cosim.master.recorder import CosimResult, Recorder
from mwip_cosim.master.system import Connection, Link, System

#: Most rows the CSV helper is handed at once (a pipe's worth; more often for short runs).
ROWS_PER_CHUNK = 512

#: Environment variable: ``0`` writes the result CSV in-process at the end, without the helper.
CSV_HELPER = "MWIP_COSIM_CSV_HELPER"


def simulate(
    fmus: Mapping[str, str | Path],
    connections: Iterable[Connection],
    stop_time: float,
    step_size: float,
    start_time: float = 0.0,
    parameters: Mapping[str, float | int | bool | str] | None = None,
    algorithm: str = "gauss-seidel",
    progress: Callable[[float], None] | None = None,
    output: str | Path | None = None,
    logging_on: bool = True,
) -> CosimResult:
    """Co-simulate FMI 2.0 co-simulation FMUs with a fixed communication step.

    Parameters
    ----------
    fmus : mapping of str to path
        Instance name to FMU file, e.g. ``{"plant": "MwipPlant.fmu"}``.
    connections : iterable of Connection
        Output-to-input couplings.
    stop_time : float
        End time [s].
    step_size : float
        Communication step ``h`` [s], > 0.
    start_time : float, optional
        Start time ``t0`` [s].
    parameters : mapping of str to value, optional
        Start values as ``{"instance.variable": value}``, set before
        initialization.
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Exchange scheme at each communication point, see :mod:`mwip_cosim.master`.
    progress : callable, optional
        Called with the fraction done (0 to 1) about a hundred times.
    output : str or pathlib.Path, optional
        CSV file to write, atomically, also when the run stops early. A helper process
        (:class:`~mwip_cosim.csvstream.CsvStream`) formats the rows on another core as they are
        recorded; without it (``MWIP_COSIM_CSV_HELPER=0``, or it cannot start), or if it fails (a
        warning says why), they are written here, the same bytes.
    logging_on : bool, optional
        Ask the FMUs to log (``loggingOn`` of fmi2Instantiate).

    Returns
    -------
    CosimResult
        The trajectory at every ``t0 + k h``; ``completed`` is False if an FMU
        returned an error status, and ``message`` says which and when.

    Raises
    ------
    CosimError
        If the setup is invalid (unknown instance, variable or algorithm,
        bad step, algebraic loop, an FMU that fails to initialize).
    """
    if algorithm not in ALGORITHMS:
        raise CosimError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    if not (math.isfinite(step_size) and step_size > 0.0):
        raise CosimError(f"step size must be a positive finite number, got {step_size!r}")
    if not (math.isfinite(start_time) and math.isfinite(stop_time) and stop_time > start_time):
        raise CosimError(f"need finite start_time < stop_time, got {start_time!r} and {stop_time!r}")
    n_steps = round((stop_time - start_time) / step_size)
    if n_steps < 1 or not math.isclose(start_time + n_steps * step_size, stop_time, rel_tol=1e-9, abs_tol=1e-12):
        raise CosimError(f"stop time {stop_time!r} is not start time + a whole number of steps of {step_size!r}")
    system = System.of(fmus, connections)
    log: list[LogRecord] = []
    instances = system.instantiate(log, logging_on)
    stream = None
    try:
        try:
            links = system.links(instances)
            order = exchange_order(instances, links) if algorithm == "gauss-seidel" else list(instances)
            plan = (links, order, algorithm, start_time, step_size, n_steps, parameters or {}, progress, log)
            result, stream = _run(instances, *plan, output)
        finally:
            for inst in instances.values():
                inst.free()
        if output is not None and (stream is None or stream.finish() is None):
            if stream is not None:
                warnings.warn(f"the CSV helper failed ({stream.error or 'no message'}): written here", stacklevel=2)
            result.write_csv(output)  # no helper, or it failed: the same bytes, written here
    except BaseException:
        if stream is not None:
            stream.abort()  # interrupted before its file was in place: nothing is left behind
        raise
    return result


def _open_stream(output: str | Path | None, names: list[str]) -> CsvStream | None:
    """The helper that writes ``output`` while the run steps, or None (no output, or it cannot start)."""
    if output is None or os.environ.get(CSV_HELPER, "1") == "0":
        return None
    try:
        return CsvStream(output, names)
    except OSError:
        return None


class _Outcome(NamedTuple):
    """How the step loop ended: rows recorded whole, and why it stopped if it did."""

    rows: int
    completed: bool
    message: str
    wall_time: float


def _run(
    instances: dict[str, Instance],
    links: list[Link],
    order: list[str],
    algorithm: str,
    t0: float,
    h: float,
    n_steps: int,
    parameters: Mapping[str, object],
    progress: Callable[[float], None] | None,
    log: list[LogRecord],
    output: str | Path | None,
) -> tuple[CosimResult, CsvStream | None]:
    """Plan, initialize and step; the rows go to the CSV helper as they are recorded (it finishes later)."""
    recorder = Recorder(instances, n_steps + 1)
    stream = _open_stream(output, recorder.names)
    sent = 0

    def rows_done(rows: int) -> None:
        nonlocal sent
        stream.feed(recorder.rows(sent, rows, t0, h))
        sent = rows

    try:
        transfers = plan_exchange(instances, links, order, algorithm, recorder)
        _initialize(instances, parameters, t0, t0 + n_steps * h, transfers, recorder.base)
        ordered = [instances[name] for name in order]
        outcome = _step_loop(ordered, transfers, recorder, t0, h, n_steps, progress, stream and rows_done)
        if stream is not None:
            rows_done(outcome.rows)
    except BaseException:
        if stream is not None:
            stream.abort()
        raise
    result = recorder.result(outcome.rows, t0, h, outcome.completed, outcome.message, log, outcome.wall_time)
    return result, stream


def _initialize(
    instances: Mapping[str, Instance],
    parameters: Mapping[str, object],
    t0: float,
    stop: float,
    transfers: Sequence[Transfer],
    row: int,
) -> None:
    """Set up, set the start values, and solve the initial exchange in Initialization Mode.

    Setup errors raise: there is no trajectory yet to keep.
    """
    for inst in instances.values():
        inst.fmu.setupExperiment(startTime=t0, stopTime=stop)
    for ref, value in parameters.items():
        inst_name, var = Connection.split(ref)
        if inst_name not in instances:
            raise CosimError(f"cannot set {ref}: no instance {inst_name!r} (instances: {', '.join(instances)})")
        instances[inst_name].set_start_value(var, value)
    for inst in instances.values():
        inst.enter_initialization_mode()
    exchange(transfers, row, t0)
    for inst in instances.values():
        inst.exit_initialization_mode()
    exchange(transfers, row, t0)


def _step_loop(
    ordered: Sequence[Instance],
    transfers: Sequence[Transfer],
    recorder: Recorder,
    t0: float,
    h: float,
    n_steps: int,
    progress: Callable[[float], None] | None,
    rows_done: Callable[[int], None] | None = None,
) -> _Outcome:
    """Step every instance over ``[t_k, t_k + h)``, then exchange into row ``k + 1``.

    Errors from here on stop the run and keep the rows recorded whole. ``rows_done`` gets the
    number of rows recorded whole every :data:`ROWS_PER_CHUNK` steps or more often.
    """
    message, completed, done = "", True, 1
    steppers = [(inst.raw_do_step, inst.component, inst) for inst in ordered]
    base, stride = recorder.base, recorder.stride
    every = max(1, n_steps // 100)
    chunk = min(every, ROWS_PER_CHUNK)
    wall = time.perf_counter()
    with _deferred_sigint() as interrupted:
        try:
            for k in range(n_steps):
                if interrupted[0]:
                    raise KeyboardInterrupt
                t = t0 + k * h
                for do_step, component, inst in steppers:
                    status = do_step(component, t, h, 1)
                    if status > 1:
                        inst.check(status, "fmi2DoStep", t)
                exchange(transfers, base + (k + 1) * stride, t0 + (k + 1) * h)
                done = k + 2
                if rows_done is not None and (k + 1) % chunk == 0:
                    rows_done(done)
                if progress is not None and (k + 1) % every == 0:
                    progress((k + 1) / n_steps)
        except CosimError as exc:
            completed, message = False, str(exc)
        except KeyboardInterrupt:
            completed, message = False, f"interrupted at t = {t0 + (done - 1) * h:.9g} s"
    return _Outcome(done, completed, message, time.perf_counter() - wall)


@contextmanager
def _deferred_sigint() -> Iterator[list[bool]]:
    """Ctrl-C sets a flag, which the loop reads after a whole step (main thread only).

    A KeyboardInterrupt raised inside an FMU's Python code (it runs in our thread) during a
    get/set call would fail that call.
    """
    interrupted = [False]
    previous_handler = None
    if threading.current_thread() is threading.main_thread():
        previous_handler = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.__setitem__(0, True))
    try:
        yield interrupted
    finally:
        if previous_handler is not None:
            signal.signal(signal.SIGINT, previous_handler)
