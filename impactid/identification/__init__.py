"""The shared stage: detection, isolation and identification, for any estimator's residual."""

from __future__ import annotations

import numpy as np

from impactid.estimators.base import Estimator
from impactid.identification.detect import DetectorConfig, calibrate_thresholds, detect
from impactid.identification.stage import STATUSES, Event, Prior, StageConfig, analyze
from impactid.log import Log
from impactid.model.planar3 import Planar3Model

DEFAULT_CALIBRATION_S = 0.25


def identify_log(
    log: Log,
    estimator: Estimator,
    model: Planar3Model,
    *,
    calibrate_s: float = DEFAULT_CALIBRATION_S,
    thresholds: np.ndarray | None = None,
    config: StageConfig | None = None,
    prior: Prior | None = None,
) -> tuple[Event, np.ndarray]:
    """Run ``estimator`` over ``log`` and the shared stage over its residual.

    Parameters
    ----------
    log : Log
        Measurements (truth, if any, is not looked at).
    estimator : Estimator
        Any estimator; it is reset with ``model`` and the log's sample period.
    model : Planar3Model
        The dynamics model the estimator and the stage know.
    calibrate_s : float
        Length of the log's initial segment, assumed collision-free, that calibrates the thresholds (s);
        ignored when ``thresholds`` are given.
    thresholds : numpy.ndarray or None
        Explicit per-channel thresholds.
    config, prior
        See :func:`impactid.identification.stage.analyze`.

    Returns
    -------
    (Event, numpy.ndarray)
        The event and the residual (N, m).
    """
    config = config or StageConfig()
    residual = estimator.reset(model, log.dt).run(log.without_truth())
    if thresholds is None:
        n_cal = int(round(calibrate_s / log.dt))
        if not (0 < calibrate_s and 2 <= n_cal < log.n_samples):
            raise ValueError(
                f"--calibrate {calibrate_s!r} s must cover at least 2 samples and less than the log "
                f"({log.n_samples * log.dt:g} s)"
            )
        thresholds = calibrate_thresholds(residual[:n_cal], config.detector)
    else:
        thresholds = np.asarray(thresholds, dtype=float)
        if thresholds.shape != (residual.shape[1],) or not np.all(thresholds > 0):
            raise ValueError(f"thresholds must be {residual.shape[1]} positive numbers, got {thresholds.tolist()}")
    event = analyze(
        residual, log.q, model.lengths, log.dt, thresholds, kind=estimator.output, config=config, prior=prior,
        delay_s=estimator.residual_delay(),
    )
    return event, residual


__all__ = [
    "DEFAULT_CALIBRATION_S", "DetectorConfig", "Event", "Prior", "STATUSES", "StageConfig", "analyze",
    "calibrate_thresholds", "detect", "identify_log",
]
