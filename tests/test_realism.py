"""The realistic plant against independent computations: reflected rotor inertia, friction on either side of a
joint-torque sensor, the Panda without its hand, the logging clock, body-region contacts (ISO/TS 15066) and
the anchors to the real UR10 and Panda; the detectability of a force."""

from dataclasses import replace

import numpy as np
import pytest

from impactid.estimators import make
from impactid.model import nominal_model
from impactid.plant import Clock, Friction, SensorModel, random_scenario, simulate
from impactid.plant.human import BODY_REGIONS, HumanContact
from impactid.plant.presets import GAZ_SIGMOID, plant_preset
from impactid.plant.scenario import human_contact_scenario
from impactid.robots import get_robot


def _ideal(robot="ur5", seed=0, link=None, **plant):
    scenario = random_scenario(np.random.default_rng(seed), link=link, robot=robot)
    return replace(scenario, **plant)


def test_reflected_rotor_inertia_takes_a_q_ddot_of_the_motor_torque():
    """The rotors take A q_ddot: tau_m - ID(q, q_dot, q_ddot) = A q_ddot to rounding (the plant solves
    (M + A) q_ddot exactly; the URDF model knows no rotor)."""
    armature = (2.0, 1.5, 0.8, 0.3, 0.2, 0.1)
    log = simulate(_ideal(armature=armature), np.random.default_rng(1))
    model = nominal_model("ur5")
    lhs = log.tau_m - model.inverse_dynamics(log.q, log.qd, log.qdd)
    np.testing.assert_allclose(lhs, np.asarray(armature) * log.qdd, atol=1e-7 * np.abs(log.tau_m).max())
    assert np.abs(np.asarray(armature) * log.qdd).max() > 1.0  # not a vacuous check


def test_a_joint_torque_sensor_sees_link_side_friction_but_not_gear_friction():
    n = 7
    gear = Friction((0.5,) * n, (1.0,) * n)
    link = Friction((0.0,) * n, (0.0,) * n, sigmoid=GAZ_SIGMOID)
    sensors = SensorModel(torque_sensing="joint-torque", torque_constant=(1.0,) * n)
    log = simulate(_ideal("panda", sensors=sensors, friction=gear, link_friction=link), np.random.default_rng(2))
    model = nominal_model("panda")
    seen = log.tau_m - model.inverse_dynamics(log.q, log.qd, log.qdd)  # tau_J - rigid body = link-side friction
    np.testing.assert_allclose(seen, link.torque(log.qd), atol=1e-7 * np.abs(log.tau_m).max())
    assert np.abs(gear.torque(log.qd)).max() > 0.5  # the gear's friction is there, and unseen


def test_gaz_sigmoid_friction_is_zero_at_rest_and_follows_eq_9():
    f = Friction((0.0,) * 7, (0.0,) * 7, sigmoid=GAZ_SIGMOID)
    np.testing.assert_allclose(f.torque(np.zeros(7)), 0.0, atol=1e-15)
    qd = np.linspace(-1.5, 1.5, 7)
    phi1, phi2, phi3 = (np.asarray(x) for x in GAZ_SIGMOID)
    expected = phi1 / (1 + np.exp(-phi2 * (qd + phi3))) - phi1 / (1 + np.exp(-phi2 * phi3))
    np.testing.assert_allclose(f.torque(qd), expected, rtol=1e-12)
    np.testing.assert_allclose(f.torque(qd[None, :])[0], expected, rtol=1e-12)  # the batch form agrees


def test_the_panda_plant_is_the_identified_robot_without_its_hand():
    """The realistic Panda's plant leaves out the hand: its own model equals PyBullet's (the oracle), the
    nominal URDF model (with the hand) is off by the hand's weight on joints 2 and 4."""
    preset = plant_preset("realistic", get_robot("panda"))
    ideal = SensorModel(torque_sensing="joint-torque", torque_constant=(1.0,) * 7)
    zero = Friction((0.0,) * 7, (0.0,) * 7)
    log = simulate(_ideal("panda", sensors=ideal, friction=zero, link_friction=zero, plant_without=preset.plant_without),
                   np.random.default_rng(3))
    from impactid.model.urdf import URDFModel
    from impactid.plant.sim import _without

    plant = URDFModel(_without(get_robot("panda").urdf(), preset.plant_without), "panda")
    own = log.tau_m - plant.inverse_dynamics(log.q, log.qd, log.qdd)
    nominal = log.tau_m - nominal_model("panda").inverse_dynamics(log.q, log.qd, log.qdd)
    assert np.abs(own).max() < 1e-6
    assert np.percentile(np.abs(nominal[:, 1]), 95) > 1.0 and np.percentile(np.abs(nominal[:, 3]), 95) > 1.0


def test_the_clock_keeps_ticks_at_its_steps_and_the_log_is_read_like_a_real_one():
    rng = np.random.default_rng(0)
    clock = Clock(steps=(10, 12), shares=(0.66, 0.34))
    ticks, t = clock.sample(rng, 20000, 1e-3)
    steps = np.diff(ticks)
    assert set(np.unique(steps)) == {10, 12}
    share = np.mean(steps == 10)
    k, n = int(np.sum(steps == 10)), steps.size
    from scipy.stats import binomtest

    assert binomtest(k, n, 0.66).pvalue > 1e-3, share
    np.testing.assert_allclose(t, ticks * 1e-3)
    jitter = Clock(jitter_s=4e-4, repeat=0.06, drop_per_s=0.4, drop_max=8)
    ticks, t = jitter.sample(np.random.default_rng(1), 30000, 1e-3)
    assert np.all(np.diff(t) > 0) and np.all(np.diff(ticks) >= 0)
    assert 0.03 < np.mean(np.diff(ticks) == 0) < 0.09  # repeated packets
    assert np.diff(ticks).max() > 1  # a drop
    log = simulate(random_scenario(np.random.default_rng(4), link=None, robot="ur10", sensors="realistic"),
                   np.random.default_rng(5))
    assert not log.uniform and set(np.round(np.diff(log.t), 4)) <= {0.01, 0.012}
    uniform = log.resampled()
    assert uniform.uniform and abs(uniform.dt - 0.01) < 1e-9


@pytest.mark.parametrize("robot,link", [("planar3", 3), ("ur5", 6)])
def test_a_transient_contact_peaks_as_the_spring_model_says(robot, link):
    """Against the hand (K = 75 N/mm, 0.6 kg) the contact lasts a few ms, too short for the servo to react:
    the arm meets it as a free mass, and the peak is v sqrt(K mu) (ISO/TS 15066 A.3.3) within 20 %, with the
    arm's effective mass at the point along the force, 1 / (u^T J M^-1 J^T u)."""
    scenario = human_contact_scenario(np.random.default_rng(7), link=link, kind="transient",
                                      regions=("hands and fingers",), robot=robot)
    contact = scenario.impacts[0]
    log = simulate(scenario, np.random.default_rng(8))
    model = nominal_model(robot)
    k = int(np.searchsorted(log.t, contact.t_start))
    point = model.world_point(log.q[k], link, contact.local_point)
    jac = model.point_jacobian(log.q[k], link, point)
    u = contact.unit_direction
    speed = float(-(jac @ log.qd[k]) @ u)
    m_robot = 1.0 / float(u @ jac @ np.linalg.solve(model.mass_matrix(log.q[k]), jac.T) @ u)
    expected = BODY_REGIONS["hands and fingers"].peak_force(speed, m_robot)
    peak = np.linalg.norm(log.force, axis=1).max()
    first = np.flatnonzero(np.linalg.norm(log.force, axis=1) > 0)
    assert speed > 0.05 and abs(peak - expected) <= 0.2 * expected, (peak, expected, speed, m_robot)
    mu = 1.0 / (1.0 / 0.6 + 1.0 / m_robot)
    duration = np.pi * np.sqrt(mu / 75e3)
    contact_time = (first[np.flatnonzero(np.diff(first) > 1)[0]] if np.any(np.diff(first) > 1) else first[-1]) - first[0]
    assert abs(contact_time * log.dt - duration) <= 0.003 + 0.3 * duration


def test_a_clamped_region_is_a_fixed_spring_and_is_released_at_its_end():
    """Clamping: the region's surface stays where the link met it, so the force is K times the link point's
    advance along -u (from the model's kinematics on the true joint angles), until the contact is released."""
    scenario = human_contact_scenario(np.random.default_rng(3), link=3, kind="clamping", regions=("chest",))
    contact = scenario.impacts[0]
    log = simulate(scenario, np.random.default_rng(4))
    model = nominal_model("planar3")
    points = np.array([model.world_point(q, 3, contact.local_point) for q in log.q])
    k0 = int(np.searchsorted(log.t, contact.t_start - 1e-12))
    advance = (points[k0] - points) @ contact.unit_direction
    expected = np.where((log.t >= contact.t_start) & (log.t < contact.t_start + contact.duration),
                        BODY_REGIONS["chest"].spring_n_per_m * np.maximum(advance, 0.0), 0.0)
    force = np.linalg.norm(log.force, axis=1)
    np.testing.assert_allclose(force, expected, atol=1e-6 * expected.max())
    assert expected.max() > 10.0 and force[log.t >= contact.t_start + contact.duration].max() == 0.0


def test_human_contact_refuses_unknown_regions_and_kinds():
    with pytest.raises(ValueError, match="unknown body region"):
        HumanContact(link=1, region="tail", kind="transient", t_start=0.5, duration=0.2, d=0.1, angle_deg=90.0)
    with pytest.raises(ValueError, match="unknown contact kind"):
        HumanContact(link=1, region="chest", kind="tickle", t_start=0.5, duration=0.2, d=0.1, angle_deg=90.0)


def test_the_ur10_anchor_holds_the_simulated_floor_within_half_to_twice_the_real_one():
    from impactid.comparison.anchors import ur10_anchor

    anchor = ur10_anchor()
    ratio = np.asarray(anchor["ratio"])
    assert anchor["within_band"] and np.all((ratio >= 0.5) & (ratio <= 2.0)), ratio
    np.testing.assert_allclose(anchor["real"]["floor_p95_nm"], [42.3, 33.1, 16.7, 5.9, 4.6, 4.7], atol=0.06)


def test_the_panda_anchor_holds():
    from impactid.comparison.anchors import panda_anchor

    anchor = panda_anchor()
    ratio = np.asarray(anchor["ratio"])
    assert anchor["within_band"] and np.all((ratio >= 0.5) & (ratio <= 2.0)), ratio


def test_every_realistic_preset_names_its_sources():
    for name in ("planar3", "panda", "iiwa", "ur5", "ur10"):
        preset = plant_preset("realistic", get_robot(name))
        assert preset.sources and all(isinstance(s, str) and len(s) > 20 for s in preset.sources), name
        assert not preset.in_model_class  # every real robot has effects outside a calibrated model


def test_the_residual_of_a_linear_estimator_is_its_dynamics_applied_to_the_external_torque():
    """r = r_free + H tau_ext: on ideal data with the exact model r_free is rounding, so the response of the
    declared residual dynamics to the true tau_ext is the residual itself -- exactly for the momentum observer,
    within 10 % of the peak for the Kalman filter (its declared dynamics are the steady state of a gain that
    depends on the pose)."""
    from impactid.comparison.detectability import response

    log = simulate(random_scenario(np.random.default_rng(2), link=3), np.random.default_rng(3))
    for name in ("momentum", "kalman"):
        est = make(name).reset(nominal_model("planar3"), log.dt)
        r = est.run(log.without_truth())
        ext = response(est.residual_matrices(), log.tau_ext)
        assert np.abs(r - ext).max() < (0.1 if name == "kalman" else 1e-8) * np.abs(r).max(), name
        assert np.abs(r).max() > 10.0


def test_the_smallest_detected_force_scales_with_the_threshold():
    from impactid.comparison.detectability import smallest_force

    dt, n = 1e-3, 400
    ext = np.zeros((n, 2))
    ext[100:300, 0] = 10.0  # the contact's part of the residual for a 100 N force
    rng = np.random.default_rng(0)
    free = 0.1 * rng.standard_normal((n, 2))
    low = smallest_force(free + ext, ext, np.array([2.0, 2.0]), dt, 100, 400, 100.0)
    high = smallest_force(free + ext, ext, np.array([4.0, 4.0]), dt, 100, 400, 100.0)
    assert 15.0 < low < 30.0 and 1.7 < high / low < 2.3
    assert smallest_force(free, np.zeros((n, 2)), np.array([2.0, 2.0]), dt, 100, 400, 100.0) == np.inf


@pytest.mark.parametrize("robot", ["panda", "iiwa", "ur5", "ur10"])
def test_every_link_of_a_body_contact_set_meets_a_person_in_some_drawn_move(robot):
    """A body-contact set draws, for each of its links, a move in which that link's surface advances into a
    region fast enough to collide; a link that never does (a base link turning about its own axis) would stop
    the whole bench, so the preset leaves it out, and says why."""
    from impactid.comparison.scenarios import preset_sets

    (contact,) = [s for s in preset_sets(robot) if s.contact == "body"]
    assert 1 not in contact.links
    for link in contact.links:
        scenario = human_contact_scenario(np.random.default_rng([link, 5]), link=link, robot=robot, sensors="realistic")
        assert scenario.impacts[0].link == link
    with pytest.raises(ValueError, match="does not move toward anything"):
        human_contact_scenario(np.random.default_rng(0), link=1, robot=robot, attempts=5)
