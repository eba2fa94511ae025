"""What one simulated run is (plain data, no simulator), and seeded draws of runs on any robot."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from impactid.plant.impacts import PROFILES, Impact
from impactid.plant.presets import PlantPreset, plant_preset
from impactid.plant.sensors import Friction, SensorModel
from impactid.plant.trajectory import FourierTrajectory, Move, SinusoidTrajectory, TrapezoidalTrajectory
from impactid.robots.planar_arm import RobotParams
from impactid.robots import RobotSpec, get_robot

CONTACT_CONE_DEG = 30.0
"""Half-angle of the cone about the inward surface normal in which n-DoF impact forces are drawn
(a friction coefficient of tan 30 deg = 0.58)."""
LIMIT_MARGIN = 0.2
"""Distance kept from every joint limit by drawn trajectories, rad."""


def _planar() -> RobotSpec:
    return get_robot("planar3")


@dataclass(frozen=True)
class Scenario:
    """One run of the plant.

    Parameters
    ----------
    trajectory : TrapezoidalTrajectory, SinusoidTrajectory, FourierTrajectory or RecordedTrajectory
        Reference motion the controller tracks.
    impacts : tuple of Impact
        Contacts during the run (they may overlap in time; the log's truth columns then describe the
        strongest at each sample, and the scenario itself holds every contact).
    robot : RobotSpec
        The robot (default: the paper's planar arm).
    plant_params : RobotParams
        Planar arm only: true physical parameters of the plant (default Table 2).
    sensors : SensorModel
        Measurement model.
    friction : Friction
        Unmodelled joint friction of the plant on the motor side of any joint-torque sensor (motor currents
        see it).
    link_friction : Friction
        Unmodelled friction on the link side (a joint-torque sensor sees it too).
    armature : tuple of float
        Reflected rotor inertia per joint, kg m^2 (the models lack it; empty: none).
    plant_without : tuple of str
        URDF links whose inertia the plant leaves out (the estimators' nominal model keeps them).
    duration : float or None
        Length of the run in s; None runs to the end of the trajectory.
    dt : float
        Control and sample period in s (1 kHz by default).
    kp, kd : float
        Gains of the computed-torque controller's PD feedback, in 1/s^2 and 1/s.
    name : str
        Label for reports.
    """

    trajectory: TrapezoidalTrajectory | SinusoidTrajectory
    impacts: tuple[Impact, ...] = ()
    robot: RobotSpec = field(default_factory=_planar)
    plant_params: RobotParams = field(default_factory=RobotParams)
    sensors: SensorModel = field(default_factory=SensorModel)
    friction: Friction = field(default_factory=Friction)
    link_friction: Friction = field(default_factory=Friction)
    armature: tuple[float, ...] = ()
    plant_without: tuple[str, ...] = ()
    duration: float | None = None
    dt: float = 1e-3
    kp: float = 400.0
    kd: float = 40.0
    name: str = "scenario"

    def __post_init__(self) -> None:
        if not (0 < self.dt <= 0.1):
            raise ValueError(f"dt must be in (0, 0.1] s, got {self.dt}")
        n = self.robot.n_joints
        for imp in self.impacts:
            if imp.link > n:
                raise ValueError(f"impact on link {imp.link}, but {self.robot.name} has {n} links")
            if imp.planar != self.robot.planar:
                raise ValueError("planar impacts (d, angle) are for the planar arm; n-DoF impacts need point and direction")

    @property
    def run_time(self) -> float:
        """Length of the run in s."""
        return self.trajectory.end_time if self.duration is None else self.duration

    @property
    def n_samples(self) -> int:
        """Number of logged samples."""
        return int(round(self.run_time / self.dt))

    def to_dict(self) -> dict[str, object]:
        """Plain-data summary for log metadata and reports."""
        out: dict[str, object] = {
            "name": self.name,
            "robot_name": self.robot.name,
            "dt": self.dt,
            "run_time": self.run_time,
            "kp": self.kp,
            "kd": self.kd,
            "sensors": self.sensors.to_dict(),
            "friction": self.friction.to_dict(),
            "link_friction": self.link_friction.to_dict(),
            "armature": list(self.armature),
            "plant_without": list(self.plant_without),
            "trajectory": self.trajectory.to_dict(),
            "impacts": [imp.to_dict() for imp in self.impacts],
        }
        if self.robot.planar:
            out["robot"] = self.plant_params.to_dict()
        return out


def sensor_preset(name: str, robot: RobotSpec | None = None) -> PlantPreset:
    """The plant preset ``name`` (``ideal`` or ``realistic``) of ``robot`` (default the planar arm): sensors,
    friction, reflected inertia and their sources (:mod:`impactid.plant.presets`)."""
    return plant_preset(name, robot if robot is not None else _planar())


def _parts(preset: PlantPreset) -> dict[str, object]:
    return {"sensors": preset.sensors, "friction": preset.friction, "link_friction": preset.link_friction,
            "armature": preset.armature, "plant_without": preset.plant_without}


def random_scenario(
    rng: np.random.Generator,
    *,
    link: int | None = 3,
    sensors: str = "ideal",
    force_range: tuple[float, float] = (20.0, 300.0),
    profiles: tuple[str, ...] = PROFILES,
    delay: float = 0.4,
    move_time: tuple[float, float] = (1.2, 1.6),
    dwell: float = 0.3,
    contact_time: tuple[float, float] = (0.1, 0.25),
    name: str = "paper",
    robot: str | RobotSpec = "planar3",
) -> Scenario:
    """Draw one run like the paper's: a trapezoidal move, with one impact on ``link`` during it.

    Planar arm: the pose keeps q2 within [0.45, 2.2] rad (away from the q2 = 0 singularity) and the
    force within 40-140 degrees of the link's axis (so that the contact point is observable).  n-DoF
    robot: start and goal within the joint limits (:data:`LIMIT_MARGIN` inside), the contact point
    uniform over the link's collision surface, the force within :data:`CONTACT_CONE_DEG` of the inward
    normal (at the contact's mid-time pose).  The magnitude is uniform in ``force_range`` and the
    profile uniform over ``profiles``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness.
    link : int or None
        Link to hit (1-based), or None for a collision-free run.
    sensors : str
        Sensor preset name.
    force_range : tuple of float
        Range of the peak force magnitude in N.
    profiles : tuple of str
        Impact profiles to draw from.
    delay, dwell : float
        Rest before and after the move, in s (the first 0.25 s serve to calibrate thresholds).
    move_time, contact_time : tuple of float
        Ranges of the move's and the contact's durations, in s.
    name : str
        Label.
    robot : str or RobotSpec
        The robot (default the planar arm).
    """
    spec = get_robot(robot) if isinstance(robot, str) else robot
    if not spec.planar:
        return _spatial_scenario(rng, spec, link, sensors, force_range, profiles, delay, move_time, dwell,
                                 contact_time, name)
    preset = sensor_preset(sensors)
    start = np.array([rng.uniform(-0.4, 0.9), rng.uniform(0.5, 2.0), rng.uniform(-1.6, 1.2)])
    goal = start + rng.uniform(-0.8, 0.8, 3)
    goal[1] = np.clip(goal[1], 0.45, 2.2)
    t_move = rng.uniform(*move_time)
    trajectory = TrapezoidalTrajectory(
        start=tuple(start), moves=(Move(goal=tuple(goal), duration=t_move, dwell=dwell),), delay=delay
    )
    impacts: tuple[Impact, ...] = ()
    if link is not None:
        if link not in (1, 2, 3):
            raise ValueError(f"the planar arm has links 1-3, got {link!r}")
        params = RobotParams()
        duration = rng.uniform(*contact_time)
        t_start = delay + rng.uniform(0.1, 0.9) * (t_move - duration)
        q_hit = trajectory.evaluate(t_start + duration / 2)[0][0]
        axis = float(np.sum(q_hit[:link]))
        side = rng.choice([-1.0, 1.0])
        angle = np.rad2deg(axis) + side * rng.uniform(40.0, 140.0)
        angle = (angle + 180.0) % 360.0 - 180.0
        length = params.lengths[link - 1]
        impacts = (
            Impact(
                link=link,
                d=float(rng.uniform(0.1, 0.9) * length),
                magnitude=float(rng.uniform(*force_range)),
                angle_deg=float(angle),
                t_start=float(t_start),
                duration=float(duration),
                profile=str(profiles[int(rng.integers(len(profiles)))]),
            ),
        )
    return Scenario(trajectory=trajectory, impacts=impacts, **_parts(preset), name=name)


def _joint_box(spec: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = spec.limits()
    lower, upper = np.maximum(lower, -2 * np.pi) + LIMIT_MARGIN, np.minimum(upper, 2 * np.pi) - LIMIT_MARGIN
    return lower, np.maximum(upper, lower)


def draw_contact(
    rng: np.random.Generator, spec: RobotSpec, link: int, q: np.ndarray, cone_deg: float = CONTACT_CONE_DEG
) -> tuple[np.ndarray, np.ndarray]:
    """A contact point on link ``link``'s surface (link frame, (3,)) and a world force direction inside the
    cone about the inward normal at pose ``q`` ((3,) unit)."""
    from impactid.model import nominal_model
    from impactid.model.geometry import robot_surfaces

    surface = robot_surfaces(spec)[link - 1]
    if surface is None:
        raise ValueError(f"{spec.name}: link {link} has no collision surface to hit")
    point, normal, _ = surface.sample(rng, 1)
    rot, _ = nominal_model(spec).link_pose(q, link)
    return point[0], in_cone(rng, -(rot @ normal[0]), cone_deg)


def in_cone(rng: np.random.Generator, axis: np.ndarray, cone_deg: float) -> np.ndarray:
    """A unit direction drawn uniformly (in solid angle) within ``cone_deg`` of the unit vector ``axis``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    cos_t = rng.uniform(np.cos(np.radians(cone_deg)), 1.0)
    phi = rng.uniform(0.0, 2 * np.pi)
    sin_t = np.sqrt(max(0.0, 1.0 - cos_t**2))
    direction = cos_t * axis + sin_t * (np.cos(phi) * e1 + np.sin(phi) * e2)
    return direction / np.linalg.norm(direction)


def _spatial_scenario(
    rng: np.random.Generator, spec: RobotSpec, link: int | None, sensors: str, force_range: tuple[float, float],
    profiles: tuple[str, ...], delay: float, move_time: tuple[float, float], dwell: float,
    contact_time: tuple[float, float], name: str,
) -> Scenario:
    preset = sensor_preset(sensors, spec)
    n = spec.n_joints
    lower, upper = _joint_box(spec)
    start = np.clip(spec.home_pose() + rng.uniform(-0.5, 0.5, n), lower, upper)
    goal = np.clip(start + rng.uniform(-0.7, 0.7, n), lower, upper)
    t_move = rng.uniform(*move_time)
    trajectory = TrapezoidalTrajectory(
        start=tuple(start), moves=(Move(goal=tuple(goal), duration=t_move, dwell=dwell),), delay=delay
    )
    impacts: tuple[Impact, ...] = ()
    if link is not None:
        if not 1 <= link <= n:
            raise ValueError(f"{spec.name} has links 1-{n}, got {link!r}")
        duration = rng.uniform(*contact_time)
        t_start = delay + rng.uniform(0.1, 0.9) * (t_move - duration)
        q_hit = trajectory.evaluate(t_start + duration / 2)[0][0]
        point, direction = draw_contact(rng, spec, link, q_hit)
        impacts = (
            Impact(link=link, point=tuple(float(x) for x in point), direction=tuple(float(x) for x in direction),
                   magnitude=float(rng.uniform(*force_range)), t_start=float(t_start), duration=float(duration),
                   profile=str(profiles[int(rng.integers(len(profiles)))])),
        )
    return Scenario(trajectory=trajectory, impacts=impacts, robot=spec, **_parts(preset), name=name)


EXCITATION_BASE_HZ = 0.2
"""Lowest harmonic of an n-DoF robot's exciting trajectory, Hz (five harmonics, up to 1 Hz: the joint
accelerations then excite the link inertias, not only gravity)."""
EXCITATION_REACH = 1.2
"""Largest excursion of an n-DoF joint about its home pose in the exciting trajectory, rad (less where the
joint limits are closer)."""


def excitation_scenario(
    rng: np.random.Generator, *, sensors: str = "ideal", duration: float = 10.0, robot: str | RobotSpec = "planar3",
    trajectory: FourierTrajectory | SinusoidTrajectory | None = None,
) -> Scenario:
    """A collision-free run that excites every dynamic parameter, for calibration.

    Five harmonics with random phases, faded in and out over 1 s so the motion starts and ends at rest.
    Planar arm: harmonics of 0.1 Hz; q1 within about +-0.6 rad of its centre, q2 within [0.6, 1.8] rad
    (away from the q2 = 0 singularity), q3 within about +-0.9 rad.  n-DoF robot: harmonics of
    :data:`EXCITATION_BASE_HZ`, about the home pose, each joint's reach min(:data:`EXCITATION_REACH`, the
    room to its limits).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the phases (the only randomness).
    sensors : str
        Sensor preset.
    duration : float
        Length of the run, s.
    robot : str or RobotSpec
        The robot.
    trajectory : FourierTrajectory, SinusoidTrajectory or None
        A designed exciting trajectory (``impactid excite``, :mod:`impactid.calibration.excitation`) to run
        instead of the random sinusoids (``rng`` and ``duration`` are then unused).
    """
    spec = get_robot(robot) if isinstance(robot, str) else robot
    preset = sensor_preset(sensors, spec)
    if trajectory is not None:
        return Scenario(trajectory=trajectory, robot=spec, **_parts(preset), name="excitation")
    weights = np.array([1.0, 0.8, 0.6, 0.45, 0.35])
    freqs = tuple((0.1 if spec.planar else EXCITATION_BASE_HZ) * k for k in range(1, 6))
    if spec.planar:
        center = np.array([0.3, 1.2, 0.0])
        reach = np.array([0.7, 0.6, 1.0]) / weights.sum()
    else:
        center = spec.home_pose()
        lower, upper = _joint_box(spec)
        center = np.clip(center, lower, upper)
        # sum_k A_k (sin(w t + p) - sin p) stays within 2 sum_k A_k of the centre
        reach = 0.5 * np.minimum(EXCITATION_REACH, np.minimum(center - lower, upper - center)) / weights.sum()
    amplitudes = tuple(tuple(float(r * w) for w in weights) for r in reach)
    phases = tuple(tuple(float(p) for p in rng.uniform(0, 2 * np.pi, len(freqs))) for _ in range(len(center)))
    trajectory = SinusoidTrajectory(
        start=tuple(float(x) for x in center), amplitudes=amplitudes, frequencies_hz=freqs, phases=phases,
        duration=duration,
    )
    return Scenario(trajectory=trajectory, robot=spec, **_parts(preset), name="excitation")


def free_scenario(
    rng: np.random.Generator, *, duration: float, sensors: str = "ideal", robot: str | RobotSpec = "planar3",
    move_time: tuple[float, float] = (1.2, 1.6), dwell: float = 0.3, delay: float = 0.4, name: str = "free",
) -> Scenario:
    """A long collision-free run: back-to-back trapezoidal moves between random poses for ``duration`` s.

    The poses are drawn like :func:`random_scenario`'s (the planar arm keeps q2 within [0.45, 2.2] rad;
    n-DoF robots stay :data:`LIMIT_MARGIN` inside their limits); it is the motion false alarms are
    counted over.
    """
    spec = get_robot(robot) if isinstance(robot, str) else robot
    preset = sensor_preset(sensors, spec)
    n = spec.n_joints
    if spec.planar:
        lower, upper = np.array([-0.4, 0.45, -1.6]), np.array([0.9, 2.2, 1.2])
        start = np.array([rng.uniform(-0.4, 0.9), rng.uniform(0.5, 2.0), rng.uniform(-1.6, 1.2)])
    else:
        lower, upper = _joint_box(spec)
        start = np.clip(spec.home_pose() + rng.uniform(-0.5, 0.5, n), lower, upper)
    moves = []
    elapsed, here = delay, start
    while elapsed < duration:
        goal = np.clip(here + rng.uniform(-0.8, 0.8, n), lower, upper)
        t_move = float(rng.uniform(*move_time))
        moves.append(Move(goal=tuple(float(x) for x in goal), duration=t_move, dwell=dwell))
        elapsed += t_move + dwell
        here = goal
    trajectory = TrapezoidalTrajectory(start=tuple(float(x) for x in start), moves=tuple(moves), delay=delay)
    return Scenario(trajectory=trajectory, robot=spec, **_parts(preset), duration=duration, name=name)


def two_contact_scenario(
    rng: np.random.Generator, spec: RobotSpec, *, sensors: str = "ideal", force_range: tuple[float, float] = (50.0, 200.0),
    links: tuple[int, int] | None = None, name: str = "two-contact", profiles: tuple[str, ...] = ("rectangular",),
    contact_time: tuple[float, float] = (0.15, 0.25), second_links: tuple[int, ...] | None = None,
) -> Scenario:
    """A move with two contacts on two different links, overlapping in time: the stage must count them (or
    say it cannot), never answer with one confident point.

    The move, each contact's point, direction, magnitude (uniform in ``force_range``), profile (uniform over
    ``profiles``) and duration (uniform in ``contact_time``) are drawn like :func:`random_scenario`'s.  The
    first contact begins like a single contact; the second begins within the first half of the first's span,
    so they overlap.  ``links`` fixes both links; otherwise the first is drawn from links 3..n (n-DoF) or is
    link 3 (planar arm), and the second from ``second_links`` (default: the links before the first, from 2 on
    an n-DoF robot, 1-2 on the planar arm) without the first.
    """
    base = random_scenario(rng, link=None, sensors=sensors, robot=spec, name=name)
    n = spec.n_joints
    if links is None:
        first = 3 if spec.planar else int(rng.integers(3, n + 1))
        pool = [k for k in (second_links or (range(1, first) if spec.planar else range(2, first))) if k != first]
        if not pool:
            raise ValueError(f"{spec.name}: no link for the second contact besides link {first}")
        links = (first, int(pool[int(rng.integers(len(pool)))]))
    if links[0] == links[1] or not all(1 <= k <= n for k in links):
        raise ValueError(f"two contacts need two different links of 1..{n}, got {links}")
    move = base.trajectory.moves[0].duration
    d1 = float(rng.uniform(*contact_time))
    t1 = base.trajectory.delay + float(rng.uniform(0.1, 0.9)) * (move - d1)
    d2 = float(rng.uniform(*contact_time))
    t2 = t1 + float(rng.uniform(0.0, 0.5)) * d1
    impacts = []
    for link, t_start, duration in ((links[0], t1, d1), (links[1], t2, d2)):
        q_hit = base.trajectory.evaluate(t_start + duration / 2)[0][0]
        magnitude = float(rng.uniform(*force_range))
        profile = str(profiles[int(rng.integers(len(profiles)))])
        if spec.planar:
            axis = float(np.sum(q_hit[:link]))
            angle = (np.rad2deg(axis) + rng.choice([-1.0, 1.0]) * rng.uniform(40.0, 140.0) + 180.0) % 360.0 - 180.0
            d = float(rng.uniform(0.1, 0.9) * RobotParams().lengths[link - 1])
            impacts.append(Impact(link=link, d=d, magnitude=magnitude, angle_deg=float(angle), t_start=float(t_start),
                                  duration=duration, profile=profile))
        else:
            point, direction = draw_contact(rng, spec, link, q_hit)
            impacts.append(Impact(link=link, point=tuple(float(x) for x in point),
                                  direction=tuple(float(x) for x in direction), magnitude=magnitude,
                                  t_start=float(t_start), duration=duration, profile=profile))
    return replace(base, impacts=tuple(impacts), name=name)


CONTACT_CONE_HUMAN_DEG = 15.0
"""Half-angle of the cone about the inward surface normal in which a body region's force is drawn."""
MIN_CONTACT_SPEED = 0.1
"""Slowest approach of a link point into a body region that counts as a collision, m/s (the plant lags its
reference a little: a slower one may turn away before it presses)."""


def human_contact_scenario(
    rng: np.random.Generator,
    *,
    link: int,
    kind: str = "transient",
    regions: tuple[str, ...] | None = None,
    sensors: str = "ideal",
    robot: str | RobotSpec = "planar3",
    clamp_s: tuple[float, float] = (0.15, 0.3),
    name: str = "contact",
    attempts: int = 40,
) -> Scenario:
    """A move that meets a person's body region (ISO/TS 15066 Annex A, :mod:`impactid.plant.human`).

    The move is drawn like :func:`random_scenario`'s; the contact begins in the middle of it, at a point of
    link ``link``'s surface whose outward normal faces the point's own motion (within 60 degrees; the
    planar arm: d in [0.1, 0.9] of the link, the side the link moves toward), with the force along the
    inward normal (within :data:`CONTACT_CONE_HUMAN_DEG`).  A transient contact parts by itself; a clamping
    one holds the region against a fixed surface for a time drawn from ``clamp_s``.  The region is drawn
    uniformly from ``regions`` (default :data:`impactid.plant.human.DRAWN_REGIONS`).
    """
    from impactid.plant.human import DRAWN_REGIONS, HumanContact

    spec = get_robot(robot) if isinstance(robot, str) else robot
    regions = tuple(regions or DRAWN_REGIONS)
    from impactid.model import nominal_model

    model = nominal_model(spec)
    for _ in range(attempts):
        base = random_scenario(rng, link=None, sensors=sensors, robot=spec, name=name)
        t_move = base.trajectory.moves[0].duration
        t_start = base.trajectory.delay + float(rng.uniform(0.3, 0.6)) * t_move
        q, qd, _ = (x[0] for x in base.trajectory.evaluate(t_start))
        region = str(regions[int(rng.integers(len(regions)))])
        hold = float(rng.uniform(*clamp_s)) if kind == "clamping" else 0.25
        contact = _facing_point(rng, spec, model, link, q, qd)
        if contact is None:
            continue
        where, direction = contact
        if spec.planar:
            angle = float(np.degrees(np.arctan2(direction[2], direction[0])))
            human = HumanContact(link=link, region=region, kind=kind, t_start=float(t_start), duration=hold,
                                 d=float(where), angle_deg=angle)
        else:
            human = HumanContact(link=link, region=region, kind=kind, t_start=float(t_start), duration=hold,
                                 point=tuple(float(x) for x in where), direction=tuple(float(x) for x in direction))
        return replace(base, impacts=(human,))
    raise ValueError(f"{spec.name}: link {link} does not move toward anything in {attempts} drawn moves")


def _facing_point(rng: np.random.Generator, spec: RobotSpec, model: object, link: int, q: np.ndarray,
                  qd: np.ndarray) -> tuple[object, np.ndarray] | None:
    """A point of ``link`` whose outward normal faces its own velocity, and the force direction there (the
    inward normal, tilted within the cone); None when the link barely moves."""
    if spec.planar:
        length = RobotParams().lengths[link - 1]
        d = float(rng.uniform(0.1, 0.9) * length)
        point = model.world_point(q, link, np.array([d, 0.0, 0.0]))  # type: ignore[attr-defined]
        velocity = model.point_jacobian(q, link, point) @ qd  # type: ignore[attr-defined]
        if np.linalg.norm(velocity) < MIN_CONTACT_SPEED:
            return None
        axis = float(np.sum(q[:link]))
        normal = np.array([-np.sin(axis), 0.0, np.cos(axis)])  # perpendicular to the link, in the plane
        normal = normal if normal @ velocity > 0 else -normal
        tilt = np.radians(rng.uniform(-CONTACT_CONE_HUMAN_DEG, CONTACT_CONE_HUMAN_DEG))
        inward = -normal
        c, s = np.cos(tilt), np.sin(tilt)
        direction = np.array([c * inward[0] - s * inward[2], 0.0, s * inward[0] + c * inward[2]])
        return d, direction
    from impactid.model.geometry import robot_surfaces

    surface = robot_surfaces(spec)[link - 1]
    if surface is None:
        raise ValueError(f"{spec.name}: link {link} has no collision surface to meet")
    points, normals, _ = surface.sample(rng, 64)
    rot, _ = model.link_pose(q, link)  # type: ignore[attr-defined]
    for k in rng.permutation(len(points)):
        world = model.world_point(q, link, points[k])  # type: ignore[attr-defined]
        velocity = model.point_jacobian(q, link, world) @ qd  # type: ignore[attr-defined]
        speed = float(np.linalg.norm(velocity))
        outward = rot @ normals[k]
        if speed >= MIN_CONTACT_SPEED and outward @ velocity >= 0.5 * speed:
            return points[k], in_cone(rng, -outward, CONTACT_CONE_HUMAN_DEG)
    return None
