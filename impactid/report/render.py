"""The benchmark's outputs: results.json, table3.md, report.md, a self-contained report.html, figures.

The results document comes from :func:`impactid.comparison.results.build_results`; :func:`write_outputs`
stages every file in an :class:`~impactid.io.outputs.OutputFolder` (nothing half-written, nothing of the
user's touched); :func:`render` re-renders the report of a stored ``results.json`` without simulating.
Markdown is the single source: the HTML is made from it by the Markdown library (tables extension),
with the figures embedded, so the two never differ.
"""

from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from impactid.comparison.paper import paper_score
from impactid.comparison.results import dumps
from impactid.io.outputs import OutputError, OutputFolder, check_name
from impactid.report import table3


class ResultsError(ValueError):
    """A results folder that cannot be rendered (one-line message)."""


def set_names(results: dict[str, Any]) -> list[str]:
    """Scenario sets in benchmark order (results.json stores keys sorted)."""
    return [n for n in results["order"]["sets"] if n in results["scenarios"]]


def labels_of(results: dict[str, Any], table: dict[str, Any]) -> list[str]:
    """The estimator labels present in ``table``, in benchmark order."""
    return [label for label in results["order"]["estimators"] if label in table]


def md(text: Any) -> str:
    """Text safe inside a Markdown table cell (HTML escaped, pipes escaped)."""
    return html.escape(str(text), quote=False).replace("|", "\\|").replace("\n", " ")


def fmt_rate(m: dict[str, Any] | None, short: bool = False) -> str:
    """``k/n (lo-hi %)`` of a rate."""
    if not m or not m.get("n"):
        return "—"
    if short:
        return f"{m['k']}/{m['n']}"
    return f"{m['k']}/{m['n']} ({100 * m['ci95_low']:.0f}–{100 * m['ci95_high']:.0f} %)"


def fmt_error(m: dict[str, Any] | None, digits: int) -> str:
    """``mean ± band95 [mean CI]`` of an error."""
    if not m or not m.get("n"):
        return "—"
    lo, hi = m["mean_ci95"]
    return f"{m['mean']:+.{digits}f} ± {m['band95']:.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def fmt_alarms(m: dict[str, Any] | None) -> str:
    """False alarms: count, rate and the upper 95 % bound per hour."""
    if not m or m.get("per_hour") is None:
        return "—"
    return f"{m['k']} in {60 * m['hours']:.0f} min (≤ {m['per_hour_ci95_high']:.3g}/h)"


def fmt_spread(m: dict[str, Any] | None, scale: float, digits: int, unit: str = "") -> str:
    """``median / p95`` of a spread statistic."""
    if not m or not m.get("n"):
        return "—"
    return f"{scale * m['median']:.{digits}f} / {scale * m['p95']:.{digits}f}{unit}"


def _paper_table(results: dict[str, Any], name: str) -> list[str]:
    """Like for like: |mean| + 1.96 sigma of ours beside the paper's, their ratio with its interval."""
    sc = results["scenarios"][name]
    if not sc.get("planar"):
        return []
    keys = (("tau_ext_error_nm", "τ_ext [N·m] (worst joint)", 3), ("force_error_n", "\\|F\\| [N]", 2),
            ("angle_error_deg", "α [°]", 2), ("d_c_error_m", "d_c [m]", 4))
    head = "| estimator | " + " | ".join(k[1] for k in keys) + " |"
    lines = [head, "|---|" + "---|" * len(keys)]
    lines.append("| paper (ideal sensors) | " + " | ".join(f"{paper_score(k):.{d}f}" for k, _, d in keys) + " |")
    for label in labels_of(results, sc["estimators"]):
        m = sc["estimators"][label]
        if m.get("failed") or results["estimators"][label]["output"] == "scalar":
            continue
        cells = []
        for key, _, digits in keys:
            metric = m.get(key)
            if isinstance(metric, list):
                scores = [(j, x) for j, x in enumerate(metric) if x.get("paper_score") is not None]
                if not scores:
                    cells.append("—")
                    continue
                j, metric = max(scores, key=lambda jx: jx[1]["paper_score"])
            if not metric or metric.get("paper_score") is None:
                cells.append("—")
                continue
            score, (lo, hi) = metric["paper_score"], metric["paper_score_ci95"]
            ref = paper_score(key)
            cells.append(f"{score:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}] = {score / ref:.2g}× [{lo / ref:.2g}, {hi / ref:.2g}]")
        mark = " ‡" if m.get("structure_match") else ""
        lines.append(f"| {md(label)}{mark} | " + " | ".join(cells) + " |")
    return lines


def _summary_table(results: dict[str, Any], name: str, checks: bool = False) -> list[str]:
    """The set's headline table over every impact (``checks``: the rows whose model has the plant's exact
    structure instead, which measure the simulator and are kept apart)."""
    sc = results["scenarios"][name]
    planar = sc.get("planar", True)
    if planar:
        head = ("| estimator | detected / all impacts | ≥ 50 N | false alarms | isolated / detected | identified / all impacts "
                "| delay median / p95 [ms] | \\|F\\| error [N] | α error [°] | d_c error [m] |")
    else:
        head = ("| estimator | detected / all impacts | of which guaranteed · marginal · too weak | false alarms | "
                "isolated / detected | isolated / isolable | points claimed / all impacts | point error median / p95 [cm] | "
                "\\|F\\| error median / p95 [%] | direction error median / p95 [°] | delay median / p95 [ms] |")
    lines = [head, "|---" * (head.replace("\\|", "").count("|") - 1) + "|"]
    for label in labels_of(results, sc["estimators"]):
        m = sc["estimators"][label]
        if bool(m.get("structure_match")) != checks:
            continue
        mark = " ‡" if checks else ""
        if m.get("failed"):
            lines.append(f"| {md(label)} | failed: {md(m['failed'])} |" + " |" * (head.count("|") - 3))
            continue
        delay = fmt_spread(m["detection_delay_ms"], 1.0, 1)
        if planar:
            lines.append(
                f"| {md(label)}{mark} | {fmt_rate(m['detection'])} | {_k_of_n(m.get('detection_strong'))} | "
                f"{fmt_alarms(m['false_alarms'])} | {fmt_rate(m['isolation'])} | {fmt_rate(m['identification'])} | {delay} | "
                f"{fmt_error(m.get('force_error_n'), 2)} | {fmt_error(m.get('angle_error_deg'), 2)} | "
                f"{fmt_error(m.get('d_c_error_m'), 4)} |")
        else:
            lines.append(
                f"| {md(label)}{mark} | {fmt_rate(m['detection'])} | {_detectable_cell(m)} | {fmt_alarms(m['false_alarms'])} | "
                f"{fmt_rate(m.get('isolation'))} | {fmt_rate(m.get('isolation_observable'))} | "
                f"{fmt_rate(m.get('points_claimed'))} | "
                f"{fmt_spread(m.get('point_error_m'), 100.0, 2)} | {fmt_spread(m.get('force_error_abs_pct'), 1.0, 1)} | "
                f"{fmt_spread(m.get('direction_error_deg'), 1.0, 1)} | {delay} |")
    return lines if len(lines) > 2 else []


RESTRICTIONS_PLANAR = (
    "Scenario restrictions (they condition the planar problem): the pose keeps q2 within [0.45, 2.2] rad (away from "
    "the q2 = 0 singularity of Eq. 9), a force profile's direction lies 40-140° from the contact link's axis (so "
    "the point is observable), the point d within [0.1, 0.9] of the link; a body contact meets the link where it "
    "moves, its force within 15° of the link's normal.")
RESTRICTIONS_SPATIAL = (
    "Scenario restrictions: start and goal within the joint limits (0.2 rad inside), a force profile's point "
    "uniform over the link's collision surface with its direction within 30° of the inward normal (a friction "
    "coefficient of 0.58); a body contact meets the link where its outward normal faces its own motion, its force "
    "within 15° of the inward normal.")


def _paper_setup_lines(results: dict[str, Any]) -> list[str]:
    """The paper's own set-up (the ``ideal`` set: ideal sensors, its model errors) against its figures, like for
    like: |mean| + 1.96 sigma of the paper's direct method (Eq. 3) beside the paper's band, each with the ratio."""
    sc = results["scenarios"].get("ideal")
    m = (sc or {}).get("estimators", {}).get("direct")
    if not m or m.get("failed"):
        return []
    parts = []
    for key, name, digits in (("tau_ext_error_nm", "τ_ext", 3), ("force_error_n", "|F|", 2), ("angle_error_deg", "α", 2),
                              ("d_c_error_m", "d_c", 4)):
        metric = m.get(key)
        if isinstance(metric, list):
            metric = max((x for x in metric if x.get("paper_score") is not None), key=lambda x: x["paper_score"], default=None)
        if not metric or metric.get("paper_score") is None:
            continue
        ref = paper_score(key)
        parts.append(f"{md(name)} {metric['paper_score']:.{digits}f} against the paper's {ref:.{digits}f} "
                     f"({metric['paper_score'] / ref:.2g}×)")
    if not parts:
        return []
    return ["The paper's bands are read as it gives them: mean and 1.96σ of the errors on ideal sensors, compared like "
            "for like as |mean| + 1.96σ on both sides. On the paper's own set-up (the `ideal` set: ideal q, q̇, q̈, τ_m "
            "and its model errors), the paper's direct method (Eq. 3) gives " + "; ".join(parts) + ".", ""]


def _plant_lines(sc: dict[str, Any]) -> list[str]:
    plant = sc.get("plant") or {}
    sources = plant.get("sources") or []
    if not sources:
        return []
    return [f"Plant ({md(sc['sensors'])}): " + "; ".join(md(s) for s in sources) + "."]


def _body_contact_table(results: dict[str, Any], name: str) -> list[str]:
    """ISO/TS 15066 per body region and contact kind: the force against the region's limit, and whether each
    estimator detected the contact before the force reached it."""
    sc = results["scenarios"][name]
    labels = [k for k in labels_of(results, sc["estimators"]) if sc["estimators"][k].get("body_contacts")]
    if not labels:
        return []
    first = sc["estimators"][labels[0]]["body_contacts"]
    head = ("| region · contact | contacts | limit [N] | peak force median / p95 [N] | contact [ms] | reached the limit | "
            "time to the limit median [ms] | " + " | ".join(f"{md(k)}: detected before the limit" for k in labels) + " |")
    lines = [head, "|---" * (7 + len(labels)) + "|"]
    for key, row in first.items():
        limit = "—" if row["limit_n"] is None else f"{row['limit_n']:.0f}"
        cells = [fmt_rate(sc["estimators"][k]["body_contacts"][key]["detected_before_limit"]) for k in labels]
        lines.append(f"| {md(key)} | {row['contacts']} | {limit} | {fmt_spread(row['peak_force_n'], 1.0, 0)} | "
                     f"{fmt_spread(row['contact_ms'], 1.0, 0)} | {fmt_rate(row['limit_reached'])} | "
                     f"{'—' if not row['limit_ms']['n'] else format(row['limit_ms']['median'], '.0f')} | " + " | ".join(cells) + " |")
    return lines


def _detectability_table(results: dict[str, Any], name: str) -> list[str]:
    """Per link and estimator: the force detected with 95 % probability at the thresholds for 1 false alarm/h."""
    sc = results["scenarios"][name]
    labels = [k for k in labels_of(results, sc["estimators"]) if sc["estimators"][k].get("detectability")
              and not sc["estimators"][k].get("structure_match")]
    if not labels:
        return []
    links = sorted({k for lab in labels for k in sc["estimators"][lab]["detectability"] if k != "all"}, key=int)
    head = "| estimator | " + " | ".join(f"link {k}" for k in links) + " | all links |"
    lines = [head, "|---" * (len(links) + 2) + "|"]
    for label in labels:
        d = sc["estimators"][label]["detectability"]
        cells = [_force95(d.get(k)) for k in links + ["all"]]
        lines.append(f"| {md(label)} | " + " | ".join(cells) + " |")
    return lines


def _force95(x: dict[str, Any] | None) -> str:
    if not x or not x.get("n"):
        return "—"
    if x["force_n"] is None:
        return f"never ({x['never_detected']}/{x['n']} runs undetectable)"
    lo, hi = x["ci95"]
    hi_text = "∞" if hi is None else f"{hi:.0f}"
    return f"{x['force_n']:.0f} N [{lo:.0f}, {hi_text}] (n {x['n']})"


def _anchor_lines(results: dict[str, Any]) -> list[str]:
    anchors = results.get("anchors") or {}
    out: list[str] = []
    for robot, a in anchors.items():
        n = len(a["ratio"])
        head = "| | " + " | ".join(f"joint {j + 1}" for j in range(n)) + " |"
        rows = [head, "|---" * (n + 1) + "|",
                "| real [N·m] | " + " | ".join(f"{x:.2f}" for x in a["real"]["floor_p95_nm"]) + " |",
                "| simulated [N·m] | " + " | ".join(f"{x:.2f}" for x in a["simulated"]["floor_p95_nm"]) + " |",
                "| simulated ÷ real | " + " | ".join(f"{x:.2f}" for x in a["ratio"]) + " |"]
        if a["real"].get("friction_fitted_floor_p95_nm") and a["simulated"].get("friction_fitted_floor_p95_nm"):
            rows += ["| real, friction fitted [N·m] | " + " | ".join(f"{x:.2f}" for x in a["real"]["friction_fitted_floor_p95_nm"]) + " |",
                     "| simulated, friction fitted [N·m] | "
                     + " | ".join(f"{x:.2f}" for x in a["simulated"]["friction_fitted_floor_p95_nm"]) + " |"]
        band = a["ratio_band"]
        verdict = "within" if a["within_band"] else "NOT within"
        out += [f"### {md(robot)}: the simulated plant against the real robot", "",
                f"{md(a['what'])}; real: {md(a['source'])}. The simulated floor is {verdict} {band[0]:g}-{band[1]:g}× "
                "of the real one on every joint.", ""] + rows + [""]
    return out


def _k_of_n(r: dict[str, Any] | None) -> str:
    return "—" if not r or not r.get("n") else f"{r['k']}/{r['n']}"


def _error_bar_table(results: dict[str, Any], name: str) -> list[str]:
    sc = results["scenarios"][name]
    if not sc.get("planar", True):
        return []
    lines = ["| estimator | \\|F\\| within ±1.96σ | α within ±1.96σ | d_c within ±1.96σ | median σ: \\|F\\| [N], α [°], d_c [m] |",
             "|---|---|---|---|---|"]
    for label in labels_of(results, sc["estimators"]):
        bars = sc["estimators"][label].get("error_bars")
        if not bars:
            continue
        mark = " ‡" if sc["estimators"][label].get("structure_match") else ""
        if bars.get("applicable") is False:  # every bar at rounding level: no coverage to measure
            na = f"n/a: σ at rounding level ({bars['rounding_level']} contacts)"
            lines.append(f"| {md(label)}{mark} | {na} | n/a | n/a | — |")
            continue
        sigma = ", ".join("—" if bars[k]["median_std"] is None else f"{bars[k]['median_std']:.{d}f}"
                          for k, d in (("magnitude", 2), ("angle", 2), ("d_c", 4)))
        apart = f" ({bars['rounding_level']} at rounding level, not counted)" if bars.get("rounding_level") else ""
        lines.append(f"| {md(label)}{mark} | {fmt_rate(bars['magnitude'])}{apart} | {fmt_rate(bars['angle'])} | "
                     f"{fmt_rate(bars['d_c'])} | {sigma} |")
    return lines if len(lines) > 2 else []


def _detectable_cell(m: dict[str, Any]) -> str:
    """Detections among contacts above threshold + free-motion floor, between the two, and the count below."""
    sure, marginal = m.get("detection_guaranteed"), m.get("detection_marginal")
    weak = m.get("undetectable_contacts", 0)
    if sure is None or marginal is None:
        return f"{fmt_rate(m.get('detection_detectable'))} · {weak} too weak"
    marginal_text = f"{marginal['k']}/{marginal['n']}" if marginal["n"] else "none"
    return f"{sure['k']}/{sure['n']} · {marginal_text} · {weak}"


def _two_contact_table(results: dict[str, Any], name: str) -> list[str]:
    """Two contacts per run (overlapping in time): what each estimator reported, and each contact's errors."""
    sc = results["scenarios"][name]
    labels = [k for k in labels_of(results, sc["estimators"]) if sc["estimators"][k].get("two_contact")]
    if not labels:
        return []
    lines = ["| estimator | contacts reported (runs) | both reported | both isolated | both isolated (both isolable) | more than one or a status | "
             "confident wrong point | one contact claimed | distal: \\|F\\| error median / p95 [%] (determined) | "
             "distal: point error median [cm] (claimed) | proximal: \\|F\\| error median / p95 [%] (determined) | "
             "proximal: point error median [cm] (claimed) |", "|---" * 12 + "|"]
    for label in labels:
        tc = sc["estimators"][label]["two_contact"]
        counts = ", ".join(f"{k}: {v}" for k, v in tc["counts"].items())
        cells = []
        for role in ("distal", "proximal"):
            x = tc[role]
            cells.append(f"{fmt_spread(x['force_error_abs_pct'], 1.0, 1)} ({_k_of_n(x['force_determined'])})")
            point = "—" if not x["point_error_m"]["n"] else f"{100 * x['point_error_m']['median']:.2f}"
            cells.append(f"{point} ({_k_of_n(x['identified'])})")
        lines.append(f"| {md(label)} | {md(counts)} | {fmt_rate(tc['both_reported'])} | {fmt_rate(tc['both_isolated'])} | "
                     f"{fmt_rate(tc.get('both_isolated_isolable'))} | "
                     f"{fmt_rate(tc['more_than_one'])} | {_k_of_n(tc['confident_wrong'])} | {_k_of_n(tc['confident_single'])} | "
                     + " | ".join(cells) + " |")
    first = sc["estimators"][labels[0]]["two_contact"]
    where = "; ".join(f"{role}: links {', '.join(f'{k} ({v})' for k, v in first[role]['links'].items())}, beyond the "
                      f"force/torque sensor in {_k_of_n(first[role]['beyond_sensor'])}" for role in ("distal", "proximal"))
    return [f"Contacts drawn: {md(where)}.", ""] + lines


def _determinable_cell(row: dict[str, Any]) -> str:
    if "determinable" not in row:
        return "–"
    return f"{row['determinable']} · {row['claimed_determinable']} · {row['right_link_determinable']}"


def _determinability_table(results: dict[str, Any], name: str) -> list[str]:
    """n-DoF: claims against whether the window determines the contact (the bench's view, from the truth)."""
    sc = results["scenarios"][name]
    if sc.get("planar", True):
        return []
    lines = ["| estimator | determinable / all impacts | points claimed / determinable | right link / determinable | "
             "claim error where determinable, median / p95 [cm] | claims where not determinable | their error median / "
             "p95 [cm] | points claimed / all impacts | the stage's view agrees |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label in labels_of(results, sc["estimators"]):
        m = sc["estimators"][label]
        if m.get("structure_match") or m.get("failed") or "determinable" not in m:
            continue
        lines.append(f"| {md(label)} | {fmt_rate(m['determinable'])} | {fmt_rate(m['claimed_determinable'])} | "
                     f"{fmt_rate(m['right_link_determinable'])} | {fmt_spread(m['claim_error_determinable_m'], 100.0, 2)} | "
                     f"{m['claims_non_determinable']} | {fmt_spread(m['claim_error_non_determinable_m'], 100.0, 2)} | "
                     f"{fmt_rate(m['claimed_all'])} | {fmt_rate(m['stage_agrees'])} |")
    return lines if len(lines) > 2 else []


def _per_link_table(results: dict[str, Any], name: str) -> list[str]:
    sc = results["scenarios"][name]
    if sc.get("planar", True):
        return []
    lines = ["| estimator | link | impacts | detected / impacts | isolated / detected | isolated / isolable | "
             "points claimed / impacts | determinable · claimed · right link | point error median / p95 [cm] | "
             "\\|F\\| error median [%] | statuses |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label in labels_of(results, sc["estimators"]):
        m = sc["estimators"][label]
        if m.get("structure_match"):
            continue
        for link, row in (m.get("per_link") or {}).items():
            statuses = ", ".join(f"{k} {v}" for k, v in row["statuses"].items())
            force = row["force_error_abs_pct"]
            force_text = "—" if not force["n"] else f"{force['median']:.1f}"
            lines.append(f"| {md(label)} | {link} | {row['impacts']} | {fmt_rate(row['detection'], short=True)} | "
                         f"{fmt_rate(row.get('isolation'), short=True)} | {fmt_rate(row['isolation_observable'], short=True)} | "
                         f"{fmt_rate(row['claimed'], short=True)} | {_determinable_cell(row)} | "
                         f"{fmt_spread(row['point_error_m'], 100.0, 2)} | "
                         f"{force_text} | {md(statuses)} |")
    return lines if len(lines) > 2 else []


def _calibration_table(results: dict[str, Any]) -> list[str]:
    rows = []
    for name in set_names(results):
        sc = results["scenarios"][name]
        cal = sc.get("calibration")
        floors = sc.get("free_motion_floor_nm", {})
        if not cal:
            continue
        if "error" in cal:
            rows.append(f"| {md(name)} | calibration refused: {md(cal['error'])} | | | | |")
            continue
        if "fit" not in cal:  # only the friction was identified (the friction variant)
            continue
        fit = cal["fit"]
        nominal = floors.get("nominal", {}).get("median")
        calibrated = floors.get("calibrated", {}).get("median")
        if nominal is None or calibrated is None:
            continue
        ratio = float(np.sqrt(np.mean(np.square(nominal))) / max(np.sqrt(np.mean(np.square(calibrated))), 1e-300))
        drop = "≥ 1000×" if ratio >= 1000 else f"{ratio:.1f}×"
        kept = [k for k in fit.get("kept_nominal", []) if not k.startswith("bias")]
        rows.append(f"| {md(name)} | {fit['condition_number']:.3g} | {fit['fit_rms_nm']:.3g} | "
                    f"{', '.join(f'{x:.3f}' for x in nominal)} | {', '.join(f'{x:.3f}' for x in calibrated)} | {drop} | "
                    f"{md(_floor_cause(sc, kept, fit.get('parameters', {})))} |")
    if not rows:
        return []
    return ["| set | condition number | fit residual [N·m] | free-motion floor, nominal [N·m] | "
            "free-motion floor, calibrated [N·m] | drop | what sets the calibrated floor |",
            "|---|---|---|---|---|---|---|"] + rows


def _floor_cause(sc: dict[str, Any], kept: list[str], fitted: dict[str, float] | None = None) -> str:
    """Why a calibrated model's free-motion floor is not zero (from the plant's declared structure and what
    the calibration fitted)."""
    causes = []
    friction = sc.get("plant_friction") or {}
    sensors = sc.get("plant_sensors") or {}
    fitted = fitted or {}
    load_fitted = any(k.startswith("fl") and k not in kept for k in fitted)
    outside = []
    if friction.get("stribeck") and any(friction["stribeck"]):
        outside.append("Stribeck friction")
    if friction.get("load") and any(friction["load"]):
        if load_fitted:
            causes.append("load-dependent friction (fitted against the measured torque, not the true one)")
        else:
            outside.append("load-dependent friction")
    if sensors.get("current_bandwidth_hz") or sensors.get("delay_ticks"):
        causes.append("the current path's filter and delay (undone for the fit and by the -rts smoothers, "
                      "not by the causal estimators)")
    if sensors.get("offset_drift"):
        causes.append("a drifting current offset")
    if sensors.get("torque_offset"):
        causes.append("torque-sensor offsets that change per run")
    if sensors.get("velocity_noise") or sensors.get("current_noise") or sensors.get("torque_noise"):
        causes.append("sensor noise")
    if kept:
        causes.append(f"parameters one run does not determine, kept nominal ({', '.join(kept[:4])}{', ...' if len(kept) > 4 else ''})")
    if not causes and not outside:
        return "nothing: the plant has the model's structure (‡), the floor measures the simulator"
    if outside:
        causes.insert(0, " and ".join(outside) + " (outside the model class)")
    return "; ".join(causes)


def _failures(results: dict[str, Any]) -> list[str]:
    out = []
    for name in set_names(results):
        for label, m in results["scenarios"][name]["estimators"].items():
            if m.get("failed"):
                out.append(f"- `{md(name)}` / {md(label)}: failed — {md(m['failed'])}")
    if results.get("failed_tasks"):
        out.append(f"- {results['failed_tasks']} run(s) failed twice (worker lost) and are missing from the counts.")
    out += [f"- warning: {md(w)}" for w in plugin_warnings(results)]
    return out


def plugin_warnings(results: dict[str, Any]) -> list[str]:
    """One line per plugin estimator that declares no residual dynamics (its delay is taken as zero)."""
    seen = []
    for label, info in results.get("estimators", {}).items():
        if info.get("plugin") and not info.get("declares_residual_dynamics", True) and info.get("variant_of", label) not in seen:
            seen.append(info.get("variant_of", label))
    return [f"estimator {label!r} declares no residual dynamics (residual_matrices or residual_system): its delay is "
            "taken as zero, so its estimates are compared with the truth of the wrong instant if its residual lags "
            "(see the plugin guide in the README)" for label in seen]


def _timing_line(results: dict[str, Any]) -> str:
    t = results["timing"]
    phases = ", ".join(f"{k} {v:.1f} s" for k, v in t.get("phases_s", {}).items() if k != "report")
    return (f"run on {md(t.get('executor', {}).get('kind', str(t['workers']) + ' workers'))} (wall time by phase: {phases}; "
            "results.json has the total)")


def sections(results: dict[str, Any], figure_paths: dict[str, tuple[str, str]]) -> str:
    """The report as Markdown."""
    mode = "quick" if results["quick"] else "full"
    out = [
        "# impactid benchmark report", "",
        f"impactid {md(results['impactid_version'])}, seed {results['seed']}, {mode} run, {_timing_line(results)}. "
        "Every estimator saw the same simulated logs; the identification stage is shared. Errors are estimate − "
        "truth: mean ± band95 (1.96σ, the paper's 95 % band of the errors) and, in brackets, the 95 % bootstrap "
        "interval of the mean. Rates are k/n with the exact 95 % interval. ‡ marks a model with exactly the plant's "
        "structure (calibrated on a plant whose every effect is in the model class): those rows measure the "
        "simulator, not the method, and are not headlined.", "",
        "## Table 3, generated", "",
    ]
    out += _paper_setup_lines(results)
    out += table3.render(results).strip().splitlines() + [""]
    failures = _failures(results)
    if failures:
        out += ["## Failures", ""] + failures + [""]
    for name in set_names(results):
        sc = results["scenarios"][name]
        runs = sc["runs"]
        out += [
            f"## Scenario set `{md(name)}` ({md(sc['robot'])})", "",
            f"{md(sc['description'])}. {runs['impact']} impact runs"
            + (f" ({runs['without_contact']} more in which the link turned away before it pressed, left out)"
               if runs.get("without_contact") else "") + f"; {runs['free']} collision-free runs "
            f"({60 * sc['free_motion_hours']:.1f} min of motion, so zero false alarms bound the rate below "
            f"{3.0 / max(sc['free_motion_hours'], 1e-9):.3g}/h at 95 %); {runs['calibration']} calibration runs (thresholds).", "",
        ]
        out += _plant_lines(sc) + [""] if sc.get("plant") else []
        out += [RESTRICTIONS_PLANAR if sc.get("planar", True) else RESTRICTIONS_SPATIAL, ""]
        headline = _summary_table(results, name)
        if headline:
            out += ["Every rate is over all impacts (detection, identification, points claimed) or over all detected "
                    "contacts (isolation); the subsets are extra columns beside them.", ""] + headline + [""]
        if not sc.get("planar", True):
            out += ["*Guaranteed*: contacts whose torque exceeds threshold + free-motion floor (the largest calibration-run "
                    "residual) on some joint, which the model's error cannot hide (robust fault detection's minimum "
                    "detectable fault); *marginal*: above the threshold only, where the model's error at that moment "
                    "decides; *too weak*: below the threshold on every joint (a push through the axes upstream, or a "
                    "weak one). *Isolable*: detected contacts whose torque on the contact link's own joint exceeds its "
                    "threshold.", ""]
        determinable = _determinability_table(results, name)
        if determinable:
            out += ["*Determinable*: the window's data determine the contact's point and force on its link, judged from the "
                    "truth (the conditioning of the window's stacked constraints at the true contact, and no other point "
                    "that explains the true torques about as well); claims are counted among the determinable contacts "
                    "and apart among the others; *the stage's view agrees*: its own judgement at its estimate equals the "
                    "bench's.", ""] + determinable + [""]
        two = _two_contact_table(results, name)
        if two:
            out += ["Two contacts in every impact run, on different links and overlapping in time. *Both reported*: the "
                    "event says two contacts (or more than one); *both isolated*: two contacts on the two true links; "
                    "*more than one or a status*: anything but one identified contact; a *confident wrong point*: a "
                    "point claimed farther than 3 cm from the true contact on its link (or on a link no contact "
                    "touched). A contact's force is *determined* where it is identified or measured beyond a "
                    "force/torque sensor.", ""] + two + [""]
        checks = _summary_table(results, name, checks=True)
        if checks:
            out += ["Simulator checks (‡: the estimators' model has exactly the plant's structure, so these rows measure "
                    "the simulator, not the method; never headlined):", ""] + checks + [""]
        body = _body_contact_table(results, name)
        if body:
            out += ["ISO/TS 15066 Annex A: each body region's permissible force (transient: twice the quasi-static) "
                    "against the peak force that emerged, and the share of the contacts that reach the limit which "
                    "each estimator detected before the force did:", ""] + body + [""]
        detect95 = _detectability_table(results, name)
        if detect95:
            out += ["Detectability: the force detected with 95 % probability on each link (and its bootstrap 95 % "
                    "interval), at the thresholds for one false alarm per hour (tuned on the calibration runs, "
                    "extrapolated from the tail of their excursions); from each run's smallest detected force (its "
                    "contact scaled through the estimator's residual dynamics):", ""] + detect95 + [""]
        paper = _paper_table(results, name)
        if paper:
            out += ["Like for like with the paper (|mean| + 1.96σ, ours [95 % bootstrap interval] and the ratio to the "
                    "paper's ideal-sensor figure):", ""] + paper + [""]
        bars = _error_bar_table(results, name)
        if bars:
            out += ["Error bars: each identified contact carries a standard uncertainty σ (the free-motion residual "
                    "level, plus a causal residual's lag times its slope, propagated through the identification); "
                    "the share whose truth lies within ±1.96σ (95 % if the bars were right and the errors normal), "
                    "and the median σ; a σ at rounding level (below 1e-6 of |F|: ideal data with a model of the "
                    "plant's own structure) is no error bar and is not counted:", ""] + bars + [""]
        per_link = _per_link_table(results, name)
        if per_link:
            out += ["Per link (points are claimed only where the line of action or the particle filter determines "
                    "them; the other contacts carry a status and its reason):", ""] + per_link + [""]
        for key in (f"snapshot_{name}", f"residuals_{name}", f"errors_{name}", f"delay_{name}", f"links_{name}",
                    f"detectability_{name}"):
            if key in figure_paths:
                path, caption = figure_paths[key]
                out += [f"![{md(caption)}]({path})", "", f"*{md(caption)}*", ""]
    anchors = _anchor_lines(results)
    if anchors:
        out += ["## The simulated robot against the real one", ""] + anchors
        for key in [k for k in figure_paths if k.startswith("anchor_")]:
            path, caption = figure_paths[key]
            out += [f"![{md(caption)}]({path})", "", f"*{md(caption)}*", ""]
    calib = _calibration_table(results)
    if calib:
        out += ["## Self-calibrated model", "",
                "Each set's model is identified from one 10 s collision-free excitation run of its plant and sensors "
                "(impactid calibrate --fit auto: windowed momentum increments, no q̈, base parameters, friction, a "
                "per-run torque offset). The free-motion floor is the RMS torque error per joint over 0.2 s windows on "
                "the collision-free runs (white noise averages out; model error and unmodelled friction do not). The "
                "last column says what keeps the calibrated floor above zero.", ""] + calib + [""]
    if "frequency" in figure_paths:
        path, caption = figure_paths["frequency"]
        out += ["## Residual dynamics", "", f"![{md(caption)}]({path})", "", f"*{md(caption)}*", ""]
    return "\n".join(out) + "\n"


def html_page(markdown_text: str, folder: Path) -> str:
    """The self-contained HTML report: the Markdown rendered by Python-Markdown, figures embedded."""
    import markdown

    body = markdown.markdown(markdown_text, extensions=["tables"], output_format="html")

    def embed(match: re.Match[str]) -> str:
        src = match.group(1)
        path = (folder / src).resolve()
        if not path.is_relative_to(folder.resolve()) or not path.is_file():
            raise ResultsError(f"the report refers to a missing figure {src!r}")
        return f'src="data:image/png;base64,{base64.b64encode(path.read_bytes()).decode()}"'

    body = re.sub(r'src="(figures/[^"]+\.png)"', embed, body)
    body = _fit_table3(body)
    style = (
        "body{font-family:system-ui,sans-serif;max-width:1320px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:12.5px;margin:1em 0;display:block;overflow-x:auto}"
        "td,th{border:1px solid #ccc;padding:3px 6px;vertical-align:top;white-space:nowrap}th{background:#f3f3f3}"
        "table.t3{display:table;width:100%;font-size:12px}"
        "table.t3 td,table.t3 th{white-space:normal;overflow-wrap:break-word}"
        "img{max-width:100%}em{font-size:13px;color:#555}code{background:#f3f3f3;padding:0 3px}"
    )
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>impactid benchmark report</title>"
            f"<style>{style}</style></head><body>\n{body}\n</body></html>\n")


def _fit_table3(body: str) -> str:
    """The tables of the Table 3 section fit the page (full width, cells wrap): at 1,280 px they read without
    scrolling sideways; the other tables keep one line per cell and scroll."""
    start = body.find(">Table 3, generated</h2>")
    if start < 0:
        return body
    end = body.find("<h2", start)
    end = len(body) if end < 0 else end
    return body[:start] + body[start:end].replace("<table>", '<table class="t3">') + body[end:]


def figure_jobs(results: dict[str, Any]) -> list[tuple[str, str, str, str, tuple[Any, ...]]]:
    """Every figure of the report as (key, relative path, caption, figures function, arguments): plain
    data, so that a pool of workers can draw them side by side."""
    from impactid.report import figures

    ids = {label: info.get("id", label) for label, info in results.get("estimators", {}).items()}
    styles = figures.styles(results["order"]["estimators"], ids)
    jobs: list[tuple[str, str, str, str, tuple[Any, ...]]] = []
    for name in set_names(results):
        try:
            check_name(name, "set name")
        except OutputError as exc:
            raise ResultsError(f"results.json: {exc}") from None
        sc = results["scenarios"][name]
        planar = sc.get("planar", True)
        example = results["examples"].get(name)
        keep = [k for k in labels_of(results, sc["estimators"]) if not sc["estimators"][k].get("failed")]
        records = {k: sc["records"][k] for k in keep if k in sc["records"]}
        if example is not None:
            example = {**example, "estimators": {k: example["estimators"][k] for k in keep if k in example["estimators"]}}
            title = f"{name}: impact on link {example['impact']['link']}"
            if planar:
                jobs.append((f"snapshot_{name}", f"figures/snapshot_{name}.png",
                             "The arm at the impact's peak with the true force (black) and each estimate, as the paper's Fig. 3.",
                             "arm_snapshot", (example, title, styles)))
            else:
                jobs.append((f"snapshot_{name}", f"figures/snapshot_{name}.png",
                             "The arm at the impact's peak (3-D): the true point and force (black) and each estimate.",
                             "arm_snapshot_3d", (example, title, styles)))
            jobs.append((f"residuals_{name}", f"figures/residuals_{name}.png",
                         "Residual of each estimator (one row each) against the true external torque (black), with its "
                         "thresholds (dotted); the impact is shaded.",
                         "residual_traces", (example, f"{name}: residuals of the first impact run", styles)))
        if sc["impacts"] and records:
            metrics = {k: sc["estimators"][k] for k in keep}
            bands = {k: paper_score(k) for k in ("force_error_n", "angle_error_deg", "d_c_error_m", "tau_ext_error_nm")} \
                if planar else {}
            jobs.append((f"errors_{name}", f"figures/errors_{name}.png",
                         "Identification errors per estimator (sorted), each with its 95 % interval; the paper's band "
                         "where it gives one.", "error_dots", (metrics, f"{name}: errors", styles, planar, bands)))
            jobs.append((f"delay_{name}", f"figures/delay_{name}.png",
                         "Detection delay over all impacts (each curve tops out at the share detected; misses counted).",
                         "delay_ecdf", (records, f"{name}: detection delay", styles)))
            detect = {k: {link: v["force_n"] for link, v in sc["estimators"][k]["detectability"].items() if link != "all"}
                      for k in keep if sc["estimators"][k].get("detectability") and not sc["estimators"][k].get("structure_match")}
            if detect and sc.get("links_home"):
                jobs.append((f"detectability_{name}", f"figures/detectability_{name}.png",
                             "The force detected with 95 % probability on each link, at the thresholds for one false "
                             "alarm per hour (the robot at its home pose).", "detectability_map",
                             ({"links_home": sc["links_home"], "planar": planar, "estimators": detect},
                              f"{name}: force detected with 95 % probability", styles)))
            if not planar:
                jobs.append((f"links_{name}", f"figures/links_{name}.png",
                             "Isolation rate (observable contacts) and point error per link.",
                             "error_vs_link", ({k: sc["estimators"][k] for k in keep}, f"{name}: per link", styles)))
    for robot, anchor in (results.get("anchors") or {}).items():
        jobs.append((f"anchor_{robot}", f"figures/anchor_{robot}.png",
                     f"{robot}: the nominal model's momentum residual on the real robot and on the simulated plant.",
                     "anchor_traces", (anchor, f"{robot}: real and simulated residual floor")))
    if results.get("frequency_response"):
        responses = {k: results["frequency_response"][k] for k in labels_of(results, results["frequency_response"])}
        jobs.append(("frequency", "figures/frequency_response.png",
                     "Frequency responses τ_ext → τ̂ of the linear estimators (joint 1).",
                     "frequency_responses", (responses, styles)))
    return jobs


def draw_figure(job: tuple[str, str, str, str, tuple[Any, ...]], root: str) -> str:
    """Draw one job of :func:`figure_jobs` under the folder ``root``; returns its key (picklable)."""
    from impactid.report import figures

    key, rel, _, function, args = job
    data, *rest = args
    getattr(figures, function)(data, Path(root) / rel, *rest)
    return key


def _draw_one(item: tuple[tuple[str, str, str, str, tuple[Any, ...]], str]) -> str:
    return draw_figure(*item)


def _draw_figures(results: dict[str, Any], folder: OutputFolder | Path, executor: Any = None) -> dict[str, tuple[str, str]]:
    root = str(folder.staging if isinstance(folder, OutputFolder) else Path(folder))
    jobs = figure_jobs(results)
    items = [(job, root) for job in jobs]
    if executor is not None and len(jobs) > 1:
        executor.map(_draw_one, items, "figures")
    else:
        for item in items:
            _draw_one(item)
    return {key: (rel, caption) for key, rel, caption, _, _ in jobs}


def render_into(results: dict[str, Any], folder: OutputFolder, executor: Any = None) -> None:
    """Stage table3.md, report.md, report.html and the figures of ``results`` into ``folder`` (the figures
    drawn by ``executor``'s workers when given)."""
    try:
        paths = _draw_figures(results, folder, executor)
        text = sections(results, paths)
        folder.write_text("table3.md", table3.render(results))
        folder.write_text("report.md", text)
        assert folder.staging is not None
        folder.write_text("report.html", html_page(text, folder.staging))
    except (KeyError, TypeError, IndexError, AttributeError, ZeroDivisionError) as exc:
        raise ResultsError(f"results.json is not a complete impactid results file ({type(exc).__name__}: {exc})") from None


def write_outputs(results: dict[str, Any], folder: OutputFolder, executor: Any = None) -> None:
    """Stage results.json, table3.md, report.md, report.html and figures/ (rendered from the stored text,
    exactly as ``impactid report`` will)."""
    text = dumps(results)
    render_into(json.loads(text), folder, executor)
    folder.write_text("results.json", text)


def load_results(folder: Path) -> dict[str, Any]:
    """The stored results of a benchmark folder."""
    from impactid.io.inputfiles import read_json

    path = Path(folder) / "results.json"
    if not path.is_file():
        raise ResultsError(f"{folder}: no results.json (run impactid bench first)")
    data = read_json(path, "results file", 500_000_000, ResultsError)
    if not isinstance(data, dict):
        raise ResultsError(f"{path}: not an impactid results file")
    for key in ("scenarios", "estimators", "examples", "timing", "quick", "seed", "order"):
        if key not in data:
            raise ResultsError(f"{path}: missing {key!r}; not an impactid results file")
    return data


def render(folder: Path) -> None:
    """Re-render table3.md, report.md, report.html and the figures of ``folder`` from its results.json
    (locked first; results.json itself is read, never rewritten)."""
    from impactid.io.outputs import owned_files

    folder = Path(folder)
    if folder.is_dir() and owned_files(folder) is None:
        raise ResultsError(f"{folder}: has no impactid manifest (not a folder impactid bench wrote); run impactid "
                           "bench --out into a new folder")
    if not (folder / "results.json").is_file():
        raise ResultsError(f"{folder}: no results.json (run impactid bench first)")
    with OutputFolder(folder, "bench", writes=("table3.md", "report.md", "report.html"), keep=("results.json",)) as out:
        results = load_results(folder)
        render_into(results, out)
        out.commit()


__all__ = ["ResultsError", "load_results", "render", "render_into", "sections", "write_outputs"]
