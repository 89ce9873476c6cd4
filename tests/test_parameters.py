"""Parameter validation: every rejected class names the parameter and the accepted range."""
import math

import pytest

from fmu_plant import InputError, ParameterError, PipeModel, PlantParameters, parse_assignment
from fmu_plant.parameters import PARAMETER_SPECS


def test_defaults_are_the_seed_table_and_documented_decisions():
    p = PlantParameters()
    assert (p.L, p.r_out, p.r_in, p.EI, p.rho, p.r_hub) == (1.0, 0.025, 0.02, 8.9782, 2766.0, 0.05)
    assert p.piezo_x0 + p.piezo_length / 2 == pytest.approx(p.L / 2)  # patch in the middle, 0.2 m
    assert p.piezo_length == 0.2 and p.t_spinup == 8.0
    assert p.youngs_modulus == pytest.approx(p.EI / (math.pi / 4 * (0.025**4 - 0.02**4)))
    assert p.piezo_thickness and p.v_max / p.piezo_thickness <= 0.5e6  # within the PZT-5A rating


@pytest.mark.parametrize("name", [s.name for s in PARAMETER_SPECS if s.kind == "real"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_rejected(name, bad):
    with pytest.raises(ParameterError) as err:
        PlantParameters(**{name: bad})
    assert err.value.name == name and "finite" in str(err.value)


@pytest.mark.parametrize("name", ["L", "r_out", "EI", "rho", "t_spinup", "piezo_width", "piezo_thickness",
                                  "piezo_E", "piezo_eps33", "v_max"])
def test_positive_quantities(name):
    for bad in (0.0, -1.0):
        with pytest.raises(ParameterError, match=name):
            PlantParameters(**{name: bad})


@pytest.mark.parametrize("name", ["m_tip", "rho_fluid", "r_hub", "U", "r_in", "piezo_rho", "damping_beta",
                                  "piezo_x0", "piezo_length"])
def test_negative_masses_and_lengths_rejected(name):
    with pytest.raises(ParameterError, match=rf"'{name}'.*\[0"):
        PlantParameters(**{name: -1e-3})


def test_inner_radius_must_be_below_outer():
    for r_in in (0.025, 0.03):
        with pytest.raises(ParameterError, match="r_in.*r_out"):
            PlantParameters(r_in=r_in)


def test_patch_outside_the_pipe():
    with pytest.raises(ParameterError, match="piezo_x0.*lies on the pipe"):
        PlantParameters(piezo_x0=0.9, piezo_length=0.2)
    with pytest.raises(ParameterError, match="piezo_length"):
        PlantParameters(piezo_x0=0.0, piezo_length=1.5)
    PlantParameters(piezo_x0=0.8, piezo_length=0.2)  # ends exactly at the tip: accepted


def test_bare_pipe_has_no_coupling():
    model = PipeModel(PlantParameters(piezo_length=0.0), 3)
    assert not model.K_pea.any() and not model.sensor_voltages(model.K_elastic[0]).any()


@pytest.mark.parametrize("name, bad", [("spinup_profile", "linear"), ("end_velocity", "inertial"),
                                        ("piezo_stiffness", "maybe"), ("piezo_stiffness", 2)])
def test_switches_accept_only_their_choices(name, bad):
    with pytest.raises(ParameterError, match=name):
        PlantParameters(**{name: bad})


def test_unknown_names_and_assignments():
    with pytest.raises(ParameterError, match="known parameter name"):
        PlantParameters().replace(Ux=1.0)
    with pytest.raises(ParameterError, match="known parameter name"):
        parse_assignment("Ux=1")
    with pytest.raises(ParameterError, match="NAME=VALUE"):
        parse_assignment("U")
    with pytest.raises(ParameterError, match="'U'"):
        parse_assignment("U=fast")
    assert parse_assignment("piezo_stiffness=false") == ("piezo_stiffness", False)
    assert parse_assignment("omega=2") == ("omega", 2.0)


@pytest.mark.parametrize("n", [0, 21, 2.5, True])
def test_mode_count_range(n):
    with pytest.raises(InputError, match="n_modes"):
        PipeModel(PlantParameters(), n)


def test_unknown_basis():
    with pytest.raises(ValueError, match="basis"):
        PipeModel(PlantParameters(), 3, basis="fourier")
