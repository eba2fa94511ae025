"""Measurement models: what the robot's own sensors report of the simulated motion.

``ideal`` reports exact q, q_dot, the acceleration the integrator used, and the motor torque.
``realistic`` quantizes q like an absolute encoder, adds white noise to the velocity, reports no
acceleration, and measures the motor torque through the motor current (tau_m = K_i i_m, with noise
on i_m).  Unmodelled joint friction lives in the plant (:class:`Friction`), not here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    """How measurements are derived from the true motion.

    Parameters
    ----------
    name : str
        Preset name, for reports.
    encoder_bits : int or None
        Resolution of the joint encoders in bits per revolution; None for exact positions.
    velocity_noise : float
        Standard deviation of white noise on the joint velocities, in rad/s.
    current_noise : float
        Standard deviation of white noise on the motor currents, in A.
    torque_constant : tuple of float
        Torque constants K_i of the motors (referred to the joint), in N m / A.
    measure_qdd : bool
        Whether the log carries the joint accelerations.
    base_wrench_noise : tuple of float
        Standard deviations of the base force/torque sensor (Fx, Fz in N, My in N m).
    """

    name: str = "ideal"
    encoder_bits: int | None = None
    velocity_noise: float = 0.0
    current_noise: float = 0.0
    torque_constant: tuple[float, ...] = (1.0, 1.0, 1.0)
    measure_qdd: bool = True
    base_wrench_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def measure(
        self,
        rng: np.random.Generator,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        tau_m: np.ndarray,
        base_wrench: np.ndarray,
    ) -> dict[str, np.ndarray | None]:
        """Measurements of the true signals.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of the noise.
        q, qd, qdd, tau_m : numpy.ndarray, shape (N, n)
            True positions (rad), velocities (rad/s), accelerations (rad/s^2), motor torques (N m).
        base_wrench : numpy.ndarray, shape (N, 3)
            True base wrench (N, N, N m).

        Returns
        -------
        dict
            ``q``, ``qd``, ``qdd`` (or None), ``tau_m`` and ``base_wrench``, each shaped like its input.
        """
        n_samples, n = q.shape
        q_meas = q.copy()
        if self.encoder_bits is not None:
            step = 2 * np.pi / 2**self.encoder_bits
            q_meas = np.round(q / step) * step
        qd_meas = qd + self.velocity_noise * rng.standard_normal((n_samples, n)) if self.velocity_noise else qd.copy()
        k_i = np.asarray(self.torque_constant, dtype=float)
        if self.current_noise:
            current = tau_m / k_i + self.current_noise * rng.standard_normal((n_samples, n))
            tau_meas = k_i * current
        else:
            tau_meas = tau_m.copy()
        noise = np.asarray(self.base_wrench_noise, dtype=float)
        wrench = base_wrench + noise * rng.standard_normal((n_samples, 3)) if noise.any() else base_wrench.copy()
        return {
            "q": q_meas,
            "qd": qd_meas,
            "qdd": qdd.copy() if self.measure_qdd else None,
            "tau_m": tau_meas,
            "base_wrench": wrench,
        }

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {
            "name": self.name, "encoder_bits": self.encoder_bits, "velocity_noise": self.velocity_noise,
            "current_noise": self.current_noise, "torque_constant": list(self.torque_constant),
            "measure_qdd": self.measure_qdd, "base_wrench_noise": list(self.base_wrench_noise),
        }


@dataclass(frozen=True)
class Friction:
    """Joint friction in the plant that the nominal model does not know.

    tau_f = viscous * q_dot + coulomb * tanh(q_dot / smoothing), opposing the motion.

    Parameters
    ----------
    viscous : tuple of float
        Viscous coefficients in N m s / rad.
    coulomb : tuple of float
        Coulomb levels in N m.
    smoothing : float
        Velocity scale of the tanh that smooths the Coulomb term, in rad/s.
    """

    viscous: tuple[float, ...] = (0.0, 0.0, 0.0)
    coulomb: tuple[float, ...] = (0.0, 0.0, 0.0)
    smoothing: float = 0.01

    def torque(self, qd: np.ndarray) -> np.ndarray:
        """Friction torque at velocities ``qd``; shape like ``qd``, in N m."""
        qd = np.asarray(qd, dtype=float)
        return np.asarray(self.viscous) * qd + np.asarray(self.coulomb) * np.tanh(qd / self.smoothing)

    @property
    def active(self) -> bool:
        """Whether any friction is present."""
        return any(self.viscous) or any(self.coulomb)

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {"viscous": list(self.viscous), "coulomb": list(self.coulomb), "smoothing": self.smoothing}


SENSOR_PRESETS: dict[str, SensorModel] = {
    "ideal": SensorModel(),
    "realistic": SensorModel(
        name="realistic",
        encoder_bits=20,
        velocity_noise=2e-4,
        current_noise=0.02,
        torque_constant=(2.0, 1.2, 0.6),
        measure_qdd=False,
        base_wrench_noise=(0.3, 0.3, 0.1),
    ),
}
"""Sensor presets by name."""

FRICTION_PRESETS: dict[str, Friction] = {
    "ideal": Friction(),
    "realistic": Friction(viscous=(0.2, 0.1, 0.05), coulomb=(0.3, 0.2, 0.1)),
}
"""Plant friction that goes with each sensor preset."""
