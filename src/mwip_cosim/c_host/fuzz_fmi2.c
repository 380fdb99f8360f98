/*
 * fuzz_fmi2.c - a libFuzzer harness for the FMU runtime (src/mwip_cosim/runtime): each input is a
 * sequence of FMI 2.0 co-simulation calls with their arguments, run against one unpacked FMU.
 *
 * Built by mwip_cosim.build.compile_fuzzer with the runtime's sources in the same executable
 * (-fsanitize=fuzzer,address,undefined), so that coverage and the sanitizers reach the runtime; the
 * runtime then finds no interpreter in the process (there is no Python here) and starts the
 * libpython its FMU recorded, once, as in any C host. Run as
 *
 *   MWIP_FUZZ_FMU=/abs/unpacked/MwipPlant fuzz_fmi2 [libFuzzer flags] CORPUS_DIR... 
 *
 * The calls are those a host may make and those it should not: out of order, NULL where the
 * standard allows it (and a NULL instance), NaN, +-inf, negative, tiny and huge times and steps,
 * known and unknown value references of every type, invalid UTF-8 strings, FMU states taken, set
 * (also on the other instance), freed, serialized into buffers too small, corrupted, truncated and
 * deserialized, fmi2Reset, fmi2Terminate, fmi2FreeInstance and fmi2Instantiate again (with every
 * accepted spelling of the resource URI and some that are refused), calls from a thread the runtime
 * has not seen. A refused call (fmi2Error) is expected; a crash, a sanitizer report, a status
 * outside fmi2Status or a hang is a finding. Nothing outlives an input: its states, buffers and
 * instances are freed at its end, so LeakSanitizer (libFuzzer's -detect_leaks) sees a leak of the
 * runtime as one. PYTHONMALLOC=malloc is set before the interpreter starts: Python's objects are
 * then blocks LeakSanitizer can trace (pymalloc's arenas are invisible to it), so the
 * never-finalized interpreter is reachable memory, not a leak, and an object the runtime leaks is.
 *
 * The encoding (what tests/fuzz_seeds.py writes; its opcodes are read from `enum Op` below): a
 * byte opcode (modulo OP_COUNT), then its arguments; a read past the end gives zeros, and the
 * input ends at the first opcode past its end. See the readers (`real`, `vr_of`, ...) for the
 * arguments' encodings.
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE /* realpath, setenv with -std=c99 (the runtime is compiled with it too) */
#endif
#include <float.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "model_description.h"

/* -- the FMU: its directory, GUID and variables (from modelDescription.xml) --------------------- */

enum Kind { K_REAL, K_INTEGER, K_BOOLEAN, K_STRING, K_KINDS };

typedef struct {
    char name[128];
    fmi2ValueReference vr;
    int kind;
} Variable;

#define MAX_VARIABLES 512
static Variable variables[MAX_VARIABLES];
static size_t n_variables;
static size_t by_kind[K_KINDS][MAX_VARIABLES]; /* indices into variables, per kind */
static size_t n_by_kind[K_KINDS];
static char guid[128];
static char fmu_dir[4096];
static char resource_uris[8][4300]; /* the spellings of the resource location (see instantiate) */


static void fail_setup(const char* format, const char* what) {
    fprintf(stderr, "fuzz_fmi2: ");
    fprintf(stderr, format, what);
    fprintf(stderr, "\n");
    exit(1);
}

static void read_model_description(void) {
    char path[4200], value[64];
    snprintf(path, sizeof path, "%s/modelDescription.xml", fmu_dir);
    char* xml = read_text(path);
    if (!xml) fail_setup("cannot read %s", path);
    const char* root = strstr(xml, "<fmiModelDescription");
    if (!root || !attribute(root, "guid", guid, sizeof guid)) fail_setup("%s: no guid", path);
    static const char* const TYPES[K_KINDS] = {"<Real", "<Integer", "<Boolean", "<String"};
    for (const char* p = strstr(xml, "<ScalarVariable"); p && n_variables < MAX_VARIABLES;
         p = strstr(p + 1, "<ScalarVariable")) {
        Variable* v = &variables[n_variables];
        const char* type = strchr(p, '>');
        if (!type || !attribute(p, "name", v->name, sizeof v->name) ||
            !attribute(p, "valueReference", value, sizeof value))
            continue;
        type = strchr(type, '<');
        v->vr = (fmi2ValueReference)strtoul(value, NULL, 10);
        v->kind = -1;
        for (int k = 0; type && k < K_KINDS; k++)
            if (strncmp(type, TYPES[k], strlen(TYPES[k])) == 0) v->kind = k;
        if (v->kind < 0) continue; /* an Enumeration: not served by this FMU's functions */
        by_kind[v->kind][n_by_kind[v->kind]++] = n_variables++;
    }
    free(xml);
    if (!n_variables) fail_setup("%s: no variables", path);
}

/* -- reading the input ------------------------------------------------------------------------ */

typedef struct {
    const uint8_t* data;
    size_t size, at;
} Input;

static int more(const Input* in) { return in->at < in->size; }

static uint8_t u8(Input* in) { return more(in) ? in->data[in->at++] : 0; }

static uint16_t u16(Input* in) {
    uint16_t lo = u8(in);
    return (uint16_t)(lo | (uint16_t)(u8(in) << 8));
}

static uint32_t u32(Input* in) {
    uint32_t v = 0;
    for (int i = 0; i < 4; i++) v |= (uint32_t)u8(in) << (8 * i);
    return v;
}

/* A Real: a selector byte; 0-15 the special values below, 255 any 8 bytes (every NaN, denormals),
 * else (s - 16) ms (the plausible times and steps). */
static double real(Input* in) {
    static const double SPECIAL[16] = {0.0,     -0.0,     1e-3,    -1e-3, 1.0,    -1.0,   NAN,  INFINITY,
                                       -INFINITY, DBL_MAX, -DBL_MAX, DBL_MIN, 5e-324, 1e9,    0.5,  1e-12};
    uint8_t s = u8(in);
    if (s < 16) return SPECIAL[s];
    if (s == 255) {
        uint64_t bits = 0;
        for (int i = 0; i < 8; i++) bits |= (uint64_t)u8(in) << (8 * i);
        double d;
        memcpy(&d, &bits, sizeof d);
        return d;
    }
    return (s - 16) * 1e-3;
}

static fmi2Integer integer(Input* in) {
    static const fmi2Integer SPECIAL[4] = {0, INT_MAX, INT_MIN, -1};
    uint8_t s = u8(in);
    return s < 4 ? SPECIAL[s] : (fmi2Integer)(int32_t)u32(in);
}

/* fmi2True, fmi2False, or another int (the standard's Boolean is an int). */
static fmi2Boolean boolean(Input* in) {
    uint8_t s = u8(in);
    return s < 2 ? (fmi2Boolean)s : (fmi2Boolean)(int8_t)s;
}

/* A string into `buf`: NULL (selector 0), or up to 31 bytes from the input, any bytes but NUL. */
static const char* string(Input* in, char* buf, size_t size) {
    uint8_t n = u8(in);
    if (n == 0) return NULL;
    size_t len = (size_t)(n - 1) % 32 < size - 1 ? (size_t)(n - 1) % 32 : size - 1;
    for (size_t i = 0; i < len; i++) {
        uint8_t c = u8(in);
        buf[i] = (char)(c ? c : 'x');
    }
    buf[len] = '\0';
    return buf;
}

/* A value reference for a call on `kind`: below 0x80 a variable of that kind, then one of any kind,
 * then (0xc0-0xfd) any 32 bits (unknown references), 0xfe a variable by name (a string; unknown
 * names give 0xffffffff), 0xff the largest reference. */
static fmi2ValueReference vr_of(Input* in, int kind) {
    uint8_t s = u8(in);
    if (s < 0x80 && n_by_kind[kind]) return variables[by_kind[kind][s % n_by_kind[kind]]].vr;
    if (s < 0xc0) return variables[s % n_variables].vr;
    if (s < 0xfe) return u32(in);
    if (s == 0xff) return 0xffffffffu;
    char name[64];
    const char* wanted = string(in, name, sizeof name);
    for (size_t i = 0; wanted && i < n_variables; i++)
        if (strcmp(variables[i].name, wanted) == 0) return variables[i].vr;
    return 0xffffffffu;
}

/* -- the host's side: instances, FMU states, serialized bytes ---------------------------------- */

#define SLOTS 2
#define STATES 4
#define MAX_REFS 8
#define MAX_OPS 256
#define MAX_STEPS 64
/* An input issues no call after this many seconds. One call may compute for long and still end: a
 * plant step of up to 1e6 RK4 substeps (its guard, MAX_SUBSTEPS) takes about 7 s in the interpreted
 * core. So an input ends within this plus one call, and only a call that never returns outlasts
 * libFuzzer's -timeout (60 s in tests/test_sanitizers.py): a hang, not a slow input. */
#define MAX_INPUT_SECONDS 5.0

typedef struct {
    fmi2Component c;
    fmi2FMUstate states[STATES]; /* taken from this instance */
    double t;                    /* the time of its next step, as a host keeps it */
} Slot;

static Slot slots[SLOTS];
static fmi2Byte* blob; /* serialized state bytes, corrupted at will */
static size_t blob_size;
static int verbose;

/* The host's logger formats the message (printf-style, as most hosts do): a runtime message with
 * an unescaped '%' would read arguments that are not there. */
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    char text[2048];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    if (verbose) fprintf(stderr, "[%s %d %s] %s\n", name ? name : "(null)", (int)status, category ? category : "", text);
}

static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};
static const fmi2CallbackFunctions NO_LOGGER = {NULL, calloc, free, NULL, NULL};

/* Every status must be one of fmi2Status: anything else is a finding. MWIP_FUZZ_VERBOSE=1 traces
 * the calls (to read what an input does: run the fuzzer on that one file). */
static fmi2Status checked(fmi2Status status, const char* call) {
    if (verbose) fprintf(stderr, "%s -> %d\n", call, (int)status);
    if ((int)status < fmi2OK || (int)status > fmi2Pending) {
        fprintf(stderr, "fuzz_fmi2: %s returned %d, not an fmi2Status\n", call, (int)status);
        abort();
    }
    return status;
}
#define CALL(call, ...) checked(call(__VA_ARGS__), #call)

static void free_states(Slot* s) {
    for (int i = 0; i < STATES; i++) {
        if (!s->states[i]) continue;
        CALL(fmi2FreeFMUstate, s->c, &s->states[i]);
        s->states[i] = NULL; /* the runtime sets it; a host would not rely on it */
    }
}

static void free_slot(Slot* s) {
    if (!s->c) return;
    free_states(s);
    fmi2FreeInstance(s->c);
    if (verbose) fprintf(stderr, "fmi2FreeInstance\n");
    s->c = NULL;
}

static Slot* slot(Input* in) { return &slots[u8(in) % SLOTS]; }

/* fmi2Instantiate; an occupied slot is freed first (its states with it), as a host would. */
static void instantiate(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in), b = u8(in);
    static const char* const NAMES[4] = {"fuzz", NULL, "", "fuzz b %s%d"};
    const char* name = NAMES[a & 3];
    fmi2Type type = (a & 4) && (b & 8) ? fmi2ModelExchange : fmi2CoSimulation;
    const char* const GUIDS[4] = {guid, NULL, "{00000000-0000-0000-0000-000000000000}", guid};
    const char* id = GUIDS[(a >> 3) & 3];
    const char* uri = resource_uris[(a >> 5) & 7];
    if (((a >> 5) & 7) == 7) uri = NULL;
    const fmi2CallbackFunctions* functions = (b & 3) == 1 ? NULL : (b & 3) == 2 ? &NO_LOGGER : &CALLBACKS;
    free_slot(s);
    s->c = fmi2Instantiate(name, type, id, uri, functions, (b >> 2) & 1, (b >> 4) & 1);
    s->t = 0.0;
    if (verbose) fprintf(stderr, "fmi2Instantiate -> %s\n", s->c ? "an instance" : "NULL");
}

static void setup_experiment(Input* in) {
    Slot* s = slot(in);
    fmi2Boolean tolerance_defined = boolean(in);
    double tolerance = real(in), start = real(in);
    fmi2Boolean stop_defined = boolean(in);
    double stop = real(in);
    if (CALL(fmi2SetupExperiment, s->c, tolerance_defined, tolerance, start, stop_defined, stop) <= fmi2Warning)
        s->t = start;
}

/* fmi2DoStep from the host's time (mode 0) or any time; then that many more of the same step. */
static void do_steps(Input* in, int many) {
    Slot* s = slot(in);
    uint8_t mode = u8(in);
    double t = mode == 0 ? s->t : real(in), h = real(in);
    fmi2Boolean no_set_prior = boolean(in);
    int n = many ? 1 + u8(in) % MAX_STEPS : 1;
    for (int k = 0; k < n; k++) {
        fmi2Status status = CALL(fmi2DoStep, s->c, t, h, no_set_prior);
        if (status > fmi2Warning) break;
        t += h;
        if (mode == 0) s->t = t;
    }
}

static void get_values(Input* in, int kind) {
    Slot* s = slot(in);
    uint8_t flags = u8(in); /* bits 0-3: how many (up to MAX_REFS), 4: NULL references, 5: NULL values */
    size_t n = (size_t)(flags & 0x0f) % (MAX_REFS + 1);
    fmi2ValueReference refs[MAX_REFS];
    for (size_t i = 0; i < n; i++) refs[i] = vr_of(in, kind);
    /* NULL arrays: the standard allows them with nvr = 0 only; here also with nvr > 0 (refused). */
    const fmi2ValueReference* vr = (flags & 0x10) ? NULL : refs;
    int null_values = (flags & 0x20) != 0;
    fmi2Status status;
    if (kind == K_REAL) {
        fmi2Real v[MAX_REFS];
        status = CALL(fmi2GetReal, s->c, vr, n, null_values ? NULL : v);
    } else if (kind == K_INTEGER) {
        fmi2Integer v[MAX_REFS];
        status = CALL(fmi2GetInteger, s->c, vr, n, null_values ? NULL : v);
    } else if (kind == K_BOOLEAN) {
        fmi2Boolean v[MAX_REFS];
        status = CALL(fmi2GetBoolean, s->c, vr, n, null_values ? NULL : v);
    } else {
        fmi2String v[MAX_REFS];
        status = CALL(fmi2GetString, s->c, vr, n, null_values ? NULL : v);
        /* Valid until the next call on the instance: each must be readable now. */
        volatile size_t total = 0;
        for (size_t i = 0; status <= fmi2Warning && !null_values && vr && i < n; i++) total += strlen(v[i]);
        (void)total;
    }
}

static void set_values(Input* in, int kind) {
    Slot* s = slot(in);
    uint8_t flags = u8(in); /* as in get_values */
    size_t n = (size_t)(flags & 0x0f) % (MAX_REFS + 1);
    fmi2ValueReference refs[MAX_REFS];
    fmi2Real reals[MAX_REFS];
    fmi2Integer ints[MAX_REFS];
    fmi2Boolean bools[MAX_REFS];
    fmi2String strings[MAX_REFS];
    char text[MAX_REFS][32];
    for (size_t i = 0; i < n; i++) {
        refs[i] = vr_of(in, kind);
        if (kind == K_REAL) reals[i] = real(in);
        else if (kind == K_INTEGER) ints[i] = integer(in);
        else if (kind == K_BOOLEAN) bools[i] = boolean(in);
        else strings[i] = string(in, text[i], sizeof text[i]);
    }
    const fmi2ValueReference* vr = (flags & 0x10) ? NULL : refs;
    int null_values = (flags & 0x20) != 0;
    if (kind == K_REAL) CALL(fmi2SetReal, s->c, vr, n, null_values ? NULL : reals);
    else if (kind == K_INTEGER) CALL(fmi2SetInteger, s->c, vr, n, null_values ? NULL : ints);
    else if (kind == K_BOOLEAN) CALL(fmi2SetBoolean, s->c, vr, n, null_values ? NULL : bools);
    else CALL(fmi2SetString, s->c, vr, n, null_values ? NULL : strings);
}

/* fmi2GetFMUstate into a state slot: a new state (the old one freed first), an update of the one
 * there (*FMUstate not NULL, as the standard allows), or a NULL FMUstate pointer. */
static void get_state(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-1: the state slot, then modulo 3: new, update, NULL pointer */
    fmi2FMUstate* state = &s->states[a % STATES];
    if ((a >> 2) % 3 == 0 && *state) {
        CALL(fmi2FreeFMUstate, s->c, state);
        *state = NULL;
    }
    if ((a >> 2) % 3 == 2) CALL(fmi2GetFMUstate, s->c, NULL);
    else CALL(fmi2GetFMUstate, s->c, state);
}

/* fmi2SetFMUstate with a state of this instance or of the other one (or NULL, an empty slot). */
static void set_state(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-1: the state slot, 2: of which instance */
    fmi2FMUstate state = slots[(a >> 2) % SLOTS].states[a % STATES];
    CALL(fmi2SetFMUstate, s->c, state);
}

static void free_state(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-1: the state slot, 7: a NULL pointer */
    if (a & 0x80) {
        CALL(fmi2FreeFMUstate, s->c, NULL);
        return;
    }
    fmi2FMUstate* state = &s->states[a % STATES];
    if (!s->c && *state) return; /* never: states go with their instance */
    CALL(fmi2FreeFMUstate, s->c, state);
}

/* The size, then the bytes into `blob`: a buffer of the size asked, or smaller, or NULL. */
static void serialize(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-1: the state slot, 5: NULL buffer, 6: too small, 7: NULL size */
    fmi2FMUstate state = s->states[a % STATES];
    size_t size = 0;
    if (a & 0x80) {
        CALL(fmi2SerializedFMUstateSize, s->c, state, NULL);
        return;
    }
    if (CALL(fmi2SerializedFMUstateSize, s->c, state, &size) > fmi2Warning) size = u8(in);
    size_t given = (a & 0x40) ? size - (size ? 1 + u8(in) % size : 0) : size;
    free(blob);
    blob = malloc(given ? given : 1);
    blob_size = given;
    if (!blob) abort();
    memset(blob, 0, given ? given : 1);
    CALL(fmi2SerializeFMUstate, s->c, state, (a & 0x20) ? NULL : blob, given);
}

/* Corrupt the serialized bytes: flip bits, truncate, append input bytes. */
static void corrupt(Input* in) {
    uint8_t a = u8(in); /* bits 0-2: bit flips, 3: truncate, 4: append */
    for (int k = 0; k < a % 8 && blob_size; k++) {
        size_t at = u16(in) % blob_size;
        blob[at] = (fmi2Byte)(blob[at] ^ (fmi2Byte)u8(in));
    }
    if (a & 0x08) blob_size = blob_size ? u16(in) % (blob_size + 1) : 0;
    if (a & 0x10) {
        size_t extra = u8(in) % 64;
        fmi2Byte* grown = realloc(blob, blob_size + extra + 1);
        if (!grown) abort();
        blob = grown;
        for (size_t i = 0; i < extra; i++) blob[blob_size++] = (fmi2Byte)u8(in);
    }
}

/* fmi2DeSerializeFMUstate from the blob, from input bytes, or NULL with size 0 or not. */
static void deserialize(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-1: the state slot, 2-3: the source, 6: NULL bytes */
    fmi2FMUstate* state = &s->states[a % STATES];
    if (*state) {
        CALL(fmi2FreeFMUstate, s->c, state);
        *state = NULL;
    }
    int source = (a >> 2) & 3;
    if (source == 0) {
        /* The exact allocation: a read past the end is a heap-buffer-overflow. */
        fmi2Byte* bytes = malloc(blob_size ? blob_size : 1);
        if (!bytes) abort();
        if (blob_size) memcpy(bytes, blob, blob_size);
        CALL(fmi2DeSerializeFMUstate, s->c, bytes, blob_size, state);
        free(bytes);
    } else if (source == 1) {
        size_t n = u8(in);
        fmi2Byte* bytes = malloc(n ? n : 1);
        if (!bytes) abort();
        for (size_t i = 0; i < n; i++) bytes[i] = (fmi2Byte)u8(in);
        CALL(fmi2DeSerializeFMUstate, s->c, bytes, n, state);
        free(bytes);
    } else if (source == 2) {
        CALL(fmi2DeSerializeFMUstate, s->c, NULL, 0, state);
    } else {
        CALL(fmi2DeSerializeFMUstate, s->c, (a & 0x40) ? NULL : blob, (a & 0x40) ? 1 : blob_size, NULL);
    }
    if (!s->c && *state) {
        /* A state without an instance cannot be freed by the standard's means: a finding. */
        fprintf(stderr, "fuzz_fmi2: fmi2DeSerializeFMUstate gave a state to a NULL instance\n");
        abort();
    }
}

static void get_status(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-2: the kind (5-7: none of fmi2StatusKind), 3-6: the function, 7: NULL value */
    int k = a & 7;
    fmi2StatusKind kind = (fmi2StatusKind)(k < 5 ? k : 40 + k);
    int null_value = (a & 0x80) != 0;
    fmi2Status st;
    fmi2Real r;
    fmi2Integer i;
    fmi2Boolean b;
    fmi2String str;
    switch (((a >> 3) & 0x0f) % 5) {
        case 0: CALL(fmi2GetStatus, s->c, kind, null_value ? NULL : &st); break;
        case 1: CALL(fmi2GetRealStatus, s->c, kind, null_value ? NULL : &r); break;
        case 2: CALL(fmi2GetIntegerStatus, s->c, kind, null_value ? NULL : &i); break;
        case 3: CALL(fmi2GetBooleanStatus, s->c, kind, null_value ? NULL : &b); break;
        default: CALL(fmi2GetStringStatus, s->c, kind, null_value ? NULL : &str); break;
    }
}

static void debug_logging(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-2: how many categories (up to 4), 3: logging on, 7: NULL categories */
    static const char* const KNOWN[5] = {"logAll", "logStatusError", "logStatusWarning", NULL, "nonsense"};
    fmi2String categories[4];
    char text[4][32];
    size_t n = (size_t)(a & 7) % 5;
    for (size_t i = 0; i < n && !(a & 0x80); i++) {
        uint8_t c = u8(in);
        categories[i] = c < 5 ? KNOWN[c] : string(in, text[i], sizeof text[i]);
    }
    CALL(fmi2SetDebugLogging, s->c, (a >> 3) & 1, n, (a & 0x80) ? NULL : categories);
}

/* The functions this FMU does not provide: refused whatever the arguments. */
static void unprovided(Input* in) {
    Slot* s = slot(in);
    uint8_t a = u8(in); /* bits 0-1: how many references (up to 2), 2-3: the function */
    fmi2ValueReference refs[2] = {vr_of(in, K_REAL), vr_of(in, K_REAL)};
    fmi2Real values[2] = {real(in), real(in)}, out[2];
    fmi2Integer order[2] = {1, integer(in)};
    size_t n = (size_t)(a & 3) % 3;
    switch ((a >> 2) & 3) {
        case 0: CALL(fmi2GetDirectionalDerivative, s->c, refs, n, refs, n, values, out); break;
        case 1: CALL(fmi2SetRealInputDerivatives, s->c, refs, n, order, values); break;
        case 2: CALL(fmi2GetRealOutputDerivatives, s->c, refs, n, order, out); break;
        default: CALL(fmi2CancelStep, s->c); break;
    }
    if (strcmp(fmi2GetTypesPlatform(), fmi2TypesPlatform) != 0 || strcmp(fmi2GetVersion(), fmi2Version) != 0) abort();
}

/* One fmi2GetReal (or fmi2DoStep) from a new OS thread: one that Python has never seen. */
typedef struct {
    Slot* s;
    int step;
    fmi2ValueReference vr;
    double h;
} ThreadCall;

static void* thread_call(void* arg) {
    ThreadCall* call = arg;
    fmi2Real value;
    if (call->step) CALL(fmi2DoStep, call->s->c, call->s->t, call->h, fmi2True);
    else CALL(fmi2GetReal, call->s->c, &call->vr, 1, &value);
    return NULL;
}

static void from_a_thread(Input* in) {
    ThreadCall call = {slot(in), 0, 0, 0.0};
    call.step = u8(in) & 1;
    call.vr = vr_of(in, K_REAL);
    call.h = real(in);
    pthread_t thread;
    if (pthread_create(&thread, NULL, thread_call, &call) != 0) return;
    pthread_join(thread, NULL);
}

/* The opcodes, in this order (tests/fuzz_seeds.py reads this enum). */
enum Op {
    OP_INSTANTIATE,
    OP_FREE_INSTANCE,
    OP_SETUP_EXPERIMENT,
    OP_ENTER_INITIALIZATION_MODE,
    OP_EXIT_INITIALIZATION_MODE,
    OP_DO_STEP,
    OP_DO_STEPS,
    OP_TERMINATE,
    OP_RESET,
    OP_GET_REAL,
    OP_GET_INTEGER,
    OP_GET_BOOLEAN,
    OP_GET_STRING,
    OP_SET_REAL,
    OP_SET_INTEGER,
    OP_SET_BOOLEAN,
    OP_SET_STRING,
    OP_GET_FMU_STATE,
    OP_SET_FMU_STATE,
    OP_FREE_FMU_STATE,
    OP_SERIALIZE_FMU_STATE,
    OP_CORRUPT_BYTES,
    OP_DESERIALIZE_FMU_STATE,
    OP_GET_STATUS,
    OP_SET_DEBUG_LOGGING,
    OP_UNPROVIDED,
    OP_FROM_A_THREAD,
    OP_COUNT
};

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void run(Input* in) {
    double start = now();
    for (int ops = 0; ops < MAX_OPS && more(in) && now() - start < MAX_INPUT_SECONDS; ops++) {
        switch (u8(in) % OP_COUNT) {
            case OP_INSTANTIATE: instantiate(in); break;
            case OP_FREE_INSTANCE: free_slot(slot(in)); break;
            case OP_SETUP_EXPERIMENT: setup_experiment(in); break;
            case OP_ENTER_INITIALIZATION_MODE: CALL(fmi2EnterInitializationMode, slot(in)->c); break;
            case OP_EXIT_INITIALIZATION_MODE: CALL(fmi2ExitInitializationMode, slot(in)->c); break;
            case OP_DO_STEP: do_steps(in, 0); break;
            case OP_DO_STEPS: do_steps(in, 1); break;
            case OP_TERMINATE: CALL(fmi2Terminate, slot(in)->c); break;
            case OP_RESET: {
                Slot* s = slot(in);
                if (CALL(fmi2Reset, s->c) <= fmi2Warning) s->t = 0.0;
                break;
            }
            case OP_GET_REAL: get_values(in, K_REAL); break;
            case OP_GET_INTEGER: get_values(in, K_INTEGER); break;
            case OP_GET_BOOLEAN: get_values(in, K_BOOLEAN); break;
            case OP_GET_STRING: get_values(in, K_STRING); break;
            case OP_SET_REAL: set_values(in, K_REAL); break;
            case OP_SET_INTEGER: set_values(in, K_INTEGER); break;
            case OP_SET_BOOLEAN: set_values(in, K_BOOLEAN); break;
            case OP_SET_STRING: set_values(in, K_STRING); break;
            case OP_GET_FMU_STATE: get_state(in); break;
            case OP_SET_FMU_STATE: set_state(in); break;
            case OP_FREE_FMU_STATE: free_state(in); break;
            case OP_SERIALIZE_FMU_STATE: serialize(in); break;
            case OP_CORRUPT_BYTES: corrupt(in); break;
            case OP_DESERIALIZE_FMU_STATE: deserialize(in); break;
            case OP_GET_STATUS: get_status(in); break;
            case OP_SET_DEBUG_LOGGING: debug_logging(in); break;
            case OP_UNPROVIDED: unprovided(in); break;
            case OP_FROM_A_THREAD: from_a_thread(in); break;
            default: break;
        }
    }
}

/* -- libFuzzer's entry points ----------------------------------------------------------------- */

int LLVMFuzzerInitialize(int* argc, char*** argv) {
    (void)argc, (void)argv;
    const char* dir = getenv("MWIP_FUZZ_FMU");
    verbose = getenv("MWIP_FUZZ_VERBOSE") && getenv("MWIP_FUZZ_VERBOSE")[0] == '1';
    if (!dir || !dir[0]) fail_setup("%s", "set MWIP_FUZZ_FMU to the directory of an unpacked FMU");
    if (!realpath(dir, fmu_dir)) fail_setup("no directory %s", dir);
    read_model_description();
    /* Every spelling of the resource location that the runtime accepts (fmi2_python.c,
     * resource_path), one it must refuse (no such directory), and NULL (index 7). */
    char encoded[4200];
    size_t j = 0;
    for (const char* p = fmu_dir; *p && j + 4 < sizeof encoded; p++) {
        if (*p == '/') j += (size_t)snprintf(encoded + j, sizeof encoded - j, "%%2F");
        else encoded[j++] = *p;
    }
    encoded[j] = '\0';
    snprintf(resource_uris[0], sizeof resource_uris[0], "file://%s/resources", fmu_dir);
    snprintf(resource_uris[1], sizeof resource_uris[1], "file://localhost%s/resources", fmu_dir);
    snprintf(resource_uris[2], sizeof resource_uris[2], "file:%s/resources", fmu_dir);
    snprintf(resource_uris[3], sizeof resource_uris[3], "%s/resources", fmu_dir);
    snprintf(resource_uris[4], sizeof resource_uris[4], "file://%s/resources///", fmu_dir);
    snprintf(resource_uris[5], sizeof resource_uris[5], "file://%s%%2Fresource%%73", encoded);
    snprintf(resource_uris[6], sizeof resource_uris[6], "file://%s/no-such-resources", fmu_dir);
    resource_uris[7][0] = '\0';
    /* Before the interpreter starts (the first fmi2Instantiate): see the head of this file. */
    setenv("PYTHONMALLOC", "malloc", 0);
    /* The interpreter starts here, not in the first input: a start that fails is a setup error,
     * with the runtime's message. */
    int quiet = !verbose;
    verbose = 1;
    fmi2Component c = fmi2Instantiate("warm-up", fmi2CoSimulation, guid, resource_uris[0], &CALLBACKS, fmi2False,
                                      fmi2False);
    if (!c) fail_setup("fmi2Instantiate failed for %s (MWIP_FUZZ_VERBOSE=1 shows why)", fmu_dir);
    fmi2FreeInstance(c);
    verbose = !quiet;
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    Input in = {data, size, 0};
    run(&in);
    for (int i = 0; i < SLOTS; i++) free_slot(&slots[i]);
    free(blob);
    blob = NULL;
    blob_size = 0;
    return 0;
}
