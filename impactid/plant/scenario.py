"""What one simulated run is (plain data, no simulator), and seeded draws of the paper's runs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from impactid.plant.impacts import PROFILES, Impact
from impactid.plant.sensors import FRICTION_PRESETS, SENSOR_PRESETS, Friction, SensorModel
from impactid.plant.trajectory import Move, SinusoidTrajectory, TrapezoidalTrajectory
from impactid.robot import RobotParams


@dataclass(frozen=True)
class Scenario:
    """One run of the plant.

    Parameters
    ----------
    trajectory : TrapezoidalTrajectory or SinusoidTrajectory
        Reference motion the controller tracks.
    impacts : tuple of Impact
        Contacts during the run (they must not overlap in time).
    robot : RobotParams
        True physical parameters of the plant.
    sensors : SensorModel
        Measurement model.
    friction : Friction
        Unmodelled joint friction of the plant.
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
    robot: RobotParams = field(default_factory=RobotParams)
    sensors: SensorModel = field(default_factory=SensorModel)
    friction: Friction = field(default_factory=Friction)
    duration: float | None = None
    dt: float = 1e-3
    kp: float = 400.0
    kd: float = 40.0
    name: str = "scenario"

    def __post_init__(self) -> None:
        if not (0 < self.dt <= 0.1):
            raise ValueError(f"dt must be in (0, 0.1] s, got {self.dt}")
        spans = sorted((imp.t_start, imp.t_start + imp.duration) for imp in self.impacts)
        for (_, end), (start, _) in zip(spans, spans[1:]):
            if start < end:
                raise ValueError("impacts overlap in time; one contact at a time is supported")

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
        return {
            "name": self.name,
            "dt": self.dt,
            "run_time": self.run_time,
            "kp": self.kp,
            "kd": self.kd,
            "robot": self.robot.to_dict(),
            "sensors": self.sensors.to_dict(),
            "friction": self.friction.to_dict(),
            "trajectory": self.trajectory.to_dict(),
            "impacts": [imp.to_dict() for imp in self.impacts],
        }


def sensor_preset(name: str) -> tuple[SensorModel, Friction]:
    """Sensor model and plant friction of a named preset (``ideal`` or ``realistic``)."""
    if name not in SENSOR_PRESETS:
        raise ValueError(f"unknown sensor preset {name!r}; known: {', '.join(SENSOR_PRESETS)}")
    return SENSOR_PRESETS[name], FRICTION_PRESETS[name]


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
) -> Scenario:
    """Draw one run like the paper's: a trapezoidal move, with one impact on ``link`` during it.

    The pose keeps q2 within [0.45, 2.2] rad (away from the q2 = 0 singularity) and the force within
    40-140 degrees of the link's axis (so that the contact point is observable); the magnitude is
    uniform in ``force_range`` and the profile uniform over ``profiles``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness.
    link : int or None
        Link to hit (1, 2 or 3), or None for a collision-free run.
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
    """
    sensor_model, friction = sensor_preset(sensors)
    start = np.array([rng.uniform(-0.4, 0.9), rng.uniform(0.5, 2.0), rng.uniform(-1.6, 1.2)])
    goal = start + rng.uniform(-0.8, 0.8, 3)
    goal[1] = np.clip(goal[1], 0.45, 2.2)
    t_move = rng.uniform(*move_time)
    trajectory = TrapezoidalTrajectory(
        start=tuple(start), moves=(Move(goal=tuple(goal), duration=t_move, dwell=dwell),), delay=delay
    )
    impacts: tuple[Impact, ...] = ()
    if link is not None:
        robot = RobotParams()
        duration = rng.uniform(*contact_time)
        t_start = delay + rng.uniform(0.1, 0.9) * (t_move - duration)
        q_hit = trajectory.evaluate(t_start + duration / 2)[0][0]
        axis = float(np.sum(q_hit[:link]))
        side = rng.choice([-1.0, 1.0])
        angle = np.rad2deg(axis) + side * rng.uniform(40.0, 140.0)
        angle = (angle + 180.0) % 360.0 - 180.0
        length = robot.lengths[link - 1]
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
    return Scenario(
        trajectory=trajectory, impacts=impacts, sensors=sensor_model, friction=friction, name=name
    )


def excitation_scenario(rng: np.random.Generator, *, sensors: str = "ideal", duration: float = 10.0) -> Scenario:
    """A collision-free run that excites every dynamic parameter, for calibration.

    Five harmonics of 0.1 Hz with random phases, amplitudes chosen so that q1 stays within about
    +-0.6 rad of its centre, q2 within [0.6, 1.8] rad (away from the q2 = 0 singularity) and q3 within
    about +-0.9 rad; faded in and out over 1 s so it starts and ends at rest.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the phases (the only randomness).
    sensors : str
        Sensor preset.
    duration : float
        Length of the run, s.
    """
    sensor_model, friction = sensor_preset(sensors)
    freqs = tuple(0.1 * k for k in range(1, 6))
    weights = np.array([1.0, 0.8, 0.6, 0.45, 0.35])
    reach = np.array([0.7, 0.6, 1.0]) / weights.sum()
    amplitudes = tuple(tuple(float(r * w) for w in weights) for r in reach)
    phases = tuple(tuple(float(p) for p in rng.uniform(0, 2 * np.pi, len(freqs))) for _ in range(3))
    trajectory = SinusoidTrajectory(
        start=(0.3, 1.2, 0.0), amplitudes=amplitudes, frequencies_hz=freqs, phases=phases, duration=duration
    )
    return Scenario(trajectory=trajectory, sensors=sensor_model, friction=friction, name="excitation")
