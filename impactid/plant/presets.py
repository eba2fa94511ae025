"""The plant presets: what the simulated robot and its sensors are, and where each figure comes from.

A preset is a whole plant around the robot's rigid body: its sensors (:class:`SensorModel`), the
friction on the motor side of any joint-torque sensor (``friction``: motor currents see it, a joint-torque
sensor does not) and on the link side (``link_friction``: both see it), the rotors' reflected inertia
(``armature``, which no URDF carries), links the real robot lacks (``plant_without``: the plant is built
without their inertia while the estimators' nominal model keeps them), and its sources.

``ideal`` is the same on every robot: exact measurements, no friction.  ``realistic`` describes a real
robot of the kind, anchored to measurements and published figures (see each preset's ``sources``):

* **ur10** -- fitted on the two real UR10 logs of the ext_observer project (MIT, ``tests/data``) by
  ``tools/anchor_ur10.py``: Coulomb and viscous friction and the reflected rotor inertia per joint (least
  squares of the nominal model's momentum balance on ``no_torque.csv``), the current noise at rest
  (``ur-static.csv``) and in motion, the logging clock (10 or 12 ms steps, 66 / 34 %), the velocity
  noise; the torque constants are the project's.
* **ur5** -- the UR10's drives scaled by the rated joint torques (UR5 150/150/150/28/28/28 N m, UR10
  330/330/150/56/56/56 N m, Universal Robots' technical specifications): friction, reflected inertia and
  the current-to-torque constants times the ratio; current noise in A, velocity noise and clock the same.
* **planar3** -- each joint takes the ratio of friction, reflected inertia and torque noise to the peak
  static gravity torque of the UR10 joint that carries the same load (joint 1: the shoulder, UR10 joint 2,
  121 N m; joints 2 and 3: the elbow, UR10 joint 3, 34.2 N m), times its own (203.9 / 62.8 / 21.6 N m);
  the drive's 300 Hz current filter and one-tick delay are kept (the UR10's 100 Hz log cannot show them).
* **panda** -- the identified robot of Gaz, Cognetti, Oliva, Robuffo Giordano and De Luca (IEEE RA-L 2019):
  its rigid body is example-robot-data's URDF *without the hand* (the URDF's link inertias are the paper's
  identified values, Tables VIII and IX of its supplementary material; the identified robot carried no
  hand, which a real log confirms: with the hand the nominal model's floor on joints 2 and 4 doubles), its
  friction the paper's sigmoid model (eq. 9, phi1..phi3 per joint), on the link side (the joint-torque
  sensors see it); velocity noise, torque-sensor noise and offsets, and the clock measured on a real
  Panda exciting trajectory at 1 kHz (velocity: 0.006 rad/s through a 32 Hz first-order low-pass; torque
  sensors: 0.03-0.05 N m white; clock: timestamps late by up to 0.4 ms, 6 % repeated packets, 0.4 drops
  per s up to 8 ticks).  The estimators' nominal model is the URDF with the hand: the model error is the real one.
* **iiwa** -- the pybullet_data demo model (not a real iiwa's inertias; see :mod:`impactid.robots`), with
  the Panda's sensors and friction scaled by the rated joint torques (iiwa 14 320/320/176/176/110/40/40
  N m, KUKA's data sheet; Panda 87/87/87/87/12/12/12 N m, Franka's).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from impactid.plant.sensors import Clock, Friction, SensorModel

# ------------------------------------------------------------------------------------------ anchors
UR10_TORQUE_CONSTANTS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)
"""N m / A, joints 1..6: the constants of the ext_observer project's UR10 logs (gear ratio included)."""
UR10_COULOMB = (14.0, 14.0, 4.46, 1.36, 2.68, 2.38)
"""N m, fitted on ``no_torque.csv`` (standard errors 0.41 / 1.1 / 0.48 / 0.15 / 0.13 / 0.12)."""
UR10_VISCOUS = (26.5, 25.1, 15.5, 2.66, 2.31, 3.30)
"""N m s / rad (standard errors 0.68 / 2.1 / 1.5 / 0.33 / 0.41 / 0.39)."""
UR10_ARMATURE = (4.82, 3.50, 1.76, 1.16, 0.301, 0.404)
"""kg m^2, the effective reflected rotor inertia the URDF lacks (standard errors 0.21 / 0.75 / 0.18 /
0.083 / 0.047 / 0.078)."""
UR10_CURRENT_NOISE = (0.0495, 0.0421, 0.0413, 0.0138, 0.0119, 0.0138)
"""A, white part of the currents at rest (``ur-static.csv``: second differences / sqrt 6)."""
UR10_CURRENT_NOISE_MOTION = (0.170, 0.139, 0.071, 0.015, 0.037, 0.020)
"""A, what the currents' white part grows by in motion (``no_torque.csv``, |q_dot| > 0.2 rad/s)."""
UR10_VELOCITY_NOISE = (0.0020, 0.0026, 0.0028, 0.0026, 0.0035, 0.0025)
"""rad/s, white part of the logged velocities in motion (second differences / sqrt 6)."""
UR10_CLOCK = Clock(steps=(10, 12), shares=(0.6566, 0.3434))
"""The real-time interface's log on a 1 ms control tick: 10 or 12 ms steps (``no_torque.csv``)."""
UR10_RATED_TORQUE = (330.0, 330.0, 150.0, 56.0, 56.0, 56.0)
UR5_RATED_TORQUE = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
UR10_PEAK_GRAVITY = (121.0, 34.2)
"""N m, the nominal UR10 model's largest static gravity torque at the shoulder and the elbow (tests)."""
PLANAR_PEAK_GRAVITY = (203.9, 62.8, 21.6)
"""N m, the planar arm's largest static gravity torque per joint (tests)."""

GAZ_SIGMOID = (
    (0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489),
    (5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336),
    (0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526),
)
"""phi1 (N m), phi2 (s/rad), phi3 (rad/s) per joint: the Panda's friction, Gaz et al. (RA-L 2019), eq. 9."""
PANDA_WITHOUT = ("panda_hand", "panda_leftfinger", "panda_rightfinger")
"""Links of the URDF the identified Panda did not carry (the hand and its fingers)."""
PANDA_VELOCITY_NOISE = 0.006
PANDA_VELOCITY_BANDWIDTH_HZ = 32.0
PANDA_TORQUE_NOISE = (0.052, 0.046, 0.054, 0.040, 0.027, 0.032, 0.027)
"""N m, white part of the measured joint torques (second differences / sqrt 6) of a real Panda log."""
PANDA_TORQUE_OFFSET = (0.15, 0.42, 0.05, 0.05, 0.05, 0.05, 0.05)
"""N m, bounds of the sensors' constant offsets (the real log's mean residual with the identified model)."""
PANDA_CLOCK = Clock(steps=(1,), shares=(1.0,), jitter_s=4e-4, repeat=0.061, drop_per_s=0.38, drop_max=8)
"""A real Panda log's clock: 1 ms ticks, timestamps late by up to 0.4 ms (steps 0.6-1.4 ms; real 0.7-1.6), 6.1 %
repeated packets, 0.38 drops per s of up to 8 ticks (real: 8 in 21 s, 2-9 ms)."""
PANDA_RATED_TORQUE = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
IIWA_RATED_TORQUE = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)

UR10_SOURCES = (
    "friction, reflected inertia, current and velocity noise, clock: fitted on the real UR10 logs of "
    "ext_observer (MIT; no_torque.csv, ur-static.csv) by tools/anchor_ur10.py",
    "torque constants: the ext_observer project's UR10 constants",
)
PANDA_SOURCES = (
    "rigid body: example-robot-data's Panda URDF without the hand (its link inertias are Gaz et al., IEEE RA-L "
    "2019, supplementary Tables VIII-IX); the estimators' nominal model keeps the hand",
    "friction: Gaz et al. (RA-L 2019) sigmoid model, eq. 9, link side (the joint-torque sensors see it)",
    "velocity and torque-sensor noise, sensor offsets, clock: measured on a real Panda exciting trajectory "
    "(1 kHz, 21 s)",
)


@dataclass(frozen=True)
class PlantPreset:
    """A plant around a robot's rigid body (see the module docstring).

    Parameters
    ----------
    name : str
        ``ideal`` or ``realistic``.
    sensors : SensorModel
        The measurements.
    friction : Friction
        Friction on the motor side of a joint-torque sensor (motor currents see it).
    link_friction : Friction
        Friction on the link side (a joint-torque sensor sees it too).
    armature : tuple of float
        Reflected rotor inertia per joint, kg m^2 (empty: none).
    plant_without : tuple of str
        URDF links whose inertia the plant leaves out (the estimators' model keeps them).
    sources : tuple of str
        Where every figure comes from.
    """

    name: str
    sensors: SensorModel
    friction: Friction
    link_friction: Friction = field(default_factory=Friction)
    armature: tuple[float, ...] = ()
    plant_without: tuple[str, ...] = ()
    sources: tuple[str, ...] = ()

    @property
    def in_model_class(self) -> bool:
        """Whether every effect of this plant is in a calibrated model's class (viscous and tanh-Coulomb
        friction only, no reflected inertia, no missing links)."""
        return (self.friction.in_model_class and self.link_friction.in_model_class and not any(self.armature)
                and not self.plant_without)

    @property
    def active(self) -> bool:
        """Whether the plant has any effect the nominal model lacks."""
        return self.friction.active or self.link_friction.active or any(self.armature) or bool(self.plant_without)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return {"name": self.name, "sensors": self.sensors.to_dict(), "friction": self.friction.to_dict(),
                "link_friction": self.link_friction.to_dict(), "armature": list(self.armature),
                "plant_without": list(self.plant_without), "sources": list(self.sources)}


def _zeros(n: int) -> tuple[float, ...]:
    return (0.0,) * n


def _ideal(n: int) -> PlantPreset:
    return PlantPreset("ideal", SensorModel(torque_constant=(1.0,) * n), Friction(_zeros(n), _zeros(n)),
                       Friction(_zeros(n), _zeros(n)), sources=("exact measurements, no friction",))


def _scaled(values: tuple[float, ...], ratio: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(v * r) for v, r in zip(values, ratio))


def _ur(ratio: tuple[float, ...], sources: tuple[str, ...]) -> PlantPreset:
    sensors = SensorModel(
        name="realistic", encoder_bits=20, velocity_noise=UR10_VELOCITY_NOISE, torque_sensing="motor-current",
        current_noise=UR10_CURRENT_NOISE, current_noise_motion=UR10_CURRENT_NOISE_MOTION,
        torque_constant=_scaled(UR10_TORQUE_CONSTANTS, ratio), measure_qdd=False, base_wrench_noise=(0.5, 0.5, 0.1),
        clock=UR10_CLOCK)
    friction = Friction(_scaled(UR10_VISCOUS, ratio), _scaled(UR10_COULOMB, ratio))
    return PlantPreset("realistic", sensors, friction, Friction(_zeros(6), _zeros(6)),
                       armature=_scaled(UR10_ARMATURE, ratio), sources=sources)


def _planar_realistic() -> PlantPreset:
    like = (1, 2, 2)  # UR10 joint index (0-based) whose load each planar joint carries
    ratio = tuple(PLANAR_PEAK_GRAVITY[i] / UR10_PEAK_GRAVITY[like[i] - 1] for i in range(3))
    constants = (2.0, 1.2, 0.6)
    torque_noise = [UR10_CURRENT_NOISE[like[i]] * UR10_TORQUE_CONSTANTS[like[i]] * ratio[i] for i in range(3)]
    motion_noise = [UR10_CURRENT_NOISE_MOTION[like[i]] * UR10_TORQUE_CONSTANTS[like[i]] * ratio[i] for i in range(3)]
    sensors = SensorModel(
        name="realistic", encoder_bits=20, velocity_noise=tuple(UR10_VELOCITY_NOISE[like[i]] for i in range(3)),
        current_noise=tuple(float(x / k) for x, k in zip(torque_noise, constants)),
        current_noise_motion=tuple(float(x / k) for x, k in zip(motion_noise, constants)),
        torque_constant=constants, measure_qdd=False, base_wrench_noise=(0.3, 0.3, 0.1),
        current_bandwidth_hz=300.0, delay_ticks=1)
    pick = lambda values: tuple(float(values[like[i]] * ratio[i]) for i in range(3))  # noqa: E731
    friction = Friction(pick(UR10_VISCOUS), pick(UR10_COULOMB))
    return PlantPreset(
        "realistic", sensors, friction, Friction(_zeros(3), _zeros(3)), armature=pick(UR10_ARMATURE),
        sources=("friction, reflected inertia, torque noise: the UR10 anchor's ratios to its peak gravity torque "
                 "(joint 1 as the UR10 shoulder, joints 2-3 as its elbow), times the planar arm's",
                 "velocity noise: the UR10 anchor's; current filter (300 Hz) and one-tick delay: a typical "
                 "drive's current loop (not anchored: the UR10's 100 Hz log cannot show them)") + UR10_SOURCES)


def _panda_realistic() -> PlantPreset:
    sensors = SensorModel(
        name="realistic", velocity_noise=PANDA_VELOCITY_NOISE, velocity_noise_bandwidth_hz=PANDA_VELOCITY_BANDWIDTH_HZ,
        torque_sensing="joint-torque", torque_noise=PANDA_TORQUE_NOISE, torque_offset=PANDA_TORQUE_OFFSET,
        torque_constant=(1.0,) * 7, measure_qdd=False, base_wrench_noise=(0.5, 0.5, 0.1), clock=PANDA_CLOCK)
    return PlantPreset("realistic", sensors, Friction(_zeros(7), _zeros(7)),
                       Friction(_zeros(7), _zeros(7), sigmoid=GAZ_SIGMOID), plant_without=PANDA_WITHOUT,
                       sources=PANDA_SOURCES)


def _iiwa_realistic() -> PlantPreset:
    panda = _panda_realistic()
    ratio = tuple(a / b for a, b in zip(IIWA_RATED_TORQUE, PANDA_RATED_TORQUE))
    sigmoid = (_scaled(GAZ_SIGMOID[0], ratio), GAZ_SIGMOID[1], GAZ_SIGMOID[2])
    sensors = replace(panda.sensors, torque_noise=_scaled(PANDA_TORQUE_NOISE, ratio),
                      torque_offset=_scaled(PANDA_TORQUE_OFFSET, ratio))
    return PlantPreset("realistic", sensors, Friction(_zeros(7), _zeros(7)),
                       Friction(_zeros(7), _zeros(7), sigmoid=sigmoid),
                       sources=("the Panda anchor's sensors and friction scaled by the rated joint torques (iiwa 14: "
                                "KUKA's data sheet; Panda: Franka's)",) + PANDA_SOURCES[1:])


def _generic_realistic(n: int, sensing: str) -> PlantPreset:
    """A URDF given by path: the UR10 anchor's wrist-class drives (motor currents) or the Panda anchor's
    sensors (joint torque) on every joint, said so."""
    if sensing == "joint-torque":
        sensors = replace(_panda_realistic().sensors, torque_noise=0.04, torque_offset=0.05, torque_constant=(1.0,) * n)
        return PlantPreset("realistic", sensors, Friction(_zeros(n), _zeros(n)),
                           Friction((0.1,) * n, (0.5,) * n),
                           sources=("a URDF given by path: the Panda anchor's sensor noise and its friction's order "
                                    "(0.5 N m Coulomb, 0.1 N m s/rad) on every joint",))
    sensors = SensorModel(name="realistic", encoder_bits=20, velocity_noise=0.0025, current_noise=0.0138,
                          current_noise_motion=0.02, torque_constant=(9.0,) * n, measure_qdd=False,
                          base_wrench_noise=(0.5, 0.5, 0.1))
    return PlantPreset("realistic", sensors, Friction((2.7,) * n, (2.0,) * n), Friction(_zeros(n), _zeros(n)),
                       sources=("a URDF given by path: the UR10 anchor's wrist drives on every joint",))


# ------------------------------------------------------------------------ sensing beyond the robot's own
ADXL357_NOISE_DENSITY_G = 75e-6
"""g/sqrt(Hz), all axes: Analog Devices' ADXL356/ADXL357 data sheet ("ultralow noise spectral density",
+-10 g range and above, which a collision's accelerations need)."""
ADXL357_BANDWIDTH_HZ = 500.0
"""Hz: the accelerometer's effective bandwidth at a 2 kHz output data rate (ODR / 4, its digital filter)."""
ACCELEROMETER_LEVER_M = 0.2
"""m, chosen: the spacing of the two accelerometers on a link whose tangential difference gives the link's
angular acceleration (a joint's acceleration is the difference of two links', so the noise densities of
four accelerometers add: 2 x the one's)."""
QDD_NOISE_DENSITY = 2.0 * ADXL357_NOISE_DENSITY_G * 9.81 / ACCELEROMETER_LEVER_M
"""rad/s^2/sqrt(Hz), the measured joint acceleration's noise density (7.4e-3; 0.21 rad/s^2 rms through the
500 Hz filter, against 3.7 rad/s^2 for the UR10 anchor's velocity noise differentiated at 1 kHz)."""
AXIA80_NOISE = (0.25, 0.25, 0.45, 0.01, 0.01, 0.01)
"""N, N m: 0.05 % of the calibrated ranges (500 / 500 / 900 N, 20 N m) of ATI's Axia80-M20, the manual's bound
on normal unloaded noise (Ethernet Axia manual, troubleshooting: "greater than 0.05 % of full scale counts is
abnormal")."""
FT_OFFSET = (2.0, 0.05)
"""N, N m, chosen: the largest offset of the force/torque reading per run (an estimator tares it at rest)."""
UR10_LIKE_7DOF = (0, 1, 2, 2, 3, 4, 5)
"""The UR10 joint whose drive class each joint of a 7-DoF arm takes (shoulder, shoulder, elbow, elbow, wrist)."""
PANDA_BIG_JOINTS = 4
"""The Panda's first four joints carry its 87 N m drives, the last three its 12 N m ones."""


def _per_class(values: tuple[float, ...], rated_from: tuple[float, ...], rated_to: tuple[float, ...],
               like: tuple[int, ...]) -> tuple[float, ...]:
    """``values`` of one robot's drives, scaled to another's joints by the rated torques: joint j takes the
    value of drive ``like[j]`` times ``rated_to[j] / rated_from[like[j]]``."""
    return tuple(float(values[k] * rated_to[j] / rated_from[k]) for j, k in enumerate(like))


def _torque_sensors_for(rated: tuple[float, ...]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Joint-torque sensors for drives of rated torques ``rated``: the Panda anchor's noise and offsets as a
    fraction of its rated torque (big drives for >= 50 N m, small ones below), times ``rated``."""
    big = slice(0, PANDA_BIG_JOINTS)
    small = slice(PANDA_BIG_JOINTS, 7)

    def fraction(values: tuple[float, ...], part: slice) -> float:
        return float(np.mean(np.asarray(values[part]) / np.asarray(PANDA_RATED_TORQUE[part])))

    noise = tuple(r * fraction(PANDA_TORQUE_NOISE, big if r >= 50 else small) for r in rated)
    offset = tuple(r * fraction(PANDA_TORQUE_OFFSET, big if r >= 50 else small) for r in rated)
    return noise, offset


def _rated(robot: Any) -> tuple[float, ...]:
    """Rated joint torques of ``robot``'s drives, N m (the planar arm: its peak static gravity torques)."""
    if robot.planar:
        return PLANAR_PEAK_GRAVITY
    return {"ur10": UR10_RATED_TORQUE, "ur5": UR5_RATED_TORQUE, "panda": PANDA_RATED_TORQUE,
            "iiwa": IIWA_RATED_TORQUE}.get(robot.name, (56.0,) * robot.n_joints)


def with_accelerometers(preset: PlantPreset) -> PlantPreset:
    """``preset`` with measured joint accelerations (joint-side accelerometers, :data:`QDD_NOISE_DENSITY`
    through :data:`ADXL357_BANDWIDTH_HZ`): the paper's own assumption, that Q-double-dot is measured."""
    sensors = replace(preset.sensors, name="realistic-accel", measure_qdd=True, qdd_noise_density=QDD_NOISE_DENSITY,
                      qdd_bandwidth_hz=ADXL357_BANDWIDTH_HZ)
    return replace(preset, name="realistic-accel", sensors=sensors, sources=preset.sources + (
        f"joint accelerations measured by link-mounted accelerometers: {ADXL357_NOISE_DENSITY_G * 1e6:g} ug/sqrt(Hz) "
        f"(ADXL357 data sheet), {ADXL357_BANDWIDTH_HZ:g} Hz (its ODR / 4 at 2 kHz), two per link "
        f"{ACCELEROMETER_LEVER_M:g} m apart (chosen): {QDD_NOISE_DENSITY:.2g} rad/s^2/sqrt(Hz) per joint",))


def with_redundancy(preset: PlantPreset, robot: Any, ft_link: int) -> PlantPreset:
    """``preset`` with sensing redundancy (Iskandar et al., ICRA 2021): motor currents and link-side joint-torque
    sensors in the same log, with the gear's friction and the rotors' inertia between them, and a 6-axis
    force/torque sensor at link ``ft_link``.

    A robot with motor-current sensing keeps its drives and friction (all on the motor side) and gains
    joint-torque sensors (the Panda anchor's noise and offsets per rated torque).  A robot with joint-torque
    sensors keeps them and its link-side friction, and gains the UR10 anchor's drives scaled by the rated
    torques: the current path (noise, a 300 Hz filter, one tick late), the motor-side friction and the
    reflected rotor inertia.
    """
    rated = _rated(robot)
    base = preset.sensors
    ft = dict(ft_link=ft_link, ft_noise=AXIA80_NOISE, ft_offset=FT_OFFSET)
    where = "at the base (link 1)" if ft_link == 1 else f"at the wrist (link {ft_link})"
    ft_source = (f"a 6-axis force/torque sensor {where}: ATI Axia80-M20 noise (0.05 % of full scale, its manual's "
                 "bound), offsets up to 2 N / 0.05 N m per run (chosen)")
    if base.torque_sensing == "motor-current":
        noise, offset = _torque_sensors_for(rated)
        sensors = replace(base, name="redundant", joint_torque_sensors=True, torque_noise=noise, torque_offset=offset, **ft)
        return replace(preset, name="redundant", sensors=sensors, sources=preset.sources + (
            "joint-torque sensors between gear and link: the Panda anchor's noise and offsets per rated torque; "
            "all friction stays on the motor side (the currents see it, the joint-torque sensors do not)", ft_source))
    n = robot.n_joints
    like = UR10_LIKE_7DOF if n == 7 else tuple(min(j, 5) for j in range(n))
    constants = _per_class(UR10_TORQUE_CONSTANTS, UR10_RATED_TORQUE, rated, like)
    current = tuple(UR10_CURRENT_NOISE[k] for k in like)
    motion = tuple(UR10_CURRENT_NOISE_MOTION[k] for k in like)
    sensors = replace(base, name="redundant", torque_sensing="motor-current", torque_constant=constants,
                      current_noise=current, current_noise_motion=motion, current_bandwidth_hz=300.0, delay_ticks=1,
                      joint_torque_sensors=True, **ft)
    friction = Friction(_per_class(UR10_VISCOUS, UR10_RATED_TORQUE, rated, like),
                        _per_class(UR10_COULOMB, UR10_RATED_TORQUE, rated, like))
    return replace(preset, name="redundant", sensors=sensors, friction=friction,
                   armature=_per_class(UR10_ARMATURE, UR10_RATED_TORQUE, rated, like), sources=preset.sources + (
                       "motor currents, motor-side friction and reflected rotor inertia: the UR10 anchor's drives scaled "
                       "by the rated joint torques (a 300 Hz current filter, one tick late, as the planar arm's)",
                       ft_source))


SENSOR_PRESETS = ("ideal", "realistic", "realistic-accel", "redundant", "redundant-base")
"""``ideal``; ``realistic`` (the robot's anchored plant); ``realistic-accel`` (the same with measured joint
accelerations); ``redundant`` (motor currents, joint-torque sensors and a force/torque sensor at the wrist,
the last link) and ``redundant-base`` (the same sensor at the base)."""


def plant_preset(name: str, robot: Any) -> PlantPreset:
    """The plant preset ``name`` (one of :data:`SENSOR_PRESETS`) of ``robot`` (a RobotSpec)."""
    if name not in SENSOR_PRESETS:
        raise ValueError(f"unknown sensor preset {name!r}; known: {', '.join(SENSOR_PRESETS)}")
    n = robot.n_joints
    if name == "ideal":
        return _ideal(n)
    if name == "realistic-accel":
        return with_accelerometers(plant_preset("realistic", robot))
    if name in ("redundant", "redundant-base"):
        return with_redundancy(plant_preset("realistic", robot), robot, n if name == "redundant" else 1)
    if robot.planar:
        return _planar_realistic()
    if robot.name == "ur10":
        return _ur((1.0,) * 6, UR10_SOURCES)
    if robot.name == "ur5":
        ratio = tuple(a / b for a, b in zip(UR5_RATED_TORQUE, UR10_RATED_TORQUE))
        return _ur(ratio, ("the UR10 anchor scaled by the rated joint torques (UR5 150/150/150/28/28/28, UR10 "
                           "330/330/150/56/56/56 N m, Universal Robots' technical specifications)",) + UR10_SOURCES)
    if robot.name == "panda":
        return _panda_realistic()
    if robot.name == "iiwa":
        return _iiwa_realistic()
    return _generic_realistic(n, robot.sensing)


def peak_gravity(model: Any, samples: int = 20000, seed: int = 0) -> np.ndarray:
    """Largest static gravity torque per joint of ``model`` over seeded poses in [-pi, pi]^n, N m (how the
    anchors' peak-gravity constants were computed)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (samples, model.n_joints))
    return np.abs(model.gravity_torque(q)).max(axis=0)


__all__ = ["SENSOR_PRESETS", "PlantPreset", "peak_gravity", "plant_preset", "with_accelerometers", "with_redundancy"]
