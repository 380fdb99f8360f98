"""A fixed-step co-simulation master for FMI 2.0 co-simulation FMUs, on fmpy.

The master is generic: it knows FMUs, variables and connections, nothing of
the MWIP. The connections are data (:class:`Connection`), turned once into an
exchange plan before the step loop.

Coupling semantics
------------------
Time is ``t_k = t0 + k h``, never accumulated. At each communication point
the master exchanges values, records them, then steps every FMU over
``[t_k, t_k + h)``. Inputs are held over the step (zero-order hold).

``gauss-seidel`` (default)
    The exchange follows the direct-feedthrough order that the FMUs declare
    in ``<ModelStructure>``: an FMU's outputs are read only after the inputs
    they depend on have been set. For the MWIP loop, the plant's outputs at
    ``t_k`` go to the controller, and the controller's ``u``, computed from
    them, goes to the plant for ``[t_k, t_k + h)``.
``jacobi``
    Every output is read before any input is set, so a feedthrough output is
    computed from the inputs of the previous exchange: the controller's ``u``
    lags by one step. This is what simple parallel masters do.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from mwip_cosim.reporting.files import atomic_write

ALGORITHMS = ("gauss-seidel", "jacobi")
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
# fmi2Get/SetReal, fmi2GetBoolean (component, value references, count, values) and fmi2DoStep.
_ARRAY_CALL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
_STEP_CALL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


def _log_into(log: list[LogRecord], name: str) -> Callable:
    """The FMI logger of one instance: its messages go to that instance's log, under its name.

    The message is a printf format; ctypes cannot reach variadic arguments, so it is read as a
    format without arguments: ``%%`` is ``%`` (our runtime sends every ``%`` so).
    """

    def logger(env, instance_name, status, category, message) -> None:  # noqa: ARG001 - FMI signature
        log.append(LogRecord(name, status, _text(category), _text(message).replace("%%", "%")))

    return logger


class CosimError(RuntimeError):
    """A co-simulation stopped: an FMU returned an error status, or the setup is invalid."""


@dataclass(frozen=True)
class Connection:
    """A coupling from one FMU output to another FMU input.

    Attributes
    ----------
    source : str
        ``"instance.variable"`` of an output.
    target : str
        ``"instance.variable"`` of an input.
    """

    source: str
    target: str

    @staticmethod
    def split(ref: str) -> tuple[str, str]:
        """Split ``"instance.variable"`` at the first dot.

        Parameters
        ----------
        ref : str
            The reference.

        Returns
        -------
        tuple of str
            ``(instance, variable)``.
        """
        instance, dot, variable = ref.partition(".")
        if not dot or not instance or not variable:
            raise CosimError(f"{ref!r} is not of the form instance.variable")
        return instance, variable


@dataclass
class LogRecord:
    """One message an FMU sent through the FMI logger.

    Attributes
    ----------
    instance : str
        Instance name.
    status : int
        fmi2Status of the message (0 OK ... 4 Fatal).
    category : str
        Log category.
    message : str
        The text.
    """

    instance: str
    status: int
    category: str
    message: str

    def __str__(self) -> str:
        return f"[{self.instance}] {_STATUS[self.status] if self.status < 6 else self.status}: {self.message}"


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
        np.savetxt(f, data, delimiter=",", fmt="%.17g")

    return atomic_write(path, write)


class _Instance:
    """One instantiated FMU with cached value references and bound FMI functions."""

    def __init__(
        self, name: str, path: Path, log: list[LogRecord], logging_on: bool, unzipdir: Path | None = None
    ) -> None:
        from fmpy import calloc, extract, free, read_model_description
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.name = name
        self.log = log
        if not path.is_file():
            raise CosimError(f"{name}: FMU {path} not found (build it with `python build_fmus.py`)")
        self.md = read_model_description(str(path))
        if self.md.coSimulation is None:
            raise CosimError(f"{name}: {path} is not a co-simulation FMU")
        # An unpacked directory given by the caller is the caller's; our own is removed by free().
        self.owns_unzipdir = unzipdir is None
        self.unzipdir = extract(str(path)) if unzipdir is None else str(unzipdir)
        self.variables = {v.name: v for v in self.md.modelVariables}

        # The callbacks live as long as this object: the runtime calls them until fmi2FreeInstance.
        self._logger = fmi2CallbackLoggerTYPE(_log_into(log, name))
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._logger
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # No fmpy.logging.addLoggerProxy: it keeps one logger for the whole process (the last one
        # given), so every instance's messages would reach the last instance's log.
        self._callbacks = callbacks
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.unzipdir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        try:
            self.fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
        except Exception as exc:
            if self.owns_unzipdir:
                shutil.rmtree(self.unzipdir, ignore_errors=True)
            raise CosimError(f"{name}: {path.name} cannot be instantiated ({exc}){_errors(log, self)}") from None
        self.freed = False
        f = self.fmu._functions
        self.component = self.fmu.component
        self.get_real = f["fmi2GetReal"]
        self.set_real = f["fmi2SetReal"]
        self.get_boolean = f["fmi2GetBoolean"]
        self.do_step = f["fmi2DoStep"]
        # The same functions with plain address arguments, for the stepping loop: an int converts
        # to a pointer at no cost, so the FMU reads and writes the result rows directly.
        dll = self.fmu.dll
        self.raw_get_real = _ARRAY_CALL(ctypes.cast(dll.fmi2GetReal, ctypes.c_void_p).value)
        self.raw_set_real = _ARRAY_CALL(ctypes.cast(dll.fmi2SetReal, ctypes.c_void_p).value)
        self.raw_get_boolean = _ARRAY_CALL(ctypes.cast(dll.fmi2GetBoolean, ctypes.c_void_p).value)
        self.raw_do_step = _STEP_CALL(ctypes.cast(dll.fmi2DoStep, ctypes.c_void_p).value)
        outputs = [v for v in self.md.modelVariables if v.causality == "output"]
        self.real_outputs = [v for v in outputs if v.type == "Real"]
        self.bool_outputs = [v for v in outputs if v.type == "Boolean"]
        unsupported = [v.name for v in outputs if v.type not in ("Real", "Boolean")]
        if unsupported:
            raise CosimError(f"{name}: outputs of type other than Real/Boolean are not supported: {unsupported}")
        self.out_real_vr = (ctypes.c_uint * len(self.real_outputs))(*[v.valueReference for v in self.real_outputs])
        self.out_bool_vr = (ctypes.c_uint * len(self.bool_outputs))(*[v.valueReference for v in self.bool_outputs])
        self.feedthrough: dict[str, set[str]] = {}
        for unknown in self.md.outputs:
            deps = unknown.dependencies
            # No dependencies attribute means "may depend on every input" (FMI 2.0 spec, 2.2.8).
            self.feedthrough[unknown.variable.name] = (
                {v.name for v in self.md.modelVariables if v.causality == "input"}
                if deps is None
                else {d.name for d in deps if d.causality == "input"}
            )

    def variable(self, name: str):
        try:
            return self.variables[name]
        except KeyError:
            raise CosimError(f"{self.name} has no variable {name!r}") from None

    def check(self, status: int, function: str, t: float | None = None) -> None:
        if status > 1:
            at = "" if t is None else f" at t = {t:.9g} s"
            name = _STATUS[status] if status < 6 else status
            raise CosimError(f"{self.name}: {function} returned {name}{at}{_errors(self.log, self)}")

    def set_start_value(self, name: str, value: float | int | bool | str) -> None:
        var = self.variable(name)
        if var.causality not in ("parameter", "input"):
            raise CosimError(f"{self.name}.{name} is a {var.causality}, not a parameter or input")
        try:
            if var.type == "Real":
                self.fmu.setReal([var.valueReference], [float(value)])
            elif var.type in ("Integer", "Enumeration"):
                self.fmu.setInteger([var.valueReference], [int(value)])
            elif var.type == "Boolean":
                self.fmu.setBoolean([var.valueReference], [_to_bool(value)])
            else:
                self.fmu.setString([var.valueReference], [str(value)])
        except ValueError as exc:
            raise CosimError(f"{self.name}.{name}: cannot set {value!r}: {exc}") from None
        except Exception as exc:
            raise CosimError(f"{self.name}.{name}: setting {value!r} failed: {exc}") from None

    def free(self) -> None:
        if not self.freed:
            self.freed = True
            try:
                self.fmu.terminate()
            except Exception:  # a failed instance may refuse to terminate; it is freed all the same
                pass
            try:
                self.fmu.freeInstance()
            except Exception:
                pass
            if self.owns_unzipdir:
                # Safe once freed: the slave's modules are imported and cached at instantiation.
                shutil.rmtree(self.unzipdir, ignore_errors=True)


def _text(value: bytes | None) -> str:
    return "" if value is None else value.decode(errors="replace")


def _to_bool(value: object) -> bool:
    if isinstance(value, str):
        if value.lower() in ("1", "true", "yes", "on"):
            return True
        if value.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"not a boolean: {value!r}")
    return bool(value)


def _exchange_order(instances: Mapping[str, _Instance], links: Sequence[tuple[str, str, str, str]]) -> list[str]:
    """Order the instances so that feedthrough outputs are read after their inputs are set."""
    edges: dict[str, set[str]] = {name: set() for name in instances}
    for src, _, dst, dst_var in links:
        if any(dst_var in deps for deps in instances[dst].feedthrough.values()):
            edges[src].add(dst)
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        if state.get(node) == 2:
            return
        if state.get(node) == 1:
            raise CosimError(f"algebraic loop through direct feedthrough: {' -> '.join([*path, node])}")
        state[node] = 1
        for succ in sorted(edges[node]):
            visit(succ, [*path, node])
        state[node] = 2
        order.append(node)

    for name in instances:
        visit(name, [])
    return order[::-1]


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
        Exchange scheme at each communication point, see the module notes.
    progress : callable, optional
        Called with the fraction done (0 to 1) about a hundred times.
    output : str or pathlib.Path, optional
        CSV file to write, atomically, also when the run stops early.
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
    log: list[LogRecord] = []
    instances: dict[str, _Instance] = {}
    try:
        for name, path in fmus.items():
            instances[name] = _Instance(name, Path(path), log, logging_on)
        links = []
        for conn in connections:
            src, src_var = Connection.split(conn.source)
            dst, dst_var = Connection.split(conn.target)
            for inst in (src, dst):
                if inst not in instances:
                    raise CosimError(f"connection {conn.source} -> {conn.target}: no instance {inst!r}")
            if instances[src].variable(src_var).causality != "output":
                raise CosimError(f"connection source {conn.source} is not an output")
            if instances[dst].variable(dst_var).causality != "input":
                raise CosimError(f"connection target {conn.target} is not an input")
            if instances[src].variable(src_var).type != "Real" or instances[dst].variable(dst_var).type != "Real":
                raise CosimError(f"connection {conn.source} -> {conn.target}: only Real connections are supported")
            links.append((src, src_var, dst, dst_var))
        targets = [(d, v) for _, _, d, v in links]
        if len(set(targets)) != len(targets):
            raise CosimError("an input is connected more than once")
        order = _exchange_order(instances, links) if algorithm == "gauss-seidel" else list(instances)
        result = _run(
            instances, links, order, algorithm, start_time, step_size, n_steps, parameters or {}, progress, log
        )
    finally:
        for inst in instances.values():
            inst.free()
    if output is not None:
        result.write_csv(output)
    return result


def _run(
    instances: dict[str, _Instance],
    links: list[tuple[str, str, str, str]],
    order: list[str],
    algorithm: str,
    t0: float,
    h: float,
    n_steps: int,
    parameters: Mapping[str, object],
    progress: Callable[[float], None] | None,
    log: list[LogRecord],
) -> CosimResult:
    # Result columns: time, then per instance its Real outputs and its Boolean outputs.
    names, units, real_col, bool_col, layout = ["time"], [""], {}, {}, [("real", 0)]
    col, n_bool = 1, 0
    for name, inst in instances.items():
        real_col[name], bool_col[name] = col, n_bool
        names += [f"{name}.{v.name}" for v in inst.real_outputs + inst.bool_outputs]
        units += [v.unit or "" for v in inst.real_outputs] + [""] * len(inst.bool_outputs)
        layout += [("real", col + i) for i in range(len(inst.real_outputs))]
        layout += [("bool", n_bool + i) for i in range(len(inst.bool_outputs))]
        col += len(inst.real_outputs)
        n_bool += len(inst.bool_outputs)
    # The FMUs write their outputs straight into these rows and read their inputs from them:
    # no copy in Python. Booleans (fmi2Boolean is a C int) have their own array.
    reals = np.empty((n_steps + 1, col))
    flags = np.zeros((n_steps + 1, max(n_bool, 1)), dtype=np.intc)
    real_row, flag_row = reals.strides[0], flags.strides[0]
    real_base, flag_base = reals.ctypes.data, flags.ctypes.data
    double, intc = reals.itemsize, flags.itemsize

    # Each input is set either before its instance is read (Gauss-Seidel, source earlier in the
    # order) or after all instances are read (Jacobi, or a source later in the order; the
    # topological order guarantees such an input feeds no feedthrough output).
    position = {name: i for i, name in enumerate(order)}

    def setter(name: str, early: bool) -> tuple | None:
        """One fmi2SetReal of an instance's inputs, from their sources' columns of the current row."""
        pairs = sorted(
            (real_col[s] + [v.name for v in instances[s].real_outputs].index(sv), instances[name].variable(dv))
            for s, sv, d, dv in links
            if d == name and (algorithm == "gauss-seidel" and position[s] < position[d]) == early
        )
        if not pairs:
            return None
        inst = instances[name]
        vr = (ctypes.c_uint * len(pairs))(*[v.valueReference for _, v in pairs])
        cols = [c for c, _ in pairs]
        if cols == list(range(cols[0], cols[0] + len(cols))):
            return (inst.raw_set_real, inst.component, vr, len(cols), cols[0] * double, None, inst, "fmi2SetReal")
        gather = np.empty(len(cols))  # sources not side by side in the row: gathered first
        return (inst.raw_set_real, inst.component, vr, len(cols), (gather, cols), gather, inst, "fmi2SetReal")

    def getters(name: str) -> list[tuple]:
        inst = instances[name]
        ops = []
        if inst.real_outputs:
            n = len(inst.real_outputs)
            ops.append(
                (
                    inst.raw_get_real,
                    inst.component,
                    inst.out_real_vr,
                    n,
                    real_col[name] * double,
                    None,
                    inst,
                    "fmi2GetReal",
                )
            )
        if inst.bool_outputs:
            n = len(inst.bool_outputs)
            ops.append(
                (
                    inst.raw_get_boolean,
                    inst.component,
                    inst.out_bool_vr,
                    n,
                    bool_col[name] * intc,
                    False,
                    inst,
                    "fmi2GetBoolean",
                )
            )
        return ops

    ops = []
    for name in order:
        op = setter(name, True)
        ops += ([op] if op else []) + getters(name)
    ops += [op for op in (setter(name, False) for name in order) if op]

    def exchange(k: int, t: float) -> None:
        row, frow = real_base + k * real_row, flag_base + k * flag_row
        for fn, component, vr, n, offset, kind, inst, label in ops:
            if kind is None:  # Reals in the row
                status = fn(component, vr, n, row + offset)
            elif kind is False:  # Booleans in the flag row
                status = fn(component, vr, n, frow + offset)
            else:  # gathered inputs
                buffer, cols = offset
                buffer[:] = reals[k, cols]
                status = fn(component, vr, n, buffer.ctypes.data)
            if status > 1:
                inst.check(status, label, t)

    # Setup errors raise: there is no trajectory yet to keep.
    for inst in instances.values():
        inst.fmu.setupExperiment(startTime=t0, stopTime=t0 + n_steps * h)
    for ref, value in parameters.items():
        inst_name, var = Connection.split(ref)
        if inst_name not in instances:
            raise CosimError(f"cannot set {ref}: no instance {inst_name!r} (instances: {', '.join(instances)})")
        instances[inst_name].set_start_value(var, value)
    for inst in instances.values():
        inst.check(inst.fmu._functions["fmi2EnterInitializationMode"](inst.component), "fmi2EnterInitializationMode")
    exchange(0, t0)
    for inst in instances.values():
        status = inst.fmu._functions["fmi2ExitInitializationMode"](inst.component)
        if status > 1:
            raise CosimError(f"{inst.name}: fmi2ExitInitializationMode returned {_STATUS[status]}{_errors(log, inst)}")
        # The master is generic: an FMU whose runtime cannot return fmi2Error here (pythonfmu's
        # own, for one) reports invalid parameters only through its log; that fails the run too.
        if _errors(log, inst):
            raise CosimError(f"{inst.name}: initialization failed{_errors(log, inst)}")
    exchange(0, t0)

    # Errors from here on stop the run and keep the rows recorded whole.
    message, completed, done = "", True, 1
    wall = time.perf_counter()
    # Ctrl-C sets a flag that the loop reads after a whole step: a KeyboardInterrupt raised inside
    # an FMU's Python code (it runs in our thread) during a get/set call would fail that call.
    interrupted = [False]
    previous_handler = None
    if threading.current_thread() is threading.main_thread():
        previous_handler = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.__setitem__(0, True))
    try:
        steppers = [(inst, inst.raw_do_step, inst.component) for inst in (instances[n] for n in order)]
        every = max(1, n_steps // 100)
        for k in range(n_steps):
            if interrupted[0]:
                raise KeyboardInterrupt
            t = t0 + k * h
            for inst, do_step, component in steppers:
                status = do_step(component, t, h, 1)
                if status > 1:
                    raise CosimError(
                        f"{inst.name}: fmi2DoStep returned {_STATUS[status]} at t = {t:.9g} s{_errors(log, inst)}"
                    )
            exchange(k + 1, t0 + (k + 1) * h)
            done = k + 2
            if progress is not None and (k + 1) % every == 0:
                progress((k + 1) / n_steps)
    except CosimError as exc:
        completed, message = False, str(exc)
    except KeyboardInterrupt:
        completed, message = False, f"interrupted at t = {t0 + (done - 1) * h:.9g} s"
    finally:
        if previous_handler is not None:
            signal.signal(signal.SIGINT, previous_handler)
    wall = time.perf_counter() - wall
    reals[:done, 0] = t0 + h * np.arange(done)
    data = np.empty((done, len(layout)))
    for j, (kind, i) in enumerate(layout):
        data[:, j] = reals[:done, i] if kind == "real" else flags[:done, i] != 0
    return CosimResult(names, units, data, completed, message, log, wall)


def _errors(log: list[LogRecord], inst: _Instance) -> str:
    """The first lines of the error messages an instance logged, for a one-line report."""
    lines = [
        r.message.strip().splitlines()[0] for r in log if r.instance == inst.name and r.status > 1 and r.message.strip()
    ]
    return (": " + "; ".join(dict.fromkeys(lines))) if lines else ""
