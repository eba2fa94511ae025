"""Analytic dynamics of the 3-DoF planar arm: Eq. (6)-(8) of the paper, with its slips fixed.

The rigid-body dynamics of the arm depend on the masses, centres of mass and inertias only through
nine lumped parameters (they are linear in them), so a model is its link lengths (kinematics) plus
the vector ``theta`` of those nine parameters:

====  =========================================================  ======
name  definition                                                 unit
====  =========================================================  ======
a1    I_G1 + m1 lG1^2 + (m2 + m3 + m4) l1^2                       kg m^2
a2    I_G2 + m2 lG2^2 + (m3 + m4) l2^2                            kg m^2
a3    I_G3 + m3 lG3^2 + m4 l3^2                                   kg m^2
b12   (m2 lG2 + (m3 + m4) l2) l1                                  kg m^2
b13   (m3 lG3 + m4 l3) l1                                         kg m^2
b23   (m3 lG3 + m4 l3) l2                                         kg m^2
g1    m1 lG1 + (m2 + m3 + m4) l1                                  kg m
g2    m2 lG2 + (m3 + m4) l2                                       kg m
g3    m3 lG3 + m4 l3                                              kg m
====  =========================================================  ======

Every method accepts one sample (shape ``(3,)``) or a batch (shape ``(N, 3)``, or any leading
shape) and is vectorized over the batch; a single sample takes compiled kernels
(:mod:`impactid.model.kernels`), fast enough for a control tick.  Angles in rad, torques in N m.
The class implements :class:`impactid.model.base.RobotModel`; the arm moves in the vertical plane
Oxz, its joints turn about -y, and link i's frame sits at joint i with its x axis along the link.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from impactid.model.base import GRAVITY, JointFriction, RobotModel
from impactid.model.regressor import THETA_NAMES
from impactid.robots.planar_arm import RobotParams



def lumped_parameters(params: RobotParams) -> np.ndarray:
    """The nine lumped dynamic parameters of ``params`` (see the module docstring).

    Parameters
    ----------
    params : RobotParams
        Physical parameters.

    Returns
    -------
    numpy.ndarray, shape (9,)
        ``theta`` in the order of :data:`THETA_NAMES`.
    """
    l1, l2, l3 = params.lengths
    m1, m2, m3 = params.masses
    c1, c2, c3 = params.com
    m4 = params.tip_mass
    i1, i2, i3 = params.inertia_transverse
    return np.array(
        [
            i1 + m1 * c1**2 + (m2 + m3 + m4) * l1**2,
            i2 + m2 * c2**2 + (m3 + m4) * l2**2,
            i3 + m3 * c3**2 + m4 * l3**2,
            (m2 * c2 + (m3 + m4) * l2) * l1,
            (m3 * c3 + m4 * l3) * l1,
            (m3 * c3 + m4 * l3) * l2,
            m1 * c1 + (m2 + m3 + m4) * l1,
            m2 * c2 + (m3 + m4) * l2,
            m3 * c3 + m4 * l3,
        ]
    )


@functools.lru_cache(maxsize=1)
def _kernels():  # type: ignore[no-untyped-def]
    """The compiled single-sample kernels, imported on first use (numba costs 0.15 s to import)."""
    from impactid.model import kernels

    return kernels


def _angles(q: np.ndarray) -> tuple[np.ndarray, ...]:
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    return q1, q2, q3, q1 + q2, q1 + q2 + q3, q2 + q3



@dataclass(frozen=True)
class Planar3Model(RobotModel):
    """Dynamics model of the planar arm that an estimator knows (never the simulator).

    Parameters
    ----------
    lengths : tuple of 3 float
        Link lengths in m (the kinematics).
    theta : tuple of 9 float
        Lumped dynamic parameters, see :data:`THETA_NAMES`.
    gravity : float
        Magnitude of gravity in m/s^2 (acting along -z).
    source : str
        Where the parameters come from (``"nominal"``, ``"exact"``, ``"calibrated"``, ...), for reports.
    total_mass : float or None
        Mass of the whole arm in kg.  Joint torques do not depend on it (it is not among the lumped
        parameters); the base-wrench pipeline needs it for the arm's linear-momentum balance.
    friction : JointFriction
        Joint friction the model knows (none for the nominal model; identified by calibration).
    subtree_masses : tuple of 3 float or None
        Mass of links j..3 (and the tip mass) for j = 1, 2, 3, kg: what an in-chain force/torque sensor's
        compensation needs beside the lumped parameters (no joint torque depends on them).
    armature : tuple of 3 float
        Reflected rotor inertia per joint, kg m^2, added to the diagonal of M (zero unless identified: the
        lumped parameters cannot carry it, since a3 enters every entry of M).
    """

    lengths: tuple[float, float, float]
    theta: tuple[float, ...]
    gravity: float = GRAVITY
    source: str = "nominal"
    total_mass: float | None = None
    friction: JointFriction = field(default_factory=lambda: JointFriction.none(3))
    subtree_masses: tuple[float, float, float] | None = None
    armature: tuple[float, ...] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        lengths = tuple(float(x) for x in self.lengths)
        theta = tuple(float(x) for x in self.theta)
        if len(lengths) != 3 or len(theta) != 9:
            raise ValueError("Planar3Model needs 3 lengths and 9 lumped parameters")
        if len(self.friction.viscous) != 3:
            raise ValueError("Planar3Model needs friction coefficients for 3 joints")
        if not np.all(np.isfinite(lengths + theta)) or not np.isfinite(self.gravity):
            raise ValueError("Planar3Model parameters must be finite")
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "gravity", float(self.gravity))
        armature = tuple(float(x) for x in self.armature)
        if len(armature) != 3 or not np.all(np.isfinite(armature)) or min(armature) < 0:
            raise ValueError("Planar3Model needs 3 finite non-negative armature values (kg m^2)")
        object.__setattr__(self, "armature", armature)
        # the compiled kernels' arguments, built once (not per control tick); a friction with terms the
        # kernels lack (Stribeck, sigmoid, position-dependent) takes the vectorized path instead
        fric = self.friction.as_array()
        if any(armature):
            fric = np.concatenate([fric, armature])
        object.__setattr__(self, "_kernel", (np.asarray(theta), fric, float(self.gravity)))

    # ---------------------------------------------------------------- identity
    @property
    def robot(self) -> str:  # type: ignore[override]
        """``"planar3"``."""
        return "planar3"

    @property
    def n_joints(self) -> int:
        """Number of joints (3)."""
        return 3

    @property
    def planar(self) -> bool:
        """True: the arm moves in the vertical plane Oxz."""
        return True

    @property
    def link_names(self) -> tuple[str, ...]:
        """``("link1", "link2", "link3")``."""
        return ("link1", "link2", "link3")

    @classmethod
    def from_params(cls, params: RobotParams, source: str = "nominal") -> "Planar3Model":
        """Model computed from physical parameters."""
        masses = tuple(params.masses) + (params.tip_mass,)
        return cls(
            lengths=params.lengths,
            theta=tuple(lumped_parameters(params)),
            source=source,
            total_mass=sum(params.masses) + params.tip_mass,
            subtree_masses=tuple(float(sum(masses[j:])) for j in range(3)),  # type: ignore[arg-type]
        )

    @property
    def theta_array(self) -> np.ndarray:
        """``theta`` as an array of shape (9,)."""
        return np.asarray(self.theta)

    # ------------------------------------------------------------------ dynamics
    def _kernel_args(self) -> tuple[np.ndarray, np.ndarray, float]:
        return self._kernel  # type: ignore[attr-defined]

    def step_kernel(self) -> tuple[np.ndarray, int] | None:
        """``[0, 3, gravity, theta (9), friction (10, or 13 with the armature)]`` and 18 scratch entries
        (see :meth:`RobotModel.step_kernel`); None for a friction the kernels lack."""
        if not self.friction.kernel_exact:
            return None
        theta, fric, grav = self._kernel  # type: ignore[attr-defined]
        return np.concatenate([[0.0, 3.0, grav], theta, fric]), 18

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q), shape ``q.shape[:-1] + (3, 3)``, in kg m^2."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            return _kernels().dynamics_terms(*self._kernel_args(), q, np.zeros(3))[0]
        a1, a2, a3, b12, b13, b23 = self.theta[:6]
        _, q2, q3, _, _, q23 = _angles(q)
        c2, c3, c23 = np.cos(q2), np.cos(q3), np.cos(q23)
        m = np.empty(q.shape[:-1] + (3, 3))
        m[..., 0, 0] = a1 + a2 + a3 + 2 * b12 * c2 + 2 * b13 * c23 + 2 * b23 * c3
        m[..., 0, 1] = m[..., 1, 0] = a2 + a3 + b12 * c2 + b13 * c23 + 2 * b23 * c3
        m[..., 0, 2] = m[..., 2, 0] = a3 + b13 * c23 + b23 * c3
        m[..., 1, 1] = a2 + a3 + 2 * b23 * c3
        m[..., 1, 2] = m[..., 2, 1] = a3 + b23 * c3
        m[..., 2, 2] = a3
        if any(self.armature):
            m = m + np.diag(self.armature)
        return m

    def mass_matrix_gradient(self, q: np.ndarray) -> np.ndarray:
        """Partial derivatives dM/dq_i, shape ``q.shape[:-1] + (3, 3, 3)`` indexed ``[..., i, row, col]``."""
        q = np.asarray(q, dtype=float)
        b12, b13, b23 = self.theta[3:6]
        _, q2, q3, _, _, q23 = _angles(q)
        s2, s3, s23 = np.sin(q2), np.sin(q3), np.sin(q23)
        d = np.zeros(q.shape[:-1] + (3, 3, 3))
        # d/dq2
        d[..., 1, 0, 0] = -2 * b12 * s2 - 2 * b13 * s23
        d[..., 1, 0, 1] = d[..., 1, 1, 0] = -b12 * s2 - b13 * s23
        d[..., 1, 0, 2] = d[..., 1, 2, 0] = -b13 * s23
        # d/dq3
        d[..., 2, 0, 0] = -2 * b13 * s23 - 2 * b23 * s3
        d[..., 2, 0, 1] = d[..., 2, 1, 0] = -b13 * s23 - 2 * b23 * s3
        d[..., 2, 0, 2] = d[..., 2, 2, 0] = -b13 * s23 - b23 * s3
        d[..., 2, 1, 1] = -2 * b23 * s3
        d[..., 2, 1, 2] = d[..., 2, 2, 1] = -b23 * s3
        return d

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q_dot)^T q_dot, whose entry i is (1/2) q_dot^T (dM/dq_i) q_dot; shape like ``q``, N m."""
        qd = np.asarray(qd, dtype=float)
        d = self.mass_matrix_gradient(q)
        return 0.5 * np.einsum("...j,...ijk,...k->...i", qd, d, qd)

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis and centrifugal torques C(q, q_dot) q_dot of Eq. (7); shape like ``q``, N m."""
        qd = np.asarray(qd, dtype=float)
        d = self.mass_matrix_gradient(q)
        m_dot = np.einsum("...ijk,...i->...jk", d, qd)
        return np.einsum("...jk,...k->...j", m_dot, qd) - 0.5 * np.einsum("...j,...ijk,...k->...i", qd, d, qd)

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques g(q) of Eq. (8) (without the slip "-tau_i"); shape like ``q``, N m."""
        q = np.asarray(q, dtype=float)
        g1, g2, g3 = self.theta[6:9]
        q1, _, _, q12, q123, _ = _angles(q)
        c1, c12, c123 = np.cos(q1), np.cos(q12), np.cos(q123)
        g = self.gravity
        out = np.empty(q.shape)
        out[..., 2] = g * g3 * c123
        out[..., 1] = g * g2 * c12 + out[..., 2]
        out[..., 0] = g * g1 * c1 + out[..., 1]
        return out

    def rigid_bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q_dot) q_dot + g(q); shape like ``q``, N m."""
        return self.coriolis(q, qd) + self.gravity_torque(q)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """M(q) q_ddot + C(q, q_dot) q_dot + g(q) + the model's friction; shape like ``q``, N m."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1 and self.friction.kernel_exact:
            return _kernels().inverse_dynamics(*self._kernel_args(), q, np.asarray(qd, float), np.asarray(qdd, float))
        return super().inverse_dynamics(q, qd, qdd)

    def mass_and_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M(q), C q_dot + g + friction), one call; a single sample runs compiled."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1 and self.friction.kernel_exact:
            return _kernels().mass_and_bias(*self._kernel, q, np.asarray(qd, float))
        return self.mass_matrix(q), self.bias_torque(q, qd)

    def momentum_input(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M q_dot, C^T q_dot - g - friction); a single sample runs compiled."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1 and self.friction.kernel_exact:
            qd = np.asarray(qd, dtype=float)
            m, _, ct, g = _kernels().dynamics_terms(*self._kernel_args(), q, qd)
            return m @ qd, ct - g
        return super().momentum_input(q, qd)

    def total_energy(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Kinetic plus potential energy, J; a single sample runs compiled."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            return np.asarray(_kernels().total_energy(*self._kernel, q, np.asarray(qd, float)))
        return super().total_energy(q, qd)

    def potential_energy(self, q: np.ndarray) -> np.ndarray:
        """Gravitational potential energy relative to the horizontal through joint 1; in J."""
        q = np.asarray(q, dtype=float)
        g1, g2, g3 = self.theta[6:9]
        q1, _, _, q12, q123, _ = _angles(q)
        return self.gravity * (g1 * np.sin(q1) + g2 * np.sin(q12) + g3 * np.sin(q123))

    def linear_momentum_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_P with P = J_P(q) q_dot the arm's linear momentum; shape ``q.shape[:-1] + (3, 3)``, kg m.

        The arm's first moment of mass is sum_i g_i (cos phi_i, 0, sin phi_i), phi_i the absolute angle
        of link i, so J_P follows from the lumped gravity moments g1, g2, g3 alone (its y row is zero).
        """
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            return _kernels().linear_momentum_terms(self._kernel[0], q, np.zeros(3))[0]
        phi = np.cumsum(q, axis=-1)
        moments = np.asarray(self.theta[6:9])
        dx = -moments * np.sin(phi)  # d(first moment)/d(phi_i)
        dz = moments * np.cos(phi)
        jac = np.zeros(q.shape[:-1] + (3, 3))
        # joint k moves every link i >= k
        jac[..., 0, :] = np.cumsum(dx[..., ::-1], axis=-1)[..., ::-1]
        jac[..., 2, :] = np.cumsum(dz[..., ::-1], axis=-1)[..., ::-1]
        return jac

    def linear_momentum_bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dJ_P/dt q_dot = -sum_i g_i phi_dot_i^2 (cos phi_i, 0, sin phi_i), N; shape ``q.shape[:-1] + (3,)``."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            return _kernels().linear_momentum_terms(self._kernel[0], q, np.asarray(qd, float))[1]
        phi = np.cumsum(q, axis=-1)
        phid2 = np.cumsum(np.asarray(qd, dtype=float), axis=-1) ** 2
        moments = np.asarray(self.theta[6:9])
        out = np.zeros(q.shape[:-1] + (3,))
        out[..., 0] = -np.sum(moments * phid2 * np.cos(phi), axis=-1)
        out[..., 2] = -np.sum(moments * phid2 * np.sin(phi), axis=-1)
        return out

    # ---------------------------------------------------------------- kinematics
    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """World positions (x, y, z) of joints 1-3 and the tip; shape ``q.shape[:-1] + (4, 3)``, in m."""
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)
        lengths = np.asarray(self.lengths)
        out = np.zeros(q.shape[:-1] + (4, 3))
        out[..., 1:, 0] = np.cumsum(lengths * np.cos(phi), axis=-1)
        out[..., 1:, 2] = np.cumsum(lengths * np.sin(phi), axis=-1)
        return out

    def joint_frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (..., 3, 3) and axes (..., 3, 3): every axis is -y."""
        pos = self.joint_positions(q)[..., :3, :]
        axes = np.zeros(pos.shape)
        axes[..., 1] = -1.0
        return pos, axes

    def link_pose(self, q: np.ndarray, link: int) -> tuple[np.ndarray, np.ndarray]:
        """Rotation about -y by phi_link (x along the link, z toward the link's normal) and joint position."""
        self.check_link(link)
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)[..., link - 1]
        c, s = np.cos(phi), np.sin(phi)
        rot = np.zeros(q.shape[:-1] + (3, 3))
        rot[..., 0, 0], rot[..., 0, 2] = c, -s
        rot[..., 1, 1] = 1.0
        rot[..., 2, 0], rot[..., 2, 2] = s, c
        return rot, self.joint_positions(q)[..., link - 1, :]

    def frame_jacobian(self, q: np.ndarray, link: int) -> np.ndarray:
        """Linear velocity of joint ``link``'s position and angular velocity (about -y) of the link."""
        self.check_link(link)
        q = np.asarray(q, dtype=float)
        pos = self.joint_positions(q)
        origin = pos[..., link - 1, :]
        jac = np.zeros(q.shape[:-1] + (6, 3))
        for k in range(link):
            r = origin - pos[..., k, :]
            # (-y) x r = (-r_z, 0, r_x)
            jac[..., 0, k] = -r[..., 2]
            jac[..., 2, k] = r[..., 0]
            jac[..., 4, k] = -1.0
        return jac

    def joint_wrench(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, link: int) -> np.ndarray:
        """The wrench joint ``link`` transmits into links ``link``..3 in free motion, (..., 6), world-aligned at
        joint ``link``'s position (see :meth:`RobotModel.joint_wrench`).

        The links' first mass moments about their joints are the lumped g_k, so the subtree's momentum
        rate is m_sub a_joint + sum_k g_k (phi_dd_k n_k - phi_d_k^2 u_k) (u_k, n_k the link's axis and
        normal); the force adds m_sub g z.  The moment about +y is minus the rigid-body torque of the joint
        (the joints turn about -y).  Needs :attr:`subtree_masses`.
        """
        self.check_link(link)
        if self.subtree_masses is None:
            raise ValueError("planar3: the model has no subtree masses (an in-chain sensor's compensation needs them)")
        q, qd, qdd = (np.asarray(x, dtype=float) for x in (q, qd, qdd))
        phi, phid, phidd = np.cumsum(q, -1), np.cumsum(qd, -1), np.cumsum(qdd, -1)
        c, s = np.cos(phi), np.sin(phi)
        acc_x = -s * phidd - c * phid**2  # d^2/dt^2 of each link's unit axis (x, z components)
        acc_z = c * phidd - s * phid**2
        lengths, moments = np.asarray(self.lengths), np.asarray(self.theta[6:9])
        j = link - 1
        mass = self.subtree_masses[j]
        out = np.zeros(q.shape[:-1] + (6,))
        out[..., 0] = mass * np.sum(lengths[:j] * acc_x[..., :j], -1) + np.sum(moments[j:] * acc_x[..., j:], -1)
        out[..., 2] = (mass * np.sum(lengths[:j] * acc_z[..., :j], -1) + np.sum(moments[j:] * acc_z[..., j:], -1)
                       + mass * self.gravity)
        rigid = np.einsum("...jk,...k->...j", self.mass_matrix(q), qdd) + self.rigid_bias(q, qd)
        out[..., 4] = -rigid[..., j]
        return out

    def contact_point(self, q: np.ndarray, link: int, d: float | np.ndarray) -> np.ndarray:
        """World position of the point at distance ``d`` along link ``link`` (1-based) from its joint.

        Returns
        -------
        numpy.ndarray, shape ``q.shape[:-1] + (3,)``, in m.
        """
        self.check_link(link)
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)
        out = self.joint_positions(q)[..., link - 1, :].copy()
        d = np.asarray(d, dtype=float)
        out[..., 0] += d * np.cos(phi[..., link - 1])
        out[..., 2] += d * np.sin(phi[..., link - 1])
        return out

    def contact_jacobian(self, q: np.ndarray, link: int, d: float | np.ndarray) -> np.ndarray:
        """Linear-velocity Jacobian J_c of the point at distance ``d`` along ``link``; shape ``q.shape[:-1] + (3, 3)``.

        Rows are the world x, y, z velocity components (the y row is zero), columns the joints; the
        external joint torque of a world-frame force F = (Fx, Fy, Fz) is ``J_c^T F`` (Eq. 2).
        """
        return self.point_jacobian(q, link, self.contact_point(q, link, d))

    # ---------------------------------------------------------------- parameters
    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The nine lumped parameters (they are the arm's base parameters)."""
        return THETA_NAMES

    def parameters(self) -> np.ndarray:
        """``theta``, shape (9,)."""
        return self.theta_array.copy()

    def regressor(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Y (..., 3, 9), built term by term from the Lagrangian (:mod:`impactid.model.regressor`); the torque is
        Y theta + armature * q_ddot."""
        from impactid.model.regressor import regressor as lumped_regressor

        return lumped_regressor(q, qd, qdd, gravity=self.gravity, friction=False)

    def with_parameters(self, parameters: np.ndarray, source: str) -> "Planar3Model":
        """A model with lumped parameters ``parameters``; l1 and l2 follow from them.

        The lumped parameters contain the lengths Eq. (9) needs: b12 / g2 = b13 / g3 = l1 and
        b23 / g3 = l2 (least squares over both ratios for l1).  l3 enters no joint torque and stays.
        """
        theta = np.asarray(parameters, dtype=float)
        if theta.shape != (9,) or not np.all(np.isfinite(theta)):
            raise ValueError(f"planar3 needs 9 finite lumped parameters, got shape {theta.shape}")
        _, _, _, b12, b13, b23, _, g2, g3 = theta
        if not (g2 > 0 and g3 > 0):
            raise ValueError("the lumped parameters give non-positive mass moments g2, g3")
        l1 = float((b12 * g2 + b13 * g3) / (g2**2 + g3**2))
        l2 = float(b23 / g3)
        return replace(self, lengths=(l1, l2, self.lengths[2]), theta=tuple(theta), source=source)

    def with_unidentifiable_of(self, other: RobotModel) -> "Planar3Model":
        """l3, the total and the subtree masses from ``other`` (no joint torque depends on them)."""
        if not isinstance(other, Planar3Model):
            raise TypeError("a planar model takes its unidentifiable parameters from a planar model")
        return replace(self, lengths=(self.lengths[0], self.lengths[1], other.lengths[2]), total_mass=other.total_mass,
                       subtree_masses=other.subtree_masses)

    def with_friction(self, friction: JointFriction) -> "Planar3Model":
        """The same model knowing ``friction``."""
        return replace(self, friction=friction)

    @property
    def supports_armature(self) -> bool:
        """True: the model carries a reflected rotor inertia per joint."""
        return True

    def with_armature(self, armature: Any) -> "Planar3Model":
        """The same model with reflected rotor inertia ``armature`` (3,), kg m^2."""
        return replace(self, armature=tuple(float(x) for x in np.asarray(armature, dtype=float).ravel()))

    # ---------------------------------------------------------------- serialization
    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-friendly)."""
        return {
            "robot": "planar3",
            "lengths": list(self.lengths),
            "theta": dict(zip(THETA_NAMES, self.theta)),
            "gravity": self.gravity,
            "source": self.source,
            "total_mass": self.total_mass,
            "friction": self.friction.to_dict(),
            **({} if self.subtree_masses is None else {"subtree_masses": list(self.subtree_masses)}),
            **({"armature": list(self.armature)} if any(self.armature) else {}),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Planar3Model":
        """Inverse of :meth:`to_dict`, strict: unknown or missing keys, wrong types and non-physical values
        (see :meth:`validate`) are errors naming the key."""
        allowed = {"robot", "lengths", "theta", "gravity", "source", "total_mass", "friction", "subtree_masses", "armature"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"unknown model key {unknown[0]!r}")
        for key in ("lengths", "theta"):
            if key not in data:
                raise ValueError(f"model file is missing {key!r}")
        lengths = data["lengths"]
        if not (isinstance(lengths, list) and len(lengths) == 3 and all(_number(x) for x in lengths)):
            raise ValueError("model 'lengths' must be a list of 3 numbers (m)")
        theta = data["theta"]
        if not isinstance(theta, dict):
            raise ValueError("model 'theta' must be a table of the 9 named lumped parameters")
        missing = [n for n in THETA_NAMES if n not in theta]
        extra = sorted(set(theta) - set(THETA_NAMES))
        if missing or extra:
            raise ValueError(f"model 'theta' {'is missing ' + repr(missing[0]) if missing else 'has unknown ' + repr(extra[0])}")
        bad = [n for n in THETA_NAMES if not _number(theta[n])]
        if bad:
            raise ValueError(f"model 'theta' {bad[0]!r} must be a number")
        gravity = data.get("gravity", GRAVITY)
        total_mass = data.get("total_mass")
        if not _number(gravity) or not (total_mass is None or _number(total_mass)):
            raise ValueError("model 'gravity' and 'total_mass' must be numbers")
        subtree = data.get("subtree_masses")
        if subtree is not None and not (isinstance(subtree, list) and len(subtree) == 3
                                        and all(_number(x) and x > 0 for x in subtree)):
            raise ValueError("model 'subtree_masses' must be a list of 3 positive numbers (kg)")
        model = cls(
            lengths=tuple(float(x) for x in lengths),  # type: ignore[arg-type]
            theta=tuple(float(theta[n]) for n in THETA_NAMES),
            gravity=float(gravity),
            source=str(data.get("source", "file")),
            total_mass=None if total_mass is None else float(total_mass),
            friction=JointFriction.from_dict(data.get("friction"), 3),
            subtree_masses=None if subtree is None else tuple(float(x) for x in subtree),  # type: ignore[arg-type]
            armature=_armature(data.get("armature", [0.0, 0.0, 0.0])),
        )
        model.validate()
        return model

    def validate(self) -> None:
        """Raise ValueError unless the model is physical: positive lengths and inertias a_i, positive
        mass moments g_i, a positive-definite mass matrix, Earth's gravity, a positive total mass."""
        if min(self.lengths) <= 0:
            raise ValueError(f"model lengths must be positive, got {list(self.lengths)}")
        a = self.theta[:3]
        if min(a) <= 0:
            raise ValueError(f"model inertias a1, a2, a3 must be positive, got {list(a)}")
        if min(self.theta[6:9]) <= 0:
            raise ValueError(f"model mass moments g1, g2, g3 must be positive, got {list(self.theta[6:9])}")
        check_gravity(self.gravity)
        if self.total_mass is not None and not (np.isfinite(self.total_mass) and self.total_mass > 0):
            raise ValueError(f"model total_mass must be positive, got {self.total_mass!r}")
        poses = np.array([[0.0, q2, q3] for q2 in np.linspace(-np.pi, np.pi, 9) for q3 in np.linspace(-np.pi, np.pi, 9)])
        if np.min(np.linalg.eigvalsh(self.mass_matrix(poses))) <= 0:
            raise ValueError("model mass matrix is not positive definite (inconsistent lumped parameters)")


def check_gravity(gravity: float) -> None:
    """Raise ValueError unless ``gravity`` is a plausible magnitude of Earth's gravity (9.0-10.5 m/s^2)."""
    if not (np.isfinite(gravity) and 9.0 <= gravity <= 10.5):
        raise ValueError(f"model gravity {gravity!r} is not a magnitude of Earth's gravity (9.0-10.5 m/s^2, acting along -z)")


def _armature(value: Any) -> tuple[float, ...]:
    if not (isinstance(value, list) and len(value) == 3 and all(_number(x) for x in value)):
        raise ValueError("model 'armature' must be a list of 3 numbers (kg m^2)")
    return tuple(float(x) for x in value)


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and bool(np.isfinite(x))
