"""Physics of the rotating fluid-conveying pipe with piezo layers (Khajehpour & Azadi 2015), numpy only.

No FMI here: the plant FMU (``fmu_plant.fmu``) is a thin adapter over these objects.
"""
from .errors import DivergenceError, InputError, ParameterError, PlantError
from .hub import hub_motion
from .integrators import INTEGRATORS, NewmarkIntegrator, ScipyReference
from .model import PipeModel
from .parameters import PARAMETER_SPECS, PlantParameters, parse_assignment

__all__ = [
    "PlantParameters", "PARAMETER_SPECS", "parse_assignment", "PipeModel", "NewmarkIntegrator",
    "ScipyReference", "INTEGRATORS", "hub_motion", "PlantError", "ParameterError", "InputError",
    "DivergenceError",
]
