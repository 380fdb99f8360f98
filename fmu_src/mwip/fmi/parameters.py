"""The FMUs' parameters: declared from data, fixed after initialization, checked at exitInitializationMode.

The parameters live in a dict, :attr:`ParameterStore.params`; the core
object (:mod:`mwip.core.components`) is rebuilt from it lazily when one
changes, so values set in initialization mode are seen by the outputs read
in initialization mode. pythonfmu does not enforce variability: a change
after initialization is refused here. The checks are
:data:`mwip.core.validation.PROBLEMS` of the model, the same ones the CLI
runs before a run; an FMU with invalid parameters refuses to step.
"""

from __future__ import annotations

import traceback
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

from ..core.validation import PROBLEMS
from .pythonfmu_api import Fmi2Causality, Fmi2Status, Fmi2Variability

T = TypeVar("T")


class ParameterError(ValueError):
    """The parameters are out of range: the core object cannot be built."""


def start_values(start: Any) -> Mapping[str, float]:
    """The start values of a parameter group: a mapping as it is, a dataclass (params, gains) by its fields.

    Parameters
    ----------
    start : mapping or dataclass instance
        E.g. :data:`mwip.core.params.TRUE`, or ``{"max_substep": 1e-3}``.

    Returns
    -------
    mapping
        Value by parameter name.
    """
    if isinstance(start, Mapping):
        return start
    return {name: getattr(start, name) for name in start.__dataclass_fields__}


class ParameterStore:
    """Fixed Real parameters, the core object built from them, and their check (a mixin of the FMUs).

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave`.
    """

    #: The FMU's parameters, declared in this order: pairs of start values (a dataclass instance of
    #: :mod:`mwip.core.params`, or a mapping) and descriptions by name, each ending in its unit in
    #: brackets. A description names a parameter; the start values may hold more (the nominal model
    #: has no friction parameters).
    parameter_groups: ClassVar[tuple[tuple[Any, Mapping[str, str]], ...]] = ()

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.params: dict[str, float] = {}
        self._core: Any = None
        self._initialized = False
        self._problems: list[str] = []
        self.start_time = 0.0
        for start, descriptions in self.parameter_groups:
            values = start_values(start)
            for name, description in descriptions.items():
                self.parameter(name, values[name], description)

    def parameter(self, name: str, value: float, description: str) -> None:
        """Declare a fixed Real parameter.

        Parameters
        ----------
        name : str
            Variable name.
        value : float
            Default (start) value.
        description : str
            Description citing the paper's equation or table, ending in its unit, e.g. ``"... Table 2 [kg]"``.
        """
        self.params[name] = float(value)
        self.declare(
            name,
            description,
            Fmi2Causality.parameter,
            Fmi2Variability.fixed,
            lambda: self.params[name],
            # Unguarded: it only compares and stores (the runtime hands over Python floats).
            lambda value: self._set_parameter(name, value),
        )

    def _set_parameter(self, name: str, value: float) -> None:
        if self._initialized:
            self.log(
                f"parameter {name} is fixed: it cannot change after initialization (kept {self.params[name]!r})",
                Fmi2Status.error,
            )
            return
        self.params[name] = float(value)
        self._core = None

    def from_params(self, cls: type[T]) -> T:
        """Build a dataclass of :mod:`mwip.core.params` from the parameters of its fields' names.

        Parameters
        ----------
        cls : type
            E.g. :class:`~mwip.core.params.TsmcNdoGains`.

        Returns
        -------
        object
            The instance.
        """
        p = self.params
        return cls(**{name: p[name] for name in cls.__dataclass_fields__})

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
                # Before initialization outputs may be read many times: log a set of problems once.
                # exitInitializationMode logs them again, since its status must say so.
                if problems != self._problems:
                    for problem in problems:
                        self.log(problem, Fmi2Status.error)
                self._problems = problems
                raise ParameterError("; ".join(problems))
            self._problems = []
            self._core = self.build_core()
        return self._core

    def build_core(self) -> Any:
        """Build the core object from :attr:`params`; subclasses override."""
        raise NotImplementedError

    def check_parameters(self) -> list[str]:
        """Return the problems with the current parameters (empty: valid).

        The checks are :data:`mwip.core.validation.PROBLEMS` of this model,
        the same ones the CLI runs before a run.

        Returns
        -------
        list of str
            One readable line per problem, naming the parameter, its value and the allowed range.
        """
        return PROBLEMS[type(self).__name__](self.params)

    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        """Record the start time (fmi2SetupExperiment).

        Parameters
        ----------
        start_time : float
            Start time [s]; the core object starts there.
        stop_time : float or None
            Unused.
        tolerance : float or None
            Unused.
        """
        self.start_time = start_time
        self._core = None

    def exit_initialization_mode(self) -> None:
        """Check the parameters and freeze them (fmi2ExitInitializationMode).

        Every problem found by :meth:`check_parameters` is logged with the
        error status; the FMU then refuses to step.
        """
        try:
            self._core = None  # rebuild and check with the final parameters
            self._problems = []
            self.core  # noqa: B018
        except ParameterError:
            pass  # logged (just now: the problems were cleared); do_step refuses
        except Exception as exc:
            # Not left to the runtime: the problem must stay, so that do_step refuses.
            self._problems = [f"building the model failed: {exc!r}"]
            self.log(f"{self._problems[0]}\n{traceback.format_exc()}", Fmi2Status.error)
        self._initialized = True
