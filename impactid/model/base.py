"""The model interface: what estimators, the shared stage and calibration know of a robot.

A :class:`RobotModel` is a rigid-body model of a serial arm with ``n`` revolute joints on a fixed base,
plus the joint friction it knows.  Two implementations share it: the paper's analytic planar arm
(:class:`impactid.model.planar3.Planar3Model`) and any URDF on Pinocchio
(:class:`impactid.model.urdf.URDFModel`).  Nothing outside ``impactid/model/`` (and the planar closed-form
solver) depends on which one it is.

Conventions
-----------
* Link ``k`` (1-based) is the body moved by movable joint ``k``, with every body rigidly attached to it
  by fixed joints.  Its frame is joint ``k``'s frame.
* World frame: z up, gravity ``-gravity`` along z (m/s^2).
* Every dynamics method is vectorized: ``q``, ``qd``, ``qdd`` of shape ``(..., n)`` (rad, rad/s,
  rad/s^2) give torques of shape ``(..., n)`` (N m) and matrices of shape ``(..., n, n)``.  A single
  sample (shape ``(n,)``) takes a fast path meant for a control tick.
* Jacobians map joint velocities to world-aligned velocities: rows ``(vx, vy, vz)`` of a point, or
  ``(vx, vy, vz, wx, wy, wz)`` of a link frame (linear velocity of the frame's origin first).
* The external joint torque of a world-frame force F at a world point p on link k is
  ``point_jacobian(q, k, p).T @ F``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

GRAVITY = 9.81
"""Magnitude of gravity in m/s^2, acting along -z."""


@dataclass(frozen=True)
class JointFriction:
    """Joint friction a model knows, per joint i (every term opposes the motion except the offsets):

        tau_f = viscous q_dot + [coulomb + stribeck exp(-(q_dot / stribeck_velocity)^2)] tanh(q_dot / smoothing)
                + phi1 / (1 + exp(-phi2 (q_dot + phi3))) - phi1 / (1 + exp(-phi2 phi3))
                + offset + a sin(q_i) + b cos(q_i)
                + load |tau_m| tanh(q_dot / smoothing)

    * Viscous, tanh-smoothed Coulomb and the Stribeck rise of static friction at low speed
      (Armstrong-Helouvry's model; ``stribeck_velocity`` is its decay speed per joint).
    * The sigmoid model identified on the Franka Emika Panda (Gaz, Cognetti, Oliva, Robuffo Giordano and De
      Luca, IEEE RA-L 2019, eq. 9; ``sigmoid = (phi1, phi2, phi3)``, each one value per joint, zero at rest).
    * The offset is the constant term of Gautier's friction model (an asymmetry of the drive, or a
      joint-torque sensor's bias); ``position = (a, b)`` a position-dependent offset per joint (the first
      harmonic of the joint's own angle: a drive's position ripple, or what the rigid-body model leaves of
      gravity on that joint).  Both are zero unless identified.
    * The load term is the dry friction of a gear that grows with the torque it transmits (Hamon, Gautier
      & Garrec, ICRA 2011): it depends on the measured motor torque, so it is not part of :meth:`torque`
      but of :meth:`transmitted`, which the estimators apply to the measured torque.

    Parameters
    ----------
    viscous : tuple of float, shape (n,)
        Viscous coefficients, N m s/rad.
    coulomb : tuple of float, shape (n,)
        Coulomb levels, N m.
    smoothing : float
        Velocity scale of the tanh that smooths the Coulomb term, rad/s.
    offset : tuple of float, shape (n,)
        Constant torque per joint, N m (any sign; empty means zero).
    load : tuple of float, shape (n,)
        Load-dependent dry friction per joint, a fraction of the transmitted torque (non-negative;
        empty means zero).
    stribeck : tuple of float, shape (n,)
        Static friction above the Coulomb level at rest, N m (non-negative; empty means zero).
    stribeck_velocity : tuple of float, shape (n,)
        Decay speed of the Stribeck term per joint, rad/s (positive; empty means 0.05 rad/s).
    sigmoid : tuple of three tuples of float, each shape (n,)
        (phi1 in N m, non-negative; phi2 in s/rad, positive; phi3 in rad/s) of the sigmoid term (empty: none).
    position : tuple of two tuples of float, each shape (n,)
        (a, b) of the position-dependent offset a sin q_i + b cos q_i, N m (empty: none).
    """

    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]
    smoothing: float = 0.01
    offset: tuple[float, ...] = ()
    load: tuple[float, ...] = ()
    stribeck: tuple[float, ...] = ()
    stribeck_velocity: tuple[float, ...] = ()
    sigmoid: tuple[tuple[float, ...], ...] = ()
    position: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        fv = tuple(float(x) for x in self.viscous)
        fc = tuple(float(x) for x in self.coulomb)
        n = len(fv)
        if len(fv) != len(fc):
            raise ValueError(f"friction: {len(fv)} viscous and {len(fc)} Coulomb coefficients")
        if not (np.all(np.isfinite(fv + fc)) and np.isfinite(self.smoothing) and self.smoothing > 0):
            raise ValueError("friction coefficients must be finite and the smoothing positive")
        if min(fv + fc, default=0.0) < 0:
            raise ValueError("friction coefficients must be non-negative (friction opposes motion)")
        off = tuple(float(x) for x in self.offset) if len(self.offset) else (0.0,) * len(fv)
        if len(off) != len(fv) or not np.all(np.isfinite(off)):
            raise ValueError(f"friction: {len(off)} offsets for {len(fv)} joints (they must be finite)")
        object.__setattr__(self, "viscous", fv)
        object.__setattr__(self, "coulomb", fc)
        object.__setattr__(self, "smoothing", float(self.smoothing))
        object.__setattr__(self, "offset", off)
        load = tuple(float(x) for x in self.load) if len(self.load) else (0.0,) * len(fv)
        if len(load) != len(fv) or not np.all(np.isfinite(load)) or min(load, default=0.0) < 0 or max(load, default=0.0) >= 1:
            raise ValueError(f"friction: {len(load)} load coefficients for {len(fv)} joints (each in [0, 1))")
        object.__setattr__(self, "load", load)
        fs = tuple(float(x) for x in self.stribeck) if len(self.stribeck) else (0.0,) * n
        vs = tuple(float(x) for x in self.stribeck_velocity) if len(self.stribeck_velocity) else (0.05,) * n
        if len(fs) != n or len(vs) != n or not np.all(np.isfinite(fs + vs)) or min(fs, default=0.0) < 0 \
                or min(vs, default=1.0) <= 0:
            raise ValueError(f"friction: Stribeck levels (>= 0) and speeds (> 0) must be {n} finite numbers each")
        object.__setattr__(self, "stribeck", fs)
        object.__setattr__(self, "stribeck_velocity", vs)
        sig: tuple[tuple[float, ...], ...] = ()
        if len(self.sigmoid):
            sig = tuple(tuple(float(x) for x in row) for row in self.sigmoid)
            if len(sig) != 3 or any(len(row) != n for row in sig) or not np.all(np.isfinite(sig)):
                raise ValueError(f"friction: sigmoid must be (phi1, phi2, phi3), each {n} finite numbers")
            if min(sig[0]) < 0 or min(sig[1]) <= 0:
                raise ValueError("friction: the sigmoid's phi1 must be >= 0 and phi2 > 0 (friction opposes motion)")
            if not any(sig[0]):
                sig = ()
        object.__setattr__(self, "sigmoid", sig)
        pos: tuple[tuple[float, ...], ...] = ()
        if len(self.position):
            pos = tuple(tuple(float(x) for x in row) for row in self.position)
            if len(pos) != 2 or any(len(row) != n for row in pos) or not np.all(np.isfinite(pos)):
                raise ValueError(f"friction: position must be (a, b), each {n} finite numbers")
            if not any(pos[0] + pos[1]):
                pos = ()
        object.__setattr__(self, "position", pos)

    @classmethod
    def none(cls, n: int) -> "JointFriction":
        """No friction on ``n`` joints."""
        return cls(viscous=(0.0,) * n, coulomb=(0.0,) * n)

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.viscous)

    @property
    def active(self) -> bool:
        """Whether any coefficient of :meth:`torque` is non-zero."""
        return (any(self.viscous) or any(self.coulomb) or any(self.offset) or any(self.stribeck)
                or bool(self.sigmoid) or bool(self.position))

    @property
    def kernel_exact(self) -> bool:
        """Whether :meth:`as_array` holds every term of :meth:`torque` (no Stribeck, sigmoid or position term)."""
        return not (any(self.stribeck) or self.sigmoid or self.position)

    @property
    def needs_position(self) -> bool:
        """Whether :meth:`torque` depends on the joint positions (a position-dependent offset)."""
        return bool(self.position)

    def torque(self, qd: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """Friction torque at joint velocities ``qd`` (..., n) (and positions ``q``, same shape, which the
        position-dependent offset needs), N m."""
        qd = np.asarray(qd, dtype=float)
        sign = np.tanh(qd / self.smoothing)
        level = np.asarray(self.coulomb)
        if any(self.stribeck):
            level = level + np.asarray(self.stribeck) * np.exp(-np.square(qd / np.asarray(self.stribeck_velocity)))
        out = np.asarray(self.viscous) * qd + level * sign
        if any(self.offset):
            out = out + np.asarray(self.offset)
        if self.sigmoid:
            phi1, phi2, phi3 = (np.asarray(x) for x in self.sigmoid)
            out = out + sigmoid_friction(qd, phi1, phi2, phi3)
        if self.position:
            if q is None:
                raise ValueError("this friction has a position-dependent offset: torque() needs the positions")
            q = np.asarray(q, dtype=float)
            out = out + np.asarray(self.position[0]) * np.sin(q) + np.asarray(self.position[1]) * np.cos(q)
        return out

    @property
    def load_active(self) -> bool:
        """Whether the model knows a load-dependent friction term."""
        return any(self.load)

    def transmitted(self, tau_m: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The measured motor torque less the load-dependent friction it causes, tau_m - load |tau_m|
        tanh(q_dot / smoothing); shape like ``tau_m`` (..., n), N m (``tau_m`` itself without a load term)."""
        if not self.load_active:
            return tau_m
        tau_m = np.asarray(tau_m, dtype=float)
        return tau_m - np.asarray(self.load) * np.abs(tau_m) * np.tanh(np.asarray(qd, dtype=float) / self.smoothing)

    def as_array(self) -> np.ndarray:
        """Viscous (n), Coulomb (n), smoothing, offset (n) as one array of shape (3 n + 1,), for compiled
        kernels (the load term is applied to the torque, see :meth:`transmitted`; a kernel is exact only when
        :attr:`kernel_exact`)."""
        return np.array([*self.viscous, *self.coulomb, self.smoothing, *self.offset])

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        out: dict[str, Any] = {"viscous": list(self.viscous), "coulomb": list(self.coulomb), "smoothing": self.smoothing}
        if any(self.offset):
            out["offset"] = list(self.offset)
        if any(self.load):
            out["load"] = list(self.load)
        if any(self.stribeck):
            out["stribeck"] = list(self.stribeck)
            out["stribeck_velocity"] = list(self.stribeck_velocity)
        if self.sigmoid:
            out["sigmoid"] = [list(row) for row in self.sigmoid]
        if self.position:
            out["position"] = [list(row) for row in self.position]
        return out

    @classmethod
    def from_dict(cls, data: Any, n: int) -> "JointFriction":
        """Inverse of :meth:`to_dict`; unknown keys and wrong lengths are errors naming them."""
        if data is None:
            return cls.none(n)
        if not isinstance(data, dict):
            raise ValueError("model 'friction' must be a table with viscous, coulomb and smoothing")
        known = {"viscous", "coulomb", "smoothing", "offset", "load", "stribeck", "stribeck_velocity", "sigmoid", "position"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown friction key {unknown[0]!r}")
        out: dict[str, Any] = {}
        for key in ("viscous", "coulomb", "offset", "load", "stribeck", "stribeck_velocity"):
            value = data.get(key, [0.05 if key == "stribeck_velocity" else 0.0] * n)
            if not (isinstance(value, list) and len(value) == n and all(_is_number(v) for v in value)):
                raise ValueError(f"model friction {key!r} must be a list of {n} numbers")
            out[key] = tuple(float(v) for v in value)
        for key, rows in (("sigmoid", 3), ("position", 2)):
            value = data.get(key, [])
            if value == []:
                out[key] = ()
                continue
            if not (isinstance(value, list) and len(value) == rows and all(
                    isinstance(row, list) and len(row) == n and all(_is_number(v) for v in row) for row in value)):
                raise ValueError(f"model friction {key!r} must be {rows} lists of {n} numbers")
            out[key] = tuple(tuple(float(v) for v in row) for row in value)
        smoothing = data.get("smoothing", 0.01)
        if not _is_number(smoothing):
            raise ValueError("model friction 'smoothing' must be a number")
        return cls(smoothing=float(smoothing), **out)


def sigmoid_friction(qd: np.ndarray, phi1: np.ndarray, phi2: np.ndarray, phi3: np.ndarray) -> np.ndarray:
    """Gaz et al.'s sigmoid friction phi1 / (1 + exp(-phi2 (q_dot + phi3))) - phi1 / (1 + exp(-phi2 phi3)), N m,
    written with tanh (overflow-free): phi1 / 2 [tanh(phi2 (q_dot + phi3) / 2) - tanh(phi2 phi3 / 2)]."""
    return 0.5 * phi1 * (np.tanh(0.5 * phi2 * (qd + phi3)) - np.tanh(0.5 * phi2 * phi3))


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


class RobotModel(ABC):
    """Rigid-body dynamics and kinematics of a serial arm, as an estimator knows it (never the simulator).

    Subclasses implement the abstract primitives; everything else is derived here.  Models are
    immutable: methods like :meth:`with_friction` return new models.

    Attributes
    ----------
    robot : str
        Name of the robot (``"planar3"``, ``"panda"``, ...), as in :mod:`impactid.robots`.
    source : str
        Where the parameters come from (``"nominal"``, ``"exact"``, ``"calibrated"``, ...), for reports.
    friction : JointFriction
        Joint friction the model knows (none for a nominal model).
    total_mass : float or None
        Mass of the whole arm in kg (the base-wrench pipeline needs it; joint torques do not).
    gravity : float
        Magnitude of gravity, m/s^2.
    """

    robot: str
    source: str
    friction: JointFriction
    total_mass: float | None
    gravity: float

    # ----------------------------------------------------------------- identity
    @property
    @abstractmethod
    def n_joints(self) -> int:
        """Number of movable joints n."""

    @property
    def planar(self) -> bool:
        """Whether the arm moves in the vertical plane Oxz only (the paper's arm)."""
        return False

    @property
    @abstractmethod
    def link_names(self) -> tuple[str, ...]:
        """Name of each link 1..n (for reports)."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Name of each movable joint 1..n (a URDF's joint names; ``joint1``.. otherwise)."""
        return tuple(f"joint{k + 1}" for k in range(self.n_joints))

    # ------------------------------------------------------------- primitives
    @abstractmethod
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q), shape ``q.shape[:-1] + (n, n)``, kg m^2."""

    @abstractmethod
    def rigid_bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q_dot) q_dot + g(q), without friction; shape like ``q``, N m."""

    @abstractmethod
    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques g(q); shape like ``q``, N m."""

    @abstractmethod
    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q_dot)^T q_dot, whose entry i is (1/2) q_dot^T (dM/dq_i) q_dot; shape like ``q``, N m.

        The momentum observer needs it (C + C^T = dM/dt).
        """

    @abstractmethod
    def potential_energy(self, q: np.ndarray) -> np.ndarray:
        """Gravitational potential energy, shape ``q.shape[:-1]``, J (any constant offset)."""

    @abstractmethod
    def link_pose(self, q: np.ndarray, link: int) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (..., 3, 3) and origin (..., 3) of link ``link``'s frame, m."""

    @abstractmethod
    def frame_jacobian(self, q: np.ndarray, link: int) -> np.ndarray:
        """Jacobian of link ``link``'s frame, world-aligned, at its origin; shape ``(..., 6, n)``."""

    @abstractmethod
    def joint_frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (..., n, 3) and unit axes (..., n, 3) of every joint (for drawing and geometry)."""

    @abstractmethod
    def linear_momentum_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_P with P = J_P(q) q_dot the arm's linear momentum, shape ``(..., 3, n)``, kg m."""

    @abstractmethod
    def linear_momentum_bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dJ_P/dt q_dot, shape ``(..., 3)``, N: the rate of linear momentum at zero joint acceleration."""

    @property
    @abstractmethod
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the rigid-body parameters the dynamics are linear in (the regressor's columns)."""

    @abstractmethod
    def parameters(self) -> np.ndarray:
        """The model's rigid-body parameter vector, shape ``(p,)``, in the order of :attr:`parameter_names`."""

    @abstractmethod
    def regressor(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Y with ``rigid_bias + M qdd = Y @ parameters()``; shape ``(..., n, p)``."""

    @abstractmethod
    def with_parameters(self, parameters: np.ndarray, source: str) -> "RobotModel":
        """The same robot with another rigid-body parameter vector (e.g. from calibration)."""

    @abstractmethod
    def with_friction(self, friction: JointFriction) -> "RobotModel":
        """The same model knowing ``friction``."""

    @abstractmethod
    def with_unidentifiable_of(self, other: "RobotModel") -> "RobotModel":
        """This model with what joint torques cannot identify taken from ``other`` (the planar arm's l3 and
        total mass; a URDF robot's mass distribution for the base-wrench balance)."""

    def validate(self) -> None:
        """Raise ValueError unless the parameters are physical (each implementation says what it checks;
        :func:`impactid.model.files.check_physical` is the whole feasibility check)."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-friendly; :func:`impactid.model.load_model` reads it back)."""

    # ---------------------------------------------------------------- derived
    def friction_torque(self, qd: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """Joint friction the model knows; shape like ``qd``, N m (``q``: the positions, which a
        position-dependent offset needs)."""
        return self.friction.torque(qd, q)

    @property
    def armature(self) -> tuple[float, ...]:
        """Reflected rotor inertia per joint, kg m^2, added to the diagonal of M (zeros unless identified)."""
        return (0.0,) * self.n_joints

    @property
    def supports_armature(self) -> bool:
        """Whether :meth:`with_armature` can give this model a reflected rotor inertia."""
        return False

    def with_armature(self, armature: Any) -> "RobotModel":
        """The same model with a reflected rotor inertia per joint (kg m^2, each >= 0)."""
        raise NotImplementedError(f"{self.robot}: this model cannot carry a reflected rotor inertia")

    def bias_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q_dot) q_dot + g(q) + friction: everything but the inertial term; shape like ``q``, N m."""
        out = self.rigid_bias(q, qd)
        if self.friction.active:
            out = out + self.friction_torque(qd, q)
        return out

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis and centrifugal torques C(q, q_dot) q_dot; shape like ``q``, N m."""
        return self.rigid_bias(q, qd) - self.gravity_torque(q)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """M(q) q_ddot + C(q, q_dot) q_dot + g(q) + friction; shape like ``q``, N m."""
        return np.einsum("...jk,...k->...j", self.mass_matrix(q), np.asarray(qdd, dtype=float)) + self.bias_torque(q, qd)

    def mass_and_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M(q), bias_torque(q, q_dot)) in one call (shapes (..., n, n) and (..., n))."""
        return self.mass_matrix(q), self.bias_torque(q, qd)

    def step_kernel(self) -> tuple[np.ndarray, int] | None:
        """The model packed for the compiled streaming steps, or None when it has none.

        Returns ``(packed, work)``: a float array (its entry 0 the kind: 0 the planar arm's analytic terms,
        1 a serial chain of revolute joints) that :func:`impactid.model.kernels.model_inverse_dynamics` and
        :func:`impactid.model.kernels.model_mass_and_bias` read, and the length of the scratch array they
        need.  The compiled terms equal this model's own single-sample ones (tests); a model whose friction
        has terms the kernels lack (:attr:`JointFriction.kernel_exact` false) has none.
        """
        return None

    def momentum_input(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p, w): the generalized momentum M q_dot and w = C^T q_dot - g - friction, so that
        p_dot = tau_m + w + tau_ext (the momentum observer's balance); each shaped like ``q``."""
        qd = np.asarray(qd, dtype=float)
        w = self.coriolis_transpose(q, qd) - self.gravity_torque(q)
        if self.friction.active:
            w = w - self.friction_torque(qd, q)
        return self.momentum(q, qd), w

    def momentum(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Generalized momentum p = M(q) q_dot; shape like ``q``, N m s."""
        return np.einsum("...jk,...k->...j", self.mass_matrix(q), np.asarray(qd, dtype=float))

    def total_energy(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Kinetic plus potential energy, shape ``q.shape[:-1]``, J."""
        return self.kinetic_energy(q, qd) + self.potential_energy(q)

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """(1/2) q_dot^T M q_dot; shape ``q.shape[:-1]``, J."""
        qd = np.asarray(qd, dtype=float)
        return 0.5 * np.einsum("...j,...j->...", qd, self.momentum(q, qd))

    def point_jacobian(self, q: np.ndarray, link: int, point: np.ndarray) -> np.ndarray:
        """Linear-velocity Jacobian of a world point fixed to link ``link``; shape ``(..., 3, n)``.

        Parameters
        ----------
        q : numpy.ndarray, shape (..., n)
        link : int
            1-based link.
        point : numpy.ndarray, shape (..., 3)
            World position of the point at ``q``, m.
        """
        jac = self.frame_jacobian(q, link)
        _, origin = self.link_pose(q, link)
        r = np.asarray(point, dtype=float) - origin
        # v_p = v_o + w x r = v_o - r x w
        return jac[..., :3, :] - np.cross(r[..., :, None], jac[..., 3:, :], axis=-2)

    def world_point(self, q: np.ndarray, link: int, local: np.ndarray) -> np.ndarray:
        """World position of a point given in link ``link``'s frame; shape ``(..., 3)``, m."""
        rot, origin = self.link_pose(q, link)
        return origin + np.einsum("...ij,...j->...i", rot, np.asarray(local, dtype=float))

    def joint_wrench(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, link: int) -> np.ndarray:
        """The wrench the links before ``link`` apply to links ``link``..n through joint ``link`` in free
        motion (no external force), by Newton-Euler on the model's mass distribution.

        Parameters
        ----------
        q, qd, qdd : numpy.ndarray, shape (..., n)
            Joint positions (rad), velocities (rad/s), accelerations (rad/s^2).
        link : int
            1-based link (an in-chain force/torque sensor at its frame's origin sees this wrench).

        Returns
        -------
        numpy.ndarray, shape (..., 6)
            Force (N) and moment about the origin of ``link``'s frame (N m), world-aligned.  Its moment
            along joint ``link``'s axis is the rigid-body joint torque of that joint.
        """
        raise NotImplementedError(f"{self.robot}: this model gives no joint wrench")

    def check_link(self, link: int) -> None:
        """Raise ValueError unless ``link`` is 1..n."""
        if not (isinstance(link, (int, np.integer)) and 1 <= int(link) <= self.n_joints):
            raise ValueError(f"link must be 1..{self.n_joints}, got {link!r}")

    def describe(self) -> str:
        """One line for reports: robot, joints, parameter source."""
        return f"{self.robot} ({self.n_joints} joints, {self.source} model)"
