"""Measurement models: what the robot's own sensors report of the simulated motion.

``ideal`` reports exact q, q_dot, the acceleration the integrator used, and the torque.  ``realistic``
quantizes q like an absolute encoder, adds white noise to the velocity, reports no acceleration, and
measures the torque the way the robot does:

* ``motor-current`` (the planar arm, UR): tau_m = K_i i_m with noise on i_m (white, growing in motion),
  optionally through a first-order current filter, late by whole ticks, with a drifting offset, and
  quantized; all joint friction of the plant is inside the measurement and unknown to the model;
* ``joint-torque`` (iiwa, Panda): a strain-gauge sensor between gear and link reads the torque after the
  gear's friction and the rotor's inertia (but before the link-side friction), with white noise and a
  constant offset per joint (drawn per run).

Options beside these: ``joint_torque_sensors`` logs a joint-torque sensor's reading (``tau_j``) beside the
motor currents (sensing redundancy: the gear's friction lies between them); ``ft_link`` puts a 6-axis
force/torque sensor at the origin of that link's frame, reading in that frame, with white noise and a
constant offset per run; ``qdd_noise_density`` and ``qdd_bandwidth_hz`` describe a measured joint
acceleration (joint-side accelerometers: the true acceleration plus white noise of that density, both
through the accelerometers' first-order output filter).

Velocities carry white or band-limited noise; a :class:`Clock` says how the log samples the control loop.
Unmodelled friction lives in the plant (:class:`Friction`); which robot gets which sensors and friction,
with their sources, is :mod:`impactid.plant.presets`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TORQUE_SENSING = ("motor-current", "joint-torque")


Number = float | tuple[float, ...]
"""One value for every joint, or one per joint."""


def per_joint(value: Number, n: int, what: str = "value") -> np.ndarray:
    """``value`` as an (n,) array: one number broadcast, or exactly n numbers."""
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size != n:
        raise ValueError(f"{what}: expected 1 or {n} values, got {arr.size}")
    return arr


@dataclass(frozen=True)
class Clock:
    """How a robot's log samples its control loop (the plant runs at its own period ``dt``).

    Each logged sample is one control tick; consecutive samples are ``steps`` ticks apart, drawn with
    ``shares`` (UR10 over its real-time interface: 10 or 12 ms at a 1 ms tick); a sample may repeat the
    previous tick's values (``repeat``, a packet sent twice) or skip ahead (``drop_per_s`` drops of up to
    ``drop_max`` ticks, a packet lost); each timestamp is late by a latency drawn uniformly in
    ``[0, jitter_s]`` (the logging computer receives the packet a little after the tick).

    Parameters
    ----------
    steps : tuple of int
        Ticks between samples.
    shares : tuple of float
        Probability of each step (sums to 1).
    jitter_s : float
        Largest latency of a timestamp, s.
    repeat : float
        Probability that a sample repeats the previous one's values.
    drop_per_s : float
        Rate of dropped stretches, per s.
    drop_max : int
        Longest drop, ticks.
    """

    steps: tuple[int, ...] = (1,)
    shares: tuple[float, ...] = (1.0,)
    jitter_s: float = 0.0
    repeat: float = 0.0
    drop_per_s: float = 0.0
    drop_max: int = 1

    def __post_init__(self) -> None:
        if len(self.steps) != len(self.shares) or not self.steps or min(self.steps) < 1:
            raise ValueError("clock: steps (ticks >= 1) and shares must pair up")
        if abs(sum(self.shares) - 1.0) > 1e-9:
            raise ValueError("clock: shares must sum to 1")

    def sample(self, rng: np.random.Generator, n_ticks: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The ticks a log of ``n_ticks`` control ticks keeps, and their timestamps.

        Returns
        -------
        ticks : numpy.ndarray of int, shape (N,)
            Index of the control tick whose values each sample carries (non-decreasing).
        t : numpy.ndarray, shape (N,)
            Timestamps, s (strictly increasing).
        """
        mean_step = float(np.dot(self.steps, self.shares))
        count = int(n_ticks / mean_step) + 16
        steps = rng.choice(np.asarray(self.steps), size=count, p=np.asarray(self.shares))
        if self.drop_per_s > 0:
            drops = rng.random(count) < self.drop_per_s * mean_step * dt
            steps = steps + np.where(drops, rng.integers(1, self.drop_max + 1, count), 0)
        stamps = np.concatenate([[0], np.cumsum(steps)])
        ticks = stamps.copy()
        if self.repeat > 0:
            again = np.concatenate([[False], rng.random(count) < self.repeat])
            ticks = np.where(again, np.concatenate([[0], ticks[:-1]]), ticks)
        keep = stamps < n_ticks
        ticks, stamps = ticks[keep], stamps[keep]
        t = stamps * dt
        if self.jitter_s > 0:
            t = t + self.jitter_s * rng.random(t.size)
            t = t - t[0]
            t = np.maximum(t, np.maximum.accumulate(t)) + 1e-9 * dt * np.arange(t.size)  # strictly increasing
        return ticks, t

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {"steps": list(self.steps), "shares": list(self.shares), "jitter_s": self.jitter_s,
                "repeat": self.repeat, "drop_per_s": self.drop_per_s, "drop_max": self.drop_max}


@dataclass(frozen=True)
class SensorModel:
    """How measurements are derived from the true motion.

    Parameters
    ----------
    name : str
        Preset name, for reports.
    encoder_bits : int or None
        Resolution of the joint encoders in bits per revolution; None for exact positions.
    velocity_noise : float or tuple of float
        Standard deviation of the noise on the joint velocities, rad/s (per joint, or one for all).
    velocity_noise_bandwidth_hz : float or None
        None: the velocity noise is white; else it is white noise through a first-order low-pass of this
        bandwidth, scaled to ``velocity_noise`` (a velocity differentiated and filtered by the drive).
    torque_sensing : str
        ``"motor-current"`` or ``"joint-torque"`` (see the module docstring).
    current_noise : float or tuple of float
        Standard deviation of white noise on the motor currents at rest, A (motor-current sensing).
    current_noise_motion : float or tuple of float
        Extra current noise in motion, A: the noise grows to ``current_noise + current_noise_motion``
        as tanh(|q_dot| / 0.2 rad/s) (a drive's current ripples more when it commutates).
    current_resolution : float
        Quantization step of the logged current, A (0: none).
    torque_constant : tuple of float
        Torque constants K_i of the motors (referred to the joint), in N m / A; one value is used for
        every joint.
    torque_noise : float or tuple of float
        Standard deviation of white noise of a joint torque sensor, N m (joint-torque sensing).
    torque_offset : float or tuple of float
        Largest constant offset of a joint torque sensor, N m, drawn uniformly per joint and run.
    measure_qdd : bool
        Whether the log carries the joint accelerations.
    base_wrench_noise : tuple of float
        Standard deviations of the base force/torque sensor: (Fx, Fz in N, My in N m) for the planar
        arm, or one force (N) and one moment (N m) value for a 6-axis sensor.
    current_bandwidth_hz : float or None
        Motor-current sensing: first-order bandwidth of the current measurement (the current loop's
        filter), Hz; None for an instantaneous measurement.
    delay_ticks : int
        Motor-current sensing: samples by which the logged current lags the applied torque (a controller
        logs the previous tick's measurement).
    offset_drift : float
        Motor-current sensing: a slowly drifting current offset, a random walk of this many A per
        square-root second.
    clock : Clock or None
        How the log samples the control loop; None logs every tick on a uniform clock.
    qdd_noise_density : float or tuple of float
        With ``measure_qdd``: white noise density of the measured joint acceleration, rad/s^2/sqrt(Hz)
        (0: the integrator's exact acceleration).
    qdd_bandwidth_hz : float or None
        With ``measure_qdd``: first-order bandwidth of the acceleration measurement, Hz (None: none).
    joint_torque_sensors : bool
        Motor-current sensing: also log a joint-torque sensor's reading ``tau_j`` (``torque_noise``,
        ``torque_offset``), read between gear and link.
    ft_link : int or None
        Link at whose frame origin a 6-axis force/torque sensor sits (1: at the base), or None.
    ft_noise : tuple of float
        Standard deviations of its white noise: force (N), moment (N m), or one per axis (6).
    ft_offset : tuple of float
        Largest constant offsets of its reading, force (N) and moment (N m), drawn uniformly per axis and run.
    """

    name: str = "ideal"
    encoder_bits: int | None = None
    velocity_noise: Number = 0.0
    torque_sensing: str = "motor-current"
    current_noise: Number = 0.0
    torque_constant: tuple[float, ...] = (1.0, 1.0, 1.0)
    torque_noise: Number = 0.0
    torque_offset: Number = 0.0
    measure_qdd: bool = True
    base_wrench_noise: tuple[float, ...] = (0.0, 0.0, 0.0)
    current_bandwidth_hz: float | None = None
    delay_ticks: int = 0
    offset_drift: float = 0.0
    velocity_noise_bandwidth_hz: float | None = None
    current_noise_motion: Number = 0.0
    current_resolution: float = 0.0
    clock: Clock | None = None
    qdd_noise_density: Number = 0.0
    qdd_bandwidth_hz: float | None = None
    joint_torque_sensors: bool = False
    ft_link: int | None = None
    ft_noise: tuple[float, ...] = (0.0, 0.0)
    ft_offset: tuple[float, ...] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.torque_sensing not in TORQUE_SENSING:
            raise ValueError(f"unknown torque sensing {self.torque_sensing!r}; known: {', '.join(TORQUE_SENSING)}")
        if self.ft_link is not None and not (isinstance(self.ft_link, int) and self.ft_link >= 1):
            raise ValueError(f"ft_link must be a link number >= 1, got {self.ft_link!r}")
        for name in ("ft_noise", "ft_offset"):
            if len(getattr(self, name)) not in (2, 6):
                raise ValueError(f"{name} must be (force, moment) or six values")

    @property
    def friction_in_measurement(self) -> bool:
        """Whether the plant's gear friction shows in the measured torque (motor-current sensing)."""
        return self.torque_sensing == "motor-current"

    def _constants(self, n: int) -> np.ndarray:
        k = np.asarray(self.torque_constant, dtype=float)
        return np.full(n, k[0]) if k.size != n else k

    def _wrench_noise(self, width: int) -> np.ndarray:
        noise = np.asarray(self.base_wrench_noise, dtype=float)
        if width == noise.size:
            return noise
        if width == 6:  # a planar preset's (force, force, moment) on a 6-axis sensor
            return np.array([noise[0]] * 3 + [noise[-1]] * 3)
        return np.array([noise[0], noise[0], noise[-1]])

    @staticmethod
    def _six(values: tuple[float, ...]) -> np.ndarray:
        v = np.asarray(values, dtype=float)
        return v if v.size == 6 else np.repeat(v, 3)

    def _accelerations(self, rng: np.random.Generator, qdd: np.ndarray, dt: float) -> np.ndarray:
        """The measured accelerations: the true ones plus white noise of the stated density, through the
        sensor's first-order filter (both)."""
        density = per_joint(self.qdd_noise_density, qdd.shape[1], "qdd_noise_density")
        out = qdd.copy()
        if density.any():
            out = out + density * np.sqrt(0.5 / dt) * rng.standard_normal(qdd.shape)  # white: sigma = N sqrt(fs / 2)
        if self.qdd_bandwidth_hz:
            from impactid.util.signals import first_order

            pole = float(np.exp(-2 * np.pi * self.qdd_bandwidth_hz * dt))
            out = first_order(out - out[0], pole, 1.0 - pole) + out[0]
        return out

    def _joint_torque_path(self, rng: np.random.Generator, link_side: np.ndarray) -> np.ndarray:
        """A joint-torque sensor's reading: the link-side torque, a constant offset per run, white noise."""
        n_samples, n = link_side.shape
        top = per_joint(self.torque_offset, n, "torque_offset")
        offset = rng.uniform(-top, top) if top.any() else np.zeros(n)
        sigma = per_joint(self.torque_noise, n, "torque_noise")
        noise = sigma * rng.standard_normal((n_samples, n)) if sigma.any() else 0.0
        return link_side + offset + noise

    def _velocity_noise(self, rng: np.random.Generator, shape: tuple[int, int], dt: float) -> np.ndarray | float:
        sigma = per_joint(self.velocity_noise, shape[1], "velocity_noise")
        if not sigma.any():
            return 0.0
        white = rng.standard_normal(shape)
        if self.velocity_noise_bandwidth_hz:
            from impactid.util.signals import first_order

            pole = float(np.exp(-2 * np.pi * self.velocity_noise_bandwidth_hz * dt))
            # stationary first-order noise: y = pole y + sqrt(1 - pole^2) w has unit variance
            white[0] = white[0] / np.sqrt(1.0 - pole**2)
            white = first_order(white, pole, np.sqrt(1.0 - pole**2))
        return sigma * white

    def measure(
        self,
        rng: np.random.Generator,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        tau_m: np.ndarray,
        base_wrench: np.ndarray,
        tau_joint: np.ndarray | None = None,
        dt: float = 1e-3,
        ft_wrench: np.ndarray | None = None,
    ) -> dict[str, np.ndarray | None]:
        """Measurements of the true signals (at every control tick; :attr:`clock` is applied by the plant).

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of the noise.
        q, qd, qdd : numpy.ndarray, shape (N, n)
            True positions (rad), velocities (rad/s), accelerations (rad/s^2).
        tau_m : numpy.ndarray, shape (N, n)
            Motor torques as commanded, N m.
        base_wrench : numpy.ndarray, shape (N, 3) or (N, 6)
            True base wrench.
        tau_joint : numpy.ndarray of shape (N, n) or None
            Torque at a joint-torque sensor (tau_m minus the rotor's inertia and the gear friction),
            N m; default ``tau_m``.
        dt : float
            Sample period, s (for the bandwidths and the offset drift).
        ft_wrench : numpy.ndarray of shape (N, 6) or None
            True reading of the in-chain force/torque sensor (its frame), when :attr:`ft_link` is set.

        Returns
        -------
        dict
            ``q``, ``qd``, ``qdd`` (or None), ``tau_m``, ``base_wrench``, ``tau_j`` and ``ft_wrench`` (None
            when not measured), each shaped like its input.
        """
        n_samples, n = q.shape
        q_meas = q.copy()
        if self.encoder_bits is not None:
            step = 2 * np.pi / 2**self.encoder_bits
            q_meas = np.round(q / step) * step
        qd_meas = qd + self._velocity_noise(rng, (n_samples, n), dt)
        link_side = tau_m if tau_joint is None else tau_joint
        if self.torque_sensing == "joint-torque":
            tau_meas = self._joint_torque_path(rng, link_side)
        elif (self.current_noise or self.current_bandwidth_hz or self.delay_ticks or self.offset_drift
              or self.current_noise_motion or self.current_resolution):
            k_i = self._constants(n)
            current = tau_m / k_i
            if self.current_bandwidth_hz:
                from impactid.util.signals import first_order

                pole = float(np.exp(-2 * np.pi * self.current_bandwidth_hz * dt))
                current = first_order(current - current[0], pole, 1.0 - pole) + current[0]
            if self.delay_ticks:
                current = np.vstack([np.repeat(current[:1], self.delay_ticks, axis=0), current[:-self.delay_ticks]])
            if self.offset_drift:
                steps = self.offset_drift * np.sqrt(dt) * rng.standard_normal((n_samples, n))
                current = current + np.cumsum(steps, axis=0)
            sigma = per_joint(self.current_noise, n, "current_noise")
            extra = per_joint(self.current_noise_motion, n, "current_noise_motion")
            if sigma.any() or extra.any():
                level = sigma + extra * np.tanh(np.abs(qd) / 0.2) if extra.any() else sigma
                current = current + level * rng.standard_normal((n_samples, n))
            if self.current_resolution:
                current = np.round(current / self.current_resolution) * self.current_resolution
            tau_meas = k_i * current
        else:
            tau_meas = tau_m.copy()
        noise = self._wrench_noise(base_wrench.shape[1])
        wrench = base_wrench + noise * rng.standard_normal(base_wrench.shape) if noise.any() else base_wrench.copy()
        # the options draw from the generator after everything above, so a preset without them gives the
        # same bytes as before they existed
        tau_j = self._joint_torque_path(rng, link_side) if self.joint_torque_sensors else None
        ft = None
        if self.ft_link is not None:
            if ft_wrench is None:
                raise ValueError("the sensor model has a force/torque sensor but no true reading was given")
            top, sigma = self._six(self.ft_offset), self._six(self.ft_noise)
            ft = ft_wrench + (rng.uniform(-top, top) if top.any() else 0.0)
            if sigma.any():
                ft = ft + sigma * rng.standard_normal(ft_wrench.shape)
        qdd_meas = None
        if self.measure_qdd:
            qdd_meas = self._accelerations(rng, qdd, dt) if (np.any(self.qdd_noise_density) or self.qdd_bandwidth_hz) \
                else qdd.copy()
        return {
            "q": q_meas,
            "qd": qd_meas,
            "qdd": qdd_meas,
            "tau_m": tau_meas,
            "base_wrench": wrench,
            "tau_j": tau_j,
            "ft_wrench": None if ft is None else np.asarray(ft, dtype=float),
        }

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        def plain(x: Number) -> object:
            return list(x) if isinstance(x, tuple) else x

        return {
            "name": self.name, "encoder_bits": self.encoder_bits, "velocity_noise": plain(self.velocity_noise),
            "torque_sensing": self.torque_sensing, "current_noise": plain(self.current_noise),
            "torque_constant": list(self.torque_constant), "torque_noise": plain(self.torque_noise),
            "torque_offset": plain(self.torque_offset), "measure_qdd": self.measure_qdd,
            "base_wrench_noise": list(self.base_wrench_noise), "current_bandwidth_hz": self.current_bandwidth_hz,
            "delay_ticks": self.delay_ticks, "offset_drift": self.offset_drift,
            "velocity_noise_bandwidth_hz": self.velocity_noise_bandwidth_hz,
            "current_noise_motion": plain(self.current_noise_motion), "current_resolution": self.current_resolution,
            "clock": None if self.clock is None else self.clock.to_dict(),
            "qdd_noise_density": plain(self.qdd_noise_density), "qdd_bandwidth_hz": self.qdd_bandwidth_hz,
            "joint_torque_sensors": self.joint_torque_sensors, "ft_link": self.ft_link, "ft_noise": list(self.ft_noise),
            "ft_offset": list(self.ft_offset),
        }


@dataclass(frozen=True)
class Friction:
    """Joint friction in the plant that the nominal model does not know.

    tau_f = viscous q_dot + [coulomb + stribeck exp(-(q_dot / stribeck_velocity)^2) + load |tau|] tanh(q_dot / smoothing)
            + phi1 / (1 + exp(-phi2 (q_dot + phi3))) - phi1 / (1 + exp(-phi2 phi3))

    opposing the motion.  The last line is the sigmoid model identified on the Franka Emika Panda (Gaz et
    al., IEEE RA-L 2019, eq. 9; ``sigmoid = (phi1, phi2, phi3)`` per joint, zero at rest).  The first two terms are what impactid's models represent exactly (viscous and
    tanh-Coulomb, :class:`impactid.model.base.JointFriction`).  The load-dependent term, which grows with
    the transmitted torque (as in harmonic drives; Hamon et al., ICRA 2011; Wolf et al., IROS 2018), a
    model can approximate only from the *measured* torque (filtered, late, noisy; ``JointFriction.load``);
    the Stribeck rise of static friction (Armstrong-Helouvry's model) no model here represents.  So a
    calibrated model keeps a measurable floor.

    Parameters
    ----------
    viscous : tuple of float
        Viscous coefficients in N m s / rad (one per joint).
    coulomb : tuple of float
        Coulomb levels in N m (one per joint).
    smoothing : float
        Velocity scale of the tanh that smooths the sign, in rad/s.
    stribeck : tuple of float
        Static friction above the Coulomb level at rest, N m (empty: none).
    stribeck_velocity : float
        Velocity scale of the Stribeck decay, rad/s.
    load : tuple of float
        Friction per N m of transmitted (motor) torque, dimensionless (empty: none).
    sigmoid : tuple of three tuples of float
        (phi1 in N m, phi2 in s/rad, phi3 in rad/s) per joint of the sigmoid term (empty: none).
    """

    viscous: tuple[float, ...] = (0.0, 0.0, 0.0)
    coulomb: tuple[float, ...] = (0.0, 0.0, 0.0)
    smoothing: float = 0.01
    stribeck: tuple[float, ...] = ()
    stribeck_velocity: float = 0.05
    load: tuple[float, ...] = ()
    sigmoid: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        # the plant evaluates this every control tick: keep the coefficients as arrays once
        if self.sigmoid and (len(self.sigmoid) != 3 or any(len(s) != len(self.viscous) for s in self.sigmoid)):
            raise ValueError("friction: sigmoid must be (phi1, phi2, phi3), each one value per joint")
        sig = np.asarray(self.sigmoid, dtype=float) if self.sigmoid else None
        object.__setattr__(self, "_sig", sig)
        object.__setattr__(self, "_sig0", None if sig is None else sig[0] / (1.0 + np.exp(-sig[1] * sig[2])))
        object.__setattr__(self, "_fv", np.asarray(self.viscous, dtype=float))
        object.__setattr__(self, "_fc", np.asarray(self.coulomb, dtype=float))
        object.__setattr__(self, "_fs", np.asarray(self.stribeck, dtype=float) if any(self.stribeck) else None)
        object.__setattr__(self, "_fl", np.asarray(self.load, dtype=float) if any(self.load) else None)

    def torque(self, qd: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        """Friction torque at velocities ``qd`` (and motor torques ``tau`` for the load term); shape like
        ``qd``, in N m."""
        qd = np.asarray(qd, dtype=float)
        if qd.ndim == 1 and qd.size <= 16:  # one control tick: scalar math beats numpy on a few entries
            return np.array(self._tick(qd.tolist(), None if tau is None else np.asarray(tau, dtype=float).tolist()))
        level = self._fc
        if self._fs is not None:
            level = level + self._fs * np.exp(-np.square(qd / self.stribeck_velocity))
        if self._fl is not None and tau is not None:
            level = level + self._fl * np.abs(tau)
        out = self._fv * qd + level * np.tanh(qd / self.smoothing)
        if self._sig is not None:
            phi1, phi2, phi3 = self._sig
            out = out + phi1 / (1.0 + np.exp(-phi2 * (qd + phi3))) - self._sig0
        return out

    def _tick(self, qd: list[float], tau: list[float] | None) -> list[float]:
        out = []
        for i, v in enumerate(qd):
            level = self.coulomb[i]
            if self.stribeck:
                level += self.stribeck[i] * math.exp(-(v / self.stribeck_velocity) ** 2)
            if self.load and tau is not None:
                level += self.load[i] * abs(tau[i])
            value = self.viscous[i] * v + level * math.tanh(v / self.smoothing)
            if self.sigmoid:
                phi1, phi2, phi3 = self.sigmoid[0][i], self.sigmoid[1][i], self.sigmoid[2][i]
                value += phi1 / (1.0 + math.exp(-phi2 * (v + phi3))) - float(self._sig0[i])
            out.append(value)
        return out

    @property
    def active(self) -> bool:
        """Whether any friction is present."""
        return any(self.viscous) or any(self.coulomb) or any(self.stribeck) or any(self.load) or bool(self.sigmoid)

    @property
    def in_model_class(self) -> bool:
        """Whether a calibrated model can represent this friction exactly: viscous and tanh-Coulomb only (a
        model's load term acts on the measured torque, the plant's on the true one; Stribeck is in no model)."""
        return not (any(self.stribeck) or any(self.load) or self.sigmoid)

    def to_dict(self) -> dict[str, object]:
        """Plain-data form."""
        return {"viscous": list(self.viscous), "coulomb": list(self.coulomb), "smoothing": self.smoothing,
                "stribeck": list(self.stribeck), "stribeck_velocity": self.stribeck_velocity, "load": list(self.load),
                "sigmoid": [list(s) for s in self.sigmoid]}
