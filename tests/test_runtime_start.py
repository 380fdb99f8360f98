"""The interpreter's start in a C host: a start that is killed, kept waiting or interrupted stops no later one.

The start (loading libpython, ``Py_InitializeEx``) is serialized across the FMU binaries of a process by a
lock named after the process id (``src/mwip_cosim/runtime/python_abi.c``): flock(2) on
``$TMPDIR/mwip-py-<pid>.lock``, which the kernel releases when its holder dies, waited for at most
``MWIP_START_LOCK_TIMEOUT`` seconds (60 by default). The runtime before it used a POSIX named semaphore,
``/dev/shm/sem.mwip-py-<pid>``, which a holder killed during the start left at 0: every later process with
that process id waited in ``sem_wait`` forever, and PID namespaces and containers give every run the same
one (1).

Each host here runs in a PID namespace of its own (``unshare --pid --fork --mount-proc``), so that every
run is PID 1 (checked) and meets what the runs before it left; with a ``TMPDIR`` of the test (the lock
files) and a private ``/dev/shm`` (bound in the namespace's mount namespace), so that a regression to a
semaphore leaves it in the test's directory, not on the machine. The moments of the kills are counted
from a sign that the start is under way (libpython mapped into the host), not from the spawn, so that
they fall into the start on a slow machine too; a test checks that some fell into the locked part.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from signals import default_sigint
from tools import require_tool

from mwip_cosim.build import c_host_env

pytestmark = pytest.mark.integration

#: The lock file of a PID-1 host in the test's TMPDIR.
LOCK = "mwip-py-1.lock"
#: The killed hosts: 20 moments after the start began, over the start and the slave's construction
#: (the lock is held for about the first 50-100 ms of them on an idle machine).
MOMENTS_S = np.linspace(0.0, 0.150, 20)
#: How long a start may take before the test calls it hung: a guard against a hang, not a speed claim
#: (a start takes about 0.1 s here).
START_S = 5.0
#: How long to wait for a sign before the test calls it missing (a hang guard too).
SIGN_S = 60.0

#: Creates the old runtime's semaphore ``/mwip-py-1`` at count 0, as a holder killed during its start left it.
PLANT_SEMAPHORE = (
    "import ctypes, os\n"
    "libc = ctypes.CDLL(None, use_errno=True)\n"
    "libc.sem_open.restype = ctypes.c_void_p\n"
    "sem = libc.sem_open(b'/mwip-py-1', os.O_CREAT, ctypes.c_uint(0o600), ctypes.c_uint(0))\n"
    "assert sem, os.strerror(ctypes.get_errno())\n"
)


@dataclass
class Sandbox:
    """The directories the hosts of one test share: their TMPDIR (``locks``) and their /dev/shm (``shm``)."""

    locks: Path
    shm: Path

    @property
    def lock(self) -> Path:
        return self.locks / LOCK


@pytest.fixture(scope="module")
def namespaces(tmp_path_factory) -> None:
    """Whether this machine lets the tests run a command as PID 1 of a new PID namespace with a bind mount."""
    probe = tmp_path_factory.mktemp("probe")
    ok = False
    if require_tool("unshare", why="every host runs as PID 1 of a PID namespace of its own"):
        p = subprocess.run(namespaced(Sandbox(probe, probe), "sh", "-c", "echo $$"), capture_output=True, text=True)
        ok = p.returncode == 0 and p.stdout.strip() == "1"
    require_tool("unshare --pid --fork --mount-proc with a bind mount (root)", ok, "a host that is PID 1")


@pytest.fixture
def sandbox(tmp_path, namespaces) -> Sandbox:
    box = Sandbox(tmp_path / "locks", tmp_path / "shm")
    box.locks.mkdir()
    box.shm.mkdir()
    return box


def namespaced(box: Sandbox, *command: object, pid: bool = True) -> list[str]:
    """``command`` as PID 1 of a new PID namespace (``pid``), in a new mount namespace with ``box.shm`` as /dev/shm.

    ``--kill-child``: when unshare dies (a timeout), the host dies with it.
    """
    script = 'mount --bind "$0" /dev/shm && exec "$@"'
    namespaces = ["--pid", "--fork", "--kill-child", "--mount-proc"] if pid else ["--mount", "--fork", "--kill-child"]
    return ["unshare", *namespaces, "sh", "-c", script, str(box.shm), *map(str, command)]


def host_env(box: Sandbox, **extra: str) -> dict[str, str]:
    return {**c_host_env(), "TMPDIR": str(box.locks), **extra}


@contextmanager
def started(command: list[str], env: dict[str, str]):
    """The process of ``command`` (stdout and stderr in one text pipe), killed if the test leaves it running."""
    p = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=default_sigint
    )
    try:
        yield p
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()


def wait_for(p: subprocess.Popen, condition, what: str):
    """Poll ``condition`` (returns a true value, or raises OSError while the process is not there yet)."""
    deadline = time.monotonic() + SIGN_S
    while time.monotonic() < deadline:
        try:
            found = condition()
        except OSError:
            found = None
        if found:
            return found
        if p.poll() is not None:
            pytest.fail(f"the host ended (exit {p.returncode}) before {what}:\n{p.communicate()[0][-3000:]}")
        time.sleep(0.0005)
    pytest.fail(f"no sign of {what} within {SIGN_S} s: the host hangs")


def the_host(p: subprocess.Popen, c_host: Path) -> int:
    """The process id (here) of the C host that unshare ``p`` runs, once it has exec'd it."""

    def child() -> int | None:
        for pid in open(f"/proc/{p.pid}/task/{p.pid}/children").read().split():
            if os.readlink(f"/proc/{pid}/exe") == str(c_host):
                return int(pid)
        return None

    return wait_for(p, child, "the C host's exec")


def namespace_pid(pid: int) -> int:
    """The process id of ``pid`` in its own (innermost) PID namespace."""
    line = next(line for line in open(f"/proc/{pid}/status") if line.startswith("NSpid:"))
    return int(line.split()[-1])


def libpython_mapped(pid: int) -> bool:
    """The sign that a start is under way: libpython is in the process's memory map."""
    return "/libpython" in open(f"/proc/{pid}/maps").read()


def has_open(pid: int, path: Path) -> bool:
    return any(os.readlink(f"/proc/{pid}/fd/{fd}") == str(path) for fd in os.listdir(f"/proc/{pid}/fd"))


def instantiates(c_host: Path, box: Sandbox, plant: Path, **env: str) -> str:
    """``c_host init PLANT 0`` as PID 1 of a new namespace; it must end in START_S with the FMU stepped. Its output."""
    with started(namespaced(box, c_host, "init", plant, 0), host_env(box, **env)) as p:
        try:
            out, _ = p.communicate(timeout=START_S)
        except subprocess.TimeoutExpired:
            pytest.fail(
                f"a start as PID 1 has not ended within {START_S} s: it hangs (lock: {os.listdir(box.locks)}, "
                f"/dev/shm: {os.listdir(box.shm)})"
            )
    assert p.returncode == 0 and "fmi2DoStep returned 0" in out, out
    return out


@contextmanager
def held(path: Path):
    """The start lock ``path`` held by this process (another live process, to the host) until the block ends."""
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield
        fcntl.flock(f, fcntl.LOCK_UN)


def test_hosts_killed_during_instantiate_stop_no_later_start(c_host, unpacked, sandbox):
    plant = unpacked["MwipPlant"]
    inside = 0
    for moment in MOMENTS_S:
        # `run` steps for seconds after the instantiation (1000 s of a fallen, frozen plant): every kill
        # lands in a live host.
        with started(namespaced(sandbox, c_host, "run", plant, 1000, 1e-3, "theta_b"), host_env(sandbox)) as p:
            host = the_host(p, c_host)
            assert namespace_pid(host) == 1  # every run the same process id, as in a container
            wait_for(p, lambda host=host: libpython_mapped(host), "the start (libpython mapped)")
            time.sleep(moment)  # the moment of the kill, not a wait for a condition
            os.kill(host, signal.SIGKILL)
            out, _ = p.communicate(timeout=SIGN_S)
        assert p.returncode != 0 and "late_max_abs=" not in out, out  # killed before its end
        # The host locked the lock file (or the old runtime's semaphore) before libpython was mapped and
        # removes it when its start is done: there after the kill means killed inside the locked start.
        inside += sandbox.lock.exists() or (sandbox.shm / "sem.mwip-py-1").exists()
    assert inside >= 1, "no kill fell into the locked part of the start: the test did not exercise it"
    for _ in range(20):
        instantiates(c_host, sandbox, plant)
    assert not sandbox.lock.exists()  # the first start after the kills removed what they left


def test_the_stale_semaphore_of_the_old_runtime_stops_no_start(c_host, unpacked, sandbox):
    # What every host killed during its start left with the runtime before (it hung every later PID 1).
    p = subprocess.run(namespaced(sandbox, sys.executable, "-c", PLANT_SEMAPHORE), capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (sandbox.shm / "sem.mwip-py-1").exists()
    instantiates(c_host, sandbox, unpacked["MwipPlant"])


def test_a_start_waits_for_a_held_lock_and_goes_on_when_it_is_released(c_host, unpacked, sandbox):
    with open(sandbox.lock, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # held by another live process (this one), before the host starts
        with started(namespaced(sandbox, c_host, "init", unpacked["MwipPlant"], 0), host_env(sandbox)) as p:
            host = the_host(p, c_host)
            wait_for(p, lambda: has_open(host, sandbox.lock), "the host opening the start lock")
            assert not libpython_mapped(host) and p.poll() is None  # waiting, before its start ...
            time.sleep(1.0)
            assert not libpython_mapped(host) and p.poll() is None  # ... and still, a second later
            fcntl.flock(lock, fcntl.LOCK_UN)
            out, _ = p.communicate(timeout=SIGN_S)
    assert p.returncode == 0 and "fmi2DoStep returned 0" in out, out
    assert not sandbox.lock.exists()  # removed by the host once its start was done


def test_a_lock_that_is_never_released_fails_the_start_with_a_message_after_the_bound(c_host, unpacked, sandbox):
    with held(sandbox.lock):
        with started(
            namespaced(sandbox, c_host, "init", unpacked["MwipPlant"], 0),
            host_env(sandbox, MWIP_START_LOCK_TIMEOUT="1"),
        ) as p:
            out, _ = p.communicate(timeout=SIGN_S)
    assert p.returncode == 2 and "instantiate instance failed" in out, out  # fmi2Instantiate returned NULL
    assert (
        f"fmi2Instantiate: the interpreter's start lock {sandbox.lock} was not released within 1 s" in out
        and "set MWIP_START_LOCK_TIMEOUT (seconds) to wait longer" in out
    ), out


#: A ``sitecustomize`` that ``Py_InitializeEx`` runs inside the start (its ``site`` import): it marks the
#: moment and holds the start open for a second, so that the signal certainly lands inside it.
INSIDE_THE_START = (
    "import os, pathlib, time\npathlib.Path(os.environ['MWIP_TEST_INSIDE_START']).touch()\ntime.sleep(1.0)\n"
)


def test_ctrl_c_during_the_start_ends_the_host_after_the_start(c_host, unpacked, sandbox, tmp_path):
    site, inside = tmp_path / "site", tmp_path / "inside"
    site.mkdir()
    (site / "sitecustomize.py").write_text(INSIDE_THE_START)
    env = host_env(sandbox, PYTHONPATH=str(site), MWIP_TEST_INSIDE_START=str(inside))
    # Not PID 1 of a PID namespace: that one ignores a SIGINT whose action is the default one.
    command = namespaced(sandbox, c_host, "run", unpacked["MwipPlant"], 1000, 1e-3, "theta_b", pid=False)
    with started(command, env) as p:
        host = the_host(p, c_host)
        wait_for(p, inside.exists, "the start (Py_InitializeEx running sitecustomize)")
        assert [*os.listdir(sandbox.locks), *os.listdir(sandbox.shm)], "inside the start, its lock is held"
        os.kill(host, signal.SIGINT)
        out, _ = p.communicate(timeout=SIGN_S)
    assert p.returncode != 0 and "late_max_abs=" not in out, out  # SIGINT's default action ended the host ...
    # ... but only once the start was done: its lock (or the old runtime's semaphore) removed.
    left = [*os.listdir(sandbox.locks), *os.listdir(sandbox.shm)]
    assert not left, f"the host died inside its start, SIGINT not held back: it left {left}"
