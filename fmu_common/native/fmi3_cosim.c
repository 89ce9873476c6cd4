/* fmi3_cosim.c: the FMI 3.0 co-simulation API, implemented once for every native pipe-cosim FMU.
 *
 * The FMI 3.0 sibling of fmi2_cosim.c over the same model interface (fmu_model.h): the model files are
 * compiled unchanged into either layer. The variables the model sees are its FMI 2.0 table (values[] in
 * value-reference order); fmi3_config.h (generated, see fmi3_variables.h) groups the runs q1[1] .. q1[n]
 * into the FMI 3.0 array variables q1 (one value reference, <Dimension> in the model description) and adds
 * the layer's own variables: the independent variable `time` and, where the model has none, the structural
 * parameter `n_modes` that the arrays' dimensions reference.
 *
 * State machine (FMI 3.0 section 4, co-simulation without event mode): Instantiated -> (ConfigurationMode ->
 * Instantiated) -> InitializationMode -> StepMode -> Terminated; fmi3Reset back to Instantiated with every
 * value at its start. The structural parameter n_modes may be set in Instantiated and ConfigurationMode, to
 * its built value only (the number of modes is compiled in: it sizes the model data), so the model
 * description declares it variability="fixed" with min = max = that value.
 *
 * Rules as in fmi2_cosim.c (GuardedSlave's wording, the call named fmi3...): every refused call returns
 * fmi3Error with a message (category logStatusError) naming the call, the variable (an array element as
 * 'v_a[1]'), the value and the accepted range; a rejected value leaves the old one in place (for an array:
 * the elements before it are set, as values are set in order); after a failed step or initialisation
 * further steps are refused until fmi3Reset or fmi3SetFMUState; FMU states are deep copies, serialised with
 * a header (magic, instantiation token, sizes) checked on deserialisation; a NULL or foreign instance never
 * crashes. What FMI 3.0 has and these FMUs do not (Model Exchange, Scheduled Execution, event mode, clocks,
 * Float32/Int8/.../Binary variables, derivatives) returns fmi3Error with the reason.
 *
 * fmu_repr is this file's copy of fmi2_cosim.c's (a binary links one layer, never both).
 *
 * One cohesive thing, the FMI 3.0 API (every function of fmi3Functions.h, since importers such as FMPy load them
 * all), hence over 500 lines.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_model.h"
#include "fmi3_variables.h"
#include "fmi3_config.h" /* F3_VARIABLES, F3_N_VARIABLES, F3_INDEX, F3_MAX_VR, F3_MAX_COUNT (generated) */

#define STATE_MAGIC "pipe-cosim FMU state v1\n" /* as fmi2_cosim.c; the format line tells the layers apart */
#define STATE_FORMAT "native-fmi3-1"
#define INSTANCE_TAG 0x70636f73696d3033ULL /* "pcosim03" */
#define STATE_TAG 0x7063737461746533ULL
#define TIME_TOLERANCE 1e-9

typedef enum { M_INSTANTIATED, M_CONFIGURATION, M_INITIALIZATION, M_STEP, M_TERMINATED } Mode;
static const char* const MODE_NAMES[] = {"Instantiated", "ConfigurationMode", "InitializationMode", "StepMode",
                                         "Terminated"};
static const fmu_mode MODEL_MODE[] = {FMU_INSTANTIATED, FMU_INSTANTIATED, FMU_INITIALIZATION, FMU_STEPPING,
                                      FMU_TERMINATED};
static const char* const CATEGORIES[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                                         "logAll"};
#define LOG_ALL 4
#define N_CATEGORIES (sizeof CATEGORIES / sizeof CATEGORIES[0])

typedef struct {
    Mode mode;
    double start_time, time;
    int stop_defined; /* stopTime of fmi3EnterInitializationMode: no step may end past it (as fmi2_cosim.c) */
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
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    int logging_on;
    int category_on[N_CATEGORIES];
    Status st;
    double* values;
    unsigned char* core;
    int outputs_valid;
} Instance;

/* -- messages --------------------------------------------------------------------------------------- */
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

static void log_message(Instance* c, fmi3Status status, const char* category, const char* message)
{
    if (c->logger == NULL) return;
    int on = status >= fmi3Error;
    for (size_t i = 0; !on && i < N_CATEGORIES; i++)
        on = c->logging_on && c->category_on[i] && (strcmp(category, CATEGORIES[i]) == 0 || i == LOG_ALL);
    if (on) c->logger(c->env, status, category, message); /* FMI 3.0: the message is text, not a format */
}

static fmi3Status error(Instance* c, const char* format, ...)
{
    char msg[3 * FMU_MSG];
    va_list ap;
    va_start(ap, format);
    vsnprintf(msg, sizeof msg, format, ap);
    va_end(ap);
    log_message(c, fmi3Error, "logStatusError", msg);
    return fmi3Error;
}

static void debug(Instance* c, const char* format, ...)
{
    if (!c->logging_on) return;
    char msg[3 * FMU_MSG];
    va_list ap;
    va_start(ap, format);
    vsnprintf(msg, sizeof msg, format, ap);
    va_end(ap);
    log_message(c, fmi3OK, "logAll", msg);
}

static fmi3Status fail(Instance* c, const char* call, const char* why)
{
    c->st.failed = 1;
    snprintf(c->st.failed_message, sizeof c->st.failed_message, "%s: %s", call, why);
    return error(c, "%s", c->st.failed_message);
}

/* -- instances -------------------------------------------------------------------------------------- */
static Instance* instance(fmi3Instance i)
{
    Instance* inst = (Instance*)i;
    return inst != NULL && inst->tag == INSTANCE_TAG ? inst : NULL;
}

#define INSTANCE                         \
    Instance* c = instance(instance_);   \
    if (c == NULL) return fmi3Error;     \
    (void)c;

static void reset_values(Instance* c)
{
    const fmu_model* m = &FMU_MODEL;
    for (size_t i = 0; i < m->n_variables; i++)
        c->values[i] = m->variables[i].causality == FMU_OUTPUT ? NAN : m->variables[i].start;
    memset(c->core, 0, m->core_size ? m->core_size : 1);
    memset(&c->st, 0, sizeof c->st);
    c->st.mode = M_INSTANTIATED;
    c->outputs_valid = 0;
}

const char* fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)resourcePath, (void)visible, (void)earlyReturnAllowed, (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    const fmu_model* m = &FMU_MODEL;
    Instance* c = calloc(1, sizeof(Instance));
    if (c == NULL) return NULL;
    c->tag = INSTANCE_TAG;
    c->env = instanceEnvironment;
    c->logger = logMessage;
    const char* name = instanceName ? instanceName : "";
    c->name = malloc(strlen(name) + 1);
    c->values = calloc(m->n_variables ? m->n_variables : 1, sizeof(double));
    c->core = calloc(1, m->core_size ? m->core_size : 1);
    c->logging_on = loggingOn != fmi3False;
    for (size_t i = 0; i < N_CATEGORIES; i++) c->category_on[i] = 1;
    int ok = c->name != NULL && c->values != NULL && c->core != NULL;
    if (ok) strcpy(c->name, name);
    if (ok && (instantiationToken == NULL || strcmp(instantiationToken, m->guid) != 0)) {
        error(c, "fmi3InstantiateCoSimulation: instantiationToken = '%s' is not accepted; accepted: %s (the "
                 "instantiationToken in this FMU's modelDescription.xml)", instantiationToken ? instantiationToken
                 : "(null)", m->guid);
        ok = 0;
    }
    if (ok && eventModeUsed) {
        error(c, "fmi3InstantiateCoSimulation: eventModeUsed = true is not accepted; accepted: false (hasEventMode "
                 "= false: the FMU has no events or clocks)");
        ok = 0;
    }
    if (ok && nRequiredIntermediateVariables > 0) {
        error(c, "fmi3InstantiateCoSimulation: nRequiredIntermediateVariables = %zu is not accepted; accepted: 0 "
                 "(providesIntermediateUpdate = false)", nRequiredIntermediateVariables);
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
    debug(c, "fmi3InstantiateCoSimulation: native FMU %s (token %s), %zu FMI 3.0 variables", m->name, m->guid,
          (size_t)F3_N_VARIABLES);
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    if (logMessage != NULL)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: not supported; accepted: fmi3InstantiateCoSimulation (this FMU "
                   "supports co-simulation only)");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage != NULL)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: not supported; accepted: fmi3InstantiateCoSimulation (this "
                   "FMU supports co-simulation only)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance_)
{
    Instance* c = instance(instance_);
    if (c == NULL) return;
    c->tag = 0;
    free(c->name);
    free(c->values);
    free(c->core);
    free(c);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance_, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    INSTANCE
    if (nCategories > 0 && categories == NULL)
        return error(c, "fmi3SetDebugLogging: categories is NULL with nCategories = %zu", nCategories);
    int on[N_CATEGORIES];
    for (size_t i = 0; i < N_CATEGORIES; i++) on[i] = nCategories == 0;
    for (size_t k = 0; k < nCategories; k++) {
        size_t i = 0;
        while (i < N_CATEGORIES && (categories[k] == NULL || strcmp(categories[k], CATEGORIES[i]) != 0)) i++;
        if (i == N_CATEGORIES)
            return error(c, "fmi3SetDebugLogging: category '%s' is not accepted; accepted: logStatusWarning, "
                            "logStatusDiscard, logStatusError, logStatusFatal, logAll",
                         categories[k] ? categories[k] : "(null)");
        on[i] = 1;
    }
    c->logging_on = loggingOn != fmi3False;
    memcpy(c->category_on, on, sizeof on);
    return fmi3OK;
}

/* -- life cycle ------------------------------------------------------------------------------------- */
static int refused_in_mode(Instance* c, const char* call, const char* accepted, Mode mode)
{
    if (c->st.mode == mode) return 0;
    error(c, "%s: refused in mode '%s'; accepted: %s", call, MODE_NAMES[c->st.mode], accepted);
    return 1;
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance_)
{
    INSTANCE
    if (refused_in_mode(c, "fmi3EnterConfigurationMode", "in Instantiated (this FMU has no Reconfiguration Mode: "
                        "its structural parameter is fixed)", M_INSTANTIATED))
        return fmi3Error;
    c->st.mode = M_CONFIGURATION;
    return fmi3OK;
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance_)
{
    INSTANCE
    if (refused_in_mode(c, "fmi3ExitConfigurationMode", "in ConfigurationMode", M_CONFIGURATION)) return fmi3Error;
    c->st.mode = M_INSTANTIATED;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance_, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    INSTANCE
    (void)toleranceDefined, (void)tolerance;
    if (refused_in_mode(c, "fmi3EnterInitializationMode", "once, in Instantiated (after fmi3Instantiate* or "
                        "fmi3Reset)", M_INSTANTIATED))
        return fmi3Error;
    if (!isfinite(startTime)) {
        char why[FMU_MSG], r[40];
        fmu_repr(startTime, r, sizeof r);
        snprintf(why, sizeof why, "startTime = %s is not accepted; accepted: a finite time in s", r);
        return fail(c, "fmi3EnterInitializationMode", why);
    }
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        char why[FMU_MSG], r1[40], r0[40];
        fmu_repr(stopTime, r1, sizeof r1);
        fmu_repr(startTime, r0, sizeof r0);
        snprintf(why, sizeof why, "stopTime = %s s is not accepted; accepted: a finite time >= startTime = %s s", r1,
                 r0);
        return fail(c, "fmi3EnterInitializationMode", why);
    }
    c->st.start_time = c->st.time = startTime;
    c->st.stop_defined = stopTimeDefined != fmi3False;
    c->st.stop_time = stopTime;
    c->st.mode = M_INITIALIZATION;
    c->outputs_valid = 0;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance_)
{
    INSTANCE
    if (refused_in_mode(c, "fmi3ExitInitializationMode", "after fmi3EnterInitializationMode", M_INITIALIZATION))
        return fmi3Error;
    char msg[FMU_MSG] = "";
    memset(c->core, 0, FMU_MODEL.core_size ? FMU_MODEL.core_size : 1);
    c->outputs_valid = 0;
    if (FMU_MODEL.initialize(c->core, c->values, c->st.start_time, msg) != 0)
        return fail(c, "fmi3ExitInitializationMode", msg);
    c->st.time = c->st.start_time;
    c->st.mode = M_STEP; /* co-simulation without event mode: straight to Step Mode */
    c->st.failed = 0;
    c->st.failed_message[0] = '\0';
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance_)
{
    INSTANCE
    return error(c, "fmi3EnterEventMode: not supported (hasEventMode = false; instantiate with eventModeUsed = "
                    "false)");
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance_)
{
    INSTANCE
    return error(c, "fmi3EnterStepMode: not supported (hasEventMode = false: fmi3ExitInitializationMode enters "
                    "Step Mode)");
}

fmi3Status fmi3Terminate(fmi3Instance instance_)
{
    INSTANCE
    if (c->st.mode != M_STEP && c->st.mode != M_TERMINATED)
        return error(c, "fmi3Terminate: refused in mode '%s'; accepted: in StepMode", MODE_NAMES[c->st.mode]);
    c->st.mode = M_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance_)
{
    INSTANCE
    reset_values(c);
    return fmi3OK;
}

/* -- values ----------------------------------------------------------------------------------------- */
static const char* const TYPE_NAMES[] = {"Float64", "Int32", "Int64", "UInt64", "Boolean", "String"};
static const char* const CAUSALITY_NAMES[] = {"parameter", "input", "output", "local"};

static const f3_variable* lookup(Instance* c, const char* call, f3_type type, fmi3ValueReference vr)
{
    if (vr <= F3_MAX_VR && F3_INDEX[vr] >= 0 && F3_VARIABLES[F3_INDEX[vr]].type == type)
        return &F3_VARIABLES[F3_INDEX[vr]];
    error(c, "%s: no %s variable has valueReference %u", call, TYPE_NAMES[type], (unsigned)vr);
    return NULL;
}

static fmi3Status refresh_outputs(Instance* c, const char* call)
{
    if (c->outputs_valid) return fmi3OK;
    char msg[FMU_MSG] = "";
    if (FMU_MODEL.outputs(c->core, c->values, MODEL_MODE[c->st.mode], c->st.time, msg) != 0) {
        for (size_t i = 0; i < FMU_MODEL.n_variables; i++)
            if (FMU_MODEL.variables[i].causality == FMU_OUTPUT) c->values[i] = NAN;
        return error(c, "%s: %s", call, msg);
    }
    c->outputs_valid = 1;
    return fmi3OK;
}

/* the variables of vr[] (of one type), checked against nValues = the sum of their sizes; NULL entries on
 * error (logged). Returns fmi3OK when every reference is one of the type and the sizes add up. */
static fmi3Status resolve(Instance* c, const char* call, f3_type type, const fmi3ValueReference vr[], size_t nvr,
                          const void* values, size_t nValues, const f3_variable** out)
{
    if (nvr > 0 && (vr == NULL || values == NULL))
        return error(c, "%s: valueReferences or values is NULL with nValueReferences = %zu", call, nvr);
    size_t total = 0;
    fmi3Status status = fmi3OK;
    for (size_t i = 0; i < nvr; i++) {
        out[i] = lookup(c, call, type, vr[i]);
        if (out[i] == NULL)
            status = fmi3Error;
        else
            total += out[i]->count;
    }
    if (status == fmi3OK && total != nValues)
        return error(c, "%s: nValues = %zu is not accepted; accepted: %zu (the total number of elements of the %zu "
                        "variables)", call, nValues, total, nvr);
    return status;
}

#define MAX_REFS 4096
#define GET_BODY(NAME, TYPE, CONVERT)                                                           \
    INSTANCE                                                                                    \
    const char* call = "fmi3Get" NAME;                                                          \
    const f3_variable* vars[MAX_REFS];                                                          \
    if (nValueReferences > MAX_REFS)                                                            \
        return error(c, "%s: nValueReferences = %zu is not accepted; accepted: at most %d", call, \
                     nValueReferences, MAX_REFS);                                               \
    if (resolve(c, call, TYPE, valueReferences, nValueReferences, values, nValues, vars) != fmi3OK) \
        return fmi3Error;                                                                       \
    size_t k = 0;                                                                               \
    for (size_t i = 0; i < nValueReferences; i++) {                                             \
        const f3_variable* v = vars[i];                                                         \
        if (v->first >= 0 && FMU_MODEL.variables[v->first].causality == FMU_OUTPUT &&          \
            refresh_outputs(c, call) != fmi3OK)                                                 \
            return fmi3Error;                                                                   \
        for (size_t e = 0; e < v->count; e++, k++) {                                            \
            double x = v->first >= 0 ? c->values[v->first + e] : v->first == F3_TIME ? c->st.time \
                                                                                      : v->constant; \
            values[k] = CONVERT;                                                                \
        }                                                                                       \
    }                                                                                           \
    return fmi3OK;

fmi3Status fmi3GetFloat64(fmi3Instance instance_, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    GET_BODY("Float64", F3_FLOAT64, x)
}
fmi3Status fmi3GetInt32(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues)
{
    GET_BODY("Int32", F3_INT32, (fmi3Int32)x)
}
fmi3Status fmi3GetInt64(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int64 values[], size_t nValues)
{
    GET_BODY("Int64", F3_INT64, (fmi3Int64)x)
}
fmi3Status fmi3GetUInt64(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         fmi3UInt64 values[], size_t nValues)
{
    GET_BODY("UInt64", F3_UINT64, (fmi3UInt64)x)
}
fmi3Status fmi3GetBoolean(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Boolean values[], size_t nValues)
{
    GET_BODY("Boolean", F3_BOOLEAN, x != 0.0 ? fmi3True : fmi3False)
}

fmi3Status fmi3GetString(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         fmi3String values[], size_t nValues)
{
    INSTANCE
    const f3_variable* vars[MAX_REFS];
    if (nValueReferences > MAX_REFS)
        return error(c, "fmi3GetString: nValueReferences = %zu is not accepted; accepted: at most %d",
                     nValueReferences, MAX_REFS);
    if (resolve(c, "fmi3GetString", F3_STRING, valueReferences, nValueReferences, values, nValues, vars) != fmi3OK)
        return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) values[i] = FMU_MODEL.variables[vars[i]->first].start_string;
    return fmi3OK;
}

/* GuardedSlave._not_settable with FMI 3.0 names; 0 when the variable may be set now */
static int not_settable(Instance* c, const char* call, const fmu_variable* v)
{
    if ((v->causality != FMU_INPUT && v->causality != FMU_PARAMETER) || v->variability == FMU_CONSTANT) {
        error(c, "%s: variable '%s' has causality '%s' and cannot be set", call, v->name,
              CAUSALITY_NAMES[v->causality]);
        return 1;
    }
    if (c->st.mode == M_TERMINATED) {
        error(c, "%s: variable '%s' cannot be set after fmi3Terminate", call, v->name);
        return 1;
    }
    if (c->st.mode == M_CONFIGURATION) {
        error(c, "%s: variable '%s' cannot be set in ConfigurationMode; accepted there: the structural parameter "
                 "only (exit with fmi3ExitConfigurationMode first)", call, v->name);
        return 1;
    }
    if (v->variability == FMU_FIXED && c->st.mode == M_STEP) {
        error(c, "%s: parameter '%s' is fixed (variability 'fixed'); it can only be set before "
                 "fmi3ExitInitializationMode (tunable parameters can be changed between steps)", call, v->name);
        return 1;
    }
    return 0;
}

static const char* kind_of(const fmu_variable* v)
{
    return v->causality == FMU_INPUT ? "input" : v->causality == FMU_PARAMETER ? "parameter" : "variable";
}

/* the model's check first (e.g. v_a against v_max), then the table's range; 0 when x is accepted */
static int rejected(Instance* c, const char* call, const fmu_variable* v, size_t index, double x)
{
    char accepted[FMU_MSG] = "";
    int bad = FMU_MODEL.check != NULL && FMU_MODEL.check(c->values, index, x, accepted) != 0;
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
    char shown[40];
    if (v->type == FMU_REAL)
        fmu_repr(x, shown, sizeof shown);
    else if (v->type == FMU_BOOLEAN)
        snprintf(shown, sizeof shown, "%s", x != 0.0 ? "True" : "False");
    else
        snprintf(shown, sizeof shown, "%.0f", x);
    const char* unit = v->type == FMU_REAL && v->unit && *v->unit ? v->unit : NULL;
    error(c, "%s: %s '%s' = %s%s%s is not accepted; accepted: %s", call, kind_of(v), v->name, shown,
          unit ? " " : "", unit ? unit : "", accepted);
    return 1;
}

/* one element: values[index] = x, as fmi2_cosim.c's set_one */
static fmi3Status set_element(Instance* c, const char* call, size_t index, double x)
{
    const fmu_variable* v = &FMU_MODEL.variables[index];
    if (not_settable(c, call, v) || rejected(c, call, v, index, x)) return fmi3Error;
    double old = c->values[index];
    c->values[index] = x;
    c->outputs_valid = 0;
    char msg[FMU_MSG] = "";
    if (FMU_MODEL.changed != NULL &&
        FMU_MODEL.changed(c->core, c->values, MODEL_MODE[c->st.mode], index, old, msg) != 0) {
        c->values[index] = old;
        return error(c, "%s: %s", call, msg);
    }
    return fmi3OK;
}

/* a structural parameter: settable in Instantiated and ConfigurationMode, to its built value only */
static fmi3Status set_structural(Instance* c, const char* call, const f3_variable* v, double x)
{
    if (c->st.mode != M_INSTANTIATED && c->st.mode != M_CONFIGURATION)
        return error(c, "%s: structural parameter '%s' cannot be set in mode '%s'; accepted: in Instantiated or "
                        "ConfigurationMode", call, v->name, MODE_NAMES[c->st.mode]);
    if (x != v->constant)
        return error(c, "%s: structural parameter '%s' = %.0f is not accepted; accepted: %s", call, v->name, x,
                     v->accepted);
    return fmi3OK;
}

static fmi3Status set_variable(Instance* c, const char* call, const f3_variable* v, const double* x)
{
    if (v->structural) return set_structural(c, call, v, x[0]);
    if (v->first < 0)
        return error(c, "%s: variable '%s' has causality '%s' and cannot be set", call, v->name,
                     v->first == F3_TIME ? "independent" : "local");
    fmi3Status status = fmi3OK;
    for (size_t e = 0; e < v->count; e++)
        if (set_element(c, call, (size_t)v->first + e, x[e]) != fmi3OK) status = fmi3Error;
    return status;
}

#define SET_BODY(NAME, TYPE, CONVERT)                                                           \
    INSTANCE                                                                                    \
    const char* call = "fmi3Set" NAME;                                                          \
    const f3_variable* vars[MAX_REFS];                                                          \
    if (nValueReferences > MAX_REFS)                                                            \
        return error(c, "%s: nValueReferences = %zu is not accepted; accepted: at most %d", call, \
                     nValueReferences, MAX_REFS);                                               \
    if (resolve(c, call, TYPE, valueReferences, nValueReferences, values, nValues, vars) != fmi3OK) \
        return fmi3Error;                                                                       \
    fmi3Status status = fmi3OK;                                                                 \
    size_t k = 0;                                                                               \
    for (size_t i = 0; i < nValueReferences; i++) {                                             \
        double x[F3_MAX_COUNT];                                                              \
        for (size_t e = 0; e < vars[i]->count; e++) x[e] = CONVERT(values[k + e]);              \
        if (set_variable(c, call, vars[i], x) != fmi3OK) status = fmi3Error;                    \
        k += vars[i]->count;                                                                    \
    }                                                                                           \
    return status;

#define AS_DOUBLE(v) ((double)(v))
#define AS_BOOL(v) ((v) ? 1.0 : 0.0)

fmi3Status fmi3SetFloat64(fmi3Instance instance_, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    SET_BODY("Float64", F3_FLOAT64, AS_DOUBLE)
}
fmi3Status fmi3SetInt32(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues)
{
    SET_BODY("Int32", F3_INT32, AS_DOUBLE)
}
fmi3Status fmi3SetInt64(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int64 values[], size_t nValues)
{
    SET_BODY("Int64", F3_INT64, AS_DOUBLE)
}
fmi3Status fmi3SetUInt64(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const fmi3UInt64 values[], size_t nValues)
{
    SET_BODY("UInt64", F3_UINT64, AS_DOUBLE)
}
fmi3Status fmi3SetBoolean(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Boolean values[], size_t nValues)
{
    SET_BODY("Boolean", F3_BOOLEAN, AS_BOOL)
}

fmi3Status fmi3SetString(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const fmi3String values[], size_t nValues)
{
    INSTANCE
    const f3_variable* vars[MAX_REFS];
    if (nValueReferences > MAX_REFS)
        return error(c, "fmi3SetString: nValueReferences = %zu is not accepted; accepted: at most %d",
                     nValueReferences, MAX_REFS);
    if (resolve(c, "fmi3SetString", F3_STRING, valueReferences, nValueReferences, values, nValues, vars) != fmi3OK)
        return fmi3Error;
    fmi3Status status = fmi3OK;
    for (size_t i = 0; i < nValueReferences; i++) {
        const fmu_variable* v = &FMU_MODEL.variables[vars[i]->first];
        if (not_settable(c, "fmi3SetString", v) == 0)
            error(c, "fmi3SetString: variable '%s' cannot be set (no String parameters)", v->name);
        status = fmi3Error;
    }
    return status;
}

/* the types these FMUs have no variable of: any reference is unknown */
#define NO_VARIABLES(CALL, TYPE)                                                                  \
    INSTANCE                                                                                      \
    for (size_t i = 0; i < nValueReferences; i++)                                                 \
        return error(c, CALL ": no " TYPE " variable has valueReference %u (this FMU has none)",  \
                     valueReferences ? (unsigned)valueReferences[i] : 0u);                        \
    return fmi3OK;

#define NO_GETTER(T, CT)                                                                          \
    fmi3Status fmi3Get##T(fmi3Instance instance_, const fmi3ValueReference valueReferences[],     \
                          size_t nValueReferences, CT values[], size_t nValues)                   \
    {                                                                                             \
        (void)values, (void)nValues;                                                              \
        NO_VARIABLES("fmi3Get" #T, #T)                                                            \
    }                                                                                             \
    fmi3Status fmi3Set##T(fmi3Instance instance_, const fmi3ValueReference valueReferences[],     \
                          size_t nValueReferences, const CT values[], size_t nValues)             \
    {                                                                                             \
        (void)values, (void)nValues;                                                              \
        NO_VARIABLES("fmi3Set" #T, #T)                                                            \
    }
NO_GETTER(Float32, fmi3Float32)
NO_GETTER(Int8, fmi3Int8)
NO_GETTER(UInt8, fmi3UInt8)
NO_GETTER(Int16, fmi3Int16)
NO_GETTER(UInt16, fmi3UInt16)
NO_GETTER(UInt32, fmi3UInt32)

fmi3Status fmi3GetBinary(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    NO_VARIABLES("fmi3GetBinary", "Binary")
}
fmi3Status fmi3SetBinary(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    NO_VARIABLES("fmi3SetBinary", "Binary")
}
fmi3Status fmi3GetClock(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[])
{
    (void)values;
    NO_VARIABLES("fmi3GetClock", "Clock")
}
fmi3Status fmi3SetClock(fmi3Instance instance_, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[])
{
    (void)values;
    NO_VARIABLES("fmi3SetClock", "Clock")
}

#define UNSUPPORTED(WHAT)                                                                         \
    INSTANCE                                                                                      \
    return error(c, WHAT);

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance_, fmi3ValueReference valueReference,
                                               size_t* nDependencies)
{
    (void)valueReference, (void)nDependencies;
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies: not supported (providesPerElementDependencies = false; the "
                "model description's ModelStructure lists the dependencies)")
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance_, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    UNSUPPORTED("fmi3GetVariableDependencies: not supported (providesPerElementDependencies = false)")
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance_, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    UNSUPPORTED("fmi3GetDirectionalDerivative: not supported (providesDirectionalDerivatives = false)")
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance_, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    UNSUPPORTED("fmi3GetAdjointDerivative: not supported (providesAdjointDerivatives = false)")
}

#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter" /* the clock functions' arrays: there are no clocks */
#endif
#define NO_CLOCKS(NAME, ...)                                                                      \
    fmi3Status NAME(fmi3Instance instance_, const fmi3ValueReference valueReferences[],           \
                    size_t nValueReferences, __VA_ARGS__)                                         \
    {                                                                                             \
        NO_VARIABLES(#NAME, "Clock")                                                              \
    }
NO_CLOCKS(fmi3GetIntervalDecimal, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetIntervalFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
          fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetShiftDecimal, fmi3Float64 shifts[])
NO_CLOCKS(fmi3GetShiftFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetIntervalDecimal, const fmi3Float64 intervals[])
NO_CLOCKS(fmi3SetIntervalFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetShiftDecimal, const fmi3Float64 shifts[])
NO_CLOCKS(fmi3SetShiftFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance_)
{
    UNSUPPORTED("fmi3EvaluateDiscreteStates: not supported (providesEvaluateDiscreteStates = false)")
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance_, fmi3Boolean* discreteStatesNeedUpdate,
                                    fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged,
                                    fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined,
                                    fmi3Float64* nextEventTime)
{
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    UNSUPPORTED("fmi3UpdateDiscreteStates: not supported (hasEventMode = false)")
}

/* Model Exchange: not provided (co-simulation only) */
#define NO_ME(CALL) UNSUPPORTED(CALL ": not supported (this FMU supports co-simulation only)")
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance_) { NO_ME("fmi3EnterContinuousTimeMode") }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance_, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    NO_ME("fmi3CompletedIntegratorStep")
}
fmi3Status fmi3SetTime(fmi3Instance instance_, fmi3Float64 time)
{
    (void)time;
    NO_ME("fmi3SetTime")
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance_, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    NO_ME("fmi3SetContinuousStates")
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance_, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives, (void)nContinuousStates;
    NO_ME("fmi3GetContinuousStateDerivatives")
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance_, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators, (void)nEventIndicators;
    NO_ME("fmi3GetEventIndicators")
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance_, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    NO_ME("fmi3GetContinuousStates")
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance_, fmi3Float64 nominals[], size_t nContinuousStates)
{
    (void)nominals, (void)nContinuousStates;
    NO_ME("fmi3GetNominalsOfContinuousStates")
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance_, size_t* nEventIndicators)
{
    (void)nEventIndicators;
    NO_ME("fmi3GetNumberOfEventIndicators")
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance_, size_t* nContinuousStates)
{
    (void)nContinuousStates;
    NO_ME("fmi3GetNumberOfContinuousStates")
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance_, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition: not supported (this FMU supports co-simulation only)")
}

/* -- stepping --------------------------------------------------------------------------------------- */
static void step_call(char* call, size_t size, double t, double h)
{
    char rt[40], rh[40];
    fmu_repr(t, rt, sizeof rt);
    fmu_repr(h, rh, sizeof rh);
    snprintf(call, size, "fmi3DoStep(t = %s s, h = %s s)", rt, rh);
}

fmi3Status fmi3DoStep(fmi3Instance instance_, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* eventHandlingNeeded,
                      fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime)
{
    INSTANCE
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->st.time;
    char call[128], why[2 * FMU_MSG], r[40], now[40];
    double time = c->st.time;
    if (c->st.failed) {
        snprintf(why, sizeof why, "refused, the FMU stopped after an error (%s); call fmi3Reset or restore a "
                 "saved state with fmi3SetFMUState", c->st.failed_message);
    } else if (c->st.mode != M_STEP) {
        snprintf(why, sizeof why, "refused in mode '%s'; accepted: in StepMode (after fmi3ExitInitializationMode)",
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
        snprintf(why, sizeof why, "the step would end at %s s, past stopTime = %s s of fmi3EnterInitializationMode; "
                 "accepted: steps that end at or before stopTime", r, now);
    } else {
        char msg[FMU_MSG] = "";
        c->outputs_valid = 0;
        int rc = FMU_MODEL.step(c->core, c->values, t, h, msg);
        if (rc != 0) { /* FMU_REFUSED: nothing changed, the FMU goes on (as fmi2_cosim.c) */
            step_call(call, sizeof call, t, h);
            return rc == FMU_REFUSED ? error(c, "%s: %s", call, msg) : fail(c, call, msg);
        }
        c->st.time = t + h;
        if (lastSuccessfulTime) *lastSuccessfulTime = c->st.time;
        return fmi3OK;
    }
    step_call(call, sizeof call, t, h);
    return error(c, "%s: %s", call, why);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance_, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    UNSUPPORTED("fmi3GetOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)")
}

/* -- FMU state -------------------------------------------------------------------------------------- */
static State* state_of(fmi3FMUState s)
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

fmi3Status fmi3GetFMUState(fmi3Instance instance_, fmi3FMUState* FMUState)
{
    INSTANCE
    if (FMUState == NULL) return error(c, "fmi3GetFMUState: FMUState pointer is NULL");
    State* s = *FMUState ? state_of(*FMUState) : new_state();
    if (s == NULL)
        return error(c, *FMUState ? "fmi3GetFMUState: *FMUState is not a state of this FMU; accepted: NULL or a "
                                    "state from fmi3GetFMUState" : "fmi3GetFMUState: out of memory");
    s->st = c->st;
    memcpy(s->values, c->values, FMU_MODEL.n_variables * sizeof(double));
    memcpy(s->core, c->core, FMU_MODEL.core_size);
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance_, fmi3FMUState FMUState)
{
    INSTANCE
    State* s = state_of(FMUState);
    if (s == NULL)
        return error(c, "fmi3SetFMUState: the state is not accepted (%s); accepted: a state from fmi3GetFMUState "
                        "or fmi3DeserializeFMUState of this FMU", FMUState ? "not a state of this FMU" : "NULL");
    c->st = s->st;
    memcpy(c->values, s->values, FMU_MODEL.n_variables * sizeof(double));
    memcpy(c->core, s->core, FMU_MODEL.core_size);
    c->outputs_valid = 0;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance_, fmi3FMUState* FMUState)
{
    INSTANCE
    if (FMUState == NULL || *FMUState == NULL) return fmi3OK;
    State* s = state_of(*FMUState);
    if (s == NULL) return error(c, "fmi3FreeFMUState: *FMUState is not a state of this FMU");
    free_state(s);
    *FMUState = NULL;
    return fmi3OK;
}

/* Bytes: STATE_MAGIC, token, '\n', STATE_FORMAT, '\n', uint64 n_variables, uint64 core_size, Status, values,
 * core (native byte order: a state is read back on the platform that wrote it). */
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

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance_, fmi3FMUState FMUState, size_t* size)
{
    INSTANCE
    if (state_of(FMUState) == NULL || size == NULL)
        return error(c, "fmi3SerializedFMUStateSize: %s", size ? "the state is not a state of this FMU"
                                                                : "size pointer is NULL");
    *size = serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance_, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    INSTANCE
    State* s = state_of(FMUState);
    if (s == NULL) return error(c, "fmi3SerializeFMUState: the state is not a state of this FMU");
    if (serializedState == NULL || size < serialized_size())
        return error(c, "fmi3SerializeFMUState: size = %zu is not accepted; accepted: at least %zu bytes "
                        "(fmi3SerializedFMUStateSize)%s", size, serialized_size(),
                     serializedState ? "" : " and a buffer, not NULL");
    unsigned char* p = (unsigned char*)serializedState;
    write_header(p);
    size_t k = header_size() + 2 * sizeof(uint64_t);
    memcpy(p + k, &s->st, sizeof(Status)), k += sizeof(Status);
    memcpy(p + k, s->values, FMU_MODEL.n_variables * sizeof(double)), k += FMU_MODEL.n_variables * sizeof(double);
    memcpy(p + k, s->core, FMU_MODEL.core_size);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance_, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState* FMUState)
{
    INSTANCE
    if (FMUState == NULL) return error(c, "fmi3DeserializeFMUState: FMUState pointer is NULL");
    size_t need = serialized_size(), head = header_size() + 2 * sizeof(uint64_t);
    unsigned char expected[512 + 2 * sizeof(uint64_t)];
    int ok = serializedState != NULL && size == need && head <= sizeof expected;
    if (ok) {
        write_header(expected);
        ok = memcmp(serializedState, expected, head) == 0;
    }
    if (!ok)
        return error(c, "fmi3DeserializeFMUState: the %zu bytes are not a state serialized by this FMU (accepted: "
                        "the %zu bytes from fmi3SerializeFMUState of an FMU with instantiationToken %s)", size, need,
                     FMU_MODEL.guid);
    Status st;
    memcpy(&st, serializedState + head, sizeof st);
    if ((unsigned)st.mode > M_TERMINATED)
        return error(c, "fmi3DeserializeFMUState: the bytes hold an unknown mode %d", (int)st.mode);
    st.failed_message[FMU_MSG - 1] = '\0';
    State* s = *FMUState ? state_of(*FMUState) : new_state();
    if (s == NULL)
        return error(c, *FMUState ? "fmi3DeserializeFMUState: *FMUState is not a state of this FMU; accepted: NULL"
                                  : "fmi3DeserializeFMUState: out of memory");
    size_t k = head + sizeof(Status);
    s->st = st;
    memcpy(s->values, serializedState + k, FMU_MODEL.n_variables * sizeof(double));
    k += FMU_MODEL.n_variables * sizeof(double);
    memcpy(s->core, serializedState + k, FMU_MODEL.core_size);
    *FMUState = s;
    return fmi3OK;
}
