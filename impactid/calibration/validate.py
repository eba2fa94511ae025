"""Held-out validation of a calibrated model: the free-motion floor per joint, nominal against calibrated, on
data the fit did not see.

Two figures per joint and model, on every held-out stretch: a whole log (its first :data:`SKIP_S` left out,
where the observer starts), or the last part of a fitted log (the observer runs over the whole log, as it
would on the robot, and is scored from the first held-out sample on):

* ``floor_p95_nm``: the p95 of |r| of the momentum observer (K = :data:`GAIN` /s) -- what a detector's threshold
  must clear in free motion (sensor noise included);
* ``model_error_rms_nm``: the rms of the model's torque error averaged over 0.2 s windows
  (:func:`impactid.calibration.free_motion_floor`) -- white sensor noise averages out, model error does not.

The model is used as written: a per-log sensor bias the fit found is not applied (a model file does not
carry it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from impactid.io.log import Log
from impactid.model.base import RobotModel

SKIP_S = 0.5
"""Seconds left out at the start of each held-out log (the observer's start-up)."""
GAIN = 100.0
"""Momentum-observer gain of the floor, 1/s (impactid's default)."""


@dataclass(frozen=True)
class Validation:
    """Held-out floors of the nominal and the calibrated model.

    Attributes
    ----------
    sources : tuple of str
        What was held out (a file, or the last part of a fitted log).
    seconds : float
        Held-out time used, s.
    floor_p95_nm : dict
        ``{"nominal": (n,), "calibrated": (n,)}``: p95 of the momentum observer's |r|, N m.
    model_error_rms_nm : dict
        The same keys: rms of the 0.2 s window-mean torque error, N m.
    """

    sources: tuple[str, ...]
    seconds: float
    floor_p95_nm: dict[str, np.ndarray]
    model_error_rms_nm: dict[str, np.ndarray]

    @property
    def ratio(self) -> np.ndarray:
        """Calibrated over nominal floor (p95) per joint."""
        return self.floor_p95_nm["calibrated"] / np.maximum(self.floor_p95_nm["nominal"], 1e-300)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the ``validation`` block of a model file)."""
        return {"held_out": list(self.sources), "seconds": round(self.seconds, 3),
                "estimator": f"momentum observer, K = {GAIN:g} /s, p95 of |r| (each log's first {SKIP_S:g} s left out)",
                "floor_p95_nm": {k: [float(x) for x in v] for k, v in self.floor_p95_nm.items()},
                "model_error_rms_nm": {k: [float(x) for x in v] for k, v in self.model_error_rms_nm.items()},
                "ratio_p95": [float(x) for x in self.ratio]}


def validate(nominal: RobotModel, calibrated: RobotModel, logs: Sequence[Log], sources: Sequence[str],
             starts: Sequence[int] | None = None) -> Validation:
    """Floors of ``nominal`` and ``calibrated`` on held-out data (uniform clocks), pooled.

    Parameters
    ----------
    logs : sequence of Log
        Held-out logs, or fitted logs whose end is held out.
    sources : sequence of str
        What each is, for the report.
    starts : sequence of int or None
        Per log, the first held-out sample (0: the whole log, its first :data:`SKIP_S` left out).
    """
    from impactid.calibration.fit import free_motion_floor
    from impactid.estimators import make

    if not logs:
        raise ValueError("no held-out data to validate on")
    starts = [0] * len(logs) if starts is None else list(starts)
    residuals: dict[str, list[np.ndarray]] = {"nominal": [], "calibrated": []}
    squares: dict[str, Any] = {"nominal": 0.0, "calibrated": 0.0}
    seconds, count = 0.0, 0
    for log, start in zip(logs, starts):
        first = start if start > 0 else int(round(SKIP_S / log.dt))
        if log.n_samples <= first + 10:
            raise ValueError(f"a held-out stretch of {(log.n_samples - start) * log.dt:.3g} s is too short (at least "
                             f"{SKIP_S:g} s of observer start-up plus 10 samples for a whole log, 10 samples otherwise)")
        free = np.ones(log.n_samples, dtype=bool) if not log.has_truth else log.contact_link == 0
        free[:first] = False
        seconds += float(free.sum()) * log.dt
        held = log.slice(start, log.n_samples)
        for name, model in (("nominal", nominal), ("calibrated", calibrated)):
            r = make("momentum", gain=GAIN).reset(model, log.dt).run(log.readonly())
            residuals[name].append(r[free, :log.n_joints])
            squares[name] = squares[name] + free_motion_floor(model, held) ** 2 * held.n_samples
        count += held.n_samples
    floor = {k: np.percentile(np.abs(np.concatenate(v)), 95, axis=0) for k, v in residuals.items()}
    rms = {k: np.sqrt(v / count) for k, v in squares.items()}
    return Validation(tuple(sources), seconds, floor, rms)


__all__ = ["GAIN", "SKIP_S", "Validation", "validate"]
