"""Metrics of the comparison, with the uncertainty a reader needs to trust them.

* A **rate** is ``{"k", "n", "rate", "ci95_low", "ci95_high"}``: k successes of n trials and the exact
  (Clopper-Pearson) 95 % interval (``scipy.stats.binomtest``).  n = 0 gives a null rate.
* An **error** is ``{"n", "mean", "std", "band95", "mean_ci95", "paper_score"}``: estimate - truth, its
  mean and sample standard deviation, the spread band 1.96 sigma the paper reports (``band95``: where
  95 % of the errors fall if they are normal, not a confidence interval), a seeded 95 % bootstrap interval
  of the mean (``scipy.stats.bootstrap``, percentile, 2000 resamples), and |mean| + band95, the figure
  compared like for like with the paper's bands.
* **False alarms** are events per hour of collision-free motion with the exact Poisson 95 % interval;
  with none seen in T hours the upper bound is 3.0 / T.
* A **delay** or a point error has its median, p95 and a bootstrap interval of the median.
* **Error bars** (planar arm): how often the truth lies within +-1.96 of the identified contact's own
  standard uncertainty (``error_bars``: a rate per quantity, and the median uncertainty), over the contacts
  whose bars are physical; bars at rounding level (ideal data, a structure-matched model) are counted apart
  and make the coverage not applicable, never a k/n decided by rounding (:data:`ERROR_BAR_FLOOR`).
* ``detection_strong``: detection among impacts of at least 50 N.
* **Determinability** (n-DoF): ``determinable`` is the share of all impacts whose window determines the contact's
  point and force (the bench's view, from the truth); beside it ``claimed_determinable``,
  ``right_link_determinable`` and ``claim_error_determinable_m`` (claims among them and their error, on any link),
  ``claim_error_non_determinable_m`` (claims the truth does not support), ``claimed_all`` (claims over all impacts)
  and ``stage_agrees`` (the stage's own view equals the bench's); per link the same counts.
* **Detectable contacts** split at threshold + free-motion floor: ``detection_guaranteed`` (the model's
  error cannot hide them) and ``detection_marginal`` (above the threshold only).

The paper's tau_ext error pools joints; here it is per joint (one error per joint, each with its own n).
"""

from __future__ import annotations

import math
import zlib
from typing import Any

import numpy as np

from impactid.util.stats import per_hour, rate

PLANAR_ERRORS = ("force_error_n", "angle_error_deg", "d_c_error_m")
SPATIAL_ERRORS = ("force_error_pct", "direction_error_deg", "point_error_m")
ERROR_METRICS = ("tau_ext_error_nm",) + PLANAR_ERRORS + SPATIAL_ERRORS
"""Signed errors reported with their band and the interval of their mean."""
BOOTSTRAP_RESAMPLES = 2000


def _rng(seed: int, *names: str) -> np.random.Generator:
    return np.random.default_rng([seed] + [zlib.crc32(n.encode()) for n in names])


def _bootstrap(values: np.ndarray, statistic: Any, rng: np.random.Generator) -> list[float]:
    if values.size < 2 or float(np.ptp(values)) == 0.0:
        v = float(statistic(values))
        return [v, v]
    from scipy.stats import bootstrap

    res = bootstrap((values,), statistic, n_resamples=BOOTSTRAP_RESAMPLES, method="percentile", vectorized=True,
                    random_state=rng, confidence_level=0.95)
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def error_stats(values: list[float] | np.ndarray, rng: np.random.Generator) -> dict[str, Any]:
    """Mean, std, band95 = 1.96 sigma, the bootstrap interval of the mean, |mean| + band95."""
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return {"n": 0, "mean": None, "std": None, "band95": None, "mean_ci95": None, "paper_score": None,
                "paper_score_ci95": None}
    std = float(arr.std(ddof=1)) if arr.size > 1 else 0.0
    mean = float(arr.mean())
    return {"n": int(arr.size), "mean": mean, "std": std, "band95": 1.96 * std,
            "mean_ci95": _bootstrap(arr, lambda x, axis=-1: np.mean(x, axis=axis), rng),
            "paper_score": abs(mean) + 1.96 * std,
            "paper_score_ci95": (_bootstrap(arr, _paper_score, rng) if arr.size > 1
                                 else [abs(mean), abs(mean)])}


def _paper_score(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.abs(np.mean(x, axis=axis)) + 1.96 * np.std(x, axis=axis, ddof=1)


def spread_stats(values: list[float] | np.ndarray, rng: np.random.Generator) -> dict[str, Any]:
    """Median, p95 and the bootstrap interval of the median (delays, point errors)."""
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return {"n": 0, "median": None, "p95": None, "median_ci95": None}
    return {"n": int(arr.size), "median": float(np.median(arr)), "p95": float(np.percentile(arr, 95)),
            "median_ci95": _bootstrap(arr, lambda x, axis=-1: np.median(x, axis=axis), rng)}


def estimator_metrics(
    impact_records: list[dict[str, Any]], free_records: list[dict[str, Any]], output: str, free_hours: float,
    n_joints: int, planar: bool, seed: int = 0, name: str = "",
) -> dict[str, Any]:
    """Metrics of one estimator over one set's impact and collision-free runs (see the module docstring)."""
    rng = _rng(seed, name)
    no_contact = sum(bool(r.get("no_contact")) for r in impact_records)
    impact_records = [r for r in impact_records if not r.get("no_contact")]  # nothing touched: not an impact
    valid = [r for r in impact_records if r.get("valid_detection")]
    isolates = output != "scalar"
    detectable = [r for r in impact_records if r.get("detectable", True)]
    out: dict[str, Any] = {
        "detection": rate(len(valid), len(impact_records)),
        "detection_detectable": rate(sum(bool(r.get("valid_detection")) for r in detectable), len(detectable)),
        "undetectable_contacts": len(impact_records) - len(detectable),
        **_guaranteed(detectable),
        **_strong(impact_records),
        "early_detection": rate(sum(bool(r.get("early")) for r in impact_records), len(impact_records)),
        "detection_delay_ms": spread_stats([r["detection_delay_ms"] for r in valid], rng),
        "impact_runs": len(impact_records),
        "runs_without_contact": no_contact,
        "free_runs": len(free_records),
    }
    alarms = sum(int(r.get("false_alarms", 0)) for r in free_records)
    out["false_alarms"] = {**per_hour(alarms, free_hours),
                           "runs": rate(sum(bool(r.get("detected")) for r in free_records), len(free_records))}
    if any("region" in r for r in impact_records):
        out["body_contacts"] = body_contact_metrics(impact_records, rng)
    if any("min_detectable_n" in r or r.get("alarm_without_contact") for r in impact_records):
        out["detectability"] = detectability_metrics(impact_records, rng)
    if any(r.get("two_contact") for r in impact_records):
        out["two_contact"] = two_contact_metrics(impact_records, rng)
    statuses: dict[str, int] = {}
    for r in impact_records:
        statuses[r.get("status", "none")] = statuses.get(r.get("status", "none"), 0) + 1
    out["status_counts"] = dict(sorted(statuses.items()))
    if not isolates:
        out.update({"isolation": None, "isolation_observable": None, "identification": None})
        return out
    out["isolation"] = rate(sum(bool(r.get("isolated_correctly")) for r in valid), len(valid))
    observable = [r for r in valid if r.get("link_observable", True)]
    out["isolation_observable"] = rate(sum(bool(r.get("isolated_correctly")) for r in observable), len(observable))
    out["unobservable_contacts"] = len(valid) - len(observable)
    key = "force_error_n" if planar else "force_error_pct"
    out["identification"] = rate(sum(key in r for r in impact_records), len(impact_records))
    joints = []
    for j in range(n_joints):
        values = [r["tau_ext_error_nm"][j] for r in valid if len(r.get("tau_ext_error_nm", [])) > j]
        joints.append(error_stats(values, rng))
    out["tau_ext_error_nm"] = joints
    for metric in (PLANAR_ERRORS if planar else SPATIAL_ERRORS):
        values = [r[metric] for r in valid if r.get(metric) is not None]
        positive = metric in ("point_error_m", "direction_error_deg")  # distances and angles: median / p95
        out[metric] = spread_stats(values, rng) if positive else error_stats(values, rng)
    if planar:
        out["error_bars"] = _coverage(valid)
        return out
    out["force_error_abs_pct"] = spread_stats([abs(r["force_error_pct"]) for r in valid if "force_error_pct" in r], rng)
    out["points_claimed"] = rate(sum(r.get("point_error_m") is not None for r in valid), len(impact_records))
    per_link: dict[str, Any] = {}
    links = sorted({int(r["impact_link"]) for r in impact_records if "impact_link" in r})
    for link in links:
        recs = [r for r in impact_records if r.get("impact_link") == link]
        val = [r for r in recs if r.get("valid_detection")]
        obs = [r for r in val if r.get("link_observable", True)]
        claimed = [r for r in val if r.get("point_error_m") is not None]
        detectable_here = [r for r in recs if r.get("detectable", True)]
        per_link[str(link)] = {
            "impacts": len(recs),
            "detection": rate(len(val), len(recs)),
            "detection_detectable": rate(sum(bool(r.get("valid_detection")) for r in detectable_here), len(detectable_here)),
            **_guaranteed(detectable_here),
            "isolation_observable": rate(sum(bool(r.get("isolated_correctly")) for r in obs), len(obs)),
            "unobservable": len(val) - len(obs),
            "claimed": rate(len(claimed), len(recs)),
            "isolation": rate(sum(bool(r.get("isolated_correctly")) for r in val), len(val)),
            "point_error_m": spread_stats([r["point_error_m"] for r in claimed], rng),
            "force_error_abs_pct": spread_stats([abs(r["force_error_pct"]) for r in claimed if "force_error_pct" in r], rng),
            "direction_error_deg": spread_stats([r["direction_error_deg"] for r in claimed], rng),
            "statuses": _counts([r.get("status", "none") for r in recs]),
        }
    out["per_link"] = per_link
    out.update(_determinability(impact_records, rng))
    for link in links:
        recs = [r for r in impact_records if r.get("impact_link") == link]
        det = [r for r in recs if r.get("determinable")]
        per_link[str(link)].update({
            "determinable": len(det),
            "claimed_determinable": sum(r.get("claim_error_m") is not None for r in det),
            "right_link_determinable": sum(bool(r.get("isolated_correctly")) for r in det),
            "claimed_all": sum(r.get("claim_error_m") is not None for r in recs),
        })
    return out


def two_contact_metrics(records: list[dict[str, Any]], rng: np.random.Generator) -> dict[str, Any]:
    """Over runs with two contacts (overlapping in time; ``distal`` the first, on the later link):

    * ``both_reported``: the event reports two contacts or says there are more than one;
    * ``both_isolated``: it reports two contacts on exactly the two true links; ``both_isolated_isolable`` the
      same among the runs where both contacts are isolable (each one's torque on its own link's joint exceeds
      that joint's threshold);
    * ``more_than_one``: it says two, more than one, or gives a status (anything but one identified contact);
    * ``confident_wrong``: a contact claimed (identified) at a point farther than 3 cm from the true contact on
      its link, or on a link no contact touched; ``confident_single``: one contact claimed, identified;
    * per contact: its force error (where its force is determined: identified, or measured beyond a
      force/torque sensor) as |error| in % (median, p95), its point error where claimed, and its statuses;
    * ``counts``: how many runs reported 0, 1, 2 or more-than-one contacts.
    """
    runs = [r for r in records if r.get("two_contact")]
    out: dict[str, Any] = {"runs": len(runs)}
    for key in ("both_reported", "both_isolated", "more_than_one", "confident_wrong", "confident_single"):
        out[key] = rate(sum(bool(r.get(key)) for r in runs), len(runs))
    out["counts"] = _counts([str(r.get("count", "0")) for r in runs])
    isolable = [r for r in runs if r.get("isolable_distal") and r.get("isolable_proximal")]
    out["both_isolated_isolable"] = rate(sum(bool(r.get("both_isolated")) for r in isolable), len(isolable))
    for role in ("distal", "proximal"):
        force = [abs(r[f"force_error_pct_{role}"]) for r in runs if f"force_error_pct_{role}" in r]
        out[role] = {
            "links": _counts([str(t["link"]) for r in runs for t in r.get("contacts_truth", []) if t["role"] == role]),
            "beyond_sensor": rate(sum(bool(t["beyond_sensor"]) for r in runs for t in r.get("contacts_truth", [])
                                      if t["role"] == role), len(runs)),
            "force_determined": rate(len(force), len(runs)),
            "force_error_abs_pct": spread_stats(force, rng),
            "identified": rate(sum(f"point_error_m_{role}" in r for r in runs), len(runs)),
            "point_error_m": spread_stats([r[f"point_error_m_{role}"] for r in runs if f"point_error_m_{role}" in r], rng),
            "statuses": _counts([r.get(f"status_{role}", "not reported") for r in runs]),
        }
    return out


def detectability_metrics(records: list[dict[str, Any]], rng: np.random.Generator) -> dict[str, Any]:
    """Per link hit (and ``all``): the force detected with 95 % probability at the thresholds for one false
    alarm per hour (:mod:`impactid.comparison.detectability`), from the runs' smallest detected forces."""
    from impactid.comparison.detectability import force_detected_95

    usable = [r for r in records if "min_detectable_n" in r or r.get("alarm_without_contact")]

    def value(r: dict[str, Any]) -> float:
        if r.get("alarm_without_contact"):
            return math.nan
        return math.inf if r["min_detectable_n"] is None else r["min_detectable_n"]  # null: never detected

    out: dict[str, Any] = {}
    for link in sorted({int(r["impact_link"]) for r in usable}):
        out[str(link)] = force_detected_95([value(r) for r in usable if r["impact_link"] == link], rng)
    out["all"] = force_detected_95([value(r) for r in usable], rng)
    return out


def body_contact_metrics(records: list[dict[str, Any]], rng: np.random.Generator) -> dict[str, Any]:
    """Per body region and contact kind (ISO/TS 15066): contacts, peak force (median, p95), the region's
    limit, how many reach it, how many of those are detected before the force does, detection overall and
    its delay; ``all`` pools the regions."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        if "region" in r:
            groups.setdefault(f"{r['region']} · {r['contact_kind']}", []).append(r)
    out: dict[str, Any] = {}
    for key, recs in sorted(groups.items()) + [("all", [r for r in records if "region" in r])]:
        reached = [r for r in recs if r.get("limit_reached")]
        valid = [r for r in recs if r.get("valid_detection")]
        out[key] = {
            "contacts": len(recs),
            "limit_n": recs[0]["limit_n"] if key != "all" else None,
            "peak_force_n": spread_stats([r["peak_force_n"] for r in recs], rng),
            "contact_ms": spread_stats([r["contact_ms"] for r in recs], rng),
            "limit_reached": rate(len(reached), len(recs)),
            "detected_before_limit": rate(sum(bool(r.get("detected_before_limit")) for r in reached), len(reached)),
            "limit_ms": spread_stats([r["limit_ms"] for r in reached], rng),
            "detection": rate(len(valid), len(recs)),
            "detection_delay_ms": spread_stats([r["detection_delay_ms"] for r in valid], rng),
        }
    return out


def _determinability(records: list[dict[str, Any]], rng: np.random.Generator) -> dict[str, Any]:
    """Claims against the bench's view of determinability (see the module docstring); empty without it."""
    scored = [r for r in records if "determinable" in r]
    if not scored:
        return {}
    det = [r for r in scored if r["determinable"]]
    non = [r for r in scored if not r["determinable"]]
    claimed = [r for r in det if r.get("claim_error_m") is not None]
    viewed = [r for r in scored if "stage_determinable" in r]
    return {
        "determinable": rate(len(det), len(records)),
        "claimed_determinable": rate(len(claimed), len(det)),
        "right_link_determinable": rate(sum(bool(r.get("isolated_correctly")) for r in det), len(det)),
        "claim_error_determinable_m": spread_stats([r["claim_error_m"] for r in claimed], rng),
        "claims_non_determinable": sum(r.get("claim_error_m") is not None for r in non),
        "claim_error_non_determinable_m": spread_stats([r["claim_error_m"] for r in non
                                                        if r.get("claim_error_m") is not None], rng),
        "claimed_all": rate(sum(r.get("claim_error_m") is not None for r in records), len(records)),
        "stage_agrees": rate(sum(bool(r["stage_determinable"]) == bool(r["determinable"]) for r in viewed), len(viewed)),
    }


STRONG_IMPACT_N = 50.0
"""Impacts at least this strong (peak force, N) must all be detected (the realistic set's promise)."""


def _strong(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Detection among impacts of at least :data:`STRONG_IMPACT_N` (empty when records carry no magnitude)."""
    if not records or any("impact_magnitude" not in r for r in records):
        return {}
    strong = [r for r in records if r["impact_magnitude"] >= STRONG_IMPACT_N]
    return {"detection_strong": rate(sum(bool(r.get("valid_detection")) for r in strong), len(strong))}


COVERAGE_Z = 1.96
"""Error bars are checked at +-1.96 standard uncertainties (95 % if the errors were normal)."""
ERROR_BAR_FLOOR = 1e-6
"""Smallest physical error bar: a |F| standard uncertainty below this fraction of the true |F| is no error bar.
Ideal sensors with a model of the plant's own structure leave a residual at rounding level (1e-15 N m); its
bars, and the errors they would cover, are rounding too (about 1e-13 of |F|), and whether one covers the other
is decided by the machine's arithmetic (56/60 on one machine, 54/60 on another), not by the estimator.  Any
physical uncertainty (a sensor's resolution, a model's error) is orders of magnitude above this floor."""


def has_error_bar(record: dict[str, Any]) -> bool:
    """Whether an identified contact's record carries a physical error bar (see :data:`ERROR_BAR_FLOOR`).

    The three bars of a contact come from one propagation of one residual level, so the |F| bar decides for
    all three."""
    std = record.get("magnitude_std")
    if std is None:
        return False
    scale = record.get("true_magnitude")
    if scale is None:  # a record without the truth's magnitude: the identified one
        scale = abs(float(record.get("magnitude") or 0.0))
    return bool(std >= ERROR_BAR_FLOOR * scale and std > 0)


def _coverage(valid: list[dict[str, Any]]) -> dict[str, Any] | None:
    """How often the truth lies within +-1.96 of each identified contact's own standard uncertainty.

    Only contacts with a physical error bar count (:func:`has_error_bar`); ``rounding_level`` says how many
    identified contacts had bars at rounding level instead, and ``applicable`` is False when no contact had
    a physical one (coverage then has no meaning: never a k/n decided by rounding).
    """
    pairs = {"magnitude": ("force_error_n", "magnitude_std"), "angle": ("angle_error_deg", "angle_std_deg"),
             "d_c": ("d_c_error_m", "d_c_std")}
    with_bars = [r for r in valid if r.get("magnitude_std") is not None]
    if not with_bars:
        return None
    physical = [r for r in with_bars if has_error_bar(r)]
    out: dict[str, Any] = {"applicable": bool(physical), "rounding_level": len(with_bars) - len(physical)}
    for name, (error, std) in pairs.items():
        recs = [r for r in physical if r.get(error) is not None and r.get(std) is not None]
        inside = sum(abs(r[error]) <= COVERAGE_Z * r[std] for r in recs)
        out[name] = rate(inside, len(recs))
        out[name]["median_std"] = float(np.median([r[std] for r in recs])) if recs else None
    return out


def _guaranteed(detectable: list[dict[str, Any]]) -> dict[str, Any]:
    """Detection among detectable contacts split at threshold + free-motion floor (``guaranteed``: the
    model's error cannot hide them; ``marginal``: it may); empty when the runs carry no floor."""
    if any("guaranteed" not in r for r in detectable):
        return {}
    sure = [r for r in detectable if r["guaranteed"]]
    marginal = [r for r in detectable if not r["guaranteed"]]
    return {"detection_guaranteed": rate(sum(bool(r.get("valid_detection")) for r in sure), len(sure)),
            "detection_marginal": rate(sum(bool(r.get("valid_detection")) for r in marginal), len(marginal))}


def _counts(values: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return dict(sorted(out.items()))


def paper_band_score(metric: dict[str, Any] | list[dict[str, Any]] | None) -> float | None:
    """|mean| + 1.96 sigma, the figure compared with the paper's bands (the worst joint for tau_ext)."""
    if metric is None:
        return None
    if isinstance(metric, list):
        scores = [m.get("paper_score") for m in metric if m.get("paper_score") is not None]
        return max(scores) if scores else None
    score = metric.get("paper_score")
    return None if score is None or not math.isfinite(score) else float(score)
