/* SensorController: the default law (feedforward.h) on a Kalman estimate from the sensor voltages v_s and the hub
 * motion (fmu_controller/observer.py SensorBasedLaw, ported with the same operations in the same order).
 *
 * Nominal model about q = 0 (model_config.h: M, M^-1, K_pea, H, and the coefficients of K, P, C as polynomials in
 * the run-time U and damping_beta, per piezo_stiffness; harness/packaging/native_controller.py):
 *     M qdd + C(Om) qd + K(Om, Omd) q = P(Om, Omd) - K_pea v_a + B d,   v_s = H q
 * with the disturbance states d = [delta_rho_fluid, delta_m_tip, kappa] (constant relative model errors):
 *     B d = delta_rho_fluid P_rho(Om, Omd) + delta_m_tip P_mtip(Om, Omd) - kappa K_el q_s
 *     P_par(Om, Omd) = P_par0 + Om P_par1 + Om^2 P_par2 + Omd P_par3   (OB_PPAR, polynomial in U)
 *     K_el = the U^0 term of K0 (QS_K[s][0][0]), the elastic stiffness, and q_s the default law's quasi-static
 *     state of this step (FFEval q_s)
 * Per step, with z = [q, qd, d] (2m + 3), m = 2n:
 *     update:  S = H' P^- H'^T + diag(sigma_s^2 + (sigma_rel v_s)^2),  K = (S^-1 H' P^-)^T,
 *              z = z^- + K (v_s - H' z^-), d projected on [-D_RANGE, D_RANGE],  P = sym(P^- - K H' P^-)
 *     law:     v_a = the default law on (q, qd)
 *     predict: (F, G) of one Newmark step (average acceleration) of length h with the hub, v_a and B d held,
 *              computed here because they depend on Omega(t), Omega_dot(t), U, damping_beta;
 *              [q, qd]^- = F [q, qd] + G (P - K_pea v_a) + G B d,  d^- = d,
 *              P^- = Fa P Fa^T + sigma_f^2 [G G^T, 0; 0, 0],  Fa = [[F, G B], [0, I]]
 * The initial covariance uses sigma_q0 = 1e-8 m (observer.py's default; not a parameter of the Python FMU either)
 * and sigma_rho_fluid^2, sigma_m_tip^2, sigma_stiffness^2 (the disturbances).
 */
#include "feedforward.h"

#define NQ (2 * NDOF)    /* q, qd */
#define ND 3             /* disturbance states: delta_rho_fluid, delta_m_tip, kappa (observer.py N_DIST) */
#define NX (NQ + ND)
static const double D_RANGE[ND] = {1.0, 1.0, 0.5}; /* range of the disturbance states (observer.py D_RANGE) */
#define SIGMA_Q0 1e-8

typedef struct {
    FFState law;
    double t, t0, x_pred[NX], P_pred[NX * NX];
} Core;

static void reset(Core* s, const double* values, double t0)
{
    ff_reset(&s->law, values, t0);
    s->t = s->t0 = t0;
    for (int i = 0; i < NX; i++) s->x_pred[i] = 0.0;
    for (int i = 0; i < NX * NX; i++) s->P_pred[i] = 0.0;
    double a = SIGMA_Q0 * SIGMA_Q0, b = (SIGMA_Q0 / 0.1) * (SIGMA_Q0 / 0.1);
    for (int i = 0; i < NDOF; i++) s->P_pred[i * NX + i] = a, s->P_pred[(NDOF + i) * NX + NDOF + i] = b;
    double sd[ND] = {values[VR_sigma_rho_fluid], values[VR_sigma_m_tip], values[VR_sigma_stiffness]};
    for (int k = 0; k < ND; k++) s->P_pred[(NQ + k) * NX + NQ + k] = sd[k] * sd[k];
}

/* C = A B (A: n x k, B: k x r, row-major; C distinct from A and B) */
static void matmul(const double* A, const double* B, double* C, int n, int k, int r)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < r; j++) {
            double x = 0.0;
            for (int l = 0; l < k; l++) x += A[i * k + l] * B[l * r + j];
            C[i * r + j] = x;
        }
}

/* the Kalman update at the current time: x, P (observer.py _update) */
static int update(const Core* s, const double* values, double* x, double* P)
{
    int st = ff_stiff(values);
    const double(*H)[NDOF] = OB_H[st];
    double HP[N_CHANNELS * NX], S[N_CHANNELS * N_CHANNELS], Kt[N_CHANNELS * NX], r[N_CHANNELS];
    const double* Pp = s->P_pred;
    for (int c = 0; c < N_CHANNELS; c++)
        for (int j = 0; j < NX; j++) {
            double v = 0.0;
            for (int a = 0; a < NDOF; a++) v += H[c][a] * Pp[a * NX + j];
            HP[c * NX + j] = v;
        }
    double ss = values[VR_sigma_s], sr = values[VR_sigma_rel];
    for (int c = 0; c < N_CHANNELS; c++) {
        double vs = values[VR_v_s[c]], hx = 0.0;
        for (int d = 0; d < N_CHANNELS; d++) {
            double v = 0.0;
            for (int a = 0; a < NDOF; a++) v += HP[c * NX + a] * H[d][a];
            S[c * N_CHANNELS + d] = v;
        }
        S[c * N_CHANNELS + c] += ss * ss + (sr * vs) * (sr * vs);
        for (int a = 0; a < NDOF; a++) hx += H[c][a] * s->x_pred[a];
        r[c] = vs - hx;
    }
    for (int i = 0; i < N_CHANNELS * NX; i++) Kt[i] = HP[i];
    if (!dense_solve(S, Kt, N_CHANNELS, NX)) return 1; /* Kt = S^-1 H' P^- = K^T */
    for (int i = 0; i < NX; i++) {
        double v = 0.0;
        for (int c = 0; c < N_CHANNELS; c++) v += Kt[c * NX + i] * r[c];
        x[i] = s->x_pred[i] + v;
        if (i >= NQ) x[i] = fmin(fmax(x[i], -D_RANGE[i - NQ]), D_RANGE[i - NQ]); /* projection (observer.py) */
    }
    double Q[NX * NX];
    for (int i = 0; i < NX; i++)
        for (int j = 0; j < NX; j++) {
            double v = 0.0;
            for (int c = 0; c < N_CHANNELS; c++) v += Kt[c * NX + i] * HP[c * NX + j];
            Q[i * NX + j] = Pp[i * NX + j] - v;
        }
    for (int i = 0; i < NX; i++)
        for (int j = 0; j < NX; j++) P[i * NX + j] = 0.5 * (Q[i * NX + j] + Q[j * NX + i]);
    return 0;
}

/* (F, G) of one Newmark step of length h (observer.py NominalDynamics.step_map); also the load P(Om, Omd) */
static int step_map(const double* values, double Om, double Omd, double h, double* F, double* G, double* load)
{
    int st = ff_stiff(values);
    double U = values[VR_U], beta = values[VR_damping_beta];
    double K[NDOF * NDOF], C[NDOF * NDOF], T[NDOF * NDOF], A[NDOF * NDOF];
    ff_stiffness(values, Om, Omd, K, load);
    for (int a = 0; a < NDOF; a++)
        for (int b = 0; b < NDOF; b++) {
            double c[2];
            for (int i = 0; i < 2; i++)
                c[i] = OB_C[st][0][i][a][b] + U * OB_C[st][1][i][a][b] + U * U * OB_C[st][2][i][a][b] +
                       beta * OB_CB[st][i][a][b];
            C[a * NDOF + b] = c[0] + Om * c[1];
        }
    for (int a = 0; a < NDOF; a++)
        for (int b = 0; b < NDOF; b++) {
            A[a * NDOF + b] = OB_M[st][a][b] + 0.5 * h * C[a * NDOF + b] + 0.25 * h * h * K[a * NDOF + b];
            T[a * NDOF + b] = a == b ? 1.0 : 0.0;
        }
    if (!dense_solve(A, T, NDOF, NDOF)) return 1; /* T = (M + h/2 C + h^2/4 K)^-1 */
    const double* Mi = &OB_MINV[st][0][0];
    double A0x[NDOF * NDOF], A0v[NDOF * NDOF], E[NDOF * NDOF], W[NDOF * NDOF], R[NDOF * NDOF];
    double A1x[NDOF * NDOF], A1v[NDOF * NDOF], A1f[NDOF * NDOF];
    matmul(Mi, K, A0x, NDOF, NDOF, NDOF);
    matmul(Mi, C, A0v, NDOF, NDOF, NDOF);
    for (int i = 0; i < NDOF * NDOF; i++) {
        A0x[i] = -A0x[i], A0v[i] = -A0v[i];
        E[i] = C[i] * (0.5 * h) + K[i] * (0.25 * h * h);
    }
    matmul(E, A0x, W, NDOF, NDOF, NDOF);
    for (int i = 0; i < NDOF * NDOF; i++) R[i] = -K[i] - W[i];
    matmul(T, R, A1x, NDOF, NDOF, NDOF);
    matmul(E, A0v, W, NDOF, NDOF, NDOF);
    for (int i = 0; i < NDOF * NDOF; i++) R[i] = -C[i] - K[i] * h - W[i];
    matmul(T, R, A1v, NDOF, NDOF, NDOF);
    matmul(E, Mi, W, NDOF, NDOF, NDOF);
    for (int i = 0; i < NDOF * NDOF; i++) R[i] = (i % (NDOF + 1) == 0 ? 1.0 : 0.0) - W[i];
    matmul(T, R, A1f, NDOF, NDOF, NDOF);
    for (int a = 0; a < NDOF; a++)
        for (int b = 0; b < NDOF; b++) {
            int k = a * NDOF + b;
            double I = a == b ? 1.0 : 0.0, sx = A0x[k] + A1x[k], sv = A0v[k] + A1v[k], sf = Mi[k] + A1f[k];
            F[a * NQ + b] = I + 0.25 * h * h * sx;
            F[a * NQ + NDOF + b] = h * I + 0.25 * h * h * sv;
            F[(NDOF + a) * NQ + b] = 0.5 * h * sx;
            F[(NDOF + a) * NQ + NDOF + b] = I + 0.5 * h * sv;
            G[a * NDOF + b] = 0.25 * h * h * sf;
            G[(NDOF + a) * NDOF + b] = 0.5 * h * sf;
        }
    return 0;
}

static int initialize(void* core, const double* values, double t0, char* msg)
{
    if (ff_check(values, msg)) return 1;
    reset((Core*)core, values, t0);
    return 0;
}

static int singular(char* msg, const char* what)
{
    snprintf(msg, FMU_MSG, "the observer's %s is singular", what);
    return 1;
}

static int step(void* core, const double* values, double t, double h, char* msg)
{
    Core* s = (Core*)core;
    double x[NX], P[NX * NX], Om = values[VR_Omega], Omd = values[VR_Omega_dot], t_new = t + h;
    FFEval e;
    if (update(s, values, x, P)) return singular(msg, "innovation covariance");
    if (ff_evaluate(&s->law, values, x, x + NDOF, Om, Omd, &e) ||
        ff_advance(&s->law, values, t_new, x, x + NDOF, Om, Omd))
        return singular(msg, "quasi-static stiffness K(Omega, Omega_dot)");
    double dt = t_new - s->t;
    if (dt > 0.0) {
        double F[NQ * NQ], G[NQ * NDOF], B[NDOF * ND], GB[NQ * ND], Fa[NX * NX];
        double load[NDOF], f[NDOF], FP[NX * NX];
        if (step_map(values, Om, Omd, dt, F, G, load)) return singular(msg, "Newmark matrix");
        int st = ff_stiff(values);
        double U = values[VR_U];
        for (int a = 0; a < NDOF; a++) {
            double v = 0.0, p[4], kq = 0.0;
            for (int c = 0; c < N_CHANNELS; c++) v += QS_KPEA[st][a][c] * e.v[c];
            f[a] = load[a] - v;
            /* the disturbances' generalised force B d (observer.py _disturbance_map): the load's sensitivities to
             * the uncertain parameters, and -K_el q_s with K_el the U^0 term of K0 and q_s the law's quasi-static
             * state */
            for (int k = 0; k < ND - 1; k++) {
                for (int i = 0; i < 4; i++)
                    p[i] = OB_PPAR[st][0][k][i][a] + U * OB_PPAR[st][1][k][i][a] + U * U * OB_PPAR[st][2][k][i][a];
                B[a * ND + k] = p[0] + Om * p[1] + (Om * Om) * p[2] + Omd * p[3];
            }
            for (int b = 0; b < NDOF; b++) kq += QS_K[st][0][0][a][b] * e.q_s[b];
            B[a * ND + ND - 1] = -kq;
        }
        matmul(G, B, GB, NQ, NDOF, ND);
        const double* d = x + NQ;
        for (int i = 0; i < NQ; i++) {
            double v = 0.0, w = 0.0, u = 0.0;
            for (int j = 0; j < NQ; j++) v += F[i * NQ + j] * x[j];
            for (int j = 0; j < NDOF; j++) w += G[i * NDOF + j] * f[j];
            for (int k = 0; k < ND; k++) u += GB[i * ND + k] * d[k];
            s->x_pred[i] = v + w + u;
        }
        for (int k = 0; k < ND; k++) s->x_pred[NQ + k] = d[k];
        /* Fa = [[F, G B], [0, I]] */
        for (int i = 0; i < NX; i++)
            for (int j = 0; j < NX; j++)
                Fa[i * NX + j] = i < NQ ? (j < NQ ? F[i * NQ + j] : GB[i * ND + j - NQ]) : (i == j ? 1.0 : 0.0);
        double sf2 = values[VR_sigma_f] * values[VR_sigma_f];
        matmul(Fa, P, FP, NX, NX, NX);
        for (int i = 0; i < NX; i++)
            for (int j = 0; j < NX; j++) {
                double v = 0.0, w = 0.0;
                for (int l = 0; l < NX; l++) v += FP[i * NX + l] * Fa[j * NX + l];
                if (i < NQ && j < NQ)
                    for (int l = 0; l < NDOF; l++) w += (G[i * NDOF + l] * sf2) * G[j * NDOF + l];
                s->P_pred[i * NX + j] = v + w;
            }
    }
    s->t = t_new;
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
    double x[NX], P[NX * NX];
    FFEval e;
    if (update(s, values, x, P)) return singular(msg, "innovation covariance");
    if (ff_evaluate(&s->law, values, x, x + NDOF, values[VR_Omega], values[VR_Omega_dot], &e))
        return singular(msg, "quasi-static stiffness K(Omega, Omega_dot)");
    for (int c = 0; c < N_CHANNELS; c++) values[VR_v_a[c]] = e.v[c];
    return 0;
}

const fmu_model FMU_MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, sizeof(Core),
                             NULL, NULL, initialize, step, outputs};
