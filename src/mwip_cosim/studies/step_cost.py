"""What a communication step costs, layer by layer: the math, the adapters, the bridge, the master.

The paper's loop (plant and controller, Gauss-Seidel, the calls of :func:`~.bench.raw_loop`) is run
four ways on the same FMU files, each adding one layer:

1. **math**: the FMUs' own core objects (:mod:`mwip.core.components`, compiled where the FMU carries
   the compiled core for this Python), driven with the calls the adapters make on them
   (``step``, ``outputs``, ``set_inputs``), taken from adapters loaded here;
2. **adapters**: the FMUs' Python slaves (:mod:`mwip.fmi`) loaded in this process and called directly,
   as the runtime calls them (``do_step``, ``get_real``, ``set_real`` with lists);
3. **bridge**: the raw ctypes loop through the FMUs' binaries (:func:`~.bench.raw_loop`): the FMI
   calls, our runtime's C and the Python calls it makes;
4. **master**: a whole master on the same FMUs.

Each layer's cost is the difference of two neighbours, per step. The same split for the trivial FMUs
(``do_step`` does nothing, pythonfmu's own accessors) has no math; for fmpy's SSP master and libcosim,
which run the same FMUs, everything above the raw loop is their master.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mwip_cosim.build.fmus import load_entry_module, unpack_fmu
from mwip_cosim.master.instance import runtime_entries
from mwip_cosim.scenario import FALL_OUTPUT, STATES

#: The layers, bottom up, in the order of :func:`split`'s columns.
LAYERS = ("math", "adapters", "bridge", "master")


def load_slave(fmu: Path, workdir: Path, instance_name: str) -> Any:
    """The FMU's Python slave, loaded in this process as its runtime loads it (``resources/runtime.txt``).

    Parameters
    ----------
    fmu : pathlib.Path
        A Python FMU built by this project (ours, or a bench's trivial one).
    workdir : pathlib.Path
        Where it is unpacked; it must outlive the slave.
    instance_name : str
        ``instance_name`` of the slave.

    Returns
    -------
    pythonfmu.Fmi2Slave
        The slave, before setup.
    """
    unpacked = unpack_fmu(fmu, workdir)
    resources = unpacked / "resources"
    entries = runtime_entries(unpacked)
    cls = getattr(load_entry_module(resources, entries["module"]), entries["class"])
    return cls(instance_name=instance_name, resources=str(resources), visible=False)


def _references(slave: Any, names: tuple[str, ...]) -> list[int]:
    by_name = {var.name: vr for vr, var in slave.vars.items()}
    return [by_name[name] for name in names]


def _initialized(fmus: dict[str, Path], workdir: Path, outputs: tuple[str, ...]) -> tuple[Any, ...]:
    """Both slaves loaded and through initialization with the loop's exchange.

    Returns the plant, the controller, the exchange as a function and both ``do_step``.
    """
    plant = load_slave(fmus["plant"], workdir, "plant")
    controller = load_slave(fmus["controller"], workdir, "controller")
    x_vr = _references(plant, (*STATES, FALL_OUTPUT))
    xin_vr = _references(controller, STATES)
    y_vr = _references(controller, outputs)
    uin_vr = _references(plant, ("u",))
    gp, sc, gc, sp = plant.get_real, controller.set_real, controller.get_real, plant.set_real

    def exchange() -> None:
        x = gp(x_vr)
        sc(xin_vr, x[:4])
        y = gc(y_vr)
        sp(uin_vr, y[:1])

    for slave in (plant, controller):
        slave.setup_experiment(0.0, None, None)
        slave.enter_initialization_mode()
    exchange()
    for slave in (plant, controller):
        slave.exit_initialization_mode()
    exchange()
    return plant, controller, exchange, plant.do_step, controller.do_step


def adapter_loop(
    fmus: dict[str, Path], workdir: Path, stop_time: float, step: float, outputs: tuple[str, ...]
) -> float:
    """Seconds of the loop on the FMUs' Python slaves called directly (no FMI binary, no ctypes).

    Parameters
    ----------
    fmus : dict of str to pathlib.Path
        ``{"plant": ..., "controller": ...}``.
    workdir : pathlib.Path
        Where the FMUs are unpacked.
    stop_time, step : float
        Horizon and communication step [s].
    outputs : tuple of str
        The controller's outputs read per step (its Real outputs, as the raw loop reads them).

    Returns
    -------
    float
        Seconds for the stepping loop.
    """
    _, _, exchange, dp, dc = _initialized(fmus, workdir / "adapters", outputs)
    n = round(stop_time / step)
    wall = time.perf_counter()
    for k in range(n):
        t = k * step
        dp(t, step)
        dc(t, step)
        exchange()
    return time.perf_counter() - wall


def core_loop(fmus: dict[str, Path], workdir: Path, stop_time: float, step: float, outputs: tuple[str, ...]) -> float:
    """Seconds of the loop on the FMUs' core objects alone, with the calls their adapters make.

    The core objects are those of adapters loaded and initialized here (so they are built from the
    FMU's own code and parameters); per step: both ``step``, the plant's ``outputs``, the controller's
    ``set_inputs`` and ``outputs``.

    Parameters
    ----------
    fmus, workdir, stop_time, step, outputs
        As in :func:`adapter_loop`.

    Returns
    -------
    float
        Seconds for the stepping loop.
    """
    plant, controller, *_ = _initialized(fmus, workdir / "core", outputs)
    pc, cc = plant.core, controller.core
    positions = [0, 1, 2, 3]
    u = cc.outputs()[0]
    n = round(stop_time / step)
    wall = time.perf_counter()
    for k in range(n):
        t = k * step
        pc.step(t, step, u, 0.0)
        cc.step(t, step)
        x = pc.outputs()
        cc.set_inputs(positions, list(x[:4]))
        u = cc.outputs()[0]
    return time.perf_counter() - wall


def fmu_core(fmu: Path, workdir: Path) -> Callable[[], Any]:
    """A factory of fresh core objects of an FMU: each from a new slave loaded here and initialized.

    Parameters
    ----------
    fmu : pathlib.Path
        One of our FMUs.
    workdir : pathlib.Path
        Where it is unpacked.

    Returns
    -------
    callable
        Returns the core object (:mod:`mwip.core.components`) of a new slave after initialization: the
        FMU's own code, compiled where the FMU carries the compiled core for this Python.
    """
    load_slave(fmu, workdir, "probe")  # unpacked and imported once

    def make() -> Any:
        slave = load_slave(fmu, workdir, "core")
        slave.setup_experiment(0.0, None, None)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        return slave.core

    return make


def split(us_per_step: dict[str, float]) -> dict[str, dict[str, float | None]]:
    """The per-layer split of every master measured, from the per-step costs of the runs.

    Parameters
    ----------
    us_per_step : dict of str to float
        µs per step of the runs named in :data:`~.bench.SPLIT_RUNS` (the loops of this module, the raw
        loops and the masters).

    Returns
    -------
    dict
        Per master: ``math``, ``adapters``, ``bridge``, ``master`` and ``total`` [µs/step]; a layer the
        master does not have (the trivial FMUs' math) is None.
    """
    r = us_per_step
    math_cost = r["core objects, same FMUs"]
    ours = {
        "math": math_cost,
        "adapters": r["Python slaves called directly, same FMUs"] - math_cost,
        "bridge": r["raw ctypes loop, same FMUs"] - r["Python slaves called directly, same FMUs"],
    }
    rows: dict[str, dict[str, float | None]] = {}
    for master in ("mwip-cosim", "fmpy simulate_ssp", "libcosim", "libcosim, worker threads"):
        rows[master] = {**ours, "master": r[master] - r["raw ctypes loop, same FMUs"], "total": r[master]}
    rows["raw ctypes loop, same FMUs"] = {**ours, "master": 0.0, "total": r["raw ctypes loop, same FMUs"]}
    rows["raw ctypes loop, trivial FMUs"] = {
        "math": None,
        "adapters": r["Python slaves called directly, trivial FMUs"],
        "bridge": r["raw ctypes loop, trivial FMUs"] - r["Python slaves called directly, trivial FMUs"],
        "master": 0.0,
        "total": r["raw ctypes loop, trivial FMUs"],
    }
    return rows
