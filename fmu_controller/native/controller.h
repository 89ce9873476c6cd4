/* controller.h: what the three native controller FMUs share (fmu_controller/laws.py, ported).
 *
 * The generated model_config.h (harness packaging, from the Python FMU's Port list) gives the variable table
 * VARIABLES, the value-reference arrays VR_q1, VR_q2, VR_q1_dot, VR_q2_dot, VR_v_a, N_MODES, N_CHANNELS and,
 * for the laws that realise a force through the actuator, the pseudo-inverses K_PINV_BARE and K_PINV_STIFF
 * [N_CHANNELS][2 N_MODES] of the nominal actuator matrix without and with the layers' stiffness, computed at
 * build time by numpy (np.linalg.pinv of fmu_controller.laws.nominal_actuator_matrix, in the build's basis) from
 * the nominal plant parameters of the build; piezo_stiffness picks one at run time.
 */
#ifndef PIPECOSIM_CONTROLLER_H
#define PIPECOSIM_CONTROLLER_H

#include <math.h>
#include <stddef.h>

#include "fmu_model.h"
#include "model_config.h"

#define NDOF (2 * N_MODES)

#ifdef VR_q1_1 /* a controller that reads the plant's coordinates (not SensorController) */
/* q = [q1, q2], qd = [q1_dot, q2_dot]: the plant's coordinates, in the plant's output order */
static void read_state(const double* values, double* q, double* qd)
{
    for (int k = 0; k < N_MODES; k++) {
        q[k] = values[VR_q1[k]];
        q[N_MODES + k] = values[VR_q2[k]];
        qd[k] = values[VR_q1_dot[k]];
        qd[N_MODES + k] = values[VR_q2_dot[k]];
    }
}
#endif

#ifdef HAS_K_PINV
/* v_a = sat_vmax(pinv(K_pea) g): the generalised force -P g on the actuated subspace (laws.py _voltage) */
static void write_voltage(double* values, const double* g)
{
    double v_max = values[VR_v_max];
    /* the nominal structure's patch-basis K_pea depends on the layers' stiffness: one pseudo-inverse per value */
    const double (*K_PINV)[NDOF] = values[VR_piezo_stiffness] != 0.0 ? K_PINV_STIFF : K_PINV_BARE;
    for (int c = 0; c < N_CHANNELS; c++) {
        double v = 0.0;
        for (int i = 0; i < NDOF; i++) v += K_PINV[c][i] * g[i];
        values[VR_v_a[c]] = v < -v_max ? -v_max : v > v_max ? v_max : v;
    }
}
#endif

static double dot(const double* a, const double* b, int n)
{
    double s = 0.0;
    for (int i = 0; i < n; i++) s += a[i] * b[i];
    return s;
}

#endif
