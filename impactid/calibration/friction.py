"""Joint friction forms calibration can fit, per joint: each a set of named coefficients with bounds, a
prior, and its window-mean value and Jacobian on the samples of the fit.

* ``coulomb``: fv q_dot + fc tanh(q_dot / s) (viscous and tanh-smoothed Coulomb; s the model's smoothing);
* ``stribeck``: the same plus fs exp(-(q_dot / vs)^2) tanh(q_dot / s) (static friction above the Coulomb level
  at low speed, Armstrong-Helouvry), vs fitted;
* ``sigmoid``: fv q_dot + phi1 / (1 + exp(-phi2 (q_dot + phi3))) - phi1 / (1 + exp(-phi2 phi3)), the form
  identified on the Franka Emika Panda (Gaz et al., IEEE RA-L 2019, eq. 9) plus a viscous term.

Any of them may add a position-dependent offset a sin q + b cos q (the joint's own angle).  Which form a joint
gets is chosen by held-out error (:mod:`impactid.calibration.fit`); the chosen coefficients go into the
model's :class:`~impactid.model.base.JointFriction`, which every estimator applies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FORMS = ("coulomb", "stribeck", "sigmoid")
"""The friction forms, simplest first."""

KINDS = {"coulomb": ("fv", "fc"), "stribeck": ("fv", "fc", "fs", "vs"), "sigmoid": ("fv", "phi1", "phi2", "phi3")}
"""Coefficient kinds of each form, in order."""

UNITS = {"fv": "N m s/rad", "fc": "N m", "fs": "N m", "vs": "rad/s", "phi1": "N m", "phi2": "s/rad", "phi3": "rad/s",
         "pa": "N m", "pb": "N m"}

STRIBECK_SPEED = (0.002, 1.0, 0.05)
"""Bounds and start of the Stribeck speed vs, rad/s."""
SIGMOID_SLOPE = (0.5, 300.0, 10.0, 20.0)
"""Bounds, prior mean and prior standard deviation of the sigmoid's phi2, s/rad (Gaz et al.: 5-17)."""
SIGMOID_SHIFT = (-0.3, 0.3, 0.05)
"""Bounds and prior standard deviation of the sigmoid's phi3, rad/s (Gaz et al.: |phi3| <= 0.05)."""


@dataclass(frozen=True)
class JointForm:
    """The friction form of one joint: ``form`` (one of :data:`FORMS`) and whether it has a position term."""

    form: str = "coulomb"
    position: bool = False

    def kinds(self) -> tuple[str, ...]:
        """Coefficient kinds, in the order of the fit's vector."""
        return KINDS[self.form] + (("pa", "pb") if self.position else ())

    def label(self) -> str:
        """``coulomb``, ``sigmoid+position``, ..."""
        return self.form + ("+position" if self.position else "")


@dataclass(frozen=True)
class Features:
    """What the friction of one joint needs from a set of windows.

    Attributes
    ----------
    v : numpy.ndarray, shape (W, L)
        The joint's velocity at each sample of each window, rad/s.
    mean_v, mean_sign, mean_sin, mean_cos : numpy.ndarray, shape (W,)
        Window means of q_dot, tanh(q_dot / s), sin q and cos q.
    smoothing : float
        s, rad/s.
    """

    v: np.ndarray
    mean_v: np.ndarray
    mean_sign: np.ndarray
    mean_sin: np.ndarray
    mean_cos: np.ndarray
    smoothing: float

    def take(self, rows: np.ndarray) -> "Features":
        """The same features for windows ``rows``."""
        return Features(self.v[rows], self.mean_v[rows], self.mean_sign[rows], self.mean_sin[rows], self.mean_cos[rows],
                        self.smoothing)


def bounds(form: JointForm) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the coefficients of ``form``."""
    lo, hi = [], []
    for kind in form.kinds():
        if kind in ("fv", "fc", "fs", "phi1"):
            lo.append(0.0), hi.append(np.inf)
        elif kind == "vs":
            lo.append(STRIBECK_SPEED[0]), hi.append(STRIBECK_SPEED[1])
        elif kind == "phi2":
            lo.append(SIGMOID_SLOPE[0]), hi.append(SIGMOID_SLOPE[1])
        elif kind == "phi3":
            lo.append(SIGMOID_SHIFT[0]), hi.append(SIGMOID_SHIFT[1])
        else:
            lo.append(-np.inf), hi.append(np.inf)
    return np.array(lo), np.array(hi)


def prior(form: JointForm, torque_scale: float, speed_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Prior mean and standard deviation of the coefficients of ``form``: zero friction, with a spread of
    ``torque_scale`` (N m) for every torque level and ``torque_scale / speed_scale`` for the viscous
    coefficient; the speeds and slopes are weakly held near typical values."""
    mean, std = [], []
    for kind in form.kinds():
        if kind == "fv":
            mean.append(0.0), std.append(torque_scale / speed_scale)
        elif kind in ("fc", "fs", "pa", "pb"):
            mean.append(0.0), std.append(torque_scale)
        elif kind == "phi1":
            mean.append(0.0), std.append(2.0 * torque_scale)
        elif kind == "vs":
            mean.append(STRIBECK_SPEED[2]), std.append(0.2)
        elif kind == "phi2":
            mean.append(SIGMOID_SLOPE[2]), std.append(SIGMOID_SLOPE[3])
        else:  # phi3
            mean.append(0.0), std.append(SIGMOID_SHIFT[2])
    return np.array(mean), np.array(std)


def start(form: JointForm, fv: float, fc: float) -> np.ndarray:
    """A starting point inside the bounds from a viscous-Coulomb estimate (fv, fc)."""
    fv, fc = max(fv, 1e-6), max(fc, 1e-6)
    values = {"fv": fv, "fc": fc, "fs": 0.1 * fc + 1e-6, "vs": STRIBECK_SPEED[2], "phi1": 2.0 * fc, "phi2": SIGMOID_SLOPE[2],
              "phi3": 0.0, "pa": 0.0, "pb": 0.0}
    return np.array([values[k] for k in form.kinds()])


def evaluate(form: JointForm, x: np.ndarray, f: Features) -> tuple[np.ndarray, np.ndarray]:
    """Window means of the friction torque (W,) and of its derivatives by the coefficients (W, k)."""
    kinds = form.kinds()
    cols: list[np.ndarray] = []
    value = np.zeros(f.mean_v.shape)
    s = f.smoothing
    vals = dict(zip(kinds, x))
    for kind in kinds:
        if kind == "fv":
            cols.append(f.mean_v)
        elif kind == "fc":
            cols.append(f.mean_sign)
        elif kind == "pa":
            cols.append(f.mean_sin)
        elif kind == "pb":
            cols.append(f.mean_cos)
    linear = [k for k in kinds if k in ("fv", "fc", "pa", "pb")]
    for k, col in zip(linear, cols):
        value = value + vals[k] * col
    derivs = dict(zip(linear, cols))
    if form.form == "stribeck":
        fs, vs = vals["fs"], vals["vs"]
        e = np.exp(-np.square(f.v / vs))
        sign = np.tanh(f.v / s)
        base = (e * sign).mean(axis=1)
        value = value + fs * base
        derivs["fs"] = base
        derivs["vs"] = fs * (e * sign * 2.0 * np.square(f.v) / vs**3).mean(axis=1)
    elif form.form == "sigmoid":
        p1, p2, p3 = vals["phi1"], vals["phi2"], vals["phi3"]
        th = np.tanh(0.5 * p2 * (f.v + p3))
        th0 = np.tanh(0.5 * p2 * p3)
        sech, sech0 = 1.0 - th**2, 1.0 - th0**2
        value = value + 0.5 * p1 * (th.mean(axis=1) - th0)
        derivs["phi1"] = 0.5 * (th.mean(axis=1) - th0)
        derivs["phi2"] = 0.5 * p1 * (0.5 * (sech * (f.v + p3)).mean(axis=1) - 0.5 * sech0 * p3)
        derivs["phi3"] = 0.5 * p1 * (0.5 * p2 * sech.mean(axis=1) - 0.5 * p2 * sech0)
    jac = np.column_stack([derivs[k] for k in kinds])
    return value, jac


__all__ = ["FORMS", "Features", "JointForm", "KINDS", "bounds", "evaluate", "prior", "start"]
