"""The FMI 2.0 co-simulation state machine, call by call, against the standard's table.

``fmi_host states`` (``src/mwip_cosim/c_host/fmi_host.c``) drives a fresh instance to every state
the standard's call sequences reach, calls one function of the co-simulation API with valid
arguments, then a fixed set of probe calls, and prints ``S F STATUS probe=... log=N | message``.
Each line is compared here with what the table of FMI 2.0 section 4.2.4 says: the status (fmi2Error
with one message naming the call and the state outside the allowed states), and the state the call
leaves the instance in, told by which probe calls it accepts afterwards.
"""

from __future__ import annotations

import re
import subprocess

import pytest

from mwip_cosim.build import c_host_env
from mwip_cosim.build import unpack_fmu as unpack

pytestmark = pytest.mark.integration
OK, WARNING, DISCARD, ERROR, FATAL = range(5)

# FMI 2.0 (2.0.4), section 4.2.4 "State Machine of Calling Sequence from Master to Slave", the table
# of the functions for co-simulation and the states they may be called in, typed from the standard.
# "x": allowed; a number: allowed under the standard's numbered condition on the variable (1, 2, 3,
# 6) or with values usable for debugging only (7, 8): allowed for the state machine alike; "-": not
# allowed. fmi2GetTypesPlatform, fmi2GetVersion and fmi2Instantiate take no instance: not in here.
STANDARD_TABLE = """
                              start  instan init  step     step       step    step     termi  error  fatal
                              end    tiated mode  Complete InProgress Failed  Canceled nated
fmi2SetDebugLogging           -      x      x     x        x          x       x        x      x      -
fmi2FreeInstance              -      x      x     x        -          x       x        x      x      -
fmi2SetupExperiment           -      x      -     -        -          -       -        -      -      -
fmi2EnterInitializationMode   -      x      -     -        -          -       -        -      -      -
fmi2ExitInitializationMode    -      -      x     -        -          -       -        -      -      -
fmi2Terminate                 -      -      -     x        -          x       -        -      -      -
fmi2Reset                     -      x      x     x        -          x       x        x      x      -
fmi2GetReal                   -      -      2     x        -          8       7        x      7      -
fmi2GetInteger                -      -      2     x        -          8       7        x      7      -
fmi2GetBoolean                -      -      2     x        -          8       7        x      7      -
fmi2GetString                 -      -      2     x        -          8       7        x      7      -
fmi2SetReal                   -      1      3     6        -          -       -        -      -      -
fmi2SetInteger                -      1      3     6        -          -       -        -      -      -
fmi2SetBoolean                -      1      3     6        -          -       -        -      -      -
fmi2SetString                 -      1      3     6        -          -       -        -      -      -
fmi2GetFMUstate               -      x      x     x        -          8       7        x      7      -
fmi2SetFMUstate               -      x      x     x        -          x       x        x      x      -
fmi2FreeFMUstate              -      x      x     x        -          x       x        x      x      -
fmi2SerializedFMUstateSize    -      x      x     x        -          x       x        x      x      -
fmi2SerializeFMUstate         -      x      x     x        -          x       x        x      x      -
fmi2DeSerializeFMUstate       -      x      x     x        -          x       x        x      x      -
fmi2GetDirectionalDerivative  -      -      x     x        -          8       7        x      7      -
fmi2SetRealInputDerivatives   -      x      x     x        -          -       -        -      -      -
fmi2GetRealOutputDerivatives  -      -      -     x        -          8       x        x      7      -
fmi2DoStep                    -      -      -     x        -          -       -        -      -      -
fmi2CancelStep                -      -      -     -        x          -       -        -      -      -
fmi2GetStatus                 -      -      -     x        x          x       -        x      -      -
fmi2GetRealStatus             -      -      -     x        x          x       -        x      -      -
fmi2GetIntegerStatus          -      -      -     x        x          x       -        x      -      -
fmi2GetBooleanStatus          -      -      -     x        x          x       -        x      -      -
fmi2GetStringStatus           -      -      -     x        x          x       -        x      -      -
"""
COLUMNS = (
    "startAndEnd",
    "instantiated",
    "initializationMode",
    "stepComplete",
    "stepInProgress",
    "stepFailed",
    "stepCanceled",
    "terminated",
    "error",
    "fatal",
)


def _table() -> dict[str, set[str]]:
    rows = {}
    for line in STANDARD_TABLE.strip().splitlines()[2:]:
        name, *cells = line.split()
        assert len(cells) == len(COLUMNS), line
        rows[name] = {state for state, cell in zip(COLUMNS, cells) if cell != "-"}
    return rows


ALLOWED = _table()

# Where the runtime departs from the table, on purpose (fmi2_python.c, "the state machine"):
# fmi2FreeInstance returns nothing, so refusing it after fmi2Fatal could only leak the instance.
FREES_IN_EVERY_STATE = "fmi2FreeInstance"

# The status of an allowed call with valid arguments, where it is not fmi2OK: a status kind these
# FMUs have no value for is fmi2Discard (FMI 2.0, 2.1.3); the derivative functions are not provided
# (the model description says so), fmi2Error.
STATUS = {
    "fmi2GetStatus": DISCARD,
    "fmi2GetIntegerStatus": DISCARD,
    "fmi2GetStringStatus": DISCARD,
    "fmi2GetDirectionalDerivative": ERROR,
    "fmi2SetRealInputDerivatives": ERROR,
    "fmi2GetRealOutputDerivatives": ERROR,
}

# The standard's transitions of a call that returns below fmi2Error; fmi2Error goes to error, fmi2Fatal to fatal.
NEXT = {
    "fmi2EnterInitializationMode": "initializationMode",
    "fmi2ExitInitializationMode": "stepComplete",
    "fmi2Terminate": "terminated",
    "fmi2Reset": "instantiated",
}

# fmi_host's probe calls, in its order (fmi2Terminate last: it is the one that changes the state).
PROBES = (
    "fmi2SetupExperiment",
    "fmi2GetReal",
    "fmi2SetReal",
    "fmi2GetBooleanStatus",
    "fmi2SetDebugLogging",
    "fmi2Terminate",
)

LINE = re.compile(r"^(\w+) (fmi2\w+) (-|\d) probe=(\S+) log=(\d+) \| (.*)$")


def saved_in(state: str) -> str:
    """Where fmi_host takes the state that fmi2SetFMUstate restores: the last stable state on the way to ``state``."""
    return "instantiated" if state in ("instantiated", "initializationMode") else "stepComplete"


def expected(state: str, function: str) -> tuple[str, str]:
    """The status and the probe of ``function`` called in ``state``, by the standard's table and transitions."""
    if function == FREES_IN_EVERY_STATE:
        return "-", "freed"
    if state not in ALLOWED[function]:
        status, after = ERROR, state  # refused: nothing changes
    else:
        status = STATUS.get(function, OK)
        if status == ERROR:
            after = "error"
        elif function == "fmi2SetFMUstate":
            after = saved_in(state)  # the state restores the state machine's state it was taken in
        elif function == "fmi2DoStep":
            after = "stepComplete"
        else:
            after = NEXT.get(function, state)
    accepted = [p for p in PROBES if after in ALLOWED[p]]
    return str(status), ",".join(accepted) or "none"


def state_table(c_host, fmu_dir, discard: str = "-", fatal: str = "-") -> dict[tuple[str, str], re.Match]:
    p = subprocess.run(
        [str(c_host), "states", str(fmu_dir), discard, fatal],
        capture_output=True,
        text=True,
        env=c_host_env(),
        timeout=300,
    )
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    assert p.stdout.rstrip().endswith("states: done"), p.stdout[-3000:]
    lines = {}
    for line in p.stdout.splitlines()[:-1]:
        match = LINE.match(line)
        assert match, line
        lines[match[1], match[2]] = match
    return lines


def check_against_the_standard(lines, states) -> None:
    assert set(lines) == {(s, f) for s in states for f in ALLOWED}  # every function in every state
    wrong = []
    for (state, function), match in lines.items():
        status, probe = expected(state, function)
        got = (match[3], match[4])
        if got != (status, probe):
            wrong.append(f"{state} {function}: got status {got[0]}, probe {got[1]}; the standard: {status}, {probe}")
        elif function != FREES_IN_EVERY_STATE and state not in ALLOWED[function]:
            # One message, naming the call and the state.
            if match[5] != "1" or not match[6].startswith(f"{function}: not allowed in state {state}"):
                wrong.append(f"{state} {function}: {match[5]} messages, the first: {match[6]!r}")
    assert not wrong, "\n".join(wrong)


def test_every_call_in_every_state_of_the_plant_is_as_the_standard_says(c_host, unpacked):
    """The plant's failed steps are errors: its states are those without stepFailed and fatal."""
    states = ("instantiated", "initializationMode", "stepComplete", "terminated", "error")
    check_against_the_standard(state_table(c_host, unpacked["MwipPlant"]), states)


def test_every_call_in_every_state_of_a_slave_that_discards_and_fails_is_as_the_standard_says(
    c_host, state_slave_fmu, tmp_path
):
    """stepFailed (a step discarded) and fatal too, with a test slave whose step returns them on request."""
    lines = state_table(c_host, unpack(state_slave_fmu, tmp_path), "outcome=2", "outcome=4")
    states = ("instantiated", "initializationMode", "stepComplete", "stepFailed", "terminated", "error", "fatal")
    check_against_the_standard(lines, states)


def test_the_probe_tells_every_reachable_state_apart():
    """The probe calls accept a different set in each state the host reaches (else a wrong state could pass)."""
    reached = ("instantiated", "initializationMode", "stepComplete", "stepFailed", "terminated", "error", "fatal")
    signatures = {state: tuple(p for p in PROBES if state in ALLOWED[p]) for state in reached}
    assert len(set(signatures.values())) == len(reached), signatures
