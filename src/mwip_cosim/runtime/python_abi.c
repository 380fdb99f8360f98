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
/* The process's global scope (the program and every RTLD_GLOBAL library), if it has an
 * interpreter. Not RTLD_DEFAULT: on glibc that is NULL, the "not found" of this function. */
static Library loaded_python(void) {
    Library global = dlopen(NULL, RTLD_NOW);
    if (global && dlsym(global, "Py_IsInitialized")) return global;
    if (global) dlclose(global);
    return NULL;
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

#ifndef _WIN32
#include <limits.h>
#include <sys/stat.h>
#include <wchar.h>

static int is_file(const char* path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/*
 * The home (prefix) of the libpython just loaded, for an interpreter started here: the directory
 * above the first lib/python3.X/os.py found going up from the library's own directory. Without it
 * CPython derives its prefix from the `python3` first on PATH (its getpath), which may be another
 * installation or a virtual environment: another standard library, or none. PYTHONHOME, if set,
 * wins (Python reads it). Returns 0 with `home` set, 1 if PYTHONHOME is set, -1 if not found.
 */
static int find_home(Library lib, char* home, size_t size, char* error, size_t esize) {
    if (getenv("PYTHONHOME") && getenv("PYTHONHOME")[0]) return 1;
    const char* (*get_version)(void) = (const char* (*)(void))symbol(lib, "Py_GetVersion");
    int major = 0, minor = 0;
    if (!get_version || sscanf(get_version(), "%d.%d", &major, &minor) != 2) {
        snprintf(error, esize, "cannot read the version of the Python library");
        return -1;
    }
    Dl_info info;
    char dir[PATH_MAX], probe[PATH_MAX + 64];
    if (!dladdr((void*)py.Py_InitializeEx, &info) || !info.dli_fname || !realpath(info.dli_fname, dir)) {
        snprintf(error, esize, "cannot locate the Python %d.%d library file", major, minor);
        return -1;
    }
    char library[PATH_MAX];
    snprintf(library, sizeof library, "%s", dir);
    for (char* slash = strrchr(dir, '/'); slash; slash = strrchr(dir, '/')) {
        *slash = '\0'; /* dir: one level up */
        snprintf(probe, sizeof probe, "%s/lib/python%d.%d/os.py", dir, major, minor);
        if (is_file(probe)) {
            snprintf(home, size, "%s", dir[0] ? dir : "/");
            return 0;
        }
    }
    snprintf(error, esize,
             "cannot find the standard library of %s (no lib/python%d.%d/os.py in a directory above it); set "
             "PYTHONHOME to its prefix",
             library, major, minor);
    return -1;
}
#endif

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
#ifndef _WIN32
        /* On Windows CPython finds its home from its DLL's location by itself. */
        static char home[PATH_MAX];
        static wchar_t* whome;
        int found = find_home(lib, home, sizeof home, start_error, sizeof start_error);
        if (found < 0) return -1;
        if (found == 0) {
            void (*set_home)(const wchar_t*) = (void (*)(const wchar_t*))symbol(lib, "Py_SetPythonHome");
            wchar_t* (*decode)(const char*, size_t*) = (wchar_t * (*)(const char*, size_t*)) symbol(lib, "Py_DecodeLocale");
            if (!set_home || !decode || !(whome = decode(home, NULL))) {
                snprintf(start_error, sizeof start_error,
                         "%s has no Py_SetPythonHome/Py_DecodeLocale: set PYTHONHOME=%s", source, home);
                return -1;
            }
            set_home(whome); /* kept for the interpreter's life, as the API requires */
        }
#endif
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
static int sigint_depth;     /* calls of this library inside a hold */
static int sigint_installed; /* this library's recorder is the process's SIGINT action */
static struct sigaction sigint_saved;
static volatile sig_atomic_t sigint_pending;

static void record_sigint(int signum, siginfo_t* info, void* context) {
    (void)signum, (void)info, (void)context;
    sigint_pending = 1;
}

/* The recorder's action. Every FMU's binary is a copy of this library, with its own statics; the
 * mask {SIGINT, SIGURG} marks a recorder of any copy, so that a copy finding another's installed
 * (two FMUs stepping in two threads) leaves it alone instead of saving it as the host's action. */
static struct sigaction recorder_action(void) {
    struct sigaction a;
    memset(&a, 0, sizeof a);
    a.sa_sigaction = record_sigint;
    sigemptyset(&a.sa_mask);
    sigaddset(&a.sa_mask, SIGINT);
    sigaddset(&a.sa_mask, SIGURG);
    a.sa_flags = SA_SIGINFO | SA_RESTART;
    return a;
}

static int is_recorder(const struct sigaction* a) {
    return (a->sa_flags & SA_SIGINFO) && sigismember(&a->sa_mask, SIGURG) == 1 &&
           sigismember(&a->sa_mask, SIGINT) == 1 && sigismember(&a->sa_mask, SIGTERM) == 0;
}

void hold_sigint(void) {
    pthread_mutex_lock(&sigint_lock);
    if (sigint_depth++ == 0) {
        struct sigaction recorder = recorder_action(), previous;
        sigaction(SIGINT, &recorder, &previous);
        if (is_recorder(&previous)) {
            sigaction(SIGINT, &previous, NULL); /* another copy's hold: it records, it restores */
        } else {
            sigint_saved = previous;
            sigint_installed = 1;
        }
    }
    pthread_mutex_unlock(&sigint_lock);
}

void release_sigint(void) {
    int deliver = 0;
    pthread_mutex_lock(&sigint_lock);
    if (--sigint_depth == 0 && sigint_installed) {
        struct sigaction current;
        sigaction(SIGINT, &sigint_saved, &current);
        if (current.sa_sigaction != record_sigint) sigaction(SIGINT, &current, NULL); /* not ours any more */
        sigint_installed = 0;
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
