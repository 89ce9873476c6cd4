"""Model data of the native controllers' default law and observer, computed by numpy at build time.

``fmu_controller/native/feedforward.h`` (the default law, ``fmu_controller/robust.py``) and
``fmu_controller/native/sensor.c`` (the Kalman filter, ``fmu_controller/observer.py``) need matrices of the
controller's nominal model, linearised about q = 0. They depend on the compiled-in nominal parameters and on
three scalars that stay settable at run time: ``piezo_stiffness`` (the patch basis changes with it: one data set
per value), ``U`` and ``damping_beta``. The model is polynomial in those scalars (``U``: degree 2 in K and P,
degree 1 in C; ``damping_beta``: degree 1 in C), so the coefficients are taken from exact samples
(``U`` = 0, 1, 2; ``damping_beta`` = 0, 1) and the C code evaluates the polynomial. The build checks the
reconstruction against a direct linearisation at other values (``NativeBuildError`` above 1e-12 relative), so a
change of the model that breaks the polynomial structure is refused instead of compiled in.

Arrays (``m = 2 n`` coordinates, ``N`` channels; index ``s`` = piezo_stiffness, ``j`` = power of U)::

    QS_K[s][j][4][m][m], QS_P[s][j][4][m]   K_i, P_i of QuasiStaticModel (i: 1, Om, Om^2, Omd) per U^j
    QS_KPEA[s][m][N], QS_PINV[s][N][m], QS_TIP[s][m]
    OB_M[s][m][m], OB_MINV[s][m][m]          the nominal mass matrix and its inverse (observer only)
    OB_C[s][j][2][m][m]                      C0, C1 (C = C0 + Om C1) per U^j, at damping_beta = 0
    OB_CB[s][2][m][m]                        their damping_beta coefficient
    OB_H[s][N][m]                            sensor matrix H = K_pea^T / C_p
    OB_PPAR[s][j][2][4][m]                   the load's sensitivity to rho_fluid, m_tip (relative) per U^j
                                             (NominalDynamics.P_par: the disturbance states' loads)
"""
from __future__ import annotations

import numpy as np

from harness.packaging.metadata import BuildError

U_SAMPLES = (0.0, 1.0, 2.0)
CHECK = (0.37, 0.013)  # (U, damping_beta) of the build-time check


def _array(name: str, a) -> str:
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        raise BuildError(f"{name}: the nominal model gave non-finite numbers")

    def rec(x):
        if x.ndim == 1:
            return "{" + ", ".join(repr(float(v)) for v in x) + "}"
        return "{" + ",\n ".join(rec(y) for y in x) + "}"
    dims = "".join(f"[{d}]" for d in a.shape)
    return f"static const double {name}{dims} = {rec(a)};"


def _quadratic(f0, f1, f2):
    """Coefficients [a, b, c] of a + U b + U^2 c through samples at U = 0, 1, 2."""
    c = 0.5 * (f2 - 2.0 * f1 + f0)
    return np.array([f0, f1 - f0 - c, c])


def _check(name, direct, rebuilt):
    scale = max(float(np.max(np.abs(direct))), 1e-300)
    err = float(np.max(np.abs(direct - rebuilt))) / scale
    if err > 1e-12:
        raise BuildError(f"{name}: the nominal model is not polynomial in U, damping_beta as the native controller "
                         f"assumes (reconstruction error {err:.3g} relative); rebuild the Python FMU instead")


def controller_data(slave, observer: bool) -> str:
    """C source of the arrays above for a controller slave (its compiled-in nominal parameters)."""
    from fmu_controller.observer import NominalDynamics
    from fmu_controller.robust import QuasiStaticModel
    from fmu_plant.fmi.plant import plant_parameters
    from fmu_plant.model import PipeModel

    base = plant_parameters(slave._values, slave.nominal)
    out = {k: [] for k in ("QS_K", "QS_P", "QS_KPEA", "QS_PINV", "QS_TIP", "OB_M", "OB_MINV", "OB_C", "OB_CB", "OB_H",
                                   "OB_PPAR")}
    for stiff in (False, True):
        def model(U, beta=0.0):
            changes = dict(U=U, piezo_stiffness=stiff)
            if observer:
                changes["damping_beta"] = beta
            return PipeModel(base.replace(**changes), slave.n_modes, slave.basis)

        samples = [model(U) for U in U_SAMPLES]
        qs = [QuasiStaticModel.from_model(m) for m in samples]
        K = _quadratic(*[q.K for q in qs])  # (3, 4, m, m)
        P = _quadratic(*[q.P for q in qs])
        U, beta = CHECK
        direct_model = model(U, beta)
        direct = QuasiStaticModel.from_model(direct_model)
        _check("K", direct.K, K[0] + U * K[1] + U * U * K[2])
        _check("P", direct.P, P[0] + U * P[1] + U * U * P[2])
        out["QS_K"].append(K)
        out["QS_P"].append(P)
        out["QS_KPEA"].append(qs[0].K_pea)
        out["QS_PINV"].append(np.linalg.pinv(qs[0].K_pea))
        out["QS_TIP"].append(qs[0].tip)
        if observer:
            dyn = [NominalDynamics(m) for m in samples]
            C = _quadratic(*[np.array(d.C) for d in dyn])  # (3, 2, m, m)
            CB = np.array(NominalDynamics(model(0.0, 1.0)).C) - np.array(dyn[0].C)
            d = NominalDynamics(direct_model)
            _check("C", np.array(d.C), C[0] + U * C[1] + U * U * C[2] + beta * CB)
            _check("M", d.M, dyn[0].M)
            PP = _quadratic(*[q.P_par for q in dyn])  # (3, 2, 4, m)
            _check("P_par", d.P_par, PP[0] + U * PP[1] + U * U * PP[2])
            out["OB_M"].append(dyn[0].M)
            out["OB_MINV"].append(np.linalg.inv(dyn[0].M))
            out["OB_C"].append(C)
            out["OB_CB"].append(CB)
            out["OB_H"].append(dyn[0].H)
            out["OB_PPAR"].append(PP)
    names = ["QS_K", "QS_P", "QS_KPEA", "QS_PINV", "QS_TIP"]
    if observer:
        names += ["OB_M", "OB_MINV", "OB_C", "OB_CB", "OB_H", "OB_PPAR"]
    parts = ["#define HAS_QUASI_STATIC 1"] + [_array(n, out[n]) for n in names]
    return "\n".join(parts)
