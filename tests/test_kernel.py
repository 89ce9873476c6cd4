"""The compiled plant kernel (fmu_plant/kernel) against the numpy model, which stays the reference.

- residual, the three Jacobians (numpy: complex-step differentiation of its own residual, an independent
  route to the derivatives), mass matrix, tip outputs, sensor voltages and hub torque at random states, on
  every basis and option, <= 1e-10 relative;
- hub profiles, single Newmark steps and trajectories (a ramp spin-up crossing its breakpoint, a voltage
  jump, driven inputs) agree with the numpy integrator to round-off, with the same iteration counts;
- the integrator state moves between the backends, restores bit-identically;
- the model data written as C source compile into a program that gives the same residual;
- without a compiler the numpy path runs and says why.
"""
from __future__ import annotations

import ctypes
import itertools
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fmu_plant import DivergenceError, InputError, NewmarkIntegrator, PipeModel, PlantParameters
from fmu_plant.hub import hub_breakpoints, hub_motion
from fmu_plant.kernel import binding, source, tensors

ROOT = Path(__file__).resolve().parent.parent
RTOL = 1e-10

lib = binding.library()
if lib is None:  # the kernel must build on the test machine; never skip silently
    raise RuntimeError(f"the C kernel is unavailable: {binding.unavailable_reason()}")


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(b))
    return float(np.max(np.abs(a - b)) / scale) if scale else float(np.max(np.abs(a)))


OPTIONS = list(itertools.product(("absolute", "relative"), (True, False), (0.1, 0.0), (0.0, 2e-3), (0.0, 1.5)))


@pytest.mark.parametrize("basis", ["seed", "modal", "clamped", "patch"])
def test_residual_jacobians_mass_and_outputs_match_numpy(basis):
    rng = np.random.default_rng(10)
    worst = {}
    for end, stiff, tip, damping, U in OPTIONS:
        p = PlantParameters(end_velocity=end, piezo_stiffness=stiff, m_tip=tip, damping_beta=damping, U=U)
        model = PipeModel(p, 3, basis)
        km = binding.kernel_model(model)
        m = model.ndof
        for trial in range(2):
            q, qd, qdd = rng.normal(size=(3, m)) * np.array([1e-3, 3e-2, 1e-1])[:, None]
            Om, Omd = rng.uniform(-3, 3, 2)
            v = rng.uniform(-200, 200, 2)
            U_dot, F_tip = (0.0, 0.0) if trial == 0 else tuple(rng.uniform(-2, 2, 2))
            args = (q, qd, qdd, Om, Omd, v, U, U_dot, F_tip)
            checks = {
                "residual": (km.residual(*args), model.residual(*args)),
                "mass": (km.mass_matrix(q), model.mass_matrix(q)),
                "tip_lateral": (km.tip_lateral(q), model.tip_lateral(q)),
                "tip_axial": (km.tip_axial(q), model.tip_axial(q)),
                "sensors": (km.sensor_voltages(q), model.sensor_voltages(q)),
                "hub_torque": (km.hub_torque(q, qd, qdd, Om, Omd, U, U_dot, F_tip),
                               model.hub_torque(q, qd, qdd, Om, Omd, U, U_dot, F_tip)),
                "tangent": (km.newmark_tangent(q, qd, qdd, Om, Omd, v, 2.5e-7, 5e-4, U, U_dot, F_tip),
                            model.newmark_tangent(q, qd, qdd, Om, Omd, v, 2.5e-7, 5e-4, U, U_dot, F_tip)),
            }
            for name, Jc, Jn in zip(("dR/dq", "dR/dqd", "dR/dqdd"), km.jacobians(*args), model.jacobians(*args)):
                checks[name] = (Jc, Jn)
            for name, (c, n) in checks.items():
                if name == "sensors" and not model.capacitance:
                    assert np.all(c == 0.0)
                    continue
                worst[name] = max(worst.get(name, 0.0), _rel(c, n))
    assert max(worst.values()) <= RTOL, worst


def test_flow_terms_vanish_exactly_at_U_zero_and_damping_enters_as_a_scalar():
    model = PipeModel(PlantParameters(U=0.0, damping_beta=0.0), 3)
    terms = tensors.residual_terms(model)
    s_idx = tensors.SCALARS.index
    assert any(t.mono[s_idx("U")] for t in terms) and any(t.mono[s_idx("damping_beta")] for t in terms)
    km = binding.kernel_model(model)
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.normal(size=(3, 6)) * 1e-2
    # the same tensors serve every U: a model built for U = 0.8 and the U = 0 model driven at U = 0.8 agree
    other = PipeModel(PlantParameters(U=0.8), 3)
    np.testing.assert_allclose(km.residual(q, qd, qdd, 1.0, 0.2, None, 0.8), other.residual(q, qd, qdd, 1.0, 0.2),
                               rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("profile", ["smooth", "ramp", "constant"])
def test_hub_profiles_and_breakpoints_match(profile):
    p = PlantParameters(spinup_profile=profile, t_spinup=2.0, omega=3.0)
    km = binding.kernel_model(PipeModel(p, 2))
    T = p.t_spinup
    times = [-1.0, 0.0, 1e-9, 0.3, 1.0, T - 1e-12, T, T + 1e-12, 5.0]
    for t in times:
        for left in (False, True):
            np.testing.assert_allclose(km.hub_motion(t, left), hub_motion(t, p.omega, T, profile, left),
                                       rtol=1e-15, atol=0.0)
    bp = (ctypes.c_double * 2)()
    nb = lib.pk_hub_breakpoints(km.hub_ref, bp)
    assert tuple(bp[:nb]) == hub_breakpoints(T, profile)


def _pair(params, n=3, **kw):
    model = PipeModel(params, n)
    return NewmarkIntegrator(model, backend="numpy", **kw), NewmarkIntegrator(model, backend="c", **kw)


@pytest.mark.parametrize("basis", ["seed", "patch"])
def test_single_newmark_steps_agree_to_round_off(basis):
    p = PlantParameters(U=1.0, damping_beta=1e-3)
    model = PipeModel(p, 3, basis)
    a = NewmarkIntegrator(model, backend="numpy")
    a.advance(2.0, 1e-3, [50.0, -50.0])  # mid spin-up, deflected
    b = NewmarkIntegrator(model, backend="c")
    b.set_state(a.get_state())
    for v in ([50.0, -50.0], [120.0, 30.0]):  # the second is a voltage jump
        it_a, it_b = a.newton_iterations, b.newton_iterations
        a.step(1e-3, v)
        b.step(1e-3, v)
        assert a.newton_iterations - it_a == b.newton_iterations - it_b
        for name in ("q", "qd"):
            assert _rel(getattr(b, name), getattr(a, name)) <= 1e-12, name
        # qdd through the mass matrix: the seed basis's M is ill-conditioned (cond ~ 1e5 at n = 3), so qdd
        # itself carries that factor on the round-off of the forces; the net forces M qdd (a small difference
        # of the elastic, centrifugal and inertial forces, ~300 times smaller here) agree to <= 1e-10
        M = model.mass_matrix(a.q)
        assert _rel(M @ b.qdd, M @ a.qdd) <= RTOL
        assert b.t == a.t


@pytest.mark.parametrize("params", [
    PlantParameters(spinup_profile="ramp", t_spinup=1.0, omega=4.0, U=1.5, damping_beta=5e-4),
    PlantParameters(spinup_profile="smooth", t_spinup=1.5, omega=3.0, U=0.0, end_velocity="relative"),
    PlantParameters(spinup_profile="constant", omega=2.0, U=2.0, piezo_stiffness=False, m_tip=0.0),
], ids=["ramp", "smooth", "constant"])
def test_trajectories_agree_to_round_off(params):
    # 2.5 s with the ramp's breakpoint at 1 s inside a step (h = 3 ms does not divide 1 s) and a voltage jump
    a, b = _pair(params)
    peak = worst = 0.0
    h = 3e-3
    for k in range(int(2.5 / h)):
        v = [0.0, 0.0] if k * h < 1.2 else [150.0, -150.0]
        a.step(h, v)
        b.step(h, v)
        peak = max(peak, np.max(np.abs(a.q)))
        worst = max(worst, np.max(np.abs(a.q - b.q)))
    assert b.t == a.t
    assert worst <= 1e-9 * peak, worst / peak
    assert (a.newton_iterations, a.tangent_updates) == (b.newton_iterations, b.tangent_updates)


def test_driven_inputs_agree_to_round_off():
    p = PlantParameters(spinup_profile="input", flow_profile="input", U=1.0)
    models = [PipeModel(p, 3), PipeModel(p, 3)]
    a, b = NewmarkIntegrator(models[0], backend="numpy"), NewmarkIntegrator(models[1], backend="c")
    peak = worst = 0.0
    for k in range(1200):
        t = k * 1e-3
        if k % 150 == 0:  # rates held between updates, values jumping at some of them
            for m in models:
                m.set_inputs(t, Omega=0.2 * (k // 150), Omega_dot=0.5, U=1.0 + 0.05 * (k // 300), U_dot=0.3,
                             F_tip=0.4 * (k // 450))
        for integ in (a, b):
            integ.step(1e-3, [30.0, -30.0])
        peak = max(peak, np.max(np.abs(a.q)))
        worst = max(worst, np.max(np.abs(a.q - b.q)))
    assert worst <= 1e-9 * peak, worst / peak
    assert a.newton_iterations == b.newton_iterations


def test_state_restores_bit_identically_and_moves_between_backends():
    a, b = _pair(PlantParameters(spinup_profile="ramp", t_spinup=0.5, omega=3.0))
    b.advance(0.3, 1e-3, [40.0, 0.0])
    saved = b.get_state()
    b.advance(0.7, 1e-3, [40.0, 0.0])  # crosses the breakpoint at 0.5 s
    first = (b.q, b.qd, b.qdd)
    b.set_state(saved)
    b.advance(0.7, 1e-3, [40.0, 0.0])
    assert all(np.array_equal(x, y) for x, y in zip(first, (b.q, b.qd, b.qdd)))
    # the C state continues in numpy (same dict) as the numpy run from the same point
    a.set_state(saved)
    a.advance(0.7, 1e-3, [40.0, 0.0])
    assert _rel(a.q, b.q) <= 1e-11
    assert set(saved) == set(a.get_state())


def test_errors_come_back_with_the_numpy_messages():
    _, b = _pair(PlantParameters(), 2)
    with pytest.raises(InputError, match="step size"):
        b.step(-1e-3)
    with pytest.raises(InputError, match="v_max"):
        b.step(1e-3, [0.0, 250.0])
    with pytest.raises(InputError, match=r"v_a\[1\]"):
        b.step(1e-3, [float("nan"), 0.0])
    p = PlantParameters(omega=0.0, spinup_profile="constant", U=50.0, piezo_length=0.0, m_tip=0.0)
    q0 = np.zeros(6)
    q0[3] = 1e-3
    a, b = NewmarkIntegrator(PipeModel(p, 3), q0=q0, backend="numpy"), NewmarkIntegrator(PipeModel(p, 3), q0=q0,
                                                                                          backend="c")
    msgs = []
    for integ in (a, b):
        with pytest.raises(DivergenceError) as info:
            integ.advance(30.0, 1e-3)
        msgs.append(str(info.value))
    assert msgs[0] == msgs[1], msgs


def test_c_step_checks_its_own_arguments():
    model = PipeModel(PlantParameters(), 2)
    km = binding.kernel_model(model)
    s = binding.PkNewmark()
    lib.pk_newmark_init(km.ref, ctypes.byref(s), 0.0, None, None)
    msg = ctypes.create_string_buffer(binding.MSG_LEN)
    flow = km.inputs(0.0, 0.0, [0.0, 300.0])
    assert lib.pk_newmark_step(km.ref, km.hub_ref, ctypes.byref(s), 1e-3, ctypes.byref(flow), msg,
                               binding.MSG_LEN) == binding.PK_EINPUT
    assert b"v_a[2] = 300 V is not accepted" in msg.value
    assert lib.pk_newmark_step(km.ref, km.hub_ref, ctypes.byref(s), float("nan"), ctypes.byref(flow), msg,
                               binding.MSG_LEN) == binding.PK_EINPUT
    assert b"step size" in msg.value
    bad = binding.PkModel.from_buffer_copy(km.struct)
    bad.n = 0
    assert lib.pk_check_model(ctypes.byref(bad), msg, binding.MSG_LEN) == binding.PK_EINPUT
    assert b"n = 0" in msg.value


DRIVER = r"""
#include <stdio.h>
#include "model_data.h"
int main(void) {
    double q[PK_MAX_DOF], qd[PK_MAX_DOF], qdd[PK_MAX_DOF], R[PK_MAX_DOF];
    pk_inputs in = {0.7, 0.2, 1.1, 0.1, 0.3, {20.0, -10.0}};
    char msg[PK_MSG_LEN];
    int i, n = 2 * pipe_model.n;
    if (pk_check_model(&pipe_model, msg, sizeof msg) != PK_OK) { puts(msg); return 1; }
    for (i = 0; i < n; ++i) { q[i] = 1e-3 * (i + 1); qd[i] = -2e-2 * i; qdd[i] = 0.1 * (i % 3); }
    pk_residual(&pipe_model, q, qd, qdd, &in, R);
    for (i = 0; i < n; ++i) printf("%.17g\n", R[i]);
    printf("%.17g\n", pk_hub_torque(&pipe_model, q, qd, qdd, &in));
    printf("%d\n", pipe_model_hub.profile);
    return 0;
}
"""


def test_model_data_as_c_source_compile_in(tmp_path):
    p = PlantParameters(spinup_profile="ramp", damping_beta=1e-3, U=0.9)
    model = PipeModel(p, 3, "patch")
    source.write_model_source(model, tmp_path / "model_data.c", tmp_path / "model_data.h")
    (tmp_path / "main.c").write_text(DRIVER)
    exe = tmp_path / "driver"
    cc = binding.compiler_command()
    subprocess.run([*cc, "-std=c99", "-O2", "-Wall", "-Werror", "-I", str(binding.HERE), "-I", str(tmp_path),
                    "-o", str(exe), str(tmp_path / "main.c"), str(tmp_path / "model_data.c"),
                    str(binding.SOURCES[0]), "-lm"], check=True, capture_output=True, text=True)
    out = [float(x) for x in subprocess.run([str(exe)], check=True, capture_output=True,
                                            text=True).stdout.split()]
    m = model.ndof
    i = np.arange(m)
    q, qd, qdd = 1e-3 * (i + 1), -2e-2 * i, 0.1 * (i % 3)
    args = (q, qd, qdd, 0.7, 0.2, [20.0, -10.0], 1.1, 0.1, 0.3)
    assert _rel(out[:m], model.residual(*args)) <= RTOL
    assert _rel(out[m], model.hub_torque(q, qd, qdd, 0.7, 0.2, 1.1, 0.1, 0.3)) <= RTOL
    assert out[m + 1] == 1  # PK_PROFILE_RAMP
    # and the compiled-in data are the ctypes model's data, bit for bit
    km = binding.kernel_model(model)
    assert km.residual(*args).tolist() == out[:m]


def test_without_a_compiler_the_numpy_model_runs_and_says_why(tmp_path):
    with pytest.raises(binding.KernelUnavailable, match="no C compiler: '/nonexistent' not found"):
        binding.compile_library(tmp_path, cc=["/nonexistent"])
    script = textwrap.dedent("""
        import json, warnings
        import numpy as np
        from fmu_plant import NewmarkIntegrator, PipeModel, PlantParameters
        from fmu_plant.kernel import KernelUnavailable
        model = PipeModel(PlantParameters(), 3)
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            integ = NewmarkIntegrator(model)
        integ.advance(0.05, 1e-3, [10.0, -10.0])
        try:
            NewmarkIntegrator(model, backend="c")
            forced = "no error"
        except KernelUnavailable as exc:
            forced = str(exc)
        print(json.dumps({"backend": integ.backend, "warnings": [str(x.message) for x in w],
                          "q": integ.q.tolist(), "forced": forced}))
    """)
    env = {k: v for k, v in os.environ.items() if k not in (binding.LIBRARY_ENV, "PIPE_COSIM_BACKEND")}
    env.update(CC="/nonexistent", PIPE_COSIM_CACHE=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", script], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["backend"] == "numpy"
    assert any("numpy" in w and "'/nonexistent' not found" in w for w in out["warnings"]), out["warnings"]
    assert "'/nonexistent' not found" in out["forced"]
    ref = NewmarkIntegrator(PipeModel(PlantParameters(), 3), backend="numpy")
    ref.advance(0.05, 1e-3, [10.0, -10.0])
    assert out["q"] == ref.q.tolist()  # the numpy result, bit for bit


def test_plant_fmu_bundles_and_loads_the_kernel(tmp_path):
    import zipfile

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from harness.packaging.build import build_fmus

    (path,) = build_fmus(tmp_path, 3, ["RotatingPipe"])
    names = zipfile.ZipFile(path).namelist()
    assert any(n.endswith("fmu_plant/kernel/" + binding.library_name()) for n in names)
    assert any(n.endswith("fmu_plant/kernel/pipe_kernel.c") for n in names)
    d = extract(str(path), str(tmp_path / "x"))
    md = read_model_description(d)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="k")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for k in range(20):
            fmu.doStep(k * 1e-3, 1e-3)
        refs = {v.name: v.valueReference for v in md.modelVariables}
        tip = fmu.getReal([refs["tip_lateral"]])[0]
    finally:
        fmu.terminate()
        fmu.freeInstance()
    # the FMU's bundled copy of the binding (in-process, under the FMU's package name) loaded its own library
    # (only this FMU's copy: FMUs loaded earlier in this process, e.g. controllers, bundle the binding unused)
    bundled = [m for name, m in sys.modules.items() if name.endswith("fmu_plant.kernel.binding")
               and name.startswith("pipecosim_") and str(d) in str(m.__file__)]
    assert bundled and all(m._state["lib"] is not None for m in bundled)
    assert all(str(d) in m._state["lib"]._name for m in bundled)
    plain = NewmarkIntegrator(PipeModel(PlantParameters(), 3), backend="c")
    for _ in range(20):
        plain.step(1e-3)
    assert tip == plain.model.tip_lateral(plain.q)  # the same C code, bit for bit


def test_c_advance_is_the_python_loop_bit_for_bit():
    # pk_newmark_advance (what a native FMU calls) against KernelNewmarkIntegrator.advance over a ramp breakpoint
    p = PlantParameters(spinup_profile="ramp", t_spinup=0.3, omega=2.0, U=1.0)
    model = PipeModel(p, 3)
    km = binding.kernel_model(model)
    s = binding.PkNewmark()
    msg = ctypes.create_string_buffer(binding.MSG_LEN)
    lib.pk_newmark_init(km.ref, ctypes.byref(s), 0.0, None, None)
    _, Om, Omd = km.hub_motion(0.0)
    start = km.inputs(Om, Omd, [0.0, 0.0])
    assert lib.pk_newmark_restart(km.ref, ctypes.byref(s), ctypes.byref(start), msg, binding.MSG_LEN) == 0
    flow = km.inputs(0.0, 0.0, [30.0, 0.0])
    assert lib.pk_newmark_advance(km.ref, km.hub_ref, ctypes.byref(s), 0.5, 7e-3, ctypes.byref(flow), msg,
                                  binding.MSG_LEN) == 0, msg.value
    integ = NewmarkIntegrator(model, backend="c")
    integ.advance(0.5, 7e-3, [30.0, 0.0])
    assert s.t == integ.t and list(s.q[:6]) == integ.q.tolist() and list(s.qdd[:6]) == integ.qdd.tolist()


def test_plant_fmu_keeps_its_kernel_when_its_first_folder_is_gone(tmp_path):
    """An importer may delete an FMU's extraction folder when an instance is freed (the harness does) while the
    FMU's Python package stays imported for the next instance: the kernel must have been loaded already."""
    import shutil
    import warnings

    from harness.cosim.fmi import FMUInstance
    from harness.packaging.build import build_fmus

    src = tmp_path / "src"  # a copy with its own bundle tag, so no earlier test has imported this package
    for pkg in ("fmu_common", "fmu_plant", "fmu_controller"):
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    (src / "fmu_plant" / "fmi" / "plant.py").write_text((src / "fmu_plant" / "fmi" / "plant.py").read_text()
                                                        + "\n# copy for test_kernel\n")
    (path,) = build_fmus(tmp_path / "fmus", 3, ["RotatingPipe"], source_root=src)
    first = FMUInstance(path, "first")  # instantiated, never stepped: the kernel was not needed yet
    folder = Path(first._tmp)
    first.close()
    assert not folder.exists()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        second = FMUInstance(path, "second")
        try:
            second.setup_experiment(0.0)
            second.enter_initialization_mode()
            second.exit_initialization_mode()
            for k in range(5):
                second.do_step(k * 1e-3, 1e-3)
        finally:
            second.close()
    assert not [w for w in caught if "kernel unavailable" in str(w.message)], [str(w.message) for w in caught]
