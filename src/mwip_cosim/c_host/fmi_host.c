/*
 * fmi_host.c - a plain C FMI 2.0 co-simulation host: no Python in the process, no LD_PRELOAD.
 *
 * It drives unpacked FMUs (directories holding modelDescription.xml, binaries/ and resources/) the
 * way a C or C++ co-simulation tool does: dlopen the binary (RTLD_LOCAL), resolve the fmi2 functions,
 * instantiate, and call. The tests and `mwip-cosim bench` compile it (mwip_cosim.build.compile_c_host) and run it in a subprocess.
 *
 *   fmi_host loop PLANT CONTROLLER STOP STEP [inst.var=value ...]
 *       The closed loop, Gauss-Seidel, in mwip-cosim's exchange order (read the plant, set the
 *       controller's inputs, read the controller, set the plant's u, step the plant, then the
 *       controller). Prints late_max_abs_theta_b (max |theta_b| over t >= 5 s) and theta_b_end.
 *   fmi_host threads PLANT CONTROLLER STOP STEP
 *       Two such loops at once, in two threads, each with its own instances. Both commands then
 *       print whether the process's SIGINT action is still the default one (sigint_action=).
 *   fmi_host run FMU STOP STEP OUTPUT [var=value ...]
 *       One FMU on its own (a closed loop inside one FMU): the values set before initialization,
 *       then steps of STEP to STOP. Prints late_max_abs (max |OUTPUT| over t >= 5 s), end= and failed=.
 *   fmi_host init FMU LOGGING [var=value ...]
 *       Instantiate (loggingOn = LOGGING), set the values in initialization mode, exit it, one step.
 *   fmi_host step FMU N
 *       Instantiate, initialize, N steps of 1 ms; then reset, one step, free.
 *   fmi_host cycles FMU N
 *       N times: instantiate, initialize, one step, free.
 *   fmi_host reload FMU N
 *       N times: dlopen the binary, instantiate, step, free, dlclose.
 *   fmi_host race PLANT CONTROLLER
 *       Two threads open the two binaries, then instantiate them at the same moment (a barrier):
 *       two copies of the runtime that both find no interpreter running; then a step of each.
 *   fmi_host calls PLANT N
 *       Cost of single calls on one instance: getReal of 4 outputs, setReal of 1 input, doStep,
 *       N of each; prints microseconds per call.
 *   fmi_host states FMU DISCARD FATAL
 *       The FMI 2.0 state machine, call by call: for every state S that the standard's call sequences
 *       reach from a fresh instance, and every function F of the co-simulation API, a fresh instance
 *       is driven to S, F is called with valid arguments, then a fixed set of probe calls. One line per
 *       pair: "S F STATUS probe=ACCEPTED,... log=N | first line of F's first message" (STATUS "-" for
 *       fmi2FreeInstance). stepFailed and fatal are reached by setting DISCARD / FATAL (var=value)
 *       before fmi2DoStep; "-" leaves that state out (the project's FMUs never discard a step).
 *   fmi_host short-threads FMU N
 *       N short-lived threads, one after another, each one fmi2GetReal of theta_b on one initialized
 *       instance; prints rss_before_kb= and rss_after_kb= (resident set, /proc/self/statm) and failed=.
 *
 * Every FMI status above Warning is printed as "status NAME = N"; the exit code is 0 when the
 * command ran to its end (the statuses are for the caller to judge), 1 on a usage or load error.
 */
#define _GNU_SOURCE /* pthread_barrier_t */
#include <math.h>
#include <pthread.h> /* on Windows: MinGW's winpthreads, which zig cc links statically */
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#ifdef _WIN32
/*
 * win64 (zig cc -target x86_64-windows-gnu; run under Wine by tests/test_windows.py): the binary is
 * binaries/win64/<id>.dll, loaded with LoadLibrary and no Python in the process; the resource URI is
 * file:///C:/dir; the resident set is the working set. Everything else is the same code.
 */
#include <windows.h>
#ifndef PSAPI_VERSION
#define PSAPI_VERSION 2 /* K32GetProcessMemoryInfo, in kernel32.dll */
#endif
#include <psapi.h>
#define PLATFORM_FOLDER "win64"
#define LIBRARY_EXTENSION "dll"
static char dl_message[64];
/* As a host loads an FMU's DLL so that a dependency beside it is found: by its absolute path, with
 * backslashes, and the altered search path (defined by Windows for such a path only). */
static void* dlopen_library(const char* path) {
    char full[4096];
    DWORD n = GetFullPathNameA(path, sizeof full, full, NULL);
    if (n == 0 || n >= sizeof full) snprintf(full, sizeof full, "%s", path);
    for (char* c = full; *c; c++)
        if (*c == '/') *c = '\\';
    HMODULE module = LoadLibraryExA(full, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
    snprintf(dl_message, sizeof dl_message, "LoadLibrary failed, error %lu", (unsigned long)GetLastError());
    return (void*)module;
}
static void* dlsym(void* handle, const char* name) {
    void* f = (void*)GetProcAddress((HMODULE)handle, name);
    snprintf(dl_message, sizeof dl_message, "GetProcAddress failed, error %lu", (unsigned long)GetLastError());
    return f;
}
static int dlclose(void* handle) { return FreeLibrary((HMODULE)handle) ? 0 : -1; }
static const char* dlerror(void) { return dl_message; }
#else
#include <dlfcn.h>
#define PLATFORM_FOLDER "linux64"
#define LIBRARY_EXTENSION "so"
static void* dlopen_library(const char* path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
#endif

#include "fmi2FunctionTypes.h"
#include "model_description.h"

typedef struct {
    void* handle;
    char dir[2048];
    char identifier[256];
    char guid[128];
    char resources[2200];
    char* xml;
    fmi2InstantiateTYPE* instantiate;
    fmi2FreeInstanceTYPE* free_instance;
    fmi2SetupExperimentTYPE* setup;
    fmi2EnterInitializationModeTYPE* enter;
    fmi2ExitInitializationModeTYPE* exit_init;
    fmi2ResetTYPE* reset;
    fmi2TerminateTYPE* terminate;
    fmi2GetRealTYPE* get_real;
    fmi2SetRealTYPE* set_real;
    fmi2DoStepTYPE* do_step;
} Fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    char text[8192];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    printf("[%s %d %s] %s\n", name, (int)status, category ? category : "", text);
    fflush(stdout);
}

static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};


/* The value reference of the variable `name`, or exits. */
static fmi2ValueReference vr_of(const Fmu* fmu, const char* name) {
    char value[64], found[256];
    for (const char* p = strstr(fmu->xml, "<ScalarVariable"); p; p = strstr(p + 1, "<ScalarVariable")) {
        if (attribute(p, "name", found, sizeof found) && strcmp(found, name) == 0 &&
            attribute(p, "valueReference", value, sizeof value))
            return (fmi2ValueReference)strtoul(value, NULL, 10);
    }
    fprintf(stderr, "%s has no variable %s\n", fmu->dir, name);
    exit(1);
}

static void* need(void* handle, const char* name) {
    void* f = dlsym(handle, name);
    if (!f) {
        fprintf(stderr, "missing %s: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

static void fmu_open(Fmu* fmu, const char* dir) {
    char path[4096];
    snprintf(fmu->dir, sizeof fmu->dir, "%s", dir);
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    if (!fmu->xml) fmu->xml = read_text(path);
    if (!fmu->xml) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(1);
    }
    const char* cs = strstr(fmu->xml, "<CoSimulation");
    if (!cs || !attribute(cs, "modelIdentifier", fmu->identifier, sizeof fmu->identifier) ||
        !attribute(strstr(fmu->xml, "<fmiModelDescription"), "guid", fmu->guid, sizeof fmu->guid)) {
        fprintf(stderr, "%s: no modelIdentifier or guid\n", path);
        exit(1);
    }
#ifdef _WIN32
    /* C:\\dir as file:///C:/dir */
    snprintf(fmu->resources, sizeof fmu->resources, "file:///%s/resources", dir);
    for (char* c = fmu->resources; *c; c++)
        if (*c == '\\') *c = '/';
#else
    snprintf(fmu->resources, sizeof fmu->resources, "file://%s/resources", dir);
#endif
    snprintf(path, sizeof path, "%s/binaries/" PLATFORM_FOLDER "/%s." LIBRARY_EXTENSION, dir, fmu->identifier);
    fmu->handle = dlopen_library(path);
    if (!fmu->handle) {
        printf("dlopen: %s\n", dlerror());
        exit(1);
    }
    fmu->instantiate = need(fmu->handle, "fmi2Instantiate");
    fmu->free_instance = need(fmu->handle, "fmi2FreeInstance");
    fmu->setup = need(fmu->handle, "fmi2SetupExperiment");
    fmu->enter = need(fmu->handle, "fmi2EnterInitializationMode");
    fmu->exit_init = need(fmu->handle, "fmi2ExitInitializationMode");
    fmu->reset = need(fmu->handle, "fmi2Reset");
    fmu->terminate = need(fmu->handle, "fmi2Terminate");
    fmu->get_real = need(fmu->handle, "fmi2GetReal");
    fmu->set_real = need(fmu->handle, "fmi2SetReal");
    fmu->do_step = need(fmu->handle, "fmi2DoStep");
}

static void fmu_close(Fmu* fmu) {
    dlclose(fmu->handle);
    fmu->handle = NULL;
}

static fmi2Component instantiate(const Fmu* fmu, const char* name, int logging) {
    fmi2Component c = fmu->instantiate(name, fmi2CoSimulation, fmu->guid, fmu->resources, &CALLBACKS, fmi2False,
                                       logging ? fmi2True : fmi2False);
    if (!c) {
        printf("instantiate %s failed\n", name);
        fflush(stdout);
        exit(2);
    }
    return c;
}

static int check(fmi2Status status, const char* what) {
    if (status > fmi2Warning) printf("status %s = %d\n", what, (int)status);
    return status > fmi2Warning;
}

/* "var=value" into the instance; 1 if fmi2SetReal failed. */
static int set_value(const Fmu* fmu, fmi2Component c, const char* assignment) {
    char name[256];
    const char* eq = strchr(assignment, '=');
    if (!eq || (size_t)(eq - assignment) >= sizeof name) {
        fprintf(stderr, "not var=value: %s\n", assignment);
        exit(1);
    }
    memcpy(name, assignment, (size_t)(eq - assignment));
    name[eq - assignment] = '\0';
    fmi2ValueReference vr = vr_of(fmu, name);
    fmi2Real value = strtod(eq + 1, NULL);
    return check(fmu->set_real(c, &vr, 1, &value), "fmi2SetReal");
}

typedef struct {
    const char* plant_dir;
    const char* controller_dir;
    double stop, step;
    int n_sets;
    char** sets;
    const char* tag;
    double late, end;
    int failed;
} Loop;

static void* run_loop(void* arg) {
    Loop* L = arg;
    Fmu plant = {0}, ctrl = {0};
    fmu_open(&plant, L->plant_dir);
    fmu_open(&ctrl, L->controller_dir);
    static const char* STATES[4] = {"theta_w", "omega_w", "theta_b", "omega_b"};
    fmi2ValueReference p_out[4], c_in[4], c_u = vr_of(&ctrl, "u"), p_u = vr_of(&plant, "u");
    for (int i = 0; i < 4; i++) {
        p_out[i] = vr_of(&plant, STATES[i]);
        c_in[i] = vr_of(&ctrl, STATES[i]);
    }
    char pname[64], cname[64];
    snprintf(pname, sizeof pname, "plant%s", L->tag);
    snprintf(cname, sizeof cname, "controller%s", L->tag);
    fmi2Component p = instantiate(&plant, pname, 0), c = instantiate(&ctrl, cname, 0);
    long n = lround(L->stop / L->step);
    int bad = 0;
    bad |= check(plant.setup(p, fmi2False, 0.0, 0.0, fmi2True, n * L->step), "plant fmi2SetupExperiment");
    bad |= check(ctrl.setup(c, fmi2False, 0.0, 0.0, fmi2True, n * L->step), "controller fmi2SetupExperiment");
    for (int i = 0; i < L->n_sets; i++) {
        const char* s = L->sets[i];
        if (strncmp(s, "plant.", 6) == 0) bad |= set_value(&plant, p, s + 6);
        else if (strncmp(s, "controller.", 11) == 0) bad |= set_value(&ctrl, c, s + 11);
    }
    bad |= check(plant.enter(p), "plant fmi2EnterInitializationMode");
    bad |= check(ctrl.enter(c), "controller fmi2EnterInitializationMode");
    double x[4], u;
    double late = 0.0;
#define EXCHANGE(k)                                                               \
    do {                                                                          \
        bad |= check(plant.get_real(p, p_out, 4, x), "plant fmi2GetReal");        \
        bad |= check(ctrl.set_real(c, c_in, 4, x), "controller fmi2SetReal");     \
        bad |= check(ctrl.get_real(c, &c_u, 1, &u), "controller fmi2GetReal");    \
        bad |= check(plant.set_real(p, &p_u, 1, &u), "plant fmi2SetReal");        \
        if ((k) * L->step >= 5.0 && fabs(x[2]) > late) late = fabs(x[2]);         \
    } while (0)
    EXCHANGE(0);
    bad |= check(plant.exit_init(p), "plant fmi2ExitInitializationMode");
    bad |= check(ctrl.exit_init(c), "controller fmi2ExitInitializationMode");
    EXCHANGE(0);
    for (long k = 0; k < n && !bad; k++) {
        double t = k * L->step;
        bad |= check(plant.do_step(p, t, L->step, fmi2True), "plant fmi2DoStep");
        bad |= check(ctrl.do_step(c, t, L->step, fmi2True), "controller fmi2DoStep");
        EXCHANGE(k + 1);
    }
    plant.terminate(p);
    ctrl.terminate(c);
    plant.free_instance(p);
    ctrl.free_instance(c);
    fmu_close(&plant);
    fmu_close(&ctrl);
    free(plant.xml);
    free(ctrl.xml);
    L->late = late;
    L->end = x[2];
    L->failed = bad;
    return NULL;
}

typedef struct {
    const char* dir;
    pthread_barrier_t* barrier;
    int status;
} Racer;

static void* race(void* arg) {
    Racer* r = arg;
    Fmu fmu = {0};
    fmu_open(&fmu, r->dir);
    pthread_barrier_wait(r->barrier);
    fmi2Component c = instantiate(&fmu, "racer", 0);
    r->status = fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (r->status <= fmi2Warning) r->status = fmu.enter(c);
    if (r->status <= fmi2Warning) r->status = fmu.exit_init(c);
    if (r->status <= fmi2Warning) r->status = fmu.do_step(c, 0.0, 1e-3, fmi2True);
    fmu.free_instance(c);
    fmu_close(&fmu);
    free(fmu.xml);
    return NULL;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static fmi2Component started(const Fmu* fmu, const char* name, int logging) {
    fmi2Component c = instantiate(fmu, name, logging);
    check(fmu->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    check(fmu->enter(c), "fmi2EnterInitializationMode");
    check(fmu->exit_init(c), "fmi2ExitInitializationMode");
    return c;
}

/* short-threads: one thread's life is one fmi2GetReal (a thread Python has not seen, each time). */
typedef struct {
    const Fmu* fmu;
    fmi2Component c;
    fmi2ValueReference vr;
    int failed;
} OneCall;

static void* one_call(void* arg) {
    OneCall* o = arg;
    fmi2Real y;
    o->failed += o->fmu->get_real(o->c, &o->vr, 1, &y) > fmi2Warning;
    return NULL;
}

static long rss_kb(void) {
#ifdef _WIN32
    PROCESS_MEMORY_COUNTERS counters;
    return K32GetProcessMemoryInfo(GetCurrentProcess(), &counters, sizeof counters)
               ? (long)(counters.WorkingSetSize / 1024)
               : 0;
#else
    long size = 0, resident = 0;
    FILE* f = fopen("/proc/self/statm", "r");
    if (f && fscanf(f, "%ld %ld", &size, &resident) != 2) resident = 0;
    if (f) fclose(f);
    return resident * (sysconf(_SC_PAGESIZE) / 1024);
#endif
}

static int short_threads(const char* dir, int n) {
    Fmu fmu = {0};
    fmu_open(&fmu, dir);
    OneCall o = {&fmu, started(&fmu, "instance", 0), vr_of(&fmu, "theta_b"), 0};
    long before = rss_kb();
    for (int k = 0; k < n; k++) {
        pthread_t thread;
        if (pthread_create(&thread, NULL, one_call, &o) != 0 || pthread_join(thread, NULL) != 0) {
            printf("thread %d could not be run\n", k);
            return 1;
        }
    }
    printf("short-threads: %d rss_before_kb=%ld rss_after_kb=%ld failed=%d\n", n, before, rss_kb(), o.failed);
    fmu.free_instance(o.c);
    free(fmu.xml);
    return 0;
}

/* states: the FMI 2.0 state machine, call by call (see the usage above). */
static int sm_log_count;
static char sm_log_first[512];

/* Counts the messages of a call and keeps the first line of the first one. */
static void sm_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                      fmi2String message, ...) {
    (void)env, (void)name, (void)status, (void)category;
    if (sm_log_count++ == 0) {
        va_list args;
        va_start(args, message);
        vsnprintf(sm_log_first, sizeof sm_log_first, message, args);
        va_end(args);
        sm_log_first[strcspn(sm_log_first, "\n")] = '\0';
    }
}

/* Every function of the co-simulation API that takes an instance. */
typedef struct {
    fmi2SetDebugLoggingTYPE* set_debug_logging;
    fmi2GetIntegerTYPE* get_integer;
    fmi2GetBooleanTYPE* get_boolean;
    fmi2GetStringTYPE* get_string;
    fmi2SetIntegerTYPE* set_integer;
    fmi2SetBooleanTYPE* set_boolean;
    fmi2SetStringTYPE* set_string;
    fmi2GetFMUstateTYPE* get_state;
    fmi2SetFMUstateTYPE* set_state;
    fmi2FreeFMUstateTYPE* free_state;
    fmi2SerializedFMUstateSizeTYPE* state_size;
    fmi2SerializeFMUstateTYPE* serialize;
    fmi2DeSerializeFMUstateTYPE* deserialize;
    fmi2GetDirectionalDerivativeTYPE* directional_derivative;
    fmi2SetRealInputDerivativesTYPE* set_input_derivatives;
    fmi2GetRealOutputDerivativesTYPE* get_output_derivatives;
    fmi2CancelStepTYPE* cancel_step;
    fmi2GetStatusTYPE* get_status;
    fmi2GetRealStatusTYPE* get_real_status;
    fmi2GetIntegerStatusTYPE* get_integer_status;
    fmi2GetBooleanStatusTYPE* get_boolean_status;
    fmi2GetStringStatusTYPE* get_string_status;
} SmApi;

/* The states reached from a fresh instance, in the order of the standard's sequences. */
static const char* const SM_STATES[] = {"instantiated", "initializationMode", "stepComplete", "stepFailed",
                                        "terminated",   "error",              "fatal"};
enum { SM_INSTANTIATED, SM_INIT, SM_COMPLETE, SM_FAILED, SM_TERMINATED, SM_ERROR, SM_FATAL, SM_STATE_COUNT };

static const char* const SM_FUNCTIONS[] = {
    "fmi2SetDebugLogging",          "fmi2SetupExperiment",         "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",   "fmi2Terminate",               "fmi2Reset",
    "fmi2FreeInstance",             "fmi2GetReal",                 "fmi2GetInteger",
    "fmi2GetBoolean",               "fmi2GetString",               "fmi2SetReal",
    "fmi2SetInteger",               "fmi2SetBoolean",              "fmi2SetString",
    "fmi2GetFMUstate",              "fmi2SetFMUstate",             "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",   "fmi2SerializeFMUstate",       "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",                   "fmi2CancelStep",              "fmi2GetStatus",
    "fmi2GetRealStatus",            "fmi2GetIntegerStatus",        "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
};
#define SM_FUNCTION_COUNT ((int)(sizeof SM_FUNCTIONS / sizeof *SM_FUNCTIONS))

/* The arguments a call needs: value references, and an FMU state (with its bytes) taken on the way. */
typedef struct {
    fmi2ValueReference out, in;
    fmi2FMUstate saved;
    fmi2Byte bytes[1 << 16];
    size_t size;
} SmArgs;

/* "var=value" set with fmi2SetReal; the status. */
static fmi2Status sm_set(const Fmu* fmu, fmi2Component c, const char* assignment) {
    char name[256];
    const char* eq = strchr(assignment, '=');
    if (!eq || (size_t)(eq - assignment) >= sizeof name) return fmi2Error;
    memcpy(name, assignment, (size_t)(eq - assignment));
    name[eq - assignment] = '\0';
    fmi2ValueReference vr = vr_of(fmu, name);
    fmi2Real value = strtod(eq + 1, NULL);
    return fmu->set_real(c, &vr, 1, &value);
}

/* Save an FMU state (and its bytes) in `a`; 0 if any call failed. */
static int sm_save(const SmApi* api, fmi2Component c, SmArgs* a) {
    return api->get_state(c, &a->saved) == fmi2OK && api->state_size(c, a->saved, &a->size) == fmi2OK &&
           a->size <= sizeof a->bytes && api->serialize(c, a->saved, a->bytes, a->size) == fmi2OK;
}

/* Drive a fresh instance to state `s` by the standard's sequence, saving a state in instantiated (for
 * the states before stepComplete) or in stepComplete (for the others). 0 if a call did not do as it must. */
static int sm_drive(const Fmu* fmu, const SmApi* api, fmi2Component c, int s, const char* discard, const char* fatal,
                    SmArgs* a) {
    if (s < SM_COMPLETE && !sm_save(api, c, a)) return 0;
    if (s == SM_INSTANTIATED) return 1;
    if (fmu->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK || fmu->enter(c) != fmi2OK) return 0;
    if (s == SM_INIT) return 1;
    if (fmu->exit_init(c) != fmi2OK || !sm_save(api, c, a)) return 0;
    switch (s) {
        case SM_FAILED:
            return sm_set(fmu, c, discard) == fmi2OK && fmu->do_step(c, 0.0, 1e-3, fmi2True) == fmi2Discard;
        case SM_TERMINATED: return fmu->terminate(c) == fmi2OK;
        case SM_ERROR: return fmu->do_step(c, 0.0, -1.0, fmi2True) == fmi2Error; /* a refused step */
        case SM_FATAL: return sm_set(fmu, c, fatal) == fmi2OK && fmu->do_step(c, 0.0, 1e-3, fmi2True) == fmi2Fatal;
        default: return 1;
    }
}

/* Function number `f` with valid arguments; -1 for fmi2FreeInstance (no status). */
static int sm_call(const Fmu* fmu, const SmApi* api, fmi2Component c, int f, SmArgs* a) {
    fmi2Real r = 0.0, dv = 1.0;
    fmi2Integer i = 0, order = 1;
    fmi2Boolean b = fmi2False;
    fmi2String text = "";
    fmi2Status status = fmi2OK;
    fmi2FMUstate state = NULL;
    size_t size = 0;
    fmi2Byte out[1 << 16];
    switch (f) {
        case 0: return api->set_debug_logging(c, fmi2True, 0, NULL);
        case 1: return fmu->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        case 2: return fmu->enter(c);
        case 3: return fmu->exit_init(c);
        case 4: return fmu->terminate(c);
        case 5: return fmu->reset(c);
        case 6: fmu->free_instance(c); return -1;
        case 7: return fmu->get_real(c, &a->out, 1, &r);
        case 8: return api->get_integer(c, &a->out, 0, &i); /* these FMUs have no Integer, Boolean or String */
        case 9: return api->get_boolean(c, &a->out, 0, &b);
        case 10: return api->get_string(c, &a->out, 0, &text);
        case 11: return fmu->set_real(c, &a->in, 1, &r);
        case 12: return api->set_integer(c, &a->in, 0, &i);
        case 13: return api->set_boolean(c, &a->in, 0, &b);
        case 14: return api->set_string(c, &a->in, 0, &text);
        case 15:
            status = api->get_state(c, &state);
            if (state) api->free_state(c, &state);
            return status;
        case 16: return api->set_state(c, a->saved);
        case 17: return api->free_state(c, &a->saved);
        case 18: return api->state_size(c, a->saved, &size);
        case 19: return api->serialize(c, a->saved, out, a->size);
        case 20:
            status = api->deserialize(c, a->bytes, a->size, &state);
            if (state) api->free_state(c, &state);
            return status;
        case 21: return api->directional_derivative(c, &a->out, 1, &a->in, 1, &dv, &r);
        case 22: return api->set_input_derivatives(c, &a->in, 1, &order, &dv);
        case 23: return api->get_output_derivatives(c, &a->out, 1, &order, &r);
        case 24: return fmu->do_step(c, 0.0, 1e-3, fmi2True);
        case 25: return api->cancel_step(c);
        case 26: return api->get_status(c, fmi2DoStepStatus, &status);
        case 27: return api->get_real_status(c, fmi2LastSuccessfulTime, &r);
        case 28: return api->get_integer_status(c, fmi2DoStepStatus, &i);
        case 29: return api->get_boolean_status(c, fmi2Terminated, &b);
        case 30: return api->get_string_status(c, fmi2PendingStatus, &text);
        default: return fmi2Fatal;
    }
}

/* The probe: which of these calls the instance then accepts (status below fmi2Error). The first five
 * change nothing; fmi2Terminate comes last. Together they tell every state that can be reached apart. */
static void sm_probe(const Fmu* fmu, const SmApi* api, fmi2Component c, char* out, size_t size) {
    fmi2Real r = 0.0;
    fmi2Boolean b;
    fmi2ValueReference vr = 0;
    const char* names[6] = {"fmi2SetupExperiment", "fmi2GetReal",         "fmi2SetReal",
                            "fmi2GetBooleanStatus", "fmi2SetDebugLogging", "fmi2Terminate"};
    fmi2Status statuses[6];
    statuses[0] = fmu->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    statuses[1] = fmu->get_real(c, &vr, 0, &r);
    statuses[2] = fmu->set_real(c, &vr, 0, &r);
    statuses[3] = api->get_boolean_status(c, fmi2Terminated, &b);
    statuses[4] = api->set_debug_logging(c, fmi2False, 0, NULL);
    statuses[5] = fmu->terminate(c);
    out[0] = '\0';
    for (int k = 0; k < 6; k++) {
        if (statuses[k] >= fmi2Error) continue;
        size_t n = strlen(out);
        snprintf(out + n, size - n, "%s%s", n ? "," : "", names[k]);
    }
    if (!out[0]) snprintf(out, size, "none");
}

static int state_table(const char* dir, const char* discard, const char* fatal) {
    static const fmi2CallbackFunctions counting = {sm_logger, calloc, free, NULL, NULL};
    Fmu fmu = {0};
    fmu_open(&fmu, dir);
    SmApi api = {
        need(fmu.handle, "fmi2SetDebugLogging"), need(fmu.handle, "fmi2GetInteger"),
        need(fmu.handle, "fmi2GetBoolean"), need(fmu.handle, "fmi2GetString"),
        need(fmu.handle, "fmi2SetInteger"), need(fmu.handle, "fmi2SetBoolean"),
        need(fmu.handle, "fmi2SetString"), need(fmu.handle, "fmi2GetFMUstate"),
        need(fmu.handle, "fmi2SetFMUstate"), need(fmu.handle, "fmi2FreeFMUstate"),
        need(fmu.handle, "fmi2SerializedFMUstateSize"), need(fmu.handle, "fmi2SerializeFMUstate"),
        need(fmu.handle, "fmi2DeSerializeFMUstate"), need(fmu.handle, "fmi2GetDirectionalDerivative"),
        need(fmu.handle, "fmi2SetRealInputDerivatives"), need(fmu.handle, "fmi2GetRealOutputDerivatives"),
        need(fmu.handle, "fmi2CancelStep"), need(fmu.handle, "fmi2GetStatus"),
        need(fmu.handle, "fmi2GetRealStatus"), need(fmu.handle, "fmi2GetIntegerStatus"),
        need(fmu.handle, "fmi2GetBooleanStatus"), need(fmu.handle, "fmi2GetStringStatus"),
    };
    static SmArgs a;
    a.out = vr_of(&fmu, "theta_w");
    a.in = vr_of(&fmu, "u");
    int bad = 0;
    for (int s = 0; s < SM_STATE_COUNT; s++) {
        if ((s == SM_FAILED && strcmp(discard, "-") == 0) || (s == SM_FATAL && strcmp(fatal, "-") == 0)) continue;
        for (int f = 0; f < SM_FUNCTION_COUNT; f++) {
            sm_log_count = 0;
            fmi2Component c = fmu.instantiate("sm", fmi2CoSimulation, fmu.guid, fmu.resources, &counting, fmi2False,
                                              fmi2False);
            a.saved = NULL;
            if (!c || !sm_drive(&fmu, &api, c, s, discard, fatal, &a)) {
                printf("%s %s drive failed: %s\n", SM_STATES[s], SM_FUNCTIONS[f], sm_log_count ? sm_log_first : "");
                bad = 1;
                if (c) fmu.free_instance(c);
                continue;
            }
            sm_log_count = 0;
            sm_log_first[0] = '\0';
            int status = sm_call(&fmu, &api, c, f, &a);
            int count = sm_log_count;
            char first[sizeof sm_log_first], probe[256] = "freed";
            memcpy(first, sm_log_first, sizeof first);
            if (status >= 0) {
                sm_probe(&fmu, &api, c, probe, sizeof probe);
                if (a.saved) api.free_state(c, &a.saved);
                fmu.free_instance(c);
                printf("%s %s %d probe=%s log=%d | %s\n", SM_STATES[s], SM_FUNCTIONS[f], status, probe, count, first);
            } else {
                printf("%s %s - probe=%s log=%d | %s\n", SM_STATES[s], SM_FUNCTIONS[f], probe, count, first);
            }
        }
    }
    printf("states: %s\n", bad ? "a drive failed" : "done");
    free(fmu.xml);
    return 0;
}

int main(int argc, char** argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc < 3) {
        fprintf(stderr, "usage: fmi_host loop|threads|race|run|init|step|cycles|reload|calls|short-threads|states ... (see fmi_host.c)\n");
        return 1;
    }
    const char* mode = argv[1];
    if ((strcmp(mode, "loop") == 0 || strcmp(mode, "threads") == 0) && argc >= 6) {
        int two = strcmp(mode, "threads") == 0;
        Loop loops[2];
        pthread_t threads[2];
        for (int i = 0; i < 1 + two; i++) {
            loops[i] = (Loop){argv[2], argv[3], atof(argv[4]), atof(argv[5]), argc - 6, argv + 6, i ? "_b" : "", 0, 0, 0};
        }
        double t0 = now();
        if (two) {
            for (int i = 0; i < 2; i++) pthread_create(&threads[i], NULL, run_loop, &loops[i]);
            for (int i = 0; i < 2; i++) pthread_join(threads[i], NULL);
        } else {
            run_loop(&loops[0]);
        }
        double wall = now() - t0;
        for (int i = 0; i < 1 + two; i++)
            printf("loop %d: late_max_abs_theta_b=%.17g theta_b_end=%.17g failed=%d\n", i, loops[i].late,
                   loops[i].end, loops[i].failed);
        printf("wall_s=%.6f\n", wall);
        /* The FMUs hold SIGINT back during their long calls: after them, the host's action is back. */
#ifdef _WIN32
        void (*action)(int) = signal(SIGINT, SIG_DFL); /* the C runtime's: read by swapping it back */
        signal(SIGINT, action);
        printf("sigint_action=%s\n", action == SIG_DFL ? "default" : "changed");
#else
        struct sigaction action;
        sigaction(SIGINT, NULL, &action);
        printf("sigint_action=%s\n", action.sa_handler == SIG_DFL ? "default" : "changed");
#endif
        return 0;
    }
    if (strcmp(mode, "race") == 0 && argc >= 4) {
        pthread_barrier_t barrier;
        pthread_barrier_init(&barrier, NULL, 2);
        Racer racers[2] = {{argv[2], &barrier, -1}, {argv[3], &barrier, -1}};
        pthread_t threads[2];
        for (int i = 0; i < 2; i++) pthread_create(&threads[i], NULL, race, &racers[i]);
        for (int i = 0; i < 2; i++) pthread_join(threads[i], NULL);
        printf("race: statuses %d %d\n", racers[0].status, racers[1].status);
        return 0;
    }
    Fmu fmu = {0};
    if (strcmp(mode, "init") == 0 && argc >= 4) {
        fmu_open(&fmu, argv[2]);
        fmi2Component c = instantiate(&fmu, "instance", atoi(argv[3]));
        check(fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
        check(fmu.enter(c), "fmi2EnterInitializationMode");
        for (int i = 4; i < argc; i++) set_value(&fmu, c, argv[i]);
        printf("fmi2ExitInitializationMode returned %d\n", (int)fmu.exit_init(c));
        printf("fmi2DoStep returned %d\n", (int)fmu.do_step(c, 0.0, 1e-3, fmi2True));
        fmu.free_instance(c);
        printf("freed\n");
        free(fmu.xml);
        return 0;
    }
    if (strcmp(mode, "run") == 0 && argc >= 6) {
        fmu_open(&fmu, argv[2]);
        double stop = atof(argv[3]), step = atof(argv[4]), y = 0.0, late = 0.0;
        fmi2ValueReference out = vr_of(&fmu, argv[5]);
        long n = lround(stop / step);
        fmi2Component c = instantiate(&fmu, "instance", 0);
        int bad = check(fmu.setup(c, fmi2False, 0.0, 0.0, fmi2True, n * step), "fmi2SetupExperiment");
        for (int i = 6; i < argc; i++) bad |= set_value(&fmu, c, argv[i]);
        bad |= check(fmu.enter(c), "fmi2EnterInitializationMode");
        bad |= check(fmu.exit_init(c), "fmi2ExitInitializationMode");
        for (long k = 0; k < n && !bad; k++) {
            bad |= check(fmu.do_step(c, k * step, step, fmi2True), "fmi2DoStep");
            bad |= check(fmu.get_real(c, &out, 1, &y), "fmi2GetReal");
            if ((k + 1) * step >= 5.0 && fabs(y) > late) late = fabs(y);
        }
        fmu.terminate(c);
        fmu.free_instance(c);
        printf("late_max_abs=%.17g end=%.17g failed=%d\n", late, y, bad);
        free(fmu.xml);
        return 0;
    }
    if (strcmp(mode, "step") == 0 && argc >= 4) {
        fmu_open(&fmu, argv[2]);
        fmi2Component c = started(&fmu, "instance", 0);
        int n = atoi(argv[3]);
        for (int k = 0; k < n; k++) printf("fmi2DoStep returned %d\n", (int)fmu.do_step(c, k * 1e-3, 1e-3, fmi2True));
        printf("fmi2Reset returned %d\n", (int)fmu.reset(c));
        check(fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
        check(fmu.enter(c), "fmi2EnterInitializationMode");
        check(fmu.exit_init(c), "fmi2ExitInitializationMode");
        printf("fmi2DoStep after reset returned %d\n", (int)fmu.do_step(c, 0.0, 1e-3, fmi2True));
        fmu.free_instance(c);
        printf("freed\n");
        free(fmu.xml);
        return 0;
    }
    if ((strcmp(mode, "cycles") == 0 || strcmp(mode, "reload") == 0) && argc >= 4) {
        int n = atoi(argv[3]), reload = strcmp(mode, "reload") == 0, failures = 0;
        for (int k = 0; k < n; k++) {
            if (reload || k == 0) fmu_open(&fmu, argv[2]);
            fmi2Component c = started(&fmu, "instance", 0);
            failures += fmu.do_step(c, 0.0, 1e-3, fmi2True) > fmi2Warning;
            fmu.free_instance(c);
            if (reload) fmu_close(&fmu);
        }
        printf("%s: %d of %d, %d failed steps\n", mode, n, n, failures);
        free(fmu.xml);
        return 0;
    }
    if (strcmp(mode, "calls") == 0 && argc >= 4) {
        fmu_open(&fmu, argv[2]);
        fmi2Component c = started(&fmu, "instance", 0);
        static const char* OUTPUTS[4] = {"theta_w", "omega_w", "theta_b", "omega_b"};
        fmi2ValueReference out[4], in = vr_of(&fmu, "u");
        for (int i = 0; i < 4; i++) out[i] = vr_of(&fmu, OUTPUTS[i]);
        int n = atoi(argv[3]);
        double x[4], u = 0.0, t0;
        t0 = now();
        for (int k = 0; k < n; k++) fmu.get_real(c, out, 4, x);
        printf("getReal4_us=%.4f\n", (now() - t0) / n * 1e6);
        t0 = now();
        for (int k = 0; k < n; k++) fmu.set_real(c, &in, 1, &u);
        printf("setReal1_us=%.4f\n", (now() - t0) / n * 1e6);
        t0 = now();
        for (int k = 0; k < n; k++) fmu.do_step(c, k * 1e-3, 1e-3, fmi2True);
        printf("doStep_us=%.4f\n", (now() - t0) / n * 1e6);
        fmu.free_instance(c);
        free(fmu.xml);
        return 0;
    }
    if (strcmp(mode, "short-threads") == 0 && argc >= 4) return short_threads(argv[2], atoi(argv[3]));
    if (strcmp(mode, "states") == 0 && argc >= 5) return state_table(argv[2], argv[3], argv[4]);
    fprintf(stderr, "unknown command or missing arguments: %s\n", mode);
    return 1;
}
