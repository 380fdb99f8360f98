"""Drive one FMU through raw FMI calls and report every status and log line as JSON (run in a subprocess).

``python fmi_probe.py FMU SCRIPT`` where SCRIPT is a JSON list of calls:
``["set", {"name": value}]``, ``["setup"]``, ``["enter"]``, ``["exit"]``, ``["init"]`` (the three),
``["step", t, h]``, ``["get", [names]]`` (``[]``: the Real outputs), ``["save"]`` (fmi2GetFMUstate),
``["restore"]`` (fmi2SetFMUstate of the state saved last), ``["set_state_bytes", "hex"]``,
``["reset"]``. One instance, in a fresh process: whatever the FMU does (a crash included) cannot
harm the test runner.
"""

from __future__ import annotations

import ctypes
import json
import math
import sys
from pathlib import Path

from mwip_cosim.master import Instance


def main() -> int:
    fmu, script = Path(sys.argv[1]), json.loads(sys.argv[2])
    log: list = []
    inst = Instance("probe", fmu, log, True)
    fn, c = inst.fmu._functions, inst.component
    var = {v.name: v for v in inst.md.modelVariables}
    out = []
    saved = ctypes.c_void_p()

    def record(call, status, **extra):
        messages = [r.message for r in log]
        log.clear()
        out.append({"call": call, "status": status, "log": messages, **extra})

    for call in script:
        op = call[0]
        if op == "setup":
            record(call, fn["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0))
        elif op == "enter":
            record(call, fn["fmi2EnterInitializationMode"](c))
        elif op == "exit":
            record(call, fn["fmi2ExitInitializationMode"](c))
        elif op == "init":
            s1 = fn["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0)
            s2 = fn["fmi2EnterInitializationMode"](c)
            s3 = fn["fmi2ExitInitializationMode"](c)
            record(call, max(s1, s2, s3))
        elif op == "set":
            status = 0
            for name, value in call[1].items():
                v = var[name]
                vr = (ctypes.c_uint * 1)(v.valueReference)
                if v.type == "Boolean":
                    status = max(status, fn["fmi2SetBoolean"](c, vr, 1, (ctypes.c_int * 1)(int(value))))
                else:
                    status = max(status, inst.set_real(c, vr, 1, (ctypes.c_double * 1)(float(value))))
            record(call, status)
        elif op == "get":
            # [] means every Real output
            names = call[1] or [v.name for v in inst.md.modelVariables if v.type == "Real" and v.causality == "output"]
            vr = (ctypes.c_uint * len(names))(*[var[n].valueReference for n in names])
            buf = (ctypes.c_double * len(names))()
            status = inst.get_real(c, vr, len(names), buf)
            values = list(buf)
            record(call, status, values=[v if math.isfinite(v) else repr(v) for v in values])
        elif op == "step":
            record(call, inst.do_step(c, float(call[1]), float(call[2]), 1))
        elif op == "set_state_bytes":
            data = bytes.fromhex(call[1])
            state = ctypes.c_void_p()
            s1 = fn["fmi2DeSerializeFMUstate"](
                c, (ctypes.c_char * len(data)).from_buffer_copy(data), len(data), ctypes.byref(state)
            )
            s2 = fn["fmi2SetFMUstate"](c, state)
            s3 = fn["fmi2FreeFMUstate"](c, ctypes.byref(state))
            record(call, max(s1, s2, s3))
        elif op == "save":
            record(call, fn["fmi2GetFMUstate"](c, ctypes.byref(saved)))
        elif op == "restore":
            record(call, fn["fmi2SetFMUstate"](c, saved))
        elif op == "reset":
            record(call, fn["fmi2Reset"](c))
        else:
            raise ValueError(f"unknown call {op!r}")
    if saved.value:
        fn["fmi2FreeFMUstate"](c, ctypes.byref(saved))
    inst.free()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    sys.exit(main())
