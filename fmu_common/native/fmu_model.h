/* fmu_model.h: the model-side interface of pipe-cosim's shared FMI 2.0 co-simulation layer (fmi2_cosim.c).
 *
 * Split as in the Reference-FMUs (modelica/Reference-FMUs): one model file per FMU holds the numerics and
 * defines FMU_MODEL; fmi2_cosim.c implements every fmi2* function once, for all models, and never sees the
 * physics; the model file never sees an FMI call. The variable table (names, types, ranges, start values,
 * the accepted-range texts of messages) is generated at build time from the same Port list the Python FMUs
 * and the model description use (harness packaging), so the value reference of a variable is its index in
 * FMU_MODEL.variables, as in the Python FMU of the same name.
 *
 * What the layer does (the rules of GuardedSlave, fmu_common/slave.py, with the same message wording):
 * the FMI 2.0 co-simulation state machine (instantiated -> initialization -> stepping -> terminated;
 * fmi2Reset back to instantiated with every value at its start); range checks of every fmi2Set* against
 * the table ("fmi2SetReal: parameter 'U' = -1.0 m/s is not accepted; accepted: ..."), fixed parameters
 * refused while stepping, outputs/constants never settable, a rejected value leaves the old one in place;
 * after a failed step or initialisation further steps are refused until fmi2Reset or fmi2SetFMUstate;
 * FMU states (values, mode, time, the model's core) as deep copies; serialisation with a header
 * (magic, GUID, sizes) checked on deserialisation; a NULL or foreign instance never crashes.
 *
 * What a model provides: its core state as one plain struct of core_size bytes (no pointers: it is copied
 * and serialised as bytes), zeroed at fmi2Instantiate and fmi2Reset, and the callbacks below. Every
 * callback that can fail returns 0 on success, or nonzero after writing a message without the call's name
 * into msg (at most FMU_MSG bytes), e.g. "communicationStepSize = 10.0 s needs ...; accepted: ...".
 * values[] holds the current value of every variable (Integer, Enumeration, Boolean as doubles) in
 * value-reference order; a model reads its parameters and inputs there and writes its outputs there.
 */
#ifndef PIPECOSIM_FMU_MODEL_H
#define PIPECOSIM_FMU_MODEL_H

#include <stddef.h>

#define FMU_MSG 1024 /* bytes of a message buffer given to the model */
#define FMU_REFUSED 2 /* step(): the step is refused, the FMU goes on (see below) */

typedef enum { FMU_REAL, FMU_INTEGER, FMU_ENUMERATION, FMU_BOOLEAN, FMU_STRING } fmu_type;
typedef enum { FMU_PARAMETER, FMU_INPUT, FMU_OUTPUT, FMU_LOCAL } fmu_causality;
typedef enum { FMU_CONSTANT, FMU_FIXED, FMU_TUNABLE, FMU_DISCRETE, FMU_CONTINUOUS } fmu_variability;
typedef enum { FMU_INSTANTIATED, FMU_INITIALIZATION, FMU_STEPPING, FMU_TERMINATED } fmu_mode;

/* One FMI scalar variable (generated from a Port). */
typedef struct {
    const char* name;
    fmu_type type;
    fmu_causality causality;
    fmu_variability variability;
    const char* unit;         /* NULL: none; appended to a rejected Real value in messages */
    double start;             /* Real/Integer/Enumeration/Boolean start (Boolean: 0 or 1) */
    const char* start_string; /* String start (Strings are constants here) */
    int has_low, low_open, has_high, high_open;
    double low, high;         /* accepted range of a Real or Integer */
    int n_items;              /* Enumeration: items 1..n_items */
    int only_start;           /* fixed at build time: only the start value is accepted */
    const char* accepted;     /* Port.range_text(): "a finite number in [0, inf) m/s" */
} fmu_variable;

typedef struct {
    const char* name; /* modelIdentifier */
    const char* guid;
    const fmu_variable* variables; /* value reference = index */
    size_t n_variables;
    size_t core_size; /* bytes of the model's core state (a struct without pointers) */

    /* Optional: the model's own check of a value, made before the table's range check (e.g. |v_a| <= v_max).
     * Return 0 to accept, else write the accepted range ("a finite voltage in [-v_max, v_max] = ...") into
     * accepted; the layer then reports "<call>: input 'v_a[1]' = 1e9 V is not accepted; accepted: <that>". */
    int (*check)(const double* values, size_t vr, double value, char* accepted);

    /* Optional: values[vr] was just set (old value given). Nonzero rejects it: the old value is put back
     * and msg logged. Called in every mode; a tunable parameter changed while stepping lands here. */
    int (*changed)(void* core, const double* values, fmu_mode mode, size_t vr, double old, char* msg);

    /* fmi2ExitInitializationMode: build the core from values[] at start_time. */
    int (*initialize)(void* core, const double* values, double start_time, char* msg);

    /* fmi2DoStep: advance the core from t to t + h, inputs held. Return FMU_REFUSED instead of 1 to refuse the
     * step without stopping the FMU (nothing changed; GuardedSlave._refused: e.g. inputs that do not fit h). */
    int (*step)(void* core, const double* values, double t, double h, char* msg);

    /* Write every output into values[] for the current inputs and core (direct feedthrough allowed). Called
     * lazily, when an output is read after a set, a step or a state change. mode < FMU_STEPPING: the core is
     * not initialised (zeroed); give the initial outputs from values[] alone. time: the FMU's time. */
    int (*outputs)(const void* core, double* values, fmu_mode mode, double time, char* msg);
} fmu_model;

/* Provided by the layer: Python's repr of a float ("0.001", "1e-05", "nan"), for messages that quote values
 * the way the Python FMUs do. */
void fmu_repr(double x, char* out, size_t size);

/* Defined by the model file. */
extern const fmu_model FMU_MODEL;

#endif
