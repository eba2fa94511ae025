"""Iskandar 2021 (sensing redundancy, multi-contact), Zurlo 2023 (virtual joint torque, energy AND momentum,
adaptive thresholds, CPF), the planar particle filter and two-contact scoring (issue 23)."""

import dataclasses

import numpy as np
import pytest

from impactid.estimators import make
from impactid.identification import DetectorConfig, StageConfig, analyze, calibrate_thresholds
from impactid.identification.detect import detect
from impactid.identification.stage import detect_both
from impactid.model import nominal_model
from impactid.model.planar3 import Planar3Model
from impactid.plant import simulate
from impactid.plant.scenario import random_scenario, two_contact_scenario
from impactid.plant.sensors import SensorModel
from impactid.robots import get_robot
from impactid.robots.planar_arm import RobotParams
from impactid.testing import check_estimator


def _filtered(x, pole):
    """The residuals' zero-order-hold first-order filter of a signal held over each period."""
    out = np.zeros_like(x)
    for k in range(1, len(x)):
        out[k] = pole * out[k - 1] + (1 - pole) * x[k - 1]
    return out


def _ideal_run(robot, links, ft_link, seed=3):
    spec = get_robot(robot)
    rng = np.random.default_rng(seed)
    if len(links) == 2:
        scenario = two_contact_scenario(rng, spec, links=links)
    else:
        scenario = random_scenario(rng, link=links[0], robot=spec)
    sensors = SensorModel(torque_constant=(1.0,) * spec.n_joints, joint_torque_sensors=True, ft_link=ft_link)
    scenario = dataclasses.replace(scenario, sensors=sensors)
    log = simulate(scenario, np.random.default_rng(seed + 1))
    model = Planar3Model.from_params(scenario.plant_params, source="exact") if spec.planar else nominal_model(spec, "exact")
    return scenario, log, model


def _contact_parts(scenario, log, model, ft_link):
    """The true torques of the contacts before the sensor and the true force beyond it, (N, n) and (N, 3)."""
    before, beyond = np.zeros(log.q.shape), np.zeros((log.n_samples, 3))
    for imp in scenario.impacts:
        force = imp.force(log.t)
        point = model.world_point(log.q, imp.link, np.asarray(imp.local_point, dtype=float))
        if imp.link >= ft_link:
            beyond += force
        else:
            before += np.einsum("nij,ni->nj", model.point_jacobian(log.q, imp.link, point), force)
    return before, beyond


@pytest.mark.parametrize("robot, links, ft_link", [("iiwa", (7, 4), 7), ("iiwa", (5,), 7), ("iiwa", (7,), 7),
                                                   ("iiwa", (6, 3), 5), ("planar3", (3, 1), 3), ("planar3", (3, 2), 3)])
def test_iskandar_mismatch_is_the_contact_before_the_sensor(robot, links, ft_link):
    """Exact model, ideal sensors: r is the filtered tau_ext, the mismatch e the filtered J^T F of the contacts
    before the sensor (zero for a contact beyond it), the force channels the filtered force beyond it."""
    scenario, log, model = _ideal_run(robot, links, ft_link)
    est = make("iskandar", tare_s=0.0).reset(model, log.dt)
    out = est.run(log)
    n = log.n_joints
    before, beyond = _contact_parts(scenario, log, model, ft_link)
    pole = float(np.exp(-est.gain * log.dt))
    assert np.abs(out[:, :n] - _filtered(log.tau_ext, pole)).max() < 1e-8
    assert np.abs(out[:, n:2 * n] - _filtered(before, pole)).max() < 1e-8
    assert np.abs(out[:, 2 * n:] - _filtered(beyond, pole)).max() < 1e-8
    assert np.abs(out).max() > 10.0  # the contacts were there


def test_iskandar_tare_removes_a_sensor_offset_and_the_drive_losses_are_exposed():
    scenario, log, model = _ideal_run("iiwa", (7,), 7)
    offset = np.array([3.0, -2.0, 1.5, 0.2, -0.1, 0.05])
    shifted = dataclasses.replace(log, ft_wrench=log.ft_wrench + offset)
    est = make("iskandar", tare_s=0.2).reset(model, log.dt)
    clean = make("iskandar", tare_s=0.0).reset(model, log.dt).run(log)
    tared = est.run(shifted)
    late = slice(int(0.4 / log.dt), None)  # well after the tare (the arm rests its first 0.4 s)
    assert np.abs(tared[late] - clean[late]).max() < 1e-6
    # streaming equals batch, tare included
    stream = np.array([est.update(s) for s in shifted.slice(0, 600).samples()])
    assert np.abs(stream - make("iskandar", tare_s=0.2).reset(model, log.dt).run(shifted.slice(0, 600))).max() < 1e-9
    losses = est.drive_losses(dataclasses.replace(log, tau_m=log.tau_j + 2.0))
    assert np.allclose(losses[-1], 2.0)


def test_iskandar_stage_counts_two_contacts_and_identifies_the_one_beyond_the_sensor():
    scenario, log, model = _ideal_run("iiwa", (7, 6), 7, seed=3)
    est = make("iskandar").reset(model, log.dt)
    out = est.run(log)
    thr = calibrate_thresholds(out[:300], DetectorConfig())
    events = analyze(out, log.q, model, log.t, thr, kind="multi_contact", delay_s=est.residual_delay(), sensor_link=7)
    event = events[0]
    assert event.count == "2" and [c.where for c in event.contacts] == ["beyond the sensor", "before the sensor"]
    assert [c.link for c in event.contacts] == [7, 6]
    distal = event.contacts[0]
    assert distal.force_determined
    a, b = event.window
    true = np.median(scenario.impacts[0].force(log.t)[a - event.lag:b - event.lag], axis=0)
    assert abs(np.linalg.norm(distal.force) - np.linalg.norm(true)) < 0.01 * np.linalg.norm(true)


def test_one_contact_residuals_never_count_two():
    scenario, log, model = _ideal_run("iiwa", (7, 4), 7, seed=5)
    est = make("direct").reset(model, log.dt)
    out = est.run(log)
    events = analyze(out, log.q, model, log.t, np.ones(7), kind="joint_torque", delay_s=est.residual_delay())
    for event in events:
        assert event.count in ("1", "more than one, unresolved")
        if event.count == "1" and event.status == "identified":
            k = event.point_sample
            true = [model.world_point(log.q[k], imp.link, np.asarray(imp.point)) for imp in scenario.impacts]
            assert min(np.linalg.norm(event.point - p) for p in true) <= 0.03


# ------------------------------------------------------------------------------------------ Zurlo
def test_zurlo_needs_both_residuals_to_fire():
    r = np.zeros((400, 4))
    r[100:140, 1] = 5.0  # a joint alone
    r[200:240, 3] = 5.0  # the power alone
    r[300:340, 2] = 5.0  # both, the power 10 ms later
    r[310:345, 3] = 5.0
    found = detect_both(r, np.ones(4), 1e-3, DetectorConfig(), 3)
    assert [(f.start, f.stop > 330) for f in found] == [(310, True)]
    assert len(detect(r, np.ones(4), 1e-3, DetectorConfig())) == 3


def test_zurlo_baseline_is_causal_slow_and_clipped():
    model = Planar3Model.from_params(RobotParams())
    est = make("zurlo", baseline_s=0.5, clip=3.0).reset(model, 1e-3)
    rng = np.random.default_rng(0)
    r = rng.normal(0.0, 1.0, (3000, 4))
    r[:, 0] += np.linspace(0.0, 5.0, 3000)  # a slow drift the baseline follows
    r[2000:2200, 1] += 200.0  # a contact it must not follow
    base = est.detection_baseline(r)
    assert np.array_equal(base[:1500], est.detection_baseline(r[:1500]))  # causal
    lag = 5.0 / 3.0 * 0.5  # a first-order low-pass trails a ramp by its slope times its time constant
    assert abs(base[1999, 0] - (r[1900:2000, 0].mean() - lag)) < 0.5
    assert abs(base[2199, 1] - base[1999, 1]) < 3.0  # the contact moved it by a few deviations, not 200
    assert np.abs(r[2000:2200, 1] - base[2000:2200, 1]).min() > 150.0


def test_zurlo_and_iskandar_conform_on_both_robots():
    for robot in ("planar3", "iiwa"):
        check_estimator(make("zurlo"), robot=robot)
        check_estimator(make("iskandar"), robot=robot)
        check_estimator(make("momentum", torque="tau_j"), robot=robot)


def test_planar_cpf_finds_a_link3_contact_and_refuses_an_undetermined_one():
    model = Planar3Model.from_params(RobotParams(), source="exact")
    for seed, link in ((1, 3), (3, 2)):
        scenario = random_scenario(np.random.default_rng(seed), link=link)
        log = simulate(scenario, np.random.default_rng(seed + 5))
        est = make("zurlo").reset(model, log.dt)
        out = est.run(log)
        base = est.detection_baseline(out)
        thr = calibrate_thresholds((out - base)[:300], DetectorConfig())
        event = analyze(out, log.q, model, log.t, thr, kind=est.output, config=StageConfig(localization="cpf"),
                        delay_s=est.residual_delay(), baseline=base)[0]
        assert event.method == "cpf" and event.link == link
        if link == 3:
            assert event.status == "identified" and abs(event.d_c - scenario.impacts[0].d) < 0.01
        else:
            assert event.status == "ambiguous" and "not determined" in event.reason


# ------------------------------------------------------------------------------------ two contacts
def test_two_contact_scenarios_overlap_on_different_links():
    for robot, first, pool in (("planar3", 3, (1, 2)), ("iiwa", 7, (2, 3, 4, 5, 6))):
        spec = get_robot(robot)
        for seed in range(5):
            scenario = two_contact_scenario(np.random.default_rng(seed), spec, second_links=pool,
                                            profiles=("rectangular", "ramp"))
            a, b = scenario.impacts
            assert a.link != b.link and b.link in pool + (first,) and a.link >= 3
            assert b.t_start >= a.t_start and b.t_start < a.t_start + a.duration  # overlapping


def test_two_contact_sets_parse_strictly():
    from impactid.comparison.scenarios import ConfigError, parse_config

    text = """
[[set]]
name = "two"
robot = "iiwa"
contacts = 2
links = [7]
second_links = [4, 5]
estimators = ["momentum", { id = "zurlo", models = ["friction"] }]
"""
    s = parse_config(text, "t")[0]
    assert s.contacts == 2 and s.second_links == (4, 5)
    assert [label for _, _, label in s.labels()] == ["momentum", "zurlo · friction identified"]
    assert s.variants == ("nominal", "friction")
    for bad, needle in ((text.replace("contacts = 2", "contacts = 3"), "'contacts'"),
                        (text.replace("contacts = 2\n", ""), "second_links"),
                        (text.replace('models = ["friction"]', 'models = ["exact"]'), "'models'"),
                        (text.replace("second_links = [4, 5]", "second_links = [7]"), "two different links")):
        with pytest.raises(ConfigError, match=needle):
            parse_config(bad, "t")


def test_a_two_contact_set_runs_every_estimator_and_scores_both_contacts(tmp_path):
    """A tiny planar two-contact benchmark end to end: every estimator reports, Iskandar's force beyond its
    sensor is measured, the report carries the two-contact table and Table 3 its row."""
    from impactid.api import bench
    from impactid.comparison.scenarios import parse_config

    text = """
[[set]]
name = "two"
robot = "planar3"
sensors = "redundant"
contacts = 2
links = [3]
second_links = [1, 2]
impact_runs = 2
free_runs = 1
free_run_s = 3.0
calibration_runs = 2
force_range_n = [150.0, 250.0]
models = ["nominal"]
estimators = ["momentum", "base-wrench", "iskandar", "energy"]
"""
    results = bench(tmp_path / "out", sets=parse_config(text, "t"), seed=0, workers=1, progress=False)
    sc = results["scenarios"]["two"]
    for label in ("momentum", "base-wrench", "iskandar", "energy"):
        tc = sc["estimators"][label]["two_contact"]
        assert tc["runs"] == 2 and sum(tc["counts"].values()) == 2
    assert all(r["contacts_truth"][0]["beyond_sensor"] for r in sc["records"]["iskandar"])
    report = (tmp_path / "out" / "report.md").read_text()
    assert "| iskandar |" in report and "both isolated (both isolable)" in report
    assert "| Two contacts, measured |" in (tmp_path / "out" / "table3.md").read_text()
