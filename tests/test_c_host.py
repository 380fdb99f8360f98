"""The FMUs in a plain C host (``src/mwip_cosim/c_host/fmi_host.c``): no Python in the process, no LD_PRELOAD.

The C host dlopens each FMU's binary RTLD_LOCAL, as C and C++ co-simulation tools do; the
project's runtime then loads libpython itself and starts the interpreter.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest
from signals import default_sigint

from mwip_cosim.build import c_host_env
from mwip_cosim.build import unpack_fmu as unpack

pytestmark = pytest.mark.integration


def run(c_host, *args: object, env: dict[str, str] | None = None, timeout: float = 300) -> str:
    """Run the C host; it must exit 0 (a signal or a failed load fails the test). Returns stdout."""
    p = subprocess.run(
        [str(c_host), *map(str, args)],
        capture_output=True,
        text=True,
        env=env or c_host_env(),
        timeout=timeout,
        preexec_fn=default_sigint,  # the threads command reports whether SIGINT's action is back to the default
    )
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p.stdout


def loop_values(out: str) -> list[dict[str, float]]:
    """The ``loop N: key=value ...`` lines of the host's output."""
    return [
        {k: float(v) for k, v in re.findall(r"(\w+)=(\S+)", line)}
        for line in out.splitlines()
        if line.startswith("loop ")
    ]


def test_the_paper_loop_in_a_c_host_matches_our_master(c_host, unpacked, paper_cosim):
    from mwip_cosim.scenario.metrics import late_max_abs

    out = run(c_host, "loop", unpacked["MwipPlant"], unpacked["TsmcNdoController"], 30, 1e-3)
    (c,) = loop_values(out)
    assert c["failed"] == 0, out
    ours = late_max_abs(paper_cosim["time"], paper_cosim["plant.theta_b"])
    # Same FMU files, same exchange order (Gauss-Seidel, plant first): the same floating-point
    # operations, so the same numbers; 1e-12 relative leaves room for nothing but the last bit.
    assert c["late_max_abs_theta_b"] == pytest.approx(ours, rel=1e-12, abs=0)
    assert c["theta_b_end"] == pytest.approx(paper_cosim["plant.theta_b"][-1], rel=1e-12, abs=0)
    assert 5e-4 < ours < 7e-4  # the paper's precision (6.1e-4 rad), so that this is not 0 == 0


@pytest.mark.parametrize("controller", ["tsmc-ndo", "tsmc", "lqr"])
def test_every_controller_runs_in_a_c_host(c_host, unpacked, fmus, controller):
    from mwip_cosim.scenario import CONTROLLERS, simulate_closed_loop

    out = run(c_host, "loop", unpacked["MwipPlant"], unpacked[CONTROLLERS[controller][:-4]], 1.0, 1e-3)
    (c,) = loop_values(out)
    assert c["failed"] == 0 and "status" not in out, out
    result = simulate_closed_loop(fmus, controller, stop_time=1.0, step=1e-3)
    assert c["theta_b_end"] == pytest.approx(result["plant.theta_b"][-1], rel=1e-12, abs=0)
    assert abs(c["theta_b_end"]) < abs(result["plant.theta_b"][0])  # the controller acted


def test_two_loops_in_two_threads_of_a_c_host_are_independent(c_host, unpacked):
    single = loop_values(run(c_host, "loop", unpacked["MwipPlant"], unpacked["TsmcNdoController"], 2.0, 1e-3))
    both = loop_values(run(c_host, "threads", unpacked["MwipPlant"], unpacked["TsmcNdoController"], 2.0, 1e-3))
    assert len(both) == 2
    for c in both:
        assert c == single[0]


def test_the_hosts_sigint_action_is_back_after_two_fmus_stepped_in_two_threads(c_host, unpacked):
    # Two FMU binaries (two copies of the runtime, each with its own state) hold SIGINT back in
    # overlapping calls from two threads; neither may leave its recorder installed.
    out = run(c_host, "threads", unpacked["MwipPlant"], unpacked["TsmcNdoController"], 2.0, 1e-3)
    assert "sigint_action=default" in out, out


@pytest.mark.parametrize("logging", [0, 1])
def test_an_invalid_parameter_is_fmi2error_with_its_message_logging_on_or_off(c_host, unpacked, logging):
    out = run(c_host, "init", unpacked["MwipPlant"], logging, "mw=-1")
    assert "fmi2ExitInitializationMode returned 3" in out, out
    assert "parameter mw = -1.0 is out of range" in out, out
    # The instance is in the error state (FMI 2.0, 4.2.4): the step is refused before the slave.
    assert "fmi2DoStep returned 3" in out and "fmi2DoStep: not allowed in state error" in out, out
    assert out.rstrip().endswith("freed")


def test_a_valid_initialization_logs_nothing_with_logging_off(c_host, unpacked):
    out = run(c_host, "init", unpacked["MwipPlant"], 0)
    assert "fmi2ExitInitializationMode returned 0" in out and "fmi2DoStep returned 0" in out
    assert "[instance" not in out  # no message at all: only warnings and errors pass with logging off


def test_a_python_exception_is_fmi2error_with_its_traceback_and_the_instance_survives(c_host, raising_fmu, tmp_path):
    out = run(c_host, "step", unpack(raising_fmu, tmp_path), 4)
    statuses = [int(s) for s in re.findall(r"^fmi2DoStep returned (\d)", out, re.M)]
    assert statuses == [0, 0, 3, 3], out  # do_step raises from t = 2 ms on
    assert "do_step raised a Python exception" in out and "ZeroDivisionError: division by zero" in out
    assert "Traceback (most recent call last)" in out and "mwip_test_raising_slave.py" in out
    assert "fmi2Reset returned 0" in out and "fmi2DoStep after reset returned 0" in out
    # The C host formats each message as printf does: a '%' of the text arrives as it was.
    assert "initialized: 100% of 3 parameters (%d, %s are not formats here)" in out
    assert out.rstrip().endswith("freed")


def test_an_exception_at_initialization_is_fmi2error(c_host, raising_fmu, tmp_path):
    out = run(c_host, "init", unpack(raising_fmu, tmp_path), 0, "raise_at_init=1")
    assert "fmi2ExitInitializationMode returned 3" in out
    assert "RuntimeError: planted exception in exit_initialization_mode" in out
    assert out.rstrip().endswith("freed")


def test_a_thousand_instantiate_free_cycles(c_host, unpacked):
    out = run(c_host, "cycles", unpacked["MwipPlant"], 1000)
    assert "cycles: 1000 of 1000, 0 failed steps" in out, out


def test_the_binary_is_unloaded_and_loaded_again(c_host, unpacked):
    out = run(c_host, "reload", unpacked["TsmcNdoController"], 20)
    assert "reload: 20 of 20, 0 failed steps" in out, out


def test_a_wrong_guid_or_resource_location_is_refused_with_a_message(c_host, unpacked, tmp_path):
    plant = tmp_path / "plant"
    shutil.copytree(unpacked["MwipPlant"], plant)
    md = plant / "modelDescription.xml"
    md.write_text(re.sub(r'guid="[^"]+"', 'guid="{not-this-fmu}"', md.read_text(), count=1))
    p = subprocess.run(
        [str(c_host), "init", str(plant), "0"], capture_output=True, text=True, env=c_host_env(), timeout=60
    )
    assert p.returncode == 2 and "GUID {not-this-fmu} does not match" in p.stdout, p.stdout
    shutil.rmtree(plant / "resources")
    p = subprocess.run(
        [str(c_host), "init", str(plant), "0"], capture_output=True, text=True, env=c_host_env(), timeout=60
    )
    assert p.returncode == 2 and "runtime.txt" in p.stdout and "resource location" in p.stdout, p.stdout


def test_a_libpython_that_cannot_be_loaded_is_named_in_the_message(c_host, unpacked, tmp_path):
    # MWIP_LIBPYTHON is an explicit choice: used, or the start fails saying why (no silent fallback).
    env = {**c_host_env(), "MWIP_LIBPYTHON": str(tmp_path / "libpython-missing.so")}
    p = subprocess.run([str(c_host), "init", str(unpacked["MwipPlant"]), "0"], capture_output=True, text=True, env=env)
    assert p.returncode == 2, p.stdout + p.stderr
    assert f"MWIP_LIBPYTHON={tmp_path / 'libpython-missing.so'} cannot be loaded" in p.stdout, p.stdout
    env["MWIP_LIBPYTHON"] = "libc.so.6"  # loads, but is no Python
    p = subprocess.run([str(c_host), "init", str(unpacked["MwipPlant"]), "0"], capture_output=True, text=True, env=env)
    assert p.returncode == 2 and "libc.so.6 lacks functions of the Python stable ABI" in p.stdout, p.stdout


def test_two_fmu_binaries_instantiated_at_the_same_moment_start_one_interpreter(c_host, unpacked):
    # Each FMU's binary is a copy of the runtime with its own statics: only the process-wide lock
    # keeps two of them from both starting an interpreter (without it: a crash in most runs).
    for _ in range(10):
        out = run(c_host, "race", unpacked["MwipPlant"], unpacked["TsmcNdoController"], timeout=60)
        assert "race: statuses 0 0" in out, out
