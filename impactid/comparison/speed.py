"""Cost of every estimator on a 10 s, 1 kHz log of the 3-DoF arm (benchmark figures, not tests).

``update_us`` is one streaming update (the control-rate path), ``batch_us_per_sample`` the cost of
``run`` divided by the number of samples.  For ``direct`` and ``momentum``, ``reference_us_per_sample``
is a bare vectorized numpy implementation of the same maths, the yardstick for the batch path.
Each figure is the best of ``repeats`` timings (the least disturbed by the machine).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
from scipy import signal

from impactid.estimators import make
from impactid.log import Log
from impactid.model.planar3 import Planar3Model
from impactid.plant import Move, Scenario, TrapezoidalTrajectory, simulate
from impactid.robot import RobotParams


def speed_log(duration: float = 10.0, dt: float = 1e-3) -> Log:
    """A collision-free 10 s log of back-and-forth trapezoidal moves (ideal sensors)."""
    moves = (
        Move(goal=(0.8, 0.6, 0.5), duration=2.0, dwell=0.5),
        Move(goal=(0.1, 1.6, -0.8), duration=2.0, dwell=0.5),
        Move(goal=(0.6, 1.0, 0.9), duration=2.0, dwell=0.5),
        Move(goal=(0.2, 1.2, -0.4), duration=1.5, dwell=0.5),
    )
    traj = TrapezoidalTrajectory(start=(0.2, 1.2, -0.4), moves=moves, delay=0.5)
    return simulate(Scenario(trajectory=traj, duration=duration, dt=dt, name="speed"), np.random.default_rng(0))


def _best(fn: Callable[[], object], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def reference_direct(model: Planar3Model, log: Log) -> np.ndarray:
    """Bare Eq. (3): M q_ddot + C q_dot + g - tau_m, vectorized."""
    assert log.qdd is not None
    return model.inverse_dynamics(log.q, log.qd, log.qdd) - log.tau_m


def reference_momentum(model: Planar3Model, log: Log, gain: float = 100.0) -> np.ndarray:
    """Bare momentum observer (semi-implicit increments, exact first-order filter), vectorized."""
    dt = log.dt
    m = model.mass_matrix(log.q[:-1])
    held = model.coriolis(log.q[:-1], log.qd[:-1]) + model.gravity_torque(log.q[:-1]) - log.tau_m[:-1]
    dy = np.zeros(log.q.shape)
    dy[1:] = np.einsum("nij,nj->ni", m, np.diff(log.qd, axis=0)) + dt * held
    a = np.exp(-gain * dt)
    return signal.lfilter([(1 - a) / dt], [1.0, -a], dy, axis=0)


def measure_speed(
    specs: list[tuple[str, str, dict[str, object]]], repeats: int = 3, stream_samples: int = 3000
) -> dict[str, dict[str, float]]:
    """Timing figures per estimator (see the module docstring).

    Parameters
    ----------
    specs : list of (label, id, params)
        Estimators to time: a label for the results, an id or ``module:Class``, hyperparameters.
    repeats : int
        Timings per figure; the best is kept.
    stream_samples : int
        Samples of the log fed to the streaming ``update`` per timing.
    """
    log = speed_log()
    model = Planar3Model.from_params(RobotParams())
    samples = [log.sample(k) for k in range(min(stream_samples, log.n_samples))]
    results: dict[str, dict[str, float]] = {}
    for label, name, params in specs:
        est = make(name, **params).reset(model, log.dt)
        est.run(log)  # warm-up (compilation, caches)

        def stream() -> None:
            est.reset(model, log.dt)
            for s in samples:
                est.update(s)

        stream()
        row = {
            "update_us": 1e6 * _best(stream, repeats) / len(samples),
            "batch_us_per_sample": 1e6 * _best(lambda: est.run(log), repeats) / log.n_samples,
            "n_samples": float(log.n_samples),
        }
        reference = {"direct": reference_direct, "momentum": reference_momentum}.get(name) if not params else None
        if reference is not None:
            row["reference_us_per_sample"] = 1e6 * _best(lambda: reference(model, log), repeats) / log.n_samples
        results[label] = row
    return results
