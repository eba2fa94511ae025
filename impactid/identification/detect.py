"""Detection: per-channel thresholds calibrated on collision-free data, and confirmed events.

A channel's threshold is ``max(floor, margin * max|r|)`` over collision-free residuals.  An event
starts when some channel exceeds its threshold for ``min_duration`` in a row (so one noisy sample is
not a collision); its detection time is the first sample of that run.  It ends when every channel
has stayed below ``release * threshold`` for ``release_duration`` (hysteresis).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class DetectorConfig:
    """How thresholds are calibrated and events confirmed.

    Parameters
    ----------
    margin : float
        Factor on the largest collision-free residual.
    floor : float
        Smallest threshold, in the residual's unit (N m for joint torques, W for a power residual).
    min_duration : float
        Time a threshold must be exceeded to confirm an event, in s.
    release : float
        Fraction of the threshold below which a channel counts as quiet again.
    release_duration : float
        Time every channel must stay quiet to end an event, in s.
    """

    margin: float = 2.0
    floor: float = 1.0
    min_duration: float = 0.005
    release: float = 0.5
    release_duration: float = 0.03

    def __post_init__(self) -> None:
        if not (self.margin >= 1.0 and self.floor > 0 and self.min_duration >= 0):
            raise ValueError("detector: margin must be >= 1, floor positive, min_duration non-negative")
        if not (0 < self.release <= 1 and self.release_duration >= 0):
            raise ValueError("detector: release must be in (0, 1] and release_duration non-negative")


def calibrate_thresholds(free_residuals: Sequence[np.ndarray] | np.ndarray, config: DetectorConfig) -> np.ndarray:
    """Per-channel thresholds from collision-free residuals.

    Parameters
    ----------
    free_residuals : array of shape (N, m), or a sequence of such arrays
        Residuals of collision-free data (one array per run, or one segment).
    config : DetectorConfig
        Margin and floor.

    Returns
    -------
    numpy.ndarray, shape (m,)
    """
    arrays = [np.asarray(free_residuals)] if isinstance(free_residuals, np.ndarray) else [np.asarray(a) for a in free_residuals]
    if not arrays or any(a.ndim != 2 or a.shape[0] == 0 for a in arrays):
        raise ValueError("calibration needs at least one collision-free sample")
    peak = np.max([np.abs(a).max(axis=0) for a in arrays], axis=0)
    return np.maximum(config.floor, config.margin * peak)


@dataclass(frozen=True)
class Detection:
    """A confirmed event: samples ``start`` (the detection) to ``stop`` (exclusive)."""

    start: int
    stop: int
    n_events: int


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and stops (exclusive) of the runs of True in a 1-D boolean array."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return edges[0::2], edges[1::2]


def detect(residual: np.ndarray, thresholds: np.ndarray, dt: float, config: DetectorConfig) -> Detection | None:
    """The first confirmed event in a residual, or None.

    Parameters
    ----------
    residual : numpy.ndarray, shape (N, m)
        Residual channels used for detection.
    thresholds : numpy.ndarray, shape (m,)
        Per-channel thresholds, same unit as ``residual``.
    dt : float
        Sample period in s.
    config : DetectorConfig
        Confirmation and release durations.
    """
    residual = np.asarray(residual, dtype=float)
    thresholds = np.asarray(thresholds, dtype=float)
    if residual.ndim != 2 or thresholds.shape != (residual.shape[1],):
        raise ValueError(f"residual {residual.shape} and thresholds {thresholds.shape} do not match")
    need = max(1, int(round(config.min_duration / dt)))
    quiet_need = max(1, int(round(config.release_duration / dt)))
    above = np.any(np.abs(residual) > thresholds, axis=1)
    quiet = np.all(np.abs(residual) <= config.release * thresholds, axis=1)
    starts, stops = _runs(above)
    confirmed = [(a, b) for a, b in zip(starts, stops) if b - a >= need]
    if not confirmed:
        return None
    events = []
    cursor = 0
    for a, _ in confirmed:
        if a < cursor:
            continue
        q_starts, q_stops = _runs(quiet[a:])
        end = residual.shape[0]
        for qa, qb in zip(q_starts, q_stops):
            if qb - qa >= quiet_need or a + qb == residual.shape[0]:
                end = a + qa
                break
        events.append((a, max(end, a + need)))
        cursor = end
    first = events[0]
    return Detection(start=int(first[0]), stop=int(first[1]), n_events=len(events))
