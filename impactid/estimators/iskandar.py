"""``iskandar``: sensing redundancy (Iskandar, Eiberger, Albu-Schaeffer, De Luca, Dietrich, ICRA 2021).

The robot measures its motor currents (``tau_m``), link-side joint torques (``tau_j``, joint-torque
sensors after the gear) and the wrench at a 6-axis force/torque sensor in the chain (``ft_wrench``, at the
origin of link s = ``ft_link``, in that link's frame).  Four pieces, each a first-order residual of the same
gain K, so they line up in time:

* **The link-side momentum observer.**  De Luca's observer on tau_j instead of tau_m: the gear's friction
  and the rotors' inertia act before the sensor and drop out; r follows tau_ext.
* **The friction the two torques expose** (:meth:`IskandarObserver.drive_losses`): tau_m - tau_j is the
  motor-side friction plus the rotors' A q_ddot, measured; a diagnostic (it needs no model).
* **The F/T-compensated prediction.**  The wrench the sensor reads is the free-motion wrench of links
  s..n (the inertia beyond the sensor: Newton-Euler on the model, :meth:`RobotModel.joint_wrench`) less
  the contacts on them, so W_ext = W_free - R W_read is the contacts' wrench beyond the sensor (world-
  aligned, about link s's origin).  A contact anywhere beyond joint i loads joint i by p_i = J_s[:, i]^T
  W_ext: for the joints before the sensor (i < s) this predicts their external torque from the wrench.
* **The mismatch residual** e_i = r_i - p_i (i < s; zero from s on): zero when every contact is beyond the
  sensor, J^T F of a contact before it otherwise -- so a second contact, closer to the base, shows.

The residual (output ``multi_contact``) is (r (n), e (n), F (3)): the joint torques, the mismatch, and the
force beyond the sensor (world frame), from which the shared stage counts the contacts (one beyond the
sensor when F is above threshold, one before it when e is), isolates each (the last joint of e above
threshold; the last joint of r - e) and identifies each where the data determine it (the one beyond the
sensor with its force measured: no Jacobian to invert, no singularity).

Discretization: every increment is the semi-implicit step balance (the momentum observer's, exact on the
plant's integrator): with qdd_k = (qd[k+1] - qd[k]) / dt, tau_ext[k] = ID(q_k, qd_k, qdd_k) - tau_j[k] and
W_ext[k] = W_free(q_k, qd_k, qdd_k) - R_k W_read[k], then r, e and F are the zero-order-hold first-order
filters of tau_ext, tau_ext - p and the force.  On ideal data with the exact model e is 0 to rounding for
a contact beyond the sensor and J^T F of a contact before it (tests).

The sensor's offset is tared (``tare_s``): over the log's first ``tare_s`` seconds (the arm at rest, no
contact, as a robot tares its sensor at start-up) the mean of W_read - R^T W_free is the offset, taken off
every later reading (causally: a running mean until ``tare_s``, then fixed).
"""

from __future__ import annotations

import numpy as np

from impactid.estimators.base import Estimator
from impactid.estimators.momentum import MomentumObserver
from impactid.io.log import Log, Sample
from impactid.util.signals import first_order


class IskandarObserver(Estimator):
    """Link-side momentum observer, F/T-compensated prediction and mismatch residual (multi-contact).

    Parameters
    ----------
    gain : float
        Gain K (1/s) of every channel: each residual follows its quantity with time constant 1/K.
    tare_s : float
        Length of the log's initial, contact-free stretch over which the force/torque sensor is tared, s
        (0: no tare).
    """

    id = "iskandar"
    needs = frozenset({"q", "qd", "tau_j", "ft_wrench"})
    uses = frozenset({"tau_m"})
    method = ("Link-side momentum observer on joint-torque sensors + F/T-compensated prediction and mismatch "
              "residual (sensing redundancy: multi-contact detection and isolation)")
    output = "multi_contact"

    def __init__(self, gain: float = 100.0, tare_s: float = 0.2) -> None:
        self.gain = gain
        self.tare_s = tare_s

    def _reset_state(self) -> None:
        if not (isinstance(self.gain, (int, float)) and np.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"iskandar: gain must be positive, got {self.gain!r}")
        if not (isinstance(self.tare_s, (int, float)) and np.isfinite(self.tare_s) and self.tare_s >= 0):
            raise ValueError(f"iskandar: tare_s must be a non-negative number of seconds, got {self.tare_s!r}")
        n = self.model_.n_joints
        self.torques_ = MomentumObserver(gain=self.gain).reset(self.model_, self.dt_)
        self._pole = float(np.exp(-self.gain * self.dt_))
        self._input_gain = (1.0 - self._pole) / self.dt_
        self._tare_samples = int(round(self.tare_s / self.dt_))
        self._offset_sum = np.zeros(6)
        self._offset_count = 0
        self._prev: tuple[np.ndarray, ...] | None = None
        self._e = np.zeros(n)
        self._f = np.zeros(3)

    # ------------------------------------------------------------------ pieces
    def _sensor_link(self, link: int | None) -> int:
        n = self.model_.n_joints
        if not (isinstance(link, (int, np.integer)) and 1 <= int(link) <= n):
            raise ValueError(f"iskandar: the log's force/torque sensor link must be 1..{n}, got {link!r}")
        return int(link)

    def _free_and_rotation(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, link: int
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The model's free-motion wrench through joint ``link`` (world-aligned), link's rotation and frame
        Jacobian, at (q, qd, qdd) (one sample or a batch)."""
        free = self.model_.joint_wrench(q, qd, qdd, link)
        rot, _ = self.model_.link_pose(q, link)
        return free, rot, self.model_.frame_jacobian(q, link)

    @staticmethod
    def _to_sensor(rot: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        return np.concatenate([np.einsum("...ji,...j->...i", rot, wrench[..., :3]),
                               np.einsum("...ji,...j->...i", rot, wrench[..., 3:])], axis=-1)

    @staticmethod
    def _to_world(rot: np.ndarray, reading: np.ndarray) -> np.ndarray:
        return np.concatenate([np.einsum("...ij,...j->...i", rot, reading[..., :3]),
                               np.einsum("...ij,...j->...i", rot, reading[..., 3:])], axis=-1)

    def _mismatch_input(self, ext: np.ndarray, jac: np.ndarray, tau_ext: np.ndarray, link: int) -> np.ndarray:
        """tau_ext - J_s^T W_ext on the joints before the sensor (zero from joint s on), (..., n)."""
        predicted = np.einsum("...ki,...k->...i", jac, ext)
        out = tau_ext - predicted
        out[..., link - 1:] = 0.0
        return out

    # ---------------------------------------------------------------- streaming
    def _update(self, sample: Sample) -> np.ndarray:
        if sample.tau_j is None or sample.ft_wrench is None:
            raise ValueError("iskandar: the sample has no link-side joint torques (tau_j) or force/torque reading")
        link = self._sensor_link(sample.ft_link)
        q = np.array(sample.q, dtype=float)
        qd = np.array(sample.qd, dtype=float)
        tau_j = np.array(sample.tau_j, dtype=float)
        reading = np.array(sample.ft_wrench, dtype=float)
        r = self.torques_._update(Sample(t=sample.t, q=q, qd=qd, qdd=None, tau_m=tau_j))
        if self._prev is not None:
            q0, qd0, tau0, read0 = self._prev
            qdd = (qd - qd0) / self.dt_
            free, rot, jac = self._free_and_rotation(q0, qd0, qdd, link)
            if self._offset_count < self._tare_samples:
                self._offset_sum += read0 - self._to_sensor(rot, free)
                self._offset_count += 1
            offset = self._offset_sum / max(self._offset_count, 1)
            ext = free - self._to_world(rot, read0 - offset)
            tau_ext = self.model_.inverse_dynamics(q0, qd0, qdd) - tau0
            self._e = self._pole * self._e + (1.0 - self._pole) * self._mismatch_input(ext, jac, tau_ext, link)
            self._f = self._pole * self._f + (1.0 - self._pole) * ext[:3]
        self._prev = (q, qd, tau_j, reading)
        return np.concatenate([r, self._e, self._f])

    # -------------------------------------------------------------------- batch
    def _run(self, log: Log) -> np.ndarray:
        if log.tau_j is None or log.ft_wrench is None:
            raise ValueError("iskandar: the log has no link-side joint torques (tau_j) or force/torque reading")
        link = self._sensor_link(log.ft_link)
        n = log.n_joints
        r = self.torques_._run(Log(t=log.t, q=log.q, qd=log.qd, tau_m=log.tau_j, meta=log.meta))
        e_in = np.zeros((log.n_samples, n))
        f_in = np.zeros((log.n_samples, 3))
        if log.n_samples > 1:
            q0, qd0 = log.q[:-1], log.qd[:-1]
            qdd = np.diff(log.qd, axis=0) / self.dt_
            free, rot, jac = self._free_and_rotation(q0, qd0, qdd, link)
            raw = log.ft_wrench[:-1] - self._to_sensor(rot, free)
            count = np.minimum(np.arange(1, log.n_samples), max(self._tare_samples, 0))
            if self._tare_samples > 0:
                cumulative = np.cumsum(raw[:self._tare_samples], axis=0)
                offset = cumulative[np.maximum(count, 1) - 1] / np.maximum(count, 1)[:, None]
                offset[count == 0] = 0.0
            else:
                offset = np.zeros_like(raw)
            ext = free - self._to_world(rot, log.ft_wrench[:-1] - offset)
            tau_ext = self.model_.inverse_dynamics(q0, qd0, qdd) - log.tau_j[:-1]
            e_in[1:] = self._mismatch_input(ext, jac, tau_ext, link)
            f_in[1:] = ext[:, :3]
        gain = np.full(n, 1.0 - self._pole)
        e = first_order(e_in, np.full(n, self._pole), gain)
        f = first_order(f_in, np.full(3, self._pole), np.full(3, 1.0 - self._pole))
        return np.hstack([r, e, f])

    def drive_losses(self, log: Log) -> np.ndarray:
        """The friction the two torques expose: tau_m - tau_j (the motor-side friction plus the rotors'
        A q_ddot), through the residuals' first-order filter, (N, n) N m."""
        self._require_reset()
        if log.tau_j is None:
            raise ValueError("iskandar: the log has no link-side joint torques (tau_j)")
        n = log.n_joints
        return first_order(log.tau_m - log.tau_j, np.full(n, self._pole), np.full(n, 1.0 - self._pole))

    def residual_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every channel (tau_ext, its mismatch, the force beyond the sensor) through the same first-order
        filter (1 - e^(-K dt)) / (z - e^(-K dt))."""
        self._require_reset()
        m = 2 * self.model_.n_joints + 3
        return (self._pole * np.eye(m), np.eye(m), (1.0 - self._pole) * np.eye(m), np.zeros((m, m)))
