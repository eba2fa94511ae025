"""``direct``: the paper's Eq. (3), tau_ext = M(q) q_ddot + C(q, q_dot) q_dot + g(q) - tau_m."""

from __future__ import annotations

from typing import Any

import numpy as np

from impactid.estimators.base import Estimator, as_step_vector
from impactid.io.log import Log, Sample

NO_QDD = np.zeros(0)
"""What the compiled step takes for "no measured acceleration" (it then differentiates q_dot)."""

CHUNK = 65536
"""Samples per chunk of the batch inverse dynamics."""


class DirectEstimator(Estimator):
    """Direct estimation by inverse dynamics (Eq. 3).

    Uses the measured acceleration when the log has it; otherwise differentiates the measured
    velocity with a backward difference, (q_dot[k] - q_dot[k-1]) / dt (causal; zero at the first
    sample).  Noise in q_dot is then amplified by 1/dt, which is what this estimator shows on
    realistic sensors.  An optional Butterworth low-pass on the residual trades that noise for lag.

    Parameters
    ----------
    cutoff_hz : float or None
        Cut-off of the low-pass filter applied to the residual, in Hz; None for no filter.
    filter_order : int
        Order of the Butterworth filter.
    """

    id = "direct"
    needs = frozenset({"q", "qd", "tau_m"})
    uses = frozenset({"qdd"})
    method = "Direct estimation (Eq. 3, inverse dynamics with measured or differentiated q̈)"
    output = "joint_torque"

    def __init__(self, cutoff_hz: float | None = None, filter_order: int = 2) -> None:
        self.cutoff_hz = cutoff_hz
        self.filter_order = filter_order

    def _sos(self) -> np.ndarray | None:
        if self.cutoff_hz is None:
            return None
        nyquist = 0.5 / self.dt_
        if not (isinstance(self.cutoff_hz, (int, float)) and 0 < self.cutoff_hz < nyquist):
            raise ValueError(f"direct: cutoff_hz must be in (0, {nyquist:g}) Hz, got {self.cutoff_hz!r}")
        if not (isinstance(self.filter_order, int) and 1 <= self.filter_order <= 8):
            raise ValueError(f"direct: filter_order must be an integer in 1..8, got {self.filter_order!r}")
        from scipy import signal  # only a filtered direct estimator pays for importing scipy.signal

        return signal.butter(int(self.filter_order), self.cutoff_hz, fs=1.0 / self.dt_, output="sos")

    def _reset_state(self) -> None:
        self.sos_ = self._sos()
        n = self.model_.n_joints
        self._qd_prev: np.ndarray | None = None
        self._filter_state = None if self.sos_ is None else np.zeros((self.sos_.shape[0], n, 2))
        kernel = self.model_.step_kernel() if self.sos_ is None and self._own_update(DirectEstimator) else None
        self._direct_step = None
        self._direct_factory = None
        if kernel is not None:  # streaming runs compiled (update); _update stays the reference
            packed, nw = kernel
            friction = self.model_.friction
            head = [self.dt_, 0.0, float(friction.load_active), float(friction.smoothing), float(n), float(nw), 0.0, 0.0]
            load = np.asarray(friction.load, dtype=float) if friction.load_active else np.zeros(n)
            self._step_state = np.concatenate([head, load, np.zeros(4 * n + nw), packed])
            self._step_out = np.zeros(n)
            self._direct_factory = _direct_step

    def update(self, sample: Sample) -> np.ndarray:
        """:meth:`Estimator.update`, in one compiled step when the model has one and there is no filter."""
        step = getattr(self, "_direct_step", None)
        if step is None:
            if getattr(self, "_direct_factory", None) is None:
                return super().update(sample)
            step = self._direct_step = self._direct_factory()
            self._direct_factory = None
        out = self._step_out
        qdd = sample.qdd
        try:
            status = step(self._step_state, sample.q, sample.qd, NO_QDD if qdd is None else qdd, sample.tau_m, out)
        except TypeError:  # not float64 vectors: convert (or say what is missing)
            q, qd, tau = self._step_inputs(sample)
            acc = NO_QDD if qdd is None else as_step_vector(qdd)
            if qdd is not None and acc.size == 0:
                acc = np.zeros(self.model_.n_joints + 1)  # a matrix: refused by its length (status 3)
            status = step(self._step_state, q, qd, acc, tau, out)
        if status == 0:
            return out.copy()
        if status == 3:
            n = self.model_.n_joints
            raise ValueError(f"{self.id}: a sample needs {n} values of q, qd, tau_m (and qdd when given), got "
                             f"{np.shape(sample.q)}, {np.shape(sample.qd)}, {np.shape(sample.tau_m)}"
                             + ("" if qdd is None else f", {np.shape(qdd)}"))
        self._raise_non_finite(sample)  # the step refused it before changing any state
        raise AssertionError("unreachable")

    def _update(self, sample: Sample) -> np.ndarray:
        qd = np.asarray(sample.qd, dtype=float)
        if sample.qdd is not None:
            qdd = np.asarray(sample.qdd, dtype=float)
        elif self._qd_prev is None:
            qdd = np.zeros(qd.shape)
        else:
            qdd = (qd - self._qd_prev) / self.dt_
        self._qd_prev = qd.copy()
        r = self.model_.inverse_dynamics(np.asarray(sample.q, dtype=float), qd, qdd) - sample.tau_m
        if self._filter_state is not None:
            from impactid.model.kernels import sos_step

            r = sos_step(self.sos_, self._filter_state, r)
        return r

    def _run(self, log: Log) -> np.ndarray:
        out = np.empty(log.q.shape)
        for start in range(0, log.n_samples, CHUNK):
            rows = slice(start, min(start + CHUNK, log.n_samples))
            if log.qdd is not None:
                qdd = log.qdd[rows]
            else:
                qdd = np.zeros(log.qd[rows].shape)
                lo = max(start, 1)
                qdd[lo - start:] = (log.qd[lo:rows.stop] - log.qd[lo - 1:rows.stop - 1]) / self.dt_
            out[rows] = self.model_.inverse_dynamics(log.q[rows], log.qd[rows], qdd) - log.tau_m[rows]
        if self.sos_ is not None:
            from scipy import signal

            out = signal.sosfilt(self.sos_, out, axis=0)
        return out

    @staticmethod
    def differentiate(qd: np.ndarray, dt: float) -> np.ndarray:
        """Backward difference of the velocities, zero at the first sample; shape like ``qd``."""
        qdd = np.zeros_like(qd)
        qdd[1:] = np.diff(qd, axis=0) / dt
        return qdd

    def residual_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """tau_ext -> residual: identity without a filter (Eq. 3 is exact), else the low-pass per joint."""
        self._require_reset()
        n = self.model_.n_joints
        if self.sos_ is None:
            return np.zeros((0, 0)), np.zeros((0, n)), np.zeros((n, 0)), np.eye(n)
        from scipy import signal

        b, a = signal.sos2tf(self.sos_)
        a1, b1, c1, d1 = signal.tf2ss(b, a)
        eye = np.eye(n)
        return np.kron(eye, a1), np.kron(eye, b1), np.kron(eye, c1), np.kron(eye, d1)


def _direct_step() -> Any:
    """The compiled step, imported and sealed on the first streaming update (the batch path never loads numba)."""
    from impactid.estimators.steps import DIRECT_SIGNATURES, direct_step
    from impactid.util.jit import seal

    return seal(direct_step, DIRECT_SIGNATURES)
