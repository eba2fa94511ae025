"""Metrics of the comparison: the paper's statistics per scenario set and estimator.

Errors are estimate - truth.  For each error the paper's statistics: the signed mean and the 95 %
half-width 1.96 sigma of the error distribution, as ``{"mean", "ci95", "n"}`` (n = 0: no value; mean
and ci95 are then null).  Rates are fractions in [0, 1], null when undefined (no runs to count).
"""

from __future__ import annotations

from typing import Any

import numpy as np

ERROR_METRICS = ("tau_ext_error_nm", "force_error_n", "angle_error_deg", "d_c_error_m")
"""Signed errors reported with mean and 95 % half-width."""


def band(values: list[float]) -> dict[str, Any]:
    """Mean and 1.96 sigma (sample standard deviation) of ``values``."""
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return {"mean": None, "ci95": None, "n": 0}
    ci = float(1.96 * arr.std(ddof=1)) if arr.size > 1 else 0.0
    return {"mean": float(arr.mean()), "ci95": ci, "n": int(arr.size)}


def _rate(numerator: int, denominator: int) -> float | None:
    return None if denominator == 0 else numerator / denominator


def estimator_metrics(impact_records: list[dict[str, Any]], free_records: list[dict[str, Any]], output: str) -> dict[str, Any]:
    """Metrics of one estimator over one set's impact and collision-free runs."""
    valid = [r for r in impact_records if r.get("valid_detection")]
    errors: dict[str, list[float]] = {k: [] for k in ERROR_METRICS}
    for r in valid:
        errors["tau_ext_error_nm"].extend(r.get("tau_ext_error_nm", []))
        for key in ERROR_METRICS[1:]:
            if key in r:
                errors[key].append(r[key])
    delays = [r["detection_delay_ms"] for r in valid]
    statuses: dict[str, int] = {}
    for r in impact_records:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    isolates = output != "scalar"
    out: dict[str, Any] = {k: band(v) for k, v in errors.items()}
    out.update(
        {
            "detection_delay_ms": {
                "median": float(np.median(delays)) if delays else None,
                "p95": float(np.percentile(delays, 95)) if delays else None,
                "n": len(delays),
            },
            "detection_rate": _rate(len(valid), len(impact_records)),
            "false_alarm_rate": _rate(sum(r["detected"] for r in free_records), len(free_records)),
            "early_detection_rate": _rate(sum(bool(r.get("early")) for r in impact_records), len(impact_records)),
            "isolation_accuracy": _rate(sum(bool(r.get("isolated_correctly")) for r in valid), len(valid)) if isolates else None,
            "identification_rate": _rate(sum("force_error_n" in r for r in impact_records), len(impact_records)) if isolates else None,
            "status_counts": dict(sorted(statuses.items())),
            "impact_runs": len(impact_records),
            "free_runs": len(free_records),
        }
    )
    return out


def paper_band_score(metric: dict[str, Any]) -> float | None:
    """|mean| + ci95, the figure compared with the paper's bands."""
    if metric.get("n", 0) == 0 or metric["mean"] is None:
        return None
    return abs(metric["mean"]) + metric["ci95"]
