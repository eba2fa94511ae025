"""Shared fixtures: simulated logs are cached per session (the plant is deterministic)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from dataclasses import replace

from impactid.io.log import Log
from impactid.model import Planar3Model
from impactid.plant import Friction, PlantPreset, SensorModel, random_scenario, simulate
from impactid.robots.planar_arm import RobotParams

DRIVE = PlantPreset(
    "drive",
    SensorModel(name="drive", encoder_bits=20, velocity_noise=2e-4, current_noise=0.02, torque_constant=(2.0, 1.2, 0.6),
                measure_qdd=False, base_wrench_noise=(0.3, 0.3, 0.1), current_bandwidth_hz=300.0, delay_ticks=1,
                offset_drift=0.005),
    Friction(viscous=(0.2, 0.1, 0.05), coulomb=(0.3, 0.2, 0.1), stribeck=(0.1, 0.06, 0.03), stribeck_velocity=0.05,
             load=(0.005, 0.005, 0.005)),
)
"""A test plant of the planar arm whose every effect is known and small (the tests of estimator mechanics):
20-bit encoders, q_dot noise, no q_ddot, currents through a 300 Hz filter one tick late with a drifting offset,
Stribeck and load-dependent friction of a few tenths of N m.  The ``realistic`` preset is a real robot's much
larger floor (:mod:`impactid.plant.presets`)."""


def joint_torque_test_preset(n: int) -> PlantPreset:
    """A test plant for a torque-sensed n-DoF robot whose effects are all in a calibrated model's class:
    joint-torque sensors (0.05 N m noise, offsets up to 0.1 N m), 2e-4 rad/s velocity noise, viscous and
    tanh-Coulomb gear friction (0.3 N m s/rad + 0.6 N m on joints 1-4, 0.08 + 0.2 on the others)."""
    viscous = tuple(0.3 if i < 4 else 0.08 for i in range(n))
    coulomb = tuple(0.6 if i < 4 else 0.2 for i in range(n))
    sensors = SensorModel(name="test-joint-torque", encoder_bits=20, velocity_noise=2e-4, measure_qdd=False,
                          base_wrench_noise=(0.5, 0.5, 0.1), torque_sensing="joint-torque", torque_noise=0.05,
                          torque_offset=0.1, torque_constant=(1.0,) * n)
    return PlantPreset("test-joint-torque", sensors, Friction(viscous, coulomb), Friction((0.0,) * n, (0.0,) * n))


def with_plant(scenario, preset: PlantPreset):
    """``scenario`` on another plant preset (sensors, friction, reflected inertia)."""
    return replace(scenario, sensors=preset.sensors, friction=preset.friction, link_friction=preset.link_friction,
                   armature=preset.armature, plant_without=preset.plant_without)


@functools.lru_cache(maxsize=None)
def simulated(seed: int, link: int | None = 3, sensors: str = "ideal") -> Log:
    """A seeded run of the paper's scenario (cached: same arguments, same log), on a uniform clock;
    ``sensors="drive"`` runs it on the :data:`DRIVE` test plant."""
    scenario_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    if sensors == "drive":
        scenario = with_plant(random_scenario(scenario_rng, link=link, sensors="ideal"), DRIVE)
    else:
        scenario = random_scenario(scenario_rng, link=link, sensors=sensors)
    return simulate(scenario, noise_rng).resampled()


@functools.lru_cache(maxsize=None)
def simulated_robot(robot: str, link: int | None, seed: int = 0, sensors: str = "ideal",
                    force_range: tuple[float, float] = (50.0, 300.0)) -> Log:
    """A seeded run of an n-DoF robot with one impact on ``link`` (cached), on a uniform clock (a robot whose
    log jitters is resampled as its real logs are)."""
    scenario_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, link or 0]).spawn(2))
    scenario = random_scenario(scenario_rng, link=link, sensors=sensors, robot=robot, force_range=force_range)
    return simulate(scenario, noise_rng).resampled()


@pytest.fixture(scope="session")
def exact_model() -> Planar3Model:
    """The model with the plant's exact parameters (Table 2)."""
    return Planar3Model.from_params(RobotParams(), source="exact")


def streaming_matches_batch(model, log, samples: int, atol: float) -> list[str]:
    """Every registered estimator whose signals ``log`` measures, reset on ``model``: its streaming update equals its
    batch run over the first ``samples`` samples (to ``atol``).  Returns the estimators checked."""
    from impactid.estimators import available, make

    checked = []
    for name in available():
        est = make(name)
        if est.needs - log.measured:  # a sensor this log lacks (joint-torque or force/torque sensors)
            continue
        est = est.reset(model, log.dt)
        batch = est.run(log)
        stream = np.array([est.update(s) for s in log.slice(0, samples).samples()])
        np.testing.assert_allclose(batch[:samples], stream, atol=atol, err_msg=name)
        checked.append(name)
    return checked


def call(capsys, *args):
    """Run the impactid CLI in-process: (exit code, stdout, stderr)."""
    from impactid.cli import main

    try:
        code = main(list(args))
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err
