"""Command-line interface: ``impactid simulate | identify | estimators | bench | report | speed``.

Bad input gets one line on stderr naming the problem and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Callable, NoReturn, Sequence

import numpy as np

from impactid.calibration import CalibrationError
from impactid.comparison.report import ResultsError
from impactid.comparison.scenarios import ConfigError
from impactid.estimators.registry import EstimatorLoadError
from impactid.log import LogError

if TYPE_CHECKING:
    from impactid.model import Planar3Model

EXIT_BAD_INPUT = 2


class CliError(Exception):
    """An error to report to the user in one line (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _seeded_streams(seed: int, n: int) -> list[np.random.Generator]:
    """Independent generators derived from one seed."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def cmd_simulate(args: argparse.Namespace) -> int:
    """Simulate one scenario run and write its log."""
    from impactid.plant import excitation_scenario, random_scenario, simulate

    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise CliError(f"--out {out}: unknown log format {out.suffix!r} (use .csv or .npz)")
    links = {"paper": 3, "link1": 1, "link2": 2, "free": None}
    if args.scenario not in links and args.scenario != "excitation":
        raise CliError(f"unknown scenario {args.scenario!r}; known: {', '.join(links)}, excitation")
    scenario_rng, noise_rng = _seeded_streams(args.seed, 2)
    if args.scenario == "excitation":
        scenario = excitation_scenario(scenario_rng, sensors=args.sensors)
    else:
        scenario = random_scenario(scenario_rng, link=links[args.scenario], sensors=args.sensors, name=args.scenario)
    log = simulate(scenario, noise_rng)
    log.meta["seed"] = args.seed
    log.save(out)
    summary = f"wrote {out}: {log.n_samples} samples at {1 / log.dt:.0f} Hz, sensors {args.sensors}"
    for imp in scenario.impacts:
        summary += (
            f"; impact on link {imp.link} at d={imp.d:.3f} m, |F|={imp.magnitude:.1f} N, "
            f"angle {imp.angle_deg:.1f} deg, {imp.profile} from t={imp.t_start:.3f} s for {imp.duration * 1e3:.0f} ms"
        )
    print(summary)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Identify the dynamic parameters from collision-free logs and write a model file."""
    import json

    from impactid.calibration import calibrate
    from impactid.log import Log, atomic_write_bytes

    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise CliError(f"--out {out}: the model file must end in .json")
    logs = [Log.load(p) for p in args.logs]
    nominal = _load_model(args.model)
    result = calibrate(logs, nominal, window_s=args.window, friction=not args.no_friction)
    doc = {"model": result.model.to_dict(), "calibration": {**result.to_dict(), "logs": [str(p) for p in args.logs]}}
    atomic_write_bytes(out, (json.dumps(doc, indent=2) + "\n").encode())
    print(f"calibrated from {result.n_samples} collision-free samples in {result.n_windows} windows of {args.window:g} s")
    print(f"  fit residual {result.fit_rms_nm:.4g} N m rms, condition number {result.condition_number:.3g}")
    for name, value, err in zip(result.names, result.values, result.std_errors):
        print(f"  {name:>4} = {value:12.6g} ± {err:.2g}")
    print(f"  lengths from the fit: l1 = {result.model.lengths[0]:.5f} m, l2 = {result.model.lengths[1]:.5f} m")
    print(f"wrote {out}")
    return 0


def cmd_estimators(args: argparse.Namespace) -> int:
    """List every registered estimator with its needs and method."""
    from impactid.estimators import available, get_class

    rows = []
    for name in available():
        cls = get_class(name)
        needs = ", ".join(sorted(cls.needs)) + (f" (+{', '.join(sorted(cls.uses))} if measured)" if cls.uses else "")
        rows.append((name, cls.output, needs, cls.method))
    width = max(len(r[0]) for r in rows)
    for name, output, needs, method in rows:
        print(f"{name:<{width}}  {output:<12}  needs {needs}")
        print(f"{'':<{width}}  {method}")
    return 0


def cmd_speed(args: argparse.Namespace) -> int:
    """Time every estimator on a 10 s, 1 kHz log."""
    import json

    from impactid.comparison.speed import measure_speed
    from impactid.estimators import available, get_class

    names = args.estimator or list(available())
    for name in names:
        get_class(name)  # fail early, in one line, on an unknown id
    results = measure_speed([(name, name, {}) for name in names], repeats=args.repeats)
    if args.json:
        print(json.dumps(results, indent=2, sort_keys=True))
        return 0
    print(f"{'estimator':<16} {'update (us)':>12} {'batch (us/sample)':>18} {'numpy reference':>16}")
    for name, row in results.items():
        ref = row.get("reference_us_per_sample")
        print(f"{name:<16} {row['update_us']:>12.2f} {row['batch_us_per_sample']:>18.3f} {'' if ref is None else f'{ref:.3f}':>16}")
    return 0


def _load_model(path: str | None) -> "Planar3Model":
    import json

    from impactid.model import Planar3Model
    from impactid.robot import RobotParams

    if path is None:
        return Planar3Model.from_params(RobotParams(), source="nominal")
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise CliError(f"--model {path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"--model {path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise CliError(f"--model {path}: expected a JSON object")
    try:
        return Planar3Model.from_dict(data.get("model", data))
    except (ValueError, TypeError) as exc:
        raise CliError(f"--model {path}: {exc}") from None


def cmd_identify(args: argparse.Namespace) -> int:
    """Detect, isolate and identify a collision in a log."""
    import json

    from impactid.estimators import make
    from impactid.identification import Prior, identify_log
    from impactid.log import Log

    if args.robot != "planar3":
        raise CliError(f"unknown robot {args.robot!r}; known: planar3")
    log = Log.load(args.log)
    model = _load_model(args.model)
    estimator = make(args.estimator)
    prior = Prior(d=args.prior_d, angle_deg=args.prior_angle, normal=args.prior_normal)
    thresholds = None
    if args.thresholds is not None:
        try:
            thresholds = np.array([float(x) for x in args.thresholds.split(",")])
        except ValueError:
            raise CliError(f"--thresholds {args.thresholds!r}: expected comma-separated numbers") from None
    event, _ = identify_log(log, estimator, model, calibrate_s=args.calibrate, thresholds=thresholds, prior=prior)
    out = event.to_dict(dt=log.dt)
    out["estimator"] = estimator.id
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{args.log}: {log.n_samples} samples at {1 / log.dt:.0f} Hz, estimator {estimator.id}, model {model.source}")
    print(f"  thresholds: {', '.join(f'{x:.3g}' for x in event.thresholds)}")
    if not event.detected:
        print("  no collision detected")
        return 0
    print(f"  collision detected at t = {event.t_detect:.3f} s" + (f" on link {event.link}" if event.link else ""))
    print(f"  status: {event.status}" + (f" ({event.reason})" if event.reason else ""))
    if event.force is not None:
        print(f"  force: |F| = {event.magnitude:.2f} N at {event.angle_deg:.2f} deg (Fx = {event.force[0]:.2f} N, Fz = {event.force[2]:.2f} N)")
    if event.d_c is not None:
        print(f"  contact point: d_c = {event.d_c:.4f} m from joint {event.link}")
    if event.prior:
        print(f"  prior used: {event.prior}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Run every estimator over the scenario sets and write results, Table 3 and the report."""
    from impactid.comparison.report import build_results, write_outputs
    from impactid.comparison.runner import default_workers, run_benchmark
    from impactid.comparison.scenarios import PRESET_NAMES, load_config, preset
    from impactid.comparison.speed import measure_speed
    from impactid.estimators import get_class

    if args.config and args.preset:
        raise CliError("give --config or --preset, not both")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers must be at least 1, got {args.workers}")
    sets = load_config(args.config) if args.config else tuple(preset(n) for n in (args.preset or PRESET_NAMES))
    for s in sets:
        for spec in s.estimators:
            cls = get_class(spec.id)  # unknown ids and bad plugins fail here, before any work
            unknown = sorted(set(spec.kwargs) - set(cls._param_names()))
            if unknown:
                raise CliError(f"set {s.name!r}, estimator {spec.label!r}: unknown parameter {unknown[0]!r}")
    workers = args.workers or default_workers()
    override = _load_model(args.model) if args.model else None
    raw = run_benchmark(sets, seed=args.seed, quick=args.quick, workers=workers, nominal_override=override)
    specs: dict[str, tuple[str, str, dict[str, object]]] = {}
    for s in sets:
        for spec in s.estimators:
            specs.setdefault(spec.label, (spec.label, spec.id, spec.kwargs))
    speed = measure_speed(list(specs.values()), repeats=1 if args.quick else 3, stream_samples=500 if args.quick else 3000)
    results = build_results(raw, seed=args.seed, quick=args.quick, workers=workers, speed=speed)
    out = Path(args.out)
    write_outputs(results, out)
    for name, sc in results["scenarios"].items():
        print(f"{name}: {sc['runs']['impact']} impact runs, {sc['runs']['free']} collision-free")
        for label, m in sc["estimators"].items():
            f = m["force_error_n"]
            force = "" if f["n"] == 0 else f", |F| {f['mean']:+.2f} ± {f['ci95']:.2f} N"
            iso = "" if m["isolation_accuracy"] is None else f", isolation {100 * m['isolation_accuracy']:.0f} %"
            print(f"  {label:<14} detection {100 * (m['detection_rate'] or 0):.0f} %, false alarms "
                  f"{100 * (m['false_alarm_rate'] or 0):.0f} %{iso}{force}")
    print(f"wrote {out}/results.json, table3.md, report.md, report.html ({results['timing']['wall_s']:.0f} s)")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Re-render the report of a benchmark folder from its results.json."""
    from impactid.comparison.report import render

    render(Path(args.folder))
    print(f"rendered {args.folder}/table3.md, report.md, report.html from results.json")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``impactid`` command."""
    parser = _Parser(prog="impactid", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="simulate one scenario run and write its log (CSV or NPZ)")
    p.add_argument("--scenario", default="paper", help="paper (impact on link 3), link1, link2, free, or excitation (10 s for calibrate)")
    p.add_argument("--sensors", default="ideal", choices=["ideal", "realistic"], help="sensor preset")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenario draw and the sensor noise")
    p.add_argument("--out", default="run.csv", help="output log, .csv or .npz (default: run.csv)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("identify", help="detect, isolate and identify a collision in a log")
    p.add_argument("log", help="log file, .csv or .npz")
    p.add_argument("--robot", default="planar3", help="robot model (planar3)")
    p.add_argument("--estimator", default="momentum", help="estimator id or module:Class (default momentum)")
    p.add_argument("--model", help="model JSON (from impactid calibrate); default: the nominal Table 2 model")
    p.add_argument("--calibrate", type=float, default=0.25, help="initial collision-free seconds for thresholds")
    p.add_argument("--thresholds", help="explicit thresholds, one per residual channel, comma-separated")
    p.add_argument("--prior-d", type=float, help="known contact point, m from the link's joint")
    p.add_argument("--prior-angle", type=float, help="known force direction atan2(Fz, Fx), degrees")
    p.add_argument("--prior-normal", action="store_true", help="the force is normal to the contact link")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("bench", help="compare every estimator over the scenario sets; write Table 3 and a report")
    p.add_argument("--config", help="benchmark TOML file with [[set]] tables")
    p.add_argument("--preset", action="append", help="built-in set: paper, realistic or links12 (repeatable; default all)")
    p.add_argument("--quick", action="store_true", help="a small set of runs (about a minute)")
    p.add_argument("--seed", type=int, default=0, help="benchmark seed (default 0)")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--out", default="reports/bench", help="output folder (default reports/bench)")
    p.add_argument("--model", help="model JSON (impactid calibrate) to use instead of the perturbed Table 2 model")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("report", help="re-render a benchmark folder's report from its results.json")
    p.add_argument("folder", help="folder written by impactid bench")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("calibrate", help="identify the dynamic parameters from collision-free logs")
    p.add_argument("logs", nargs="+", help="collision-free logs (.csv or .npz; for logs with truth, contact-free parts)")
    p.add_argument("--out", default="model.json", help="model file to write (default model.json)")
    p.add_argument("--model", help="nominal model JSON giving l3 and the total mass (default Table 2)")
    p.add_argument("--window", type=float, default=0.05, help="summing window of the fit, s (default 0.05)")
    p.add_argument("--no-friction", action="store_true", help="do not identify joint friction")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("estimators", help="list the registered estimators with their needs and method")
    p.set_defaults(func=cmd_estimators)

    p = sub.add_parser("speed", help="time every estimator's streaming update and batch run (10 s, 1 kHz)")
    p.add_argument("--estimator", action="append", help="an id or module:Class (repeatable; default: all)")
    p.add_argument("--repeats", type=int, default=3, help="timings per figure, the best kept (default 3)")
    p.add_argument("--json", action="store_true", help="print one JSON object keyed by estimator id")
    p.set_defaults(func=cmd_speed)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``impactid`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except (CliError, LogError, EstimatorLoadError, ConfigError, ResultsError, CalibrationError, ValueError, KeyError, OSError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"impactid: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
