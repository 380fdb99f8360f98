"""Masters that initialize and exchange as some other tools do: our FMUs must not depend on it.

Each runs the closed loop on the FMU files through fmpy's low-level ``FMU2Slave``, with one behaviour
seen in co-simulation tools:

=========================  ==================================================================================
behaviour                  what the master does
=========================  ==================================================================================
``real-only``              reads every output with ``fmi2GetReal`` (the plant's fall flag among them) and
                           writes the plant's every input with ``fmi2SetReal``, whatever their types; exchanges in
                           Initialization Mode and then as ours (Gauss-Seidel, the controller's inputs set
                           before its ``u`` is read). With ``fallen`` a Boolean, its very first read failed; it
                           is a Real 0/1 now
``zeroed-inputs``          ignores the inputs' start values: writes 0 to every input before initialization,
                           passes nothing in Initialization Mode, and the plant's outputs only from the first
                           communication step on; Gauss-Seidel with the plant stepped first (the controller
                           gets ``x(t_k+1)`` before its own step from ``t_k``)
``zeroed-inputs-jacobi``   the same zeros, then Jacobi: every output of ``t_k`` is read before any input is set
=========================  ==================================================================================

The TSMC-NDO takes ``x(0)`` at ``fmi2ExitInitializationMode``; from a master of the first kind it takes it
again at the first step, where the inputs have changed to the plant's (:class:`mwip.core.components.
SampledController`). A Jacobi master of the second kind passes the plant's outputs only at ``t_1``: the
controller's first step still sees zeros, so it designs from ``x(0) = 0`` and the result is only as good as
that (:data:`mwip_cosim.interop.crosscheck.TOLERANCES` does not apply to it; the cross-check reports it).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mwip_cosim.master import CosimError
from mwip_cosim.scenario import PAPER_STEP, PAPER_STOP_TIME, STATES, closed_loop_fmus

#: The behaviours of :func:`simulate_peer`, in table order.
PEERS = ("real-only", "zeroed-inputs", "zeroed-inputs-jacobi")


class FmuSlave:
    """One FMU through fmpy's FMU2Slave: extracted, instantiated, its variables by name (the tests drive FMUs so too).

    Parameters
    ----------
    path : pathlib.Path
        The FMU file.
    name : str
        The instance name.
    """

    def __init__(self, path: Path, name: str) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.inputs = [v.valueReference for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.valueReference for v in self.md.modelVariables if v.causality == "output"]
        self.dir = extract(str(path))
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate()

    def close(self) -> None:
        """Terminate, free the instance and remove the extracted files."""
        from fmpy.fmi1 import FMICallException

        try:
            self.fmu.terminate()
        except FMICallException:
            pass  # an instance that never finished initialization refuses to terminate: it is freed all the same
        finally:
            self.fmu.freeInstance()
            shutil.rmtree(self.dir, ignore_errors=True)


def simulate_peer(
    fmus_dir: str | Path,
    behaviour: str,
    controller: str = "tsmc-ndo",
    stop_time: float = PAPER_STOP_TIME,
    step: float = PAPER_STEP,
    parameters: Mapping[str, float] | None = None,
) -> dict[str, np.ndarray]:
    """The closed loop in a master with one of the :data:`PEERS` behaviours.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    behaviour : str
        A key of :data:`PEERS`.
    controller : str, optional
        A key of :data:`mwip_cosim.scenario.CONTROLLERS`.
    stop_time : float, optional
        End time [s].
    step : float, optional
        Communication step [s].
    parameters : mapping, optional
        Real parameters ``{"plant.theta_b0": -0.1}``, set before initialization.

    Returns
    -------
    dict of str to numpy.ndarray
        ``time`` (``t_1 ... t_n``), ``plant.<state>`` and ``controller.u`` there.

    Raises
    ------
    CosimError
        For an unknown behaviour, or an FMI call that fails (fmpy's message).
    """
    from fmpy.fmi1 import FMICallException

    if behaviour not in PEERS:
        raise CosimError(f"unknown master behaviour {behaviour!r}; choose one of {', '.join(PEERS)}")
    paths = closed_loop_fmus(fmus_dir, controller)
    n = round(stop_time / step)
    slaves: dict[str, FmuSlave] = {}
    try:
        for name in ("plant", "controller"):
            slaves[name] = FmuSlave(paths[name], name)
        plant, ctrl = slaves["plant"], slaves["controller"]
        x_vr = [plant.vr[s] for s in STATES]
        c_in = [ctrl.vr[s] for s in STATES]
        u_c, u_p = [ctrl.vr["u"]], [plant.vr["u"]]
        for name, slave in slaves.items():
            slave.fmu.setupExperiment(startTime=0.0)
            if behaviour != "real-only":
                # The inputs' start values are ignored: every input is 0 from here to the first exchange.
                slave.fmu.setReal(slave.inputs, [0.0] * len(slave.inputs))
            for ref, value in (parameters or {}).items():
                instance, _, var = ref.partition(".")
                if instance == name:
                    slave.fmu.setReal([slave.vr[var]], [float(value)])
        for slave in slaves.values():
            slave.fmu.enterInitializationMode()
        if behaviour == "real-only":
            # Every output with fmi2GetReal (the fall flag among them), in Initialization Mode already.
            outputs = dict(zip(plant.outputs, plant.fmu.getReal(plant.outputs)))
            ctrl.fmu.setReal(c_in, [outputs[vr] for vr in x_vr])
            plant.fmu.setReal(u_p, ctrl.fmu.getReal(u_c))
        for slave in slaves.values():
            slave.fmu.exitInitializationMode()
        rows = np.empty((n, len(STATES) + 1))
        u = ctrl.fmu.getReal(u_c)
        for k in range(n):
            t = k * step
            if behaviour == "real-only":  # as ours: step on the exchange of t_k, then exchange at t_k+1
                plant.fmu.doStep(t, step)
                ctrl.fmu.doStep(t, step)
                outputs = dict(zip(plant.outputs, plant.fmu.getReal(plant.outputs)))
                x = [outputs[vr] for vr in x_vr]
                ctrl.fmu.setReal(c_in, x)
                u = [dict(zip(ctrl.outputs, ctrl.fmu.getReal(ctrl.outputs)))[u_c[0]]]
                plant.fmu.setReal(plant.inputs, [u[0] if vr == u_p[0] else 0.0 for vr in plant.inputs])
            elif behaviour == "zeroed-inputs":
                plant.fmu.setReal(u_p, u)
                plant.fmu.doStep(t, step)
                x = plant.fmu.getReal(x_vr)
                ctrl.fmu.setReal(c_in, x)
                ctrl.fmu.doStep(t, step)
                u = ctrl.fmu.getReal(u_c)
            else:  # Jacobi: both step on the values of t_k, then every output is read, then every input set
                plant.fmu.doStep(t, step)
                ctrl.fmu.doStep(t, step)
                x, u = plant.fmu.getReal(x_vr), ctrl.fmu.getReal(u_c)
                ctrl.fmu.setReal(c_in, x)
                plant.fmu.setReal(u_p, u)
            rows[k, :4], rows[k, 4] = x, u[0]
    except FMICallException as exc:
        raise CosimError(f"{behaviour} master: {exc}") from None
    finally:
        for slave in slaves.values():
            slave.close()
    out = {"time": step * np.arange(1, n + 1)}
    out.update({f"plant.{s}": rows[:, i] for i, s in enumerate(STATES)})
    out["controller.u"] = rows[:, 4]
    return out


__all__ = ["PEERS", "FmuSlave", "simulate_peer"]
