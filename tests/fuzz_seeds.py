"""The seed corpus of the FMI 2.0 fuzzer (``src/mwip_cosim/c_host/fuzz_fmi2.c``): ``tests/fuzz_corpus/<target>/``.

Each seed is one call sequence in the harness's encoding, named after what it does: the calls a
co-simulation master makes (instantiate, set up, initialize with parameters, step, read, terminate,
free), the FMU-state round trips (get, set, serialize, corrupt, deserialize), the sequences around a
refused step, calls out of order, the special arguments (NaN, +-inf, negative and huge steps,
unknown value references, NULL arrays), every spelling of the resource location, two instances,
reset, free and instantiate again, a call from a new thread. The fuzzer starts from these and
mutates them; the opcodes are read from ``enum Op`` of the harness, so a changed harness changes
the seeds, and ``tests/test_sanitizers.py`` checks that the committed corpus is what this writes.

Run from the repository's root after a change of the harness::

    python tests/fuzz_seeds.py            # rewrites tests/fuzz_corpus/{trivial,plant}/
"""

from __future__ import annotations

import math
import re
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HARNESS = ROOT / "src" / "mwip_cosim" / "c_host" / "fuzz_fmi2.c"
CORPUS = Path(__file__).resolve().parent / "fuzz_corpus"

#: The harness's special Reals (``real`` in fuzz_fmi2.c), by index.
SPECIAL = (0.0, -0.0, 1e-3, -1e-3, 1.0, -1.0, math.nan, math.inf, -math.inf, sys.float_info.max,
           -sys.float_info.max, sys.float_info.min, 5e-324, 1e9, 0.5, 1e-12)  # fmt: skip

#: The variables of each target that the seeds name: (parameters, inputs, outputs). The names of
#: tests/slaves/mwip_test_state_slave.py (its input ``outcome``: 2 a discarded step, 4 a fatal one)
#: and of the plant FMU (fmu_src/mwip/fmi/plant.py).
TARGETS = {
    "trivial": (("outcome",), ("u", "outcome"), ("theta_w", "omega_w", "theta_b", "omega_b")),
    "plant": (
        ("mw", "Iw", "r", "mb", "Ib", "l", "Db", "Dw", "g", "theta_b0", "tau_ex_amplitude", "max_substep"),
        ("u", "tau_ext"),
        ("theta_w", "omega_w", "theta_b", "omega_b", "fallen"),
    ),
}


def opcodes(source: str | None = None) -> dict[str, int]:
    """The harness's opcodes: ``enum Op`` of fuzz_fmi2.c, name (without ``OP_``) to value.

    Parameters
    ----------
    source : str, optional
        The harness's text; by default read from :data:`HARNESS`.

    Returns
    -------
    dict of str to int
        E.g. ``{"INSTANTIATE": 0, ...}``, without ``COUNT``.
    """
    text = HARNESS.read_text() if source is None else source
    body = re.search(r"enum Op \{(.*?)\};", text, re.S).group(1)
    names = [n.strip()[3:] for n in body.split(",") if n.strip()]
    return {name: i for i, name in enumerate(names) if name != "COUNT"}


OP = opcodes()


def real(x: float) -> bytes:
    """A Real argument: a special value's index, a whole number of ms up to 238 ms, else its 8 bytes."""
    for i, s in enumerate(SPECIAL):
        if (math.isnan(x) and math.isnan(s)) or (x == s and math.copysign(1, x) == math.copysign(1, s)):
            return bytes([i])
    ms = round(x * 1e3)
    if 0 <= ms <= 238 and ms * 1e-3 == x:
        return bytes([16 + ms])
    return b"\xff" + struct.pack("<d", x)


def string(s: str | bytes | None) -> bytes:
    """A string argument: NULL, or up to 31 bytes (no NUL)."""
    if s is None:
        return b"\x00"
    raw = s.encode() if isinstance(s, str) else s
    assert len(raw) < 32 and b"\x00" not in raw, raw
    return bytes([len(raw) + 1]) + raw


def name(variable: str) -> bytes:
    """A value reference by the variable's name (unknown names give an unknown reference)."""
    return b"\xfe" + string(variable)


def unknown(vr: int) -> bytes:
    """An arbitrary value reference."""
    return b"\xc0" + struct.pack("<I", vr)


def corrupt(flips: tuple[tuple[int, int], ...] = (), truncate: int | None = None, append: bytes = b"") -> bytes:
    """The arguments of ``CORRUPT_BYTES``: bytes flipped (position, xor), then truncated, then appended to."""
    head = len(flips) | (0x08 if truncate is not None else 0) | (0x10 if append else 0)
    args = b"".join(struct.pack("<HB", at, xor) for at, xor in flips)
    args += struct.pack("<H", truncate) if truncate is not None else b""
    return bytes([head]) + args + (bytes([len(append)]) + append if append else b"")


class Seq:
    """A call sequence in the harness's encoding, built call by call."""

    def __init__(self) -> None:
        self.data = bytearray()

    def op(self, code: str, *args: bytes | int) -> Seq:
        self.data.append(OP[code])
        for a in args:
            self.data += bytes([a]) if isinstance(a, int) else a
        return self

    def instantiate(self, slot: int = 0, a: int = 0, b: int = 0) -> Seq:
        """``a``: name (bits 0-1), type (bit 2, with ``b`` bit 3), GUID (3-4), resource URI (5-7);
        ``b``: callbacks (0-1), visible (2), loggingOn (4)."""
        return self.op("INSTANTIATE", slot, a, b)

    def setup(self, slot: int = 0, start: float = 0.0, stop: float | None = None, tolerance: float | None = None):
        return self.op(
            "SETUP_EXPERIMENT",
            slot,
            int(tolerance is not None),
            real(tolerance or 0.0),
            real(start),
            int(stop is not None),
            real(stop or 0.0),
        )

    def set_reals(self, slot: int, values: dict[str, float], flags: int = 0) -> Seq:
        args = b"".join(name(k) + real(v) for k, v in values.items())
        return self.op("SET_REAL", slot, len(values) | flags, args)

    def get_reals(self, slot: int, names: tuple[str, ...], flags: int = 0) -> Seq:
        return self.op("GET_REAL", slot, len(names) | flags, b"".join(map(name, names)))

    def start(self, slot: int = 0, parameters: dict[str, float] | None = None) -> Seq:
        """Instantiate, set up, initialize (with parameters), as a master does."""
        self.instantiate(slot).setup(slot, stop=10.0)
        self.op("ENTER_INITIALIZATION_MODE", slot)
        if parameters:
            self.set_reals(slot, parameters)
        return self.op("EXIT_INITIALIZATION_MODE", slot)

    def steps(self, slot: int, h: float, n: int, time: float | None = None) -> Seq:
        """``n`` steps of ``h`` from the host's time (or from ``time``)."""
        head = b"\x00" if time is None else b"\x01" + real(time)
        return self.op("DO_STEPS", slot, head, real(h), 1, n - 1)

    def step(self, slot: int, h: float, time: float | None = None) -> Seq:
        head = b"\x00" if time is None else b"\x01" + real(time)
        return self.op("DO_STEP", slot, head, real(h), 1)


def seeds(target: str) -> dict[str, bytes]:
    """The seeds of ``target`` (a key of :data:`TARGETS`): file name to bytes."""
    params, inputs, outputs = TARGETS[target]
    first = params[0]
    out: dict[str, Seq] = {}

    out["master-run"] = (
        Seq()
        .start(0)
        .set_reals(0, {inputs[0]: 0.1})
        .steps(0, 1e-3, 64)
        .get_reals(0, outputs)
        .op("TERMINATE", 0)
        .op("FREE_INSTANCE", 0)
    )
    out["long-run-past-the-end"] = Seq().start(0).steps(0, 0.1, 64).get_reals(0, outputs).op("TERMINATE", 0)
    out["parameters-in-initialization"] = Seq().start(0, {p: 0.01 * (i + 1) for i, p in enumerate(params[:8])})
    out["invalid-parameters"] = Seq().start(0, {first: -1.0}).step(0, 1e-3).get_reals(0, outputs)
    out["non-finite-parameter-and-input"] = (
        Seq().start(0, {first: math.nan}).set_reals(0, {inputs[0]: math.inf}).step(0, 1e-3).get_reals(0, outputs)
    )
    out["parameter-after-initialization"] = Seq().start(0).set_reals(0, {first: 0.5}).step(0, 1e-3)
    if "max_substep" in params:
        out["tiny-substep-large-step"] = Seq().start(0, {"max_substep": 1e-6}).step(0, 2.0)
    out["discarded-step-then-state"] = (
        Seq()
        .start(0)
        .op("GET_FMU_STATE", 0, 0)
        .steps(0, 0.1, 8)
        .set_reals(0, {"outcome": 2.0})  # the trivial slave discards its steps (the plant has no such input)
        .step(0, 1e-3)
        .op("GET_STATUS", 0, (3 << 3) | 3)
        .op("GET_STATUS", 0, (1 << 3) | 2)
        .op("GET_STATUS", 0, (0 << 3) | 0)  # fmi2GetStatus(fmi2DoStepStatus)
        .op("SET_FMU_STATE", 0, 0)
        .op("GET_STATUS", 0, (1 << 3) | 2)
        .step(0, 1e-3)
        .op("TERMINATE", 0)
        .op("RESET", 0)
    )
    out["fatal-step-with-states"] = (
        Seq()
        .start(0)
        .op("GET_FMU_STATE", 0, 0)
        .op("SERIALIZE_FMU_STATE", 0, 0)
        .op("DESERIALIZE_FMU_STATE", 0, 1)
        .set_reals(0, {"outcome": 4.0})  # the trivial slave's step is fatal
        .step(0, 1e-3)
        .op("GET_FMU_STATE", 0, 2)
        .op("SET_FMU_STATE", 0, 0)
        .op("FREE_FMU_STATE", 0, 1)
        .step(0, 1e-3)
        .op("RESET", 0)
        .op("FREE_INSTANCE", 0)  # the states still held go with the instance
    )
    out["steps-nan-inf-negative-huge"] = (
        Seq()
        .start(0)
        .step(0, math.nan)
        .step(0, math.inf)
        .step(0, -math.inf)
        .step(0, -1e-3)
        .step(0, 0.0)
        .step(0, 1e9)
        .step(0, 5e-324)
        .step(0, sys.float_info.max)
        .step(0, 1e-3, time=math.nan)
        .step(0, 1e-3, time=-1.0)
        .step(0, 1e-3, time=1e300)
    )
    out["refused-step-then-state"] = (
        Seq()
        .start(0)
        .steps(0, 1e-3, 5)
        .op("GET_FMU_STATE", 0, 0)
        .step(0, -1.0)
        .op("GET_STATUS", 0, (3 << 3) | 3)  # fmi2GetBooleanStatus(fmi2Terminated)
        .op("GET_STATUS", 0, (1 << 3) | 2)  # fmi2GetRealStatus(fmi2LastSuccessfulTime)
        .op("SET_FMU_STATE", 0, 0)
        .step(0, 1e-3)
        .op("GET_STATUS", 0, (3 << 3) | 3)
        .op("GET_STATUS", 0, (1 << 3) | 2)
    )
    out["state-round-trip"] = (
        Seq()
        .start(0)
        .steps(0, 1e-3, 10)
        .op("GET_FMU_STATE", 0, 0)
        .steps(0, 1e-3, 40)
        .op("SET_FMU_STATE", 0, 0)
        .op("GET_FMU_STATE", 0, 0 | (1 << 2))  # an update of the state there
        .op("SERIALIZE_FMU_STATE", 0, 0)
        .op("DESERIALIZE_FMU_STATE", 0, 2)
        .op("SET_FMU_STATE", 0, 2)
        .get_reals(0, outputs)
        .op("FREE_FMU_STATE", 0, 0)
        .op("FREE_FMU_STATE", 0, 0)  # freed twice: the second is of a NULL state
    )
    # The runtime's header comes first (32 bytes, fmi2_python.c: magic, version, state, flags,
    # fmi2LastSuccessfulTime, length), then the slave's bytes (JSON).
    corruptions = (
        corrupt(flips=((0, 0x01),)),  # the magic
        corrupt(flips=((8, 0x02), (10, 0x01))),  # the version, the state
        corrupt(flips=((12, 0x02),)),  # the flags
        corrupt(flips=((22, 0x90), (23, 0x40))),  # fmi2LastSuccessfulTime: NaN for most times
        corrupt(flips=((24, 0x01),)),  # the length
        corrupt(flips=((32, 0x01),)),  # the slave's first byte: '{' is 'z'
        corrupt(flips=((40, 0x80), (45, 0x20))),  # invalid UTF-8, a changed key
        corrupt(truncate=10),
        corrupt(truncate=40),
        corrupt(truncate=0),
    )
    for i, corruption in enumerate(corruptions):
        out[f"corrupted-state-{i}"] = (
            Seq()
            .start(0)
            .steps(0, 1e-3, 3)
            .op("GET_FMU_STATE", 0, 0)
            .op("SERIALIZE_FMU_STATE", 0, 0)
            .op("CORRUPT_BYTES", corruption)
            .op("DESERIALIZE_FMU_STATE", 0, 1)
            .op("SET_FMU_STATE", 0, 1)
            .step(0, 1e-3)
        )
    out["state-bytes-appended"] = (
        Seq()
        .start(0)
        .op("GET_FMU_STATE", 0, 0)
        .op("SERIALIZE_FMU_STATE", 0, 0)
        .op("CORRUPT_BYTES", corrupt(append=b'], "x":1'))
        .op("DESERIALIZE_FMU_STATE", 0, 1)
        .op("SET_FMU_STATE", 0, 1)
    )
    magic = b"MWIPstat\x01\x00"  # the header's magic and version, the rest left to the fuzzer
    raws = (b"{}", b"[]", b"null", magic + b"\x00" * 22 + b"{}", magic + b"\x02\x00" + b"\xff" * 20, b"\xff\xfe{")
    for i, raw in enumerate(raws):
        out[f"state-from-bytes-{i}"] = (
            Seq().start(0).op("DESERIALIZE_FMU_STATE", 0, 1 << 2, len(raw), raw).op("SET_FMU_STATE", 0, 0)
        )
    out["serialize-small-null-buffers"] = (
        Seq()
        .start(0)
        .op("GET_FMU_STATE", 0, 0)
        .op("SERIALIZE_FMU_STATE", 0, 0x40, 0)  # one byte short
        .op("SERIALIZE_FMU_STATE", 0, 0x20)  # NULL buffer
        .op("SERIALIZE_FMU_STATE", 0, 0x80)  # NULL size
        .op("DESERIALIZE_FMU_STATE", 0, 2 << 2)  # NULL bytes, size 0
        .op("DESERIALIZE_FMU_STATE", 0, (3 << 2) | 0x40)  # NULL bytes, size 1, NULL state
        .op("GET_FMU_STATE", 0, 2 << 2)  # NULL FMUstate pointer
        .op("SET_FMU_STATE", 0, 3)  # an empty slot: NULL
        .op("FREE_FMU_STATE", 0, 0x80)  # NULL FMUstate pointer
    )
    out["out-of-order"] = (
        Seq()
        .instantiate(0)
        .step(0, 1e-3)
        .op("EXIT_INITIALIZATION_MODE", 0)
        .get_reals(0, outputs)
        .op("ENTER_INITIALIZATION_MODE", 0)
        .op("ENTER_INITIALIZATION_MODE", 0)
        .setup(0)
        .op("EXIT_INITIALIZATION_MODE", 0)
        .op("EXIT_INITIALIZATION_MODE", 0)
        .step(0, 1e-3)
        .op("TERMINATE", 0)
        .step(0, 1e-3)
        .set_reals(0, {inputs[0]: 1.0})
        .op("GET_FMU_STATE", 0, 0)
        .op("TERMINATE", 0)
        .op("RESET", 0)
        .op("EXIT_INITIALIZATION_MODE", 0)
    )
    out["reset-and-again"] = (
        Seq()
        .start(0)
        .steps(0, 1e-3, 20)
        .op("RESET", 0)
        .setup(0)
        .op("ENTER_INITIALIZATION_MODE", 0)
        .op("EXIT_INITIALIZATION_MODE", 0)
        .steps(0, 1e-3, 20)
        .op("RESET", 0)
        .op("RESET", 0)
        .step(0, 1e-3)
    )
    out["free-and-instantiate-again"] = (
        Seq().start(0).steps(0, 1e-3, 5).op("FREE_INSTANCE", 0).start(0).steps(0, 1e-3, 5).start(0).step(0, 1e-3)
    )
    out["two-instances-and-their-states"] = (
        Seq()
        .start(0)
        .start(1)
        .steps(0, 1e-3, 30)
        .op("GET_FMU_STATE", 0, 0)
        .op("SET_FMU_STATE", 1, 0 << 2)  # instance 1 gets instance 0's state
        .steps(1, 1e-3, 3)
        .op("FREE_INSTANCE", 0)
        .op("SET_FMU_STATE", 1, 0)
        .get_reals(1, outputs)
    )
    for uri in range(8):
        out[f"resource-location-{uri}"] = Seq().instantiate(0, uri << 5).setup(0).step(0, 1e-3)
    for label, a, b in (
        ("null-name", 1, 0),
        ("empty-name", 2, 0),
        ("percent-name", 3, 0x10),
        ("model-exchange", 4, 8),
        ("null-guid", 1 << 3, 0),
        ("wrong-guid", 2 << 3, 0),
        ("null-callbacks", 0, 1),
        ("null-logger-logging-on", 0, 2 | 0x10),
        ("visible-logging-on", 0, 4 | 0x10),
    ):
        out[f"instantiate-{label}"] = Seq().instantiate(0, a, b).setup(0).op("ENTER_INITIALIZATION_MODE", 0)
    out["values-of-every-type"] = (
        Seq()
        .start(0)
        .op("GET_INTEGER", 0, 2, unknown(0), unknown(7))
        .op("GET_BOOLEAN", 0, 1, unknown(1))
        .op("GET_STRING", 0, 2, b"\x00", unknown(3))
        .op("SET_INTEGER", 0, 1, unknown(0), 1)
        .op("SET_BOOLEAN", 0, 1, unknown(0), 2)
        .op("SET_STRING", 0, 2, unknown(0), string(b"\xff\xfe"), b"\xff", string(None))
    )
    out["unknown-and-null-references"] = (
        Seq()
        .start(0)
        .op("GET_REAL", 0, 3, unknown(999_999), b"\xff", name("no_such_variable"))
        .op("SET_REAL", 0, 1, unknown(0xFFFF_FFFE), real(1.0))
        .op("GET_REAL", 0, 0x10 | 2, b"\x00\x00")  # NULL references
        .op("GET_REAL", 0, 0x20 | 2, b"\x00\x00")  # NULL values
        .op("SET_REAL", 0, 0x30 | 0)  # NULL both, nvr = 0
        .get_reals(0, (outputs * 2)[:8])
    )
    out["statuses"] = Seq().start(0).steps(0, 1e-3, 3)
    for which in range(5):
        for kind in range(6):
            out["statuses"].op("GET_STATUS", 0, (which << 3) | kind)
    out["statuses"].op("GET_STATUS", 0, 0x80 | (1 << 3) | 2)  # NULL value
    out["debug-logging"] = (
        Seq()
        .instantiate(0)
        .op("SET_DEBUG_LOGGING", 0, (1 << 3) | 3, 0, 1, 3)  # on: logAll, logStatusError, NULL
        .setup(0)
        .op("ENTER_INITIALIZATION_MODE", 0)
        .set_reals(0, {first: -1.0})
        .op("EXIT_INITIALIZATION_MODE", 0)
        .op("SET_DEBUG_LOGGING", 0, (1 << 3) | 1, 4)  # an unknown category
        .op("SET_DEBUG_LOGGING", 0, (1 << 3) | 0x80 | 2)  # NULL categories, n = 2
        .op("SET_DEBUG_LOGGING", 0, 0)
    )
    out["unprovided-functions"] = Seq().start(0)
    for which in range(4):
        out["unprovided-functions"].op("UNPROVIDED", 0, (which << 2) | 2, name(inputs[0]), name(outputs[0]), 4, 4, 1)
    out["calls-from-new-threads"] = (
        Seq()
        .start(0)
        .op("FROM_A_THREAD", 0, 0, name(outputs[0]), real(0.0))
        .op("FROM_A_THREAD", 0, 1, name(outputs[0]), real(1e-3))
        .op("FROM_A_THREAD", 0, 1, name(outputs[0]), real(1e-3))
        .get_reals(0, outputs)
    )
    out["calls-without-instance"] = (
        Seq()
        .step(1, 1e-3)
        .op("ENTER_INITIALIZATION_MODE", 1)
        .op("GET_FMU_STATE", 1, 0)
        .op("DESERIALIZE_FMU_STATE", 1, 1 << 2, 2, b"{}")
        .op("GET_STATUS", 1, (3 << 3) | 3)
        .op("SET_DEBUG_LOGGING", 1, 8)
        .op("RESET", 1)
        .op("TERMINATE", 1)
        .op("FREE_INSTANCE", 1)
    )
    return {key: bytes(seq.data) for key, seq in out.items()}


def write(corpus: Path = CORPUS) -> dict[str, dict[str, bytes]]:
    """Write every target's seeds into ``corpus/<target>/`` (other files there are removed).

    Parameters
    ----------
    corpus : pathlib.Path, optional
        The corpus root; default ``tests/fuzz_corpus``.

    Returns
    -------
    dict
        Target to its seeds (file name to bytes).
    """
    written = {}
    for target in TARGETS:
        directory = corpus / target
        directory.mkdir(parents=True, exist_ok=True)
        wanted = seeds(target)
        for old in directory.iterdir():
            if old.name not in wanted:
                old.unlink()
        for key, data in wanted.items():
            (directory / key).write_bytes(data)
        written[target] = wanted
    return written


if __name__ == "__main__":
    for target, files in write().items():
        print(f"{CORPUS / target}: {len(files)} seeds, {sum(map(len, files.values()))} bytes")
