"""A robot model from URDF, on Pinocchio: the same interface as the analytic planar model.

Pinocchio's ``Model`` is stateless and its ``Data`` is scratch space; :class:`URDFModel` keeps one
``Model`` and one ``Data`` per thread (Pinocchio's own split).  Fixed joints are merged into their
parent body, so link ``k`` is the body moved by movable joint ``k`` with everything fixed to it.  Only
revolute joints are supported (continuous ones are read as revolute; prismatic ones must be locked by
the robot's description, see :mod:`impactid.robots`).

Per call here (Panda): rnea 1.3 us, crba 0.8 us, nonLinearEffects 1.2 us, computeCoriolisMatrix 2.3 us.
Batch methods loop over samples in Python around those calls (about 2-3 us per sample).

The rigid-body parameters are Pinocchio's standard dynamic parameters, ten per link about the link's
joint frame: m, m c (3), I (Ixx, Ixy, Iyy, Ixz, Iyz, Izz).
"""

from __future__ import annotations

import hashlib
import threading
from typing import Any, Callable

import numpy as np
import pinocchio as pin

from impactid.model.base import GRAVITY, JointFriction, RobotModel

PARAMETERS_PER_LINK = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
"""Pinocchio's order of a link's standard dynamic parameters."""

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def urdf_sha256(text: str) -> str:
    """SHA-256 of a URDF text (names the exact robot description in logs and model files)."""
    return hashlib.sha256(text.encode()).hexdigest()


class URDFModel(RobotModel):
    """Rigid-body model of a fixed-base serial arm described by URDF text.

    Parameters
    ----------
    urdf : str
        URDF XML text (mesh paths are not needed: Pinocchio reads the kinematics and inertias only).
    robot : str
        The robot's name, for reports and model files.
    source : str
        Where the parameters come from.
    friction : JointFriction or None
        Joint friction the model knows (default none).
    pin_model : pinocchio.Model or None
        Internal: a model to use instead of building one from ``urdf`` (parameter variants share it).
    """

    def __init__(
        self,
        urdf: str,
        robot: str,
        source: str = "nominal",
        friction: JointFriction | None = None,
        pin_model: Any = None,
    ) -> None:
        self._urdf = urdf
        self.robot = robot
        self.source = source
        if pin_model is None:
            from impactid.util.quiet import native_output_silenced

            with native_output_silenced():  # urdfdom prints its complaints on stderr itself
                pin_model = pin.buildModelFromXML(urdf)
        model = pin_model
        if model.nq != model.nv or model.njoints - 1 != model.nv:
            raise ValueError(f"{robot}: only 1-DoF revolute joints are supported (nq={model.nq}, nv={model.nv})")
        for k in range(1, model.njoints):
            kind = model.joints[k].shortname()
            if kind not in _AXES and kind != "JointModelRevoluteUnaligned":
                raise ValueError(f"{robot}: joint {model.names[k]!r} is {kind}; only revolute joints are supported")
        self._model = model
        self._mass_model = model  # centre-of-mass quantities (see with_parameters)
        self.friction = friction if friction is not None else JointFriction.none(model.nv)
        if len(self.friction.viscous) != model.nv:
            raise ValueError(f"{robot}: friction for {len(self.friction.viscous)} joints, the model has {model.nv}")
        self.gravity = float(np.linalg.norm(model.gravity.linear))
        self.total_mass = float(sum(model.inertias[k].mass for k in range(1, model.njoints)))
        self._local = threading.local()
        bodies: dict[int, str] = {}
        for frame in model.frames:
            if frame.type == pin.FrameType.BODY and frame.parentJoint not in bodies:
                bodies[frame.parentJoint] = frame.name
        self._link_names = tuple(bodies.get(k, model.names[k]) for k in range(1, model.njoints))
        self._axes_local = np.array([self._joint_axis(k) for k in range(1, model.njoints)])

    def _joint_axis(self, k: int) -> tuple[float, float, float]:
        joint = self._model.joints[k]
        kind = joint.shortname()
        if kind in _AXES:
            return _AXES[kind]
        return tuple(float(x) for x in np.asarray(joint.extract().axis).ravel())  # type: ignore[return-value]

    # ---------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        del state["_local"]  # per-thread scratch data is rebuilt where the model lands
        return state  # pinocchio.Model pickles exactly (boost serialization)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._local = threading.local()

    # ---------------------------------------------------------------- identity
    @property
    def n_joints(self) -> int:
        """Number of movable joints."""
        return int(self._model.nv)

    @property
    def link_names(self) -> tuple[str, ...]:
        """URDF name of the body moved by each joint."""
        return self._link_names

    @property
    def joint_names(self) -> tuple[str, ...]:
        """URDF names of the movable joints, in order."""
        return tuple(self._model.names[k] for k in range(1, self._model.njoints))

    @property
    def urdf(self) -> str:
        """The URDF text the model was built from."""
        return self._urdf

    @property
    def urdf_sha256(self) -> str:
        """SHA-256 of :attr:`urdf`."""
        return urdf_sha256(self._urdf)

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits from the URDF, rad (each (n,))."""
        return np.array(self._model.lowerPositionLimit), np.array(self._model.upperPositionLimit)

    @property
    def pin_model(self) -> Any:
        """The underlying ``pinocchio.Model`` (read it; do not modify it)."""
        return self._model

    @property
    def data(self) -> Any:
        """This thread's ``pinocchio.Data`` (scratch space)."""
        data = getattr(self._local, "data", None)
        if data is None:
            data = self._local.data = self._model.createData()
        return data

    @property
    def armature(self) -> tuple[float, ...]:
        """Reflected rotor inertia per joint, kg m^2 (Pinocchio's ``Model.armature``: crba and rnea add it to
        the diagonal of M; no URDF carries it, calibration identifies it)."""
        return tuple(float(x) for x in np.asarray(self._model.armature))

    @property
    def supports_armature(self) -> bool:
        """True: Pinocchio's model carries a reflected rotor inertia."""
        return True

    def with_armature(self, armature: Any) -> "URDFModel":
        """The same model with reflected rotor inertia ``armature`` (n,), kg m^2, each >= 0."""
        values = np.asarray(armature, dtype=float).ravel()
        if values.shape != (self.n_joints,) or not np.all(np.isfinite(values)) or values.min() < 0:
            raise ValueError(f"{self.robot}: the armature must be {self.n_joints} finite non-negative numbers (kg m^2)")
        model = pin.Model(self._model)
        model.armature = values
        out = URDFModel(self._urdf, self.robot, self.source, self.friction, pin_model=model)
        out.total_mass = self.total_mass
        out._mass_model = self._mass_model
        return out

    # ---------------------------------------------------------------- batching
    def _each(self, fn: Callable[..., Any], arrays: tuple[np.ndarray, ...], tail: tuple[int, ...]) -> np.ndarray:
        """Apply ``fn`` to every sample of ``arrays`` (each (..., n)); result (...,) + tail."""
        arrays = tuple(np.asarray(a, dtype=float) for a in arrays)
        lead = arrays[0].shape[:-1]
        flat = [a.reshape(-1, a.shape[-1]) for a in arrays]
        out = np.empty((flat[0].shape[0],) + tail)
        for i in range(flat[0].shape[0]):
            out[i] = np.reshape(fn(*(f[i] for f in flat)), tail)  # a 1-DoF arm's matrices come as vectors
        return out.reshape(lead + tail)

    def _chain_rows(self, *arrays: np.ndarray) -> tuple[np.ndarray, ...] | None:
        """``arrays`` (each (..., n), one shape) as C-contiguous float64 rows (N, n) for the compiled chain kernels
        (:mod:`impactid.model.kernels`: one compiled call per log instead of a Pinocchio call per sample, equal to
        Pinocchio's to ~1e-15 relative, tests), or None when this model has no packed chain (a branched tree, a
        friction the kernels lack) or the shapes differ."""
        if self.step_kernel() is None:
            return None
        rows = [np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, self.n_joints)) for a in arrays]
        if any(r.shape != rows[0].shape for r in rows) or np.shape(arrays[0]) != np.shape(arrays[-1]):
            return None
        return tuple(rows)

    def _check(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.n_joints,):
            raise ValueError(f"{self.robot}: expected {self.n_joints} joint values, got shape {q.shape}")
        return q

    # ---------------------------------------------------------------- dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) by the composite rigid body algorithm, shape (..., n, n)."""
        q = self._check(q)
        model, data, n = self._model, self.data, self.n_joints
        if q.ndim == 1:
            return np.array(pin.crba(model, data, q)).reshape(n, n)
        return self._each(lambda x: pin.crba(model, data, x), (q,), (n, n))

    def rigid_bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C q_dot + g by Pinocchio's nonLinearEffects, shape (..., n)."""
        q = self._check(q)
        model, data = self._model, self.data
        if q.ndim == 1:
            return np.array(pin.nonLinearEffects(model, data, q, np.asarray(qd, dtype=float)))
        return self._each(lambda a, b: pin.nonLinearEffects(model, data, a, b), (q, qd), (self.n_joints,))

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """g(q), shape (..., n)."""
        q = self._check(q)
        model, data = self._model, self.data
        if q.ndim == 1:
            return np.array(pin.computeGeneralizedGravity(model, data, q))
        return self._each(lambda a: pin.computeGeneralizedGravity(model, data, a), (q,), (self.n_joints,))

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C^T q_dot from Pinocchio's Coriolis matrix (M_dot = C + C^T), shape (..., n)."""
        q = self._check(q)
        model, data = self._model, self.data

        def one(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return pin.computeCoriolisMatrix(model, data, a, b).T @ b

        if q.ndim == 1:
            return one(q, np.asarray(qd, dtype=float))
        return self._each(one, (q, qd), (self.n_joints,))

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """rnea(q, q_dot, q_ddot) + friction, shape (..., n)."""
        q = self._check(q)
        model, data = self._model, self.data
        if q.ndim == 1:
            out = np.array(pin.rnea(model, data, q, np.asarray(qd, dtype=float), np.asarray(qdd, dtype=float)))
        else:
            rows = self._chain_rows(q, qd, qdd)
            if rows is not None:
                from impactid.model.kernels import chain_inverse_dynamics_rows

                out = np.empty_like(rows[0])
                chain_inverse_dynamics_rows(self.step_kernel()[0], *rows, out)  # friction included
                return out.reshape(q.shape)
            out = self._each(lambda a, b, c: pin.rnea(model, data, a, b, c), (q, qd, qdd), (self.n_joints,))
        if self.friction.active:
            out = out + self.friction_torque(qd, q)
        return out

    def step_kernel(self) -> tuple[np.ndarray, int] | None:
        """The chain packed for the compiled streaming steps (:data:`impactid.model.kernels.CHAIN_BLOCK`): gravity,
        per joint its placement, axis, link inertia and rotor inertia, then the friction; None for a branched
        tree or a friction the kernels lack.  Its Newton-Euler pass equals Pinocchio's rnea to ~1e-13 relative
        (tests)."""
        cached = self.__dict__.get("_step_kernel")
        if cached is not None:
            return cached
        model, n = self._model, self.n_joints
        if not self.friction.kernel_exact or any(model.parents[k] != k - 1 for k in range(1, model.njoints)):
            return None
        parts = [[1.0, float(n)], np.asarray(model.gravity.linear, dtype=float)]
        armature = np.asarray(model.armature, dtype=float)
        for k in range(1, model.njoints):
            placement, inertia = model.jointPlacements[k], model.inertias[k]
            parts += [np.asarray(placement.rotation, dtype=float).ravel(), np.asarray(placement.translation, dtype=float),
                      np.asarray(self._axes_local[k - 1], dtype=float), [float(inertia.mass)],
                      np.asarray(inertia.lever, dtype=float), np.asarray(inertia.inertia, dtype=float).ravel(),
                      [float(armature[k - 1])]]
        parts.append(self.friction.as_array())
        out = (np.ascontiguousarray(np.concatenate(parts)), 30 * n)  # kernels.chain_work(n), without importing numba
        self.__dict__["_step_kernel"] = out
        return out

    def mass_and_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, C q_dot + g + friction) in one pass per sample."""
        q = self._check(q)
        model, data, n = self._model, self.data, self.n_joints
        qd = np.asarray(qd, dtype=float)
        if q.ndim == 1:
            m = np.array(pin.crba(model, data, q))
            h = np.array(pin.nonLinearEffects(model, data, q, qd))
        elif (rows := self._chain_rows(q, qd)) is not None:
            from impactid.model.kernels import chain_mass_and_bias_rows

            m, h = np.empty(rows[0].shape + (n,)), np.empty_like(rows[0])
            chain_mass_and_bias_rows(self.step_kernel()[0], *rows, m, h)  # friction included
            return m.reshape(q.shape + (n,)), h.reshape(q.shape)
        else:
            m = self.mass_matrix(q)
            h = self.rigid_bias(q, qd)
        if self.friction.active:
            h = h + self.friction_torque(qd, q)
        return m, h

    def total_energy(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Kinetic plus potential energy (Pinocchio), J."""
        q = self._check(q)
        model, data = self._model, self.data

        def one(a: np.ndarray, b: np.ndarray) -> float:
            return pin.computeKineticEnergy(model, data, a, b) + pin.computePotentialEnergy(model, data, a)

        if q.ndim == 1:
            return np.asarray(one(q, np.asarray(qd, dtype=float)))
        return self._each(one, (q, qd), ())

    def potential_energy(self, q: np.ndarray) -> np.ndarray:
        """Gravitational potential energy (Pinocchio's, zero at the world origin), J."""
        q = self._check(q)
        model, data = self._model, self.data
        if q.ndim == 1:
            return np.asarray(pin.computePotentialEnergy(model, data, q))
        return self._each(lambda a: pin.computePotentialEnergy(model, data, a), (q,), ())

    # ---------------------------------------------------------------- kinematics
    def link_pose(self, q: np.ndarray, link: int) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (..., 3, 3) and origin (..., 3) of joint ``link``'s frame."""
        self.check_link(link)
        q = self._check(q)
        model, data = self._model, self.data

        if q.ndim == 1:
            pin.forwardKinematics(model, data, q)
            placement = data.oMi[link]
            return np.array(placement.rotation), np.array(placement.translation)
        flat = q.reshape(-1, q.shape[-1])
        rot = np.empty((flat.shape[0], 3, 3))
        origin = np.empty((flat.shape[0], 3))
        for i in range(flat.shape[0]):  # one forward-kinematics pass per pose, written in place
            pin.forwardKinematics(model, data, flat[i])
            placement = data.oMi[link]
            rot[i] = placement.rotation
            origin[i] = placement.translation
        return rot.reshape(q.shape[:-1] + (3, 3)), origin.reshape(q.shape[:-1] + (3,))

    def frame_jacobian(self, q: np.ndarray, link: int) -> np.ndarray:
        """Jacobian of joint ``link``'s frame, world-aligned (LOCAL_WORLD_ALIGNED), shape (..., 6, n)."""
        self.check_link(link)
        q = self._check(q)
        model, data = self._model, self.data

        def one(a: np.ndarray) -> np.ndarray:
            pin.computeJointJacobians(model, data, a)
            return pin.getJointJacobian(model, data, link, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

        n = self.n_joints
        return np.array(one(q)).reshape(6, n) if q.ndim == 1 else self._each(one, (q,), (6, n))

    def link_kinematics(self, q: np.ndarray, link: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`link_pose` and :meth:`frame_jacobian` of poses q (R, n) in one pass: rotations (R, 3, 3),
        origins (R, 3) and world-aligned frame Jacobians (R, 6, n)."""
        self.check_link(link)
        q = self._check(q).reshape(-1, self.n_joints)
        model, data = self._model, self.data
        rot = np.empty((q.shape[0], 3, 3))
        origin = np.empty((q.shape[0], 3))
        jac = np.empty((q.shape[0], 6, self.n_joints))
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for i in range(q.shape[0]):
            pin.computeJointJacobians(model, data, q[i])  # forward kinematics included
            placement = data.oMi[link]
            rot[i] = placement.rotation
            origin[i] = placement.translation
            jac[i] = pin.getJointJacobian(model, data, link, frame)
        return rot, origin, jac

    def joint_frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions and axes of the joints, each (..., n, 3)."""
        q = self._check(q)
        model, data, n, axes = self._model, self.data, self.n_joints, self._axes_local

        def one(a: np.ndarray) -> np.ndarray:
            pin.forwardKinematics(model, data, a)
            out = np.empty((n, 6))
            for k in range(1, n + 1):
                placement = data.oMi[k]
                out[k - 1, :3] = placement.translation
                out[k - 1, 3:] = placement.rotation @ axes[k - 1]
            return out

        flat = one(q) if q.ndim == 1 else self._each(one, (q,), (n, 6))
        return flat[..., :3], flat[..., 3:]

    @property
    def _mass_data(self) -> Any:
        if self._mass_model is self._model:
            return self.data
        data = getattr(self._local, "mass_data", None)
        if data is None:
            data = self._local.mass_data = self._mass_model.createData()
        return data

    def linear_momentum_jacobian(self, q: np.ndarray) -> np.ndarray:
        """m J_com, shape (..., 3, n), kg m."""
        q = self._check(q)
        model, data, mass = self._mass_model, self._mass_data, self.total_mass

        def one(a: np.ndarray) -> np.ndarray:
            return mass * pin.jacobianCenterOfMass(model, data, a)

        n = self.n_joints
        return np.reshape(one(q), (3, n)) if q.ndim == 1 else self._each(one, (q,), (3, n))

    def linear_momentum_bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """m dJ_com/dt q_dot (the centre of mass's acceleration at zero joint acceleration), N."""
        q = self._check(q)
        model, data, mass = self._mass_model, self._mass_data, self.total_mass
        zero = np.zeros(self.n_joints)

        def one(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            pin.centerOfMass(model, data, a, b, zero)
            return mass * np.array(data.acom[0])

        return one(q, np.asarray(qd, dtype=float)) if q.ndim == 1 else self._each(one, (q, qd), (3,))

    def base_wrench(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Wrench the arm exerts on its base without external forces, shape (..., 6): force (N) and moment
        about the world origin (N m), world frame (Newton-Euler: the force transmitted by joint 1)."""
        q = self._check(q)
        model, data = self._mass_model, self._mass_data

        def one(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
            pin.rnea(model, data, a, b, c)
            # rnea updates the parent-to-joint placements liMi, not oMi; joint 1's parent is the fixed base
            world = data.liMi[1].act(data.f[1])  # the base's force on the arm, at the world origin
            return -np.concatenate([world.linear, world.angular])

        if q.ndim == 1:
            return one(q, np.asarray(qd, dtype=float), np.asarray(qdd, dtype=float))
        return self._each(one, (q, qd, qdd), (6,))

    def joint_wrench(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, link: int) -> np.ndarray:
        """The wrench joint ``link`` transmits into links ``link``..n in free motion, (..., 6): force (N) and
        moment about link ``link``'s origin (N m), world-aligned (see :meth:`RobotModel.joint_wrench`).  From
        Pinocchio's RNEA on the model's mass distribution (the one :meth:`base_wrench` uses)."""
        self.check_link(link)
        q = self._check(q)
        model, data = self._mass_model, self._mass_data

        def one(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
            pin.rnea(model, data, a, b, c)
            rot = np.eye(3)
            for k in range(1, link + 1):  # rnea updates liMi (not oMi): compose the placements to joint `link`
                rot = rot @ np.asarray(data.liMi[k].rotation)
            force = data.f[link]  # in joint `link`'s frame, about its origin
            return np.concatenate([rot @ np.asarray(force.linear), rot @ np.asarray(force.angular)])

        if q.ndim == 1:
            return one(q, np.asarray(qd, dtype=float), np.asarray(qdd, dtype=float))
        return self._each(one, (q, qd, qdd), (6,))

    # ---------------------------------------------------------------- parameters
    @property
    def parameter_names(self) -> tuple[str, ...]:
        """``m_k, mcx_k, ...`` for every link k (Pinocchio's standard dynamic parameters)."""
        return tuple(f"{name}_{k}" for k in range(1, self.n_joints + 1) for name in PARAMETERS_PER_LINK)

    def parameters(self) -> np.ndarray:
        """The standard dynamic parameters, shape (10 n,)."""
        model = self._model
        return np.concatenate([np.asarray(model.inertias[k].toDynamicParameters()) for k in range(1, model.njoints)])

    def regressor(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Pinocchio's joint-torque regressor, shape (..., n, 10 n)."""
        q = self._check(q)
        model, data, n = self._model, self.data, self.n_joints

        def one(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
            return pin.computeJointTorqueRegressor(model, data, a, b, c)

        if q.ndim == 1:
            return np.array(one(q, np.asarray(qd, dtype=float), np.asarray(qdd, dtype=float))).reshape(n, 10 * n)
        return self._each(one, (q, qd, qdd), (n, 10 * n))

    def _with_pin_parameters(self, parameters: np.ndarray, source: str) -> "URDFModel":
        n = self.n_joints
        if parameters.shape != (10 * n,) or not np.all(np.isfinite(parameters)):
            raise ValueError(f"{self.robot}: expected {10 * n} finite parameters, got shape {parameters.shape}")
        model = pin.Model(self._model)
        for k in range(1, n + 1):
            model.inertias[k] = pin.Inertia.FromDynamicParameters(parameters[10 * (k - 1):10 * k])
        return URDFModel(self._urdf, self.robot, source, self.friction, pin_model=model)

    def with_parameters(self, parameters: np.ndarray, source: str) -> "URDFModel":
        """The same robot with standard dynamic parameters ``parameters`` (10 n).

        They need not be physical (calibration's base parameters are not), but the mass matrix stays
        the one they imply.  The mass distribution the base-wrench balance needs (total mass, centre of
        mass, base wrench) stays this model's: joint torques cannot tell it.
        """
        out = self._with_pin_parameters(np.asarray(parameters, dtype=float), source)
        out.total_mass = self.total_mass
        out._mass_model = self._mass_model
        return out

    def with_friction(self, friction: JointFriction) -> "URDFModel":
        """The same model knowing ``friction``."""
        out = URDFModel(self._urdf, self.robot, self.source, friction, pin_model=self._model)
        out.total_mass = self.total_mass
        out._mass_model = self._mass_model
        return out

    def with_unidentifiable_of(self, other: RobotModel) -> "URDFModel":
        """The mass distribution (total mass, centre of mass, base wrench) of ``other``, same robot."""
        if not isinstance(other, URDFModel) or other.robot != self.robot:
            raise TypeError(f"{self.robot}: unidentifiable parameters must come from a model of the same robot")
        out = URDFModel(self._urdf, self.robot, self.source, self.friction, pin_model=self._model)
        out.total_mass = other.total_mass
        out._mass_model = other._mass_model
        return out

    def perturbed(
        self, rng: np.random.Generator, mass_rel: float = 0.05, com_m: float = 0.005, inertia_rel: float = 0.1,
        source: str = "nominal ±model error",
    ) -> "URDFModel":
        """A copy with inertial-parameter errors drawn from ``rng`` (the n-DoF sets' model error).

        Each link's mass is scaled by 1 + mass_rel * s (s = +-1), its centre of mass moved by com_m along
        a random unit vector, and its central inertia scaled by 1 + inertia_rel * s' (s' = +-1): a model
        a real robot's data sheet might give.  Kinematics stay exact.
        """
        model = pin.Model(self._model)
        for k in range(1, model.njoints):
            inertia = model.inertias[k]
            mass = inertia.mass * (1.0 + mass_rel * rng.choice([-1.0, 1.0]))
            direction = rng.standard_normal(3)
            lever = np.asarray(inertia.lever) + com_m * direction / np.linalg.norm(direction)
            central = np.asarray(inertia.inertia) * (1.0 + inertia_rel * rng.choice([-1.0, 1.0]))
            model.inertias[k] = pin.Inertia(mass, lever, central)
        out = URDFModel(self._urdf, self.robot, source, self.friction, pin_model=model)
        return out

    def validate(self) -> None:
        """Raise ValueError unless every link's inertia is physical: positive mass, a positive-definite
        central inertia whose principal moments satisfy the triangle inequality, finite values."""
        model = self._model
        for k in range(1, model.njoints):
            inertia = model.inertias[k]
            name = self._link_names[k - 1]
            values = np.concatenate([[inertia.mass], np.asarray(inertia.lever), np.asarray(inertia.inertia).ravel()])
            if not np.all(np.isfinite(values)):
                raise ValueError(f"{self.robot}: link {k} ({name}) has non-finite inertial parameters")
            if inertia.mass <= 0:
                raise ValueError(f"{self.robot}: link {k} ({name}) mass must be positive, got {inertia.mass:g} kg")
            principal = np.linalg.eigvalsh(np.asarray(inertia.inertia))
            if principal[0] <= 0:
                raise ValueError(f"{self.robot}: link {k} ({name}) central inertia is not positive definite")
            a, b, c = principal
            if c > a + b + 1e-12 * c:
                raise ValueError(f"{self.robot}: link {k} ({name}) principal inertias {principal.round(6).tolist()} "
                                 "violate the triangle inequality")
        armature = np.asarray(model.armature)
        if not np.all(np.isfinite(armature)) or armature.min(initial=0.0) < 0:
            raise ValueError(f"{self.robot}: the reflected rotor inertia (armature) must be finite and non-negative")
        if abs(self.gravity - GRAVITY) > 1.0:
            raise ValueError(f"{self.robot}: gravity {self.gravity:g} m/s^2 is not Earth's")

    # ---------------------------------------------------------------- serialization
    def to_dict(self) -> dict[str, Any]:
        """Robot name, URDF hash, parameters per link, friction, source (the URDF itself is not copied)."""
        params = self.parameters().reshape(self.n_joints, 10)
        return {
            "robot": self.robot,
            "urdf_sha256": self.urdf_sha256,
            "source": self.source,
            "total_mass": self.total_mass,
            "gravity": self.gravity,
            "parameters": {name: row.tolist() for name, row in zip(self._link_names, params)},
            "parameter_order": list(PARAMETERS_PER_LINK),
            "friction": self.friction.to_dict(),
            **({"armature": list(self.armature)} if any(self.armature) else {}),
        }

    def apply_dict(self, data: dict[str, Any]) -> "URDFModel":
        """This robot with the parameters, friction and source of a :meth:`to_dict` document (strict)."""
        allowed = {"robot", "urdf_sha256", "source", "total_mass", "gravity", "parameters", "parameter_order", "friction",
                   "armature"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"unknown model key {unknown[0]!r}")
        if data.get("robot") != self.robot:
            raise ValueError(f"model file is for robot {data.get('robot')!r}, not {self.robot!r}")
        if "urdf_sha256" in data and data["urdf_sha256"] != self.urdf_sha256:
            raise ValueError(f"model file was made for another URDF of {self.robot} (urdf_sha256 differs)")
        if data.get("parameter_order", list(PARAMETERS_PER_LINK)) != list(PARAMETERS_PER_LINK):
            raise ValueError("model 'parameter_order' is not Pinocchio's (m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz)")
        table = data.get("parameters")
        if not isinstance(table, dict) or set(table) != set(self._link_names):
            raise ValueError(f"model 'parameters' must name every link: {', '.join(self._link_names)}")
        rows = []
        for name in self._link_names:
            row = table[name]
            if not (isinstance(row, list) and len(row) == 10 and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in row)):
                raise ValueError(f"model parameters of link {name!r} must be 10 finite numbers")
            rows.append(row)
        out = self._with_pin_parameters(np.asarray(rows, dtype=float).ravel(), str(data.get("source", "file")))
        out._mass_model = self._mass_model
        out = out.with_friction(JointFriction.from_dict(data.get("friction"), self.n_joints))
        if "armature" in data:
            armature = data["armature"]
            if not (isinstance(armature, list) and len(armature) == self.n_joints and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in armature)):
                raise ValueError(f"model 'armature' must be a list of {self.n_joints} numbers (kg m^2)")
            out = out.with_armature(armature)
        total = data.get("total_mass", self.total_mass)
        if not (isinstance(total, (int, float)) and not isinstance(total, bool) and np.isfinite(total) and total > 0):
            raise ValueError(f"model 'total_mass' must be a positive number, got {total!r}")
        out.total_mass = float(total)
        gravity = data.get("gravity", self.gravity)
        if not (isinstance(gravity, (int, float)) and abs(float(gravity) - GRAVITY) <= 1.0):
            raise ValueError(f"model 'gravity' {gravity!r} is not a magnitude of Earth's gravity")
        return out
