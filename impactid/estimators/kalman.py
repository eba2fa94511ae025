"""``kalman``: Kalman-filtered external-torque estimation, on filterpy.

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

Why ``disturbance`` is the default (measured by ``tests/test_estimators.py`` and the benchmark):
on realistic logs of the paper's collision-free trapezoidal moves the kinematic filter's residual
swings by several N m at the acceleration ramps (its lag times M), about as much as a 20 N contact
produces, so its thresholds must be high; the disturbance filter stays within the sensor noise.

filterpy keeps no guard against NaN: one NaN poisons its covariance for good, so every sample is
checked before it reaches the filter.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from impactid.estimators.base import Estimator
from impactid.log import Log, Sample
from impactid.model.kernels import dynamics_terms

DESIGNS = ("disturbance", "kinematic")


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
    """

    id = "kalman"
    needs = frozenset({"q", "qd", "tau_m"})
    method = "Kalman filter (filterpy) with τ_ext as an augmented random-walk state"
    output = "joint_torque"

    def __init__(
        self,
        design: str = "disturbance",
        velocity_noise: float = 2e-4,
        position_noise: float = 2e-6,
        torque_noise: float = 0.05,
        disturbance_rate: float = 5.0,
        jerk_noise: float = 1e6,
    ) -> None:
        self.design = design
        self.velocity_noise = velocity_noise
        self.position_noise = position_noise
        self.torque_noise = torque_noise
        self.disturbance_rate = disturbance_rate
        self.jerk_noise = jerk_noise

    def _reset_state(self) -> None:
        if self.design not in DESIGNS:
            raise ValueError(f"kalman: unknown design {self.design!r}; known: {', '.join(DESIGNS)}")
        for name in ("velocity_noise", "position_noise", "torque_noise", "disturbance_rate", "jerk_noise"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"kalman: {name} must be positive, got {value!r}")
        n, dt = self.model_.n_joints, self.dt_
        self._theta = self.model_.theta_array
        self._fric = self.model_.friction_array
        self._grav = float(self.model_.gravity)
        self._started = False
        if self.design == "disturbance":
            kf = KalmanFilter(dim_x=2 * n, dim_z=n, dim_u=n)
            kf.H = np.hstack([np.eye(n), np.zeros((n, n))])
            kf.R = self.velocity_noise**2 * np.eye(n)
            kf.P = np.diag([self.velocity_noise**2] * n + [1e4] * n)
            self._q_walk = self.disturbance_rate**2 * dt
        else:
            kf = KalmanFilter(dim_x=3 * n, dim_z=2 * n)
            block = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
            kf.F = np.kron(np.eye(n), block)
            kf.H = np.kron(np.eye(n), np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
            kf.R = np.kron(np.eye(n), np.diag([self.position_noise**2, self.velocity_noise**2]))
            kf.Q = np.kron(np.eye(n), Q_discrete_white_noise(dim=3, dt=dt, var=self.jerk_noise * dt))
            kf.P = np.kron(np.eye(n), np.diag([self.position_noise**2, self.velocity_noise**2, 1e2]))
        self.kf_ = kf
        self._prev: tuple[np.ndarray, np.ndarray] | None = None

    def _update(self, sample: Sample) -> np.ndarray:
        self._check_sample(sample)
        if self.design == "disturbance":
            return self._update_disturbance(sample)
        return self._update_kinematic(sample)

    def _update_disturbance(self, sample: Sample) -> np.ndarray:
        kf, n, dt = self.kf_, self.model_.n_joints, self.dt_
        m, c, _, g = dynamics_terms(self._theta, self._fric, self._grav, sample.q, sample.qd)
        if not self._started:
            kf.x = np.concatenate([sample.qd, np.zeros(n)])
            kf.P = self._steady_covariance(np.asarray(sample.q, dtype=float))
            self._started = True
        else:
            m_inv_prev, u_prev = self._prev  # type: ignore[misc]
            kf.F = np.block([[np.eye(n), dt * m_inv_prev], [np.zeros((n, n)), np.eye(n)]])
            kf.B = np.vstack([dt * m_inv_prev, np.zeros((n, n))])
            g_tau = dt * m_inv_prev * self.torque_noise
            q_vel = g_tau @ g_tau.T
            kf.Q = np.block([[q_vel, np.zeros((n, n))], [np.zeros((n, n)), self._q_walk * np.eye(n)]])
            kf.predict(u=u_prev)
            kf.update(np.asarray(sample.qd, dtype=float))
        m_inv = np.linalg.inv(m)
        self._prev = (m_inv, np.asarray(sample.tau_m, dtype=float) - c - g)
        return np.array(kf.x[n:], dtype=float).reshape(n)

    def _update_kinematic(self, sample: Sample) -> np.ndarray:
        kf, n = self.kf_, self.model_.n_joints
        z = np.empty(2 * n)
        z[0::2] = sample.q
        z[1::2] = sample.qd
        if not self._started:
            x = np.zeros(3 * n)
            x[0::3] = sample.q
            x[1::3] = sample.qd
            kf.x = x
            self._started = True
        else:
            kf.predict()
            kf.update(z)
        x = np.asarray(kf.x, dtype=float).reshape(3 * n)
        q, qd, qdd = x[0::3], x[1::3], x[2::3]
        m, c, _, g = dynamics_terms(self._theta, self._fric, self._grav, q, qd)
        return m @ qdd + c + g - np.asarray(sample.tau_m, dtype=float)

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
        return self._steady_state(q)[1]

    def steady_state_gain(self, q: np.ndarray | None = None) -> np.ndarray:
        """Steady-state filter-form Kalman gain (filterpy's K, not python-control's predictor gain).

        For the disturbance design the system is time-varying; the gain is computed for the inertia at
        pose ``q`` (default: the arm stretched horizontally).
        """
        return self._steady_state(q)[0]

    def _lti_matrices(self, q: np.ndarray | None) -> tuple[np.ndarray, ...]:
        n, dt = self.model_.n_joints, self.dt_
        if self.design == "kinematic":
            return self.kf_.F, self.kf_.H, self.kf_.Q, self.kf_.R
        q = np.zeros(n) if q is None else np.asarray(q, dtype=float)
        m_inv = np.linalg.inv(self.model_.mass_matrix(q))
        f = np.block([[np.eye(n), dt * m_inv], [np.zeros((n, n)), np.eye(n)]])
        g_tau = dt * m_inv * self.torque_noise
        qn = np.block([[g_tau @ g_tau.T, np.zeros((n, n))], [np.zeros((n, n)), self._q_walk * np.eye(n)]])
        return f, self.kf_.H, qn, self.kf_.R

    def residual_system(self, q: np.ndarray | None = None) -> Any:
        """tau_ext -> estimate, for the steady-state disturbance filter at pose ``q`` (linearized).

        In error coordinates, state [e, tau_hat] with e = v - v_hat the velocity error after the update
        and G = dt M^-1: the innovation is nu = e + G (tau_ext - tau_hat), and with the gain split as
        K = [K_v; K_t], e+ = (I - K_v) nu and tau_hat+ = tau_hat + K_t nu (the known inputs cancel).
        Returns None for the kinematic design, whose residual is not linear in tau_ext.
        """
        import control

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
        return control.ss(a, b, c, np.zeros((n, n)), dt=self.dt_)
