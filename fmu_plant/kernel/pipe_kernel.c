/* pipe_kernel.c -- compiled plant kernel (see pipe_kernel.h). Pure C99 + libm, reentrant, no globals.
 *
 * The Newmark/Newton step is a line-by-line port of fmu_plant.integrators.NewmarkIntegrator (and the
 * breakpoint handling of Integrator.step), the hub profiles of fmu_plant/hub.py; the residual is the
 * term list of fmu_plant/kernel/tensors.py. Keep them in step with the Python reference.
 */
#include "pipe_kernel.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#define PK_EPS DBL_EPSILON

#include <stdarg.h>

static void set_msg(char *msg, size_t len, const char *fmt, ...)
{
    va_list ap;
    if (msg == NULL || len == 0) return;
    va_start(ap, fmt);
    vsnprintf(msg, len, fmt, ap);
    va_end(ap);
}

int pk_version(void) { return PK_VERSION; }

/* -- model checks ------------------------------------------------------------------------------------ */
static int ipow(int n, int r)
{
    int v = 1;
    while (r-- > 0) v *= n;
    return v;
}

int pk_check_model(const pk_model *m, char *msg, size_t msg_len)
{
    int k, i;
    if (m == NULL) {
        set_msg(msg, msg_len, "pipe kernel: no model data");
        return PK_EINPUT;
    }
    if (m->n < 1 || m->n > PK_MAX_MODES) {
        set_msg(msg, msg_len, "pipe kernel: n = %d is not accepted; accepted: an integer in [1, %d]", m->n,
                PK_MAX_MODES);
        return PK_EINPUT;
    }
    if (m->n_mono < 1 || m->n_mono > PK_MAX_MONO || m->mono == NULL || m->n_terms < 0 ||
        (m->n_terms > 0 && (m->terms == NULL || m->coef == NULL)) || m->K_pea == NULL || m->P_tip == NULL ||
        m->G_tip == NULL) {
        set_msg(msg, msg_len, "pipe kernel: model data incomplete (n_mono = %d, n_terms = %d)", m->n_mono,
                m->n_terms);
        return PK_EINPUT;
    }
    for (k = 0; k < m->n_mono * PK_NSCALARS; ++k) {
        if (m->mono[k] < 0 || m->mono[k] > 8) {
            set_msg(msg, msg_len, "pipe kernel: monomial exponent %d out of range [0, 8]", m->mono[k]);
            return PK_EINPUT;
        }
    }
    for (k = 0; k < m->n_terms; ++k) {
        const int *t = m->terms + (size_t)k * PK_TERM_INTS;
        int r = t[PK_T_ORDER], dim = t[PK_T_OUT] == PK_OUT_TORQUE ? 1 : m->n;
        int bad = t[PK_T_OUT] < 0 || t[PK_T_OUT] > 2 || r < 0 || r > (t[PK_T_OUT] == PK_OUT_TORQUE ? 4 : 3) || t[PK_T_MONO] < 0 ||
                  t[PK_T_MONO] >= m->n_mono || t[PK_T_OFFSET] < 0 ||
                  t[PK_T_OFFSET] + dim * ipow(m->n, r) > m->n_coef;
        for (i = 0; i < r && !bad; ++i) {
            bad = t[PK_T_ARG + i] < 0 || t[PK_T_ARG + i] > PK_Q2DD || (i > 0 && t[PK_T_ARG + i] < t[PK_T_ARG + i - 1]) ||
                  t[PK_T_MULT + i] < 0 || t[PK_T_MULT + i] > 4;
        }
        if (bad) {
            set_msg(msg, msg_len, "pipe kernel: term %d is malformed", k);
            return PK_EINPUT;
        }
    }
    return PK_OK;
}

/* -- residual and Jacobians --------------------------------------------------------------------------- */
static void scalars_of(const pk_model *m, const pk_inputs *in, double *s)
{
    s[PK_S_OMEGA] = in->Omega;
    s[PK_S_OMEGA_DOT] = in->Omega_dot;
    s[PK_S_U] = in->U;
    s[PK_S_U_DOT] = in->U_dot;
    s[PK_S_F_TIP] = in->F_tip;
    s[PK_S_DAMPING] = m->damping_beta;
}

static void monomials(const pk_model *m, const pk_inputs *in, double *mv)
{
    double s[PK_NSCALARS];
    int k, i, e;
    scalars_of(m, in, s);
    for (k = 0; k < m->n_mono; ++k) {
        double v = 1.0;
        const int *ex = m->mono + (size_t)k * PK_NSCALARS;
        for (i = 0; i < PK_NSCALARS; ++i)
            for (e = 0; e < ex[i]; ++e) v *= s[i];
        mv[k] = v;
    }
}

/* out[0..dim) += w * T(x0, .., x_(r-1)) for a term of order r. */
static void contract(int n, int dim, int r, const double *T, const double *const *x, double w, double *out)
{
    int i, a, b, c;
    const int n2 = n * n, n3 = n2 * n;
    for (i = 0; i < dim; ++i) {
        double acc = 0.0;
        if (r == 4) { /* the hub torque only */
            int d;
            const double *Ti = T + i * n3 * n;
            for (a = 0; a < n; ++a) {
                double sa = 0.0;
                for (b = 0; b < n; ++b) {
                    double sb = 0.0;
                    for (c = 0; c < n; ++c) {
                        double sc = 0.0;
                        const double *Tabc = Ti + a * n3 + b * n2 + c * n;
                        for (d = 0; d < n; ++d) sc += Tabc[d] * x[3][d];
                        sb += sc * x[2][c];
                    }
                    sa += sb * x[1][b];
                }
                acc += sa * x[0][a];
            }
        } else if (r == 0) {
            acc = T[i];
        } else if (r == 1) {
            const double *Ti = T + i * n;
            for (a = 0; a < n; ++a) acc += Ti[a] * x[0][a];
        } else if (r == 2) {
            const double *Ti = T + i * n2;
            for (a = 0; a < n; ++a) {
                double s = 0.0;
                for (b = 0; b < n; ++b) s += Ti[a * n + b] * x[1][b];
                acc += s * x[0][a];
            }
        } else {
            const double *Ti = T + i * n3;
            for (a = 0; a < n; ++a) {
                double sa = 0.0;
                for (b = 0; b < n; ++b) {
                    double sb = 0.0;
                    const double *Tab = Ti + a * n2 + b * n;
                    for (c = 0; c < n; ++c) sb += Tab[c] * x[2][c];
                    sa += sb * x[1][b];
                }
                acc += sa * x[0][a];
            }
        }
        out[i] += w * acc;
    }
}

/* J[row0 + i, col0 + j] += w * d/dx_p T(x, y, z) (argument p left open), J of leading dimension ld. */
static void contract_open(int n, int dim, int r, int p, const double *T, const double *const *x, double w,
                          double *J, int ld)
{
    int i, a, b, c;
    const int n2 = n * n, n3 = n2 * n;
    for (i = 0; i < dim; ++i) {
        double *Ji = J + (size_t)i * ld;
        if (r == 1) {
            const double *Ti = T + i * n;
            for (a = 0; a < n; ++a) Ji[a] += w * Ti[a];
        } else if (r == 2) {
            const double *Ti = T + i * n2;
            if (p == 0) {
                for (a = 0; a < n; ++a) {
                    double s = 0.0;
                    for (b = 0; b < n; ++b) s += Ti[a * n + b] * x[1][b];
                    Ji[a] += w * s;
                }
            } else {
                for (b = 0; b < n; ++b) {
                    double s = 0.0;
                    for (a = 0; a < n; ++a) s += Ti[a * n + b] * x[0][a];
                    Ji[b] += w * s;
                }
            }
        } else if (r == 3) {
            const double *Ti = T + i * n3;
            if (p == 0) {
                for (a = 0; a < n; ++a) {
                    double sa = 0.0;
                    for (b = 0; b < n; ++b) {
                        double sb = 0.0;
                        const double *Tab = Ti + a * n2 + b * n;
                        for (c = 0; c < n; ++c) sb += Tab[c] * x[2][c];
                        sa += sb * x[1][b];
                    }
                    Ji[a] += w * sa;
                }
            } else if (p == 1) {
                double acc[PK_MAX_MODES];
                for (b = 0; b < n; ++b) acc[b] = 0.0;
                for (a = 0; a < n; ++a) {
                    for (b = 0; b < n; ++b) {
                        double sb = 0.0;
                        const double *Tab = Ti + a * n2 + b * n;
                        for (c = 0; c < n; ++c) sb += Tab[c] * x[2][c];
                        acc[b] += sb * x[0][a];
                    }
                }
                for (b = 0; b < n; ++b) Ji[b] += w * acc[b];
            } else {
                double acc[PK_MAX_MODES];
                for (c = 0; c < n; ++c) acc[c] = 0.0;
                for (a = 0; a < n; ++a) {
                    for (b = 0; b < n; ++b) {
                        const double xy = x[0][a] * x[1][b];
                        const double *Tab = Ti + a * n2 + b * n;
                        for (c = 0; c < n; ++c) acc[c] += Tab[c] * xy;
                    }
                }
                for (c = 0; c < n; ++c) Ji[c] += w * acc[c];
            }
        }
    }
}

static void blocks_of(int n, const double *q, const double *qd, const double *qdd, const double **blk)
{
    blk[PK_Q1] = q;
    blk[PK_Q2] = q + n;
    blk[PK_Q1D] = qd;
    blk[PK_Q2D] = qd + n;
    blk[PK_Q1DD] = qdd;
    blk[PK_Q2DD] = qdd + n;
}

void pk_residual(const pk_model *m, const double *q, const double *qd, const double *qdd,
                 const pk_inputs *in, double *R)
{
    const int n = m->n, ndof = 2 * n;
    const double *blk[6];
    double mv[PK_MAX_MONO];
    int k, i, c;
    blocks_of(n, q, qd, qdd, blk);
    monomials(m, in, mv);
    for (i = 0; i < ndof; ++i) R[i] = 0.0;
    for (k = 0; k < m->n_terms; ++k) {
        const int *t = m->terms + (size_t)k * PK_TERM_INTS;
        const double *x[3];
        const double w = mv[t[PK_T_MONO]];
        if (t[PK_T_OUT] == PK_OUT_TORQUE || w == 0.0) continue;
        for (i = 0; i < t[PK_T_ORDER]; ++i) x[i] = blk[t[PK_T_ARG + i]];
        contract(n, n, t[PK_T_ORDER], m->coef + t[PK_T_OFFSET], x, w, R + t[PK_T_OUT] * n);
    }
    for (i = 0; i < ndof; ++i) {
        double acc = 0.0;
        for (c = 0; c < PK_NCH; ++c) acc += m->K_pea[i * PK_NCH + c] * in->v_a[c];
        R[i] += acc;
    }
}

/* J_g += c_g dR/d(group g) for the groups g = q, qd, qdd with a non-NULL output. */
static void jacobians(const pk_model *m, const double *q, const double *qd, const double *qdd,
                      const pk_inputs *in, double *const *J, const double *cg)
{
    const int n = m->n, ndof = 2 * n;
    const double *blk[6];
    double mv[PK_MAX_MONO];
    int k, i;
    blocks_of(n, q, qd, qdd, blk);
    monomials(m, in, mv);
    for (k = 0; k < m->n_terms; ++k) {
        const int *t = m->terms + (size_t)k * PK_TERM_INTS;
        const int r = t[PK_T_ORDER];
        const double *x[3];
        const double w = mv[t[PK_T_MONO]];
        if (t[PK_T_OUT] == PK_OUT_TORQUE || w == 0.0 || r == 0) continue;
        for (i = 0; i < r; ++i) x[i] = blk[t[PK_T_ARG + i]];
        for (i = 0; i < r; ++i) {
            const int a = t[PK_T_ARG + i], g = a / 2, mult = t[PK_T_MULT + i];
            if (mult == 0 || J[g] == NULL || cg[g] == 0.0) continue;
            contract_open(n, n, r, i, m->coef + t[PK_T_OFFSET], x, w * mult * cg[g],
                          J[g] + (size_t)t[PK_T_OUT] * n * ndof + (a % 2) * n, ndof);
        }
    }
}

void pk_jacobians(const pk_model *m, const double *q, const double *qd, const double *qdd,
                  const pk_inputs *in, double *J_q, double *J_qd, double *J_qdd)
{
    const int ndof = 2 * m->n;
    double *J[3];
    const double cg[3] = {1.0, 1.0, 1.0};
    int g, i;
    J[0] = J_q;
    J[1] = J_qd;
    J[2] = J_qdd;
    for (g = 0; g < 3; ++g)
        if (J[g] != NULL)
            for (i = 0; i < ndof * ndof; ++i) J[g][i] = 0.0;
    jacobians(m, q, qd, qdd, in, J, cg);
}

void pk_tangent(const pk_model *m, const double *q, const double *qd, const double *qdd,
                const pk_inputs *in, double c_q, double c_qd, double c_qdd, double *T)
{
    const int ndof = 2 * m->n;
    double *J[3];
    const double cg[3] = {c_q, c_qd, c_qdd};
    int i;
    J[0] = J[1] = J[2] = T;
    for (i = 0; i < ndof * ndof; ++i) T[i] = 0.0;
    jacobians(m, q, qd, qdd, in, J, cg);
}

void pk_mass_matrix(const pk_model *m, const double *q, double *M)
{
    /* R is linear in qdd and its qdd terms involve q2 only: qd and qdd do not matter */
    double zero[PK_MAX_DOF];
    pk_inputs in;
    int i;
    memset(&in, 0, sizeof in);
    for (i = 0; i < 2 * m->n; ++i) zero[i] = 0.0;
    pk_tangent(m, q, zero, zero, &in, 0.0, 0.0, 1.0, M);
}

double pk_hub_torque(const pk_model *m, const double *q, const double *qd, const double *qdd,
                     const pk_inputs *in)
{
    const double *blk[6];
    double mv[PK_MAX_MONO], out = 0.0;
    int k, i;
    blocks_of(m->n, q, qd, qdd, blk);
    monomials(m, in, mv);
    for (k = 0; k < m->n_terms; ++k) {
        const int *t = m->terms + (size_t)k * PK_TERM_INTS;
        const double *x[4];
        if (t[PK_T_OUT] != PK_OUT_TORQUE || mv[t[PK_T_MONO]] == 0.0) continue;
        for (i = 0; i < t[PK_T_ORDER]; ++i) x[i] = blk[t[PK_T_ARG + i]];
        contract(m->n, 1, t[PK_T_ORDER], m->coef + t[PK_T_OFFSET], x, mv[t[PK_T_MONO]], &out);
    }
    return out;
}

/* -- outputs ------------------------------------------------------------------------------------------ */
double pk_tip_lateral(const pk_model *m, const double *q)
{
    double acc = 0.0;
    int a;
    for (a = 0; a < m->n; ++a) acc += m->P_tip[a] * q[m->n + a];
    return acc;
}

double pk_tip_axial(const pk_model *m, const double *q)
{
    const int n = m->n;
    const double *q2 = q + n;
    double s = 0.0, g = 0.0;
    int a, b;
    for (a = 0; a < n; ++a) s += m->P_tip[a] * q[a];
    for (a = 0; a < n; ++a) {
        double r = 0.0;
        for (b = 0; b < n; ++b) r += m->G_tip[a * n + b] * q2[b];
        g += q2[a] * r;
    }
    return s - 0.5 * g;
}

void pk_sensor_voltages(const pk_model *m, const double *q, double *v_s)
{
    int c, i;
    for (c = 0; c < PK_NCH; ++c) {
        double acc = 0.0;
        if (m->capacitance != 0.0) {
            for (i = 0; i < 2 * m->n; ++i) acc += m->K_pea[i * PK_NCH + c] * q[i];
            acc /= m->capacitance;
        }
        v_s[c] = acc;
    }
}

/* -- hub profiles (fmu_plant/hub.py) --------------------------------------------------------------------- */
int pk_hub_check(const pk_hub *hub, char *msg, size_t msg_len)
{
    if (hub->profile < PK_PROFILE_SMOOTH || hub->profile > PK_PROFILE_CONSTANT) {
        set_msg(msg, msg_len, "spinup_profile %d is not accepted; accepted: 0 (smooth), 1 (ramp), 2 (constant)",
                hub->profile);
        return PK_EINPUT;
    }
    if (!(isfinite(hub->t_spinup) && hub->t_spinup > 0.0)) {
        set_msg(msg, msg_len, "t_spinup = %g is not accepted; accepted: (0, inf) s", hub->t_spinup);
        return PK_EINPUT;
    }
    if (!isfinite(hub->omega)) {
        set_msg(msg, msg_len, "omega = %g is not accepted; accepted: a finite number in rad/s", hub->omega);
        return PK_EINPUT;
    }
    return PK_OK;
}

int pk_hub_breakpoints(const pk_hub *hub, double *times)
{
    if (hub->profile != PK_PROFILE_RAMP) return 0;
    times[0] = 0.0;
    times[1] = hub->t_spinup;
    return 2;
}

void pk_hub_motion(const pk_hub *hub, double t, int left, double *theta, double *Omega, double *Omega_dot)
{
    const double omega = hub->omega, T = hub->t_spinup, pi = 3.14159265358979323846;
    if (hub->profile == PK_PROFILE_CONSTANT) {
        *theta = omega * (t > 0.0 ? t : 0.0);
        *Omega = omega;
        *Omega_dot = 0.0;
        return;
    }
    if (t < 0.0 || (left && t == 0.0)) {
        *theta = *Omega = *Omega_dot = 0.0;
        return;
    }
    if (hub->profile == PK_PROFILE_SMOOTH) {
        if (t < T) {
            const double a = 2.0 * pi * t / T;
            *Omega = omega * (t / T - sin(a) / (2.0 * pi));
            *Omega_dot = omega / T * (1.0 - cos(a));
            *theta = omega * (t * t / (2.0 * T) + (cos(a) - 1.0) * T / (4.0 * (pi * pi)));
            return;
        }
    } else if (t < T || (left && t == T)) { /* ramp */
        *theta = omega * t * t / (2.0 * T);
        *Omega = omega * t / T;
        *Omega_dot = omega / T;
        return;
    }
    *theta = omega * (T / 2.0 + (t - T));
    *Omega = omega;
    *Omega_dot = 0.0;
}

/* -- dense linear algebra (ndof <= PK_MAX_DOF) ------------------------------------------------------------- */
/* LU with partial pivoting in place; 0 if singular. */
static int lu_factor(int m, double *A, int *piv)
{
    int i, j, k;
    for (k = 0; k < m; ++k) {
        int p = k;
        double big = fabs(A[k * m + k]);
        for (i = k + 1; i < m; ++i)
            if (fabs(A[i * m + k]) > big) big = fabs(A[i * m + k]), p = i;
        piv[k] = p;
        if (big == 0.0 || !isfinite(big)) return 0;
        if (p != k)
            for (j = 0; j < m; ++j) {
                double tmp = A[k * m + j];
                A[k * m + j] = A[p * m + j];
                A[p * m + j] = tmp;
            }
        for (i = k + 1; i < m; ++i) {
            const double f = A[i * m + k] / A[k * m + k];
            A[i * m + k] = f;
            for (j = k + 1; j < m; ++j) A[i * m + j] -= f * A[k * m + j];
        }
    }
    return 1;
}

static void lu_solve(int m, const double *LU, const int *piv, const double *b, double *x)
{
    int i, j;
    for (i = 0; i < m; ++i) x[i] = b[i];
    for (i = 0; i < m; ++i) {
        const int p = piv[i];
        if (p != i) {
            double tmp = x[i];
            x[i] = x[p];
            x[p] = tmp;
        }
    }
    for (i = 0; i < m; ++i)
        for (j = 0; j < i; ++j) x[i] -= LU[i * m + j] * x[j];
    for (i = m - 1; i >= 0; --i) {
        for (j = i + 1; j < m; ++j) x[i] -= LU[i * m + j] * x[j];
        x[i] /= LU[i * m + i];
    }
}

static double dot(int m, const double *a, const double *b)
{
    double s = 0.0;
    int i;
    for (i = 0; i < m; ++i) s += a[i] * b[i];
    return s;
}

/* -- Newmark / Newton -------------------------------------------------------------------------------------- */
void pk_newmark_init(const pk_model *m, pk_newmark *s, double t0, const double *q0, const double *qd0)
{
    const int ndof = 2 * m->n;
    int i;
    memset(s, 0, sizeof *s);
    s->beta = 0.25;
    s->gamma = 0.5;
    s->rtol = 1e-10;
    s->atol = 1e-15 * m->L;
    s->max_iter = 25;
    s->t = t0;
    for (i = 0; i < ndof; ++i) {
        s->q[i] = q0 ? q0[i] : 0.0;
        s->qd[i] = qd0 ? qd0[i] : 0.0;
    }
}

int pk_consistent_acceleration(const pk_model *m, const double *q, const double *qd, const pk_inputs *in,
                               double *qdd, char *msg, size_t msg_len)
{
    const int ndof = 2 * m->n;
    double zero[PK_MAX_DOF] = {0.0}, f[PK_MAX_DOF], M[PK_MAX_DOF * PK_MAX_DOF];
    int piv[PK_MAX_DOF], i;
    for (i = 0; i < ndof; ++i) zero[i] = 0.0;
    pk_residual(m, q, qd, zero, in, f);
    for (i = 0; i < ndof; ++i) f[i] = -f[i];
    pk_mass_matrix(m, q, M);
    if (!lu_factor(ndof, M, piv)) {
        set_msg(msg, msg_len, "the mass matrix is singular or non-finite; no consistent acceleration");
        return PK_EDIVERGED;
    }
    lu_solve(ndof, M, piv, f, qdd);
    return PK_OK;
}

int pk_newmark_restart(const pk_model *m, pk_newmark *s, const pk_inputs *in, char *msg, size_t msg_len)
{
    int c;
    for (c = 0; c < PK_NCH; ++c) s->v_a[c] = in->v_a[c];
    s->has_tangent = 0;
    return pk_consistent_acceleration(m, s->q, s->qd, in, s->qdd, msg, msg_len);
}

/* damping_part = exact tangent at (q, qd, a) minus M(q): gamma h dR/dqd + beta h^2 dR/dq */
static void refresh_tangent(const pk_model *m, pk_newmark *s, const double *q, const double *qd, const double *a,
                            const pk_inputs *in, double h)
{
    pk_tangent(m, q, qd, a, in, s->beta * h * h, s->gamma * h, 0.0, s->damping_part);
    s->has_tangent = 1;
    s->tangent_h = h;
    s->tangent_updates += 1;
}

/* LU of M(q) + damping_part */
static int factor_tangent(const pk_model *m, const pk_newmark *s, const double *q, double *LU, int *piv)
{
    const int ndof = 2 * m->n;
    int i;
    pk_mass_matrix(m, q, LU);
    for (i = 0; i < ndof * ndof; ++i) LU[i] += s->damping_part[i];
    return lu_factor(ndof, LU, piv);
}

static int check_state(const pk_model *m, const pk_newmark *s, char *msg, size_t msg_len)
{
    const int ndof = 2 * m->n;
    double lat, ax;
    if (!isfinite(dot(ndof, s->q, s->q) + dot(ndof, s->qd, s->qd))) {
        set_msg(msg, msg_len, "state became non-finite at t = %.6g s", s->t);
        return PK_EDIVERGED;
    }
    lat = pk_tip_lateral(m, s->q);
    ax = pk_tip_axial(m, s->q);
    if (!(fabs(lat) <= m->L && fabs(ax) <= m->L)) {
        set_msg(msg, msg_len,
                "deflection larger than the pipe at t = %.6g s: tip_lateral = %.4g m, tip_axial = %.4g m, L = %g m",
                s->t, lat, ax, m->L);
        return PK_EDIVERGED;
    }
    return PK_OK;
}

int pk_newmark_substep(const pk_model *m, pk_newmark *s, double h, const pk_inputs *start,
                       const pk_inputs *end, char *msg, size_t msg_len)
{
    const int ndof = 2 * m->n;
    double q_pred[PK_MAX_DOF], qd_pred[PK_MAX_DOF], a[PK_MAX_DOF], q1[PK_MAX_DOF], qd1[PK_MAX_DOF];
    double r[PK_MAX_DOF], da[PK_MAX_DOF], inc[PK_MAX_DOF], LU[PK_MAX_DOF * PK_MAX_DOF];
    int piv[PK_MAX_DOF], i, c, it, refreshed = 0, have_prev = 0, jumped = 0, rc;
    double t1, bh2, gh, prev = 0.0, dq = 0.0, tol = 0.0;

    if (!(isfinite(h) && h > 0.0)) {
        set_msg(msg, msg_len, "step size h = %.17g is not accepted; accepted: a finite number > 0 s", h);
        return PK_EINPUT;
    }
    /* _restart_if_inputs_jumped: qdd consistent with the forcing at the step start */
    if (start != NULL) {
        pk_inputs st = *start;
        for (c = 0; c < PK_NCH; ++c) st.v_a[c] = end->v_a[c];
        rc = pk_consistent_acceleration(m, s->q, s->qd, &st, s->qdd, msg, msg_len);
        if (rc != PK_OK) return rc;
    } else {
        for (c = 0; c < PK_NCH; ++c) jumped |= end->v_a[c] != s->v_a[c];
        if (jumped) { /* qdd -= M(q)^-1 K_pea (v - v_a) */
            double kv[PK_MAX_DOF] = {0.0}, dqdd[PK_MAX_DOF];
            pk_mass_matrix(m, s->q, LU);
            if (!lu_factor(ndof, LU, piv)) {
                set_msg(msg, msg_len, "the mass matrix is singular or non-finite at t = %.6g s", s->t);
                return PK_EDIVERGED;
            }
            for (i = 0; i < ndof; ++i) {
                kv[i] = 0.0;
                for (c = 0; c < PK_NCH; ++c) kv[i] += m->K_pea[i * PK_NCH + c] * (end->v_a[c] - s->v_a[c]);
            }
            lu_solve(ndof, LU, piv, kv, dqdd);
            for (i = 0; i < ndof; ++i) s->qdd[i] = s->qdd[i] - dqdd[i];
        }
    }
    for (c = 0; c < PK_NCH; ++c) s->v_a[c] = end->v_a[c];

    t1 = s->t + h;
    bh2 = s->beta * h * h;
    gh = s->gamma * h;
    for (i = 0; i < ndof; ++i) {
        q_pred[i] = s->q[i] + h * s->qd[i] + (0.5 - s->beta) * h * h * s->qdd[i];
        qd_pred[i] = s->qd[i] + (1.0 - s->gamma) * h * s->qdd[i];
        a[i] = s->qdd[i];
    }
    for (i = 0; i < ndof; ++i) {
        q1[i] = q_pred[i] + bh2 * a[i];
        qd1[i] = qd_pred[i] + gh * a[i];
    }
    if (!s->has_tangent || fabs(h - s->tangent_h) > 1e-9 * h) refresh_tangent(m, s, q1, qd1, a, end, h);
    if (!factor_tangent(m, s, q1, LU, piv)) {
        set_msg(msg, msg_len, "Newton iteration produced a non-finite state in the step to t = %.6g s", t1);
        return PK_EDIVERGED;
    }
    for (it = 1; it <= s->max_iter; ++it) {
        for (i = 0; i < ndof; ++i) {
            q1[i] = q_pred[i] + bh2 * a[i];
            qd1[i] = qd_pred[i] + gh * a[i];
        }
        pk_residual(m, q1, qd1, a, end, r);
        lu_solve(ndof, LU, piv, r, da);
        for (i = 0; i < ndof; ++i) a[i] = a[i] - da[i];
        s->newton_iterations += 1;
        dq = bh2 * sqrt(dot(ndof, da, da));
        if (!isfinite(dq)) {
            set_msg(msg, msg_len, "Newton iteration produced a non-finite state in the step to t = %.6g s", t1);
            return PK_EDIVERGED;
        }
        for (i = 0; i < ndof; ++i) inc[i] = q1[i] - s->q[i];
        tol = s->atol + s->rtol * sqrt(dot(ndof, inc, inc));
        /* below the round-off of q itself no iteration can do better (steady states) */
        if (dq <= fmax(1e-3 * tol, 64 * PK_EPS * sqrt(dot(ndof, q1, q1)))) break;
        if (have_prev) {
            const double theta = dq / prev;
            if (theta < 0.5 && theta / (1.0 - theta) * dq <= tol) break;
            if (theta > 1e-2 && !refreshed) { /* slow: exact tangent at the current iterate */
                for (i = 0; i < ndof; ++i) {
                    q1[i] = q_pred[i] + bh2 * a[i];
                    qd1[i] = qd_pred[i] + gh * a[i];
                }
                refresh_tangent(m, s, q1, qd1, a, end, h);
                if (!factor_tangent(m, s, q1, LU, piv)) {
                    set_msg(msg, msg_len, "Newton iteration produced a non-finite state in the step to t = %.6g s",
                            t1);
                    return PK_EDIVERGED;
                }
                refreshed = 1;
                have_prev = 0;
                continue;
            }
        }
        prev = dq;
        have_prev = 1;
    }
    if (it > s->max_iter) {
        set_msg(msg, msg_len,
                "Newton iterations did not converge in the step to t = %.6g s (last correction %.3g m, "
                "tolerance %.3g m)", t1, dq, tol);
        return PK_EDIVERGED;
    }
    if (it >= 3) { /* the C, K part of the tangent has aged (hub speed, deflection): refresh soon */
        s->slow_steps += 1;
        if (s->slow_steps >= 8) {
            s->has_tangent = 0;
            s->slow_steps = 0;
        }
    }
    s->t = t1;
    for (i = 0; i < ndof; ++i) {
        s->q[i] = q_pred[i] + bh2 * a[i];
        s->qd[i] = qd_pred[i] + gh * a[i];
        s->qdd[i] = a[i];
    }
    return check_state(m, s, msg, msg_len);
}

static int check_voltages(const pk_model *m, const double *v, char *msg, size_t msg_len)
{
    const double limit = m->v_max * (1 + 1e-12);
    int c;
    for (c = 0; c < PK_NCH; ++c) {
        if (!isfinite(v[c])) {
            set_msg(msg, msg_len, "v_a[%d] = %g is not accepted; accepted: a finite voltage in [-v_max, v_max] = "
                    "[%g, %g] V", c + 1, v[c], -m->v_max, m->v_max);
            return PK_EINPUT;
        }
    }
    for (c = 0; c < PK_NCH; ++c) {
        if (fabs(v[c]) > limit) {
            set_msg(msg, msg_len, "v_a[%d] = %g V is not accepted; accepted: [-v_max, v_max] = [%g, %g] V", c + 1,
                    v[c], -m->v_max, m->v_max);
            return PK_EINPUT;
        }
    }
    return PK_OK;
}

/* _step of Integrator.step with the profile: the hub at the step end (left limit), a restart at t if t
 * is a breakpoint */
static int profile_substep(const pk_model *m, const pk_hub *hub, pk_newmark *s, double h, const pk_inputs *flow,
                           const double *bp, int nb, char *msg, size_t msg_len)
{
    pk_inputs start = *flow, end = *flow;
    double theta;
    int k, at_break = 0;
    for (k = 0; k < nb; ++k) at_break |= s->t == bp[k];
    if (at_break) pk_hub_motion(hub, s->t, 0, &theta, &start.Omega, &start.Omega_dot);
    pk_hub_motion(hub, s->t + h, 1, &theta, &end.Omega, &end.Omega_dot);
    return pk_newmark_substep(m, s, h, at_break ? &start : NULL, &end, msg, msg_len);
}

int pk_newmark_step(const pk_model *m, const pk_hub *hub, pk_newmark *s, double h, const pk_inputs *flow,
                    char *msg, size_t msg_len)
{
    double bp[2], t_end, snap;
    int nb, k, rc;
    if (!(isfinite(h) && h > 0.0)) {
        set_msg(msg, msg_len, "step size h = %.17g is not accepted; accepted: a finite number > 0 s", h);
        return PK_EINPUT;
    }
    rc = check_voltages(m, flow->v_a, msg, msg_len);
    if (rc != PK_OK) return rc;
    nb = pk_hub_breakpoints(hub, bp);
    t_end = s->t + h;
    snap = 1e-9 * h; /* times this close to a breakpoint are taken as the breakpoint itself */
    for (k = 0; k < nb; ++k) {
        const double tb = bp[k];
        if (fabs(s->t - tb) <= snap) {
            s->t = tb;
        } else if (fabs(t_end - tb) <= snap) {
            t_end = tb;
        } else if (s->t < tb && tb < t_end) {
            rc = profile_substep(m, hub, s, tb - s->t, flow, bp, nb, msg, msg_len);
            if (rc != PK_OK) return rc;
            s->t = tb; /* land exactly on the breakpoint */
        }
    }
    rc = profile_substep(m, hub, s, t_end - s->t, flow, bp, nb, msg, msg_len);
    if (rc != PK_OK) return rc;
    s->t = t_end;
    return PK_OK;
}

int pk_newmark_advance(const pk_model *m, const pk_hub *hub, pk_newmark *s, double t_end, double h_max,
                       const pk_inputs *flow, char *msg, size_t msg_len)
{
    const double span = t_end - s->t;
    double h, k_real;
    long k, i;
    int rc;
    if (!isfinite(span) || span < 0) {
        set_msg(msg, msg_len, "end time %.17g is before the current time %.17g", t_end, s->t);
        return PK_EINPUT;
    }
    if (!(isfinite(h_max) && h_max > 0.0)) {
        set_msg(msg, msg_len, "h_max = %.17g is not accepted; accepted: a finite number > 0 s", h_max);
        return PK_EINPUT;
    }
    if (span == 0) return PK_OK;
    k_real = ceil(span / h_max - 1e-9);
    k = k_real < 1.0 ? 1 : (long)k_real;
    h = span / (double)k;
    for (i = 0; i < k; ++i) {
        rc = pk_newmark_step(m, hub, s, h, flow, msg, msg_len);
        if (rc != PK_OK) return rc;
    }
    return PK_OK;
}
