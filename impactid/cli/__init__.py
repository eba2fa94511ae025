"""The ``impactid`` command: simulate, identify, watch, calibrate, replay, bench, tune, sweep, report, speed.

Bad input gets one line on stderr naming the problem and exit status 2, never a traceback; anything
unexpected gets one line naming the input and exit status 1 (``--debug`` shows the traceback).
Warnings stay off stderr unless ``--debug`` is given.  Nothing heavy is imported before a command
needs it, so ``impactid --help`` answers at once.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable, NoReturn, Sequence

from impactid import __version__
from impactid.util.names import EXECUTORS, PRESET_NAMES, ROBOT_NAMES, ROBOT_PRESETS, SCENARIO_NAMES, SENSOR_NAMES

EXIT_BAD_INPUT = 2
EXIT_UNEXPECTED = 1


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


class _Help(argparse.RawDescriptionHelpFormatter):
    """Help with each option's default appended once: not for options without one (no "(default: None)"),
    nor when the help text already says its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (default is None or default is False or default is argparse.SUPPRESS or "default" in text
                or not action.option_strings or action.nargs == 0):
            return text
        return f"{text} (default: {default})"


def _commands() -> dict[str, Callable[[argparse.Namespace], int]]:
    from impactid.cli import commands

    return {name: getattr(commands, f"cmd_{name.replace('-', '_')}") for name in COMMANDS}


COMMANDS = ("simulate", "identify", "watch", "calibrate", "excite", "replay", "bench", "tune", "sweep", "report",
            "estimators", "robots", "speed")

DESCRIPTION = """\
Collision detection, isolation and identification for collaborative robots: a fair comparison of
external-torque estimators, on the paper's 3-DoF arm and on URDF robots (Panda, iiwa, UR).

Start with:   impactid bench            (the default comparison; writes reports/bench/)
Then:         impactid identify LOG     (what happened in a log: every collision, link, point, force)
"""


def _robot_arg(p: argparse.ArgumentParser, default: str | None = "planar3") -> None:
    p.add_argument("--robot", default=default, metavar="NAME|URDF",
                   help=f"robot: {', '.join(ROBOT_NAMES)}, or a path to a .urdf file"
                   + ("" if default else " (default: the log's, else planar3)"))
    p.add_argument("--ee", metavar="LINK", help="end link of the chain, for a URDF given by path")


def _log_source_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--columns", metavar="MAP.toml", help="column map for a headerless or foreign CSV (see the README)")
    p.add_argument("--topic", help="sensor_msgs/JointState topic of a ROS 2 bag or MCAP file")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``impactid`` command."""
    parser = _Parser(prog="impactid", description=DESCRIPTION, formatter_class=_Help)
    parser.add_argument("--version", action="version", version=f"impactid {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and warnings")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    def add(name: str, summary: str, description: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=summary, description=description, formatter_class=_Help)

    p = add("simulate", "simulate one run of a robot and write its log (CSV or NPZ)",
            "One PyBullet run with its truth (external torque, force, contact link and point).")
    p.add_argument("--scenario", choices=SCENARIO_NAMES,
                   help="paper: impact on link 3 (planar3); link1/link2 (planar3); impact: on --link (any robot); "
                        "two-contact: two links at once (n-DoF); free: no contact; excitation: 10 s for calibrate "
                        "(default: paper on planar3, impact on the last link of any other robot)")
    _robot_arg(p)
    p.add_argument("--link", type=int, help="link hit by --scenario impact (default: the last)")
    p.add_argument("--sensors", default="ideal", choices=SENSOR_NAMES, help="sensor preset")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenario draw and the sensor noise")
    p.add_argument("--out", default="run.csv", help="output log, .csv or .npz")
    p.add_argument("--trajectory", metavar="TRAJ.csv", help="--scenario excitation: run this impactid excite file")

    p = add("identify", "detect, isolate and identify every collision in a log",
            "Runs an estimator over a log and the shared stage over its residual; prints one line per event "
            "(--json: one object, with every event under 'events').")
    p.add_argument("log", help="log file: .csv/.npz (impactid layout), a CSV with --columns, or a ROS 2 bag/MCAP")
    _robot_arg(p, default=None)
    _log_source_args(p)
    p.add_argument("--estimator", default="momentum", help="estimator id or module:Class")
    p.add_argument("--model", help="model JSON (from impactid calibrate); default: the robot's nominal model")
    p.add_argument("--threshold-window", type=float, default=0.25, metavar="S",
                   help="the log's first S seconds, assumed collision-free, set the detection thresholds")
    p.add_argument("--thresholds", metavar="FILE|LIST",
                   help="thresholds file from impactid tune, or one threshold per residual channel, comma-separated")
    p.add_argument("--prior-d", type=float, help="planar3: known contact point, m from the link's joint")
    p.add_argument("--prior-angle", type=float, help="planar3: known force direction atan2(Fz, Fx), degrees")
    p.add_argument("--prior-normal", action="store_true", help="planar3: the force is normal to the contact link")
    p.add_argument("--surface-tolerance", type=float, metavar="M",
                   help="n-DoF: how far the real surface may lie from the collision meshes, m (default: the robot's, "
                        "e.g. 0.008 for the iiwa)")
    p.add_argument("--prior-direction", metavar="X,Y,Z",
                   help="n-DoF: the force's direction in the world frame (a known contact normal)")
    p.add_argument("--prior-cone", type=float, default=0.0, metavar="DEG",
                   help="n-DoF: the force lies within DEG of --prior-direction (default 0: the direction is known)")
    p.add_argument("--prior-link", type=int, metavar="K", help="n-DoF: the contact is on link K")
    p.add_argument("--prior-region", metavar="X,Y,Z",
                   help="n-DoF: the contact lies within --prior-radius of this point of --prior-link's frame, m")
    p.add_argument("--prior-radius", type=float, default=0.05, metavar="M", help="radius of --prior-region, m")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = add("watch", "monitor a stream of samples online: print each event the moment it is known",
            "Runs an estimator and the shared stage sample by sample over CSV or JSON lines (a file, standard input "
            "or UDP datagrams); prints one JSON line per detection and per identification as it becomes known, "
            "and a summary line at the end (samples, per-step latency, events' delays, bad and late samples).")
    p.add_argument("source", nargs="?", default="-",
                   help="file of CSV lines (impactid's columns t,q1..,qd1..,tau_m1.. or --columns) or JSON lines; "
                        "- for standard input (default)")
    p.add_argument("--udp", metavar="HOST:PORT", help="receive the lines as UDP datagrams on HOST:PORT instead")
    p.add_argument("--idle-timeout", type=float, metavar="S", help="with --udp: end after S seconds without a datagram")
    p.add_argument("--realtime", action="store_true", help="replay the source on its own clock (counts late samples)")
    p.add_argument("--identify-in", choices=("step", "process"), default=None,
                   help="identify a closed event in the step that closes it, or in a worker process so that no step "
                        "waits for it (default: process with --realtime or --udp, step otherwise)")
    _robot_arg(p, default=None)
    p.add_argument("--columns", metavar="MAP.toml", help="column map for a foreign CSV stream (needs velocity columns)")
    p.add_argument("--estimator", default="momentum", help="estimator id or module:Class")
    p.add_argument("--model", help="model JSON (from impactid calibrate); default: the robot's nominal model")
    p.add_argument("--threshold-window", type=float, default=0.25, metavar="S",
                   help="the stream's first S seconds, assumed collision-free, set the detection thresholds")
    p.add_argument("--thresholds", metavar="FILE|LIST",
                   help="thresholds file from impactid tune, or one threshold per residual channel, comma-separated")
    p.add_argument("--dt", type=float, metavar="S",
                   help="sample period (default: the stream's metadata, else its first step)")

    p = add("calibrate", "identify a robot's dynamic parameters and friction from collision-free logs",
            "The posterior mode under a stated prior centred on the nominal model, on windowed momentum increments (no "
            "acceleration needed), weighted per joint: physically consistent links, reflected rotor inertia, friction "
            "forms chosen by held-out error.  Prints what the data determined, each parameter's posterior interval "
            "and how far the data moved it, and (with --validate or --holdout) the free-motion floor per joint of the "
            "nominal and the calibrated model on data the fit did not see.")
    p.add_argument("logs", nargs="+", help="collision-free logs (for logs with truth, the contact-free parts are used)")
    _robot_arg(p, default=None)
    _log_source_args(p)
    p.add_argument("--out", default="model.json", help="model file to write")
    p.add_argument("--model", help="nominal model JSON to start from (default: the robot's nominal model)")
    p.add_argument("--window", type=float, default=0.05, help="averaging window of the fit, s")
    p.add_argument("--no-friction", action="store_true", help="do not identify joint friction")
    p.add_argument("--fit", default="auto", choices=("all", "auto", "friction"),
                   help="auto: rigid body (with the prior), rotor inertia and each joint's friction form chosen by "
                        "held-out error; all: the same with viscous-Coulomb friction on every joint; friction: the "
                        "friction only, on the nominal rigid body")
    p.add_argument("--offsets", default="per-log", choices=("per-log", "common", "none"),
                   help="constant torque offsets: fitted per log and not kept (a sensor bias that changes between "
                        "runs), common to every log and kept in the model, or none")
    p.add_argument("--load-friction", action="store_true",
                   help="fit a load-dependent friction per joint too (a fraction of |tau_m|, as in harmonic drives); "
                        "the estimators then take it off the measured torque")
    p.add_argument("--torque-delay", type=float, default=0.0, metavar="S",
                   help="how late the drive logs tau_m (its data sheet), s; undone before the fit")
    p.add_argument("--torque-bandwidth", type=float, default=0.0, metavar="HZ",
                   help="bandwidth of a first-order filter on the logged tau_m (the drive's current loop), Hz; "
                        "undone before the fit (0: none)")
    p.add_argument("--validate", action="append", metavar="LOG",
                   help="a held-out collision-free log: the floors of the nominal and the calibrated model on it "
                        "(repeatable)")
    p.add_argument("--holdout", type=float, default=0.0, metavar="F",
                   help="hold out the last fraction F of every log (fit on the rest) and report the floors on it")
    p.add_argument("--prior-scale", type=float, default=1.0, metavar="S",
                   help="every spread of the prior (the nominal model's stated uncertainty) times S")

    p = add("excite", "an exciting trajectory for calibration: run it on the robot, then calibrate from its log",
            "A band-limited Fourier trajectory (Swevers et al. 1997) inside the joint, velocity and acceleration "
            "limits, starting and ending at rest, optimised for the condition number of the base-parameter "
            "regressor (with rotor inertia and friction).  Writes t, q, qd, qdd per sample (CSV).")
    _robot_arg(p, default="planar3")
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="length of the trajectory, s")
    p.add_argument("--out", default="traj.csv", help="trajectory file to write (.csv)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="sample rate of the file, Hz")
    p.add_argument("--harmonics", type=int, default=5, help="harmonics of the Fourier series")
    p.add_argument("--max-hz", type=float, default=None, metavar="HZ",
                   help="highest harmonic, Hz (default: the robot's, 1 Hz for an n-DoF arm)")
    p.add_argument("--speed", type=float, default=1.0, metavar="F",
                   help="fraction of the joint velocity and acceleration limits to use")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimisation's starting points")

    p = add("replay", "what real logs show: residual floor, thresholds, detections, friction",
            "Replays logs through every estimator: the free-motion residual floor per joint, the thresholds a "
            "target false-alarm rate needs, the detections, and the share of the residual friction explains.")
    p.add_argument("logs", nargs="+", help="logs; the first collision-free one (or --free) sets floors and thresholds")
    _robot_arg(p, default=None)
    _log_source_args(p)
    p.add_argument("--free", action="append", metavar="LOG", help="a log known to be collision-free (repeatable)")
    p.add_argument("--model", help="model JSON (default: the robot's nominal model)")
    p.add_argument("--estimator", action="append", help="estimator id (repeatable; default: direct, momentum, kalman)")
    p.add_argument("--false-alarms-per-hour", type=float, default=1.0, help="target false-alarm rate for the thresholds")
    p.add_argument("--out", help="folder for the figures and replay.json")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = add("bench", "compare every estimator over the scenario sets; write Table 3 and a report",
            "Simulates every scenario set, runs every estimator and the shared stage, scores them against the "
            "truth and writes results.json, table3.md, report.md, report.html and figures/.")
    p.add_argument("--config", help="benchmark TOML file with [[set]] tables")
    p.add_argument("--preset", action="append", choices=PRESET_NAMES + ROBOT_PRESETS,
                   help="built-in set (repeatable); default: " + ", ".join(PRESET_NAMES))
    p.add_argument("--quick", action="store_true", help="a small set of runs")
    p.add_argument("--seed", type=int, default=0, help="benchmark seed")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--executor", default="local", choices=EXECUTORS, help="local process pool, or a Dask cluster")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (implies --executor dask)")
    p.add_argument("--time-limit", type=float, default=120.0, metavar="S",
                   help="per run and estimator: longer marks the estimator failed")
    p.add_argument("--out", help="output folder: new, empty, or written by impactid bench (default: reports/bench; "
                                 "with --preset reports/bench-PRESET, with --config reports/bench-CONFIG)")
    p.add_argument("--model", help="model JSON to use instead of the perturbed nominal model")
    p.add_argument("--thresholds", metavar="FILE", help="thresholds file from impactid tune (instead of calibration runs)")

    p = add("tune", "operating curves and thresholds for a false-alarm or delay target",
            "From collision-free and impact runs (a scenario set, or logs), per estimator: detection rate, "
            "delay and false alarms per hour over a range of thresholds; writes the thresholds that meet the target.")
    p.add_argument("--preset", default="realistic", choices=PRESET_NAMES + ROBOT_PRESETS, help="scenario set to run")
    p.add_argument("--config", help="benchmark TOML (its first set) instead of --preset")
    p.add_argument("--free-logs", nargs="+", metavar="LOG", help="real collision-free logs instead of simulated runs")
    _robot_arg(p, default=None)
    _log_source_args(p)
    target = p.add_mutually_exclusive_group()
    target.add_argument("--false-alarms-per-hour", type=float, help="target false-alarm rate (default 1)")
    target.add_argument("--max-delay-ms", type=float, help="target median detection delay instead")
    p.add_argument("--free-hours", type=float, default=0.05, help="hours of simulated collision-free motion")
    p.add_argument("--impact-runs", type=int, default=40, help="simulated impact runs")
    p.add_argument("--seed", type=int, default=0, help="seed")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--out", default="reports/tune", help="output folder")

    p = add("sweep", "grid or random search over hyperparameters, noise, model error and forces",
            "Runs a TOML sweep spec (one row per run and estimator in sweep.csv, and sweep.parquet with pyarrow) "
            "with Pareto figures; "
            "scales out on a Dask cluster.")
    p.add_argument("spec", help="sweep TOML file")
    p.add_argument("--seed", type=int, default=0, help="seed")
    p.add_argument("--workers", type=int, help="workers (default: all cores)")
    p.add_argument("--executor", default="local", choices=EXECUTORS, help="local process pool, or a Dask cluster")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (implies --executor dask)")
    p.add_argument("--chunk", type=int, help="runs per task (default: on Dask about 16 tasks per worker per phase, "
                                             "on the local pool one run per task)")
    p.add_argument("--out", default="reports/sweep", help="output folder")

    p = add("report", "re-render a benchmark folder's report from its results.json",
            "Redraws table3.md, report.md, report.html and figures/ from results.json (no simulation).")
    p.add_argument("folder", help="folder written by impactid bench")

    p = add("estimators", "list the registered estimators with their needs, method and hyperparameters",
            "Every built-in and plugin estimator (entry point group impactid.estimators).")
    p.add_argument("--json", action="store_true", help="print one JSON object keyed by id")

    p = add("robots", "list the robots impactid knows, with DoF, source and licence", "Named robots; any URDF works by path.")
    p.add_argument("--json", action="store_true", help="print one JSON object keyed by name")

    p = add("speed", "time every estimator's streaming update (p50/p99) and batch run, and 3-D localization",
            "10 s at 1 kHz of collision-free motion; kernels are warmed before timing.")
    p.add_argument("--estimator", action="append", help="an id or module:Class (repeatable; default: all)")
    _robot_arg(p)
    p.add_argument("--repeats", type=int, default=3, help="timings per figure, the best kept")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _inputs(args: argparse.Namespace) -> str:
    names = []
    for key in ("log", "logs", "source", "udp", "config", "spec", "folder", "model", "columns"):
        value = getattr(args, key, None)
        if isinstance(value, list):
            names.extend(value)
        elif value:
            names.append(value)
    return ", ".join(str(x) for x in names[:3]) or "the command line"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``impactid`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func = _commands()[args.command]
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():
        # a polite kill (SIGTERM) unwinds like Ctrl-C: staging folders, locks and clusters are cleaned up
        previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return _run(func, args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(BaseException):
    """A polite kill (SIGTERM), unwound like Ctrl-C.  Not a KeyboardInterrupt: CPython marks a KeyboardInterrupt
    that passed through certain interpreter frames as unhandled and then exits by SIGINT (-2) under
    ``python -m``, whatever :func:`main` returned."""


def _terminated(signum: int, frame: object) -> None:
    raise Terminated


def _run(func: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """Run one command with the error contract of :func:`main`."""
    from impactid.util.errors import BAD_INPUT
    import warnings

    with warnings.catch_warnings():
        if not args.debug:
            warnings.simplefilter("ignore")
        try:
            return func(args)
        except BrokenPipeError:
            # the reader of our output went away (| head): stop quietly
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 0
        except (KeyboardInterrupt, Terminated):
            print("impactid: interrupted", file=sys.stderr)
            return 130
        except SystemExit as exc:  # only a plugin calls sys.exit inside a command
            if args.debug:
                raise
            print(f"impactid: unexpected SystemExit({exc.code!r}) while running {_inputs(args)} (a plugin called "
                  "sys.exit; run with --debug for the traceback)", file=sys.stderr)
            return EXIT_UNEXPECTED
        except BAD_INPUT as exc:
            if args.debug:
                raise
            print(f"impactid: error: {_one_line(exc)}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except RecursionError:
            if args.debug:
                raise
            print(f"impactid: error: {_inputs(args)}: nested too deeply to read", file=sys.stderr)
            return EXIT_BAD_INPUT
        except MemoryError:
            print(f"impactid: error: {_inputs(args)}: not enough memory for this input", file=sys.stderr)
            return EXIT_BAD_INPUT
        except Exception as exc:  # noqa: BLE001 - the last resort: one line, never a traceback
            if args.debug:
                raise
            print(f"impactid: unexpected error while reading {_inputs(args)}: {type(exc).__name__}: {_one_line(exc)} "
                  "(run with --debug for the traceback)", file=sys.stderr)
            return EXIT_UNEXPECTED


if __name__ == "__main__":
    sys.exit(main())
