/* Timing driver for benchmarks/bench_kernel_step.py: times pk_newmark_step and pk_residual in C loops
 * (no Python in the timed region) on the model data compiled in from model_data.c (generated).
 * Usage: kernel_timing BATCHES STEPS H T_START; prints one line per batch: step_us residual_us mass_us tangent_us */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "model_data.h"

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv)
{
    const int batches = argc > 1 ? atoi(argv[1]) : 30, steps = argc > 2 ? atoi(argv[2]) : 2000;
    const double h = argc > 3 ? atof(argv[3]) : 1e-3, t_start = argc > 4 ? atof(argv[4]) : 4.0;
    static pk_newmark s, start;
    pk_inputs flow = {0};
    char msg[PK_MSG_LEN];
    double R[PK_MAX_DOF], M[PK_MAX_DOF * PK_MAX_DOF], sink = 0.0, theta;
    int b, k;
    const pk_model *m = &pipe_model;
    if (pk_check_model(m, msg, sizeof msg) != PK_OK) { fprintf(stderr, "%s\n", msg); return 1; }
    pk_newmark_init(m, &s, 0.0, NULL, NULL);
    flow.U = m->U;
    pk_hub_motion(&pipe_model_hub, 0.0, 0, &theta, &flow.Omega, &flow.Omega_dot);
    if (pk_newmark_restart(m, &s, &flow, msg, sizeof msg) != PK_OK) { fprintf(stderr, "%s\n", msg); return 1; }
    flow.v_a[0] = 20.0;
    flow.v_a[1] = -20.0;
    if (pk_newmark_advance(m, &pipe_model_hub, &s, t_start, h, &flow, msg, sizeof msg) != PK_OK) {
        fprintf(stderr, "%s\n", msg);
        return 1;
    }
    start = s;
    for (b = 0; b < batches; ++b) {
        double t0, t1, t2, t3, t4;
        long it0;
        pk_inputs hub = flow;
        s = start;
        it0 = s.newton_iterations;
        t0 = now();
        for (k = 0; k < steps; ++k)
            if (pk_newmark_step(m, &pipe_model_hub, &s, h, &flow, msg, sizeof msg) != PK_OK) {
                fprintf(stderr, "%s\n", msg);
                return 1;
            }
        t1 = now();
        pk_hub_motion(&pipe_model_hub, s.t, 0, &theta, &hub.Omega, &hub.Omega_dot);
        for (k = 0; k < steps; ++k) {
            pk_residual(m, s.q, s.qd, s.qdd, &hub, R);
            sink += R[k % (2 * m->n)];
        }
        t2 = now();
        for (k = 0; k < steps; ++k) {
            pk_mass_matrix(m, s.q, M);
            sink += M[0];
        }
        t3 = now();
        for (k = 0; k < steps; ++k) {
            pk_tangent(m, s.q, s.qd, s.qdd, &hub, 0.25 * h * h, 0.5 * h, 1.0, M);
            sink += M[0];
        }
        t4 = now();
        printf("%.4f %.4f %.4f %.4f %.3f\n", (t1 - t0) / steps * 1e6, (t2 - t1) / steps * 1e6,
               (t3 - t2) / steps * 1e6, (t4 - t3) / steps * 1e6, (double)(s.newton_iterations - it0) / steps);
    }
    if (sink == 12345.678) printf("%g\n", sink); /* keeps the loops */
    return 0;
}
