"""Rotation with flow (DESIGN.md section 3): the discharging fluid damps the free vibration of the
spinning pipe too. At small U the lateral eigenvalues move into the left half-plane in proportion to
M U; first-order perturbation gives Re(lambda_k) = -M U psi_k(L)^2 / (2 m_k), which for the
non-rotating cantilever modes is -2 beta U / L (tests/test_benchmarks_flow.py) and changes only as much
as the rotating mode shapes do (a few per cent at the speeds below)."""
import numpy as np
import pytest

from fmu_plant import PipeModel, PlantParameters
from fmu_plant.analysis import modal_analysis


def lateral_real_parts(omega, U, n=8):
    p = PlantParameters(omega=omega, U=U, spinup_profile="constant", piezo_length=0.0, m_tip=0.0)
    r = modal_analysis(PipeModel(p, n, basis="modal"))
    return p, np.array([z.real for z, k in zip(r.eigenvalues, r.kinds) if k == "lateral"][:3])


@pytest.mark.parametrize("omega", [1.0, 3.0])
def test_flow_damps_the_spinning_pipe_in_proportion_to_MU(omega):
    _, re0 = lateral_real_parts(omega, 0.0)
    assert np.all(np.abs(re0) < 1e-9)  # no flow: conservative gyroscopic system, marginally stable
    p, re1 = lateral_real_parts(omega, 0.01)
    _, re2 = lateral_real_parts(omega, 0.02)
    assert np.all(re1 < 0)
    np.testing.assert_allclose(re2 / re1, 2.0, rtol=2e-3)
    np.testing.assert_allclose(re1, -2 * p.mass_ratio * 0.01 / p.L, rtol=0.03)
