"""A thread's Python state is released when the thread ends: a C host does not grow per thread.

A thread that Python has not seen (a C host's, libcosim's workers) gets a thread state at its first
FMI call, kept for its later calls; the runtime releases it when the thread ends (a pthread key's
destructor, ``src/mwip_cosim/runtime/python_abi.c``). Before, it stayed: 5000 short-lived threads with
one ``fmi2GetReal`` each grew a C host by about 21 MB with CPython 3.11 and newer (a thread state with its
frame stack), 1.4 MB with 3.8 to 3.10. ``fmi_host short-threads`` runs such threads one after another on
one initialized instance and prints its resident set before and after them.

The key's destructor is code of an FMU's binary: that binary stays mapped for good once it made the key,
also when the host unloads it while such a thread still runs (:data:`UNLOAD_HOST`); without that, the
thread's end jumps into unmapped memory.
"""

from __future__ import annotations

import re
import subprocess
import textwrap

import pytest
from test_python_versions import require

from mwip_cosim.build import c_compiler, c_host_env, fmi_headers
from mwip_cosim.build import unpack_fmu as unpack

pytestmark = pytest.mark.integration

#: The most a C host may grow over the threads: what does not depend on their number (malloc's arenas,
#: the first thread's) fits many times; one kept thread state per thread does not.
GROWTH_KB = 2048

#: A C host whose thread calls the FMU, then waits while the main thread frees the instance and
#: dlcloses the binary, then ends (its thread state released by the key's destructor, in that binary).
UNLOAD_HOST = textwrap.dedent(
    """
    #include <dlfcn.h>
    #include <pthread.h>
    #include <stdio.h>
    #include <stdlib.h>
    #include "fmi2FunctionTypes.h"

    static void logger(fmi2ComponentEnvironment e, fmi2String name, fmi2Status status, fmi2String category,
                       fmi2String message, ...) {
        (void)e; (void)category;
        printf("[%s %d] %s\\n", name, (int)status, message);
    }
    static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};
    static fmi2GetRealTYPE* get_real;
    static fmi2Component instance;
    static pthread_mutex_t mutex = PTHREAD_MUTEX_INITIALIZER;
    static pthread_cond_t changed = PTHREAD_COND_INITIALIZER;
    static int phase; /* 1: the thread has called, 2: the binary is unloaded */

    static void advance(int to) {
        pthread_mutex_lock(&mutex);
        phase = to;
        pthread_cond_broadcast(&changed);
        pthread_mutex_unlock(&mutex);
    }
    static void await(int at_least) {
        pthread_mutex_lock(&mutex);
        while (phase < at_least) pthread_cond_wait(&changed, &mutex);
        pthread_mutex_unlock(&mutex);
    }
    static void* worker(void* arg) {
        (void)arg;
        fmi2ValueReference vr = 0;
        double y;
        printf("fmi2GetReal returned %d\\n", (int)get_real(instance, &vr, 1, &y));
        advance(1);
        await(2);
        return NULL; /* the thread ends: the key's destructor runs */
    }
    int main(int argc, char** argv) {
        char path[4096], resources[4096];
        if (argc < 4) return 1;
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
        snprintf(resources, sizeof resources, "file://%s/resources", argv[1]);
        void* binary = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (!binary) return 1;
        fmi2InstantiateTYPE* instantiate = (fmi2InstantiateTYPE*)dlsym(binary, "fmi2Instantiate");
        fmi2FreeInstanceTYPE* free_instance = (fmi2FreeInstanceTYPE*)dlsym(binary, "fmi2FreeInstance");
        get_real = (fmi2GetRealTYPE*)dlsym(binary, "fmi2GetReal");
        instance = instantiate("instance", fmi2CoSimulation, argv[3], resources, &CALLBACKS, fmi2False, fmi2False);
        if (!instance) return 2;
        /* fmi2GetReal is allowed from initialization mode on (FMI 2.0 section 4.2.4). */
        fmi2EnterInitializationModeTYPE* enter =
            (fmi2EnterInitializationModeTYPE*)dlsym(binary, "fmi2EnterInitializationMode");
        if (enter(instance) != fmi2OK) return 3;
        pthread_t thread;
        pthread_create(&thread, NULL, worker, NULL);
        await(1);
        free_instance(instance);
        printf("dlclose returned %d\\n", dlclose(binary));
        advance(2);
        pthread_join(thread, NULL);
        printf("joined\\n");
        return 0;
    }
    """
)


def short_threads(c_host, fmu_dir, n: int, env: dict[str, str] | None = None) -> int:
    """``fmi_host short-threads FMU N``: every call fmi2OK; returns the growth of the resident set in kB."""
    p = subprocess.run(
        [str(c_host), "short-threads", str(fmu_dir), str(n)],
        capture_output=True,
        text=True,
        env=env or c_host_env(),
        timeout=600,
    )
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    m = re.search(rf"short-threads: {n} rss_before_kb=(\d+) rss_after_kb=(\d+) failed=(\d+)", p.stdout)
    assert m and m.group(3) == "0", p.stdout
    return int(m.group(2)) - int(m.group(1))


def test_5000_short_lived_threads_with_one_call_each_do_not_grow_the_c_host(c_host, unpacked):
    growth = short_threads(c_host, unpacked["MwipPlant"], 5000)
    assert growth <= GROWTH_KB, f"+{growth} kB over 5000 threads"


@pytest.mark.parametrize("minor", [(3, 8), (3, 9), (3, 10), (3, 11), (3, 12), (3, 13)], ids=lambda m: f"{m[0]}.{m[1]}")
def test_every_cpython_releases_the_state_of_a_thread_that_ended(c_host, raising_fmu, tmp_path, minor):
    # The raising test slave (plain pythonfmu), not the plant: the plant's code needs 3.9. 20000 threads,
    # so that the smaller thread states of 3.8 to 3.10 (about 280 bytes each) would exceed the bound too.
    inst = require(minor)
    env = {**c_host_env(), "MWIP_LIBPYTHON": str(inst.library)}
    growth = short_threads(c_host, unpack(raising_fmu, tmp_path), 20000, env)
    assert growth <= GROWTH_KB, f"+{growth} kB over 20000 threads with CPython {inst.version}"


def test_a_thread_that_ends_after_the_host_unloaded_the_fmu(raising_fmu, tmp_path):
    source, host = tmp_path / "unload_host.c", tmp_path / "unload_host"
    source.write_text(UNLOAD_HOST)
    command = [*c_compiler(), "-O2", f"-I{fmi_headers()}", "-o", str(host), str(source), "-ldl", "-lpthread"]
    subprocess.run(command, check=True, capture_output=True, text=True)
    fmu = unpack(raising_fmu, tmp_path)
    guid = re.search(r'guid="([^"]+)"', (fmu / "modelDescription.xml").read_text()).group(1)
    p = subprocess.run(
        [str(host), str(fmu), "RaisingSlave", guid], capture_output=True, text=True, env=c_host_env(), timeout=120
    )
    assert p.returncode == 0, f"exit {p.returncode} (a signal: the thread's end ran unmapped code)\n{p.stdout}"
    assert "fmi2GetReal returned 0" in p.stdout and "dlclose returned 0" in p.stdout, p.stdout
    assert p.stdout.rstrip().endswith("joined"), p.stdout
