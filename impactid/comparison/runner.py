"""The benchmark runner: every scenario of every set through every estimator and the shared stage.

The work is a list of :class:`Task` values, each a pure function of its own seed (the scenario, the
sensor noise and the model error are drawn from it), mapped in order by an
:class:`~impactid.comparison.executors.Executor`: the results are the same bytes whatever runs them.
Three phases: for a set with a calibrated-model variant, one collision-free excitation run of its
plant identifies the model; collision-free calibration runs set each estimator's thresholds; then the
impact and collision-free evaluation runs are scored against the truth.

Each estimator runs isolated inside a task: an exception, ``SystemExit``, a residual of the wrong shape
or with NaN, or a run longer than the time limit marks that estimator ``failed`` for that run, with the
reason, and the others go on.  Estimators get read-only views of the measurements.
"""

from __future__ import annotations

import contextlib
import functools
import math
import signal
import threading
import time
from dataclasses import dataclass, replace as _replace
from typing import Any, Iterator, Sequence

import numpy as np

from impactid.comparison.executors import Executor
from impactid.comparison.scenarios import ScenarioSet

KINDS = ("calibration", "free", "impact", "excitation")
EXAMPLE_WINDOW_S = (-0.15, 0.35)
"""Span of the stored example traces around the impact start, s."""
EXAMPLE_STEP = 2
"""Keep every EXAMPLE_STEP-th sample of the example traces."""
QUICK_FREE_RUN_S = 10.0
"""Longest collision-free run of a ``--quick`` benchmark, s."""
CALIBRATION_RUN_S = 6.0
"""Length of a calibration run (collision-free, the same kind of motion as the false-alarm runs), s."""
DETECTION_HORIZON_S = 0.5
"""An impact counts as detected by an event that starts between its start and this long after its end."""


@dataclass(frozen=True)
class Task:
    """One simulated run of a scenario set.

    Parameters
    ----------
    set_index : int
        Position of the set in the benchmark.
    scenario_set : ScenarioSet
        The set.
    kind : str
        ``"excitation"``, ``"calibration"``, ``"free"`` or ``"impact"``.
    index : int
        Run number within its kind.
    seed : int
        Benchmark seed.
    thresholds : tuple or None
        Per-estimator thresholds (label, channels) for evaluation runs.
    floors : tuple or None
        Per-estimator free-motion floors (label, channels): the largest residual of the calibration runs,
        from which the thresholds were set (None with thresholds from a file).
    levels : tuple or None
        Per-estimator free-motion rms (label, channels) of the calibration runs: the error level the
        stage propagates into each identified force.
    calibrated : RobotModel or None
        The set's calibrated model (from its excitation run), for the calibrated variant.
    nominal_override : RobotModel or None
        A model to use instead of the perturbed nominal one (``impactid bench --model``).
    time_limit_s : float
        Longest run of one estimator on one log before it counts as failed, s.
    quick : bool
        A ``--quick`` benchmark (shorter collision-free runs).
    tuned : tuple or None
        Per-estimator thresholds for one false alarm per hour (label, channels), from the calibration runs:
        the impact runs measure the smallest force detected at them (:mod:`impactid.comparison.detectability`).
    """

    set_index: int
    scenario_set: ScenarioSet
    kind: str
    index: int
    seed: int
    thresholds: tuple[tuple[str, tuple[float, ...]], ...] | None = None
    floors: tuple[tuple[str, tuple[float, ...]], ...] | None = None
    levels: tuple[tuple[str, tuple[float, ...]], ...] | None = None
    calibrated: Any = None
    nominal_override: Any = None
    time_limit_s: float = 120.0
    quick: bool = False
    tuned: tuple[tuple[str, tuple[float, ...]], ...] | None = None

    def generators(self) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
        """Independent streams for the scenario, the sensor noise and the model error."""
        seq = np.random.SeedSequence(self.seed, spawn_key=(self.set_index, KINDS.index(self.kind), self.index))
        return tuple(np.random.default_rng(s) for s in seq.spawn(3))  # type: ignore[return-value]


def perturbed_model(scenario_set: ScenarioSet, model_rng: np.random.Generator) -> Any:
    """The estimators' model of a run: the robot's nominal model off by the set's model errors."""
    from impactid.model import nominal_model
    from impactid.robots import get_robot

    spec = get_robot(scenario_set.robot)
    if scenario_set.planar:
        from impactid.model.planar3 import Planar3Model
        from impactid.robots.planar_arm import RobotParams

        if scenario_set.exact_model:
            return Planar3Model.from_params(RobotParams(), source="exact")
        params = RobotParams().perturbed(model_rng, scenario_set.length_error_m, scenario_set.mass_error_kg)
        return Planar3Model.from_params(params, source="nominal ±model error")
    if scenario_set.exact_model:
        return nominal_model(spec, "exact")
    return nominal_model(spec).perturbed(model_rng, scenario_set.mass_error_rel, scenario_set.com_error_m,
                                  scenario_set.inertia_error_rel)


def _scenario_and_model(task: Task) -> tuple[Any, np.random.Generator, Any]:
    from impactid.plant import free_scenario, random_scenario

    s = task.scenario_set
    scenario_rng, noise_rng, model_rng = task.generators()
    if task.kind in ("free", "calibration") and s.free_run_s > 0:  # thresholds from the motion they guard
        duration = min(s.free_run_s, QUICK_FREE_RUN_S) if task.quick else s.free_run_s
        if task.kind == "calibration":
            duration = min(duration, CALIBRATION_RUN_S)
        scenario = free_scenario(scenario_rng, duration=duration, sensors=s.sensors, robot=s.robot, name=s.name)
    elif task.kind == "impact" and s.contacts == 2:
        from impactid.plant.scenario import two_contact_scenario
        from impactid.robots import get_robot

        spec = get_robot(s.robot)
        first = int(scenario_rng.choice(s.links))
        pool = [k for k in s.second_links if k != first]
        second = int(scenario_rng.choice(pool))
        scenario = two_contact_scenario(scenario_rng, spec, sensors=s.sensors, force_range=s.force_range_n,
                                        links=(first, second), profiles=s.profiles, contact_time=s.contact_time_s,
                                        name=s.name)
    elif task.kind == "impact" and s.contact == "body":
        from impactid.plant.scenario import human_contact_scenario

        link = int(scenario_rng.choice(s.links))
        kind = str(s.contact_kinds[int(scenario_rng.integers(len(s.contact_kinds)))])
        scenario = human_contact_scenario(scenario_rng, link=link, kind=kind, regions=s.body_regions or None,
                                          sensors=s.sensors, robot=s.robot, name=s.name)
    else:
        link = int(scenario_rng.choice(s.links)) if task.kind == "impact" else None
        scenario = random_scenario(
            scenario_rng, link=link, sensors=s.sensors, force_range=s.force_range_n, profiles=s.profiles,
            contact_time=s.contact_time_s, name=s.name, robot=s.robot,
        )
    if task.nominal_override is not None:
        return scenario, noise_rng, task.nominal_override
    return scenario, noise_rng, perturbed_model(s, model_rng)


def _models(task: Task, nominal: Any) -> dict[str, Any]:
    """The model of each variant of the task's set.  The calibrated one keeps what calibration cannot
    identify (the planar arm's l3 and total mass, a URDF robot's mass distribution) from the run's nominal."""
    out = {"nominal": nominal}
    variants = task.scenario_set.variants
    fitted = task.calibrated if isinstance(task.calibrated, dict) else {"calibrated": task.calibrated}
    if "calibrated" in variants and fitted.get("calibrated") is not None:
        out["calibrated"] = fitted["calibrated"].with_unidentifiable_of(nominal)
    if "friction" in variants and fitted.get("friction") is not None:
        out["friction"] = nominal.with_friction(fitted["friction"].friction)  # the run's own rigid body
    return out


EXCITATION_BUDGET = 300
"""Condition numbers the bench's exciting-trajectory design may compute (``impactid excite`` takes 1500)."""


@functools.lru_cache(maxsize=8)
def designed_excitation(robot: Any) -> Any:
    """The exciting trajectory ``impactid excite`` designs for ``robot`` (a name, a path or a RobotSpec), seed 0,
    with the bench's budget: the same for every set and seed of the robot (cached per process)."""
    from impactid.calibration.excitation import design_excitation
    from impactid.robots import get_robot

    spec = get_robot(robot) if isinstance(robot, str) else robot
    return design_excitation(spec, budget=EXCITATION_BUDGET).trajectory


def _reproducible(fit: dict[str, Any]) -> dict[str, Any]:
    """A calibration's summary without its wall time (results are the same bytes on any machine; times go under
    ``timing``)."""
    return {k: v for k, v in fit.items() if k != "fit_time_s"}


def run_excitation(task: Task) -> dict[str, Any]:
    """Simulate the set's excitation run (the robot's designed exciting trajectory, :func:`designed_excitation`)
    and calibrate a model from it (picklable, pure)."""
    from impactid.calibration import CalibrationError, calibrate
    from impactid.plant import excitation_scenario, simulate

    scenario_rng, noise_rng, model_rng = task.generators()
    s = task.scenario_set
    scenario = excitation_scenario(scenario_rng, sensors=s.sensors, robot=s.robot, trajectory=designed_excitation(s.robot))
    t0 = time.perf_counter()
    log = simulate(scenario, noise_rng).resampled()
    t_sim = time.perf_counter() - t0
    # one run does not determine every parameter (a URDF robot's inertias, a friction coefficient of a
    # joint that moves little): those keep the values of a nominal model as wrong as the runs' (never
    # the plant's own)
    start = perturbed_model(s, model_rng)
    out: dict[str, Any] = {"set": s.name, "model": None, "phase_s": {"simulate": t_sim}}
    if "calibrated" in s.variants:
        try:
            result = calibrate([log], start, fit="auto", load=s.calibrate_load_friction,
                               torque_delay_s=s.drive_torque_delay_s, torque_bandwidth_hz=s.drive_torque_bandwidth_hz)
            out.update(model=result.model, fit=_reproducible(result.to_dict()))
        except CalibrationError as exc:
            out["error"] = str(exc)
    if "friction" in s.variants:
        # Zurlo 2023's virtual joint torque: the friction alone, on the nominal rigid body
        try:
            friction = calibrate([log], start, fit="friction", torque_delay_s=s.drive_torque_delay_s,
                                 torque_bandwidth_hz=s.drive_torque_bandwidth_hz)
            out.update(friction_model=friction.model, friction_fit=_reproducible(friction.to_dict()))
        except CalibrationError as exc:
            out["friction_error"] = str(exc)
    return out


# ---------------------------------------------------------------------------------- isolation
class _Timeout(Exception):
    pass


@contextlib.contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    """Raise _Timeout in the block after ``seconds`` (SIGALRM; only in a process's main thread)."""
    usable = threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer")
    if not usable or not math.isfinite(seconds):
        yield
        return

    def ring(signum: int, frame: Any) -> None:
        raise _Timeout

    previous = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def guarded_run(spec_id: str, params: dict[str, Any], model: Any, log: Any, time_limit_s: float) -> tuple[Any, Any, str | None]:
    """Make, reset and run one estimator on ``log`` in isolation: (estimator, residual, None) or (None, None, reason)."""
    from impactid.estimators import make

    try:
        with _deadline(time_limit_s):
            est = make(spec_id, **params)
            est.reset(model, log.dt)
            residual = est.run(log)
            delay = est.residual_delay()
    except _Timeout:
        return None, None, f"exceeded the time limit of {time_limit_s:g} s on one run"
    except SystemExit as exc:
        return None, None, f"raised SystemExit({exc.code!r})"
    except Exception as exc:  # noqa: BLE001 - a plugin's failure is reported, not fatal
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return None, None, f"{type(exc).__name__}: {text}"[:300]
    expected = (log.n_samples, est.n_outputs)
    if not isinstance(residual, np.ndarray) or residual.shape != expected:
        shape = getattr(residual, "shape", type(residual).__name__)
        return None, None, f"returned a residual of shape {shape}, expected {expected}"
    if not np.all(np.isfinite(residual)):
        return None, None, "returned non-finite values"
    if not (isinstance(delay, float) and math.isfinite(delay) and delay >= 0):
        return None, None, f"declared a residual delay of {delay!r}"
    return est, np.asarray(residual, dtype=float), None


# ---------------------------------------------------------------------------------------- scoring
def _wrap_deg(x: float) -> float:
    return (x + 180.0) % 360.0 - 180.0


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 or nb == 0:
        return float("nan")
    return float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))


def _score_impact(label: str, kind: str, residual: np.ndarray, log: Any, events: list[Any], scenario: Any,
                  thresholds: np.ndarray, planar: bool, offline: np.ndarray | None = None,
                  floor: np.ndarray | None = None, model: Any = None, level: np.ndarray | None = None,
                  config: Any = None) -> dict[str, Any]:
    """Compare the events of one impact run with its truth.

    ``floor`` (per channel, N m) is the largest free-motion residual the thresholds were set from: a
    contact whose torque exceeds threshold + floor on some joint is detected whatever the model's error
    does at that moment (the minimum detectable fault of robust fault detection, |f| > T + max |d|);
    one between the threshold and that bound is *marginal*: the model's error may hide it.

    On an n-DoF robot, with the stage's ``model``, the residual's error ``level`` (what the stage was given)
    and its ``config``, the record also says whether the window determines the contact, from the truth
    (:func:`_determinable`), and, wherever a point is claimed, how far it is from the truth
    (``claim_error_m``, whichever link it was claimed on).
    """
    imp = scenario.impacts[0]
    t_end = imp.t_start + imp.duration + DETECTION_HORIZON_S
    early = [e for e in events if e.t_detect < imp.t_start]
    hits = [e for e in events if imp.t_start <= e.t_detect <= t_end]
    event = hits[0] if hits else None
    peak = float(np.linalg.norm(log.force, axis=1).max()) if log.force is not None else 0.0
    rec: dict[str, Any] = {"label": label, "detected": event is not None, "early": bool(early),
                           "valid_detection": event is not None, "n_events": len(events), "impact_link": imp.link,
                           "impact_magnitude": imp.magnitude if imp.magnitude > 0 else peak}
    if getattr(imp, "region", None) is not None:
        rec.update(_body_contact(imp, log, event))
    n = log.n_joints
    contact = log.contact_link == imp.link
    if not contact.any():  # a body region the link turned away from before it pressed: no impact happened
        rec.update(no_contact=True, detectable=False, guaranteed=False, status="none")
        return rec
    own = float(np.median(np.abs(log.tau_ext[contact, imp.link - 1]))) if contact.any() else 0.0
    rec["link_observable"] = bool(kind == "scalar" or own > thresholds[min(imp.link, n) - 1])
    # detectable: the contact's torque exceeds a threshold on some joint (a push through the axes of every
    # joint upstream, or too weak a one, is not); a scalar residual's threshold is not in N m, so all count
    if kind == "scalar" or not contact.any():
        rec["detectable"] = True
    else:
        settled = np.median(np.abs(log.tau_ext[contact]), axis=0)
        rec["detectable"] = bool(np.any(settled > thresholds[:n]))
        if floor is not None and kind != "joint_torque_and_energy":
            # (a detection that needs a second residual too, Zurlo's energy AND momentum, guarantees nothing here)
            rec["guaranteed"] = bool(np.any(settled > thresholds[:n] + floor[:n]))
    if not planar and kind != "scalar" and model is not None and contact.any():
        rec.update(_determinable(model, log, imp, event, level, thresholds, offline is not None, config,
                                 residual if offline is None else offline))
    if event is None:
        rec["status"] = "none"
        return rec
    rec.update(status=event.status, link=event.link, reason=event.reason, t_detect=event.t_detect,
               magnitude=event.magnitude, method=event.method, count=event.count,
               detection_delay_ms=1e3 * (event.t_detect - imp.t_start))
    misfits = [c.event_misfit for c in getattr(event, "contacts", ()) if c.event_misfit is not None]
    if misfits:
        rec["event_misfit"] = max(misfits)
    if getattr(event, "determinability", None) is not None:
        rec["stage_determinable"] = bool(event.determinability.determined)
        rec["stage_point_std_m"] = _finite(event.determinability.point_std_m)
    if event.point is not None and event.point_sample is not None and log.contact_point is not None:
        rec["claim_error_m"] = float(np.linalg.norm(event.point - log.contact_point[event.point_sample]))
    if kind == "scalar" or event.window is None:
        return rec
    rec["isolated_correctly"] = event.link == imp.link
    a, b = event.window
    ta, tb = max(a - event.lag, 0), max(b - event.lag, 1)
    estimate = residual[a:b, :imp.link] if offline is None else offline[ta:tb, :imp.link]  # offline: no lag
    rec["tau_ext_error_nm"] = (np.median(estimate, axis=0) - np.median(log.tau_ext[ta:tb, :imp.link], axis=0)).tolist()
    if event.status == "identified" and event.link == imp.link and event.force is not None:
        f_true = np.median(log.force[ta:tb], axis=0)
        mag_true = float(np.linalg.norm(f_true))
        rec["true_magnitude"] = mag_true
        rec["force_error_n"] = event.magnitude - mag_true
        if mag_true > 0:
            rec["force_error_pct"] = 100.0 * (event.magnitude - mag_true) / mag_true
        else:  # the window the event describes is mostly outside the contact: a force claimed where there was none
            rec["identified_outside_contact"] = True
        if event.magnitude_std is not None:
            rec["magnitude_std"] = event.magnitude_std
            rec["angle_std_deg"] = event.angle_std_deg
            rec["d_c_std"] = event.d_c_std
        if planar:
            rec["angle_error_deg"] = _wrap_deg(event.angle_deg - math.degrees(math.atan2(f_true[2], f_true[0])))
            if event.d_c is not None:
                rec["d_c_error_m"] = event.d_c - float(np.median(log.contact_d[ta:tb]))
        else:
            rec["direction_error_deg"] = _angle_between(event.force, f_true)
            if event.point is not None and event.point_sample is not None:
                rec["point_error_m"] = float(np.linalg.norm(event.point - log.contact_point[event.point_sample]))
                rec["spread_m"] = event.spread_m
    return rec


WRONG_POINT_M = 0.03
"""A claimed contact point farther than this from the true contact on its link (or on a link without one)
is a confident wrong point."""


def _contact_truth(scenario: Any, log: Any, imp: Any) -> tuple[np.ndarray, np.ndarray]:
    """One contact's true force (N, 3) and world point (N, 3) along a log, from its scenario (the log's own
    truth columns hold the strongest contact only)."""
    if scenario.robot.planar:
        from impactid.model.planar3 import Planar3Model

        exact = Planar3Model.from_params(scenario.plant_params)
    else:
        from impactid.model import nominal_model

        exact = nominal_model(scenario.robot)  # kinematics are exact; only the inertias of the nominal model err
    return imp.force(log.t), exact.world_point(log.q, imp.link, np.asarray(imp.local_point, dtype=float))


def _score_contacts(label: str, kind: str, log: Any, events: list[Any], scenario: Any, thresholds: np.ndarray,
                    model: Any) -> dict[str, Any]:
    """Score an impact run with two contacts (overlapping in time): whether the event reports both (or says
    there is more than one), their links, each contact's force error (where its force is determined) and
    point error (where claimed), and whether any claim is a confident wrong point (a point farther than
    :data:`WRONG_POINT_M` from the true contact on its link, or on a link no contact touched)."""
    imps = list(scenario.impacts)
    start = min(imp.t_start for imp in imps)
    t_end = max(imp.t_start + imp.duration for imp in imps) + DETECTION_HORIZON_S
    hits = [e for e in events if start <= e.t_detect <= t_end]
    event = hits[0] if hits else None
    truth = []
    for role, imp in zip(("distal", "proximal"), imps):
        force, point = _contact_truth(scenario, log, imp)
        truth.append({"role": role, "link": imp.link, "magnitude": float(imp.magnitude), "force": force, "point": point,
                      "beyond_sensor": bool(log.ft_link is not None and imp.link >= log.ft_link)})
    rec: dict[str, Any] = {
        "label": label, "two_contact": True, "detected": event is not None, "valid_detection": event is not None,
        "early": any(e.t_detect < start for e in events), "n_events": len(events), "impact_link": imps[0].link,
        "impact_magnitude": float(max(imp.magnitude for imp in imps)), "detectable": True,
        "contacts_truth": [{k: v for k, v in t.items() if k in ("role", "link", "magnitude", "beyond_sensor")}
                           for t in truth],
    }
    if event is None:
        rec.update(status="none", count="0", contact_statuses=[], both_reported=False, both_isolated=False,
                   more_than_one=False, confident_wrong=False, confident_single=False)
        return rec
    rec.update(status=event.status, link=event.link, reason=event.reason, t_detect=event.t_detect,
               detection_delay_ms=1e3 * (event.t_detect - start), method=event.method, count=event.count)
    if kind == "scalar" or event.window is None:
        rec.update(contact_statuses=[], both_reported=False, both_isolated=False, more_than_one=False,
                   confident_wrong=False, confident_single=False)
        return rec
    contacts = list(event.contacts) or []
    a, b = event.window
    ta, tb = max(a - event.lag, 0), max(b - event.lag, 1)
    k = event.point_sample if event.point_sample is not None else (ta + tb) // 2
    true_links = {t["link"] for t in truth}
    reported = [c.link for c in contacts]
    rec["contact_statuses"] = [c.status for c in contacts]
    rec["reported_links"] = reported
    rec["both_reported"] = event.count in ("2", "more than one, unresolved")
    rec["more_than_one"] = event.count in ("2", "more than one, unresolved") or event.status != "identified"
    rec["both_isolated"] = event.count == "2" and set(reported) == true_links
    rec["isolated_correctly"] = event.link in true_links
    wrong = False
    for c in contacts:
        if c.status != "identified" or c.point is None:
            continue
        match = next((t for t in truth if t["link"] == c.link), None)
        if match is None or float(np.linalg.norm(c.point - match["point"][k])) > WRONG_POINT_M:
            wrong = True
    rec["confident_wrong"] = wrong
    rec["event_misfits"] = [c.event_misfit for c in contacts]
    rec["confident_single"] = event.count == "1" and event.status == "identified"
    # isolable: the contact's torque on its own link's joint exceeds that joint's threshold (a push through the
    # joint's axis, as an inward push on a link centred on it, is indistinguishable from one a link closer)
    n = log.n_joints
    for t in truth:
        point = t["point"][ta:tb]
        jac = model.point_jacobian(log.q[ta:tb], t["link"], point)
        own = float(np.median(np.abs(np.einsum("kij,ki->kj", jac, t["force"][ta:tb])[:, t["link"] - 1])))
        channel = t["link"] - 1
        if kind == "multi_contact" and not t["beyond_sensor"]:
            channel += n  # before the sensor, the mismatch's threshold
        rec[f"isolable_{t['role']}"] = bool((t["beyond_sensor"] and kind == "multi_contact") or own > thresholds[channel])
    for t in truth:
        c = next((c for c in contacts if c.link == t["link"]), None)
        if c is None:
            continue
        # the contact's force is the median over the samples it was solved over (its own window when it has one:
        # two contacts need not peak together), so the truth is taken over the same samples
        ca, cb = (ta, tb) if c.window is None else (max(c.window[0] - event.lag, 0), max(c.window[1] - event.lag, 1))
        f_true = np.median(t["force"][ca:cb], axis=0)
        mag = float(np.linalg.norm(f_true))
        if c.force_determined and c.force is not None and mag > 0:
            rec[f"force_error_pct_{t['role']}"] = 100.0 * (float(np.linalg.norm(c.force)) - mag) / mag
            rec[f"direction_error_deg_{t['role']}"] = _angle_between(c.force, f_true)
        if c.status == "identified" and c.point is not None:
            rec[f"point_error_m_{t['role']}"] = float(np.linalg.norm(c.point - t["point"][k]))
        rec[f"status_{t['role']}"] = c.status
    return rec


def _body_contact(imp: Any, log: Any, event: Any) -> dict[str, Any]:
    """A body region's contact against ISO/TS 15066's limit: the peak force, whether and when (ms after
    the contact began) the force first exceeds the region's limit, and whether detection came first."""
    magnitude = np.linalg.norm(log.force, axis=1)
    touching = np.flatnonzero(magnitude > 0)
    limit = imp.body.limit_n(imp.kind)
    over = np.flatnonzero(magnitude > limit)
    t0 = float(log.t[touching[0]]) if touching.size else imp.t_start
    t_limit = float(log.t[over[0]]) if over.size else None
    out: dict[str, Any] = {
        "region": imp.region, "contact_kind": imp.kind, "peak_force_n": float(magnitude.max()), "limit_n": limit,
        "limit_reached": t_limit is not None,
        "limit_ms": None if t_limit is None else 1e3 * (t_limit - t0),
        "contact_ms": 1e3 * float(log.t[touching[-1]] - log.t[touching[0]] + log.dt) if touching.size else 0.0,
    }
    if t_limit is not None:
        out["detected_before_limit"] = bool(event is not None and event.t_detect <= t_limit)
    return out


def _smallest_force(est: Any, residual: np.ndarray, log: Any, scenario: Any, thresholds: np.ndarray) -> float | None:
    """The run's smallest detected force at ``thresholds``, N (:mod:`impactid.comparison.detectability`);
    ``inf`` when not even a thousand times the run's force is detected, None when the estimator declares no
    linear residual dynamics."""
    from impactid.comparison.detectability import PRE_S, response, smallest_force

    matrices = est.residual_matrices()
    if matrices is None or est.output == "scalar" or log.tau_ext is None:
        return None
    n = log.n_joints
    width = matrices[1].shape[1]
    if width not in (n, n + 3) or matrices[2].shape[0] != residual.shape[1]:
        return None
    imp = scenario.impacts[0]
    a = max(0, int(np.searchsorted(log.t, imp.t_start - PRE_S)))
    b = min(log.n_samples, int(np.searchsorted(log.t, imp.t_start + imp.duration + DETECTION_HORIZON_S)))
    u = log.tau_ext[a:b] if width == n else np.hstack([log.tau_ext[a:b], log.force[a:b]])
    ext = response(matrices, u)
    start = int(np.searchsorted(log.t[a:b], imp.t_start))
    peak = float(np.linalg.norm(log.force[a:b], axis=1).max())
    if peak <= 0:
        return None
    return smallest_force(residual[a:b], ext, thresholds, log.dt, start, b - a, peak)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _determinable(model: Any, log: Any, imp: Any, event: Any, level: np.ndarray | None, thresholds: np.ndarray,
                  offline: bool, config: Any, residual: np.ndarray | None = None) -> dict[str, Any]:
    """Whether the window determines the contact, from the log's truth (the bench's view).

    The window is the event's (the rows its residual describes) or, for a missed contact, the contact's rows
    whose force is at least the stage's window fraction of its peak.  At the true point, forces and poses of
    those rows, with the error model the stage used (the residual's level, or ``sigma`` times the thresholds)
    scaled to the residual's actual error over the window (``residual``: the one the stage identified from),
    :func:`impactid.identification.spatial.truth_view` gives the conditioning of the window's stacked
    constraints (the point's and the force's uncertainty) and seeks another point that explains the true
    torques as well, on every link that could produce them.
    """
    from impactid.identification import StageConfig
    from impactid.identification.spatial import truth_view
    from impactid.identification.window import noise_levels

    config = config or StageConfig()
    n = log.n_joints
    if event is not None and event.window is not None:
        a, b = event.window
        rows = np.arange(max(a - event.lag, 0), max(b - event.lag, 1))
        lag = 0 if offline else event.lag
    else:
        mag = np.linalg.norm(log.force, axis=1)
        rows = np.flatnonzero(mag >= config.window_fraction * mag.max())
        lag = 0 if event is None else event.lag
    rows = rows[log.contact_link[rows] == imp.link]
    if rows.size < 2:
        return {"determinable": False, "determinable_reason": "the window holds no sample of the contact"}
    base = np.asarray(level, dtype=float)[:n] if level is not None else config.spatial.sigma * np.asarray(thresholds)[:n]
    scale = 1.0
    if residual is not None:
        # the residual's actual error over the window, in units of the error model the stage judges it by
        got = np.asarray(residual)[rows + (0 if offline or event is None else event.lag)][:, :n]
        sigma = noise_levels(got, base, lag, config.spatial.relative_error)
        scale = float(np.sqrt(np.mean(((got - log.tau_ext[rows]) / sigma) ** 2)))
    view = truth_view(model, imp.link, imp.local_point, log.q[rows], log.force[rows], log.tau_ext[rows], base, lag,
                      config.spatial, error_scale=scale)
    det = view.determinability
    reason = det.reason
    if view.rival_m is not None:
        reason = (reason + "; " if reason else "") + (
            f"a point on link {view.rival_link} {100 * view.rival_m:.1f} cm away explains the true torques as well")
    return {"determinable": view.determined, "determinable_error_scale": scale,
            "determinable_point_std_m": _finite(det.point_std_m),
            "determinable_force_std": _finite(det.force_std), "determinable_conditioning": det.conditioning,
            "determinable_rival_m": view.rival_m, "determinable_rival_chi2": _finite(view.rival_chi2),
            "link_determinable": view.link_determined,
            "determinable_reason": reason}


def _example(log: Any, scenario: Any, results: list[tuple[str, np.ndarray, Any, np.ndarray, np.ndarray | None]],
             model: Any) -> dict[str, Any]:
    """Downsampled traces around the impact, for the report's figures (the report never simulates)."""
    imp = scenario.impacts[0]
    t0 = max(0.0, imp.t_start + EXAMPLE_WINDOW_S[0])
    t1 = min(log.t[-1], imp.t_start + imp.duration + EXAMPLE_WINDOW_S[1])
    rows = np.flatnonzero((log.t >= t0) & (log.t <= t1))[::EXAMPLE_STEP]
    k_peak = int(np.argmax(np.linalg.norm(log.force, axis=1)))
    positions, _ = model.joint_frames(log.q[k_peak])
    out: dict[str, Any] = {
        "t": log.t[rows].round(6).tolist(),
        "tau_ext": log.tau_ext[rows].tolist(),
        "impact": imp.to_dict(),
        "q_at_peak": log.q[k_peak].tolist(),
        "force_at_peak": log.force[k_peak].tolist(),
        "point_at_peak": (log.contact_point[k_peak].tolist() if log.contact_point is not None
                          else model.contact_point(log.q[k_peak], imp.link, imp.d).tolist()),
        "joints_at_peak": positions.tolist(),
        "estimators": {},
    }
    if model.planar:
        out["lengths"] = list(model.lengths)
    for label, residual, event, thresholds, baseline in results:
        out["estimators"][label] = {
            "residual": residual[rows].tolist(),
            "baseline": None if baseline is None else baseline[rows].tolist(),
            "count": None if event is None else event.count,
            "thresholds": thresholds.tolist(),
            "force": None if event is None or event.force is None else event.force.tolist(),
            "point": None if event is None or event.point is None else event.point.tolist(),
            "d_c": None if event is None else event.d_c,
            "link": None if event is None else event.link,
            "status": "none" if event is None else event.status,
            "t_detect": None if event is None else event.t_detect,
        }
    return out


def stage_config(scenario_set: ScenarioSet) -> Any:
    """The shared stage's settings for a set (its surface tolerance, when it states one)."""
    from dataclasses import replace

    from impactid.identification import StageConfig

    config = StageConfig()
    if scenario_set.surface_tolerance_m is not None:
        config = replace(config, spatial=replace(config.spatial, surface_tolerance_m=scenario_set.surface_tolerance_m))
    return config


def run_task(task: Task) -> dict[str, Any]:
    """Simulate one run and pass it through every estimator of its set (picklable, pure).

    Returns
    -------
    dict
        ``peaks`` (calibration: max |r| per channel per estimator) or ``records`` (evaluation), plus
        ``failed`` (label -> reason), timing (``cost``, ``phase_s``) and, for the first impact run,
        ``example``.
    """
    from impactid.calibration import free_motion_floor
    from impactid.identification import analyze
    from impactid.plant import simulate

    t0 = time.perf_counter()
    scenario, noise_rng, nominal = _scenario_and_model(task)
    models = _models(task, nominal)
    log = simulate(scenario, noise_rng).resampled()  # a robot whose log jitters is read as its real logs are
    t_sim = time.perf_counter() - t0
    measured = log.without_truth().readonly()
    out: dict[str, Any] = {"set": task.scenario_set.name, "kind": task.kind, "index": task.index, "cost": {},
                           "failed": {}, "duration_s": float(log.n_samples * log.dt)}
    thresholds = dict(task.thresholds or ())
    tuned = dict(task.tuned or ())
    floors = dict(task.floors or ())
    levels = dict(task.levels or ())
    if task.kind == "calibration":
        out["peaks"] = {}
        out["mean_square"] = {}
        out["residuals"] = {}
        out["dt"] = log.dt
    else:
        out["records"] = []
        if scenario.impacts:
            out["impact"] = scenario.impacts[0].to_dict()
        else:
            out["floor_nm"] = {v: free_motion_floor(m, log).tolist() for v, m in models.items()}
    examples = []
    t_est = t_stage = 0.0
    config = stage_config(task.scenario_set)
    for spec, variant, label in task.scenario_set.labels():
        model = models.get(variant)
        if model is None:
            out["failed"][label] = "no calibrated model (calibration refused the excitation data)"
            continue
        t1 = time.perf_counter()
        est, residual, reason = guarded_run(spec.id, spec.kwargs, model, measured, task.time_limit_s)
        cost = time.perf_counter() - t1
        t_est += cost
        if reason is not None:
            out["failed"][label] = reason
            continue
        out["cost"][label] = 1e6 * cost / log.n_samples
        baseline = est.detection_baseline(residual)
        detected = residual if baseline is None else residual - baseline  # what the thresholds apply to
        if task.kind == "calibration":
            out["peaks"][label] = np.abs(detected).max(axis=0).tolist()
            out["mean_square"][label] = np.mean(detected**2, axis=0).tolist()
            out["residuals"][label] = detected.astype(np.float32)
            continue
        thr = np.asarray(thresholds[label])
        t2 = time.perf_counter()
        try:
            offline = est.identification_residual(measured)
            stage = _replace(config, localization=est.localization) if est.localization != config.localization else config
            events = analyze(residual, log.q, model, log.t, thr, kind=est.output, config=stage,
                             delay_s=est.residual_delay(), identify_with=offline,
                             residual_std=np.asarray(levels[label]) if label in levels else None, baseline=baseline,
                             sensor_link=log.ft_link)
        except ValueError as exc:
            out["failed"][label] = f"the shared stage refused its residual: {exc}"
            continue
        t_stage += time.perf_counter() - t2
        if len(scenario.impacts) > 1:
            rec = _score_contacts(label, est.output, log, events, scenario, thr, model)
            event = next((e for e in events if e.t_detect >= scenario.impacts[0].t_start), None)
        elif scenario.impacts:
            floor = np.asarray(floors[label]) if label in floors else None
            rec = _score_impact(label, est.output, residual, log, events, scenario, thr, model.planar, offline, floor,
                                 model=model, level=np.asarray(levels[label]) if label in levels else None,
                                 config=stage)
            if label in tuned and getattr(scenario.impacts[0], "region", None) is None:  # a force profile scales
                smallest = _smallest_force(est, residual, log, scenario, np.asarray(tuned[label]))
                if smallest is not None and np.isnan(smallest):
                    rec["alarm_without_contact"] = True  # the model's error alone crosses the 1/h thresholds here
                elif smallest is not None:  # JSON has no infinity: a contact never detected at any scale is null
                    rec["min_detectable_n"] = smallest if np.isfinite(smallest) else None
            event = next((e for e in events if e.t_detect >= scenario.impacts[0].t_start), None)
        else:
            rec = {"label": label, "detected": bool(events), "false_alarms": len(events)}
            event = None
        out["records"].append(rec)
        examples.append((label, residual, event, thr, baseline))
    if task.kind == "impact" and task.index == 0 and examples:
        out["example"] = _example(log, scenario, examples, nominal)
    out["phase_s"] = {"simulate": t_sim, "estimate": t_est, "stage": t_stage}
    return out


# ----------------------------------------------------------------------------------------- driver
def run_benchmark(
    sets: Sequence[ScenarioSet], seed: int, quick: bool, executor: Executor, detector: Any = None,
    nominal_override: Any = None, thresholds_override: dict[str, dict[str, list[float]]] | None = None,
    time_limit_s: float = 120.0, progress: bool = True,
) -> dict[str, Any]:
    """Run the benchmark and return the raw per-run results (see :mod:`impactid.comparison.metrics`).

    Parameters
    ----------
    sets : sequence of ScenarioSet
    seed : int
    quick : bool
        Use the sets' quick run counts.
    executor : Executor
        Runs the tasks (one for all phases).
    detector : DetectorConfig or None
        Threshold margin and floor.
    nominal_override : RobotModel or None
        Use this model instead of the perturbed nominal one for the nominal variant (``bench --model``).
    thresholds_override : dict or None
        ``{set: {label: thresholds}}`` instead of calibration runs (``bench --thresholds``).
    time_limit_s : float
        Per run and estimator.

    Returns
    -------
    dict
        ``{"sets", "thresholds", "runs", "calibrated", "failed_tasks", "phases_s", "wall_s"}``
    """
    from impactid.identification import DetectorConfig

    detector = detector or DetectorConfig()
    sets = tuple(sets)
    t_start = time.perf_counter()
    phases: dict[str, float] = {}
    common = dict(nominal_override=nominal_override, time_limit_s=time_limit_s, quick=quick)
    excitation = [Task(i, s, "excitation", 0, seed) for i, s in enumerate(sets)
                  if {"calibrated", "friction"} & set(s.variants)]
    t0 = time.perf_counter()
    fitted = {}
    for task, r in zip(excitation, executor.map(run_excitation, excitation, "excitation", progress)):
        fitted[task.scenario_set.name] = r if r is not None else {"set": task.scenario_set.name, "model": None,
                                                                  "error": "the task failed twice"}
    phases["excitation"] = time.perf_counter() - t0
    cal_model = {name: {"calibrated": r.get("model"), "friction": r.get("friction_model")} for name, r in fitted.items()}
    calibration = [
        Task(i, s, "calibration", k, seed, calibrated=cal_model.get(s.name), **common)
        for i, s in enumerate(sets) for k in range(s.counts(quick)[2])
        if not (thresholds_override and s.name in thresholds_override)
    ]
    t0 = time.perf_counter()
    cal_results = executor.map(run_task, calibration, "calibration", progress)
    phases["calibration"] = time.perf_counter() - t0
    failed_tasks = sum(r is None for r in cal_results)
    cal_results = [r for r in cal_results if r is not None]
    thresholds: dict[str, dict[str, list[float] | None]] = {}
    floors: dict[str, dict[str, list[float]]] = {}
    levels: dict[str, dict[str, list[float]]] = {}
    tuned: dict[str, dict[str, list[float]]] = {}
    for s in sets:
        floors[s.name], levels[s.name] = {}, {}
        tuned[s.name] = _tuned(s, [r for r in cal_results if r["set"] == s.name])
        if thresholds_override and s.name in thresholds_override:
            thresholds[s.name] = dict(thresholds_override[s.name])
            continue
        per_label: dict[str, list[float] | None] = {}
        for _, _, label in s.labels():
            peaks = [r["peaks"][label] for r in cal_results if r["set"] == s.name and label in r["peaks"]]
            per_label[label] = (np.maximum(detector.floor, detector.margin * np.max(peaks, axis=0)).tolist()
                                if peaks else None)
            if peaks:
                floors[s.name][label] = np.max(peaks, axis=0).tolist()
                squares = [r["mean_square"][label] for r in cal_results if r["set"] == s.name and label in r["mean_square"]]
                levels[s.name][label] = np.sqrt(np.mean(squares, axis=0)).tolist()
        thresholds[s.name] = per_label
    evaluation = []
    for i, s in enumerate(sets):
        n_impact, n_free, _ = s.counts(quick)
        if all(v is None for v in thresholds[s.name].values()):
            raise ValueError(f"set {s.name!r} has no calibration runs to set thresholds")
        thr = tuple((label, tuple(v)) for label, v in thresholds[s.name].items() if v is not None)
        flo = tuple((label, tuple(v)) for label, v in floors[s.name].items())
        lev = tuple((label, tuple(v)) for label, v in levels[s.name].items())
        tun = tuple((label, tuple(v)) for label, v in tuned[s.name].items())
        evaluation += [Task(i, s, "impact", k, seed, thr, flo, lev, calibrated=cal_model.get(s.name), tuned=tun, **common)
                       for k in range(n_impact)]
        evaluation += [Task(i, s, "free", k, seed, thr, calibrated=cal_model.get(s.name), **common)
                       for k in range(n_free)]
    t0 = time.perf_counter()
    eval_results = executor.map(run_task, evaluation, "evaluation", progress)
    phases["evaluation"] = time.perf_counter() - t0
    failed_tasks += sum(r is None for r in eval_results)
    eval_results = [r for r in eval_results if r is not None]
    runs: dict[str, list[dict[str, Any]]] = {s.name: [] for s in sets}
    for r in cal_results + eval_results:
        r.pop("residuals", None)  # only the tuned thresholds keep what they said
        runs[r["set"]].append(r)
    calibrated: dict[str, Any] = {}
    for name, r in fitted.items():
        entry: dict[str, Any] = {}
        if r.get("model") is not None:
            entry = {"model": r["model"].to_dict(), "fit": r["fit"]}
        elif r.get("error"):
            entry = {"error": r["error"]}
        if r.get("friction_model") is not None:
            entry["friction"] = {"model": r["friction_model"].to_dict(), "fit": r["friction_fit"]}
        elif r.get("friction_error"):
            entry["friction"] = {"error": r["friction_error"]}
        calibrated[name] = entry
    calibrated = {k: v for k, v in calibrated.items() if v}
    # the excitation runs' simulations are simulation too (their calibration is not)
    excitation_cpu = {"simulate": sum(r.get("phase_s", {}).get("simulate", 0.0) for r in fitted.values())}
    return {"sets": sets, "thresholds": thresholds, "tuned": tuned, "runs": runs, "calibrated": calibrated,
            "failed_tasks": failed_tasks, "phases_s": phases, "excitation_cpu_s": excitation_cpu,
            "wall_s": time.perf_counter() - t_start}


def _tuned(s: ScenarioSet, cal_results: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per label of ``s``: the thresholds for one false alarm per hour, from its calibration runs'
    residuals (:func:`impactid.tuning.threshold_for_rate`; none without calibration runs)."""
    from impactid.comparison.detectability import TARGET_PER_HOUR
    from impactid.tuning import threshold_for_rate

    out: dict[str, list[float]] = {}
    for _, _, label in s.labels():
        runs = [np.asarray(r["residuals"][label], dtype=float) for r in cal_results if label in r.get("residuals", {})]
        if runs:
            out[label] = [c.value for c in threshold_for_rate(runs, cal_results[0]["dt"], TARGET_PER_HOUR)]
    return out
