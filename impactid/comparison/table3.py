"""The paper's Table 3, generated from the declarations of the estimators and the measured results.

The five systems of the paper's table map to pipelines here; one that is not implemented says so in
its column instead of being filled with guesses.  The Kalman variant and any other estimator of the
benchmark (a filtered direct, a plugin) get columns of their own.
"""

from __future__ import annotations

from typing import Any

SIGNAL_NAMES = {"tau_m": "τ_m", "q": "Q", "qd": "Q̇", "qdd": "Q̈", "base_wrench": "F_base, T_base"}
SIGNAL_ORDER = ("tau_m", "q", "qd", "qdd", "base_wrench")

LITERATURE = (
    ("This paper", "direct", None),
    ("[8] De Luca 2006", "momentum", None),
    ("[17] Buondonno 2016", "base-wrench", None),
    ("[13] Iskandar 2021", None, "not implemented: sensing redundancy and multi-contact isolation need a robot with joint torque sensors and several contacts; the planar plant has neither"),
    ("[15] Zurlo 2023", "energy", "energy observer implemented (detection); contact particle filter isolation not implemented"),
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


def needed_measurements(needs: list[str], uses: list[str]) -> str:
    """Table 3's "Needed measurements" text from an estimator's declarations."""
    parts = [SIGNAL_NAMES[s] for s in SIGNAL_ORDER if s in needs]
    extra = [SIGNAL_NAMES[s] for s in SIGNAL_ORDER if s in uses and s not in needs]
    text = ", ".join(parts)
    if extra:
        text += f" ({', '.join(extra)} if measured)"
    return text


def _fmt_band(metric: dict[str, Any] | None, digits: int) -> str:
    if not metric or metric.get("n", 0) == 0:
        return "—"
    return f"{metric['mean']:+.{digits}f} ± {metric['ci95']:.{digits}f} (n={metric['n']})"


def _fmt_rate(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.0f} %"


def _method(info: dict[str, Any]) -> str:
    stage = {
        "joint_torque": "+ isolation and identification by Eq. (9) / pseudo-inversion (Eq. 4)",
        "joint_torque_and_force": "+ contact point from the base-sensor force",
        "scalar": "(detection only)",
    }[info["output"]]
    return f"{info['method']} {stage}"


def columns(results: dict[str, Any]) -> list[tuple[str, str | None, str | None]]:
    """(column title, estimator label or None, note) for every column of the table."""
    labels = [label for label in results["order"]["estimators"] if label in results["estimators"]]
    cols = []
    used = set()
    for title, label, note in LITERATURE:
        if label is not None and label not in labels:
            cols.append((title, None, f"not in this benchmark ({label} was not run)"))
            continue
        cols.append((title, label, note))
        if label:
            used.add(label)
    for label in labels:
        if label not in used and results["estimators"][label].get("model", "nominal") == "nominal":
            cols.append((label, label, None))
    return cols


def _calibrated(results: dict[str, Any], label: str) -> str | None:
    """The label of ``label``'s calibrated-model variant, if the benchmark ran one."""
    for other, info in results["estimators"].items():
        if info.get("variant_of") == label and info.get("model") == "calibrated":
            return other
    return None


def render(results: dict[str, Any]) -> str:
    """Table 3 as Markdown."""
    cols = columns(results)
    sets = [n for n in results["order"]["sets"] if n in results["scenarios"]]
    header = "| | " + " | ".join(c[0] for c in cols) + " |"
    rule = "|---|" + "---|" * len(cols)
    rows: list[list[str]] = []

    def row(name: str, cell) -> None:
        cells = []
        for title, label, note in cols:
            if label is None:
                cells.append((note or "not implemented") if name == "Method" else "not implemented")
            elif name == "Method" and note:
                cells.append(f"{cell(title, label)}; {note}")
            else:
                cells.append(cell(title, label))
        rows.append([name] + cells)

    def per_set(label: str, fn) -> str:
        parts = []
        cal = _calibrated(results, label)
        for s in sets:
            table = results["scenarios"][s]["estimators"]
            if label in table:
                parts.append(f"{s}: {fn(table[label])}")
            if cal is not None and cal in table:
                parts.append(f"{s}, calibrated model: {fn(table[cal])}")
        return "<br>".join(parts) or "—"

    def mark(i: int):
        def cell(title: str, label: str) -> str:
            info = results["estimators"][label]
            paper = PAPER_MARKS.get(title, ("", "", ""))[i]
            if i == 0:
                measured = per_set(label, lambda m: _fmt_rate(m["detection_rate"]))
            elif i == 1:
                if info["output"] == "scalar":
                    return "no (scalar residual)" + (f"; paper: {paper}" if paper else "")
                measured = per_set(label, lambda m: _fmt_rate(m["isolation_accuracy"]))
            else:
                if info["output"] == "scalar":
                    return "no" + (f"; paper: {paper}" if paper else "")
                measured = per_set(label, lambda m: _fmt_rate(m["identification_rate"]))
            return (f"{paper} — measured " if paper else "measured ") + measured
        return cell

    row("Detection", mark(0))
    row("Isolation", mark(1))
    row("Identification", mark(2))
    row("Method", lambda title, label: _method(results["estimators"][label]))
    row("Needed measurements", lambda title, label: needed_measurements(
        results["estimators"][label]["needs"], results["estimators"][label]["uses"]))
    for key, name, digits in (
        ("tau_ext_error_nm", "τ_ext error [N·m]", 3),
        ("force_error_n", "\\|F\\| error [N]", 2),
        ("angle_error_deg", "α error [°]", 2),
        ("d_c_error_m", "d_c error [m]", 4),
    ):
        row(name + " (mean ± 1.96σ)", lambda title, label, key=key, digits=digits: per_set(
            label, lambda m: _fmt_band(m.get(key), digits)))
    row("Detection delay median / p95 [ms]", lambda title, label: per_set(label, lambda m: (
        "—" if m["detection_delay_ms"]["median"] is None
        else f"{m['detection_delay_ms']['median']:.1f} / {m['detection_delay_ms']['p95']:.1f}")))
    row("False alarms (collision-free runs)", lambda title, label: per_set(label, lambda m: _fmt_rate(m["false_alarm_rate"])))
    timing = results.get("timing", {})
    speed = timing.get("speed", {})
    cost = timing.get("cost_us_per_sample", {})

    def cost_cell(title: str, label: str) -> str:
        parts = []
        values = [cost[s][label] for s in cost if label in cost[s]]
        if values:
            parts.append(f"batch {min(values):.2f} µs/sample")
        if label in speed:
            parts.append(f"streaming {speed[label]['update_us']:.1f} µs/update")
        return ", ".join(parts) or "—"

    row("Cost (this machine)", cost_cell)
    paper_row = {
        "This paper": "τ_ext +0.137 ± 0.22 N·m; \\|F\\| +0.07 ± 1.08 N; α +0.24 ± 1°; d_c +0.042 ± 0.19 m",
    }
    row("Paper's reported accuracy", lambda title, label: paper_row.get(title, "—"))
    lines = [header, rule] + ["| " + " | ".join(r) + " |" for r in rows]
    notes = [
        "",
        "Cells marked with the paper's entry then show the measured figure of this benchmark; \"calibrated model\" "
        "lines are the same estimator with the model identified from a collision-free excitation run (impactid "
        "calibrate), the others use Table 2 off by the set's model errors. Rates: detection = "
        "impact runs detected after the impact began; isolation = detected runs with the right link; identification = "
        "impact runs with force and point identified on the right link. Errors are estimate − truth over the "
        "identification window, as in the paper (mean ± 1.96σ). Cost figures depend on the machine.",
    ]
    return "\n".join(lines + notes) + "\n"
