import numpy as np
import pytest

from impactid.model import Planar3Model
from impactid.plant import (
    BulletArm, Friction, Impact, Move, Scenario, TrapezoidalTrajectory, random_scenario, sensor_preset, simulate,
)
from impactid.robots.planar_arm import RobotParams

from conftest import simulated


def _direct_residual(model, log):
    return model.inverse_dynamics(log.q, log.qd, log.qdd) - log.tau_m


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_oracle_direct_residual_is_exact_on_ideal_logs(seed, exact_model):
    log = simulated(seed)
    res = _direct_residual(exact_model, log)
    free = log.contact_link == 0
    assert (~free).sum() > 50
    assert np.abs(res[free]).max() < 1e-6
    assert np.abs(res[~free] - log.tau_ext[~free]).max() < 1e-6
    assert np.abs(log.tau_ext).max() > 5.0


@pytest.mark.parametrize("seed,link", [(3, 1), (4, 2), (5, 3)])
def test_truth_tau_ext_is_jacobian_transpose_force(seed, link, exact_model):
    log = simulated(seed, link)
    on = log.contact_link == link
    assert on.any() and set(np.unique(log.contact_link)) == {0, link}
    jac = exact_model.contact_jacobian(log.q[on], link, log.contact_d[on])
    np.testing.assert_allclose(np.einsum("nij,ni->nj", jac, log.force[on]), log.tau_ext[on], atol=1e-9)
    assert np.all(log.tau_ext[log.contact_link == 0] == 0)
    # the joints past the contact link feel nothing (the paper's isolation rule)
    assert np.all(log.tau_ext[on][:, link:] == 0)


def test_base_wrench_moment_is_joint1_torque_and_force_balances(exact_model):
    log = simulated(6)
    np.testing.assert_allclose(log.base_wrench[:, 2], log.tau_m[:, 0], atol=1e-8)
    # at rest without contact the base carries the weight: 23 kg * 9.81
    rest = slice(0, 100)
    np.testing.assert_allclose(log.base_wrench[rest, 1], -23 * 9.81, atol=1e-8)
    np.testing.assert_allclose(log.base_wrench[rest, 0], 0, atol=1e-8)


def _sensor_vs_newton_euler(q0, qd0, n_steps, torque_span, seed=3):
    """World-frame joint-1 force of PyBullet's sensor plus our base wrench, per step (zero if they agree)."""
    from impactid.plant.base_sensor import base_wrench

    params = RobotParams()
    model = Planar3Model.from_params(params)
    rng = np.random.default_rng(seed)
    out = []
    with BulletArm(params) as arm:
        p = arm.p
        p.enableJointForceTorqueSensor(arm.body, 0, True, physicsClientId=arm.cid)
        arm.reset(np.asarray(q0), np.asarray(qd0))
        for _ in range(n_steps):
            q, qd = map(np.array, arm.state())
            arm.step((rng.uniform(-torque_span, torque_span, 3) + model.gravity_torque(q)).tolist())
            reaction = np.array(p.getJointState(arm.body, 0, physicsClientId=arm.cid)[2])
            qdd = (np.array(arm.state()[1]) - qd) / arm.dt
            w = base_wrench(params, q[None], qd[None], qdd[None], np.zeros((1, 3)), np.zeros((1, 3)))[0]
            # the sensor gives the force of the base on link 1 in the joint frame (rotated by q1 about -y);
            # the base wrench is the force of the arm on the base: they are opposite
            c, s = np.cos(q[0]), np.sin(q[0])
            world = np.array([c * reaction[0] - s * reaction[2], s * reaction[0] + c * reaction[2]])
            out.append(world + w[:2])
    return np.array(out)


def test_base_wrench_force_agrees_with_pybullet_joint_sensor_at_rest():
    """Holding still against gravity, the two agree to 1e-9 of the arm's weight."""
    err = _sensor_vs_newton_euler([0.4, 0.8, -0.3], [0, 0, 0], 5, 0.0)
    assert np.abs(err).max() < 1e-9 * 23 * 9.81


def test_base_wrench_force_near_pybullet_joint_sensor_in_motion():
    """In motion PyBullet's sensor is off by a fraction of a percent of the weight (its velocity terms
    disagree with every other computation here: the oracle, the mass matrix, the NE moment)."""
    err = _sensor_vs_newton_euler([0.4, 0.8, -0.3], [0.5, -0.4, 0.8], 20, 20.0)
    assert np.abs(err).max() < 0.005 * 23 * 9.81


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    a, b, c = (simulated(s, 3, "realistic") for s in (7, 7, 8))
    assert a.to_csv_bytes() == b.to_csv_bytes() and a.to_npz_bytes() == b.to_npz_bytes()
    assert a.to_csv_bytes() != c.to_csv_bytes()
    # a fresh simulation (not the cache) repeats too
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    scen = random_scenario(np.random.default_rng(2), sensors="realistic")
    assert simulate(scen, rng_a).to_npz_bytes() == simulate(scen, rng_b).to_npz_bytes()


def test_realistic_sensors_quantize_add_noise_and_drop_qdd():
    ideal = simulated(9, 3, "ideal")
    real = simulated(9, 3, "realistic")
    assert real.qdd is None and ideal.qdd is not None
    step = 2 * np.pi / 2**20
    np.testing.assert_allclose(real.q / step, np.round(real.q / step), atol=1e-6)
    # the plant has friction, so the true motions differ slightly; the noise is of the preset's size
    preset = sensor_preset("realistic")
    assert preset.friction.active
    dq = real.qd - ideal.qd
    sigma = np.asarray(preset.sensors.velocity_noise)
    assert np.all(0.5 * sigma < np.std(dq[:300], axis=0)) and np.all(np.std(dq[:300], axis=0) < 2 * sigma)


def test_friction_appears_as_unmodelled_torque(exact_model):
    traj = TrapezoidalTrajectory(start=(0.2, 1.0, -0.5), moves=(Move(goal=(0.8, 1.4, 0.2), duration=1.0),), delay=0.1)
    friction = Friction(viscous=(0.5, 0.0, 0.0), coulomb=(0.0, 0.0, 0.0))
    log = simulate(Scenario(trajectory=traj, friction=friction), np.random.default_rng(0))
    res = _direct_residual(exact_model, log)
    np.testing.assert_allclose(res[:, 0], -0.5 * log.qd[:, 0], atol=1e-9)


def test_impact_profiles():
    t = np.linspace(0, 1, 1001)
    for profile, peak_at in (("rectangular", None), ("half-sine", 0.5), ("ramp", 0.7)):
        imp = Impact(link=3, d=0.2, magnitude=100, angle_deg=90, t_start=0.3, duration=0.4, profile=profile)
        f = imp.force(t)
        assert np.all(f[t < 0.3] == 0) and np.all(f[t >= 0.7] == 0)
        assert f[:, 2].max() == pytest.approx(100, rel=1e-2)
        np.testing.assert_allclose(f[:, 0], 0, atol=1e-12)
        if peak_at is not None:
            assert abs(t[np.argmax(f[:, 2])] - peak_at) < 0.01
    with pytest.raises(ValueError, match="unknown impact profile"):
        Impact(link=3, d=0.2, magnitude=1, angle_deg=0, t_start=0, duration=1, profile="square")


def test_trapezoidal_acceleration_law():
    traj = TrapezoidalTrajectory(start=(0.0, 1.0, 0.0), moves=(Move(goal=(1.0, 0.0, 0.5), duration=2.0, dwell=0.5),), delay=0.5)
    t = np.arange(0, 3.5, 1e-4)
    q, qd, qdd = traj.evaluate(t)
    np.testing.assert_allclose(q[0], (0, 1, 0))
    np.testing.assert_allclose(q[-1], (1, 0, 0.5), atol=1e-12)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[1:-1], qd[1:-1], atol=1e-3)
    np.testing.assert_allclose(np.gradient(qd, t, axis=0)[1:-1], qdd[1:-1], atol=1e-2)
    # the acceleration is continuous (trapezoidal, no jumps) and has a cruise phase of zero acceleration
    assert np.abs(np.diff(qdd, axis=0)).max() < 1e-2
    mid = (t > 1.3) & (t < 1.7)
    np.testing.assert_allclose(qdd[mid], 0, atol=1e-12)
