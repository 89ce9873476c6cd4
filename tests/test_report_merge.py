"""results/report.md covers every run into its folder: a later run of one case replaces that row only."""
from __future__ import annotations

from harness.studies.report import INDEX, write_report


def rows(names, value):
    return [{"name": n, "label": n, "description": f"{n} description", "metrics": {"lateral_deflection_rms": value},
             "figures": [], "error": None} for n in names]


def test_a_run_of_one_case_updates_its_row_and_keeps_the_others(tmp_path):
    write_report(tmp_path, rows(["a-passive", "a-ar", "b-ar"], 1e-3), "pipe-cosim run")
    write_report(tmp_path, rows(["a-ar"], 2e-3), "pipe-cosim run a-ar")
    report = (tmp_path / "report.md").read_text()
    table = [line for line in report.splitlines() if line.startswith("| ") and "case" not in line]
    assert [line.split(" | ")[0][2:] for line in table] == ["a-passive", "a-ar", "b-ar"]
    assert "| a-ar | 2.000 |" in report and "| b-ar | 1.000 |" in report
    assert "`pipe-cosim run`" in report and (tmp_path / INDEX).exists()


def test_a_damaged_index_starts_a_new_report(tmp_path):
    (tmp_path / INDEX).write_text("{not json")
    write_report(tmp_path, rows(["x"], 1e-3), "pipe-cosim run x")
    assert "| x | 1.000 |" in (tmp_path / "report.md").read_text()


def test_the_report_includes_the_monte_carlo_table_when_the_study_ran_into_its_folder(tmp_path):
    write_report(tmp_path, rows(["x"], 1e-3), "pipe-cosim run x")
    report = (tmp_path / "report.md").read_text()
    assert "## Robustness (Monte Carlo" in report and "Not part of this run" in report
    (tmp_path / "mc").mkdir()
    (tmp_path / "mc" / "robustness.md").write_text("| case | controller |\n|---|---|\n| c | AR |\n")
    (tmp_path / "mc" / "robustness.png").write_bytes(b"\x89PNG")
    write_report(tmp_path, rows(["x"], 1e-3), "pipe-cosim run x")
    report = (tmp_path / "report.md").read_text()
    assert "| c | AR |" in report and "(mc/robustness.png)" in report and "Not part of this run" not in report
