"""``zurlo``: virtual joint torque sensing (Zurlo, Heitmann, Morlock, De Luca, ICRA 2023).

A cobot with motor currents and encoders only.  The pipeline:

* **Virtual joint torque**: tau_v = K_t N i - tau_f, the current times torque constant and gear ratio
  (the log's ``tau_m``) less the friction identified beforehand (the model's: ``impactid calibrate --fit
  friction`` on collision-free motion, the nominal rigid body kept; the bench's model variant
  ``friction``).
* **Two residuals** on it: De Luca's momentum observer r (n, N m) and the energy observer sigma (W), both
  with the same gain K (:mod:`impactid.estimators.momentum`, :mod:`impactid.estimators.energy`).
* **Adaptive thresholds**: each residual is compared with a slow baseline of itself plus and minus an
  offset (:meth:`ZurloPipeline.detection_baseline`; the offset is the threshold the bench sets from
  collision-free runs), and a collision is declared when the energy residual and some joint's momentum
  residual are both outside their bands (output ``joint_torque_and_energy``: the stage requires both).
* **Isolation and identification by the contact particle filter** on the momentum residual, less its
  baseline frozen at the detection (``localization = "cpf"``: the CPF on every link, also on the planar arm).

Where this departs from the paper (as far as its abstract and an independent open implementation show):
the baseline is a first-order low-pass of time constant ``baseline_s`` whose update is clipped to
``clip`` times a running deviation, so that a contact does not drag it; the offsets come from the
bench's collision-free calibration runs (margin times the largest excursion) rather than by hand.
"""

from __future__ import annotations

import numpy as np

from impactid.estimators.base import Estimator
from impactid.estimators.energy import EnergyObserver
from impactid.estimators.momentum import MomentumObserver
from impactid.io.log import Log, Sample


class ZurloPipeline(Estimator):
    """Momentum and energy residuals of the virtual joint torque, adaptive thresholds, CPF localization.

    Parameters
    ----------
    gain : float
        Gain K (1/s) of both observers.
    baseline_s : float
        Time constant of the adaptive thresholds' slow baseline, s.
    clip : float
        The baseline moves by at most this many running deviations per step's share (a contact does not
        drag it); the running deviation is itself a slow rms of the residual about its baseline.
    """

    id = "zurlo"
    needs = frozenset({"q", "qd", "tau_m"})
    method = ("Virtual joint torque (currents less identified friction), momentum and energy observers with "
              "adaptive thresholds (both must fire), isolation and identification by the contact particle filter")
    output = "joint_torque_and_energy"
    localization = "cpf"

    def __init__(self, gain: float = 100.0, baseline_s: float = 0.5, clip: float = 3.0) -> None:
        self.gain = gain
        self.baseline_s = baseline_s
        self.clip = clip

    def _reset_state(self) -> None:
        for name in ("gain", "baseline_s", "clip"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value) and value > 0):
                raise ValueError(f"zurlo: {name} must be a positive number, got {value!r}")
        self.momentum_ = MomentumObserver(gain=self.gain).reset(self.model_, self.dt_)
        self.energy_ = EnergyObserver(gain=self.gain).reset(self.model_, self.dt_)

    def _update(self, sample: Sample) -> np.ndarray:
        return np.concatenate([self.momentum_._update(sample), self.energy_._update(sample)])

    def _run(self, log: Log) -> np.ndarray:
        return np.hstack([self.momentum_._run(log), self.energy_._run(log)])

    def residual_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """tau_ext (n) and the contact's power q_dot^T tau_ext (1) -> (r, sigma): one first-order filter each."""
        self._require_reset()
        a, b, c, d = self.momentum_.residual_matrices()
        ea, eb, ec, ed = self.energy_.residual_matrices()
        n = self.model_.n_joints
        top = np.zeros((n + 1, n + 1))
        out = [top.copy() for _ in range(4)]
        for block, (m, em) in zip(out, ((a, ea), (b, eb), (c, ec), (d, ed))):
            block[:n, :n], block[n:, n:] = m, em
        return tuple(out)  # type: ignore[return-value]

    def detection_baseline(self, residual: np.ndarray) -> np.ndarray:
        """The adaptive thresholds' centre: a causal slow baseline of each channel, (N, n + 1).

        b[k] = b[k-1] + a clip(r[k] - b[k-1], -c s[k-1], c s[k-1]), a = dt / baseline_s, with s the running
        rms of r - b over ten times that time constant (each square clipped at (c s)^2, so a contact grows it
        by at most 1.5 % per 0.1 s), c = ``clip``; it starts at the first sample and is not clipped over its first
        time constant (while s is learnt).  The stage detects on |r - b| (the threshold is the bands' offset) and
        identifies from r less b frozen at the detection.
        """
        self._require_reset()
        r = np.asarray(residual, dtype=float)
        alpha = min(1.0, self.dt_ / self.baseline_s)
        alpha_var = 0.1 * alpha
        out = np.empty_like(r)
        if r.shape[0] == 0:
            return out
        warmup = int(round(1.0 / alpha))  # the first time constant: nothing clipped, the deviation learnt fast
        b = r[0].copy()
        var = np.zeros(r.shape[1])
        for k in range(r.shape[0]):
            dev = r[k] - b
            if k < warmup:
                b = b + alpha * dev
                var = var + alpha * (dev**2 - var)
            else:
                limit = self.clip * np.sqrt(var)
                b = b + alpha * np.clip(dev, -limit, limit)
                var = var + alpha_var * (np.minimum(dev**2, limit**2) - var)
            out[k] = b
        return out
