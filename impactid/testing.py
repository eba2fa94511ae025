"""``check_estimator``: the conformance suite every estimator, built-in or plugin, must pass.

Modelled on scikit-learn's ``check_estimator``: each check is a function of an estimator instance
that raises ``AssertionError`` with a message; :func:`check_estimator` runs them all and raises one
``AssertionError`` naming every check that failed.  :data:`CHECKS` lists them, so a test suite can
give each its own pytest id::

    @pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.__name__)
    def test_conformance(check):
        check(MyEstimator())

The checks run on logs of a small numpy plant of the estimator's own model class
(:func:`synthetic_log`), which advances by semi-implicit Euler like the PyBullet plant: fast, and
independent of the simulator.  What the suite assumes of the plant's integrator: q_dot[k+1] = q_dot[k] +
dt q_ddot[k], q[k+1] = q[k] + dt q_dot[k+1], with the motor torque held over each period; an observer
discretized some other way (forward Euler on the momentum, say) sees the integrator's own error and can
fail :func:`check_free_motion_near_zero` (its message says so).  Each check runs on the paper's planar
arm and, with ``robot="iiwa"``, on a 7-DoF URDF robot.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import inspect
from typing import Callable

import numpy as np

from impactid.estimators.base import OUTPUTS, SIGNALS, Estimator, output_width
from impactid.io.log import Log, Sample
from impactid.model.base import RobotModel
from impactid.plant.base_sensor import base_wrench as planar_base_wrench
from impactid.plant.trajectory import Move, TrapezoidalTrajectory
from impactid.robots.planar_arm import RobotParams

DT = 1e-3
ROBOTS = ("planar3", "iiwa")
"""Robots the conformance suite runs on."""
FREE_MOTION_TOLERANCE_NM = 0.05
"""Largest joint-torque residual allowed on collision-free motion with the exact model, N m (after 0.3 s)."""
FREE_MOTION_TOLERANCE_W = 0.25
"""The same for a scalar power residual, in W: semi-implicit Euler does not conserve energy exactly, and an
energy observer sees that drift (0.08 W on the check's motion)."""
CONSTANT_TORQUE = np.array([4.0, -3.0, 2.0])
"""External torque of the constant-torque check on the planar arm, N m (n-DoF: see :func:`constant_torque`)."""


def constant_torque(n: int) -> np.ndarray:
    """The constant external torque of the check for ``n`` joints, N m."""
    if n == 3:
        return CONSTANT_TORQUE.copy()
    return np.array([4.0, -3.0, 2.0, -2.0, 1.0, -1.0, 0.5, -0.5][:n] + [0.5] * max(0, n - 8))


@functools.lru_cache(maxsize=4)
def robot_model(robot: str = "planar3") -> RobotModel:
    """The exact model of ``robot`` (the checks' plant and the estimators' model at once)."""
    from impactid.model import nominal_model

    return nominal_model(robot, "exact")


def _trajectory(model: RobotModel) -> TrapezoidalTrajectory:
    if model.planar:
        return TrapezoidalTrajectory(
            start=(0.1, 1.2, -0.6),
            moves=(Move(goal=(0.7, 0.6, 0.4), duration=1.2, dwell=0.2), Move(goal=(0.2, 1.4, -0.3), duration=1.0)),
            delay=0.2,
        )
    from impactid.robots import get_robot

    home = get_robot(model.robot).home_pose()
    offset = np.resize([0.4, -0.3, 0.35, 0.3, -0.4, 0.3, 0.3], home.size)
    return TrapezoidalTrajectory(
        start=tuple(home), moves=(Move(goal=tuple(home + offset), duration=1.2, dwell=0.2),
                                  Move(goal=tuple(home - 0.5 * offset), duration=1.0)), delay=0.2)


def synthetic_log(
    params: RobotParams | None = None,
    tau_ext: np.ndarray | None = None,
    t_contact: float = 0.5,
    duration: float = 3.0,
    dt: float = DT,
    model: RobotModel | None = None,
) -> Log:
    """A log of a model under computed-torque control, integrated semi-implicitly (no simulator).

    Parameters
    ----------
    params : RobotParams or None
        Planar arm: physical parameters of plant and controller (default: Table 2).
    tau_ext : numpy.ndarray of shape (n,) or None
        Constant external joint torque (a pure couple: no external force) applied from
        ``t_contact`` on, N m.
    t_contact, duration, dt : float
        Contact start, run length and sample period, s.
    model : RobotModel or None
        Any model (default: the planar arm of ``params``); it is both plant and controller.

    Returns
    -------
    Log
        Ideal measurements (q, q_dot, q_ddot, tau_m, base force; the link-side joint torques, equal to
        tau_m; a force/torque sensor at the last link, which reads the chain's free-motion wrench: the
        external torque acts at the joints, before it) and the truth.
    """
    if model is None:
        from impactid.model.planar3 import Planar3Model

        params = params or RobotParams()
        model = Planar3Model.from_params(params)
    n = model.n_joints
    traj = _trajectory(model)
    n_samples = int(round(duration / dt))
    t = np.arange(n_samples) * dt
    q_ref, qd_ref, qdd_ref = traj.evaluate(t)
    ext = np.zeros((n_samples, n))
    if tau_ext is not None:
        ext[t >= t_contact] = np.asarray(tau_ext, dtype=float)
    q = np.empty((n_samples, n))
    qd = np.empty((n_samples, n))
    qdd = np.empty((n_samples, n))
    tau = np.empty((n_samples, n))
    qk, qdk = q_ref[0].copy(), qd_ref[0].copy()
    for k in range(n_samples):
        m, h = model.mass_and_bias(qk, qdk)
        tau[k] = m @ (qdd_ref[k] + 400.0 * (q_ref[k] - qk) + 40.0 * (qd_ref[k] - qdk)) + h
        q[k], qd[k] = qk, qdk
        qdd[k] = np.linalg.solve(m, tau[k] + ext[k] - h)
        qdk = qdk + dt * qdd[k]
        qk = qk + dt * qdk
    on = np.any(ext != 0, axis=1)
    no_force = np.zeros((n_samples, 3))
    if model.planar:
        wrench = planar_base_wrench(params or RobotParams(), q, qd, qdd, no_force, no_force)
    else:
        wrench = model.base_wrench(q, qd, qdd)  # type: ignore[attr-defined]
    truth = {"contact_d": np.zeros(n_samples)} if model.planar else {"contact_point": np.zeros((n_samples, 3))}
    chain = model.joint_wrench(q, qd, qdd, n)
    rot, _ = model.link_pose(q, n)
    reading = np.concatenate([np.einsum("nji,nj->ni", rot, chain[:, :3]), np.einsum("nji,nj->ni", rot, chain[:, 3:])], 1)
    return Log(
        t=t, q=q, qd=qd, qdd=qdd, tau_m=tau, base_wrench=wrench, tau_ext=ext, force=no_force,
        contact_link=np.where(on, n, 0), meta={"dt": dt, "synthetic": True, "robot": model.robot},
        tau_j=tau.copy(), ft_wrench=reading, ft_link=n, **truth,
    )


@functools.lru_cache(maxsize=4)
def _log(kind: str, robot: str = "planar3") -> Log:
    """The checks' logs: ``"free"`` motion or a ``"constant"`` external torque (deterministic, cached)."""
    model = robot_model(robot)
    return synthetic_log(tau_ext=constant_torque(model.n_joints) if kind == "constant" else None,
                         model=None if model.planar else model)


def _fresh(estimator: Estimator, robot: str = "planar3") -> Estimator:
    return estimator.clone().reset(robot_model(robot), DT)


def _stream(estimator: Estimator, log: Log) -> np.ndarray:
    return np.array([estimator.update(s) for s in log.samples()])


# ---------------------------------------------------------------------------------- the checks
def check_declarations(estimator: Estimator, robot: str = "planar3") -> None:
    """id, needs, method and output are declared and valid."""
    cls = type(estimator)
    assert isinstance(cls.id, str) and cls.id, "no id declared"
    assert cls.needs <= set(SIGNALS), f"needs {sorted(cls.needs)} not within {SIGNALS}"
    assert cls.uses <= set(SIGNALS), f"uses {sorted(cls.uses)} not within {SIGNALS}"
    assert isinstance(cls.method, str) and cls.method and "\n" not in cls.method, "method must be one line"
    assert cls.output in OUTPUTS, f"output {cls.output!r} not in {OUTPUTS}"


def check_params_stored_and_clone(estimator: Estimator, robot: str = "planar3") -> None:
    """Hyperparameters are explicit keywords stored unchanged; clone round-trips; no work in __init__."""
    sig = inspect.signature(type(estimator).__init__)
    for name, par in sig.parameters.items():
        if name == "self":
            continue
        assert par.default is not inspect.Parameter.empty, f"hyperparameter {name!r} has no default"
    default = type(estimator)()
    for name, par in sig.parameters.items():
        if name != "self":
            assert getattr(default, name) is par.default or getattr(default, name) == par.default, (
                f"hyperparameter {name!r} not stored unchanged"
            )
    fitted = [a for a in vars(default) if a.endswith("_") and not a.startswith("__")]
    assert not fitted, f"__init__ sets state {fitted} (do it in reset)"
    params = estimator.get_params()
    twin = estimator.clone()
    assert twin is not estimator and type(twin) is type(estimator), "clone must be a new object"
    assert repr(twin.get_params()) == repr(params), "clone changed the hyperparameters"
    assert not hasattr(twin, "model_"), "clone must not carry reset state"


def check_shapes_and_dtypes(estimator: Estimator, robot: str = "planar3") -> None:
    """run gives (N, n_outputs) float64, update (n_outputs,) float64."""
    est = _fresh(estimator, robot)
    log = _log("free", robot).slice(0, 200)
    n = log.n_joints
    expected = output_width(est.output, n)
    assert est.n_outputs == expected, f"n_outputs {est.n_outputs} for output {est.output!r}"
    out = est.run(log)
    assert out.shape == (200, expected) and out.dtype == np.float64, f"run gave {out.shape} {out.dtype}"
    one = est.update(log.sample(0))
    assert one.shape == (expected,) and one.dtype == np.float64, f"update gave {one.shape} {one.dtype}"


def check_determinism(estimator: Estimator, robot: str = "planar3") -> None:
    """Two runs, and two clones, give identical bytes."""
    log = _log("constant", robot)
    a = _fresh(estimator, robot).run(log)
    est = _fresh(estimator, robot)
    b, c = est.run(log), est.run(log)
    assert a.tobytes() == b.tobytes() == c.tobytes(), "same input, different output"


def check_reset_resets(estimator: Estimator, robot: str = "planar3") -> None:
    """After streaming part of a log, reset gives the same output as a fresh estimator."""
    log = _log("constant", robot).slice(0, 800)
    est = _fresh(estimator, robot)
    for s in log.slice(300, 700).samples():
        est.update(s)
    est.reset(robot_model(robot), DT)
    again = _stream(est, log)
    fresh = _stream(_fresh(estimator, robot), log)
    assert np.array_equal(again, fresh), "reset did not restore the initial state"


def check_causality(estimator: Estimator, robot: str = "planar3") -> None:
    """The future does not change the past: the residual of a log's first part is the same alone."""
    log = _log("constant", robot)
    full = _fresh(estimator, robot).run(log)
    head = _fresh(estimator, robot).run(log.slice(0, 1200))
    assert np.allclose(full[:1200], head, rtol=0, atol=1e-9), "output depends on later samples"


def check_inputs_not_mutated(estimator: Estimator, robot: str = "planar3") -> None:
    """Neither run nor update writes into the log's arrays."""
    log = _log("constant", robot).slice(0, 600)
    before = copy.deepcopy(log.columns())
    est = _fresh(estimator, robot)
    est.run(log)
    for s in log.samples():
        est.update(s)
    after = log.columns()
    changed = [k for k in before if not np.array_equal(before[k], after[k])]
    assert not changed, f"inputs mutated: {changed}"


def check_streaming_equals_batch(estimator: Estimator, robot: str = "planar3") -> None:
    """run over a log equals update sample by sample, within 1e-9."""
    log = _log("constant", robot).slice(0, 1500)
    batch = _fresh(estimator, robot).run(log)
    stream = _stream(_fresh(estimator, robot), log)
    err = np.abs(batch - stream).max()
    assert err <= 1e-9, f"streaming differs from batch by {err:.3g}"


def check_free_motion_near_zero(estimator: Estimator, robot: str = "planar3") -> None:
    """On collision-free motion with the exact model the residual stays near zero (after 0.3 s)."""
    log = _log("free", robot)
    out = _fresh(estimator, robot).run(log)[int(0.3 / DT):]
    limit = np.full(out.shape[1], FREE_MOTION_TOLERANCE_W if estimator.output == "scalar" else FREE_MOTION_TOLERANCE_NM)
    if estimator.output == "joint_torque_and_energy":
        limit[-1] = FREE_MOTION_TOLERANCE_W  # the power channel
    excess = np.abs(out).max(axis=0) / limit
    worst, limit = float(np.abs(out).max(axis=0)[np.argmax(excess)]), float(limit[np.argmax(excess)])
    assert worst < limit, (
        f"free-motion residual reaches {worst:.3g} (limit {limit}); check the sign convention (tau_ext, positive "
        "pushing each joint forward) and the discretization: the plant integrates semi-implicitly (q_dot first, "
        "then q), so forward Euler on the momentum leaves a bias of about K dt |p_dot| / 2")


def check_constant_torque_tracked(estimator: Estimator, robot: str = "planar3") -> None:
    """A constant external torque is tracked without bias after settling (the last 1.5 s).

    For a scalar (power) residual the truth is q_dot^T tau_ext; force channels must stay at the
    external force (zero: the check applies a pure couple).
    """
    log = _log("constant", robot)
    out = _fresh(estimator, robot).run(log)
    window = slice(int(1.5 / DT), None)
    power = np.einsum("ni,ni->n", log.qd, log.tau_ext)[:, None]
    if estimator.output == "scalar":
        truth = power
    elif estimator.output == "joint_torque_and_force":
        truth = np.hstack([log.tau_ext, log.force])
    elif estimator.output == "joint_torque_and_energy":
        truth = np.hstack([log.tau_ext, power])
    elif estimator.output == "multi_contact":
        # the couple acts at the joints, before the sensor at the last link: all of it is mismatch there
        before = log.tau_ext.copy()
        before[:, log.ft_link - 1:] = 0.0
        truth = np.hstack([log.tau_ext, before, log.force])
    else:
        truth = log.tau_ext
    bias = np.abs(np.mean(out[window] - truth[window], axis=0))
    limit = 0.01 * np.abs(truth[window]).mean(axis=0) + 0.01
    assert np.all(bias <= limit), f"bias {np.round(bias, 4).tolist()} exceeds {np.round(limit, 4).tolist()}"


def check_nan_input_is_refused(estimator: Estimator, robot: str = "planar3") -> None:
    """A NaN in a sample gives a clear ValueError naming the input."""
    est = _fresh(estimator, robot)
    log = _log("free", robot)
    for s in log.slice(0, 5).samples():
        est.update(s)
    s = log.sample(5)
    qd = np.array(s.qd, dtype=float)
    qd[1] = np.nan
    bad = dataclasses.replace(s, qd=qd)
    try:
        est.update(bad)
    except ValueError as exc:
        assert "qd" in str(exc) and "\n" not in str(exc), f"unclear message: {exc}"
        return
    raise AssertionError("a NaN input was accepted")


CHECKS: tuple[Callable[[Estimator], None], ...] = (
    check_declarations,
    check_params_stored_and_clone,
    check_shapes_and_dtypes,
    check_determinism,
    check_reset_resets,
    check_causality,
    check_inputs_not_mutated,
    check_streaming_equals_batch,
    check_free_motion_near_zero,
    check_constant_torque_tracked,
    check_nan_input_is_refused,
)
"""Every conformance check, in order."""


def check_estimator(estimator: Estimator, robot: str = "planar3") -> None:
    """Run every check of :data:`CHECKS` on ``estimator`` (on ``robot``: one of :data:`ROBOTS`).

    Raises
    ------
    AssertionError
        Naming each failed check and why.
    """
    if not type(estimator).declares_residual_dynamics():
        import warnings

        warnings.warn(f"{type(estimator).__name__} declares no residual dynamics (residual_matrices or residual_system): "
                      "its residual_delay() is 0, so the bench compares its estimates with the truth of the wrong "
                      "instant if its residual lags tau_ext (see the README's plugin guide)", UserWarning, stacklevel=2)
    failures = []
    for check in CHECKS:
        try:
            check(estimator, robot)
        except AssertionError as exc:
            failures.append(f"{check.__name__}: {exc}")
        except Exception as exc:  # noqa: BLE001 - a crash is a failed check too
            failures.append(f"{check.__name__}: raised {type(exc).__name__}: {exc}")
    if failures:
        name = type(estimator).id or type(estimator).__name__
        raise AssertionError(f"check_estimator({name}) failed {len(failures)} check(s): " + "; ".join(failures))
