/* AdaptiveRobustController: the seed's adaptive-robust law (Eqs. 20-29, corrected as in DESIGN.md section 3),
 * ported from laws.py AdaptiveRobustLaw with the same operations in the same order:
 *
 *   sigma   = qd + Lambda q                          (Eq. 22 corrected)
 *   e = [q, qd], S = [1, |e|, |e|^2]                 (Eq. 27)
 *   beta    = S mu_hat                               (Eq. 29)
 *   u0      = -(beta^2 / (eps + beta |sigma|)) sigma (Eq. 25)
 *   v_a     = sat_vmax(pinv(K_pea) (K_D sigma - u0))  (Eq. 20, pseudo-inverse + saturation)
 *   mu_hat' = +gamma S^T |sigma|                     (Eq. 28, sign corrected; exact for held inputs)
 *   eps     = epsilon0 exp(-K_epsilon (t - t0))      (below Eq. 34)
 *
 * Gains are read from the variables at every call (a tunable change continues the law's state, as the Python
 * FMU's rebuilt law with set_state does). */
#include "controller.h"

typedef struct {
    double t, t0, mu_hat[3], eps;
} Core;

static void reset(Core* s, const double* values, double t0)
{
    s->t = s->t0 = t0;
    for (int i = 0; i < 3; i++) s->mu_hat[i] = values[VR_mu0[i]];
    s->eps = values[VR_epsilon0];
}

/* sigma, |sigma| and S for the current inputs (laws.py _terms) */
static void terms(const double* values, double* sigma, double* ns, double S[3])
{
    double q[NDOF], qd[NDOF];
    read_state(values, q, qd);
    double e2 = dot(q, q, NDOF) + dot(qd, qd, NDOF);
    for (int i = 0; i < NDOF; i++) sigma[i] = qd[i] + values[VR_Lambda[i]] * q[i];
    *ns = sqrt(dot(sigma, sigma, NDOF));
    S[0] = 1.0, S[1] = sqrt(e2), S[2] = e2;
}

static int initialize(void* core, const double* values, double t0, char* msg)
{
    (void)msg;
    reset((Core*)core, values, t0);
    return 0;
}

static int step(void* core, const double* values, double t, double h, char* msg)
{
    (void)msg;
    Core* s = (Core*)core;
    double t_new = t + h, dt = t_new - s->t, sigma[NDOF], ns, S[3];
    terms(values, sigma, &ns, S);
    if (dt > 0.0)
        for (int i = 0; i < 3; i++) s->mu_hat[i] = s->mu_hat[i] + values[VR_gamma[i]] * S[i] * (ns * dt);
    s->t = t_new;
    s->eps = values[VR_epsilon0] * exp(-values[VR_K_epsilon] * (s->t - s->t0));
    return 0;
}

static int outputs(const void* core, double* values, fmu_mode mode, double time, char* msg)
{
    (void)msg;
    Core preview; /* before initialisation: the law reset at the start time, from the current values */
    const Core* s = (const Core*)core;
    if (mode < FMU_STEPPING) {
        reset(&preview, values, time);
        s = &preview;
    }
    double sigma[NDOF], ns, S[3], g[NDOF];
    terms(values, sigma, &ns, S);
    const double* mu = s->mu_hat;
    double beta = mu[0] * S[0] + mu[1] * S[1] + mu[2] * S[2];
    double den = s->eps + beta * ns;
    double k = den <= 0.0 ? 0.0 : -(beta * beta) / den; /* sigma = 0 and eps underflowed: u0 -> 0 */
    for (int i = 0; i < NDOF; i++) g[i] = values[VR_K_D[i]] * sigma[i] - k * sigma[i];
    write_voltage(values, g);
    return 0;
}

const fmu_model FMU_MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, sizeof(Core),
                             NULL, NULL, initialize, step, outputs};
