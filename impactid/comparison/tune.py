"""``impactid tune``: the trade-off between missed impacts, delay and false alarms, and thresholds that meet a
target.

From collision-free runs (simulated from a scenario set, or a robot's own logs) and simulated impact runs,
per estimator (nominal model):

* the **operating curve**: the thresholds scaled by s over a grid around the target's, and at each s the
  detection rate over the impact runs (k/n, Clopper-Pearson 95 %), the median and p95 detection delay, and
  the false alarms per hour counted on the collision-free motion (exact Poisson 95 %);
* **thresholds for the target**: ``--false-alarms-per-hour X`` (default 1) through
  :func:`impactid.tuning.threshold_for_rate` (counted where the motion is long enough, else extrapolated
  from the excursions' tail, and said so), or ``--max-delay-ms Y``: the highest thresholds on the curve
  whose median delay stays within Y;
* the same for a **speed/acceleration band** (:class:`impactid.tuning.ThresholdBand`), and whether it beats
  the constant thresholds at the same target (more impacts detected, or sooner).

Writes ``thresholds.json`` (``identify --thresholds`` and ``bench --thresholds`` read it), ``tune.json``,
``tune.md`` and ``figures/operating_curves.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from typing import Any, Sequence

import numpy as np

SCALES = tuple(float(x) for x in np.round(np.geomspace(0.5, 3.0, 13), 4))
"""Threshold factors of the operating curve (1 is the target's thresholds).  Far below 1 the detector is
in alarm most of the time, so alarms merge into few long events and impacts start inside them (they count
as missed): the curve is only meaningful where alarms are rare."""
FREE_RUN_S = 30.0
"""Length of one simulated collision-free run, s."""
DETECT_WINDOW_S = 0.5
"""A detection counts for an impact when it comes within the contact or this long after it, s."""


def _run(task: Any) -> dict[str, Any]:
    """Simulate one run of the tune (picklable): residuals of every estimator of the set (nominal model)."""
    from impactid.comparison.runner import _scenario_and_model, guarded_run
    from impactid.plant import simulate

    scenario, noise_rng, nominal = _scenario_and_model(task)
    log = simulate(scenario, noise_rng)
    measured = log.without_truth().readonly()
    out: dict[str, Any] = {"kind": task.kind, "dt": log.dt, "qd": np.asarray(log.qd, dtype=np.float32), "residuals": {},
                           "failed": {}, "impact": scenario.impacts[0].to_dict() if scenario.impacts else None,
                           "t0": float(log.t[0])}
    for spec, variant, label in task.scenario_set.labels():
        if variant != "nominal":
            continue
        _, residual, reason = guarded_run(spec.id, spec.kwargs, nominal, measured, task.time_limit_s)
        if reason is not None:
            out["failed"][label] = reason
        else:
            out["residuals"][label] = residual
    return out


def _events(residual: np.ndarray, thresholds: np.ndarray, dt: float) -> list[Any]:
    from impactid.identification.detect import DetectorConfig, detect

    return detect(residual, thresholds, dt, DetectorConfig())


def _point(free: list[dict[str, Any]], impacts: list[dict[str, Any]], label: str, thresholds_of: Any) -> dict[str, Any]:
    """Detection, delay and false alarms at the thresholds ``thresholds_of(run)`` (an (m,) or (N, m) array)."""
    from impactid.comparison.metrics import per_hour, rate

    alarms, hours = 0, 0.0
    for run in free:
        alarms += len(_events(run["residuals"][label], thresholds_of(run), run["dt"]))
        hours += run["residuals"][label].shape[0] * run["dt"] / 3600.0
    delays, detected = [], 0
    for run in impacts:
        imp, dt = run["impact"], run["dt"]
        start = imp["t_start"] - run["t0"]
        for e in _events(run["residuals"][label], thresholds_of(run), dt):
            te = e.start * dt
            if start - 1e-9 <= te <= start + imp["duration"] + DETECT_WINDOW_S:
                detected += 1
                delays.append(1e3 * (te - start))
                break
    d = np.asarray(delays)
    return {"detection": rate(detected, len(impacts)), "false_alarms": per_hour(alarms, hours),
            "delay_ms": {"n": int(d.size), "median": float(np.median(d)) if d.size else None,
                         "p95": float(np.percentile(d, 95)) if d.size else None}}


def tune(runs: Sequence[dict[str, Any]], labels: Sequence[str], target_per_hour: float | None,
         max_delay_ms: float | None) -> dict[str, Any]:
    """Operating curves and target thresholds from simulated (or loaded) runs; see the module docstring."""
    from impactid.tuning import fit_band, threshold_for_rate

    free = [r for r in runs if r["impact"] is None]
    impacts = [r for r in runs if r["impact"] is not None]
    rate_target = target_per_hour if target_per_hour is not None else 1.0
    out: dict[str, Any] = {}
    for label in labels:
        if any(label not in r["residuals"] for r in runs):
            reason = next((r["failed"].get(label) for r in runs if label in r["failed"]), "no residual")
            out[label] = {"failed": reason}
            continue
        dt = free[0]["dt"]
        residuals = [r["residuals"][label] for r in free]
        choices = threshold_for_rate(residuals, dt, rate_target)
        constant = np.array([c.value for c in choices])
        band = fit_band(residuals, [r["qd"] for r in free], dt, rate_target)
        bands = {id(r): band.at(*_features(r)) for r in runs}
        curves: dict[str, list[dict[str, Any]]] = {"constant": [], "band": []}
        for s in SCALES:
            curves["constant"].append({"scale": s, **_point(free, impacts, label, lambda r, s=s: s * constant)})
            curves["band"].append({"scale": s, **_point(free, impacts, label, lambda r, s=s: s * bands[id(r)])})
        chosen = {"constant": 1.0, "band": 1.0}
        if max_delay_ms is not None:
            for kind in chosen:
                ok = [p["scale"] for p in curves[kind] if p["delay_ms"]["median"] is not None
                      and p["delay_ms"]["median"] <= max_delay_ms and p["detection"]["k"] > 0]
                chosen[kind] = max(ok) if ok else min(SCALES)
        at = {kind: _point(free, impacts, label, (lambda r, s=chosen[kind]: s * constant) if kind == "constant"
                           else (lambda r, s=chosen[kind]: s * bands[id(r)])) for kind in chosen}
        better = _better(at["band"], at["constant"])
        out[label] = {
            "constant": (chosen["constant"] * constant).tolist(),
            "constant_methods": [c.method for c in choices],
            "band": replace(band, level=band.level * chosen["band"]).to_dict(),
            "scales": chosen, "at_target": at, "curves": curves, "use": "band" if better else "constant",
            "band_verdict": ("the band detects more impacts, or as many sooner, at the same target"
                             if better else "the band does not beat constant thresholds here"),
        }
    return out


def _features(run: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    from impactid.tuning import motion_features

    return motion_features(np.asarray(run["qd"], dtype=float), run["dt"])


def _better(band: dict[str, Any], constant: dict[str, Any]) -> bool:
    kb, kc = band["detection"]["k"], constant["detection"]["k"]
    if kb != kc:
        return kb > kc
    mb, mc = band["delay_ms"]["median"], constant["delay_ms"]["median"]
    return mb is not None and mc is not None and mb < mc


# ------------------------------------------------------------------------------------------ report
def markdown(results: dict[str, Any]) -> str:
    """The tune report (Markdown)."""
    target = results["target"]
    lines = [f"# Threshold tuning: {results['set']} ({results['robot']}, {results['sensors']} sensors, nominal model)", "",
             f"Target: {target}. {results['impact_runs']} impact runs; {results['free_hours'] * 3600:.0f} s of "
             f"collision-free motion ({'real logs' if results['free_logs'] else 'simulated'}). Rates carry exact 95 % "
             "intervals; with T hours of motion and no alarm the false-alarm rate is only bounded below 3/T per hour.",
             "", "| estimator | thresholds | how | detection | median / p95 delay (ms) | false alarms counted |",
             "|---|---|---|---|---|---|"]
    for label, e in results["estimators"].items():
        if "failed" in e:
            lines.append(f"| {label} | failed: {e['failed']} | | | | |")
            continue
        for kind in ("constant", "band"):
            p = e["at_target"][kind]
            det, fa, d = p["detection"], p["false_alarms"], p["delay_ms"]
            shown = (" / ".join(f"{x:.3g}" for x in e["constant"]) if kind == "constant" else
                     "at rest " + " / ".join(f"{lv * b:.3g}" for lv, b in zip(e["band"]["level"], e["band"]["base"])))
            how = ", ".join(sorted(set(e["constant_methods"]))) if kind == "constant" else ", ".join(sorted(set(e["band"]["methods"])))
            delay = "–" if d["median"] is None else f"{d['median']:.1f} / {d['p95']:.1f}"
            lines.append(f"| {label} | {kind}{' (used)' if e['use'] == kind else ''}: {shown} | {how} | "
                         f"{det['k']}/{det['n']} ({100 * det['ci95_low']:.0f}–{100 * det['ci95_high']:.0f} %) | {delay} | "
                         f"{fa['k']} in {fa['hours'] * 3600:.0f} s (≤ {fa['per_hour_ci95_high']:.3g}/h) |")
    lines += ["", "Band against constant thresholds: " + "; ".join(
        f"{label}: {e['band_verdict']}" for label, e in results["estimators"].items() if "failed" not in e) + ".", "",
        "![operating curves](figures/operating_curves.png)", ""]
    return "\n".join(lines)


def _figure(results: dict[str, Any], path: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from impactid.comparison.figures import _save, styles

    labels = [k for k, v in results["estimators"].items() if "failed" not in v]
    style = styles(labels)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for label in labels:
        e = results["estimators"][label]
        for kind, ls in (("constant", "-"), ("band", "--")):
            pts = e["curves"][kind]
            fa = [max(p["false_alarms"]["per_hour"], 0.0) for p in pts]
            upper = [p["false_alarms"]["per_hour_ci95_high"] for p in pts]
            x = [f if f > 0 else u for f, u in zip(fa, upper)]  # no alarm counted: plot the upper bound
            det = [100 * p["detection"]["rate"] for p in pts]
            delay = [p["delay_ms"]["median"] if p["delay_ms"]["median"] is not None else np.nan for p in pts]
            name = f"{label} ({kind})"
            axes[0].plot(x, det, ls=ls, color=style[label]["color"], marker=".", label=name)
            axes[1].plot(x, delay, ls=ls, color=style[label]["color"], marker=".", label=name)
    for ax, ylabel in zip(axes, ("impacts detected [%]", "median detection delay [ms]")):
        ax.set_xscale("log")
        ax.set_xlabel("false alarms / h (counted; where none: its 95 % bound)", fontsize=8)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    finite = [p["delay_ms"]["median"] for e in results["estimators"].values() if "failed" not in e
              for kind in ("constant", "band") for p in e["curves"][kind] if p["delay_ms"]["median"] is not None]
    if finite:
        axes[1].set_ylim(0, 1.15 * float(np.percentile(finite, 95)))
    axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    fig.suptitle(f"Operating curves, {results['set']} (solid: constant thresholds, dashed: speed/acceleration band)",
                 fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def thresholds_document(results: dict[str, Any]) -> dict[str, Any]:
    """The thresholds file (``identify --thresholds`` and ``bench --thresholds`` read it)."""
    return {
        "impactid_thresholds": 1, "robot": results["robot"], "set": results["set"], "sensors": results["sensors"],
        "target": results["target"],
        "estimators": {label: {"constant": e["constant"], "band": e["band"], "use": e["use"]}
                       for label, e in results["estimators"].items() if "failed" not in e},
    }


# ------------------------------------------------------------------------------------------- CLI
def tune_command(args: argparse.Namespace) -> int:
    """``impactid tune``: see the module docstring."""
    from impactid.cli import CliError
    from impactid.cli.commands import _seed
    from impactid.comparison.bench import default_workers
    from impactid.comparison.executors import Executor
    from impactid.comparison.runner import Task
    from impactid.comparison.scenarios import load_config, preset
    from impactid.outputs import OutputFolder, check_output_folder

    target, max_delay = args.false_alarms_per_hour, args.max_delay_ms
    for value, flag in ((target, "--false-alarms-per-hour"), (max_delay, "--max-delay-ms"), (args.free_hours, "--free-hours")):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise CliError(f"{flag} must be a positive finite number")
    if args.free_hours > 10:
        raise CliError("--free-hours must be at most 10 (a longer tune is a sweep)")
    if not 1 <= args.impact_runs <= 10_000:
        raise CliError("--impact-runs must be 1..10000")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise CliError(f"--workers must be 1..256, got {args.workers}")
    seed = _seed(args.seed)
    out_dir = check_output_folder(args.out)
    s = load_config(args.config)[0] if args.config else preset(args.preset)
    real_free = None
    if args.free_logs:
        real_free = _free_logs(args, s)
    t0 = time.perf_counter()
    n_free = 0 if real_free else max(1, int(math.ceil(args.free_hours * 3600 / FREE_RUN_S)))
    sset = replace(s, free_run_s=FREE_RUN_S)
    tasks = ([Task(0, sset, "free", k, seed) for k in range(n_free)]
             + [Task(0, sset, "impact", k, seed) for k in range(args.impact_runs)])
    with Executor("local", args.workers or default_workers()) as executor:
        runs = [r for r in executor.map(_run, tasks, "tune runs") if r is not None]
    if real_free:
        runs = real_free + [r for r in runs if r["impact"] is not None]
    labels = [label for _, variant, label in s.labels() if variant == "nominal"]
    described = f"{max_delay:g} ms median delay" if max_delay is not None else f"{target or 1.0:g} false alarm(s) per hour"
    free_runs = [r for r in runs if r["impact"] is None]
    results = {
        "set": s.name, "robot": s.robot, "sensors": s.sensors, "target": described, "seed": seed,
        "impact_runs": sum(r["impact"] is not None for r in runs), "free_logs": [str(p) for p in args.free_logs or []],
        "free_hours": sum(next(iter(r["residuals"].values())).shape[0] * r["dt"] for r in free_runs if r["residuals"]) / 3600,
        "estimators": tune(runs, labels, target, max_delay),
    }
    results["wall_s"] = time.perf_counter() - t0
    with OutputFolder(out_dir, "tune") as folder:
        _figure(results, folder.path("figures/operating_curves.png"))
        folder.write_text("tune.md", markdown(results))
        folder.write_text("tune.json", json.dumps(results, indent=1, sort_keys=True, allow_nan=False) + "\n")
        folder.write_text("thresholds.json", json.dumps(thresholds_document(results), indent=1, sort_keys=True) + "\n")
        folder.commit()
    print(f"tuned {len(labels)} estimator(s) on {s.name} for {described} in {results['wall_s']:.0f} s "
          f"({results['impact_runs']} impact runs, {results['free_hours'] * 3600:.0f} s collision-free)")
    for label, e in results["estimators"].items():
        if "failed" in e:
            print(f"  {label:<20} failed: {e['failed']}")
            continue
        for kind in ("constant", "band"):
            p = e["at_target"][kind]
            det, fa, d = p["detection"], p["false_alarms"], p["delay_ms"]
            delay = "–" if d["median"] is None else f"{d['median']:.1f} ms"
            print(f"  {label:<20} {kind:<8} detection {det['k']}/{det['n']} ({100 * det['ci95_low']:.0f}-"
                  f"{100 * det['ci95_high']:.0f} %), median delay {delay}, false alarms {fa['k']} counted "
                  f"(95 % up to {fa['per_hour_ci95_high']:.3g}/h){'  <- used' if e['use'] == kind else ''}")
    print(f"wrote {out_dir}/thresholds.json (identify/bench --thresholds), tune.md, tune.json, figures/")
    return 0


def _free_logs(args: argparse.Namespace, s: Any) -> list[dict[str, Any]]:
    """Real collision-free logs as tune runs: every estimator of the set, the robot's nominal model."""
    from impactid.cli import CliError
    from impactid.cli.commands import _prepare, _robot_for, load_log
    from impactid.comparison.runner import guarded_run

    out = []
    for path in args.free_logs:
        log = load_log(path, args, args.robot or s.robot)
        spec = _robot_for(args, log)
        if spec.name != s.robot:
            raise CliError(f"{path}: recorded on {spec.name}, but the scenario set {s.name!r} runs {s.robot}")
        model = spec.model()
        log, _ = _prepare(log, spec, model)
        run: dict[str, Any] = {"kind": "free", "dt": log.dt, "qd": log.qd, "residuals": {}, "failed": {}, "impact": None,
                               "t0": float(log.t[0])}
        for est, variant, label in s.labels():
            if variant == "nominal":
                _, residual, reason = guarded_run(est.id, est.kwargs, model, log.readonly(), 600.0)
                (run["failed"].__setitem__(label, reason) if reason else run["residuals"].__setitem__(label, residual))
        out.append(run)
    return out


__all__ = ["SCALES", "markdown", "thresholds_document", "tune", "tune_command"]
