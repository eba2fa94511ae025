"""Sensing redundancy in the log and the plant: link-side joint torques, an in-chain force/torque sensor,
measured joint accelerations (issue 23)."""

import numpy as np
import pytest

from impactid.io.log import Log, LogError


def _log(n=3, samples=40, ft_link=3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(samples) * 1e-3
    z = np.zeros((samples, n))
    return Log(t=t, q=rng.normal(size=(samples, n)), qd=z, tau_m=rng.normal(size=(samples, n)),
               tau_j=rng.normal(size=(samples, n)), ft_wrench=rng.normal(size=(samples, 6)), ft_link=ft_link,
               meta={"robot": "planar3"})


@pytest.mark.parametrize("name", ["a.csv", "a.npz"])
def test_torque_and_wrench_columns_round_trip_exactly(tmp_path, name):
    log = _log()
    log.save(tmp_path / name)
    back = Log.load(tmp_path / name)
    assert back.ft_link == 3 and back.measured == {"q", "qd", "tau_m", "tau_j", "ft_wrench"}
    np.testing.assert_array_equal(back.tau_j, log.tau_j)
    np.testing.assert_array_equal(back.ft_wrench, log.ft_wrench)
    assert "ft_link" not in back.meta  # it travels in the metadata line, and comes back as the field


def test_csv_layout_puts_the_new_columns_after_their_kin():
    text = _log().to_csv_bytes().decode().splitlines()
    assert text[0].startswith("# impactid ") and '"ft_link": 3' in text[0]
    header = text[1].split(",")
    assert header[7:13] == ["tau_m1", "tau_m2", "tau_m3", "tau_j1", "tau_j2", "tau_j3"]
    assert header[-6:] == ["ft_fx", "ft_fy", "ft_fz", "ft_mx", "ft_my", "ft_mz"]


def test_every_old_log_stays_readable():
    from conftest import simulated

    log = simulated(0)
    back = Log.from_csv_text(log.to_csv_bytes().decode())
    assert back.tau_j is None and back.ft_wrench is None and back.ft_link is None


def test_strict_about_the_sensor_link():
    text = _log().to_csv_bytes().decode()
    no_meta = "\n".join(line for line in text.splitlines() if not line.startswith("#")) + "\n"
    with pytest.raises(LogError, match="ft_link"):
        Log.from_csv_text(no_meta)
    with pytest.raises(LogError, match="ft_link"):
        Log.from_csv_text(text.replace('"ft_link": 3', '"ft_link": 9'))
    with pytest.raises(LogError, match="unknown column 'tau_j4'"):
        Log.from_csv_text(text.replace("tau_j3", "tau_j4"))
    with pytest.raises(LogError, match="ft_link is given"):
        Log(t=np.arange(3) * 1e-3, q=np.zeros((3, 3)), qd=np.zeros((3, 3)), tau_m=np.zeros((3, 3)), ft_link=2)
    with pytest.raises(LogError, match="ft_wrench has shape"):
        Log(t=np.arange(3) * 1e-3, q=np.zeros((3, 3)), qd=np.zeros((3, 3)), tau_m=np.zeros((3, 3)),
            ft_wrench=np.zeros((3, 3)), ft_link=2)


def test_views_keep_the_new_signals():
    log = _log()
    for view in (log.slice(5, 20), log.without_truth(), log.readonly()):
        assert view.ft_link == 3 and view.tau_j is not None and view.ft_wrench is not None
    sample = log.sample(4)
    assert sample.ft_link == 3 and np.array_equal(sample.tau_j, log.tau_j[4])


# ------------------------------------------------------------------------------------------------ plant
def _run(robot, link, ft_link, seed=1, sensors=None):
    import dataclasses

    from impactid.plant import simulate
    from impactid.plant.scenario import random_scenario
    from impactid.plant.sensors import SensorModel
    from impactid.robots import get_robot

    spec = get_robot(robot)
    scenario = random_scenario(np.random.default_rng(seed), link=link, sensors="ideal", robot=spec)
    sensors = sensors or SensorModel(torque_constant=(1.0,) * spec.n_joints, joint_torque_sensors=True, ft_link=ft_link)
    scenario = dataclasses.replace(scenario, sensors=sensors)
    return scenario, simulate(scenario, np.random.default_rng(seed + 1))


@pytest.mark.parametrize("robot, link, ft_link", [("iiwa", 7, 7), ("iiwa", 4, 5), ("planar3", 3, 3), ("planar3", 2, 3)])
def test_force_torque_sensor_reads_the_chain_wrench(robot, link, ft_link):
    """Ideal sensors: the model's free-motion wrench through joint ft_link minus the reading (rotated to the
    world) is the contact's wrench when the contact lies beyond the sensor and zero otherwise; and the
    reading's moment along the joint's axis is the torque PyBullet applied there (an independent check)."""
    from impactid.model import nominal_model
    from impactid.model.planar3 import Planar3Model

    scenario, log = _run(robot, link, ft_link)
    model = Planar3Model.from_params(scenario.plant_params) if robot == "planar3" else nominal_model(robot, "exact")
    rot, origin = model.link_pose(log.q, ft_link)
    reading = np.concatenate([np.einsum("nij,nj->ni", rot, log.ft_wrench[:, :3]),
                              np.einsum("nij,nj->ni", rot, log.ft_wrench[:, 3:])], axis=1)
    external = model.joint_wrench(log.q, log.qd, log.qdd, ft_link) - reading
    on = log.contact_link > 0
    point = log.contact_point if log.contact_point is not None else model.contact_point(log.q, link, log.contact_d)
    expected = np.zeros_like(external)
    if link >= ft_link:
        expected[on, :3] = log.force[on]
        expected[on, 3:] = np.cross(point[on] - origin[on], log.force[on])
    assert on.any() and np.abs(external - expected).max() < 1e-8
    _, axes = model.joint_frames(log.q)
    axial = np.einsum("ni,ni->n", reading[:, 3:], axes[:, ft_link - 1])
    assert np.abs(axial - log.tau_m[:, ft_link - 1]).max() < 1e-8
    np.testing.assert_array_equal(log.tau_j, log.tau_m)  # no gear friction, no rotor: the two torques agree


def test_joint_wrench_agrees_between_the_analytic_planar_model_and_pinocchio():
    from impactid.model.planar3 import Planar3Model
    from impactid.model.urdf import URDFModel
    from impactid.robots.planar_arm import RobotParams, urdf_text

    params = RobotParams().perturbed(np.random.default_rng(3), 0.002, 0.01)
    analytic, pinocchio = Planar3Model.from_params(params), URDFModel(urdf_text(params), "planar3")
    rng = np.random.default_rng(4)
    q, qd, qdd = (rng.normal(size=(20, 3)) for _ in range(3))
    for link in (1, 2, 3):
        np.testing.assert_allclose(analytic.joint_wrench(q, qd, qdd, link), pinocchio.joint_wrench(q, qd, qdd, link),
                                   atol=1e-10)


def test_redundant_sensors_separate_the_gear_friction_and_the_rotors():
    """The redundant preset: tau_m (currents) minus tau_j (joint-torque sensors) is the motor-side friction plus
    the rotors' A q_ddot, plus the two sensors' noise (about a hundred times smaller here)."""
    import dataclasses

    from impactid.plant.scenario import sensor_preset
    from impactid.robots import get_robot

    spec = get_robot("iiwa")
    preset = sensor_preset("redundant", spec)
    assert preset.sensors.ft_link == 7 and sensor_preset("redundant-base", spec).sensors.ft_link == 1
    quiet = dataclasses.replace(preset.sensors, current_noise=0.0, current_noise_motion=0.0, torque_noise=0.0,
                                torque_offset=0.0, current_bandwidth_hz=None, delay_ticks=0, velocity_noise=0.0,
                                clock=None, ft_noise=(0.0, 0.0), ft_offset=(0.0, 0.0))
    scenario, log = _run("iiwa", 5, 7, sensors=quiet)
    scenario = dataclasses.replace(scenario, friction=preset.friction, armature=preset.armature)
    from impactid.plant import simulate

    log = simulate(scenario, np.random.default_rng(9))
    qdd = np.diff(log.qd, axis=0, append=log.qd[-1:]) / log.dt
    loss = preset.friction.torque(log.qd, log.tau_m) + np.asarray(preset.armature) * qdd
    gap = (log.tau_m - log.tau_j - loss)[:-1]
    assert np.abs(log.tau_m - log.tau_j).max() > 10.0 and np.abs(gap).max() < 1e-6


def test_measured_accelerations_carry_the_stated_noise():
    from impactid.plant import simulate
    from impactid.plant.presets import ADXL357_BANDWIDTH_HZ, QDD_NOISE_DENSITY
    from impactid.plant.scenario import random_scenario, sensor_preset

    preset = sensor_preset("realistic-accel")
    assert preset.sensors.measure_qdd and preset.sensors.qdd_bandwidth_hz == ADXL357_BANDWIDTH_HZ
    scenario = random_scenario(np.random.default_rng(5), link=None, sensors="realistic-accel")
    log = simulate(scenario, np.random.default_rng(6))
    truth = simulate(random_scenario(np.random.default_rng(5), link=None, sensors="ideal"), np.random.default_rng(6))
    error = log.qdd - truth.qdd
    expected = QDD_NOISE_DENSITY * np.sqrt(np.pi / 2 * ADXL357_BANDWIDTH_HZ)  # first-order filter's noise bandwidth
    rest = slice(10, 300)  # the arm rests at the start: the error is the noise alone
    assert 0.7 * expected < error[rest].std() < 1.3 * expected
