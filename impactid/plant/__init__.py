"""The simulated plant (the only package that imports pybullet, and only when a run starts)."""

from impactid.plant.impacts import PROFILES, Impact
from impactid.plant.scenario import Scenario, excitation_scenario, random_scenario, sensor_preset
from impactid.plant.sensors import FRICTION_PRESETS, SENSOR_PRESETS, Friction, SensorModel
from impactid.plant.sim import BulletArm, simulate
from impactid.plant.trajectory import Move, SinusoidTrajectory, TrapezoidalTrajectory

__all__ = [
    "PROFILES", "Impact", "Scenario", "random_scenario", "sensor_preset", "FRICTION_PRESETS",
    "SENSOR_PRESETS", "Friction", "SensorModel", "BulletArm", "simulate", "Move", "TrapezoidalTrajectory", "SinusoidTrajectory", "excitation_scenario",
]
