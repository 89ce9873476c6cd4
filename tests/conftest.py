"""Fixtures shared by the test modules."""
from __future__ import annotations

import pytest
from fmu_support import built_fmus
from native_support import native_fmus


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> str:
    """The folder of the four FMUs built once for the test session (tests/fmu_support.built_fmus)."""
    fmus = built_fmus(tmp_path_factory)
    return str(next(iter(fmus.values())).parent)


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    """{model: path} of the native FMUs built once for the test session (tests/native_support.native_fmus)."""
    return native_fmus(tmp_path_factory)


@pytest.fixture(scope="module")
def python_fmus(tmp_path_factory):
    """{model: path} of the Python FMUs built once for the test session (tests/fmu_support.built_fmus)."""
    return built_fmus(tmp_path_factory)
