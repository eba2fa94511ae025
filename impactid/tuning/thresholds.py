"""Detection thresholds from collision-free data: the false alarms a threshold buys, and the threshold a
target false-alarm rate needs.

A false alarm is a confirmed event of the shared detector (|r_j| above its threshold for
``min_duration``) on collision-free motion.  Whether channel j raises one depends only on its own
threshold, so each channel gets an equal share of the target rate and is tuned alone.

**Counting, where the data is long enough.**  With T hours of collision-free motion, the smallest
threshold that leaves at most floor(target x T / m) alarms on channel j is read off the sorted peaks of
its excursions -- when that allows at least :data:`MIN_PEAKS` alarms (fewer are too noisy a count).

**Extrapolating, where it is not** (the usual case: a target of 1 per hour would need many hours of
motion).  The peaks of the excursions above a high level u0 (see :data:`BASE_QUANTILES`) are modelled
as exponential, the peaks-over-threshold method with a generalized Pareto shape of zero: with n peaks in
T hours and mean excess beta, the rate above u is (n / T) exp(-(u - u0) / beta), and the threshold for a
rate R is u0 + beta ln(n / (T R)).  A fitted shape would be closer for a Gaussian-like residual but is
anti-conservative (a negative shape bounds the tail; measured: 30 alarms per hour where 1 was asked),
while the exponential errs towards fewer alarms than asked (measured on coloured noise, 3 min to tune,
2 h to check: 0 per hour where 1 and 10 were asked, 86 where 100 were).  Fewer than :data:`MIN_PEAKS` excursions cannot support a fit; then the
detector's own rule (margin x the largest residual) stands, and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from impactid.identification.detect import DetectorConfig

MIN_PEAKS = 10
"""Fewest excursion peaks the tail fit needs."""
BASE_QUANTILES = (0.995, 0.99, 0.95)
"""Quantiles of the sustained residual above which excursions are fitted, highest first: the highest one
that leaves :data:`MIN_PEAKS` excursions is used (the exponential tail is closest to the truth high up;
lower, it overstates a Gaussian-like residual's tail and errs towards fewer alarms than asked)."""


@dataclass(frozen=True)
class ThresholdChoice:
    """The threshold of one channel for a target rate, and how it was found.

    Attributes
    ----------
    value : float
        The threshold, in the residual's unit.
    method : str
        ``"counted"``, ``"extrapolated"`` or ``"margin rule"``.
    n_peaks : int
        Excursions used.
    hours : float
        Collision-free time the choice rests on, h.
    """

    value: float
    method: str
    n_peaks: int
    hours: float

    def to_dict(self) -> dict[str, float | int | str]:
        return {"value": self.value, "method": self.method, "n_peaks": self.n_peaks, "hours": self.hours}


def sustained(residual: np.ndarray, dt: float, config: DetectorConfig) -> np.ndarray:
    """|r| held for the detector's confirmation time: the running minimum of |r| over ``min_duration``
    (a threshold below it is exceeded long enough to confirm).  Shape like ``residual`` (N, m)."""
    mag = np.abs(np.asarray(residual, dtype=float))
    need = max(1, int(round(config.min_duration / dt)))
    if need == 1 or mag.shape[0] < need:
        return mag
    from numpy.lib.stride_tricks import sliding_window_view

    win = sliding_window_view(mag, need, axis=0).min(axis=-1)
    return np.vstack([np.zeros((need - 1, mag.shape[1])), win])


def excursion_peaks(x: np.ndarray, level: float, gap: int) -> np.ndarray:
    """Peaks of the runs of ``x`` (N,) above ``level``; runs closer than ``gap`` samples are one excursion
    (the detector's release time)."""
    above = x > level
    if not above.any():
        return np.zeros(0)
    idx = np.flatnonzero(above)
    breaks = np.flatnonzero(np.diff(idx) > gap)
    starts = np.concatenate([[0], breaks + 1])
    stops = np.concatenate([breaks + 1, [idx.size]])
    return np.array([x[idx[a:b]].max() for a, b in zip(starts, stops)])


def _counted(runs: Sequence[np.ndarray], j: int, allowed: int, gap: int, peak: float) -> float:
    """The smallest threshold whose excursions of channel j number at most ``allowed`` (bisection)."""
    low, high = 0.0, peak
    for _ in range(60):
        mid = 0.5 * (low + high)
        if sum(excursion_peaks(r[:, j], mid, gap).size for r in runs) <= allowed:
            high = mid
        else:
            low = mid
        if high - low <= 1e-9 * max(peak, 1e-12):
            break
    return high


def threshold_for_rate(
    free: Sequence[np.ndarray], dt: float, rate_per_hour: float, config: DetectorConfig | None = None
) -> list[ThresholdChoice]:
    """Per-channel thresholds that give at most ``rate_per_hour`` false alarms per hour in total.

    Parameters
    ----------
    free : sequence of numpy.ndarray, each (N_i, m)
        Residuals of collision-free runs.
    dt : float
        Sample period, s.
    rate_per_hour : float
        Target false alarms per hour of motion, all channels together.
    config : DetectorConfig or None
        The detector (confirmation and release times, margin rule, floor).

    Returns
    -------
    list of ThresholdChoice, one per channel
    """
    config = config or DetectorConfig()
    if not (math.isfinite(rate_per_hour) and rate_per_hour > 0):
        raise ValueError(f"the target false-alarm rate must be a positive number per hour, got {rate_per_hour!r}")
    runs = [sustained(r, dt, config) for r in free]
    if not runs or any(r.ndim != 2 or r.shape[0] == 0 for r in runs):
        raise ValueError("threshold tuning needs collision-free residuals")
    m = runs[0].shape[1]
    hours = sum(r.shape[0] for r in runs) * dt / 3600.0
    share = rate_per_hour / m
    gap = max(1, int(round(config.release_duration / dt)))
    out = []
    for j in range(m):
        peak = max(float(r[:, j].max()) for r in runs)
        allowed = int(math.floor(share * hours))
        if allowed >= MIN_PEAKS:
            value = _counted(runs, j, allowed, gap, peak)
            out.append(ThresholdChoice(max(value, config.floor), "counted", allowed, hours))
            continue
        column = np.concatenate([r[:, j] for r in runs])
        for quantile in BASE_QUANTILES:
            u0 = float(np.quantile(column, quantile))
            peaks = np.concatenate([excursion_peaks(r[:, j], u0, gap) for r in runs])
            if peaks.size >= MIN_PEAKS:
                break
        if peaks.size < MIN_PEAKS or u0 <= 0:
            out.append(ThresholdChoice(max(config.floor, config.margin * peak), "margin rule", int(peaks.size), hours))
            continue
        beta = float(np.mean(peaks - u0))
        value = u0 + beta * math.log(peaks.size / (hours * share))
        if allowed < 1:  # the target allows no alarm in the data seen: never below its largest excursion
            value = max(value, peak)
        out.append(ThresholdChoice(max(value, config.floor), "extrapolated", int(peaks.size), hours))
    return out


@dataclass(frozen=True)
class ThresholdBand:
    """A state-dependent threshold: thr_j(t) = max(floor, level_j (base_j + speed_j v(t) + accel_j a(t))),
    with v = |q_dot| and a = |q_ddot| (Euclidean norms over the joints; q_ddot differentiated from q_dot and
    low-passed at :data:`ACCEL_CUTOFF_HZ`).

    Model error grows with speed and acceleration (friction, inertial errors, velocity noise), and a real
    arm's is largest at velocity reversals, where the speed is small and the acceleration large.  A
    threshold tight at rest and wider in motion can meet the same false-alarm rate and catch smaller
    contacts while the arm is slow or still.  ``base + speed v + accel a`` is the upper envelope of the
    sustained |r_j| on collision-free motion (a linear quantile regression at :data:`BAND_QUANTILE` with
    non-negative coefficients); ``level`` is the factor on it that meets the target rate
    (:func:`threshold_for_rate` on the normalized residual |r_j| / envelope).

    Attributes
    ----------
    base, speed, accel, level : numpy.ndarray, shape (m,)
        N m, N m per rad/s, N m per rad/s^2, and a factor.
    floor : float
        Smallest threshold, N m.
    methods : tuple of str
        How each level was found (see :class:`ThresholdChoice`).
    """

    base: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    level: np.ndarray
    floor: float = 1.0
    methods: tuple[str, ...] = ()

    def at(self, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Thresholds (N, m) at joint speeds ``v`` (N,) rad/s and accelerations ``a`` (N,) rad/s^2."""
        env = np.asarray(self.base) + np.asarray(self.speed) * np.asarray(v)[:, None] + np.asarray(self.accel) * np.asarray(a)[:, None]
        return np.maximum(self.floor, np.asarray(self.level) * env)

    def along(self, log: Any) -> np.ndarray:
        """Thresholds (N, m) along a log's motion."""
        return self.at(*motion_features(log.qd, log.dt))

    def error_level(self, log: Any) -> np.ndarray:
        """The residual's free-motion error level along a log's motion, (N, m): the envelope over the
        two-sided normal quantile of :data:`BAND_QUANTILE` (2.58), the standard deviation a zero-mean
        normal error with that envelope has; it grows with speed and acceleration as the envelope does (the
        shared stage propagates it into each identified force)."""
        from scipy.stats import norm

        v, a = motion_features(log.qd, log.dt)
        env = np.asarray(self.base) + np.asarray(self.speed) * v[:, None] + np.asarray(self.accel) * a[:, None]
        return env / float(norm.ppf(0.5 + 0.5 * BAND_QUANTILE))

    def at_rest(self) -> np.ndarray:
        """Thresholds (m,) of an arm at rest."""
        return self.at(np.zeros(1), np.zeros(1))[0]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "band", **{k: np.asarray(getattr(self, k)).tolist() for k in ("base", "speed", "accel", "level")},
                "floor": self.floor, "methods": list(self.methods)}

    @classmethod
    def from_dict(cls, data: dict[str, Any], m: int, source: str) -> "ThresholdBand":
        arrays = {}
        for key in ("base", "speed", "accel", "level"):
            value = data.get(key)
            arr = np.asarray(value, dtype=float) if isinstance(value, list) and all(_number(x) for x in value) else None
            if arr is None or arr.shape != (m,) or np.any(arr < 0):
                raise ValueError(f"{source}: band {key!r} must be {m} non-negative numbers")
            arrays[key] = arr
        floor = data.get("floor", 1.0)
        if not _number(floor) or not (0 < floor < 1e6):
            raise ValueError(f"{source}: band 'floor' must be a positive number")
        return cls(arrays["base"], arrays["speed"], arrays["accel"], arrays["level"], float(floor))


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


ACCEL_CUTOFF_HZ = 10.0
"""Low-pass cut-off of the differentiated joint acceleration a band uses, Hz."""
BAND_QUANTILE = 0.99
"""Quantile of the sustained |r| the band's envelope follows."""
BAND_FIT_SAMPLES = 4000
"""Largest number of (evenly strided) samples of the envelope's quantile regression."""


def motion_features(qd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint speed |q_dot| (N,) and low-passed acceleration |q_ddot| (N,) of a velocity record (N, n)."""
    from impactid.util.signals import first_order

    qd = np.asarray(qd, dtype=float)
    qdd = np.gradient(qd, dt, axis=0) if qd.shape[0] > 1 else np.zeros_like(qd)
    pole = math.exp(-2 * math.pi * ACCEL_CUTOFF_HZ * dt)
    smooth = first_order(qdd, pole, 1.0 - pole)
    return np.linalg.norm(qd, axis=1), np.linalg.norm(smooth, axis=1)


def _quantile_fit(x: np.ndarray, y: np.ndarray, tau: float) -> np.ndarray:
    """Non-negative coefficients (p,) of the tau-quantile regression of y (N,) on x (N, p) (HiGHS LP)."""
    from scipy.optimize import linprog
    from scipy.sparse import csr_matrix, eye, hstack

    n, p = x.shape
    scale = np.maximum(np.abs(x).max(axis=0), 1e-12)
    xs = x / scale
    # min tau 1'u + (1 - tau) 1'w  s.t.  xs b + u - w = y, b, u, w >= 0
    c = np.concatenate([np.zeros(p), np.full(n, tau), np.full(n, 1.0 - tau)])
    a_eq = hstack([csr_matrix(xs), eye(n), -eye(n)]).tocsr()
    res = linprog(c, A_eq=a_eq, b_eq=y, bounds=(0, None), method="highs")
    if not res.success:  # a constant envelope then
        return np.concatenate([[float(np.quantile(y, tau))], np.zeros(p - 1)])
    return res.x[:p] / scale


def fit_band(free: Sequence[np.ndarray], qd: Sequence[np.ndarray], dt: float, rate_per_hour: float,
             config: DetectorConfig | None = None) -> ThresholdBand:
    """A :class:`ThresholdBand` from collision-free residuals ``free`` (each (N_i, m)) and the joint
    velocities of the same samples ``qd`` (each (N_i, n), rad/s), for ``rate_per_hour`` false alarms per hour."""
    config = config or DetectorConfig()
    feats = [motion_features(x, dt) for x in qd]
    runs = [sustained(r, dt, config) for r in free]
    mag = np.vstack(runs)
    x = np.column_stack([np.ones(mag.shape[0]), np.concatenate([f[0] for f in feats]), np.concatenate([f[1] for f in feats])])
    if x.shape[0] != mag.shape[0]:
        raise ValueError("fit_band: the velocities must cover the residuals' samples")
    stride = max(1, mag.shape[0] // BAND_FIT_SAMPLES)
    m = mag.shape[1]
    coef = np.zeros((m, 3))
    for j in range(m):
        coef[j] = _quantile_fit(x[::stride], mag[::stride, j], BAND_QUANTILE)
        coef[j, 0] = max(coef[j, 0], 0.05 * float(np.quantile(mag[:, j], BAND_QUANTILE)), 1e-9)
    normalized = [np.abs(r) / (coef[:, 0] + coef[:, 1] * f[0][:, None] + coef[:, 2] * f[1][:, None])
                  for r, f in zip(free, feats)]
    unit = DetectorConfig(margin=config.margin, floor=1e-9, min_duration=config.min_duration,
                          release=config.release, release_duration=config.release_duration)
    choices = threshold_for_rate(normalized, dt, rate_per_hour, unit)
    return ThresholdBand(coef[:, 0], coef[:, 1], coef[:, 2], np.array([c.value for c in choices]), config.floor,
                         tuple(c.method for c in choices))


MAX_THRESHOLDS_BYTES = 50_000_000


def read_thresholds_file(path: Any) -> dict[str, Any]:
    from impactid.io.inputfiles import read_json

    doc = read_json(path, "thresholds file", MAX_THRESHOLDS_BYTES)
    if not isinstance(doc, dict) or doc.get("impactid_thresholds") != 1 or not isinstance(doc.get("estimators"), dict):
        raise ValueError(f"{path}: not an impactid thresholds file (write one with impactid tune)")
    return doc


def thresholds_entry(doc: dict[str, Any], label: str, path: Any, robot: str) -> dict[str, Any]:
    if doc.get("robot") != robot:
        raise ValueError(f"{path}: thresholds tuned on {doc.get('robot')!r}, not on {robot!r}")
    entry = doc["estimators"].get(label)
    if not isinstance(entry, dict):
        known = ", ".join(sorted(str(k) for k in doc["estimators"])) or "none"
        raise ValueError(f"{path}: no thresholds for estimator {label!r} (it has: {known})")
    return entry


def constant_thresholds(entry: dict[str, Any], m: int, path: Any, label: str) -> np.ndarray:
    values = entry.get("constant")
    if not (isinstance(values, list) and len(values) == m and all(_number(v) and v > 0 for v in values)):
        raise ValueError(f"{path}: estimator {label!r}: 'constant' must be {m} positive numbers")
    return np.asarray(values, dtype=float)


def load_thresholds(path: Any, estimator: Any, robot: str) -> "np.ndarray | ThresholdBand":
    """The thresholds ``impactid tune`` wrote for ``estimator`` (by its id) on ``robot``: the band or the
    constant ones, whichever the file says to use."""
    from impactid.robots import get_robot

    doc = read_thresholds_file(path)
    entry = thresholds_entry(doc, estimator.id, path, robot)
    m = residual_width(estimator, get_robot(robot).n_joints)
    if entry.get("use") == "band":
        band = entry.get("band")
        if not isinstance(band, dict):
            raise ValueError(f"{path}: estimator {estimator.id!r}: 'band' must be a table")
        return ThresholdBand.from_dict(band, m, str(path))
    return constant_thresholds(entry, m, path, estimator.id)


def residual_width(est: Any, n: int) -> int:
    """Columns of ``est``'s residual on a robot of ``n`` joints."""
    from impactid.estimators.base import output_width

    return output_width(getattr(est, "output", "joint_torque"), n)


def alarm_count(residual: np.ndarray, thresholds: np.ndarray, dt: float, config: DetectorConfig | None = None) -> int:
    """Confirmed detector events in one collision-free residual (N, m) at ``thresholds`` (m,)."""
    from impactid.identification.detect import detect

    return len(detect(residual, thresholds, dt, config or DetectorConfig()))


__all__ = ["ThresholdBand", "ThresholdChoice", "alarm_count", "excursion_peaks", "fit_band", "load_thresholds",
           "motion_features", "sustained", "threshold_for_rate"]
