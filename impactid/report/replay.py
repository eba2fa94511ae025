"""The replay report: ``replay.md`` and its figures (from :func:`impactid.comparison.replay.replay`'s results)."""

from __future__ import annotations

from typing import Any, Sequence


# ------------------------------------------------------------------------------------------ report
def _when(log: dict[str, Any], t: float) -> str:
    """An instant of a replayed log, readably (on its clock, or after its start for Unix time)."""
    from impactid.util.clock import describe_time

    return describe_time([log["t_start"]], t)


def clocks(results: dict[str, Any]) -> list[str]:
    """One line per log whose clock reads Unix time: its start as an ISO date (times are then from the start)."""
    from impactid.util.clock import is_epoch, iso

    return [f"{x['name']} starts {iso(x['t_start'])} (Unix {x['t_start']:.3f} s); its times are from that start."
            for x in results["logs"] if is_epoch(x["t_start"])]


def explained(entry: dict[str, Any], space: str = "") -> list[str]:
    """Per joint, the share of the residual friction explains (``92 %``), or ``none (x1.3 larger)`` where the
    fitted friction makes the held-out residual larger."""
    worse = entry.get("friction_worsens") or [None] * len(entry["friction_explains"])
    return [f"none (x{w:.2g} larger)" if w is not None else f"{100 * x:.0f}{space}%"
            for x, w in zip(entry["friction_explains"], worse)]


def row(values: Sequence[float], digits: int = 2) -> str:
    return " / ".join(f"{v:.{digits}f}" for v in values)


def markdown(results: dict[str, Any], figures: dict[str, str]) -> str:
    """The replay report section (Markdown)."""
    lines = [f"## Real data: {results['robot']} ({', '.join(x['name'] for x in results['logs'])})", ""]
    if clocks(results):
        lines += [" ".join(clocks(results)), ""]
    fr = results["friction"]
    lines.append(f"Model: {results['model']}. Collision-free log(s) for floors and thresholds: "
                 f"{', '.join(results['free_logs'])} ({results['free_hours'] * 3600:.1f} s).")
    if fr["fitted"]:
        lines.append(f"Friction fitted on the first half of each collision-free log (rigid body nominal): viscous "
                     f"{row(fr['viscous'])} N m s/rad, Coulomb {row(fr['coulomb'])} N m"
                     + (f"; not determined by the data (left at 0): {', '.join(fr['not_determined'])}"
                        if fr["not_determined"] else "") + ".")
    else:
        lines.append(f"Friction could not be fitted: {fr['reason']}")
    lines += ["", "### Free-motion residual floor per joint (held-out second half, N m)", "",
              "| estimator | model | p50 | p95 | max | friction explains |", "|---|---|---|---|---|---|"]
    for est, e in results["per_estimator"].items():
        lines.append(f"| {est} | nominal | {row(e['floor_nominal']['p50'])} | {row(e['floor_nominal']['p95'])} | "
                     f"{row(e['floor_nominal']['max'])} | |")
        if "floor_friction" in e:
            share = " / ".join(explained(e, " "))
            lines.append(f"| {est} | + friction | {row(e['floor_friction']['p50'])} | {row(e['floor_friction']['p95'])} | "
                         f"{row(e['floor_friction']['max'])} | {share} |")
    target = results["target_false_alarms_per_hour"]
    lines += ["", f"### Thresholds for {target:g} false alarm(s) per hour and the detections they give", "",
              "| estimator | thresholds | N m (band: at rest / at 1 rad/s) | how | "
              + " | ".join(f"{x['name']}" for x in results["logs"]) + " |",
              "|---|---|---|---|" + "---|" * len(results["logs"])]
    for est, e in results["per_estimator"].items():
        band = e["band"]
        rest = [lv * b for lv, b in zip(band["level"], band["base"])]
        fast = [lv * (b + k) for lv, b, k in zip(band["level"], band["base"], band["speed"])]
        for kind, shown_thr, how in (("constant", row(e["thresholds"], 1), ", ".join(e["threshold_method"])),
                                     ("band", f"{row(rest, 1)} / {row(fast, 1)}", ", ".join(sorted(set(band["methods"]))))):
            cells = []
            for x in results["logs"]:
                d = e["logs"][x["name"]][kind]
                shown = "; ".join(f"{_when(x, ev['t_detect'])} link {ev['link']}" for ev in d["detections"][:4])
                more = f" (+{d['n_detections'] - 4})" if d["n_detections"] > 4 else ""
                in_sample = " (in-sample)" if x["name"] in results["free_logs"] else ""
                cells.append(f"{d['n_detections']}" + (f": {shown}{more}" if shown else "") + in_sample)
            lines.append(f"| {est} | {kind} | {shown_thr} | {how} | " + " | ".join(cells) + " |")
    hours = results["free_hours"]
    lines += ["", f"The thresholds rest on {hours * 3600:.1f} s of collision-free motion ({', '.join(results['free_logs'])}): "
              f"zero alarms there bound the false-alarm rate only below {3.0 / hours:.0f} per hour (95 %, Poisson), so "
              "the target is reached by extrapolating the tail of the residual's excursions (see impactid.tuning), not "
              "by counting.  The detections on those logs themselves are in-sample: while the target allows less than "
              "one alarm in that time, no threshold is below the largest excursion of the data it was tuned on, so "
              "they cannot show a false alarm; only a log the thresholds have not seen can (replay one half of a "
              "free log with --free set to the other)."]
    statics = [(est, name, d["static_check"]) for est, e in results["per_estimator"].items()
               for name, d in e["logs"].items() if d["static_check"]]
    if statics:
        lines += ["", "### At rest: each residual against the direct static estimate g(q) - tau_m", "",
                  "Delayed by the estimator's declared delay; the at-rest floor is the static estimate's own spread "
                  "from one sample to the next (p95 of |Δd| / √2: the measured torque's noise); within: a difference "
                  "of at most twice that floor (each estimate within one floor of the truth).", "",
                  "| estimator | log | difference p95 (N m) | at-rest floor p95 (N m) | within |", "|---|---|---|---|---|"]
        for est, name, s in statics:
            lines.append(f"| {est} | {name} | {row(s['diff_p95'])} | {row(s['floor_p95'])} | "
                         f"{'yes' if s['within_floor'] else 'no'} |")
    if figures:
        lines.append("")
        for title, rel in figures.items():
            lines.append(f"![{title}]({rel})")
    return "\n".join(lines) + "\n"


def draw(results: dict[str, Any], folder: Any) -> dict[str, str]:
    from impactid.report import figures

    paths: dict[str, str] = {}
    for est, traces in results["traces"].items():
        for name, tr in traces.items():
            if name == "_static":
                continue
            rel = f"figures/replay_free_{est}.png"
            figures.replay_free(tr, results["per_estimator"][est]["thresholds"], folder.path(rel),
                                f"{est} on {name}: free-motion residual, nominal vs fitted friction")
            paths[f"{est}: free-motion residual"] = rel
            break
        for name, tr in traces.get("_static", {}).items():
            rel = f"figures/replay_static_{est}.png"
            figures.replay_static(tr, folder.path(rel), f"{est} on {name}: residual vs direct static estimate")
            paths[f"{est}: at rest vs static estimate"] = rel
    return paths
