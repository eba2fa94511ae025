"""``impactid bench``: check everything, run the benchmark, time the estimators, write the folder.

Order matters for a user's files and time: the output folder, every estimator id and hyperparameter,
the model file and the thresholds file are checked before the first simulation; the folder is locked
while it is written; the report is rendered from the stored ``results.json`` exactly as
``impactid report`` renders it.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Sequence

from impactid.comparison.scenarios import ConfigError, ScenarioSet


def default_workers() -> int:
    """All cores."""
    return max(1, os.cpu_count() or 1)


def check_estimators(sets: Sequence[ScenarioSet]) -> None:
    """Every estimator id loads and every hyperparameter is known (one-line errors, before any work)."""
    from impactid.estimators import get_class

    for s in sets:
        for spec in s.estimators:
            cls = get_class(spec.id)  # unknown ids and bad plugins fail here
            unknown = sorted(set(spec.kwargs) - set(cls._param_names()))
            if unknown:
                raise ConfigError(f"set {s.name!r}, estimator {spec.label!r}: unknown parameter {unknown[0]!r}")


def run_bench(
    sets: Sequence[ScenarioSet], *, out: str | Path, seed: int = 0, quick: bool = False, workers: int | None = None,
    executor: str = "local", scheduler: str | None = None, time_limit_s: float = 120.0, model_file: str | None = None,
    thresholds_file: str | None = None, progress: bool = True,
) -> dict[str, Any]:
    """Run the benchmark of ``sets`` and write its folder ``out``; returns the results document."""
    from impactid.comparison.executors import Executor
    from impactid.comparison.report import build_results, dumps, write_outputs
    from impactid.comparison.runner import run_benchmark
    from impactid.comparison.speed import measure_speed
    from impactid.outputs import OutputFolder

    sets = tuple(sets)
    check_estimators(sets)
    override = None
    if model_file:
        robots = {s.robot for s in sets}
        if len(robots) != 1:
            raise ConfigError(f"--model applies to sets of one robot; these sets run {', '.join(sorted(robots))}")
        from impactid.model.files import load_model

        override = load_model(model_file, robots.pop())
    thresholds = None
    if thresholds_file:
        from impactid.tuning import thresholds_for_sets

        thresholds = thresholds_for_sets(thresholds_file, sets)
    workers = workers or default_workers()
    t_start = time.perf_counter()
    with OutputFolder(out, "bench") as folder, Executor(executor, workers, scheduler) as pool:
        raw = run_benchmark(sets, seed=seed, quick=quick, executor=pool, nominal_override=override,
                            thresholds_override=thresholds, time_limit_s=time_limit_s, progress=progress)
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
        raw["executor"] = {"kind": pool.describe, "workers": workers, "retried": pool.retried,
                           "failed_chunks": pool.failed_chunks}
        results = build_results(raw, seed=seed, quick=quick, workers=workers, speed=speed)
        t0 = time.perf_counter()
        write_outputs(results, folder, pool)
        results["timing"]["phases_s"]["report"] = time.perf_counter() - t0
        results["timing"]["wall_s"] = time.perf_counter() - t_start
        folder.write_text("results.json", dumps(results))  # with the report's own time
        folder.commit()
    return results
