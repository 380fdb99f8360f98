"""Stateful fuzzing of one FMU through raw FMI calls, with hypothesis (run in a subprocess by test_fuzz.py).

``python fuzz_fmi.py FMU EXAMPLES``: each example instantiates the FMU and drives it through a
random FMI call sequence (parameters, inputs, initialization, steps of random size, get/set/free/
serialise state, reset, terminate, status calls), in or out of the order the standard allows. The
fuzzer keeps its own model of the FMI 2.0 state machine (the standard's table, typed once in
``test_state_machine.py``, and its transitions) and checks after every call:

- a call outside the states the table allows returns fmi2Error with one message naming the call
  and the state the model says the instance is in, and changes nothing; a call inside them is not
  refused for its state, and when it returns fmi2Error (with a logged reason: also for an unknown
  value reference or an attempt to set an output) the instance is in the error state;
- no call returns fmi2Fatal;
- every Real output is finite wherever the outputs can be read;
- a restored state gives back the outputs and the state-machine state it was saved with, and the
  same step from it twice gives the same outputs, bit for bit;
- fmi2Reset gives back a fresh instance (the same serialised state).

Exit code 0 and a last line ``fuzzed N sequences`` when every example passed.
"""

from __future__ import annotations

import ctypes
import math
import sys
from pathlib import Path

from fmpy import extract, read_model_description
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    Bundle,
    RuleBasedStateMachine,
    consumes,
    initialize,
    invariant,
    rule,
    run_state_machine_as_test,
)
from test_state_machine import ALLOWED, NEXT

from mwip_cosim.master import Instance

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3  # fmi2StatusKind
FMU = Path(sys.argv[1])
MD = read_model_description(str(FMU))
UNZIPPED = extract(str(FMU))
VARS = {v.name: v for v in MD.modelVariables}
PARAMS = [v.name for v in MD.modelVariables if v.causality == "parameter"]
INPUTS = [v.name for v in MD.modelVariables if v.causality == "input"]
OUTPUTS = [v.name for v in MD.modelVariables if v.causality == "output" and v.type == "Real"]
LOG: list = []  # every instance logs here
COUNT = [0]

reals = st.one_of(
    st.floats(-1e3, 1e3, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e-300, -1.0, math.nan, math.inf, -math.inf, 1e300]),
)
steps = st.one_of(
    st.floats(1e-5, 0.05),
    st.sampled_from([1e-3, 1e-3, 0.0, -1e-3, math.nan, math.inf, 0.2]),
)


def _vr(names):
    return (ctypes.c_uint * len(names))(*[VARS[n].valueReference for n in names])


OUT_VR = _vr(OUTPUTS)


class FmiSequence(RuleBasedStateMachine):
    states = Bundle("states")

    @initialize()
    def instantiate(self):
        COUNT[0] += 1
        self.inst = Instance(f"fuzz{COUNT[0]}", FMU, LOG, True, unzipdir=UNZIPPED)
        self.f, self.c = self.inst.fmu._functions, self.inst.component
        self.state = "instantiated"  # the model of the FMU's state-machine state
        self.t = 0.0
        self.fresh = self.serialised()

    def teardown(self):
        self.inst.free()

    def call(self, name, *args):
        """Call ``name``; check its status against the model's state and move the model on fmi2Error."""
        LOG.clear()
        status = self.f[name](self.c, *args)
        messages = [r.message for r in LOG]
        assert status != FATAL, f"{name} returned fmi2Fatal: {messages}"
        refusal = f"{name}: not allowed in state {self.state}"
        if self.state not in ALLOWED[name]:
            assert status == ERROR and len(messages) == 1 and messages[0].startswith(refusal), (name, messages)
        else:
            assert not any("not allowed in state" in m for m in messages), (name, self.state, messages)
            if status == ERROR:
                assert any(r.status >= ERROR for r in LOG), f"{name} returned fmi2Error without a message"
                self.state = "error"
        return status

    def allowed(self, name):
        return self.state in ALLOWED[name]

    def outputs(self):
        """The Real outputs, or None where the state machine allows no fmi2GetReal."""
        if not self.allowed("fmi2GetReal"):
            return None
        buf = (ctypes.c_double * len(OUTPUTS))()
        # fmi2Error (with its reason) while the parameters are invalid; the values stay finite.
        self.call("fmi2GetReal", OUT_VR, len(OUTPUTS), buf)
        return list(buf)

    def serialised(self) -> bytes:
        state = ctypes.c_void_p()
        assert self.call("fmi2GetFMUstate", ctypes.byref(state)) == OK
        size = ctypes.c_size_t()
        assert self.call("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) == OK
        data = (ctypes.c_char * size.value)()
        assert self.call("fmi2SerializeFMUstate", state, data, size) == OK
        assert self.call("fmi2FreeFMUstate", ctypes.byref(state)) == OK
        return bytes(data)

    @invariant()
    def outputs_are_finite(self):
        values = self.outputs()
        if values is not None:
            assert all(math.isfinite(v) for v in values), dict(zip(OUTPUTS, values))

    @rule(name=st.sampled_from(PARAMS), value=reals)
    def set_parameter(self, name, value):
        was = self.state
        status = self.call("fmi2SetReal", _vr([name]), 1, (ctypes.c_double * 1)(value))
        if was in ("instantiated", "initializationMode"):
            assert status == OK, status  # checked at exitInitializationMode
        # After initialization: a fixed parameter is refused by the slave (fmi2Error, the error state).

    @rule()
    def initialize(self):
        """fmi2SetupExperiment, fmi2EnterInitializationMode, fmi2ExitInitializationMode, from wherever it is."""
        for name in ("fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode"):
            was = self.state
            args = (0, 0.0, 0.0, 0, 0.0) if name == "fmi2SetupExperiment" else ()
            status = self.call(name, *args)
            if was in ALLOWED[name] and status != ERROR:
                assert status == OK, (name, status)  # an invalid parameter: exitInitializationMode's fmi2Error
                self.state = NEXT.get(name, self.state)

    @rule(name=st.sampled_from(INPUTS or ["-"]), value=reals)
    def set_input(self, name, value):
        if name == "-":
            return
        was = self.state
        status = self.call("fmi2SetReal", _vr([name]), 1, (ctypes.c_double * 1)(value))
        if was in ALLOWED["fmi2SetReal"]:
            assert status == (OK if math.isfinite(value) else ERROR), (name, value, status)

    @rule(name=st.sampled_from(OUTPUTS), value=reals)
    def set_an_output(self, name, value):
        """An output has no setter: fmi2Error with a reason (or refused for the state), not a crash."""
        assert self.call("fmi2SetReal", _vr([name]), 1, (ctypes.c_double * 1)(value)) == ERROR

    @rule(vr=st.sampled_from([len(VARS), len(VARS) + 1, 10**6, 2**32 - 1]), setter=st.booleans())
    def unknown_value_reference(self, vr, setter):
        refs, buf = (ctypes.c_uint * 1)(vr), (ctypes.c_double * 1)(1.0)
        assert self.call("fmi2SetReal" if setter else "fmi2GetReal", refs, 1, buf) == ERROR

    @rule(h=steps)
    def do_step(self, h):
        was = self.state
        status = self.call("fmi2DoStep", self.t, h, 1)
        if was == "stepComplete":
            if not (math.isfinite(h) and h > 0):
                assert status == ERROR, status
            elif status != ERROR:  # an error needs a logged reason (checked by call): absurd inputs, tiny substeps
                assert status in (OK, WARNING), status
                self.t += h

    @rule(
        name=st.sampled_from(
            ["fmi2GetRealStatus", "fmi2GetBooleanStatus", "fmi2GetStatus", "fmi2CancelStep", "fmi2Terminate"]
        )
    )
    def status_or_cancel_or_terminate(self, name):
        """Calls that the table allows in few states, in any state."""
        was = self.state
        if name == "fmi2CancelStep":
            assert self.call(name) == ERROR  # never in stepInProgress: this FMU steps synchronously
        elif name == "fmi2Terminate":
            status = self.call(name)
            if was in ALLOWED[name]:
                assert status in (OK, WARNING), status
                self.state = "terminated"
        else:
            kind = {"fmi2GetRealStatus": LAST_SUCCESSFUL_TIME, "fmi2GetBooleanStatus": TERMINATED}.get(name, 0)
            value = {"fmi2GetRealStatus": ctypes.c_double, "fmi2GetStatus": ctypes.c_int}.get(name, ctypes.c_int)()
            status = self.call(name, kind, ctypes.byref(value))
            if was in ALLOWED[name]:
                assert status == (DISCARD if name == "fmi2GetStatus" else OK), (name, status)
                if name == "fmi2GetRealStatus":
                    assert value.value == self.t, (value.value, self.t)  # fmi2LastSuccessfulTime
                elif name == "fmi2GetBooleanStatus":
                    assert value.value == 0  # no step of these FMUs is discarded

    @rule(target=states)
    def get_state(self):
        state = ctypes.c_void_p()
        assert self.call("fmi2GetFMUstate", ctypes.byref(state)) == OK  # allowed in every state reached
        return (state, self.outputs(), self.state, self.t)

    @rule(saved=states, h=st.floats(1e-4, 0.02))
    def restore_and_replay(self, saved, h):
        state, outputs, machine, t = saved
        if state.value is None:
            return  # freed
        assert self.call("fmi2SetFMUstate", state) == OK
        self.state, self.t = machine, t  # the state-machine state comes back with the FMU state
        assert self.outputs() == outputs, "a restore must give back the saved outputs"
        if machine == "stepComplete":
            status = self.call("fmi2DoStep", t, h, 1)
            first = self.outputs()
            assert self.call("fmi2SetFMUstate", state) == OK
            self.state = machine
            assert self.call("fmi2DoStep", t, h, 1) == status
            assert self.outputs() == first, "the same step from a restored state must give the same outputs"
            if status <= WARNING:
                self.t = t + h

    @rule(saved=states)
    def serialise_round_trip(self, saved):
        state, outputs, machine, t = saved
        if state.value is None:
            return
        size = ctypes.c_size_t()
        assert self.call("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) == OK
        data = (ctypes.c_char * size.value)()
        assert self.call("fmi2SerializeFMUstate", state, data, size) == OK
        copy = ctypes.c_void_p()
        assert self.call("fmi2DeSerializeFMUstate", data, size, ctypes.byref(copy)) == OK
        assert self.call("fmi2SetFMUstate", copy) == OK
        self.state, self.t = machine, t
        assert self.outputs() == outputs, "a deserialised state must give back the saved outputs"
        assert self.call("fmi2FreeFMUstate", ctypes.byref(copy)) == OK

    @rule(saved=consumes(states))
    def free_state(self, saved):
        state = saved[0]
        if state.value is not None:
            assert self.call("fmi2FreeFMUstate", ctypes.byref(state)) == OK
            state.value = None

    @rule()
    def reset(self):
        assert self.call("fmi2Reset") == OK  # allowed in every state reached
        self.state, self.t = "instantiated", 0.0
        assert self.serialised() == self.fresh, "fmi2Reset must give back a fresh instance"


def main() -> int:
    examples = int(sys.argv[2])
    # derandomize: the same sequences in every run, so that a failure in CI reproduces locally.
    config = settings(
        max_examples=examples,
        stateful_step_count=25,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
        print_blob=True,
    )
    run_state_machine_as_test(FmiSequence, settings=config)
    print(f"fuzzed {examples} sequences ({COUNT[0]} instances) of {MD.modelName}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
