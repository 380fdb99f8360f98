"""The common base of the MWIP FMUs: a thin facade over a core object, composed of one mixin per concern.

A subclass lists its parameters in :attr:`~.parameters.ParameterStore.parameter_groups`,
declares its inputs and outputs with :meth:`~.variables.Variables.input` and
:meth:`~.variables.Variables.output`, builds its core object (:mod:`mwip.core.components`)
in ``build_core`` and steps it in ``step``. The concerns:

- :mod:`.variables`: declaring variables; units, ``<UnitDefinitions>`` and output dependencies in the
  model description;
- :mod:`.parameters`: the parameter store, fixed after initialization, checked at exitInitializationMode;
- :mod:`.guard`: getters, setters and steps that log a failure and fall back, never crash;
- :mod:`.state`: FMU state get/set/serialise, with the core object's hidden state.
"""

from __future__ import annotations

from ..core.params import PAPER_STEP, PAPER_STOP_TIME
from .guard import GuardedAccess
from .parameters import ParameterStore
from .pythonfmu_api import DefaultExperiment, Fmi2Slave
from .state import FmuState
from .variables import Variables


class MwipSlave(GuardedAccess, FmuState, ParameterStore, Variables, Fmi2Slave):
    """Base class of the MWIP FMUs (FMI 2.0 co-simulation, pythonfmu).

    Mixins, not helper objects: the runtime binds the FMI methods once, and
    each call reaches the parameters and the core object without a detour.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime.
    """

    author = "mwip-cosim developers"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=PAPER_STOP_TIME, step_size=PAPER_STEP)

    def output_values(self) -> tuple[float, ...]:
        """The core object's outputs now (``outputs()`` of :mod:`mwip.core.components`), built if needed.

        Returns
        -------
        tuple of float
            In the order of the FMU's outputs.

        Raises
        ------
        ParameterError
            If the parameters are invalid (the guarded path of :mod:`.guard` reports it).
        """
        core = self._core
        if core is None:
            core = self.core
        return core.outputs()
