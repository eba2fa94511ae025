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


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and stops (exclusive) of the runs of True in a 1-D boolean array."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return edges[0::2], edges[1::2]


def detect(residual: np.ndarray, thresholds: np.ndarray, dt: float, config: DetectorConfig) -> list[Detection]:
    """Every confirmed event in a residual, in time order (empty when there is none).

    Parameters
    ----------
    residual : numpy.ndarray, shape (N, m)
        Residual channels used for detection.
    thresholds : numpy.ndarray, shape (m,) or (N, m)
        Per-channel thresholds, same unit as ``residual``; per sample for a state-dependent band.
    dt : float
        Sample period in s.
    config : DetectorConfig
        Confirmation and release durations.
    """
    residual = np.asarray(residual, dtype=float)
    thresholds = np.asarray(thresholds, dtype=float)
    if residual.ndim != 2 or thresholds.shape not in ((residual.shape[1],), residual.shape):
        raise ValueError(f"residual {residual.shape} and thresholds {thresholds.shape} do not match")
    need = max(1, int(round(config.min_duration / dt)))
    quiet_need = max(1, int(round(config.release_duration / dt)))
    magnitude = np.abs(residual)
    above = np.any(magnitude > thresholds, axis=1)
    quiet = np.all(magnitude <= config.release * thresholds, axis=1)
    del magnitude
    starts, stops = _runs(above)
    confirmed = [(a, b) for a, b in zip(starts, stops) if b - a >= need]
    q_starts, q_stops = _runs(quiet)
    long_quiet = [(qa, qb) for qa, qb in zip(q_starts, q_stops) if qb - qa >= quiet_need or qb == residual.shape[0]]
    events: list[Detection] = []
    cursor = 0
    for a, _ in confirmed:
        if a < cursor:
            continue
        end = residual.shape[0]
        for qa, qb in long_quiet:
            if qb > a and max(qa, a) < qb:
                end = max(qa, a)
                break
        events.append(Detection(start=int(a), stop=int(max(end, a + need))))
        cursor = end
    return events


def find_glitches(signal_: np.ndarray, factor: float = 50.0, range_fraction: float = 1e-3,
                  floor: float = 0.0) -> np.ndarray:
    """Indices (K,) of isolated one-sample spikes in a 1-D signal.

    Sample k is a spike when its deviation d = x[k] - (x[k-1] + x[k+1]) / 2 from its neighbours'
    mean exceeds ``factor`` times the signal's robust scale of d (1.4826 x median |d|), exceeds
    ``range_fraction`` of the signal's range (so an encoder's one-count flicker is not one), and is ten
    times larger than the neighbours' own difference (a step is not a spike), and exceeds ``floor`` (the
    signal's unit: a spike too small to matter is not a glitch).  Sensor noise never
    qualifies (a 50-sigma event); a corrupted cell does.
    """
    x = np.asarray(signal_, dtype=float)
    if x.size < 5:
        return np.zeros(0, dtype=np.int64)
    d = x[1:-1] - 0.5 * (x[:-2] + x[2:])
    e = np.abs(x[2:] - x[:-2])
    scale = 1.4826 * np.median(np.abs(d))
    span = float(np.percentile(x, 99) - np.percentile(x, 1))
    floor = max(factor * scale, range_fraction * span, 1e-12 * (np.abs(x).max() + 1.0), floor)
    hits = np.flatnonzero((np.abs(d) > floor) & (np.abs(d) > 10.0 * e))
    return hits + 1
