"""The compiled streaming steps of ``momentum`` and ``direct`` (issue 25), imported on their first streaming update.

Each is ``step(state, q, qd, [qdd,] tau, out) -> status`` over one preallocated state array that holds the
hyperparameters, the history, the scratch and the packed model (:meth:`impactid.model.base.RobotModel.step_kernel`),
and reproduces its estimator's Python ``_update`` (tests/test_streaming_steps.py).  The Kalman filter's step lives
beside its kernels in :mod:`impactid.estimators.kalman`.
"""

from __future__ import annotations

import math

import numpy as np

from impactid.model.kernels import model_inverse_dynamics
from impactid.util.jit import jit

HEAD = 8
"""The compiled step's state array: [dt, started, load friction on, its smoothing, n, scratch length, 0, 0], then
n entries each of the pole, the input gain, the load coefficients, the previous q, q_dot and torque, the residual,
and scratch (q_ddot, inverse dynamics, transmitted torque), then the model's scratch and the packed model."""


@jit
def semi_implicit_step(state: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray) -> int:
    """One streaming step of the semi-implicit observer (the arithmetic of :meth:`MomentumObserver._update`).

    Writes the residual into ``out`` and returns 0; returns 1 (a non-finite input) or 2 (a non-finite residual)
    without changing the state, 3 when a vector does not have n entries.
    """
    n = out.shape[0]
    if q.shape[0] != n or qd.shape[0] != n or tau.shape[0] != n:
        return 3
    for i in range(n):
        if not (math.isfinite(q[i]) and math.isfinite(qd[i]) and math.isfinite(tau[i])):
            return 1
    h = HEAD
    dt = state[0]
    nw = int(state[5])
    pole, gain, load = state[h:h + n], state[h + n:h + 2 * n], state[h + 2 * n:h + 3 * n]
    q_prev, qd_prev, tau_prev = state[h + 3 * n:h + 4 * n], state[h + 4 * n:h + 5 * n], state[h + 5 * n:h + 6 * n]
    r, qdd, idv, tau_t = state[h + 6 * n:h + 7 * n], state[h + 7 * n:h + 8 * n], state[h + 8 * n:h + 9 * n], \
        state[h + 9 * n:h + 10 * n]
    work = state[h + 10 * n:h + 10 * n + nw]
    packed = state[h + 10 * n + nw:]
    if state[2] != 0.0:  # the model's load-dependent friction (JointFriction.transmitted)
        for i in range(n):
            tau_t[i] = tau[i] - load[i] * abs(tau[i]) * math.tanh(qd[i] / state[3])
    else:
        for i in range(n):
            tau_t[i] = tau[i]
    if state[1] != 0.0:
        for i in range(n):
            qdd[i] = (qd[i] - qd_prev[i]) / dt
        model_inverse_dynamics(packed, q_prev, qd_prev, qdd, work, idv)
        for i in range(n):
            value = pole[i] * r[i] + gain[i] * (dt * (idv[i] - tau_prev[i]))
            if not math.isfinite(value):
                return 2
            out[i] = value
        for i in range(n):
            r[i] = out[i]
    else:
        for i in range(n):
            out[i] = r[i]
    for i in range(n):
        q_prev[i] = q[i]
        qd_prev[i] = qd[i]
        tau_prev[i] = tau_t[i]
    state[1] = 1.0
    return 0



DIRECT_HEAD = 8
"""The compiled step's state: [dt, started, load friction on, its smoothing, n, the model's scratch length, 0, 0],
then n entries each of the load coefficients, the previous q_dot, and scratch (q_ddot, inverse dynamics,
transmitted torque), then the model's scratch and the packed model."""

DIRECT_SIGNATURES = ("int64(float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], float64[::1])",)
NO_QDD = np.zeros(0)
"""What the step takes for "no measured acceleration" (it then differentiates q_dot)."""


@jit
def direct_step(state: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray,
                out: np.ndarray) -> int:
    """One streaming step of Eq. (3) (the arithmetic of :meth:`DirectEstimator._update` without a filter): status 0
    done, 1/2 a non-finite input/residual (state unchanged), 3 a vector without n entries (``qdd`` may be empty)."""
    n = out.shape[0]
    measured = qdd.shape[0] == n
    if q.shape[0] != n or qd.shape[0] != n or tau.shape[0] != n or not (measured or qdd.shape[0] == 0):
        return 3
    for i in range(n):
        if not (math.isfinite(q[i]) and math.isfinite(qd[i]) and math.isfinite(tau[i])):
            return 1
        if measured and not math.isfinite(qdd[i]):
            return 1
    h = DIRECT_HEAD
    dt = state[0]
    nw = int(state[5])
    load, qd_prev, acc = state[h:h + n], state[h + n:h + 2 * n], state[h + 2 * n:h + 3 * n]
    idv, tau_t = state[h + 3 * n:h + 4 * n], state[h + 4 * n:h + 5 * n]
    work = state[h + 5 * n:h + 5 * n + nw]
    packed = state[h + 5 * n + nw:]
    for i in range(n):
        if measured:
            acc[i] = qdd[i]
        elif state[1] != 0.0:
            acc[i] = (qd[i] - qd_prev[i]) / dt
        else:
            acc[i] = 0.0
    model_inverse_dynamics(packed, q, qd, acc, work, idv)
    if state[2] != 0.0:  # the model's load-dependent friction (JointFriction.transmitted)
        for i in range(n):
            tau_t[i] = tau[i] - load[i] * abs(tau[i]) * math.tanh(qd[i] / state[3])
    else:
        for i in range(n):
            tau_t[i] = tau[i]
    for i in range(n):
        value = idv[i] - tau_t[i]
        if not math.isfinite(value):
            return 2
        out[i] = value
    for i in range(n):
        qd_prev[i] = qd[i]
    state[1] = 1.0
    return 0
