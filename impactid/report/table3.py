"""The paper's Table 3, generated: its five systems with its own marks and text, then what implements each
here and what it measured; the other estimators in a second table.

Rows, in order: the paper's marks (Detection, Isolation, Identification), its Method and Needed-measurement
text word for word (:data:`PAPER_TABLE`, held against the paper's table by a test), then "Implemented as"
and "Measurements used" (this package's estimator for the system and the signals it read), the sets the
figures come from, and the measured rows.  "This paper" is measured twice, as the paper assumes (joint
accelerations measured, a set whose sensors measure q_ddot) and as a robot without accelerometers has it
(q_ddot differentiated from q_dot): each of its cells gives both, labelled.  A system that no set ran says
"not run"; one that failed says so.
"""

from __future__ import annotations

import re
from typing import Any

SIGNAL_NAMES = {"tau_m": "τ_m", "q": "Q", "qd": "Q̇", "qdd": "Q̈", "base_wrench": "F_base, T_base", "tau_j": "τ_J",
                "ft_wrench": "F_FT, T_FT"}
SIGNAL_ORDER = ("tau_m", "tau_j", "q", "qd", "qdd", "base_wrench", "ft_wrench")

PAPER_COLUMNS = ("This paper", "[8] De Luca 2006", "[17] Buondonno 2016", "[13] Iskandar 2021", "[15] Zurlo 2023")
"""The paper's Table 3 columns, in its order."""
PAPER_TABLE: dict[str, tuple[str, ...]] = {
    "Detection": ("x", "x", "x", "Multi-contact", "x"),
    "Isolation": ("x", "x", "x", "x", "x"),
    "Identification": ("x", "x", "x", "x", "x"),
    "Method": (
        "Direct estimation. + Isolation by pseudoinversion.",
        "Generalized momentum observer. + Isolation by pseudoinversion.",
        "Generalized momentum observer. + Additional sensor in the base.",
        "Generalized momentum observer. + Sensing redundancy.",
        "Generalized momentum observer. + Energy based. + Isolation by CPF.",
    ),
    "Needed measurements": (
        r"$\tau_m, Q, \dot{Q}, \ddot{Q}$",
        r"$\tau_m, Q, \dot{Q}$",
        r"$\tau_m, Q, \dot{Q}, F_{base}, T_{base}$",
        r"$\tau_m, Q, \dot{Q}$",
        r"$\tau_m, Q, \dot{Q}$",
    ),
}
"""The paper's Table 3, cell by cell as printed (its LaTeX included)."""
IMPLEMENTED_BY = {"This paper": "direct", "[8] De Luca 2006": "momentum", "[17] Buondonno 2016": "base-wrench",
                  "[13] Iskandar 2021": "iskandar", "[15] Zurlo 2023": "zurlo"}
"""The estimator that implements each system here."""
PREFERRED_VARIANT = {"zurlo": "friction"}
"""The model variant a system's column reads (Zurlo's virtual joint torque needs the identified friction)."""

STAGE = {
    "joint_torque": "the shared stage: Eq. 9 on link 3, links 1-2 isolated only (planar); line of action, CPF (3-D)",
    "joint_torque_and_force": "the shared stage: the point from the measured base force",
    "scalar": "detection only",
    "joint_torque_and_energy": "the shared stage: isolation and identification by the CPF (planar links too)",
    "multi_contact": ("the shared stage: a contact beyond the F/T sensor identified with its measured force, one "
                      "before it from the mismatch"),
}


def latex_text(cell: str) -> str:
    """A Needed-measurements cell of the paper in plain text: ``$\\tau_m, Q, \\dot{Q}$`` -> ``τ_m, Q, Q̇``."""
    text = cell.strip().strip("$")
    text = re.sub(r"\\ddot\{(\w)\}", lambda m: m.group(1) + "\u0308", text)
    text = re.sub(r"\\dot\{(\w)\}", lambda m: m.group(1) + "\u0307", text)
    text = text.replace(r"\tau", "τ")
    return re.sub(r"_\{(\w+)\}", r"_\1", text)


def paper_cell(row: str, column: str) -> str:
    """The paper's own text of one cell, as Table 3 shows it (LaTeX in plain text)."""
    value = PAPER_TABLE[row][PAPER_COLUMNS.index(column)]
    return latex_text(value) if row == "Needed measurements" else value


def needed_measurements(needs: list[str], uses: list[str]) -> str:
    """The signals an estimator reads, from its declarations (the "Measurements used" row)."""
    parts = [SIGNAL_NAMES[s] for s in SIGNAL_ORDER if s in needs]
    extra = [SIGNAL_NAMES[s] for s in SIGNAL_ORDER if s in uses and s not in needs]
    text = ", ".join(parts)
    if extra:
        text += f" ({', '.join(extra)} if measured)"
    return text


def _md(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def set_order(results: dict[str, Any]) -> list[str]:
    """The sets in benchmark order."""
    return [n for n in results["order"]["sets"] if n in results["scenarios"]]


def primary_set(results: dict[str, Any]) -> str | None:
    """The set the second table and the default measured rows come from: ``realistic`` if it ran, else the
    first."""
    names = set_order(results)
    if not names:
        return None
    return "realistic" if "realistic" in names else names[0]


def column_label(results: dict[str, Any], column: str) -> str | None:
    """The estimator label that implements ``column`` in these results (its default label, with the preferred
    model variant when there is one), or None."""
    est_id = IMPLEMENTED_BY[column]
    infos = results["estimators"]
    labels = [k for k in results["order"]["estimators"] if k in infos and infos[k]["id"] == est_id]
    if not labels:
        return None
    want = PREFERRED_VARIANT.get(est_id, "nominal")

    def rank(label: str) -> tuple[int, int, int]:
        info = infos[label]
        return (0 if info.get("variant_of", label) == est_id else 1, 0 if info.get("model", "nominal") == want else 1,
                0 if not info.get("params") else 1)

    return min(labels, key=rank)


def _ran(results: dict[str, Any], name: str, label: str) -> bool:
    m = results["scenarios"][name]["estimators"].get(label)
    return m is not None and not m.get("failed") and "two_contact" not in m


def _measures_qdd(sc: dict[str, Any]) -> bool:
    return bool((sc.get("plant_sensors") or {}).get("measure_qdd")) and sc.get("sensors") != "ideal"


def sets_for(results: dict[str, Any], column: str, label: str | None) -> list[tuple[str, str | None]]:
    """(set, case label) of each measurement of ``column``: "This paper" twice (q_ddot measured, q_ddot
    differentiated), the others once; planar single-contact sets first, realistic sensors preferred."""
    if label is None:
        return []
    names = [n for n in set_order(results) if _ran(results, n, label)]
    planar = [n for n in names if results["scenarios"][n].get("planar", True)] or names
    realistic = [n for n in planar if results["scenarios"][n].get("sensors") != "ideal"] or planar
    if column == "This paper":
        measured = [n for n in realistic if _measures_qdd(results["scenarios"][n])]
        differentiated = [n for n in realistic if not (results["scenarios"][n].get("plant_sensors") or {}).get("measure_qdd")]
        first = "realistic" if "realistic" in differentiated else (differentiated[0] if differentiated else None)
        out = []
        if measured:
            out.append((measured[0], "q̈ measured"))
        if first:
            out.append((first, "q̈ from q̇"))
        return out
    if not realistic:
        return []
    return [("realistic" if "realistic" in realistic else realistic[0], None)]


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


def _spread(m: dict[str, Any] | None, scale: float, digits: int) -> str:
    if not m or not m.get("n"):
        return "—"
    return f"{scale * m['median']:.{digits}f}"


def _alarms(m: dict[str, Any]) -> str:
    fa = m.get("false_alarms") or {}
    if fa.get("per_hour") is None:
        return "—"
    return f"{fa['k']} (≤ {fa['per_hour_ci95_high']:.3g}/h)"


def _cost(results: dict[str, Any], name: str, label: str) -> str:
    timing = results.get("timing", {})
    robot = results["scenarios"][name].get("robot", "planar3")
    speed = timing.get("speed", {}).get(robot, {})
    cost = timing.get("cost_us_per_sample", {}).get(name, {})
    parts = []
    if label in cost:
        parts.append(f"{cost[label]:.2f} µs/sample")
    if label in speed:
        parts.append(f"{speed[label]['update_p50_us']:.1f} µs/update")
    return ", ".join(parts) or "—"


def measured_rows(results: dict[str, Any], planar: bool) -> list[tuple[str, Any]]:
    """(row name, cell function (results, set, label) -> text) of the measured rows."""
    from impactid.comparison.paper import PAPER_BANDS

    scalar = lambda label: results["estimators"][label]["output"] == "scalar"  # noqa: E731

    def metrics(name: str, label: str) -> dict[str, Any]:
        return results["scenarios"][name]["estimators"][label]

    rows: list[tuple[str, Any]] = [
        ("Detection, measured", lambda n, l: _rate(metrics(n, l).get("detection"))),
        ("Isolation, measured", lambda n, l: "no (scalar residual)" if scalar(l) else _rate(
            metrics(n, l).get("isolation") if results["scenarios"][n].get("planar", True) else metrics(n, l).get("isolation_observable"))),
        ("Identification, measured", lambda n, l: "no" if scalar(l) else _rate(metrics(n, l).get("identification"))),
        ("False alarms, measured", lambda n, l: _alarms(metrics(n, l))),
        ("Delay median [ms]", lambda n, l: _spread(metrics(n, l).get("detection_delay_ms"), 1.0, 1)),
    ]
    if planar:
        for key, name, digits in (("tau_ext_error_nm", "τ_ext [N·m]", 3), ("force_error_n", "|F| [N]", 2),
                                  ("angle_error_deg", "α [°]", 2), ("d_c_error_m", "d_c [m]", 4)):
            ref = abs(PAPER_BANDS[key]["mean"]) + PAPER_BANDS[key]["band95"]
            rows.append((f"{name}, |mean| + 1.96σ", lambda n, l, key=key, digits=digits, ref=ref:
                         "—" if scalar(l) else _score(metrics(n, l).get(key), digits, ref)))
    else:
        rows.append(("Point error median [cm]", lambda n, l: _spread(metrics(n, l).get("point_error_m"), 100.0, 2)))
        rows.append(("|F| error median [%]", lambda n, l: _spread(metrics(n, l).get("force_error_abs_pct"), 1.0, 1)))
    rows.append(("Cost (this machine)", lambda n, l: _cost(results, n, l)))
    return rows


def two_contact_set(results: dict[str, Any], label: str, planar: bool) -> str | None:
    """The first two-contact set (of the robot kind the table shows, else any) where ``label`` ran."""
    names = [n for n in set_order(results)
             if "two_contact" in (results["scenarios"][n]["estimators"].get(label) or {})]
    same = [n for n in names if bool(results["scenarios"][n].get("planar", True)) == planar]
    return (same or names or [None])[0]


def _two_cell(results: dict[str, Any], name: str | None, label: str | None) -> str:
    if name is None or label is None:
        return "not run"
    tc = results["scenarios"][name]["estimators"][label]["two_contact"]
    distal, proximal = tc["distal"]["force_error_abs_pct"], tc["proximal"]["force_error_abs_pct"]
    force = ""
    if distal.get("n") or proximal.get("n"):
        force = (f"; \\|F\\| error median {_spread(distal, 1.0, 1)} % / {_spread(proximal, 1.0, 1)} % "
                 "(distal / proximal, where determined)")
    isolable = tc.get("both_isolated_isolable") or {}
    among = f" ({isolable['k']}/{isolable['n']} of the runs where both are isolable)" if isolable.get("n") else ""
    return (f"`{_md(name)}`: both reported {tc['both_reported']['k']}/{tc['runs']}, both isolated "
            f"{tc['both_isolated']['k']}/{tc['runs']}{among}, confident wrong point "
            f"{tc['confident_wrong']['k']}/{tc['runs']}" + force)


def render(results: dict[str, Any]) -> str:
    """Table 3 and the table of the other estimators, as Markdown (see the module docstring)."""
    labels = {col: column_label(results, col) for col in PAPER_COLUMNS}
    cases = {col: sets_for(results, col, labels[col]) for col in PAPER_COLUMNS}
    measured_sets = [n for col in PAPER_COLUMNS for n, _ in cases[col]]
    planar = all(results["scenarios"][n].get("planar", True) for n in measured_sets) if measured_sets else True
    header = "| | " + " | ".join(PAPER_COLUMNS) + " |"
    lines = [header, "|---|" + "---|" * len(PAPER_COLUMNS)]

    def row(name: str, cells: list[str]) -> None:
        lines.append(f"| {name} | " + " | ".join(cells) + " |")

    for what in ("Detection", "Isolation", "Identification", "Method", "Needed measurements"):
        row(f"{what} (paper)", [_md(paper_cell(what, col)) for col in PAPER_COLUMNS])
    infos = results["estimators"]
    row("Implemented as", [
        "not run" if labels[c] is None else _md(f"`{labels[c]}`: {infos[labels[c]]['method']}; "
                                                f"{STAGE.get(infos[labels[c]]['output'], '')}") for c in PAPER_COLUMNS])

    def used(col: str) -> str:
        label = labels[col]
        if label is None:
            return "not run"
        text = needed_measurements(infos[label]["needs"], infos[label]["uses"])
        if infos[label].get("model") == "friction":
            text += "; friction identified beforehand (calibrate --fit friction)"
        return _md(text)

    row("Measurements used", [used(c) for c in PAPER_COLUMNS])

    def per_case(col: str, cell: Any) -> str:
        label = labels[col]
        if label is None or not cases[col]:
            return "not run"
        parts = [(case, cell(name, label)) for name, case in cases[col]]
        if len(parts) == 1 and parts[0][0] is None:
            return _md(parts[0][1])
        return "<br>".join(f"{case}: {_md(text)}" for case, text in parts)

    row("Measured on", [per_case(c, lambda n, l: f"`{n}`") for c in PAPER_COLUMNS])
    for name, cell in measured_rows(results, planar):
        row(_md(name), [per_case(c, cell) for c in PAPER_COLUMNS])
    row("Two contacts, measured", [_two_cell(results, None if labels[c] is None else two_contact_set(results, labels[c], planar),
                                             labels[c]) for c in PAPER_COLUMNS])
    notes = [
        "",
        "The (paper) rows are the paper's Table 3 as printed. *Implemented as* and *Measurements used* are this "
        "package's estimator for each system and the signals it reads; the measured rows are its figures on the "
        "set named, nominal model (Zurlo's pipeline: the nominal rigid body with its friction identified beforehand, "
        "as its virtual joint torque needs). Rates: k/n (exact 95 % interval); detection = impact runs detected after "
        "the impact began; isolation = detected runs with the right link; identification = impact runs with force and "
        "point identified on the right link. Errors are compared like for like with the paper: |mean| + 1.96σ on both "
        "sides (the paper's, on ideal sensors: τ_ext 0.357 N·m, |F| 1.15 N, α 1.24°, d_c 0.232 m). *Two contacts*: "
        "runs with two contacts on different links overlapping in time; both reported = the event says two (or more "
        "than one); both isolated = two contacts on the two true links; a confident wrong point = a point claimed "
        "farther than 3 cm from the true contact on its link. Cost figures depend on the machine.",
    ]
    other = other_table(results, set(labels.values()))
    if other:
        notes += ["", "The other estimators (variants, smoothers, plugins), on the same set, nominal model:", ""] + other
    return "\n".join(lines + notes) + "\n"


def other_table(results: dict[str, Any], taken: set[str | None]) -> list[str]:
    """The estimators outside the paper's five columns, one row each, on the primary set (nominal model)."""
    name = primary_set(results)
    if name is None:
        return []
    sc = results["scenarios"][name]
    planar = sc.get("planar", True)
    labels = [k for k in results["order"]["estimators"] if k in sc["estimators"] and k not in taken
              and results["estimators"][k].get("model", "nominal") == "nominal"]
    if not labels:
        return []
    rows = measured_rows(results, planar)
    head = "| estimator | method | " + " | ".join(_md(r[0].replace(", measured", "")) for r in rows) + " |"
    out = [head, "|---|---|" + "---|" * len(rows)]
    for label in labels:
        m = sc["estimators"][label]
        method = _md(results["estimators"][label]["method"])
        if m.get("failed"):
            out.append(f"| {_md(label)} | {method} | failed: {_md(m['failed'])} |" + " |" * (len(rows) - 1))
            continue
        out.append(f"| {_md(label)} | {method} | " + " | ".join(_md(cell(name, label)) for _, cell in rows) + " |")
    return [f"Set `{_md(name)}`:", ""] + out
