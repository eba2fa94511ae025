"""The shared stage: detection, isolation and identification, for any estimator's residual."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from impactid.estimators.base import Estimator
from impactid.identification.detect import DetectorConfig, calibrate_thresholds, detect, find_glitches
from impactid.identification.stage import STATUSES, Event, Prior, StageConfig, analyze, glitch_event, no_event
from impactid.identification.window import SpatialPrior
from impactid.io.log import Log
from impactid.model.base import RobotModel

DEFAULT_CALIBRATION_S = 0.25
"""Length of a log's initial segment, assumed collision-free, that sets the thresholds (s)."""


@dataclass(frozen=True)
class Identification:
    """The result of :func:`identify_log`.

    Attributes
    ----------
    events : list of Event
        Every event in time order: collisions and sensor glitches (empty when nothing happened).
    residual : numpy.ndarray, shape (N, m)
        The estimator's residual.
    thresholds : numpy.ndarray, shape (m,) or (N, m)
        The thresholds used (per sample for a state-dependent band).
    glitches : list of (int, str)
        Samples and channels of the one-sample spikes found in the measurements (repaired before
        estimation).
    notes : list of str
        What the caller should know about how far the result can be trusted (for example thresholds from
        a few samples); empty when there is nothing to say.
    """

    events: list[Event]
    residual: np.ndarray
    thresholds: np.ndarray
    glitches: list[tuple[int, str]]
    notes: list[str] = field(default_factory=list)

    @property
    def first(self) -> Event:
        """The first collision (not glitch) event, or the 'none' event."""
        for event in self.events:
            if event.status != "glitch":
                return event
        return no_event(self.thresholds)

    @property
    def collisions(self) -> list[Event]:
        """The events that are not sensor glitches."""
        return [e for e in self.events if e.status != "glitch"]


GLITCH_FLOORS = {"q": 1e-3, "qd": 0.05, "qdd": 5.0, "tau_m": 0.5, "base_wrench": 0.5, "tau_j": 0.5, "ft_wrench": 0.5}
"""Smallest spike that counts as a glitch, per quantity (rad, rad/s, rad/s^2, N m, N or N m): below these a
one-sample deviation changes no residual that matters (a real controller's velocity flickers by one
count on a resting arm: that is not a glitch)."""


def repair_glitches(log: Log) -> tuple[Log, list[tuple[int, str]]]:
    """Find one-sample spikes in q, q_dot, q_ddot, tau_m and the base wrench (larger than
    :data:`GLITCH_FLOORS`); replace each by the mean of its neighbours.  Returns the repaired log (a copy
    when anything was repaired) and (sample, channel)."""
    found: list[tuple[int, str]] = []
    repaired: dict[str, np.ndarray] = {}
    for name in ("q", "qd", "qdd", "tau_m", "base_wrench", "tau_j", "ft_wrench"):
        arr = getattr(log, name)
        if arr is None:
            continue
        for j in range(arr.shape[1]):
            hits = find_glitches(arr[:, j], floor=GLITCH_FLOORS[name])
            if hits.size == 0:
                continue
            fixed = repaired.setdefault(name, np.array(arr, dtype=float))
            for k in hits:
                fixed[k, j] = 0.5 * (fixed[k - 1, j] + fixed[k + 1, j])
                found.append((int(k), f"{name}[{j}]" if name in ("base_wrench", "ft_wrench") else f"{name}{j + 1}"))
    if not found:
        return log, []
    arrays = {k: getattr(log, k) for k in ("t", "q", "qd", "tau_m", "qdd", "base_wrench", "tau_j", "ft_wrench")}
    arrays.update(repaired)
    return Log(**arrays, ft_link=log.ft_link, meta=dict(log.meta)), sorted(found)  # type: ignore[arg-type]


def identify_log(
    log: Log,
    estimator: Estimator,
    model: RobotModel,
    *,
    calibrate_s: float = DEFAULT_CALIBRATION_S,
    thresholds: np.ndarray | None = None,
    config: StageConfig | None = None,
    prior: Prior | None = None,
    residual_std: np.ndarray | None = None,
    spatial_prior: SpatialPrior | None = None,
) -> Identification:
    """Run ``estimator`` over ``log`` and the shared stage over its residual.

    The log must be uniformly sampled (resample a jittered one with :meth:`Log.resampled` first).
    One-sample spikes in the measurements are reported as glitches and repaired before estimation,
    so they neither count as collisions nor hide a later one.

    Parameters
    ----------
    log : Log
        Measurements (truth, if any, is not looked at).
    estimator : Estimator
        Any estimator; it is reset with ``model`` and the log's sample period.
    model : RobotModel
        The dynamics model the estimator and the stage know.
    calibrate_s : float
        Length of the log's initial segment, assumed collision-free, that calibrates the thresholds (s);
        ignored when ``thresholds`` are given.
    thresholds : numpy.ndarray, ThresholdBand or None
        Explicit per-channel thresholds (m,), per-sample ones (N, m), or a state-dependent band
        (:class:`impactid.tuning.ThresholdBand`, evaluated along the log).
    config, prior
        See :func:`impactid.identification.stage.analyze`.
    residual_std : numpy.ndarray of shape (m,) or (N, m), or None
        The residual's free-motion error level per channel (per sample for a state-dependent one), for the
        events' uncertainty; by default the rms of the residual over the threshold window, or with a band
        of thresholds the band's error level along the motion (none with explicit thresholds).
    spatial_prior : SpatialPrior or None
        n-DoF robots: what is known of the contact (a force direction or cone, its link, a region of it).
    """
    config = config or StageConfig()
    measured, glitches = repair_glitches(log.without_truth())
    residual = estimator.reset(model, log.dt).run(measured.readonly())
    if residual.shape != (log.n_samples, estimator.n_outputs):
        raise ValueError(f"estimator {estimator.id!r} returned a residual of shape {residual.shape}, "
                         f"expected {(log.n_samples, estimator.n_outputs)}")
    if not np.all(np.isfinite(residual)):
        raise ValueError(f"estimator {estimator.id!r} returned non-finite values")
    baseline = estimator.detection_baseline(residual)  # adaptive thresholds' centre, if the estimator has one
    detected = residual if baseline is None else residual - baseline
    if config.localization != estimator.localization and config.localization == StageConfig().localization:
        # the estimator's own pipeline (Zurlo: the CPF), unless the caller chose one
        config = dataclasses.replace(config, localization=estimator.localization)
    if thresholds is None:
        if not (isinstance(calibrate_s, (int, float)) and math.isfinite(calibrate_s) and calibrate_s > 0):
            raise ValueError(f"the threshold window must be a positive number of seconds, got {calibrate_s!r}")
        n_cal = int(round(min(calibrate_s / log.dt, log.n_samples)))
        if not 2 <= n_cal < log.n_samples:
            raise ValueError(
                f"the threshold window of {calibrate_s:g} s must cover at least 2 samples and less than the log "
                f"({log.n_samples * log.dt:g} s)"
            )
        thresholds = calibrate_thresholds(detected[:n_cal], config.detector)
        if residual_std is None:
            residual_std = np.sqrt(np.mean(detected[:n_cal] ** 2, axis=0))
    else:
        if hasattr(thresholds, "along"):  # a state-dependent band (impactid.tuning.ThresholdBand)
            if residual_std is None:
                residual_std = thresholds.error_level(measured)
            thresholds = thresholds.along(measured)
        thresholds = np.asarray(thresholds, dtype=float)
        shape_ok = thresholds.shape in ((residual.shape[1],), residual.shape)
        if not shape_ok or not np.all(np.isfinite(thresholds)) or not np.all(thresholds > 0):
            shown = thresholds.tolist() if thresholds.ndim == 1 else f"an array of shape {thresholds.shape}"
            raise ValueError(f"thresholds must be {residual.shape[1]} positive numbers, got {shown}")
    offline = estimator.identification_residual(measured.readonly())
    events = analyze(
        residual, measured.q, model, log.t, thresholds, kind=estimator.output, config=config, prior=prior,
        delay_s=estimator.residual_delay(), identify_with=offline, residual_std=residual_std, baseline=baseline,
        sensor_link=measured.ft_link, spatial_prior=spatial_prior,
    )
    events += [glitch_event(float(log.t[k]), channel, thresholds if thresholds.ndim == 1 else thresholds[k])
               for k, channel in glitches]
    events.sort(key=lambda e: (e.t_detect if e.t_detect is not None else math.inf))
    return Identification(events=events, residual=residual, thresholds=thresholds, glitches=glitches)


__all__ = [
    "DEFAULT_CALIBRATION_S", "DetectorConfig", "Event", "Identification", "Prior", "STATUSES", "SpatialPrior",
    "StageConfig", "analyze",
    "calibrate_thresholds", "detect", "identify_log", "repair_glitches",
]
