"""Shared fixtures: simulated logs are cached per session (the plant is deterministic)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from impactid.log import Log
from impactid.model import Planar3Model
from impactid.plant import random_scenario, simulate
from impactid.robot import RobotParams


@functools.lru_cache(maxsize=None)
def simulated(seed: int, link: int | None = 3, sensors: str = "ideal") -> Log:
    """A seeded run of the paper's scenario (cached: same arguments, same log)."""
    scenario_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    return simulate(random_scenario(scenario_rng, link=link, sensors=sensors), noise_rng)


@pytest.fixture(scope="session")
def exact_model() -> Planar3Model:
    """The model with the plant's exact parameters (Table 2)."""
    return Planar3Model.from_params(RobotParams(), source="exact")
