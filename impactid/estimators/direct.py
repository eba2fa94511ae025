"""``direct``: the paper's Eq. (3), tau_ext = M(q) q_ddot + C(q, q_dot) q_dot + g(q) - tau_m."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import signal

from impactid.estimators.base import Estimator
from impactid.log import Log, Sample
from impactid.model.kernels import direct_residual, sos_step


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
        if not (0 < self.cutoff_hz < nyquist):
            raise ValueError(f"direct: cutoff_hz must be in (0, {nyquist:g}) Hz, got {self.cutoff_hz!r}")
        return signal.butter(int(self.filter_order), self.cutoff_hz, fs=1.0 / self.dt_, output="sos")

    def _reset_state(self) -> None:
        self.sos_ = self._sos()
        self._theta = self.model_.theta_array
        self._fric = self.model_.friction_array
        self._grav = float(self.model_.gravity)
        n = self.model_.n_joints
        self._qd_prev: np.ndarray | None = None
        self._filter_state = None if self.sos_ is None else np.zeros((self.sos_.shape[0], n, 2))

    def _update(self, sample: Sample) -> np.ndarray:
        if sample.qdd is not None:
            qdd = sample.qdd
        elif self._qd_prev is None:
            qdd = np.zeros(3)
        else:
            qdd = (sample.qd - self._qd_prev) / self.dt_
        self._qd_prev = np.array(sample.qd, dtype=float)
        r = direct_residual(self._theta, self._fric, self._grav, sample.q, sample.qd, qdd, sample.tau_m)
        if self._filter_state is not None:
            r = sos_step(self.sos_, self._filter_state, r)
        return r

    def _run(self, log: Log) -> np.ndarray:
        qdd = log.qdd if log.qdd is not None else self.differentiate(log.qd, self.dt_)
        r = self.model_.inverse_dynamics(log.q, log.qd, qdd) - log.tau_m
        if self.sos_ is not None:
            r = signal.sosfilt(self.sos_, r, axis=0)
        return r

    @staticmethod
    def differentiate(qd: np.ndarray, dt: float) -> np.ndarray:
        """Backward difference of the velocities, zero at the first sample; shape like ``qd``."""
        qdd = np.zeros_like(qd)
        qdd[1:] = np.diff(qd, axis=0) / dt
        return qdd

    def residual_system(self) -> Any:
        """tau_ext -> residual: identity without a filter (Eq. 3 is exact), else the low-pass."""
        import control

        self._require_reset()
        n = self.model_.n_joints
        if self.sos_ is None:
            return control.ss([], [], [], np.eye(n), dt=self.dt_)
        b, a = signal.sos2tf(self.sos_)
        siso = control.tf(b, a, dt=self.dt_)
        return control.append(*[control.ss(siso)] * n)
