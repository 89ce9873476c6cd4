/* AdaptiveRobustController: law = feedforward (1, the default) is fmu_controller/robust.py, ported in
 * feedforward.h; law = seed (2) is (Eqs. 20-29, corrected as in DESIGN.md section 3),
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
#include "feedforward.h"

typedef struct {
    double t, t0, mu_hat[3], eps; /* law = seed */
    FFState ff;                   /* law = feedforward */
} Core;

#define SEED(values) ((values)[VR_law] == 2.0)

static void reset(Core* s, const double* values, double t0)
{
    if (!SEED(values)) {
        ff_reset(&s->ff, values, t0);
        return;
    }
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
    if (!SEED(values) && ff_check(values, msg)) return 1;
    reset((Core*)core, values, t0);
    return 0;
}

static int step(void* core, const double* values, double t, double h, char* msg)
{
    Core* s = (Core*)core;
    if (!SEED(values)) {
        double q[NDOF], qd[NDOF];
        read_state(values, q, qd);
        if (ff_advance(&s->ff, values, t + h, q, qd, values[VR_Omega], values[VR_Omega_dot])) {
            snprintf(msg, FMU_MSG, "the nominal quasi-static stiffness K(Omega, Omega_dot) is singular");
            return 1;
        }
        return 0;
    }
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
    Core preview; /* before initialisation: the law reset at the start time, from the current values */
    const Core* s = (const Core*)core;
    if (mode < FMU_STEPPING) {
        reset(&preview, values, time);
        s = &preview;
    }
    if (!SEED(values)) {
        double q[NDOF], qd[NDOF];
        FFEval e;
        read_state(values, q, qd);
        if (ff_evaluate(&s->ff, values, q, qd, values[VR_Omega], values[VR_Omega_dot], &e)) {
            snprintf(msg, FMU_MSG, "the nominal quasi-static stiffness K(Omega, Omega_dot) is singular");
            return 1;
        }
        for (int c = 0; c < N_CHANNELS; c++) values[VR_v_a[c]] = e.v[c];
        return 0;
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
