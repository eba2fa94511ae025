"""The simulated plant (the only package that imports pybullet, and only when a run starts)."""

from impactid.plant.impacts import PROFILES, Impact
from impactid.plant.scenario import (
    Scenario, draw_contact, excitation_scenario, free_scenario, random_scenario, sensor_preset, two_contact_scenario,
)
from impactid.plant.sensors import FRICTION_PRESETS, SENSOR_PRESETS, Friction, SensorModel, robot_sensor_preset
from impactid.plant.sim import BulletArm, BulletRobot, simulate
from impactid.plant.trajectory import Move, SinusoidTrajectory, TrapezoidalTrajectory

__all__ = [
    "PROFILES", "Impact", "Scenario", "draw_contact", "free_scenario", "two_contact_scenario", "random_scenario", "sensor_preset", "FRICTION_PRESETS",
    "SENSOR_PRESETS", "Friction", "SensorModel", "robot_sensor_preset", "BulletArm", "BulletRobot", "simulate", "Move",
    "TrapezoidalTrajectory", "SinusoidTrajectory", "excitation_scenario",
]
