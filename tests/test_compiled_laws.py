"""The compiled control laws (fmu_controller/kernel: the native controllers' C through ctypes) against the numpy
laws they stand in for, which stay the reference: voltages in lockstep over closed-loop runs with saturation,
integral action, slew limit, voltage budget and projection active; states interchangeable; the same errors; and
the fallback to numpy when the library is absent."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fmu_controller.kernel import binding, compiled
from fmu_controller.kernel.compiled import CompiledFeedforwardLaw, CompiledPDLaw, CompiledSeedLaw, make_law
from fmu_controller.laws import AdaptiveRobustLaw, PDLaw, default_gains, default_law_gains
from fmu_controller.robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel
from fmu_plant import PipeModel, PlantParameters
from harness.studies.monolithic import run_monolithic

V_MAX = 80.0  # low enough that the budget and the saturation act in the first seconds of a fast spin-up


@pytest.fixture(scope="module")
def lib():
    binding.reset()
    lib = binding.library(3)
    assert lib is not None, binding.unavailable_reason(3)  # a C compiler is part of the test environment
    return lib


def plant(stiff: bool) -> PipeModel:
    p = PlantParameters().replace(omega=2.0, t_spinup=1.0, U=0.5, piezo_stiffness=stiff, v_max=V_MAX)
    return PipeModel(p, 3, "patch")


def feedforward_gains():
    f = default_law_gains(3, "seed", "patch")
    g = default_gains(3, "patch")["adaptive_robust"]
    # faster adaptation and a lower bound than the defaults, so that the projection on mu_max acts within 3 s
    return dict(K_D=f["K_D"], Lambda=f["Lambda"], gamma=100.0 * np.asarray(g["gamma"]), epsilon0=g["epsilon0"],
                K_epsilon=g["K_epsilon"], mu0=g["mu0"], k_I=f["k_I"], v_fb_max=min(f["v_fb_max"], V_MAX),
                k_leak=f["k_leak"], mu_max=np.array([0.01, 1.0, 1.0]), eps_min=f["eps_min"], slew=f["slew"])


class Lockstep:
    """A law for run_monolithic: the numpy law ``ref`` closes the loop; the ``others`` see the same inputs."""

    def __init__(self, ref, *others, hub: bool):
        self.ref, self.others, self.needs_hub, self.n_channels = ref, others, hub, ref.n_channels
        self.diff = [0.0] * len(others)  # max |v_a(other) - v_a(ref)| over the run
        self.pair = 0.0  # max |v_a(others[0]) - v_a(others[1])|, if there are two
        self.peak = 0.0
        self.active: set[str] = set()

    def reset(self, t0=0.0):
        for law in (self.ref, *self.others):
            law.reset(t0)

    def output(self, q, qd, *hub):
        ref = self.ref
        if isinstance(ref, FeedforwardAdaptiveRobustLaw):
            *_, clipped, q_s, v_qs = ref._evaluate(np.asarray(q, float), np.asarray(qd, float), *hub)
            if clipped:
                self.active.add("budget or slew")
            if ref.q_s_prev is not None and np.any(np.isclose(np.abs(v_qs - ref.v_qs_prev),
                                                              ref.slew * (ref.t - ref.t_prev), rtol=1e-12)):
                self.active.add("slew")
            if np.any((ref.mu_hat == ref.mu_max) & (ref.mu_max > 0)):
                self.active.add("projection")
            if ref.xi != 0.0:
                self.active.add("integral")
        a = ref.output(q, qd, *hub)
        others = [law.output(q, qd, *hub) for law in self.others]
        if np.max(np.abs(a)) == ref.v_max:
            self.active.add("saturation")
        self.diff = [max(d, float(np.max(np.abs(a - b)))) for d, b in zip(self.diff, others)]
        if len(others) == 2:
            self.pair = max(self.pair, float(np.max(np.abs(others[0] - others[1]))))
        self.peak = max(self.peak, float(np.max(np.abs(a))))
        return a

    def advance(self, t_new, q, qd, *hub):
        for law in (self.ref, *self.others):
            law.advance(t_new, q, qd, *hub)


class EliminationModel(QuasiStaticModel):
    """The nominal model with the 6 x 6 solve done as feedforward.h's dense_solve does it (Gaussian elimination
    with partial pivoting, the same operations in the same order) instead of LAPACK's dgesv."""

    def solve(self, Omega, Omega_dot):
        Om, Omd = Omega, Omega_dot
        A = self.K[0] + Om * self.K[1] + (Om * Om) * self.K[2] + Omd * self.K[3]
        B = np.empty_like(self._rhs)
        B[:, 0] = self.P[0] + Om * self.P[1] + (Om * Om) * self.P[2] + Omd * self.P[3]
        B[:, 1:] = self.K_pea
        n, r = B.shape
        for k in range(n):
            p = k + int(np.argmax(np.abs(A[k:, k])))  # the first of equal magnitudes, as the C loop
            if p != k:
                A[[k, p]], B[[k, p]] = A[[p, k]], B[[p, k]]
            for i in range(k + 1, n):
                f = A[i, k] / A[k, k]
                if f != 0.0:
                    A[i, k + 1:] -= f * A[k, k + 1:]
                    B[i] -= f * B[k]
        for k in range(n - 1, -1, -1):
            for j in range(r):
                x = B[k, j]
                for i in range(k + 1, n):
                    x -= A[k, i] * B[i, j]
                B[k, j] = x / A[k, k]
        return B[:, 0], B[:, 1:], float(self.tip @ B[:, 0]), self.tip @ B[:, 1:]


def assert_states_agree(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        if a[k] is None or b[k] is None:
            assert a[k] is None and b[k] is None, k
        else:
            np.testing.assert_allclose(b[k], a[k], rtol=1e-12, atol=1e-300, err_msg=k)


@pytest.mark.parametrize("stiff", [False, True], ids=["seed-appendix", "full"])
def test_default_law_agrees_over_a_closed_loop(lib, stiff):
    """The C law against the numpy law with the same elimination: <= 1e-12 of the peak voltage (the same law, op
    for op, up to the order of a few sums). Against the numpy law with LAPACK's solve: <= 1e-11. The law amplifies
    round-off in the quasi-static state q_s by K_D_dev / h (~1e8 N/m with the seed layout's lateral K_D_dev =
    1e5 N s/m) through qd_s = (q_s - q_s,prev) / h, so equally valid solves differ by ~1e-12 of the peak already
    (measured: numpy's solve against inv(K) @ rhs 2.3e-12, against the elimination 1.7e-12, seed-appendix)."""
    model = plant(stiff)
    qs = QuasiStaticModel.from_model(model)
    same = EliminationModel(qs.K, qs.P, qs.K_pea, qs.tip)
    ref = FeedforwardAdaptiveRobustLaw(qs, V_MAX, **feedforward_gains())
    fast = make_law(FeedforwardAdaptiveRobustLaw, qs, V_MAX, **feedforward_gains())
    assert type(fast) is CompiledFeedforwardLaw
    loop = Lockstep(ref, fast, FeedforwardAdaptiveRobustLaw(same, V_MAX, **feedforward_gains()), hub=True)
    run_monolithic(None, loop, model=model, stop_time=3.0, step=1e-3)
    assert loop.active >= {"saturation", "budget or slew", "slew", "projection", "integral"}
    assert loop.pair <= 1e-12 * loop.peak, (loop.pair, loop.peak)
    assert loop.diff[0] <= 1e-11 * loop.peak, (loop.diff, loop.peak)
    assert_states_agree(ref.get_state(), fast.get_state())


@pytest.mark.parametrize("cls, compiled_cls", [(AdaptiveRobustLaw, CompiledSeedLaw), (PDLaw, CompiledPDLaw)])
def test_seed_and_pd_laws_agree_over_a_closed_loop(lib, cls, compiled_cls):
    model = plant(False)
    fast = make_law(cls, model.K_pea, V_MAX, basis="patch")
    assert type(fast) is compiled_cls
    loop = Lockstep(cls(model.K_pea, V_MAX, basis="patch"), fast, hub=False)
    run_monolithic(None, loop, model=model, stop_time=2.0, step=1e-3)
    assert "saturation" in loop.active
    assert loop.diff[0] <= 1e-12 * loop.peak, (loop.diff, loop.peak)
    assert_states_agree(loop.ref.get_state(), fast.get_state())


def test_states_are_interchangeable_with_the_numpy_law(lib):
    model = plant(True)
    qs = QuasiStaticModel.from_model(model)
    ref = FeedforwardAdaptiveRobustLaw(qs, V_MAX, **feedforward_gains())
    fast = CompiledFeedforwardLaw(qs, V_MAX, **feedforward_gains())
    assert fast.q_s_prev is None and fast.get_state()["q_s_prev"] is None
    rng = np.random.default_rng(3)
    inputs = [(rng.normal(size=6) * 1e-2, rng.normal(size=6) * 1e-1, 1.5, 0.4) for _ in range(20)]
    for k, (q, qd, om, omd) in enumerate(inputs[:10]):
        ref.advance((k + 1) * 1e-3, q, qd, om, omd)
    fast.set_state(ref.get_state())  # numpy -> C
    assert_states_agree(ref.get_state(), fast.get_state())
    for k, (q, qd, om, omd) in enumerate(inputs[10:], 11):
        np.testing.assert_allclose(fast.output(q, qd, om, omd), ref.output(q, qd, om, omd), rtol=1e-12, atol=1e-9)
        ref.advance(k * 1e-3, q, qd, om, omd)
        fast.advance(k * 1e-3, q, qd, om, omd)
    back = FeedforwardAdaptiveRobustLaw(qs, V_MAX, **feedforward_gains())
    back.set_state(fast.get_state())  # C -> numpy
    assert_states_agree(back.get_state(), ref.get_state())
    saved = fast.get_state()
    fast.advance(1.0, *inputs[0])
    fast.set_state(saved)
    assert_states_agree(fast.get_state(), saved)
    assert fast.t == saved["t"] == pytest.approx(20e-3, rel=1e-12)


def test_errors_are_the_numpy_laws(lib):
    model = plant(False)
    qs = QuasiStaticModel.from_model(model)
    law = make_law(FeedforwardAdaptiveRobustLaw, qs, V_MAX, **feedforward_gains())
    q, qd = np.zeros(6), np.zeros(6)
    q[3] = math.nan
    with pytest.raises(ValueError, match=r"q\[4\]"):
        law.output(q, qd, 1.0, 0.0)
    with pytest.raises(ValueError, match="Omega_dot"):
        law.output(np.zeros(6), qd, 1.0, math.inf)
    law.advance(0.5, np.zeros(6), qd, 1.0, 0.0)
    with pytest.raises(ValueError, match="t_new"):
        law.advance(0.4, np.zeros(6), qd, 1.0, 0.0)
    with pytest.raises(ValueError, match="v_fb_max"):
        make_law(FeedforwardAdaptiveRobustLaw, qs, V_MAX, v_fb_max=2 * V_MAX)
    with pytest.raises(ValueError, match="K_pea"):
        make_law(PDLaw, np.zeros((6, 2)), V_MAX)
    with pytest.raises(ValueError, match="mu0"):
        CompiledFeedforwardLaw(qs, V_MAX, mu0=(0.5, 0.0, 0.0), mu_max=(0.1, 0.0, 0.0))


def test_fmu_slaves_use_the_compiled_laws(lib):
    from harness.packaging.native_fmu import python_slave

    ar = python_slave("AdaptiveRobustController", 3)
    assert type(ar.make_law()) is CompiledFeedforwardLaw
    ar._values["law"] = 2
    assert type(ar.make_law()) is CompiledSeedLaw
    assert type(python_slave("PDController", 3).make_law()) is CompiledPDLaw


def test_fallback_without_the_library(tmp_path, monkeypatch):
    """No library and no compiler: the numpy law, with a warning that says why; backend = c refuses."""
    monkeypatch.setenv(binding.LIBRARY_ENV, str(tmp_path / "absent.so"))
    binding.reset()
    compiled._warned.clear()
    try:
        K = plant(False).K_pea
        with pytest.warns(RuntimeWarning, match="numpy laws.*absent.so"):
            law = make_law(PDLaw, K, V_MAX, basis="patch")
        assert type(law) is PDLaw
        ref = PDLaw(K, V_MAX, basis="patch")
        q, qd = np.full(6, 1e-3), np.full(6, 1e-2)
        np.testing.assert_array_equal(law.output(q, qd), ref.output(q, qd))
        with pytest.raises(binding.LawLibraryUnavailable, match="absent.so"):
            make_law(PDLaw, K, V_MAX, basis="patch", backend="c")

        monkeypatch.delenv(binding.LIBRARY_ENV)
        monkeypatch.setenv("PIPE_COSIM_CACHE", str(tmp_path / "cache"))  # nothing cached, nothing bundled here
        monkeypatch.setenv("CC", "no-such-compiler-pipe-cosim")
        binding.reset()
        monkeypatch.setattr(binding, "HERE", tmp_path)  # no bundled library
        assert binding.library(3) is None
        assert "no C compiler" in binding.unavailable_reason(3)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            from harness.packaging.native_fmu import python_slave

            slave = python_slave("AdaptiveRobustController", 3)
            assert type(slave.make_law()) is FeedforwardAdaptiveRobustLaw
    finally:
        binding.reset()
        compiled._warned.clear()


def test_backend_switch(lib, monkeypatch):
    K = plant(False).K_pea
    monkeypatch.setenv(compiled.BACKEND_ENV, "numpy")
    assert type(make_law(PDLaw, K, V_MAX, basis="patch")) is PDLaw
    monkeypatch.setenv(compiled.BACKEND_ENV, "fortran")
    with pytest.raises(ValueError, match="PIPE_COSIM_LAW_BACKEND"):
        make_law(PDLaw, K, V_MAX, basis="patch")


def test_controller_fmu_with_the_compiled_law_follows_the_numpy_one(lib, monkeypatch):
    """The controller slave (law = feedforward) on the compiled law and on the numpy law (PIPE_COSIM_LAW_BACKEND),
    the same calls: inputs set in the block's order and otherwise, tunable changes while stepping, an FMU state
    saved and restored; v_a agrees to 1e-12 of the peak at every step."""
    from harness.packaging.native_fmu import python_slave

    def call(backend, fn, *args):
        monkeypatch.setenv(compiled.BACKEND_ENV, backend)  # read whenever the slave makes a law
        return fn(*args)

    slaves = {b: python_slave("AdaptiveRobustController", 3) for b in ("c", "numpy")}
    for b, s in slaves.items():
        call(b, s.enter_initialization_mode)
        call(b, s.set_real, [s.port["U"].value_reference], [0.5])
        call(b, s.exit_initialization_mode)
    assert type(slaves["c"]._law) is CompiledFeedforwardLaw
    assert type(slaves["numpy"]._law) is FeedforwardAdaptiveRobustLaw
    s0 = slaves["c"]
    names = s0._stage_names
    vr = [s0.port[n].value_reference for n in names]
    va = [s0.port[n].value_reference for n in ("v_a[1]", "v_a[2]")]
    tunables = [s0.port[n].value_reference for n in ("K_D_dev[4]", "v_max", "U")]
    out = {b: [] for b in slaves}
    saved = {}
    for b, s in slaves.items():
        t = 0.0
        for k in range(300):
            q = np.sin(0.05 * k + np.arange(6)) * 1e-3 * (1 + 30 * (k % 41 == 0))
            qd = np.cos(0.04 * k + np.arange(6)) * 1e-2
            hub = [min(k * 1e-3, 0.2) * 5.0, 5.0 if k < 200 else 0.0]
            if k % 3 == 0:  # another order than the block's: the values are staged from the variables
                order = list(range(len(vr)))[::-1]
                values = (list(q) + list(qd) + hub)
                call(b, s.set_real, [vr[i] for i in order], [values[i] for i in order])
            else:
                call(b, s.set_real, vr, list(q) + list(qd) + hub)
            if k == 100:
                call(b, s.set_real, tunables, [2.0 * s._values["K_D_dev[4]"], 120.0, 0.6])
            if k == 150:
                saved[b] = call(b, s._get_fmu_state)
            if k == 250:
                call(b, s._set_fmu_state, saved[b])
                t = 0.15
            out[b].append(call(b, s.get_real, va))
            assert call(b, s.do_step, t, 1e-3), k
            t += 1e-3
    assert type(slaves["c"]._law) is CompiledFeedforwardLaw  # rebuilt by the tunable change and the restore
    a, b = np.array(out["numpy"]), np.array(out["c"])
    assert np.abs(a).max() > 10.0
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * np.abs(a).max())
