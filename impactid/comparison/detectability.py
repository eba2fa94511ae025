"""The smallest force an estimator detects: per impact run, and per link with 95 % probability.

An estimator with residual dynamics (:meth:`~impactid.estimators.base.Estimator.residual_matrices`) answers
an external torque linearly: r = r_free + H tau_ext, with H its residual dynamics and r_free what the
model's error and the noise make of the motion.  Scaling the run's contact force by s scales H tau_ext by s
(the motion's own change under a slightly different push is neglected: the controller holds the
trajectory; exact for the momentum observer, to about 6 % for the Kalman filter, whose declared dynamics
are the steady state of a pose-dependent gain: tests), so the run's smallest detected force is s* |F|_peak, with s* the smallest scale at which the
shared detector confirms an event within the contact (bisection).  Over the runs that hit a link, a force F
is detected with the probability that F >= the run's smallest; the force detected with 95 % probability is
the 95th percentile of the runs' smallest forces (infinite when more than 5 % of them are never detected:
a push through the axes of every joint upstream).

The thresholds are those for one false alarm per hour of collision-free motion
(:func:`impactid.tuning.threshold_for_rate` on the set's calibration runs), not the bench's margin rule.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

TARGET_PER_HOUR = 1.0
"""False alarms per hour the detectability thresholds are tuned for."""
MAX_SCALE = 1000.0
"""Largest scale of the run's force tried: beyond it the contact counts as never detected."""
PRE_S = 0.3
"""Residual kept before the contact (the detector starts quiet), s."""


def response(matrices: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], u: np.ndarray) -> np.ndarray:
    """The state-space response y[k] = C x[k] + D u[k], x[k+1] = A x[k] + B u[k] from x[0] = 0.

    Parameters
    ----------
    matrices : (A, B, C, D)
        Discrete-time system at the log's period.
    u : numpy.ndarray, shape (K, p)

    Returns
    -------
    numpy.ndarray, shape (K, m)
    """
    a, b, c, d = (np.asarray(x, dtype=float) for x in matrices)
    x = np.zeros(a.shape[0])
    out = np.empty((u.shape[0], c.shape[0]))
    for k in range(u.shape[0]):
        out[k] = c @ x + d @ u[k]
        x = a @ x + b @ u[k]
    return out


def smallest_force(residual: np.ndarray, ext: np.ndarray, thresholds: np.ndarray, dt: float, start: int,
                   stop: int, peak_n: float, config: Any = None) -> float:
    """The smallest force (N) whose scaled copy of this run's contact the detector confirms in ``start:stop``.

    Parameters
    ----------
    residual : numpy.ndarray, shape (K, m)
        The estimator's residual over a window that begins before the contact.
    ext : numpy.ndarray, shape (K, m)
        Its part due to the contact, H tau_ext, over the same window.
    thresholds : numpy.ndarray, shape (m,)
    dt : float
    start, stop : int
        Samples of the window in which a detection counts (the contact and the detection horizon).
    peak_n : float
        The run's peak contact force, N.
    config : DetectorConfig or None

    Returns
    -------
    float
        The force, N; ``inf`` when not even :data:`MAX_SCALE` times the run's force is detected; ``nan``
        when the detector fires in the window without any contact force (the model's error alone crosses
        the thresholds there: the run says nothing of the contact).
    """
    from impactid.identification.detect import DetectorConfig, detect

    config = config or DetectorConfig()
    free = residual - ext

    def detected(scale: float) -> bool:
        events = detect(free + scale * ext, thresholds, dt, config)
        return any(start <= e.start < stop for e in events)

    if detected(0.0):
        return math.nan
    high = 1.0
    while not detected(high):
        high *= 4.0
        if high > MAX_SCALE:
            return math.inf
    low = 0.0 if high == 1.0 else high / 4.0
    for _ in range(14):
        mid = 0.5 * (low + high)
        if detected(mid):
            high = mid
        else:
            low = mid
    return high * peak_n


def force_detected_95(forces: Sequence[float], rng: np.random.Generator, resamples: int = 1000) -> dict[str, Any]:
    """The force detected with 95 % probability from the runs' smallest detected forces (their 95th
    percentile), with a bootstrap 95 % interval; None where it is infinite.  Runs whose window alarms
    without a contact (nan) are left out and counted."""
    arr = np.asarray(list(forces), dtype=float)
    alarms = int(np.isnan(arr).sum())
    arr = arr[~np.isnan(arr)]
    if arr.size == 0:
        return {"n": 0, "force_n": None, "ci95": None, "never_detected": 0, "alarm_without_contact": alarms}
    value = float(np.percentile(arr, 95, method="higher"))
    draws = np.percentile(rng.choice(arr, (resamples, arr.size)), 95, axis=1, method="higher")
    low, high = np.percentile(draws, [2.5, 97.5])
    finite = lambda x: None if not math.isfinite(x) else float(x)  # noqa: E731
    return {"n": int(arr.size), "force_n": finite(value), "ci95": [finite(low), finite(high)],
            "never_detected": int(np.sum(~np.isfinite(arr))), "alarm_without_contact": alarms}


__all__ = ["MAX_SCALE", "TARGET_PER_HOUR", "force_detected_95", "response", "smallest_force"]
