"""The PyBullet plant: the only module that talks to the simulator.

Each run passes ``physicsClientId`` on every call, so runs are bitwise repeatable and safe in worker
processes.  The traps of DESIGN.md are handled here: numpy arrays never reach pybullet (lists only),
inertias come from the URDF (``URDF_USE_INERTIA_FROM_FILE``), link and joint damping are zero, the
URDF's velocity and position limits are neutralized (PyBullet clamps joint velocities at the URDF's
``velocity`` limit: seen here as several N m of unexplained torque on the Panda), velocity motors are
disabled before torque control, torques and external forces are set every step, and the motor torque
is logged from the command (pybullet reads 0 in torque mode).

``applyExternalForce`` in ``WORLD_FRAME`` takes its moment about the link's *cached* centre of mass,
which after ``stepSimulation`` still holds the previous pose (0.013 N m of error on the Panda, 0.023 on
the planar arm).  Calling ``getLinkState(..., computeForwardKinematics=True)`` just before refreshes
that cache: the oracle residual then equals J^T F to 1e-9 N m (tests).

Bullet integrates semi-implicitly (q_dot[k+1] = q_dot[k] + dt q_ddot[k], q[k+1] = q[k] + dt q_dot[k+1]),
so the ideal acceleration of sample k is (q_dot[k+1] - q_dot[k]) / dt: exactly the one the step used.

One PyBullet client per process and robot is kept open and reset between runs (loading a URDF costs
more than a short run); a reset run is bitwise identical to one on a fresh client (tests).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from types import ModuleType
from typing import Any

import numpy as np

from impactid.io.log import Log
from impactid.model.base import GRAVITY
from impactid.plant.base_sensor import base_wrench as planar_base_wrench
from impactid.plant.human import ContactState, HumanContact
from impactid.plant.scenario import Scenario
from impactid.robots.planar_arm import RobotParams, urdf_text
from impactid.util.quiet import native_output_silenced


def _pybullet() -> ModuleType:
    with native_output_silenced():  # pybullet prints its build time on import
        import pybullet

    return pybullet


class BulletRobot:
    """A robot loaded from URDF text in a PyBullet ``DIRECT`` client (use as a context manager).

    Parameters
    ----------
    urdf : str
        URDF text for the plant (no shapes needed: inertias come from the file).
    dt : float
        Time step in s.
    """

    def __init__(self, urdf: str, dt: float = 1e-3) -> None:
        self.urdf = urdf
        self.dt = dt
        self.p = _pybullet()
        self.cid = -1
        self.body = -1
        self.joints: list[int] = []

    def __enter__(self) -> "BulletRobot":
        p = self.p
        self.cid = p.connect(p.DIRECT)
        cid = self.cid
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "robot.urdf")
            with open(path, "w") as fh:
                fh.write(self.urdf)
            with native_output_silenced():  # Bullet prints its warnings (b3Warning) itself
                self.body = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        p.setGravity(0, 0, -GRAVITY, physicsClientId=cid)
        p.setTimeStep(self.dt, physicsClientId=cid)
        n_all = p.getNumJoints(self.body, physicsClientId=cid)
        self.joints = [j for j in range(n_all) if p.getJointInfo(self.body, j, physicsClientId=cid)[2] != p.JOINT_FIXED]
        for link in range(-1, n_all):
            p.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             physicsClientId=cid)
        p.setJointMotorControlArray(self.body, self.joints, p.VELOCITY_CONTROL, forces=[0.0] * len(self.joints),
                                    physicsClientId=cid)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.cid >= 0:
            self.p.disconnect(physicsClientId=self.cid)
            self.cid = -1

    @property
    def n_joints(self) -> int:
        """Number of movable joints."""
        return len(self.joints)

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the joint state (rad, rad/s)."""
        for j, index in enumerate(self.joints):
            self.p.resetJointState(self.body, index, float(q[j]), float(qd[j]), physicsClientId=self.cid)

    def state(self) -> tuple[list[float], list[float]]:
        """Joint positions and velocities as lists of floats."""
        states = self.p.getJointStates(self.body, self.joints, physicsClientId=self.cid)
        return [s[0] for s in states], [s[1] for s in states]

    def step(self, torque: list[float]) -> None:
        """Apply joint torques (N m) for one step, then step."""
        p = self.p
        p.setJointMotorControlArray(self.body, self.joints, p.TORQUE_CONTROL, forces=torque, physicsClientId=self.cid)
        p.stepSimulation(physicsClientId=self.cid)

    def apply_force(self, link: int, force: np.ndarray, point: np.ndarray) -> None:
        """Apply a world-frame force (N) at world ``point`` (m) on ``link`` (1-based) for the next step.

        The link state is first read with forward kinematics, which refreshes the centre of mass that
        Bullet forms the moment about (see the module docstring).
        """
        p = self.p
        index = self.joints[link - 1]
        p.getLinkState(self.body, index, computeForwardKinematics=True, physicsClientId=self.cid)
        p.applyExternalForce(self.body, index, [float(x) for x in force], [float(x) for x in point], p.WORLD_FRAME,
                             physicsClientId=self.cid)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """PyBullet's mass matrix at ``q``, shape (n, n)."""
        return np.array(self.p.calculateMassMatrix(self.body, [float(x) for x in q], physicsClientId=self.cid))

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """PyBullet's inverse dynamics (with gravity), shape (n,), in N m."""
        return np.array(
            self.p.calculateInverseDynamics(
                self.body, [float(x) for x in q], [float(x) for x in qd], [float(x) for x in qdd],
                physicsClientId=self.cid,
            )
        )

    def jacobian(self, q: np.ndarray, link: int, local_point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """PyBullet's linear and angular Jacobians (3, n) of a point given in link ``link``'s URDF frame.

        PyBullet trap (measured): ``calculateJacobian`` takes the point relative to the link frame's origin
        but in the orientation of the link's inertial (centre-of-mass) frame, whatever its documentation
        says; with an inertial frame rotated against the link frame (Panda) any other reading is off by
        centimetres.  The point is converted here.
        """
        p = self.p
        index = self.joints[link - 1]
        self.reset(q, np.zeros(len(q)))
        state = p.getLinkState(self.body, index, computeForwardKinematics=True, physicsClientId=self.cid)
        inertial_rot = np.array(p.getMatrixFromQuaternion(state[3])).reshape(3, 3)  # in the link frame
        offset = inertial_rot.T @ np.asarray(local_point, dtype=float)
        zeros = [0.0] * len(q)
        lin, ang = p.calculateJacobian(self.body, index, [float(x) for x in offset], [float(x) for x in q], zeros, zeros,
                                       physicsClientId=self.cid)
        return np.array(lin), np.array(ang)


def BulletArm(params: RobotParams, dt: float = 1e-3) -> BulletRobot:  # noqa: N802 - kept name of the planar plant
    """The paper's planar arm with physical parameters ``params`` as a :class:`BulletRobot`."""
    return BulletRobot(urdf_text(params), dt)


class _ClientCache:
    """One open PyBullet client per robot URDF in this process (see the module docstring)."""

    def __init__(self) -> None:
        self._open: dict[tuple[str, float], BulletRobot] = {}

    def get(self, urdf: str, dt: float) -> BulletRobot:
        key = (urdf, dt)
        robot = self._open.get(key)
        if robot is None:
            if len(self._open) >= 4:  # a process seldom needs more; close the oldest
                oldest = next(iter(self._open))
                self._open.pop(oldest).__exit__(None, None, None)
            robot = self._open[key] = BulletRobot(urdf, dt).__enter__()
        return robot


_CLIENTS = _ClientCache()


def _without(urdf: str, links: tuple[str, ...]) -> str:
    """URDF text with the inertia of ``links`` removed (mass 0, zero inertia: a link without an ``<inertial>``
    would get PyBullet's default of 1 kg)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf)
    found = set()
    for link in root.findall("link"):
        if link.get("name") in links:
            found.add(link.get("name"))
            for inertial in link.findall("inertial"):
                mass = inertial.find("mass")
                if mass is not None:
                    mass.set("value", "0")
                inertia = inertial.find("inertia")
                if inertia is not None:
                    for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                        inertia.set(key, "0")
    missing = sorted(set(links) - found)
    if missing:
        raise ValueError(f"the plant leaves out links the URDF does not have: {', '.join(missing)}")
    return ET.tostring(root, encoding="unicode")


def _plant_parts(scenario: Scenario) -> tuple[str, Any, Any]:
    """(plant URDF, exact model of the plant, the controller's model: the plant's own)."""
    spec = scenario.robot
    if spec.planar:
        from impactid.model.planar3 import Planar3Model

        return (urdf_text(scenario.plant_params), Planar3Model.from_params(scenario.plant_params, source="exact"),
                Planar3Model.from_params(RobotParams(), source="nominal"))
    from impactid.model import nominal_model

    if scenario.plant_without:
        from impactid.model.urdf import URDFModel
        from impactid.robots.registry import plant_urdf

        text = _without(spec.urdf(), scenario.plant_without)
        exact = URDFModel(text, spec.name, source="plant")
        return plant_urdf(text), exact, exact
    exact = nominal_model(spec, "exact")
    return spec.plant_urdf(), exact, exact


def simulate(scenario: Scenario, rng: np.random.Generator, *, fresh_client: bool = False) -> Log:
    """Run ``scenario`` in PyBullet and return its log (measurements and truth).

    The controller is the robot's own: computed torque with PD feedback on the plant's model, its
    reflected rotor inertia and its friction, tau_m = (M(q) + A) v + C(q, qd) qd + g(q) + tau_f(qd), with
    v = qdd_ref + kp e + kd e_dot.  The link receives tau_m minus the friction and minus the rotors' A q_ddot;
    the log records tau_m as the motors' command, measured through the sensor model (a joint-torque sensor
    reads between gear and link), at the ticks its clock keeps.

    Parameters
    ----------
    scenario : Scenario
        What to run.
    rng : numpy.random.Generator
        Source of the sensor noise (the only randomness of a run).
    fresh_client : bool
        Open a new PyBullet client instead of reusing this process's one.

    Returns
    -------
    Log
        N = ``scenario.n_samples`` samples at ``scenario.dt``, truth included.
    """
    n_samples = scenario.n_samples
    dt = scenario.dt
    spec = scenario.robot
    n = spec.n_joints
    t = np.arange(n_samples) * dt
    q_ref, qd_ref, qdd_ref = scenario.trajectory.evaluate(t)
    if q_ref.shape[1] != n:
        raise ValueError(f"the trajectory has {q_ref.shape[1]} joints, {spec.name} has {n}")
    plant_urdf, exact, controller = _plant_parts(scenario)

    forces = np.zeros((len(scenario.impacts), n_samples, 3))
    for i, imp in enumerate(scenario.impacts):
        forces[i] = imp.force(t)
    # a body region's force emerges in the loop (impactid.plant.human); a force profile is given
    springs = {i: ContactState(imp, dt) for i, imp in enumerate(scenario.impacts) if isinstance(imp, HumanContact)}

    q_true = np.empty((n_samples + 1, n))
    qd_true = np.empty((n_samples + 1, n))
    tau_m = np.empty((n_samples, n))
    rotor = np.zeros((n_samples, n))
    points = np.zeros((len(scenario.impacts), n_samples, 3))
    kp, kd = scenario.kp, scenario.kd
    friction = scenario.friction if scenario.friction.active else None
    link_friction = scenario.link_friction if scenario.link_friction.active else None
    armature = np.asarray(scenario.armature, dtype=float) if any(scenario.armature) else None
    if armature is not None and armature.shape != (n,):
        raise ValueError(f"armature for {armature.size} joints, {spec.name} has {n}")
    locals_ = [imp.local_point for imp in scenario.impacts]
    with contextlib.ExitStack() as stack:
        robot = stack.enter_context(BulletRobot(plant_urdf, dt)) if fresh_client else _CLIENTS.get(plant_urdf, dt)
        if robot.n_joints != n:
            raise ValueError(f"the plant has {robot.n_joints} movable joints, {spec.name} has {n}")
        robot.reset(q_ref[0], qd_ref[0])
        for k in range(n_samples):
            q_list, qd_list = robot.state()
            q_k, qd_k = np.array(q_list), np.array(qd_list)
            q_true[k], qd_true[k] = q_k, qd_k
            v = qdd_ref[k] + kp * (q_ref[k] - q_k) + kd * (qd_ref[k] - qd_k)
            m, h = controller.mass_and_bias(q_k, qd_k)
            tau = (m @ v if armature is None else m @ v + armature * v) + h
            # the robot's own controller compensates its friction (as a real one does): the motor torque, and
            # so the measured current, carries it
            lost = np.zeros(n)
            if friction is not None:
                lost = lost + friction.torque(qd_k, tau)
            if link_friction is not None:
                lost = lost + link_friction.torque(qd_k)
            tau = tau + lost
            tau_m[k] = tau
            applied = tau - lost
            external = np.zeros(n) if armature is not None else None
            for i, spring in springs.items():
                if not spring.done and t[k] >= spring.contact.t_start - 1e-12:
                    forces[i, k] = spring.force(t[k], exact.world_point(q_k, spring.contact.link, locals_[i]))
            for i, imp in enumerate(scenario.impacts):
                if forces[i, k].any():
                    points[i, k] = exact.world_point(q_k, imp.link, locals_[i])
                    robot.apply_force(imp.link, forces[i, k], points[i, k])
                    if external is not None:
                        external += exact.point_jacobian(q_k, imp.link, points[i, k]).T @ forces[i, k]
            if armature is not None:
                # the rotors take A q_ddot of the drive torque: (M + A) q_ddot = applied - h + J^T F, with the
                # plant's own M and h (the controller's model is the plant's)
                qdd_k = np.linalg.solve(m + np.diag(armature), applied - h + external)
                rotor[k] = armature * qdd_k
                applied = applied - rotor[k]
            robot.step(applied.tolist())
        q_list, qd_list = robot.state()
        q_true[n_samples], qd_true[n_samples] = q_list, qd_list

    force = np.zeros((n_samples, 3))
    contact_link = np.zeros(n_samples, dtype=np.int64)
    primary = np.full(n_samples, -1)
    if scenario.impacts:
        magnitude = np.linalg.norm(forces, axis=2)
        strongest = np.argmax(magnitude, axis=0)
        on = magnitude.max(axis=0) > 0
        primary[on] = strongest[on]
        for i, imp in enumerate(scenario.impacts):
            rows = primary == i
            force[rows] = forces[i, rows]
            contact_link[rows] = imp.link
    q = q_true[:-1]
    qd = qd_true[:-1]
    qdd = np.diff(qd_true, axis=0) / dt
    tau_ext = np.zeros((n_samples, n))
    for i, imp in enumerate(scenario.impacts):
        rows = np.any(forces[i] != 0.0, axis=1)
        if rows.any():
            jac = exact.point_jacobian(q[rows], imp.link, points[i, rows])
            tau_ext[rows] += np.einsum("nij,ni->nj", jac, forces[i, rows])
    contact_point = np.zeros((n_samples, 3))
    for i in range(len(scenario.impacts)):
        rows = primary == i
        contact_point[rows] = points[i, rows]
    # a joint-torque sensor sits between gear and link: after the rotor's inertia and the gear's friction
    tau_joint = tau_m - rotor - (friction.torque(qd, tau_m) if friction is not None else 0.0)
    if spec.planar:
        wrench = planar_base_wrench(scenario.plant_params, q, qd, qdd, force, contact_point)
        for i in range(len(scenario.impacts)):  # simultaneous contacts: the others' share (the sensor is linear)
            rows = (primary != i) & np.any(forces[i] != 0.0, axis=1)
            if rows.any():
                f, p = forces[i, rows], points[i, rows]
                wrench[rows, 0] += f[:, 0]
                wrench[rows, 1] += f[:, 2]
                wrench[rows, 2] -= p[:, 0] * f[:, 2] - p[:, 2] * f[:, 0]
    else:
        wrench = exact.base_wrench(q, qd, qdd)
        for i in range(len(scenario.impacts)):
            wrench[:, :3] += forces[i]
            wrench[:, 3:] += np.cross(points[i], forces[i])
    ft_true = _chain_wrench(scenario, exact, q, qd, qdd, forces, points)
    meas = scenario.sensors.measure(rng, q, qd, qdd, tau_m, wrench, tau_joint=tau_joint, dt=dt, ft_wrench=ft_true)
    meta: dict[str, Any] = {"dt": dt, "robot": spec.name, "scenario": scenario.to_dict()}
    if not spec.planar:
        from impactid.model import nominal_model

        meta["urdf_sha256"] = nominal_model(spec).urdf_sha256  # the robot's description (the plant may differ)
    truth: dict[str, Any] = {"tau_ext": tau_ext, "force": force, "contact_link": contact_link}
    if spec.planar:
        d = np.zeros(n_samples)
        for i, imp in enumerate(scenario.impacts):
            d[primary == i] = imp.d
        truth["contact_d"] = d
    else:
        truth["contact_point"] = contact_point
    clock = scenario.sensors.clock
    if clock is not None:
        # the log keeps the ticks its clock samples, stamped by the logging computer (see Clock)
        ticks, t = clock.sample(rng, n_samples, dt)
        meas = {k: None if v is None else v[ticks] for k, v in meas.items()}
        truth = {k: v[ticks] for k, v in truth.items()}
        meta["clock"] = clock.to_dict()
    return Log(t=t, q=meas["q"], qd=meas["qd"], qdd=meas["qdd"], tau_m=meas["tau_m"], base_wrench=meas["base_wrench"],
               tau_j=meas["tau_j"], ft_wrench=meas["ft_wrench"],
               ft_link=None if meas["ft_wrench"] is None else scenario.sensors.ft_link, meta=meta, **truth)


def _chain_wrench(scenario: Scenario, exact: Any, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, forces: np.ndarray,
                  points: np.ndarray) -> np.ndarray | None:
    """The true reading of the in-chain force/torque sensor (None without one): the wrench joint ``ft_link``
    transmits into the links beyond it (Newton-Euler on the plant's own mass distribution, at the
    integrator's accelerations) less the contacts on those links, in the sensor's (link's) frame, (N, 6)."""
    link = scenario.sensors.ft_link
    if link is None:
        return None
    if link > scenario.robot.n_joints:
        raise ValueError(f"a force/torque sensor at link {link}, but {scenario.robot.name} has {scenario.robot.n_joints}")
    wrench = exact.joint_wrench(q, qd, qdd, link)
    rot, origin = exact.link_pose(q, link)
    for i, imp in enumerate(scenario.impacts):
        rows = np.any(forces[i] != 0.0, axis=1)
        if imp.link >= link and rows.any():
            wrench[rows, :3] -= forces[i, rows]
            wrench[rows, 3:] -= np.cross(points[i, rows] - origin[rows], forces[i, rows])
    return np.concatenate([np.einsum("nji,nj->ni", rot, wrench[:, :3]), np.einsum("nji,nj->ni", rot, wrench[:, 3:])],
                          axis=1)
