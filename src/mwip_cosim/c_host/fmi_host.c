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
 *
 * Every FMI status above Warning is printed as "status NAME = N"; the exit code is 0 when the
 * command ran to its end (the statuses are for the caller to judge), 1 on a usage or load error.
 */
#define _GNU_SOURCE /* pthread_barrier_t */
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2FunctionTypes.h"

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

static char* read_file(const char* path) {
    FILE* f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char* text = malloc((size_t)n + 1);
    if (text && fread(text, 1, (size_t)n, f) != (size_t)n) {
        free(text);
        text = NULL;
    }
    if (text) text[n] = '\0';
    fclose(f);
    return text;
}

/* The value of attribute `name` in the text from `from` on (to the end of that element). */
static int attribute(const char* from, const char* name, char* out, size_t size) {
    char key[128];
    snprintf(key, sizeof key, " %s=\"", name);
    const char* end = strchr(from, '>');
    const char* p = strstr(from, key);
    if (!p || (end && p > end)) return 0;
    p += strlen(key);
    const char* q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= size) return 0;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 1;
}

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
    if (!fmu->xml) fmu->xml = read_file(path);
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
    snprintf(fmu->resources, sizeof fmu->resources, "file://%s/resources", dir);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, fmu->identifier);
    fmu->handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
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

int main(int argc, char** argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc < 3) {
        fprintf(stderr, "usage: fmi_host loop|threads|race|run|init|step|cycles|reload|calls ... (see fmi_host.c)\n");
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
        struct sigaction action;
        sigaction(SIGINT, NULL, &action);
        printf("sigint_action=%s\n", action.sa_handler == SIG_DFL ? "default" : "changed");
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
        return 0;
    }
    if (strcmp(mode, "calls") == 0 && argc >= 4) {
        fmu_open(&fmu, argv[2]);
        fmi2Component c = started(&fmu, "instance", 0);
        static const char* OUT[4] = {"theta_w", "omega_w", "theta_b", "omega_b"};
        fmi2ValueReference out[4], in = vr_of(&fmu, "u");
        for (int i = 0; i < 4; i++) out[i] = vr_of(&fmu, OUT[i]);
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
        return 0;
    }
    fprintf(stderr, "unknown command or missing arguments: %s\n", mode);
    return 1;
}
