"""``kalman``: Kalman-filtered external-torque estimation, compiled (numba) with filterpy as the reference.

Two designs, chosen with the ``design`` hyperparameter:

``"disturbance"`` (default)
    A model-based filter whose prediction is the arm's own dynamics driven by the measured motor
    torque, with tau_ext as an augmented random-walk state.  State x = [q_dot (n), tau_ext (n)];
    one semi-implicit step of the dynamics is

        q_dot[k] = q_dot[k-1] + dt M^-1(q[k-1]) (tau_m[k-1] - C q_dot[k-1] - g[k-1] + tau_ext[k-1])
        tau_ext[k] = tau_ext[k-1] + w[k-1]

    (a linear time-varying system: F carries dt M^-1), measured through z = q_dot.  Noise on tau_m
    and model error enter as process noise on q_dot (``torque_noise``), the contact as the random
    walk (``disturbance_rate``).  The prediction already knows every acceleration the controller
    commands, so the estimate does not lag at the trajectory's phase changes.
``"kinematic"``
    The classic design: per joint a constant-acceleration filter of (q, q_dot, q_ddot) from the
    measured q and q_dot (white jerk of density ``jerk_noise``), then Eq. (3) on the filtered signals.
    It needs no model in the filter, but its acceleration lags whenever the acceleration changes
    fast: at every phase change of the trapezoidal profile and at every contact edge.

Engines: ``engine="numba"`` (default) runs one generic compiled filter step (any number of joints,
Joseph-form update as filterpy's); ``engine="filterpy"`` runs filterpy's ``KalmanFilter``, the
reference the compiled kernel is tested against (equal to 1e-9 N m).

Why ``disturbance`` is the default (measured by ``tests/test_estimators.py`` and the benchmark):
on realistic logs of the paper's collision-free trapezoidal moves the kinematic filter's residual
swings by several N m at the acceleration ramps (its lag times M), about as much as a 20 N contact
produces, so its thresholds must be high; the disturbance filter stays within the sensor noise.

A Kalman filter keeps no guard against NaN: one NaN poisons its covariance for good, so every sample
is checked before it reaches the filter.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from impactid.model.kernels import model_mass_and_bias
from impactid.util.jit import jit, seal
from impactid.estimators.base import Estimator
from impactid.io.log import Log, Sample

DESIGNS = ("disturbance", "kinematic")
ENGINES = ("numba", "filterpy")


@jit
def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    rows, inner = a.shape
    cols = b.shape[1]
    out = np.zeros((rows, cols))
    for i in range(rows):
        for k in range(inner):
            aik = a[i, k]
            if aik != 0.0:
                for j in range(cols):
                    out[i, j] += aik * b[k, j]
    return out


@jit
def _matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        acc = 0.0
        for k in range(a.shape[1]):
            acc += a[i, k] * x[k]
        out[i] = acc
    return out


@jit
def kf_step(x: np.ndarray, p: np.ndarray, f: np.ndarray, bu: np.ndarray, q: np.ndarray, h: np.ndarray,
            r: np.ndarray, z: np.ndarray) -> tuple:
    """One predict + update of a linear Kalman filter, as filterpy's ``KalmanFilter`` computes it.

    x (m,), p (m, m), f (m, m), bu = B u (m,), q (m, m), h (l, m), r (l, l), z (l,).  The update uses the
    Joseph form P = (I - K H) P (I - K H)^T + K R K^T.  Returns (x, p).
    """
    xp = _matvec(f, x) + bu
    pp = _matmul(_matmul(f, p), f.T.copy()) + q
    pht = _matmul(pp, h.T.copy())
    s = _matmul(h, pht) + r
    gain = _matmul(pht, np.linalg.inv(s))
    y = z - _matvec(h, xp)
    xn = xp + _matvec(gain, y)
    ikh = np.eye(x.size) - _matmul(gain, h)
    pn = _matmul(_matmul(ikh, pp), ikh.T.copy()) + _matmul(_matmul(gain, r), gain.T.copy())
    return xn, pn


@jit
def _inverse(a: np.ndarray) -> np.ndarray:
    """Inverse of a small symmetric positive-definite matrix by Gauss-Jordan elimination with partial
    pivoting (no LAPACK call: a few hundred flops for n = 3, no per-call overhead)."""
    inv = np.empty(a.shape)
    _inverse_into(a, a.copy(), inv)
    return inv


@jit(inline="always")
def _inverse_into(a: np.ndarray, m: np.ndarray, inv: np.ndarray) -> None:
    """:func:`_inverse` into ``inv`` with ``m`` (a's shape) as scratch: the same arithmetic, no allocation."""
    n = a.shape[0]
    for r in range(n):
        for c in range(n):
            m[r, c] = a[r, c]
            inv[r, c] = 1.0 if r == c else 0.0
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(m[r, col]) > abs(m[piv, col]):
                piv = r
        if piv != col:
            for c in range(n):
                m[col, c], m[piv, c] = m[piv, c], m[col, c]
                inv[col, c], inv[piv, c] = inv[piv, c], inv[col, c]
        d = 1.0 / m[col, col]
        for c in range(n):
            m[col, c] *= d
            inv[col, c] *= d
        for r in range(n):
            if r != col:
                f = m[r, col]
                if f != 0.0:
                    for c in range(n):
                        m[r, c] -= f * m[col, c]
                        inv[r, c] -= f * inv[col, c]


@jit
def disturbance_step(x: np.ndarray, p: np.ndarray, m_prev: np.ndarray, u_prev: np.ndarray, z: np.ndarray, dt: float,
                     torque_noise: float, q_walk: float, r_var: float) -> None:
    """One predict + update of the disturbance filter, in place (x (2n,), p (2n, 2n)).

    The state is x = [q_dot (n), tau_ext (n)]; F = [[I, G], [0, I]] with G = dt M^-1, B u = [G u; 0],
    Q = [[sigma^2 G G^T, 0], [0, q_walk I]], H = [I, 0], R = r I; the update is the Joseph form, as
    filterpy's.  The products use the structure of F and H (no 2n x 2n product by a zero block), but the
    covariance is kept whole, as filterpy keeps it: tying its off-diagonal blocks to each other makes
    the recursion lose precision geometrically (seen: 1e-16 to 1e-2 relative in 200 steps).
    """
    n = z.size
    m2 = 2 * n
    disturbance_step_into(x, p, m_prev, u_prev, z, dt, torque_noise, q_walk, r_var, np.empty((n, n)),
                          np.empty((n, n)), np.empty((m2, m2)), np.empty((m2, m2)), np.empty((n, n)),
                          np.empty((n, n)), np.empty((n, n)), np.empty((m2, n)), np.empty(n), np.empty((m2, m2)))


@jit(inline="always")
def disturbance_step_into(x: np.ndarray, p: np.ndarray, m_prev: np.ndarray, u_prev: np.ndarray, z: np.ndarray,
                          dt: float, torque_noise: float, q_walk: float, r_var: float, g: np.ndarray, w1: np.ndarray,
                          fp: np.ndarray, pp: np.ndarray, s: np.ndarray, w2: np.ndarray, si: np.ndarray, k: np.ndarray,
                          innov: np.ndarray, m1: np.ndarray) -> None:
    """:func:`disturbance_step` with its scratch given (g, w1, s, w2, si (n, n); fp, pp, m1 (2n, 2n); k (2n, n);
    innov (n,)): the same arithmetic, no allocation."""
    n = z.size
    m2 = 2 * n
    _inverse_into(m_prev, w1, g)
    for i in range(n):
        for j in range(n):
            g[i, j] *= dt
    # predict: x = F x + B u ; P = F P F^T + Q (loops: no BLAS call overhead on these small matrices)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += g[i, j] * (x[n + j] + u_prev[j])
        x[i] += acc
    for r in range(m2):
        for c in range(m2):
            fp[r, c] = p[r, c]
    for i in range(n):
        for c in range(m2):
            acc = 0.0
            for j in range(n):
                acc += g[i, j] * p[n + j, c]
            fp[i, c] += acc
    for r in range(m2):
        for c in range(m2):
            pp[r, c] = fp[r, c]
    for r in range(m2):
        for c in range(n):
            acc = 0.0
            for j in range(n):
                acc += fp[r, n + j] * g[c, j]
            pp[r, c] += acc
    sig2 = torque_noise * torque_noise
    for i in range(n):
        for c in range(n):
            acc = 0.0
            for j in range(n):
                acc += g[i, j] * g[c, j]
            pp[i, c] += sig2 * acc
        pp[n + i, n + i] += q_walk
    # update: K = P H^T S^-1, x += K (z - H x), P = (I - K H) P (I - K H)^T + K R K^T
    for i in range(n):
        for j in range(n):
            s[i, j] = pp[i, j]
        s[i, i] += r_var
    _inverse_into(s, w2, si)
    for r in range(m2):
        for c in range(n):
            acc = 0.0
            for j in range(n):
                acc += pp[r, j] * si[j, c]
            k[r, c] = acc
    for i in range(n):
        innov[i] = z[i] - x[i]
    for r in range(m2):
        acc = 0.0
        for j in range(n):
            acc += k[r, j] * innov[j]
        x[r] += acc
    for r in range(m2):
        for c in range(m2):
            m1[r, c] = pp[r, c]
    for r in range(m2):
        for c in range(m2):
            acc = 0.0
            for j in range(n):
                acc += k[r, j] * pp[j, c]
            m1[r, c] -= acc
    for r in range(m2):
        for c in range(m2):
            acc = 0.0
            kk = 0.0
            for j in range(n):
                acc += m1[r, j] * k[c, j]
                kk += k[r, j] * k[c, j]
            p[r, c] = m1[r, c] - acc + r_var * kk


@jit
def disturbance_run(m: np.ndarray, u: np.ndarray, z: np.ndarray, p0: np.ndarray, dt: float, torque_noise: float,
                    q_walk: float, r_var: float) -> np.ndarray:
    """The disturbance filter over a whole log: m (N, n, n) inertia, u (N, n) = tau_m - bias, z (N, n) = q_dot.

    Starts at x = [z[0], 0] with covariance p0; returns tau_ext estimates (N, n) (zero at sample 0).
    """
    count, n = z.shape
    x = np.zeros(2 * n)
    x[:n] = z[0]
    p = p0.copy()
    out = np.zeros((count, n))
    m2 = 2 * n  # the step's scratch, allocated once for the whole log (disturbance_step allocates it per call)
    g, w1, s, w2, si = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    fp, pp, m1, k_gain, innov = np.empty((m2, m2)), np.empty((m2, m2)), np.empty((m2, m2)), np.empty((m2, n)), np.empty(n)
    for k in range(1, count):
        disturbance_step_into(x, p, m[k - 1], u[k - 1], z[k], dt, torque_noise, q_walk, r_var, g, w1, fp, pp, s, w2,
                              si, k_gain, innov, m1)
        out[k] = x[n:]
    return out


@jit(inline="always")
def _matmul_into(a: np.ndarray, b: np.ndarray, out: np.ndarray, b_transposed: bool) -> None:
    """``out = a @ b`` (or ``a @ b.T``) with :func:`_matmul`'s arithmetic (the same order, zeros of ``a``
    skipped), into ``out``: no allocation."""
    rows, inner = a.shape
    cols = out.shape[1]
    for i in range(rows):
        for j in range(cols):
            out[i, j] = 0.0
    for i in range(rows):
        for k in range(inner):
            aik = a[i, k]
            if aik != 0.0:
                for j in range(cols):
                    out[i, j] += aik * (b[j, k] if b_transposed else b[k, j])


@jit
def kinematic_run(meas: np.ndarray, x0: np.ndarray, p0: np.ndarray, f: np.ndarray, q: np.ndarray, h: np.ndarray,
                  r: np.ndarray) -> np.ndarray:
    """The constant-acceleration filter over a log: meas (N, 2n) interleaved (q_i, q_dot_i); returns the
    filtered states (N, 3n) interleaved (q_i, q_dot_i, q_ddot_i).

    Each step is :func:`kf_step`'s arithmetic (zero input) on scratch allocated once for the whole log.  The
    covariance recursion does not depend on the data: once P returns bit for bit to its value of one or two steps
    before (a fixed point, or the two-step cycle rounding settles into; seen after ~150 steps), every later gain
    repeats with that period, and the steps after it apply the stored gains (the same numbers in the same order:
    the same bits, tests) without the covariance's matrix products.
    """
    count = meas.shape[0]
    m, l = x0.size, h.shape[0]
    out = np.zeros((count, m))
    x = x0.copy()
    p = p0.copy()
    out[0] = x
    xp, y = np.empty(m), np.empty(l)
    fp, pp, ikh, w, pn = np.empty((m, m)), np.empty((m, m)), np.empty((m, m)), np.empty((m, m)), np.empty((m, m))
    pht, gr = np.empty((m, l)), np.empty((m, l))
    s = np.empty((l, l))
    gains = np.empty((3, m, l))  # the gains of the last three steps (a ring), then the period's
    p1, p2 = np.empty((m, m)), np.empty((m, m))  # P one and two steps before
    period = 0
    for step in range(1, count):
        z = meas[step]
        for i in range(m):  # xp = F x + 0
            acc = 0.0
            for k in range(m):
                acc += f[i, k] * x[k]
            xp[i] = acc + 0.0
        slot = step % 3
        if period == 0:
            gain = gains[slot]
            _matmul_into(f, p, fp, False)
            _matmul_into(fp, f, pp, True)
            for i in range(m):
                for j in range(m):
                    pp[i, j] += q[i, j]
            _matmul_into(pp, h, pht, True)
            _matmul_into(h, pht, s, False)
            for i in range(l):
                for j in range(l):
                    s[i, j] += r[i, j]
            _matmul_into(pht, np.linalg.inv(s), gain, False)
        else:
            gain = gains[(step - period) % 3] if period == 2 else gains[(step - 1) % 3]
            gains[slot] = gain
        for i in range(l):
            acc = 0.0
            for k in range(m):
                acc += h[i, k] * xp[k]
            y[i] = z[i] - acc
        for i in range(m):
            acc = 0.0
            for k in range(l):
                acc += gain[i, k] * y[k]
            x[i] = xp[i] + acc
        out[step] = x
        if period != 0:
            continue
        _matmul_into(gain, h, ikh, False)
        for i in range(m):
            for j in range(m):
                ikh[i, j] = (1.0 if i == j else 0.0) - ikh[i, j]
        _matmul_into(ikh, pp, w, False)
        _matmul_into(w, ikh, pn, True)
        _matmul_into(gain, r, gr, False)
        p2[:, :] = p1
        p1[:, :] = p
        _matmul_into(gr, gain, p, True)
        same1 = step >= 2
        same2 = step >= 3
        for i in range(m):
            for j in range(m):
                p[i, j] = pn[i, j] + p[i, j]
                same1 = same1 and p[i, j] == p1[i, j]
                same2 = same2 and p[i, j] == p2[i, j]
        # P after this step equals P after the step before (or two before): the next gain is this step's (or the
        # step before's), and so on with that period
        if same1:
            period = 1
        elif same2:
            period = 2
    return out


HEAD = 10
"""Row 0 of the compiled step's state: dt, started, load friction on, its smoothing, n, the model's scratch length,
the torque noise, the velocity variance, the random-walk variance, the packed model's length."""

STEP_SIGNATURES = ("int64(float64[:, ::1], float64[::1], float64[::1], float64[::1], float64[::1])",)


def _rows(n: int) -> dict[str, int]:
    """First row of each block of the step's 2-D state (a matrix is a block of rows: a view, no reshape)."""
    m2 = 2 * n
    sizes = [("head", 1), ("x", 1), ("p", m2), ("m_prev", n), ("vectors", 1), ("x_new", 1), ("p_new", m2), ("g", n),
             ("w1", n), ("s", n), ("w2", n), ("si", n), ("fp", m2), ("pp", m2), ("m1", m2), ("k", m2), ("work", 1),
             ("packed", 1)]
    out, row = {}, 0
    for name, size in sizes:
        out[name] = row
        row += size
    out["total"] = row
    return out


@jit
def disturbance_stream_step(state: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray) -> int:
    """One streaming step of the disturbance filter (the arithmetic of :meth:`KalmanEstimator._update_disturbance`
    with the numba engine): status 0 done, 1/2 a non-finite input/estimate (state unchanged), 3 a vector without n
    entries, 4 the first sample (the caller sets x and P, marks state[0, 1] = -1 and calls again).

    ``state`` is 2-D, its blocks of rows in the order of :func:`_rows`: the header, x (2n), P (2n x 2n), M of the
    previous sample (n x n), a row of vectors (u = tau_m - bias of the previous sample, the load coefficients, the
    transmitted torque, the bias, M flat, the innovation), then the filter's scratch, the model's scratch, the
    packed model.
    """
    n = out.shape[0]
    if q.shape[0] != n or qd.shape[0] != n or tau.shape[0] != n:
        return 3
    for i in range(n):
        if not (math.isfinite(q[i]) and math.isfinite(qd[i]) and math.isfinite(tau[i])):
            return 1
    head = state[0]
    if head[1] == 0.0:
        return 4
    m2 = 2 * n
    r = 1
    x = state[r, :m2]
    r += 1
    p = state[r:r + m2, :m2]
    r += m2
    m_prev = state[r:r + n, :n]
    r += n
    vec = state[r]
    u_prev, load, tau_t, bias = vec[0:n], vec[n:2 * n], vec[2 * n:3 * n], vec[3 * n:4 * n]
    m_flat, innov = vec[4 * n:4 * n + n * n], vec[4 * n + n * n:5 * n + n * n]
    r += 1
    x_new = state[r, :m2]
    r += 1
    p_new = state[r:r + m2, :m2]
    r += m2
    g = state[r:r + n, :n]
    w1 = state[r + n:r + 2 * n, :n]
    s = state[r + 2 * n:r + 3 * n, :n]
    w2 = state[r + 3 * n:r + 4 * n, :n]
    si = state[r + 4 * n:r + 5 * n, :n]
    r += 5 * n
    fp = state[r:r + m2, :m2]
    pp = state[r + m2:r + 2 * m2, :m2]
    m1 = state[r + 2 * m2:r + 3 * m2, :m2]
    k = state[r + 3 * m2:r + 4 * m2, :n]
    r += 4 * m2
    work = state[r, :int(head[5])]
    packed = state[r + 1, :int(head[9])]
    if head[1] > 0.0:
        for i in range(m2):
            x_new[i] = x[i]
            for j in range(m2):
                p_new[i, j] = p[i, j]
        disturbance_step_into(x_new, p_new, m_prev, u_prev, qd, head[0], head[6], head[8], head[7], g, w1, fp, pp, s,
                              w2, si, k, innov, m1)
        for i in range(m2):
            if not math.isfinite(x_new[i]):
                return 2
        for i in range(m2):
            x[i] = x_new[i]
            for j in range(m2):
                p[i, j] = p_new[i, j]
    if head[2] != 0.0:  # the model's load-dependent friction (JointFriction.transmitted)
        for i in range(n):
            tau_t[i] = tau[i] - load[i] * abs(tau[i]) * math.tanh(qd[i] / head[3])
    else:
        for i in range(n):
            tau_t[i] = tau[i]
    model_mass_and_bias(packed, q, qd, work, m_flat, bias)
    for i in range(n):
        u_prev[i] = tau_t[i] - bias[i]
        out[i] = x[n + i]
        for j in range(n):
            m_prev[i, j] = m_flat[n * i + j]
    head[1] = 1.0
    return 0


class KalmanEstimator(Estimator):
    """Kalman-filtered external torque (see the module docstring for the two designs).

    Parameters
    ----------
    design : str
        ``"disturbance"`` or ``"kinematic"``.
    velocity_noise : float
        Standard deviation of the measured joint velocities, rad/s (the realistic preset: 2e-4).
    position_noise : float
        Standard deviation of the measured joint positions, rad (kinematic design; a 20-bit encoder's
        quantization is 1.7e-6 rad rms).
    torque_noise : float
        Standard deviation of the unmodelled joint torque per sample (motor-torque noise, friction,
        model error), N m (disturbance design).
    disturbance_rate : float
        Random-walk intensity of tau_ext, N m / sqrt(s) (disturbance design): larger follows contacts
        faster and lets more noise through.
    jerk_noise : float
        Spectral density of the white jerk, (rad/s^3)^2 s (kinematic design).
    engine : str
        ``"numba"`` (compiled) or ``"filterpy"`` (the reference).
    """

    id = "kalman"
    needs = frozenset({"q", "qd", "tau_m"})
    method = "Kalman filter with τ_ext as an augmented random-walk state"

    @classmethod
    def method_for(cls, params: dict[str, Any]) -> str:
        """The kinematic design is another method: a (q, q̇, q̈) filter, then Eq. 3."""
        if params.get("design") == "kinematic":
            return "Kinematic Kalman filter of q, q̇, q̈, then Eq. 3"
        return cls.method
    output = "joint_torque"

    def __init__(
        self,
        design: str = "disturbance",
        velocity_noise: float = 2e-4,
        position_noise: float = 2e-6,
        torque_noise: float = 0.05,
        disturbance_rate: float = 5.0,
        jerk_noise: float = 1e6,
        engine: str = "numba",
    ) -> None:
        self.design = design
        self.velocity_noise = velocity_noise
        self.position_noise = position_noise
        self.torque_noise = torque_noise
        self.disturbance_rate = disturbance_rate
        self.jerk_noise = jerk_noise
        self.engine = engine

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        if self.design not in DESIGNS:
            raise ValueError(f"kalman: unknown design {self.design!r}; known: {', '.join(DESIGNS)}")
        if self.engine not in ENGINES:
            raise ValueError(f"kalman: unknown engine {self.engine!r}; known: {', '.join(ENGINES)}")
        for name in ("velocity_noise", "position_noise", "torque_noise", "disturbance_rate", "jerk_noise"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"kalman: {name} must be positive, got {value!r}")
        n, dt = self.model_.n_joints, self.dt_
        self._q_walk = self.disturbance_rate**2 * dt
        if self.design == "disturbance":
            self._h = np.hstack([np.eye(n), np.zeros((n, n))])
            self._r = self.velocity_noise**2 * np.eye(n)
        else:
            from filterpy.common import Q_discrete_white_noise

            block = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
            self._f = np.kron(np.eye(n), block)
            self._h = np.kron(np.eye(n), np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
            self._r = np.kron(np.eye(n), np.diag([self.position_noise**2, self.velocity_noise**2]))
            self._q = np.kron(np.eye(n), Q_discrete_white_noise(dim=3, dt=dt, var=self.jerk_noise * dt))
            self._p0 = np.kron(np.eye(n), np.diag([self.position_noise**2, self.velocity_noise**2, 1e2]))
        self._started = False
        self._x = np.zeros(0)
        self._p = np.zeros((0, 0))
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self.kf_ = self._filterpy() if self.engine == "filterpy" else None
        kernel = (self.model_.step_kernel() if self.design == "disturbance" and self.engine == "numba"
                  and self._own_update(KalmanEstimator, "_update_disturbance") else None)
        if kernel is not None:  # streaming runs compiled (Estimator.update); _update stays the reference
            packed, nw = kernel
            friction = self.model_.friction
            rows = _rows(n)
            width = max(HEAD, 2 * n, 5 * n + n * n, nw, packed.size)
            state = np.zeros((rows["total"], width))
            state[0] = 0.0
            state[0, :HEAD] = [dt, 0.0, float(friction.load_active), float(friction.smoothing), float(n), float(nw),
                               float(self.torque_noise), float(self.velocity_noise) ** 2, self._q_walk,
                               float(packed.size)]
            if friction.load_active:
                state[rows["vectors"], n:2 * n] = friction.load
            state[rows["packed"], :packed.size] = packed
            self._step_state = state
            self._step_out = np.zeros(n)
            self._step_factory = _kalman_step

    def _step_start(self, sample: Sample) -> None:
        """The first sample of the compiled step: x = [q_dot, 0] and the steady-state covariance at q."""
        q, qd, _ = self._step_inputs(sample)
        n = self.model_.n_joints
        rows = _rows(n)
        state = self._step_state
        state[rows["x"], :n] = qd
        state[rows["x"], n:2 * n] = 0.0
        state[rows["p"]:rows["p"] + 2 * n, :2 * n] = self._steady_covariance(q)
        state[0, 1] = -1.0

    def _filterpy(self):  # type: ignore[no-untyped-def]
        from filterpy.kalman import KalmanFilter

        n = self.model_.n_joints
        if self.design == "disturbance":
            kf = KalmanFilter(dim_x=2 * n, dim_z=n, dim_u=n)
        else:
            kf = KalmanFilter(dim_x=3 * n, dim_z=2 * n)
            kf.F, kf.Q, kf.P = self._f.copy(), self._q.copy(), self._p0.copy()
        kf.H, kf.R = self._h.copy(), self._r.copy()
        return kf

    # ---------------------------------------------------------------- streaming
    def _update(self, sample: Sample) -> np.ndarray:
        self._check_sample(sample)
        if self.design == "disturbance":
            return self._update_disturbance(sample)
        return self._update_kinematic(sample)

    def _update_disturbance(self, sample: Sample) -> np.ndarray:
        n, dt = self.model_.n_joints, self.dt_
        q = np.asarray(sample.q, dtype=float)
        qd = np.asarray(sample.qd, dtype=float)
        m, bias = self.model_.mass_and_bias(q, qd)
        if not self._started:
            self._x = np.concatenate([qd, np.zeros(n)])
            self._p = self._steady_covariance(q)
            self._started = True
            if self.kf_ is not None:
                self.kf_.x, self.kf_.P = self._x.copy(), self._p.copy()
        else:
            m_prev, u_prev = self._prev  # type: ignore[misc]
            if self.kf_ is None:
                disturbance_step(self._x, self._p, m_prev, u_prev, np.ascontiguousarray(qd, dtype=float), dt,
                                 float(self.torque_noise), self._q_walk, float(self.velocity_noise) ** 2)
                self._prev = (np.ascontiguousarray(m), np.asarray(sample.tau_m, dtype=float) - bias)
                return self._x[n:].copy()
            else:
                kf = self.kf_
                m_inv = np.linalg.inv(m_prev)
                kf.F = np.block([[np.eye(n), dt * m_inv], [np.zeros((n, n)), np.eye(n)]])
                kf.B = np.vstack([dt * m_inv, np.zeros((n, n))])
                g_tau = dt * m_inv * self.torque_noise
                kf.Q = np.block([[g_tau @ g_tau.T, np.zeros((n, n))], [np.zeros((n, n)), self._q_walk * np.eye(n)]])
                kf.predict(u=u_prev)
                kf.update(qd)
                self._x = np.asarray(kf.x, dtype=float).reshape(2 * n)
        self._prev = (np.ascontiguousarray(m), np.asarray(sample.tau_m, dtype=float) - bias)
        return self._x[n:].copy()

    def _update_kinematic(self, sample: Sample) -> np.ndarray:
        n = self.model_.n_joints
        z = np.empty(2 * n)
        z[0::2] = sample.q
        z[1::2] = sample.qd
        if not self._started:
            self._x = np.zeros(3 * n)
            self._x[0::3] = sample.q
            self._x[1::3] = sample.qd
            self._p = self._p0.copy()
            self._started = True
            if self.kf_ is not None:
                self.kf_.x = self._x.copy()
        elif self.kf_ is None:
            self._x, self._p = kf_step(self._x, self._p, self._f, np.zeros(3 * n), self._q, self._h, self._r, z)
        else:
            self.kf_.predict()
            self.kf_.update(z)
            self._x = np.asarray(self.kf_.x, dtype=float).reshape(3 * n)
        x = self._x
        return self.model_.inverse_dynamics(x[0::3].copy(), x[1::3].copy(), x[2::3].copy()) - sample.tau_m

    # -------------------------------------------------------------------- batch
    def _run(self, log: Log) -> np.ndarray:
        if self.engine == "filterpy":
            return super()._run(log)
        n = self.model_.n_joints
        if self.design == "disturbance":
            m, bias = self.model_.mass_and_bias(log.q, log.qd)
            u = log.tau_m - bias
            p0 = self._steady_covariance(np.asarray(log.q[0], dtype=float))
            return disturbance_run(np.ascontiguousarray(m), np.ascontiguousarray(u), np.ascontiguousarray(log.qd), p0,
                                   self.dt_, float(self.torque_noise), self._q_walk, float(self.velocity_noise) ** 2)
        meas = np.empty((log.n_samples, 2 * n))
        meas[:, 0::2] = log.q
        meas[:, 1::2] = log.qd
        x0 = np.zeros(3 * n)
        x0[0::3] = log.q[0]
        x0[1::3] = log.qd[0]
        states = kinematic_run(meas, x0, self._p0, self._f, self._q, self._h, self._r)
        q_f, qd_f, qdd_f = (np.ascontiguousarray(states[:, i::3]) for i in range(3))
        return self.model_.inverse_dynamics(q_f, qd_f, qdd_f) - log.tau_m

    # -------------------------------------------------------------- steady state
    def _lti_matrices(self, q: np.ndarray | None) -> tuple[np.ndarray, ...]:
        n, dt = self.model_.n_joints, self.dt_
        if self.design == "kinematic":
            return self._f, self._h, self._q, self._r
        q = np.zeros(n) if q is None else np.asarray(q, dtype=float)
        m_inv = np.linalg.inv(self.model_.mass_matrix(q))
        f = np.block([[np.eye(n), dt * m_inv], [np.zeros((n, n)), np.eye(n)]])
        g_tau = dt * m_inv * self.torque_noise
        qn = np.block([[g_tau @ g_tau.T, np.zeros((n, n))], [np.zeros((n, n)), self._q_walk * np.eye(n)]])
        return f, self._h, qn, self._r

    def _steady_state(self, q: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Steady-state filter-form gain K and posterior covariance at pose ``q`` (one DARE solve)."""
        import scipy.linalg

        self._require_reset()
        f, h, qn, r = self._lti_matrices(q)
        p_pred = scipy.linalg.solve_discrete_are(f.T, h.T, qn, r)
        gain = p_pred @ h.T @ np.linalg.inv(h @ p_pred @ h.T + r)
        return gain, (np.eye(f.shape[0]) - gain @ h) @ p_pred

    def _steady_covariance(self, q: np.ndarray) -> np.ndarray:
        """Posterior covariance of the steady-state filter at pose ``q``: the filter starts as if it had
        been running (a large initial tau_ext variance books the first velocity noise as torque: measured
        up to 10 N m at start-up on the realistic preset)."""
        return np.ascontiguousarray(self._steady_state(q)[1])

    def steady_state_gain(self, q: np.ndarray | None = None) -> np.ndarray:
        """Steady-state filter-form Kalman gain (filterpy's K, not python-control's predictor gain).

        For the disturbance design the system is time-varying; the gain is computed for the inertia at
        pose ``q`` (default: all joints at zero).
        """
        return self._steady_state(q)[0]

    def residual_matrices(self, q: np.ndarray | None = None) -> tuple[np.ndarray, ...] | None:
        """tau_ext -> estimate, for the steady-state disturbance filter at pose ``q`` (linearized).

        In error coordinates, state [e, tau_hat] with e = v - v_hat the velocity error after the update
        and G = dt M^-1: the innovation is nu = e + G (tau_ext - tau_hat), and with the gain split as
        K = [K_v; K_t], e+ = (I - K_v) nu and tau_hat+ = tau_hat + K_t nu (the known inputs cancel).
        Returns None for the kinematic design, whose residual is not linear in tau_ext.
        """
        self._require_reset()
        if self.design != "disturbance":
            return None
        n = self.model_.n_joints
        f, _, _, _ = self._lti_matrices(q)
        gain = self.steady_state_gain(q)
        k_v, k_t = gain[:n], gain[n:]
        g_ext = f[:n, n:]
        eye = np.eye(n)
        a = np.block([[eye - k_v, -(eye - k_v) @ g_ext], [k_t, eye - k_t @ g_ext]])
        b = np.vstack([(eye - k_v) @ g_ext, k_t @ g_ext])
        c = np.hstack([np.zeros((n, n)), eye])
        return a, b, c, np.zeros((n, n))


def _kalman_step() -> Any:
    """The compiled step, sealed on the first streaming update."""
    return seal(disturbance_stream_step, STEP_SIGNATURES)
