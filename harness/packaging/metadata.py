"""What every FMU and archive we build says about itself: version, author, license, requirements, the seed.
"""
from __future__ import annotations

from fmu_common import VERSION as PROJECT_VERSION  # noqa: F401 (re-exported) the package metadata's version
#: What the bundled code needs besides the Python standard library (same bounds as pyproject.toml).
REQUIREMENTS = ("numpy>=1.24", "scipy>=1.10")
PYTHON_REQUIREMENT = ">=3.10"
BUNDLED_TOPS = ("fmu_common", "fmu_plant", "fmu_controller", "pythonfmu")
SEED = ("S. Khajehpour and V. Azadi, \"Vibration suppression of a rotating flexible cantilever pipe conveying "
        "fluid using piezoelectric layers\", Latin American Journal of Solids and Structures 12 (2015) 1042-1060")
AUTHOR = "pipe-cosim developers"
LICENSE = "MIT"
COPYRIGHT = "Copyright (c) 2026 pipe-cosim developers"  # as in LICENSE


class BuildError(RuntimeError):
    """The FMUs could not be built; the message says why."""


