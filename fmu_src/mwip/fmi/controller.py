"""What the three controller FMUs share: the same inputs and outputs, and the nominal model.

A user swaps ``TsmcNdoController.fmu``, ``TsmcController.fmu`` and
``LqrController.fmu`` without touching the connections: inputs
``theta_w, omega_w, theta_b, omega_b`` (start values: the paper's initial
state), outputs ``u, S, tau_d1_hat, tau_d2_hat, v``.
"""

from __future__ import annotations

import traceback
from collections.abc import Sequence

from pythonfmu.enums import Fmi2Status

from ..core.params import NOMINAL, PAPER_INITIAL_STATE, MwipParams
from ..core.validation import nominal_model
from .slave import MwipSlave

INPUTS = ("theta_w", "omega_w", "theta_b", "omega_b")
INPUT_UNITS = ("rad", "rad/s", "rad", "rad/s")
OUTPUTS = ("u", "S", "tau_d1_hat", "tau_d2_hat", "v")
OUTPUT_UNITS = ("N.m", "rad/s", "N.m", "N.m", "rad")

#: The nominal model's parameters (Table 2), shared by the TSMC and TSMC-NDO FMUs.
NOMINAL_DOCS = {
    "mw": ("kg", "Nominal wheel mass, Table 2"),
    "Iw": ("kg.m2", "Nominal wheel moment of inertia, Table 2"),
    "r": ("m", "Nominal wheel radius, Table 2"),
    "mb": ("kg", "Nominal body mass mb^, Table 2"),
    "Ib": ("kg.m2", "Nominal body moment of inertia Ib^, Table 2"),
    "l": ("m", "Nominal axle to centre of gravity l^, Table 2"),
    "g": ("m/s2", "Gravitational acceleration in Gb^ = mb^ g l^, eq. (3)"),
}


class ControllerSlave(MwipSlave):
    """Base of the controller FMUs: a core :class:`~mwip.core.components.SampledController` behind the common I/O.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._inputs = list(PAPER_INITIAL_STATE)
        self._step_warned = False

    def declare_nominal(self) -> None:
        """Declare the nominal-model parameters of :data:`NOMINAL_DOCS`."""
        for name, (unit, text) in NOMINAL_DOCS.items():
            self.parameter(name, getattr(NOMINAL, name), unit, text)

    def nominal(self) -> MwipParams:
        """The nominal model from the parameters (no friction: it is part of the lumped disturbance).

        Returns
        -------
        MwipParams
            The model.
        """
        return nominal_model(self.params)

    def declare_io(self, input_texts: Sequence[str], output_texts: Sequence[str], feedthrough: Sequence[str]) -> None:
        """Declare the four inputs and five outputs.

        Parameters
        ----------
        input_texts : sequence of str
            Descriptions of the inputs, citing the paper.
        output_texts : sequence of str
            Descriptions of the outputs.
        feedthrough : sequence of str
            The inputs the outputs depend on at the same instant.
        """
        for i, (name, unit, text) in enumerate(zip(INPUTS, INPUT_UNITS, input_texts)):
            self.input(
                name,
                unit,
                f"{text}; start: the paper's initial state; its value at exitInitializationMode is x(0)",
                (lambda i=i: self._inputs[i]),
                (lambda v, i=i: self._set_input(i, v)),
            )
        for i, (name, unit, text) in enumerate(zip(OUTPUTS, OUTPUT_UNITS, output_texts)):
            self.output(name, unit, text, (lambda i=i: self.core.outputs()[i]), depends_on=feedthrough)

    def _set_input(self, index: int, value: float) -> None:
        self._inputs[index] = value
        if self._core is not None:
            self._core.set_input(index, value)

    def adapter_state(self) -> dict:
        """The held inputs and whether the step warning has been logged.

        Returns
        -------
        dict
            JSON-serialisable values.
        """
        return {"inputs": list(self._inputs), "step_warned": self._step_warned}

    def restore_adapter_state(self, state: dict) -> None:
        """Restore the held inputs.

        Parameters
        ----------
        state : dict
            A value of :meth:`adapter_state`.
        """
        self._inputs = [float(x) for x in state["inputs"]]
        self._step_warned = bool(state["step_warned"])

    def exit_initialization_mode(self) -> None:
        """Check the parameters, then freeze the initial values from the inputs held now.

        FMI fixes initial values in Initialization Mode: the cubic of eq. (33)
        and the observer's ``z(0)`` come from the inputs as they are at
        ``fmi2ExitInitializationMode`` (their start values unless the master
        has set them).
        """
        super().exit_initialization_mode()
        if self._core is not None:
            try:
                self._core.start()
            except Exception as exc:
                self._problems = [f"starting the controller failed: {exc!r}"]
                self.log(f"{self._problems[0]}\n{traceback.format_exc()}", Fmi2Status.error)

    #: The largest communication step [s] found stable on the paper's scenario (``mwip-cosim paper``
    #: bisects it); None where none is documented. A larger step logs a warning, once.
    max_stable_step: float | None = None

    def step(self, current_time: float, step_size: float) -> bool:
        """Move the controller to ``current_time + step_size``."""
        if self.max_stable_step is not None and step_size > self.max_stable_step and not self._step_warned:
            self._step_warned = True
            self.log(
                f"communication step h = {step_size!r} s exceeds {self.max_stable_step!r} s, the largest step found "
                "stable on the paper's scenario: the closed loop may be unstable",
                Fmi2Status.warning,
            )
        self.core.step(current_time, step_size)
        return True
