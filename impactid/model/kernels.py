"""Compiled single-sample kernels, for streaming estimators and the plant's controller at the control rate.

numpy on arrays of three entries costs tens of microseconds per control tick; these numba
functions evaluate the same formulas as :class:`impactid.model.planar3.Planar3Model` on one sample
in about a microsecond.  ``theta`` is the model's lumped-parameter vector (9,), ``fric`` its friction
(10,: viscous, Coulomb, smoothing, offset; see ``JointFriction.as_array``) and optionally its reflected rotor
inertia (13,: the armature after the friction), ``grav`` the gravity magnitude.
:func:`sos_step` is generic (any number of channels).
The returned "g" includes the model's friction: it enters every balance exactly where gravity does.
The tests hold the kernels equal to the vectorized model.
"""

from __future__ import annotations

import math

import numpy as np
from impactid.util.jit import jit


@jit
def dynamics_terms(theta: np.ndarray, fric: np.ndarray, grav: float, q: np.ndarray, qd: np.ndarray) -> tuple:
    """M (3, 3), C q_dot (3,), C^T q_dot (3,) and g + friction (3,) at one sample."""
    a1, a2, a3, b12, b13, b23, g1, g2, g3 = (
        theta[0], theta[1], theta[2], theta[3], theta[4], theta[5], theta[6], theta[7], theta[8]
    )
    q1, q2, q3 = q[0], q[1], q[2]
    c2, c3, c23 = math.cos(q2), math.cos(q3), math.cos(q2 + q3)
    s2, s3, s23 = math.sin(q2), math.sin(q3), math.sin(q2 + q3)
    m = np.empty((3, 3))
    m[0, 0] = a1 + a2 + a3 + 2 * b12 * c2 + 2 * b13 * c23 + 2 * b23 * c3
    m[0, 1] = m[1, 0] = a2 + a3 + b12 * c2 + b13 * c23 + 2 * b23 * c3
    m[0, 2] = m[2, 0] = a3 + b13 * c23 + b23 * c3
    m[1, 1] = a2 + a3 + 2 * b23 * c3
    m[1, 2] = m[2, 1] = a3 + b23 * c3
    m[2, 2] = a3
    if fric.shape[0] >= 13:  # a reflected rotor inertia per joint after the friction (Planar3Model.armature)
        for i in range(3):
            m[i, i] += fric[10 + i]
    # dM/dq2 (entries 00, 01, 02) and dM/dq3 (entries 00, 01, 02, 11, 12)
    d2_00 = -2 * b12 * s2 - 2 * b13 * s23
    d2_01 = -b12 * s2 - b13 * s23
    d2_02 = -b13 * s23
    d3_00 = -2 * b13 * s23 - 2 * b23 * s3
    d3_01 = -b13 * s23 - 2 * b23 * s3
    d3_02 = -b13 * s23 - b23 * s3
    d3_11 = -2 * b23 * s3
    d3_12 = -b23 * s3
    v1, v2, v3 = qd[0], qd[1], qd[2]
    # h_i = 1/2 qd^T dM/dq_i qd
    h2 = 0.5 * (d2_00 * v1 * v1 + 2 * d2_01 * v1 * v2 + 2 * d2_02 * v1 * v3)
    h3 = 0.5 * (d3_00 * v1 * v1 + 2 * d3_01 * v1 * v2 + 2 * d3_02 * v1 * v3 + d3_11 * v2 * v2 + 2 * d3_12 * v2 * v3)
    ct = np.empty(3)
    ct[0] = 0.0
    ct[1] = h2
    ct[2] = h3
    # dM/dt = dM/dq2 v2 + dM/dq3 v3
    md00 = d2_00 * v2 + d3_00 * v3
    md01 = d2_01 * v2 + d3_01 * v3
    md02 = d2_02 * v2 + d3_02 * v3
    md11 = d3_11 * v3
    md12 = d3_12 * v3
    c = np.empty(3)
    c[0] = md00 * v1 + md01 * v2 + md02 * v3
    c[1] = md01 * v1 + md11 * v2 + md12 * v3 - h2
    c[2] = md02 * v1 + md12 * v2 - h3
    g = np.empty(3)
    c1, c12, c123 = math.cos(q1), math.cos(q1 + q2), math.cos(q1 + q2 + q3)
    g[2] = grav * g3 * c123
    g[1] = grav * g2 * c12 + g[2]
    g[0] = grav * g1 * c1 + g[1]
    for i in range(3):
        g[i] += fric[i] * qd[i] + fric[3 + i] * math.tanh(qd[i] / fric[6]) + fric[7 + i]
    return m, c, ct, g


@jit
def inverse_dynamics(
    theta: np.ndarray, fric: np.ndarray, grav: float, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> np.ndarray:
    """M q_ddot + C q_dot + g + friction at one sample, shape (3,), N m."""
    m, c, _, g = dynamics_terms(theta, fric, grav, q, qd)
    out = np.empty(3)
    for i in range(3):
        out[i] = m[i, 0] * qdd[0] + m[i, 1] * qdd[1] + m[i, 2] * qdd[2] + c[i] + g[i]
    return out


@jit
def mass_and_bias(theta: np.ndarray, fric: np.ndarray, grav: float, q: np.ndarray, qd: np.ndarray) -> tuple:
    """M (3, 3) and C q_dot + g + friction (3,) at one sample."""
    m, c, _, g = dynamics_terms(theta, fric, grav, q, qd)
    for i in range(3):
        g[i] += c[i]
    return m, g


@jit
def total_energy(theta: np.ndarray, fric: np.ndarray, grav: float, q: np.ndarray, qd: np.ndarray) -> float:
    """(1/2) q_dot^T M q_dot + V at one sample, J (V relative to the horizontal through joint 1)."""
    m, _, _, _ = dynamics_terms(theta, fric, grav, q, qd)
    kin = 0.0
    for i in range(3):
        for j in range(3):
            kin += 0.5 * qd[i] * m[i, j] * qd[j]
    q12 = q[0] + q[1]
    return kin + grav * (theta[6] * math.sin(q[0]) + theta[7] * math.sin(q12) + theta[8] * math.sin(q12 + q[2]))


@jit
def linear_momentum_terms(theta: np.ndarray, q: np.ndarray, qd: np.ndarray) -> tuple:
    """J_P (3, 3) and dJ_P/dt q_dot (3,) of the planar arm at one sample (y components zero)."""
    jac = np.zeros((3, 3))
    bias = np.zeros(3)
    phi = 0.0
    phid = 0.0
    sx = np.zeros(3)
    sz = np.zeros(3)
    for i in range(3):
        phi += q[i]
        phid += qd[i]
        g = theta[6 + i]
        sx[i] = -g * math.sin(phi)
        sz[i] = g * math.cos(phi)
        bias[0] += -g * phid * phid * math.cos(phi)
        bias[2] += -g * phid * phid * math.sin(phi)
    for k in range(3):
        for i in range(k, 3):
            jac[0, k] += sx[i]
            jac[2, k] += sz[i]
    return jac, bias


@jit
def all_finite(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    """Whether every entry of three 1-D arrays is finite (one call at the control rate)."""
    for arr in (a, b, c):
        for v in arr:
            if not np.isfinite(v):
                return False
    return True


@jit
def sos_step(sos: np.ndarray, state: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One sample of a second-order-sections filter (direct form II transposed, as scipy's sosfilt).

    Parameters
    ----------
    sos : numpy.ndarray, shape (n_sections, 6)
    state : numpy.ndarray, shape (n_sections, n, 2), updated in place
    x : numpy.ndarray, shape (n,)
    """
    y = x.copy()
    for s in range(sos.shape[0]):
        b0, b1, b2, a1, a2 = sos[s, 0], sos[s, 1], sos[s, 2], sos[s, 4], sos[s, 5]
        for j in range(y.shape[0]):
            xin = y[j]
            out = b0 * xin + state[s, j, 0]
            state[s, j, 0] = b1 * xin - a1 * out + state[s, j, 1]
            state[s, j, 1] = b2 * xin - a2 * out
            y[j] = out
    return y
