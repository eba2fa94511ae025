"""URDF robots (Panda, iiwa, UR5): the Pinocchio model against PyBullet, the oracle, detection, isolation,
3-D localization and its statuses.  Lean: a few runs per case (the bench measures rates at scale)."""

import dataclasses
import json

import numpy as np
import pytest

from impactid.estimators import make
from impactid.io.log import Log
from impactid.identification import analyze, calibrate_thresholds, identify_log
from impactid.identification.detect import DetectorConfig
from impactid.model import nominal_model
from impactid.plant import free_scenario, random_scenario, simulate
from impactid.plant.scenario import two_contact_scenario
from impactid.plant.sim import BulletRobot
from impactid.robots import get_robot

ROBOTS = ("panda", "iiwa", "ur5")


@pytest.mark.parametrize("robot", ROBOTS)
def test_model_equals_pybullet_at_200_random_states(robot):
    spec = get_robot(robot)
    model = nominal_model(spec)
    lower, upper = spec.limits()
    rng = np.random.default_rng(0)
    q = rng.uniform(np.maximum(lower, -3), np.minimum(upper, 3), (200, spec.n_joints))
    qd, qdd = rng.uniform(-2, 2, q.shape), rng.uniform(-5, 5, q.shape)
    with BulletRobot(spec.plant_urdf()) as bullet:
        m_pb = np.array([bullet.mass_matrix(x) for x in q])
        id_pb = np.array([bullet.inverse_dynamics(a, b, c) for a, b, c in zip(q, qd, qdd)])
        g_pb = np.array([bullet.inverse_dynamics(a, np.zeros_like(a), np.zeros_like(a)) for a in q])
        link = spec.n_joints
        local = np.array([0.01, -0.02, 0.03])
        jac = [bullet.jacobian(x, link, local)[0] for x in q[:20]]
    assert np.abs(model.mass_matrix(q) - m_pb).max() <= 1e-9
    assert np.abs(model.inverse_dynamics(q, qd, qdd) - id_pb).max() <= 1e-9
    assert np.abs(model.gravity_torque(q) - g_pb).max() <= 1e-9
    for x, j in zip(q[:20], jac):  # PyBullet's Jacobian carries ~4e-8 of its own rounding
        np.testing.assert_allclose(model.point_jacobian(x, link, model.world_point(x, link, local)), j, atol=1e-7)


def _run(robot, link, seed, sensors="ideal", force=(50.0, 50.0)):
    rng_s, rng_n = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, link or 0, 11]).spawn(2))
    return simulate(random_scenario(rng_s, link=link, sensors=sensors, robot=robot, force_range=force), rng_n).resampled()


@pytest.mark.parametrize("robot", ROBOTS)
def test_oracle_residual_and_logged_torque_on_ideal_logs(robot):
    model = nominal_model(robot)
    free = _run(robot, None, 0)
    residual = make("direct").reset(model, free.dt).run(free.readonly())
    assert np.abs(residual).max() <= 1e-6
    hit = _run(robot, get_robot(robot).n_joints, 1, force=(100.0, 100.0))
    contact = np.flatnonzero(hit.contact_link > 0)
    assert contact.size > 50
    for k in contact[::25]:
        j = model.point_jacobian(hit.q[k], int(hit.contact_link[k]), hit.contact_point[k])
        assert np.abs(j.T @ hit.force[k] - hit.tau_ext[k]).max() <= 1e-9
    residual = make("direct").reset(model, hit.dt).run(hit.readonly())
    assert np.abs(residual - hit.tau_ext).max() <= 1e-6


def _thresholds(robot, model, sensors, estimator="momentum", runs=3):
    """Thresholds from collision-free runs of 20 s (the bench's rule: margin x the largest residual)."""
    logs = [simulate(free_scenario(np.random.default_rng([s, 5]), robot=robot, sensors=sensors, duration=20.0),
                     np.random.default_rng([s, 6])).resampled() for s in range(runs)]
    res = [make(estimator).reset(model, lg.dt).run(lg.readonly()) for lg in logs]
    return calibrate_thresholds(res, DetectorConfig())


@pytest.fixture(scope="module")
def iiwa_nominal():
    return nominal_model("iiwa").perturbed(np.random.default_rng(3))


@pytest.mark.parametrize("sensors", ["ideal", "realistic"])
def test_no_false_alarm_over_a_minute_of_motion(sensors, iiwa_nominal):
    thr = _thresholds("iiwa", iiwa_nominal, sensors)
    log = simulate(free_scenario(np.random.default_rng(99), robot="iiwa", sensors=sensors, duration=60.5),
                   np.random.default_rng(98)).resampled()
    result = identify_log(log, make("momentum"), iiwa_nominal, thresholds=thr)
    assert log.t[-1] >= 60.0 and result.collisions == []


def test_50_newton_impacts_on_every_link_are_detected_and_isolated_as_far_as_their_torques_show(iiwa_nominal):
    """Per link of the iiwa (three 50 N impacts each): a contact on link k leaves joints k+1.. without torque,
    so what it shows is its settled |tau_ext| per joint against the thresholds.  Nothing is detected before
    the contact; every contact whose torque exceeds a threshold on some joint is detected; the isolated link
    is never beyond the contact's and never before the last joint whose torque exceeds its threshold (so a
    contact that exceeds on its own joint is isolated exactly).  Measured: every link has a detectable
    contact and links 1-6 an isolable one; link 7's own joint sees < 1 N m from 50 N (no isolable run)."""
    thr = _thresholds("iiwa", iiwa_nominal, "ideal")
    per_link = {}
    for link in range(1, 8):
        counts = dict(detectable=0, detected=0, isolable=0, isolated=0)
        for seed in range(3):
            log = _run("iiwa", link, seed)
            on = log.contact_link == link
            settled = np.median(np.abs(log.tau_ext[on]), axis=0)
            assert np.all(np.abs(log.tau_ext[on, link:]) <= 1e-9)  # the physics the isolation rule rests on
            est = make("momentum").reset(iiwa_nominal, log.dt)
            r = est.run(log.without_truth().readonly())
            events = analyze(r, log.q, iiwa_nominal, log.t, thr, delay_s=est.residual_delay())
            start = log.t[np.flatnonzero(on)[0]]
            hit = next((e for e in events if start <= e.t_detect <= start + 0.8), None)
            assert not [e for e in events if e.t_detect < start], (link, seed)  # nothing before the contact
            above = np.flatnonzero(settled > thr)
            if above.size:
                counts["detectable"] += 1
                assert hit is not None, (link, seed, settled / thr)
                counts["detected"] += 1
                assert above[-1] + 1 <= hit.link <= link, (link, seed, hit.link, settled / thr)
                if above[-1] + 1 == link:
                    counts["isolable"] += 1
                    counts["isolated"] += hit.link == link
        per_link[link] = counts
    assert all(c["detectable"] >= 1 for c in per_link.values()), per_link
    assert all(per_link[k]["isolable"] >= 1 for k in range(1, 7)) and per_link[7]["isolable"] == 0, per_link
    assert all(c["isolated"] == c["isolable"] for c in per_link.values()), per_link


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_line_of_action_is_exact_on_ideal_data_with_the_exact_model(robot):
    model = nominal_model(robot)
    claims = 0
    for seed in range(4):
        log = _run(robot, 7, seed, force=(100.0, 250.0))
        result = identify_log(log, make("direct"), model, thresholds=np.ones(7))
        event = result.first
        own = np.median(np.abs(log.tau_ext[log.contact_link == 7, 6]))
        assert event.detected and (event.link == 7 or own <= 1.0)  # a push through joint 7's axis is not isolable
        if event.status != "identified":
            assert event.reason  # a status and a reason, never a silent guess
            continue
        claims += 1
        k = event.point_sample
        assert event.method == "line of action"
        assert np.linalg.norm(event.point - log.contact_point[k]) <= 1e-3
        a, b = event.window
        f_true = np.median(log.force[a:b], axis=0)  # what the event describes: its window (as the bench scores)
        assert abs(event.magnitude - np.linalg.norm(f_true)) <= 0.005 * np.linalg.norm(f_true)
        cos = event.force @ f_true / (np.linalg.norm(event.force) * np.linalg.norm(f_true))
        assert np.degrees(np.arccos(min(cos, 1.0))) <= 0.5
    assert claims >= 2


def test_two_simultaneous_contacts_are_never_one_confident_point():
    """Contacts on links 7 and 4 at once: one event, flagged ambiguous because no single contact explains the
    residual (never an empty answer, never one confident point).  The control: the link-7 contact alone, on the
    same motion, is identified at its true point where the window determines it (at least one seed; otherwise
    the stage names the rival that explains it alike), so the flag comes from the second contact."""
    from dataclasses import replace

    spec = get_robot("iiwa")
    model = nominal_model(spec)
    controls = 0
    for seed in range(3):
        rng = np.random.default_rng([seed, 77])
        scenario = two_contact_scenario(rng, spec, links=(7, 4), force_range=(80.0, 150.0))
        log = simulate(scenario, np.random.default_rng([seed, 78]))
        result = identify_log(log, make("direct"), model, thresholds=np.ones(7))
        assert len(result.collisions) == 1, (seed, result.collisions)
        event = result.collisions[0]
        # no confident point: flagged as more than one contact, or the window does not determine a single one
        assert event.status in ("ambiguous", "isolated") and event.point is None, (seed, event.status, event.reason)
        assert "more than one contact" in event.reason or "not determined" in event.reason, (seed, event.reason)
        settled = np.median(np.abs(log.tau_ext[log.contact_link > 0]), axis=0)
        # on the last link the two contacts load, or a later one whose point explains the settled window best
        assert event.link >= np.flatnonzero(settled > 1.0)[-1] + 1, (seed, event.link)
        alone = replace(scenario, impacts=scenario.impacts[:1])
        assert alone.impacts[0].link == 7
        single = simulate(alone, np.random.default_rng([seed, 78]))
        claimed = identify_log(single, make("direct"), model, thresholds=np.ones(7)).collisions
        assert len(claimed) == 1, (seed, [(e.status, e.reason) for e in claimed])
        if claimed[0].status != "identified":  # a rival that explains the window alike: said, and no point
            assert claimed[0].point is None and "explains the window as well" in claimed[0].reason, claimed[0].reason
            continue
        controls += 1
        k = claimed[0].point_sample
        rot, origin = model.link_pose(single.q[k], 7)
        assert np.linalg.norm(claimed[0].point - (origin + rot @ np.asarray(alone.impacts[0].point))) <= 1e-3
    assert controls >= 1  # the branch that checks a claimed point ran


def test_identify_json_per_event_fields_on_a_urdf_robot(tmp_path, capsys):
    from impactid.cli import main

    path = tmp_path / "iiwa.csv"
    _run("iiwa", 7, 0, force=(150.0, 150.0)).save(path)
    assert main(["identify", str(path), "--robot", "iiwa", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["robot"] == "iiwa" and data["n_events"] == 1
    event = data["events"][0]
    for key in ("link", "point", "force", "magnitude", "method", "spread_m", "status", "reason", "t_detect"):
        assert key in event, key
    # the values, against the log's truth (momentum observer, thresholds from the first 0.25 s): a 150 N push
    # on link 7, found within the observer's lag, at the point and with the force the window describes
    log = Log.load(path)
    on = np.flatnonzero(log.contact_link == 7)
    assert event["link"] == 7 and log.t[on[0]] <= event["t_detect"] <= log.t[on[0]] + 0.05, event
    if event["status"] != "identified":
        # the stage claims no point the window does not determine: it says so, and why (here a second point on
        # link 7, 4.7 cm away, explains the window as well; the bench's view from the truth finds one too)
        assert event["status"] == "isolated" and event["determinable"] is False and event["determinability_reason"], event
        return
    a, b = (int(np.searchsorted(log.t, x - 0.5 * log.dt)) for x in event["describes_s"])
    f_true = np.median(log.force[a:b], axis=0)
    force = np.asarray(event["force"])
    assert abs(event["magnitude"] - np.linalg.norm(f_true)) <= 0.05 * np.linalg.norm(f_true)
    assert np.degrees(np.arccos(force @ f_true / (np.linalg.norm(force) * np.linalg.norm(f_true)))) <= 5.0
    assert np.linalg.norm(np.asarray(event["point"]) - log.contact_point[event["point_sample"]]) <= 0.03
    assert 0 <= event["spread_m"] <= 0.03
