/*
 * python_abi.c - one CPython interpreter for every FMU instance of the process.
 *
 * Which interpreter: the one the process already has (a Python host: fmpy, libcosimpy, our master),
 * found by name in the process's global scope; otherwise (a C or C++ host) a libpython loaded here
 * with RTLD_GLOBAL, so that the standard library's compiled modules, which do not link libpython
 * themselves, find its symbols, and started with Py_InitializeEx(0): no Python signal handlers in a
 * host that did not ask for them; SIGINT is held back while it starts. It is never finalized: the
 * host may still hold instances, and other FMUs of the process share it; the operating system
 * reclaims it at exit. Unloading this library leaves the interpreter as it is (nothing here runs at
 * unload).
 *
 * Every FMU's binary is its own copy of this library, with its own statics. What must be one per
 * process is therefore kept where every copy finds it: the start is serialized by a lock named
 * after the process id, one that the kernel releases when its holder dies (flock(2) on a file in
 * the temp dir, a Windows named mutex) and that is waited for at most MWIP_START_LOCK_TIMEOUT
 * seconds (60 by default); the SIGINT hold's state and the thread-end key live in the interpreter
 * (capsules in `sys`), changed only with the GIL held.
 *
 * Threads: an FMI host may call from any OS thread. A thread that Python already knows (a Python
 * thread of a Python host, or the thread that started the interpreter here) uses its own thread
 * state. Any other thread gets one at its first call, kept for the thread's life, so that no call
 * creates or destroys a thread state: PyGILState_Ensure then only takes the GIL. On POSIX the
 * thread state is released when the thread ends (a pthread key's destructor); on Windows it stays
 * until the process ends.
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
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>
#include <wchar.h>
#define THREAD_LOCAL __thread
#endif

PythonApi py;

static int start_status = 1; /* 1: not tried yet, 0: started, -1: failed (message in start_error) */
static char start_error[8192];
static THREAD_LOCAL int thread_ready;

/* The start lock's wait bound without MWIP_START_LOCK_TIMEOUT, in seconds. A start holds the lock
 * for 50-100 ms (loading libpython, Py_InitializeEx), seconds on a machine that is swapping: a
 * holder still there after a minute is stuck, and the host gets a message instead. */
#define START_LOCK_BOUND_S 60.0

/* The longest wait for the start lock, in seconds: MWIP_START_LOCK_TIMEOUT if it is a number above
 * 0 (at most 10^6), otherwise START_LOCK_BOUND_S. The tests set a short one. */
static double lock_bound(void) {
    const char* text = getenv("MWIP_START_LOCK_TIMEOUT");
    char* end = NULL;
    double seconds = text ? strtod(text, &end) : 0.0;
    return text && end != text && *end == '\0' && seconds > 0.0 && seconds <= 1e6 ? seconds : START_LOCK_BOUND_S;
}

/* -- platform: libraries and the process-wide start lock ---------------------------------------- */

#ifdef _WIN32
static SRWLOCK copy_lock = SRWLOCK_INIT;
#define LOCK() AcquireSRWLockExclusive(&copy_lock)
#define UNLOCK() ReleaseSRWLockExclusive(&copy_lock)
typedef HMODULE Library;
typedef HANDLE ProcessLock;
static void* symbol(Library lib, const char* name) { return (void*)GetProcAddress(lib, name); }
/* An absolute path's dependencies (vcruntime140.dll ...) are searched beside it first: the altered
 * search path, which Windows defines for absolute paths only. Anything else (python313.dll, a
 * relative path) is searched for in the standard order (search_places). */
static Library open_library(const char* path) {
    int absolute = (path[0] && path[1] == ':' && (path[2] == '\\' || path[2] == '/')) ||
                   (path[0] == '\\' && path[1] == '\\');
    return LoadLibraryExA(path, NULL, absolute ? LOAD_WITH_ALTERED_SEARCH_PATH : 0);
}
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

/* A named mutex cannot outlive its process (the object goes with its last handle, and a process id
 * is reused only after that), and one whose holding thread ended is handed over as WAIT_ABANDONED:
 * nothing stale to wait for. The wait is bounded all the same, for a holder that is stuck. Returns
 * 0 (locked, or no mutex: only this copy's lock serializes), or -1 with the message in `error`. */
static int process_lock(ProcessLock* lock, char* error, size_t size) {
    char name[64];
    snprintf(name, sizeof name, "Local\\mwip-fmi2-python-%lu", (unsigned long)GetCurrentProcessId());
    *lock = CreateMutexA(NULL, FALSE, name);
    if (!*lock) return 0;
    double bound = lock_bound();
    DWORD waited = WaitForSingleObject(*lock, (DWORD)(bound * 1000.0));
    if (waited == WAIT_OBJECT_0 || waited == WAIT_ABANDONED) return 0; /* abandoned: its holder died; ours now */
    if (waited == WAIT_TIMEOUT)
        snprintf(error, size,
                 "the interpreter's start lock %s was not released within %g s (another FMU of this process is "
                 "starting the interpreter and does not finish); set MWIP_START_LOCK_TIMEOUT (seconds) to wait longer",
                 name, bound);
    else
        snprintf(error, size, "waiting for the interpreter's start lock %s failed, error %lu", name,
                 (unsigned long)GetLastError());
    CloseHandle(*lock);
    *lock = NULL;
    return -1;
}

static void process_unlock(ProcessLock* lock) {
    if (!*lock) return;
    ReleaseMutex(*lock);
    CloseHandle(*lock);
}
#else
static pthread_mutex_t copy_lock = PTHREAD_MUTEX_INITIALIZER;
#define LOCK() pthread_mutex_lock(&copy_lock)
#define UNLOCK() pthread_mutex_unlock(&copy_lock)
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

/*
 * The start lock: two FMU binaries instantiated at once from two threads must not both start an
 * interpreter. It is flock(2) on $TMPDIR/mwip-py-<pid>.lock (/tmp without a usable TMPDIR), opened
 * O_CLOEXEC.
 *
 * Why not the POSIX named semaphore of before: its count lives in /dev/shm, not in the process, so
 * a holder killed during the start left it at 0, and every later process with the same process id
 * (PID namespaces and containers reuse them, PID 1 above all) waited in sem_wait forever. A flock
 * belongs to an open file description, which the kernel closes when its process dies, however it
 * dies: a killed holder leaves the file behind, unlocked, and the next process with its id locks it
 * at once (and removes it). O_CLOEXEC keeps it out of programs the host starts meanwhile; a child
 * the host forks without exec shares the description, so the unlock is an explicit LOCK_UN, which
 * releases it for both, before the close.
 *
 * Why not an abstract unix socket bound as the lock ("\0mwip-py-<pid>", also released at death and
 * with no file at all): it is Linux's only (this file also builds for macOS), an abstract name has no
 * permissions (any local user could bind it first and block every start of that process id), and a
 * child forked during the start keeps the name bound until it exits or closes it: there is no
 * LOCK_UN for a bound socket.
 *
 * The unlink race: the file is unlinked once the start is done, as the semaphore was, so that the
 * temp dir does not collect one file per process. A copy may have opened the file before the unlink
 * and get its lock after it: it then holds a lock that nobody else can find, while a third copy
 * creates a new file of that name and locks that one, and both would start. So a copy that gets the
 * lock checks that the name still refers to the file it locked (device and inode), and otherwise
 * opens the name again; and the holder unlinks before it unlocks, so that this check is never
 * passed by a file about to go.
 *
 * The wait: polled (LOCK_NB, every 10 ms) up to lock_bound(), since a blocking flock cannot be
 * bounded without a signal or a thread of our own. Processes with the same id in different PID
 * namespaces that share the temp dir take turns (a start each, 50-100 ms). A file of
 * that name that a process of another user holds locked ends the wait at the bound with the message;
 * one that cannot be opened (no temp dir, another user's file) leaves this copy's mutex as the only
 * serialization, as the semaphore did without /dev/shm.
 */
typedef struct {
    int fd; /* -1: no process-wide lock */
    char path[PATH_MAX];
} ProcessLock;

static double monotonic_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* The lock file, opened (created if need be) in $TMPDIR, or in /tmp if that fails; -1 if neither can
 * be. Every copy of the process tries the same directories in the same order. */
static int open_lock_file(char* path, size_t size) {
    const char* tmpdir = getenv("TMPDIR");
    const char* dirs[2] = {tmpdir && tmpdir[0] == '/' ? tmpdir : "/tmp", "/tmp"};
    for (int i = 0; i < 2; i++) {
        snprintf(path, size, "%s/mwip-py-%ld.lock", dirs[i], (long)getpid());
        int fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0600);
        if (fd >= 0) return fd;
    }
    return -1;
}

/* Returns 0 (locked, or no usable file: lock->fd is then -1), or -1 with the message in `error`. */
static int process_lock(ProcessLock* lock, char* error, size_t size) {
    lock->fd = -1;
    double bound = lock_bound(), deadline = monotonic_s() + bound;
    const struct timespec nap = {0, 10 * 1000 * 1000};
    for (;;) {
        int fd = open_lock_file(lock->path, sizeof lock->path);
        if (fd < 0) return 0;
        while (flock(fd, LOCK_EX | LOCK_NB) != 0) {
            if (errno != EWOULDBLOCK && errno != EINTR) { /* e.g. a file system without locks */
                close(fd);
                return 0;
            }
            if (monotonic_s() >= deadline) {
                close(fd);
                snprintf(error, size,
                         "the interpreter's start lock %s was not released within %g s (held by another FMU of this "
                         "process starting the interpreter, or by a process with this process id in another PID "
                         "namespace); set MWIP_START_LOCK_TIMEOUT (seconds) to wait longer",
                         lock->path, bound);
                return -1;
            }
            nanosleep(&nap, NULL);
        }
        struct stat locked, named;
        if (fstat(fd, &locked) != 0 ||
            (stat(lock->path, &named) == 0 && locked.st_dev == named.st_dev && locked.st_ino == named.st_ino)) {
            lock->fd = fd;
            return 0;
        }
        close(fd); /* unlinked by its holder meanwhile: the name's file now, or a new one */
    }
}

static void process_unlock(ProcessLock* lock) {
    if (lock->fd < 0) return;
    unlink(lock->path);
    flock(lock->fd, LOCK_UN);
    close(lock->fd);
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

/* What the search list holds, in words: "python314.dll ... python38.dll, python3.dll" (and the same
 * for the other platforms' names), for the message of a failed search. */
static void search_list(char* out, size_t size) {
    char first[64], last[64], fallback[64];
    int n = 0;
    while (search_name(n, last, sizeof last)) n++;
    search_name(0, first, sizeof first);
    search_name(n - 2, last, sizeof last);
    search_name(n - 1, fallback, sizeof fallback);
    snprintf(out, size, "%s ... %s, %s", first, last, fallback);
}

#ifdef _WIN32
/* Appends "what place" to the list in `out`; a place that the API could not give (its length n is 0,
 * or the buffer's size or more) is named as such. */
static void append_place(char* out, size_t size, const char* what, const char* place, DWORD n, DWORD room) {
    size_t used = strlen(out);
    const char* text = n == 0 ? "(not known)" : n >= room ? "(longer than the buffer)" : place;
    if (used + 1 < size) snprintf(out + used, size - used, "%s%s %s", used ? ", " : "", what, text);
}

/* The folders where LoadLibrary looks for a bare name, in its order: the standard search order for
 * desktop applications with SafeDllSearchMode on (the default), for a host that added no folders of
 * its own (SetDllDirectory, AddDllDirectory): the host's folder, the system folder, the 16-bit system
 * folder, the Windows folder, the current folder, then PATH, as this process has them now. A list
 * longer than `size` ends in "(cut)". */
static void search_places(char* out, size_t size) {
    char dir[MAX_PATH] = "", windows[MAX_PATH] = "", system16[MAX_PATH + 8] = "", path[32768];
    out[0] = '\0';
    DWORD n = GetModuleFileNameA(NULL, dir, MAX_PATH);
    if (n && n < MAX_PATH) {
        char* slash = strrchr(dir, '\\');
        if (slash) *slash = '\0';
    }
    append_place(out, size, "the host's folder", dir, n, MAX_PATH);
    n = GetSystemDirectoryA(dir, MAX_PATH);
    append_place(out, size, "the system folder", dir, n, MAX_PATH);
    DWORD w = GetWindowsDirectoryA(windows, MAX_PATH);
    if (w && w < MAX_PATH) snprintf(system16, sizeof system16, "%s\\System", windows);
    append_place(out, size, "the 16-bit system folder", system16, w, MAX_PATH);
    append_place(out, size, "the Windows folder", windows, w, MAX_PATH);
    n = GetCurrentDirectoryA(MAX_PATH, dir);
    append_place(out, size, "the current folder", dir, n, MAX_PATH);
    n = GetEnvironmentVariableA("PATH", path, sizeof path);
    append_place(out, size, "PATH", n ? path : "", n ? n : 1, sizeof path);
    if (strlen(out) + 1 >= size && size > 8) strcpy(out + size - 7, " (cut)");
}
#endif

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

#ifndef _WIN32
static void* pin_self(int flags);
#endif

/* Load (if needed: `lib` is the process's interpreter, or NULL) and resolve; with the process-wide
 * lock held. */
static int start_locked(Library lib, const char* recorded) {
    char missing[1024], name[64], tried[1536] = "";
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
        char unloadable[512] = ""; /* names found but not loaded: not a DLL, a dependency missing ... */
        for (int i = 0; !lib && search_name(i, name, sizeof name); i++) {
            lib = open_library(name);
            if (lib) source = name;
#ifdef _WIN32
            DWORD code = lib ? 0 : GetLastError();
            size_t used = strlen(unloadable);
            if (code && code != ERROR_MOD_NOT_FOUND && used + 1 < sizeof unloadable)
                snprintf(unloadable + used, sizeof unloadable - used, "%s%s (error %lu)", used ? ", " : "", name,
                         (unsigned long)code);
#endif
        }
        if (!lib) {
            char names[256];
            search_list(names, sizeof names);
#ifdef _WIN32
            char places[6144];
            search_places(places, sizeof places);
            if (unloadable[0])
                snprintf(start_error, sizeof start_error,
                         "no Python interpreter in this process and no Python DLL could be loaded: MWIP_LIBPYTHON is "
                         "not set; of %s, found in the DLL search path but not loaded: %s (the search: %s); set "
                         "MWIP_LIBPYTHON to the full path of a working CPython 3 pythonXY.dll",
                         names, unloadable, places);
            else
                snprintf(start_error, sizeof start_error,
                         "no Python interpreter in this process and no Python DLL could be loaded: MWIP_LIBPYTHON is "
                         "not set, and none of %s is in the DLL search path (%s); set MWIP_LIBPYTHON to the full "
                         "path of a CPython 3 pythonXY.dll (C:\\...\\python313.dll), or add its folder to PATH",
                         names, places);
#else
            snprintf(start_error, sizeof start_error,
                     "no Python interpreter in this process and no libpython could be loaded (tried%s then the "
                     "search list %s: not found); set MWIP_LIBPYTHON to the path of a CPython 3 shared library",
                     tried[0] ? tried : " nothing recorded;", names);
#endif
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
        /* The home, decoded as CPython decodes paths (Py_DecodeLocale), in static storage as
         * Py_SetPythonHome asks: CPython 3.7 and newer copy it, older ones keep the pointer, so for
         * those this copy stays mapped for good (RTLD_NODELETE). The decoded string is freed: a heap
         * block kept only by a static of a library the host may unload would be a leak. */
        static char home[PATH_MAX];
        static wchar_t whome[PATH_MAX];
        if (find_home(lib, home, sizeof home)) {
            void (*set_home)(const wchar_t*) = (void (*)(const wchar_t*))symbol(lib, "Py_SetPythonHome");
            wchar_t* (*decode)(const char*, size_t*) = (wchar_t * (*)(const char*, size_t*)) symbol(lib, "Py_DecodeLocale");
            void (*raw_free)(void*) = (void (*)(void*))symbol(lib, "PyMem_RawFree");
            const char* (*version)(void) = (const char* (*)(void))symbol(lib, "Py_GetVersion");
            wchar_t* decoded = set_home && decode && raw_free && version ? decode(home, NULL) : NULL;
            if (decoded && wcslen(decoded) < PATH_MAX) {
                wcscpy(whome, decoded);
                set_home(whome);
                int major = 0, minor = 0;
                if (sscanf(version(), "%d.%d", &major, &minor) != 2 || major < 3 || (major == 3 && minor < 7))
                    pin_self(RTLD_NODELETE);
            }
            if (decoded) raw_free(decoded);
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

/* Whether `lib` (the process's global scope, or NULL) has an interpreter that is running. */
static int interpreter_running(Library lib) {
    int (*initialized)(void) = lib ? (int (*)(void))symbol(lib, "Py_IsInitialized") : NULL;
    return initialized && initialized();
}

#ifndef _WIN32
/*
 * SIGINT held back during the start, as during the long calls (python_enter_held), so that the
 * host's action never runs inside the loading of libpython or Py_InitializeEx (a half-started
 * interpreter, this copy's locks held), but before there is an interpreter to keep the shared hold
 * in: this copy's recorder is SIGINT's action from the moment it knows that it starts the
 * interpreter until Py_InitializeEx has returned, and python_start raises the signal again, once,
 * after it has released its locks, if it came. Only when no interpreter is running: then no held
 * call is in progress in any copy, and the other copies' starts wait on the process lock, so
 * nothing else changes SIGINT's action meanwhile. The wait for the lock is not held: it may last
 * up to the bound, and a Ctrl-C during it leaves nothing behind (the kernel drops the lock).
 */
static volatile sig_atomic_t start_sigint;
static struct sigaction start_saved;

static void record_start_sigint(int signum) {
    (void)signum;
    start_sigint = 1;
}

static void hold_start_sigint(void) {
    struct sigaction recorder;
    memset(&recorder, 0, sizeof recorder);
    recorder.sa_handler = record_start_sigint;
    sigemptyset(&recorder.sa_mask);
    recorder.sa_flags = SA_RESTART;
    start_sigint = 0;
    sigaction(SIGINT, &recorder, &start_saved);
}

/* Restores the host's action; returns 1 if SIGINT came meanwhile. */
static int release_start_sigint(void) {
    sigaction(SIGINT, &start_saved, NULL);
    return start_sigint;
}
#else
static void hold_start_sigint(void) {}
static int release_start_sigint(void) { return 0; }
#endif

int python_start(const char* recorded, char* error, size_t size) {
    char lock_error[PATH_MAX + 512] = "";
    int deliver = 0;
    LOCK();
    if (start_status == 1) {
        ProcessLock lock;
        if (process_lock(&lock, lock_error, sizeof lock_error) == 0) {
            Library lib = loaded_python();
            int held = !interpreter_running(lib);
            if (held) hold_start_sigint();
            start_status = start_locked(lib, recorded);
            if (held) deliver = release_start_sigint();
            process_unlock(&lock);
        }
        /* Else start_status stays 1: the next fmi2Instantiate waits for the lock again. */
    }
    int status = lock_error[0] ? -1 : start_status;
    UNLOCK();
    if (status != 0 && error) snprintf(error, size, "%s", lock_error[0] ? lock_error : start_error);
#ifndef _WIN32
    if (deliver) raise(SIGINT); /* the host's action again, the start complete */
#else
    (void)deliver;
#endif
    return status;
}

/* -- process-wide objects, kept in the interpreter ----------------------------------------------- */

#ifndef _WIN32
/* The process's one object `name` (a capsule in `sys`, which every copy finds), or NULL. GIL held. */
static void* shared_find(const char* name) {
    PyObject* capsule = py.PySys_GetObject(name); /* borrowed */
    void* object = capsule ? py.PyCapsule_GetPointer(capsule, name) : NULL;
    if (!object) py.PyErr_Clear();
    return object;
}

/* Make `object` the process's `name`, never freed: 0, or -1 if it could not be. GIL held. */
static int shared_publish(const char* name, void* object) {
    /* The capsule keeps a pointer to its name: on the heap, never freed, not in this copy's
     * constants, which go when the host unloads this FMU while the capsule stays. */
    size_t n = strlen(name) + 1;
    char* kept = malloc(n);
    PyObject* capsule = NULL;
    if (kept) {
        memcpy(kept, name, n);
        capsule = py.PyCapsule_New(object, kept, NULL);
    }
    if (!capsule || py.PySys_SetObject(name, capsule) < 0) {
        py.PyErr_Clear();
        if (capsule) py.Py_DecRef(capsule);
        free(kept);
        return -1;
    }
    py.Py_DecRef(capsule);
    return 0;
}

/* Keep this copy mapped (a reference of the dynamic loader; with RTLD_NODELETE in `flags`, for
 * good), or NULL. */
static void* pin_self(int flags) {
    Dl_info info;
    return dladdr((void*)pin_self, &info) && info.dli_fname ? dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | flags)
                                                           : NULL;
}
#endif

/* -- threads ------------------------------------------------------------------------------------ */

#ifndef _WIN32
/*
 * The thread states this runtime creates (for a thread Python has not seen, at its first call) are
 * released when their thread ends, by the destructor of one pthread key whose value in that thread
 * is its thread state; before, each stayed until the process ended (5000 short-lived threads with
 * one fmi2GetReal each: +21 MB). One key for the process, not one per copy: a thread gets one
 * thread state, from whichever copy it calls first. It lives in a capsule `sys._mwip_fmi2_threads`,
 * like the SIGINT hold, created by the first copy that needs it and never deleted (a thread may end
 * at any time). Its destructor is that copy's code, which must therefore stay mapped for the
 * process's life: the copy pins itself (RTLD_NODELETE) when it creates the key, and a host that
 * unloads that FMU leaves its mapping in place; without the pin no key is made (the old leak).
 *
 * glibc sets every key's value to NULL before it calls the destructors, key by key, CPython's own
 * included (the GILState key, which has no destructor): when ours runs, PyGILState_GetThisThreadState
 * may already say NULL. The destructor therefore uses the thread state it was given, with the
 * documented release of a thread state, all in the stable ABI since 3.2: PyEval_RestoreThread (the
 * GIL, and the state made current), PyThreadState_Clear, PyEval_ReleaseThread, PyThreadState_Delete
 * (which also drops the GILState key's value where CPython still has it). Not once the interpreter
 * is no longer initialized (Py_IsInitialized: a Python host that finalized; the state goes with the
 * process). The thread states of Python's own threads, and the one of the thread that started the
 * interpreter here, are not ours and are never in the key.
 *
 * Nothing of this is on the path of a call: the key's value is set once per thread, at its first
 * call, and the destructor runs at its end. That end now waits for the GIL: a host that joins such a
 * thread while it holds the GIL (a C extension calling C++ that joins its workers without releasing
 * it) would wait forever; the Python hosts we know call through ctypes, which releases it, as they
 * must anyway for those threads' FMI calls.
 */
typedef struct {
    pthread_key_t key;
} ThreadKey;

#define THREADS_CAPSULE "_mwip_fmi2_threads"

static ThreadKey* thread_key; /* this copy's pointer to the process's one (looked up once) */

static void release_thread(void* value) {
    PyThreadState* ts = value;
    if (!ts || !py.Py_IsInitialized()) return;
    py.PyEval_RestoreThread(ts);
    py.PyThreadState_Clear(ts);
    py.PyEval_ReleaseThread(ts);
    py.PyThreadState_Delete(ts);
}

/* The process's thread-end key, made by the first copy that needs one; NULL if it cannot be. GIL held. */
static ThreadKey* shared_thread_key(void) {
    if (thread_key) return thread_key;
    ThreadKey* tk = shared_find(THREADS_CAPSULE);
    if (!tk) {
        tk = calloc(1, sizeof *tk);
        if (!tk || pthread_key_create(&tk->key, release_thread) != 0) {
            free(tk);
            return NULL;
        }
        if (!pin_self(RTLD_NODELETE)) { /* never closed */
            pthread_key_delete(tk->key);
            free(tk);
            return NULL;
        }
        shared_publish(THREADS_CAPSULE, tk); /* if it cannot be, this copy's threads still use it */
    }
    thread_key = tk;
    return tk;
}
#endif

/* The first call of this copy in this OS thread (off the path of every later call). */
static void adopt_thread(void) {
    if (!py.PyGILState_GetThisThreadState()) {
        /* A thread Python has not seen: its thread state is created now and kept (the first
         * Ensure is never released), so later calls from this thread only take the GIL. */
        py.PyGILState_Ensure();
#ifndef _WIN32
        ThreadKey* tk = shared_thread_key();
        PyThreadState* ts = py.PyEval_SaveThread();
        if (tk) pthread_setspecific(tk->key, ts); /* released at the thread's end */
#else
        /* Kept until the process ends. Releasing it at the thread's end would need a fiber-local
         * storage slot with a callback (FlsAlloc, the counterpart of a key destructor) in a DLL
         * pinned for good (GetModuleHandleEx with GET_MODULE_HANDLE_EX_FLAG_PIN), and a check that
         * the callback does not run under the loader lock, where waiting for the GIL could deadlock
         * with a thread that holds the GIL and loads a DLL. */
        py.PyEval_SaveThread();
#endif
    }
    thread_ready = 1;
}

PyGILState_STATE python_enter(void) {
    if (!thread_ready) adopt_thread();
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
    SigintHold* hold = shared_find(SIGINT_CAPSULE);
    if (!hold) {
        hold = calloc(1, sizeof *hold);
        if (!hold || shared_publish(SIGINT_CAPSULE, hold) != 0) {
            free(hold);
            return NULL;
        }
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
            hold->pinned = pin_self(0);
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
