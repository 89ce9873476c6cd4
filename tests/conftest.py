"""Fixtures shared by the test modules."""
from __future__ import annotations

import pytest
from fmu_support import built_fmus


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> str:
    """The folder of the four FMUs built once for the test session (tests/fmu_support.built_fmus)."""
    fmus = built_fmus(tmp_path_factory)
    return str(next(iter(fmus.values())).parent)
