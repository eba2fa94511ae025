"""The benchmark: check everything, run every scenario set, time the estimators, build the results document.

Order matters for a user's time: every estimator id and hyperparameter, the model file and the thresholds
file are checked (:func:`prepare_bench`) before the first simulation.  Writing the folder is the caller's
(:func:`impactid.api.bench` renders the report from the results exactly as ``impactid report`` does).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any, Sequence

from impactid.comparison.scenarios import ConfigError, ScenarioSet


def default_workers() -> int:
    """All cores."""
    return max(1, os.cpu_count() or 1)


CHECK_DT_S = 1e-3
"""Sample period the estimators are reset with when their hyperparameters are checked (the plant's)."""


def check_estimators(sets: Sequence[ScenarioSet]) -> None:
    """Every estimator id loads, every hyperparameter is known, and every estimator accepts its values
    (reset once with the set's nominal model: a negative gain is refused here, naming the set, the
    estimator and the value, not after the simulations as a set without calibration runs)."""
    from impactid.estimators import get_class
    from impactid.model import nominal_model

    models: dict[str, Any] = {}
    for s in sets:
        for spec in s.estimators:
            cls = get_class(spec.id)  # unknown ids and bad plugins fail here
            unknown = sorted(set(spec.kwargs) - set(cls._param_names()))
            if unknown:
                raise ConfigError(f"set {s.name!r}, estimator {spec.label!r}: unknown parameter {unknown[0]!r}")
            if s.robot not in models:
                models[s.robot] = nominal_model(s.robot)
            try:
                cls(**spec.kwargs).reset(models[s.robot], CHECK_DT_S)
            except (ValueError, TypeError) as exc:
                text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise ConfigError(f"set {s.name!r}, estimator {spec.label!r} "
                                  f"({', '.join(f'{k}={v!r}' for k, v in spec.kwargs.items()) or 'defaults'}): "
                                  f"{text}") from None


def thresholds_for_sets(path: Any, sets: Sequence[Any]) -> dict[str, dict[str, list[float]]]:
    """``{set: {label: thresholds}}`` for ``impactid bench --thresholds``: each label's constant thresholds
    (a calibrated variant uses its estimator's)."""
    from impactid.estimators import get_class
    from impactid.robots import get_robot
    from impactid.tuning.thresholds import constant_thresholds, read_thresholds_file, residual_width, thresholds_entry

    doc = read_thresholds_file(path)
    out: dict[str, dict[str, list[float]]] = {}
    for s in sets:
        per: dict[str, list[float]] = {}
        for spec, _, label in s.labels():
            base = spec.label
            entry = thresholds_entry(doc, base, path, s.robot)
            n = get_robot(s.robot).n_joints
            m = residual_width(get_class(spec.id)(**spec.kwargs), n)
            per[label] = constant_thresholds(entry, m, path, base).tolist()
        out[s.name] = per
    return out


@dataclass(frozen=True)
class BenchInputs:
    """What a benchmark runs, checked before any work.

    Attributes
    ----------
    sets : tuple of ScenarioSet
    model : RobotModel or None
        A model to use instead of the perturbed nominal one (``--model``).
    thresholds : dict or None
        ``{set: {label: thresholds}}`` instead of calibration runs (``--thresholds``).
    """

    sets: tuple[ScenarioSet, ...]
    model: Any = None
    thresholds: dict[str, dict[str, list[float]]] | None = None


def prepare_bench(sets: Sequence[ScenarioSet], model_file: str | None = None,
                  thresholds_file: str | None = None) -> BenchInputs:
    """Check the estimators of ``sets`` and read the model and thresholds files (one-line errors)."""
    sets = tuple(sets)
    check_estimators(sets)
    override = None
    if model_file:
        robots = {s.robot for s in sets}
        if len(robots) != 1:
            raise ConfigError(f"--model applies to sets of one robot; these sets run {', '.join(sorted(robots))}")
        from impactid.io.model_files import load_model

        override = load_model(model_file, robots.pop())
    thresholds = thresholds_for_sets(thresholds_file, sets) if thresholds_file else None
    return BenchInputs(sets, override, thresholds)


def run_bench(inputs: BenchInputs, executor: Any, *, seed: int = 0, quick: bool = False, workers: int = 1,
              time_limit_s: float = 120.0, progress: bool = True) -> dict[str, Any]:
    """Run the benchmark of ``inputs`` on ``executor`` and time every estimator; returns the results
    document (:func:`impactid.comparison.results.build_results`; its ``timing`` covers the run so far).

    Parameters
    ----------
    inputs : BenchInputs
        From :func:`prepare_bench`.
    executor : Executor
        Runs the tasks (:mod:`impactid.comparison.executors`).
    seed : int
    quick : bool
        The sets' quick run counts.
    workers : int
        Worker count, as recorded in the results.
    time_limit_s : float
        Per run and estimator.
    """
    from impactid.comparison.anchors import anchors_for
    from impactid.comparison.results import build_results
    from impactid.comparison.runner import run_benchmark
    from impactid.comparison.speed import measure_speed

    sets = inputs.sets
    raw = run_benchmark(sets, seed=seed, quick=quick, executor=executor, nominal_override=inputs.model,
                        thresholds_override=inputs.thresholds, time_limit_s=time_limit_s, progress=progress)
    t0 = time.perf_counter()
    failed = {label for runs in raw["runs"].values() for r in runs for label in r.get("failed", {})}
    specs: dict[tuple[str, str], tuple[str, str, dict[str, Any]]] = {}
    for s in sets:
        for spec in s.estimators:
            if spec.label not in failed:
                specs.setdefault((s.robot, spec.label), (spec.label, spec.id, spec.kwargs))
    speed: dict[str, Any] = {}
    for robot in dict.fromkeys(s.robot for s in sets):
        entries = [v for (r, _), v in specs.items() if r == robot]
        speed[robot] = measure_speed(entries, repeats=1 if quick else 3, stream_samples=300 if quick else 2000,
                                     robot=robot, duration=2.0 if quick else 10.0, time_limit_s=time_limit_s)
    raw["phases_s"]["speed"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    raw["anchors"] = anchors_for(sets, seed)
    raw["phases_s"]["anchors"] = time.perf_counter() - t0
    raw["executor"] = {"kind": executor.describe, "workers": workers, "retried": executor.retried,
                       "failed_chunks": executor.failed_chunks}
    return build_results(raw, seed=seed, quick=quick, workers=workers, speed=speed)


__all__ = ["BenchInputs", "check_estimators", "default_workers", "prepare_bench", "run_bench", "thresholds_for_sets"]
