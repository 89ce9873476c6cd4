"""pipe-cosim run's choice of FMUs (harness/studies/fmu_choice.py): the native set by default, the Python FMUs by
--fmus python or where the native set cannot run a case, always with the reason; no FMU is stepped here."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from harness.packaging import native_fmu
from harness.studies.fmu_choice import FMUChooser
from harness.studies.report import fmu_lines
from harness.studies.run import fmu_path
from harness.studies.scenarios import load

SCENARIOS = load()


@pytest.fixture(scope="module")
def chooser(fmu_dir):
    return FMUChooser(Path(fmu_dir), "native", fmu_path)


def test_python_mode_uses_the_python_fmus_and_says_nothing(fmu_dir):
    choice = FMUChooser(Path(fmu_dir), "python", fmu_path).choose(SCENARIOS["appendix-w1-u0.5-pd"])
    assert (choice.plant.parent, choice.controller.parent) == (Path(fmu_dir), Path(fmu_dir))
    assert choice.label == "python" and choice.notes == []


def test_native_by_default(chooser, fmu_dir):
    pd = chooser.choose(SCENARIOS["appendix-w1-u0.5-pd"])
    assert pd.label == "native" and pd.notes == []
    assert pd.plant == Path(fmu_dir) / "native" / "RotatingPipe.fmu"
    for name in ("appendix-w1-u0.5-ar", "appendix-w1-u0.5-sensor", "full-w2-u1-ar"):  # default law, observer
        choice = chooser.choose(SCENARIOS[name])
        assert choice.label == "native" and choice.notes == [], name


def test_values_compiled_in_at_other_values_get_a_native_variant(chooser, fmu_dir):
    choice = chooser.choose(SCENARIOS["layers-1m-w1-u0.5-passive"])  # piezo_x0 = 0, piezo_length = 1 m
    assert choice.label == "native" and choice.notes == []
    assert choice.plant != Path(fmu_dir) / "native" / "RotatingPipe.fmu" and "native" in choice.plant.parts
    again = chooser.choose(SCENARIOS["layers-1m-w2-u1-passive"])  # same layout: the same variant
    assert again.plant == choice.plant


def test_without_a_c_compiler_the_python_fmus_run_and_the_report_says_why(fmu_dir, tmp_path, monkeypatch):
    for name in ("RotatingPipe", "PDController"):
        shutil.copy(Path(fmu_dir) / f"{name}.fmu", tmp_path / f"{name}.fmu")

    def no_compiler(compiler=None):
        raise native_fmu.NativeBuildError("no C compiler found (looked for $CC, cc, gcc)")

    monkeypatch.setattr(native_fmu, "find_compiler", no_compiler)
    choice = FMUChooser(tmp_path, "native", fmu_path).choose(SCENARIOS["appendix-w1-u0.5-pd"])
    assert choice.label == "python" and choice.plant == tmp_path / "RotatingPipe.fmu"
    assert all("no C compiler" in note for note in choice.notes) and len(choice.notes) == 2
    lines = "\n".join(fmu_lines([{"name": "appendix-w1-u0.5-pd", "fmus": choice.label,
                                  "fmu_notes": choice.notes}]))
    assert "on the Python FMUs (dist/): appendix-w1-u0.5-pd" in lines and "no C compiler" in lines


def test_a_refused_parameter_falls_back_with_the_fmus_message(chooser):
    bad = SCENARIOS["appendix-w1-u0.5-pd"]
    choice = chooser.choose(bad, [("plant.max_internal_step", "-1")])
    assert "plant RotatingPipe: Python FMU (the native FMU refused" in choice.notes[0]


def test_bad_mode_is_refused(fmu_dir):
    with pytest.raises(Exception, match="--fmus 'c'.*native, python"):
        FMUChooser(Path(fmu_dir), "c", fmu_path)
