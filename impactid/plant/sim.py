"""The PyBullet plant: the only module that talks to the simulator.

Each run opens its own ``DIRECT`` client and passes ``physicsClientId`` on every call, so runs are
bitwise repeatable and safe in worker processes.  The traps of DESIGN.md are handled here: numpy
arrays never reach pybullet (lists only), inertias come from the URDF, link and joint damping are
zero, velocity motors are disabled before torque control, torques and external forces are set every
step, and the motor torque is logged from the command (pybullet reads 0 in torque mode).

Bullet integrates semi-implicitly (q_dot[k+1] = q_dot[k] + dt q_ddot[k], q[k+1] = q[k] + dt q_dot[k+1]),
so the ideal acceleration of sample k is (q_dot[k+1] - q_dot[k]) / dt: exactly the one the step used.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from types import ModuleType
from typing import Iterator

import numpy as np

from impactid.log import Log
from impactid.model.planar3 import Planar3Model
from impactid.plant.base_sensor import base_wrench
from impactid.plant.scenario import Scenario
from impactid.robot import GRAVITY, RobotParams, urdf_text


@contextlib.contextmanager
def _quiet_c_streams() -> Iterator[None]:
    """Silence C-level writes to stdout and stderr (pybullet prints its build time on import)."""
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        for fd, target in zip(saved, (1, 2)):
            os.dup2(fd, target)
            os.close(fd)


def _pybullet() -> ModuleType:
    with _quiet_c_streams():
        import pybullet

    return pybullet


class BulletArm:
    """The arm loaded in a fresh PyBullet ``DIRECT`` client (use as a context manager).

    Parameters
    ----------
    params : RobotParams
        True physical parameters (the URDF is generated from them).
    dt : float
        Time step in s.
    """

    def __init__(self, params: RobotParams, dt: float = 1e-3) -> None:
        self.params = params
        self.dt = dt
        self.p = _pybullet()
        self.cid = -1
        self.body = -1

    def __enter__(self) -> "BulletArm":
        p = self.p
        self.cid = p.connect(p.DIRECT)
        cid = self.cid
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "arm.urdf")
            with open(path, "w") as fh:
                fh.write(urdf_text(self.params))
            self.body = p.loadURDF(
                path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid
            )
        p.setGravity(0, 0, -GRAVITY, physicsClientId=cid)
        p.setTimeStep(self.dt, physicsClientId=cid)
        for link in range(-1, p.getNumJoints(self.body, physicsClientId=cid)):
            p.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=cid
            )
        p.setJointMotorControlArray(
            self.body, [0, 1, 2], p.VELOCITY_CONTROL, forces=[0.0, 0.0, 0.0], physicsClientId=cid
        )
        return self

    def __exit__(self, *exc: object) -> None:
        if self.cid >= 0:
            self.p.disconnect(physicsClientId=self.cid)
            self.cid = -1

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the joint state (rad, rad/s)."""
        for j in range(3):
            self.p.resetJointState(self.body, j, float(q[j]), float(qd[j]), physicsClientId=self.cid)

    def state(self) -> tuple[list[float], list[float]]:
        """Joint positions and velocities as lists of floats."""
        states = self.p.getJointStates(self.body, [0, 1, 2], physicsClientId=self.cid)
        return [s[0] for s in states], [s[1] for s in states]

    def step(self, torque: list[float]) -> None:
        """Apply joint torques (N m) for one step, then step."""
        p = self.p
        p.setJointMotorControlArray(self.body, [0, 1, 2], p.TORQUE_CONTROL, forces=torque, physicsClientId=self.cid)
        p.stepSimulation(physicsClientId=self.cid)

    def apply_force(self, link: int, force: np.ndarray, point: np.ndarray, com: np.ndarray) -> None:
        """Apply a world-frame force (N) at world ``point`` (m) on ``link`` (1-based) for the next step.

        Bullet forms the moment about the link's *cached* centre of mass, which after a step still
        holds the previous pose (seen here: the lever arm is one step of motion off).  ``com`` is the
        centre of mass at the current pose; the point passed to Bullet is shifted by the difference so
        that the applied moment is exactly (point - com) x force.
        """
        p = self.p
        cached = p.getLinkState(self.body, link - 1, physicsClientId=self.cid)[0]
        shifted = [float(point[i] - com[i] + cached[i]) for i in range(3)]
        p.applyExternalForce(
            self.body, link - 1, [float(x) for x in force], shifted, p.WORLD_FRAME, physicsClientId=self.cid
        )

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """PyBullet's mass matrix at ``q``, shape (3, 3)."""
        return np.array(self.p.calculateMassMatrix(self.body, [float(x) for x in q], physicsClientId=self.cid))

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """PyBullet's inverse dynamics (with gravity), shape (3,), in N m."""
        return np.array(
            self.p.calculateInverseDynamics(
                self.body, [float(x) for x in q], [float(x) for x in qd], [float(x) for x in qdd],
                physicsClientId=self.cid,
            )
        )


def simulate(scenario: Scenario, rng: np.random.Generator) -> Log:
    """Run ``scenario`` in PyBullet and return its log (measurements and truth).

    The controller is computed torque with PD feedback built on the nominal model (Table 2):
    tau_m = M(q) (qdd_ref + kp e + kd e_dot) + C(q, qd) qd + g(q).  The plant receives tau_m minus its
    friction; the log records tau_m as the motors' command (measured through the sensor model).

    Parameters
    ----------
    scenario : Scenario
        What to run.
    rng : numpy.random.Generator
        Source of the sensor noise (the only randomness of a run).

    Returns
    -------
    Log
        N = ``scenario.n_samples`` samples at ``scenario.dt``, truth included.
    """
    n_samples = scenario.n_samples
    dt = scenario.dt
    t = np.arange(n_samples) * dt
    q_ref, qd_ref, qdd_ref = scenario.trajectory.evaluate(t)
    exact = Planar3Model.from_params(scenario.robot, source="exact")
    controller_model = Planar3Model.from_params(RobotParams(), source="nominal")

    force = np.zeros((n_samples, 3))
    contact_link = np.zeros(n_samples, dtype=np.int64)
    contact_d = np.zeros(n_samples)
    for imp in scenario.impacts:
        f = imp.force(t)
        on = np.any(f != 0.0, axis=1)
        force[on] = f[on]
        contact_link[on] = imp.link
        contact_d[on] = imp.d

    q_true = np.empty((n_samples + 1, 3))
    qd_true = np.empty((n_samples + 1, 3))
    tau_m = np.empty((n_samples, 3))
    point = np.zeros((n_samples, 3))
    with BulletArm(scenario.robot, dt) as arm:
        arm.reset(q_ref[0], qd_ref[0])
        for k in range(n_samples):
            q_list, qd_list = arm.state()
            q_k, qd_k = np.array(q_list), np.array(qd_list)
            q_true[k], qd_true[k] = q_k, qd_k
            v = qdd_ref[k] + scenario.kp * (q_ref[k] - q_k) + scenario.kd * (qd_ref[k] - qd_k)
            tau = controller_model.mass_matrix(q_k) @ v + controller_model.bias_torque(q_k, qd_k)
            tau_m[k] = tau
            applied = tau - scenario.friction.torque(qd_k) if scenario.friction.active else tau
            link = int(contact_link[k])
            if link:
                point[k] = exact.contact_point(q_k, link, contact_d[k])
                com = exact.contact_point(q_k, link, scenario.robot.com[link - 1])
                arm.apply_force(link, force[k], point[k], com)
            arm.step(applied.tolist())
        q_list, qd_list = arm.state()
        q_true[n_samples], qd_true[n_samples] = q_list, qd_list

    q = q_true[:-1]
    qd = qd_true[:-1]
    qdd = np.diff(qd_true, axis=0) / dt
    tau_ext = np.zeros((n_samples, 3))
    for link in (1, 2, 3):
        rows = contact_link == link
        if rows.any():
            jac = exact.contact_jacobian(q[rows], link, contact_d[rows])
            tau_ext[rows] = np.einsum("nij,ni->nj", jac, force[rows])
    wrench = base_wrench(scenario.robot, q, qd, qdd, force, point)
    meas = scenario.sensors.measure(rng, q, qd, qdd, tau_m, wrench)
    return Log(
        t=t,
        q=meas["q"],
        qd=meas["qd"],
        qdd=meas["qdd"],
        tau_m=meas["tau_m"],
        base_wrench=meas["base_wrench"],
        tau_ext=tau_ext,
        force=force,
        contact_link=contact_link,
        contact_d=contact_d,
        meta={"dt": dt, "scenario": scenario.to_dict()},
    )
