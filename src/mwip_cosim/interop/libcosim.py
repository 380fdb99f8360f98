"""The same FMUs and connections in libcosim, the OSP C++ co-simulation library (``libcosimpy``).

libcosim is an independent master: its own FMI loader, its own fixed-step
algorithm. What it does, measured on libcosimpy 0.0.6 (libcosim 0.11.2):

- the fixed-step algorithm is Jacobi: every FMU steps on the inputs of the
  previous communication point, then outputs are copied to inputs. ``u``
  therefore reaches the plant one step later than in our Gauss-Seidel
  master, and the run matches ours with ``algorithm="jacobi"``;
- in Initialization Mode it repeats a set-inputs / read-outputs cycle, so
  the controller starts from the plant's initial state.

The execution is built from an SSD (:func:`~.ssp.build_ssd`) of the same FMU
files and connections, with ``numWorkerThreads="0"``: with its default
worker threads (``CosimExecution.from_step_size``), libcosim 0.11 aborts the
whole host process (``std::terminate``) when an FMU returns fmi2Error, as ours
do for invalid input. In the calling thread the error is a failed
``simulate_until`` with the FMU's message, and Python FMUs run 2.5x faster.

libcosimpy pitfalls this module works around, each a crash or a silent loss:

- libcosimpy never checks handles, so missing FMU files are checked first;
- ``create_time_series()`` keeps only the last 10000 samples unless given a
  buffer size;
- ``time_series_real_samples`` drops the last sample of any read that
  includes step 0, so step 0 is read alone;
- the time-series observer records no Booleans: Boolean outputs are read at
  the end only, by a last-value observer added before the last step;
- step sizes are integer nanoseconds (``from_step_size(1e-3)`` gives a NULL
  execution and a segfault at the next call).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from mwip_cosim.extras import LIBCOSIM, require_extra
from mwip_cosim.master import Connection, CosimError

#: libcosim's time unit.
NANOSECONDS = 1_000_000_000


def _libcosimpy():
    require_extra(LIBCOSIM, "interop", "libcosim (libcosimpy)")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    return CosimVariableType, CosimExecution, CosimLogLevel, log_output_level, CosimObserver, CosimLocalSlave


def _error() -> str:
    from libcosimpy._internal import get_last_error_message

    message = get_last_error_message()
    return message.decode(errors="replace") if isinstance(message, bytes) else str(message)


def simulate_libcosim(
    fmus: Mapping[str, str | Path],
    connections: Iterable[Connection],
    stop_time: float,
    step_size: float,
    parameters: Mapping[str, float] | None = None,
    worker_threads: bool = False,
) -> dict[str, object]:
    """Co-simulate FMUs with libcosim's fixed-step (Jacobi) algorithm.

    Parameters
    ----------
    fmus : mapping of str to path
        Instance name to FMU file.
    connections : iterable of Connection
        Real output-to-input couplings.
    stop_time : float
        End time [s]; a whole number of steps from 0.
    step_size : float
        Communication step [s]; a whole number of nanoseconds.
    parameters : mapping of str to float, optional
        Real start values ``{"plant.theta_b0": -0.1}``.
    worker_threads : bool, optional
        Run the FMUs in libcosim's worker threads (its default), for
        ``mwip-cosim bench``. An FMU error then aborts the process.

    Returns
    -------
    dict
        ``"time"`` (``t_k = k h``, ``k = 0 .. N``), one array per Real output
        (``"plant.theta_b"``), ``"final"`` (every Boolean output's value at
        the end) and ``"wall_time"`` [s] of the stepping.

    Raises
    ------
    CosimError
        On a bad setup or a failed step (with libcosim's message).
    """
    VarType, Execution, LogLevel, log_output_level, Observer, _ = _libcosimpy()
    log_output_level(LogLevel.WARNING)  # its default prints debug lines
    step_ns = round(step_size * NANOSECONDS)
    if not (math.isfinite(step_size) and step_ns > 0 and abs(step_ns - step_size * NANOSECONDS) < 1e-3):
        raise CosimError(f"step {step_size!r} s is not a positive whole number of nanoseconds")
    n_steps = round(stop_time * NANOSECONDS / step_ns)
    if n_steps < 1 or abs(n_steps * step_ns - stop_time * NANOSECONDS) > 1e-3 * step_ns:
        raise CosimError(f"stop time {stop_time!r} is not a whole number of steps of {step_size!r}")
    for name, path in fmus.items():
        if not Path(path).is_file():
            raise CosimError(f"{name}: FMU {path} not found")

    with tempfile.TemporaryDirectory(prefix="mwip_libcosim_") as tmp:
        execution = _execution(
            Execution, Path(tmp), fmus, list(connections), parameters or {}, stop_time, step_size, worker_threads
        )
        return _run(execution, VarType, Observer, n_steps, step_ns, stop_time)


def simulate_libcosim_ssp(ssp: str | Path, stop_time: float | None = None) -> dict[str, object]:
    """Run an SSP package of :func:`~.ssp.export_ssp` in libcosim, as ``CosimExecution.from_ssp_file`` loads it.

    libcosim applies the parameter values of each component's binding (:mod:`~.ssp` writes them there
    too, because libcosim 0.11 skips the system's), and the step and thread count of the package's OSP
    annotation.

    Parameters
    ----------
    ssp : str or pathlib.Path
        The package.
    stop_time : float, optional
        End time [s]; default the SSD's.

    Returns
    -------
    dict
        As :func:`simulate_libcosim`.

    Raises
    ------
    CosimError
        On a missing package or a failed step.
    """
    from mwip_cosim.interop.ssp import ssp_experiment

    VarType, Execution, LogLevel, log_output_level, Observer, _ = _libcosimpy()
    log_output_level(LogLevel.WARNING)
    if not Path(ssp).is_file():
        raise CosimError(f"{ssp} not found")
    _, default_stop, step = ssp_experiment(ssp)
    stop_time = default_stop if stop_time is None else stop_time
    step_ns = round(step * NANOSECONDS)
    execution = Execution.from_ssp_file(str(ssp))
    return _run(execution, VarType, Observer, round(stop_time * NANOSECONDS / step_ns), step_ns, stop_time)


def _execution(
    Execution, tmp: Path, fmus, connections, parameters, stop_time: float, step_size: float, threads: bool = False
):
    """A libcosim execution of the FMUs from an SSD written into ``tmp``.

    Built from an SSD rather than with ``from_step_size``: libcosim 0.11
    aborts the host process (``std::terminate``) when an FMU returns
    fmi2Error in one of its worker threads, and only the OSP annotation of an
    SSD (``numWorkerThreads="0"``) runs the FMUs in the calling thread, where
    the error becomes a failed ``simulate_until``. It is also 2.5x faster for
    Python FMUs, which serialise on the GIL anyway.
    """
    from fmpy import read_model_description

    from mwip_cosim.interop.ssp import build_ssd

    values: dict[str, dict[str, tuple[object, str | None, str]]] = {name: {} for name in fmus}
    for qualified, value in parameters.items():
        inst, var = Connection.split(qualified)
        if inst not in fmus:
            raise CosimError(f"cannot set {qualified}: no instance {inst!r}")
        md_vars = {v.name: v for v in read_model_description(str(fmus[inst])).modelVariables}
        if var not in md_vars:
            raise CosimError(f"cannot set {qualified}: {Path(fmus[inst]).name} has no variable {var!r}")
        values[inst][var] = (float(value), md_vars[var].unit, "Real")
    local = {}
    (tmp / "resources").mkdir()
    for name, path in fmus.items():
        local[name] = tmp / "resources" / f"{name}_{Path(path).name}"
        shutil.copyfile(path, local[name])
    ssd, ssv_files = build_ssd(local, values, tuple(connections), stop_time, step_size, None if threads else 0)
    (tmp / "SystemStructure.ssd").write_bytes(ssd)
    for rel, text in ssv_files.items():
        (tmp / rel).write_bytes(text)
    return Execution.from_ssp_file(str(tmp))


def _run(execution, VarType, Observer, n_steps: int, step_ns: int, stop_time: float) -> dict[str, object]:
    series = last = None
    try:
        index = {info.name.decode(): info.index for info in execution.slave_infos()}
        variables = {name: {v.name.decode(): v for v in execution.slave_variables(i)} for name, i in index.items()}

        def ref(qualified: str):
            inst, var = Connection.split(qualified)
            if inst not in variables or var not in variables[inst]:
                raise CosimError(f"unknown variable {qualified!r}")
            return index[inst], variables[inst][var].reference

        def outputs(type_code: int) -> list[tuple[str, str]]:
            return [
                (inst, v.name.decode())
                for inst, vs in variables.items()
                for v in vs.values()
                if v.causality == 2 and v.type == type_code  # CosimVariableCausality.OUTPUT
            ]

        reals, booleans = outputs(VarType.REAL.value), outputs(VarType.BOOLEAN.value)
        series = Observer.create_time_series(buffer_size=n_steps + 1)
        execution.add_observer(series)
        for inst, var in reals:
            if not series.start_time_series(*ref(f"{inst}.{var}"), VarType.REAL):
                raise CosimError(f"libcosim cannot observe {inst}.{var}: {_error()}")
        wall = time.perf_counter()
        # A last-value observer reads everything after every step; it is needed for the final
        # Booleans only, so it joins before the last step.
        if n_steps > 1 and not execution.simulate_until(target_time=(n_steps - 1) * step_ns):
            raise CosimError(f"libcosim: the run failed before t = {stop_time!r} s: {_error()}")
        last = Observer.create_last_value()
        execution.add_observer(last)
        if not execution.step(1):
            raise CosimError(f"libcosim: the last step failed: {_error()}")
        wall = time.perf_counter() - wall
        if execution.status().current_time != n_steps * step_ns:
            raise CosimError(f"libcosim stopped at {execution.status().current_time} ns")

        result: dict[str, object] = {"time": np.arange(n_steps + 1) * (step_ns / NANOSECONDS)}
        expected = np.arange(n_steps + 1)
        for inst, var in reals:
            i, r = ref(f"{inst}.{var}")
            # Step 0 alone: a read that includes it loses its last sample (libcosimpy 0.0.6).
            t0, s0, v0 = series.time_series_real_samples(i, r, from_step=0, sample_count=2)
            t1, s1, v1 = series.time_series_real_samples(i, r, from_step=1, sample_count=n_steps)
            steps = np.asarray(list(s0) + list(s1))
            times = np.asarray(list(t0) + list(t1))
            if not (np.array_equal(steps, expected) and np.array_equal(times, expected * step_ns)):
                raise CosimError(f"libcosim: incomplete samples of {inst}.{var} ({len(steps)} of {n_steps + 1})")
            result[f"{inst}.{var}"] = np.asarray(list(v0) + list(v1), dtype=float)
        result["final"] = {
            f"{inst}.{var}": bool(last.last_boolean_values(index[inst], [variables[inst][var].reference])[0])
            for inst, var in booleans
        }
        result["wall_time"] = wall
        return result
    finally:
        # Release now, execution first: otherwise libcosim may leave its unpacked FMUs in /tmp.
        del execution
        del series, last
