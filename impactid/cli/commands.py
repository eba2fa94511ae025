"""The commands of the ``impactid`` command line: argument checks and printing over :mod:`impactid.api`."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from impactid.util.errors import InputError



class CliError(InputError):
    """A command-line argument that cannot be used (one line, exit status 2)."""


def _json(data: Any) -> str:
    """Strict JSON: NaN and infinities become null (never the non-standard NaN/-Infinity tokens)."""
    def clean(x: Any) -> Any:
        if isinstance(x, float):
            return x if math.isfinite(x) else None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if hasattr(x, "tolist"):
            return clean(x.tolist())
        return x

    return json.dumps(clean(data), indent=2, allow_nan=False)


# --------------------------------------------------------------------------------------- simulate
def cmd_simulate(args: argparse.Namespace) -> int:
    """Simulate one scenario run and write its log."""
    from impactid import api

    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise CliError(f"--out {out}: unknown log format {out.suffix!r} (use .csv or .npz)")
    if out.is_dir():
        raise CliError(f"--out {out}: is a folder; give a file name ending in .csv or .npz")
    log, scenario = api.simulate(args.scenario, robot=args.robot, ee=getattr(args, "ee", None), link=args.link,
                                 sensors=args.sensors, seed=args.seed, trajectory=getattr(args, "trajectory", None))
    log.save(out)
    summary = (f"wrote {out}: {log.n_samples} samples at {1 / log.dt:.0f} Hz, {scenario.robot.name}, "
               f"sensors {args.sensors}")
    for imp in scenario.impacts:
        where = f"d={imp.d:.3f} m, angle {imp.angle_deg:.1f} deg" if imp.planar else (
            "point (" + ", ".join(f"{x:.3f}" for x in imp.point) + ") m in the link frame")  # type: ignore[union-attr]
        summary += (f"; impact on link {imp.link} at {where}, |F|={imp.magnitude:.1f} N, {imp.profile} from "
                    f"t={imp.t_start:.3f} s for {imp.duration * 1e3:.0f} ms")
    print(summary)
    return 0


# ------------------------------------------------------------------------------------------ watch
def _json_line(data: Any) -> str:
    """One line of strict JSON (NaN and infinities as null)."""
    return json.dumps(json.loads(_json(data)), separators=(",", ":"), allow_nan=False)


def cmd_watch(args: argparse.Namespace) -> int:
    """Monitor a stream: one JSON line per event the moment it is known, a summary line at the end."""
    import sys

    from impactid import api

    def event(record: dict[str, Any]) -> None:
        print(_json_line(record), flush=True)

    def warning(message: str) -> None:
        print(f"impactid: warning: {message}", file=sys.stderr, flush=True)

    summary = api.watch(args.source, robot=args.robot, ee=getattr(args, "ee", None), estimator=args.estimator,
                        model_file=args.model, thresholds=args.thresholds, threshold_window=args.threshold_window,
                        columns=args.columns, dt=args.dt, udp=args.udp, idle_timeout=args.idle_timeout,
                        realtime=args.realtime, on_event=event, on_warning=warning, identify_in=args.identify_in)
    print(_json_line(summary), flush=True)
    return 130 if summary["interrupted"] else 0


# --------------------------------------------------------------------------------------- identify
def _event_line(event: Any, planar: bool, clock: Any) -> str:
    from impactid.util.clock import describe_time

    head = f"  t = {describe_time(clock, event.t_detect)}  {event.status:<14}"
    if event.status == "glitch":
        return head + f"  {event.reason}"
    parts = [head]
    if event.link is not None:
        parts.append(f"link {event.link}")
    if event.force is not None:
        if planar and event.magnitude_std is not None:
            parts.append(f"|F| = {event.magnitude:.2f} +- {event.magnitude_std:.2f} N at "
                         f"{event.angle_deg:.2f} +- {event.angle_std_deg:.2f} deg")
        elif planar:
            parts.append(f"|F| = {event.magnitude:.2f} N at {event.angle_deg:.2f} deg")
        else:
            parts.append(f"|F| = {event.magnitude:.2f} N, F = ({', '.join(f'{x:.1f}' for x in event.force)}) N")
    if event.d_c is not None:
        parts.append(f"d_c = {event.d_c:.4f}" + (f" +- {event.d_c_std:.4f}" if event.d_c_std is not None else "") + " m")
    if event.point is not None and not planar:
        parts.append("at (" + ", ".join(f"{x:.4f}" for x in event.point) + ") m"
                     + (f" +- {100 * event.spread_m:.1f} cm" if event.spread_m is not None else ""))
    if event.method:
        parts.append(f"[{event.method}]")
    det = getattr(event, "determinability", None)
    if det is not None and not planar:
        parts.append(det.describe())
    line = "  ".join(parts)
    if event.reason:
        line += f"  ({event.reason})"
    return line


def _prior(args: argparse.Namespace) -> Any:
    """The planar prior of --prior-d, --prior-angle and --prior-normal; a refusal names the flag."""
    from impactid.identification import Prior

    for flag, kwargs in (("--prior-d", {"d": args.prior_d}), ("--prior-angle", {"angle_deg": args.prior_angle})):
        try:
            Prior(**kwargs)
        except ValueError as exc:
            raise CliError(f"{flag}: {exc}") from exc
    try:
        return Prior(d=args.prior_d, angle_deg=args.prior_angle, normal=args.prior_normal)
    except ValueError as exc:
        raise CliError(f"--prior-angle, --prior-normal: {exc}") from exc


def _triple(text: str | None, flag: str) -> tuple[float, float, float] | None:
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise CliError(f"{flag} {text!r}: expected three comma-separated numbers") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise CliError(f"{flag} {text!r}: expected three finite comma-separated numbers")
    return values  # type: ignore[return-value]


def _spatial_prior(args: argparse.Namespace) -> Any:
    """The n-DoF prior of ``identify``'s flags, or None when none is given."""
    from impactid.identification import SpatialPrior

    direction = _triple(args.prior_direction, "--prior-direction")
    region = _triple(args.prior_region, "--prior-region")
    if direction is None and args.prior_cone:
        raise CliError("--prior-cone needs --prior-direction")
    if direction is None and region is None and args.prior_link is None:
        return None
    try:
        return SpatialPrior(direction=direction, cone_deg=float(args.prior_cone), link=args.prior_link, region=region,
                            region_radius_m=float(args.prior_radius))
    except ValueError as exc:
        raise CliError(str(exc)) from None


def cmd_identify(args: argparse.Namespace) -> int:
    """Detect, isolate and identify every collision in a log."""
    from impactid import api
    from impactid.estimators import make

    api.check_positive(args.threshold_window, "--threshold-window")
    run = api.open_log(args.log, robot=args.robot, ee=getattr(args, "ee", None), columns=args.columns,
                       topic=args.topic, model_file=args.model)
    log, spec, model, note = run.log, run.robot, run.model, run.note
    estimator = make(args.estimator)
    prior = _prior(args)
    result = api.identify(run, estimator=estimator, threshold_window=args.threshold_window,
                          thresholds=args.thresholds, prior=prior, surface_tolerance_m=args.surface_tolerance,
                          spatial_prior=_spatial_prior(args))
    planar = spec.planar
    first = result.first
    if args.json:
        out = first.to_dict(planar=planar)
        out.update({
            "log": str(args.log), "robot": spec.name, "estimator": estimator.id, "model": model.source,
            "n_samples": log.n_samples, "t_start": float(log.t[0]), "t_end": float(log.t[-1]), "dt": log.dt,
            "resampled": note, "notes": result.notes, "n_events": len(result.collisions),
            "n_glitches": len(result.glitches),
            "events": [e.to_dict(planar=planar) for e in result.events],
        })
        print(_json(out))
        return 0
    from impactid.util.clock import describe_clock

    print(f"{args.log}: {log.n_samples} samples at {1 / log.dt:.0f} Hz, {describe_clock(log.t)}, "
          f"{spec.name}, estimator {estimator.id}, model {model.source}")
    for text in ([note] if note else []) + result.notes:
        print(f"  note: {text}")
    if result.thresholds.ndim == 2:
        print(f"  thresholds: a speed/acceleration band from {args.thresholds}, "
              f"{', '.join(f'{x:.3g}' for x in result.thresholds.min(axis=0))} at the least")
    else:
        print(f"  thresholds: {', '.join(f'{x:.3g}' for x in result.thresholds)}")
    if not result.events:
        print("  no collision detected")
        return 0
    collisions, glitches = len(result.collisions), len(result.glitches)
    print(f"  {collisions} collision event(s)" + (f", {glitches} sensor glitch(es)" if glitches else "") + ":")
    for event in result.events:
        print(_event_line(event, planar, log.t))
    if first.prior:
        print(f"  prior used: {first.prior}")
    return 0


# -------------------------------------------------------------------------------------- calibrate
def cmd_calibrate(args: argparse.Namespace) -> int:
    """Identify the dynamic parameters from collision-free logs and write a model file."""
    from impactid import api
    from impactid.io.log import atomic_write_bytes

    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise CliError(f"--out {out}: the model file must end in .json")
    if out.is_dir():
        raise CliError(f"--out {out}: is a folder")
    api.check_positive(args.window, "--window")
    options = dict(robot=args.robot, ee=getattr(args, "ee", None), columns=args.columns, topic=args.topic)
    runs = api.open_logs(args.logs, model_file=args.model, **options)
    held = api.open_logs(args.validate, model_file=args.model, **options) if args.validate else []
    spec = runs[0].robot
    for run in held:
        if run.robot.name != spec.name:
            raise CliError(f"--validate {run.source}: recorded on {run.robot.name}, the fitted logs on {spec.name}")
    result = api.calibrate(runs, window_s=args.window, friction=not args.no_friction, fit=args.fit,
                           offsets=args.offsets, load_friction=args.load_friction, torque_delay_s=args.torque_delay,
                           torque_bandwidth_hz=args.torque_bandwidth, validate=held, holdout=args.holdout,
                           prior_scale=args.prior_scale)
    notes = {run.source: run.note for run in runs + held if run.note}
    doc = {"model": result.model.to_dict(), "calibration": {**result.to_dict(), "logs": [str(p) for p in args.logs],
                                                            "log_notes": notes}}
    atomic_write_bytes(out, (_json(doc) + "\n").encode())
    for line in calibration_lines(result, spec, notes):
        print(line)
    print(f"wrote {out}")
    return 0


def _joints(values: Any, digits: int = 2) -> str:
    return " / ".join(f"{v:.{digits}f}" for v in values)


def calibration_lines(result: Any, spec: Any, notes: dict[str, str] | None = None, max_rows: int = 60) -> list[str]:
    """What ``impactid calibrate`` prints: the data used, what the data determined, each parameter's posterior
    interval and how far the data moved it, the friction forms, the held-out floors."""
    import numpy as np

    from impactid.calibration.fit import DETERMINED_RATIO, MAX_CONDITION

    lines = [f"calibrated {spec.name} from {result.n_samples} collision-free samples in {result.n_windows} windows "
             f"({result.fit_time_s:.1f} s, --fit {result.fit})"]
    for source, note in (notes or {}).items():
        lines.append(f"  note: {source}: {note}")
    lines.append(f"  each joint's residual level (its weight): {_joints(result.joint_sigma_nm, 3)} N m; fit residual "
                 f"{result.fit_rms_nm:.4g} N m rms")
    if result.weak:
        lines.append(f"  not moving in the data (friction stays at the prior): {', '.join(result.weak)}")
    for note in result.notes:
        lines.append(f"  note: {note}")
    if result.base_names:
        det = result.base_determined
        undetermined = [n for n, d in zip(result.base_names, det) if not d]
        lines.append(f"  the data determined {int(det.sum())} of {len(det)} base parameters (posterior spread <= "
                     f"{DETERMINED_RATIO:g} x the prior's); the other {len(undetermined)} stay near nominal"
                     + (f": {', '.join(undetermined[:8])}{', ...' if len(undetermined) > 8 else ''}" if undetermined else ""))
        cond = result.condition_number
        lines.append(f"  condition number of the base regressor: {cond:.3g}" + (
            f" (above {MAX_CONDITION:g}: the motion excites some directions poorly; the prior carries them)"
            if cond > MAX_CONDITION else ""))
    if result.friction_forms:
        how = " (chosen by held-out error)" if result.selection else ""
        lines.append(f"  friction per joint{how}: {', '.join(result.friction_forms)}")
    lines.append(f"  {'parameter':>14} {'value':>12} {'95 % interval':>27} {'moved':>8} {'data':>6}")
    rows = []
    share, moved = result.data_share, result.moved
    rigid = set(result.model.parameter_names) | {"l1", "l2"}
    for i, name in enumerate(result.names):
        if name in rigid:
            continue
        lo, hi = result.interval(name)
        prior = np.isfinite(moved[i])
        rows.append(f"  {name:>14} {result.values[i]:12.5g} [{lo:12.5g}, {hi:12.5g}] "
                    f"{f'{moved[i]:+.1f} sd' if prior else '':>8} {f'{100 * share[i]:5.0f}%' if prior else '  (no prior)'}")
    if result.base_values is not None:
        z = 1.959963984540054
        for name, v, sd, psd in zip(result.base_names, result.base_values, result.base_std, result.base_prior_std):
            data = 100 * max(0.0, 1.0 - (sd / psd) ** 2) if psd > 0 and np.isfinite(psd) else 100.0
            rows.append(f"  {name:>14} {v:12.5g} [{v - z * sd:12.5g}, {v + z * sd:12.5g}] {'':>8} {data:5.0f}%")
    lines.extend(rows[:max_rows])
    if len(rows) > max_rows:
        lines.append(f"  ... and {len(rows) - max_rows} more (every standard parameter's posterior is in the model file)")
    lines.append("  (moved: how far the data moved it from the prior's mean, in prior deviations; data: the data's share of "
                 "its information)")
    if result.validation is not None:
        v = result.validation
        floors = v.floor_p95_nm
        lines.append(f"  held-out floor per joint (momentum observer p95, N m) on {v.seconds:.1f} s the fit did not see "
                     f"({'; '.join(v.sources)}):")
        lines.append(f"    nominal     {_joints(floors['nominal'])}")
        lines.append(f"    calibrated  {_joints(floors['calibrated'])}  ({_joints(v.ratio)} of nominal)")
        errors = v.model_error_rms_nm
        lines.append(f"  model error rms (0.2 s windows, N m): nominal {_joints(errors['nominal'], 3)}, calibrated "
                     f"{_joints(errors['calibrated'], 3)}")
    if spec.planar:
        lines.append(f"  lengths from the fit: l1 = {result.model.lengths[0]:.5f} m, l2 = {result.model.lengths[1]:.5f} m")
    return lines


# ------------------------------------------------------------------------------------------ excite
def cmd_excite(args: argparse.Namespace) -> int:
    """Write an exciting trajectory for calibration (see impactid.calibration.excitation)."""
    from impactid import api

    out = Path(args.out)
    if out.suffix.lower() != ".csv":
        raise CliError(f"--out {out}: the trajectory file must end in .csv")
    if out.is_dir():
        raise CliError(f"--out {out}: is a folder")
    design = api.excite(robot=args.robot, ee=getattr(args, "ee", None), duration_s=args.duration, rate_hz=args.rate,
                        harmonics=args.harmonics, max_hz=args.max_hz, speed=args.speed, seed=args.seed, out=out)
    lines = design.summary()
    for line in lines:
        print(line)
    print(f"wrote {out}: {design.n_samples(args.rate)} samples at {args.rate:g} Hz (t, q, qd, qdd per joint); run it on "
          f"the robot, record a log, then: impactid calibrate LOG --robot {design.robot} --holdout 0.3")
    return 0


# ------------------------------------------------------------------------------------- estimators
def cmd_estimators(args: argparse.Namespace) -> int:
    """List every registered estimator with its needs, method and hyperparameters."""
    import inspect

    from impactid.estimators import available, get_class

    rows = {}
    for name in available():
        cls = get_class(name)
        sig = inspect.signature(cls.__init__)
        params = {k: (None if p.default is inspect.Parameter.empty else p.default)
                  for k, p in sig.parameters.items() if k != "self"}
        rows[name] = {"class": f"{cls.__module__}:{cls.__name__}", "output": cls.output, "needs": sorted(cls.needs),
                      "uses": sorted(cls.uses), "method": cls.method, "parameters": params}
    if args.json:
        print(_json(rows))
        return 0
    width = max(len(n) for n in rows)
    for name, row in rows.items():
        needs = ", ".join(row["needs"]) + (f" (+{', '.join(row['uses'])} if measured)" if row["uses"] else "")
        print(f"{name:<{width}}  {row['output']:<22}  needs {needs}")
        print(f"{'':<{width}}  {row['method']}")
        params = ", ".join(f"{k}={v!r}" for k, v in row["parameters"].items()) or "no hyperparameters"
        print(f"{'':<{width}}  {params}")
    return 0


def cmd_robots(args: argparse.Namespace) -> int:
    """List the robots known by name."""
    from impactid.plant.presets import plant_preset
    from impactid.robots import available

    rows = {spec.name: {**spec.to_dict(), "realistic_plant": list(plant_preset("realistic", spec).sources)}
            for spec in available()}
    if args.json:
        print(_json(rows))
        return 0
    width = max(len(n) for n in rows)
    for name, row in rows.items():
        print(f"{name:<{width}}  {row['dof']} DoF  {row['sensing']:<13}  {row['description']}")
        print(f"{'':<{width}}  source: {row['source']}; licence: {row['licence']}")
        for line in row["realistic_plant"]:
            print(f"{'':<{width}}  realistic plant: {line}")
    return 0


# ------------------------------------------------------------------------------------------ speed
def _one_line_text(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def cmd_speed(args: argparse.Namespace) -> int:
    """Time every estimator on a 10 s, 1 kHz log, and the 3-D localization of an event."""
    from impactid.comparison.speed import measure_compiled_steps, measure_localization, measure_monitor, measure_speed
    from impactid.estimators import available, get_class
    from impactid.robots import get_robot

    if not 1 <= args.repeats <= 100:
        raise CliError(f"--repeats must be 1..100, got {args.repeats}")
    spec = get_robot(args.robot or "planar3", getattr(args, "ee", None))
    names = args.estimator or list(available())
    for name in names:
        get_class(name)  # fail early, in one line, on an unknown id
    results: dict[str, Any] = {"robot": spec.name, "estimators": measure_speed(
        [(name, name, {}) for name in names], repeats=args.repeats, robot=spec.name)}
    results["compiled_steps"] = measure_compiled_steps(spec.name, repeats=args.repeats)
    try:
        results["monitor"] = measure_monitor(spec.name, repeats=args.repeats)
    except Exception as exc:  # noqa: BLE001 - a robot whose impact cannot be simulated is timed without it
        results["monitor"] = {"notes": [f"no Monitor.step timing: {_one_line_text(exc)}"]}
    if not spec.planar:
        results["localization"] = measure_localization(spec.name, repeats=args.repeats)
    if args.json:
        print(_json(results))
        return 0
    print(f"{spec.name}: {'estimator':<16} {'update p50 (us)':>16} {'p99 (us)':>10} {'mean (us)':>10} "
          f"{'batch (us/sample)':>18} {'numpy reference':>16}")
    for name, row in results["estimators"].items():
        ref = row.get("reference_us_per_sample")
        print(f"{'':<{len(spec.name) + 1}} {name:<16} {row['update_p50_us']:>16.2f} {row['update_p99_us']:>10.2f} "
              f"{row['update_us']:>10.2f} {row['batch_us_per_sample']:>18.3f} {'' if ref is None else f'{ref:.3f}':>16}")
    if results["compiled_steps"]:
        print("  compiled steps inside a compiled loop (no Python call): " + ", ".join(
            f"{name} {row['step_ns'] / 1e3:.2f} us" for name, row in results["compiled_steps"].items()))
    mon = results["monitor"]
    if "step_p50_us" in mon:
        ident = "" if mon["identify_step_ms"] is None else f"; a step that identifies an event: {mon['identify_step_ms']:.1f} ms"
        print(f"  Monitor.step ({mon['estimator']}, detection and isolation): p50 {mon['step_p50_us']:.2f} us, p99 "
              f"{mon['step_p99_us']:.2f} us, max {mon['step_max_us']:.1f} us over {mon['n_steps']} steps{ident}")
    else:
        print("  " + "; ".join(mon["notes"]))
    if "localization" in results:
        loc = results["localization"]
        parts = []
        if loc["line_of_action_ms"] is not None:
            parts.append(f"line of action: {loc['line_of_action_ms']:.3f} ms per event")
        if loc["cpf_tick_ms"] is not None:
            parts.append(f"contact particle filter: {loc['cpf_tick_ms']:.3f} ms per tick with {loc['particles']:.0f} "
                         f"particles ({loc['cpf_event_ms']:.1f} ms per event)")
        if loc.get("locate_event_ms") is not None:
            parts.append(f"a whole event located: {loc['locate_event_ms']:.1f} ms")
        print("  " + "; ".join(parts + loc["notes"]))
    return 0


# ------------------------------------------------------------------------------------------ bench
def cmd_bench(args: argparse.Namespace) -> int:
    """Run every estimator over the scenario sets and write results, Table 3 and the report."""
    from impactid import api

    out = args.out or api.default_bench_out(args.preset, args.config)
    results = api.bench(out, config=args.config, presets=args.preset, seed=args.seed, quick=args.quick,
                        workers=args.workers, executor=args.executor, scheduler=args.scheduler,
                        time_limit_s=args.time_limit, model_file=args.model, thresholds_file=args.thresholds)
    for name, sc in results["scenarios"].items():
        print(f"{name}: {sc['runs']['impact']} impact runs, {sc['runs']['free']} collision-free "
              f"({sc['free_motion_hours']:.3g} h of motion)")
        for label, m in sc["estimators"].items():
            if m.get("failed"):
                print(f"  {label:<22} failed: {m['failed']}")
                continue
            det, fa = m["detection"], m["false_alarms"]
            f = m.get("force_error_n") or m.get("force_error_pct") or {"n": 0}
            unit = "N" if "force_error_n" in m else "%"
            force = "" if not f.get("n") else f", |F| {f['mean']:+.2f} (band95 {f['band95']:.2f}) {unit}"
            print(f"  {label:<22} detection {det['k']}/{det['n']}, false alarms {fa['k']} "
                  f"({fa['per_hour']:.3g}/h, 95 % up to {fa['per_hour_ci95_high']:.3g}/h){force}")
    from impactid.report.render import plugin_warnings

    for line in plugin_warnings(results):
        print(f"warning: {line}")
    timing = results["timing"]
    print(f"wrote {out}/results.json, table3.md, report.md, report.html in {timing['wall_s']:.0f} s "
          f"(" + ", ".join(f"{k} {v:.0f} s" for k, v in timing["phases_s"].items()) + "; the simulation alone "
          f"{timing['simulation_only_s']:.0f} s on {timing['workers']} worker(s): the wall is "
          f"{timing['wall_s'] / max(timing['simulation_only_s'], 1e-9):.2f}x it)")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Re-render the report of a benchmark folder from its results.json."""
    from impactid import api

    api.render_report(args.folder)
    print(f"rendered {args.folder}/table3.md, report.md, report.html from results.json")
    return 0


# ----------------------------------------------------------------------------------------- replay
def _row(values: Any, digits: int = 2) -> str:
    return " / ".join(f"{v:.{digits}f}" for v in values)


def cmd_replay(args: argparse.Namespace) -> int:
    """Replay real logs through every estimator (see impactid.comparison.replay)."""
    from impactid import api

    results = api.replay(args.logs, free=args.free or (), robot=args.robot, ee=getattr(args, "ee", None),
                         columns=args.columns, topic=args.topic, model_file=args.model, estimators=args.estimator,
                         false_alarms_per_hour=args.false_alarms_per_hour, out=args.out)
    if args.json:
        print(_json(results))
        return 0
    from impactid.report.replay import clocks, explained
    from impactid.util.clock import describe_time

    target = args.false_alarms_per_hour
    starts = {x["name"]: [x["t_start"]] for x in results["logs"]}
    print(f"replay of {len(results['logs'])} log(s) on {results['robot']}, model {results['model']}; floors and "
          f"thresholds from {', '.join(results['free_logs'])} ({results['free_hours'] * 3600:.1f} s collision-free)")
    for line in clocks(results):
        print(f"  {line}")
    fr = results["friction"]
    print("  friction fitted on the first half: " + (
        f"viscous {_row(fr['viscous'])}, Coulomb {_row(fr['coulomb'])}" if fr["fitted"] else fr["reason"]))
    for est, e in results["per_estimator"].items():
        print(f"  {est}:")
        print(f"    floor p95, nominal:        {_row(e['floor_nominal']['p95'])} N m")
        if "floor_friction" in e:
            print(f"    floor p95, with friction:  {_row(e['floor_friction']['p95'])} N m  (friction explains "
                  + " / ".join(explained(e)) + ")")
        print(f"    thresholds for {target:g}/h: {_row(e['thresholds'], 1)} N m ({', '.join(e['threshold_method'])}; "
              f"tuned on {', '.join(results['free_logs'])}, whose own detections below are in-sample)")
        band = e["band"]
        print(f"    band for {target:g}/h: at rest " + _row([lv * b for lv, b in zip(band["level"], band["base"])], 1)
              + " N m, + " + _row([lv * k for lv, k in zip(band["level"], band["speed"])], 1) + " N m per rad/s, + "
              + _row([lv * k for lv, k in zip(band["level"], band["accel"])], 2) + " N m per rad/s^2")
        for name, d in e["logs"].items():
            for kind in ("constant", "band"):
                found = d[kind]
                shown = ", ".join(f"{describe_time(starts[name], ev['t_detect'])} link {ev['link']}"
                                  for ev in found["detections"][:6])
                in_sample = " (in-sample: these thresholds were tuned on this log)" if name in results["free_logs"] else ""
                print(f"    {name}, {kind} thresholds: {found['n_detections']} detection(s)" + (f": {shown}" if shown else "")
                      + (" ..." if found["n_detections"] > 6 else "") + in_sample)
            if d["static_check"]:
                s = d["static_check"]
                print(f"      at rest vs g(q) - tau_m: p95 difference {_row(s['diff_p95'])} N m "
                      f"({'within' if s['within_floor'] else 'NOT within'} twice the at-rest floor, "
                      f"{_row(s['floor_p95'])} N m)")
    if args.out:
        print(f"wrote {Path(args.out).expanduser()}/replay.md, replay.json and figures/")
    return 0


# ------------------------------------------------------------------------------------------- tune
def cmd_tune(args: argparse.Namespace) -> int:
    """Operating curves and thresholds (see impactid.tuning.curves)."""
    from impactid import api

    results = api.tune(preset=args.preset, config=args.config, free_logs=args.free_logs or (), robot=args.robot,
                       ee=getattr(args, "ee", None), columns=args.columns, topic=args.topic,
                       false_alarms_per_hour=args.false_alarms_per_hour, max_delay_ms=args.max_delay_ms,
                       free_hours=args.free_hours, impact_runs=args.impact_runs, seed=args.seed, workers=args.workers,
                       out=args.out)
    print(f"tuned {len(results['labels'])} estimator(s) on {results['set']} for {results['target']} in "
          f"{results['wall_s']:.0f} s ({results['impact_runs']} impact runs, {results['free_hours'] * 3600:.0f} s "
          "collision-free)")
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
    print(f"wrote {results['out']}/thresholds.json (identify/bench --thresholds), tune.md, tune.json, figures/")
    return 0


# ------------------------------------------------------------------------------------------ sweep
def cmd_sweep(args: argparse.Namespace) -> int:
    """Hyperparameter sweeps (see impactid.comparison.sweep)."""
    from impactid import api

    done = api.sweep(args.spec, seed=args.seed, workers=args.workers, executor=args.executor, scheduler=args.scheduler,
                     chunk=args.chunk, out=args.out)
    meta = done["meta"]
    print(f"swept {meta['points']} point(s): {meta['runs']} runs, {meta['rows']} rows in {meta['wall_s']:.1f} s on "
          f"{meta['executor']} (+{meta['startup_s']:.1f} s start-up); {1e3 * meta['cost_per_run_s']:.0f} ms compute per "
          f"run, executor overhead {100 * meta['overhead_fraction']:.1f} %"
          + (f"; {meta['retried']} retried after a lost worker" if meta["retried"] else "")
          + (f"; {meta['failed_tasks']} task(s) failed twice and are missing" if meta["failed_tasks"] else ""))
    print(f"wrote {done['out']}/sweep.csv{', sweep.parquet' if done['parquet'] else ''}, sweep.md, sweep.json, figures/")
    return 0
