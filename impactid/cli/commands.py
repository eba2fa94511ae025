"""The commands of the ``impactid`` command line (each imports what it needs when it runs)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from impactid.cli import CliError

MAX_SEED = 2**63 - 1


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


def _seed(value: int) -> int:
    if not 0 <= value <= MAX_SEED:
        raise CliError(f"--seed must be in 0..2**63-1, got {value}")
    return value


def _positive(value: float | None, flag: str) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise CliError(f"{flag} must be a positive finite number, got {value!r}")
    return value


def _spec(args: argparse.Namespace, name: str | None = None) -> Any:
    from impactid.robots import get_robot

    return get_robot(name or args.robot or "planar3", getattr(args, "ee", None))


def _seeded_streams(seed: int, n: int) -> list[Any]:
    import numpy as np

    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


# ------------------------------------------------------------------------------------------- logs
def load_log(path: str, args: argparse.Namespace, robot: str | None = None) -> Any:
    """A log from a file, through a column map or a bag topic when given."""
    from impactid.log import Log

    columns = getattr(args, "columns", None)
    topic = getattr(args, "topic", None)
    if columns or topic or Path(path).is_dir() or Path(path).suffix.lower() in (".mcap", ".db3"):
        from impactid.realdata import load_foreign

        return load_foreign(path, columns=columns, topic=topic, robot=robot)
    return Log.load(path)


def _robot_for(args: argparse.Namespace, log: Any) -> Any:
    """The robot of a log: --robot, else the log's metadata, else planar3 (they must agree)."""
    from impactid.robots import get_robot

    named = log.robot
    spec = get_robot(args.robot or named or "planar3", getattr(args, "ee", None))
    if args.robot and named and spec.name != named:
        raise CliError(f"the log was recorded on {named!r}, not on --robot {args.robot!r}")
    digest = log.meta.get("urdf_sha256")
    if digest and not spec.planar and digest != spec.model().urdf_sha256:
        raise CliError(f"the log was recorded with another URDF of {spec.name} (urdf_sha256 differs)")
    return spec


def _prepare(log: Any, spec: Any, model: Any) -> tuple[Any, str | None]:
    """Check the log's units against the robot and put it on a uniform clock; returns (log, note)."""
    from impactid.plausibility import check_log

    check_log(log, model, spec.limits())
    note = None
    if not log.uniform:
        note = (f"the clock jitters by up to {100 * log.jitter:.0f} % of its {1e3 * log.dt:.3g} ms period: "
                "resampled onto a uniform grid on the log's own clock (linear interpolation)")
        log = log.resampled()
    return log, note


def _model(args: argparse.Namespace, spec: Any) -> Any:
    if getattr(args, "model", None):
        from impactid.model.files import load_model

        return load_model(args.model, spec.name)
    return spec.model()


# --------------------------------------------------------------------------------------- simulate
def cmd_simulate(args: argparse.Namespace) -> int:
    """Simulate one scenario run and write its log."""
    from impactid.plant import excitation_scenario, random_scenario, simulate

    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise CliError(f"--out {out}: unknown log format {out.suffix!r} (use .csv or .npz)")
    if out.is_dir():
        raise CliError(f"--out {out}: is a folder; give a file name ending in .csv or .npz")
    seed = _seed(args.seed)
    spec = _spec(args)
    scenario_rng, noise_rng = _seeded_streams(seed, 2)
    planar_links = {"paper": 3, "link1": 1, "link2": 2}
    if args.scenario in planar_links and not spec.planar:
        raise CliError(f"--scenario {args.scenario} is the planar arm's; on {spec.name} use --scenario impact --link K")
    if args.link is not None and args.scenario != "impact":
        raise CliError("--link goes with --scenario impact")
    if args.scenario == "excitation":
        scenario = excitation_scenario(scenario_rng, sensors=args.sensors, robot=spec)
    elif args.scenario == "two-contact":
        if spec.planar:
            raise CliError("--scenario two-contact needs an n-DoF robot (the planar arm takes one contact at a time)")
        from impactid.plant.scenario import two_contact_scenario

        scenario = two_contact_scenario(scenario_rng, spec, sensors=args.sensors)
    else:
        link: int | None
        if args.scenario == "free":
            link = None
        elif args.scenario == "impact":
            link = spec.n_joints if args.link is None else args.link
            if not 1 <= link <= spec.n_joints:
                raise CliError(f"--link must be 1..{spec.n_joints} on {spec.name}, got {link}")
        else:
            link = planar_links[args.scenario]
        scenario = random_scenario(scenario_rng, link=link, sensors=args.sensors, robot=spec,
                                   name=args.scenario)
    log = simulate(scenario, noise_rng)
    log.meta["seed"] = seed
    log.save(out)
    summary = f"wrote {out}: {log.n_samples} samples at {1 / log.dt:.0f} Hz, {spec.name}, sensors {args.sensors}"
    for imp in scenario.impacts:
        where = f"d={imp.d:.3f} m, angle {imp.angle_deg:.1f} deg" if imp.planar else (
            "point (" + ", ".join(f"{x:.3f}" for x in imp.point) + ") m in the link frame")  # type: ignore[union-attr]
        summary += (f"; impact on link {imp.link} at {where}, |F|={imp.magnitude:.1f} N, {imp.profile} from "
                    f"t={imp.t_start:.3f} s for {imp.duration * 1e3:.0f} ms")
    print(summary)
    return 0


# --------------------------------------------------------------------------------------- identify
def _thresholds_arg(text: str | None, estimator: Any, spec: Any) -> Any:
    import numpy as np

    if text is None:
        return None
    path = Path(text)
    if path.suffix.lower() == ".json" or path.is_file():
        from impactid.tuning import load_thresholds

        return load_thresholds(path, estimator, spec.name)
    try:
        values = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise CliError(f"--thresholds {text!r}: expected a thresholds file or comma-separated numbers") from None
    return values


def _event_line(event: Any, planar: bool) -> str:
    head = f"  t = {event.t_detect:.6g} s  {event.status:<14}"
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
    line = "  ".join(parts)
    if event.reason:
        line += f"  ({event.reason})"
    return line


def cmd_identify(args: argparse.Namespace) -> int:
    """Detect, isolate and identify every collision in a log."""
    from impactid.estimators import make
    from impactid.identification import Prior, identify_log

    _positive(args.threshold_window, "--threshold-window")
    log = load_log(args.log, args, args.robot)
    spec = _robot_for(args, log)
    model = _model(args, spec)
    log, note = _prepare(log, spec, model)
    estimator = make(args.estimator)
    prior = Prior(d=args.prior_d, angle_deg=args.prior_angle, normal=args.prior_normal)
    if not prior.empty and not spec.planar:
        raise CliError("--prior-d, --prior-angle and --prior-normal apply to the planar arm only")
    thresholds = _thresholds_arg(args.thresholds, estimator, spec)
    result = identify_log(log, estimator, model, calibrate_s=args.threshold_window, thresholds=thresholds, prior=prior)
    planar = spec.planar
    first = result.first
    if args.json:
        out = first.to_dict(planar=planar)
        out.update({
            "log": str(args.log), "robot": spec.name, "estimator": estimator.id, "model": model.source,
            "n_samples": log.n_samples, "t_start": float(log.t[0]), "t_end": float(log.t[-1]), "dt": log.dt,
            "resampled": note, "n_events": len(result.collisions), "n_glitches": len(result.glitches),
            "events": [e.to_dict(planar=planar) for e in result.events],
        })
        print(_json(out))
        return 0
    print(f"{args.log}: {log.n_samples} samples at {1 / log.dt:.0f} Hz, t = {log.t[0]:.6g}..{log.t[-1]:.6g} s, "
          f"{spec.name}, estimator {estimator.id}, model {model.source}")
    if note:
        print(f"  note: {note}")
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
        print(_event_line(event, planar))
    if first.prior:
        print(f"  prior used: {first.prior}")
    return 0


# -------------------------------------------------------------------------------------- calibrate
def cmd_calibrate(args: argparse.Namespace) -> int:
    """Identify the dynamic parameters from collision-free logs and write a model file."""
    from impactid.calibration import calibrate
    from impactid.log import atomic_write_bytes

    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise CliError(f"--out {out}: the model file must end in .json")
    if out.is_dir():
        raise CliError(f"--out {out}: is a folder")
    _positive(args.window, "--window")
    logs = [load_log(p, args, args.robot) for p in args.logs]
    spec = _robot_for(args, logs[0])
    nominal = _model(args, spec)
    prepared = [_prepare(log, spec, nominal)[0] for log in logs]
    for value, flag, top in ((args.torque_delay, "--torque-delay", 0.1), (args.torque_bandwidth, "--torque-bandwidth", 1e6)):
        if not (math.isfinite(value) and 0 <= value <= top):
            raise CliError(f"{flag} must be a number in 0..{top:g}, got {value:g}")
    result = calibrate(prepared, nominal, window_s=args.window, friction=not args.no_friction, fit=args.fit,
                       offsets=args.offsets, load=args.load_friction, torque_delay_s=args.torque_delay,
                       torque_bandwidth_hz=args.torque_bandwidth)
    doc = {"model": result.model.to_dict(), "calibration": {**result.to_dict(), "logs": [str(p) for p in args.logs]}}
    atomic_write_bytes(out, (_json(doc) + "\n").encode())
    print(f"calibrated {spec.name} from {result.n_samples} collision-free samples in {result.n_windows} windows of {args.window:g} s")
    fitted = [(k, v, e) for k, v, e in zip(result.names, result.values, result.std_errors) if k not in result.kept_nominal]
    print(f"  fit residual {result.fit_rms_nm:.4g} N m rms, condition number {result.condition_number:.3g}, "
          f"{len(fitted)} parameters fitted (--fit {result.fit})")
    for name, value, err in fitted[:40]:
        print(f"  {name:>10} = {value:12.6g} ± {err:.2g}")
    if len(fitted) > 40:
        print(f"  ... and {len(fitted) - 40} more (in {out})")
    if result.kept_nominal:
        kept = result.kept_nominal
        print(f"  kept at their nominal values (the motion does not determine them): {len(kept)} base parameters "
              f"({', '.join(kept[:8])}{', ...' if len(kept) > 8 else ''})")
    if spec.planar:
        print(f"  lengths from the fit: l1 = {result.model.lengths[0]:.5f} m, l2 = {result.model.lengths[1]:.5f} m")
    print(f"wrote {out}")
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
    from impactid.robots import available

    rows = {spec.name: spec.to_dict() for spec in available()}
    if args.json:
        print(_json(rows))
        return 0
    width = max(len(n) for n in rows)
    for name, row in rows.items():
        print(f"{name:<{width}}  {row['dof']} DoF  {row['sensing']:<13}  {row['description']}")
        print(f"{'':<{width}}  source: {row['source']}; licence: {row['licence']}")
    return 0


# ------------------------------------------------------------------------------------------ speed
def cmd_speed(args: argparse.Namespace) -> int:
    """Time every estimator on a 10 s, 1 kHz log, and the 3-D localization of an event."""
    from impactid.comparison.speed import measure_localization, measure_speed
    from impactid.estimators import available, get_class

    if not 1 <= args.repeats <= 100:
        raise CliError(f"--repeats must be 1..100, got {args.repeats}")
    spec = _spec(args)
    names = args.estimator or list(available())
    for name in names:
        get_class(name)  # fail early, in one line, on an unknown id
    results: dict[str, Any] = {"robot": spec.name, "estimators": measure_speed(
        [(name, name, {}) for name in names], repeats=args.repeats, robot=spec.name)}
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
    if "localization" in results:
        loc = results["localization"]
        print(f"  line of action: {loc['line_of_action_ms']:.3f} ms per event; contact particle filter: "
              f"{loc['cpf_tick_ms']:.3f} ms per tick with {loc['particles']} particles "
              f"({loc['cpf_event_ms']:.1f} ms per event)")
    return 0


# ------------------------------------------------------------------------------------------ bench
def cmd_bench(args: argparse.Namespace) -> int:
    """Run every estimator over the scenario sets and write results, Table 3 and the report."""
    from impactid._names import PRESET_NAMES
    from impactid.comparison.bench import run_bench
    from impactid.comparison.scenarios import load_config, preset_sets
    from impactid.outputs import check_output_folder

    if args.config and args.preset:
        raise CliError("give --config or --preset, not both")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise CliError(f"--workers must be 1..256, got {args.workers}")
    _positive(args.time_limit, "--time-limit")
    seed = _seed(args.seed)
    check_output_folder(args.out)  # before any work
    sets = load_config(args.config) if args.config else tuple(s for n in (args.preset or PRESET_NAMES) for s in preset_sets(n))
    executor = "dask" if args.scheduler else args.executor
    results = run_bench(sets, out=args.out, seed=seed, quick=args.quick, workers=args.workers, executor=executor,
                        scheduler=args.scheduler, time_limit_s=args.time_limit, model_file=args.model,
                        thresholds_file=args.thresholds)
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
    from impactid.comparison.report import plugin_warnings

    for line in plugin_warnings(results):
        print(f"warning: {line}")
    timing = results["timing"]
    print(f"wrote {args.out}/results.json, table3.md, report.md, report.html in {timing['wall_s']:.0f} s "
          f"(" + ", ".join(f"{k} {v:.0f} s" for k, v in timing["phases_s"].items()) + ")")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Re-render the report of a benchmark folder from its results.json."""
    from impactid.comparison.report import render

    render(Path(args.folder))
    print(f"rendered {args.folder}/table3.md, report.md, report.html from results.json")
    return 0


# ------------------------------------------------------------------------------------------- later
def cmd_replay(args: argparse.Namespace) -> int:
    """Replay real logs through every estimator (see impactid.replay)."""
    from impactid.replay import replay_command

    return replay_command(args)


def cmd_tune(args: argparse.Namespace) -> int:
    """Operating curves and thresholds (see impactid.comparison.tune)."""
    from impactid.comparison.tune import tune_command

    return tune_command(args)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Hyperparameter sweeps (see impactid.comparison.sweep)."""
    from impactid.comparison.sweep import sweep_command

    return sweep_command(args)


def write_stdout(text: str) -> None:
    """Print to stdout (a closed pipe is handled by the caller)."""
    sys.stdout.write(text)
