/*
 * fmi2_status_shim.c - the FMU's binary: forwards every FMI 2.0 co-simulation call to pythonfmu's
 * runtime (pythonfmu_runtime.so, beside this library) and returns the status the Python slave meant.
 *
 * Why: pythonfmu 0.7 gives a Python slave no way to return fmi2Error. The return value of
 * exit_initialization_mode is ignored, a failed do_step becomes fmi2Discard, and a Python exception
 * becomes fmi2Fatal (and corrupts reference counts). FMI wants fmi2Error, with a log message, for bad
 * parameters and bad inputs.
 *
 * How: each instance owns an int. During fmi2Instantiate and fmi2Reset, the two calls in which
 * pythonfmu constructs the Python slave, its address is published in mwip_pending_status. The slave
 * reads it with ctypes and, whenever it logs a warning or an error, raises the int to that status.
 * Every wrapper clears the int, forwards the call and returns the larger of the runtime's status and
 * the int. Nothing else changes: no extra call into Python, no copy of any value.
 *
 * Build: cc -shared -fPIC -O2 -o <Model>.so fmi2_status_shim.c -ldl -lpthread
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* The status channel of the slave being constructed; read by the Python slave (ctypes). */
EXPORT volatile int* volatile mwip_pending_status = NULL;

typedef struct {
    fmi2Component inner;
    volatile int status;
} Instance;

static pthread_mutex_t construct_lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_once_t load_once = PTHREAD_ONCE_INIT;
static void* runtime = NULL;
static char load_error[8192] = "";

#define FUNCTIONS(X)                                                                                   \
    X(fmi2Component, fmi2Instantiate, (fmi2String, fmi2Type, fmi2String, fmi2String,                   \
                                       const fmi2CallbackFunctions*, fmi2Boolean, fmi2Boolean))       \
    X(void, fmi2FreeInstance, (fmi2Component))                                                         \
    X(fmi2Status, fmi2SetDebugLogging, (fmi2Component, fmi2Boolean, size_t, const fmi2String[]))       \
    X(fmi2Status, fmi2SetupExperiment, (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean,   \
                                        fmi2Real))                                                     \
    X(fmi2Status, fmi2EnterInitializationMode, (fmi2Component))                                        \
    X(fmi2Status, fmi2ExitInitializationMode, (fmi2Component))                                         \
    X(fmi2Status, fmi2Terminate, (fmi2Component))                                                      \
    X(fmi2Status, fmi2Reset, (fmi2Component))                                                          \
    X(fmi2Status, fmi2GetReal, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]))       \
    X(fmi2Status, fmi2GetInteger, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]))  \
    X(fmi2Status, fmi2GetBoolean, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]))  \
    X(fmi2Status, fmi2GetString, (fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]))    \
    X(fmi2Status, fmi2SetReal, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]))  \
    X(fmi2Status, fmi2SetInteger, (fmi2Component, const fmi2ValueReference[], size_t,                 \
                                   const fmi2Integer[]))                                               \
    X(fmi2Status, fmi2SetBoolean, (fmi2Component, const fmi2ValueReference[], size_t,                 \
                                   const fmi2Boolean[]))                                               \
    X(fmi2Status, fmi2SetString, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[])) \
    X(fmi2Status, fmi2GetFMUstate, (fmi2Component, fmi2FMUstate*))                                     \
    X(fmi2Status, fmi2SetFMUstate, (fmi2Component, fmi2FMUstate))                                      \
    X(fmi2Status, fmi2FreeFMUstate, (fmi2Component, fmi2FMUstate*))                                    \
    X(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component, fmi2FMUstate, size_t*))                  \
    X(fmi2Status, fmi2SerializeFMUstate, (fmi2Component, fmi2FMUstate, fmi2Byte[], size_t))            \
    X(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate*))   \
    X(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component, const fmi2ValueReference[], size_t,   \
                                                 const fmi2ValueReference[], size_t, const fmi2Real[], \
                                                 fmi2Real[]))                                          \
    X(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component, const fmi2ValueReference[], size_t,    \
                                                const fmi2Integer[], const fmi2Real[]))                \
    X(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component, const fmi2ValueReference[], size_t,   \
                                                 const fmi2Integer[], fmi2Real[]))                     \
    X(fmi2Status, fmi2DoStep, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))                        \
    X(fmi2Status, fmi2CancelStep, (fmi2Component))                                                     \
    X(fmi2Status, fmi2GetStatus, (fmi2Component, const fmi2StatusKind, fmi2Status*))                   \
    X(fmi2Status, fmi2GetRealStatus, (fmi2Component, const fmi2StatusKind, fmi2Real*))                 \
    X(fmi2Status, fmi2GetIntegerStatus, (fmi2Component, const fmi2StatusKind, fmi2Integer*))           \
    X(fmi2Status, fmi2GetBooleanStatus, (fmi2Component, const fmi2StatusKind, fmi2Boolean*))           \
    X(fmi2Status, fmi2GetStringStatus, (fmi2Component, const fmi2StatusKind, fmi2String*))

#define DECLARE(ret, name, args) static ret(*inner_##name) args = NULL;
FUNCTIONS(DECLARE)

/* SIGINT is held back while the slave's Python code runs a long call (see WRAP_MASKED). */
static sigset_t hold_sigint(void) {
    sigset_t block, saved;
    sigemptyset(&block);
    sigaddset(&block, SIGINT);
    pthread_sigmask(SIG_BLOCK, &block, &saved);
    return saved;
}

static void release_sigint(const sigset_t* saved) { pthread_sigmask(SIG_SETMASK, saved, NULL); }

static void load(void) {
    Dl_info info;
    char path[4096];
    if (!dladdr((void*)&mwip_pending_status, &info) || !info.dli_fname) {
        snprintf(load_error, sizeof load_error, "cannot locate the shim library");
        return;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char* slash = strrchr(path, '/');
    size_t dir = slash ? (size_t)(slash - path + 1) : 0;
    snprintf(path + dir, sizeof path - dir, "pythonfmu_runtime.so");
    runtime = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!runtime) {
        snprintf(load_error, sizeof load_error,
                 "cannot load %s: %s (a host that is not a Python program must load libpython first, "
                 "e.g. with LD_PRELOAD: see the README)",
                 path, dlerror());
        return;
    }
#define RESOLVE(ret, name, args) *(void**)(&inner_##name) = dlsym(runtime, #name);
    FUNCTIONS(RESOLVE)
    if (!inner_fmi2Instantiate || !inner_fmi2DoStep) {
        snprintf(load_error, sizeof load_error, "%s is not an FMI 2.0 co-simulation library", path);
        dlclose(runtime);
        runtime = NULL;
    }
}

EXPORT const char* fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char* fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions* callbacks, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    pthread_once(&load_once, load);
    if (!runtime) {
        if (callbacks && callbacks->logger) {
            /* The message is the format (hosts that do not format print it as is): escape any '%'. */
            char message[2 * sizeof load_error];
            size_t j = 0;
            for (size_t i = 0; load_error[i] && j + 2 < sizeof message; i++) {
                if (load_error[i] == '%') message[j++] = '%';
                message[j++] = load_error[i];
            }
            message[j] = '\0';
            callbacks->logger(callbacks->componentEnvironment, name, fmi2Fatal, "logStatusFatal", message);
        }
        return NULL;
    }
    Instance* inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    sigset_t saved = hold_sigint();
    pthread_mutex_lock(&construct_lock);
    mwip_pending_status = &inst->status;
    inst->inner = inner_fmi2Instantiate(name, type, guid, resources, callbacks, visible, loggingOn);
    mwip_pending_status = NULL;
    pthread_mutex_unlock(&construct_lock);
    release_sigint(&saved);
    if (!inst->inner) {
        free(inst);
        return NULL;
    }
    return inst;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance* inst = c;
    if (!inst) return;
    inner_fmi2FreeInstance(inst->inner);
    free(inst);
}

/* The runtime's status, raised to what the slave reported during the call. */
static fmi2Status merge(Instance* inst, fmi2Status status) {
    int reported = inst->status;
    return reported > (int)status ? (fmi2Status)reported : status;
}

#define WRAP(name, params, args)                                   \
    EXPORT fmi2Status name params {                                \
        Instance* inst = c;                                        \
        if (!inst) return fmi2Error;                               \
        inst->status = fmi2OK;                                     \
        return merge(inst, inner_##name args);                     \
    }

/* SIGINT is held back while the slave's Python code runs a long call: in a Python host, Python's
 * handler would raise KeyboardInterrupt inside the slave, mid-step (pythonfmu makes that fmi2Fatal).
 * Held back, it arrives when the call returns, in the host's own code. Get/Set calls are short and
 * their Python code catches it; they are not masked (a mask costs two system calls). */
#define WRAP_MASKED(name, params, args)                            \
    EXPORT fmi2Status name params {                                \
        Instance* inst = c;                                        \
        if (!inst) return fmi2Error;                               \
        sigset_t saved = hold_sigint();                            \
        inst->status = fmi2OK;                                     \
        fmi2Status status = inner_##name args;                     \
        release_sigint(&saved);                                    \
        return merge(inst, status);                                \
    }

WRAP(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]),
     (inst->inner, on, n, cats))
WRAP_MASKED(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1),
     (inst->inner, td, tol, t0, sd, t1))
WRAP_MASKED(fmi2EnterInitializationMode, (fmi2Component c), (inst->inner))
WRAP_MASKED(fmi2ExitInitializationMode, (fmi2Component c), (inst->inner))
WRAP_MASKED(fmi2Terminate, (fmi2Component c), (inst->inner))
WRAP(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (inst->inner, vr, n, v))
WRAP(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
     (inst->inner, vr, n, v))
WRAP(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
     (inst->inner, vr, n, v))
WRAP(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
     (inst->inner, vr, n, v))
WRAP(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
     (inst->inner, vr, n, v))
WRAP(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
     (inst->inner, vr, n, v))
WRAP(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
     (inst->inner, vr, n, v))
WRAP(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
     (inst->inner, vr, n, v))
WRAP_MASKED(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate* s), (inst->inner, s))
WRAP_MASKED(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (inst->inner, s))
WRAP(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate* s), (inst->inner, s))
WRAP_MASKED(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t* n), (inst->inner, s, n))
WRAP_MASKED(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (inst->inner, s, b, n))
WRAP_MASKED(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s),
     (inst->inner, b, n, s))
WRAP(fmi2GetDirectionalDerivative,
     (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz,
      const fmi2Real dv[], fmi2Real dz[]),
     (inst->inner, u, nu, z, nz, dv, dz))
WRAP(fmi2SetRealInputDerivatives,
     (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]),
     (inst->inner, vr, n, o, v))
WRAP(fmi2GetRealOutputDerivatives,
     (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]),
     (inst->inner, vr, n, o, v))
WRAP_MASKED(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet), (inst->inner, t, h, noSet))
WRAP(fmi2CancelStep, (fmi2Component c), (inst->inner))
WRAP(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status* v), (inst->inner, k, v))
WRAP(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real* v), (inst->inner, k, v))
WRAP(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer* v), (inst->inner, k, v))
WRAP(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v), (inst->inner, k, v))
WRAP(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String* v), (inst->inner, k, v))

/* fmi2Reset constructs a new Python slave: publish this instance's channel again. */
EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Instance* inst = c;
    if (!inst) return fmi2Error;
    sigset_t saved = hold_sigint();
    pthread_mutex_lock(&construct_lock);
    inst->status = fmi2OK;
    mwip_pending_status = &inst->status;
    fmi2Status status = inner_fmi2Reset(inst->inner);
    mwip_pending_status = NULL;
    pthread_mutex_unlock(&construct_lock);
    release_sigint(&saved);
    return merge(inst, status);
}
