"""What real data can show: ``impactid replay`` runs every estimator over a robot's own logs.

Real logs have no ground truth, so replay reports what they can tell:

* **the free-motion floor** of each estimator's residual per joint (p50 / p95 / max of |r|) on a
  collision-free log, with the nominal model and with joint friction fitted on the same log's first half
  (the floors are taken on the held-out second half, both models on the same samples);
* **the share of the residual that friction explains** there: 1 - sum r_f^2 / sum r^2 per joint, at least 0
  (where the fitted friction makes the held-out residual larger, ``friction_worsens`` gives the rms factor);
* **the thresholds a target false-alarm rate needs** (:func:`impactid.tuning.threshold_for_rate`: counted
  when the collision-free time allows, else extrapolated from the tail of the excursions, and said so);
* **the detections** of every log at those thresholds, with time (the log's clock), isolated link and
  peak residual per joint, through the same shared stage as ``identify`` -- at constant thresholds and at
  a speed-dependent band (:class:`impactid.tuning.ThresholdBand`, tight at rest, wider in fast motion)
  tuned to the same target;
* for a log at rest (|q_dot| < :data:`STATIC_QD` nearly everywhere) **the direct static estimate**
  g(q) - tau_m beside each estimator's residual: at rest every estimator must agree with it (delayed by the
  estimator's declared delay) to within twice the at-rest floor, the static estimate's own spread at rest
  (:func:`static_check`).

The results go to ``replay.json``, a Markdown section ``replay.md`` and figures, in an output folder
(:func:`impactid.api.replay`; the report is :mod:`impactid.report.replay`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from impactid.io.log import Log

DEFAULT_ESTIMATORS = ("direct", "momentum", "kalman")
STATIC_QD = 0.02
"""Largest |q_dot| (rad/s, 99th percentile over the log) of a log that counts as holding still."""
SETTLE_S = 0.5
"""Start of a log skipped when comparing residuals (the observers settle from rest)."""


@dataclass(frozen=True)
class NamedLog:
    """A log and the name it was given on the command line."""

    name: str
    log: Log


def _floors(r: np.ndarray) -> dict[str, list[float]]:
    mag = np.abs(r)
    return {"p50": np.percentile(mag, 50, axis=0).tolist(), "p95": np.percentile(mag, 95, axis=0).tolist(),
            "max": mag.max(axis=0).tolist()}


def _residual(estimator_id: str, model: Any, log: Log) -> np.ndarray:
    from impactid.estimators import make

    est = make(estimator_id)
    r = est.reset(model, log.dt).run(log.readonly())
    return np.asarray(r[:, :log.n_joints], dtype=float)


def fit_friction(free: Sequence[Log], model: Any) -> tuple[Any, dict[str, Any]]:
    """Joint friction fitted on the first half of each collision-free log (rigid body kept nominal)."""
    from impactid.calibration import CalibrationError, calibrate

    halves = [log.slice(0, log.n_samples // 2) for log in free]
    window = max(0.05, 5 * free[0].dt)
    try:
        result = calibrate(halves, model, window_s=window, fit="friction")
    except CalibrationError as exc:
        return None, {"fitted": False, "reason": str(exc)}
    f = result.model.friction
    return result.model, {
        "fitted": True, "window_s": window, "viscous": list(f.viscous), "coulomb": list(f.coulomb),
        "smoothing": f.smoothing, "not_determined": [k for k in result.kept_nominal if k.startswith(("fv", "fc"))],
    }


def replay(logs: Sequence[NamedLog], free: Sequence[NamedLog], spec: Any, model: Any,
           estimators: Sequence[str] = DEFAULT_ESTIMATORS, target_per_hour: float = 1.0) -> dict[str, Any]:
    """Replay ``logs`` (uniformly sampled) through ``estimators``; ``free`` logs set floors and thresholds.

    Returns
    -------
    dict
        JSON-ready results (see the module docstring); the residual traces the figures need are under
        ``"traces"`` (dropped before writing replay.json).
    """
    from impactid.identification import identify_log
    from impactid.tuning import fit_band, threshold_for_rate

    fitted, friction_info = fit_friction([f.log for f in free], model)
    out: dict[str, Any] = {
        "robot": spec.name, "model": model.source, "estimators": list(estimators),
        "target_false_alarms_per_hour": target_per_hour,
        "free_logs": [f.name for f in free], "logs": [], "friction": friction_info,
        "free_hours": sum(f.log.n_samples * f.log.dt for f in free) / 3600.0, "per_estimator": {}, "traces": {},
    }
    for est in estimators:
        entry: dict[str, Any] = {}
        held_nominal, held_fitted, whole = [], [], []
        for f in free:
            log = f.log
            half = log.n_samples // 2
            r0 = _residual(est, model, log)
            held_nominal.append(r0[half:])
            if fitted is not None:
                rf = _residual(est, fitted, log)
                held_fitted.append(rf[half:])
                whole.append(rf)
            else:
                whole.append(r0)
            out["traces"].setdefault(est, {})[f.name] = {
                "t": log.t, "nominal": r0, "fitted": None if fitted is None else rf, "half": half}
        hn = np.vstack(held_nominal)
        entry["floor_nominal"] = _floors(hn)
        if held_fitted:
            hf = np.vstack(held_fitted)
            entry["floor_friction"] = _floors(hf)
            ratio = (hf**2).sum(axis=0) / np.maximum((hn**2).sum(axis=0), 1e-300)
            # a share lies in 0..1: where the fitted friction makes the held-out residual larger, it explains
            # none of it, and how much larger it makes it is said apart (an rms factor)
            entry["friction_explains"] = np.clip(1.0 - ratio, 0.0, 1.0).tolist()
            entry["friction_worsens"] = [float(np.sqrt(x)) if x > 1.0 else None for x in ratio]
        use = fitted if fitted is not None else model
        dt = free[0].log.dt
        choices = threshold_for_rate(whole, dt, target_per_hour)
        thresholds = np.array([c.value for c in choices])
        band = fit_band(whole, [f.log.qd for f in free], dt, target_per_hour)
        entry["thresholds"] = thresholds.tolist()
        entry["threshold_method"] = sorted({c.method for c in choices})
        entry["threshold_choices"] = [c.to_dict() for c in choices]
        entry["band"] = band.to_dict()
        entry["threshold_model"] = "nominal + fitted friction" if fitted is not None else use.source
        entry["logs"] = {}
        for item in logs:
            log = item.log
            found = {kind: identify_log(log, _make(est), use, thresholds=thr)
                     for kind, thr in (("constant", thresholds), ("band", band))}
            record: dict[str, Any] = {"duration_s": float(log.t[-1] - log.t[0]),
                                      "glitches": len(found["constant"].glitches)}
            for kind, result in found.items():
                events = []
                for event in result.collisions:
                    d = event.to_dict(planar=spec.planar)
                    window = d.get("window_s") or [d.get("t_detect"), d.get("t_detect")]
                    mask = (log.t >= window[0]) & (log.t <= window[1])
                    peak = np.abs(result.residual[mask, :log.n_joints]).max(axis=0) if mask.any() else np.zeros(log.n_joints)
                    events.append({"t_detect": d.get("t_detect"), "link": d.get("link"), "status": d.get("status"),
                                   "window_s": window, "peak_residual": peak.tolist()})
                record[kind] = {"n_detections": len(events), "detections": events}
            result = found["constant"]
            static = None
            if np.percentile(np.abs(log.qd), 99) < STATIC_QD:
                direct = model.gravity_torque(log.q) - log.tau_m  # at rest: tau_ext = g(q) - tau_m
                delay = _make(est).reset(use, log.dt).residual_delay()
                static = static_check(log.t, result.residual[:, :log.n_joints], direct, delay,
                                      entry["floor_nominal"]["p95"])
                out["traces"][est].setdefault("_static", {})[item.name] = {
                    "t": log.t, "residual": result.residual[:, :log.n_joints], "direct": direct,
                    "band": found["band"].thresholds[:, :log.n_joints] if found["band"].thresholds.ndim == 2 else None,
                    "detections": [ev["window_s"] for ev in record["band"]["detections"]]}
            record["static_check"] = static
            entry["logs"][item.name] = record
        out["per_estimator"][est] = entry
    for item in logs:
        out["logs"].append({"name": item.name, "n_samples": item.log.n_samples, "dt": item.log.dt,
                            "t_start": float(item.log.t[0]), "t_end": float(item.log.t[-1]),
                            "static": bool(np.percentile(np.abs(item.log.qd), 99) < STATIC_QD), "meta": item.log.meta})
    return out


STATIC_TOLERANCE = 2.0
"""At rest a residual agrees with the static estimate when their difference (p95) is within this many at-rest
floors: each of the two is within one floor of the true torque."""


def static_check(t: np.ndarray, residual: np.ndarray, direct: np.ndarray, delay_s: float,
                 motion_floor: Sequence[float]) -> dict[str, Any]:
    """A residual at rest against the direct static estimate g(q) - tau_m, within the at-rest floor.

    Parameters
    ----------
    t : numpy.ndarray, shape (N,)
        The log's clock, s (uniform).
    residual : numpy.ndarray, shape (N, n)
        The estimator's residual, N m.
    direct : numpy.ndarray, shape (N, n)
        The direct static estimate g(q) - tau_m, N m.
    delay_s : float
        The estimator's declared delay, s: a causal residual trails the static estimate by that much, so it
        is compared with the static estimate that long before.
    motion_floor : sequence of n floats
        The free-motion floor p95 per joint, N m (reported beside, not compared with: in motion the floor
        holds the model's and friction's errors, 20-40 times what rest shows).

    Returns
    -------
    dict
        ``diff_p95`` and ``diff_max`` of |residual - static estimate| per joint (N m) after the observers
        settle (:data:`SETTLE_S`, at least 5 delays); ``floor_p95``, the at-rest floor: the spread of the
        static estimate from one sample to the next (p95 of |d[k] - d[k-1]| / sqrt 2 per joint, the white part
        of the measured torque's noise, which every estimator reads; slow external torques hardly move it
        between samples); ``within_floor``: every joint's difference within :data:`STATIC_TOLERANCE` floors.
    """
    settle = t >= t[0] + max(SETTLE_S, 5 * delay_s)
    aligned = np.column_stack([np.interp(t - delay_s, t, direct[:, j]) for j in range(direct.shape[1])])
    diff = np.abs(residual[settle] - aligned[settle])
    floor = np.percentile(np.abs(np.diff(direct[settle], axis=0)), 95, axis=0) / np.sqrt(2.0)
    p95 = np.percentile(diff, 95, axis=0)
    return {"diff_p95": p95.tolist(), "diff_max": diff.max(axis=0).tolist(), "floor_p95": floor.tolist(),
            "floor_motion_p95": [float(x) for x in motion_floor], "aligned_by_s": float(delay_s),
            "tolerance": STATIC_TOLERANCE, "within_floor": bool(np.all(p95 <= STATIC_TOLERANCE * floor))}


def _make(estimator_id: str) -> Any:
    from impactid.estimators import make

    return make(estimator_id)


def jsonable(results: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in results.items() if k != "traces"}


__all__ = ["DEFAULT_ESTIMATORS", "NamedLog", "fit_friction", "jsonable", "replay", "static_check"]
