"""The benchmark runner: every scenario of every set through every estimator and the shared stage.

The work is a list of :class:`Task` values, each a pure function of its own seed (the scenario, the
sensor noise and the model error are drawn from it), mapped in order by an executor: the results are
the same bytes whatever the number of workers, and the map could be handed to any engine that runs a
picklable function over a list.  Three phases: for a set with a calibrated-model variant, one
collision-free excitation run of its plant identifies the model; collision-free calibration runs set
each estimator's thresholds; then the impact and collision-free evaluation runs are scored against
the truth.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from impactid.calibration import calibrate, free_motion_floor
from impactid.comparison.scenarios import EstimatorSpec, ScenarioSet
from impactid.estimators import make
from impactid.identification import DetectorConfig, StageConfig, analyze
from impactid.log import Log
from impactid.model.planar3 import Planar3Model
from impactid.plant import excitation_scenario, random_scenario, simulate
from impactid.robot import RobotParams

KINDS = ("calibration", "free", "impact", "excitation")
EXAMPLE_WINDOW_S = (-0.15, 0.35)
"""Span of the stored example traces around the impact start, s."""
EXAMPLE_STEP = 2
"""Keep every EXAMPLE_STEP-th sample of the example traces."""


@dataclass(frozen=True)
class Task:
    """One simulated run of a scenario set.

    Parameters
    ----------
    set_index : int
        Position of the set in the benchmark.
    scenario_set : ScenarioSet
        The set.
    kind : str
        ``"calibration"``, ``"free"`` or ``"impact"``.
    index : int
        Run number within its kind.
    seed : int
        Benchmark seed.
    thresholds : tuple or None
        Per-estimator thresholds (label, channels) for evaluation runs.
    calibrated : Planar3Model or None
        The set's calibrated model (from its excitation run), for the calibrated variant.
    nominal_override : Planar3Model or None
        A model to use instead of the perturbed Table 2 (``impactid bench --model``).
    """

    set_index: int
    scenario_set: ScenarioSet
    kind: str
    index: int
    seed: int
    thresholds: tuple[tuple[str, tuple[float, ...]], ...] | None = None
    calibrated: Planar3Model | None = None
    nominal_override: Planar3Model | None = None

    def generators(self) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
        """Independent streams for the scenario, the sensor noise and the model error."""
        seq = np.random.SeedSequence(self.seed, spawn_key=(self.set_index, KINDS.index(self.kind), self.index))
        return tuple(np.random.default_rng(s) for s in seq.spawn(3))  # type: ignore[return-value]


def _scenario_and_model(task: Task):
    s = task.scenario_set
    scenario_rng, noise_rng, model_rng = task.generators()
    link = int(scenario_rng.choice(s.links)) if task.kind == "impact" else None
    scenario = random_scenario(
        scenario_rng, link=link, sensors=s.sensors, force_range=s.force_range_n, profiles=s.profiles,
        contact_time=s.contact_time_s, name=s.name,
    )
    if task.nominal_override is not None:
        return scenario, noise_rng, task.nominal_override
    if s.length_error_m == 0 and s.mass_error_kg == 0:
        params, source = RobotParams(), "exact"
    else:
        params = RobotParams().perturbed(model_rng, s.length_error_m, s.mass_error_kg)
        source = "nominal ±model error"
    return scenario, noise_rng, Planar3Model.from_params(params, source=source)


def _models(task: Task, nominal: Planar3Model) -> dict[str, Planar3Model]:
    """The model of each variant of the task's set.  The calibrated one keeps what calibration cannot
    identify (l3, the total mass) from the run's nominal model."""
    out = {"nominal": nominal}
    if "calibrated" in task.scenario_set.models:
        if task.calibrated is None:
            raise ValueError(f"set {task.scenario_set.name!r} has a calibrated variant but no calibrated model")
        cal = task.calibrated
        out["calibrated"] = dataclasses.replace(
            cal, lengths=(cal.lengths[0], cal.lengths[1], nominal.lengths[2]), total_mass=nominal.total_mass
        )
    return out


def run_excitation(task: Task) -> dict[str, Any]:
    """Simulate the set's excitation run and calibrate a model from it (picklable, pure)."""
    scenario_rng, noise_rng, _ = task.generators()
    log = simulate(excitation_scenario(scenario_rng, sensors=task.scenario_set.sensors), noise_rng)
    result = calibrate([log], Planar3Model.from_params(RobotParams(), source="nominal"))
    return {"set": task.scenario_set.name, "model": result.model, "fit": result.to_dict()}


def _wrap_deg(x: float) -> float:
    return (x + 180.0) % 360.0 - 180.0


def _score(spec_label: str, est_output: str, residual: np.ndarray, log: Log, event, scenario) -> dict[str, Any]:
    """Compare one event with the truth of its log."""
    rec: dict[str, Any] = {
        "label": spec_label,
        "detected": event.detected,
        "status": event.status,
        "link": event.link,
        "reason": event.reason,
        "t_detect": event.t_detect,
        "magnitude": event.magnitude,
        "angle_deg": event.angle_deg,
        "d_c": event.d_c,
    }
    if not scenario.impacts:
        return rec
    imp = scenario.impacts[0]
    rec["early"] = bool(event.detected and event.t_detect < imp.t_start)
    valid = event.detected and not rec["early"]
    rec["valid_detection"] = bool(valid)
    if valid:
        rec["detection_delay_ms"] = 1e3 * (event.t_detect - imp.t_start)
    if est_output == "scalar" or not valid:
        return rec
    rec["isolated_correctly"] = event.link == imp.link
    if event.window is not None:
        # the estimate describes the contact `lag` samples before the residual window (the estimator's
        # declared delay); latency itself is scored as the detection delay
        a, b = event.window
        ta, tb = max(a - event.lag, 0), max(b - event.lag, 1)
        rec["tau_ext_error_nm"] = (np.median(residual[a:b, :imp.link], axis=0)
                                   - np.median(log.tau_ext[ta:tb, :imp.link], axis=0)).tolist()
        if event.status == "identified" and event.link == imp.link and event.force is not None:
            f_true = np.median(log.force[ta:tb], axis=0)
            mag_true = float(np.linalg.norm(f_true))
            rec["force_error_n"] = event.magnitude - mag_true
            rec["angle_error_deg"] = _wrap_deg(event.angle_deg - math.degrees(math.atan2(f_true[2], f_true[0])))
            if event.d_c is not None:
                rec["d_c_error_m"] = event.d_c - float(np.median(log.contact_d[ta:tb]))
            rec["true_magnitude"] = mag_true
    return rec


def _example(log: Log, scenario, results: list[tuple[str, np.ndarray, Any, np.ndarray]]) -> dict[str, Any]:
    """Downsampled traces around the impact, for the report's figures (the report never simulates)."""
    imp = scenario.impacts[0]
    t0 = max(0.0, imp.t_start + EXAMPLE_WINDOW_S[0])
    t1 = min(log.t[-1], imp.t_start + imp.duration + EXAMPLE_WINDOW_S[1])
    rows = np.flatnonzero((log.t >= t0) & (log.t <= t1))[::EXAMPLE_STEP]
    k_peak = int(np.argmax(np.linalg.norm(log.force, axis=1)))
    out: dict[str, Any] = {
        "t": log.t[rows].round(6).tolist(),
        "tau_ext": log.tau_ext[rows].tolist(),
        "impact": imp.to_dict(),
        "q_at_peak": log.q[k_peak].tolist(),
        "force_at_peak": log.force[k_peak].tolist(),
        "lengths": list(scenario.robot.lengths),
        "estimators": {},
    }
    for label, residual, event, thresholds in results:
        out["estimators"][label] = {
            "residual": residual[rows].tolist(),
            "thresholds": thresholds.tolist(),
            "force": None if event.force is None else event.force.tolist(),
            "d_c": event.d_c,
            "link": event.link,
            "status": event.status,
            "t_detect": event.t_detect,
        }
    return out


def run_task(task: Task) -> dict[str, Any]:
    """Simulate one run and pass it through every estimator of its set (picklable, pure).

    Returns
    -------
    dict
        ``peaks`` (calibration: max |r| per channel per estimator) or ``records`` (evaluation), plus
        ``cost_us_per_sample`` per estimator (timing) and, for the first impact run, ``example``.
    """
    scenario, noise_rng, nominal = _scenario_and_model(task)
    models = _models(task, nominal)
    log = simulate(scenario, noise_rng)
    measured = log.without_truth()
    out: dict[str, Any] = {"set": task.scenario_set.name, "kind": task.kind, "index": task.index, "cost": {}}
    thresholds = dict(task.thresholds or ())
    if task.kind == "calibration":
        out["peaks"] = {}
    else:
        out["records"] = []
        if scenario.impacts:
            out["impact"] = scenario.impacts[0].to_dict()
        else:
            out["floor_nm"] = {v: free_motion_floor(m, log).tolist() for v, m in models.items()}
    examples = []
    for spec, variant, label in task.scenario_set.labels():
        model = models[variant]
        est = make(spec.id, **spec.kwargs)
        est.reset(model, log.dt)
        t0 = time.perf_counter()
        residual = est.run(measured)
        out["cost"][label] = 1e6 * (time.perf_counter() - t0) / log.n_samples
        if task.kind == "calibration":
            out["peaks"][label] = np.abs(residual).max(axis=0).tolist()
            continue
        thr = np.asarray(thresholds[label])
        event = analyze(residual, log.q, model.lengths, log.dt, thr, kind=est.output, config=StageConfig(),
                        delay_s=est.residual_delay())
        out["records"].append(_score(label, est.output, residual, log, event, scenario))
        examples.append((label, residual, event, thr))
    if task.kind == "impact" and task.index == 0:
        out["example"] = _example(log, scenario, examples)
    return out


def _progress(done: int, total: int, label: str) -> None:
    if not sys.stderr.isatty():
        return
    width = 30
    filled = int(width * done / max(total, 1))
    sys.stderr.write(f"\r{label:<12} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def map_tasks(fn: Callable[[Task], dict[str, Any]], tasks: Sequence[Task], workers: int, label: str) -> list[dict[str, Any]]:
    """``fn`` over ``tasks`` in order, in ``workers`` processes (inline for 1), with a progress bar."""
    results: list[dict[str, Any]] = []
    _progress(0, len(tasks), label)
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            results.append(fn(task))
            _progress(len(results), len(tasks), label)
        return results
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for result in pool.map(fn, tasks, chunksize=1):
            results.append(result)
            _progress(len(results), len(tasks), label)
    return results


def default_workers() -> int:
    """All cores."""
    return max(1, os.cpu_count() or 1)


def run_benchmark(
    sets: Iterable[ScenarioSet], seed: int, quick: bool, workers: int, detector: DetectorConfig | None = None,
    nominal_override: Planar3Model | None = None,
) -> dict[str, Any]:
    """Run the benchmark and return the raw per-run results (see :mod:`impactid.comparison.metrics`).

    Parameters
    ----------
    nominal_override : Planar3Model or None
        Use this model instead of the perturbed Table 2 for the nominal variant (``bench --model``).

    Returns
    -------
    dict
        ``{"sets", "thresholds": {set: {label: [...]}}, "runs": {set: [run dicts]},
        "calibrated": {set: fit report}, "wall_s"}``
    """
    detector = detector or DetectorConfig()
    sets = tuple(sets)
    t_start = time.perf_counter()
    excitation = [Task(i, s, "excitation", 0, seed) for i, s in enumerate(sets) if "calibrated" in s.models]
    fitted = {r["set"]: r for r in map_tasks(run_excitation, excitation, workers, "excitation")}
    cal_model = {name: r["model"] for name, r in fitted.items()}
    calibration = [
        Task(i, s, "calibration", k, seed, calibrated=cal_model.get(s.name), nominal_override=nominal_override)
        for i, s in enumerate(sets) for k in range(s.counts(quick)[2])
    ]
    cal_results = map_tasks(run_task, calibration, workers, "calibration")
    thresholds: dict[str, dict[str, list[float]]] = {}
    for s in sets:
        peaks = [r["peaks"] for r in cal_results if r["set"] == s.name]
        per_label = {}
        for _, _, label in s.labels():
            if peaks:
                peak = np.max([p[label] for p in peaks], axis=0)
                per_label[label] = np.maximum(detector.floor, detector.margin * peak).tolist()
            else:
                per_label[label] = None
        thresholds[s.name] = per_label
    evaluation = []
    for i, s in enumerate(sets):
        n_impact, n_free, _ = s.counts(quick)
        missing = [label for label, thr in thresholds[s.name].items() if thr is None]
        if missing:
            raise ValueError(f"set {s.name!r} has no calibration runs to set thresholds")
        thr = tuple((label, tuple(v)) for label, v in thresholds[s.name].items())
        common = dict(calibrated=cal_model.get(s.name), nominal_override=nominal_override)
        evaluation += [Task(i, s, "impact", k, seed, thr, **common) for k in range(n_impact)]
        evaluation += [Task(i, s, "free", k, seed, thr, **common) for k in range(n_free)]
    eval_results = map_tasks(run_task, evaluation, workers, "evaluation")
    runs: dict[str, list[dict[str, Any]]] = {s.name: [] for s in sets}
    for r in cal_results + eval_results:
        runs[r["set"]].append(r)
    calibrated = {
        name: {"model": r["model"].to_dict(), "fit": r["fit"]} for name, r in fitted.items()
    }
    return {"sets": sets, "thresholds": thresholds, "runs": runs, "calibrated": calibrated,
            "wall_s": time.perf_counter() - t_start}
