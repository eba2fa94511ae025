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
    m = np.empty(9)
    c = np.empty(3)
    ct = np.empty(3)
    g = np.empty(3)
    dynamics_terms_into(theta, fric, grav, q, qd, m, c, ct, g)
    return m.reshape((3, 3)), c, ct, g


@jit(inline="always")
def dynamics_terms_into(theta: np.ndarray, fric: np.ndarray, grav: float, q: np.ndarray, qd: np.ndarray, m: np.ndarray,
                        c: np.ndarray, ct: np.ndarray, g: np.ndarray) -> None:
    """:func:`dynamics_terms` written into caller-owned arrays m (9,: M row by row), c, ct, g (3,): no allocation (the
    streaming steps call it at the control rate)."""
    a1, a2, a3, b12, b13, b23, g1, g2, g3 = (
        theta[0], theta[1], theta[2], theta[3], theta[4], theta[5], theta[6], theta[7], theta[8]
    )
    q1, q2, q3 = q[0], q[1], q[2]
    c2, c3, c23 = math.cos(q2), math.cos(q3), math.cos(q2 + q3)
    s2, s3, s23 = math.sin(q2), math.sin(q3), math.sin(q2 + q3)
    m[0] = a1 + a2 + a3 + 2 * b12 * c2 + 2 * b13 * c23 + 2 * b23 * c3
    m[1] = m[3] = a2 + a3 + b12 * c2 + b13 * c23 + 2 * b23 * c3
    m[2] = m[6] = a3 + b13 * c23 + b23 * c3
    m[4] = a2 + a3 + 2 * b23 * c3
    m[5] = m[7] = a3 + b23 * c3
    m[8] = a3
    if fric.shape[0] >= 13:  # a reflected rotor inertia per joint after the friction (Planar3Model.armature)
        for i in range(3):
            m[4 * i] += fric[10 + i]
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
    ct[0] = 0.0
    ct[1] = h2
    ct[2] = h3
    # dM/dt = dM/dq2 v2 + dM/dq3 v3
    md00 = d2_00 * v2 + d3_00 * v3
    md01 = d2_01 * v2 + d3_01 * v3
    md02 = d2_02 * v2 + d3_02 * v3
    md11 = d3_11 * v3
    md12 = d3_12 * v3
    c[0] = md00 * v1 + md01 * v2 + md02 * v3
    c[1] = md01 * v1 + md11 * v2 + md12 * v3 - h2
    c[2] = md02 * v1 + md12 * v2 - h3
    c1, c12, c123 = math.cos(q1), math.cos(q1 + q2), math.cos(q1 + q2 + q3)
    g[2] = grav * g3 * c123
    g[1] = grav * g2 * c12 + g[2]
    g[0] = grav * g1 * c1 + g[1]
    for i in range(3):
        g[i] += fric[i] * qd[i] + fric[3 + i] * math.tanh(qd[i] / fric[6]) + fric[7 + i]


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


@jit(inline="always")
def inverse_dynamics_into(theta: np.ndarray, fric: np.ndarray, grav: float, q: np.ndarray, qd: np.ndarray,
                          qdd: np.ndarray, work: np.ndarray, out: np.ndarray) -> None:
    """:func:`inverse_dynamics` into ``out`` (3,), with ``work`` (18,) as scratch: the same arithmetic, no allocation."""
    m, c, ct, g = work[0:9], work[9:12], work[12:15], work[15:18]
    dynamics_terms_into(theta, fric, grav, q, qd, m, c, ct, g)
    for i in range(3):
        out[i] = m[3 * i] * qdd[0] + m[3 * i + 1] * qdd[1] + m[3 * i + 2] * qdd[2] + c[i] + g[i]


@jit(inline="always")
def mass_and_bias_into(theta: np.ndarray, fric: np.ndarray, grav: float, q: np.ndarray, qd: np.ndarray,
                       work: np.ndarray, m: np.ndarray, h: np.ndarray) -> None:
    """:func:`mass_and_bias` into ``m`` (9,: M row by row) and ``h`` (3,), ``work`` (18,) scratch: the same
    arithmetic."""
    c, ct = work[9:12], work[12:15]
    dynamics_terms_into(theta, fric, grav, q, qd, m, c, ct, h)
    for i in range(3):
        h[i] += c[i]


@jit(inline="always")
def model_inverse_dynamics(packed: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, work: np.ndarray,
                           out: np.ndarray) -> None:
    """Inverse dynamics of a model packed by :meth:`~impactid.model.base.RobotModel.step_kernel`, into ``out``."""
    if packed[0] == 0.0:
        inverse_dynamics_into(packed[3:12], packed[12:], packed[2], q, qd, qdd, work, out)
    else:
        chain_inverse_dynamics(packed, q, qd, qdd, work, out)


@jit(inline="always")
def model_mass_and_bias(packed: np.ndarray, q: np.ndarray, qd: np.ndarray, work: np.ndarray, m: np.ndarray,
                        h: np.ndarray) -> None:
    """M (n * n,: row by row) and C q_dot + g + friction (n,) of a packed model, into ``m`` and ``h``."""
    if packed[0] == 0.0:
        mass_and_bias_into(packed[3:12], packed[12:], packed[2], q, qd, work, m, h)
    else:
        chain_mass_and_bias(packed, q, qd, work, m, h)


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


# ------------------------------------------------------------------ serial chains (URDF robots)
CHAIN_BLOCK = 29
"""Entries per joint of a packed chain: the joint's placement in its parent's frame (rotation 9, row-major,
then translation 3), its unit axis (3), the link's mass (1), centre of mass (3) and rotational inertia about it
(9), both in the joint's frame, and the reflected rotor inertia (1)."""
CHAIN_HEAD = 5
"""A packed chain starts [1, n, gravity (3)]; the joint blocks follow, then the friction (3 n + 1)."""


def chain_work(n: int) -> int:
    """Scratch entries :func:`chain_inverse_dynamics` and :func:`chain_mass_and_bias` need for ``n`` joints."""
    return 27 * n + 3 * n


@jit
def _chain_rnea(packed: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, gravity: bool,
                work: np.ndarray, out: np.ndarray) -> None:
    """Recursive Newton-Euler of a serial chain of revolute joints (no friction): out = M qdd + C qd (+ g).

    Frame i is joint i's frame after its rotation q_i; every vector of link i is expressed in it.
    """
    n = int(packed[1])
    for i in range(n):
        b = CHAIN_HEAD + CHAIN_BLOCK * i
        w = 27 * i
        # rotation of frame i in its parent: R = R_placement R_axis(q_i) (Rodrigues)
        ax, ay, az = packed[b + 12], packed[b + 13], packed[b + 14]
        cq, sq = math.cos(q[i]), math.sin(q[i])
        vq = 1.0 - cq
        ra00 = cq + ax * ax * vq
        ra01 = ax * ay * vq - az * sq
        ra02 = ax * az * vq + ay * sq
        ra10 = ay * ax * vq + az * sq
        ra11 = cq + ay * ay * vq
        ra12 = ay * az * vq - ax * sq
        ra20 = az * ax * vq - ay * sq
        ra21 = az * ay * vq + ax * sq
        ra22 = cq + az * az * vq
        for r in range(3):
            p0, p1, p2 = packed[b + 3 * r], packed[b + 3 * r + 1], packed[b + 3 * r + 2]
            work[w + 3 * r] = p0 * ra00 + p1 * ra10 + p2 * ra20
            work[w + 3 * r + 1] = p0 * ra01 + p1 * ra11 + p2 * ra21
            work[w + 3 * r + 2] = p0 * ra02 + p1 * ra12 + p2 * ra22
        # parent's angular velocity, angular acceleration, linear acceleration of its origin (in the parent)
        if i == 0:
            pw0 = pw1 = pw2 = 0.0
            pa0 = pa1 = pa2 = 0.0
            if gravity:
                pl0, pl1, pl2 = -packed[2], -packed[3], -packed[4]
            else:
                pl0 = pl1 = pl2 = 0.0
        else:
            u = w - 27
            pw0, pw1, pw2 = work[u + 9], work[u + 10], work[u + 11]
            pa0, pa1, pa2 = work[u + 12], work[u + 13], work[u + 14]
            pl0, pl1, pl2 = work[u + 15], work[u + 16], work[u + 17]
        t0, t1, t2 = packed[b + 9], packed[b + 10], packed[b + 11]
        # acceleration of this joint's origin in the parent: a + alpha x t + w x (w x t)
        wt0 = pw1 * t2 - pw2 * t1
        wt1 = pw2 * t0 - pw0 * t2
        wt2 = pw0 * t1 - pw1 * t0
        l0 = pl0 + (pa1 * t2 - pa2 * t1) + (pw1 * wt2 - pw2 * wt1)
        l1 = pl1 + (pa2 * t0 - pa0 * t2) + (pw2 * wt0 - pw0 * wt2)
        l2 = pl2 + (pa0 * t1 - pa1 * t0) + (pw0 * wt1 - pw1 * wt0)
        # into frame i (R^T), plus the joint's own rates
        r00, r01, r02 = work[w], work[w + 1], work[w + 2]
        r10, r11, r12 = work[w + 3], work[w + 4], work[w + 5]
        r20, r21, r22 = work[w + 6], work[w + 7], work[w + 8]
        v = qd[i]
        acc = qdd[i]
        w0 = r00 * pw0 + r10 * pw1 + r20 * pw2
        w1 = r01 * pw0 + r11 * pw1 + r21 * pw2
        w2 = r02 * pw0 + r12 * pw1 + r22 * pw2
        a0 = r00 * pa0 + r10 * pa1 + r20 * pa2 + (w1 * az - w2 * ay) * v + ax * acc
        a1 = r01 * pa0 + r11 * pa1 + r21 * pa2 + (w2 * ax - w0 * az) * v + ay * acc
        a2 = r02 * pa0 + r12 * pa1 + r22 * pa2 + (w0 * ay - w1 * ax) * v + az * acc
        w0 += ax * v
        w1 += ay * v
        w2 += az * v
        work[w + 9], work[w + 10], work[w + 11] = w0, w1, w2
        work[w + 12], work[w + 13], work[w + 14] = a0, a1, a2
        work[w + 15] = r00 * l0 + r10 * l1 + r20 * l2
        work[w + 16] = r01 * l0 + r11 * l1 + r21 * l2
        work[w + 17] = r02 * l0 + r12 * l1 + r22 * l2
        # the link's force (at its centre of mass) and moment about its centre of mass
        mass = packed[b + 15]
        c0, c1, c2 = packed[b + 16], packed[b + 17], packed[b + 18]
        wc0 = w1 * c2 - w2 * c1
        wc1 = w2 * c0 - w0 * c2
        wc2 = w0 * c1 - w1 * c0
        f0 = mass * (work[w + 15] + (a1 * c2 - a2 * c1) + (w1 * wc2 - w2 * wc1))
        f1 = mass * (work[w + 16] + (a2 * c0 - a0 * c2) + (w2 * wc0 - w0 * wc2))
        f2 = mass * (work[w + 17] + (a0 * c1 - a1 * c0) + (w0 * wc1 - w1 * wc0))
        k = b + 19
        iw0 = packed[k] * w0 + packed[k + 1] * w1 + packed[k + 2] * w2
        iw1 = packed[k + 3] * w0 + packed[k + 4] * w1 + packed[k + 5] * w2
        iw2 = packed[k + 6] * w0 + packed[k + 7] * w1 + packed[k + 8] * w2
        n0 = packed[k] * a0 + packed[k + 1] * a1 + packed[k + 2] * a2 + (w1 * iw2 - w2 * iw1)
        n1 = packed[k + 3] * a0 + packed[k + 4] * a1 + packed[k + 5] * a2 + (w2 * iw0 - w0 * iw2)
        n2 = packed[k + 6] * a0 + packed[k + 7] * a1 + packed[k + 8] * a2 + (w0 * iw1 - w1 * iw0)
        # moment about the joint's origin
        work[w + 18], work[w + 19], work[w + 20] = f0, f1, f2
        work[w + 21] = n0 + (c1 * f2 - c2 * f1)
        work[w + 22] = n1 + (c2 * f0 - c0 * f2)
        work[w + 23] = n2 + (c0 * f1 - c1 * f0)
    # backward: each joint carries its link's wrench plus its child's, moved into its frame
    for i in range(n - 1, -1, -1):
        b = CHAIN_HEAD + CHAIN_BLOCK * i
        w = 27 * i
        f0, f1, f2 = work[w + 18], work[w + 19], work[w + 20]
        m0, m1, m2 = work[w + 21], work[w + 22], work[w + 23]
        if i + 1 < n:
            u = w + 27
            cb = b + CHAIN_BLOCK
            r00, r01, r02 = work[u], work[u + 1], work[u + 2]
            r10, r11, r12 = work[u + 3], work[u + 4], work[u + 5]
            r20, r21, r22 = work[u + 6], work[u + 7], work[u + 8]
            cf0, cf1, cf2 = work[u + 24], work[u + 25], work[u + 26]  # the child's force, in its frame
            cm0, cm1, cm2 = work[u + 21], work[u + 22], work[u + 23]  # its moment (carried), in its frame
            g0 = r00 * cf0 + r01 * cf1 + r02 * cf2
            g1 = r10 * cf0 + r11 * cf1 + r12 * cf2
            g2 = r20 * cf0 + r21 * cf1 + r22 * cf2
            t0, t1, t2 = packed[cb + 9], packed[cb + 10], packed[cb + 11]
            f0 += g0
            f1 += g1
            f2 += g2
            m0 += r00 * cm0 + r01 * cm1 + r02 * cm2 + (t1 * g2 - t2 * g1)
            m1 += r10 * cm0 + r11 * cm1 + r12 * cm2 + (t2 * g0 - t0 * g2)
            m2 += r20 * cm0 + r21 * cm1 + r22 * cm2 + (t0 * g1 - t1 * g0)
        work[w + 24], work[w + 25], work[w + 26] = f0, f1, f2
        work[w + 21], work[w + 22], work[w + 23] = m0, m1, m2
        out[i] = packed[b + 12] * m0 + packed[b + 13] * m1 + packed[b + 14] * m2 + packed[b + 28] * qdd[i]


@jit(inline="always")
def _chain_friction(packed: np.ndarray, qd: np.ndarray, out: np.ndarray) -> None:
    n = int(packed[1])
    f = CHAIN_HEAD + CHAIN_BLOCK * n
    smoothing = packed[f + 2 * n]
    for i in range(n):
        out[i] = out[i] + (packed[f + i] * qd[i] + packed[f + n + i] * math.tanh(qd[i] / smoothing)
                           + packed[f + 2 * n + 1 + i])


@jit
def chain_inverse_dynamics(packed: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, work: np.ndarray,
                           out: np.ndarray) -> None:
    """M qdd + C qd + g + friction of a packed serial chain (see :meth:`URDFModel.step_kernel`), into ``out``."""
    _chain_rnea(packed, q, qd, qdd, True, work, out)
    _chain_friction(packed, qd, out)


@jit
def chain_mass_and_bias(packed: np.ndarray, q: np.ndarray, qd: np.ndarray, work: np.ndarray, m: np.ndarray,
                        h: np.ndarray) -> None:
    """M (n * n,: row by row) column by column (one gravity-free Newton-Euler pass at rest per unit
    acceleration) and h = C qd + g + friction, into ``m`` and ``h``."""
    n = int(packed[1])
    s = 27 * n
    zero = work[s:s + n]
    unit = work[s + n:s + 2 * n]
    col = work[s + 2 * n:s + 3 * n]
    for i in range(n):
        zero[i] = 0.0
        unit[i] = 0.0
    _chain_rnea(packed, q, qd, zero, True, work, h)
    _chain_friction(packed, qd, h)
    for j in range(n):
        unit[j] = 1.0
        _chain_rnea(packed, q, zero, unit, False, work, col)
        unit[j] = 0.0
        for i in range(n):
            m[n * i + j] = col[i]


@jit
def chain_inverse_dynamics_rows(packed: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                                out: np.ndarray) -> None:
    """:func:`chain_inverse_dynamics` of every row of q, qd, qdd (N, n) into ``out`` (N, n): a log's inverse
    dynamics in one compiled call (Pinocchio's rnea costs a Python call per sample)."""
    work = np.empty(30 * q.shape[1])  # chain_work(n)
    for k in range(q.shape[0]):
        chain_inverse_dynamics(packed, q[k], qd[k], qdd[k], work, out[k])


@jit
def chain_mass_and_bias_rows(packed: np.ndarray, q: np.ndarray, qd: np.ndarray, m: np.ndarray, h: np.ndarray) -> None:
    """:func:`chain_mass_and_bias` of every row of q, qd (N, n) into ``m`` (N, n, n) and ``h`` (N, n)."""
    n = q.shape[1]
    work = np.empty(30 * n)  # chain_work(n)
    flat = np.empty(n * n)
    for k in range(q.shape[0]):
        chain_mass_and_bias(packed, q[k], qd[k], work, flat, h[k])
        for i in range(n):
            for j in range(n):
                m[k, i, j] = flat[n * i + j]
