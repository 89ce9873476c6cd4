/* The Jacobi loop of harness/cosim/master.py (MasterAlgorithm._run_raw) in C, for native FMUs.
 *
 * The same FMI 2.0 calls in the same order with the same arguments as the Python loop: at every communication
 * point t = t0 + k h the exchange calls (get into a buffer, set from it), the recorder's gets at every output
 * interval (copied into the recorder's row after the time), then every FMU's fmi2DoStep(t, h, fmi2True). The
 * time is computed as the Python loop computes it (t0 + (double)k * h; compiled with -ffp-contract=off, so no
 * fused multiply-add changes a bit). The first non-OK status stops the loop and is returned with the index of
 * the call and the step, so that Python raises the FMUCallError the Python loop raises.
 *
 * It saves the Python/ctypes overhead of the six calls of a step (about 0.5 us each, a third of a native pair's
 * step). Compiled on first use with the system C compiler (harness/cosim/cloop.py); without one, the Python
 * loop runs.
 */
#include <stddef.h>
#include <string.h>

typedef int (*transfer_fn)(void* component, const unsigned int* vr, size_t nvr, void* values);
typedef int (*step_fn)(void* component, double t, double h, int no_set_prior_state);

typedef struct {
    void* fn;
    void* component;
    const unsigned int* vr;
    size_t nvr;
    void* values;
} pc_call;

/* Returns 0, or the status of the failed call; *failed_call: its index (exchange 0..n_exchange-1, then the steps,
 * then the records), *failed_step: k. *n_rows: rows written into data (row_len doubles each, the time first). */
int pc_run(const pc_call* exchange, size_t n_exchange, const pc_call* steps, size_t n_steps_fmus,
           const pc_call* records, size_t n_records, const size_t* record_offsets, double* data, size_t row_len,
           size_t* n_rows, double t0, double h, long n_steps, long every, long* failed_step, long* failed_call)
{
    for (long k = 0; k <= n_steps; k++) {
        double t = t0 + (double)k * h;
        for (size_t i = 0; i < n_exchange; i++) {
            const pc_call* c = &exchange[i];
            int status = ((transfer_fn)c->fn)(c->component, c->vr, c->nvr, c->values);
            if (status) {
                *failed_step = k;
                *failed_call = (long)i;
                return status;
            }
        }
        if (data != NULL && (k % every == 0 || k == n_steps)) {
            double* row = data + (*n_rows) * row_len;
            row[0] = t;
            for (size_t i = 0; i < n_records; i++) {
                const pc_call* c = &records[i];
                int status = ((transfer_fn)c->fn)(c->component, c->vr, c->nvr, c->values);
                if (status) {
                    *failed_step = k;
                    *failed_call = (long)(n_exchange + n_steps_fmus + i);
                    return status;
                }
                memcpy(row + record_offsets[i], c->values, c->nvr * sizeof(double));
            }
            (*n_rows)++;
        }
        if (k == n_steps) break;
        for (size_t i = 0; i < n_steps_fmus; i++) {
            const pc_call* c = &steps[i];
            int status = ((step_fn)c->fn)(c->component, t, h, 1);
            if (status) {
                *failed_step = k;
                *failed_call = (long)(n_exchange + i);
                return status;
            }
        }
    }
    return 0;
}
