"""The simulated plant (the only package that imports pybullet, and only when a run starts)."""

from impactid.plant.impacts import PROFILES, Impact
from impactid.plant.scenario import (
    Scenario, draw_contact, excitation_scenario, free_scenario, random_scenario, sensor_preset, two_contact_scenario,
)
from impactid.plant.presets import PlantPreset, plant_preset
from impactid.plant.sensors import Clock, Friction, SensorModel
from impactid.plant.sim import BulletArm, BulletRobot, simulate
from impactid.plant.trajectory import FourierTrajectory, Move, SinusoidTrajectory, TrapezoidalTrajectory

__all__ = [
    "PROFILES", "Impact", "Scenario", "draw_contact", "free_scenario", "two_contact_scenario", "random_scenario",
    "sensor_preset", "PlantPreset", "plant_preset", "Clock", "Friction", "SensorModel", "BulletArm", "BulletRobot",
    "simulate", "Move", "TrapezoidalTrajectory", "SinusoidTrajectory", "FourierTrajectory", "excitation_scenario",
]
