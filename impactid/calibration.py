"""Self-calibration: the dynamic parameters identified from collision-free motion.

The model is linear in phi = (the nine lumped parameters, optionally six friction coefficients), so
phi follows from least squares on collision-free data.  Noisy sensors and no measured acceleration
call for a formulation without double differentiation: the momentum increments of
:func:`impactid.model.regressor.increment_regressor` summed over short windows (only first
differences of the velocity appear, and the sum telescopes, so the velocity noise does not grow with
the window).  On an ideal log of the semi-implicit plant the increments are exact, and so is the fit.

Joint torques cannot separate masses from lengths, but the lumped parameters contain the link lengths
that Eq. (9) needs: b12 / g2 = b13 / g3 = l1 and b23 / g3 = l2.  The calibrated model takes l1 and l2
from the fit; l3 stays nominal (no joint torque depends on it).  The total mass, which the base-wrench
pipeline needs, is identified too when every log carries a base force sensor: with P = J_P(q) q_dot
from the fitted first moments, the arm's linear-momentum balance P_dot = -W_F + m g gives m.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from impactid.log import Log
from impactid.model.planar3 import THETA_NAMES, Planar3Model
from impactid.model.regressor import FRICTION_NAMES, increment_regressor

DEFAULT_WINDOW_S = 0.05
"""Summing window of the fit, s."""
FLOOR_WINDOW_S = 0.2
"""Window of :func:`free_motion_floor`, s: long enough that white sensor noise averages out (its share is
~0.02 N m here on the realistic preset), leaving the model's systematic error."""
MAX_CONDITION = 1e4
"""Largest condition number (columns scaled to unit norm) accepted for the stacked regressor."""
MAX_RELATIVE_ERROR = 0.02
"""Largest standard error of a lumped parameter, relative to its nominal value, before it counts as poorly excited."""
MAX_FRICTION_ERROR = 0.05
"""Largest standard error of a friction coefficient before it counts as poorly excited, N m (s/rad)."""


class CalibrationError(ValueError):
    """The data cannot determine the parameters (one-line message saying which and why)."""


@dataclass(frozen=True)
class CalibrationResult:
    """An identified model and how well the data determined it.

    Attributes
    ----------
    model : Planar3Model
        The calibrated model (``source="calibrated"``).
    names : tuple of str
        Parameter names, in the order of ``values`` and ``std_errors``.
    values, std_errors : numpy.ndarray, shape (p,)
        Estimates and their standard errors (from the fit residual).
    fit_rms_nm : float
        RMS of the fit residual, as a mean torque over each window, N m.
    condition_number : float
        Of the stacked regressor with columns scaled to unit norm.
    n_windows, n_samples : int
        Windows (each gives one equation per joint) and samples used.
    total_mass_kg : float or None
        The identified total mass, when the logs had a base sensor (else the nominal one is kept).
    """

    model: Planar3Model
    names: tuple[str, ...]
    values: np.ndarray
    std_errors: np.ndarray
    fit_rms_nm: float
    condition_number: float
    n_windows: int
    n_samples: int
    total_mass_kg: float | None = None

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


def _windows(log: Log, window: int, friction: bool, gravity: float, smoothing: float) -> tuple[np.ndarray, np.ndarray]:
    """Stacked window sums (rows (W, 3, p), targets (W, 3)) of one log's collision-free stretches."""
    rows = increment_regressor(log.q, log.qd, log.dt, gravity=gravity, friction=friction, friction_smoothing=smoothing)
    target = log.dt * log.tau_m[:-1]
    usable = np.ones(log.n_samples - 1, dtype=bool)
    if log.has_truth:
        free = log.contact_link == 0
        usable = free[:-1] & free[1:]
    n_win = usable.size // window
    if n_win == 0:
        return np.zeros((0, 3, rows.shape[-1])), np.zeros((0, 3))
    cut = n_win * window
    ok = usable[:cut].reshape(n_win, window).all(axis=1)
    a = rows[:cut].reshape(n_win, window, 3, -1).sum(axis=1)[ok]
    b = target[:cut].reshape(n_win, window, 3).sum(axis=1)[ok]
    return a, b


def calibrate(
    logs: Sequence[Log],
    nominal: Planar3Model,
    window_s: float = DEFAULT_WINDOW_S,
    friction: bool = True,
) -> CalibrationResult:
    """Identify the model's parameters from collision-free logs.

    Parameters
    ----------
    logs : sequence of Log
        Collision-free data (for logs with truth, only the contact-free stretches are used).
    nominal : Planar3Model
        Supplies what the fit cannot: l3, the total mass, gravity and the friction smoothing.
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
    smoothing = nominal.friction_smoothing
    names = THETA_NAMES + (FRICTION_NAMES if friction else ())
    parts = []
    n_samples = 0
    for log in logs:
        window = int(round(window_s / log.dt))
        if window < 1:
            raise CalibrationError(f"window {window_s!r} s is shorter than the sample period {log.dt!r} s")
        a, b = _windows(log, window, friction, nominal.gravity, smoothing)
        parts.append((a, b))
        n_samples += a.shape[0] * window
    a = np.concatenate([p[0] for p in parts]).reshape(-1, len(names))
    b = np.concatenate([p[1] for p in parts]).reshape(-1)
    n_windows = a.shape[0] // 3
    if a.shape[0] < 3 * len(names):
        raise CalibrationError(
            f"too little collision-free data: {n_windows} windows of {window_s:g} s give {a.shape[0]} equations, "
            f"at least {3 * len(names)} are needed for {len(names)} parameters (record a longer motion, e.g. 10 s of "
            "'impactid simulate --scenario excitation')"
        )
    norms = np.linalg.norm(a, axis=0)
    if np.any(norms == 0):
        dead = [n for n, x in zip(names, norms) if x == 0]
        raise CalibrationError(f"the motion does not excite {', '.join(dead)} at all (the joints must move)")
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
    limit = np.concatenate([MAX_RELATIVE_ERROR * np.abs(nominal.theta_array), np.full(len(names) - 9, MAX_FRICTION_ERROR)])
    poor = [n for n, e, lim in zip(names, std, limit) if e > lim]
    if condition > MAX_CONDITION or poor:
        weakest = names[int(np.argmax(np.abs(vt[-1])))]
        which = ", ".join(poor) if poor else weakest
        raise CalibrationError(
            f"the data cannot determine {which} (condition number {condition:.3g}, limit {MAX_CONDITION:g}); "
            "record a longer or richer collision-free motion (e.g. 'impactid simulate --scenario excitation')"
        )
    theta = values[:9]
    g2, g3 = theta[7], theta[8]
    if not (g2 > 0 and g3 > 0 and theta[0] > 0 and theta[1] > 0 and theta[2] > 0):
        raise CalibrationError("the fit gives non-physical parameters (a mass moment or inertia not positive)")
    l1 = float((theta[3] * g2 + theta[4] * g3) / (g2**2 + g3**2))
    l2 = float(theta[5] / g3)
    fv = tuple(values[9:12]) if friction else (0.0, 0.0, 0.0)
    fc = tuple(values[12:15]) if friction else (0.0, 0.0, 0.0)
    model = dataclasses.replace(
        nominal, lengths=(l1, l2, nominal.lengths[2]), theta=tuple(theta), source="calibrated",
        friction_viscous=fv, friction_coulomb=fc,
    )
    total_mass = _total_mass(logs, model) if all(log.base_wrench is not None for log in logs) else None
    if total_mass is not None:
        model = dataclasses.replace(model, total_mass=total_mass)
    window_torque = window_s  # each equation is dt * sum(tau) over the window: divide for a mean torque
    return CalibrationResult(
        model=model, names=names, values=values, std_errors=std,
        fit_rms_nm=float(np.sqrt(np.mean(resid**2))) / window_torque, condition_number=condition,
        n_windows=n_windows, n_samples=n_samples, total_mass_kg=total_mass,
    )


def _total_mass(logs: Sequence[Log], model: Planar3Model) -> float:
    """Least-squares m from the vertical linear-momentum balance, with semi-implicit increments:
    J_P[k-1] (q_dot[k] - q_dot[k-1]) + dt (dJ_P/dt q_dot)[k-1] + dt W_F[k-1] = -dt m g (z component)."""
    lhs, span = 0.0, 0.0
    for log in logs:
        assert log.base_wrench is not None
        q, qd = log.q[:-1], log.qd[:-1]
        inc = np.einsum("nij,nj->ni", model.linear_momentum_jacobian(q), np.diff(log.qd, axis=0))
        inc += log.dt * (model.centripetal_force(q, qd) + log.base_wrench[:-1, :2])
        usable = np.ones(log.n_samples - 1, dtype=bool)
        if log.has_truth:
            free = log.contact_link == 0
            usable = free[:-1] & free[1:]
        lhs += float(inc[usable, 1].sum())
        span += float(usable.sum()) * log.dt
    return float(-lhs / (span * model.gravity))


def free_motion_floor(model: Planar3Model, log: Log, window_s: float = FLOOR_WINDOW_S) -> np.ndarray:
    """RMS per joint of the model's torque error on collision-free motion, averaged over windows, N m.

    The momentum increments of ``log`` under ``model`` minus the motor torque, summed over windows and
    divided by their length: white sensor noise averages out, model error and unmodelled friction do not.
    """
    window = int(round(window_s / log.dt))
    phi = np.concatenate([model.theta_array, model.friction_viscous, model.friction_coulomb])
    a, b = _windows(log, window, True, model.gravity, model.friction_smoothing)
    resid = (np.einsum("wjp,p->wj", a, phi) - b) / window_s
    return np.sqrt(np.mean(resid**2, axis=0))
