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

Every function accepts one sample (shape ``(3,)``) or a batch (shape ``(N, 3)``, or any leading
shape) and is vectorized over the batch.  Angles in rad, torques in N m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impactid.robot import GRAVITY, RobotParams

THETA_NAMES: tuple[str, ...] = ("a1", "a2", "a3", "b12", "b13", "b23", "g1", "g2", "g3")
"""Names of the lumped dynamic parameters, in the order of ``Planar3Model.theta``."""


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


def _angles(q: np.ndarray) -> tuple[np.ndarray, ...]:
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    return q1, q2, q3, q1 + q2, q1 + q2 + q3, q2 + q3


@dataclass(frozen=True)
class Planar3Model:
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
    friction_viscous, friction_coulomb : tuple of 3 float
        Joint friction the model knows, tau_f = fv q_dot + fc tanh(q_dot / friction_smoothing), in
        N m s/rad and N m (zero for the nominal model; identified by calibration).
    friction_smoothing : float
        Velocity scale of the Coulomb term's tanh, rad/s.
    """

    lengths: tuple[float, float, float]
    theta: tuple[float, ...]
    gravity: float = GRAVITY
    source: str = "nominal"
    total_mass: float | None = None
    friction_viscous: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction_coulomb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction_smoothing: float = 0.01

    def __post_init__(self) -> None:
        lengths = tuple(float(x) for x in self.lengths)
        theta = tuple(float(x) for x in self.theta)
        fv = tuple(float(x) for x in self.friction_viscous)
        fc = tuple(float(x) for x in self.friction_coulomb)
        if len(lengths) != 3 or len(theta) != 9 or len(fv) != 3 or len(fc) != 3:
            raise ValueError("Planar3Model needs 3 lengths, 9 lumped parameters and 3 + 3 friction coefficients")
        if not all(np.isfinite(lengths + theta + fv + fc)) or not self.friction_smoothing > 0:
            raise ValueError("Planar3Model parameters must be finite (and friction_smoothing positive)")
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "friction_viscous", fv)
        object.__setattr__(self, "friction_coulomb", fc)

    @property
    def n_joints(self) -> int:
        """Number of joints (3)."""
        return 3

    @classmethod
    def from_params(cls, params: RobotParams, source: str = "nominal") -> "Planar3Model":
        """Model computed from physical parameters."""
        return cls(
            lengths=params.lengths,
            theta=tuple(lumped_parameters(params)),
            source=source,
            total_mass=sum(params.masses) + params.tip_mass,
        )

    @property
    def theta_array(self) -> np.ndarray:
        """``theta`` as an array of shape (9,)."""
        return np.asarray(self.theta)

    @property
    def friction_array(self) -> np.ndarray:
        """Friction as one array (7,): viscous (3), Coulomb (3), smoothing — for the compiled kernels."""
        return np.array([*self.friction_viscous, *self.friction_coulomb, self.friction_smoothing])

    @property
    def has_friction(self) -> bool:
        """Whether the model knows any joint friction."""
        return any(self.friction_viscous) or any(self.friction_coulomb)

    def friction_torque(self, qd: np.ndarray) -> np.ndarray:
        """Joint friction the model knows, fv q_dot + fc tanh(q_dot / smoothing); shape like ``qd``, N m."""
        qd = np.asarray(qd, dtype=float)
        return np.asarray(self.friction_viscous) * qd + np.asarray(self.friction_coulomb) * np.tanh(
            qd / self.friction_smoothing
        )

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q), shape ``q.shape[:-1] + (3, 3)``, in kg m^2."""
        q = np.asarray(q, dtype=float)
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
        """C(q, q_dot)^T q_dot, whose entry i is (1/2) q_dot^T (dM/dq_i) q_dot; shape like ``q``, N m.

        This is the term De Luca's momentum observer needs (C + C^T = dM/dt).
        """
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

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """M(q) q_ddot + C(q, q_dot) q_dot + g(q) + the model's friction; shape like ``q``, N m."""
        qdd = np.asarray(qdd, dtype=float)
        return (
            np.einsum("...jk,...k->...j", self.mass_matrix(q), qdd)
            + self.bias_torque(q, qd)
        )

    def bias_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q_dot) q_dot + g(q) + friction: everything but the inertial term; shape like ``q``, N m."""
        out = self.coriolis(q, qd) + self.gravity_torque(q)
        if self.has_friction:
            out = out + self.friction_torque(qd)
        return out

    def momentum(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Generalized momentum p = M(q) q_dot; shape like ``q``, in N m s."""
        return np.einsum("...jk,...k->...j", self.mass_matrix(q), np.asarray(qd, dtype=float))

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Kinetic energy (1/2) q_dot^T M q_dot; shape ``q.shape[:-1]``, in J."""
        qd = np.asarray(qd, dtype=float)
        return 0.5 * np.einsum("...j,...j->...", qd, self.momentum(q, qd))

    def potential_energy(self, q: np.ndarray) -> np.ndarray:
        """Gravitational potential energy relative to the horizontal through joint 1; in J."""
        q = np.asarray(q, dtype=float)
        g1, g2, g3 = self.theta[6:9]
        q1, _, _, q12, q123, _ = _angles(q)
        return self.gravity * (g1 * np.sin(q1) + g2 * np.sin(q12) + g3 * np.sin(q123))

    def linear_momentum_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_P with P = J_P(q) q_dot the arm's linear momentum (Px, Pz); shape ``q.shape[:-1] + (2, 3)``, kg m.

        The arm's first moment of mass is sum_i g_i (cos phi_i, sin phi_i), phi_i the absolute angle of
        link i, so J_P follows from the lumped gravity moments g1, g2, g3 alone.
        """
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)
        moments = np.asarray(self.theta[6:9])
        dx = -moments * np.sin(phi)  # d(first moment)/d(phi_i)
        dz = moments * np.cos(phi)
        jac = np.empty(q.shape[:-1] + (2, 3))
        # joint k moves every link i >= k
        jac[..., 0, :] = np.cumsum(dx[..., ::-1], axis=-1)[..., ::-1]
        jac[..., 1, :] = np.cumsum(dz[..., ::-1], axis=-1)[..., ::-1]
        return jac

    def linear_momentum(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Linear momentum (Px, Pz) of the whole arm, kg m/s; shape ``q.shape[:-1] + (2,)``."""
        return np.einsum("...ij,...j->...i", self.linear_momentum_jacobian(q), np.asarray(qd, dtype=float))

    def centripetal_force(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dJ_P/dt q_dot = -sum_i g_i phi_dot_i^2 (cos phi_i, sin phi_i), N; shape ``q.shape[:-1] + (2,)``."""
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)
        phid2 = np.cumsum(np.asarray(qd, dtype=float), axis=-1) ** 2
        moments = np.asarray(self.theta[6:9])
        out = np.empty(q.shape[:-1] + (2,))
        out[..., 0] = -np.sum(moments * phid2 * np.cos(phi), axis=-1)
        out[..., 1] = -np.sum(moments * phid2 * np.sin(phi), axis=-1)
        return out

    # ---------------------------------------------------------------- kinematics
    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """World positions (x, y, z) of joints 1-3 and the tip; shape ``q.shape[:-1] + (4, 3)``, in m."""
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)
        lengths = np.asarray(self.lengths)
        steps_x = lengths * np.cos(phi)
        steps_z = lengths * np.sin(phi)
        out = np.zeros(q.shape[:-1] + (4, 3))
        out[..., 1:, 0] = np.cumsum(steps_x, axis=-1)
        out[..., 1:, 2] = np.cumsum(steps_z, axis=-1)
        return out

    def contact_point(self, q: np.ndarray, link: int, d: float | np.ndarray) -> np.ndarray:
        """World position of the point at distance ``d`` along link ``link`` (1-based) from its joint.

        Returns
        -------
        numpy.ndarray, shape ``q.shape[:-1] + (3,)``, in m.
        """
        _check_link(link)
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)
        base = self.joint_positions(q)[..., link - 1, :]
        d = np.asarray(d, dtype=float)
        out = base.copy()
        out[..., 0] += d * np.cos(phi[..., link - 1])
        out[..., 2] += d * np.sin(phi[..., link - 1])
        return out

    def contact_jacobian(self, q: np.ndarray, link: int, d: float | np.ndarray) -> np.ndarray:
        """Linear-velocity Jacobian J_c of the contact point; shape ``q.shape[:-1] + (3, 3)``.

        Rows are the world x, y, z velocity components (the y row is zero), columns the joints; the
        external joint torque of a world-frame force F = (Fx, Fy, Fz) is ``J_c^T F`` (Eq. 2).
        """
        _check_link(link)
        q = np.asarray(q, dtype=float)
        phi = np.cumsum(q, axis=-1)
        d = np.asarray(d, dtype=float)
        lengths = np.asarray(self.lengths)
        jac = np.zeros(q.shape[:-1] + (3, 3))
        for k in range(link):
            # Column k: sum over the segments from joint k up to the contact point.
            sx = d * -np.sin(phi[..., link - 1])
            sz = d * np.cos(phi[..., link - 1])
            for i in range(k, link - 1):
                sx = sx - lengths[i] * np.sin(phi[..., i])
                sz = sz + lengths[i] * np.cos(phi[..., i])
            jac[..., 0, k] = sx
            jac[..., 2, k] = sz
        return jac

    def to_dict(self) -> dict[str, object]:
        """Plain-data form (JSON-friendly)."""
        return {
            "robot": "planar3",
            "lengths": list(self.lengths),
            "theta": dict(zip(THETA_NAMES, self.theta)),
            "gravity": self.gravity,
            "source": self.source,
            "total_mass": self.total_mass,
            "friction": {
                "viscous": list(self.friction_viscous),
                "coulomb": list(self.friction_coulomb),
                "smoothing": self.friction_smoothing,
            },
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> "Planar3Model":
        """Inverse of :meth:`to_dict`; unknown or missing keys are errors naming the key."""
        allowed = {"robot", "lengths", "theta", "gravity", "source", "total_mass", "friction"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"unknown model key {unknown[0]!r}")
        if data.get("robot", "planar3") != "planar3":
            raise ValueError(f"unsupported robot {data.get('robot')!r}; only 'planar3' is known")
        for key in ("lengths", "theta"):
            if key not in data:
                raise ValueError(f"model file is missing {key!r}")
        theta = data["theta"]
        if not isinstance(theta, dict):
            raise ValueError("model 'theta' must be a table of the 9 named lumped parameters")
        missing = [n for n in THETA_NAMES if n not in theta]
        extra = sorted(set(theta) - set(THETA_NAMES))
        if missing or extra:
            raise ValueError(f"model 'theta' {'is missing ' + repr(missing[0]) if missing else 'has unknown ' + repr(extra[0])}")
        return cls(
            lengths=tuple(data["lengths"]),  # type: ignore[arg-type]
            theta=tuple(float(theta[n]) for n in THETA_NAMES),
            gravity=float(data.get("gravity", GRAVITY)),  # type: ignore[arg-type]
            source=str(data.get("source", "file")),
            total_mass=None if data.get("total_mass") is None else float(data["total_mass"]),  # type: ignore[arg-type]
            **_friction_from(data.get("friction")),
        )


def _friction_from(data: object) -> dict[str, object]:
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError("model 'friction' must be a table with viscous, coulomb and smoothing")
    unknown = sorted(set(data) - {"viscous", "coulomb", "smoothing"})
    if unknown:
        raise ValueError(f"unknown friction key {unknown[0]!r}")
    out: dict[str, object] = {}
    if "viscous" in data:
        out["friction_viscous"] = tuple(data["viscous"])
    if "coulomb" in data:
        out["friction_coulomb"] = tuple(data["coulomb"])
    if "smoothing" in data:
        out["friction_smoothing"] = float(data["smoothing"])
    return out


def _check_link(link: int) -> None:
    if link not in (1, 2, 3):
        raise ValueError(f"link must be 1, 2 or 3, got {link!r}")
