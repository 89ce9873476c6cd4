/* PassiveController: zero volts on every channel, the uncontrolled twin (laws.py PassiveLaw). No state. */
#include "controller.h"

typedef struct {
    int unused;
} Core;

static int initialize(void* core, const double* values, double t0, char* msg)
{
    (void)core, (void)values, (void)t0, (void)msg;
    return 0;
}

static int step(void* core, const double* values, double t, double h, char* msg)
{
    (void)core, (void)values, (void)t, (void)h, (void)msg;
    return 0;
}

static int outputs(const void* core, double* values, fmu_mode mode, double time, char* msg)
{
    (void)core, (void)mode, (void)time, (void)msg;
    for (int c = 0; c < N_CHANNELS; c++) values[VR_v_a[c]] = 0.0;
    return 0;
}

const fmu_model FMU_MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, sizeof(Core),
                             NULL, NULL, initialize, step, outputs};
