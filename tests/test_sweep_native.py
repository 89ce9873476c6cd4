"""``pipe-cosim sweep`` on the native FMUs (the default): Monte Carlo samples of compiled-in plant parameters run on
native variants built in the workers for exactly their values, agree with the Python-FMU sweep of the same samples,
share one variant per sample between controllers and the twin, and are built once; concurrent requests of one
variant give one valid FMU; a native FMU's refusal reaches the user with its own message. Runs are 1 s long."""
from __future__ import annotations

import zipfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from harness.cli import build_parser, main
from harness.errors import HarnessError
from harness.packaging.native_fmu import variant_builder
from harness.packaging.variants import compiled_in, ensure_variant
from harness.sweep.execute import run_point
from harness.sweep.fmus import FMURef
from harness.sweep.plan import TABLE, PointTask, plan_sweep
from harness.sweep.table import error_summary, read_table
from harness.studies.scenarios import load

CASE = "appendix-w1-u0.5-ar"
MC = ("--samples", "2", "--uncertain", "EI=10%", "--uncertain", "m_tip=50%", "--seed", "5", "--stop", "1")
COMPARED = ("lateral_deflection_reduction_db", "lateral_peak_reduction_db", "lateral_deflection_rms", "lateral_peak",
            "peak_voltage")


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as c:
        yield c


def sweep(capsys, *args):
    code = main(["sweep", "--no-progress", "--no-figures", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_native_monte_carlo_runs_on_variants_equal_to_the_python_sweep_and_builds_each_once(capsys, fmu_dir,
                                                                                            tmp_path, cluster):
    common = (*MC, "--scheduler", cluster.scheduler_address, "--fmu-dir", fmu_dir)
    code, out, err = sweep(capsys, *common, "--out", str(tmp_path / "native"))
    assert code == 0, err
    assert "2 point(s) built their native variant in the workers" in out and "2 on native FMUs" in out
    native = read_table(tmp_path / "native" / TABLE)
    code, out, err = sweep(capsys, *common, "--fmus", "python", "--out", str(tmp_path / "python"))
    assert code == 0, err
    python = read_table(tmp_path / "python" / TABLE)
    variants = Path(fmu_dir) / "native" / "variants"
    for n, p in zip(native, python):
        assert (n["EI"], n["m_tip"]) == (p["EI"], p["m_tip"]) and n["status"] == p["status"] == "ok"
        assert (n["fmus"], p["fmus"]) == ("native", "python") and n["fmu_notes"] == ""
        assert Path(n["plant_fmu"]).parent.parent == variants and p["plant_fmu"] == str(Path(fmu_dir) /
                                                                                         "RotatingPipe.fmu")
        fixed = compiled_in(n["plant_fmu"])  # the variant has exactly the sample's values compiled in
        assert float(fixed["EI"]) == n["EI"] and float(fixed["m_tip"]) == n["m_tip"]
        for k in COMPARED:  # native and Python plant agree to ~1e-14; a wrong variant (EI off by %) is 1e-3 off
            assert n[k] == pytest.approx(p[k], rel=1e-6, abs=0), k
    assert native[0]["lateral_deflection_reduction_db"] != pytest.approx(native[1]["lateral_deflection_reduction_db"],
                                                                         rel=1e-4)

    # another controller, the same samples: the same plant variants, none built again
    code, out, err = sweep(capsys, *common, "--controller", "PDController", "--out", str(tmp_path / "pd"))
    assert code == 0, err
    assert "built their native variant" not in out and "2 on native FMUs" in out
    pd = read_table(tmp_path / "pd" / TABLE)
    assert [r["plant_fmu"] for r in pd] == [r["plant_fmu"] for r in native]


def test_the_twin_and_the_case_of_a_sample_share_the_plant_variant(fmu_dir, tmp_path):
    args = build_parser().parse_args(["sweep", *MC, "--fmu-dir", fmu_dir, "--out", str(tmp_path)])
    plan = plan_sweep(args)
    for p in plan.points:
        refs = dict(plan.task(p).fmus)
        assert refs["plant"] == refs["twin_plant"] and refs["plant"].model == "RotatingPipe"
        assert dict(refs["plant"].compiled) == {"EI": dict(p.values)["EI"], "m_tip": dict(p.values)["m_tip"]}
        assert refs["controller"].model == "" and refs["controller"].kind == "native"  # the nominal controller
        assert refs["plant"].fallback == str(Path(fmu_dir) / "RotatingPipe.fmu")


def _build(args):
    native_dir, ei = args
    path, seconds = ensure_variant(native_dir, "RotatingPipe", {"EI": ei}, variant_builder("RotatingPipe"), win64=False)
    return str(path), seconds


def test_concurrent_requests_of_one_variant_give_one_valid_fmu(tmp_path):
    import multiprocessing

    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
        results = list(pool.map(_build, [(str(tmp_path), 9.1), (str(tmp_path), 9.1)]))
    (a, ta), (b, tb) = results
    assert a == b and sorted([ta > 0, tb > 0]) == [False, True]  # one built it, the other waited and used it
    names = zipfile.ZipFile(a).namelist()
    assert "binaries/linux64/RotatingPipe.so" in names and not any("win64" in n for n in names)  # linux64 only
    assert float(compiled_in(a)["EI"]) == 9.1
    assert [p.name for p in (tmp_path / "variants").iterdir() if not p.name.endswith(".lock")] == [Path(a).parent.name]


def _task(fmu_dir, plant_ref=None):
    scenarios = load()
    case, twin = scenarios[CASE].with_(stop_time=0.1), scenarios[scenarios[CASE].twin].with_(stop_time=0.1)
    native = Path(fmu_dir) / "native"
    fmus = ()
    if plant_ref is not None:
        fmus = (("plant", plant_ref), ("controller", FMURef(str(native / "AdaptiveRobustController.fmu"), "native")),
                ("twin_plant", plant_ref), ("twin_controller", FMURef(str(native / "PassiveController.fmu"), "native")))
    return PointTask("p", case, twin, str(native / "RotatingPipe.fmu"), str(native / "AdaptiveRobustController.fmu"),
                     str(native / "PassiveController.fmu"), (("plant.EI", "9.0"),), fmus=fmus)


def test_a_native_refusal_reaches_the_user_and_falls_back_to_python(fmu_dir, tmp_path, capsys):
    # the native set (built by the sweep's choice, as pipe-cosim run builds it)
    plan_sweep(build_parser().parse_args(["sweep", "--grid", "U=0.5:0.5:1", "--fmu-dir", fmu_dir, "--out",
                                          str(tmp_path)]))
    out = run_point(_task(fmu_dir))  # the nominal native plant given EI = 9: its own message, in the summary too
    line = error_summary(out["error"])
    assert "fmi2SetReal returned fmi2Error" in line and "parameter 'EI' = 9.0 N.m2 is not accepted" in line
    assert "compiled into this native FMU" in line and "--set EI=VALUE builds another" in line
    ref = FMURef(str(Path(fmu_dir) / "native" / "RotatingPipe.fmu"), "native",
                 fallback=str(Path(fmu_dir) / "RotatingPipe.fmu"))
    out = run_point(_task(fmu_dir, ref))  # with a Python FMU to fall back to: the point runs, and says why
    assert out["error"] == "" and out["fmus"] == "native + python"
    assert out["plant_fmu"] == str(Path(fmu_dir) / "RotatingPipe.fmu")
    assert any("the native FMU refused" in n and "'EI' = 9.0" in n for n in out["fmu_notes"])


def test_bad_fmus_value_is_exit_2_with_the_accepted_values(capsys, fmu_dir, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--fmus", "fast", "--grid", "U=0:1:2", "--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--fmus" in err and "'native'" in err and "'python'" in err


def test_a_variant_that_cannot_be_built_falls_back_to_the_python_fmu_with_the_reason(tmp_path):
    from harness.sweep.fmus import resolve

    ref = FMURef(str(tmp_path / "variants" / "x" / "RotatingPipe.fmu"), "native", "RotatingPipe", (("EI", -1.0),),
                 str(tmp_path), 0.0, fallback="dist/RotatingPipe.fmu")
    path, kind, note, seconds = resolve("plant", ref)
    assert (path, kind, seconds) == ("dist/RotatingPipe.fmu", "python", 0.0)
    assert note.startswith("plant RotatingPipe: Python FMU (no native RotatingPipe variant with --set EI=-1")
    assert "EI" in note and "not accepted" in note
    with pytest.raises(HarnessError, match="plant: no native RotatingPipe variant"):  # no Python FMU to run instead
        resolve("plant", FMURef(ref.path, "native", ref.model, ref.compiled, ref.native_dir))


def test_a_variant_built_from_cached_objects_is_the_same_binary(tmp_path, monkeypatch):
    from harness.packaging.native_fmu import build_native_fmus

    monkeypatch.setenv("PIPE_COSIM_CACHE", str(tmp_path / "cache"))
    binaries = []
    for k, cache in enumerate((False, True, True)):  # one command; filling the object cache; from the cache
        fmu, = build_native_fmus(tmp_path / str(k), 3, ["RotatingPipe"], {"EI": 9.3}, win64=False,
                                 cache_objects=cache)
        binaries.append(zipfile.ZipFile(fmu).read("binaries/linux64/RotatingPipe.so"))
    assert binaries[0] == binaries[1] == binaries[2]
    cached = sorted(p.name.split("-")[0] for p in (tmp_path / "cache" / "native-objects").iterdir())
    assert cached == ["fmi2_cosim", "pipe_kernel"]  # the sources that include nothing made for the values
