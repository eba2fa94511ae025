"""``energy``: the scalar energy observer (detection only).

The total energy E = T + V of the arm obeys E_dot = q_dot^T (tau_m - tau_f + tau_ext), with tau_f the
joint friction the model knows (none for the nominal model), so

    sigma(t) = k [ E(t) - E(0) - int_0^t (q_dot^T (tau_m - tau_f) + sigma) ds ]

obeys sigma_dot = k (q_dot^T tau_ext - sigma): a low-pass of the power the contact injects.  One
scalar cannot say which link was hit, nor the force; and it is blind whenever q_dot^T tau_ext = 0
(the arm at rest, or a force doing no work).

Discretization: with the motor torque held over each period, int q_dot^T tau_m dt over one period is
exactly tau_m[k-1]^T (q[k] - q[k-1]) (the friction is taken at the period's start the same way); the residual is the zero-order-hold discretization of
k / (s + k): sigma[k] = e^(-k dt) sigma[k-1] + (1 - e^(-k dt)) / dt * dY[k].
"""

from __future__ import annotations

import numpy as np
from impactid.estimators.base import Estimator
from impactid.io.log import Log, Sample
from impactid.util.signals import first_order


class EnergyObserver(Estimator):
    """Scalar energy observer: residual in W (the power of the external forces, low-passed).

    Parameters
    ----------
    gain : float
        Observer gain k in 1/s.
    """

    id = "energy"
    needs = frozenset({"q", "qd", "tau_m"})
    method = "Energy observer (scalar power residual)"
    output = "scalar"

    def __init__(self, gain: float = 100.0) -> None:
        self.gain = gain

    def _reset_state(self) -> None:
        if not (isinstance(self.gain, (int, float)) and np.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"energy: gain must be positive, got {self.gain!r}")
        self._pole = float(np.exp(-self.gain * self.dt_))
        self._input_gain = (1.0 - self._pole) / self.dt_
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self._sigma = 0.0

    def _energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        return float(self.model_.total_energy(q, qd))

    def _update(self, sample: Sample) -> np.ndarray:
        q = np.array(sample.q, dtype=float)
        qd = np.asarray(sample.qd, dtype=float)
        energy = self._energy(q, qd)
        if self._prev is not None:
            e_prev, q_prev, tau_prev = self._prev
            dy = energy - e_prev - float(tau_prev @ (q - q_prev))
            self._sigma = self._pole * self._sigma + self._input_gain * dy
        held = np.asarray(sample.tau_m, dtype=float) - self.model_.friction_torque(qd, q)
        self._prev = (energy, q, held)
        return np.array([self._sigma])

    def _run(self, log: Log) -> np.ndarray:
        model = self.model_
        energy = model.total_energy(log.q, log.qd)
        dy = np.zeros(log.n_samples)
        held = log.tau_m - model.friction_torque(log.qd, log.q)
        dy[1:] = np.diff(energy) - np.einsum("ni,ni->n", held[:-1], np.diff(log.q, axis=0))
        return first_order(dy[:, None], np.array([self._pole]), np.array([self._input_gain]))

    def residual_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Power q_dot^T tau_ext (W) -> sigma: (1 - e^(-k dt)) / (z - e^(-k dt))."""
        self._require_reset()
        return (np.array([[self._pole]]), np.array([[1.0]]), np.array([[1.0 - self._pole]]), np.zeros((1, 1)))
