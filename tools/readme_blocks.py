"""The README's generated blocks (Table 3, the robots table, the real-UR10 section, the calibration figures) from the
committed reports.

    python tools/readme_blocks.py          # rewrite them in README.md

``tests/test_readme.py`` checks that README.md equals what this gives, so a regenerated report must be
followed by this script.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("panda", "iiwa", "ur5", "ur10")


def _rate(m: dict[str, Any], key: str) -> str:
    x = m.get(key)
    if not x or not x.get("n"):
        return "–"
    return f"{x['k']}/{x['n']} ({100 * x['ci95_low']:.0f}–{100 * x['ci95_high']:.0f} %)"


def _median_p95(m: dict[str, Any], key: str, scale: float = 1.0, digits: int = 1) -> str:
    x = m.get(key) or {}
    if not x.get("n"):
        return "–"
    return f"{scale * x['median']:.{digits}f} / {scale * x['p95']:.{digits}f}"


def _joined(values: list[float], digits: int = 1) -> str:
    return " / ".join(f"{x:.{digits}f}" for x in values)


def _robot_results(root: Path, robot: str) -> dict[str, Any]:
    return json.loads((root / "reports" / "robots" / robot / "results.json").read_text())


def _subsets(m: dict[str, Any]) -> str:
    sure, marginal = m.get("detection_guaranteed"), m.get("detection_marginal")
    if not sure:
        return "–"
    margin = f"{marginal['k']}/{marginal['n']}" if marginal and marginal["n"] else "none"
    return f"{sure['k']}/{sure['n']} · {margin} · {m.get('undetectable_contacts', 0)}"


def _determinable(m: dict[str, Any]) -> str:
    det = m.get("determinable")
    if not det:
        return "–"
    return (f"{det['k']}/{det['n']} · {m['claimed_determinable']['k']}/{det['k']} · "
            f"{m['right_link_determinable']['k']}/{det['k']}")


def robots_block(root: Path) -> str:
    """The robots table over every impact (no row whose model has the plant's exact structure), from
    ``reports/robots/<robot>/results.json``."""
    rows = ["| set | estimator | detected / all impacts | of which guaranteed · marginal · too weak | isolated / detected | "
            "isolated / isolable | points claimed / all impacts | determinable / all · claimed · right link | "
            "point error median / p95 [cm] | \\|F\\| error median / p95 [%] | false alarms | delay median [ms] |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for robot in ROBOTS:
        results = _robot_results(root, robot)
        for name in results["order"]["sets"]:
            s = results["scenarios"][name]
            if s.get("structure_match", {}).get("nominal") or s.get("contact") == "body" or name.endswith("-contact"):
                continue  # simulator checks, body contacts (their own block) and two-contact sets (theirs)
            for label in ("momentum", "momentum · calibrated"):
                m = s["estimators"].get(label)
                if m is None or m.get("failed") or m.get("structure_match"):
                    continue
                alarms = m["false_alarms"]
                rows.append(
                    f"| `{name}` | {label} | {_rate(m, 'detection')} | {_subsets(m)} | {_rate(m, 'isolation')} | "
                    f"{_rate(m, 'isolation_observable')} | {_rate(m, 'points_claimed')} | {_determinable(m)} | "
                    f"{_median_p95(m, 'point_error_m', 100, 2)} | {_median_p95(m, 'force_error_abs_pct', 1, 1)} | "
                    f"{alarms['k']} in {alarms['hours'] * 60:.0f} min (≤ {alarms['per_hour_ci95_high']:.0f}/h) | "
                    + ("–" if m["detection_delay_ms"]["median"] is None else f"{m['detection_delay_ms']['median']:.1f}")
                    + " |")
    return "\n".join(rows) + "\n"


def two_contact_block(root: Path) -> str:
    """Two contacts at once (the robots' ``-two-contact`` sets): what each estimator reports."""
    rows = ["| set | estimator | both reported | both isolated | both isolated (both isolable) | confident wrong point | "
            "one contact claimed | beyond the sensor: \\|F\\| error median [%] | before it: \\|F\\| error median [%] |",
            "|---|---|---|---|---|---|---|---|---|"]
    for robot in ROBOTS:
        s = _robot_results(root, robot)["scenarios"].get(f"{robot}-two-contact")
        if not s:
            continue
        for label, m in s["estimators"].items():
            tc = m.get("two_contact")
            if not tc or m.get("failed"):
                continue
            cells = []
            for role in ("distal", "proximal"):
                f = tc[role]["force_error_abs_pct"]
                cells.append("–" if not f["n"] else f"{f['median']:.1f} ({f['n']})")
            rows.append(f"| `{robot}-two-contact` | {label} | {_rate(tc, 'both_reported')} | {_rate(tc, 'both_isolated')} | "
                        f"{_rate(tc, 'both_isolated_isolable')} | {tc['confident_wrong']['k']}/{tc['confident_wrong']['n']} | "
                        f"{tc['confident_single']['k']}/{tc['confident_single']['n']} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def anchors_block(root: Path) -> str:
    """The simulated robots against the real ones (the robot reports' anchors)."""
    out = []
    for robot in ROBOTS:
        anchor = (_robot_results(root, robot).get("anchors") or {}).get(robot)
        if not anchor:
            continue
        n = len(anchor["ratio"])
        out += [f"{robot} ({anchor['what']}; real: {anchor['source']}):", "",
                "| | " + " | ".join(f"joint {j + 1}" for j in range(n)) + " |", "|---" * (n + 1) + "|",
                "| real [N·m] | " + " | ".join(f"{x:.2f}" for x in anchor["real"]["floor_p95_nm"]) + " |",
                "| simulated [N·m] | " + " | ".join(f"{x:.2f}" for x in anchor["simulated"]["floor_p95_nm"]) + " |",
                "| simulated ÷ real | " + " | ".join(f"{x:.2f}" for x in anchor["ratio"]) + " |", ""]
    return "\n".join(out)


def contact_block(root: Path) -> str:
    """ISO/TS 15066: per robot, body contacts reaching their region's limit and those detected before it."""
    rows = ["| robot | contacts | reached the region's limit | detected before the limit: momentum | kalman | direct |",
            "|---|---|---|---|---|---|"]
    for robot in ROBOTS:
        results = _robot_results(root, robot)
        s = results["scenarios"].get(f"{robot}-contact")
        if not s:
            continue
        cells = []
        first = None
        for label in ("momentum", "kalman", "direct"):
            m = s["estimators"].get(label, {})
            body = (m.get("body_contacts") or {}).get("all")
            if body is None:
                cells.append("–")
                continue
            first = first or body
            cells.append(_rate(body, "detected_before_limit"))
        if first is None:
            continue
        rows.append(f"| `{robot}-contact` | {first['contacts']} | {_rate(first, 'limit_reached')} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def detectability_block(root: Path) -> str:
    """The force detected with 95 % probability per link (momentum observer, nominal model, realistic set),
    at the thresholds for one false alarm per hour."""
    table: list[tuple[str, list[str]]] = []
    for robot in ROBOTS:
        s = _robot_results(root, robot)["scenarios"].get(robot)
        d = (s or {}).get("estimators", {}).get("momentum", {}).get("detectability")
        if not d:
            continue
        links = sorted((k for k in d if k != "all"), key=int)
        table.append((robot, ["never" if d[k]["force_n"] is None else f"{d[k]['force_n']:.0f}" for k in links]))
    width = max((len(cells) for _, cells in table), default=0)
    rows = ["| set | " + " | ".join(f"link {j + 1} [N]" for j in range(width)) + " |", "|---" * (width + 1) + "|"]
    rows += [f"| `{robot}` | " + " | ".join(cells + ["–"] * (width - len(cells))) + " |" for robot, cells in table]
    return "\n".join(rows) + "\n"


def real_block(root: Path) -> str:
    """The real-UR10 section, from ``reports/real-ur10/replay.json`` (the momentum observer)."""
    replay = json.loads((root / "reports" / "real-ur10" / "replay.json").read_text())
    e = replay["per_estimator"]["momentum"]
    lines = ["| joint | 1 | 2 | 3 | 4 | 5 | 6 |", "|---|---|---|---|---|---|---|",
             "| floor p95, nominal model [N·m] | " + " | ".join(f"{x:.1f}" for x in e["floor_nominal"]["p95"]) + " |",
             "| floor p95, + friction fitted on the first half [N·m] | "
             + " | ".join(f"{x:.1f}" for x in e["floor_friction"]["p95"]) + " |",
             "| share of the residual friction explains | " + " | ".join(f"{100 * x:.0f} %" for x in e["friction_explains"]) + " |",
             "| thresholds for 1 false alarm/h, constant [N·m] | " + " | ".join(f"{x:.1f}" for x in e["thresholds"]) + " |",
             "| the band at rest [N·m] | "
             + " | ".join(f"{lv * b:.1f}" for lv, b in zip(e["band"]["level"], e["band"]["base"])) + " |"]
    static, free = e["logs"]["ur-static.csv"], e["logs"]["no_torque.csv"]
    check, found, friction = static["static_check"], static["band"]["detections"], replay["friction"]
    text = "\n".join(lines) + "\n\n"
    text += (f"`no_torque.csv` (5.7 s of motion): {free['constant']['n_detections']} detections at constant thresholds, "
             f"{free['band']['n_detections']} with the band. `ur-static.csv` (45 s at rest, external torques applied by hand): "
             f"{static['constant']['n_detections']} detections at the constant thresholds (set by the motion's floor), "
             f"{static['band']['n_detections']} with the band, at "
             + ", ".join(f"{d['t_detect']:.2f} s (link {d['link']})" for d in found)
             + f"; at rest the residual equals the direct static estimate g(q) − τ_m to {_joined(check['diff_p95'], 2)} N·m "
             f"(p95 per joint), within the floor. Friction fitted: Coulomb {_joined(friction['coulomb'])} N·m, viscous "
             f"{_joined(friction['viscous'])} N·m·s/rad"
             + (f" (not determined by 5.7 s of motion: {', '.join(friction['not_determined'])})"
                if friction["not_determined"] else "") + ".\n\n"
             "![free motion](reports/real-ur10/figures/replay_free_momentum.png)\n"
             "![at rest](reports/real-ur10/figures/replay_static_momentum.png)\n")
    return text


def calibration_block(root: Path) -> str:
    """"Identify your robot" on the real UR10, from ``reports/calibration/calibration.json``
    (``tools/calibration_report.py``)."""
    doc = json.loads((root / "reports" / "calibration" / "calibration.json").read_text())
    ur = doc["real_ur10"]
    floors = ur["floor_p95_nm"]
    head = "| joint | 1 | 2 | 3 | 4 | 5 | 6 |\n|---|---|---|---|---|---|---|\n"
    rows = [f"| held-out floor p95, {label} [N·m] | " + " | ".join(f"{x:.2f}" for x in floors[key]) + " |"
            for key, label in (("nominal", "nominal model"), ("friction_only", "friction only (`--fit friction`)"),
                               ("calibrated", "calibrated"))]
    still = ur.get("standstill")
    if still:  # the held-out half ends at rest: what the drive holds there bounds any model's p95 from below
        for key, label in (("friction_only", "friction only"), ("calibrated", "calibrated")):
            rows.append(f"| moving samples only p95, {label} [N·m] | "
                        + " | ".join(f"{x:.2f}" for x in still[key]["moving_p95_nm"]) + " |")
        rows.append("| lower bound of the p95 the standstill samples set, calibrated [N·m] | "
                    + " | ".join(f"{x:.2f}" for x in still["calibrated"]["p95_bound_from_standstill_nm"]) + " |")
    for kind, label, digits in (("fc", "Coulomb [N·m]", 1), ("fv", "viscous [N·m·s/rad]", 1),
                                ("arm", "rotor inertia [kg·m²]", 2)):
        cells = []
        for j in range(1, 7):
            post = ur["posterior"].get(f"{kind}{j}")
            cells.append("–" if post is None else f"{post['value']:.{digits}f} ({post['interval95'][0]:.{digits}f}–"
                         f"{post['interval95'][1]:.{digits}f})")
        rows.append(f"| {label}, 95 % interval | " + " | ".join(cells) + " |")
    sims = doc["simulated"]
    worst = max(max(s["model_error_ratio"]) for s in sims)
    inside, total = sum(s["coefficients_inside"] for s in sims), sum(s["coefficients"] for s in sims)
    slowest = max(s["fit_time_s"] for s in sims)
    covered = [s["coverage"] for s in sims if s.get("coverage")]
    text = head + "\n".join(rows) + "\n\n"
    text += (f"`{ur['command']}`: {ur['held_out_s']:.1f} s held out; the data determined {ur['base_determined']} of "
             f"{ur['base_count']} base parameters (the rest stay near nominal); friction "
             f"{', '.join(sorted(set(ur['friction_forms'])))} on every joint (held-out choice). On simulated "
             f"realistic plants of {', '.join(s['robot'] for s in sims)} (10 s of `impactid excite` motion, a held-out "
             f"free-motion run): the calibrated model's error is at most {worst:.2f} of the nominal's on every joint, "
             f"{inside} of {total} of the plants' friction and rotor-inertia coefficients lie within their 95 % "
             f"intervals, the longest fit took {slowest:.0f} s.")
    if covered:
        k, n = sum(c["k"] for c in covered), sum(c["n"] for c in covered)
        text += (f" Over {covered[0]['realizations']} realizations of each plant {k} of {n} coefficients lie within "
                 "their intervals (" + ", ".join(f"{s['robot']} {s['coverage']['k']}/{s['coverage']['n']}" for s in sims
                                                 if s.get("coverage")) + ").")
    if still:
        text += (" The held-out half ends at rest: there the drives hold torque against static friction, which no "
                 "model of the motion predicts, so those samples bound every model's p95 from below (the row \"lower bound\").")
    text += "\n"

    panda = doc.get("real_panda")
    if panda:
        floors = panda["floor_p95_nm"]
        text += ("\nOn a real Panda's exciting trajectory (Gaz et al.'s data, GPL-3, read locally and not redistributed: "
                 f"`tools/calibration_report.py --panda DIR`), loaded as recorded ({panda['raw']['drops']} drops of up to "
                 f"{1e3 * panda['raw']['longest_drop_s']:.1f} ms resampled over), `--fit auto` on its first 10 s, the rest "
                 "held out (momentum observer p95):\n\n| joint | " + " | ".join(str(j) for j in range(1, 8)) + " |\n"
                 + "|---" * 8 + "|\n")
        for key, label in (("nominal", "nominal (example-robot-data)"), ("published", "published model (Gaz et al.)"),
                           ("calibrated", "calibrated")):
            text += f"| {label} [N·m] | " + " | ".join(f"{x:.2f}" for x in floors[key]) + " |\n"
        noise = panda.get("velocity_noise_p95_nm")
        if noise:
            text += (f"| velocity noise alone (above {panda['noise_cutoff_hz']:g} Hz), calibrated [N·m] | "
                     + " | ".join(f"{x:.2f}" for x in noise["calibrated"]) + " |\n")
    return text


def blocks(root: Path = ROOT) -> dict[str, str]:
    """Every generated block by its marker name."""
    return {"table3": (root / "reports" / "reference" / "table3.md").read_text(), "robots": robots_block(root),
            "real": real_block(root), "anchors": anchors_block(root), "contact": contact_block(root),
            "detectability": detectability_block(root), "calibration": calibration_block(root),
            "two_contact": two_contact_block(root)}


def filled(readme: str, generated: dict[str, str]) -> str:
    """``readme`` with each ``<!-- name:begin -->...<!-- name:end -->`` block replaced."""
    for name, body in generated.items():
        pattern = rf"<!-- {name}:begin -->\n.*?<!-- {name}:end -->"
        if not re.search(pattern, readme, flags=re.S):
            raise ValueError(f"README has no {name} block")
        readme = re.sub(pattern, lambda _m, b=body, n=name: f"<!-- {n}:begin -->\n{b}<!-- {n}:end -->", readme, flags=re.S)
    return readme


def main() -> int:
    path = ROOT / "README.md"
    path.write_text(filled(path.read_text(), blocks()))
    print(f"filled {', '.join(blocks())} in {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
