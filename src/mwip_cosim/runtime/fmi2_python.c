/*
 * fmi2_python.c - FMI 2.0 co-simulation over a pythonfmu slave (pythonfmu.Fmi2Slave), the binary of
 * every mwip-cosim FMU.
 *
 * Each FMI function calls the slave's method of the same meaning (fmi2DoStep -> do_step, fmi2GetReal
 * -> get_real, ...), as pythonfmu's own runtime does, with these differences:
 *
 * - Status. The status of a call is what the method returns (None: OK; an int or Fmi2Status: that
 *   status; do_step's True/False: OK/Discard, pythonfmu's convention; False from any other method:
 *   Error) combined with the highest
 *   status the slave logged during the call. A Python exception is fmi2Error, with its traceback in
 *   the log; the instance stays usable (fmi2Reset, fmi2FreeInstance) and nothing is released twice.
 * - Log. The slave's messages are forwarded after every call. Warnings and errors always reach the
 *   host's logger; the others only with logging on (fmi2Instantiate's loggingOn, or the categories
 *   of fmi2SetDebugLogging).
 * - Speed. Bound methods are looked up once, at instantiation; arguments are built directly (no
 *   format strings); a call takes the GIL with the thread's own thread state (python_abi.c).
 * - Signals. SIGINT is held back during the long calls (initialization, doStep, FMU state,
 *   instantiate/reset/free; see python_enter_held in python_abi.h): in a Python host, Python's handler
 *   would otherwise raise KeyboardInterrupt inside the slave, mid-step. Held back, it arrives when
 *   the call returns, in the host's own code. Get/Set calls are short and not held (holding costs
 *   two system calls).
 *
 * The FMU's resources/runtime.txt names the slave (module=, class=), the FMU's GUID (guid=) and the
 * build interpreter's libpython (libpython=), which a host without Python loads (python_abi.c).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "python_abi.h"

#define RUNTIME_FILE "runtime.txt"
#define STATE_MAGIC 0x4d574950u /* "MWIP": an FMU state handle of this runtime */

enum Method {
    M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_GET_STRING,
    M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN, M_SET_STRING,
    M_SETUP_EXPERIMENT, M_ENTER_INITIALIZATION_MODE, M_EXIT_INITIALIZATION_MODE, M_DO_STEP, M_TERMINATE,
    M_GET_FMU_STATE, M_SET_FMU_STATE, M_STATE_TO_BYTES, M_STATE_FROM_BYTES,
    M_COUNT
};

static const char* const METHOD_NAMES[M_COUNT] = {
    "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string",
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step", "terminate",
    "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes",
};

typedef struct {
    char* name;
    char* resources;   /* a path, decoded from the resource URI */
    char* module;      /* from runtime.txt */
    char* class_name;
    fmi2CallbackFunctions callbacks;
    int visible;
    int logging_on;
    char** categories; /* NULL: every category (when logging is on) */
    size_t n_categories;
    PyObject* slave;
    PyObject* queue;   /* the slave's log queue (a list) */
    PyObject* methods[M_COUNT];
    PyObject* strings; /* what the last fmi2GetString returned, kept alive until the next one */
    /* Per method, the value references of its last call as the tuple handed to the slave: a master
     * asks for the same references at every step, and an immutable tuple can be handed again. */
    PyObject* refs[M_COUNT];
    fmi2ValueReference* refs_vr[M_COUNT];
    size_t refs_n[M_COUNT];
    fmi2Real last_successful_time;
    int terminated;
} Instance;

typedef struct {
    unsigned magic;
    PyObject* state;
    PyObject* bytes; /* the serialised state, computed once */
} StateBox;

static PyObject* traceback_format = NULL; /* traceback.format_exception, looked up once */

/* -- logging ---------------------------------------------------------------------------------- */

static int category_enabled(const Instance* in, const char* category) {
    if (!in->logging_on) return 0;
    if (!in->categories) return 1;
    for (size_t i = 0; i < in->n_categories; i++)
        if (category && in->categories[i] && strcmp(in->categories[i], category) == 0) return 1;
    return 0;
}

/* The message is the logger's format (hosts that format it, and hosts that print it as it is): '%'
 * is written as "%%" so that neither reads an argument that is not there. */
static void emit(const fmi2CallbackFunctions* cb, const char* name, fmi2Status status, const char* category,
                 const char* message) {
    if (!cb || !cb->logger) return;
    size_t n = strlen(message), percents = 0;
    for (size_t i = 0; i < n; i++) percents += message[i] == '%';
    if (!percents) {
        cb->logger(cb->componentEnvironment, name, status, category, message);
        return;
    }
    char* escaped = malloc(n + percents + 1);
    if (!escaped) return;
    size_t j = 0;
    for (size_t i = 0; i < n; i++) {
        if (message[i] == '%') escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, escaped);
    free(escaped);
}

static const char* status_category(fmi2Status status) {
    switch (status) {
        case fmi2Warning: return "logStatusWarning";
        case fmi2Discard: return "logStatusDiscard";
        case fmi2Error: return "logStatusError";
        case fmi2Fatal: return "logStatusFatal";
        default: return "logAll";
    }
}

/* A message of the runtime itself (not of the slave). */
static void runtime_vlog(const Instance* in, fmi2Status status, const char* format, va_list args) {
    char message[4096];
    vsnprintf(message, sizeof message, format, args);
    if (status >= fmi2Warning || category_enabled(in, status_category(status)))
        emit(&in->callbacks, in->name, status, status_category(status), message);
}

static void runtime_log(const Instance* in, fmi2Status status, const char* format, ...) {
    va_list args;
    va_start(args, format);
    runtime_vlog(in, status, format, args);
    va_end(args);
}

static fmi2Status worst(fmi2Status a, fmi2Status b) { return a > b ? a : b; }

/* str(obj) as UTF-8 into a malloc'ed string (NULL on failure, with the Python error cleared). */
static char* utf8(PyObject* obj) {
    char* out = NULL;
    PyObject* text = obj ? py.PyObject_Str(obj) : NULL;
    PyObject* bytes = text ? py.PyUnicode_AsUTF8String(text) : NULL;
    const char* raw = bytes ? py.PyBytes_AsString(bytes) : NULL;
    if (raw) {
        size_t n = strlen(raw);
        out = malloc(n + 1);
        if (out) memcpy(out, raw, n + 1);
    }
    if (!out) py.PyErr_Clear();
    if (bytes) py.Py_DecRef(bytes);
    if (text) py.Py_DecRef(text);
    return out;
}

/* Forward what the slave logged since the last call; returns the highest status among it. */
static fmi2Status drain(Instance* in) {
    if (!in->queue) return fmi2OK;
    py_ssize_t n = py.PyList_Size(in->queue);
    if (n <= 0) {
        if (n < 0) py.PyErr_Clear();
        return fmi2OK;
    }
    fmi2Status highest = fmi2OK;
    for (py_ssize_t i = 0; i < n; i++) {
        PyObject* item = py.PyList_GetItem(in->queue, i); /* borrowed */
        PyObject* status_obj = item ? py.PyObject_GetAttrString(item, "status") : NULL;
        PyObject* category_obj = item ? py.PyObject_GetAttrString(item, "category") : NULL;
        PyObject* msg_obj = item ? py.PyObject_GetAttrString(item, "msg") : NULL;
        long value = status_obj ? py.PyLong_AsLong(status_obj) : fmi2Error;
        if (value == -1 && py.PyErr_Occurred()) value = fmi2Error;
        py.PyErr_Clear();
        fmi2Status status = value < fmi2OK ? fmi2OK : value > fmi2Fatal ? fmi2Fatal : (fmi2Status)value;
        char* category = (category_obj && category_obj != py.None) ? utf8(category_obj) : NULL;
        char* msg = msg_obj ? utf8(msg_obj) : NULL;
        const char* cat = category ? category : status_category(status);
        if (status >= fmi2Warning || category_enabled(in, cat))
            emit(&in->callbacks, in->name, status, cat, msg ? msg : "(a log message that is not text)");
        highest = worst(highest, status);
        free(category);
        free(msg);
        if (status_obj) py.Py_DecRef(status_obj);
        if (category_obj) py.Py_DecRef(category_obj);
        if (msg_obj) py.Py_DecRef(msg_obj);
    }
    if (py.PyList_SetSlice(in->queue, 0, n, NULL) < 0) py.PyErr_Clear();
    return highest;
}

/* The pending Python exception as fmi2Error, logged with its traceback; the exception is cleared. */
static fmi2Status report_exception(Instance* in, const char* what) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.PyErr_Fetch(&type, &value, &tb);
    py.PyErr_NormalizeException(&type, &value, &tb);
    char* text = NULL;
    if (!traceback_format) {
        PyObject* module = py.PyImport_ImportModule("traceback");
        if (module) {
            traceback_format = py.PyObject_GetAttrString(module, "format_exception");
            py.Py_DecRef(module);
        }
        py.PyErr_Clear();
    }
    if (traceback_format && type) {
        PyObject* args = py.PyTuple_New(3);
        PyObject* parts[3] = {type, value ? value : py.None, tb ? tb : py.None};
        for (int i = 0; args && i < 3; i++) {
            py.Py_IncRef(parts[i]);
            py.PyTuple_SetItem(args, i, parts[i]);
        }
        PyObject* lines = args ? py.PyObject_CallObject(traceback_format, args) : NULL;
        PyObject* empty = lines ? py.PyUnicode_FromString("") : NULL;
        PyObject* joined = empty ? py.PyUnicode_Join(empty, lines) : NULL;
        if (joined) text = utf8(joined);
        py.PyErr_Clear();
        if (joined) py.Py_DecRef(joined);
        if (empty) py.Py_DecRef(empty);
        if (lines) py.Py_DecRef(lines);
        if (args) py.Py_DecRef(args);
    }
    if (!text) text = utf8(value ? value : type);
    runtime_log(in, fmi2Error, "%s raised a Python exception:\n%s", what, text ? text : "(no description)");
    free(text);
    if (type) py.Py_DecRef(type);
    if (value) py.Py_DecRef(value);
    if (tb) py.Py_DecRef(tb);
    py.PyErr_Clear();
    return fmi2Error;
}

/* -- the slave -------------------------------------------------------------------------------- */

static void release_slave(Instance* in) {
    for (int i = 0; i < M_COUNT; i++) {
        if (in->methods[i]) py.Py_DecRef(in->methods[i]);
        in->methods[i] = NULL;
        if (in->refs[i]) py.Py_DecRef(in->refs[i]);
        free(in->refs_vr[i]);
        in->refs[i] = NULL;
        in->refs_vr[i] = NULL;
        in->refs_n[i] = 0;
    }
    if (in->queue) py.Py_DecRef(in->queue);
    if (in->slave) py.Py_DecRef(in->slave);
    if (in->strings) py.Py_DecRef(in->strings);
    in->queue = in->slave = in->strings = NULL;
}

/* kwargs[key] = value, the value's reference stolen; 0 on success. */
static int set_kwarg(PyObject* kwargs, const char* key, PyObject* value) {
    if (!value) return -1;
    int rc = py.PyDict_SetItemString(kwargs, key, value);
    py.Py_DecRef(value);
    return rc;
}

/* The slave, constructed from the class as pythonfmu's runtime does (keyword arguments
 * instance_name, resources, visible), with its bound methods and log queue; GIL held. */
static int construct_slave_objects(Instance* in, PyObject* resources) {
    PyObject* path = py.PySys_GetObject("path"); /* borrowed */
    if (!path) return -1;
    int present = py.PySequence_Contains(path, resources);
    if (present < 0 || (!present && py.PyList_Insert(path, 0, resources) < 0)) return -1;
    PyObject* module = py.PyImport_ImportModule(in->module);
    if (!module) return -1;
    PyObject* cls = py.PyObject_GetAttrString(module, in->class_name);
    py.Py_DecRef(module);
    if (!cls) return -1;
    PyObject* args = py.PyTuple_New(0);
    PyObject* kwargs = py.PyDict_New();
    int rc = -1;
    py.Py_IncRef(resources);
    if (args && kwargs && set_kwarg(kwargs, "instance_name", py.PyUnicode_FromString(in->name)) == 0 &&
        set_kwarg(kwargs, "resources", resources) == 0 &&
        set_kwarg(kwargs, "visible", py.PyBool_FromLong(in->visible)) == 0) {
        in->slave = py.PyObject_Call(cls, args, kwargs);
        rc = in->slave ? 0 : -1;
    }
    if (kwargs) py.Py_DecRef(kwargs);
    if (args) py.Py_DecRef(args);
    py.Py_DecRef(cls);
    if (rc != 0) return -1;
    PyObject* get_queue = py.PyObject_GetAttrString(in->slave, "_get_log_queue");
    in->queue = get_queue ? py.PyObject_CallObject(get_queue, NULL) : NULL;
    if (get_queue) py.Py_DecRef(get_queue);
    if (!in->queue) return -1;
    for (int i = 0; i < M_COUNT; i++) {
        in->methods[i] = py.PyObject_GetAttrString(in->slave, METHOD_NAMES[i]);
        if (!in->methods[i]) return -1;
    }
    in->strings = py.PyList_New(0);
    return in->strings ? 0 : -1;
}

/* Construct the slave (fmi2Instantiate, fmi2Reset): 0 on success, else logged and released. */
static int construct_slave(Instance* in) {
    PyObject* resources = py.PyUnicode_FromString(in->resources);
    int rc = resources ? construct_slave_objects(in, resources) : -1;
    if (resources) py.Py_DecRef(resources);
    if (rc != 0) {
        char what[1024];
        snprintf(what, sizeof what, "creating %s.%s (resources %s)", in->module, in->class_name, in->resources);
        if (py.PyErr_Occurred()) report_exception(in, what);
        else runtime_log(in, fmi2Error, "%s failed", what);
        drain(in);
        release_slave(in);
    }
    return rc;
}

/* The status a method returned: None OK, an int (Fmi2Status) that status, True/False OK/Discard. */
static fmi2Status returned_status(PyObject* result, int step) {
    if (result == py.None) return step ? fmi2Discard : fmi2OK; /* pythonfmu: do_step's None is falsy */
    if (result == py.True) return fmi2OK;
    if (result == py.False) return step ? fmi2Discard : fmi2Error;
    int truth;
    long value = py.PyLong_AsLong(result);
    if (value == -1 && py.PyErr_Occurred()) {
        py.PyErr_Clear();
        if (!step) return fmi2OK;
        truth = py.PyObject_IsTrue(result);
        py.PyErr_Clear();
        return truth > 0 ? fmi2OK : fmi2Discard;
    }
    return value <= fmi2OK ? fmi2OK : value >= fmi2Fatal ? fmi2Fatal : (fmi2Status)value;
}

/* Call a method with 0-2 arguments (references stolen), then combine its status with the log. */
static fmi2Status invoke(Instance* in, enum Method m, PyObject* a, PyObject* b, PyObject** result_out, int step) {
    fmi2Status status;
    int n = (a != NULL) + (b != NULL);
    PyObject* args = py.PyTuple_New(n);
    if (args) {
        if (a) py.PyTuple_SetItem(args, 0, a);
        if (b) py.PyTuple_SetItem(args, 1, b);
    } else {
        if (a) py.Py_DecRef(a);
        if (b) py.Py_DecRef(b);
    }
    PyObject* result = args ? py.PyObject_CallObject(in->methods[m], args) : NULL;
    if (args) py.Py_DecRef(args);
    if (!result) {
        status = report_exception(in, METHOD_NAMES[m]);
    } else {
        status = result_out ? fmi2OK : returned_status(result, step);
    }
    if (result_out && result) *result_out = result;
    else if (result) py.Py_DecRef(result);
    return worst(status, drain(in));
}

/* The value references as a tuple of ints (a new reference): the one of the method's last call if
 * they are the same, else a new one, which is kept for the next call. */
static PyObject* vr_tuple(Instance* in, enum Method m, const fmi2ValueReference vr[], size_t n) {
    if (in->refs[m] && in->refs_n[m] == n && (n == 0 || memcmp(in->refs_vr[m], vr, n * sizeof *vr) == 0)) {
        py.Py_IncRef(in->refs[m]);
        return in->refs[m];
    }
    PyObject* tuple = py.PyTuple_New((py_ssize_t)n);
    for (size_t i = 0; tuple && i < n; i++) {
        PyObject* item = py.PyLong_FromUnsignedLong(vr[i]);
        if (!item || py.PyTuple_SetItem(tuple, (py_ssize_t)i, item) < 0) {
            py.Py_DecRef(tuple);
            return NULL;
        }
    }
    if (!tuple) return NULL;
    fmi2ValueReference* copy = n ? malloc(n * sizeof *vr) : NULL;
    if (n && !copy) return tuple; /* not kept: built again next time */
    if (n) memcpy(copy, vr, n * sizeof *vr);
    if (in->refs[m]) py.Py_DecRef(in->refs[m]);
    free(in->refs_vr[m]);
    py.Py_IncRef(tuple);
    in->refs[m] = tuple;
    in->refs_vr[m] = copy;
    in->refs_n[m] = n;
    return tuple;
}

/* -- resources and instantiation -------------------------------------------------------------- */

static char* copy(const char* s) {
    if (!s) return NULL;
    size_t n = strlen(s);
    char* out = malloc(n + 1);
    if (out) memcpy(out, s, n + 1);
    return out;
}

static int hex(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* fmuResourceLocation (a file URI: file:///dir, file:/dir, file://localhost/dir; or a plain path)
 * as a path, percent-decoded, without a trailing separator. */
static char* resource_path(const char* uri) {
    const char* p = uri;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0) p += 5;
#ifdef _WIN32
    if (p[0] == '/' && p[1] && p[2] == ':') p += 1; /* /C:/dir */
#endif
    size_t n = strlen(p);
    char* out = malloc(n + 1);
    if (!out) return NULL;
    size_t j = 0;
    for (size_t i = 0; i < n; i++) {
        if (p[i] == '%' && i + 2 < n + 1 && hex(p[i + 1]) >= 0 && hex(p[i + 2]) >= 0) {
            out[j++] = (char)(hex(p[i + 1]) * 16 + hex(p[i + 2]));
            i += 2;
        } else {
            out[j++] = p[i];
        }
    }
    while (j > 1 && (out[j - 1] == '/' || out[j - 1] == '\\')) j--;
    out[j] = '\0';
    return out;
}

typedef struct {
    char module[256];
    char class_name[256];
    char guid[128];
    char libpython[2048];
} RuntimeFile;

/* resources/runtime.txt: key=value lines. 0 on success, else a message in `error`. */
static int read_runtime_file(const char* resources, RuntimeFile* rf, char* error, size_t size) {
    char path[2048], line[2300];
    memset(rf, 0, sizeof *rf);
    snprintf(path, sizeof path, "%s/%s", resources, RUNTIME_FILE);
    FILE* f = fopen(path, "r");
    if (!f) {
        snprintf(error, size, "cannot read %s: is the resource location right?", path);
        return -1;
    }
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        char* eq = strchr(line, '=');
        if (!eq) continue;
        *eq = '\0';
        const char* v = eq + 1;
        if (strcmp(line, "module") == 0) snprintf(rf->module, sizeof rf->module, "%s", v);
        else if (strcmp(line, "class") == 0) snprintf(rf->class_name, sizeof rf->class_name, "%s", v);
        else if (strcmp(line, "guid") == 0) snprintf(rf->guid, sizeof rf->guid, "%s", v);
        else if (strcmp(line, "libpython") == 0) snprintf(rf->libpython, sizeof rf->libpython, "%s", v);
    }
    fclose(f);
    if (!rf->module[0] || !rf->class_name[0]) {
        snprintf(error, size, "%s names no module= or class=", path);
        return -1;
    }
    return 0;
}

static void free_instance(Instance* in) {
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    free(in->name);
    free(in->resources);
    free(in->module);
    free(in->class_name);
    free(in);
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    char error[4096];
    const char* name = instanceName ? instanceName : "";
    if (!functions) return NULL;
    if (!instanceName || !instanceName[0] || !fmuResourceLocation) {
        emit(functions, name, fmi2Error, "logStatusError",
             "fmi2Instantiate: the instance name and the resource location are required");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        emit(functions, name, fmi2Error, "logStatusError",
             "fmi2Instantiate: this FMU supports co-simulation only (fmi2CoSimulation)");
        return NULL;
    }
    Instance* in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->callbacks = *functions;
    in->name = copy(instanceName);
    in->resources = resource_path(fmuResourceLocation);
    in->visible = visible ? 1 : 0;
    in->logging_on = loggingOn ? 1 : 0;
    RuntimeFile rf;
    if (!in->name || !in->resources || read_runtime_file(in->resources, &rf, error, sizeof error) != 0) {
        runtime_log(in, fmi2Error, "fmi2Instantiate: %s", in->resources ? error : "out of memory");
        free_instance(in);
        return NULL;
    }
    if (rf.guid[0] && fmuGUID && strcmp(rf.guid, fmuGUID) != 0) {
        runtime_log(in, fmi2Error, "fmi2Instantiate: GUID %s does not match this FMU's %s", fmuGUID, rf.guid);
        free_instance(in);
        return NULL;
    }
    in->module = copy(rf.module);
    in->class_name = copy(rf.class_name);
#ifdef __linux__
    const char* recorded = rf.libpython; /* the build machine's: linux64 */
#else
    const char* recorded = NULL;
#endif
    if (python_start(recorded, error, sizeof error) != 0) {
        runtime_log(in, fmi2Error, "fmi2Instantiate: %s", error);
        free_instance(in);
        return NULL;
    }
    PyGILState_STATE gil = python_enter_held();
    int failed = construct_slave(in);
    if (!failed) drain(in);
    python_leave_held(gil);
    if (failed) {
        free_instance(in);
        return NULL;
    }
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance* in = c;
    if (!in) return;
    /* After the host's interpreter has been finalized its objects are gone: nothing to release. */
    if (py.Py_IsInitialized()) {
        PyGILState_STATE gil = python_enter_held();
        drain(in);
        release_slave(in);
        python_leave_held(gil);
    }
    free_instance(in);
}

/* The common head of every call on an instance: a live instance and a live interpreter. */
#define BEGIN_CALL(call)                                                                        \
    Instance* in = c;                                                                           \
    if (!in) return fmi2Error;                                                                  \
    if (!in->slave) {                                                                           \
        runtime_log(in, fmi2Error, "%s: the instance has no slave (a failed fmi2Reset)", call); \
        return fmi2Error;                                                                       \
    }                                                                                           \
    if (!py.Py_IsInitialized()) {                                                               \
        runtime_log(in, fmi2Error, "%s: the Python interpreter has been finalized", call);      \
        return fmi2Error;                                                                       \
    }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance* in = c;
    if (!in) return fmi2Error;
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->n_categories = 0;
    in->logging_on = loggingOn ? 1 : 0;
    if (loggingOn && nCategories > 0 && categories) {
        in->categories = calloc(nCategories, sizeof(char*));
        if (!in->categories) return fmi2Error;
        in->n_categories = nCategories;
        for (size_t i = 0; i < nCategories; i++) {
            in->categories[i] = copy(categories[i] ? categories[i] : "");
            if (!in->categories[i]) in->n_categories = i; /* out of memory: the categories so far */
            if (!in->categories[i]) break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN_CALL("fmi2SetupExperiment")
    PyGILState_STATE gil = python_enter_held();
    PyObject* start = py.PyFloat_FromDouble(startTime);
    PyObject* stop = stopTimeDefined ? py.PyFloat_FromDouble(stopTime) : (py.Py_IncRef(py.None), py.None);
    PyObject* tol = toleranceDefined ? py.PyFloat_FromDouble(tolerance) : (py.Py_IncRef(py.None), py.None);
    PyObject* args = (start && stop && tol) ? py.PyTuple_New(3) : NULL;
    PyObject* result = NULL;
    if (args) {
        py.PyTuple_SetItem(args, 0, start); /* stolen */
        py.PyTuple_SetItem(args, 1, stop);
        py.PyTuple_SetItem(args, 2, tol);
        result = py.PyObject_CallObject(in->methods[M_SETUP_EXPERIMENT], args);
        py.Py_DecRef(args);
    } else {
        if (start) py.Py_DecRef(start);
        if (stop) py.Py_DecRef(stop);
        if (tol) py.Py_DecRef(tol);
    }
    fmi2Status status = result ? returned_status(result, 0) : report_exception(in, "setup_experiment");
    if (result) py.Py_DecRef(result);
    status = worst(status, drain(in));
    python_leave_held(gil);
    in->last_successful_time = startTime;
    return status;
}

/* A method without arguments, SIGINT held back (initialization, terminate). */
static fmi2Status call_plain(fmi2Component c, enum Method m, const char* call) {
    BEGIN_CALL(call)
    PyGILState_STATE gil = python_enter_held();
    fmi2Status status = invoke(in, m, NULL, NULL, NULL, 0);
    python_leave_held(gil);
    return status;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return call_plain(c, M_ENTER_INITIALIZATION_MODE, "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return call_plain(c, M_EXIT_INITIALIZATION_MODE, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) { return call_plain(c, M_TERMINATE, "fmi2Terminate"); }

fmi2Status fmi2Reset(fmi2Component c) {
    Instance* in = c;
    if (!in) return fmi2Error;
    if (!py.Py_IsInitialized()) {
        runtime_log(in, fmi2Error, "fmi2Reset: the Python interpreter has been finalized");
        return fmi2Error;
    }
    PyGILState_STATE gil = python_enter_held();
    if (in->slave) drain(in);
    release_slave(in);
    int failed = construct_slave(in);
    fmi2Status status = failed ? fmi2Error : drain(in);
    python_leave_held(gil);
    in->last_successful_time = 0.0;
    in->terminated = 0;
    return status;
}

/* -- values ----------------------------------------------------------------------------------- */

enum Kind { K_REAL, K_INTEGER, K_BOOLEAN, K_STRING };

/* BEGIN_CALL of a call on `nvr` values: none is success at once, NULL arrays are an error. */
#define BEGIN_VALUES_CALL(call, values)                                           \
    BEGIN_CALL(call)                                                              \
    if (nvr == 0) return fmi2OK;                                                  \
    if (!vr || !(values)) {                                                       \
        runtime_log(in, fmi2Error, "%s: NULL value references or values", call);  \
        return fmi2Error;                                                         \
    }

static fmi2Status get_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, void* out, enum Kind kind,
                             enum Method m, const char* call) {
    BEGIN_VALUES_CALL(call, out)
    PyGILState_STATE gil = python_enter();
    PyObject* result = NULL;
    PyObject* refs = vr_tuple(in, m, vr, nvr);
    fmi2Status status = refs ? invoke(in, m, refs, NULL, &result, 0) : report_exception(in, METHOD_NAMES[m]);
    if (result) {
        py_ssize_t n = py.PySequence_Size(result);
        if (n != (py_ssize_t)nvr) {
            py.PyErr_Clear();
            runtime_log(in, fmi2Error, "%s: %s returned %ld values for %lu value references", call, METHOD_NAMES[m],
                        (long)n, (unsigned long)nvr);
            status = fmi2Error;
        } else {
            if (kind == K_STRING && py.PyList_SetSlice(in->strings, 0, py.PyList_Size(in->strings), NULL) < 0)
                py.PyErr_Clear();
            for (size_t i = 0; i < nvr; i++) {
                PyObject* item = py.PySequence_GetItem(result, (py_ssize_t)i);
                if (!item) {
                    status = worst(status, report_exception(in, call));
                    continue;
                }
                if (kind == K_REAL) {
                    ((fmi2Real*)out)[i] = py.PyFloat_AsDouble(item);
                } else if (kind == K_INTEGER) {
                    ((fmi2Integer*)out)[i] = (fmi2Integer)py.PyLong_AsLong(item);
                } else if (kind == K_BOOLEAN) {
                    int truth = py.PyObject_IsTrue(item);
                    ((fmi2Boolean*)out)[i] = truth > 0 ? fmi2True : fmi2False;
                } else {
                    PyObject* text = py.PyObject_Str(item);
                    PyObject* bytes = text ? py.PyUnicode_AsUTF8String(text) : NULL;
                    ((fmi2String*)out)[i] = bytes ? py.PyBytes_AsString(bytes) : "";
                    if (bytes && py.PyList_Insert(in->strings, 0, bytes) < 0) ((fmi2String*)out)[i] = "";
                    if (bytes) py.Py_DecRef(bytes);
                    if (text) py.Py_DecRef(text);
                }
                py.Py_DecRef(item);
                if (py.PyErr_Occurred()) status = worst(status, report_exception(in, call));
            }
        }
        py.Py_DecRef(result);
    }
    python_leave(gil);
    return status;
}

static fmi2Status set_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const void* values,
                             enum Kind kind, enum Method m, const char* call) {
    BEGIN_VALUES_CALL(call, values)
    PyGILState_STATE gil = python_enter();
    fmi2Status status;
    PyObject* refs = vr_tuple(in, m, vr, nvr);
    PyObject* list = refs ? py.PyList_New((py_ssize_t)nvr) : NULL;
    for (size_t i = 0; list && i < nvr; i++) {
        PyObject* item;
        if (kind == K_REAL) item = py.PyFloat_FromDouble(((const fmi2Real*)values)[i]);
        else if (kind == K_INTEGER) item = py.PyLong_FromLong(((const fmi2Integer*)values)[i]);
        else if (kind == K_BOOLEAN) item = py.PyBool_FromLong(((const fmi2Boolean*)values)[i]);
        else {
            const char* s = ((const fmi2String*)values)[i];
            item = py.PyUnicode_FromString(s ? s : "");
        }
        if (!item || py.PyList_SetItem(list, (py_ssize_t)i, item) < 0) {
            py.Py_DecRef(list);
            list = NULL;
        }
    }
    if (refs && list) {
        status = invoke(in, m, refs, list, NULL, 0);
    } else {
        if (refs) py.Py_DecRef(refs);
        status = report_exception(in, call);
    }
    python_leave(gil);
    return status;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values(c, vr, nvr, value, K_REAL, M_GET_REAL, "fmi2GetReal");
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return get_values(c, vr, nvr, value, K_INTEGER, M_GET_INTEGER, "fmi2GetInteger");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return get_values(c, vr, nvr, value, K_BOOLEAN, M_GET_BOOLEAN, "fmi2GetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return get_values(c, vr, nvr, value, K_STRING, M_GET_STRING, "fmi2GetString");
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set_values(c, vr, nvr, value, K_REAL, M_SET_REAL, "fmi2SetReal");
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return set_values(c, vr, nvr, value, K_INTEGER, M_SET_INTEGER, "fmi2SetInteger");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return set_values(c, vr, nvr, value, K_BOOLEAN, M_SET_BOOLEAN, "fmi2SetBoolean");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return set_values(c, vr, nvr, value, K_STRING, M_SET_STRING, "fmi2SetString");
}

/* -- FMU state -------------------------------------------------------------------------------- */

static StateBox* state_box(Instance* in, fmi2FMUstate s, const char* call) {
    StateBox* box = s;
    if (!box || box->magic != STATE_MAGIC) {
        runtime_log(in, fmi2Error, "%s: not an FMU state of this FMU (NULL or freed)", call);
        return NULL;
    }
    return box;
}

/* Hands out the Python state `state` (a new reference, which the box takes; NULL: the call that made it failed with
 * `status`) through `FMUstate`, in `box` (its old state dropped) or, if `box` is NULL, in a new box. GIL held. */
static fmi2Status box_state(fmi2Status status, PyObject* state, StateBox* box, fmi2FMUstate* FMUstate) {
    if (!state) return worst(status, fmi2Error);
    if (!box) box = calloc(1, sizeof *box);
    if (!box) {
        py.Py_DecRef(state);
        return fmi2Error;
    }
    if (box->state) py.Py_DecRef(box->state);
    if (box->bytes) py.Py_DecRef(box->bytes);
    box->magic = STATE_MAGIC;
    box->state = state;
    box->bytes = NULL;
    *FMUstate = box;
    return status;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
    BEGIN_CALL("fmi2GetFMUstate")
    if (!FMUstate) return fmi2Error;
    StateBox* box = *FMUstate;
    if (box && box->magic != STATE_MAGIC) {
        runtime_log(in, fmi2Error, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state of this FMU");
        return fmi2Error;
    }
    PyGILState_STATE gil = python_enter_held();
    PyObject* state = NULL;
    fmi2Status status = invoke(in, M_GET_FMU_STATE, NULL, NULL, &state, 0);
    status = box_state(status, state, box, FMUstate);
    python_leave_held(gil);
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN_CALL("fmi2SetFMUstate")
    StateBox* box = state_box(in, FMUstate, "fmi2SetFMUstate");
    if (!box) return fmi2Error;
    PyGILState_STATE gil = python_enter_held();
    py.Py_IncRef(box->state);
    fmi2Status status = invoke(in, M_SET_FMU_STATE, box->state, NULL, NULL, 0);
    python_leave_held(gil);
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
    Instance* in = c;
    if (!in || !FMUstate) return fmi2Error;
    if (!*FMUstate) return fmi2OK;
    StateBox* box = state_box(in, *FMUstate, "fmi2FreeFMUstate");
    if (!box) return fmi2Error;
    if (py.Py_IsInitialized()) {
        PyGILState_STATE gil = python_enter();
        if (box->state) py.Py_DecRef(box->state);
        if (box->bytes) py.Py_DecRef(box->bytes);
        python_leave(gil);
    }
    box->magic = 0;
    free(box);
    *FMUstate = NULL;
    return fmi2OK;
}

/* The state's bytes (computed once per state). GIL held. */
static fmi2Status state_bytes(Instance* in, StateBox* box) {
    if (box->bytes) return fmi2OK;
    py.Py_IncRef(box->state);
    PyObject* bytes = NULL;
    fmi2Status status = invoke(in, M_STATE_TO_BYTES, box->state, NULL, &bytes, 0);
    if (bytes && py.PyBytes_AsString(bytes) == NULL) {
        status = worst(status, report_exception(in, "_fmu_state_to_bytes (must return bytes)"));
        py.Py_DecRef(bytes);
        bytes = NULL;
    }
    box->bytes = bytes;
    return bytes ? status : worst(status, fmi2Error);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size) {
    BEGIN_CALL("fmi2SerializedFMUstateSize")
    StateBox* box = state_box(in, FMUstate, "fmi2SerializedFMUstateSize");
    if (!box || !size) return fmi2Error;
    PyGILState_STATE gil = python_enter_held();
    fmi2Status status = state_bytes(in, box);
    if (status < fmi2Error) *size = (size_t)py.PyBytes_Size(box->bytes);
    python_leave_held(gil);
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    BEGIN_CALL("fmi2SerializeFMUstate")
    StateBox* box = state_box(in, FMUstate, "fmi2SerializeFMUstate");
    if (!box || !serializedState) return fmi2Error;
    PyGILState_STATE gil = python_enter_held();
    fmi2Status status = state_bytes(in, box);
    if (status < fmi2Error) {
        size_t n = (size_t)py.PyBytes_Size(box->bytes);
        if (size < n) {
            runtime_log(in, fmi2Error, "fmi2SerializeFMUstate: %lu bytes given, the state needs %lu",
                        (unsigned long)size, (unsigned long)n);
            status = fmi2Error;
        } else {
            memcpy(serializedState, py.PyBytes_AsString(box->bytes), n);
        }
    }
    python_leave_held(gil);
    return status;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate* FMUstate) {
    BEGIN_CALL("fmi2DeSerializeFMUstate")
    if (!FMUstate || (!serializedState && size)) return fmi2Error;
    PyGILState_STATE gil = python_enter_held();
    PyObject* bytes = py.PyBytes_FromStringAndSize(serializedState, (py_ssize_t)size);
    PyObject* state = NULL;
    fmi2Status status = bytes ? invoke(in, M_STATE_FROM_BYTES, bytes, NULL, &state, 0)
                              : report_exception(in, "fmi2DeSerializeFMUstate");
    status = box_state(status, state, NULL, FMUstate);
    python_leave_held(gil);
    return status;
}

/* -- stepping and status ---------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN_CALL("fmi2DoStep")
    PyGILState_STATE gil = python_enter_held();
    PyObject* t = py.PyFloat_FromDouble(currentCommunicationPoint);
    PyObject* h = t ? py.PyFloat_FromDouble(communicationStepSize) : NULL;
    if (t && !h) py.Py_DecRef(t);
    fmi2Status status = h ? invoke(in, M_DO_STEP, t, h, NULL, 1) : report_exception(in, "fmi2DoStep");
    python_leave_held(gil);
    if (status <= fmi2Warning) {
        in->last_successful_time = currentCommunicationPoint + communicationStepSize;
    } else {
        in->last_successful_time = currentCommunicationPoint;
        in->terminated = 1;
    }
    return status;
}

/* A call this FMU does not serve: fmi2Error, with why. */
static fmi2Status refuse(fmi2Component c, const char* format, ...) {
    if (c) {
        va_list args;
        va_start(args, format);
        runtime_vlog(c, fmi2Error, format, args);
        va_end(args);
    }
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return refuse(c, "fmi2CancelStep: this FMU steps synchronously (canRunAsynchronuously=false)");
}

/* fmi2Get*Status: the value `answer` for the one kind `known` the call serves (-1: none); any other kind, or no
 * instance or no place for the value, is refused with why. */
#define GET_STATUS(call, type, known, answer, why)                          \
    fmi2Status call(fmi2Component c, const fmi2StatusKind s, type* value) { \
        Instance* in = c;                                                   \
        if (in && (int)s == (known) && value) {                             \
            *value = (answer);                                              \
            return fmi2OK;                                                  \
        }                                                                   \
        return refuse(c, #call "(%d): " why, s);                            \
    }

GET_STATUS(fmi2GetStatus, fmi2Status, -1, fmi2OK, "no status of this kind (this FMU never returns fmi2Pending)")
GET_STATUS(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, in->last_successful_time,
           "only fmi2LastSuccessfulTime is a Real status")
GET_STATUS(fmi2GetIntegerStatus, fmi2Integer, -1, 0, "there is no Integer status")
GET_STATUS(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated, in->terminated ? fmi2True : fmi2False,
           "only fmi2Terminated is a Boolean status")
GET_STATUS(fmi2GetStringStatus, fmi2String, -1, NULL, "there is no String status")

/* Declared by the FMI 2.0 headers for every FMU; not promised by the model description
 * (providesDirectionalDerivative, canInterpolateInputs and maxOutputDerivativeOrder are false/0). */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return refuse(c, "fmi2GetDirectionalDerivative: not provided by this FMU");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return refuse(c, "fmi2SetRealInputDerivatives: this FMU does not interpolate inputs");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return refuse(c, "fmi2GetRealOutputDerivatives: this FMU provides no output derivatives");
}
