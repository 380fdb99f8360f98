"""A Python FMI 2.0 co-simulation host on the standard library alone: ctypes, no numpy, no fmpy.

It runs on any CPython 3.8+, Windows' embeddable one under Wine (``tests/test_windows.py``) as well
as this machine's (the linux64 run the Windows figures are compared with). It loads unpacked FMUs
(directories with ``modelDescription.xml``, ``binaries/`` and ``resources/``) the way Python hosts
do, the binary of its own platform (``win64/<id>.dll`` or ``linux64/<id>.so``), and prints one JSON
object: the statuses (names, as the standard has them), the log lines, and the values, floats as
``float.hex`` so that nothing is lost on the way.

  ctypes_host.py loop PLANT CONTROLLER STOP STEP
      The closed loop, Gauss-Seidel in mwip-cosim's exchange order (as the C host's ``loop``), then
      fmi2Terminate, fmi2FreeInstance and the unload of both binaries; ``late`` is max |theta_b| over
      t >= 5 s, ``end`` the last theta_b, ``not_ok`` the calls above fmi2OK (then the exit code is 1).
  ctypes_host.py state PLANT
      FMU state round trips: the state at 1 ms, got and serialized; steps to 50 ms; the state set
      back, and the deserialized bytes too: the outputs, fmi2LastSuccessfulTime and the next step.
  ctypes_host.py init FMU NAME=VALUE ...
      Logging on; the values set in initialization mode, exit it, one step of 1 ms.
  ctypes_host.py raise FMU
      Four steps of 1 ms of a slave that raises from t = 2 ms on, then fmi2Reset and one step.
  ctypes_host.py pair PLANT
      Two instances of the plant in one process (theta_b0 = 0.1 and 0.2) stepped in turn, and each
      alone, in a fresh load: the pair's outputs must be the solo runs'.
  ctypes_host.py reload PLANT N
      N times: load the binary, instantiate, 10 steps, free, unload; whether the binary is still
      mapped after each unload.
"""

from __future__ import annotations

import ctypes
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

WINDOWS = sys.platform == "win32"
STATUS = ["fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"]
STATES = ("theta_w", "omega_w", "theta_b", "omega_b")
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
ALLOCATE = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)
FREE = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
STEP_FINISHED = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class Callbacks(ctypes.Structure):
    _fields_ = [
        ("logger", LOGGER),
        ("allocateMemory", ALLOCATE),
        ("freeMemory", FREE),
        ("stepFinished", STEP_FINISHED),
        ("componentEnvironment", ctypes.c_void_p),
    ]


_crt = ctypes.CDLL("ucrtbase") if WINDOWS else ctypes.CDLL(None)
_crt.calloc.restype, _crt.calloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t, ctypes.c_size_t]
_crt.free.restype, _crt.free.argtypes = None, [ctypes.c_void_p]
LOG: list = []


@LOGGER
def _logger(env, name, status, category, message):
    # The message is a printf format, kept as it came: our runtime sends a '%' of its text as '%%' and no
    # arguments, which the tests check on the raw text.
    LOG.append(f"[{name.decode()} {STATUS[status]}] {message.decode(errors='replace')}")


CALLBACKS = Callbacks(_logger, ALLOCATE(_crt.calloc), FREE(_crt.free), STEP_FINISHED(0), None)


def _unload(handle: int) -> None:
    import _ctypes

    (_ctypes.FreeLibrary if WINDOWS else _ctypes.dlclose)(handle)


def _mapped(path: Path) -> bool:
    """Whether the binary at ``path`` is still loaded in this process."""
    if WINDOWS:
        kernel32 = ctypes.WinDLL("kernel32", use_last_error=True)
        kernel32.GetModuleHandleW.restype, kernel32.GetModuleHandleW.argtypes = ctypes.c_void_p, [ctypes.c_wchar_p]
        return bool(kernel32.GetModuleHandleW(str(path)))
    return str(path.resolve()) in Path("/proc/self/maps").read_text()


class Fmu:
    """One unpacked FMU's binary, loaded; its variables by name."""

    def __init__(self, directory: str):
        self.dir = Path(directory).resolve()
        root = ET.parse(self.dir / "modelDescription.xml").getroot()
        self.guid = root.get("guid")
        self.identifier = root.find("CoSimulation").get("modelIdentifier")
        self.vr = {v.get("name"): int(v.get("valueReference")) for v in root.iter("ScalarVariable")}
        folder, extension = ("win64", "dll") if WINDOWS else ("linux64", "so")
        self.path = self.dir / "binaries" / folder / f"{self.identifier}.{extension}"
        self.lib = ctypes.CDLL(str(self.path))
        self.resources = (self.dir / "resources").as_uri()
        lib, p, vrs = self.lib, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint)
        lib.fmi2Instantiate.restype = p
        lib.fmi2Instantiate.argtypes = [
            ctypes.c_char_p,
            ctypes.c_int,
            ctypes.c_char_p,
            ctypes.c_char_p,
            ctypes.POINTER(Callbacks),
            ctypes.c_int,
            ctypes.c_int,
        ]
        signatures = {
            "fmi2SetupExperiment": [p, ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int, ctypes.c_double],
            "fmi2EnterInitializationMode": [p],
            "fmi2ExitInitializationMode": [p],
            "fmi2Terminate": [p],
            "fmi2Reset": [p],
            "fmi2GetReal": [p, vrs, ctypes.c_size_t, ctypes.POINTER(ctypes.c_double)],
            "fmi2SetReal": [p, vrs, ctypes.c_size_t, ctypes.POINTER(ctypes.c_double)],
            "fmi2DoStep": [p, ctypes.c_double, ctypes.c_double, ctypes.c_int],
            "fmi2GetFMUstate": [p, ctypes.POINTER(p)],
            "fmi2SetFMUstate": [p, p],
            "fmi2FreeFMUstate": [p, ctypes.POINTER(p)],
            "fmi2SerializedFMUstateSize": [p, p, ctypes.POINTER(ctypes.c_size_t)],
            "fmi2SerializeFMUstate": [p, p, ctypes.c_char_p, ctypes.c_size_t],
            "fmi2DeSerializeFMUstate": [p, ctypes.c_char_p, ctypes.c_size_t, ctypes.POINTER(p)],
            "fmi2GetRealStatus": [p, ctypes.c_int, ctypes.POINTER(ctypes.c_double)],
        }
        for name, argtypes in signatures.items():
            function = getattr(lib, name)
            function.restype, function.argtypes = ctypes.c_int, argtypes
        lib.fmi2FreeInstance.restype, lib.fmi2FreeInstance.argtypes = None, [p]

    def unload(self) -> bool:
        """Unload the binary; whether it is gone from the process."""
        handle, self.lib = self.lib._handle, None
        _unload(handle)
        return not _mapped(self.path)


class Instance:
    """One instance of an :class:`Fmu`; every status of its calls is kept in ``statuses``."""

    def __init__(self, fmu: Fmu, name: str, logging: bool = False):
        self.fmu, self.lib, self.statuses = fmu, fmu.lib, []
        self.c = self.lib.fmi2Instantiate(
            name.encode(), 1, fmu.guid.encode(), fmu.resources.encode(), ctypes.byref(CALLBACKS), 0, int(logging)
        )
        if not self.c:
            raise RuntimeError(f"fmi2Instantiate of {fmu.identifier} returned NULL: {LOG}")

    def call(self, name: str, *args) -> int:
        status = getattr(self.lib, name)(self.c, *args)
        self.statuses.append(f"{name} {STATUS[status]}")
        return status

    def vrs(self, names) -> ctypes.Array:
        return (ctypes.c_uint * len(names))(*[self.fmu.vr[n] for n in names])

    def get(self, *names: str) -> list[float]:
        values = (ctypes.c_double * len(names))()
        self.call("fmi2GetReal", self.vrs(names), len(names), values)
        return list(values)

    def set(self, **values: float) -> int:
        array = (ctypes.c_double * len(values))(*values.values())
        return self.call("fmi2SetReal", self.vrs(list(values)), len(values), array)

    def initialize(self, stop: float = 0.0, **values: float) -> None:
        self.call("fmi2SetupExperiment", 0, 0.0, 0.0, int(stop > 0.0), stop)
        self.call("fmi2EnterInitializationMode")
        if values:
            self.set(**values)
        self.call("fmi2ExitInitializationMode")

    def step(self, t: float, h: float) -> int:
        return self.call("fmi2DoStep", t, h, 1)

    def free(self) -> None:
        self.lib.fmi2FreeInstance(self.c)
        self.c = None


def loop(plant_dir: str, controller_dir: str, stop: float, step: float) -> dict:
    """The closed loop (see the module's docstring)."""
    plant_fmu, controller_fmu = Fmu(plant_dir), Fmu(controller_dir)
    plant, controller = Instance(plant_fmu, "plant"), Instance(controller_fmu, "controller")
    n = round(stop / step)
    for inst in (plant, controller):
        inst.call("fmi2SetupExperiment", 0, 0.0, 0.0, 1, n * step)
        inst.call("fmi2EnterInitializationMode")
    late = 0.0

    def exchange(k: int) -> float:
        nonlocal late
        x = plant.get(*STATES)
        controller.set(**dict(zip(STATES, x)))
        plant.set(u=controller.get("u")[0])
        if k * step >= 5.0:
            late = max(late, abs(x[2]))
        return x[2]

    exchange(0)
    for inst in (plant, controller):
        inst.call("fmi2ExitInitializationMode")
    theta_b = exchange(0)
    for k in range(n):
        plant.step(k * step, step)
        controller.step(k * step, step)
        theta_b = exchange(k + 1)
    for inst in (plant, controller):
        inst.call("fmi2Terminate")
        inst.free()
    unloaded = [plant_fmu.unload(), controller_fmu.unload()]
    bad = sorted({s for s in plant.statuses + controller.statuses if not s.endswith("fmi2OK")})
    return {"late": late.hex(), "end": theta_b.hex(), "not_ok": bad, "unloaded": unloaded, "log": LOG}


def state(plant_dir: str) -> dict:
    """FMU state round trips (see the module's docstring)."""
    inst = Instance(Fmu(plant_dir), "plant")
    inst.initialize(theta_b0=0.1)
    h = 1e-3
    inst.step(0.0, h)
    at_1ms = inst.get(*STATES)
    saved, restored = ctypes.c_void_p(), ctypes.c_void_p()
    inst.call("fmi2GetFMUstate", ctypes.byref(saved))
    size = ctypes.c_size_t()
    inst.call("fmi2SerializedFMUstateSize", saved, ctypes.byref(size))
    data = ctypes.create_string_buffer(size.value)
    inst.call("fmi2SerializeFMUstate", saved, data, size.value)
    inst.step(h, h)
    at_2ms = inst.get(*STATES)
    for k in range(2, 50):
        inst.step(k * h, h)
    at_50ms = inst.get(*STATES)
    inst.call("fmi2SetFMUstate", saved)
    after_set = inst.get(*STATES)
    last = ctypes.c_double()
    inst.call("fmi2GetRealStatus", 2, ctypes.byref(last))  # fmi2LastSuccessfulTime
    inst.step(h, h)
    again_2ms = inst.get(*STATES)
    inst.call("fmi2DeSerializeFMUstate", data.raw, size.value, ctypes.byref(restored))
    inst.call("fmi2SetFMUstate", restored)
    after_bytes = inst.get(*STATES)
    for s in (saved, restored):
        inst.call("fmi2FreeFMUstate", ctypes.byref(s))
    inst.free()
    hexes = lambda values: [v.hex() for v in values]  # noqa: E731
    return {
        "at_1ms": hexes(at_1ms),
        "at_2ms": hexes(at_2ms),
        "at_50ms": hexes(at_50ms),
        "after_set": hexes(after_set),
        "last_successful_time": last.value.hex(),
        "again_2ms": hexes(again_2ms),
        "after_bytes": hexes(after_bytes),
        "size": size.value,
        "header": data.raw[:8].decode("ascii", "replace"),
        "statuses": inst.statuses,
        "log": LOG,
    }


def init(fmu_dir: str, *assignments: str) -> dict:
    """Values set in initialization mode, with logging on (see the module's docstring)."""
    inst = Instance(Fmu(fmu_dir), "instance", logging=True)
    inst.call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
    inst.call("fmi2EnterInitializationMode")
    for assignment in assignments:
        name, value = assignment.split("=", 1)
        inst.set(**{name: float(value)})
    inst.call("fmi2ExitInitializationMode")
    inst.step(0.0, 1e-3)
    inst.free()
    return {"statuses": inst.statuses, "log": LOG}


def raise_(fmu_dir: str) -> dict:
    """Steps of a slave that raises, then a reset (see the module's docstring)."""
    inst = Instance(Fmu(fmu_dir), "instance", logging=True)
    inst.initialize()
    for k in range(4):
        inst.step(k * 1e-3, 1e-3)
    inst.call("fmi2Reset")
    inst.initialize()
    inst.step(0.0, 1e-3)
    inst.free()
    return {"statuses": inst.statuses, "log": LOG}


def _trajectory(instances: list[Instance], steps: int) -> list[list[str]]:
    rows: list[list[str]] = [[] for _ in instances]
    for k in range(steps):
        for inst, row in zip(instances, rows):
            inst.step(k * 1e-3, 1e-3)
            row.append(inst.get("theta_b")[0].hex())
    return rows


def pair(plant_dir: str) -> dict:
    """Two instances of one FMU in one process, against each alone (see the module's docstring)."""
    fmu = Fmu(plant_dir)
    together = [Instance(fmu, "first"), Instance(fmu, "second")]
    for inst, theta_b0 in zip(together, (0.1, 0.2)):
        inst.initialize(theta_b0=theta_b0)
    rows = _trajectory(together, 200)
    for inst in together:
        inst.free()
    alone = []
    for theta_b0 in (0.1, 0.2):
        inst = Instance(fmu, "alone")
        inst.initialize(theta_b0=theta_b0)
        alone += _trajectory([inst], 200)
        inst.free()
    return {"together": rows, "alone": alone, "log": LOG}


def reload(plant_dir: str, n: str) -> dict:
    """Load, use, free and unload the binary ``n`` times (see the module's docstring)."""
    ends, loaded, unloaded = [], [], []
    for _ in range(int(n)):
        fmu = Fmu(plant_dir)
        loaded.append(_mapped(fmu.path))  # the check of the unload sees a loaded binary
        inst = Instance(fmu, "plant")
        inst.initialize(theta_b0=0.1)
        ends.append(_trajectory([inst], 10)[0][-1])
        inst.free()
        unloaded.append(fmu.unload())
    return {"ends": ends, "loaded": loaded, "unloaded": unloaded, "log": LOG}


COMMANDS = {"loop": loop, "state": state, "init": init, "raise": raise_, "pair": pair, "reload": reload}


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in COMMANDS:
        print(__doc__, file=sys.stderr)
        return 1
    command, args = COMMANDS[argv[0]], argv[1:]
    if command is loop:
        args = [args[0], args[1], float(args[2]), float(args[3])]
    result = command(*args)
    print(json.dumps(result))
    return 1 if result.get("not_ok") else 0  # a loop with a call above fmi2OK: a failed life


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
