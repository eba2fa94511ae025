"""``momentum``: De Luca's generalized-momentum observer.

With p = M(q) q_dot the dynamics give p_dot = tau_m + C^T(q, q_dot) q_dot - g(q) + tau_ext, so

    r(t) = K [ p(t) - p(0) - int_0^t (tau_m + C^T q_dot - g + r) ds ]

obeys r_dot = K (tau_ext - r): each joint's residual is a first-order low-pass of its external
torque, and no acceleration is needed.

Discretization (the ``discretization`` hyperparameter).  Forward Euler on the integral leaves a bias
of about (K dt / 2) |p_dot|, several N m at 1 kHz in fast motion.  Two careful forms are offered; both
integrate the motor torque exactly as the digital controller holds it (zero-order hold):

``"semi-implicit"`` (default)
    The exact momentum balance of one step of a semi-implicit Euler integrator (q_dot first, then q;
    PyBullet's plant advances this way):

        p[k] - p[k-1] = dt (tau_m[k-1] + tau_ext[k-1] - C q_dot[k-1] - g[k-1]) + (M[k] - M[k-1]) q_dot[k]

    whose continuous limit is the equation above (the last term is the Mdot q_dot that turns C q_dot
    into -C^T q_dot).  The residual is then the exact zero-order-hold discretization of K / (s + K):
    r[k] = e^(-K dt) r[k-1] + (1 - e^(-K dt)) tau_ext[k-1], exact on the plant (measured: 1e-9 N m
    against the filtered truth).  On a continuous plant it is first-order accurate.
``"trapezoidal"``
    C^T q_dot - g and r integrated with the trapezoidal rule (second-order on a continuous plant):
    (1 + a) r[k] = (1 - a) r[k-1] + K dY[k], a = K dt / 2,
    dY[k] = p[k] - p[k-1] - dt tau_m[k-1] - dt/2 (w[k-1] + w[k]), w = C^T q_dot - g.
    On the PyBullet plant it sees the integrator's own first-order error: 0.01-0.04 N m in free
    motion on the paper's trajectories.

The semi-implicit increment is one inverse-dynamics call: dY[k] = dt (ID(q[k-1], q_dot[k-1],
(q_dot[k] - q_dot[k-1]) / dt) - tau_m[k-1]), the direct residual with the acceleration of the step, so
the observer costs one rnea per sample on any robot.  The batch form evaluates the increments
vectorized over the log (in chunks, so memory stays bounded on long logs) and runs the recursion with
a blocked first-order recursion on numpy (:func:`impactid.util.signals.first_order`, equal to
``scipy.signal.lfilter``); streaming runs the recursion sample by sample.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from impactid.estimators.base import Estimator
from impactid.io.log import Log, Sample
from impactid.util.signals import first_order

DISCRETIZATIONS = ("semi-implicit", "trapezoidal")
CHUNK = 65536
"""Samples per chunk of the batch increments."""


class MomentumObserver(Estimator):
    """Generalized-momentum observer (De Luca 2006) with a per-joint gain.

    Parameters
    ----------
    gain : float or sequence of float
        Observer gain K in 1/s, one value for all joints or one per joint.  The residual follows
        tau_ext with time constant 1/K.
    discretization : str
        ``"semi-implicit"`` or ``"trapezoidal"`` (see the module docstring).
    torque : str
        The measured torque the balance uses: ``"tau_m"`` (the motor torques, from the currents) or
        ``"tau_j"`` (a joint-torque sensor's, beside the currents in a log with sensing redundancy).
    """

    id = "momentum"
    needs = frozenset({"q", "qd", "tau_m"})
    method = "Generalized momentum observer (De Luca 2006), Cᵀq̇, no q̈ needed"
    output = "joint_torque"

    def __init__(self, gain: float | tuple[float, ...] = 100.0, discretization: str = "semi-implicit",
                 torque: str = "tau_m") -> None:
        self.gain = gain
        self.discretization = discretization
        self.torque = torque

    @classmethod
    def method_for(cls, params: dict[str, object]) -> str:
        """The method text, naming the joint-torque sensors when the balance uses them."""
        if params.get("torque") == "tau_j":
            return cls.method + ", on the joint-torque sensors"
        return cls.method

    def _torque_of(self, sample: Sample) -> np.ndarray:
        if self.torque == "tau_j":
            if sample.tau_j is None:
                raise ValueError("momentum: torque='tau_j' but the sample has no joint-torque sensor reading")
            return np.array(sample.tau_j, dtype=float)
        return np.array(sample.tau_m, dtype=float)

    def _torques(self, log: Log) -> np.ndarray:
        if self.torque == "tau_j":
            if log.tau_j is None:
                raise ValueError("momentum: torque='tau_j' but the log has no joint-torque sensors (tau_j)")
            return log.tau_j
        return log.tau_m

    def _reset_state(self) -> None:
        n = self.model_.n_joints
        try:
            k = np.broadcast_to(np.asarray(self.gain, dtype=float), (n,)).copy()
        except (TypeError, ValueError):
            raise ValueError(f"momentum: gain must be one positive number or {n}, got {self.gain!r}") from None
        if not np.all(np.isfinite(k)) or np.any(k <= 0):
            raise ValueError(f"momentum: gain must be positive, got {self.gain!r}")
        if self.torque not in ("tau_m", "tau_j"):
            raise ValueError(f"momentum: torque must be 'tau_m' or 'tau_j', got {self.torque!r}")
        if self.discretization not in DISCRETIZATIONS:
            raise ValueError(
                f"momentum: unknown discretization {self.discretization!r}; known: {', '.join(DISCRETIZATIONS)}"
            )
        self.gain_ = k
        if self.discretization == "semi-implicit":
            self._pole = np.exp(-k * self.dt_)
            self._input_gain = (1.0 - self._pole) / self.dt_
        else:
            a = k * self.dt_ / 2.0
            self._pole = (1.0 - a) / (1.0 + a)
            self._input_gain = k / (1.0 + a)
        self._prev: tuple[np.ndarray, ...] | None = None
        self._r = np.zeros(n)
        kernel = self.model_.step_kernel() if self.discretization == "semi-implicit" and self._own_update(MomentumObserver) else None
        if kernel is not None:  # streaming runs compiled (Estimator.update); _update stays the reference
            packed, nw = kernel
            friction = self.model_.friction
            load_on = self.torque == "tau_m" and friction.load_active  # the load term acts on the motor torque
            head = [self.dt_, 0.0, float(load_on), float(friction.smoothing), float(n), float(nw), 0.0, 0.0]  # steps.HEAD
            load = np.asarray(friction.load, dtype=float) if load_on else np.zeros(n)
            self._step_state = np.concatenate([head, self._pole, self._input_gain, load, np.zeros(7 * n + nw),
                                               packed])
            self._step_out = np.zeros(n)
            self._step_torque = self.torque
            self._step_factory = _momentum_step

    # ---------------------------------------------------------------- streaming
    def _update(self, sample: Sample) -> np.ndarray:
        dt, model = self.dt_, self.model_
        qd = np.array(sample.qd, dtype=float)
        tau = self._torque_of(sample)
        if self.discretization == "semi-implicit":
            if self._prev is not None:
                q_prev, qd_prev, tau_prev = self._prev
                dy = dt * (model.inverse_dynamics(q_prev, qd_prev, (qd - qd_prev) / dt) - tau_prev)
                self._r = self._pole * self._r + self._input_gain * dy
            self._prev = (np.array(sample.q, dtype=float), qd, tau)
        else:
            p, w = model.momentum_input(np.asarray(sample.q, dtype=float), qd)
            if self._prev is not None:
                p_prev, w_prev, tau_prev = self._prev
                dy = p - p_prev - dt * tau_prev - 0.5 * dt * (w_prev + w)
                self._r = self._pole * self._r + self._input_gain * dy
            self._prev = (p, w, tau)
        return self._r.copy()

    # -------------------------------------------------------------------- batch
    def increments(self, log: Log) -> np.ndarray:
        """The known-input-free momentum increments dY (N, n); dY[0] = 0.  dY[k] ~ dt tau_ext[k-1]."""
        model, dt = self.model_, self.dt_
        torques = self._torques(log)
        dy = np.zeros(log.q.shape)
        for start in range(1, log.n_samples, CHUNK):
            stop = min(start + CHUNK, log.n_samples)
            prev = slice(start - 1, stop - 1)
            if self.discretization == "semi-implicit":
                qdd = (log.qd[start:stop] - log.qd[prev]) / dt
                dy[start:stop] = dt * (model.inverse_dynamics(log.q[prev], log.qd[prev], qdd) - torques[prev])
            else:
                span = slice(start - 1, stop)
                p, w = model.momentum_input(log.q[span], log.qd[span])
                dy[start:stop] = np.diff(p, axis=0) - dt * torques[prev] - 0.5 * dt * (w[1:] + w[:-1])
        return dy

    def _run(self, log: Log) -> np.ndarray:
        dy = self.increments(log)
        return first_order(dy, self._pole, self._input_gain, out=dy)

    def residual_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """tau_ext -> r, per joint, for a torque held over each period (diagonal, discrete time).

        semi-implicit: (1 - e^(-K dt)) / (z - e^(-K dt)); trapezoidal: K dt / ((1 + a) z - (1 - a)).
        """
        self._require_reset()
        n = self.model_.n_joints
        return (np.diag(self._pole), np.eye(n), np.diag(self._input_gain * self.dt_), np.zeros((n, n)))


def _momentum_step() -> Any:
    """The compiled step, imported and sealed on the first streaming update (the batch path never loads numba)."""
    from impactid.estimators.steps import semi_implicit_step
    from impactid.util.jit import seal

    return seal(semi_implicit_step)
