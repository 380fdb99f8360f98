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
 *   the log; the instance goes to the error state, from which fmi2SetFMUstate, fmi2Reset and
 *   fmi2FreeInstance lead on, and nothing is released twice.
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
 * - Call order. The co-simulation state machine of FMI 2.0 (section 4.2.4) is checked at the entry of
 *   every call, and fmi2Error / fmi2Fatal move the instance to the error / fatal state (see "the
 *   state machine" below). A step size that is not finite and > 0 is refused here, before the slave.
 * - FMU state. A state holds the slave's state and the runtime's own: the state-machine state,
 *   fmi2LastSuccessfulTime and fmi2Terminated; serialised, the runtime's fields are a versioned
 *   header before the slave's bytes (see "FMU state" below).
 * - Exit. After the host's interpreter has been finalized (a Python host whose FMI objects are
 *   destroyed at its exit), fmi2Terminate, fmi2FreeInstance and fmi2FreeFMUstate only free the C
 *   parts and return quietly: there is nothing left to run. Other calls are fmi2Error with why.
 *
 * The FMU's resources/runtime.txt names the slave (module=, class=), the FMU's GUID (guid=) and the
 * build interpreter's libpython (libpython=), which a host without Python loads (python_abi.c).
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "python_abi.h"

#define RUNTIME_FILE "runtime.txt"
#define STATE_MAGIC 0x4d574950u /* "MWIP": an FMU state handle of this runtime */

/* -- the state machine ---------------------------------------------------------------------------
 *
 * The states of FMI 2.0 (section 4.2.4) for co-simulation, one bit each, in one field of the
 * instance: the states a function is allowed in are a mask, tested once at its entry, as in the
 * Modelica Reference-FMUs (src/fmi2Functions.c). The masks below are the standard's table (FMI 2.0
 * section 4.2.4; an "x" and a numbered condition alike: the conditions on the variable are the
 * slave's to check, e.g. a fixed parameter set after initialization). Where the standard leaves room:
 *
 * - A call outside its states returns fmi2Error with one message naming the call and the state, and
 *   changes nothing, the state included (the Reference-FMUs move to terminated): a host's mistake
 *   does not cost it the instance.
 * - Any other call that returns fmi2Error moves the instance to error, fmi2Fatal to fatal (section
 *   2.1.3: "the simulation cannot be continued"); from error, fmi2SetFMUstate, fmi2Reset and
 *   fmi2FreeInstance are the ways on, and the getters are allowed for debugging.
 * - fmi2FreeInstance frees in every state, fatal included (the table allows it in none after
 *   fmi2Fatal): it returns nothing, so a refusal could only leak the instance. The Reference-FMUs
 *   free in every state too.
 * - fmi2GetStatus/fmi2Get*Status of a kind this FMU has no value for is fmi2Discard, as section
 *   2.1.3 says ("the slave is not able to return the required status information"), not an error.
 * - stepInProgress and stepCanceled are never reached: fmi2DoStep is synchronous
 *   (canRunAsynchronuously="false") and never returns fmi2Pending; fmi2CancelStep is therefore
 *   always outside its states.
 */
enum {
    ST_INSTANTIATED = 1u << 0,
    ST_INITIALIZATION_MODE = 1u << 1,
    ST_STEP_COMPLETE = 1u << 2,
    ST_STEP_IN_PROGRESS = 1u << 3,
    ST_STEP_FAILED = 1u << 4,
    ST_STEP_CANCELED = 1u << 5,
    ST_TERMINATED = 1u << 6,
    ST_ERROR = 1u << 7,
    ST_FATAL = 1u << 8,
    ST_COUNT = 9
};

static const char* const STATE_NAMES[ST_COUNT] = {
    "instantiated", "initializationMode", "stepComplete", "stepInProgress", "stepFailed",
    "stepCanceled", "terminated", "error", "fatal",
};

/* The states that allow fmi2Reset, fmi2FreeInstance and the FMU-state calls: all but fatal and stepInProgress. */
#define MASK_LIVE                                                                                            \
    (ST_INSTANTIATED | ST_INITIALIZATION_MODE | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_STEP_CANCELED | \
     ST_TERMINATED | ST_ERROR)
#define MASK_SET_DEBUG_LOGGING (MASK_LIVE | ST_STEP_IN_PROGRESS)
#define MASK_SETUP_EXPERIMENT ST_INSTANTIATED
#define MASK_ENTER_INITIALIZATION_MODE ST_INSTANTIATED
#define MASK_EXIT_INITIALIZATION_MODE ST_INITIALIZATION_MODE
#define MASK_TERMINATE (ST_STEP_COMPLETE | ST_STEP_FAILED)
#define MASK_RESET MASK_LIVE
/* fmi2Get{Real,Integer,Boolean,String}, fmi2GetDirectionalDerivative */
#define MASK_GET (MASK_LIVE & ~ST_INSTANTIATED)
/* fmi2Set{Real,Integer,Boolean,String}, fmi2SetRealInputDerivatives */
#define MASK_SET (ST_INSTANTIATED | ST_INITIALIZATION_MODE | ST_STEP_COMPLETE)
/* fmi2Get/Set/FreeFMUstate, fmi2SerializedFMUstateSize, fmi2SerializeFMUstate, fmi2DeSerializeFMUstate */
#define MASK_FMU_STATE MASK_LIVE
#define MASK_GET_REAL_OUTPUT_DERIVATIVES (MASK_GET & ~ST_INITIALIZATION_MODE)
#define MASK_DO_STEP ST_STEP_COMPLETE
#define MASK_CANCEL_STEP ST_STEP_IN_PROGRESS
#define MASK_GET_STATUS (ST_STEP_COMPLETE | ST_STEP_IN_PROGRESS | ST_STEP_FAILED | ST_TERMINATED)

/* The serialised FMU state: this header, then the slave's bytes. Little-endian whatever the machine,
 * so that the bytes mean the same on every platform the FMU runs on. */
#define SERIAL_MAGIC "MWIPstat"
#define SERIAL_MAGIC_SIZE 8
#define SERIAL_VERSION 1u
/* magic[8], version (u16), state (u16, an ST_ bit's index), terminated (u8), 3 zero bytes,
 * last_successful_time (IEEE 754 double as u64), length of the slave's bytes (u64). */
#define SERIAL_HEADER_SIZE 32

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

typedef struct StateBox StateBox;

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
    unsigned state;    /* the state machine's state: one ST_ bit */
    fmi2Real last_successful_time; /* fmi2LastSuccessfulTime */
    int terminated;    /* fmi2Terminated: the slave discarded a step and cannot go on */
    StateBox* states;  /* the FMU states of this instance not freed yet: fmi2FreeInstance frees them */
} Instance;

/* An FMU state: the slave's, and the instance's fields that fmi2Get*Status and the state machine report.
 * Each is in the list of the instance that made it, so that fmi2FreeInstance frees what the host could
 * not (fmi2FreeFMUstate is not allowed after fmi2Fatal) or did not. */
struct StateBox {
    unsigned magic;
    Instance* owner;
    StateBox *prev, *next;
    PyObject* state;
    PyObject* bytes; /* the slave's serialised state, computed once */
    unsigned machine; /* Instance.state */
    fmi2Real last_successful_time;
    int terminated;
};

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
    char message[8192]; /* the no-Python message lists a PATH */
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

/* -- the state machine's checks and transitions ----------------------------------------------- */

static const char* state_name(unsigned state) {
    for (int i = 0; i < ST_COUNT; i++)
        if (state == 1u << i) return STATE_NAMES[i];
    return "unknown";
}

/* A call outside its states (its mask did not match): fmi2Error with one message; nothing changes. */
static fmi2Status out_of_order(const Instance* in, const char* call) {
    const char* way = in->state == ST_ERROR   ? " (after fmi2Error: fmi2SetFMUstate, fmi2Reset or fmi2FreeInstance)"
                      : in->state == ST_FATAL ? " (after fmi2Fatal: fmi2FreeInstance only)"
                                              : "";
    runtime_log(in, fmi2Error, "%s: not allowed in state %s%s, FMI 2.0 section 4.2.4; nothing was changed", call,
                state_name(in->state), way);
    return fmi2Error;
}

/* The end of a call that returned `status`: fmi2Error moves the instance to error, fmi2Fatal to fatal,
 * anything else to `next` (0: where it is). Returns `status`. */
static fmi2Status settle(Instance* in, fmi2Status status, unsigned next) {
    if (status == fmi2Error) in->state = ST_ERROR;
    else if (status >= fmi2Fatal) in->state = ST_FATAL;
    else if (next) in->state = next;
    return status;
}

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

/* obj.name(a) or obj.name(a, b) (b NULL: one argument), arguments borrowed: a new reference, or NULL
 * with the exception set. */
static PyObject* call_method(PyObject* obj, const char* name, PyObject* a, PyObject* b) {
    PyObject* method = py.PyObject_GetAttrString(obj, name);
    PyObject* args = method ? py.PyTuple_New(b ? 2 : 1) : NULL;
    PyObject* result = NULL;
    if (args) {
        py.Py_IncRef(a);
        py.PyTuple_SetItem(args, 0, a);
        if (b) {
            py.Py_IncRef(b);
            py.PyTuple_SetItem(args, 1, b);
        }
        result = py.PyObject_CallObject(method, args);
    }
    if (args) py.Py_DecRef(args);
    if (method) py.Py_DecRef(method);
    return result;
}

/*
 * The entry module (runtime.txt's module=), loaded without touching the host's sys.path: the one in
 * sys.modules if an instance of this FMU (or of one built from the same sources: it has the same
 * name) loaded it already, else resources/<module>.py loaded by its location
 * (importlib.util.spec_from_file_location, module_from_spec, exec_module) and then registered under
 * its name. The build's entry script loads the FMU's own package the same way. An FMU so adds to a
 * Python host only modules of its own unique names, and never takes one of the host's for its own or
 * gives the host one of its own (its copy of pythonfmu is in its package): a folder of the FMU on
 * sys.path would do both, and stay there after the FMU's folder is deleted.
 * Registered after it ran, not before: nothing imports the entry module by its name while it runs,
 * and a failed load leaves nothing behind. Two threads that load it at once both run it; the first to
 * register it wins (dict.setdefault), and both get the package's modules from the import system.
 * A new reference, or NULL with a Python exception set (or none if out of memory); GIL held.
 */
static PyObject* load_entry_module(const Instance* in) {
    PyObject* modules = py.PySys_GetObject("modules"); /* borrowed */
    PyObject* name = modules ? py.PyUnicode_FromString(in->module) : NULL;
    if (!name) return NULL;
    PyObject* found = call_method(modules, "get", name, NULL);
    if (found != py.None) {
        py.Py_DecRef(name);
        return found;
    }
    py.Py_DecRef(found);
    size_t size = strlen(in->resources) + strlen(in->module) + sizeof "/.py";
    char* file = malloc(size);
    PyObject* location = NULL;
    if (file) {
        snprintf(file, size, "%s/%s.py", in->resources, in->module);
        location = py.PyUnicode_FromString(file);
        free(file);
    }
    PyObject* util = location ? py.PyImport_ImportModule("importlib.util") : NULL;
    PyObject* spec = util ? call_method(util, "spec_from_file_location", name, location) : NULL;
    PyObject* module = spec ? call_method(util, "module_from_spec", spec, NULL) : NULL;
    PyObject* loader = module ? py.PyObject_GetAttrString(spec, "loader") : NULL;
    PyObject* ran = loader ? call_method(loader, "exec_module", module, NULL) : NULL;
    PyObject* entry = ran ? call_method(modules, "setdefault", name, module) : NULL;
    PyObject* owned[] = {ran, loader, module, spec, util, location, name};
    for (size_t i = 0; i < sizeof owned / sizeof owned[0]; i++)
        if (owned[i]) py.Py_DecRef(owned[i]);
    return entry;
}

/* The slave, constructed from the class as pythonfmu's runtime does (keyword arguments
 * instance_name, resources, visible), with its bound methods and log queue; GIL held. */
static int construct_slave_objects(Instance* in, PyObject* resources) {
    PyObject* module = load_entry_module(in);
    if (!module) return -1;
    PyObject* cls = py.PyObject_GetAttrString(module, in->class_name);
    py.Py_DecRef(module);
    if (!cls) return -1;
    PyObject* args = py.PyTuple_New(0);
    PyObject* kwargs = py.PyDict_New();
    int rc = -1;
    if (args && kwargs && set_kwarg(kwargs, "instance_name", py.PyUnicode_FromString(in->name)) == 0 &&
        set_kwarg(kwargs, "resources", (py.Py_IncRef(resources), resources)) == 0 &&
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

static void drop_states(Instance* in, int python);

static void free_instance(Instance* in) {
    drop_states(in, 0);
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
    char error[8192];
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
    in->state = ST_INSTANTIATED;
    return in;
}

/* After the host's interpreter has been finalized its objects are gone, freed with it: forget them
 * (no Py_DecRef, which would touch freed memory) and free the C parts that went with them. */
static void forget_slave(Instance* in) {
    for (int i = 0; i < M_COUNT; i++) {
        free(in->refs_vr[i]);
        in->methods[i] = in->refs[i] = NULL;
        in->refs_vr[i] = NULL;
        in->refs_n[i] = 0;
    }
    in->queue = in->slave = in->strings = NULL;
}

/* In every state (see the state machine above); quiet after the interpreter's finalization. */
void fmi2FreeInstance(fmi2Component c) {
    Instance* in = c;
    if (!in) return;
    if (py.Py_IsInitialized()) {
        PyGILState_STATE gil = python_enter_held();
        drain(in);
        release_slave(in);
        drop_states(in, 1);
        python_leave_held(gil);
    } else {
        forget_slave(in);
    }
    free_instance(in);
}

/* The interpreter is gone (the host finalized it): fmi2Error, with why. */
static fmi2Status finalized(Instance* in, const char* call) {
    runtime_log(in, fmi2Error, "%s: the Python interpreter has been finalized", call);
    return settle(in, fmi2Error, 0);
}

/* The common head of every call on an instance: a live instance in one of the states `mask` allows
 * (checked first: a call out of order changes nothing), a live interpreter, a slave. */
#define BEGIN_CALL(call, mask)                                                                  \
    Instance* in = c;                                                                           \
    if (!in) return fmi2Error;                                                                  \
    if (!(in->state & (mask))) return out_of_order(in, call);                                   \
    if (!py.Py_IsInitialized()) return finalized(in, call);                                     \
    if (!in->slave) {                                                                           \
        runtime_log(in, fmi2Error, "%s: the instance has no slave (a failed fmi2Reset)", call); \
        return settle(in, fmi2Error, 0);                                                        \
    }

/* No Python: allowed after the interpreter's finalization too. */
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance* in = c;
    if (!in) return fmi2Error;
    if (!(in->state & MASK_SET_DEBUG_LOGGING)) return out_of_order(in, "fmi2SetDebugLogging");
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->n_categories = 0;
    in->logging_on = loggingOn ? 1 : 0;
    if (loggingOn && nCategories > 0 && categories) {
        in->categories = calloc(nCategories, sizeof(char*));
        if (!in->categories) return settle(in, fmi2Error, 0);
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
    BEGIN_CALL("fmi2SetupExperiment", MASK_SETUP_EXPERIMENT)
    if (!isfinite(startTime)) { /* it becomes fmi2LastSuccessfulTime, which a serialised state must carry */
        runtime_log(in, fmi2Error, "fmi2SetupExperiment(startTime=%.17g) refused: the start time must be finite",
                    startTime);
        return settle(in, fmi2Error, 0);
    }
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
    if (status < fmi2Error) in->last_successful_time = startTime;
    return settle(in, status, 0);
}

/* A method without arguments, SIGINT held back (initialization, terminate), allowed in `mask`; on
 * success the instance goes to `next`. */
static fmi2Status call_plain(fmi2Component c, enum Method m, const char* call, unsigned mask, unsigned next) {
    BEGIN_CALL(call, mask)
    PyGILState_STATE gil = python_enter_held();
    fmi2Status status = invoke(in, m, NULL, NULL, NULL, 0);
    python_leave_held(gil);
    return settle(in, status, next);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return call_plain(c, M_ENTER_INITIALIZATION_MODE, "fmi2EnterInitializationMode", MASK_ENTER_INITIALIZATION_MODE,
                      ST_INITIALIZATION_MODE);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return call_plain(c, M_EXIT_INITIALIZATION_MODE, "fmi2ExitInitializationMode", MASK_EXIT_INITIALIZATION_MODE,
                      ST_STEP_COMPLETE);
}

/* After the interpreter's finalization (a Python host destroying its FMI objects at exit, as
 * libcosimpy does), a quiet fmi2OK: the slave is gone with the interpreter, nothing is left to run. */
fmi2Status fmi2Terminate(fmi2Component c) {
    Instance* in = c;
    if (in && (in->state & MASK_TERMINATE) && !py.Py_IsInitialized()) {
        forget_slave(in);
        in->state = ST_TERMINATED;
        return fmi2OK;
    }
    return call_plain(c, M_TERMINATE, "fmi2Terminate", MASK_TERMINATE, ST_TERMINATED);
}

/* A new slave; instantiated again, fmi2LastSuccessfulTime and fmi2Terminated cleared. */
fmi2Status fmi2Reset(fmi2Component c) {
    Instance* in = c;
    if (!in) return fmi2Error;
    if (!(in->state & MASK_RESET)) return out_of_order(in, "fmi2Reset");
    if (!py.Py_IsInitialized()) return finalized(in, "fmi2Reset");
    PyGILState_STATE gil = python_enter_held();
    if (in->slave) drain(in);
    release_slave(in);
    int failed = construct_slave(in);
    fmi2Status status = failed ? fmi2Error : drain(in);
    python_leave_held(gil);
    in->last_successful_time = 0.0;
    in->terminated = 0;
    return settle(in, status, ST_INSTANTIATED);
}

/* -- values ----------------------------------------------------------------------------------- */

enum Kind { K_REAL, K_INTEGER, K_BOOLEAN, K_STRING };

/* BEGIN_CALL of a call on `nvr` values: none is success at once, NULL arrays are an error. */
#define BEGIN_VALUES_CALL(call, values, mask)                                     \
    BEGIN_CALL(call, mask)                                                        \
    if (nvr == 0) return fmi2OK;                                                  \
    if (!vr || !(values)) {                                                       \
        runtime_log(in, fmi2Error, "%s: NULL value references or values", call);  \
        return settle(in, fmi2Error, 0);                                          \
    }

static fmi2Status get_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, void* out, enum Kind kind,
                             enum Method m, const char* call) {
    BEGIN_VALUES_CALL(call, out, MASK_GET)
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
    return settle(in, status, 0);
}

static fmi2Status set_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const void* values,
                             enum Kind kind, enum Method m, const char* call) {
    BEGIN_VALUES_CALL(call, values, MASK_SET)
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
    return settle(in, status, 0);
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

/* -- FMU state --------------------------------------------------------------------------------
 *
 * A state is the slave's (its _get_fmu_state) with the instance's own fields: the state-machine
 * state, fmi2LastSuccessfulTime and fmi2Terminated. fmi2SetFMUstate restores the three with the
 * slave's, so that a state taken in stepComplete and restored after a failed step (stepFailed,
 * error) is stepComplete again, with the time and flag it was taken with. Serialised, the fields
 * are a header of SERIAL_HEADER_SIZE bytes before the slave's bytes; fmi2DeSerializeFMUstate
 * refuses bytes whose header is not one of this runtime, with why, before the slave sees them.
 */

/* Unlink `box` from its instance's list and free it, its Python objects released if `python` (GIL held;
 * after the interpreter's finalization they went with it). */
static void free_box(StateBox* box, int python) {
    Instance* owner = box->owner;
    if (box->prev) box->prev->next = box->next;
    else if (owner) owner->states = box->next;
    if (box->next) box->next->prev = box->prev;
    if (python) {
        if (box->state) py.Py_DecRef(box->state);
        if (box->bytes) py.Py_DecRef(box->bytes);
    }
    box->magic = 0;
    free(box);
}

/* Free the states the host left to `in` (fmi2FreeInstance; `python` as for free_box). */
static void drop_states(Instance* in, int python) {
    while (in->states) free_box(in->states, python);
}

static StateBox* state_box(Instance* in, fmi2FMUstate s, const char* call) {
    StateBox* box = s;
    if (!box || box->magic != STATE_MAGIC) {
        runtime_log(in, fmi2Error, "%s: not an FMU state of this FMU (NULL or freed)", call);
        return NULL;
    }
    if (box->owner != in) { /* it goes when its instance is freed: serialise it to move it */
        runtime_log(in, fmi2Error, "%s: an FMU state of another instance (%s); serialise it to use it here", call,
                    box->owner ? box->owner->name : "freed");
        return NULL;
    }
    return box;
}

/* The slave's state `state` (a new reference, which the box takes) in `box` (its old state dropped)
 * or, if `box` is NULL, in a new box; NULL if there is no state or no memory. GIL held. */
static StateBox* box_state(Instance* in, PyObject* state, StateBox* box) {
    if (!state) return NULL;
    if (!box) {
        box = calloc(1, sizeof *box);
        if (!box) {
            runtime_log(in, fmi2Error, "out of memory for an FMU state");
            py.Py_DecRef(state);
            return NULL;
        }
        box->owner = in;
        box->next = in->states;
        if (in->states) in->states->prev = box;
        in->states = box;
    }
    if (box->state) py.Py_DecRef(box->state);
    if (box->bytes) py.Py_DecRef(box->bytes);
    box->magic = STATE_MAGIC;
    box->state = state;
    box->bytes = NULL;
    return box;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
    BEGIN_CALL("fmi2GetFMUstate", MASK_FMU_STATE)
    StateBox* box = FMUstate ? *FMUstate : NULL;
    if (!FMUstate || (box && (box->magic != STATE_MAGIC || box->owner != in))) {
        runtime_log(in, fmi2Error,
                    "fmi2GetFMUstate: FMUstate is NULL, or *FMUstate neither NULL nor a state of this instance");
        return settle(in, fmi2Error, 0);
    }
    PyGILState_STATE gil = python_enter_held();
    PyObject* state = NULL;
    fmi2Status status = invoke(in, M_GET_FMU_STATE, NULL, NULL, &state, 0);
    box = box_state(in, state, box);
    if (box) {
        box->machine = in->state;
        box->last_successful_time = in->last_successful_time;
        box->terminated = in->terminated;
        *FMUstate = box;
    } else {
        status = worst(status, fmi2Error);
    }
    python_leave_held(gil);
    return settle(in, status, 0);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN_CALL("fmi2SetFMUstate", MASK_FMU_STATE)
    StateBox* box = state_box(in, FMUstate, "fmi2SetFMUstate");
    if (!box) return settle(in, fmi2Error, 0);
    PyGILState_STATE gil = python_enter_held();
    py.Py_IncRef(box->state);
    fmi2Status status = invoke(in, M_SET_FMU_STATE, box->state, NULL, NULL, 0);
    python_leave_held(gil);
    if (status < fmi2Error) {
        in->last_successful_time = box->last_successful_time;
        in->terminated = box->terminated;
    }
    return settle(in, status, box->machine);
}

/* No Python call: quiet after the interpreter's finalization (the state's objects went with it). */
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
    Instance* in = c;
    if (!in) return fmi2Error;
    if (!(in->state & MASK_FMU_STATE)) return out_of_order(in, "fmi2FreeFMUstate");
    if (!FMUstate) {
        runtime_log(in, fmi2Error, "fmi2FreeFMUstate: FMUstate is NULL");
        return settle(in, fmi2Error, 0);
    }
    if (!*FMUstate) return fmi2OK;
    StateBox* box = state_box(in, *FMUstate, "fmi2FreeFMUstate");
    if (!box) return settle(in, fmi2Error, 0);
    if (py.Py_IsInitialized()) {
        PyGILState_STATE gil = python_enter();
        free_box(box, 1);
        python_leave(gil);
    } else {
        free_box(box, 0);
    }
    *FMUstate = NULL;
    return fmi2OK;
}

/* The slave's bytes of the state (computed once per state). GIL held. */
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

static void put_le(unsigned char* p, uint64_t value, int n) {
    for (int i = 0; i < n; i++) p[i] = (unsigned char)(value >> (8 * i));
}

static uint64_t get_le(const unsigned char* p, int n) {
    uint64_t value = 0;
    for (int i = 0; i < n; i++) value |= (uint64_t)p[i] << (8 * i);
    return value;
}

static int state_index(unsigned machine) {
    for (int i = 0; i < ST_COUNT; i++)
        if (machine == 1u << i) return i;
    return 0;
}

/* The header of a serialised state whose slave's bytes are `n` long (the layout: SERIAL_HEADER_SIZE). */
static void write_header(unsigned char* p, const StateBox* box, size_t n) {
    uint64_t time_bits;
    memcpy(&time_bits, &box->last_successful_time, sizeof time_bits);
    memcpy(p, SERIAL_MAGIC, SERIAL_MAGIC_SIZE);
    put_le(p + 8, SERIAL_VERSION, 2);
    put_le(p + 10, (uint64_t)state_index(box->machine), 2);
    put_le(p + 12, box->terminated ? 1 : 0, 4); /* the flag and 3 zero bytes */
    put_le(p + 16, time_bits, 8);
    put_le(p + 24, (uint64_t)n, 8);
}

/* The header of `size` serialised bytes into `box`'s fields: 1, or 0 with why in `why`. */
static int read_header(const unsigned char* p, size_t size, StateBox* box, char* why, size_t why_size) {
    if (size < SERIAL_HEADER_SIZE) {
        snprintf(why, why_size, "shorter than the runtime's header of %d bytes", SERIAL_HEADER_SIZE);
        return 0;
    }
    if (memcmp(p, SERIAL_MAGIC, SERIAL_MAGIC_SIZE) != 0) {
        snprintf(why, why_size, "not a serialised state of this runtime (no \"%s\" at the start)", SERIAL_MAGIC);
        return 0;
    }
    uint64_t version = get_le(p + 8, 2), index = get_le(p + 10, 2), flags = get_le(p + 12, 4);
    uint64_t time_bits = get_le(p + 16, 8), n = get_le(p + 24, 8);
    if (version != SERIAL_VERSION) {
        snprintf(why, why_size, "format version %u, this runtime reads version %u", (unsigned)version, SERIAL_VERSION);
        return 0;
    }
    if (index >= ST_COUNT || !((1u << index) & MASK_FMU_STATE) || flags > 1) {
        snprintf(why, why_size, "a corrupted header (state %u, flags %u)", (unsigned)index, (unsigned)flags);
        return 0;
    }
    memcpy(&box->last_successful_time, &time_bits, sizeof time_bits);
    if (!isfinite(box->last_successful_time)) {
        snprintf(why, why_size, "a corrupted header (fmi2LastSuccessfulTime is not finite)");
        return 0;
    }
    if (n != size - SERIAL_HEADER_SIZE) {
        snprintf(why, why_size, "the header announces %llu bytes of the slave's state, %llu follow",
                 (unsigned long long)n, (unsigned long long)(size - SERIAL_HEADER_SIZE));
        return 0;
    }
    box->machine = 1u << index;
    box->terminated = (int)flags;
    return 1;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size) {
    BEGIN_CALL("fmi2SerializedFMUstateSize", MASK_FMU_STATE)
    StateBox* box = state_box(in, FMUstate, "fmi2SerializedFMUstateSize");
    if (!box || !size) return settle(in, fmi2Error, 0);
    PyGILState_STATE gil = python_enter_held();
    fmi2Status status = state_bytes(in, box);
    if (status < fmi2Error) *size = SERIAL_HEADER_SIZE + (size_t)py.PyBytes_Size(box->bytes);
    python_leave_held(gil);
    return settle(in, status, 0);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    BEGIN_CALL("fmi2SerializeFMUstate", MASK_FMU_STATE)
    StateBox* box = state_box(in, FMUstate, "fmi2SerializeFMUstate");
    if (!box || !serializedState) return settle(in, fmi2Error, 0);
    PyGILState_STATE gil = python_enter_held();
    fmi2Status status = state_bytes(in, box);
    if (status < fmi2Error) {
        size_t n = (size_t)py.PyBytes_Size(box->bytes);
        if (size < SERIAL_HEADER_SIZE + n) {
            runtime_log(in, fmi2Error, "fmi2SerializeFMUstate: %lu bytes given, the state needs %lu",
                        (unsigned long)size, (unsigned long)(SERIAL_HEADER_SIZE + n));
            status = fmi2Error;
        } else {
            write_header((unsigned char*)serializedState, box, n);
            memcpy(serializedState + SERIAL_HEADER_SIZE, py.PyBytes_AsString(box->bytes), n);
        }
    }
    python_leave_held(gil);
    return settle(in, status, 0);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate* FMUstate) {
    BEGIN_CALL("fmi2DeSerializeFMUstate", MASK_FMU_STATE)
    StateBox fields = {0};
    char why[256];
    if (!FMUstate || (!serializedState && size)) {
        runtime_log(in, fmi2Error, "fmi2DeSerializeFMUstate: FMUstate or serializedState is NULL");
        return settle(in, fmi2Error, 0);
    }
    if (!read_header((const unsigned char*)serializedState, size, &fields, why, sizeof why)) {
        runtime_log(in, fmi2Error, "fmi2DeSerializeFMUstate: %lu bytes refused: %s", (unsigned long)size, why);
        return settle(in, fmi2Error, 0);
    }
    PyGILState_STATE gil = python_enter_held();
    PyObject* bytes = py.PyBytes_FromStringAndSize(serializedState + SERIAL_HEADER_SIZE,
                                                   (py_ssize_t)(size - SERIAL_HEADER_SIZE));
    PyObject* state = NULL;
    fmi2Status status = bytes ? invoke(in, M_STATE_FROM_BYTES, bytes, NULL, &state, 0)
                              : report_exception(in, "fmi2DeSerializeFMUstate");
    StateBox* box = box_state(in, state, NULL);
    if (box) {
        box->machine = fields.machine;
        box->last_successful_time = fields.last_successful_time;
        box->terminated = fields.terminated;
        *FMUstate = box;
    } else {
        status = worst(status, fmi2Error);
    }
    python_leave_held(gil);
    return settle(in, status, 0);
}

/* -- stepping and status ---------------------------------------------------------------------- */

/* A step size that is not finite and > 0, or a time that is not finite, is fmi2Error before the
 * slave is called (FMI 2.0 section 4.2.2: the step "must be > 0"), as in the Reference-FMUs: the
 * instance goes to error. A discarded step (the slave's False) is fmi2Discard: stepFailed, with
 * fmi2LastSuccessfulTime at the step's start and fmi2Terminated true (the slave cannot go on). */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN_CALL("fmi2DoStep", MASK_DO_STEP)
    if (!(communicationStepSize > 0.0 && isfinite(communicationStepSize) && isfinite(currentCommunicationPoint) &&
          isfinite(currentCommunicationPoint + communicationStepSize))) {
        runtime_log(in, fmi2Error,
                    "fmi2DoStep(t=%.17g, h=%.17g) refused: the communication step must be finite and > 0, "
                    "the time finite (FMI 2.0 section 4.2.2)",
                    currentCommunicationPoint, communicationStepSize);
        return settle(in, fmi2Error, 0);
    }
    PyGILState_STATE gil = python_enter_held();
    PyObject* t = py.PyFloat_FromDouble(currentCommunicationPoint);
    PyObject* h = t ? py.PyFloat_FromDouble(communicationStepSize) : NULL;
    if (t && !h) py.Py_DecRef(t);
    fmi2Status status = h ? invoke(in, M_DO_STEP, t, h, NULL, 1) : report_exception(in, "fmi2DoStep");
    python_leave_held(gil);
    if (status <= fmi2Warning) {
        in->last_successful_time = currentCommunicationPoint + communicationStepSize;
    } else if (status == fmi2Discard) {
        in->last_successful_time = currentCommunicationPoint;
        in->terminated = 1;
    }
    return settle(in, status, status == fmi2Discard ? ST_STEP_FAILED : 0);
}

/* Allowed in stepInProgress only, which this FMU never reaches (fmi2DoStep never returns fmi2Pending). */
fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance* in = c;
    if (!in) return fmi2Error;
    if (!(in->state & MASK_CANCEL_STEP)) return out_of_order(in, "fmi2CancelStep");
    runtime_log(in, fmi2Error, "fmi2CancelStep: this FMU steps synchronously (canRunAsynchronuously=false)");
    return settle(in, fmi2Error, 0);
}

/* fmi2Get*Status: the value `answer` for the one kind `known` the call serves (-1: none); any other kind is
 * fmi2Discard with why (FMI 2.0 section 2.1.3: "the slave is not able to return the required status
 * information"). No Python call: allowed after the interpreter's finalization too. */
#define GET_STATUS(call, type, known, answer, why)                                     \
    fmi2Status call(fmi2Component c, const fmi2StatusKind s, type* value) {            \
        Instance* in = c;                                                              \
        if (!in) return fmi2Error;                                                     \
        if (!(in->state & MASK_GET_STATUS)) return out_of_order(in, #call);            \
        if (!value) {                                                                  \
            runtime_log(in, fmi2Error, #call ": value is NULL");                       \
            return settle(in, fmi2Error, 0);                                           \
        }                                                                              \
        if ((int)s == (known)) {                                                       \
            *value = (answer);                                                         \
            return fmi2OK;                                                             \
        }                                                                              \
        runtime_log(in, fmi2Discard, #call "(%d): " why, (int)s);                      \
        return fmi2Discard;                                                            \
    }

GET_STATUS(fmi2GetStatus, fmi2Status, -1, fmi2OK, "no status of this kind (this FMU never returns fmi2Pending)")
GET_STATUS(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, in->last_successful_time,
           "only fmi2LastSuccessfulTime is a Real status")
GET_STATUS(fmi2GetIntegerStatus, fmi2Integer, -1, 0, "there is no Integer status")
GET_STATUS(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated, in->terminated ? fmi2True : fmi2False,
           "only fmi2Terminated is a Boolean status")
GET_STATUS(fmi2GetStringStatus, fmi2String, -1, NULL, "there is no String status")

/* A call this FMU does not serve (the model description does not promise it), allowed in `mask`:
 * fmi2Error with why, and the instance goes to error. */
static fmi2Status not_served(fmi2Component c, unsigned mask, const char* call, const char* why) {
    Instance* in = c;
    if (!in) return fmi2Error;
    if (!(in->state & mask)) return out_of_order(in, call);
    runtime_log(in, fmi2Error, "%s: %s", call, why);
    return settle(in, fmi2Error, 0);
}

/* Declared by the FMI 2.0 headers for every FMU; not promised by the model description
 * (providesDirectionalDerivative, canInterpolateInputs and maxOutputDerivativeOrder are false/0). */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return not_served(c, MASK_GET, "fmi2GetDirectionalDerivative", "not provided by this FMU");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return not_served(c, MASK_SET, "fmi2SetRealInputDerivatives", "this FMU does not interpolate inputs");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return not_served(c, MASK_GET_REAL_OUTPUT_DERIVATIVES, "fmi2GetRealOutputDerivatives",
                      "this FMU provides no output derivatives");
}
