/* A hand-written FMI 2.0 co-simulation FMU (no Python): dx/dt = -k x + u, explicit Euler in equal sub-steps
 * of at most 0.01 s. It keeps the FMI 2.0 state machine and implements the FMU state functions; the
 * pipe-cosim check tests use it as a foreign, non-pythonfmu FMU.
 *
 * Built with -DREFERENCE_LIKE it answers like the Reference FMUs (modelica/Reference-FMUs, FMI_VERSION=2)
 * do: fmi2SetReal of the fixed parameter k and of the output x in Step Complete return fmi2OK (their
 * fmi2Functions.c allows fmi2SetReal in Step Complete, and their Dahlquist model.c checks k for Model
 * Exchange only and x not at all). FMI 2.0.4 forbids the importer those calls without obliging the FMU to
 * refuse them; everything else is as without the flag. With -DSTEP_WARNING every fmi2DoStep that succeeds
 * returns fmi2Warning (FMI 2.0.4 section 2.1.3: things are not quite right, but the computation can continue). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

enum { INSTANTIATED = 1, INITIALIZATION = 2, STEPPING = 4, TERMINATED = 8, ANY = 15 };
typedef struct { double time, x, k, u, stop; int state, stop_defined; } Data;
typedef struct { Data d; fmi2CallbackFunctions cb; char name[128]; } Instance;

#define S ((Instance*)c)
static fmi2Status fail(fmi2Component c, const char* what)
{
    if (S->cb.logger) S->cb.logger(S->cb.componentEnvironment, S->name, fmi2Error, "logStatusError", "%s", what);
    return fmi2Error;
}
#define ALLOW(mask, what) do { if (!(S->d.state & (mask))) return fail(c, what ": illegal call sequence"); } while (0)

static void defaults(Data* d)
{
    d->time = 0.0; d->x = 1.0; d->k = 1.0; d->u = 0.0; d->stop = 0.0; d->stop_defined = 0; d->state = INSTANTIATED;
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean logging)
{
    if (type != fmi2CoSimulation || strcmp(guid, "{6c2f1a7e-3b7d-4c1e-9f3a-5d2b8e0c4a11}") != 0) return NULL;
    Instance* s = calloc(1, sizeof(Instance));
    if (!s) return NULL;
    s->cb = *cb;
    strncpy(s->name, name, sizeof s->name - 1);
    defaults(&s->d);
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop)
{
    ALLOW(INSTANTIATED, "fmi2SetupExperiment");
    S->d.time = start;
    S->d.stop_defined = stopDefined != 0;
    S->d.stop = stop;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    ALLOW(INSTANTIATED, "fmi2EnterInitializationMode");
    S->d.state = INITIALIZATION;
    return fmi2OK;
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    ALLOW(INITIALIZATION, "fmi2ExitInitializationMode");
    S->d.state = STEPPING;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c)
{
    ALLOW(STEPPING, "fmi2Terminate");
    S->d.state = TERMINATED;
    return fmi2OK;
}
fmi2Status fmi2Reset(fmi2Component c) { defaults(&S->d); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > 2) return fail(c, "fmi2GetReal: unknown value reference");
        value[i] = vr[i] == 0 ? S->d.x : vr[i] == 1 ? S->d.k : S->d.u;
    }
    return fmi2OK;
}
#ifdef REFERENCE_LIKE
#define X_AND_K_SETTABLE (INSTANTIATED | INITIALIZATION | STEPPING)
#else
#define X_AND_K_SETTABLE (INSTANTIATED | INITIALIZATION)
#endif
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 0) { ALLOW(X_AND_K_SETTABLE, "fmi2SetReal of the output x"); S->d.x = value[i]; }
        else if (vr[i] == 1) { ALLOW(X_AND_K_SETTABLE, "fmi2SetReal of the fixed k"); S->d.k = value[i]; }
        else if (vr[i] == 2) { ALLOW(INSTANTIATED | INITIALIZATION | STEPPING, "fmi2SetReal of u"); S->d.u = value[i]; }
        else return fail(c, "fmi2SetReal: unknown value reference");
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { return n ? fail(c, "no Integer variables") : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { return n ? fail(c, "no Integer variables") : fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { return n ? fail(c, "no Boolean variables") : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { return n ? fail(c, "no Boolean variables") : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { return n ? fail(c, "no String variables") : fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { return n ? fail(c, "no String variables") : fmi2OK; }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state)
{
    if (*state == NULL) *state = malloc(sizeof(Data));
    if (*state == NULL) return fail(c, "fmi2GetFMUstate: out of memory");
    memcpy(*state, &S->d, sizeof(Data));
    return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    if (state == NULL) return fail(c, "fmi2SetFMUstate: no state");
    memcpy(&S->d, state, sizeof(Data));
    return fmi2OK;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* state) { free(*state); *state = NULL; return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size) { *size = sizeof(Data); return fmi2OK; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    if (size != sizeof(Data)) return fail(c, "fmi2SerializeFMUstate: wrong size");
    memcpy(bytes, state, sizeof(Data));
    return fmi2OK;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* state)
{
    if (size != sizeof(Data)) return fail(c, "fmi2DeSerializeFMUstate: wrong size");
    if (*state == NULL) *state = malloc(sizeof(Data));
    if (*state == NULL) return fail(c, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*state, bytes, sizeof(Data));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference k[], size_t nk, const fmi2Real dk[], fmi2Real du[])
{ return fail(c, "fmi2GetDirectionalDerivative is not supported"); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[])
{ return fail(c, "fmi2SetRealInputDerivatives is not supported"); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[])
{ return fail(c, "fmi2GetRealOutputDerivatives is not supported"); }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    ALLOW(STEPPING, "fmi2DoStep");
    if (!(h > 0)) return fail(c, "fmi2DoStep: the step size must be > 0");
    if (fabs(t - S->d.time) > 1e-9 * fmax(1.0, fabs(t))) return fail(c, "fmi2DoStep: t is not the FMU's time");
    if (S->d.stop_defined && t + h > S->d.stop + 1e-9 * fmax(1.0, fabs(S->d.stop)))
        return fail(c, "fmi2DoStep: the step would end past stopTime"); /* FMI 2.0.4 section 2.1.6 */
    int n = (int)ceil(h / 0.01 - 1e-9);
    if (n < 1) n = 1;
    for (int i = 0; i < n; i++) S->d.x += h / n * (-S->d.k * S->d.x + S->d.u);
    S->d.time = t + h;
#ifdef STEP_WARNING
    if (S->cb.logger) S->cb.logger(S->cb.componentEnvironment, S->name, fmi2Warning, "logStatusWarning",
                                   "a test warning after the step");
    return fmi2Warning;
#else
    return fmi2OK;
#endif
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fail(c, "fmi2CancelStep: no asynchronous steps"); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* v) { return fail(c, "fmi2GetStatus: not supported"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* v) { return fail(c, "fmi2GetRealStatus: not supported"); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* v) { return fail(c, "fmi2GetIntegerStatus: not supported"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* v) { return fail(c, "fmi2GetBooleanStatus: not supported"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* v) { return fail(c, "fmi2GetStringStatus: not supported"); }
