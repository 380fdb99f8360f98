"""Stateful fuzzing of one FMU through raw FMI calls, with hypothesis (run in a subprocess by test_fuzz.py).

``python fuzz_fmi.py FMU EXAMPLES``: each example instantiates the FMU,
drives it through a random legal FMI call sequence (parameters before
initialization, inputs, steps of random size, get/set/free/serialise state,
reset, terminate) and checks after every call:

- no call returns fmi2Fatal, and every fmi2Error comes with a logged reason
  (also for an unknown value reference or an attempt to set an output);
- every Real output is finite;
- a restored state gives back the outputs it was saved with, and the same
  step from it twice gives the same outputs, bit for bit;
- fmi2Reset gives back the outputs of a fresh instance.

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
    precondition,
    rule,
    run_state_machine_as_test,
)

from mwip_cosim.master import Instance

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
FMU = Path(sys.argv[1])
MD = read_model_description(str(FMU))
UNZIPPED = extract(str(FMU))
VARS = {v.name: v for v in MD.modelVariables}
PARAMS = [v.name for v in MD.modelVariables if v.causality == "parameter"]
INPUTS = [v.name for v in MD.modelVariables if v.causality == "input"]
OUTPUTS = [v.name for v in MD.modelVariables if v.causality == "output" and v.type == "Real"]
LOG: list = []  # pythonfmu 0.7 keeps one logger per process: every instance logs here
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
        self.phase = "instantiated"
        self.t = 0.0
        self.fresh = self.outputs()

    def teardown(self):
        self.inst.free()

    def call(self, name, *args):
        LOG.clear()
        status = self.f[name](self.c, *args)
        assert status != FATAL, f"{name} returned fmi2Fatal: {[r.message for r in LOG]}"
        if status == ERROR:
            assert LOG and any(r.status >= ERROR for r in LOG), f"{name} returned fmi2Error without a message"
        return status

    def outputs(self):
        buf = (ctypes.c_double * len(OUTPUTS))()
        # fmi2Error (with its reason) while the parameters are invalid; the values stay finite.
        self.call("fmi2GetReal", OUT_VR, len(OUTPUTS), buf)
        return list(buf)

    @invariant()
    def outputs_are_finite(self):
        if self.phase != "terminated":
            values = self.outputs()
            assert all(math.isfinite(v) for v in values), dict(zip(OUTPUTS, values))

    @precondition(lambda self: self.phase == "instantiated")
    @rule(name=st.sampled_from(PARAMS), value=reals)
    def set_parameter(self, name, value):
        status = self.call("fmi2SetReal", _vr([name]), 1, (ctypes.c_double * 1)(value))
        assert status == OK, status  # checked at exitInitializationMode

    @precondition(lambda self: self.phase == "instantiated")
    @rule()
    def initialize(self):
        assert self.call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0) == OK
        assert self.call("fmi2EnterInitializationMode") == OK
        self.phase = "failed" if self.call("fmi2ExitInitializationMode") == ERROR else "running"

    @precondition(lambda self: self.phase in ("instantiated", "running", "failed") and INPUTS)
    @rule(name=st.sampled_from(INPUTS or ["-"]), value=reals)
    def set_input(self, name, value):
        status = self.call("fmi2SetReal", _vr([name]), 1, (ctypes.c_double * 1)(value))
        assert status == (OK if math.isfinite(value) else ERROR), (name, value, status)

    @precondition(lambda self: self.phase != "terminated")
    @rule(name=st.sampled_from(OUTPUTS), value=reals)
    def set_an_output(self, name, value):
        """An output has no setter: fmi2Error with a reason, not a crash."""
        assert self.call("fmi2SetReal", _vr([name]), 1, (ctypes.c_double * 1)(value)) == ERROR

    @precondition(lambda self: self.phase != "terminated")
    @rule(vr=st.sampled_from([len(VARS), len(VARS) + 1, 10**6, 2**32 - 1]), setter=st.booleans())
    def unknown_value_reference(self, vr, setter):
        refs, buf = (ctypes.c_uint * 1)(vr), (ctypes.c_double * 1)(1.0)
        assert self.call("fmi2SetReal" if setter else "fmi2GetReal", refs, 1, buf) == ERROR

    @precondition(lambda self: self.phase in ("running", "failed"))
    @rule(h=steps)
    def do_step(self, h):
        status = self.call("fmi2DoStep", self.t, h, 1)
        if self.phase == "failed" or not (math.isfinite(h) and h > 0):
            assert status == ERROR, status
        elif status != ERROR:  # an error needs a logged reason (checked by call): absurd inputs, tiny substeps
            assert status in (OK, WARNING), status
            self.t += h

    @precondition(lambda self: self.phase in ("instantiated", "running", "failed"))
    @rule(target=states)
    def get_state(self):
        state = ctypes.c_void_p()
        assert self.call("fmi2GetFMUstate", ctypes.byref(state)) == OK
        return (state, self.outputs(), self.phase, self.t)

    @precondition(lambda self: self.phase in ("instantiated", "running", "failed"))
    @rule(saved=states, h=st.floats(1e-4, 0.02))
    def restore_and_replay(self, saved, h):
        state, outputs, phase, t = saved
        if state.value is None:
            return  # freed
        assert self.call("fmi2SetFMUstate", state) == OK
        self.phase, self.t = phase, t
        assert self.outputs() == outputs, "a restore must give back the saved outputs"
        if phase == "running":
            self.call("fmi2DoStep", t, h, 1)
            first = self.outputs()
            assert self.call("fmi2SetFMUstate", state) == OK
            self.call("fmi2DoStep", t, h, 1)
            assert self.outputs() == first, "the same step from a restored state must give the same outputs"
            self.t = t + h

    @precondition(lambda self: self.phase in ("instantiated", "running", "failed"))
    @rule(saved=states)
    def serialise_round_trip(self, saved):
        state, outputs, phase, t = saved
        if state.value is None:
            return
        size = ctypes.c_size_t()
        assert self.call("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) == OK
        data = (ctypes.c_char * size.value)()
        assert self.call("fmi2SerializeFMUstate", state, data, size) == OK
        copy = ctypes.c_void_p()
        assert self.call("fmi2DeSerializeFMUstate", data, size, ctypes.byref(copy)) == OK
        assert self.call("fmi2SetFMUstate", copy) == OK
        self.phase, self.t = phase, t
        assert self.outputs() == outputs, "a deserialised state must give back the saved outputs"
        assert self.call("fmi2FreeFMUstate", ctypes.byref(copy)) == OK

    @rule(saved=consumes(states))
    def free_state(self, saved):
        state = saved[0]
        if state.value is not None:
            assert self.call("fmi2FreeFMUstate", ctypes.byref(state)) == OK
            state.value = None

    @precondition(lambda self: self.phase in ("running", "failed"))
    @rule()
    def terminate(self):
        assert self.call("fmi2Terminate") in (OK, WARNING)
        self.phase = "terminated"

    @rule()
    def reset(self):
        assert self.call("fmi2Reset") == OK
        self.phase, self.t = "instantiated", 0.0
        assert self.outputs() == self.fresh, "fmi2Reset must give back a fresh instance's outputs"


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
