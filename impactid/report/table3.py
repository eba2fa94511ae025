"""The paper's Table 3, generated: its rows and marks, then one measured figure per cell.

The paper's marks (its own claims about each system) and this benchmark's measurements are separate
rows, so neither is mistaken for the other.  Measured rows come from the primary scenario set (the
``realistic`` one when it runs, else the first) and the nominal model; every cell fits on one line, and
the per-set tables of the report hold the full numbers.  A system that is not implemented says so;
one whose estimator this benchmark did not run says "not run".
"""

from __future__ import annotations

from typing import Any

SIGNAL_NAMES = {"tau_m": "τ_m", "q": "Q", "qd": "Q̇", "qdd": "Q̈", "base_wrench": "F_base, T_base"}
SIGNAL_ORDER = ("tau_m", "q", "qd", "qdd", "base_wrench")

ISKANDAR_NOTE = "not implemented: needs joint-torque sensors and motor currents together; two contacts are flagged 'ambiguous'"
LITERATURE = (
    ("This paper", "direct", None),
    ("[8] De Luca 2006", "momentum", None),
    ("[17] Buondonno 2016", "base-wrench", None),
    ("[13] Iskandar 2021", None, ISKANDAR_NOTE),
    ("[15] Zurlo 2023", "energy", None),
    ("Kalman variant", "kalman", None),
)
"""(column, estimator label, note) of the paper's systems and the Kalman variant."""

PAPER_MARKS = {
    "This paper": ("x", "x", "x"),
    "[8] De Luca 2006": ("x", "x", "x"),
    "[17] Buondonno 2016": ("x", "x", "x"),
    "[13] Iskandar 2021": ("Multi-contact", "x", "x"),
    "[15] Zurlo 2023": ("x", "x", "x"),
    "Kalman variant": ("", "", ""),
}
"""What the paper's Table 3 marks for each system (Detection, Isolation, Identification)."""

STAGE = {
    "joint_torque": "Eq. 9 / Eq. 4 (planar); line of action, CPF (3-D)",
    "joint_torque_and_force": "point from the base force",
    "scalar": "detection only",
    "joint_torque_and_energy": "CPF",
    "multi_contact": "one contact beyond the F/T sensor, one before it",
}


def needed_measurements(needs: list[str], uses: list[str]) -> str:
    """Table 3's "Needed measurements" text from an estimator's declarations."""
    parts = [SIGNAL_NAMES[s] for s in SIGNAL_ORDER if s in needs]
    extra = [SIGNAL_NAMES[s] for s in SIGNAL_ORDER if s in uses and s not in needs]
    text = ", ".join(parts)
    if extra:
        text += f" ({', '.join(extra)} if measured)"
    return text


def primary_set(results: dict[str, Any]) -> str | None:
    """The set Table 3's measured rows come from: ``realistic`` if it ran, else the first."""
    names = [n for n in results["order"]["sets"] if n in results["scenarios"]]
    if not names:
        return None
    return "realistic" if "realistic" in names else names[0]


def columns(results: dict[str, Any]) -> list[tuple[str, str | None, str | None]]:
    """(column title, estimator label or None, note) for every column of the table."""
    labels = [label for label in results["order"]["estimators"] if label in results["estimators"]]
    cols = []
    used = set()
    for title, label, note in LITERATURE:
        if label is not None and label not in labels:
            cols.append((title, None, "not run"))
            continue
        cols.append((title, label, note))
        if label:
            used.add(label)
    for label in labels:
        if label not in used and results["estimators"][label].get("model", "nominal") == "nominal":
            cols.append((label, label, None))
    return cols


def _short_method(info: dict[str, Any]) -> str:
    method = info["method"].split(" (")[0]
    return f"{method}; {STAGE[info['output']]}"


def _rate(m: dict[str, Any] | None) -> str:
    if not m or not m.get("n"):
        return "—"
    return f"{m['k']}/{m['n']} ({100 * m['ci95_low']:.0f}–{100 * m['ci95_high']:.0f} %)"


def _score(metric: Any, digits: int, reference: float | None) -> str:
    if isinstance(metric, list):
        metric = max((m for m in metric if m.get("paper_score") is not None), key=lambda m: m["paper_score"], default=None)
    if not metric or metric.get("paper_score") is None:
        return "—"
    score = metric["paper_score"]
    return f"{score:.{digits}f}" + ("" if reference is None else f" ({score / reference:.2g}× paper)")


def render(results: dict[str, Any]) -> str:
    """Table 3 as Markdown (see the module docstring)."""
    from impactid.comparison.paper import PAPER_BANDS

    cols = columns(results)
    primary = primary_set(results)
    sc = results["scenarios"].get(primary, {}) if primary else {}
    metrics = sc.get("estimators", {})
    planar = sc.get("planar", True)
    header = "| | " + " | ".join(c[0] for c in cols) + " |"
    rule = "|---|" + "---|" * len(cols)
    rows: list[list[str]] = []

    def row(name: str, cell: Any) -> None:
        cells = []
        for title, label, note in cols:
            if label is None:
                cells.append((note or "not run") if name == "Method" or note == "not run" else "not implemented")
            else:
                m = metrics.get(label)
                if m is not None and m.get("failed") and not name.endswith("(paper)") and name not in ("Method", "Needed measurements"):
                    cells.append("failed")
                else:
                    cells.append(cell(title, label, m))
        rows.append([name] + cells)

    for i, what in enumerate(("Detection", "Isolation", "Identification")):
        row(f"{what} (paper)", lambda title, label, m, i=i: PAPER_MARKS.get(title, ("", "", ""))[i] or "—")
    row("Method", lambda title, label, m: _short_method(results["estimators"][label]))
    row("Needed measurements", lambda title, label, m: needed_measurements(
        results["estimators"][label]["needs"], results["estimators"][label]["uses"]))
    where = f"`{primary}`" if primary else "—"
    row(f"Detection, measured on {where}", lambda t, l, m: "—" if m is None else _rate(m.get("detection")))
    scalar = {label for label, info in results["estimators"].items() if info["output"] == "scalar"}
    row(f"Isolation, measured", lambda t, l, m: "no (scalar residual)" if l in scalar else (
        "—" if m is None else _rate(m.get("isolation") if planar else m.get("isolation_observable"))))
    row("Identification, measured", lambda t, l, m: "no" if l in scalar else (
        "—" if m is None else _rate(m.get("identification"))))
    row("False alarms, measured", lambda t, l, m: "—" if m is None or not m.get("false_alarms") else (
        f"{m['false_alarms']['k']} (≤ {m['false_alarms']['per_hour_ci95_high']:.3g}/h)"
        if m["false_alarms"].get("per_hour") is not None else "—"))
    row("Delay median [ms]", lambda t, l, m: "—" if m is None or not m.get("detection_delay_ms", {}).get("n") else
        f"{m['detection_delay_ms']['median']:.1f}")
    if planar:
        for key, name, digits in (("tau_ext_error_nm", "τ_ext [N·m]", 3), ("force_error_n", "\\|F\\| [N]", 2),
                                  ("angle_error_deg", "α [°]", 2), ("d_c_error_m", "d_c [m]", 4)):
            ref = abs(PAPER_BANDS[key]["mean"]) + PAPER_BANDS[key]["band95"]
            row(f"{name}, \\|mean\\| + 1.96σ", lambda t, l, m, key=key, digits=digits, ref=ref:
                "—" if m is None or l in scalar else _score(m.get(key), digits, ref))
    else:
        row("Point error median [cm]", lambda t, l, m: "—" if m is None or not (m.get("point_error_m") or {}).get("n")
            else f"{100 * m['point_error_m']['median']:.2f}")
        row("\\|F\\| error median [%]", lambda t, l, m: "—" if m is None or not (m.get("force_error_abs_pct") or {}).get("n")
            else f"{m['force_error_abs_pct']['median']:.1f}")
    timing = results.get("timing", {})
    robot = sc.get("robot", "planar3")
    speed = timing.get("speed", {}).get(robot, {})
    cost = timing.get("cost_us_per_sample", {}).get(primary or "", {})

    def cost_cell(title: str, label: str, m: Any) -> str:
        parts = []
        if label in cost:
            parts.append(f"{cost[label]:.2f} µs/sample")
        if label in speed:
            parts.append(f"{speed[label]['update_p50_us']:.1f} µs/update")
        return ", ".join(parts) or "—"

    row("Cost (this machine)", cost_cell)
    lines = [header, rule] + ["| " + " | ".join(r) + " |" for r in rows]
    notes = [
        "",
        f"The (paper) rows are the paper's own marks. The measured rows are this benchmark's, on scenario set "
        f"{where} with the nominal model (the per-set tables of the report have every set, the calibrated model, "
        "and the intervals of every error). Rates: k/n (exact 95 % interval); detection = impact runs detected after the "
        "impact began; isolation = detected runs with the right link" + ("" if planar else " among the observable contacts")
        + "; identification = impact runs with force and point identified on the right link. Errors are compared like for "
        "like with the paper: |mean| + 1.96σ on both sides (the paper's, on ideal sensors: τ_ext 0.357 N·m, |F| 1.15 N, "
        "α 1.24°, d_c 0.232 m). Cost figures depend on the machine.",
    ]
    return "\n".join(lines + notes) + "\n"
