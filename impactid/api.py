"""impactid's Python API: what each command does, as functions (the command line only parses and prints).

Read a log for a robot, identify what happened in it, calibrate a model, replay real logs, run a
benchmark, tune thresholds, sweep::

    from impactid import api

    run = api.open_log("ur-static.csv", robot="ur10", columns="ur10_ext_observer")
    result = api.identify(run, estimator="momentum")
    for event in result.collisions:
        print(event.t_detect, event.status, event.link, event.magnitude)

Every function checks its inputs first and raises :class:`InputError` (or another ``ValueError`` of the
layer that found the problem: :class:`~impactid.io.log.LogError`, :class:`~impactid.robots.RobotError`,
...) with a one-line message naming the input; nothing is written before the inputs are checked, and
output folders never lose a file impactid did not write (:mod:`impactid.io.outputs`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from impactid.util.errors import InputError

MAX_SEED = 2**63 - 1


# -------------------------------------------------------------------------------------------- checks
def check_seed(value: int) -> int:
    """A seed in 0..2**63-1 (InputError otherwise)."""
    if not 0 <= value <= MAX_SEED:
        raise InputError(f"--seed must be in 0..2**63-1, got {value}")
    return value


def check_positive(value: float | None, flag: str) -> float | None:
    """None, or a positive finite number (InputError naming ``flag`` otherwise)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{flag} must be a positive finite number, got {value!r}")
    return value


def check_workers(value: int | None) -> int | None:
    """None, or a worker count in 1..256."""
    if value is not None and not 1 <= value <= 256:
        raise InputError(f"--workers must be 1..256, got {value}")
    return value


def seeded_streams(seed: int, n: int) -> list[np.random.Generator]:
    """``n`` independent generators spawned from ``seed``."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


# ------------------------------------------------------------------------------------ output folders
BENCH_FILES = ("results.json", "table3.md", "report.md", "report.html")
REPLAY_FILES = ("replay.md", "replay.json")
TUNE_FILES = ("thresholds.json", "tune.md", "tune.json", "figures/operating_curves.png")
SWEEP_FILES = ("sweep.csv", "sweep.md", "sweep.json")
"""The files each command always writes into its ``--out`` folder (checked before any work)."""


def output_folder(out: str | Path | None, kind: str, writes: Sequence[str] = ()) -> Any:
    """The locked output folder of a command (:class:`impactid.io.outputs.OutputFolder`), entered at the
    command's start so that the lock covers all its work; a context giving None when ``out`` is None."""
    from contextlib import nullcontext

    from impactid.io.outputs import OutputFolder

    return nullcontext() if out is None else OutputFolder(out, kind, writes)


def default_bench_out(presets: Sequence[str] | None = None, config: str | Path | None = None) -> str:
    """``reports/bench`` for the default sets; ``reports/bench-NAME`` after the presets (or the config
    file) otherwise, so that ``bench --preset iiwa`` never replaces the planar arm's folder."""
    from impactid.util.names import PRESET_NAMES

    if config:
        return f"reports/bench-{Path(config).stem}"
    if presets and tuple(presets) != tuple(PRESET_NAMES):
        return "reports/bench-" + "-".join(dict.fromkeys(presets))
    return "reports/bench"


# ---------------------------------------------------------------------------------------------- logs
@dataclass(frozen=True)
class RobotLog:
    """A log read for a robot, ready for an estimator.

    Attributes
    ----------
    log : Log
        The measurements, on a uniform clock (the log's own).
    robot : RobotSpec
        The robot the log was recorded on.
    model : RobotModel
        The model the estimators use: the robot's nominal one, or the ``--model`` file's.
    note : str or None
        What was done to the log on the way (resampling onto a uniform grid, splitting at gaps), or None.
    source : str
        Where the log came from (its path).
    segments : tuple of Log
        When the clock has gaps (:attr:`impactid.io.log.Log.gaps`): the stretches between them, each on a
        uniform clock, processed apart (``log`` is the first); empty otherwise.
    """

    log: Any
    robot: Any
    model: Any
    note: str | None
    source: str
    segments: tuple[Any, ...] = ()

    @property
    def parts(self) -> tuple[Any, ...]:
        """The log's segments, each on a uniform clock (the log itself when its clock has no gap)."""
        return self.segments or (self.log,)


def read_log(path: str | Path, *, robot: str | None = None, columns: str | None = None,
             topic: str | None = None) -> Any:
    """A log from a file: impactid's CSV/NPZ layout, a foreign CSV through a column map (``columns``: a
    TOML path or a shipped map's name), or a ROS 2 bag / MCAP file (``topic`` selects a JointState topic;
    ``robot`` names the joints a bag is matched by)."""
    from impactid.io.log import Log

    if columns or topic or Path(path).is_dir() or Path(path).suffix.lower() in (".mcap", ".db3"):
        from impactid.io.bags import load_foreign

        return load_foreign(path, columns=columns, topic=topic, robot=robot)
    return Log.load(path)


def robot_of(log: Any, robot: str | None = None, ee: str | None = None, source: str | Path | None = None) -> Any:
    """The robot of ``log``: ``robot`` (a name or a URDF path), else the log's metadata, else planar3;
    the two must agree when both are known (InputError otherwise, naming ``source``, the log's path, when
    the log's own metadata is at fault)."""
    from impactid.model import nominal_model
    from impactid.robots import get_robot

    named = log.robot
    try:
        spec = get_robot(robot or named or "planar3", ee)
    except ValueError as exc:
        if robot or source is None:
            raise
        raise _naming(source, exc) from exc  # the log's metadata names an unknown robot
    where = f"{source}: " if source is not None else ""
    digest = log.meta.get("urdf_sha256")
    same_urdf = bool(digest) and not spec.planar and digest == nominal_model(spec).urdf_sha256
    if robot and named and spec.name != named and not same_urdf:
        # a URDF given by another path than the simulation's is the same robot when its hash matches
        raise InputError(f"{where}the log was recorded on {named!r}, not on --robot {robot!r}"
                         + (" (and its urdf_sha256 differs)" if digest else ""))
    if digest and not spec.planar and not same_urdf:
        raise InputError(f"{where}the log was recorded with another URDF of {spec.name} (urdf_sha256 differs)")
    return spec


def model_for(spec: Any, model_file: str | Path | None = None) -> Any:
    """The model of robot ``spec``: the ``model_file``'s (from ``impactid calibrate``), else its nominal one."""
    if model_file:
        from impactid.io.model_files import load_model

        return load_model(model_file, spec.name)
    from impactid.model import nominal_model

    return nominal_model(spec)


def _naming(source: str | Path, exc: BaseException) -> InputError:
    """``exc`` as a one-line :class:`InputError` that names ``source`` (a file), unless it already does."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return InputError(text if str(source) in text else f"{source}: {text}")


MIN_SEGMENT_SAMPLES = 10
"""Segments of a log (between clock gaps) shorter than this are left out, and said so."""


def prepare_log(log: Any, spec: Any, model: Any, source: str | Path | None = None) -> tuple[Any, str | None]:
    """Check the log's units, sign and robot against the model (:mod:`impactid.io.plausibility`) and put
    it on a uniform clock; returns (log, note), the note saying what was resampled and what the data could
    not tell (None when there is nothing to say).  A refusal names ``source`` (the log's file), when given.
    A log whose clock has gaps is refused here (InputError): :func:`prepare_segments` splits it."""
    parts, note = prepare_segments(log, spec, model, source)
    if len(parts) > 1:
        raise InputError(f"{note}; this command takes one stretch at a time")
    return parts[0], note


def prepare_segments(log: Any, spec: Any, model: Any, source: str | Path | None = None) -> tuple[list[Any], str | None]:
    """:func:`prepare_log` for a log whose clock may have gaps: split at every gap (:meth:`Log.segments`),
    each segment checked and put on a uniform clock, segments shorter than :data:`MIN_SEGMENT_SAMPLES` left
    out; returns (segments, note), the note saying what was split, resampled, left out and what the data
    could not tell."""
    from impactid.io.log import MAX_DROP_RATIO
    from impactid.io.plausibility import check_log

    pieces = log.segments()
    notes: list[str] = []
    if len(pieces) > 1:
        spans = ", ".join(f"{seg.t[0]:.6g}-{seg.t[-1]:.6g} s" for seg in pieces[:6]) + (", ..." if len(pieces) > 6 else "")
        longest = max(float(seg.meta["segment"]["gap_before_s"] or 0.0) for seg in pieces)
        notes.append(f"the clock has {len(pieces) - 1} gap(s) longer than {MAX_DROP_RATIO:g} periods (the longest "
                     f"{longest:.3g} s): split into {len(pieces)} segments processed apart ({spans})")
    short = [seg for seg in pieces if seg.n_samples < MIN_SEGMENT_SAMPLES]
    if short:
        notes.append(f"{len(short)} segment(s) shorter than {MIN_SEGMENT_SAMPLES} samples left out")
    pieces = [seg for seg in pieces if seg.n_samples >= MIN_SEGMENT_SAMPLES]
    if not pieces:
        text = f"no stretch of the log between its clock's gaps has {MIN_SEGMENT_SAMPLES} samples"
        raise InputError(f"{source}: {text}" if source is not None else text)
    out, resampled, physics = [], [], []
    for seg in pieces:
        try:
            physics.extend(note for note in check_log(seg, model, spec.limits()) if note not in physics)
        except ValueError as exc:
            if source is None:
                raise
            raise _naming(source, exc) from exc
        if not seg.uniform:
            resampled.append(seg)
            seg = seg.resampled()
        out.append(seg)
    if resampled:
        jitter = max(seg.jitter for seg in resampled)
        drops = sum(seg.drops[0] for seg in resampled)
        longest = max(seg.drops[1] for seg in resampled)
        notes.append(f"the clock jitters by up to {100 * jitter:.0f} % of its {1e3 * resampled[0].dt:.3g} ms period"
                     + (f" and drops {drops} stretch(es) of up to {1e3 * longest:.3g} ms" if drops else "")
                     + ": resampled onto a uniform grid on the log's own clock (linear interpolation)")
    return out, "; ".join(notes + physics) or None


def open_log(path: str | Path, *, robot: str | None = None, ee: str | None = None, columns: str | None = None,
             topic: str | None = None, model_file: str | Path | None = None) -> RobotLog:
    """Read a log, resolve its robot and model, check it and put it on a uniform clock, split at its clock's
    gaps (see :func:`read_log`, :func:`robot_of`, :func:`model_for`, :func:`prepare_segments`)."""
    raw = read_log(path, robot=robot, columns=columns, topic=topic)
    spec = robot_of(raw, robot, ee, path)
    model = model_for(spec, model_file)
    parts, note = prepare_segments(raw, spec, model, path)
    return RobotLog(log=parts[0], robot=spec, model=model, note=note, source=str(path),
                    segments=tuple(parts) if len(parts) > 1 else ())


# ------------------------------------------------------------------------------------------ simulate
PLANAR_SCENARIOS = {"paper": 3, "link1": 1, "link2": 2}
"""The planar arm's named scenarios and the link each hits."""


def simulate(scenario: str | None = None, *, robot: str = "planar3", ee: str | None = None, link: int | None = None,
             sensors: str = "ideal", seed: int = 0, trajectory: str | Path | None = None) -> tuple[Any, Any]:
    """Simulate one run; returns (log with its truth, the scenario).

    Parameters
    ----------
    scenario : str or None
        ``paper`` / ``link1`` / ``link2`` (planar arm), ``impact`` (on ``link``, default the last),
        ``two-contact`` (n-DoF), ``free`` or ``excitation``; default ``paper`` on the planar arm and
        ``impact`` (on the last link) on any other robot.
    robot, ee : str
        The robot (a name or a URDF path) and, for a URDF, its chain's end link.
    link : int or None
        Link hit by ``scenario="impact"``.
    sensors : str
        Sensor preset.
    seed : int
        Seed of the scenario draw and the sensor noise.
    trajectory : path or None
        ``scenario="excitation"``: a trajectory file from ``impactid excite`` to run instead of random sinusoids.
    """
    from impactid.plant import excitation_scenario, random_scenario, simulate as run_plant
    from impactid.robots import get_robot

    seed = check_seed(seed)
    spec = get_robot(robot or "planar3", ee)
    if scenario is None:
        scenario = "paper" if spec.planar else "impact"
    scenario_rng, noise_rng = seeded_streams(seed, 2)
    if scenario in PLANAR_SCENARIOS and not spec.planar:
        raise InputError(f"--scenario {scenario} is the planar arm's; on {spec.name} use --scenario impact --link K")
    if link is not None and scenario != "impact":
        raise InputError("--link goes with --scenario impact")
    if trajectory is not None and scenario != "excitation":
        raise InputError("--trajectory goes with --scenario excitation")
    if scenario == "excitation":
        designed = None
        if trajectory is not None:
            from impactid.calibration.excitation import ExcitationError, read_trajectory

            try:
                designed = read_trajectory(trajectory)
            except ExcitationError as exc:
                raise InputError(str(exc)) from None
            if len(designed.offset) != spec.n_joints:
                raise InputError(f"--trajectory {trajectory}: {len(designed.offset)} joints, {spec.name} has {spec.n_joints}")
        drawn = excitation_scenario(scenario_rng, sensors=sensors, robot=spec, trajectory=designed)
    elif scenario == "two-contact":
        if spec.planar:
            raise InputError("--scenario two-contact needs an n-DoF robot (the planar arm takes one contact at a time)")
        from impactid.plant.scenario import two_contact_scenario

        drawn = two_contact_scenario(scenario_rng, spec, sensors=sensors)
    else:
        hit: int | None
        if scenario == "free":
            hit = None
        elif scenario == "impact":
            hit = spec.n_joints if link is None else link
            if not 1 <= hit <= spec.n_joints:
                raise InputError(f"--link must be 1..{spec.n_joints} on {spec.name}, got {hit}")
        else:
            hit = PLANAR_SCENARIOS[scenario]
        drawn = random_scenario(scenario_rng, link=hit, sensors=sensors, robot=spec, name=scenario)
    log = run_plant(drawn, noise_rng)
    log.meta["seed"] = seed
    return log, drawn


# ------------------------------------------------------------------------------------------ identify
def thresholds_from(text: str | None, estimator: Any, spec: Any) -> Any:
    """``--thresholds``: a thresholds file from ``impactid tune`` or comma-separated numbers (None: none)."""
    if text is None:
        return None
    path = Path(text)
    if path.suffix.lower() == ".json" or path.is_file():
        from impactid.tuning import load_thresholds

        return load_thresholds(path, estimator, spec.name)
    try:
        values = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise InputError(f"--thresholds {text!r}: expected a thresholds file or comma-separated numbers") from None
    return values


def identify(run: RobotLog | str | Path, *, estimator: Any = "momentum", threshold_window: float = 0.25,
             thresholds: Any = None, prior: Any = None, surface_tolerance_m: float | None = None,
             spatial_prior: Any = None, **log_options: Any) -> Any:
    """Detect, isolate and identify every collision in a log.

    Parameters
    ----------
    run : RobotLog or path
        A log from :func:`open_log`, or a path (then ``log_options`` go to :func:`open_log`).
    estimator : str or Estimator
        An estimator id, ``module:Class``, or an instance.
    threshold_window : float
        The log's first seconds, assumed collision-free, that set the thresholds.
    thresholds : str, array or ThresholdBand or None
        A thresholds file or comma-separated values (text), explicit per-channel values, or a band.
    prior : Prior or None
        Planar arm only: what is known of the contact.
    surface_tolerance_m : float or None
        n-DoF: how far the real surface may lie from the collision meshes, m (default: the robot's).
    spatial_prior : SpatialPrior or None
        n-DoF: what is known of the contact (a force direction or cone, its link, a region of it).

    Returns
    -------
    Identification
        Every event (``.events``, ``.collisions``, ``.first``), the residual and the thresholds used.  A log
        split at its clock's gaps is identified segment by segment (the thresholds from the first segment's
        window) and the results joined in time order (the residual: the segments' one after the other).
    """
    from impactid.estimators import make
    from impactid.identification import Prior, identify_log

    check_positive(threshold_window, "--threshold-window")
    if not isinstance(run, RobotLog):
        run = open_log(run, **log_options)
    est = make(estimator) if isinstance(estimator, str) else estimator
    prior = prior if prior is not None else Prior()
    if not prior.empty and not run.robot.planar:
        raise InputError("--prior-d, --prior-angle and --prior-normal apply to the planar arm only")
    if spatial_prior is not None and not spatial_prior.empty and run.robot.planar:
        raise InputError("--prior-direction, --prior-cone, --prior-link and --prior-region apply to n-DoF robots "
                         "(the planar arm takes --prior-d, --prior-angle, --prior-normal)")
    if spatial_prior is not None and spatial_prior.link is not None and spatial_prior.link > run.robot.n_joints:
        raise InputError(f"--prior-link {spatial_prior.link}: {run.robot.name} has links 1-{run.robot.n_joints}")
    config = None
    if surface_tolerance_m is not None:
        from impactid.identification import StageConfig
        from impactid.identification.spatial import SpatialConfig

        if not (math.isfinite(surface_tolerance_m) and 0 <= surface_tolerance_m <= 0.1):
            raise InputError(f"--surface-tolerance must be between 0 and 0.1 m, got {surface_tolerance_m!r}")
        if run.robot.planar:
            raise InputError("--surface-tolerance applies to n-DoF robots (3-D localization)")
        config = StageConfig(spatial=SpatialConfig(surface_tolerance_m=float(surface_tolerance_m)))
    if isinstance(thresholds, str):
        thresholds = thresholds_from(thresholds, est, run.robot)
    notes = [] if thresholds is not None else threshold_window_notes(run, threshold_window)
    parts = run.parts
    try:
        first = identify_log(parts[0], est, run.model, calibrate_s=threshold_window, thresholds=thresholds, prior=prior,
                             config=config, spatial_prior=spatial_prior)
        # a log split at its clock's gaps: every segment apart, with the first segment's thresholds
        later = thresholds if thresholds is not None else first.thresholds
        results = [first] + [identify_log(seg, est, run.model, thresholds=later, prior=prior, config=config,
                                          spatial_prior=spatial_prior) for seg in parts[1:]]
    except ValueError as exc:  # the stage refuses this log's content: say which log
        raise _naming(run.source, exc) from exc
    if len(parts) == 1:
        first.notes.extend(notes)
        return first
    from impactid.identification import Identification

    offsets = np.cumsum([0] + [seg.n_samples for seg in parts[:-1]])
    return Identification(
        events=sorted((e for r in results for e in r.events), key=lambda e: e.t_detect),
        residual=np.concatenate([r.residual for r in results]),
        thresholds=first.thresholds if first.thresholds.ndim == 1 else np.concatenate([r.thresholds for r in results]),
        glitches=[(int(k + off), ch) for r, off in zip(results, offsets) for k, ch in r.glitches],
        notes=notes + [note for r in results for note in r.notes])


MIN_WINDOW_SAMPLES = 100
"""Fewer samples than this in the threshold window, and the thresholds of a real log are only a guess."""


def threshold_window_notes(run: RobotLog, window_s: float) -> list[str]:
    """Can the log's first ``window_s`` seconds set thresholds for the rest of it?

    A real log (not simulated by impactid: its residual floor is the robot's, friction and model error
    included) is refused (InputError) when the arm moves much faster later than anywhere in the window: the
    thresholds of a robot at rest say nothing about its residual in motion (``no_torque.csv``: thresholds
    from 0.25 s at rest gave a 1,040 N "collision").  A window of fewer than :data:`MIN_WINDOW_SAMPLES`
    samples gives a note.  Simulated logs carry their truth, which tells how the thresholds do.
    """
    log = run.log
    if log.meta.get("scenario") is not None:
        return []
    n_cal = int(round(min(window_s / log.dt, log.n_samples)))
    if not 2 <= n_cal < log.n_samples:
        return []  # identify_log names the problem
    speed = np.abs(log.qd).max(axis=1)
    inside, later = float(speed[:n_cal].max()), float(speed[n_cal:].max())
    if later > 2.0 * inside + 0.2:
        raise InputError(f"{run.source}: thresholds from the first {window_s:g} s cannot bound this log: the arm "
                         f"moves at most {inside:.2f} rad/s there and up to {later:.2f} rad/s later, where a real "
                         "robot's residual is many times larger (friction, model error); give --threshold-window S "
                         "over collision-free motion, or --thresholds from impactid tune --free-logs")
    if n_cal < MIN_WINDOW_SAMPLES:
        return [f"thresholds from {n_cal} samples ({window_s:g} s at the log's start): too few to know a real robot's "
                "free-motion residual; detections near them may be false (a longer --threshold-window, or "
                "--thresholds from impactid tune --free-logs)"]
    return []


# ----------------------------------------------------------------------------------------- calibrate
def calibrate(runs: Sequence[RobotLog], *, model: Any = None, window_s: float = 0.05, friction: bool = True,
              fit: str = "auto", offsets: str = "per-log", load_friction: bool = False, torque_delay_s: float = 0.0,
              torque_bandwidth_hz: float = 0.0, validate: Sequence[RobotLog] = (), holdout: float = 0.0,
              prior_scale: float = 1.0) -> Any:
    """Identify the robot's dynamic parameters and friction from collision-free logs (all of one robot;
    :func:`impactid.calibration.calibrate` says what each option does), and validate the result on data the fit
    did not see.

    Parameters
    ----------
    runs : sequence of RobotLog
        The logs to fit (every segment of each).
    model : RobotModel or None
        The nominal model to start from (default: the first log's).
    validate : sequence of RobotLog
        Held-out logs (``--validate``).
    holdout : float
        The last fraction of every fitted log (each of its segments) held out instead of fitted, 0..0.9.
    prior_scale : float
        Every spread of the prior (:class:`impactid.calibration.NominalUncertainty`) times this.

    Returns
    -------
    CalibrationResult
        With ``validation`` (:class:`impactid.calibration.validate.Validation`) when anything was held out.
    """
    from impactid.calibration import NominalUncertainty, calibrate as fit_model
    from impactid.calibration.validate import validate as held_out_floors

    check_positive(window_s, "--window")
    check_positive(prior_scale, "--prior-scale")
    for value, flag, top in ((torque_delay_s, "--torque-delay", 0.1), (torque_bandwidth_hz, "--torque-bandwidth", 1e6)):
        if not (math.isfinite(value) and 0 <= value <= top):
            raise InputError(f"{flag} must be a number in 0..{top:g}, got {value:g}")
    if not (math.isfinite(holdout) and 0 <= holdout <= 0.9):
        raise InputError(f"--holdout must be a fraction in 0..0.9, got {holdout:g}")
    nominal = model if model is not None else runs[0].model
    fitted, held, starts, sources = [], [], [], []
    for run in runs:
        for k, part in enumerate(run.parts):
            name = run.source if len(run.parts) == 1 else f"{run.source}#{k + 1}"
            if holdout > 0:
                cut = int(round(part.n_samples * (1.0 - holdout)))
                fitted.append(part.slice(0, cut))
                held.append(part)
                starts.append(cut)
                sources.append(f"{name}: the last {100 * holdout:.0f} % ({part.t[cut] - part.t[0]:.3g}-"
                               f"{part.t[-1] - part.t[0]:.3g} s from its start)")
            else:
                fitted.append(part)
    for run in validate:
        for k, part in enumerate(run.parts):
            held.append(part)
            starts.append(0)
            sources.append(run.source if len(run.parts) == 1 else f"{run.source}#{k + 1}")
    result = fit_model(fitted, nominal, window_s=window_s, friction=friction, fit=fit, offsets=offsets,
                       load=load_friction, torque_delay_s=torque_delay_s, torque_bandwidth_hz=torque_bandwidth_hz,
                       uncertainty=NominalUncertainty().scaled(prior_scale))
    if held:
        try:
            check = held_out_floors(nominal, result.model.with_unidentifiable_of(nominal), held, sources, starts)
        except ValueError as exc:
            raise InputError(f"held-out data: {exc}") from None
        result = replace(result, validation=check)
    return result


# -------------------------------------------------------------------------------------------- excite
def excite(*, robot: str = "planar3", ee: str | None = None, duration_s: float = 10.0, rate_hz: float = 1000.0,
           harmonics: int = 5, max_hz: float | None = None, speed: float = 1.0, seed: int = 0,
           out: str | Path | None = None, budget: int = 1500) -> Any:
    """Design an exciting trajectory for ``robot`` (:mod:`impactid.calibration.excitation`) and write it to ``out``
    (CSV: a metadata line with its coefficients, then t, q, q_dot, q_ddot at ``rate_hz``); returns the design."""
    from impactid.calibration.excitation import ExcitationError, design_excitation
    from impactid.io.log import atomic_write_bytes
    from impactid.robots import get_robot

    check_seed(seed)
    check_positive(rate_hz, "--rate")
    if rate_hz > 10_000:
        raise InputError(f"--rate must be at most 10000 Hz, got {rate_hz:g}")
    spec = get_robot(robot or "planar3", ee)
    try:
        design = design_excitation(spec, duration_s=duration_s, harmonics=harmonics, max_hz=max_hz, speed=speed,
                                   seed=seed, budget=budget)
    except ExcitationError as exc:
        raise InputError(str(exc)) from None
    if out is not None:
        atomic_write_bytes(Path(out), design.to_csv_bytes(rate_hz))
    return design


def open_logs(paths: Sequence[str | Path], *, robot: str | None = None, ee: str | None = None,
              columns: str | None = None, topic: str | None = None,
              model_file: str | Path | None = None) -> list[RobotLog]:
    """Several logs of one robot: the first log decides the robot and the model, every log is read, checked,
    put on a uniform clock and split at its clock's gaps (see :func:`open_log`)."""
    raws = [read_log(p, robot=robot, columns=columns, topic=topic) for p in paths]
    spec = robot_of(raws[0], robot, ee, paths[0])
    model = model_for(spec, model_file)
    out = []
    for path, raw in zip(paths, raws):
        parts, note = prepare_segments(raw, spec, model, path)
        out.append(RobotLog(log=parts[0], robot=spec, model=model, note=note, source=str(path),
                            segments=tuple(parts) if len(parts) > 1 else ()))
    return out


# -------------------------------------------------------------------------------------------- replay
def replay(paths: Sequence[str | Path], *, free: Sequence[str | Path] = (), robot: str | None = None,
           ee: str | None = None, columns: str | None = None, topic: str | None = None,
           model_file: str | Path | None = None, estimators: Sequence[str] | None = None,
           false_alarms_per_hour: float = 1.0, out: str | Path | None = None) -> dict[str, Any]:
    """What real logs show (:mod:`impactid.comparison.replay`): floors, thresholds, detections, friction;
    written to ``out`` (replay.json, replay.md, figures/) when given.  Returns the results without their
    traces."""
    from impactid.comparison.replay import DEFAULT_ESTIMATORS, NamedLog, jsonable, replay as replay_logs
    from impactid.estimators import get_class

    if not (math.isfinite(false_alarms_per_hour) and false_alarms_per_hour > 0):
        raise InputError("--false-alarms-per-hour must be a positive finite number")
    with output_folder(out, "replay", REPLAY_FILES) as folder:  # locked before any work
        names = tuple(estimators or DEFAULT_ESTIMATORS)
        for est in names:
            get_class(est)
        loaded = [(p, NamedLog(Path(p).name, read_log(p, robot=robot, columns=columns, topic=topic))) for p in paths]
        extra = [(p, NamedLog(Path(p).name, read_log(p, robot=robot, columns=columns, topic=topic))) for p in free]
        spec = robot_of(loaded[0][1].log, robot, ee, loaded[0][0])
        model = model_for(spec, model_file)

        def split(path: Any, named: Any) -> list[Any]:  # a log whose clock has gaps: its segments, processed apart
            parts = prepare_segments(named.log, spec, model, path)[0]
            return [NamedLog(named.name if len(parts) == 1 else f"{named.name}#{k + 1}", part)
                    for k, part in enumerate(parts)]

        prepared = [part for p, x in loaded for part in split(p, x)]
        free_logs = [part for p, x in extra for part in split(p, x)] or prepared[:1]
        for x in free_logs:
            check_collision_free(x.log, x.name, "--free" if extra else "the first log")
        if len({x.name for x in prepared}) != len(prepared):
            raise InputError("two logs have the same file name; rename one")
        results = replay_logs(prepared, free_logs, spec, model, names, false_alarms_per_hour)
        if folder is not None:
            from impactid.report import replay as replay_report

            figs = replay_report.draw(results, folder)
            folder.write_text("replay.md", replay_report.markdown(results, figs))
            folder.write_text("replay.json", json.dumps(jsonable(results), indent=1, sort_keys=True, allow_nan=False) + "\n")
            folder.commit()
    return jsonable(results)


def check_collision_free(log: Any, name: str, role: str) -> None:
    """Refuse (InputError) a log whose own truth columns hold a contact where a collision-free one is needed
    (``role`` says which: the first log, or a ``--free`` one)."""
    from impactid.util.clock import describe_time

    if not log.has_truth:
        return
    contact = np.asarray(log.contact_link) != 0
    if not contact.any():
        return
    rows = np.flatnonzero(contact)
    links = sorted({int(k) for k in np.asarray(log.contact_link)[rows]})
    peak = float(np.max(np.linalg.norm(np.asarray(log.force)[rows], axis=1)))
    raise InputError(f"{name}: its truth columns hold a contact (link {', '.join(map(str, links))}, "
                     f"{describe_time(log.t, float(log.t[rows[0]]))} to {describe_time(log.t, float(log.t[rows[-1]]))}, "
                     f"up to {peak:.0f} N): it is not collision-free, yet {role} sets the floors and thresholds; "
                     "give a collision-free log first, or with --free")


# --------------------------------------------------------------------------------------------- bench
def scenario_sets(config: str | Path | None = None, presets: Sequence[str] | None = None) -> tuple[Any, ...]:
    """The scenario sets of a benchmark TOML file, or of built-in presets (default: the planar ones)."""
    from impactid.comparison.scenarios import load_config, preset_sets
    from impactid.util.names import PRESET_NAMES

    if config and presets:
        raise InputError("give --config or --preset, not both")
    if config:
        return load_config(config)
    return tuple(s for n in (presets or PRESET_NAMES) for s in preset_sets(n))


def bench(out: str | Path | None = None, *, sets: Sequence[Any] | None = None, config: str | Path | None = None,
          presets: Sequence[str] | None = None, seed: int = 0, quick: bool = False, workers: int | None = None,
          executor: str = "local", scheduler: str | None = None, time_limit_s: float = 120.0,
          model_file: str | None = None, thresholds_file: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Run a benchmark and write its folder ``out`` (results.json, table3.md, report.md, report.html,
    figures/; default :func:`default_bench_out`); returns the results document.

    The scenario sets are ``sets``, or those of a benchmark TOML file ``config``, or of built-in
    ``presets`` (default: the planar arm's; see :func:`scenario_sets`).  The output folder is checked and
    locked first, then everything else is checked before the first simulation: the options, the sets,
    every estimator, the model and thresholds files.
    """
    from impactid.comparison.bench import default_workers, prepare_bench, run_bench
    from impactid.comparison.executors import Executor
    from impactid.comparison.results import dumps
    from impactid.report.render import write_outputs

    if config and presets:
        raise InputError("give --config or --preset, not both")
    check_workers(workers)
    check_positive(time_limit_s, "--time-limit")
    seed = check_seed(seed)
    out = out if out is not None else default_bench_out(presets, config)
    with output_folder(out, "bench", BENCH_FILES) as folder:  # locked before any work
        if sets is None:
            sets = scenario_sets(config, presets)
        try:
            inputs = prepare_bench(sets, model_file, thresholds_file)
        except ValueError as exc:  # an estimator of the sets, or the model or thresholds file, is refused
            named = [str(x) for x in (model_file, thresholds_file) if x]
            if not config or any(x in str(exc) for x in named):
                raise
            raise _naming(config, exc) from exc  # the benchmark file names that estimator
        kind = "dask" if scheduler else executor
        workers = workers or default_workers()
        t_start = time.perf_counter()
        with Executor(kind, workers, scheduler) as pool:
            results = run_bench(inputs, pool, seed=seed, quick=quick, workers=workers, time_limit_s=time_limit_s,
                                progress=progress)
            t0 = time.perf_counter()
            write_outputs(results, folder, pool)
        results["timing"]["phases_s"]["report"] = time.perf_counter() - t0
        results["timing"]["wall_s"] = time.perf_counter() - t_start
        folder.write_text("results.json", dumps(results))  # with the report's own time
        folder.commit()
    return results


def render_report(folder: str | Path) -> None:
    """Re-render a benchmark folder's table3.md, report.md, report.html and figures/ from its results.json
    (the folder locked before it is read)."""
    from impactid.report.render import render

    render(Path(folder))


# ---------------------------------------------------------------------------------------------- tune
def tune(*, preset: str = "realistic", config: str | Path | None = None, free_logs: Sequence[str | Path] = (),
         robot: str | None = None, ee: str | None = None, columns: str | None = None, topic: str | None = None,
         false_alarms_per_hour: float | None = None, max_delay_ms: float | None = None, free_hours: float = 0.05,
         impact_runs: int = 40, seed: int = 0, workers: int | None = None,
         out: str | Path = "reports/tune") -> dict[str, Any]:
    """Operating curves and thresholds for a false-alarm or delay target (:mod:`impactid.tuning.curves`),
    from simulated runs of a scenario set (or a robot's own collision-free logs) and simulated impacts;
    writes thresholds.json, tune.json, tune.md and figures/ to ``out`` (locked from the start).  Returns
    the results."""
    for value, flag in ((false_alarms_per_hour, "--false-alarms-per-hour"), (max_delay_ms, "--max-delay-ms"),
                        (free_hours, "--free-hours")):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{flag} must be a positive finite number")
    if free_hours > 10:
        raise InputError("--free-hours must be at most 10 (a longer tune is a sweep)")
    if not 1 <= impact_runs <= 10_000:
        raise InputError("--impact-runs must be 1..10000")
    check_workers(workers)
    seed = check_seed(seed)
    with output_folder(out, "tune", TUNE_FILES) as folder:  # locked before any work
        return _tune(folder, preset, config, free_logs, robot, ee, columns, topic, false_alarms_per_hour,
                     max_delay_ms, free_hours, impact_runs, seed, workers)


def _tune(folder: Any, preset: str, config: Any, free_logs: Sequence[str | Path], robot: str | None,
          ee: str | None, columns: str | None, topic: str | None, false_alarms_per_hour: float | None,
          max_delay_ms: float | None, free_hours: float, impact_runs: int, seed: int,
          workers: int | None) -> dict[str, Any]:
    """The work of :func:`tune` inside its locked output folder."""
    from impactid.comparison.bench import default_workers
    from impactid.comparison.executors import Executor
    from impactid.comparison.runner import Task
    from impactid.comparison.scenarios import load_config, preset as preset_set
    from impactid.comparison.tune_runs import FREE_RUN_S, log_run, simulated_run
    from impactid.report import tune as tune_report
    from impactid.tuning.curves import thresholds_document, tune as tune_curves

    s = load_config(config)[0] if config else preset_set(preset)
    real_free = None
    if free_logs:
        real_free = []
        for path in free_logs:
            raw = read_log(path, robot=robot or s.robot, columns=columns, topic=topic)
            spec = robot_of(raw, robot, ee, path)
            if spec.name != s.robot:
                raise InputError(f"{path}: recorded on {spec.name}, but the scenario set {s.name!r} runs {s.robot}")
            model = model_for(spec)
            for part in prepare_segments(raw, spec, model, str(path))[0]:
                real_free.append(log_run(part, model, s))
    t0 = time.perf_counter()
    n_free = 0 if real_free else max(1, int(math.ceil(free_hours * 3600 / FREE_RUN_S)))
    sset = replace(s, free_run_s=FREE_RUN_S)
    tasks = ([Task(0, sset, "free", k, seed) for k in range(n_free)]
             + [Task(0, sset, "impact", k, seed) for k in range(impact_runs)])
    with Executor("local", workers or default_workers()) as executor:
        runs = [r for r in executor.map(simulated_run, tasks, "tune runs") if r is not None]
    if real_free:
        runs = real_free + [r for r in runs if r["impact"] is not None]
    labels = [label for _, variant, label in s.labels() if variant == "nominal"]
    described = (f"{max_delay_ms:g} ms median delay" if max_delay_ms is not None
                 else f"{false_alarms_per_hour or 1.0:g} false alarm(s) per hour")
    free_runs = [r for r in runs if r["impact"] is None]
    results = {
        "set": s.name, "robot": s.robot, "sensors": s.sensors, "target": described, "seed": seed,
        "impact_runs": sum(r["impact"] is not None for r in runs), "free_logs": [str(p) for p in free_logs],
        "free_hours": sum(next(iter(r["residuals"].values())).shape[0] * r["dt"] for r in free_runs if r["residuals"]) / 3600,
        "estimators": tune_curves(runs, labels, false_alarms_per_hour, max_delay_ms),
    }
    results["wall_s"] = time.perf_counter() - t0
    tune_report.figure(results, folder.path("figures/operating_curves.png"))
    folder.write_text("tune.md", tune_report.markdown(results))
    folder.write_text("tune.json", json.dumps(results, indent=1, sort_keys=True, allow_nan=False) + "\n")
    folder.write_text("thresholds.json", json.dumps(thresholds_document(results), indent=1, sort_keys=True) + "\n")
    folder.commit()
    results["labels"] = labels
    results["out"] = str(folder.folder)
    return results


# --------------------------------------------------------------------------------------------- sweep
def sweep(spec: str | Path, *, seed: int = 0, workers: int | None = None, executor: str = "local",
          scheduler: str | None = None, chunk: int | None = None, out: str | Path = "reports/sweep") -> dict[str, Any]:
    """Run a sweep spec (:mod:`impactid.comparison.sweep`) and write sweep.csv (+ .parquet), sweep.md,
    sweep.json and figures/ to ``out``; returns ``{"meta", "summary", "parquet"}``."""
    from impactid.comparison.bench import check_estimators, default_workers
    from impactid.comparison.executors import Executor
    from impactid.comparison.runner import run_benchmark
    from impactid.comparison.sweep import MAX_SPEC_BYTES, parse_spec, rows_of, summary, to_csv, to_parquet
    from impactid.io.inputfiles import read_text
    from impactid.report import sweep as sweep_report

    seed = check_seed(seed)
    check_workers(workers)
    if chunk is not None and not 1 <= chunk <= 100_000:
        raise InputError("--chunk must be 1..100000")
    with output_folder(out, "sweep", SWEEP_FILES) as folder:  # locked before any work
        path = Path(spec)
        points = parse_spec(read_text(path, "sweep spec", MAX_SPEC_BYTES, InputError), str(path), seed)
        sets = [s for _, s in points]
        try:
            check_estimators(sets)
        except ValueError as exc:
            raise _naming(path, exc) from exc
        kind = "dask" if scheduler else executor
        workers = workers or default_workers()
        t0 = time.perf_counter()
        with Executor(kind, workers, scheduler, chunk=chunk) as pool:
            t_ready = time.perf_counter()
            raw = run_benchmark(sets, seed=seed, quick=False, executor=pool)
            wall = time.perf_counter() - t_ready
            retried, failed_chunks, lost = pool.retried, pool.failed_chunks, pool.lost_workers
            describe, cost = pool.describe, pool.overhead
        rows = rows_of(points, raw)
        table = summary(rows, points)
        n_runs = int(cost["items"])
        compute = cost["busy_s"]
        meta = {"spec": path.name, "points": len(points), "estimators": len({r["estimator"] for r in rows}),
                "runs": n_runs, "rows": len(rows), "executor": describe, "workers": workers, "seed": seed,
                "wall_s": wall, "startup_s": t_ready - t0, "compute_s": compute,
                "cost_per_run_s": compute / max(n_runs, 1), "overhead_fraction": cost["fraction"],
                "overhead_per_run_s": cost["per_item_s"], "retried": retried + lost,
                "failed_tasks": raw["failed_tasks"] + failed_chunks, "lost_workers": lost}
        folder.write_text("sweep.csv", to_csv(rows))
        parquet = to_parquet(rows)
        if parquet is not None:
            folder.write_bytes("sweep.parquet", parquet)
        sweep_report.figures(table, folder)
        folder.write_text("sweep.md", sweep_report.markdown(meta, table))
        folder.write_text("sweep.json", json.dumps({"meta": meta, "summary": table}, indent=1, sort_keys=True,
                                                   allow_nan=False) + "\n")
        folder.commit()
    return {"meta": meta, "summary": table, "parquet": parquet is not None, "out": str(folder.folder)}



# --------------------------------------------------------------------------------------------- online
def monitor(robot: str | Any = "planar3", *, estimator: Any = "momentum", dt: float = 1e-3, ee: str | None = None,
            model_file: str | Path | None = None, thresholds: Any = None, threshold_window: float = 0.25,
            prior: Any = None, config: Any = None, identify_in: str = "step") -> Any:
    """A streaming :class:`~impactid.identification.monitor.Monitor` for a robot, ready to ``step``.

    Parameters
    ----------
    robot : str or RobotSpec
        A robot name or a URDF path (or a spec from :func:`impactid.robots.get_robot`).
    estimator : str or Estimator
        An estimator id, ``module:Class``, or an instance.
    dt : float
        The stream's sample period, s.
    ee, model_file
        The chain's end link of a URDF given by path; a model JSON from ``impactid calibrate``.
    thresholds : str, array or None
        A thresholds file from ``impactid tune`` or comma-separated values (text), or values; None calibrates
        them on the stream's first ``threshold_window`` seconds (assumed collision-free).
    prior, config
        Planar arm's prior; the shared stage's :class:`~impactid.identification.StageConfig`.
    identify_in : str
        ``"step"`` (the closing step identifies the event) or ``"process"`` (a worker process does, every step stays
        short; close the monitor when done): see :data:`impactid.identification.monitor.IDENTIFY_IN`.
    """
    from impactid.estimators import make
    from impactid.identification.monitor import Monitor
    from impactid.robots import get_robot

    check_positive(threshold_window, "--threshold-window")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise InputError(f"--dt must be a positive finite number of seconds, got {dt!r}")
    spec = get_robot(robot, ee) if isinstance(robot, (str, Path)) else robot
    model = model_for(spec, model_file)
    est = make(estimator) if isinstance(estimator, str) else estimator
    if isinstance(thresholds, str):
        thresholds = thresholds_from(thresholds, est, spec)
    try:
        return Monitor(model, est, float(dt), thresholds=thresholds, calibrate_s=threshold_window, config=config,
                       prior=prior, identify_in=identify_in)
    except ValueError as exc:
        raise InputError(str(exc).splitlines()[0]) from exc


def _percentiles_us(values: Any) -> dict[str, float | None]:
    if len(values) == 0:
        return {"p50": None, "p99": None, "max": None}
    arr = np.frombuffer(values, dtype=float) * 1e6 if not isinstance(values, np.ndarray) else values * 1e6
    return {"p50": float(np.percentile(arr, 50)), "p99": float(np.percentile(arr, 99)), "max": float(arr.max())}


MAX_WARNINGS_SHOWN = 10
"""Warnings of one kind shown on stderr by :func:`watch` before it only counts them."""


def watch(source: Any = "-", *, robot: str | None = None, ee: str | None = None, estimator: Any = "momentum",
          model_file: str | Path | None = None, thresholds: Any = None, threshold_window: float = 0.25,
          columns: str | None = None, dt: float | None = None, udp: str | None = None,
          idle_timeout: float | None = None, realtime: bool = False, on_event: Any = None,
          on_warning: Any = None, identify_in: str | None = None) -> dict[str, Any]:
    """Monitor a stream of samples and report each event the moment it is known (``impactid watch``).

    Parameters
    ----------
    source : str, Path or iterable of str
        A file of CSV or JSON lines (:mod:`impactid.io.stream`), ``"-"`` for standard input, or lines;
        ignored with ``udp``.
    robot, ee, estimator, model_file, thresholds, threshold_window
        As for :func:`monitor`.  The robot defaults to the stream's ``# impactid`` metadata, the column
        map's, else planar3.
    columns : str or None
        A column map (a TOML path or a shipped map's name) for a foreign CSV.
    dt : float or None
        The sample period, s; by default the stream's metadata, else the first two samples' step.
    udp : str or None
        ``HOST:PORT`` to receive datagrams of lines from instead of ``source``.
    idle_timeout : float or None
        With ``udp``: end when no datagram came for this long, s (None: run until interrupted).
    realtime : bool
        Replay the source on its own clock: sample k is processed when ``t_k - t_0`` has passed since the
        first; a sample whose step ends after the next one was due counts as late.
    on_event : callable or None
        Called with one dict per event as it becomes known (:meth:`MonitorEvent.to_dict` and ``step_us``, the
        latency of the step that produced it, µs).
    on_warning : callable or None
        Called with a one-line message for each of the first :data:`MAX_WARNINGS_SHOWN` warnings of a kind
        (malformed, out-of-order, irregular or late samples); every one is counted.
    identify_in : str or None
        Where a closed event is identified (:func:`monitor`): None = in a worker process for a live stream
        (``realtime`` or ``udp``: no step waits for the solver), in the closing step otherwise (a file or standard
        input replayed as fast as it reads: each identification reported at a fixed sample).

    Returns
    -------
    dict
        The summary: samples, per-step latency p50/p99/max (µs, ``time.perf_counter``), the events and their
        delays, the counted bad, out-of-order, irregular and (with ``realtime``) late samples.
    """
    from array import array

    from impactid.io.stream import META_PREFIX, SampleReader, StreamError, StreamHeaderError
    from impactid.robots import get_robot

    check_positive(threshold_window, "--threshold-window")
    check_positive(dt, "--dt")
    check_positive(idle_timeout, "--idle-timeout")
    from impactid.identification.monitor import IDENTIFY_IN

    if identify_in is None:
        identify_in = "process" if realtime or udp is not None else "step"
    if identify_in not in IDENTIFY_IN:
        raise InputError(f"--identify-in must be one of {', '.join(IDENTIFY_IN)}, got {identify_in!r}")
    if udp is not None and realtime:
        raise InputError("--realtime replays a file on its own clock; a --udp stream already runs on the sender's")
    if udp is not None and isinstance(source, (str, Path)) and str(source) != "-":
        raise InputError(f"give a source file ({source}) or --udp {udp}, not both")
    if idle_timeout is not None and udp is None:
        raise InputError("--idle-timeout applies to --udp only")
    cmap = None
    if columns:
        from impactid.io.columnmap import load_column_map

        cmap = load_column_map(columns)
    if udp is not None:
        from impactid.io.stream import parse_address, udp_lines

        lines: Any = udp_lines(*parse_address(udp), idle_timeout=idle_timeout)
    elif isinstance(source, (str, Path)):
        lines = _text_lines(source)
    else:
        lines = iter(source)
    counts = {"bad": 0, "out_of_order": 0, "irregular": 0, "late": 0}
    shown: dict[str, int] = {}

    def warn(kind: str, message: str) -> None:
        counts[kind] += 1
        shown[kind] = shown.get(kind, 0) + 1
        if on_warning is not None and shown[kind] <= MAX_WARNINGS_SHOWN:
            last = shown[kind] == MAX_WARNINGS_SHOWN
            on_warning(message + (f" (further {kind.replace('_', '-')} samples are only counted)" if last else ""))

    state: dict[str, Any] = {"meta": {}, "reader": None, "monitor": None, "spec": None}
    latencies = array("d")
    reported: list[dict[str, Any]] = []

    def emit(found: list[Any], step_s: float) -> None:
        planar = state["spec"].planar
        for ev in found:
            record = ev.to_dict(planar=planar)
            record["step_us"] = step_s * 1e6
            reported.append({"kind": ev.kind, "sample": ev.sample, "t_detect": ev.event.t_detect,
                             "link": ev.event.link, "status": ev.event.status, "delay_samples": ev.delay_samples,
                             "delay_s": ev.delay_s, "step_us": step_s * 1e6})
            if on_event is not None:
                on_event(record)

    def given_period() -> float | None:
        period = dt if dt is not None else state["meta"].get("dt")
        ok = isinstance(period, (int, float)) and not isinstance(period, bool) and math.isfinite(period) and period > 0
        return float(period) if ok else None

    def build(first_t: float, second_t: float | None) -> None:
        period = given_period()
        if period is None:
            assert second_t is not None
            period = second_t - first_t
        state["monitor"] = monitor(state["spec"], estimator=estimator, dt=float(period), model_file=model_file,
                                   thresholds=thresholds, threshold_window=threshold_window, identify_in=identify_in)

    pending: list[Any] = []  # samples before the period is known
    timing = {"wall0": 0.0, "t0": 0.0, "last_t": -math.inf}
    n_lines = 0
    interrupted = False

    def feed(sample: Any) -> None:
        mon = state["monitor"]
        period = mon.dt
        if realtime:  # sleep until shortly before the sample is due, then wait for it on the clock (a sleep's
            # wake-up overshoots by up to milliseconds on a loaded or virtual machine)
            due = timing["wall0"] + (sample.t - timing["t0"])
            wait = due - time.perf_counter() - REALTIME_SPIN_S
            if wait > 0:
                time.sleep(wait)
            while time.perf_counter() < due:
                pass
        start = time.perf_counter()
        try:
            found = mon.step(sample.t, sample.q, sample.qd, sample.tau_m, sample.qdd, sample.base_wrench)
        except ValueError as exc:
            warn("bad", f"sample at t={sample.t!r} refused: {str(exc).splitlines()[0]}")
            return
        end = time.perf_counter()
        latencies.append(end - start)
        if realtime and end > due + period:
            warn("late", f"sample at t={sample.t!r} processed {1e3 * (end - due):.3f} ms after it was due")
        emit(found, end - start)

    try:
        for line in lines:
            n_lines += 1
            reader = state["reader"]
            if reader is None:
                text = line.strip().lstrip("\ufeff")
                if cmap is None and text.startswith(META_PREFIX.strip()) and not state["meta"]:
                    try:
                        meta = json.loads(text[len(META_PREFIX.strip()):])
                    except ValueError:
                        meta = None
                    state["meta"] = meta if isinstance(meta, dict) else {}
                    continue
                if cmap is None and (not text or text.startswith("#")):
                    continue
                named = state["meta"].get("robot") if cmap is None else cmap.robot
                wanted = robot or named or "planar3"
                spec = get_robot(wanted, ee)
                if robot and isinstance(named, str) and named != spec.name:
                    where = "the stream was recorded on" if cmap is None else f"the column map {cmap.source} is for"
                    raise InputError(f"{where} {named!r}, not --robot {robot!r}")
                state["spec"] = spec
                try:
                    reader = state["reader"] = SampleReader(spec.n_joints, cmap)
                except StreamError as exc:
                    raise InputError(str(exc)) from exc
            try:
                sample = reader.read(line)
            except StreamHeaderError as exc:
                raise InputError(f"{_stream_name(source, udp)}: {exc}") from exc
            except StreamError as exc:
                warn("bad", f"line {n_lines}: {exc}")
                continue
            if sample is None:
                continue
            if not sample.t > timing["last_t"]:
                warn("out_of_order", f"line {n_lines}: t={sample.t!r} does not follow t={timing['last_t']!r}: skipped")
                continue
            if state["monitor"] is not None:
                period = state["monitor"].dt
                if abs(sample.t - timing["last_t"] - period) > 0.5 * period:
                    warn("irregular", f"line {n_lines}: a step of {1e3 * (sample.t - timing['last_t']):.4g} ms on a "
                                      f"{1e3 * period:.4g} ms clock (the monitor assumes a uniform one)")
            timing["last_t"] = sample.t
            if state["monitor"] is None:
                pending.append(sample)
                if given_period() is None and len(pending) < 2:
                    continue
                build(pending[0].t, pending[1].t if len(pending) > 1 else None)
                timing["wall0"], timing["t0"] = time.perf_counter(), pending[0].t
                for held in pending:
                    feed(held)
                pending.clear()
                continue
            feed(sample)
    except KeyboardInterrupt:
        interrupted = True
    if state["monitor"] is None and pending:
        warn("bad", "the stream ended after one sample: no sample period to monitor it with (give --dt)")
    mon = state["monitor"]
    if mon is not None:
        start = time.perf_counter()
        last = mon.finish()
        emit(last, time.perf_counter() - start)
        mon.close()
    spec = state["spec"]
    summary: dict[str, Any] = {
        "kind": "summary", "robot": None if spec is None else spec.name,
        "estimator": None if mon is None else mon.estimator.id, "dt": None if mon is None else mon.dt,
        "samples": len(latencies), "lines": n_lines, "bad_samples": counts["bad"],
        "out_of_order_samples": counts["out_of_order"], "irregular_steps": counts["irregular"],
        "late_samples": counts["late"] if realtime else None, "identify_in": identify_in,
        "step_us": _percentiles_us(latencies),
        "thresholds": None if mon is None or mon.thresholds is None else [float(x) for x in mon.thresholds],
        "detection_delay_samples": None if mon is None else mon.need - 1,
        "identification_delay_after_event_samples": None if mon is None else mon.quiet_need - 1,
        "events": reported, "interrupted": interrupted,
    }
    return summary


REALTIME_SPIN_S = 3e-4
"""``watch --realtime``: how long before a sample is due the replay stops sleeping and watches the clock, s."""


def _stream_name(source: Any, udp: str | None) -> str:
    if udp is not None:
        return f"udp {udp}"
    return "standard input" if str(source) == "-" else str(source)


def _text_lines(source: str | Path) -> Any:
    """The lines of a file, or of standard input for ``"-"``."""
    import sys

    if str(source) == "-":
        yield from sys.stdin
        return
    path = Path(source)
    if not path.is_file():
        raise InputError(f"{path}: no such file" if not path.exists() else f"{path}: not a regular file")
    with path.open("r", encoding="utf-8", errors="replace") as fh:
        yield from fh


def __getattr__(name: str) -> Any:
    """``api.Monitor`` and ``api.MonitorEvent``, imported when first asked for (``impactid --help`` stays fast)."""
    if name in ("Monitor", "MonitorEvent"):
        from impactid.identification import monitor as _monitor

        return getattr(_monitor, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["InputError", "Monitor", "MonitorEvent", "RobotLog", "bench", "calibrate", "default_bench_out", "excite",
           "output_folder", "identify", "model_for", "monitor", "open_log", "open_logs", "prepare_log", "prepare_segments",
           "read_log", "render_report", "replay", "robot_of", "scenario_sets", "simulate", "sweep", "thresholds_from",
           "tune", "watch"]
