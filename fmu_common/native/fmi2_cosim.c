/* fmi2_cosim.c: the FMI 2.0 co-simulation API, implemented once for every native pipe-cosim FMU.
 *
 * The model file (fmu_model.h) gives the variable table and the numerics; this file gives the FMI functions,
 * the state machine and the messages of GuardedSlave (fmu_common/slave.py) with the same wording, so a
 * native FMU and the Python FMU of the same name answer a bad call alike. It never sees the physics.
 *
 * Rules (FMI 2.0.x section 4.2.4 and GuardedSlave): every function returns fmi2Error for a NULL instance
 * (nothing else can be done without the instance's logger) and for a component that is not one of ours;
 * fmi2Error, never fmi2Fatal, for every refused call, with a log message (status fmi2Error, category
 * logStatusError) naming the call, the variable, the value and the accepted range. Errors are always
 * logged; fmi2SetDebugLogging switches on the other categories. Memory comes from calloc/free (the model
 * description declares canNotUseMemoryManagementFunctions = true: the importer's allocateMemory is not used).
 *
 * One file on purpose (about 800 lines): it is the whole FMI 2.0 co-simulation API and nothing else, as the
 * Reference-FMUs' fmi2Functions.c/cosimulation.c pair.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_model.h"

#define STATE_MAGIC "pipe-cosim FMU state v1\n" /* as fmu_common/state.py MAGIC; the payload here is binary */
#define STATE_FORMAT "native-1"
#define INSTANCE_TAG 0x70636f73696d3031ULL /* "pcosim01": our instances */
#define STATE_TAG 0x70637374617465ULL      /* our FMU states */
#define TIME_TOLERANCE 1e-9

static const char* const MODE_NAMES[] = {"instantiated", "initialization", "stepping", "terminated"};
/* the categories pythonfmu declares, so both kinds of FMU have the same LogCategories */
static const char* const CATEGORIES[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                                         "logAll"};
#define LOG_ALL 4
#define N_CATEGORIES (sizeof CATEGORIES / sizeof CATEGORIES[0])

/* What an FMU state holds besides the core (the same for a live instance). */
typedef struct {
    fmu_mode mode;
    double start_time, time;
    int stop_defined; /* stopTime of fmi2SetupExperiment: no step may end past it (FMI 2.0.4 section 2.1.6) */
    double stop_time;
    int failed;
    char failed_message[FMU_MSG];
} Status;

typedef struct {
    uint64_t tag;
    Status st;
    double* values;
    unsigned char* core;
} State;

typedef struct {
    uint64_t tag;
    char* name;
    fmi2CallbackFunctions cb;
    int logging_on;
    int category_on[N_CATEGORIES];
    Status st;
    double* values;
    unsigned char* core;
    int outputs_valid; /* values[] outputs are those of the current inputs and core */
} Instance;

/* -- messages --------------------------------------------------------------------------------------- */
/* Python's repr of a float (shortest round-trip digits; exponent form below 1e-4 and from 1e16). */
void fmu_repr(double x, char* out, size_t size)
{
    if (isnan(x)) {
        snprintf(out, size, "nan");
        return;
    }
    if (isinf(x)) {
        snprintf(out, size, x < 0 ? "-inf" : "inf");
        return;
    }
    char buf[40];
    int p;
    for (p = 1; p <= 17; p++) {
        snprintf(buf, sizeof buf, "%.*e", p - 1, x);
        if (strtod(buf, NULL) == x) break;
    }
    /* buf: [-]d[.ddd]e[+-]XX */
    const char* s = buf;
    int neg = *s == '-';
    if (neg) s++;
    char digits[20];
    int nd = 0;
    for (; *s && *s != 'e'; s++)
        if (*s >= '0' && *s <= '9') digits[nd++] = *s;
    while (nd > 1 && digits[nd - 1] == '0') nd--;
    digits[nd] = '\0';
    int e = atoi(s + 1);
    char res[64];
    size_t k = 0;
    if (neg) res[k++] = '-';
    if (e < -4 || e >= 16) {
        res[k++] = digits[0];
        if (nd > 1) {
            res[k++] = '.';
            for (int i = 1; i < nd; i++) res[k++] = digits[i];
        }
        k += (size_t)snprintf(res + k, sizeof res - k, "e%c%02d", e < 0 ? '-' : '+', e < 0 ? -e : e);
    } else if (e >= 0) {
        for (int i = 0; i <= e; i++) res[k++] = i < nd ? digits[i] : '0';
        res[k++] = '.';
        if (nd > e + 1)
            for (int i = e + 1; i < nd; i++) res[k++] = digits[i];
        else
            res[k++] = '0';
    } else {
        res[k++] = '0';
        res[k++] = '.';
        for (int i = 0; i < -e - 1; i++) res[k++] = '0';
        for (int i = 0; i < nd; i++) res[k++] = digits[i];
    }
    res[k] = '\0';
    snprintf(out, size, "%s", res);
}

static void log_message(Instance* c, fmi2Status status, const char* category, const char* message)
{
    if (c->cb.logger == NULL) return;
    int on = status >= fmi2Error;
    for (size_t i = 0; !on && i < N_CATEGORIES; i++)
        on = c->logging_on && c->category_on[i] && (strcmp(category, CATEGORIES[i]) == 0 || i == LOG_ALL);
    if (!on) return;
    /* the message is the format (importers whose logger does not format, such as FMPy's Python callbacks,
     * show it as is): '%' escaped, as the status shim of the Python FMUs does */
    char escaped[6 * FMU_MSG];
    size_t n = 0;
    for (const char* p = message; *p && n + 2 < sizeof escaped; p++) {
        escaped[n++] = *p;
        if (*p == '%') escaped[n++] = '%';
    }
    escaped[n] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name, status, category, escaped);
}

static fmi2Status error(Instance* c, const char* format, ...)
{
    char msg[3 * FMU_MSG];
    va_list ap;
    va_start(ap, format);
    vsnprintf(msg, sizeof msg, format, ap);
    va_end(ap);
    log_message(c, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

static void debug(Instance* c, const char* format, ...)
{
    if (!c->logging_on) return;
    char msg[3 * FMU_MSG];
    va_list ap;
    va_start(ap, format);
    vsnprintf(msg, sizeof msg, format, ap);
    va_end(ap);
    log_message(c, fmi2OK, "logAll", msg);
}

/* GuardedSlave._fail: the instance stops stepping until fmi2Reset or fmi2SetFMUstate */
static fmi2Status fail(Instance* c, const char* call, const char* why)
{
    c->st.failed = 1;
    snprintf(c->st.failed_message, sizeof c->st.failed_message, "%s: %s", call, why);
    return error(c, "%s", c->st.failed_message);
}

/* -- instances -------------------------------------------------------------------------------------- */
static Instance* instance(fmi2Component c)
{
    Instance* inst = (Instance*)c;
    return inst != NULL && inst->tag == INSTANCE_TAG ? inst : NULL;
}

#define INSTANCE                     \
    Instance* c = instance(comp);    \
    if (c == NULL) return fmi2Error; \
    (void)c;

static void reset_values(Instance* c)
{
    const fmu_model* m = &FMU_MODEL;
    for (size_t i = 0; i < m->n_variables; i++)
        c->values[i] = m->variables[i].causality == FMU_OUTPUT ? NAN : m->variables[i].start;
    memset(c->core, 0, m->core_size ? m->core_size : 1);
    memset(&c->st, 0, sizeof c->st);
    c->st.mode = FMU_INSTANTIATED;
    c->outputs_valid = 0;
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    const fmu_model* m = &FMU_MODEL;
    Instance* c = calloc(1, sizeof(Instance));
    if (c == NULL) return NULL;
    c->tag = INSTANCE_TAG;
    if (functions != NULL) c->cb = *functions;
    const char* name = instanceName ? instanceName : "";
    c->name = malloc(strlen(name) + 1);
    c->values = calloc(m->n_variables ? m->n_variables : 1, sizeof(double));
    c->core = calloc(1, m->core_size ? m->core_size : 1);
    c->logging_on = loggingOn == fmi2True;
    for (size_t i = 0; i < N_CATEGORIES; i++) c->category_on[i] = 1;
    int ok = c->name != NULL && c->values != NULL && c->core != NULL;
    if (ok) strcpy(c->name, name);
    if (ok && fmuType != fmi2CoSimulation) {
        error(c, "fmi2Instantiate: fmuType = %d is not accepted; accepted: fmi2CoSimulation (%d), this FMU "
                 "supports co-simulation only", (int)fmuType, (int)fmi2CoSimulation);
        ok = 0;
    }
    if (ok && (fmuGUID == NULL || strcmp(fmuGUID, m->guid) != 0)) {
        error(c, "fmi2Instantiate: fmuGUID = '%s' is not accepted; accepted: %s (the GUID in this FMU's "
                 "modelDescription.xml)", fmuGUID ? fmuGUID : "(null)", m->guid);
        ok = 0;
    }
    if (!ok) {
        free(c->name);
        free(c->values);
        free(c->core);
        c->tag = 0;
        free(c);
        return NULL;
    }
    reset_values(c);
    debug(c, "fmi2Instantiate: native FMU %s (guid %s), %zu variables", m->name, m->guid, m->n_variables);
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Instance* c = instance(comp);
    if (c == NULL) return;
    c->tag = 0;
    free(c->name);
    free(c->values);
    free(c->core);
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    INSTANCE
    if (nCategories > 0 && categories == NULL)
        return error(c, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu", nCategories);
    int on[N_CATEGORIES];
    for (size_t i = 0; i < N_CATEGORIES; i++) on[i] = nCategories == 0;
    for (size_t k = 0; k < nCategories; k++) {
        size_t i = 0;
        while (i < N_CATEGORIES && (categories[k] == NULL || strcmp(categories[k], CATEGORIES[i]) != 0)) i++;
        if (i == N_CATEGORIES)
            return error(c, "fmi2SetDebugLogging: category '%s' is not accepted; accepted: logStatusWarning, "
                            "logStatusDiscard, logStatusError, logStatusFatal, logAll", categories[k] ? categories[k] : "(null)");
        on[i] = 1;
    }
    c->logging_on = loggingOn == fmi2True;
    memcpy(c->category_on, on, sizeof on);
    return fmi2OK;
}

/* -- life cycle ------------------------------------------------------------------------------------- */
static int refused_in_mode(Instance* c, const char* call, const char* accepted, fmu_mode mode)
{
    if (c->st.mode == mode) return 0;
    error(c, "%s: refused in mode '%s'; accepted: %s", call, MODE_NAMES[c->st.mode], accepted);
    return 1;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    INSTANCE
    (void)toleranceDefined, (void)tolerance;
    if (refused_in_mode(c, "fmi2SetupExperiment", "after fmi2Instantiate or fmi2Reset, before "
                        "fmi2EnterInitializationMode", FMU_INSTANTIATED))
        return fmi2Error;
    if (!isfinite(startTime)) {
        char why[FMU_MSG], r[40];
        fmu_repr(startTime, r, sizeof r);
        snprintf(why, sizeof why, "startTime = %s is not accepted; accepted: a finite time in s", r);
        return fail(c, "fmi2SetupExperiment", why);
    }
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        char why[FMU_MSG], r1[40], r0[40];
        fmu_repr(stopTime, r1, sizeof r1);
        fmu_repr(startTime, r0, sizeof r0);
        snprintf(why, sizeof why, "stopTime = %s s is not accepted; accepted: a finite time >= startTime = %s s", r1, r0);
        return fail(c, "fmi2SetupExperiment", why);
    }
    c->st.start_time = c->st.time = startTime;
    c->st.stop_defined = stopTimeDefined != fmi2False;
    c->st.stop_time = stopTime;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    INSTANCE
    if (refused_in_mode(c, "fmi2EnterInitializationMode", "once, after fmi2Instantiate or fmi2Reset",
                        FMU_INSTANTIATED))
        return fmi2Error;
    c->st.mode = FMU_INITIALIZATION;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    INSTANCE
    if (refused_in_mode(c, "fmi2ExitInitializationMode", "after fmi2EnterInitializationMode", FMU_INITIALIZATION))
        return fmi2Error;
    char msg[FMU_MSG] = "";
    memset(c->core, 0, FMU_MODEL.core_size ? FMU_MODEL.core_size : 1);
    c->outputs_valid = 0;
    if (FMU_MODEL.initialize(c->core, c->values, c->st.start_time, msg) != 0)
        return fail(c, "fmi2ExitInitializationMode", msg);
    c->st.time = c->st.start_time;
    c->st.mode = FMU_STEPPING;
    c->st.failed = 0;
    c->st.failed_message[0] = '\0';
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    INSTANCE
    c->st.mode = FMU_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    INSTANCE
    reset_values(c); /* as a fresh fmi2Instantiate (pythonfmu re-creates the slave) */
    return fmi2OK;
}

/* -- values ----------------------------------------------------------------------------------------- */
static const char* const CAUSALITY_NAMES[] = {"parameter", "input", "output", "local"};

static int access_type(fmu_type t) { return t == FMU_ENUMERATION ? FMU_INTEGER : (int)t; }

/* the variable of vr if it has the access type, else NULL after logging the message */
static const fmu_variable* lookup(Instance* c, const char* call, const char* type, int access,
                                  fmi2ValueReference vr)
{
    if (vr < FMU_MODEL.n_variables && access_type(FMU_MODEL.variables[vr].type) == access)
        return &FMU_MODEL.variables[vr];
    error(c, "%s: no %s variable has valueReference %u", call, type, (unsigned)vr);
    return NULL;
}

static fmi2Status refresh_outputs(Instance* c, const char* call)
{
    if (c->outputs_valid) return fmi2OK;
    char msg[FMU_MSG] = "";
    if (FMU_MODEL.outputs(c->core, c->values, c->st.mode, c->st.time, msg) != 0) {
        for (size_t i = 0; i < FMU_MODEL.n_variables; i++)
            if (FMU_MODEL.variables[i].causality == FMU_OUTPUT) c->values[i] = NAN;
        return error(c, "%s: %s", call, msg);
    }
    c->outputs_valid = 1;
    return fmi2OK;
}

/* read values[vr] of the access type into out(i, value); NaN/0 for a bad reference */
#define GET_BODY(TYPE, ACCESS, CONVERT, FALLBACK)                                               \
    INSTANCE                                                                                    \
    if (nvr > 0 && (vr == NULL || value == NULL))                                               \
        return error(c, "fmi2Get" TYPE ": vr or value is NULL with nvr = %zu", nvr);            \
    fmi2Status status = fmi2OK;                                                                 \
    for (size_t i = 0; i < nvr; i++) {                                                          \
        const fmu_variable* v = lookup(c, "fmi2Get" TYPE, TYPE, ACCESS, vr[i]);                 \
        if (v == NULL) {                                                                        \
            value[i] = FALLBACK;                                                                \
            status = fmi2Error;                                                                 \
            continue;                                                                           \
        }                                                                                       \
        if (v->causality == FMU_OUTPUT && refresh_outputs(c, "fmi2Get" TYPE) != fmi2OK) {       \
            value[i] = FALLBACK;                                                                \
            status = fmi2Error;                                                                 \
            continue;                                                                           \
        }                                                                                       \
        double x = c->values[vr[i]];                                                            \
        value[i] = CONVERT;                                                                     \
    }                                                                                           \
    return status;

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    GET_BODY("Real", FMU_REAL, x, NAN)
}
fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    GET_BODY("Integer", FMU_INTEGER, (fmi2Integer)x, 0)
}
fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    GET_BODY("Boolean", FMU_BOOLEAN, x != 0.0 ? fmi2True : fmi2False, fmi2False)
}
fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    INSTANCE
    if (nvr > 0 && (vr == NULL || value == NULL))
        return error(c, "fmi2GetString: vr or value is NULL with nvr = %zu", nvr);
    fmi2Status status = fmi2OK;
    for (size_t i = 0; i < nvr; i++) {
        const fmu_variable* v = lookup(c, "fmi2GetString", "String", FMU_STRING, vr[i]);
        value[i] = v ? v->start_string : "";
        if (v == NULL) status = fmi2Error;
    }
    return status;
}

/* GuardedSlave._not_settable; NULL when the variable may be set now */
static int not_settable(Instance* c, const char* call, const fmu_variable* v)
{
    if ((v->causality != FMU_INPUT && v->causality != FMU_PARAMETER) || v->variability == FMU_CONSTANT) {
        error(c, "%s: variable '%s' has causality '%s' and cannot be set", call, v->name,
              CAUSALITY_NAMES[v->causality]);
        return 1;
    }
    if (c->st.mode == FMU_TERMINATED) {
        error(c, "%s: variable '%s' cannot be set after fmi2Terminate", call, v->name);
        return 1;
    }
    if (v->variability == FMU_FIXED && c->st.mode == FMU_STEPPING) {
        error(c, "%s: parameter '%s' is fixed (variability 'fixed'); it can only be set before "
                 "fmi2ExitInitializationMode (tunable parameters can be changed between steps)", call, v->name);
        return 1;
    }
    return 0;
}

static const char* kind_of(const fmu_variable* v)
{
    return v->causality == FMU_INPUT ? "input" : v->causality == FMU_PARAMETER ? "parameter" : "variable";
}

/* the model's check (as a Python slave's check_value, it comes first: e.g. v_a against v_max), then Port.check;
 * 0 when x is accepted */
static int rejected(Instance* c, const char* call, const fmu_variable* v, fmi2ValueReference vr, double x)
{
    char accepted[FMU_MSG] = "";
    int bad = FMU_MODEL.check != NULL && FMU_MODEL.check(c->values, vr, x, accepted) != 0;
    if (!bad) {
        if (v->type == FMU_REAL) {
            bad = !isfinite(x) || (v->has_low && (x < v->low || (v->low_open && x == v->low))) ||
                  (v->has_high && (x > v->high || (v->high_open && x == v->high)));
        } else if (v->type == FMU_ENUMERATION) {
            bad = x < 1 || x > v->n_items;
        } else if (v->type == FMU_INTEGER) {
            bad = (v->has_low && x < v->low) || (v->has_high && x > v->high);
        }
        bad = bad || (v->only_start && x != v->start);
        if (bad) snprintf(accepted, sizeof accepted, "%s", v->accepted);
    }
    if (!bad) return 0;
    char shown[40]; /* the value as the Python FMU quotes it (formatted only for a message: repr is slow) */
    if (v->type == FMU_REAL)
        fmu_repr(x, shown, sizeof shown);
    else if (v->type == FMU_BOOLEAN)
        snprintf(shown, sizeof shown, "%s", x != 0.0 ? "True" : "False");
    else
        snprintf(shown, sizeof shown, "%d", (int)x);
    const char* unit = v->type == FMU_REAL && v->unit && *v->unit ? v->unit : NULL;
    error(c, "%s: %s '%s' = %s%s%s is not accepted; accepted: %s", call, kind_of(v), v->name, shown,
          unit ? " " : "", unit ? unit : "", accepted);
    return 1;
}

static fmi2Status set_one(Instance* c, const char* call, const char* type, int access, fmi2ValueReference vr,
                          double x)
{
    const fmu_variable* v = lookup(c, call, type, access, vr);
    if (v == NULL || not_settable(c, call, v) || rejected(c, call, v, vr, x)) return fmi2Error;
    double old = c->values[vr];
    c->values[vr] = x;
    c->outputs_valid = 0;
    char msg[FMU_MSG] = "";
    if (FMU_MODEL.changed != NULL && FMU_MODEL.changed(c->core, c->values, c->st.mode, vr, old, msg) != 0) {
        c->values[vr] = old;
        return error(c, "%s: %s", call, msg);
    }
    return fmi2OK;
}

#define SET_PROLOGUE(TYPE)                                                                     \
    INSTANCE                                                                                   \
    if (nvr > 0 && (vr == NULL || value == NULL))                                              \
        return error(c, "fmi2Set" TYPE ": vr or value is NULL with nvr = %zu", nvr);           \
    fmi2Status status = fmi2OK;

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    SET_PROLOGUE("Real")
    for (size_t i = 0; i < nvr; i++)
        if (set_one(c, "fmi2SetReal", "Real", FMU_REAL, vr[i], value[i]) != fmi2OK) status = fmi2Error;
    return status;
}
fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    SET_PROLOGUE("Integer")
    for (size_t i = 0; i < nvr; i++)
        if (set_one(c, "fmi2SetInteger", "Integer", FMU_INTEGER, vr[i], (double)value[i]) != fmi2OK)
            status = fmi2Error;
    return status;
}
fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    SET_PROLOGUE("Boolean")
    for (size_t i = 0; i < nvr; i++) {
        if (set_one(c, "fmi2SetBoolean", "Boolean", FMU_BOOLEAN, vr[i], value[i] ? 1.0 : 0.0) != fmi2OK)
            status = fmi2Error;
    }
    return status;
}
fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    SET_PROLOGUE("String")
    for (size_t i = 0; i < nvr; i++) {
        const fmu_variable* v = lookup(c, "fmi2SetString", "String", FMU_STRING, vr[i]);
        if (v == NULL || not_settable(c, "fmi2SetString", v)) {
            status = fmi2Error;
            continue;
        }
        status = error(c, "fmi2SetString: variable '%s' cannot be set (no String parameters)", v->name);
    }
    return status;
}

/* -- stepping --------------------------------------------------------------------------------------- */
/* "fmi2DoStep(t = 0.001 s, h = 0.001 s)" as messages name the call (formatted only for a message) */
static void step_call(char* call, size_t size, double t, double h)
{
    char rt[40], rh[40];
    fmu_repr(t, rt, sizeof rt);
    fmu_repr(h, rh, sizeof rh);
    snprintf(call, size, "fmi2DoStep(t = %s s, h = %s s)", rt, rh);
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    INSTANCE
    (void)noSetFMUStatePriorToCurrentPoint;
    char call[128], why[2 * FMU_MSG], r[40], now[40];
    double time = c->st.time;
    if (c->st.failed) {
        snprintf(why, sizeof why, "refused, the FMU stopped after an error (%s); call fmi2Reset or restore a "
                 "saved state with fmi2SetFMUstate", c->st.failed_message);
    } else if (c->st.mode != FMU_STEPPING) {
        snprintf(why, sizeof why, "refused in mode '%s'; accepted: after fmi2ExitInitializationMode",
                 MODE_NAMES[c->st.mode]);
    } else if (!(isfinite(h) && h > 0)) {
        fmu_repr(h, r, sizeof r);
        snprintf(why, sizeof why, "communicationStepSize = %s s is not accepted; accepted: a finite number > 0 s", r);
    } else if (!(isfinite(t) && fabs(t - time) <= TIME_TOLERANCE * fmax(1.0, fmax(fabs(t), fabs(time))))) {
        fmu_repr(t, r, sizeof r);
        fmu_repr(time, now, sizeof now);
        snprintf(why, sizeof why, "currentCommunicationPoint = %s s is not accepted; accepted: the FMU's time %s s "
                 "(the end of the previous step or of a restored state)", r, now);
    } else if (c->st.stop_defined && t + h > c->st.stop_time + TIME_TOLERANCE * fmax(1.0, fabs(c->st.stop_time))) {
        fmu_repr(t + h, r, sizeof r);
        fmu_repr(c->st.stop_time, now, sizeof now);
        snprintf(why, sizeof why, "the step would end at %s s, past stopTime = %s s of fmi2SetupExperiment; accepted: "
                 "steps that end at or before stopTime", r, now);
    } else {
        char msg[FMU_MSG] = "";
        c->outputs_valid = 0;
        int rc = FMU_MODEL.step(c->core, c->values, t, h, msg);
        if (rc != 0) {
            step_call(call, sizeof call, t, h);
            return rc == FMU_REFUSED ? error(c, "%s: %s", call, msg) : fail(c, call, msg);
        }
        c->st.time = t + h;
        return fmi2OK;
    }
    step_call(call, sizeof call, t, h);
    return error(c, "%s: %s", call, why);
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    INSTANCE
    return error(c, "fmi2CancelStep is not supported (canRunAsynchronuously=false)");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status* value)
{
    INSTANCE
    (void)s, (void)value;
    return error(c, "fmi2GetStatus is not supported (the FMU never returns fmi2Pending)");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real* value)
{
    INSTANCE
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = c->st.time;
        return fmi2OK;
    }
    return error(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is supported");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer* value)
{
    INSTANCE
    (void)s, (void)value;
    return error(c, "fmi2GetIntegerStatus is not supported");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean* value)
{
    INSTANCE
    if (s == fmi2Terminated && value != NULL) { /* the FMU never asks to stop the simulation */
        *value = fmi2False;
        return fmi2OK;
    }
    return error(c, "fmi2GetBooleanStatus: only fmi2Terminated is supported");
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String* value)
{
    INSTANCE
    (void)s, (void)value;
    return error(c, "fmi2GetStringStatus is not supported");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    INSTANCE
    (void)vr, (void)nvr, (void)order, (void)value;
    return error(c, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    INSTANCE
    (void)vr, (void)nvr, (void)order, (void)value;
    return error(c, "fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder=0)");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    INSTANCE
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return error(c, "fmi2GetDirectionalDerivative is not supported (providesDirectionalDerivative=false)");
}

/* -- FMU state -------------------------------------------------------------------------------------- */
static State* state_of(fmi2FMUstate s)
{
    State* st = (State*)s;
    return st != NULL && st->tag == STATE_TAG ? st : NULL;
}

static void free_state(State* s)
{
    if (s == NULL) return;
    s->tag = 0;
    free(s->values);
    free(s->core);
    free(s);
}

static State* new_state(void)
{
    State* s = calloc(1, sizeof(State));
    if (s == NULL) return NULL;
    s->values = calloc(FMU_MODEL.n_variables ? FMU_MODEL.n_variables : 1, sizeof(double));
    s->core = calloc(1, FMU_MODEL.core_size ? FMU_MODEL.core_size : 1);
    if (s->values == NULL || s->core == NULL) {
        free_state(s);
        return NULL;
    }
    s->tag = STATE_TAG;
    return s;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate* FMUstate)
{
    INSTANCE
    if (FMUstate == NULL) return error(c, "fmi2GetFMUstate: FMUstate pointer is NULL");
    State* s = *FMUstate ? state_of(*FMUstate) : new_state(); /* an existing state is overwritten */
    if (s == NULL)
        return error(c, *FMUstate ? "fmi2GetFMUstate: *FMUstate is not a state of this FMU; accepted: NULL or a "
                                    "state from fmi2GetFMUstate" : "fmi2GetFMUstate: out of memory");
    s->st = c->st;
    memcpy(s->values, c->values, FMU_MODEL.n_variables * sizeof(double));
    memcpy(s->core, c->core, FMU_MODEL.core_size);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    INSTANCE
    State* s = state_of(FMUstate);
    if (s == NULL)
        return error(c, "fmi2SetFMUstate: the state is not accepted (%s); accepted: a state from fmi2GetFMUstate "
                        "or fmi2DeSerializeFMUstate of this FMU", FMUstate ? "not a state of this FMU" : "NULL");
    c->st = s->st;
    memcpy(c->values, s->values, FMU_MODEL.n_variables * sizeof(double));
    memcpy(c->core, s->core, FMU_MODEL.core_size);
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate* FMUstate)
{
    INSTANCE
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    State* s = state_of(*FMUstate);
    if (s == NULL) return error(c, "fmi2FreeFMUstate: *FMUstate is not a state of this FMU");
    free_state(s);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Bytes: STATE_MAGIC, GUID, '\n', STATE_FORMAT, '\n', then uint64 n_variables, uint64 core_size, Status,
 * values, core (native byte order: a state is read back on the platform that wrote it). */
static size_t header_size(void) { return strlen(STATE_MAGIC) + strlen(FMU_MODEL.guid) + 1 + strlen(STATE_FORMAT) + 1; }
static size_t serialized_size(void)
{
    return header_size() + 2 * sizeof(uint64_t) + sizeof(Status) + FMU_MODEL.n_variables * sizeof(double) +
           FMU_MODEL.core_size;
}

static void write_header(unsigned char* p)
{
    size_t k = 0;
    memcpy(p + k, STATE_MAGIC, strlen(STATE_MAGIC)), k += strlen(STATE_MAGIC);
    memcpy(p + k, FMU_MODEL.guid, strlen(FMU_MODEL.guid)), k += strlen(FMU_MODEL.guid);
    p[k++] = '\n';
    memcpy(p + k, STATE_FORMAT, strlen(STATE_FORMAT)), k += strlen(STATE_FORMAT);
    p[k++] = '\n';
    uint64_t sizes[2] = {FMU_MODEL.n_variables, FMU_MODEL.core_size};
    memcpy(p + k, sizes, sizeof sizes);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t* size)
{
    INSTANCE
    if (state_of(FMUstate) == NULL || size == NULL)
        return error(c, "fmi2SerializedFMUstateSize: %s", size ? "the state is not a state of this FMU"
                                                                : "size pointer is NULL");
    *size = serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    INSTANCE
    State* s = state_of(FMUstate);
    if (s == NULL) return error(c, "fmi2SerializeFMUstate: the state is not a state of this FMU");
    if (serializedState == NULL || size < serialized_size())
        return error(c, "fmi2SerializeFMUstate: size = %zu is not accepted; accepted: at least %zu bytes "
                        "(fmi2SerializedFMUstateSize)%s", size, serialized_size(),
                     serializedState ? "" : " and a buffer, not NULL");
    unsigned char* p = (unsigned char*)serializedState;
    write_header(p);
    size_t k = header_size() + 2 * sizeof(uint64_t);
    memcpy(p + k, &s->st, sizeof(Status)), k += sizeof(Status);
    memcpy(p + k, s->values, FMU_MODEL.n_variables * sizeof(double)), k += FMU_MODEL.n_variables * sizeof(double);
    memcpy(p + k, s->core, FMU_MODEL.core_size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate* FMUstate)
{
    INSTANCE
    if (FMUstate == NULL) return error(c, "fmi2DeSerializeFMUstate: FMUstate pointer is NULL");
    size_t need = serialized_size(), head = header_size() + 2 * sizeof(uint64_t);
    unsigned char expected[512 + 2 * sizeof(uint64_t)];
    int ok = serializedState != NULL && size == need && head <= sizeof expected;
    if (ok) {
        write_header(expected);
        ok = memcmp(serializedState, expected, head) == 0;
    }
    if (!ok)
        return error(c, "fmi2DeSerializeFMUstate: the %zu bytes are not a state serialized by this FMU (accepted: "
                        "the %zu bytes from fmi2SerializeFMUstate of an FMU with guid %s)", size, need, FMU_MODEL.guid);
    Status st;
    memcpy(&st, serializedState + head, sizeof st);
    if ((unsigned)st.mode > FMU_TERMINATED)
        return error(c, "fmi2DeSerializeFMUstate: the bytes hold an unknown mode %d", (int)st.mode);
    st.failed_message[FMU_MSG - 1] = '\0';
    State* s = *FMUstate ? state_of(*FMUstate) : new_state();
    if (s == NULL)
        return error(c, *FMUstate ? "fmi2DeSerializeFMUstate: *FMUstate is not a state of this FMU; accepted: NULL"
                                  : "fmi2DeSerializeFMUstate: out of memory");
    size_t k = head + sizeof(Status);
    s->st = st;
    memcpy(s->values, serializedState + k, FMU_MODEL.n_variables * sizeof(double));
    k += FMU_MODEL.n_variables * sizeof(double);
    memcpy(s->core, serializedState + k, FMU_MODEL.core_size);
    *FMUstate = s;
    return fmi2OK;
}
