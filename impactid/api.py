"""impactid's Python API: what each command does, as functions (the command line only parses and prints).

Read a log for a robot, identify what happened in it, calibrate a model, replay real logs, run a
benchmark, tune thresholds, sweep::

    from impactid import api

    run = api.open_log("ur-static.csv", robot="ur10", columns="ur10_ext_observer")
    result = api.identify(run, estimator="momentum")
    for event in result.collisions:
        print(event.t_detect, event.status, event.link, event.magnitude)

Every function checks its inputs first and raises :class:`InputError` (or another ``ValueError`` of the
layer that found the problem: :class:`~impactid.io.log.LogError`, :class:`~impactid.robots.RobotError`,
...) with a one-line message naming the input; nothing is written before the inputs are checked, and
output folders never lose a file impactid did not write (:mod:`impactid.io.outputs`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from impactid.util.errors import InputError

MAX_SEED = 2**63 - 1


# -------------------------------------------------------------------------------------------- checks
def check_seed(value: int) -> int:
    """A seed in 0..2**63-1 (InputError otherwise)."""
    if not 0 <= value <= MAX_SEED:
        raise InputError(f"--seed must be in 0..2**63-1, got {value}")
    return value


def check_positive(value: float | None, flag: str) -> float | None:
    """None, or a positive finite number (InputError naming ``flag`` otherwise)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{flag} must be a positive finite number, got {value!r}")
    return value


def check_workers(value: int | None) -> int | None:
    """None, or a worker count in 1..256."""
    if value is not None and not 1 <= value <= 256:
        raise InputError(f"--workers must be 1..256, got {value}")
    return value


def seeded_streams(seed: int, n: int) -> list[np.random.Generator]:
    """``n`` independent generators spawned from ``seed``."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


# ---------------------------------------------------------------------------------------------- logs
@dataclass(frozen=True)
class RobotLog:
    """A log read for a robot, ready for an estimator.

    Attributes
    ----------
    log : Log
        The measurements, on a uniform clock (the log's own).
    robot : RobotSpec
        The robot the log was recorded on.
    model : RobotModel
        The model the estimators use: the robot's nominal one, or the ``--model`` file's.
    note : str or None
        What was done to the log on the way (resampling onto a uniform grid), or None.
    source : str
        Where the log came from (its path).
    """

    log: Any
    robot: Any
    model: Any
    note: str | None
    source: str


def read_log(path: str | Path, *, robot: str | None = None, columns: str | None = None,
             topic: str | None = None) -> Any:
    """A log from a file: impactid's CSV/NPZ layout, a foreign CSV through a column map (``columns``: a
    TOML path or a shipped map's name), or a ROS 2 bag / MCAP file (``topic`` selects a JointState topic;
    ``robot`` names the joints a bag is matched by)."""
    from impactid.io.log import Log

    if columns or topic or Path(path).is_dir() or Path(path).suffix.lower() in (".mcap", ".db3"):
        from impactid.io.bags import load_foreign

        return load_foreign(path, columns=columns, topic=topic, robot=robot)
    return Log.load(path)


def robot_of(log: Any, robot: str | None = None, ee: str | None = None) -> Any:
    """The robot of ``log``: ``robot`` (a name or a URDF path), else the log's metadata, else planar3;
    the two must agree when both are known (InputError otherwise)."""
    from impactid.model import nominal_model
    from impactid.robots import get_robot

    named = log.robot
    spec = get_robot(robot or named or "planar3", ee)
    if robot and named and spec.name != named:
        raise InputError(f"the log was recorded on {named!r}, not on --robot {robot!r}")
    digest = log.meta.get("urdf_sha256")
    if digest and not spec.planar and digest != nominal_model(spec).urdf_sha256:
        raise InputError(f"the log was recorded with another URDF of {spec.name} (urdf_sha256 differs)")
    return spec


def model_for(spec: Any, model_file: str | Path | None = None) -> Any:
    """The model of robot ``spec``: the ``model_file``'s (from ``impactid calibrate``), else its nominal one."""
    if model_file:
        from impactid.io.model_files import load_model

        return load_model(model_file, spec.name)
    from impactid.model import nominal_model

    return nominal_model(spec)


def prepare_log(log: Any, spec: Any, model: Any) -> tuple[Any, str | None]:
    """Check the log's units against the robot (:mod:`impactid.io.plausibility`) and put it on a uniform
    clock; returns (log, note), the note saying what was resampled (None when nothing was)."""
    from impactid.io.plausibility import check_log

    check_log(log, model, spec.limits())
    note = None
    if not log.uniform:
        note = (f"the clock jitters by up to {100 * log.jitter:.0f} % of its {1e3 * log.dt:.3g} ms period: "
                "resampled onto a uniform grid on the log's own clock (linear interpolation)")
        log = log.resampled()
    return log, note


def open_log(path: str | Path, *, robot: str | None = None, ee: str | None = None, columns: str | None = None,
             topic: str | None = None, model_file: str | Path | None = None) -> RobotLog:
    """Read a log, resolve its robot and model, check it and put it on a uniform clock (see
    :func:`read_log`, :func:`robot_of`, :func:`model_for`, :func:`prepare_log`)."""
    raw = read_log(path, robot=robot, columns=columns, topic=topic)
    spec = robot_of(raw, robot, ee)
    model = model_for(spec, model_file)
    log, note = prepare_log(raw, spec, model)
    return RobotLog(log=log, robot=spec, model=model, note=note, source=str(path))


# ------------------------------------------------------------------------------------------ simulate
PLANAR_SCENARIOS = {"paper": 3, "link1": 1, "link2": 2}
"""The planar arm's named scenarios and the link each hits."""


def simulate(scenario: str = "paper", *, robot: str = "planar3", ee: str | None = None, link: int | None = None,
             sensors: str = "ideal", seed: int = 0) -> tuple[Any, Any]:
    """Simulate one run; returns (log with its truth, the scenario).

    Parameters
    ----------
    scenario : str
        ``paper`` / ``link1`` / ``link2`` (planar arm), ``impact`` (on ``link``, default the last),
        ``two-contact`` (n-DoF), ``free`` or ``excitation``.
    robot, ee : str
        The robot (a name or a URDF path) and, for a URDF, its chain's end link.
    link : int or None
        Link hit by ``scenario="impact"``.
    sensors : str
        Sensor preset.
    seed : int
        Seed of the scenario draw and the sensor noise.
    """
    from impactid.plant import excitation_scenario, random_scenario, simulate as run_plant
    from impactid.robots import get_robot

    seed = check_seed(seed)
    spec = get_robot(robot or "planar3", ee)
    scenario_rng, noise_rng = seeded_streams(seed, 2)
    if scenario in PLANAR_SCENARIOS and not spec.planar:
        raise InputError(f"--scenario {scenario} is the planar arm's; on {spec.name} use --scenario impact --link K")
    if link is not None and scenario != "impact":
        raise InputError("--link goes with --scenario impact")
    if scenario == "excitation":
        drawn = excitation_scenario(scenario_rng, sensors=sensors, robot=spec)
    elif scenario == "two-contact":
        if spec.planar:
            raise InputError("--scenario two-contact needs an n-DoF robot (the planar arm takes one contact at a time)")
        from impactid.plant.scenario import two_contact_scenario

        drawn = two_contact_scenario(scenario_rng, spec, sensors=sensors)
    else:
        hit: int | None
        if scenario == "free":
            hit = None
        elif scenario == "impact":
            hit = spec.n_joints if link is None else link
            if not 1 <= hit <= spec.n_joints:
                raise InputError(f"--link must be 1..{spec.n_joints} on {spec.name}, got {hit}")
        else:
            hit = PLANAR_SCENARIOS[scenario]
        drawn = random_scenario(scenario_rng, link=hit, sensors=sensors, robot=spec, name=scenario)
    log = run_plant(drawn, noise_rng)
    log.meta["seed"] = seed
    return log, drawn


# ------------------------------------------------------------------------------------------ identify
def thresholds_from(text: str | None, estimator: Any, spec: Any) -> Any:
    """``--thresholds``: a thresholds file from ``impactid tune`` or comma-separated numbers (None: none)."""
    if text is None:
        return None
    path = Path(text)
    if path.suffix.lower() == ".json" or path.is_file():
        from impactid.tuning import load_thresholds

        return load_thresholds(path, estimator, spec.name)
    try:
        values = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise InputError(f"--thresholds {text!r}: expected a thresholds file or comma-separated numbers") from None
    return values


def identify(run: RobotLog | str | Path, *, estimator: Any = "momentum", threshold_window: float = 0.25,
             thresholds: Any = None, prior: Any = None, surface_tolerance_m: float | None = None,
             spatial_prior: Any = None, **log_options: Any) -> Any:
    """Detect, isolate and identify every collision in a log.

    Parameters
    ----------
    run : RobotLog or path
        A log from :func:`open_log`, or a path (then ``log_options`` go to :func:`open_log`).
    estimator : str or Estimator
        An estimator id, ``module:Class``, or an instance.
    threshold_window : float
        The log's first seconds, assumed collision-free, that set the thresholds.
    thresholds : str, array or ThresholdBand or None
        A thresholds file or comma-separated values (text), explicit per-channel values, or a band.
    prior : Prior or None
        Planar arm only: what is known of the contact.
    surface_tolerance_m : float or None
        n-DoF: how far the real surface may lie from the collision meshes, m (default: the robot's).
    spatial_prior : SpatialPrior or None
        n-DoF: what is known of the contact (a force direction or cone, its link, a region of it).

    Returns
    -------
    Identification
        Every event (``.events``, ``.collisions``, ``.first``), the residual and the thresholds used.
    """
    from impactid.estimators import make
    from impactid.identification import Prior, identify_log

    check_positive(threshold_window, "--threshold-window")
    if not isinstance(run, RobotLog):
        run = open_log(run, **log_options)
    est = make(estimator) if isinstance(estimator, str) else estimator
    prior = prior if prior is not None else Prior()
    if not prior.empty and not run.robot.planar:
        raise InputError("--prior-d, --prior-angle and --prior-normal apply to the planar arm only")
    if spatial_prior is not None and not spatial_prior.empty and run.robot.planar:
        raise InputError("--prior-direction, --prior-cone, --prior-link and --prior-region apply to n-DoF robots "
                         "(the planar arm takes --prior-d, --prior-angle, --prior-normal)")
    if spatial_prior is not None and spatial_prior.link is not None and spatial_prior.link > run.robot.n_joints:
        raise InputError(f"--prior-link {spatial_prior.link}: {run.robot.name} has links 1-{run.robot.n_joints}")
    config = None
    if surface_tolerance_m is not None:
        from impactid.identification import StageConfig
        from impactid.identification.spatial import SpatialConfig

        if not (math.isfinite(surface_tolerance_m) and 0 <= surface_tolerance_m <= 0.1):
            raise InputError(f"--surface-tolerance must be between 0 and 0.1 m, got {surface_tolerance_m!r}")
        if run.robot.planar:
            raise InputError("--surface-tolerance applies to n-DoF robots (3-D localization)")
        config = StageConfig(spatial=SpatialConfig(surface_tolerance_m=float(surface_tolerance_m)))
    if isinstance(thresholds, str):
        thresholds = thresholds_from(thresholds, est, run.robot)
    return identify_log(run.log, est, run.model, calibrate_s=threshold_window, thresholds=thresholds, prior=prior,
                        config=config, spatial_prior=spatial_prior)


# ----------------------------------------------------------------------------------------- calibrate
def calibrate(runs: Sequence[RobotLog], *, model: Any = None, window_s: float = 0.05, friction: bool = True,
              fit: str = "all", offsets: str = "per-log", load_friction: bool = False, torque_delay_s: float = 0.0,
              torque_bandwidth_hz: float = 0.0) -> Any:
    """Identify the robot's dynamic parameters and friction from collision-free logs (all of one robot;
    :func:`impactid.calibration.calibrate` says what each option does).  ``model`` is the nominal model to
    start from (default: the first log's)."""
    from impactid.calibration import calibrate as fit_model

    check_positive(window_s, "--window")
    for value, flag, top in ((torque_delay_s, "--torque-delay", 0.1), (torque_bandwidth_hz, "--torque-bandwidth", 1e6)):
        if not (math.isfinite(value) and 0 <= value <= top):
            raise InputError(f"{flag} must be a number in 0..{top:g}, got {value:g}")
    nominal = model if model is not None else runs[0].model
    return fit_model([r.log for r in runs], nominal, window_s=window_s, friction=friction, fit=fit, offsets=offsets,
                     load=load_friction, torque_delay_s=torque_delay_s, torque_bandwidth_hz=torque_bandwidth_hz)


def open_logs(paths: Sequence[str | Path], *, robot: str | None = None, ee: str | None = None,
              columns: str | None = None, topic: str | None = None,
              model_file: str | Path | None = None) -> list[RobotLog]:
    """Several logs of one robot: the first log decides the robot and the model, every log is read, checked
    and put on a uniform clock (see :func:`open_log`)."""
    raws = [read_log(p, robot=robot, columns=columns, topic=topic) for p in paths]
    spec = robot_of(raws[0], robot, ee)
    model = model_for(spec, model_file)
    out = []
    for path, raw in zip(paths, raws):
        log, note = prepare_log(raw, spec, model)
        out.append(RobotLog(log=log, robot=spec, model=model, note=note, source=str(path)))
    return out


# -------------------------------------------------------------------------------------------- replay
def replay(paths: Sequence[str | Path], *, free: Sequence[str | Path] = (), robot: str | None = None,
           ee: str | None = None, columns: str | None = None, topic: str | None = None,
           model_file: str | Path | None = None, estimators: Sequence[str] | None = None,
           false_alarms_per_hour: float = 1.0, out: str | Path | None = None) -> dict[str, Any]:
    """What real logs show (:mod:`impactid.comparison.replay`): floors, thresholds, detections, friction;
    written to ``out`` (replay.json, replay.md, figures/) when given.  Returns the results without their
    traces."""
    from impactid.comparison.replay import DEFAULT_ESTIMATORS, NamedLog, jsonable, replay as replay_logs
    from impactid.estimators import get_class
    from impactid.io.outputs import OutputFolder, check_output_folder

    if not (math.isfinite(false_alarms_per_hour) and false_alarms_per_hour > 0):
        raise InputError("--false-alarms-per-hour must be a positive finite number")
    out_dir = check_output_folder(out) if out else None
    names = tuple(estimators or DEFAULT_ESTIMATORS)
    for est in names:
        get_class(est)
    loaded = [NamedLog(Path(p).name, read_log(p, robot=robot, columns=columns, topic=topic)) for p in paths]
    extra = [NamedLog(Path(p).name, read_log(p, robot=robot, columns=columns, topic=topic)) for p in free]
    spec = robot_of(loaded[0].log, robot, ee)
    model = model_for(spec, model_file)
    prepared = [NamedLog(x.name, prepare_log(x.log, spec, model)[0]) for x in loaded]
    free_logs = [NamedLog(x.name, prepare_log(x.log, spec, model)[0]) for x in extra] or prepared[:1]
    if len({x.name for x in prepared}) != len(prepared):
        raise InputError("two logs have the same file name; rename one")
    results = replay_logs(prepared, free_logs, spec, model, names, false_alarms_per_hour)
    if out_dir is not None:
        from impactid.report import replay as replay_report

        with OutputFolder(out_dir, "replay") as folder:
            figs = replay_report.draw(results, folder)
            folder.write_text("replay.md", replay_report.markdown(results, figs))
            folder.write_text("replay.json", json.dumps(jsonable(results), indent=1, sort_keys=True, allow_nan=False) + "\n")
            folder.commit()
    return jsonable(results)


# --------------------------------------------------------------------------------------------- bench
def scenario_sets(config: str | Path | None = None, presets: Sequence[str] | None = None) -> tuple[Any, ...]:
    """The scenario sets of a benchmark TOML file, or of built-in presets (default: the planar ones)."""
    from impactid.comparison.scenarios import load_config, preset_sets
    from impactid.util.names import PRESET_NAMES

    if config and presets:
        raise InputError("give --config or --preset, not both")
    if config:
        return load_config(config)
    return tuple(s for n in (presets or PRESET_NAMES) for s in preset_sets(n))


def bench(out: str | Path = "reports/bench", *, sets: Sequence[Any] | None = None, config: str | Path | None = None,
          presets: Sequence[str] | None = None, seed: int = 0, quick: bool = False, workers: int | None = None,
          executor: str = "local", scheduler: str | None = None, time_limit_s: float = 120.0,
          model_file: str | None = None, thresholds_file: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Run a benchmark and write its folder ``out`` (results.json, table3.md, report.md, report.html,
    figures/); returns the results document.

    The scenario sets are ``sets``, or those of a benchmark TOML file ``config``, or of built-in
    ``presets`` (default: the planar arm's; see :func:`scenario_sets`).  Everything is checked before the
    first simulation: the options, the output folder, the sets, every estimator, the model and thresholds
    files.
    """
    from impactid.comparison.bench import default_workers, prepare_bench, run_bench
    from impactid.comparison.executors import Executor
    from impactid.comparison.results import dumps
    from impactid.io.outputs import OutputFolder, check_output_folder
    from impactid.report.render import write_outputs

    if config and presets:
        raise InputError("give --config or --preset, not both")
    check_workers(workers)
    check_positive(time_limit_s, "--time-limit")
    seed = check_seed(seed)
    check_output_folder(out)  # before any work
    if sets is None:
        sets = scenario_sets(config, presets)
    inputs = prepare_bench(sets, model_file, thresholds_file)
    kind = "dask" if scheduler else executor
    workers = workers or default_workers()
    t_start = time.perf_counter()
    with OutputFolder(out, "bench") as folder, Executor(kind, workers, scheduler) as pool:
        results = run_bench(inputs, pool, seed=seed, quick=quick, workers=workers, time_limit_s=time_limit_s,
                            progress=progress)
        t0 = time.perf_counter()
        write_outputs(results, folder, pool)
        results["timing"]["phases_s"]["report"] = time.perf_counter() - t0
        results["timing"]["wall_s"] = time.perf_counter() - t_start
        folder.write_text("results.json", dumps(results))  # with the report's own time
        folder.commit()
    return results


def render_report(folder: str | Path) -> None:
    """Re-render a benchmark folder's table3.md, report.md, report.html and figures/ from its results.json."""
    from impactid.report.render import render

    render(Path(folder))


# ---------------------------------------------------------------------------------------------- tune
def tune(*, preset: str = "realistic", config: str | Path | None = None, free_logs: Sequence[str | Path] = (),
         robot: str | None = None, ee: str | None = None, columns: str | None = None, topic: str | None = None,
         false_alarms_per_hour: float | None = None, max_delay_ms: float | None = None, free_hours: float = 0.05,
         impact_runs: int = 40, seed: int = 0, workers: int | None = None,
         out: str | Path = "reports/tune") -> dict[str, Any]:
    """Operating curves and thresholds for a false-alarm or delay target (:mod:`impactid.tuning.curves`),
    from simulated runs of a scenario set (or a robot's own collision-free logs) and simulated impacts;
    writes thresholds.json, tune.json, tune.md and figures/ to ``out``.  Returns the results."""
    from impactid.comparison.bench import default_workers
    from impactid.comparison.executors import Executor
    from impactid.comparison.runner import Task
    from impactid.comparison.scenarios import load_config, preset as preset_set
    from impactid.comparison.tune_runs import FREE_RUN_S, log_run, simulated_run
    from impactid.io.outputs import OutputFolder, check_output_folder
    from impactid.report import tune as tune_report
    from impactid.tuning.curves import thresholds_document, tune as tune_curves

    for value, flag in ((false_alarms_per_hour, "--false-alarms-per-hour"), (max_delay_ms, "--max-delay-ms"),
                        (free_hours, "--free-hours")):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{flag} must be a positive finite number")
    if free_hours > 10:
        raise InputError("--free-hours must be at most 10 (a longer tune is a sweep)")
    if not 1 <= impact_runs <= 10_000:
        raise InputError("--impact-runs must be 1..10000")
    check_workers(workers)
    seed = check_seed(seed)
    out_dir = check_output_folder(out)
    s = load_config(config)[0] if config else preset_set(preset)
    real_free = None
    if free_logs:
        real_free = []
        for path in free_logs:
            raw = read_log(path, robot=robot or s.robot, columns=columns, topic=topic)
            spec = robot_of(raw, robot, ee)
            if spec.name != s.robot:
                raise InputError(f"{path}: recorded on {spec.name}, but the scenario set {s.name!r} runs {s.robot}")
            model = model_for(spec)
            log, _ = prepare_log(raw, spec, model)
            real_free.append(log_run(log, model, s))
    t0 = time.perf_counter()
    n_free = 0 if real_free else max(1, int(math.ceil(free_hours * 3600 / FREE_RUN_S)))
    sset = replace(s, free_run_s=FREE_RUN_S)
    tasks = ([Task(0, sset, "free", k, seed) for k in range(n_free)]
             + [Task(0, sset, "impact", k, seed) for k in range(impact_runs)])
    with Executor("local", workers or default_workers()) as executor:
        runs = [r for r in executor.map(simulated_run, tasks, "tune runs") if r is not None]
    if real_free:
        runs = real_free + [r for r in runs if r["impact"] is not None]
    labels = [label for _, variant, label in s.labels() if variant == "nominal"]
    described = (f"{max_delay_ms:g} ms median delay" if max_delay_ms is not None
                 else f"{false_alarms_per_hour or 1.0:g} false alarm(s) per hour")
    free_runs = [r for r in runs if r["impact"] is None]
    results = {
        "set": s.name, "robot": s.robot, "sensors": s.sensors, "target": described, "seed": seed,
        "impact_runs": sum(r["impact"] is not None for r in runs), "free_logs": [str(p) for p in free_logs],
        "free_hours": sum(next(iter(r["residuals"].values())).shape[0] * r["dt"] for r in free_runs if r["residuals"]) / 3600,
        "estimators": tune_curves(runs, labels, false_alarms_per_hour, max_delay_ms),
    }
    results["wall_s"] = time.perf_counter() - t0
    with OutputFolder(out_dir, "tune") as folder:
        tune_report.figure(results, folder.path("figures/operating_curves.png"))
        folder.write_text("tune.md", tune_report.markdown(results))
        folder.write_text("tune.json", json.dumps(results, indent=1, sort_keys=True, allow_nan=False) + "\n")
        folder.write_text("thresholds.json", json.dumps(thresholds_document(results), indent=1, sort_keys=True) + "\n")
        folder.commit()
    results["labels"] = labels
    results["out"] = str(out_dir)
    return results


# --------------------------------------------------------------------------------------------- sweep
def sweep(spec: str | Path, *, seed: int = 0, workers: int | None = None, executor: str = "local",
          scheduler: str | None = None, chunk: int | None = None, out: str | Path = "reports/sweep") -> dict[str, Any]:
    """Run a sweep spec (:mod:`impactid.comparison.sweep`) and write sweep.csv (+ .parquet), sweep.md,
    sweep.json and figures/ to ``out``; returns ``{"meta", "summary", "parquet"}``."""
    from impactid.comparison.bench import check_estimators, default_workers
    from impactid.comparison.executors import Executor
    from impactid.comparison.runner import run_benchmark
    from impactid.comparison.sweep import MAX_SPEC_BYTES, parse_spec, rows_of, summary, to_csv, to_parquet
    from impactid.io.inputfiles import read_text
    from impactid.io.outputs import OutputFolder, check_output_folder
    from impactid.report import sweep as sweep_report

    seed = check_seed(seed)
    check_workers(workers)
    if chunk is not None and not 1 <= chunk <= 100_000:
        raise InputError("--chunk must be 1..100000")
    path = Path(spec)
    points = parse_spec(read_text(path, "sweep spec", MAX_SPEC_BYTES, InputError), str(path), seed)
    sets = [s for _, s in points]
    check_estimators(sets)
    out_dir = check_output_folder(out)
    kind = "dask" if scheduler else executor
    workers = workers or default_workers()
    t0 = time.perf_counter()
    with Executor(kind, workers, scheduler, chunk=chunk) as pool:
        t_ready = time.perf_counter()
        raw = run_benchmark(sets, seed=seed, quick=False, executor=pool)
        wall = time.perf_counter() - t_ready
        retried, failed_chunks, lost = pool.retried, pool.failed_chunks, pool.lost_workers
        describe, cost = pool.describe, pool.overhead
    rows = rows_of(points, raw)
    table = summary(rows, points)
    n_runs = int(cost["items"])
    compute = cost["busy_s"]
    meta = {"spec": path.name, "points": len(points), "estimators": len({r["estimator"] for r in rows}), "runs": n_runs,
            "rows": len(rows), "executor": describe, "workers": workers, "seed": seed, "wall_s": wall,
            "startup_s": t_ready - t0, "compute_s": compute, "cost_per_run_s": compute / max(n_runs, 1),
            "overhead_fraction": cost["fraction"], "overhead_per_run_s": cost["per_item_s"], "retried": retried + lost,
            "failed_tasks": raw["failed_tasks"] + failed_chunks, "lost_workers": lost}
    with OutputFolder(out_dir, "sweep") as folder:
        folder.write_text("sweep.csv", to_csv(rows))
        parquet = to_parquet(rows)
        if parquet is not None:
            folder.write_bytes("sweep.parquet", parquet)
        sweep_report.figures(table, folder)
        folder.write_text("sweep.md", sweep_report.markdown(meta, table))
        folder.write_text("sweep.json", json.dumps({"meta": meta, "summary": table}, indent=1, sort_keys=True,
                                                   allow_nan=False) + "\n")
        folder.commit()
    return {"meta": meta, "summary": table, "parquet": parquet is not None, "out": str(out_dir)}


__all__ = ["InputError", "RobotLog", "bench", "calibrate", "identify", "model_for", "open_log", "open_logs",
           "prepare_log", "read_log", "render_report", "replay", "robot_of", "scenario_sets", "simulate", "sweep",
           "thresholds_from", "tune"]
