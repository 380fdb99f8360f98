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
- guards every getter and every step: a failure logs the exception with
  its traceback (naming the variable or the call) and returns a fallback
  value or a failed step;
- writes units, ``<UnitDefinitions>`` and output dependencies into the model
  description.

The status of each FMI call is what the FMU's runtime
(``src/mwip_cosim/runtime/fmi2_python.c``) makes of it: the highest status
logged during the call, combined with what the method returns. A logged
error is fmi2Error; so is an exception that escapes.
"""

from __future__ import annotations

import json
import math
import traceback
from collections.abc import Callable, Sequence
from typing import Any
from xml.etree.ElementTree import Element

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean as _Boolean
from pythonfmu.variables import Integer as _Integer
from pythonfmu.variables import Real as _Real
from pythonfmu.variables import String as _String

from ..core.validation import PROBLEMS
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
        self._unavailable: list[str] = []
        self._raw_getters: dict[str, Callable[[], Any]] = {}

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
                setter=self._guarded_parameter(name),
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
                setter=self._guarded_input(name, getter, setter),
            )
        )

    def _guarded_input(
        self, name: str, getter: Callable[[], float], setter: Callable[[float], None]
    ) -> Callable[[float], None]:
        """Wrap an input setter: a non-finite value is refused (error status), an exception is logged."""

        def guarded(value: float) -> None:
            try:
                if not math.isfinite(value):
                    self.log(
                        f"input {name} = {value!r} refused: allowed finite values; kept {getter()!r}",
                        Fmi2Status.error,
                    )
                    return
                setter(value)
            except Exception as exc:
                self.log(f"setting {name} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)

        return guarded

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
        self._raw_getters[name] = getter  # the fast paths of get_real/get_boolean call it unguarded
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

    def _guarded(self, name: str, getter: Callable[[], Any]) -> Callable[[], Any]:
        """Wrap an output getter: when the value cannot be computed, or is not finite, read 0.0 with fmi2Error.

        0.0 (no torque, for ``u``) rather than a last good value: a fallback
        that depends on history would be hidden state that no FMU state
        captures.
        """

        def guarded() -> Any:
            try:
                value = getter()
            except ParameterError:
                self._unavailable.append(name)  # reported once per FMI call, by get_real / get_boolean
                return 0.0
            except Exception as exc:
                self.log(f"reading {name} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)
                return 0.0
            if isinstance(value, float) and not math.isfinite(value):
                self.log(
                    f"output {name} = {value!r} is not finite (inputs out of the model's range?); read as 0.0",
                    Fmi2Status.error,
                )
                return 0.0
            return value

        return guarded

    # pythonfmu's accessors raise a bare TypeError/KeyError on an unknown value reference, a wrong
    # type or a variable with no setter (an output). These log what the host got wrong instead.

    def _get(self, kind: str, cls: type, vrs: list[int], convert: Callable[[Any], Any], default: Any) -> list[Any]:
        self._unavailable = []
        values, bad = [], []
        try:
            for vr in vrs:
                var = self.vars.get(vr)
                if not isinstance(var, cls):
                    bad.append(vr)
                    values.append(default)
                else:
                    values.append(convert(var.getter()))
        except KeyboardInterrupt:
            self._interrupted(f"fmi2Get{kind}")
            values += [default] * (len(vrs) - len(values))
        except Exception as exc:
            self.log(f"fmi2Get{kind} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)
            values += [default] * (len(vrs) - len(values))
        if bad:
            self.log(f"fmi2Get{kind}: no {kind} variable has value reference {bad}", Fmi2Status.error)
        self._report_unavailable()
        return values

    def _set(self, kind: str, cls: type, vrs: list[int], values: list[Any]) -> None:
        try:
            for vr, value in zip(vrs, values):
                var = self.vars.get(vr)
                if not isinstance(var, cls):
                    self.log(f"fmi2Set{kind}: no {kind} variable has value reference {vr}", Fmi2Status.error)
                elif var.setter is None:
                    self.log(f"{var.name} is an {var.causality.name}: it cannot be set", Fmi2Status.error)
                else:
                    var.setter(value)
        except KeyboardInterrupt:
            self._interrupted(f"fmi2Set{kind}")
        except Exception as exc:
            self.log(f"fmi2Set{kind} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)

    def _fast_tables(self) -> tuple[dict, dict, dict]:
        """Value reference to unguarded Real getter, guarded Real setter, unguarded Boolean getter; built once."""
        tables = self.__dict__.get("_tables")
        if tables is None:
            raw = self._raw_getters
            reals = [(vr, var) for vr, var in self.vars.items() if isinstance(var, _Real)]
            flags = [(vr, var) for vr, var in self.vars.items() if isinstance(var, _Boolean)]
            tables = (
                {vr: raw.get(var.name, var.getter) for vr, var in reals},
                {vr: var.setter for vr, var in reals if var.setter is not None},
                {vr: raw.get(var.name, var.getter) for vr, var in flags},
            )
            self._tables = tables
        return tables

    def get_real(self, vrs: list[int]) -> list[float]:
        """fmi2GetReal; outputs that need the model while its parameters are invalid read 0.0, with fmi2Error.

        The fast path calls the getters unguarded, once for the whole list;
        if anything goes wrong (an unknown value reference, an exception, a
        non-finite value) the slow, guarded path reads the list again and
        reports what went wrong. The getters only read, so reading twice is
        harmless.
        """
        try:
            getters = self._fast_tables()[0]
            values = [getters[vr]() for vr in vrs]
            if all(map(math.isfinite, values)):
                return values
        except KeyboardInterrupt:
            self._interrupted("fmi2GetReal")
            return [0.0] * len(vrs)
        except Exception:  # noqa: S110 - reported by the guarded path below
            pass
        return self._get("Real", _Real, vrs, float, 0.0)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        """fmi2GetBoolean, as :meth:`get_real`."""
        try:
            getters = self._fast_tables()[2]
            return [bool(getters[vr]()) for vr in vrs]
        except KeyboardInterrupt:
            self._interrupted("fmi2GetBoolean")
            return [False] * len(vrs)
        except Exception:  # noqa: S110 - reported by the guarded path below
            return self._get("Boolean", _Boolean, vrs, bool, False)

    def get_integer(self, vrs: list[int]) -> list[int]:
        """fmi2GetInteger (these FMUs have no Integer variable)."""
        return self._get("Integer", _Integer, vrs, int, 0)

    def get_string(self, vrs: list[int]) -> list[str]:
        """fmi2GetString (these FMUs have no String variable)."""
        return self._get("String", _String, vrs, str, "")

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """fmi2SetReal; a value reference that is not a settable Real is refused with fmi2Error.

        The setters are guarded; on an unknown value reference or an output
        the slow path sets everything again (setting is idempotent) and
        reports the culprit.
        """
        try:
            setters = self._fast_tables()[1]
            for vr, value in zip(vrs, values):
                setters[vr](value)
        except KeyError:
            self._set("Real", _Real, vrs, values)
        except KeyboardInterrupt:
            self._interrupted("fmi2SetReal")

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        """fmi2SetBoolean, as :meth:`set_real`."""
        self._set("Boolean", _Boolean, vrs, values)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        """fmi2SetInteger, as :meth:`set_real`."""
        self._set("Integer", _Integer, vrs, values)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        """fmi2SetString, as :meth:`set_real`."""
        self._set("String", _String, vrs, values)

    def _report_unavailable(self) -> None:
        if self._unavailable:
            self.log(
                f"{', '.join(self._unavailable)} read as 0.0: the model cannot be built from invalid parameters "
                f"({'; '.join(self._problems)})",
                Fmi2Status.error,
            )
            self._unavailable = []

    def _interrupted(self, call: str) -> None:
        """Ctrl-C reached the FMU's Python code: the call fails with fmi2Error and says why.

        In a Python host, SIGINT raises KeyboardInterrupt in whatever Python
        code runs, often the FMU's (the runtime holds SIGINT back only during
        the long calls). Re-raised, it would land in the FMU's own code again.
        The host learns of it from the status and the message (our master
        takes Ctrl-C itself, between steps).
        """
        self.log(f"{call} interrupted (SIGINT): the call was not completed", Fmi2Status.error)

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

    def _guarded_parameter(self, name: str) -> Callable[[float], None]:
        def guarded(value: float) -> None:
            try:
                self._set_parameter(name, value)
            except Exception as exc:
                self.log(f"setting {name} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)

        return guarded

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
            self._core = None  # rebuild and check with the final parameters
            self._problems = []
            self.core  # noqa: B018
        except ParameterError:
            pass  # logged (just now: the problems were cleared); do_step refuses
        except Exception as exc:
            self._problems = [f"building the model failed: {exc!r}"]
            self.log(f"{self._problems[0]}\n{traceback.format_exc()}", Fmi2Status.error)
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance one communication step (fmi2DoStep).

        A step size that is not finite and > 0 is refused; any exception is
        logged with its traceback. Both are a failed step: fmi2Error, never a
        crash of the host.
        """
        if self._problems:
            self.log(f"cannot step: invalid parameters: {'; '.join(self._problems)}", Fmi2Status.error)
            return False
        if not (math.isfinite(step_size) and step_size > 0.0 and math.isfinite(current_time)):
            self.log(
                f"doStep(t={current_time!r}, h={step_size!r}) refused: the communication step must be finite "
                "and > 0, the time finite",
                Fmi2Status.error,
            )
            return False
        try:
            return self.step(current_time, step_size)
        except KeyboardInterrupt:
            self._interrupted("doStep")
            return False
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

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        """Serialise a state (fmi2SerializeFMUstate): JSON, exact for floats."""
        try:
            return json.dumps(state).encode("utf-8")
        except Exception as exc:  # a class-level callback: no logger, so the restore reports it
            return json.dumps({"invalid": f"cannot serialise the state: {exc!r}"}).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        """Deserialise a state (fmi2DeSerializeFMUstate); bytes that are not a state restore to an error."""
        try:
            state = json.loads(data.decode("utf-8"))
            if not isinstance(state, dict):
                raise TypeError(f"a {type(state).__name__}, not an object")
            return state
        except Exception as exc:
            return {"invalid": f"the bytes are not a serialised state ({exc!r})"}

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
