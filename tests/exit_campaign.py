#!/usr/bin/env python3
"""Exit campaign: many process lives that load both FMUs, step, free, unload and exit normally.

pythonfmu 0.7's runtime wrote into freed memory at every process exit (a static shared_ptr
released by a library destructor): "corrupted double-linked list", exit code 134 now and then.
This script runs N separate processes, ``--jobs`` at a time, and records how each one ended:

- half are Python processes driving the FMUs through fmpy (``fmpy.fmi2.FMU2Slave``): instantiate
  MwipPlant and TsmcNdoController, setupExperiment, enter/exit initialization mode, 50 steps of
  1 ms of the closed loop, terminate, freeInstance (fmpy's ``freeInstance`` also unloads the
  library, ``freeLibrary``; the life checks that the binaries are no longer mapped), then the
  end of the script: a normal interpreter exit, no ``os._exit``;
- half are plain C host processes (``fmi_host loop PLANT CONTROLLER 0.05 0.001``, compiled from
  ``src/mwip_cosim/c_host/fmi_host.c``), which dlclose both binaries at the end and return from
  ``main``; their interpreter is the libpython the runtime loads (never finalized).

A life passes when it exits with code 0 (a signal is a negative code), its stderr holds none of
glibc's or CPython's crash texts (:data:`CRASH_TEXTS`), and it printed the closed loop's last
theta_b; every life computes the same loop, so every value must be the same, bit for bit.
``MALLOC_PERTURB_`` fills freed and new heap blocks with a pattern (glibc), so that a use after
free at exit reads garbage and crashes instead of passing by luck; ``LIBC_FATAL_STDERR_=1``
keeps glibc's abort message on stderr (not the terminal).

Exit codes are a coarse detector: a write into freed memory crashes only when it hits something
that matters, and with pythonfmu 0.7's own binary in place of the runtime 100 lives of this
campaign all exited 0 on the development machine. ``tests/test_runtime_valgrind.py`` runs one
fmpy life under memcheck, which reports that bug at every exit; this campaign is the statistical
complement (many exits, two at a time, both hosts).

CI (``tests/test_runtime_exit.py``) runs 100 lives, two at a time. The soak run, 1000 lives::

    python build_fmus.py --out build/fmus
    python tests/exit_campaign.py --fmus build/fmus --lives 1000 --jobs 2

Exit code 0 when every life passed, 1 otherwise; ``--json FILE`` writes every life's record.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

MODELS = ("MwipPlant", "TsmcNdoController")
STEPS = 50
STEP = 1e-3

#: Texts of a crash on stderr: glibc's heap checks, the shell's and CPython's fatal messages.
CRASH_TEXTS = (
    "corrupted",
    "double free",
    "Segmentation",
    "Aborted",
    "free(): ",
    "malloc(): ",
    "Fatal Python error",
    "core dumped",
    "Unhandled exception",  # Wine's, for a Windows process that crashed (tests/test_windows.py)
    "Unhandled page fault",
)

#: One fmpy life: ``python -c FMPY_LIFE PLANT_DIR CONTROLLER_DIR STEPS STEP``, a normal exit at its end.
FMPY_LIFE = textwrap.dedent(
    """
    import sys

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    plant_dir, controller_dir, steps, h = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    STATES = ["theta_w", "omega_w", "theta_b", "omega_b"]


    def open_fmu(directory, name):
        md = read_model_description(directory + "/modelDescription.xml")
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=directory, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=name)
        fmu.instantiate()
        return fmu, vr


    plant, pvr = open_fmu(plant_dir, "plant")
    controller, cvr = open_fmu(controller_dir, "controller")
    for fmu in (plant, controller):
        fmu.setupExperiment(startTime=0.0, stopTime=steps * h)
        fmu.enterInitializationMode()


    def exchange():  # mwip-cosim's order, the C host's too: plant -> controller -> u -> plant
        x = plant.getReal([pvr[s] for s in STATES])
        controller.setReal([cvr[s] for s in STATES], x)
        plant.setReal([pvr["u"]], controller.getReal([cvr["u"]]))
        return x


    exchange()
    for fmu in (plant, controller):
        fmu.exitInitializationMode()
    x = exchange()
    for k in range(steps):  # fmpy raises on a status above Warning
        plant.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        controller.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        x = exchange()
    for fmu in (plant, controller):
        fmu.terminate()
        fmu.freeInstance()  # fmpy: fmi2FreeInstance, then freeLibrary (dlclose)
    with open("/proc/self/maps") as maps:
        mapped = sorted({line.split()[-1] for line in maps if "/binaries/linux64/" in line})
    assert not mapped, f"still mapped after freeInstance: {mapped}"
    print(f"theta_b_end={x[2]!r}", flush=True)
    """
)


@dataclass
class Life:
    """How one process life ended."""

    index: int
    kind: str  # "fmpy", "c_host"; "wine_python", "wine_c_host" (tests/test_windows.py)
    returncode: int | None  # None: timed out (and killed)
    seconds: float
    value: float | None = None  # the closed loop's last theta_b
    crash_texts: list[str] = field(default_factory=list)
    stderr_tail: str = ""

    @property
    def ok(self) -> bool:
        return self.returncode == 0 and not self.crash_texts and self.value is not None

    def describe(self) -> str:
        if self.returncode is None:
            end = "timed out"
        elif self.returncode < 0:
            end = f"killed by {signal.Signals(-self.returncode).name}"
        else:
            end = f"exit {self.returncode}"
        found = f", stderr: {self.crash_texts}" if self.crash_texts else ""
        value = "" if self.value is not None else ", no theta_b_end printed"
        return f"life {self.index} ({self.kind}): {end}{found}{value}"


@dataclass
class Campaign:
    """Every life of a campaign, and its wall time."""

    lives: list[Life]
    wall_s: float
    jobs: int

    @property
    def failed(self) -> list[Life]:
        return [life for life in self.lives if not life.ok]

    @property
    def values(self) -> set[float]:
        return {life.value for life in self.lives if life.value is not None}

    @property
    def ok(self) -> bool:
        return not self.failed and len(self.values) == 1

    def summary(self) -> str:
        codes = collections.Counter((life.kind, life.returncode) for life in self.lives)
        kinds = collections.Counter(life.kind for life in self.lives)
        lines = [
            f"{len(self.lives)} lives ({', '.join(f'{n} {k}' for k, n in sorted(kinds.items()))}), "
            f"{self.jobs} at a time, {self.wall_s:.1f} s wall",
            "exit codes: " + ", ".join(f"{k} {c}: {n}" for (k, c), n in sorted(codes.items(), key=str)),
            f"distinct theta_b_end values: {sorted(self.values)}",
        ]
        lines += [life.describe() for life in self.failed]
        lines.append("PASS" if self.ok else "FAIL")
        return "\n".join(lines)


def crash_texts(stderr: str) -> list[str]:
    """The :data:`CRASH_TEXTS` that occur in ``stderr``."""
    return [text for text in CRASH_TEXTS if text in stderr]


def life_environment(base: dict[str, str], perturb: bool) -> dict[str, str]:
    """``base`` with glibc's heap diagnostics on (see the module docstring)."""
    env = dict(base)
    env["LIBC_FATAL_STDERR_"] = "1"
    if perturb:
        env["MALLOC_PERTURB_"] = "165"
    return env


def parse_value(stdout: str) -> float | None:
    """The last ``theta_b_end=...`` of a life's output (the C host prints it after its loop), or the ``end``
    (``float.hex``) of the JSON object that ``tests/ctypes_host.py loop`` prints."""
    lines = stdout.strip().splitlines()
    if lines and lines[-1].startswith("{"):
        try:
            return float.fromhex(json.loads(lines[-1])["end"])
        except (ValueError, KeyError, TypeError):
            return None
    for token in reversed(stdout.split()):
        if token.startswith("theta_b_end="):
            try:
                return float(token.split("=", 1)[1])
            except ValueError:
                return None
    return None


def run_life(index: int, command: list[str], env: dict[str, str], kind: str, timeout: float) -> Life:
    """Run one life to its end and record it."""
    t0 = time.perf_counter()
    try:
        p = subprocess.run(command, capture_output=True, text=True, env=env, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        stderr = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else exc.stderr or ""
        return Life(index, kind, None, time.perf_counter() - t0, None, crash_texts(stderr), stderr[-2000:])
    life = Life(index, kind, p.returncode, time.perf_counter() - t0, parse_value(p.stdout), crash_texts(p.stderr))
    if not life.ok:
        life.stderr_tail = (p.stderr or p.stdout)[-2000:]
    return life


def unpack_fmus(fmus: Path, out: Path) -> dict[str, Path]:
    """Unpack the campaign's FMUs (:data:`MODELS`) of ``fmus`` into ``out``: model to directory."""
    from mwip_cosim.build import unpack_fmu

    dirs = {}
    for model in MODELS:
        fmu = fmus / f"{model}.fmu"
        if not fmu.is_file():
            raise FileNotFoundError(f"{fmu} not found (build the FMUs: python build_fmus.py --out {fmus})")
        dirs[model] = unpack_fmu(fmu, out)
    return dirs


def run_campaign(
    fmus: Path,
    lives: int,
    jobs: int = 2,
    c_host: Path | None = None,
    perturb: bool = True,
    timeout: float = 120.0,
    progress=None,
) -> Campaign:
    """Run ``lives`` process lives, ``jobs`` at a time: even indices fmpy, odd ones the C host.

    Parameters
    ----------
    fmus : pathlib.Path
        Directory with MwipPlant.fmu and TsmcNdoController.fmu.
    lives : int
        Number of processes.
    jobs : int
        Processes at a time.
    c_host : pathlib.Path, optional
        The compiled C host; compiled into a temporary directory when not given.
    perturb : bool
        Run with ``MALLOC_PERTURB_`` (see the module docstring).
    timeout : float
        Seconds before a life counts as hung (and is killed).
    progress : callable, optional
        Called with every :class:`Life` as it ends.

    Returns
    -------
    Campaign
        Every life, in index order.
    """
    with tempfile.TemporaryDirectory(prefix="exit_campaign_") as tmp:
        tmp_path = Path(tmp)
        dirs = unpack_fmus(Path(fmus), tmp_path)
        if c_host is None:
            from mwip_cosim.build import compile_c_host

            c_host = compile_c_host(tmp_path / "fmi_host")
        plant, controller = str(dirs["MwipPlant"].resolve()), str(dirs["TsmcNdoController"].resolve())
        python_env = life_environment(os.environ, perturb)
        # The C host's environment as in tests/conftest.py: PATH only, no Python variables.
        c_env = life_environment({"PATH": os.environ["PATH"]}, perturb)
        fmpy_command = [sys.executable, "-X", "faulthandler", "-c", FMPY_LIFE, plant, controller, str(STEPS), str(STEP)]
        c_command = [str(c_host), "loop", plant, controller, repr(STEPS * STEP), repr(STEP)]

        def life(index: int) -> Life:
            if index % 2 == 0:
                return run_life(index, fmpy_command, python_env, "fmpy", timeout)
            return run_life(index, c_command, c_env, "c_host", timeout)

        return run_lives(life, lives, jobs, progress)


def run_lives(life, lives: int, jobs: int, progress=None) -> Campaign:
    """Run ``life(index)`` for ``lives`` indices, ``jobs`` at a time; each returns its :class:`Life`.

    Parameters
    ----------
    life : callable
        ``life(index) -> Life``: one process, run to its end (:func:`run_life`).
    lives : int
        Number of processes.
    jobs : int
        Processes at a time.
    progress : callable, optional
        Called with every :class:`Life` as it ends.

    Returns
    -------
    Campaign
        Every life, in index order.
    """
    t0 = time.perf_counter()
    results = []
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        for future in concurrent.futures.as_completed([pool.submit(life, i) for i in range(lives)]):
            results.append(future.result())
            if progress:
                progress(results[-1])
    return Campaign(sorted(results, key=lambda r: r.index), time.perf_counter() - t0, jobs)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fmus", type=Path, required=True, help="directory with MwipPlant.fmu, TsmcNdoController.fmu")
    parser.add_argument("--lives", type=int, default=100, help="number of processes (default 100)")
    parser.add_argument("--jobs", type=int, default=2, help="processes at a time (default 2)")
    parser.add_argument("--c-host", type=Path, help="compiled fmi_host (default: compile it)")
    parser.add_argument("--no-perturb", action="store_true", help="run without MALLOC_PERTURB_")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per life (default 120)")
    parser.add_argument("--json", type=Path, help="write every life's record to this file")
    args = parser.parse_args(argv)

    done = []

    def progress(life: Life) -> None:
        done.append(life)
        if not life.ok:
            print(life.describe(), file=sys.stderr, flush=True)
        if len(done) % 100 == 0:
            print(f"{len(done)}/{args.lives} lives", file=sys.stderr, flush=True)

    campaign = run_campaign(args.fmus, args.lives, args.jobs, args.c_host, not args.no_perturb, args.timeout, progress)
    print(campaign.summary())
    if args.json:
        records = [asdict(life) | {"ok": life.ok} for life in campaign.lives]
        args.json.write_text(json.dumps({"wall_s": campaign.wall_s, "jobs": campaign.jobs, "lives": records}, indent=1))
    return 0 if campaign.ok else 1


if __name__ == "__main__":
    sys.exit(main())
