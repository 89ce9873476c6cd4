/* feedforward.h: the default law (fmu_controller/robust.py FeedforwardAdaptiveRobustLaw), ported with the
 * same operations in the same order, shared by AdaptiveRobustController (law = feedforward) and SensorController.
 *
 * Nominal quasi-static model: K(Om, Omd) = K0 + Om K1 + Om^2 K2 + Omd K3, P likewise, whose coefficients are
 * polynomials in U compiled in per piezo_stiffness (QS_* of model_config.h, harness/packaging/native_controller.py);
 * here, per call, K and P are evaluated at the run-time U and hub motion and K [q_P, Q_v] = [P, K_pea] is solved
 * (Gaussian elimination with partial pivoting, as LAPACK's gesv). Parameters are read from values[] at every
 * call (a tunable change continues the law's state, as the Python FMU's rebuilt law with set_state does).
 */
#ifndef PIPECOSIM_FEEDFORWARD_H
#define PIPECOSIM_FEEDFORWARD_H

#include <stdio.h>

#include "controller.h"

typedef struct {
    double t, t0, t_prev, xi, mu_hat[3], eps;
    int has_prev;                               /* q_s_prev is set (Python: not None) */
    double q_s_prev[NDOF], v_qs_prev[N_CHANNELS];
} FFState;

/* the Gains/parameter value references the law reads (the two FMUs name them alike) */
static int ff_stiff(const double* values) { return values[VR_piezo_stiffness] != 0.0; }

static void ff_reset(FFState* s, const double* values, double t0)
{
    s->t = s->t0 = s->t_prev = t0;
    s->xi = 0.0;
    for (int i = 0; i < 3; i++) s->mu_hat[i] = values[VR_mu0[i]];
    double e0 = values[VR_epsilon0], em = values[VR_eps_min];
    s->eps = e0 > em ? e0 : em;
    s->has_prev = 0;
    for (int i = 0; i < NDOF; i++) s->q_s_prev[i] = 0.0;
    for (int c = 0; c < N_CHANNELS; c++) s->v_qs_prev[c] = 0.0;
}

/* Solve A X = B in place (A: n x n row-major, destroyed; B: n x r row-major, overwritten by X). 0: singular. */
static int dense_solve(double* A, double* B, int n, int r)
{
    for (int k = 0; k < n; k++) {
        int p = k;
        for (int i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > fabs(A[p * n + k])) p = i;
        if (A[p * n + k] == 0.0) return 0;
        if (p != k) {
            for (int j = 0; j < n; j++) { double t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t; }
            for (int j = 0; j < r; j++) { double t = B[k * r + j]; B[k * r + j] = B[p * r + j]; B[p * r + j] = t; }
        }
        for (int i = k + 1; i < n; i++) {
            double f = A[i * n + k] / A[k * n + k];
            if (f == 0.0) continue;
            for (int j = k + 1; j < n; j++) A[i * n + j] -= f * A[k * n + j];
            for (int j = 0; j < r; j++) B[i * r + j] -= f * B[k * r + j];
        }
    }
    for (int k = n - 1; k >= 0; k--)
        for (int j = 0; j < r; j++) {
            double x = B[k * r + j];
            for (int i = k + 1; i < n; i++) x -= A[k * n + i] * B[i * r + j];
            B[k * r + j] = x / A[k * n + k];
        }
    return 1;
}

/* K(Om, Omd) of the nominal quasi-static model at the run-time U (row-major m x m) and P (m) */
static void ff_stiffness(const double* values, double Om, double Omd, double* K, double* P)
{
    int s = ff_stiff(values);
    double U = values[VR_U], w[4] = {1.0, Om, Om * Om, Omd};
    for (int a = 0; a < NDOF; a++) {
        double p[4];
        for (int i = 0; i < 4; i++) p[i] = QS_P[s][0][i][a] + U * QS_P[s][1][i][a] + U * U * QS_P[s][2][i][a];
        P[a] = p[0] + w[1] * p[1] + w[2] * p[2] + w[3] * p[3];
        for (int b = 0; b < NDOF; b++) {
            double k[4];
            for (int i = 0; i < 4; i++)
                k[i] = QS_K[s][0][i][a][b] + U * QS_K[s][1][i][a][b] + U * U * QS_K[s][2][i][a][b];
            K[a * NDOF + b] = k[0] + w[1] * k[1] + w[2] * k[2] + w[3] * k[3];
        }
    }
}

/* Everything of one evaluation (robust.py _evaluate) */
typedef struct {
    double v[N_CHANNELS], ns, S[3], y, level, q_s[NDOF], v_qs[N_CHANNELS];
    int clipped;
} FFEval;

static double clip(double x, double lo, double hi) { return x < lo ? lo : x > hi ? hi : x; }

static int ff_evaluate(const FFState* st, const double* values, const double* q, const double* qd, double Om,
                       double Omd, FFEval* out)
{
    int s = ff_stiff(values);
    double vm = values[VR_v_max], ff = values[VR_feedforward] != 0.0 ? 1.0 : 0.0;
    double K[NDOF * NDOF], X[NDOF * (1 + N_CHANNELS)], P[NDOF];
    ff_stiffness(values, Om, Omd, K, P);
    for (int a = 0; a < NDOF; a++) {
        X[a * (1 + N_CHANNELS)] = P[a];
        for (int c = 0; c < N_CHANNELS; c++) X[a * (1 + N_CHANNELS) + 1 + c] = QS_KPEA[s][a][c];
    }
    if (!dense_solve(K, X, NDOF, 1 + N_CHANNELS)) return 1;
    double y_P = 0.0, b[N_CHANNELS], bb = 0.0;
    for (int a = 0; a < NDOF; a++) y_P += QS_TIP[s][a] * X[a * (1 + N_CHANNELS)];
    for (int c = 0; c < N_CHANNELS; c++) {
        b[c] = 0.0;
        for (int a = 0; a < NDOF; a++) b[c] += QS_TIP[s][a] * X[a * (1 + N_CHANNELS) + 1 + c];
        bb += b[c] * b[c];
    }
    double v_qs[N_CHANNELS], level = ff * y_P + st->xi;
    for (int c = 0; c < N_CHANNELS; c++) v_qs[c] = (bb > 0.0 ? b[c] / bb : 0.0) * level;
    double dt = st->t - st->t_prev, slew = values[VR_slew];
    int slewed = 0;
    if (!isinf(slew) && st->has_prev) {
        double step = slew * dt;
        for (int c = 0; c < N_CHANNELS; c++) {
            double lo = st->v_qs_prev[c] - step, hi = st->v_qs_prev[c] + step;
            if (v_qs[c] < lo || v_qs[c] > hi) slewed = 1;
            v_qs[c] = clip(v_qs[c], lo, hi);
        }
    }
    double vq[N_CHANNELS], dq[NDOF], dqd[NDOF], sigma[NDOF];
    for (int c = 0; c < N_CHANNELS; c++) vq[c] = out->v_qs[c] = clip(v_qs[c], -vm, vm);
    for (int a = 0; a < NDOF; a++) {
        double x = 0.0;
        for (int c = 0; c < N_CHANNELS; c++) x += X[a * (1 + N_CHANNELS) + 1 + c] * vq[c];
        out->q_s[a] = X[a * (1 + N_CHANNELS)] - x;
    }
    int rate = st->has_prev && dt > 0.0;
    double e2 = 0.0;
    for (int a = 0; a < NDOF; a++) {
        double qd_s = rate ? (out->q_s[a] - st->q_s_prev[a]) / dt : 0.0;
        dq[a] = q[a] - out->q_s[a], dqd[a] = qd[a] - qd_s;
        sigma[a] = dqd[a] + values[VR_Lambda_dev[a]] * dq[a];
    }
    double ns = sqrt(dot(sigma, sigma, NDOF));
    e2 = dot(dq, dq, NDOF) + dot(dqd, dqd, NDOF);
    out->ns = ns, out->S[0] = 1.0, out->S[1] = sqrt(e2), out->S[2] = e2;
    const double* mu = st->mu_hat;
    double beta = mu[0] + mu[1] * out->S[1] + mu[2] * out->S[2], den = st->eps + beta * ns, g[NDOF];
    for (int a = 0; a < NDOF; a++) {
        g[a] = values[VR_K_D_dev[a]] * sigma[a];
        if (den > 0.0 && beta > 0.0) g[a] = g[a] + (beta * beta / den) * sigma[a]; /* - u0 (Eq. 25) */
    }
    double vfb_max = values[VR_v_fb_max] < vm ? values[VR_v_fb_max] : vm;
    int clipped = slewed;
    for (int c = 0; c < N_CHANNELS; c++) {
        double x = 0.0;
        for (int a = 0; a < NDOF; a++) x += QS_PINV[s][c][a] * g[a];
        double v_fb = clip(x, -vfb_max, vfb_max), room = vm - fabs(v_fb);
        if (fabs(v_qs[c]) > room) clipped = 1;
        out->v[c] = clip(v_qs[c], -room, room) + v_fb;
    }
    out->clipped = clipped;
    out->y = dot(QS_TIP[s], q, NDOF);
    out->level = level;
    return 0;
}

/* robust.py advance: the law's states from st->t to t_new with the inputs held */
static int ff_advance(FFState* st, const double* values, double t_new, const double* q, const double* qd, double Om,
                      double Omd)
{
    FFEval e;
    if (ff_evaluate(st, values, q, qd, Om, Omd, &e)) return 1;
    double dt = t_new - st->t;
    if (dt > 0.0) {
        double dxi = values[VR_k_I] * e.y * dt;
        if (!(e.clipped && dxi * e.level > 0.0)) st->xi += dxi; /* conditional integration (anti-windup) */
        double kl = values[VR_k_leak];
        for (int i = 0; i < 3; i++) {
            double rate = values[VR_gamma[i]] * e.S[i] * e.ns, mu = st->mu_hat[i];
            if (kl > 0.0) {
                double target = values[VR_mu0[i]] + rate / kl;
                mu = target + (mu - target) * exp(-kl * dt);
            } else {
                mu = mu + rate * dt;
            }
            st->mu_hat[i] = clip(mu, 0.0, values[VR_mu_max[i]]);
        }
        for (int a = 0; a < NDOF; a++) st->q_s_prev[a] = e.q_s[a];
        for (int c = 0; c < N_CHANNELS; c++) st->v_qs_prev[c] = e.v_qs[c];
        st->has_prev = 1;
        st->t_prev = st->t;
    }
    st->t = t_new;
    double eps = values[VR_epsilon0] * exp(-values[VR_K_epsilon] * (st->t - st->t0)), em = values[VR_eps_min];
    st->eps = em > eps ? em : eps;
    return 0;
}

/* mu0 <= mu_max (robust.py __init__): the message names mu0 */
static int ff_check(const double* values, char* msg)
{
    for (int i = 0; i < 3; i++)
        if (values[VR_mu0[i]] > values[VR_mu_max[i]]) {
            char a[32], b[32];
            fmu_repr(values[VR_mu0[i]], a, sizeof a);
            fmu_repr(values[VR_mu_max[i]], b, sizeof b);
            snprintf(msg, FMU_MSG, "mu0[%d] = %s is not accepted; accepted: at most mu_max[%d] = %s (the projection "
                     "bound of the adaptation)", i + 1, a, i + 1, b);
            return 1;
        }
    return 0;
}

#endif
