"""What the three controller FMUs share: the same inputs and outputs, and the nominal model.

A user swaps ``TsmcNdoController.fmu``, ``TsmcController.fmu`` and
``LqrController.fmu`` without touching the connections: inputs
``theta_w, omega_w, theta_b, omega_b`` (start values: the paper's initial
state), outputs ``u, S, tau_d1_hat, tau_d2_hat, v``.
"""

from __future__ import annotations

import traceback
from typing import Any, ClassVar

from ..core.params import PAPER_INITIAL_STATE, STATE, MwipParams
from ..core.validation import nominal_model
from .pythonfmu_api import Fmi2Status
from .slave import MwipSlave
from .variables import STATE_UNITS

OUTPUTS = ("u", "S", "tau_d1_hat", "tau_d2_hat", "v")
OUTPUT_UNITS = ("N.m", "rad/s", "N.m", "N.m", "rad")
#: What makes each output: a law without it leaves the output at 0 (``None`` in its ``output_texts``).
OUTPUT_SOURCES = (
    "control law",
    "sliding surface, eq. (23)",
    "disturbance observer, eq. (13)",
    "disturbance observer, eq. (13)",
    "augmenting function, eq. (32)",
)

#: The nominal model's parameters (Table 2) by name, as the TSMC and TSMC-NDO FMUs describe them.
NOMINAL_DESCRIPTIONS = {
    "mw": "Nominal wheel mass, Table 2 [kg]",
    "Iw": "Nominal wheel moment of inertia, Table 2 [kg.m2]",
    "r": "Nominal wheel radius, Table 2 [m]",
    "mb": "Nominal body mass mb^, Table 2 [kg]",
    "Ib": "Nominal body moment of inertia Ib^, Table 2 [kg.m2]",
    "l": "Nominal axle to centre of gravity l^, Table 2 [m]",
    "g": "Gravitational acceleration in Gb^ = mb^ g l^, eq. (3) [m/s2]",
}


class ControllerSlave(MwipSlave):
    """Base of the controller FMUs: a core :class:`~mwip.core.components.SampledController` behind the common I/O.

    A controller FMU states its interface as data: ``parameter_groups``, and
    the texts of the inputs (the plant's state, :data:`mwip.core.params.STATE`)
    and of the outputs (:data:`OUTPUTS`) in :attr:`input_texts`,
    :attr:`output_texts`, with the inputs every output depends on at the same
    instant in :attr:`feedthrough`.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime.
    """

    #: The law's name in the texts of the outputs it does not compute.
    law: ClassVar[str]
    #: What the law makes of each input and output, citing the paper (no unit: the interface has them);
    #: None for an output the law does not compute (it reads 0).
    input_texts: ClassVar[tuple[str, str, str, str]]
    output_texts: ClassVar[tuple[str | None, str | None, str | None, str | None, str | None]]
    #: The inputs the outputs depend on at the same instant.
    feedthrough: ClassVar[tuple[str, ...]]

    #: The largest communication step [s] found stable on the paper's scenario (``mwip-cosim paper``
    #: bisects it); None where none is documented. A larger step logs a warning, once.
    max_stable_step: ClassVar[float | None] = None

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._step_warned = False
        for name, unit, text, start in zip(STATE, STATE_UNITS, self.input_texts, PAPER_INITIAL_STATE):
            self.input(
                name,
                f"{text}; start: the paper's initial state; x(0) is its value at exitInitializationMode, or, if all "
                f"four inputs were 0 there, their first values not all 0 set before the first doStep ends [{unit}]",
                start,
            )
        # The order of SampledController.outputs().
        for name, unit, text, source in zip(OUTPUTS, OUTPUT_UNITS, self.output_texts, OUTPUT_SOURCES):
            if text is None:
                text = f"Always 0: the {self.law} has no {source} (uniform controller interface)"
            self.output(name, f"{text} [{unit}]", depends_on=self.feedthrough)

    def nominal(self) -> MwipParams:
        """The nominal model from the parameters (no friction: it is part of the lumped disturbance).

        Returns
        -------
        MwipParams
            The model.
        """
        return nominal_model(self.params)

    def sampling(self) -> dict[str, Any]:
        """The core controller's start: the start time and the inputs held now.

        Returns
        -------
        dict
            ``start_time`` and ``inputs``, keyword arguments of the core controllers.
        """
        return {"start_time": self.start_time, "inputs": tuple(self._inputs)}

    def inputs_changed(self, positions: list[int], values: list[float]) -> None:
        """Hand the inputs to the core controller, if it is built.

        Parameters
        ----------
        positions : list of int
            Positions in :data:`mwip.core.params.STATE`.
        values : list of float
            Finite values [rad, rad/s].
        """
        core = self._core
        if core is not None:
            core.set_inputs(positions, values)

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
