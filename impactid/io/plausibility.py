"""Is a log what it claims to be?  Unit, sign and robot checks against the model, with the likely cause named.

A log in degrees, a clock in milliseconds, currents given as torques, a flipped torque sign, the log of
another robot with as many joints: each still parses, and each would give a confident wrong answer (a
200 N push read as 2871 N, a flipped sign as a 3,094 N "collision").  :func:`check_log` refuses them with
one line naming the likely cause and the evidence.  The checks, in order:

* the sample period must lie within 10 us .. 50 ms (outside: milliseconds, microseconds or
  nanoseconds taken for seconds);
* joint angles must stay within the robot's range (the URDF limits, or +-2 pi, with 0.5 rad of slack);
* where the arm moves, q_dot must match the derivative of q within a factor 2 (a factor near 57.3 is
  degrees, near 1000 a clock in milliseconds);
* the physics: over windows of 0.1 s, the measured torque must be what the model predicts, the momentum
  balance sum(M(q) dq_dot + (C q_dot + g) dt) (gravity alone at rest), up to friction (Coulomb and viscous
  terms fitted alongside), a reflected rotor inertia (a term A_j dq_dot_j fitted alongside: a geared arm's
  motors add several kg m^2 to its base joints, which a joint loaded by inertia alone cannot tell from the
  factor, so it is then judged loosely) and short contacts (robust fit).  Per joint the fit gives the factor a_j in
  tau_m = a_j x prediction; a_j must be near 1 on every joint the model loads (a prediction of at least
  2 N m rms).  A negative a_j is a flipped sign; a factor near 1000 N mm, near 0.1 motor currents; a
  pattern across joints that no factor explains is degrees read as radians (or the reverse) or another
  robot, and the hypothesis that fits is named.  When the model predicts too little on every joint (a
  log that never rests where gravity loads a joint, and moves too gently) the check cannot tell, and
  :func:`check_log` says so in a note instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impactid.io.log import Log, LogError
from impactid.model.base import RobotModel

MIN_PERIOD_S = 1e-5
MAX_PERIOD_S = 0.05
ANGLE_SLACK = 0.5
VELOCITY_FACTOR = 2.0
TORQUE_FACTOR = 5.0
FIT_WINDOW_S = 0.1
MAX_FIT_WINDOWS = 150
MIN_FIT_WINDOWS = 10
MIN_LOAD_NM = 2.0
SCALE_BAND = (0.7, 1.43)
"""tau_m / model prediction accepted per loaded joint: approximate torque constants, small payloads and
the nominal model's error stay inside it (the real UR10 logs: 0.78-1.30); another robot of the same joint
count does not (measured: a UR5 log against the UR10 model 0.39-0.47, an iiwa log against the Panda's
0.41-0.65, a Panda log against the iiwa's 0.01-0.05 on joint 2)."""


def _closest_cause(ratio: float, causes: dict[float, str]) -> str | None:
    for factor, text in causes.items():
        if abs(np.log(ratio / factor)) < np.log(1.5):
            return text
    return None


def check_period(log: Log) -> None:
    """Refuse a sample period outside 10 us .. 50 ms, naming the likely unit of the clock."""
    dt = log.dt
    if MIN_PERIOD_S <= dt <= MAX_PERIOD_S:
        return
    if dt > MAX_PERIOD_S:
        if 0.5 <= dt <= 50.0:
            cause = "t looks like milliseconds"
        elif dt > 50.0:
            cause = "t looks like microseconds or nanoseconds"
        else:
            cause = "sampled below 20 Hz, too slow to detect a collision"
    else:
        cause = "t looks like it is not in seconds"
    raise LogError(f"median sample period {dt:.6g} s is implausible: {cause} (impactid needs seconds, 20 Hz-100 kHz)")


def check_log(log: Log, model: RobotModel, limits: tuple[np.ndarray, np.ndarray] | None = None) -> list[str]:
    """Raise LogError naming the likely cause when ``log`` is implausible for ``model`` (see the module
    docstring); return notes on what the data could not tell (empty when every check could be made).

    Parameters
    ----------
    log : Log
    model : RobotModel
    limits : (lower, upper) or None
        Joint limits, rad (default +-pi for the planar arm, the URDF's otherwise).
    """
    if log.n_joints != model.n_joints:
        raise LogError(f"the log has {log.n_joints} joints, the robot {model.robot} has {model.n_joints} "
                       "(wrong --robot, or a column map that misses joints?)")
    check_period(log)
    n = log.n_joints
    if limits is None:
        limits = (np.full(n, -np.pi), np.full(n, np.pi))
    lower = np.minimum(np.asarray(limits[0], dtype=float), -np.pi) - ANGLE_SLACK
    upper = np.maximum(np.asarray(limits[1], dtype=float), np.pi) + ANGLE_SLACK
    q = log.q
    over = (q < lower) | (q > upper)
    if over.any():
        j = int(np.flatnonzero(over.any(axis=0))[0])
        worst = float(np.max(np.abs(q[:, j])))
        cause = "q looks like degrees" if worst <= 400 else "q is not in radians"
        raise LogError(f"joint {j + 1} reaches {worst:.4g}, outside the robot's range [{lower[j]:.3g}, {upper[j]:.3g}] rad: {cause}")
    _check_velocity(log)
    note = check_physics(log, model)
    return [note] if note else []


def _check_velocity(log: Log, max_points: int = 200_000) -> None:
    if log.n_samples < 20:
        return
    # a central difference at up to max_points evenly spread samples (bounded memory on long logs)
    k = np.unique(np.linspace(1, log.n_samples - 2, min(max_points, log.n_samples - 2)).astype(np.int64))
    dq = (log.q[k + 1] - log.q[k - 1]) / (log.t[k + 1] - log.t[k - 1])[:, None]
    qd = log.qd[k]
    moving = np.abs(dq) > 0.05  # rad/s: well above encoder quantization
    for j in range(log.n_joints):
        rows = moving[:, j] & (np.abs(qd[:, j]) > 0.01)
        if rows.sum() < 20:
            continue
        ratio = float(np.median(np.abs(qd[rows, j])) / np.median(np.abs(dq[rows, j])))
        if 1 / VELOCITY_FACTOR <= ratio <= VELOCITY_FACTOR:
            continue
        cause = _closest_cause(ratio, {
            180 / np.pi: "qd looks like degrees per second (q is in radians)",
            np.pi / 180: "q looks like degrees (qd is in radians per second)",
            1e3: "qd looks like it is per millisecond, or t like milliseconds",
            1e-3: "t looks like milliseconds",
        }) or "qd is not the derivative of q (a column mix-up, or another unit)"
        raise LogError(f"joint {j + 1}: qd is {ratio:.3g} x the derivative of q where the arm moves: {cause}")


# ------------------------------------------------------------------------------------------ physics
@dataclass(frozen=True)
class TorqueFit:
    """How the measured torque compares with a model's prediction, per joint (see the module docstring).

    Attributes
    ----------
    scale : numpy.ndarray, shape (n,)
        a_j in tau_m = a_j x prediction (+ friction), robustly fitted.
    std : numpy.ndarray, shape (n,)
        Its standard error.
    level : numpy.ndarray, shape (n,)
        RMS of the prediction over the windows, N m (how much the model loads the joint).
    windows : int
        Windows fitted.
    seconds : float
        Their total length, s.
    at_rest : bool
        Whether (almost) every window is at rest: the prediction is then gravity alone.
    misfit : numpy.ndarray, shape (n,)
        RMS of what the fit leaves (inlier windows) over the RMS of the measured torque.
    """

    scale: np.ndarray
    std: np.ndarray
    level: np.ndarray
    windows: int
    seconds: float
    at_rest: bool
    misfit: np.ndarray

    @property
    def judged(self) -> np.ndarray:
        """Joints the data can judge: the model loads them enough, shape (n,) bool."""
        if self.windows < MIN_FIT_WINDOWS:
            return np.zeros(self.level.shape, dtype=bool)
        return self.level >= max(MIN_LOAD_NM, 0.1 * float(self.level.max(initial=0.0)))

    def fits(self, j: int, sign: float = 1.0) -> bool:
        """Whether joint ``j``'s factor (times ``sign``) is near 1 (inside :data:`SCALE_BAND`, or within
        three standard errors of 1)."""
        a = sign * float(self.scale[j])
        return bool(SCALE_BAND[0] <= a <= SCALE_BAND[1] or abs(a - 1.0) <= 3.0 * float(self.std[j]))

    def good(self) -> bool:
        """Every judged joint fits (and at least one is judged)."""
        judged = np.flatnonzero(self.judged)
        return judged.size > 0 and all(self.fits(int(j)) for j in judged)

    def convincing(self) -> bool:
        """Good, and firmly so: every judged factor inside :data:`SCALE_BAND` with a standard error under 0.1,
        and the model explaining most of the measured torque (what a hypothesis must show to be named)."""
        judged = np.flatnonzero(self.judged)
        inside = (self.scale[judged] >= SCALE_BAND[0]) & (self.scale[judged] <= SCALE_BAND[1])
        return judged.size > 0 and bool(np.all(inside) and np.all(self.std[judged] < 0.1)
                                        and np.all(self.misfit[judged] < 0.6))


def _window_starts(log: Log, width: int) -> np.ndarray:
    """Starts of up to :data:`MAX_FIT_WINDOWS` windows of ``width`` samples spread over the log, each without
    a gap in the clock and, for a log with truth, without a contact."""
    n_win = (log.n_samples - 1) // width
    if n_win <= 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.arange(n_win) * width
    steps = np.diff(log.t)
    bad = steps > 1.6 * log.dt
    if log.has_truth:
        contact = log.contact_link != 0
        bad = bad | contact[:-1] | contact[1:]
    cum = np.concatenate([[0], np.cumsum(bad)])
    starts = starts[cum[starts + width] - cum[starts] == 0]
    if starts.size > MAX_FIT_WINDOWS:
        starts = starts[np.unique(np.linspace(0, starts.size - 1, MAX_FIT_WINDOWS).astype(np.int64))]
    return starts


def fit_torque_scale(log: Log, model: RobotModel, angle_scale: float = 1.0) -> TorqueFit:
    """Fit tau_m = a_j x the model's momentum balance + Coulomb + viscous friction + rotor inertia per joint, over windows
    of :data:`FIT_WINDOW_S` (see the module docstring); ``angle_scale`` multiplies q and q_dot first (to
    test a unit hypothesis)."""
    n = log.n_joints
    # windows of FIT_WINDOW_S, shorter on a short log so that it still gives 2 x MIN_FIT_WINDOWS of them
    width = max(2, min(int(round(FIT_WINDOW_S / log.dt)), (log.n_samples - 1) // (2 * MIN_FIT_WINDOWS)))
    starts = _window_starts(log, width)
    if starts.size == 0:
        return TorqueFit(np.ones(n), np.full(n, np.inf), np.zeros(n), 0, 0.0, False, np.ones(n))
    idx = (starts[:, None] + np.arange(width)[None, :]).ravel()
    q, qd = angle_scale * log.q[idx], angle_scale * log.qd[idx]
    dqd = angle_scale * (log.qd[idx + 1] - log.qd[idx])
    dt = (log.t[idx + 1] - log.t[idx])[:, None]
    with np.errstate(all="ignore"):
        predicted = np.einsum("kij,kj->ki", model.mass_matrix(q), dqd) + dt * model.rigid_bias(q, qd)
    shape = (starts.size, width, n)
    span = dt.reshape(starts.size, width).sum(axis=1)[:, None]
    pred = predicted.reshape(shape).sum(axis=1) / span
    meas = (dt * log.tau_m[idx]).reshape(shape).sum(axis=1) / span
    coulomb = (dt * np.tanh(qd / 0.02)).reshape(shape).sum(axis=1) / span
    viscous = (dt * qd).reshape(shape).sum(axis=1) / span
    rotor = dqd.reshape(shape).sum(axis=1) / span  # a reflected rotor inertia the model may lack: A_j dq_dot_j
    rest = np.all(np.abs(qd) < 0.05, axis=1).reshape(starts.size, width).all(axis=1)
    scale, std, misfit = np.ones(n), np.full(n, np.inf), np.ones(n)
    for j in range(n):
        a = np.column_stack([pred[:, j], coulomb[:, j], viscous[:, j], rotor[:, j]])
        scale[j], std[j], misfit[j] = _robust_slope(a, meas[:, j])
    level = np.sqrt(np.mean(pred**2, axis=0))
    level[~np.isfinite(level)] = 0.0
    return TorqueFit(scale, std, level, int(starts.size), float(span.sum()), bool(rest.mean() > 0.9), misfit)


def _robust_slope(a: np.ndarray, y: np.ndarray, iterations: int = 30) -> tuple[float, float, float]:
    """The first coefficient of a least-absolute-deviations fit y ~ a (iteratively reweighted least squares:
    a contact or a hand pushing for part of the log moves it as little as it moves a median) and its
    standard error from the windows within 4 robust standard deviations of the fit, and the misfit (RMS of
    their residual over the RMS of their y)."""
    keep = np.all(np.isfinite(a), axis=1) & np.isfinite(y)
    a, y = a[keep], y[keep]
    if y.size < a.shape[1] + 2:
        return 1.0, float("inf"), 1.0
    scale = np.sqrt(np.mean(a**2, axis=0))
    scale[scale == 0] = 1.0
    a = a / scale
    weights = np.ones(y.size)
    floor = 1e-9 * (float(np.max(np.abs(y))) + 1.0)
    for _ in range(iterations):
        root = np.sqrt(weights)[:, None]
        coef, *_ = np.linalg.lstsq(a * root, y * root[:, 0], rcond=None)
        resid = y - a @ coef
        weights = 1.0 / np.maximum(np.abs(resid), floor)
    spread = 1.4826 * float(np.median(np.abs(resid))) + floor
    inliers = np.abs(resid) <= 4.0 * spread
    r = resid[inliers]
    var = float(r @ r) / max(1, int(inliers.sum()) - a.shape[1])
    cov = np.linalg.pinv(a[inliers].T @ a[inliers]) * var
    misfit = float(np.sqrt(np.mean(r**2)) / (np.sqrt(np.mean(y[inliers] ** 2)) + floor))
    return float(coef[0] / scale[0]), float(np.sqrt(max(cov[0, 0], 0.0)) / scale[0]), misfit


def _alternatives(log: Log, model: RobotModel) -> str | None:
    """The first hypothesis under which the torques fit: the angles in other units, or another named robot
    with as many joints (its name); None when none fits."""
    for factor, cause in ((np.pi / 180, "the angles look like degrees read as radians"),
                          (180 / np.pi, "the angles look like radians read as degrees (a column map's unit = 'deg' "
                                        "on radian data?)")):
        if fit_torque_scale(log, model, factor).convincing():
            return cause
    from impactid.model import nominal_model
    from impactid.robots import ROBOT_NAMES, RobotError

    for name in ROBOT_NAMES:
        if name == model.robot:
            continue
        try:
            other = nominal_model(name)
        except RobotError:
            continue
        if other.n_joints == log.n_joints and fit_torque_scale(log, other).convincing():
            return f"it looks like a log of {name}, not of {model.robot} (wrong --robot?)"
    return None


def _joint_list(joints: np.ndarray) -> str:
    names = [str(int(j) + 1) for j in joints]
    return ("joint " if len(names) == 1 else "joints ") + ", ".join(names)


def check_physics(log: Log, model: RobotModel) -> str | None:
    """Refuse (LogError) torques whose sign, unit or robot do not fit ``model`` (see the module docstring);
    return a note when the data cannot tell, else None."""
    fit = fit_torque_scale(log, model)
    judged = np.flatnonzero(fit.judged)
    if fit.windows < MIN_FIT_WINDOWS:
        return (f"sign, units and robot not checked physically: the log gives {fit.windows} usable windows "
                f"(collision-free, without a gap), {MIN_FIT_WINDOWS} needed")
    if judged.size == 0:
        most = float(fit.level.max(initial=0.0))
        return (f"sign, units and robot not checked physically: the {model.robot} model predicts at most "
                f"{most:.2g} N m rms on any joint over this log (it never rests where gravity loads a joint, "
                "nor moves hard enough)")
    bad = [int(j) for j in judged if not fit.fits(int(j))]
    if not bad:
        return None
    what = "its gravity torque g(q) (at rest)" if fit.at_rest else "its prediction"
    evidence = (f"tau_m is " + ", ".join(f"{fit.scale[j]:.3g} x" for j in bad) + f" {what} on {_joint_list(np.array(bad))}"
                f" ({fit.windows} windows, {fit.seconds:.3g} s; expected 1)")
    if all(fit.fits(j, sign=-1.0) for j in bad):
        raise LogError(f"the torque's sign looks flipped on {_joint_list(np.array(bad))}: {evidence} against the "
                       f"{model.robot} model (a column map's [torque] sign?)")
    ratio = float(np.median(np.abs(fit.scale[judged])))
    factors = fit.scale[judged]
    uniform = bool(np.all(factors > 0) and factors.max() < 1.3 * factors.min())
    cause = _closest_cause(ratio, {1e3: "tau_m looks like N mm", 1e-3: "tau_m looks like kN m"}) if uniform else None
    if cause is None:
        cause = _alternatives(log, model)  # a hypothesis under which the torques fit convincingly
    if cause is None and ratio < 1 / TORQUE_FACTOR and log.meta.get("torque_from") != "current":
        cause = "tau_m looks like motor currents (give a column map with the torque constants, --columns)"
    if cause is None:
        cause = (f"not the {model.robot} model's torques: another robot with as many joints, a payload or "
                 "torque constants the model lacks, or tau_m is not in N m")
    raise LogError(f"the measured torques do not fit the {model.robot} model: {evidence}: {cause}")
