import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from impactid.estimators import make
from impactid.identification import DetectorConfig, Prior, StageConfig, analyze, calibrate_thresholds, detect, identify_log
from impactid.identification import planar as solve
from impactid.identification.stage import no_event
from impactid.model import Planar3Model
from impactid.plant import random_scenario, simulate
from impactid.robots.planar_arm import RobotParams

from conftest import DRIVE, simulated, with_plant

MODEL = Planar3Model.from_params(RobotParams())
LENGTHS = np.asarray(MODEL.lengths)

angles = st.floats(-np.pi, np.pi, allow_nan=False)
forces = st.floats(5.0, 400.0)


def _first(residual, q, thresholds, **kw):
    """The stage's first event on a 1 kHz residual (or the 'none' event)."""
    events = analyze(residual, q, MODEL, np.arange(len(q)) * 1e-3, thresholds, **kw)
    return events[0] if events else no_event(np.asarray(thresholds))


def _synthetic_residual(q, link, d, force, n=400, start=100, stop=300):
    """A rectangular contact at a fixed pose: residual exactly J_c^T F between start and stop."""
    tau = MODEL.contact_jacobian(q, link, d).T @ np.array([force[0], 0.0, force[1]])
    r = np.zeros((n, 3))
    r[start:stop] = tau
    return r, np.tile(q, (n, 1))


@settings(max_examples=200, deadline=None)
@given(q1=angles, q2=angles, q3=angles, d=st.floats(0.0, 0.4), mag=forces, angle=angles)
def test_eq9_inverts_synthetic_link3_residuals_exactly(q1, q2, q3, d, mag, angle):
    q = np.array([q1, q2, q3])
    f = mag * np.array([np.cos(angle), np.sin(angle)])
    phi3 = q.sum()
    normal_share = abs(-np.sin(phi3) * f[0] + np.cos(phi3) * f[1]) / mag
    residual, qs = _synthetic_residual(q, 3, d, f)
    event = _first(residual, qs, np.full(3, 0.5))
    tau = residual[150]
    if np.abs(tau).max() <= 0.5:
        assert not event.detected and event.status == "none"
        return
    assume(np.abs(tau[2]) > 0.5)  # the paper's rule needs joint 3 above threshold to say "link 3"
    assert event.detected and event.link == 3
    if abs(np.sin(q2)) < 0.1:
        # links 1 and 2 aligned: refused, never a confident number
        assert event.status == "unidentifiable" and "singular" in event.reason and event.force is None
        return
    if normal_share < 0.1:
        assert event.status == "unidentifiable" and "unobservable" in event.reason and event.d_c is None
        return
    assert event.status == "identified"
    np.testing.assert_allclose(event.force[[0, 2]], f, atol=1e-9 * max(1.0, mag) / min(1.0, abs(np.sin(q2))))
    assert abs(event.d_c - d) < 1e-9 / (normal_share * min(1.0, abs(np.sin(q2))))
    assert event.d_c_on_link


def test_error_bars_match_a_monte_carlo_of_biased_residuals():
    """sigma per channel, as a bias over the window: the reported std equals the spread of solutions over
    200 randomly biased residuals (an independent check of the first-order propagation)."""
    q = np.array([0.3, 1.1, -0.4])
    f = 150.0 * np.array([np.cos(-2.0), np.sin(-2.0)])
    residual, qs = _synthetic_residual(q, 3, 0.2, f)
    plain = _first(residual, qs, np.full(3, 0.5))
    assert plain.status == "identified" and plain.magnitude_std is None and plain.d_c_std is None
    sigma = np.array([0.05, 0.03, 0.02])
    event = _first(residual, qs, np.full(3, 0.5), residual_std=sigma)
    rng = np.random.default_rng(0)
    draws = []
    for _ in range(200):
        biased = residual.copy()
        biased[100:300] += sigma * rng.standard_normal(3)
        e = _first(biased, qs, np.full(3, 0.5))
        draws.append((e.magnitude, e.angle_deg, e.d_c))
    spread = np.std(draws, axis=0)
    # 200 draws estimate a standard deviation to about 5 %
    np.testing.assert_allclose([event.magnitude_std, event.angle_std_deg, event.d_c_std], spread, rtol=0.2)
    with pytest.raises(ValueError, match="residual_std"):
        _first(residual, qs, np.full(3, 0.5), residual_std=np.ones(2))


@settings(max_examples=100, deadline=None)
@given(q1=angles, q2=st.floats(0.3, 2.8), q3=angles, link=st.sampled_from([2, 3]), frac=st.floats(0.1, 1.0), mag=forces, angle=angles)
def test_known_point_prior_inverts_eq4(q1, q2, q3, link, frac, mag, angle):
    q = np.array([[q1, q2, q3]])
    d = frac * LENGTHS[link - 1]
    f = mag * np.array([np.cos(angle), np.sin(angle)])
    tau = (MODEL.contact_jacobian(q[0], link, d).T @ np.array([f[0], 0, f[1]]))[None]
    sol = solve.known_point(q, tau, LENGTHS, link, d)
    assert sol.conditioning[0] > 0
    np.testing.assert_allclose(sol.force[0], f, atol=1e-8 * mag / (frac * np.sin(q2)) + 1e-9)


def test_link1_with_one_prior_is_refused_as_rank_deficient():
    q = np.array([0.3, 1.0, -0.4])
    residual, qs = _synthetic_residual(q, 1, 0.5, (30.0, 80.0))
    event = _first(residual, qs, np.full(3, 0.5), prior=Prior(d=0.5))
    assert event.link == 1 and event.status == "unidentifiable" and "rank-deficient" in event.reason
    both = _first(residual, qs, np.full(3, 0.5), prior=Prior(d=0.5, angle_deg=np.degrees(np.arctan2(80, 30))))
    assert both.status == "identified" and abs(both.magnitude - np.hypot(30, 80)) < 1e-9


def test_link2_needs_a_prior_and_says_which_it_used():
    q = np.array([0.3, 1.0, -0.4])
    phi2 = q[0] + q[1]
    normal = np.array([-np.sin(phi2), np.cos(phi2)])
    residual, qs = _synthetic_residual(q, 2, 0.25, 90.0 * normal)
    plain = _first(residual, qs, np.full(3, 0.5))
    assert plain.link == 2 and plain.status == "isolated" and plain.force is None and "underdetermined" in plain.reason
    with_normal = _first(residual, qs, np.full(3, 0.5), prior=Prior(normal=True))
    assert with_normal.status == "identified" and with_normal.prior == "force normal to the link"
    assert abs(with_normal.magnitude - 90.0) < 1e-9 and abs(with_normal.d_c - 0.25) < 1e-12
    with_point = _first(residual, qs, np.full(3, 0.5), prior=Prior(d=0.25))
    assert with_point.status == "identified" and abs(with_point.magnitude - 90.0) < 1e-9


def test_contact_point_outside_the_link_is_flagged_and_far_outside_refused():
    """Just past the tip (within the link's end, OFF_LINK_M) the point is claimed and flagged; 15 cm past a 0.4 m
    link no single contact on it explains the torques: ambiguous, no point, the reason says where it would lie."""
    from impactid.identification.planar import OFF_LINK_M

    q = np.array([0.3, 1.0, -0.4])
    residual, qs = _synthetic_residual(q, 3, 0.4 + 0.5 * OFF_LINK_M, (0.0, 100.0))
    event = _first(residual, qs, np.full(3, 0.5))
    assert event.status == "identified" and event.d_c_on_link is False and "outside link 3" in event.reason
    residual, qs = _synthetic_residual(q, 3, 0.55, (0.0, 100.0))
    event = _first(residual, qs, np.full(3, 0.5))
    assert event.status == "ambiguous" and event.point is None and event.d_c is None
    assert "no single contact on link 3" in event.reason and "0.550 m" in event.reason


def test_a_force_alone_above_threshold_claims_no_point():
    """A base-wrench residual whose joint torques all stay below their thresholds while its force channels cross
    them: the link falls back to 1, but the torques that would place the point are noise, so no point is claimed
    (the measured force is kept); the same contact with torques above threshold is identified."""
    q = np.array([0.3, 1.0, -0.4])
    phi1 = q[0]
    force = 60.0 * np.array([-np.sin(phi1), np.cos(phi1)])
    torques, qs = _synthetic_residual(q, 1, 0.3, force)
    forces = np.zeros((len(qs), 3))
    forces[100:300] = [force[0], 0.0, force[1]]
    residual = np.column_stack([torques, forces])
    quiet = _first(residual, qs, np.array([50.0, 50.0, 50.0, 5.0, 5.0, 5.0]), kind="joint_torque_and_force")
    assert quiet.link == 1 and quiet.status == "isolated" and quiet.point is None and quiet.d_c is None
    assert "no joint's torque is settled above its threshold" in quiet.reason
    loud = _first(residual, qs, np.array([5.0, 5.0, 5.0, 5.0, 5.0, 5.0]), kind="joint_torque_and_force")
    assert loud.link == 1 and loud.status == "identified" and abs(loud.d_c - 0.3) < 1e-9


# ------------------------------------------------------------------------------- detection
def test_single_noisy_sample_is_not_a_collision():
    r = np.zeros((500, 3))
    r[200] = [10.0, 0, 0]
    cfg = DetectorConfig()
    assert detect(r, np.ones(3), 1e-3, cfg) == []
    r[300:310] = [0, 5.0, 0]
    found = detect(r, np.ones(3), 1e-3, cfg)
    assert len(found) == 1 and found[0].start == 300
    r[380:400] = [0, 0, 3.0]
    found = detect(r, np.ones(3), 1e-3, cfg)
    assert [f.start for f in found] == [300, 380]


def test_thresholds_have_margin_and_floor():
    free = np.array([[0.1, -2.0, 0.01], [-0.3, 1.0, 0.02]])
    thr = calibrate_thresholds([free], DetectorConfig(margin=2.0, floor=0.5))
    np.testing.assert_allclose(thr, [0.6, 4.0, 0.5])
    with pytest.raises(ValueError, match="at least one"):
        calibrate_thresholds([], DetectorConfig())


def _truth_in_window(log, event):
    a, b = event.window
    f = np.median(log.force[a:b], axis=0)
    return np.linalg.norm(f), np.degrees(np.arctan2(f[2], f[0])), float(np.median(log.contact_d[a:b]))


def _check_accuracy(log, event, rel, abs_n, deg, metres):
    assert event.status == "identified" and event.link == 3, event
    mag, angle, d = _truth_in_window(log, event)
    assert abs(event.magnitude - mag) <= abs_n + rel * mag, (event.magnitude, mag)
    assert abs(event.angle_deg - angle) <= deg
    assert abs(event.d_c - d) <= metres


@pytest.mark.parametrize("seed", range(6))
def test_ideal_logs_exact_model_direct_identifies_every_profile(seed):
    log = simulated(seed)
    event = identify_log(log, make("direct"), MODEL).first
    _check_accuracy(log, event, 0.01, 0.5, 0.5, 0.005)


@pytest.mark.parametrize("seed", range(4))
def test_ideal_logs_exact_model_momentum_settled_on_rectangular_impacts(seed):
    scen = random_scenario(np.random.default_rng(seed), profiles=("rectangular",))
    log = simulate(scen, np.random.default_rng(0))
    event = identify_log(log, make("momentum"), MODEL).first
    _check_accuracy(log, event, 0.01, 0.5, 0.5, 0.005)


@pytest.fixture(scope="module")
def realistic_rectangular():
    runs = []
    for seed in range(6):
        scen = with_plant(random_scenario(np.random.default_rng(seed), profiles=("rectangular",)), DRIVE)
        runs.append(simulate(scen, np.random.default_rng(100 + seed)))
    return runs


@pytest.mark.parametrize("name", ["momentum", "kalman"])
def test_drive_effects_logs_identified_within_the_friction_floor(name, realistic_rectangular):
    # the test plant's static (Stribeck) friction holds part of a push that stops the arm: up to 8.5 %
    # of |F| with the rigid-body model (3 % without that friction; tests of the plant measure both)
    for log in realistic_rectangular:
        event = identify_log(log, make(name), MODEL).first
        _check_accuracy(log, event, 0.10, 0.0, 4.0, 0.03)


@pytest.mark.parametrize("sensors", ["ideal", "realistic"])
@pytest.mark.parametrize("name", ["direct", "momentum", "kalman", "energy", "base-wrench"])
def test_collision_free_logs_give_no_detection(sensors, name):
    thresholds = None
    if sensors == "realistic":
        # friction (static, Stribeck, load-dependent) shows only in motion: thresholds from 0.25 s at rest
        # cannot cover it, so they come from other collision-free runs, as the bench's do
        free = [make(name).reset(MODEL, 1e-3).run(simulated(s, None, sensors)) for s in (23, 24, 25)]
        thresholds = calibrate_thresholds(free, DetectorConfig())
    for seed in (20, 21, 22):
        log = simulated(seed, None, sensors)
        result = identify_log(log, make(name), MODEL, thresholds=thresholds)
        assert result.events == [] and result.first.status == "none", (seed, result.events)


def test_link2_impact_is_isolated_not_claimed_identified():
    for seed in (4, 5):
        log = simulated(seed, 2)
        event = identify_log(log, make("momentum"), MODEL).first
        assert event.link == 2 and event.status == "isolated" and event.force is None


@pytest.mark.parametrize("link", [1, 2])
@pytest.mark.parametrize("sensors", ["ideal", "drive"])
def test_base_wrench_identifies_links_1_and_2(link, sensors):
    for seed in range(3):
        scen = random_scenario(np.random.default_rng(seed), link=link, profiles=("rectangular",))
        scen = with_plant(scen, DRIVE) if sensors == "drive" else scen
        log = simulate(scen, np.random.default_rng(100 + seed))
        event = identify_log(log, make("base-wrench"), MODEL).first
        assert event.status == "identified" and event.link == link, event
        mag, angle, d = _truth_in_window(log, event)
        assert abs(event.magnitude - mag) <= 0.01 * mag and abs(event.angle_deg - angle) <= 0.5
        assert abs(event.d_c - d) <= 0.03


def test_stage_refuses_mismatched_inputs():
    t = np.arange(10) * 1e-3
    with pytest.raises(ValueError, match="does not match"):
        analyze(np.zeros((10, 3)), np.zeros((9, 3)), MODEL, t, np.ones(3))
    with pytest.raises(ValueError, match="non-finite"):
        analyze(np.full((10, 3), np.nan), np.zeros((10, 3)), MODEL, t, np.ones(3))


# ------------------------------------------------------------------------------------- CLI
def run_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "impactid", *args], capture_output=True, text=True)
    return proc.returncode, proc.stdout, proc.stderr


def test_a_threshold_band_gives_error_bars_that_follow_the_motion():
    """With a band of thresholds, identify_log propagates the band's error level along the window (its
    envelope / 2.58), the same as giving that level by hand; a band twice as wide in motion gives wider
    bars on a moving arm."""
    from impactid.tuning import ThresholdBand

    log = simulated(5, 3, "realistic")
    slow = ThresholdBand(base=np.full(3, 0.3), speed=np.full(3, 0.2), accel=np.zeros(3), level=np.full(3, 5.0), floor=1.0)
    fast = ThresholdBand(base=np.full(3, 0.3), speed=np.full(3, 0.6), accel=np.zeros(3), level=np.full(3, 5.0), floor=1.0)
    a = identify_log(log, make("momentum"), MODEL, thresholds=slow).events[0]
    # the level by hand, from the band's definition (no acceleration term here): (base + speed |q_dot|) / z_0.995
    speed = np.sqrt(np.sum(log.qd**2, axis=1))
    by_hand = (0.3 + 0.2 * speed)[:, None] * np.ones(3) / 2.5758293035489004
    b = identify_log(log, make("momentum"), MODEL, thresholds=slow, residual_std=by_hand).events[0]
    assert a.status == "identified" and a.magnitude_std > 0.01 and a.angle_std_deg > 0.01
    assert a.magnitude_std == pytest.approx(b.magnitude_std, rel=1e-6)
    assert a.angle_std_deg == pytest.approx(b.angle_std_deg, rel=1e-6) and a.d_c_std == pytest.approx(b.d_c_std, rel=1e-6)
    # the arm moves during the contact: the band's level there exceeds its level at rest, and so do the bars
    at_rest = identify_log(log, make("momentum"), MODEL, thresholds=slow, residual_std=np.full(3, 0.3 / 2.5758293035489004))
    assert at_rest.events[0].magnitude_std < a.magnitude_std
    c = identify_log(log, make("momentum"), MODEL, thresholds=slow,
                     residual_std=fast.error_level(log)).events[0]
    assert c.magnitude_std > a.magnitude_std


def test_identify_json_has_the_documented_fields(tmp_path):
    path = tmp_path / "run.csv"
    simulated(3).save(path)
    code, out, err = run_cli("identify", str(path), "--json", "--estimator", "direct")
    assert code == 0, err
    data = json.loads(out)
    for key in ("detected", "t_detect", "link", "status", "reason", "force", "magnitude", "angle_deg", "d_c", "thresholds",
                "method", "point", "n_events", "window_s", "describes_s", "events", "robot", "estimator"):
        assert key in data, key
    assert data["detected"] and data["link"] == 3 and data["status"] == "identified" and len(data["force"]) == 3
    assert data["n_events"] == len([e for e in data["events"] if e["status"] != "glitch"]) == 1
    assert data["events"][0]["t_detect"] == data["t_detect"]
    event = data["events"][0]
    # ideal sensors and the plant's own model: the threshold window's error level is rounding, and so are the
    # error bars (never a physical size, whatever this machine's rounding gives, 0.0 included)
    assert 0 <= event["magnitude_std"] <= 1e-6 * event["magnitude"] and 0 <= event["d_c_std"] <= 1e-6
    assert 0 <= event["angle_std_deg"] <= 1e-6
    code, out, _ = run_cli("identify", str(path))
    assert code == 0 and "1 collision event(s)" in out and "link 3" in out
    # noisy sensors: the error bars come from the threshold window's noise, at its scale
    noisy = tmp_path / "noisy.csv"
    simulated(3, sensors="drive").save(noisy)
    code, out, err = run_cli("identify", str(noisy), "--json", "--estimator", "direct")
    assert code == 0, err
    event = json.loads(out)["events"][0]
    assert event["status"] == "identified"
    assert 0.01 < event["magnitude_std"] < 0.5 * event["magnitude"] and 0.01 < event["angle_std_deg"] < 30
    assert 1e-4 < event["d_c_std"] < 0.2


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--estimator", "nope"], "unknown estimator 'nope'"),
        (["--estimator", "no_such_mod:Thing"], "cannot import 'no_such_mod'"),
        (["--threshold-window", "100"], "threshold window"),
        (["--threshold-window", "inf"], "--threshold-window must be a positive finite number"),
        (["--robot", "moon"], "unknown robot 'moon'"),
        (["--robot", "ur5"], "recorded on 'planar3', not on --robot 'ur5'"),
        (["--thresholds", "1,x"], "--thresholds"),
        (["--model", "/nonexistent.json"], "no such file"),
    ],
)
def test_identify_bad_input_one_line_exit_2(tmp_path, extra, needle):
    path = tmp_path / "run.csv"
    simulated(3).save(path)
    code, out, err = run_cli("identify", str(path), *extra)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_identify_bad_log_exit_2(tmp_path):
    path = tmp_path / "bad.csv"
    text = simulated(3).to_csv_bytes().decode().splitlines()
    parts = text[10].split(",")
    parts[1] = "nan"
    text[10] = ",".join(parts)
    path.write_text("\n".join(text) + "\n")
    code, out, err = run_cli("identify", str(path))
    assert code == 2 and "non-finite" in err and len(err.strip().splitlines()) == 1
