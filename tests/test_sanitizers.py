"""The FMU runtime under clang's AddressSanitizer and UndefinedBehaviorSanitizer, and fuzzed with libFuzzer.

Sanitized C host: the runtime and the plain C host are built with ASan and UBSan
(:func:`mwip_cosim.build.native.compile_sanitized`; any undefined behaviour is fatal), the sanitized
runtime becomes the binary of unpacked FMU copies, and every mode of ``fmi_host.c`` runs: the closed
loop, two loops in two threads, the start race, a single FMU, initialization (valid, refused,
raising), an exception in doStep with fmi2Reset, instantiate/free cycles, unload and reload, single
calls, the state-machine table, short-lived threads. Each must exit 0 with no sanitizer report.

Leaks: LeakSanitizer runs at every exit. The interpreter the runtime starts is never finalized, and
CPython's own allocator keeps its objects in arenas that LeakSanitizer does not scan, so every block
they point to looks leaked (2.4 MB in about 2300 blocks for one ``init``). Instead of suppressing
libpython's allocations, which would also hide a Python object that the runtime leaks (its allocation
stack is in libpython too), the processes run with ``PYTHONMALLOC=malloc``: every Python object is then
a block that LeakSanitizer traces from the interpreter's roots, the interpreter's memory is reachable,
and no suppression is needed. A missing ``Py_DecRef`` planted in the runtime is then reported
(:func:`test_a_defect_planted_in_the_runtime_is_reported`).

Fuzzer: ``src/mwip_cosim/c_host/fuzz_fmi2.c`` decodes each input into FMI 2.0 calls with arguments
(its head says which) and runs them against a trivial slave (``tests/slaves/mwip_test_state_slave.py``,
whose steps can be discarded or fatal) and against the plant FMU, the runtime compiled into the
fuzzer. From the committed seeds (``tests/fuzz_corpus/<target>/``, written by ``tests/fuzz_seeds.py``)
it runs for :data:`FUZZ_SECONDS` per target: no crash, sanitizer report, leak or hang (libFuzzer's
exit status, its output and the artifacts it writes).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from signals import default_sigint
from tools import require_tool

from mwip_cosim.build import c_host_env
from mwip_cosim.build import unpack_fmu as unpack
from mwip_cosim.build.native import RUNTIME_DIR, BuildError, clang, compile_fuzzer, compile_sanitized, run_compiler

pytestmark = pytest.mark.integration

HERE = Path(__file__).resolve().parent
CORPUS = HERE / "fuzz_corpus"

#: Per target, in CI and here: long enough to go well beyond the seeds (thousands of call sequences),
#: short enough for the suite (two targets, a minute of the CI's fifteen). A soak sets
#: ``MWIP_FUZZ_SECONDS`` (docs/runtime.md#sanitizers-and-the-fuzzer).
FUZZ_SECONDS = int(os.environ.get("MWIP_FUZZ_SECONDS", "30"))

#: libFuzzer's per-input limit: a hang. The harness issues no call after 5 s of an input, but one call
#: may compute for long and end: a plant step of up to its guard's 1e6 RK4 substeps
#: (``mwip.core.components.MAX_SUBSTEPS``) takes about 7 s with the interpreted core. An input that
#: outlasts this has a call that does not return.
FUZZ_TIMEOUT = 60

#: The sanitizers' options: leaks checked at exit, strict string checks, every report fatal and printed
#: with its stack (UBSan's ``halt_on_error`` also for the checks the build lets recover, none).
SANITIZER_ENV = {
    "ASAN_OPTIONS": "detect_leaks=1:strict_string_checks=1:detect_stack_use_after_return=1:halt_on_error=1",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
}

#: A sanitizer's report, whichever: AddressSanitizer, LeakSanitizer, UndefinedBehaviorSanitizer.
REPORT = re.compile(r"ERROR: (Address|Leak)Sanitizer|runtime error:|SUMMARY: \w*Sanitizer|WARNING: \w*Sanitizer")

#: The smallest libFuzzer target: it links only with clang's sanitizer and libFuzzer runtime.
PROBE = """\
#include <stddef.h>
#include <stdint.h>
int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) { return (int)(data && size) * 0; }
"""


def host_env() -> dict[str, str]:
    """The sanitized C host's environment: :func:`c_host_env` with ``PYTHONMALLOC=malloc`` (see the head)."""
    return {**c_host_env(), "PYTHONMALLOC": "malloc", **SANITIZER_ENV}


@pytest.fixture(scope="module")
def toolchain(tmp_path_factory) -> Path:
    """clang and its sanitizer runtime (Debian: ``clang libclang-rt-14-dev``), or the test skips (fails in CI)."""
    require_tool("clang", why="builds the runtime with AddressSanitizer, UBSan and libFuzzer")
    probe = tmp_path_factory.mktemp("probe")
    (probe / "probe.c").write_text(PROBE)
    try:
        run_compiler([*clang(), "-fsanitize=fuzzer,address,undefined", "-o", "probe", "probe.c"], "linking", probe)
        linked = None
    except BuildError as exc:
        linked = str(exc)
    require_tool("libclang-rt-14-dev", linked is None, f"clang's sanitizer and libFuzzer runtime ({linked})")
    return probe


@pytest.fixture(scope="module")
def sanitized(toolchain, tmp_path_factory) -> tuple[Path, Path]:
    """The runtime library and the C host, both with ASan and UBSan."""
    return compile_sanitized(tmp_path_factory.mktemp("sanitized"))


def install(runtime: Path, fmu_dir: Path, out: Path) -> Path:
    """A copy of the unpacked FMU ``fmu_dir`` in ``out`` whose binary is ``runtime``."""
    copy = Path(shutil.copytree(fmu_dir, out / fmu_dir.name))
    model = re.search(r'modelIdentifier="([^"]+)"', (copy / "modelDescription.xml").read_text()).group(1)
    binary = copy / "binaries" / "linux64" / f"{model}.so"
    assert binary.is_file(), binary  # the FMU's own binary, replaced
    shutil.copy(runtime, binary)
    return copy


@pytest.fixture(scope="module")
def sanitized_fmus(sanitized, unpacked, raising_fmu, state_slave_fmu, tmp_path_factory) -> dict[str, Path]:
    """Copies of the plant, a controller and two test slaves with the sanitized runtime as their binary."""
    out = tmp_path_factory.mktemp("sanitized-fmus")
    slaves = {fmu.stem: unpack(fmu, tmp_path_factory.mktemp("slave")) for fmu in (raising_fmu, state_slave_fmu)}
    dirs = {"MwipPlant": unpacked["MwipPlant"], "TsmcNdoController": unpacked["TsmcNdoController"], **slaves}
    return {name: install(sanitized[0], d, out) for name, d in dirs.items()}


def run_sanitized(exe: Path, *args: object, env: dict[str, str] | None = None, timeout: float = 300):
    """Run ``exe`` with the sanitizers' environment; the completed process (stdout and stderr as text)."""
    return subprocess.run(
        [str(exe), *map(str, args)],
        capture_output=True,
        text=True,
        env=env or host_env(),
        timeout=timeout,
        preexec_fn=default_sigint,  # the loop and threads modes report whether SIGINT's action is back to the default
    )


def clean(p: subprocess.CompletedProcess) -> str:
    """Assert exit 0 and no sanitizer report; returns stdout."""
    report = REPORT.search(p.stderr) or REPORT.search(p.stdout)
    assert p.returncode == 0 and not report, f"exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-6000:]}"
    return p.stdout


#: Each mode of the C host (``fmi_host.c``'s main): its arguments (FMU names for the sanitized copies)
#: and what its output must hold (it ran to its end, as in tests/test_c_host.py).
MODES = {
    "loop": (("loop", "MwipPlant", "TsmcNdoController", 1.0, 1e-3), ("failed=0", "sigint_action=default")),
    "threads": (("threads", "MwipPlant", "TsmcNdoController", 1.0, 1e-3), ("1: late", "sigint_action=default")),
    "race": (("race", "MwipPlant", "TsmcNdoController"), ("race: statuses 0 0",)),
    "run": (("run", "MwipPlant", 1.0, 1e-3, "theta_b"), ("failed=0",)),
    "init": (("init", "MwipPlant", 0), ("fmi2ExitInitializationMode returned 0", "fmi2DoStep returned 0", "freed")),
    "init-refused-logging-on": (("init", "MwipPlant", 1, "mw=-1"), ("ExitInitializationMode returned 3", "freed")),
    "init-raising": (("init", "RaisingSlave", 0, "raise_at_init=1"), ("RuntimeError: planted", "freed")),
    "step-raising-reset": (("step", "RaisingSlave", 4), ("ZeroDivisionError", "after reset returned 0", "freed")),
    "cycles": (("cycles", "MwipPlant", 100), ("cycles: 100 of 100, 0 failed steps",)),
    "reload": (("reload", "TsmcNdoController", 10), ("reload: 10 of 10, 0 failed steps",)),
    "calls": (("calls", "MwipPlant", 2000), ("doStep_us=",)),
    "states": (("states", "StateSlave", "outcome=2", "outcome=4"), ("states: done",)),
    "short-threads": (("short-threads", "MwipPlant", 500), ("failed=0",)),
}


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_of_the_c_host_runs_clean_under_asan_and_ubsan(sanitized, sanitized_fmus, mode):
    args, expected = MODES[mode]
    out = clean(run_sanitized(sanitized[1], *(sanitized_fmus.get(a, a) for a in args)))
    for text in expected:
        assert text in out, out[-3000:]


#: Defects planted in a copy of fmi2_python.c: the line replaced (its anchor), the planted line, the report.
DEFECTS = {
    # One byte too few for the instance name: its copy writes past the block (at every fmi2Instantiate).
    "heap-buffer-overflow": (
        "    char* out = malloc(n + 1);\n    if (out) memcpy(out, s, n + 1);",
        "    char* out = malloc(n);\n    if (out) memcpy(out, s, n + 1);",
        "ERROR: AddressSanitizer: heap-buffer-overflow",
    ),
    # The step size handed to do_step referenced once more than released, at every fmi2DoStep: a
    # Python object the runtime leaks, visible to LeakSanitizer because of PYTHONMALLOC=malloc.
    "leaked-python-object": (
        "PyObject* h = t ? py.PyFloat_FromDouble(communicationStepSize) : NULL;",
        "PyObject* h = t ? py.PyFloat_FromDouble(communicationStepSize) : NULL;\n    if (h) py.Py_IncRef(h);",
        "ERROR: LeakSanitizer: detected memory leaks",
    ),
    # A signed overflow at every fmi2Instantiate.
    "signed-overflow": (
        '    const char* name = instanceName ? instanceName : "";',
        '    const char* name = instanceName ? instanceName : "";\n'
        "    volatile int planted = 2147483647;\n    planted = planted + (int)strlen(name);",
        "runtime error: signed integer overflow",
    ),
}


@pytest.mark.parametrize("defect", DEFECTS)
def test_a_defect_planted_in_the_runtime_is_reported(toolchain, unpacked, tmp_path, defect):
    """The harness can fail: each kind of report reaches the test from a runtime that the C host loaded."""
    anchor, planted, expected = DEFECTS[defect]
    runtime_copy = Path(shutil.copytree(RUNTIME_DIR, tmp_path / "runtime"))
    source = runtime_copy / "fmi2_python.c"
    text = source.read_text()
    assert anchor in text, f"fmi2_python.c has no {anchor!r} any more: plant the defect elsewhere"
    source.write_text(text.replace(anchor, planted, 1))
    runtime, host = compile_sanitized(tmp_path, tuple(sorted(runtime_copy.glob("*.c"))))
    plant = install(runtime, unpacked["MwipPlant"], tmp_path / "fmus")
    # 100 steps: the plant keeps its last inputs alive, not a hundred of them. The slow unwinder: the
    # stacks of allocations go on through libpython (built without frame pointers) into the runtime.
    env = host_env()
    env["ASAN_OPTIONS"] += ":fast_unwind_on_malloc=0"
    p = run_sanitized(host, "run", plant, 0.1, 1e-3, "theta_b", env=env, timeout=120)
    assert p.returncode != 0 and expected in p.stderr, f"exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}"
    assert "fmi2_python.c" in p.stderr, p.stderr[-4000:]  # the report points into the runtime


# -- the fuzzer ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fuzzer(toolchain, tmp_path_factory) -> Path:
    """The libFuzzer harness with the runtime compiled in."""
    return compile_fuzzer(tmp_path_factory.mktemp("fuzzer") / "fuzz_fmi2")


@pytest.fixture(scope="module")
def fuzz_targets(unpacked, state_slave_fmu, tmp_path_factory) -> dict[str, Path]:
    """The unpacked FMU of each target: ``trivial`` (the state slave) and ``plant``."""
    return {"trivial": unpack(state_slave_fmu, tmp_path_factory.mktemp("trivial")), "plant": unpacked["MwipPlant"]}


def fuzz(exe: Path, fmu_dir: Path, work: Path, seeds: Path, seconds: int) -> tuple[subprocess.CompletedProcess, dict]:
    """Run the fuzzer on ``fmu_dir`` from ``seeds`` (new inputs go to ``work/corpus``, artifacts to ``work``).

    Returns the process and its figures: ``runs``, ``cov``, ``ft``, ``corpus`` (the last status line),
    ``exec_per_sec``, ``peak_rss_mb`` (``-print_final_stats``) and ``artifacts`` (files libFuzzer wrote).
    """
    (work / "corpus").mkdir(parents=True)
    # Leaks: LeakSanitizer's check at the exit, not libFuzzer's after every input that allocated more
    # than it freed (nearly every input, Python's caches grow): that pass scans the interpreter's whole
    # heap each time, 16 inputs/s instead of 230 on the plant. A leak is still a report and a failed
    # run; to find its input, replay the corpus: the fuzzer with -detect_leaks=1 -runs=0 DIR.
    command = [
        str(exe),
        "-detect_leaks=0",
        f"-max_total_time={seconds}",
        f"-timeout={FUZZ_TIMEOUT}",
        "-rss_limit_mb=4096",
        "-print_final_stats=1",
        f"-artifact_prefix={work}/",
        str(work / "corpus"),
        str(seeds),
    ]
    env = {**c_host_env(), "MWIP_FUZZ_FMU": str(fmu_dir), **SANITIZER_ENV}
    p = subprocess.run(command, capture_output=True, text=True, env=env, timeout=seconds + FUZZ_TIMEOUT + 300)
    figures = {"artifacts": sorted(f.name for f in work.iterdir() if f.is_file())}
    done = re.findall(r"#(\d+)\s+DONE\s+cov: (\d+) ft: (\d+) corp: (\d+)/", p.stderr)
    if done:
        figures.update(zip(("runs", "cov", "ft", "corpus"), map(int, done[-1])))
    for key, name in (("exec_per_sec", "average_exec_per_sec"), ("peak_rss_mb", "peak_rss_mb")):
        m = re.search(rf"stat::{name}:\s+(\d+)", p.stderr)
        if m:
            figures[key] = int(m.group(1))
    return p, figures


@pytest.mark.parametrize("target", ["trivial", "plant"])
def test_the_fuzzer_finds_no_crash_report_leak_or_hang_from_the_seed_corpus(fuzzer, fuzz_targets, tmp_path, target):
    p, figures = fuzz(fuzzer, fuzz_targets[target], tmp_path, CORPUS / target, FUZZ_SECONDS)
    print(f"fuzz {target}: {FUZZ_SECONDS} s, {figures}")
    report = REPORT.search(p.stderr) or re.search(r"ERROR: libFuzzer|==\d+== ERROR", p.stderr)
    # Done: the run reached its time limit (not a crash, leak, timeout or out-of-memory exit).
    done = f"Done {figures.get('runs')} runs" in p.stderr
    assert p.returncode == 0 and not report and not figures["artifacts"] and done, f"{figures}\n{p.stderr[-8000:]}"
    # Beyond the seeds: the run executed mutated inputs, not only the seeds (a few thousand in 30 s here; the
    # bound is loose so that a slow machine passes too: no test depends on the machine's speed).
    assert figures["runs"] > 2 * len(list((CORPUS / target).iterdir())), figures


#: Planted at the head of fmi2DeSerializeFMUstate: a read one byte past the bytes given.
READ_PAST_THE_STATE = """\
    if (serializedState && size) {
        volatile fmi2Byte past = serializedState[size];
        (void)past;
    }
"""


def test_the_fuzzer_reports_a_defect_planted_in_the_runtime(toolchain, fuzz_targets, tmp_path):
    """A read one byte past the serialized state: the fuzz test's checks see it (crash, report, artifact)."""
    runtime_copy = Path(shutil.copytree(RUNTIME_DIR, tmp_path / "runtime"))
    source = runtime_copy / "fmi2_python.c"
    head = "fmi2Status fmi2DeSerializeFMUstate("
    text = source.read_text()
    body = text.index("{\n", text.index(head)) + 2
    source.write_text(text[:body] + READ_PAST_THE_STATE + text[body:])
    exe = compile_fuzzer(tmp_path / "fuzz_fmi2", tuple(sorted(runtime_copy.glob("*.c"))))
    p, figures = fuzz(exe, fuzz_targets["plant"], tmp_path / "run", CORPUS / "plant", FUZZ_SECONDS)
    assert p.returncode != 0 and "ERROR: AddressSanitizer: heap-buffer-overflow" in p.stderr, p.stderr[-4000:]
    assert "fmi2DeSerializeFMUstate" in p.stderr and any(a.startswith("crash-") for a in figures["artifacts"]), figures


def test_the_seed_corpus_is_what_its_generator_writes(tmp_path):
    """tests/fuzz_corpus is ``python tests/fuzz_seeds.py``'s output for the harness as it is (its opcodes)."""
    import fuzz_seeds

    written = fuzz_seeds.write(tmp_path)
    for target, seeds in written.items():
        committed = {f.name: f.read_bytes() for f in (CORPUS / target).iterdir()}
        assert committed == seeds, f"tests/fuzz_corpus/{target} is stale: run python tests/fuzz_seeds.py"
        assert 20 <= len(seeds) <= 100 and all(seeds.values())  # a few dozen, none empty
