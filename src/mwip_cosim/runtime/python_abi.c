/*
 * python_abi.c - one CPython interpreter for every FMU instance of the process.
 *
 * Which interpreter: the one the process already has (a Python host: fmpy, libcosimpy, our master),
 * found by name among the loaded libraries; otherwise (a C or C++ host) a libpython loaded here with
 * RTLD_GLOBAL, so that the standard library's compiled modules, which do not link libpython
 * themselves, find its symbols, and started with Py_InitializeEx(0): no Python signal handlers in a
 * host that did not ask for them. It is never finalized: the host may still hold instances, and
 * other FMUs of the process share it; the operating system reclaims it at exit. Unloading this
 * library leaves the interpreter as it is (nothing here runs at unload).
 *
 * Threads: an FMI host may call from any OS thread. A thread that Python already knows (a Python
 * thread of a Python host, or the thread that started the interpreter here) uses its own thread
 * state. Any other thread gets one at its first call, kept for the thread's life, so that no call
 * creates or destroys a thread state: PyGILState_Ensure then only takes the GIL.
 */
#include "python_abi.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
/* PSAPI_VERSION 2: psapi.h declares K32EnumProcessModules, which kernel32.dll exports (no psapi.dll). */
#ifndef PSAPI_VERSION
#define PSAPI_VERSION 2
#endif
#include <psapi.h>
#ifdef _MSC_VER
#define THREAD_LOCAL __declspec(thread)
#else
#define THREAD_LOCAL __thread /* MinGW (gcc, clang, zig cc): __declspec(thread) is MSVC's spelling */
#endif
#else
#include <dlfcn.h>
#include <pthread.h>
#include <signal.h>
#define THREAD_LOCAL __thread
#endif

PythonApi py;

static int start_status = 1; /* 1: not tried yet, 0: started, -1: failed (message in start_error) */
static char start_error[2048];
static THREAD_LOCAL int thread_ready;

#ifdef _WIN32
static SRWLOCK start_lock = SRWLOCK_INIT;
#define LOCK() AcquireSRWLockExclusive(&start_lock)
#define UNLOCK() ReleaseSRWLockExclusive(&start_lock)
typedef HMODULE Library;
static void* symbol(Library lib, const char* name) { return (void*)GetProcAddress(lib, name); }
static Library open_library(const char* path) { return LoadLibraryA(path); }
static const char* load_error(void) { return "LoadLibrary failed"; }

/* A Python host has a pythonXY.dll loaded: the first module that exports Py_IsInitialized. */
static Library loaded_python(void) {
    HMODULE modules[1024];
    DWORD needed = 0;
    if (!K32EnumProcessModules(GetCurrentProcess(), modules, sizeof modules, &needed)) return NULL;
    for (DWORD i = 0; i < needed / sizeof(HMODULE) && i < 1024; i++) {
        if (GetProcAddress(modules[i], "Py_IsInitialized") && GetProcAddress(modules[i], "PyGILState_Ensure"))
            return modules[i];
    }
    return NULL;
}
#else
static pthread_mutex_t start_lock = PTHREAD_MUTEX_INITIALIZER;
#define LOCK() pthread_mutex_lock(&start_lock)
#define UNLOCK() pthread_mutex_unlock(&start_lock)
typedef void* Library;
static void* symbol(Library lib, const char* name) { return dlsym(lib, name); }
/* RTLD_GLOBAL also promotes a libpython that some other library loaded RTLD_LOCAL. */
static Library open_library(const char* path) { return dlopen(path, RTLD_NOW | RTLD_GLOBAL); }
static const char* load_error(void) {
    const char* e = dlerror();
    return e ? e : "dlopen failed";
}
static Library loaded_python(void) {
    return dlsym(RTLD_DEFAULT, "Py_IsInitialized") ? RTLD_DEFAULT : NULL;
}
#endif

/* The documented search, after MWIP_LIBPYTHON and the recorded library: newest CPython first. */
static int search_name(int index, char* out, size_t size) {
    const int newest = 14, oldest = 8, n = newest - oldest + 1;
    if (index < n) {
        int minor = newest - index;
#if defined(_WIN32)
        snprintf(out, size, "python3%d.dll", minor);
#elif defined(__APPLE__)
        snprintf(out, size, "libpython3.%d.dylib", minor);
#else
        snprintf(out, size, "libpython3.%d.so.1.0", minor);
#endif
        return 1;
    }
    if (index == n) {
#if defined(_WIN32)
        snprintf(out, size, "python3.dll");
#elif defined(__APPLE__)
        snprintf(out, size, "libpython3.dylib");
#else
        snprintf(out, size, "libpython3.so");
#endif
        return 1;
    }
    return 0;
}

static int resolve(Library lib, char* missing, size_t size) {
    int ok = 1;
    missing[0] = '\0';
#define MWIP_PY_RESOLVE(ret, name, args)                                                     \
    *(void**)(&py.name) = symbol(lib, #name);                                                \
    if (!py.name) {                                                                          \
        ok = 0;                                                                              \
        strncat(missing, " " #name, size - strlen(missing) - 1);                             \
    }
    MWIP_PY_FUNCTIONS(MWIP_PY_RESOLVE)
#undef MWIP_PY_RESOLVE
    const char* data[3] = {"_Py_NoneStruct", "_Py_TrueStruct", "_Py_FalseStruct"};
    PyObject** slots[3] = {&py.None, &py.True, &py.False};
    for (int i = 0; i < 3; i++) {
        *slots[i] = (PyObject*)symbol(lib, data[i]);
        if (!*slots[i]) {
            ok = 0;
            strncat(missing, " ", size - strlen(missing) - 1);
            strncat(missing, data[i], size - strlen(missing) - 1);
        }
    }
    return ok;
}

static int start_locked(const char* recorded) {
    char missing[1024], name[64], tried[1536] = "";
    Library lib = loaded_python();
    const char* source = "the process";
    if (!lib) {
        const char* candidates[2] = {getenv("MWIP_LIBPYTHON"), recorded};
        const char* labels[2] = {"MWIP_LIBPYTHON", "the library recorded at build time"};
        for (int i = 0; i < 2 && !lib; i++) {
            if (!candidates[i] || !candidates[i][0]) continue;
            lib = open_library(candidates[i]);
            if (lib) {
                source = candidates[i];
            } else {
                size_t used = strlen(tried);
                snprintf(tried + used, sizeof tried - used, " %s %s: %s;", labels[i], candidates[i], load_error());
            }
        }
        for (int i = 0; !lib && search_name(i, name, sizeof name); i++) {
            lib = open_library(name);
            if (lib) source = name;
        }
        if (!lib) {
            snprintf(start_error, sizeof start_error,
                     "no Python interpreter in this process and no libpython could be loaded (tried%s then the "
                     "search list libpython3.14 ... libpython3.8, libpython3: not found); set MWIP_LIBPYTHON to "
                     "the path of a CPython 3 shared library",
                     tried[0] ? tried : " nothing recorded;");
            return -1;
        }
    }
    if (!resolve(lib, missing, sizeof missing)) {
        snprintf(start_error, sizeof start_error, "%s lacks functions of the Python stable ABI:%s", source, missing);
        return -1;
    }
    if (!py.Py_IsInitialized()) {
        py.Py_InitializeEx(0);
        if (!py.Py_IsInitialized()) {
            snprintf(start_error, sizeof start_error, "Py_InitializeEx failed for %s", source);
            return -1;
        }
        /* This thread keeps the main thread state; the GIL is free for whichever thread calls next. */
        py.PyEval_SaveThread();
        thread_ready = 1;
    }
    return 0;
}

int python_start(const char* recorded, char* error, size_t size) {
    LOCK();
    if (start_status == 1) start_status = start_locked(recorded);
    UNLOCK();
    if (start_status != 0 && error) snprintf(error, size, "%s", start_error);
    return start_status;
}

PyGILState_STATE python_enter(void) {
    if (!thread_ready) {
        if (!py.PyGILState_GetThisThreadState()) {
            /* A thread Python has not seen: its thread state is created now and kept (the first
             * Ensure is never released), so later calls from this thread only take the GIL. */
            py.PyGILState_Ensure();
            py.PyEval_SaveThread();
        }
        thread_ready = 1;
    }
    return py.PyGILState_Ensure();
}

void python_leave(PyGILState_STATE state) { py.PyGILState_Release(state); }

#ifndef _WIN32
static pthread_mutex_t sigint_lock = PTHREAD_MUTEX_INITIALIZER;
static int sigint_depth;
static struct sigaction sigint_saved;
static volatile sig_atomic_t sigint_pending;

static void record_sigint(int signum) {
    (void)signum;
    sigint_pending = 1;
}

void hold_sigint(void) {
    pthread_mutex_lock(&sigint_lock);
    if (sigint_depth++ == 0) {
        struct sigaction recorder;
        memset(&recorder, 0, sizeof recorder);
        recorder.sa_handler = record_sigint;
        sigemptyset(&recorder.sa_mask);
        recorder.sa_flags = SA_RESTART;
        sigaction(SIGINT, &recorder, &sigint_saved);
    }
    pthread_mutex_unlock(&sigint_lock);
}

void release_sigint(void) {
    int deliver = 0;
    pthread_mutex_lock(&sigint_lock);
    if (--sigint_depth == 0) {
        sigaction(SIGINT, &sigint_saved, NULL);
        deliver = sigint_pending;
        sigint_pending = 0;
    }
    pthread_mutex_unlock(&sigint_lock);
    if (deliver) raise(SIGINT); /* now the host's handler: Python's raises KeyboardInterrupt in the host */
}
#else
void hold_sigint(void) {}
void release_sigint(void) {}
#endif
