"""Helpers of the FMU tests (tests/test_fmu_*.py): one build per test session, an FMPy ``FMU2Slave``
wrapper that records log messages, and the pure-code reference runs the FMUs are compared with."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from harness.packaging.build import build_fmus

MODELS = ("RotatingPipe", "AdaptiveRobustController", "PDController", "PassiveController")
N_MODES = 3
_BUILDS: dict[str, dict[str, Path]] = {}
_EXTRACTED: dict[Path, str] = {}


def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """The four FMUs (n = 3), built once per test session."""
    if "main" not in _BUILDS:
        out = tmp_path_factory.mktemp("fmus")
        _BUILDS["main"] = {p.stem: p for p in build_fmus(out, N_MODES)}
    return _BUILDS["main"]


def extracted(fmu: Path) -> str:
    if fmu not in _EXTRACTED:
        _EXTRACTED[fmu] = extract(str(fmu), unzipdir=str(fmu.parent / f"{fmu.stem}.extracted"))
    return _EXTRACTED[fmu]


class Instance:
    """One FMU instance in this process through FMPy's low-level FMU2Slave, with its log messages."""

    def __init__(self, fmu: Path, name: str = "instance", logging: bool = True, unzip_dir: str | None = None):
        self.md = read_model_description(str(fmu))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self._callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)  # keep a reference: the FMU calls it
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip_dir or extracted(fmu),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=logging, callbacks=self._callbacks)
        self.t = 0.0

    def _log(self, env, name, status, category, message):
        self.messages.append((status, message.decode("utf-8", "replace")))

    def errors(self) -> list[str]:
        return [m for s, m in self.messages if s >= 3]

    def vr(self, name):
        return self.variables[name].valueReference

    # -- values ---------------------------------------------------------------------------------------
    def set(self, **values):
        self.set_values(values)

    def set_values(self, values: dict):
        for name, value in values.items():
            v = self.variables[name]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            elif v.type in ("Integer", "Enumeration"):
                self.fmu.setInteger([v.valueReference], [int(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean([v.valueReference], [bool(value)])
            else:
                self.fmu.setString([v.valueReference], [str(value)])  # FMPy encodes

    def get(self, name):
        v = self.variables[name]
        if v.type == "Real":
            return self.fmu.getReal([v.valueReference])[0]
        if v.type in ("Integer", "Enumeration"):
            return self.fmu.getInteger([v.valueReference])[0]
        if v.type == "Boolean":
            return self.fmu.getBoolean([v.valueReference])[0]
        return self.fmu.getString([v.valueReference])[0].decode()

    def reals(self, names) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr(n) for n in names]))

    def set_reals(self, names, values):
        self.fmu.setReal([self.vr(n) for n in names], [float(x) for x in values])

    # -- life cycle -------------------------------------------------------------------------------------
    def initialize(self, start_time: float = 0.0, **parameters):
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        self.set_values(parameters)
        self.fmu.exitInitializationMode()
        self.t = start_time
        return self

    def step(self, h: float):
        self.fmu.doStep(self.t, h)
        self.t += h

    def close(self):
        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()


def expect_error(inst: Instance, call, *fragments) -> str:
    """call() must fail with fmi2Error (not fatal) and log a message containing every fragment."""
    before = len(inst.messages)
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == 3, f"expected fmi2Error, got {info.value}"
    new = [m for s, m in inst.messages[before:] if s == 3]
    assert new, "no error message was logged"
    message = new[-1]
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


# -- pure-code references ------------------------------------------------------------------------------
PLANT_OUTPUTS_Q = [f"q1[{k}]" for k in range(1, N_MODES + 1)] + [f"q2[{k}]" for k in range(1, N_MODES + 1)]
PLANT_OUTPUTS_QD = [f"q1_dot[{k}]" for k in range(1, N_MODES + 1)] + [f"q2_dot[{k}]" for k in range(1, N_MODES + 1)]
VA = ["v_a[1]", "v_a[2]"]
VS = ["v_s[1]", "v_s[2]"]


def substeps(h: float, h_max: float) -> tuple[int, float]:
    n = max(1, int(math.ceil(h / h_max - 1e-9)))
    return n, h / n


class PurePlant:
    """The plant as the FMU runs it, without FMI: equal Newmark sub-steps <= h_max per communication step."""

    def __init__(self, params=None, n_modes=N_MODES, t0=0.0, h_max=1e-3):
        from fmu_plant import NewmarkIntegrator, PipeModel, PlantParameters

        self.model = PipeModel(params or PlantParameters(), n_modes)
        self.integ = NewmarkIntegrator(self.model, t0)
        self.h_max = h_max

    def step(self, h, v):
        n, hs = substeps(h, self.h_max)
        for _ in range(n):
            self.integ.step(hs, np.asarray(v, float))

    def outputs(self) -> np.ndarray:
        q, qd = self.integ.q, self.integ.qd
        m = self.model
        return np.concatenate([q, qd, m.sensor_voltages(q), [m.tip_lateral(q), m.tip_axial(q)]])


PLANT_COMPARED = PLANT_OUTPUTS_Q + PLANT_OUTPUTS_QD + VS + ["tip_lateral", "tip_axial"]


def remove_tree(path):
    shutil.rmtree(path, ignore_errors=True)


# -- closed loop ------------------------------------------------------------------------------------------
SEED_CASES = [(1.0, 0.5), (1.0, 1.0), (2.0, 0.5), (2.0, 1.0)]  # (omega rad/s, U m/s), spin-up in 8 s


def closed_loop(plant_fmu: str, controller_fmu: str, omega: float, U: float, stop_time: float = 20.0,
                step: float = 1e-3, record_every: int = 10, plant_parameters: dict | None = None,
                controller_parameters: dict | None = None) -> dict:
    """Plant + controller FMUs stepped by hand with FMU2Slave (Gauss-Seidel: plant outputs -> controller
    inputs -> controller v_a -> plant inputs, then both step); the hub motion (Omega, Omega_dot) goes to the
    controller too where it has those inputs. Returns the recorded time series."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        plant = Instance(Path(plant_fmu), "plant", unzip_dir=extract(plant_fmu, unzipdir=f"{tmp}/p"))
        ctrl = Instance(Path(controller_fmu), "controller", unzip_dir=extract(controller_fmu, unzipdir=f"{tmp}/c"))
        plant.initialize(omega=omega, U=U, **(plant_parameters or {}))
        ctrl.initialize(**(controller_parameters or {}))
        names = PLANT_OUTPUTS_Q + PLANT_OUTPUTS_QD + [n for n in ("Omega", "Omega_dot") if n in ctrl.variables]
        pvr = [plant.vr(n) for n in names]
        cvr = [ctrl.vr(n) for n in names]
        pva, cva = [plant.vr(n) for n in VA], [ctrl.vr(n) for n in VA]
        tip = plant.vr("tip_lateral")
        pf, cf = plant.fmu, ctrl.fmu
        n_steps = int(round(stop_time / step))
        t_rec, tip_rec, v_rec = [], [], []
        for k in range(n_steps + 1):
            cf.setReal(cvr, pf.getReal(pvr))
            v = cf.getReal(cva)
            if k % record_every == 0:
                t_rec.append(k * step)
                tip_rec.append(pf.getReal([tip])[0])
                v_rec.append(v)
            if k == n_steps:
                break
            pf.setReal(pva, v)
            pf.doStep(k * step, step)
            cf.doStep(k * step, step)
        plant.close()
        ctrl.close()
    return {"time": np.array(t_rec), "tip_lateral": np.array(tip_rec), "v_a": np.array(v_rec)}
