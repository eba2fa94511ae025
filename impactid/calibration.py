"""Self-calibration: the dynamic parameters identified from collision-free motion, on any robot.

The dynamics are linear in the rigid-body parameters (the planar arm's nine lumped parameters, or
Pinocchio's ten standard parameters per link) and in joint friction (viscous and Coulomb,
sign-smoothed by a tanh), so they follow from least squares on collision-free data.  Noisy sensors and
no measured acceleration call for a formulation without double differentiation: the momentum
increments of one semi-implicit step,

    dt Y(q[k-1], q_dot[k-1], (q_dot[k] - q_dot[k-1]) / dt) phi = dt tau_m[k-1],

summed over short windows (only first differences of the velocity appear, and the sum telescopes, so
the velocity noise does not grow with the window).  On an ideal log of the semi-implicit plant the
increments are exact, and so is the fit.

**Base parameters.**  Joint torques do not determine every standard parameter (a link's mass never
shows alone).  The regressor at random states is reduced by a QR factorization with column pivoting
(Gautier's numerical method): the first r pivoted columns are independent, the others combine them,
Y_D = Y_I K, so the r base parameters beta = phi_I + K phi_D are what the data can give.  The
calibrated model carries beta in the independent columns and zero in the dependent ones: the same
torques, inertia matrix and gravity for every state, though not a physical set of link inertias.  The
planar arm's nine lumped parameters are already base parameters (rank 9).

Joint torques cannot separate masses from lengths, but the planar arm's lumped parameters contain the
link lengths that Eq. (9) needs (b12 / g2 = b13 / g3 = l1, b23 / g3 = l2); the calibrated planar model
takes l1 and l2 from the fit.  The planar arm's total mass, which the base-wrench pipeline needs, is
identified too when every log carries a base force sensor.

Whatever the data cannot determine (a condition number above :data:`MAX_CONDITION`, or a standard
error above its bound) is refused, naming the parameters.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg

from impactid.log import Log
from impactid.model.base import JointFriction, RobotModel

DEFAULT_WINDOW_S = 0.05
"""Summing window of the fit, s."""
FLOOR_WINDOW_S = 0.2
"""Window of :func:`free_motion_floor`, s: long enough that white sensor noise averages out (its share is
~0.02 N m here on the realistic preset), leaving the model's systematic error."""
MAX_CONDITION = 1e4
"""Largest condition number (columns scaled to unit norm) accepted for the stacked regressor."""
MAX_RELATIVE_ERROR = 0.02
"""Largest standard error of a base parameter, relative to its nominal value, before it counts as poorly
excited (plus an absolute floor by the parameter's kind, see :data:`ERROR_FLOORS`)."""
MAX_FRICTION_ERROR = 0.05
"""Largest standard error of a friction coefficient before it counts as poorly excited, N m (s/rad)."""
ERROR_FLOORS = {"m": 0.01, "mc": 0.002, "I": 0.001}
"""Absolute floors of the standard-error bound of a URDF robot's base parameters by the kind of their
leading standard parameter: mass (kg), first moment (kg m), inertia (kg m^2)."""
RANK_TOLERANCE = 1e-8
"""Relative tolerance of the rank decision in the base-parameter QR."""
CHUNK_WINDOWS = 512
"""Windows per chunk of the regressor (memory stays bounded on long logs)."""


class CalibrationError(ValueError):
    """The data cannot determine the parameters (one-line message saying which and why)."""


@dataclass(frozen=True)
class BaseParameters:
    """The structural reduction of a model's rigid-body parameters to base parameters.

    Attributes
    ----------
    independent : numpy.ndarray of int, shape (r,)
        Columns of the regressor kept (the leading standard parameter of each base parameter).
    dependent : numpy.ndarray of int, shape (p - r,)
        Columns expressed through the kept ones.
    combination : numpy.ndarray, shape (r, p - r)
        K with Y_D = Y_I K, so that beta = phi_I + K phi_D.
    names : tuple of str
        One name per base parameter: its leading parameter, with ``+...`` when it absorbs others.
    """

    independent: np.ndarray
    dependent: np.ndarray
    combination: np.ndarray
    names: tuple[str, ...]

    def reduce(self, phi: np.ndarray) -> np.ndarray:
        """beta from a full parameter vector phi (p,)."""
        return phi[self.independent] + self.combination @ phi[self.dependent]

    def expand(self, beta: np.ndarray, size: int) -> np.ndarray:
        """A full parameter vector with beta in the independent columns and zeros elsewhere."""
        out = np.zeros(size)
        out[self.independent] = beta
        return out


def base_parameters(model: RobotModel, samples: int = 60, seed: int = 0) -> BaseParameters:
    """Base parameters of ``model`` from its regressor at seeded random states (QR with column pivoting)."""
    rng = np.random.default_rng(seed)
    n = model.n_joints
    q = rng.uniform(-np.pi, np.pi, (samples, n))
    qd = rng.uniform(-2.0, 2.0, (samples, n))
    qdd = rng.uniform(-5.0, 5.0, (samples, n))
    y = model.regressor(q, qd, qdd).reshape(samples * n, -1)
    norms = np.linalg.norm(y, axis=0)
    active = norms > RANK_TOLERANCE * max(norms.max(), 1e-300)
    scaled = np.where(active, y / np.where(active, norms, 1.0), 0.0)
    _, r_mat, perm = scipy.linalg.qr(scaled, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r_mat))
    rank = int(np.sum(diag > RANK_TOLERANCE * diag[0]))
    independent = np.sort(perm[:rank])
    dependent = np.array(sorted(set(range(y.shape[1])) - set(independent.tolist())), dtype=np.int64)
    if dependent.size:
        combination = np.linalg.lstsq(y[:, independent], y[:, dependent], rcond=None)[0]
        combination[np.abs(combination) < 1e-10] = 0.0
    else:
        combination = np.zeros((rank, 0))
    names = model.parameter_names
    labels = tuple(names[i] + ("+..." if combination[j].any() else "") for j, i in enumerate(independent))
    return BaseParameters(independent=independent, dependent=dependent, combination=combination, names=labels)


@dataclass(frozen=True)
class CalibrationResult:
    """An identified model and how well the data determined it.

    Attributes
    ----------
    model : RobotModel
        The calibrated model (``source="calibrated"``).
    names : tuple of str
        Parameter names (base parameters, then friction), in the order of ``values`` and ``std_errors``.
    values, std_errors : numpy.ndarray, shape (p,)
        Estimates and their standard errors (from the fit residual).
    fit_rms_nm : float
        RMS of the fit residual, as a mean torque over each window, N m.
    condition_number : float
        Of the stacked regressor with columns scaled to unit norm.
    n_windows, n_samples : int
        Windows (each gives one equation per joint) and samples used.
    total_mass_kg : float or None
        The identified total mass, when the logs had a base sensor (planar arm; else the nominal one is kept).
    nominal_values : numpy.ndarray, shape (p,)
        The same parameters of the nominal model (friction: zero).
    """

    model: RobotModel
    names: tuple[str, ...]
    values: np.ndarray
    std_errors: np.ndarray
    fit_rms_nm: float
    condition_number: float
    n_windows: int
    n_samples: int
    total_mass_kg: float | None = None
    nominal_values: np.ndarray | None = None

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly report (the ``calibration`` block of model.json)."""
        return {
            "parameters": dict(zip(self.names, map(float, self.values))),
            "std_errors": dict(zip(self.names, map(float, self.std_errors))),
            "fit_rms_nm": self.fit_rms_nm,
            "condition_number": self.condition_number,
            "n_windows": self.n_windows,
            "n_samples": self.n_samples,
            "total_mass_kg": self.total_mass_kg,
        }


def _friction_columns(qd: np.ndarray, smoothing: float) -> np.ndarray:
    """Friction regressor (..., n, 2 n): viscous then Coulomb, one column per joint."""
    n = qd.shape[-1]
    eye = np.eye(n)
    visc = qd[..., :, None] * eye
    coul = np.tanh(qd / smoothing)[..., :, None] * eye
    return np.concatenate([visc, coul], axis=-1)


def _usable(log: Log) -> np.ndarray:
    """Increments k = 1..N-1 whose both samples are contact-free (all, for a log without truth)."""
    if log.has_truth:
        free = log.contact_link == 0
        return free[:-1] & free[1:]
    return np.ones(log.n_samples - 1, dtype=bool)


def _windows(log: Log, model: RobotModel, base: BaseParameters | None, window: int, friction: bool,
             smoothing: float) -> tuple[np.ndarray, np.ndarray]:
    """Stacked window sums (rows (W, n, p), targets (W, n)) of one log's collision-free stretches."""
    n = log.n_joints
    usable = _usable(log)
    n_win = usable.size // window
    width = (len(base.independent) if base is not None else len(model.parameter_names)) + (2 * n if friction else 0)
    if n_win == 0:
        return np.zeros((0, n, width)), np.zeros((0, n))
    ok = usable[:n_win * window].reshape(n_win, window).all(axis=1)
    rows_out, target_out = [], []
    dt = log.dt
    for w0 in range(0, n_win, CHUNK_WINDOWS):
        w1 = min(w0 + CHUNK_WINDOWS, n_win)
        keep = ok[w0:w1]
        if not keep.any():
            continue
        a, b = w0 * window, w1 * window  # increments a..b-1 use samples a..b
        q0, qd0 = log.q[a:b], log.qd[a:b]
        qdd = (log.qd[a + 1:b + 1] - qd0) / dt
        y = model.regressor(q0, qd0, qdd)
        if base is not None:
            y = y[..., base.independent] + y[..., base.dependent] @ base.combination.T
        if friction:
            y = np.concatenate([y, _friction_columns(qd0, smoothing)], axis=-1)
        y = dt * y
        target = dt * log.tau_m[a:b]
        count = w1 - w0
        rows_out.append(y.reshape(count, window, n, -1).sum(axis=1)[keep])
        target_out.append(target.reshape(count, window, n).sum(axis=1)[keep])
    if not rows_out:
        return np.zeros((0, n, width)), np.zeros((0, n))
    return np.concatenate(rows_out), np.concatenate(target_out)


def _error_limits(model: RobotModel, base: BaseParameters | None, nominal: np.ndarray, n_friction: int) -> np.ndarray:
    limits = MAX_RELATIVE_ERROR * np.abs(nominal)
    if base is not None and not model.planar:
        names = model.parameter_names
        for j, i in enumerate(base.independent):
            leading = names[i].split("_")[0]
            kind = "m" if leading == "m" else "mc" if leading.startswith("mc") else "I"
            limits[j] += ERROR_FLOORS[kind]
    return np.concatenate([limits, np.full(n_friction, MAX_FRICTION_ERROR)])


def calibrate(
    logs: Sequence[Log],
    nominal: RobotModel,
    window_s: float = DEFAULT_WINDOW_S,
    friction: bool = True,
) -> CalibrationResult:
    """Identify the model's base parameters (and joint friction) from collision-free logs.

    Parameters
    ----------
    logs : sequence of Log
        Collision-free data (for logs with truth, only the contact-free stretches are used).
    nominal : RobotModel
        The model to calibrate: its structure, and what the fit cannot give (the planar arm's l3, the
        total mass, gravity, the friction smoothing).
    window_s : float
        Length of the summing windows, s.
    friction : bool
        Identify viscous and Coulomb joint friction too.

    Raises
    ------
    CalibrationError
        Too little data, or parameters the motion does not excite (named).
    """
    if not logs:
        raise CalibrationError("no logs to calibrate from")
    if not (isinstance(window_s, (int, float)) and np.isfinite(window_s) and window_s > 0):
        raise CalibrationError(f"the window must be a positive number of seconds, got {window_s!r}")
    n = nominal.n_joints
    for log in logs:
        if log.n_joints != n:
            raise CalibrationError(f"a log has {log.n_joints} joints, the model ({nominal.robot}) has {n}")
        if not log.uniform:
            raise CalibrationError("a log's clock jitters; resample it first (Log.resampled())")
    smoothing = nominal.friction.smoothing
    base = None if nominal.planar else base_parameters(nominal)
    rb_names = nominal.parameter_names if base is None else base.names
    friction_names = tuple(f"fv{i + 1}" for i in range(n)) + tuple(f"fc{i + 1}" for i in range(n)) if friction else ()
    names = tuple(rb_names) + friction_names
    parts = []
    n_samples = 0
    for log in logs:
        window = int(round(window_s / log.dt))
        if window < 1:
            raise CalibrationError(f"window {window_s!r} s is shorter than the sample period {log.dt!r} s")
        if window >= log.n_samples:
            raise CalibrationError(f"window {window_s!r} s is as long as a whole log ({log.n_samples * log.dt:g} s)")
        a, b = _windows(log, nominal, base, window, friction, smoothing)
        parts.append((a, b))
        n_samples += a.shape[0] * window
    a = np.concatenate([p[0] for p in parts]).reshape(-1, len(names))
    b = np.concatenate([p[1] for p in parts]).reshape(-1)
    n_windows = a.shape[0] // n
    if a.shape[0] < 3 * len(names):
        raise CalibrationError(
            f"too little collision-free data: {n_windows} windows of {window_s:g} s give {a.shape[0]} equations, "
            f"at least {3 * len(names)} are needed for {len(names)} parameters (record a longer motion, e.g. 10 s of "
            "'impactid simulate --scenario excitation')"
        )
    norms = np.linalg.norm(a, axis=0)
    if np.any(norms == 0):
        dead = [name for name, x in zip(names, norms) if x == 0]
        raise CalibrationError(f"the motion does not excite {', '.join(dead[:6])} at all (the joints must move)")
    scaled = a / norms
    u, s, vt = np.linalg.svd(scaled, full_matrices=False)
    condition = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    x_scaled = vt.T @ ((u.T @ b) / s)
    values = x_scaled / norms
    resid = b - a @ values
    dof = max(a.shape[0] - len(names), 1)
    sigma2 = float(resid @ resid) / dof
    cov_scaled = (vt.T / s**2) @ vt
    std = np.sqrt(np.maximum(np.diag(cov_scaled) * sigma2, 0.0)) / norms
    phi_nominal = nominal.parameters()
    rb_nominal = phi_nominal if base is None else base.reduce(phi_nominal)
    limit = _error_limits(nominal, base, rb_nominal, len(friction_names))
    poor = [name for name, e, lim in zip(names, std, limit) if e > lim]
    if condition > MAX_CONDITION or poor:
        weakest = names[int(np.argmax(np.abs(vt[-1])))]
        which = ", ".join(poor[:6]) + (f" and {len(poor) - 6} more" if len(poor) > 6 else "") if poor else weakest
        raise CalibrationError(
            f"the data cannot determine {which} (condition number {condition:.3g}, limit {MAX_CONDITION:g}); "
            "record a longer or richer collision-free motion (e.g. 'impactid simulate --scenario excitation')"
        )
    n_rb = len(rb_names)
    rb = values[:n_rb]
    phi = rb if base is None else base.expand(rb, len(phi_nominal))
    try:
        model = nominal.with_parameters(phi, source="calibrated")
    except ValueError as exc:
        raise CalibrationError(f"the fit gives non-physical parameters ({exc})") from None
    if model.planar and min(model.parameters()[:3]) <= 0:  # type: ignore[attr-defined]
        raise CalibrationError("the fit gives non-physical parameters (an inertia a_i not positive)")
    fv = tuple(float(x) for x in values[n_rb:n_rb + n]) if friction else (0.0,) * n
    fc = tuple(float(x) for x in values[n_rb + n:n_rb + 2 * n]) if friction else (0.0,) * n
    model = model.with_friction(JointFriction(tuple(max(x, 0.0) for x in fv), tuple(max(x, 0.0) for x in fc), smoothing))
    total_mass = None
    if model.planar and all(log.base_wrench is not None for log in logs):
        total_mass = _total_mass(logs, model)
        model = dataclasses.replace(model, total_mass=total_mass)  # type: ignore[type-var]
    return CalibrationResult(
        model=model, names=names, values=values, std_errors=std,
        fit_rms_nm=float(np.sqrt(np.mean(resid**2))) / window_s, condition_number=condition,
        n_windows=n_windows, n_samples=n_samples, total_mass_kg=total_mass,
        nominal_values=np.concatenate([rb_nominal, np.zeros(len(friction_names))]),
    )


def _total_mass(logs: Sequence[Log], model: RobotModel) -> float:
    """Least-squares m from the vertical linear-momentum balance, with semi-implicit increments:
    J_P[k-1] (q_dot[k] - q_dot[k-1]) + dt (dJ_P/dt q_dot)[k-1] + dt W_F[k-1] = -dt m g (z component)."""
    lhs, span = 0.0, 0.0
    for log in logs:
        force = log.base_force()
        assert force is not None
        q, qd = log.q[:-1], log.qd[:-1]
        inc = np.einsum("nij,nj->ni", model.linear_momentum_jacobian(q), np.diff(log.qd, axis=0))
        inc += log.dt * (model.linear_momentum_bias(q, qd) + force[:-1])
        usable = _usable(log)
        lhs += float(inc[usable, 2].sum())
        span += float(usable.sum()) * log.dt
    return float(-lhs / (span * model.gravity))


def free_motion_floor(model: RobotModel, log: Log, window_s: float = FLOOR_WINDOW_S) -> np.ndarray:
    """RMS per joint of the model's torque error on collision-free motion, averaged over windows, N m.

    The momentum increments of ``log`` under ``model`` (one inverse-dynamics call per sample, with the
    model's friction) minus the motor torque, summed over windows and divided by their length: white
    sensor noise averages out, model error and unmodelled friction do not.
    """
    window = int(round(window_s / log.dt))
    usable = _usable(log)
    n_win = usable.size // window
    if n_win == 0:
        return np.zeros(log.n_joints)
    cut = n_win * window
    dt = log.dt
    qdd = (log.qd[1:cut + 1] - log.qd[:cut]) / dt
    inc = dt * (model.inverse_dynamics(log.q[:cut], log.qd[:cut], qdd) - log.tau_m[:cut])
    ok = usable[:cut].reshape(n_win, window).all(axis=1)
    resid = inc.reshape(n_win, window, -1).sum(axis=1)[ok] / window_s
    if resid.shape[0] == 0:
        return np.zeros(log.n_joints)
    return np.sqrt(np.mean(resid**2, axis=0))
