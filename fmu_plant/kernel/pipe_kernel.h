/* pipe_kernel.h -- compiled plant kernel of the rotating fluid-conveying pipe (pipe-cosim, issue 10).
 *
 * Pure C99 with libm only: no globals, no allocation, no printing, reentrant. Errors come back as a
 * status code (PK_OK, PK_EINPUT, PK_EDIVERGED) plus a message written into a caller's buffer.
 *
 * The residual of fmu_plant/model.py,
 *
 *     R(q, qd, qdd) = M(q) qdd + f(q, qd; Omega, Omega_dot, U, ...) + K_pea v_a,
 *
 * is a polynomial of degree <= 3 in (q, qd, qdd). fmu_plant/kernel/tensors.py computes, once per
 * parameter set, its coefficients as a list of multilinear TERMS from the model's quadrature tables:
 *
 *     R[out block] += mono(scalars) * sum T[o, a, b, c] x_a y_b z_c      (order 0..3 arguments)
 *
 * where x, y, z are blocks of the state (q1, q2, q1d, q2d, q1dd, q2dd, n entries each) and mono is a
 * product of powers of the runtime scalars (Omega, Omega_dot, U, U_dot, F_tip, damping_beta). No
 * spatial quadrature runs inside a step. Exact Jacobians follow from the same tensors. The hub torque
 * output (a polynomial of degree 4: dH/dt of the angular momentum and the end terms) is stored the same
 * way, with terms of up to four arguments.
 *
 * Matrices are row-major, ndof x ndof with ndof = 2 n; q = [q1 (n), q2 (n)].
 */
#ifndef PIPE_KERNEL_H
#define PIPE_KERNEL_H

#include <stddef.h>

#define PK_VERSION 1
#define PK_MAX_MODES 20
#define PK_MAX_DOF (2 * PK_MAX_MODES)
#define PK_NCH 2          /* voltage channels: layer on the +j side, layer on the -j side */
#define PK_NSCALARS 6     /* runtime scalars a term's monomial is made of (PK_S_*) */
#define PK_TERM_INTS 12   /* ints per term record (PK_T_*) */
#define PK_MAX_MONO 64    /* monomials per model */
#define PK_MSG_LEN 256    /* a message buffer of this size always suffices */

/* status codes */
enum { PK_OK = 0, PK_EINPUT = 1, PK_EDIVERGED = 2 };

/* runtime scalars (index into a monomial's exponent row) */
enum { PK_S_OMEGA = 0, PK_S_OMEGA_DOT = 1, PK_S_U = 2, PK_S_U_DOT = 3, PK_S_F_TIP = 4, PK_S_DAMPING = 5 };

/* argument blocks of a term */
enum { PK_Q1 = 0, PK_Q2 = 1, PK_Q1D = 2, PK_Q2D = 3, PK_Q1DD = 4, PK_Q2DD = 5 };

/* output blocks of a term: rows of q1 (axial equations), rows of q2 (lateral), the scalar hub torque */
enum { PK_OUT_Q1 = 0, PK_OUT_Q2 = 1, PK_OUT_TORQUE = 2 };

/* fields of a term record: terms[k * PK_TERM_INTS + PK_T_*] */
enum {
    PK_T_OUT = 0,    /* output block (PK_OUT_*) */
    PK_T_ORDER = 1,  /* number r of arguments: 0..3 (0..4 for the hub torque) */
    PK_T_ARG = 2,    /* 4 entries: argument blocks (PK_Q1 ...), sorted ascending, unused = -1 */
    PK_T_MULT = 6,   /* 4 entries: m at the first of m equal arguments (tensor symmetrised over them), else 0 */
    PK_T_MONO = 10,  /* index of the scalar monomial */
    PK_T_OFFSET = 11 /* offset of the tensor in coef: dim(out) x n^r doubles, row-major, output index first */
};

/* hub spin-up profiles (fmu_plant/hub.py) */
enum { PK_PROFILE_SMOOTH = 0, PK_PROFILE_RAMP = 1, PK_PROFILE_CONSTANT = 2 };

/* Model data: sizes and coefficient tensors of one parameter set (written by tensors.py, or compiled in
 * from the C initialiser that fmu_plant/kernel/source.py emits). The pointed-to data are never written;
 * the scalars after `coef` may be changed by the owner of a copy (tunable parameters). */
typedef struct pk_model {
    int n;               /* trial functions per coordinate; ndof = 2 n, 1 <= n <= PK_MAX_MODES */
    int n_terms;
    const int *terms;    /* n_terms x PK_TERM_INTS */
    int n_mono;
    const int *mono;     /* n_mono x PK_NSCALARS exponents */
    int n_coef;
    const double *coef;  /* all term tensors */
    const double *K_pea; /* ndof x PK_NCH: electromechanical coupling (R += K_pea v_a) */
    const double *P_tip; /* n: trial functions at x = L */
    const double *G_tip; /* n x n: int_0^L phi' phi'^T dx */
    double L;            /* pipe length (m): divergence check, tolerance scale */
    double capacitance;  /* one layer (F); 0 without a patch (sensor voltages are then 0) */
    double U;            /* flow velocity of the parameter set (m/s), what a caller passes by default */
    double damping_beta; /* stiffness-proportional damping (s), enters as the scalar PK_S_DAMPING */
    double v_max;        /* voltage limit of a layer (V) */
} pk_model;

/* Scalars at one instant: hub, flow, tip force and the actuator voltages. */
typedef struct pk_inputs {
    double Omega;        /* hub speed (rad/s) */
    double Omega_dot;    /* hub acceleration (rad/s^2) */
    double U;            /* flow velocity (m/s) */
    double U_dot;        /* its rate (m/s^2) */
    double F_tip;        /* lateral tip force (N) */
    double v_a[PK_NCH];  /* actuator voltages (V) */
} pk_inputs;

/* Prescribed hub motion (fmu_plant/hub.py). */
typedef struct pk_hub {
    int profile;         /* PK_PROFILE_* */
    double omega;        /* final hub speed (rad/s) */
    double t_spinup;     /* spin-up duration (s), > 0 */
} pk_hub;

/* Newmark integrator: settings and the whole state a continuation depends on (plain data: copy it to
 * save, copy it back to restore; a restored run continues bit-identically). */
typedef struct pk_newmark {
    double beta, gamma;  /* Newmark parameters (0.25, 0.5) */
    double rtol;         /* relative Newton tolerance (1e-10) */
    double atol;         /* absolute Newton tolerance in metres (1e-15 L) */
    int max_iter;        /* Newton iterations per step (25) */
    double t;
    double q[PK_MAX_DOF], qd[PK_MAX_DOF], qdd[PK_MAX_DOF];
    double v_a[PK_NCH];  /* voltages held over the last step */
    int has_tangent;     /* damping_part valid */
    double tangent_h;    /* step size damping_part was computed for */
    int slow_steps;      /* steps that needed >= 3 iterations since the last refresh */
    double damping_part[PK_MAX_DOF * PK_MAX_DOF]; /* gamma h C + beta h^2 K, ndof x ndof (stride ndof) */
    long newton_iterations, tangent_updates;      /* totals, for diagnostics */
} pk_newmark;

/* -- model ------------------------------------------------------------------------------------------ */
int pk_version(void);
/* PK_OK if the sizes, term records and offsets are consistent, else PK_EINPUT and a message. */
int pk_check_model(const pk_model *m, char *msg, size_t msg_len);

/* R (ndof) at (q, qd, qdd) and the scalars of `in` (v_a included). */
void pk_residual(const pk_model *m, const double *q, const double *qd, const double *qdd,
                 const pk_inputs *in, double *R);
/* Exact dR/dq, dR/dqd, dR/dqdd (ndof x ndof each); any output may be NULL. */
void pk_jacobians(const pk_model *m, const double *q, const double *qd, const double *qdd,
                  const pk_inputs *in, double *J_q, double *J_qd, double *J_qdd);
/* T = c_q dR/dq + c_qd dR/dqd + c_qdd dR/dqdd (the Newmark tangent: c = beta h^2, gamma h, 1). */
void pk_tangent(const pk_model *m, const double *q, const double *qd, const double *qdd,
                const pk_inputs *in, double c_q, double c_qd, double c_qdd, double *T);
/* M(q) = dR/dqdd (depends on q2 only). */
void pk_mass_matrix(const pk_model *m, const double *q, double *M);
/* Hub torque output terms (PK_OUT_TORQUE); 0 if the model has none. */
double pk_hub_torque(const pk_model *m, const double *q, const double *qd, const double *qdd,
                     const pk_inputs *in);

/* -- outputs ------------------------------------------------------------------------------------------ */
double pk_tip_lateral(const pk_model *m, const double *q);        /* w2(L) (m) */
double pk_tip_axial(const pk_model *m, const double *q);          /* w1(L) = s(L) - 1/2 q2^T G_tip q2 (m) */
void pk_sensor_voltages(const pk_model *m, const double *q, double *v_s); /* K_pea^T q / C (PK_NCH) */

/* -- hub profiles -------------------------------------------------------------------------------------- */
/* PK_OK, or PK_EINPUT for an unknown profile / t_spinup <= 0 / non-finite omega. */
int pk_hub_check(const pk_hub *hub, char *msg, size_t msg_len);
/* theta, Omega, Omega_dot at t; at a jump of Omega_dot the right limit, the left one with left != 0. */
void pk_hub_motion(const pk_hub *hub, double t, int left, double *theta, double *Omega, double *Omega_dot);
/* Times at which Omega_dot jumps (ramp: 0 and t_spinup); returns their number (0..2). */
int pk_hub_breakpoints(const pk_hub *hub, double *times);

/* -- Newmark / Newton (exactly fmu_plant.integrators.NewmarkIntegrator) -------------------------------- */
/* Default settings, t = t0, q = q0, qd = qd0 (NULL = zero), v_a = 0, no tangent, counters 0; qdd is
 * left zero: call pk_consistent_acceleration (or pk_newmark_restart) next. */
void pk_newmark_init(const pk_model *m, pk_newmark *s, double t0, const double *q0, const double *qd0);
/* qdd with R(q, qd, qdd) = 0 for the scalars and voltages of `in`; PK_EDIVERGED if M(q) is singular. */
int pk_consistent_acceleration(const pk_model *m, const double *q, const double *qd, const pk_inputs *in,
                               double *qdd, char *msg, size_t msg_len);
/* Restart after a model change (continue_on): v_a = in->v_a, qdd consistent with `in`, tangent dropped. */
int pk_newmark_restart(const pk_model *m, pk_newmark *s, const pk_inputs *in, char *msg, size_t msg_len);
/* One step t -> t + h with end->v_a held and the hub/flow scalars of `end` at t + h (left limits).
 * start != NULL: the inputs jumped at t (e.g. a jump of Omega_dot): qdd is first made consistent with
 * start's scalars and end->v_a; start == NULL: only a voltage jump is accounted for (qdd -= M^-1 K_pea dv).
 * Does not split the step. PK_EINPUT for a bad h, PK_EDIVERGED for the integrator's divergence errors. */
int pk_newmark_substep(const pk_model *m, pk_newmark *s, double h, const pk_inputs *start,
                       const pk_inputs *end, char *msg, size_t msg_len);
/* Integrator.step with the prescribed hub profile: splits at the hub breakpoints inside (t, t + h],
 * restarts there, flow scalars and v_a from `flow` (its Omega and Omega_dot are ignored). */
int pk_newmark_step(const pk_model *m, const pk_hub *hub, pk_newmark *s, double h, const pk_inputs *flow,
                    char *msg, size_t msg_len);
/* Integrator.advance: to t_end in equal steps no longer than h_max (pk_newmark_step each). */
int pk_newmark_advance(const pk_model *m, const pk_hub *hub, pk_newmark *s, double t_end, double h_max,
                       const pk_inputs *flow, char *msg, size_t msg_len);

#endif /* PIPE_KERNEL_H */
