"""``pipe-cosim sweep``: a 4-point grid on a 2-worker LocalCluster against single ``pipe-cosim run`` runs of the
same points, Monte Carlo against runs with ``--set plant.NAME``, a failing point, a worker killed mid-sweep,
reruns that skip finished points, bad specifications (exit 2 before any work) and the stability map against
``pipe-cosim modes``. Runs are 1 s long (the metrics are defined before the spin-up ends: docs/harness.md)."""
from __future__ import annotations

import json
import math
import os
import signal

import pytest

from harness.cli import build_parser, main
from harness.cosim.recorder import read_csv
from harness.studies.metrics import KEYS, TWIN_KEYS
from harness.sweep.execute import execute
from harness.sweep.plan import FMU_COLUMNS, STABILITY_KEYS, TABLE, plan_sweep
from harness.sweep.table import read_table

CASE = "appendix-w1-u0.5-ar"
STOP = "1"


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as c:
        yield c


def single_run(capsys, tmp_path, fmu_dir, sets, scenario=CASE, extra=()):
    """The metrics.json of `pipe-cosim run` for one point."""
    out = tmp_path / "single"
    args = ["run", scenario, "--fmus", "python", "--stop", STOP, "--jobs", "1", "--no-progress", "--no-figures",
            "--out", str(out), "--fmu-dir", fmu_dir, *extra]  # the sweep runs the Python FMUs of the folder
    for s in sets:
        args += ["--set", s]
    code = main(args)
    _, err = capsys.readouterr()
    assert code == 0, err
    return json.loads((out / scenario / "metrics.json").read_text())


def sweep(capsys, *args):
    """``pipe-cosim sweep`` on the Python FMUs (compared with `pipe-cosim run --fmus python`, equal); the native
    sweep is tests/test_sweep_native.py's."""
    code = main(["sweep", "--no-progress", *(() if "--fmus" in args else ("--fmus", "python")), *args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_same_metrics(row, metrics, keys):
    for k in keys:
        assert row[k] == metrics[k], k  # the same computation: equal, not merely close


def test_grid_on_two_workers_equals_single_runs_and_reruns_skip(capsys, fmu_dir, tmp_path):
    out = tmp_path / "grid"
    args = ["--grid", "omega=1:2:2", "--grid", "U=0.5:1:2", "--stop", STOP, "--workers", "2", "--out", str(out),
            "--fmu-dir", fmu_dir]
    code, stdout, err = sweep(capsys, *args)
    assert code == 0, err
    assert "on 2 Dask worker(s) (LocalCluster)" in err
    rows = read_table(out / TABLE)
    header = (out / TABLE).read_text().splitlines()[0].split(",")
    assert header == ["point_id", "omega", "U", *KEYS, "oscillation_growth_rate", "stable", *FMU_COLUMNS, "status",
                      "error"]
    assert sorted((r["omega"], r["U"]) for r in rows) == [(1.0, 0.5), (1.0, 1.0), (2.0, 0.5), (2.0, 1.0)]
    # 1 s runs end before the 8 s spin-up does: no post-spin-up window, so the stability columns stay empty
    assert all(math.isnan(r["oscillation_growth_rate"]) and math.isnan(r["stable"]) for r in rows)
    assert len({r["point_id"] for r in rows}) == 4 and all(r["status"] == "ok" for r in rows)
    for r in rows:
        m = single_run(capsys, tmp_path, fmu_dir, [f"omega={r['omega']!r}", f"U={r['U']!r}"])
        assert_same_metrics(r, m, KEYS)
    assert (out / "sweep_heatmap.png").stat().st_size > 1000
    assert "4 point(s): 4 ok, 0 failed" in stdout

    # the same command again: nothing to do
    before = (out / TABLE).read_text()
    code, stdout, err = sweep(capsys, *args)
    assert code == 0, err
    assert "0 point(s) run (4 already in the table)" in stdout and (out / TABLE).read_text() == before

    # an interrupted sweep: one row lost, the last one cut short; the rerun runs exactly those two points
    lines = before.splitlines(keepends=True)
    (out / TABLE).write_text("".join(lines[:2] + lines[3:4] + [lines[4][:30]]))
    code, stdout, err = sweep(capsys, *args)
    assert code == 0, err
    assert "2 point(s) run (2 already in the table)" in stdout
    assert (out / TABLE).read_text() == before  # the same values, in plan order, once each


def test_monte_carlo_perturbs_the_plant_only_and_matches_single_runs(capsys, fmu_dir, tmp_path, cluster):
    out = tmp_path / "mc"
    code, stdout, err = sweep(capsys, "--samples", "2", "--uncertain", "EI=5%", "--uncertain", "m_tip=20%",
                              "--seed", "7", "--stop", STOP, "--scheduler", cluster.scheduler_address,
                              "--keep-timeseries", "--out", str(out), "--fmu-dir", fmu_dir)
    assert code == 0, err
    rows = read_table(out / TABLE)
    for r in rows:
        for name in ("timeseries.csv", "twin_timeseries.csv"):
            series = read_csv(out / "timeseries" / r["point_id"] / name)
            assert series["time"][-1] == pytest.approx(1.0) and len(series["time"]) == 101
            assert "tip_lateral" in series and "v_a[1]" in series
    assert [r["sample"] for r in rows] == [0.0, 1.0] and all(r["status"] == "ok" for r in rows)
    for r in rows:
        assert abs(r["EI"] / 8.9782 - 1) <= 0.05 and abs(r["m_tip"] / 0.1 - 1) <= 0.2
        # plant.NAME: the controller's nominal model is unchanged; the twin sees the same plant
        m = single_run(capsys, tmp_path, fmu_dir, [f"plant.EI={r['EI']!r}", f"plant.m_tip={r['m_tip']!r}"])
        assert_same_metrics(r, m, KEYS)
    assert (out / "sweep_histogram.png").stat().st_size > 1000
    assert "worst 2 point(s) by lateral_deflection_reduction_db" in stdout
    assert json.loads((out / "sweep.json").read_text())["uncertain"]["EI"]["distribution"] == "uniform"


def test_monte_carlo_draws_are_reproducible_and_bounded(fmu_dir, tmp_path):
    def plan(*extra):
        args = build_parser().parse_args(["sweep", "--uncertain", "rho_fluid=10%", "--uncertain", "EI=5%",
                                          "--fmu-dir", fmu_dir, "--out", str(tmp_path), "--fmus", "python", *extra])
        return plan_sweep(args)

    a, b = plan("--samples", "20", "--seed", "3"), plan("--samples", "30", "--seed", "3")
    assert [p.values for p in a.points] == [p.values for p in b.points[:20]]  # more samples extend the sweep
    assert [p.id for p in a.points] == [p.id for p in b.points[:20]]
    c = plan("--samples", "20", "--seed", "4")
    assert [p.values for p in a.points] != [p.values for p in c.points]
    rho = [dict(p.values)["rho_fluid"] for p in b.points]
    assert min(rho) >= 900 and max(rho) <= 1100 and max(rho) - min(rho) > 100  # spread over the +-10 %
    assert all(k.startswith("plant.") for p in a.points for k, _ in p.settings)


def test_a_factor_range_is_drawn_log_uniformly_and_leaves_the_other_draws_alone(fmu_dir, tmp_path):
    """``NAME=xA..B``: x0 * exp(uniform on [log A, log B]); the other parameters' draws do not change."""
    import numpy as np

    def plan(*extra):
        args = build_parser().parse_args(["sweep", "--samples", "400", "--uncertain", "EI=10%", "--set",
                                          "damping_beta=1e-4", "--fmu-dir", fmu_dir, "--out", str(tmp_path),
                                          "--fmus", "python", *extra])
        return plan_sweep(args)

    a, b = plan(), plan("--uncertain", "damping_beta=x0.5..2")
    assert [dict(p.values)["EI"] for p in a.points] == [dict(p.values)["EI"] for p in b.points]
    r = np.log2(np.array([dict(p.values)["damping_beta"] for p in b.points]) / 1e-4)
    assert r.min() >= -1 and r.max() <= 1  # within the factors 0.5 .. 2
    assert abs(np.mean(r < 0) - 0.5) < 0.08 and abs(np.mean(np.abs(r) < 0.5) - 0.5) < 0.08  # uniform in log
    u = next(u for u in b.uncertain if u.name == "damping_beta")
    assert u.manifest() == {"nominal": 1e-4, "distribution": "log-uniform", "low_factor": 0.5, "high_factor": 2.0}
    assert u.spec == "x0.5..2" and u.percent is None


def test_failing_point_is_recorded_and_the_sweep_goes_on(capsys, fmu_dir, tmp_path, cluster):
    out = tmp_path / "fail"
    # U = 40 m/s drives the plant past its deflection limit (as in test_harness_cli); U = 0.5 runs
    code, stdout, err = sweep(capsys, "--scenario", "full-w2-u1-passive", "--grid", "U=0.5:40:2", "--set",
                              "t_spinup=1", "--step", "0.01", "--stop", "3", "--scheduler", cluster.scheduler_address,
                              "--out", str(out), "--fmu-dir", fmu_dir)
    assert code == 0, err
    header = (out / TABLE).read_text().splitlines()[0].split(",")
    assert header == ["point_id", "U", *[k for k in KEYS if k not in TWIN_KEYS], "oscillation_growth_rate", "stable",
                      *FMU_COLUMNS, "status", "error"]
    ok, failed = read_table(out / TABLE)
    assert ok["U"] == 0.5 and ok["status"] == "ok" and ok["error"] == "" and ok["lateral_peak"] > 0
    assert failed["U"] == 40.0 and failed["status"] == "failed"
    assert "fmi2DoStep returned fmi2Error" in failed["error"] and "deflection larger than the pipe" in failed["error"]
    assert failed["lateral_peak"] != failed["lateral_peak"]  # no metrics for a failed point (NaN)
    assert "2 point(s): 1 ok, 1 failed" in stdout
    # a rerun keeps both; --retry-failed runs the failed point again (and records it once, failed again)
    args = ["--scenario", "full-w2-u1-passive", "--grid", "U=0.5:40:2", "--set", "t_spinup=1", "--step", "0.01",
            "--stop", "3", "--scheduler", cluster.scheduler_address, "--out", str(out), "--fmu-dir", fmu_dir]
    code, stdout, err = sweep(capsys, *args)
    assert code == 0 and "0 point(s) run (2 already in the table)" in stdout
    code, stdout, err = sweep(capsys, *args, "--retry-failed")
    assert code == 0 and "1 point(s) run (1 already in the table)" in stdout
    assert [r["status"] for r in read_table(out / TABLE)] == ["ok", "failed"]


def test_a_worker_killed_mid_sweep_costs_only_time(fmu_dir, tmp_path):
    from dask.distributed import Client, LocalCluster

    args = build_parser().parse_args(["sweep", "--grid", "U=0.2:0.8:4", "--stop", STOP, "--fmu-dir", fmu_dir,
                                      "--out", str(tmp_path), "--fmus", "python"])
    plan = plan_sweep(args)
    killed = {}
    results = {}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as c, \
            Client(c) as client:
        pids = client.run(os.getpid)

        def on_result(row, result):
            results[row["point_id"]] = result
            if not killed:
                busy = {w: keys for w, keys in client.processing().items() if keys}
                assert busy, "no worker was running a point"
                worker, keys = next(iter(busy.items()))
                killed.update(pid=pids[worker], keys=set(keys))
                os.kill(pids[worker], signal.SIGKILL)

        summary = execute(plan, client, tmp_path, progress=False, on_result=on_result)
    assert killed and summary.ok == 4 and summary.failed == 0
    lines = (tmp_path / TABLE).read_text().splitlines()
    assert len(lines) == 5  # header + every point exactly once
    rows = read_table(tmp_path / TABLE)
    assert sorted(r["point_id"] for r in rows) == sorted(p.id for p in plan.points)
    assert all(r["status"] == "ok" for r in rows)
    # the killed worker's points were rerun by another process
    rerun = [i for i in results if f"pipe-cosim-point-{i}" in killed["keys"]]
    assert rerun and all(results[i]["pid"] != killed["pid"] for i in rerun)


@pytest.mark.parametrize("args, fragments", [
    (["--grid", "omega=1:2"], ("NAME=START:STOP:COUNT",)),
    (["--grid", "omega=1:2:0"], ("COUNT '0'", "integer >= 1")),
    (["--grid", "omega=a:2:3"], ("START 'a' is not a number",)),
    (["--grid", "omega=1:1:3"], ("START = STOP",)),
    (["--grid", "no_such=1:2:3"], ("no parameter 'no_such'", "EI")),
    (["--grid", "tip_lateral=1:2:2"], ("plant.tip_lateral has causality 'output'",)),
    (["--grid", "EI=-1:2:3"], ("parameter 'EI' = -1.0 is not accepted; accepted: (0, inf) N.m2",)),
    (["--grid", "U=-1:1:3"], ("parameter 'U' = -1.0", "[0, inf) m/s")),
    (["--grid", "r_in=0.01:0.03:3"], ("parameter 'r_in' = 0.03", "r_out")),
    (["--grid", "controller.gamma[1]=-1:1:2"], ("controller.gamma[1] = -1.0 is not accepted; accepted: [0, inf]",)),
    (["--grid", "omega=1:2:2", "--grid", "plant.omega=1:3:2"],
     ("--grid plant.omega and --grid omega both set plant.omega",)),
    (["--grid", "plant.EI=8:9:2", "--samples", "2", "--uncertain", "EI=5%"],
     ("--uncertain EI and --grid plant.EI both set plant.EI",)),
    (["--grid", "U=0:1:2", "--grid", "U=0:2:2"], ("'U' is given more than once",)),
    (["--samples", "2", "--uncertain", "EI=5%", "--seed", "-1"], ("--seed -1",)),
    (["--samples", "3", "--uncertain", "EI=5"], ("NAME=P%",)),
    (["--samples", "3", "--uncertain", "EI=150%"], ("0 < P < 100",)),
    (["--samples", "3", "--uncertain", "controller.v_max=5%"], ("only the plant's parameters",)),
    (["--samples", "3", "--uncertain", "no_such=5%"], ("no parameter 'no_such' in FMU 'plant'",)),
    (["--samples", "3", "--uncertain", "damping_beta=5%"], ("nominal value of plant.damping_beta is 0",)),
    (["--samples", "3", "--uncertain", "r_in=30%"], ("r_in", "r_out")),
    (["--samples", "3", "--uncertain", "EI=x2..0.5"], ("A = 2, B = 0.5", "0 < A < B")),
    (["--samples", "3", "--uncertain", "EI=x0.5"], ("NAME=xA..B",)),
    (["--samples", "3", "--uncertain", "damping_beta=x0.5..2"], ("nominal value of plant.damping_beta is 0",)),
    (["--samples", "3", "--uncertain", "EI=x0..2"], ("0 < A < B",)),
    (["--uncertain", "EI=5%"], ("--samples N",)),
    (["--samples", "3"], ("--uncertain",)),
    (["--samples", "0", "--uncertain", "EI=5%"], ("--samples 0",)),
    ([], ("nothing to sweep",)),
    (["--grid", "U=0:1:2", "--workers", "0"], ("--workers 0",)),
    (["--grid", "U=0:1:2", "--stop", "0.0105"], ("whole multiple",)),
    (["--grid", "U=0:1:2", "--scenario", "nope"], ("--scenario 'nope'",)),
    (["--grid", "U=0:1:2", "--set", "nope=1"], ("--set nope", "no parameter 'nope'")),
    (["--grid", "U=0:1:2", "--master", "newton"], ("jacobi, gauss-seidel",)),
    (["--stability-map", "--grid", "omega=1:2:2", "--grid", "controller.v_max=1:2:2"],
     ("--stability-map --grid controller.v_max: accepted: a plant parameter",)),
    (["--stability-map", "--samples", "2", "--uncertain", "EI=5%"], ("--grid only",)),
])
def test_bad_specifications_exit_2_before_any_work(capsys, fmu_dir, tmp_path, args, fragments):
    code, _, err = sweep(capsys, *args, "--out", str(tmp_path / "out"), "--fmu-dir", fmu_dir)
    assert code == 2, err
    for f in fragments:
        assert f in err
    assert "Traceback" not in err and not (tmp_path / "out" / TABLE).exists()


def test_an_output_folder_of_another_sweep_is_refused(capsys, fmu_dir, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps({"base_key": "another"}))
    code, _, err = sweep(capsys, "--grid", "U=0:1:2", "--out", str(out), "--fmu-dir", fmu_dir)
    assert code == 2 and "holds a sweep of another base" in err and not (out / TABLE).exists()


def test_stability_map_agrees_with_pipe_cosim_modes(capsys, fmu_dir, tmp_path):
    out = tmp_path / "map"
    code, stdout, err = sweep(capsys, "--stability-map", "--grid", "omega=0:1:2", "--grid", "U=3:30:2",
                              "--out", str(out), "--fmu-dir", fmu_dir)
    assert code == 0, err
    header = (out / "stability.csv").read_text().splitlines()[0].split(",")
    assert header == ["point_id", "omega", "U", *STABILITY_KEYS, "status", "error"]
    rows = read_table(out / "stability.csv")
    assert len(rows) == 4 and (out / "stability_map.png").stat().st_size > 1000
    for r in rows:
        # the base scenario's plant configuration (seed-appendix: no layer stiffness)
        assert main(["modes", "--json", "--set", f"omega={r['omega']!r}", "--set", f"U={r['U']!r}",
                     "--set", "piezo_stiffness=false"]) == 0
        modes = json.loads(capsys.readouterr().out)
        assert r["max_real_part"] == max(re for re, _ in modes["eigenvalues"])
        assert r["equilibrium_tip_lateral"] == modes["equilibrium"]["tip_lateral"]
        assert r["tip_over_length"] == abs(modes["equilibrium"]["tip_lateral"]) / 1.0  # L = 1 m
        assert bool(r["stable"]) == modes["stable"]
    assert {bool(r["stable"]) for r in rows} == {True, False}  # U = 30 m/s is past the flutter boundary


def test_stability_map_reports_a_fold_instead_of_a_spurious_branch(capsys, fmu_dir, tmp_path):
    """seed-appendix at omega = 2.5 rad/s: at U = 1 m/s an equilibrium connected to rest exists, at U = 6 m/s the
    branch from rest folds first (docs/model.md section 9): that point is marked, with the fold's deflection."""
    out = tmp_path / "fold"
    code, _, err = sweep(capsys, "--stability-map", "--grid", "omega=2.5:2.5:1", "--grid", "U=1:6:2",
                         "--out", str(out), "--fmu-dir", fmu_dir)
    assert code == 0, err
    rows = {float(r["U"]): r for r in read_table(out / "stability.csv")}
    assert rows[1.0]["status"] == "ok" and float(rows[1.0]["equilibrium_tip_lateral"]) < 0
    fold = rows[6.0]
    assert fold["status"] == "no equilibrium" and "folds at lam" in fold["error"]
    assert float(fold["equilibrium_tip_lateral"]) < -0.1  # lagging, beyond 0.1 L: where Newton went astray
