"""The common base of the MWIP FMUs: a thin facade over a core object.

A subclass declares its variables with :meth:`MwipSlave.parameter`,
:meth:`MwipSlave.input` and :meth:`MwipSlave.output`, builds its core object
(:mod:`mwip.core.components`) in :meth:`MwipSlave.build_core` and steps it in
:meth:`MwipSlave.step`. The base class

- keeps parameters in a dict and rebuilds the core object lazily when one
  changes, so values set in initialization mode are seen by the outputs read
  in initialization mode;
- refuses to change parameters after initialization (pythonfmu does not
  enforce variability);
- checks the parameters at ``exitInitializationMode`` and logs every problem
  with the error status; an FMU with invalid parameters refuses to step;
- never lets a Python exception reach pythonfmu: every getter and every step
  is guarded, logs the exception with its traceback and returns a fallback
  value or a failed step.

Why no exception may escape: pythonfmu 0.7 turns it into fmi2Fatal, and its
handler releases the slave's class, instance and log queue without clearing
the pointers, so the instance's destructor releases them a second time and
the host process crashes later, in the garbage collector. pythonfmu gives a
Python slave no way to return fmi2Error from ``exitInitializationMode``, so an
invalid parameter is reported by an error-status log message there and by
fmi2Discard from the next ``fmi2DoStep``.
- writes units, ``<UnitDefinitions>`` and output dependencies into the model
  description.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable, Sequence
from typing import Any
from xml.etree.ElementTree import Element

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status

from .variables import Boolean, Real, unit_definitions


class ParameterError(ValueError):
    """The parameters are out of range: the core object cannot be built."""


class MwipSlave(Fmi2Slave):
    """Base class of the MWIP FMUs (FMI 2.0 co-simulation, pythonfmu).

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime.
    """

    author = "mwip-cosim developers"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=30.0, step_size=1e-3)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.params: dict[str, float] = {}
        self._core: Any = None
        self._initialized = False
        self._problems: list[str] = []
        self.start_time = 0.0

    # -- declaration helpers -------------------------------------------------

    def parameter(self, name: str, value: float, unit: str, description: str) -> None:
        """Declare a fixed Real parameter.

        Parameters
        ----------
        name : str
            Variable name.
        value : float
            Default (start) value.
        unit : str
            Unit, see :data:`~.variables.UNITS`.
        description : str
            Description citing the paper's equation or table.
        """
        self.params[name] = float(value)
        self.register_variable(
            Real(
                name,
                unit,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description=f"{description} [{unit}]",
                getter=lambda: self.params[name],
                setter=lambda v: self._set_parameter(name, v),
            )
        )

    def input(
        self, name: str, unit: str, description: str, getter: Callable[[], float], setter: Callable[[float], None]
    ) -> None:
        """Declare a continuous Real input.

        Parameters
        ----------
        name : str
            Variable name.
        unit : str
            Unit.
        description : str
            Description citing the paper.
        getter, setter : callable
            Access to the value.
        """
        self.register_variable(
            Real(
                name,
                unit,
                causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                description=f"{description} [{unit}]",
                getter=getter,
                setter=setter,
            )
        )

    def output(
        self,
        name: str,
        unit: str | None,
        description: str,
        getter: Callable[[], Any],
        depends_on: Sequence[str],
    ) -> None:
        """Declare an output with ``initial="exact"`` and its dependencies.

        Parameters
        ----------
        name : str
            Variable name.
        unit : str or None
            Unit; None declares a Boolean.
        description : str
            Description citing the paper.
        getter : callable
            Returns the current value.
        depends_on : sequence of str
            Inputs it depends on at the same instant (empty: none).
        """
        getter = self._guarded(name, getter)
        if unit is None:
            var = Boolean(
                name,
                depends_on=depends_on,
                causality=Fmi2Causality.output,
                variability=Fmi2Variability.discrete,
                initial=Fmi2Initial.exact,
                description=description,
                getter=getter,
            )
        else:
            var = Real(
                name,
                unit,
                depends_on=depends_on,
                causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.exact,
                description=f"{description} [{unit}]",
                getter=getter,
            )
        self.register_variable(var)

    # -- the core object -----------------------------------------------------

    @property
    def core(self) -> Any:
        """The core object, rebuilt from the parameters when one has changed.

        Raises
        ------
        ParameterError
            If :meth:`check_parameters` finds a problem (each is logged once).
        """
        if self._core is None:
            problems = self.check_parameters()
            if problems:
                if problems != self._problems:
                    for problem in problems:
                        self.log(problem, Fmi2Status.error)
                self._problems = problems
                raise ParameterError("; ".join(problems))
            self._problems = []
            self._core = self.build_core()
        return self._core

    def _guarded(self, name: str, getter: Callable[[], Any]) -> Callable[[], Any]:
        """Wrap an output getter: on any exception, log it and return the last good value."""
        last: list[Any] = [None]

        def guarded() -> Any:
            try:
                last[0] = getter()
            except ParameterError:
                pass  # already logged by ``core``
            except Exception as exc:
                self.log(f"reading {name} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)
            return 0.0 if last[0] is None else last[0]

        return guarded

    def build_core(self) -> Any:
        """Build the core object from :attr:`params`; subclasses override."""
        raise NotImplementedError

    def check_parameters(self) -> list[str]:
        """Return the problems with the current parameters (empty: valid).

        The base check: every parameter is finite. Subclasses extend it.

        Returns
        -------
        list of str
            One readable line per problem, naming the parameter.
        """
        return [
            f"parameter {name} = {value!r} is not finite"
            for name, value in self.params.items()
            if not math.isfinite(value)
        ]

    def step(self, current_time: float, step_size: float) -> bool:
        """Advance the core object; subclasses override.

        Parameters
        ----------
        current_time : float
            Communication point [s].
        step_size : float
            Communication step [s].

        Returns
        -------
        bool
            False to report that the step failed.
        """
        raise NotImplementedError

    def _set_parameter(self, name: str, value: float) -> None:
        if self._initialized:
            self.log(
                f"parameter {name} is fixed: it cannot change after initialization (kept {self.params[name]!r})",
                Fmi2Status.error,
            )
            return
        self.params[name] = float(value)
        self._core = None

    # -- FMI callbacks ---------------------------------------------------------

    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        """Record the start time (fmi2SetupExperiment)."""
        self.start_time = start_time
        self._core = None

    def exit_initialization_mode(self) -> None:
        """Check the parameters and freeze them (fmi2ExitInitializationMode).

        Every problem found by :meth:`check_parameters` is logged with the
        error status; the FMU then refuses to step.
        """
        try:
            self.core  # noqa: B018 - build it now, with the final parameters
        except ParameterError:
            pass  # logged; do_step refuses
        except Exception as exc:
            self._problems = [f"building the model failed: {exc!r}"]
            self.log(f"{self._problems[0]}\n{traceback.format_exc()}", Fmi2Status.error)
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance one communication step (fmi2DoStep).

        Any exception is logged with its traceback and reported as a failed
        step (fmi2Discard in pythonfmu), never as a crash of the host.
        """
        if self._problems:
            self.log(f"cannot step: invalid parameters: {'; '.join(self._problems)}", Fmi2Status.error)
            return False
        try:
            return self.step(current_time, step_size)
        except Exception as exc:
            self.log(
                f"doStep(t={current_time!r}, h={step_size!r}) failed: {exc!r}\n{traceback.format_exc()}",
                Fmi2Status.error,
            )
            return False

    # -- FMU state (fmi2GetFMUstate, fmi2SetFMUstate, serialisation) -------------

    def adapter_state(self) -> dict[str, Any]:
        """The adapter's own hidden values (held inputs, flags); subclasses extend it.

        Returns
        -------
        dict
            JSON-serialisable values.
        """
        return {}

    def restore_adapter_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`adapter_state` returned.

        Parameters
        ----------
        state : dict
            A value of :meth:`adapter_state`, possibly through JSON.
        """

    def _get_fmu_state(self) -> dict[str, Any]:
        """Everything the trajectory depends on, as plain JSON-serialisable data.

        pythonfmu's default covers the registered variables only; the core
        object's hidden state (the plant's state and fall time, the observer
        state ``z``, the latched cubic, the last sample) is here too, so a
        restore reproduces the trajectory bit for bit. Floats survive JSON
        exactly (``repr`` round-trips).
        """
        try:
            return {
                "source": self._source(),
                "params": dict(self.params),
                "initialized": self._initialized,
                "problems": list(self._problems),
                "start_time": self.start_time,
                "adapter": self.adapter_state(),
                "core": None if self._core is None else self._core.snapshot(),
            }
        except Exception as exc:
            self.log(f"fmi2GetFMUstate failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)
            return {"invalid": repr(exc)}

    def _source(self) -> str:
        # The bundled package's name carries the model and the hash of the sources.
        return f"{type(self).__module__.split('.')[0]}.{type(self).__name__}"

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        """Restore a state of :meth:`_get_fmu_state` (possibly deserialised)."""
        try:
            if "invalid" in state:
                raise ValueError(f"the state was not captured: {state['invalid']}")
            if state.get("source") != self._source():
                raise ValueError(f"the state comes from {state.get('source')!r}, not from this FMU ({self._source()})")
            self.params = {name: float(value) for name, value in state["params"].items()}
            self._initialized = bool(state["initialized"])
            self._problems = list(state["problems"])
            self.start_time = float(state["start_time"])
            self.restore_adapter_state(state["adapter"])
            self._core = None
            if state["core"] is not None:
                core = self.build_core()
                core.restore(state["core"])
                self._core = core
        except Exception as exc:
            self.log(f"fmi2SetFMUstate failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)

    # -- model description -----------------------------------------------------

    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """Model description with units, ``<UnitDefinitions>`` and dependencies.

        Parameters
        ----------
        model_options : dict, optional
            pythonfmu's capability flags.

        Returns
        -------
        xml.etree.ElementTree.Element
            The ``fmiModelDescription`` root.
        """
        root = super().to_xml(model_options or {})
        used = {v.unit for v in self.vars.values() if getattr(v, "unit", None)}
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, unit_definitions(used))
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        outputs = root.find("ModelStructure/Outputs")
        for unknown in list(outputs):
            var = list(self.vars.values())[int(unknown.get("index")) - 1]
            if var.depends_on is not None:
                unknown.set("dependencies", " ".join(str(index[name]) for name in var.depends_on))
        return root
