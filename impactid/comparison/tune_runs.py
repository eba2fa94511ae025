"""The runs ``impactid tune`` scores: every estimator's residual on simulated runs of a scenario set, or on
a robot's own collision-free logs (the operating curves themselves are :mod:`impactid.tuning.curves`)."""

from __future__ import annotations

from typing import Any

import numpy as np

FREE_RUN_S = 30.0
"""Length of one simulated collision-free run, s."""
LOG_TIME_LIMIT_S = 600.0
"""Longest run of one estimator on one real log before it counts as failed, s."""


def simulated_run(task: Any) -> dict[str, Any]:
    """Simulate one run of the tune (picklable): residuals of every estimator of the set (nominal model).

    Returns
    -------
    dict
        ``kind``, ``dt`` (s), ``qd`` (N, n) float32, ``residuals`` (label -> (N, m)), ``failed`` (label ->
        reason), ``impact`` (its plain data or None) and ``t0`` (s).
    """
    from impactid.comparison.runner import _scenario_and_model, guarded_run
    from impactid.plant import simulate

    scenario, noise_rng, nominal = _scenario_and_model(task)
    log = simulate(scenario, noise_rng).resampled()  # a robot whose log jitters is read as its real logs are
    measured = log.without_truth().readonly()
    out: dict[str, Any] = {"kind": task.kind, "dt": log.dt, "qd": np.asarray(log.qd, dtype=np.float32), "residuals": {},
                           "failed": {}, "impact": scenario.impacts[0].to_dict() if scenario.impacts else None,
                           "t0": float(log.t[0])}
    for spec, variant, label in task.scenario_set.labels():
        if variant != "nominal":
            continue
        _, residual, reason = guarded_run(spec.id, spec.kwargs, nominal, measured, task.time_limit_s)
        if reason is not None:
            out["failed"][label] = reason
        else:
            out["residuals"][label] = residual
    return out


def log_run(log: Any, model: Any, scenario_set: Any) -> dict[str, Any]:
    """A real collision-free log (uniformly sampled) as a tune run: every estimator of ``scenario_set`` (its
    nominal variants) on ``model``; the same fields as :func:`simulated_run`."""
    from impactid.comparison.runner import guarded_run

    run: dict[str, Any] = {"kind": "free", "dt": log.dt, "qd": log.qd, "residuals": {}, "failed": {}, "impact": None,
                           "t0": float(log.t[0])}
    for est, variant, label in scenario_set.labels():
        if variant == "nominal":
            _, residual, reason = guarded_run(est.id, est.kwargs, model, log.readonly(), LOG_TIME_LIMIT_S)
            if reason:
                run["failed"][label] = reason
            else:
                run["residuals"][label] = residual
    return run
