/* PDController: v_a = sat(pinv(K_pea) (kp q + kd qd)) (laws.py PDLaw). No internal state: the gains kp, kd
 * and v_max are read from the variables at every evaluation, so a tunable change acts at once. */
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
    double q[NDOF], qd[NDOF], g[NDOF];
    read_state(values, q, qd);
    for (int i = 0; i < NDOF; i++) g[i] = values[VR_kp[i]] * q[i] + values[VR_kd[i]] * qd[i];
    write_voltage(values, g);
    return 0;
}

const fmu_model FMU_MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, sizeof(Core),
                             NULL, NULL, initialize, step, outputs};
