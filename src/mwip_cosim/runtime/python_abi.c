/*
 * python_abi.c - one CPython interpreter for every FMU instance of the process.
 *
 * Which interpreter: the one the process already has (a Python host: fmpy, libcosimpy, our master),
 * found by name in the process's global scope; otherwise (a C or C++ host) a libpython loaded here
 * with RTLD_GLOBAL, so that the standard library's compiled modules, which do not link libpython
 * themselves, find its symbols, and started with Py_InitializeEx(0): no Python signal handlers in a
 * host that did not ask for them. It is never finalized: the host may still hold instances, and
 * other FMUs of the process share it; the operating system reclaims it at exit. Unloading this
 * library leaves the interpreter as it is (nothing here runs at unload).
 *
 * Every FMU's binary is its own copy of this library, with its own statics. What must be one per
 * process is therefore kept where every copy finds it: the start is serialized by a lock named
 * after the process id (a POSIX named semaphore, a Windows named mutex), and the SIGINT hold's
 * state lives in the interpreter (a capsule in `sys`), changed only with the GIL held.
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
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <semaphore.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>
#include <wchar.h>
#define THREAD_LOCAL __thread
#endif

PythonApi py;

static int start_status = 1; /* 1: not tried yet, 0: started, -1: failed (message in start_error) */
static char start_error[2048];
static THREAD_LOCAL int thread_ready;

/* -- platform: libraries and the process-wide start lock ---------------------------------------- */

#ifdef _WIN32
static SRWLOCK copy_lock = SRWLOCK_INIT;
#define LOCK() AcquireSRWLockExclusive(&copy_lock)
#define UNLOCK() ReleaseSRWLockExclusive(&copy_lock)
typedef HMODULE Library;
typedef HANDLE ProcessLock;
static void* symbol(Library lib, const char* name) { return (void*)GetProcAddress(lib, name); }
/* A full path's dependencies (vcruntime140.dll ...) are searched beside it first. */
static Library open_library(const char* path) { return LoadLibraryExA(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH); }
static const char* load_error(void) {
    static char text[64];
    snprintf(text, sizeof text, "LoadLibrary failed, error %lu", (unsigned long)GetLastError());
    return text;
}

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

static ProcessLock process_lock(void) {
    char name[64];
    snprintf(name, sizeof name, "Local\\mwip-fmi2-python-%lu", (unsigned long)GetCurrentProcessId());
    HANDLE mutex = CreateMutexA(NULL, FALSE, name);
    if (mutex) WaitForSingleObject(mutex, INFINITE);
    return mutex;
}

static void process_unlock(ProcessLock mutex) {
    if (!mutex) return;
    ReleaseMutex(mutex);
    CloseHandle(mutex);
}
#else
static pthread_mutex_t copy_lock = PTHREAD_MUTEX_INITIALIZER;
#define LOCK() pthread_mutex_lock(&copy_lock)
#define UNLOCK() pthread_mutex_unlock(&copy_lock)
typedef void* Library;
typedef sem_t* ProcessLock;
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

static void lock_name(char* name, size_t size) { snprintf(name, size, "/mwip-py-%ld", (long)getpid()); }

/* Two FMU binaries instantiated at once from two threads must not both start an interpreter. The
 * semaphore is unlinked once the start is done: a copy that creates a new one later finds the
 * interpreter running. Without named semaphores (no /dev/shm), only this copy's lock serializes. */
static ProcessLock process_lock(void) {
    char name[64];
    lock_name(name, sizeof name);
    sem_t* sem = sem_open(name, O_CREAT, 0600, 1);
    if (sem == SEM_FAILED) return NULL;
    while (sem_wait(sem) != 0 && errno == EINTR) {
    }
    return sem;
}

static void process_unlock(ProcessLock sem) {
    if (!sem) return;
    char name[64];
    lock_name(name, sizeof name);
    sem_unlink(name);
    sem_post(sem);
    sem_close(sem);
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
static int is_dir(const char* path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/*
 * The home (prefix) of the libpython just loaded, for an interpreter started here. Without one,
 * CPython derives its prefix from the `python3` first on PATH (its getpath): another installation
 * or a virtual environment, another standard library or none. The library's own directory and the
 * two above it are searched for pythonX.Y/ holding os.py and lib-dynload/ (lib, lib64, Debian's
 * multiarch lib/<triplet>); the home is the directory above that. Returns 1 with `home` set, 0 to
 * leave CPython's own search (PYTHONHOME set, or no standard library found beside the library).
 */
static int find_home(Library lib, char* home, size_t size) {
    if (getenv("PYTHONHOME") && getenv("PYTHONHOME")[0]) return 0;
    const char* (*get_version)(void) = (const char* (*)(void))symbol(lib, "Py_GetVersion");
    int major = 0, minor = 0;
    Dl_info info;
    char dir[PATH_MAX], probe[PATH_MAX + 64];
    if (!get_version || sscanf(get_version(), "%d.%d", &major, &minor) != 2) return 0;
    if (!dladdr((void*)py.Py_InitializeEx, &info) || !info.dli_fname || !realpath(info.dli_fname, dir)) return 0;
    for (int level = 0; level < 3; level++) {
        char* slash = strrchr(dir, '/');
        if (!slash || slash == dir) return 0;
        *slash = '\0'; /* dir: the library's directory, then one level up */
        snprintf(probe, sizeof probe, "%s/python%d.%d/lib-dynload", dir, major, minor);
        if (is_dir(probe)) {
            snprintf(probe, sizeof probe, "%s/python%d.%d/os.py", dir, major, minor);
            struct stat st;
            if (stat(probe, &st) == 0) {
                slash = strrchr(dir, '/');
                if (!slash) return 0;
                *slash = '\0';
                snprintf(home, size, "%s", dir[0] ? dir : "/");
                return 1;
            }
        }
    }
    return 0;
}
#endif

/* Load (if needed) and resolve; with the process-wide lock held. */
static int start_locked(const char* recorded) {
    char missing[1024], name[64], tried[1536] = "";
    Library lib = loaded_python();
    const char* source = "the process";
    if (!lib) {
        const char* chosen = getenv("MWIP_LIBPYTHON");
        if (chosen && chosen[0]) {
            /* An explicit choice: used, or the start fails with why (no silent fallback). */
            lib = open_library(chosen);
            if (!lib) {
                snprintf(start_error, sizeof start_error, "MWIP_LIBPYTHON=%s cannot be loaded: %s", chosen,
                         load_error());
                return -1;
            }
            source = chosen;
        }
        if (!lib && recorded && recorded[0]) {
            lib = open_library(recorded);
            if (lib) source = recorded;
            else snprintf(tried, sizeof tried, " the library recorded at build time, %s: %s;", recorded, load_error());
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
        if (find_home(lib, home, sizeof home)) {
            void (*set_home)(const wchar_t*) = (void (*)(const wchar_t*))symbol(lib, "Py_SetPythonHome");
            wchar_t* (*decode)(const char*, size_t*) = (wchar_t * (*)(const char*, size_t*)) symbol(lib, "Py_DecodeLocale");
            if (set_home && decode && (whome = decode(home, NULL))) set_home(whome); /* kept: the API requires it */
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
    if (start_status == 1) {
        ProcessLock lock = process_lock();
        start_status = start_locked(recorded);
        process_unlock(lock);
    }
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

/* -- SIGINT held back during long calls --------------------------------------------------------- */

#ifndef _WIN32
/* One per process, in a capsule `sys._mwip_fmi2_sigint` (never freed), changed with the GIL held.
 * Nothing the capsule points to may be in this library: it outlives any one FMU's binary. */
typedef struct {
    int depth;                       /* long calls in progress, of every copy */
    struct sigaction saved;          /* the host's action, while a recorder is installed */
    volatile sig_atomic_t pending;   /* SIGINT came during the hold */
    void* pinned;                    /* the installing copy, kept loaded if it left while others were in */
} SigintHold;

#define SIGINT_CAPSULE "_mwip_fmi2_sigint"

static SigintHold* sigint_hold; /* this copy's pointer to the process's one (looked up once) */

static void record_sigint(int signum) {
    (void)signum;
    if (sigint_hold) sigint_hold->pending = 1;
}

static SigintHold* shared_hold(void) {
    if (sigint_hold) return sigint_hold;
    PyObject* capsule = py.PySys_GetObject(SIGINT_CAPSULE); /* borrowed */
    SigintHold* hold = capsule ? py.PyCapsule_GetPointer(capsule, SIGINT_CAPSULE) : NULL;
    if (!hold) {
        py.PyErr_Clear();
        /* The capsule keeps a pointer to its name: on the heap, never freed, not in this copy's
         * constants, which go when the host unloads this FMU while the capsule stays. */
        hold = calloc(1, sizeof *hold);
        char* name = malloc(sizeof SIGINT_CAPSULE);
        if (name) memcpy(name, SIGINT_CAPSULE, sizeof SIGINT_CAPSULE);
        capsule = hold && name ? py.PyCapsule_New(hold, name, NULL) : NULL;
        if (!capsule || py.PySys_SetObject(SIGINT_CAPSULE, capsule) < 0) {
            py.PyErr_Clear();
            if (capsule) py.Py_DecRef(capsule);
            free(hold);
            free(name);
            return NULL;
        }
        py.Py_DecRef(capsule);
    }
    sigint_hold = hold;
    return hold;
}

static void hold_sigint(void) {
    SigintHold* hold = shared_hold();
    if (!hold || hold->depth++ > 0) return;
    struct sigaction recorder;
    memset(&recorder, 0, sizeof recorder);
    recorder.sa_handler = record_sigint;
    sigemptyset(&recorder.sa_mask);
    recorder.sa_flags = SA_RESTART;
    hold->pending = 0;
    sigaction(SIGINT, &recorder, &hold->saved);
    /* This copy's code is the action now. No pin yet: while this call is in progress, the host
     * cannot unload this copy (release_sigint pins it if it leaves before the others). */
}

/* Keep this copy mapped (a reference of the dynamic loader), or NULL. */
static void* pin_self(void) {
    Dl_info info;
    return dladdr((void*)record_sigint, &info) && info.dli_fname ? dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD)
                                                                : NULL;
}

/* Returns 1 if SIGINT came during the hold (to be raised once the GIL is released). */
static int release_sigint(void) {
    SigintHold* hold = sigint_hold;
    if (!hold) return 0;
    if (--hold->depth > 0) {
        /* Other calls are still in, of this FMU or another: if this copy's recorder is the action,
         * this copy must stay mapped until the last of them restores the host's action, even if the
         * host unloads this FMU meanwhile. Only here, not at every call: the loader's lookups cost
         * microseconds per doStep. */
        struct sigaction current;
        if (!hold->pinned && sigaction(SIGINT, NULL, &current) == 0 && current.sa_handler == record_sigint)
            hold->pinned = pin_self();
        return 0;
    }
    sigaction(SIGINT, &hold->saved, NULL);
    int deliver = hold->pending;
    hold->pending = 0;
    if (hold->pinned) dlclose(hold->pinned);
    hold->pinned = NULL;
    return deliver;
}
#else
static void hold_sigint(void) {}
static int release_sigint(void) { return 0; }
#endif

PyGILState_STATE python_enter_held(void) {
    PyGILState_STATE state = python_enter();
    hold_sigint();
    return state;
}

void python_leave_held(PyGILState_STATE state) {
    int deliver = release_sigint();
    python_leave(state);
#ifndef _WIN32
    if (deliver) raise(SIGINT); /* the host's action again: Python's raises KeyboardInterrupt in the host */
#else
    (void)deliver;
#endif
}
