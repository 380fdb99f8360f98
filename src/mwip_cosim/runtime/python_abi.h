/*
 * python_abi.h - the part of CPython's stable ABI that the FMU runtime calls, resolved at run time.
 *
 * The runtime links no Python library and includes no Python header: every function is looked up by
 * name (dlsym / GetProcAddress) in the interpreter the process already has, or in a libpython that
 * python_abi.c loads (RTLD_GLOBAL) and starts. Only functions of the stable ABI (PEP 384) are used,
 * with the signatures it fixes, so that one binary runs with any CPython 3 that has them.
 */
#ifndef MWIP_PYTHON_ABI_H
#define MWIP_PYTHON_ABI_H

#include <stddef.h>

#ifdef _WIN32
typedef long long py_ssize_t;
#else
#include <sys/types.h>
typedef ssize_t py_ssize_t;
#endif

typedef struct _object PyObject;     /* opaque: its layout is never touched */
typedef struct _ts PyThreadState;    /* opaque */
typedef int PyGILState_STATE;        /* an enum in CPython: PyGILState_LOCKED = 0, UNLOCKED = 1 */

/* X(return type, name, parameter types): every function the runtime calls. */
#define MWIP_PY_FUNCTIONS(X)                                                        \
    X(int, Py_IsInitialized, (void))                                                \
    X(void, Py_InitializeEx, (int))                                                 \
    X(PyThreadState*, PyEval_SaveThread, (void))                                    \
    X(void, PyEval_RestoreThread, (PyThreadState*))                                 \
    X(void, PyEval_ReleaseThread, (PyThreadState*))                                 \
    X(void, PyThreadState_Clear, (PyThreadState*))                                  \
    X(void, PyThreadState_Delete, (PyThreadState*))                                 \
    X(PyGILState_STATE, PyGILState_Ensure, (void))                                  \
    X(void, PyGILState_Release, (PyGILState_STATE))                                 \
    X(PyThreadState*, PyGILState_GetThisThreadState, (void))                        \
    X(void, Py_IncRef, (PyObject*))                                                 \
    X(void, Py_DecRef, (PyObject*))                                                 \
    X(PyObject*, PyImport_ImportModule, (const char*))                              \
    X(PyObject*, PyObject_GetAttrString, (PyObject*, const char*))                  \
    X(PyObject*, PyObject_Call, (PyObject*, PyObject*, PyObject*))                  \
    X(PyObject*, PyObject_CallObject, (PyObject*, PyObject*))                       \
    X(PyObject*, PyObject_Str, (PyObject*))                                         \
    X(int, PyObject_IsTrue, (PyObject*))                                            \
    X(PyObject*, PyTuple_New, (py_ssize_t))                                         \
    X(int, PyTuple_SetItem, (PyObject*, py_ssize_t, PyObject*))                     \
    X(PyObject*, PyList_New, (py_ssize_t))                                          \
    X(int, PyList_SetItem, (PyObject*, py_ssize_t, PyObject*))                      \
    X(int, PyList_Insert, (PyObject*, py_ssize_t, PyObject*))                       \
    X(py_ssize_t, PyList_Size, (PyObject*))                                         \
    X(int, PyList_SetSlice, (PyObject*, py_ssize_t, py_ssize_t, PyObject*))         \
    X(PyObject*, PyList_GetItem, (PyObject*, py_ssize_t))                           \
    X(py_ssize_t, PySequence_Size, (PyObject*))                                     \
    X(PyObject*, PySequence_GetItem, (PyObject*, py_ssize_t))                       \
    X(int, PySequence_Contains, (PyObject*, PyObject*))                             \
    X(PyObject*, PyDict_New, (void))                                                \
    X(int, PyDict_SetItemString, (PyObject*, const char*, PyObject*))               \
    X(PyObject*, PyFloat_FromDouble, (double))                                      \
    X(double, PyFloat_AsDouble, (PyObject*))                                        \
    X(PyObject*, PyLong_FromLong, (long))                                           \
    X(PyObject*, PyLong_FromUnsignedLong, (unsigned long))                          \
    X(long, PyLong_AsLong, (PyObject*))                                             \
    X(PyObject*, PyBool_FromLong, (long))                                           \
    X(PyObject*, PyUnicode_FromString, (const char*))                               \
    X(PyObject*, PyUnicode_AsUTF8String, (PyObject*))                               \
    X(PyObject*, PyUnicode_Join, (PyObject*, PyObject*))                            \
    X(char*, PyBytes_AsString, (PyObject*))                                         \
    X(py_ssize_t, PyBytes_Size, (PyObject*))                                        \
    X(PyObject*, PyBytes_FromStringAndSize, (const char*, py_ssize_t))              \
    X(PyObject*, PySys_GetObject, (const char*))                                    \
    X(int, PySys_SetObject, (const char*, PyObject*))                               \
    X(PyObject*, PyCapsule_New, (void*, const char*, void (*)(PyObject*)))          \
    X(void*, PyCapsule_GetPointer, (PyObject*, const char*))                        \
    X(PyObject*, PyErr_Occurred, (void))                                            \
    X(void, PyErr_Fetch, (PyObject**, PyObject**, PyObject**))                      \
    X(void, PyErr_NormalizeException, (PyObject**, PyObject**, PyObject**))         \
    X(void, PyErr_Clear, (void))

typedef struct {
#define MWIP_PY_FIELD(ret, name, args) ret(*name) args;
    MWIP_PY_FUNCTIONS(MWIP_PY_FIELD)
#undef MWIP_PY_FIELD
    PyObject* None;  /* _Py_NoneStruct: data symbols of the stable ABI */
    PyObject* True;  /* _Py_TrueStruct */
    PyObject* False; /* _Py_FalseStruct */
} PythonApi;

/* The resolved functions; valid once python_start() has returned 0. */
extern PythonApi py;

/*
 * Make an interpreter available to this process, once: the one already there (a Python host), or
 * the first libpython that loads from MWIP_LIBPYTHON, `recorded` (the build interpreter's library,
 * written into the FMU) and the documented search list, loaded RTLD_GLOBAL and started with
 * Py_InitializeEx(0) (no signal handlers), SIGINT held back meanwhile. Never finalized. Serialized
 * across the FMU binaries of the process by a lock that the kernel releases when its holder dies,
 * waited for at most MWIP_START_LOCK_TIMEOUT seconds (default 60). Returns 0, or -1 with a message
 * in `error`. Thread-safe; later calls return the first call's outcome, except that a start that
 * gave up waiting for the lock is tried again by the next call.
 */
int python_start(const char* recorded, char* error, size_t size);

/* Take the GIL in this OS thread; give the thread a thread state of its own the first time (on
 * POSIX released when the thread ends). */
PyGILState_STATE python_enter(void);

/* Release what python_enter() took; the thread keeps its thread state for its next call. */
void python_leave(PyGILState_STATE state);

/*
 * python_enter() for a long call, with SIGINT held back until python_leave_held() (no-op on
 * Windows). While any thread of the process is inside one, the process's SIGINT action records the
 * signal; the last call to leave restores the host's action and, if SIGINT came meanwhile, raises
 * it again in the leaving thread, after releasing the GIL. The hold's state is one per process
 * (in the interpreter, changed with the GIL held), shared by every FMU binary. A thread's signal
 * mask would not do: a process-directed signal goes to any thread that does not block it (a
 * Python host has others, e.g. numpy's OpenBLAS workers), and Python's handler would then
 * interrupt the slave.
 */
PyGILState_STATE python_enter_held(void);
void python_leave_held(PyGILState_STATE state);

#endif
