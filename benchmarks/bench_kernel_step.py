"""Time one Newmark step of the plant (n = 3, default parameters, mid spin-up): compiled kernel vs numpy.

Target (issue 10, section 3): one kernel step <= 5 us. Measured side by side in one run, batches of the
two backends interleaved (so a change of machine load hits both), medians over the batches:

- numpy:       ``NewmarkIntegrator(backend="numpy").step`` (the reference);
- C via Python: ``NewmarkIntegrator(backend="c").step`` (what the plant FMU and the monolithic runner call:
                the Python checks plus one ctypes call of pk_newmark_step);
- C:           pk_newmark_step in a C loop (benchmarks/kernel_timing.c, compiled here with the model data
                written as C source by fmu_plant.kernel.source), no Python in the timed region;

and the same for one residual evaluation (the step needs about two) plus, in C, the mass matrix and the
exact Newmark tangent. Every batch restarts from the same state at t = 4 s.

    python benchmarks/bench_kernel_step.py [--batches 30] [--steps 500]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from fmu_plant import NewmarkIntegrator, PipeModel, PlantParameters
from fmu_plant.kernel import binding, source

TARGET_US = 5.0
HERE = Path(__file__).resolve().parent


def c_loop_times(model, args) -> list[list[float]]:
    """Per batch: step, residual, mass matrix, tangent (us) and Newton iterations per step, from kernel_timing.c."""
    with tempfile.TemporaryDirectory(prefix="pipe-kernel-bench-") as tmp:
        tmp = Path(tmp)
        source.write_model_source(model, tmp / "model_data.c", tmp / "model_data.h")
        exe = tmp / "kernel_timing"
        subprocess.run([*binding.compiler_command(), "-std=c99", "-O2", "-I", str(binding.HERE), "-I", str(tmp),
                        "-o", str(exe), str(HERE / "kernel_timing.c"), str(tmp / "model_data.c"),
                        str(binding.SOURCES[0]), "-lm"], check=True)
        out = subprocess.run([str(exe), str(args.batches), str(args.steps), repr(args.h), "4.0"], check=True,
                             capture_output=True, text=True).stdout
    return [[float(x) for x in line.split()] for line in out.splitlines() if line.strip()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, default=30)
    ap.add_argument("--steps", type=int, default=500, help="steps per timed batch")
    ap.add_argument("--h", type=float, default=1e-3, help="step size (s)")
    args = ap.parse_args(argv)
    if binding.library() is None:
        print(f"the kernel is unavailable: {binding.unavailable_reason()}")
        return 1

    model = PipeModel(PlantParameters(), 3)
    ref = NewmarkIntegrator(model, backend="numpy")
    ref.advance(4.0, args.h, [20.0, -20.0])  # mid spin-up: Omega and Omega_dot both non-zero
    start = ref.get_state()
    integ = {b: NewmarkIntegrator(model, backend=b) for b in ("numpy", "c")}
    km = binding.kernel_model(model)
    v = np.array([20.0, -20.0])
    hub = model.hub(4.0)
    res = {"numpy": model.residual, "c": km.residual}
    step_us = {b: [] for b in integ}
    res_us = {b: [] for b in integ}
    for _ in range(args.batches):
        for b, it in integ.items():  # interleaved
            it.set_state(start)
            t0 = time.perf_counter()
            for _ in range(args.steps):
                it.step(args.h, v)
            step_us[b].append((time.perf_counter() - t0) / args.steps * 1e6)
            q, qd, qdd = it.q, it.qd, it.qdd
            f = res[b]
            t0 = time.perf_counter()
            for _ in range(args.steps):
                f(q, qd, qdd, hub.Omega, hub.Omega_dot, v, hub.U, hub.U_dot, hub.F_tip)
            res_us[b].append((time.perf_counter() - t0) / args.steps * 1e6)
    agree = np.max(np.abs(integ["c"].q - integ["numpy"].q)) / np.max(np.abs(integ["numpy"].q))
    c_rows = np.array(c_loop_times(model, args))
    c_step, c_res, c_mass, c_tan, c_iter = (statistics.median(c_rows[:, k]) for k in range(5))

    med = {b: statistics.median(x) for b, x in step_us.items()}
    rmed = {b: statistics.median(x) for b, x in res_us.items()}
    print(f"Newmark step, n = 3, default parameters, t = 4 s (mid spin-up), h = {args.h:g} s, "
          f"{args.batches} batches x {args.steps} steps, medians")
    print(f"  numpy          step {med['numpy']:8.2f} us   residual {rmed['numpy']:7.2f} us")
    print(f"  C via Python   step {med['c']:8.2f} us   residual {rmed['c']:7.2f} us (KernelModel.residual: staged copies + one ctypes call)")
    print(f"  C (C loop)     step {c_step:8.2f} us   residual {c_res:7.3f} us   mass matrix {c_mass:.3f} us   "
          f"tangent {c_tan:.3f} us   Newton iterations/step {c_iter:.2f}")
    print(f"  ratio numpy / C: {med['numpy'] / c_step:.0f} (C loop), {med['numpy'] / med['c']:.0f} (via Python); "
          f"residual {rmed['numpy'] / c_res:.0f}")
    print(f"  C step / target ({TARGET_US:g} us): {c_step / TARGET_US:.2f} (C loop), {med['c'] / TARGET_US:.2f} "
          f"(via Python)")
    print(f"  end states after the last batch: max |q_C - q_numpy| / max |q| = {agree:.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
