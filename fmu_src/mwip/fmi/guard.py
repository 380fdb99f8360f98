"""The guard of the FMUs' getters, setters and steps: a failure is a logged fmi2Error, never a crash or a NaN.

A getter that fails, or reads a value that is not finite, reads 0.0 and
logs why with its traceback; a non-finite input is refused; a step that
fails logs the exception with its traceback and fails. pythonfmu's
accessors raise a bare TypeError/KeyError on an unknown value reference, a
wrong type or a variable with no setter (an output); the accessors here log
what the host got wrong instead.

The status of each FMI call is what the FMU's runtime
(``src/mwip_cosim/runtime/fmi2_python.c``) makes of it: the highest status
logged during the call, combined with what the method returns. A logged
error is fmi2Error; so is an exception that escapes (the runtime logs it
with its traceback, KeyboardInterrupt included, and clears it), which is
why the accessors below do not catch what they cannot explain better.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable
from functools import partialmethod
from typing import Any

from .fast import read, write
from .parameters import ParameterError
from .pythonfmu_api import Boolean as _Boolean
from .pythonfmu_api import Fmi2Status
from .pythonfmu_api import Integer as _Integer
from .pythonfmu_api import Real as _Real
from .pythonfmu_api import String as _String


def guard_getter(slave: Any, name: str, getter: Callable[[], Any]) -> Callable[[], Any]:
    """Wrap an output getter: when the value cannot be computed, or is not finite, read 0.0 with fmi2Error.

    0.0 (no torque, for ``u``) rather than a last good value: a fallback
    that depends on history would be hidden state that no FMU state
    captures.

    Parameters
    ----------
    slave : GuardedAccess
        The FMU, which logs.
    name : str
        The output's name, for the log.
    getter : callable
        Returns the value; may raise.

    Returns
    -------
    callable
        The guarded getter.
    """

    def guarded() -> Any:
        try:
            value = getter()
        except ParameterError:
            slave._unavailable.append(name)  # reported once per FMI call, by get_real / get_boolean
            return 0.0
        except Exception as exc:
            slave.log(f"reading {name} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)
            return 0.0
        if isinstance(value, float) and not math.isfinite(value):
            slave.log(
                f"output {name} = {value!r} is not finite (inputs out of the model's range?); read as 0.0",
                Fmi2Status.error,
            )
            return 0.0
        return value

    return guarded


def guard_input(slave: Any, name: str, getter: Callable[[], float], setter: Callable[[float], None]) -> Callable:
    """Wrap an input setter: a non-finite value is refused (error status), an exception is logged.

    Parameters
    ----------
    slave, name
        As for :func:`guard_getter`: the FMU and the input's name.
    getter, setter : callable
        Return the value held (a refused value leaves it) and set it (may raise).

    Returns
    -------
    callable
        The guarded setter.
    """

    def guarded(value: float) -> None:
        try:
            if not math.isfinite(value):
                slave.log(
                    f"input {name} = {value!r} refused: allowed finite values; kept {getter()!r}",
                    Fmi2Status.error,
                )
                return
            setter(value)
        except Exception as exc:
            slave.log(f"setting {name} failed: {exc!r}\n{traceback.format_exc()}", Fmi2Status.error)

    return guarded


class GuardedAccess:
    """fmi2Get/fmi2Set of every type and fmi2DoStep, guarded (a mixin of the FMUs).

    ``get_real`` and ``set_real`` take a fast path: one call of
    :meth:`~.variables.Variables.output_values` for all the outputs asked (:func:`.fast.read`), one
    :func:`.fast.write` and one :meth:`~.variables.Variables.inputs_changed` for all the inputs set,
    through the value-reference tables that :mod:`.variables` fills at declaration. Anything
    unusual (another variable, a value that is not finite, an exception) goes to the slow path,
    which reads or sets variable by variable through the guarded getters and setters, and reports
    what went wrong.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave`.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._unavailable: list[str] = []  # outputs read while the model cannot be built, this call

    def _get(self, cls: type, convert: Callable[[Any], Any], default: Any, vrs: list[int]) -> list[Any]:
        kind = cls.__name__  # Real, Integer, Boolean, String: as in the FMI call's name
        self._unavailable = []
        values, bad = [], []
        for vr in vrs:
            var = self.vars.get(vr)
            if not isinstance(var, cls):
                bad.append(vr)
                values.append(default)
            else:
                values.append(convert(var.getter()))  # guarded: never raises
        if bad:
            self.log(f"fmi2Get{kind}: no {kind} variable has value reference {bad}", Fmi2Status.error)
        if self._unavailable:
            self.log(
                f"{', '.join(self._unavailable)} read as 0.0: the model cannot be built from invalid parameters "
                f"({'; '.join(self._problems)})",
                Fmi2Status.error,
            )
            self._unavailable = []
        return values

    def _set(self, cls: type, vrs: list[int], values: list[Any]) -> None:
        kind = cls.__name__
        for vr, value in zip(vrs, values):
            var = self.vars.get(vr)
            if not isinstance(var, cls):
                self.log(f"fmi2Set{kind}: no {kind} variable has value reference {vr}", Fmi2Status.error)
            elif var.setter is None:
                self.log(f"{var.name} is an {var.causality.name}: it cannot be set", Fmi2Status.error)
            else:
                var.setter(value)

    def get_real(self, vrs: list[int]) -> list[float]:
        """fmi2GetReal; outputs that need the model while its parameters are invalid read 0.0, with fmi2Error.

        The fast path (:func:`.fast.read`) reads the outputs once for the whole list, unguarded. If
        anything goes wrong (a value reference that is no output, an exception, a value that is not
        finite) the slow, guarded path reads the list again and reports what went wrong. Reading only
        reads, so reading twice is harmless.

        Parameters
        ----------
        vrs : list of int
            Value references.

        Returns
        -------
        list of float
            The values.
        """
        try:
            return read(self.output_values(), self._output_index, vrs)
        except Exception:  # noqa: S110 - reported by the guarded path below
            return self._get(_Real, float, 0.0, vrs)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """fmi2SetReal; a value reference that is not a settable Real is refused with fmi2Error.

        The fast path (:func:`.fast.write`) holds finite input values at once and tells the
        adapter (:meth:`~.variables.Variables.inputs_changed`). Parameters, a value that is not
        finite (refused), an unknown value reference or an output go to the slow path, which sets
        variable by variable through the guarded setters and reports the culprit.

        Parameters
        ----------
        vrs : list of int
            Value references.
        values : list of float
            The values.
        """
        try:
            positions = write(self._inputs, self._input_index, vrs, values)
        except Exception:  # nothing was set: the guarded path sets what it may and reports the rest
            self._set(_Real, vrs, values)
        else:
            self.inputs_changed(positions, values)

    # These FMUs have no Integer or String variable and no Boolean input: the calls log that the
    # value references are not of the type (or not settable) and read zeros, False, "".
    get_boolean = partialmethod(_get, _Boolean, bool, False)
    get_integer = partialmethod(_get, _Integer, int, 0)
    get_string = partialmethod(_get, _String, str, "")
    set_boolean = partialmethod(_set, _Boolean)
    set_integer = partialmethod(_set, _Integer)
    set_string = partialmethod(_set, _String)

    def step(self, current_time: float, step_size: float) -> bool:
        """Advance the core object over the step that :meth:`do_step` has checked, and return False if it failed.

        Subclasses override; the arguments are those of :meth:`do_step` (``current_time``, ``step_size`` [s]).
        """
        raise NotImplementedError

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance one communication step (fmi2DoStep).

        Any exception is logged with its traceback: a failed step, fmi2Error,
        never a crash of the host. A step size that is not finite and > 0 never
        gets here: the runtime refuses it at the entry of fmi2DoStep, for every
        slave (``src/mwip_cosim/runtime/fmi2_python.c``).

        Parameters
        ----------
        current_time : float
            Communication point [s].
        step_size : float
            Communication step [s].

        Returns
        -------
        bool
            False if the step failed.
        """
        if self._problems:
            self.log(f"cannot step: invalid parameters: {'; '.join(self._problems)}", Fmi2Status.error)
            return False
        try:
            return self.step(current_time, step_size)
        except KeyboardInterrupt:
            # The runtime holds SIGINT back during doStep; this is for Python hosts that call the
            # slave directly, where the host learns of it from the status and the message.
            self.log("doStep interrupted (SIGINT): the call was not completed", Fmi2Status.error)
            return False
        except Exception as exc:
            self.log(
                f"doStep(t={current_time!r}, h={step_size!r}) failed: {exc!r}\n{traceback.format_exc()}",
                Fmi2Status.error,
            )
            return False
