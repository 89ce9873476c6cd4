"""Gains are tied to coordinates (issue 13, section 1): the plant FMU publishes its basis and n as constants,
the full-state controller FMUs declare the basis and n their gains are for, the harness refuses a mismatch
before time zero with a message naming both, and ``pipe-cosim build --basis NAME --modes N`` builds a
consistent set."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
from fmpy import read_model_description
from fmu_support import Instance, built_fmus, expect_error

from fmu_controller.laws import default_gains
from harness.cli import main as cli_main
from harness.cosim.fmi import FMUInstance
from harness.cosim.system import System
from harness.errors import ConnectionMismatchError


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


def constants(fmu: Path) -> dict:
    md = read_model_description(str(fmu))
    return {v.name: v for v in md.modelVariables if v.variability == "constant"}


def test_default_build_publishes_the_patch_basis(fmus):
    for model in ("RotatingPipe", "AdaptiveRobustController", "PDController"):
        c = constants(fmus[model])
        assert c["basis"].type == "String" and c["basis"].start == "patch" and c["basis"].causality == "local"
        assert c["n_modes"].type == "Integer" and c["n_modes"].start == "3" and c["n_modes"].causality == "local"
    assert "basis" not in constants(fmus["PassiveController"])  # no gains: works with any coordinates
    md = read_model_description(str(fmus["AdaptiveRobustController"]))
    start = {v.name: float(v.start) for v in md.modelVariables if v.name.startswith("K_D[")}
    assert [start[f"K_D[{k}]"] for k in range(1, 7)] == list(default_gains(3, "patch")["adaptive_robust"]["K_D"])


def test_build_with_another_basis_and_a_mismatch_refused_before_time_zero(fmus, tmp_path):
    assert cli_main(["build", "--basis", "seed", "--modes", "3", "--out", str(tmp_path),
                     "--model", "AdaptiveRobustController"]) == 0
    seed_ctrl = tmp_path / "AdaptiveRobustController.fmu"
    assert constants(seed_ctrl)["basis"].start == "seed"
    md = read_model_description(str(seed_ctrl))
    start = {v.name: float(v.start) for v in md.modelVariables if v.name.startswith("Lambda[")}
    assert [start[f"Lambda[{k}]"] for k in range(1, 7)] == list(default_gains(3, "seed")["adaptive_robust"]["Lambda"])
    plant = FMUInstance(fmus["RotatingPipe"], "plant")
    ctrl = FMUInstance(seed_ctrl, "controller")
    try:
        with pytest.raises(ConnectionMismatchError) as info:
            System([plant, ctrl]).check()
        text = str(info.value)
        assert "FMU 'controller' (AdaptiveRobustController) declares the generalised coordinates of basis " \
               "'seed' with n_modes = 3" in text
        assert "FMU 'plant' (RotatingPipe) those of basis 'patch' with n_modes = 3" in text
    finally:
        plant.close()
        ctrl.close()


def var(name, type_, causality, variability="continuous", start=None):
    return SimpleNamespace(name=name, type=type_, causality=causality, variability=variability, start=start,
                           feedthrough=())


class Fake:
    def __init__(self, name, basis, n):
        self.name, self.model_name, self.path = name, f"Model_{name}", Path(f"{name}.fmu")
        io = ("output", "input") if name == "plant" else ("input", "output")
        vs = [var("q", "Real", io[0]), var("v", "Real", io[1])]
        if basis is not None:
            vs += [var("basis", "String", "local", "constant", basis), var("n_modes", "Integer", "local", "constant",
                                                                              str(n))]
        self.variables = {v.name: v for v in vs}

    def names(self, causality):
        return [n for n, v in self.variables.items() if v.causality == causality]


@pytest.mark.parametrize("controller, ok", [(("patch", 3), True), (("patch", 4), False), (("seed", 3), False),
                                            ((None, None), True)])
def test_check_compares_basis_and_n(controller, ok):
    system = System([Fake("plant", "patch", 3), Fake("controller", *controller)])
    if ok:
        system.check()
    else:
        with pytest.raises(ConnectionMismatchError, match=f"basis {controller[0]!r} with n_modes = {controller[1]}"):
            system.check()


@pytest.mark.parametrize("model", ["RotatingPipe", "AdaptiveRobustController"])
def test_basis_and_n_cannot_be_set_and_the_instance_stays_usable(fmus, model):
    inst = Instance(fmus[model], "constants")
    try:
        expect_error(inst, lambda: inst.set(basis="seed"), "'basis' has causality 'local' and cannot be set")
        expect_error(inst, lambda: inst.set(n_modes=4), "'n_modes' has causality 'local' and cannot be set")
        assert inst.get("basis") == "patch" and inst.get("n_modes") == 3
        inst.initialize()
        inst.step(1e-3)
    finally:
        inst.close()
