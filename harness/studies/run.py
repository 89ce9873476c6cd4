"""``pipe-cosim run``: run scenarios (plant + controller FMUs), write CSV, metrics, figures and the report.

Only FMUs are used here (through harness.cosim.fmi); ``harness.packaging.build`` is called to build missing FMUs of the
project into the FMU folder (default dist/).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from harness.cosim.fmi3 import open_fmu
from harness.cosim.master import ALGORITHMS, MasterAlgorithm
from harness.cosim.recorder import Recorder
from harness.cosim.ssp import load_ssp
from harness.cosim.system import System
from harness.cosim.tables import TableInputs
from harness.errors import FMUCallError, HarnessError, ScenarioError
from harness.studies.fmu_choice import Choice, FMUChooser
from harness.studies.report import fmu_notes
from harness.studies.run_options import add_run_arguments  # noqa: F401  (its old home)
from harness.studies.scenarios import Scenario, load, open_inputs

PROJECT_FMUS = ("RotatingPipe", "AdaptiveRobustController", "PDController", "PassiveController", "SensorController")


@dataclass
class RunResult:
    scenario: Scenario
    out_dir: Path | None  # None: nothing written (pipe-cosim sweep keeps only the metrics)
    series: dict | None = None
    v_max: float = math.nan
    spinup_end: float = 0.0
    error: HarnessError | None = None
    wall_time: float = 0.0
    metrics: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)
    finished: bool = False  # metrics (and figures) done
    finish_time: float = 0.0  # s wall of the metrics and figures


# ---------------------------------------------------------------------------------------------------
def fmu_path(ref: str, fmu_dir: Path, build_missing: bool = True) -> Path:
    """A controller/plant reference: a path to a .fmu, or a model name looked up (and built) in fmu_dir."""
    if ref.endswith(".fmu"):
        path = Path(ref)
        if not path.is_file():
            raise ScenarioError(f"FMU file {path} not found")
        return path
    path = Path(fmu_dir) / f"{ref}.fmu"
    if path.is_file() and ref in PROJECT_FMUS and build_missing:
        _rebuild_if_stale(ref, path)
    if not path.is_file():
        if ref not in PROJECT_FMUS:
            raise ScenarioError(f"no FMU {ref!r}: {path} not found; accepted: a path to a .fmu or one of "
                                + ", ".join(PROJECT_FMUS) + f" (built into {fmu_dir})")
        if not build_missing:
            raise ScenarioError(f"{path} not found (run pipe-cosim build)")
        from harness.packaging.build import BuildError, build_fmus

        print(f"pipe-cosim run: building {path} ...", file=sys.stderr)
        try:
            build_fmus(fmu_dir, 3, [ref])
        except BuildError as exc:
            raise ScenarioError(f"building {ref} failed: {exc}") from None
    return path


def _rebuild_if_stale(model: str, path: Path) -> None:
    """Rebuild a project FMU older than the project sources it bundles (same n_modes)."""
    from harness.packaging.build import MODELS, BuildError, build_fmus, default_source_root

    try:
        root = default_source_root()
    except Exception:
        return
    newest = max((f.stat().st_mtime for pkg in MODELS[model].packages for f in (root / pkg).rglob("*")
                  if f.suffix in (".py", ".json") and "__pycache__" not in f.parts), default=0.0)
    if newest <= path.stat().st_mtime:
        return
    from fmpy import read_model_description

    described = read_model_description(str(path))
    fmi3 = described.fmiVersion.startswith("3.")
    if fmi3 or "--native" in (described.generationTool or ""):  # a native or FMI 3.0 FMU: never replace it
        print(f"pipe-cosim run: note: {path} ({'FMI 3.0' if fmi3 else 'native'}) is older than the sources under "
              f"{root}; rebuild it with pipe-cosim build {'--fmi3' if fmi3 else '--native'} if they changed what it "
              "computes", file=sys.stderr)
        return

    try:
        md = read_model_description(str(path))
        n_modes = int(next(v.start for v in md.modelVariables if v.name == "n_modes"))
    except Exception:
        n_modes = 3
    try:  # FMUs built before the basis was a build constant: auto
        basis = str(next(v.start for v in md.modelVariables if v.name == "basis"))
    except Exception:
        basis = "auto"
    print(f"pipe-cosim run: {path} is older than the sources under {root}; rebuilding it (basis {basis}, "
          f"n = {n_modes})", file=sys.stderr)
    try:
        build_fmus(path.parent, n_modes, [model], basis=basis)
    except BuildError as exc:
        raise ScenarioError(f"rebuilding {model} failed: {exc}") from None


def run_scenario(scenario: Scenario, plant_fmu: Path, controller_fmu: Path, out_dir: Path | None,
                 settings=(), progress: bool = True, strict: bool = True, ssp=None) -> RunResult:
    """One co-simulation; the time series so far is written to out_dir/timeseries.csv whatever happens
    (out_dir None: kept in memory only).

    ``ssp`` (a ``harness.cosim.ssp.SSPSystem``) replaces plant + controller by the SSP's components and
    connections; its component ``ssp.plant`` is recorded.
    """
    from tqdm import tqdm

    result = RunResult(scenario, None if out_dir is None else Path(out_dir))
    wall0 = time.perf_counter()
    instances = []
    recorder = None
    try:
        components = ssp.components if ssp is not None else [("plant", plant_fmu), ("controller", controller_fmu)]
        for name, path in components:
            instances.append(open_fmu(path, name))
        plant = next(inst for inst in instances if inst.name == (ssp.plant if ssp is not None else "plant"))
        by_name = {inst.name: inst for inst in instances}
        driven: dict[str, dict] = {}
        for (name, port), table in scenario.inputs.items():
            if name not in by_name:
                raise ScenarioError(f"scenario {scenario.name!r}: inputs {name}.{port}: no FMU {name!r}; accepted: "
                                    + ", ".join(by_name))
            driven.setdefault(name, {})[port] = table
        tables = [TableInputs(by_name[name], t) for name, t in driven.items()]
        unconnected = {k: list(v) for k, v in scenario.unconnected.items()}
        for table in tables:  # table-driven inputs are fed, not left at their start values
            unconnected.setdefault(table.instance.name, []).extend(table.names)
        system = System(instances, connections=ssp.connections if ssp is not None else None)
        fed = {(c.target, c.input) for c in system.connections} | {(t.instance.name, n) for t in tables for n in t.names}
        system.unconnected = {k: set(v) for k, v in open_inputs(unconnected, plant, fed).items()}
        for table in tables:
            clash = [c for c in system.connections if c.target == table.instance.name and c.input in table.names]
            if clash:
                c = clash[0]
                raise ScenarioError(f"scenario {scenario.name!r}: input {c.target}.{c.input} is fed both by "
                                    f"{c.source}.{c.output} and by a time table")
        system.check()
        values = system.resolve_settings(scenario.settings(), strict=True)
        for inst, vals in system.resolve_settings(list(settings), strict=strict).items():
            values[inst].update(vals)
        master = MasterAlgorithm(system, scenario.step, scenario.master, tables=tables)
        n_out = int(round(scenario.stop_time / scenario.output_interval)) + 2
        recorder = Recorder([(plant, plant.names("output") + plant.names("input"))], capacity=n_out)
        master.initialize(values, scenario.stop_time)
        if "v_max" in plant.variables:
            result.v_max = plant.get_value("v_max")
        result.spinup_end = plant.get_value("t_spinup") if "t_spinup" in plant.variables else scenario.spinup_end
        with tqdm(total=scenario.stop_time, desc=scenario.name, unit="s", disable=None if progress else True,
                  leave=False, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]") as bar:
            master.run(scenario.stop_time, recorder, scenario.output_interval, bar)
    except HarnessError as exc:
        result.error = exc
    finally:
        for inst in instances:
            inst.close()
        if recorder is not None:
            if result.out_dir is not None:
                recorder.write_csv(result.out_dir / "timeseries.csv")
            result.series = recorder.series()
        result.wall_time = time.perf_counter() - wall0
    return result


def _json_value(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def scenario_metrics(result: RunResult, twin: RunResult | None) -> dict | None:
    """The metrics.json dict of a run (reductions against the twin, if both ran cleanly); None if too short."""
    s = result.scenario
    if result.series is None or len(result.series["time"]) < 2:
        return None
    # a run stopped by an error has a shorter record: no reductions against the full-length twin
    from harness.studies import metrics as metrics_mod  # scipy.signal: imported where metrics are made

    twin_series = twin.series if twin is not None and twin.error is None and result.error is None else None
    return metrics_mod.compute(result.series, result.v_max, result.spinup_end, s.quasi_static_cutoff_hz,
                               s.settling_band, twin_series, s.disturbance_time)


def finish(result: RunResult, twin: RunResult | None, figures: bool = True) -> None:
    """metrics.json and the figures of a finished run (reductions against the twin, if it ran cleanly)."""
    from harness.studies.plots import write_figures

    s = result.scenario
    metrics = scenario_metrics(result, twin)
    if metrics is None:
        return
    twin_series = twin.series if twin is not None and twin.error is None and result.error is None else None
    result.metrics = metrics
    (result.out_dir / "metrics.json").write_text(
        json.dumps({k: _json_value(v) for k, v in result.metrics.items()}, indent=2) + "\n")
    if figures:
        label = "controlled" if twin_series is not None else s.name
        # a short title (the full description is in the report beside the figures)
        title = f"{s.name} ({Path(s.controller).stem}" + (f", {s.configuration})" if s.configuration else ")")
        result.figures = write_figures(result.out_dir, title, result.series,
                                       twin_series, result.v_max if math.isfinite(result.v_max) else None,
                                       label=f"{label} ({Path(s.controller).stem})",
                                       twin_label=f"uncontrolled ({twin.scenario.controller})" if twin else "")


# ---------------------------------------------------------------------------------------------------
def plan_runs(all_scenarios: dict[str, Scenario], names: list[str]) -> list[str]:
    """The requested scenarios (all if none) and their twins, twins first; unknown names rejected."""
    if not names:
        names = list(all_scenarios)
    unknown = [n for n in names if n not in all_scenarios]
    if unknown:
        raise ScenarioError(f"unknown scenario {unknown[0]!r}; pipe-cosim run --list shows the names")
    order: list[str] = []
    for n in names:
        twin = all_scenarios[n].twin
        if twin and twin not in order:
            order.append(twin)
        if n not in order:
            order.append(n)
    return order


def run_command(args) -> int:
    from harness.studies.report import text_table, write_report

    try:
        scenarios = load(args.scenarios)
    except ScenarioError as exc:
        print(f"pipe-cosim run: error: {exc}", file=sys.stderr)
        return 2
    if args.list:
        for name in scenarios:
            print(name)
        return 0
    ssp = pool = None
    try:
        settings = check_run_options(args)
        if args.jobs < 1:
            raise ScenarioError(f"--jobs {args.jobs} is not accepted; accepted: an integer >= 1")
        if getattr(args, "system", None) is not None:
            if args.names or args.controller or getattr(args, "plant", None):
                raise ScenarioError("--system FILE.ssp runs the system of the SSP file; it takes no scenario "
                                    "names, no --plant and no --controller")
            ssp = load_ssp(args.system)
            scenarios = {ssp.path.stem: system_scenario(ssp)}
        order = plan_runs(scenarios, args.names)
        requested = set(args.names or scenarios)
        fmu_dir = Path(args.fmu_dir)
        runs = [with_run_options(scenarios[name], args, controller=name in requested) for name in order]
        pool = _start_pool(args.jobs, len(runs))  # the workers start (and import) while the FMUs are chosen
        chooser = FMUChooser(fmu_dir, getattr(args, "fmus", "native"), fmu_path)
        choices = {}
        for s in runs:  # resolve (and build) every FMU before time zero of the first run
            choices[s.name] = (chooser.choose(s, settings) if ssp is None
                               else Choice(Path(s.plant), Path(s.controller)))
        for note, cases in fmu_notes([{"name": n, "fmu_notes": c.notes} for n, c in choices.items()]).items():
            print(f"pipe-cosim run: {note}: {', '.join(cases)}", file=sys.stderr)
    except HarnessError as exc:
        print(f"pipe-cosim run: error: {exc}", file=sys.stderr)
        if ssp is not None:
            ssp.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        return 2

    out = Path(args.out)
    wall0 = time.perf_counter()
    jobs = [(s, choices[s.name].plant, choices[s.name].controller, out / s.name, settings, s.name in requested, ssp)
            for s in runs]
    try:
        done = _run_all(jobs, args.jobs, progress=not args.no_progress, figures=not args.no_figures, pool=pool)
    except KeyboardInterrupt:
        print("pipe-cosim run: interrupted; the time series recorded so far are in the scenario folders",
              file=sys.stderr)
        return 130
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        if ssp is not None:
            ssp.close()
    status = 0
    _finish_all([(done[s.name], done.get(s.twin) if s.twin else None) for s in runs
                 if s.name in done and not done[s.name].finished], figures=not args.no_figures)
    for s in runs:
        result = done.get(s.name)
        if result is None:
            continue
        if result.error is not None:
            print(f"pipe-cosim run: scenario {s.name} stopped: {result.error}", file=sys.stderr)
            if result.series is not None:
                t_end = result.series["time"][-1] if len(result.series["time"]) else 0.0
                print(f"pipe-cosim run: results up to t = {t_end:g} s kept in {result.out_dir}", file=sys.stderr)
            status = max(status, 1 if isinstance(result.error, FMUCallError) else 2)
    if status:
        skipped = [s.name for s in runs if s.name not in done]
        if skipped:
            print(f"pipe-cosim run: not run after the error: {', '.join(skipped)}", file=sys.stderr)
    rows = [{"name": r.scenario.name, "label": r.scenario.name + (" [stopped]" if r.error else ""), "description": r.scenario.description, "metrics": r.metrics,
             "figures": r.figures, "error": r.error, "fmus": choices[r.scenario.name].label if ssp is None else "",
             "fmu_notes": choices[r.scenario.name].notes} for r in (done[s.name] for s in runs if s.name in done)]
    out.mkdir(parents=True, exist_ok=True)
    t_report = time.perf_counter()
    report = write_report(out, rows, "pipe-cosim " + " ".join(getattr(args, "argv", []) or ["run"]))
    t_report = time.perf_counter() - t_report
    print(text_table(rows))
    kinds = {}
    for s in runs:
        if s.name in done and ssp is None:
            kinds[choices[s.name].label] = kinds.get(choices[s.name].label, 0) + 1
    on = ", ".join(f"{n} on {k} FMUs" for k, n in kinds.items())
    print(f"\nreport: {report}  ({len(done)} run(s){': ' + on if on else ''}; {time.perf_counter() - wall0:.1f} s "
          f"wall: co-simulation {sum(r.wall_time for r in done.values()):.1f} s and metrics/figures "
          f"{sum(r.finish_time for r in done.values()):.1f} s summed over {args.jobs} worker(s), report "
          f"{t_report:.1f} s)")
    return status


def check_run_options(args) -> list[tuple[str, str]]:
    """The --set pairs, after checking --master, --step and --stop (ScenarioError naming the flag)."""
    settings = [_parse_setting(s) for s in args.set or []]
    if args.master is not None and args.master not in ALGORITHMS:
        raise ScenarioError(f"--master {args.master!r}; accepted: {', '.join(ALGORITHMS)}")
    for flag, value in (("--step", args.step), ("--stop", args.stop)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ScenarioError(f"{flag} {value!r} is not accepted; accepted: a finite number > 0 s")
    return settings


def with_run_options(s: Scenario, args, controller: bool = True) -> Scenario:
    """The scenario with --plant, --controller (if ``controller``), --master, --step and --stop applied."""
    changes = {}
    if getattr(args, "plant", None):
        changes["plant"] = args.plant
    if args.controller and controller:
        changes["controller"] = args.controller
    if args.master:
        changes["master"] = args.master
    if args.step:
        changes["step"] = args.step
        changes["output_interval"] = max(args.step, round(s.output_interval / args.step) * args.step)
    if args.stop:
        changes["stop_time"] = args.stop
    return s.with_(**changes) if changes else s


def _run_one(job, progress=False) -> RunResult:
    scenario, plant, controller, out_dir, settings, strict, ssp = job
    result = run_scenario(scenario, plant, controller, out_dir, settings, progress=progress, strict=strict, ssp=ssp)
    print(f"{scenario.name}: {scenario.stop_time:g} s simulated in {result.wall_time:.1f} s wall"
          + (" (stopped by an error)" if result.error else "") + f" -> {out_dir}", file=sys.stderr, flush=True)
    return result


def _warm() -> None:
    """A new worker's imports, ahead of its first job: FMPy (imported with this module), scipy.signal (metrics),
    matplotlib's figure and Agg canvas and the default font (figures)."""
    from matplotlib import font_manager
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    from harness.studies import metrics  # noqa: F401

    font_manager.get_font(font_manager.findfont(font_manager.FontProperties()))


def _start_pool(n_jobs: int, n_runs: int):
    """The pool of ``_run_all`` (None if it runs in this process), its workers started and importing."""
    if n_jobs <= 1 or n_runs <= 1:
        return None
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=n_jobs, mp_context=multiprocessing.get_context("spawn"))
    for _ in range(n_jobs):  # a worker is spawned per job submitted while none is idle
        pool.submit(_warm)
    return pool


def _run_all(jobs, n_jobs: int, progress: bool, figures: bool = True, pool=None) -> dict[str, RunResult]:
    """Run the jobs in order (n_jobs = 1) or in n_jobs worker processes; stop starting new ones after an error.

    With workers, a run's metrics and figures (``finish``) are made in the same pool as soon as the run and its
    twin are done, ahead of the runs still waiting, so figure writing overlaps the co-simulations. ``pool``: one
    from ``_start_pool`` (shut down by the caller), else one is made here."""
    done: dict[str, RunResult] = {}
    if n_jobs <= 1 or len(jobs) <= 1:
        for job in jobs:
            result = _run_one(job, progress)
            done[job[0].name] = result
            if result.error is not None:
                break
        return done
    from concurrent.futures import FIRST_COMPLETED, wait

    waiting = list(jobs)
    twins = {job[0].name: job[0].twin for job in jobs}
    ready: list[str] = []  # runs whose finish can start (they and their twins are done)
    queued: set[str] = set()
    failed = False
    own = pool is None
    if own:
        pool = _start_pool(n_jobs, len(jobs))
    try:
        running: dict = {}
        while waiting or running or ready:
            while len(running) < n_jobs and (ready or (waiting and not failed)):
                if ready:
                    name = ready.pop(0)
                    twin = done.get(twins[name]) if twins[name] else None
                    running[pool.submit(_finish_job, done[name], twin, figures)] = ("finish", name)
                else:
                    job = waiting.pop(0)
                    running[pool.submit(_run_one, job)] = ("run", job[0].name)
            if not running:
                break
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in finished:
                kind, name = running.pop(f)
                if kind == "finish":
                    done[name].metrics, done[name].figures, done[name].finish_time = f.result()
                    done[name].finished = True
                    continue
                result = f.result()
                done[name] = result
                failed = failed or result.error is not None
                for other in [name] + [n for n, t in twins.items() if t == name]:
                    twin = twins[other]
                    if other in done and (not twin or twin in done) and other not in queued:
                        queued.add(other)
                        ready.append(other)
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    return done


_heap_frozen = False  # a worker's heap is frozen after its first figures (plots.freeze_heap)


def _finish_job(result: RunResult, twin: RunResult | None, figures: bool):
    global _heap_frozen
    t0 = time.perf_counter()
    finish(result, twin, figures)
    if figures and not _heap_frozen and result.figures:
        from harness.studies.plots import freeze_heap

        freeze_heap()
        _heap_frozen = True
    return result.metrics, result.figures, time.perf_counter() - t0


def _finish_all(pairs, figures: bool) -> None:
    """metrics.json and figures of the runs not finished yet, in this process."""
    for result, twin in pairs:
        t0 = time.perf_counter()
        finish(result, twin, figures)
        result.finished, result.finish_time = True, time.perf_counter() - t0


def system_scenario(ssp) -> Scenario:
    """The run of an SSP's system as a scenario: named after the file, the SSD's step, stop time and parameter
    values (the harness's defaults for what the SSD does not give: 1 ms step, 20 s, 10 ms output interval)."""
    others = [Path(p).stem for n, p in ssp.components if n != ssp.plant]
    plant = next(str(p) for n, p in ssp.components if n == ssp.plant)
    kwargs = {"step": ssp.step, "stop_time": ssp.stop_time}
    return Scenario(name=ssp.path.stem, controller=" + ".join(others) or "none", plant=plant,
                    description=ssp.description or f"system of {ssp.path.name}", group="ssp",
                    parameters=dict(ssp.parameters), **{k: v for k, v in kwargs.items() if v is not None})


def _parse_setting(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise ScenarioError(f"--set {text!r} is not accepted; accepted: NAME=VALUE or INSTANCE.NAME=VALUE")
    return name.strip(), value.strip()
