"""Issue 24's figures without a full bench: impact runs of the robot sets through the runner, momentum, nominal model.

    python tools/measure_localization.py --runs 40                    # iiwa, panda, ur5 and their -ideal sets
    python tools/measure_localization.py --runs 40 --sets iiwa ur5-ideal --json out.json

Each set keeps its preset's robot, sensors, forces, model errors and calibration runs; only the momentum observer
on the nominal model is run, with ``--runs`` impact runs and no collision-free evaluation runs.  Tasks go through
:func:`impactid.comparison.runner.run_benchmark` (so :func:`~impactid.comparison.runner.run_task` and its scoring)
and the figures are :func:`impactid.comparison.metrics.estimator_metrics`'s, so they are what a bench of those runs
would report.  Per set it prints, over all impacts: the determinable share (the bench's view from the truth),
points claimed among determinable contacts with their error (median / p95), the right link among them, the claims
among the non-determinable ones and their p95 error, every claim, and per link claimed / determinable / all.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from typing import Any

SETS = ("iiwa", "iiwa-ideal", "panda", "panda-ideal", "ur5", "ur5-ideal")


def measure(names: list[str], runs: int, seed: int, workers: int) -> dict[str, Any]:
    """Run the sets and return ``{set: {"metrics": ..., "records": [...]}}`` plus the wall time."""
    from impactid.comparison.executors import Executor
    from impactid.comparison.metrics import estimator_metrics
    from impactid.comparison.runner import run_benchmark
    from impactid.comparison.scenarios import preset_sets
    from impactid.robots import get_robot

    sets = []
    for robot in sorted({name.split("-")[0] for name in names}):
        for s in preset_sets(robot):
            if s.name in names:
                momentum = tuple(e for e in s.estimators if e.id == "momentum" and not e.params)
                if not momentum:
                    raise SystemExit(f"set {s.name} runs no plain momentum observer")
                sets.append(dataclasses.replace(s, estimators=momentum, models=("nominal",), impact_runs=runs,
                                                free_runs=0))
    t0 = time.perf_counter()
    with Executor("local", workers=workers) as executor:
        raw = run_benchmark(sets, seed=seed, quick=False, executor=executor, progress=False)
    out: dict[str, Any] = {"wall_s": time.perf_counter() - t0, "runs": runs, "seed": seed, "sets": {}}
    for s in sets:
        label = s.labels()[0][2]
        records = [rec for r in raw["runs"][s.name] if r["kind"] == "impact" for rec in r["records"]
                   if rec.get("label") == label]
        metrics = estimator_metrics(records, [], "joint_torque", 0.0, get_robot(s.robot).n_joints, planar=False,
                                    seed=seed, name=s.name)
        out["sets"][s.name] = {"metrics": metrics, "records": records}
    return out


def _rate(x: dict[str, Any] | None) -> str:
    return "-" if not x or not x.get("n") else f"{x['k']}/{x['n']} ({100 * x['rate']:.0f} %)"


def _cm(x: dict[str, Any] | None) -> str:
    return "-" if not x or not x.get("n") else f"{100 * x['median']:.2f} / {100 * x['p95']:.2f} cm"


def report(result: dict[str, Any]) -> str:
    """The figures as text (see the module docstring)."""
    lines = [f"{result['runs']} impact runs per set, seed {result['seed']}, {result['wall_s']:.0f} s"]
    for name, entry in result["sets"].items():
        m = entry["metrics"]
        lines.append(f"{name}: determinable {_rate(m.get('determinable'))} of all impacts; claimed among them "
                     f"{_rate(m.get('claimed_determinable'))}, error median / p95 {_cm(m.get('claim_error_determinable_m'))}; "
                     f"right link among them {_rate(m.get('right_link_determinable'))}")
        lines.append(f"    non-determinable: {m.get('claims_non_determinable', 0)} claims, error median / p95 "
                     f"{_cm(m.get('claim_error_non_determinable_m'))}; every claim: {_rate(m.get('claimed_all'))}; "
                     f"right link among detected {_rate(m.get('isolation'))}; the stage's view agrees with the "
                     f"bench's {_rate(m.get('stage_agrees'))}")
        per = m.get("per_link", {})
        lines.append("    claimed / determinable / all, by link: " + "  ".join(
            f"{k}: {v['claimed_all']}/{v['determinable']}/{v['impacts']}" for k, v in per.items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sets", nargs="+", default=list(SETS), help="preset sets (default: the six robot sets)")
    parser.add_argument("--runs", type=int, default=40, help="impact runs per set")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", help="write the metrics and records here")
    args = parser.parse_args(argv)
    result = measure(args.sets, args.runs, args.seed, args.workers)
    print(report(result))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, default=float, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
