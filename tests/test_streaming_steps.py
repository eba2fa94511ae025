"""The compiled streaming steps (issue 25): their model terms against the models (and thereby the PyBullet-checked
code), and each estimator's compiled ``update`` against its Python reference ``_update``, sample by sample."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from impactid.comparison.speed import speed_log
from impactid.estimators import make
from impactid.model import nominal_model
from impactid.model import kernels
from impactid.model.base import JointFriction

ROBOTS = ("planar3", "iiwa", "panda", "ur5")


def _with_friction(model, load: bool = True):  # type: ignore[no-untyped-def]
    n = model.n_joints
    friction = JointFriction(viscous=tuple(0.1 + 0.05 * i for i in range(n)), coulomb=tuple(0.3 + 0.1 * i for i in range(n)),
                             smoothing=0.02, offset=tuple(0.01 * (-1) ** i for i in range(n)),
                             load=tuple(0.02 for _ in range(n)) if load else ())
    model = model.with_friction(friction)
    armature = tuple(0.01 * (i + 1) for i in range(n))
    if model.planar:
        return dataclasses.replace(model, armature=armature)
    return model.with_armature(armature)


def _models(robot: str):  # type: ignore[no-untyped-def]
    model = nominal_model(robot, "exact")
    return [model, _with_friction(model)]


@pytest.mark.parametrize("robot", ROBOTS)
def test_compiled_terms_equal_the_model(robot: str) -> None:
    """Inverse dynamics, M and C q_dot + g + friction of the packed model equal the model's own over random
    states (planar: bit for bit with its single-sample kernels; URDF: Pinocchio's rnea/crba to 1e-12 relative)."""
    rng = np.random.default_rng(7)
    for model in _models(robot):
        packed, nw = model.step_kernel()
        n = model.n_joints
        work, out, m, h = np.zeros(nw), np.zeros(n), np.zeros(n * n), np.zeros(n)
        for _ in range(100):
            q, qd, qdd = rng.uniform(-3, 3, (3, n))
            kernels.model_inverse_dynamics(packed, q, qd, qdd, work, out)
            kernels.model_mass_and_bias(packed, q, qd, work, m, h)
            ref = model.inverse_dynamics(q, qd, qdd)
            m_ref, h_ref = model.mass_and_bias(q, qd)
            if model.planar:
                assert np.array_equal(out, ref) and np.array_equal(m, m_ref.ravel()) and np.array_equal(h, h_ref)
                # and the vectorized (numpy) model, a different evaluation order
                assert np.allclose(out, model.inverse_dynamics(q[None], qd[None], qdd[None])[0], rtol=1e-12, atol=1e-12)
            else:
                scale = np.abs(ref).max() + 1.0
                assert np.abs(out - ref).max() <= 1e-12 * scale
                assert np.abs(m - m_ref.ravel()).max() <= 1e-12 * np.abs(m_ref).max()
                assert np.abs(h - h_ref).max() <= 1e-12 * (np.abs(h_ref).max() + 1.0)


@pytest.mark.parametrize("robot", ["iiwa", "ur5"])
def test_a_logs_inverse_dynamics_and_mass_equal_pinocchio_per_sample(robot: str) -> None:
    """A URDF model's batch inverse dynamics and (M, h) come from the compiled chain kernels in one call per log: they
    equal Pinocchio's per-sample rnea/crba/nonLinearEffects (+ friction) to 1e-12 relative, with armature and friction,
    in the log's shape (N, n) and a (a, b, n) stack; a model without a packed chain takes Pinocchio's path."""
    rng = np.random.default_rng(3)
    plain = nominal_model(robot, "exact")
    stribeck = plain.with_friction(JointFriction(viscous=(0.1,) * plain.n_joints, coulomb=(0.2,) * plain.n_joints,
                                                 stribeck=(0.1,) * plain.n_joints))
    for model in [*_models(robot), stribeck]:
        n = model.n_joints
        q, qd, qdd = rng.uniform(-3, 3, (3, 2, 25, n))
        tau = model.inverse_dynamics(q, qd, qdd)
        m, h = model.mass_and_bias(q, qd)
        assert tau.shape == (2, 25, n) and m.shape == (2, 25, n, n) and h.shape == (2, 25, n)
        for a in range(2):
            for k in range(25):
                ref = model.inverse_dynamics(q[a, k], qd[a, k], qdd[a, k])  # one sample: Pinocchio
                m_ref, h_ref = model.mass_and_bias(q[a, k], qd[a, k])
                assert np.abs(tau[a, k] - ref).max() <= 1e-12 * (np.abs(ref).max() + 1.0)
                assert np.abs(m[a, k] - m_ref).max() <= 1e-12 * np.abs(m_ref).max()
                assert np.abs(h[a, k] - h_ref).max() <= 1e-12 * (np.abs(h_ref).max() + 1.0)
    assert stribeck.step_kernel() is None  # it took Pinocchio's batch path


def test_no_kernel_for_friction_the_kernels_lack() -> None:
    model = nominal_model("planar3", "exact")
    stribeck = model.with_friction(JointFriction(viscous=(0.1,) * 3, coulomb=(0.2,) * 3, stribeck=(0.1,) * 3))
    assert stribeck.step_kernel() is None
    est = make("momentum").reset(stribeck, 1e-3)
    assert est._step is None and est._step_factory is None  # the Python path, as before


def _pair(name: str, model, dt: float, **params):  # type: ignore[no-untyped-def]
    fast = make(name, **params).reset(model, dt)
    ref = make(name, **params).reset(model, dt)
    attr = "_direct_factory" if name == "direct" else "_step_factory"
    assert getattr(fast, attr) is not None
    setattr(ref, attr, None)  # Estimator.update then runs the Python reference, _update
    return fast, ref


@pytest.mark.parametrize("name", ["momentum", "kalman", "direct"])
@pytest.mark.parametrize("robot", ["planar3", "iiwa"])
def test_compiled_update_equals_reference(name: str, robot: str) -> None:
    """The compiled update returns the residual of the Python update: bit for bit on the planar arm's exact model
    (the same arithmetic); to 1e-12 relative on a URDF robot (compiled Newton-Euler vs Pinocchio) and with load
    friction (tanh from libm vs numpy)."""
    log = speed_log(duration=1.5, robot=robot)
    for k, model in enumerate(_models(robot)):
        fast, ref = _pair(name, model, log.dt)
        a = np.array([fast.update(s) for s in log.samples()])
        b = np.array([ref.update(s) for s in log.samples()])
        if robot == "planar3" and k == 0:
            assert np.array_equal(a, b)
        else:
            assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max() + 1e-12, np.abs(a - b).max()
        assert not np.shares_memory(a, fast._step_out)


@pytest.mark.parametrize("name", ["momentum", "kalman", "direct"])
def test_nan_refused_without_poisoning_the_state(name: str) -> None:
    """A non-finite input raises the same one-line error and leaves the state as it was: the next good samples
    give the residual of a run that never saw the bad one."""
    log = speed_log(duration=0.2)
    model = nominal_model("planar3", "exact")
    fast, ref = _pair(name, model, log.dt)
    for k in range(log.n_samples):
        s = log.sample(k)
        if k == 50:
            qd = np.array(s.qd)
            qd[1] = np.nan
            with pytest.raises(ValueError, match=r"non-finite input 'qd'") as info:
                fast.update(dataclasses.replace(s, qd=qd))
            assert "\n" not in str(info.value)
            continue
        a, b = fast.update(s), ref.update(s) if k != 50 else None
        assert np.array_equal(a, b)


@pytest.mark.parametrize("name", ["momentum", "kalman", "direct"])
def test_other_input_types(name: str) -> None:
    """Lists, float32 and strided vectors are converted (the same residual); wrong lengths are a one-line error."""
    log = speed_log(duration=0.1)
    model = nominal_model("planar3", "exact")
    fast, ref = _pair(name, model, log.dt)
    qd_f = np.asfortranarray(log.qd)
    q_ro = log.q.copy()
    q_ro.flags.writeable = False  # read-only (np.frombuffer, broadcast_to): copied for the step
    for k in range(log.n_samples):
        s = log.sample(k)
        odd = dataclasses.replace(s, q=list(s.q) if k % 3 else q_ro[k], qd=qd_f[k],
                                  tau_m=s.tau_m.astype(np.float32).astype(float) if k % 2 else s.tau_m)
        assert np.array_equal(fast.update(odd), ref.update(odd))
    with pytest.raises(ValueError, match="needs 3 values") as info:
        fast.update(dataclasses.replace(log.sample(0), q=np.zeros(2)))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("name", ["momentum", "kalman", "direct"])
def test_update_arrays_is_update(name: str) -> None:
    """update_arrays (what Monitor.step calls) gives update's residual and errors, with or without a compiled step."""
    log = speed_log(duration=0.2)
    model = nominal_model("planar3", "exact")
    a, b = make(name).reset(model, log.dt), make(name).reset(model, log.dt)
    for k in range(log.n_samples):
        s = dataclasses.replace(log.sample(k), qdd=None)
        assert np.array_equal(a.update_arrays(s.t, s.q, s.qd, s.tau_m), b.update(s))
    with pytest.raises(ValueError, match=r"non-finite input 'tau_m' at t=1\.5") as info:
        a.update_arrays(1.5, log.q[0], log.qd[0], [0.0, np.inf, 0.0])
    assert "\n" not in str(info.value)


def test_direct_without_measured_acceleration() -> None:
    """Without q_ddot the compiled direct step differentiates q_dot as the Python one does (bit for bit)."""
    log = speed_log(duration=0.3)
    fast, ref = _pair("direct", nominal_model("planar3", "exact"), log.dt)
    for s in log.samples():
        s = dataclasses.replace(s, qdd=None)
        assert np.array_equal(fast.update(s), ref.update(s))


def test_a_subclass_that_changes_update_keeps_its_own() -> None:
    """A subclass overriding _update streams through it, not through its parent's compiled step."""
    from impactid.estimators.direct import DirectEstimator
    from impactid.estimators.momentum import MomentumObserver

    class Offset(DirectEstimator):
        def _update(self, sample):  # type: ignore[no-untyped-def]
            return super()._update(sample) + 0.5

    class OffsetMomentum(MomentumObserver):
        def _update(self, sample):  # type: ignore[no-untyped-def]
            return super()._update(sample) + 0.5

    log = speed_log(duration=0.05)
    model = nominal_model("planar3", "exact")
    for cls, base in ((Offset, DirectEstimator), (OffsetMomentum, MomentumObserver)):
        a, b = cls().reset(model, log.dt), base().reset(model, log.dt)
        for s in log.samples():
            assert np.allclose(a.update(s), b.update(s) + 0.5, rtol=0, atol=1e-12)


def test_chain_work_size() -> None:
    model = nominal_model("iiwa", "exact")
    assert model.step_kernel()[1] == kernels.chain_work(model.n_joints)


def test_the_batch_path_loads_no_numba() -> None:
    """run() on a log never imports numba (identify starts fast); the first streaming update loads the step."""
    import subprocess
    import sys

    code = """
import sys
import numpy as np
from impactid.estimators import make
from impactid.io.log import Log
from impactid.model import nominal_model
n = 200
log = Log(t=np.arange(n) * 1e-3, q=np.zeros((n, 3)), qd=np.zeros((n, 3)), tau_m=np.zeros((n, 3)))
model = nominal_model("planar3", "exact")
for name in ("momentum", "direct"):
    make(name).reset(model, 1e-3).run(log)
assert "numba" not in sys.modules, "numba imported on the batch path"
est = make("momentum").reset(model, 1e-3)
est.update(log.sample(0))
assert "numba" in sys.modules and est._step is not None
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]


def test_kalman_batch_runs_equal_their_single_steps_bit_for_bit() -> None:
    """The Kalman filters' whole-log kernels (scratch allocated once) reproduce their one-step kernels exactly."""
    from impactid.estimators import kalman

    log = speed_log(0.5)
    model = nominal_model("planar3", "exact")
    n = model.n_joints
    est = make("kalman", design="kinematic").reset(model, log.dt)
    meas = np.empty((log.n_samples, 2 * n))
    meas[:, 0::2], meas[:, 1::2] = log.q, log.qd
    x0 = np.zeros(3 * n)
    x0[0::3], x0[1::3] = log.q[0], log.qd[0]
    fast = kalman.kinematic_run(meas, x0, est._p0, est._f, est._q, est._h, est._r)
    x, p = x0.copy(), est._p0.copy()
    for k in range(1, log.n_samples):
        x, p = kalman.kf_step(x, p, est._f, np.zeros(3 * n), est._q, est._h, est._r, meas[k])
        assert np.array_equal(fast[k], x)
    est = make("kalman").reset(model, log.dt)
    m, bias = model.mass_and_bias(log.q, log.qd)
    u = log.tau_m - bias
    p0 = est._steady_covariance(np.asarray(log.q[0], dtype=float))
    args = (float(est.dt_), float(est.torque_noise), est._q_walk, float(est.velocity_noise) ** 2)
    fast = kalman.disturbance_run(m, u, np.ascontiguousarray(log.qd), p0, *args)
    x, p = np.concatenate([log.qd[0], np.zeros(n)]), p0.copy()
    for k in range(1, log.n_samples):
        kalman.disturbance_step(x, p, m[k - 1], u[k - 1], log.qd[k], *args)
        assert np.array_equal(fast[k], x[n:])


def test_the_compiled_steps_timing_runs_each_step_over_the_whole_log() -> None:
    """``impactid speed``'s compiled-loop figure: each step with a compiled path is timed over the log's samples, and a
    step that refused a sample would raise instead of being timed."""
    from impactid.comparison.speed import measure_compiled_steps

    rows = measure_compiled_steps("planar3", repeats=1, duration=0.3)
    assert set(rows) == {"momentum", "kalman", "direct"}
    assert all(row["n_samples"] == 299 and 0 < row["step_ns"] < 1e6 for row in rows.values())
