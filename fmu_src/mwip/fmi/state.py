"""FMU state (fmi2GetFMUstate, fmi2SetFMUstate, serialisation) with the core object's hidden state.

pythonfmu's default covers the registered variables only; the state here
also holds the core object's hidden state (the plant's state and fall time,
the observer state ``z``, the latched cubic, the last sample) and the
adapter's own (:meth:`FmuState.adapter_state`), so a restore reproduces the
trajectory bit for bit. A state is plain JSON-serialisable data; floats
survive JSON exactly (``repr`` round-trips).

Capturing and serialising are not guarded: the runtime turns an exception
into fmi2Error with its traceback and hands out no state. Restoring is: a
state that does not fit logs ``fmi2SetFMUstate failed`` with the reason.
"""

from __future__ import annotations

import json
import traceback
from typing import Any

from .pythonfmu_api import Fmi2Status


class FmuState:
    """Get, set and (de)serialise the FMU state (a mixin of the FMUs)."""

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

    def _source(self) -> str:
        # The bundled package's name carries the model and the hash of the sources.
        return f"{type(self).__module__.split('.')[0]}.{type(self).__name__}"

    def _get_fmu_state(self) -> dict[str, Any]:
        """Everything the trajectory depends on, as plain JSON-serialisable data."""
        return {
            "source": self._source(),
            "params": dict(self.params),
            "initialized": self._initialized,
            "problems": list(self._problems),
            "start_time": self.start_time,
            "adapter": self.adapter_state(),
            "core": None if self._core is None else self._core.snapshot(),
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        """Restore a state of :meth:`_get_fmu_state` (possibly deserialised)."""
        try:
            if "invalid" in state:
                raise ValueError(state["invalid"])  # from _fmu_state_from_bytes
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

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        """Serialise a state (fmi2SerializeFMUstate): JSON, exact for floats."""
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        """Deserialise a state (fmi2DeSerializeFMUstate); bytes that are not a state restore to an error.

        Not left to the runtime: a host that deserialises and restores in one go hears why at the restore.
        """
        try:
            state = json.loads(data.decode("utf-8"))
            if not isinstance(state, dict):
                raise TypeError(f"a {type(state).__name__}, not an object")
            return state
        except Exception as exc:
            return {"invalid": f"the bytes are not a serialised state ({exc!r})"}
