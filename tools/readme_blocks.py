"""The README's generated blocks (Table 3, the robots table, the real-UR10 section) from the committed reports.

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
ROBOTS = ("panda", "iiwa", "ur5")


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


def robots_block(root: Path) -> str:
    """The robots table, from ``reports/robots/<robot>/results.json``."""
    rows = ["| set | estimator | detected: guaranteed · marginal | isolated (isolable) | false alarms | points claimed | "
            "point error median / p95 [cm] | \\|F\\| error median / p95 [%] | direction median / p95 [°] | delay median [ms] |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for robot in ROBOTS:
        results = json.loads((root / "reports" / "robots" / robot / "results.json").read_text())
        for name, s in results["scenarios"].items():
            labels = (["momentum", "momentum · calibrated"] if name == robot
                      else ["direct", "momentum"] if name.endswith("exact") else ["momentum"])
            for label in labels:
                m = s["estimators"][label]
                alarms = m["false_alarms"]
                claimed = sum(v["claimed"]["k"] for v in m["per_link"].values())
                sure, marginal = m["detection_guaranteed"], m["detection_marginal"]
                detected = f"{sure['k']}/{sure['n']} · " + (f"{marginal['k']}/{marginal['n']}" if marginal["n"] else "none")
                rows.append(
                    f"| `{name}` | {label} | {detected} | {_rate(m, 'isolation_observable')} | "
                    f"{alarms['k']} in {alarms['hours'] * 60:.0f} min (≤ {alarms['per_hour_ci95_high']:.0f}/h) | "
                    f"{claimed}/{m['detection']['k']} | {_median_p95(m, 'point_error_m', 100, 2)} | "
                    f"{_median_p95(m, 'force_error_abs_pct', 1, 1)} | {_median_p95(m, 'direction_error_deg', 1, 2)} | "
                    f"{m['detection_delay_ms']['median']:.1f} |")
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


def blocks(root: Path = ROOT) -> dict[str, str]:
    """Every generated block by its marker name."""
    return {"table3": (root / "reports" / "reference" / "table3.md").read_text(), "robots": robots_block(root),
            "real": real_block(root)}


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
