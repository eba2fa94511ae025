"""What real data can show: ``impactid replay`` runs every estimator over a robot's own logs.

Real logs have no ground truth, so replay reports what they can tell:

* **the free-motion floor** of each estimator's residual per joint (p50 / p95 / max of |r|) on a
  collision-free log, with the nominal model and with joint friction fitted on the same log's first half
  (the floors are taken on the held-out second half, both models on the same samples);
* **the share of the residual that friction explains** there: 1 - sum r_f^2 / sum r^2 per joint;
* **the thresholds a target false-alarm rate needs** (:func:`impactid.tuning.threshold_for_rate`: counted
  when the collision-free time allows, else extrapolated from the tail of the excursions, and said so);
* **the detections** of every log at those thresholds, with time (the log's clock), isolated link and
  peak residual per joint, through the same shared stage as ``identify`` -- at constant thresholds and at
  a speed-dependent band (:class:`impactid.tuning.ThresholdBand`, tight at rest, wider in fast motion)
  tuned to the same target;
* for a log at rest (|q_dot| < :data:`STATIC_QD` nearly everywhere) **the direct static estimate**
  g(q) - tau_m beside each estimator's residual: at rest every estimator must agree with it to within
  its own free-motion floor.

The results go to ``replay.json``, a Markdown section ``replay.md`` and figures, in an output folder.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from impactid.log import Log

DEFAULT_ESTIMATORS = ("direct", "momentum", "kalman")
STATIC_QD = 0.02
"""Largest |q_dot| (rad/s, 99th percentile over the log) of a log that counts as holding still."""
SETTLE_S = 0.5
"""Start of a log skipped when comparing residuals (the observers settle from rest)."""


@dataclass(frozen=True)
class NamedLog:
    """A log and the name it was given on the command line."""

    name: str
    log: Log


def _floors(r: np.ndarray) -> dict[str, list[float]]:
    mag = np.abs(r)
    return {"p50": np.percentile(mag, 50, axis=0).tolist(), "p95": np.percentile(mag, 95, axis=0).tolist(),
            "max": mag.max(axis=0).tolist()}


def _residual(estimator_id: str, model: Any, log: Log) -> np.ndarray:
    from impactid.estimators import make

    est = make(estimator_id)
    r = est.reset(model, log.dt).run(log.readonly())
    return np.asarray(r[:, :log.n_joints], dtype=float)


def fit_friction(free: Sequence[Log], model: Any) -> tuple[Any, dict[str, Any]]:
    """Joint friction fitted on the first half of each collision-free log (rigid body kept nominal)."""
    from impactid.calibration import CalibrationError, calibrate

    halves = [log.slice(0, log.n_samples // 2) for log in free]
    window = max(0.05, 5 * free[0].dt)
    try:
        result = calibrate(halves, model, window_s=window, fit="friction")
    except CalibrationError as exc:
        return None, {"fitted": False, "reason": str(exc)}
    f = result.model.friction
    return result.model, {
        "fitted": True, "window_s": window, "viscous": list(f.viscous), "coulomb": list(f.coulomb),
        "smoothing": f.smoothing, "not_determined": [k for k in result.kept_nominal if k.startswith(("fv", "fc"))],
    }


def replay(logs: Sequence[NamedLog], free: Sequence[NamedLog], spec: Any, model: Any,
           estimators: Sequence[str] = DEFAULT_ESTIMATORS, target_per_hour: float = 1.0) -> dict[str, Any]:
    """Replay ``logs`` (uniformly sampled) through ``estimators``; ``free`` logs set floors and thresholds.

    Returns
    -------
    dict
        JSON-ready results (see the module docstring); the residual traces the figures need are under
        ``"traces"`` (dropped before writing replay.json).
    """
    from impactid.identification import identify_log
    from impactid.tuning import fit_band, threshold_for_rate

    fitted, friction_info = fit_friction([f.log for f in free], model)
    out: dict[str, Any] = {
        "robot": spec.name, "model": model.source, "estimators": list(estimators),
        "target_false_alarms_per_hour": target_per_hour,
        "free_logs": [f.name for f in free], "logs": [], "friction": friction_info,
        "free_hours": sum(f.log.n_samples * f.log.dt for f in free) / 3600.0, "per_estimator": {}, "traces": {},
    }
    for est in estimators:
        entry: dict[str, Any] = {}
        held_nominal, held_fitted, whole = [], [], []
        for f in free:
            log = f.log
            half = log.n_samples // 2
            r0 = _residual(est, model, log)
            held_nominal.append(r0[half:])
            if fitted is not None:
                rf = _residual(est, fitted, log)
                held_fitted.append(rf[half:])
                whole.append(rf)
            else:
                whole.append(r0)
            out["traces"].setdefault(est, {})[f.name] = {
                "t": log.t, "nominal": r0, "fitted": None if fitted is None else rf, "half": half}
        hn = np.vstack(held_nominal)
        entry["floor_nominal"] = _floors(hn)
        if held_fitted:
            hf = np.vstack(held_fitted)
            entry["floor_friction"] = _floors(hf)
            entry["friction_explains"] = (1.0 - (hf**2).sum(axis=0) / np.maximum((hn**2).sum(axis=0), 1e-300)).tolist()
        use = fitted if fitted is not None else model
        dt = free[0].log.dt
        choices = threshold_for_rate(whole, dt, target_per_hour)
        thresholds = np.array([c.value for c in choices])
        band = fit_band(whole, [f.log.qd for f in free], dt, target_per_hour)
        entry["thresholds"] = thresholds.tolist()
        entry["threshold_method"] = sorted({c.method for c in choices})
        entry["threshold_choices"] = [c.to_dict() for c in choices]
        entry["band"] = band.to_dict()
        entry["threshold_model"] = "nominal + fitted friction" if fitted is not None else use.source
        entry["logs"] = {}
        for item in logs:
            log = item.log
            found = {kind: identify_log(log, _make(est), use, thresholds=thr)
                     for kind, thr in (("constant", thresholds), ("band", band))}
            record: dict[str, Any] = {"duration_s": float(log.t[-1] - log.t[0]),
                                      "glitches": len(found["constant"].glitches)}
            for kind, result in found.items():
                events = []
                for event in result.collisions:
                    d = event.to_dict(planar=spec.planar)
                    window = d.get("window_s") or [d.get("t_detect"), d.get("t_detect")]
                    mask = (log.t >= window[0]) & (log.t <= window[1])
                    peak = np.abs(result.residual[mask, :log.n_joints]).max(axis=0) if mask.any() else np.zeros(log.n_joints)
                    events.append({"t_detect": d.get("t_detect"), "link": d.get("link"), "status": d.get("status"),
                                   "window_s": window, "peak_residual": peak.tolist()})
                record[kind] = {"n_detections": len(events), "detections": events}
            result = found["constant"]
            static = None
            if np.percentile(np.abs(log.qd), 99) < STATIC_QD:
                direct = model.gravity_torque(log.q) - log.tau_m  # at rest: tau_ext = g(q) - tau_m
                settle = log.t >= log.t[0] + max(SETTLE_S, 5 * _make(est).reset(use, log.dt).residual_delay())
                diff = np.abs(result.residual[settle, :log.n_joints] - direct[settle])
                floor = np.asarray(entry["floor_nominal"]["p95"])
                static = {"diff_p95": np.percentile(diff, 95, axis=0).tolist(), "diff_max": diff.max(axis=0).tolist(),
                          "floor_p95": floor.tolist(),
                          "within_floor": bool(np.all(np.percentile(diff, 95, axis=0) <= floor))}
                out["traces"][est].setdefault("_static", {})[item.name] = {
                    "t": log.t, "residual": result.residual[:, :log.n_joints], "direct": direct,
                    "band": found["band"].thresholds[:, :log.n_joints] if found["band"].thresholds.ndim == 2 else None,
                    "detections": [ev["window_s"] for ev in record["band"]["detections"]]}
            record["static_check"] = static
            entry["logs"][item.name] = record
        out["per_estimator"][est] = entry
    for item in logs:
        out["logs"].append({"name": item.name, "n_samples": item.log.n_samples, "dt": item.log.dt,
                            "t_start": float(item.log.t[0]), "t_end": float(item.log.t[-1]),
                            "static": bool(np.percentile(np.abs(item.log.qd), 99) < STATIC_QD), "meta": item.log.meta})
    return out


def _make(estimator_id: str) -> Any:
    from impactid.estimators import make

    return make(estimator_id)


# ------------------------------------------------------------------------------------------ report
def _row(values: Sequence[float], digits: int = 2) -> str:
    return " / ".join(f"{v:.{digits}f}" for v in values)


def markdown(results: dict[str, Any], figures: dict[str, str]) -> str:
    """The replay report section (Markdown)."""
    lines = [f"## Real data: {results['robot']} ({', '.join(x['name'] for x in results['logs'])})", ""]
    fr = results["friction"]
    lines.append(f"Model: {results['model']}. Collision-free log(s) for floors and thresholds: "
                 f"{', '.join(results['free_logs'])} ({results['free_hours'] * 3600:.1f} s).")
    if fr["fitted"]:
        lines.append(f"Friction fitted on the first half of each collision-free log (rigid body nominal): viscous "
                     f"{_row(fr['viscous'])} N m s/rad, Coulomb {_row(fr['coulomb'])} N m"
                     + (f"; not determined by the data (left at 0): {', '.join(fr['not_determined'])}"
                        if fr["not_determined"] else "") + ".")
    else:
        lines.append(f"Friction could not be fitted: {fr['reason']}")
    lines += ["", "### Free-motion residual floor per joint (held-out second half, N m)", "",
              "| estimator | model | p50 | p95 | max | friction explains |", "|---|---|---|---|---|---|"]
    for est, e in results["per_estimator"].items():
        lines.append(f"| {est} | nominal | {_row(e['floor_nominal']['p50'])} | {_row(e['floor_nominal']['p95'])} | "
                     f"{_row(e['floor_nominal']['max'])} | |")
        if "floor_friction" in e:
            share = " / ".join(f"{100 * x:.0f} %" for x in e["friction_explains"])
            lines.append(f"| {est} | + friction | {_row(e['floor_friction']['p50'])} | {_row(e['floor_friction']['p95'])} | "
                         f"{_row(e['floor_friction']['max'])} | {share} |")
    target = results["target_false_alarms_per_hour"]
    lines += ["", f"### Thresholds for {target:g} false alarm(s) per hour and the detections they give", "",
              "| estimator | thresholds | N m (band: at rest / at 1 rad/s) | how | "
              + " | ".join(f"{x['name']}" for x in results["logs"]) + " |",
              "|---|---|---|---|" + "---|" * len(results["logs"])]
    for est, e in results["per_estimator"].items():
        band = e["band"]
        rest = [lv * b for lv, b in zip(band["level"], band["base"])]
        fast = [lv * (b + k) for lv, b, k in zip(band["level"], band["base"], band["speed"])]
        for kind, shown_thr, how in (("constant", _row(e["thresholds"], 1), ", ".join(e["threshold_method"])),
                                     ("band", f"{_row(rest, 1)} / {_row(fast, 1)}", ", ".join(sorted(set(band["methods"]))))):
            cells = []
            for x in results["logs"]:
                d = e["logs"][x["name"]][kind]
                shown = "; ".join(f"{ev['t_detect']:.2f} s link {ev['link']}" for ev in d["detections"][:4])
                more = f" (+{d['n_detections'] - 4})" if d["n_detections"] > 4 else ""
                cells.append(f"{d['n_detections']}" + (f": {shown}{more}" if shown else ""))
            lines.append(f"| {est} | {kind} | {shown_thr} | {how} | " + " | ".join(cells) + " |")
    hours = results["free_hours"]
    lines += ["", f"The thresholds rest on {hours * 3600:.1f} s of collision-free motion: zero alarms there bound the "
              f"false-alarm rate only below {3.0 / hours:.0f} per hour (95 %, Poisson), so the target is reached by "
              "extrapolating the tail of the residual's excursions (see impactid.tuning), not by counting."]
    statics = [(est, name, d["static_check"]) for est, e in results["per_estimator"].items()
               for name, d in e["logs"].items() if d["static_check"]]
    if statics:
        lines += ["", "### At rest: each residual against the direct static estimate g(q) - tau_m", "",
                  "| estimator | log | difference p95 (N m) | its floor p95 (N m) | within |", "|---|---|---|---|---|"]
        for est, name, s in statics:
            lines.append(f"| {est} | {name} | {_row(s['diff_p95'])} | {_row(s['floor_p95'])} | "
                         f"{'yes' if s['within_floor'] else 'no'} |")
    if figures:
        lines.append("")
        for title, rel in figures.items():
            lines.append(f"![{title}]({rel})")
    return "\n".join(lines) + "\n"


def _draw(results: dict[str, Any], folder: Any) -> dict[str, str]:
    from impactid.comparison import figures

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


def _jsonable(results: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in results.items() if k != "traces"}


# ------------------------------------------------------------------------------------------- CLI
def replay_command(args: argparse.Namespace) -> int:
    """``impactid replay``: see the module docstring."""
    from impactid.cli import CliError
    from impactid.cli.commands import _json, _model, _prepare, _robot_for, load_log
    from impactid.estimators import get_class
    from impactid.outputs import OutputFolder, check_output_folder

    target = args.false_alarms_per_hour
    if not (math.isfinite(target) and target > 0):
        raise CliError("--false-alarms-per-hour must be a positive finite number")
    out_dir = check_output_folder(args.out) if args.out else None
    estimators = tuple(args.estimator or DEFAULT_ESTIMATORS)
    for est in estimators:
        get_class(est)
    loaded = [NamedLog(Path(p).name, load_log(p, args, args.robot)) for p in args.logs]
    extra = [NamedLog(Path(p).name, load_log(p, args, args.robot)) for p in (args.free or [])]
    spec = _robot_for(args, loaded[0].log)
    model = _model(args, spec)
    prepared = [NamedLog(x.name, _prepare(x.log, spec, model)[0]) for x in loaded]
    free = [NamedLog(x.name, _prepare(x.log, spec, model)[0]) for x in extra] or prepared[:1]
    if len({x.name for x in prepared}) != len(prepared):
        raise CliError("two logs have the same file name; rename one")
    results = replay(prepared, free, spec, model, estimators, target)
    if out_dir is not None:
        with OutputFolder(out_dir, "replay") as folder:
            figs = _draw(results, folder)
            folder.write_text("replay.md", markdown(results, figs))
            folder.write_text("replay.json", json.dumps(_jsonable(results), indent=1, sort_keys=True, allow_nan=False) + "\n")
            folder.commit()
    if args.json:
        print(_json(_jsonable(results)))
        return 0
    print(f"replay of {len(prepared)} log(s) on {spec.name}, model {model.source}; floors and thresholds from "
          f"{', '.join(results['free_logs'])} ({results['free_hours'] * 3600:.1f} s collision-free)")
    fr = results["friction"]
    print("  friction fitted on the first half: " + (
        f"viscous {_row(fr['viscous'])}, Coulomb {_row(fr['coulomb'])}" if fr["fitted"] else fr["reason"]))
    for est, e in results["per_estimator"].items():
        print(f"  {est}:")
        print(f"    floor p95, nominal:        {_row(e['floor_nominal']['p95'])} N m")
        if "floor_friction" in e:
            print(f"    floor p95, with friction:  {_row(e['floor_friction']['p95'])} N m  (friction explains "
                  + " / ".join(f"{100 * x:.0f}%" for x in e["friction_explains"]) + ")")
        print(f"    thresholds for {target:g}/h: {_row(e['thresholds'], 1)} N m ({', '.join(e['threshold_method'])})")
        band = e["band"]
        print(f"    band for {target:g}/h: at rest " + _row([lv * b for lv, b in zip(band["level"], band["base"])], 1)
              + " N m, + " + _row([lv * k for lv, k in zip(band["level"], band["speed"])], 1) + " N m per rad/s, + "
              + _row([lv * k for lv, k in zip(band["level"], band["accel"])], 2) + " N m per rad/s^2")
        for name, d in e["logs"].items():
            for kind in ("constant", "band"):
                found = d[kind]
                shown = ", ".join(f"{ev['t_detect']:.2f} s link {ev['link']}" for ev in found["detections"][:6])
                print(f"    {name}, {kind} thresholds: {found['n_detections']} detection(s)" + (f": {shown}" if shown else "")
                      + (" ..." if found["n_detections"] > 6 else ""))
            if d["static_check"]:
                s = d["static_check"]
                print(f"      at rest vs g(q) - tau_m: p95 difference {_row(s['diff_p95'])} N m "
                      f"({'within' if s['within_floor'] else 'NOT within'} the floor)")
    if out_dir is not None:
        print(f"wrote {out_dir}/replay.md, replay.json and figures/")
    return 0


__all__ = ["DEFAULT_ESTIMATORS", "NamedLog", "fit_friction", "markdown", "replay", "replay_command"]
