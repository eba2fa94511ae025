"""Calibration that works on a real robot: physically consistent links, a prior instead of refusals, per-joint
weights, friction forms, rotor inertia, exciting trajectories, real clocks, held-out validation (issue 26)."""

import dataclasses
import json

import numpy as np
import pytest

from impactid.calibration import CalibrationError, calibrate, free_motion_floor
from impactid.calibration import inertia as li
from impactid.model import JointFriction, nominal_model
from impactid.model.files import check_physical, joint_limits, model_from_dict
from impactid.plant import PlantPreset, SensorModel, excitation_scenario, free_scenario, simulate
from impactid.plant.sensors import Friction
from impactid.robots import get_robot

from conftest import call, streaming_matches_batch, with_plant
from test_realdata import DATA, needs_data


def _consistent(model):
    """Every link's pseudo-inertia positive definite and the inertia matrix positive definite at 2000 poses within
    the joint limits (independent of check_physical)."""
    if not model.planar:
        assert np.all(li.consistency_margin(model.parameters().reshape(-1, 10)) > 0)
    lower, upper = joint_limits(model)
    q = lower + (upper - lower) * np.random.default_rng(7).random((2000, model.n_joints))
    assert np.linalg.eigvalsh(model.mass_matrix(q)).min() > 0


# ------------------------------------------------------------------------------ log-Cholesky links
def test_log_cholesky_coordinates_give_only_consistent_links_and_an_exact_jacobian():
    rng = np.random.default_rng(0)
    theta = rng.normal(size=(50, 10))
    phi = li.to_parameters(theta)
    assert np.all(li.consistency_margin(phi) > 0)
    np.testing.assert_allclose(li.from_parameters(phi), theta, rtol=1e-9, atol=1e-9)
    step = 1e-6
    numeric = np.stack([(li.to_parameters(theta[:3] + step * e) - li.to_parameters(theta[:3] - step * e)) / (2 * step)
                        for e in np.eye(10)], axis=-1)
    np.testing.assert_allclose(li.jacobian(theta[:3]), numeric, rtol=1e-6, atol=1e-8)
    panda = nominal_model("panda").parameters().reshape(-1, 10)
    np.testing.assert_allclose(li.to_parameters(li.from_parameters(panda)), panda, atol=1e-12)
    bad = panda[0].copy()
    bad[4] = -1.0  # Ixx < 0: no mass distribution has it
    with pytest.raises(ValueError, match="not positive definite"):
        li.from_parameters(bad)


def test_the_loader_and_the_fit_share_one_check_over_the_joint_limits(monkeypatch):
    panda = nominal_model("panda")
    lower, upper = joint_limits(panda)
    np.testing.assert_allclose(lower, panda.position_limits[0])  # the URDF's limits, not [-pi, pi]
    assert upper[3] < 0  # the Panda's elbow never straightens
    seen = []
    import impactid.model.files as files

    original = files.check_physical
    monkeypatch.setattr(files, "check_physical", lambda m, *a, **k: (seen.append(m.source), original(m, *a, **k)))
    model_from_dict(panda.to_dict())
    log = simulate(excitation_scenario(np.random.default_rng(0), robot="planar3"), np.random.default_rng(1))
    calibrate([log.slice(0, 3000)], nominal_model("planar3"), fit="all")
    assert seen == ["nominal", "calibrated"]
    broken = panda.to_dict()
    first = next(iter(broken["parameters"]))
    broken["parameters"][first][4] = -1.0
    with pytest.raises(ValueError, match="central inertia is not positive definite|triangle"):
        model_from_dict(broken)


# ---------------------------------------------------------------------- every written model loads
ROBOTS = ["planar3", "panda", "iiwa", "ur5", "ur10"]


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_model_calibrate_writes_on_simulated_data_loads_and_is_physical(robot):
    spec = get_robot(robot)
    nominal = nominal_model(spec)
    log = simulate(excitation_scenario(np.random.default_rng(3), sensors="realistic", robot=spec, duration=4.0),
                   np.random.default_rng(4)).resampled()
    for fit in ("all", "friction"):
        result = calibrate([log], nominal, fit=fit)
        loaded = model_from_dict(json.loads(json.dumps(result.model.to_dict())), robot)
        check_physical(loaded)
        _consistent(loaded)
        np.testing.assert_allclose(loaded.mass_matrix(log.q[::50]), result.model.mass_matrix(log.q[::50]), rtol=1e-9)


@needs_data
@pytest.mark.parametrize("fit", ["all", "auto", "friction"])
def test_every_model_calibrate_writes_on_the_real_ur10_log_loads_and_is_physical(fit, tmp_path, capsys):
    out = tmp_path / "ur10.json"
    code, printed, err = call(capsys, "calibrate", str(DATA / "no_torque.csv"), "--columns", "ur10_ext_observer",
                              "--robot", "ur10", "--fit", fit, "--out", str(out))
    assert code == 0, err
    from impactid.io.model_files import load_model

    model = load_model(out, "ur10")
    _consistent(model)
    assert "base parameters" in printed or fit == "friction"
    code, printed, err = call(capsys, "identify", str(DATA / "ur-static.csv"), "--columns", "ur10_ext_observer",
                              "--robot", "ur10", "--model", str(out))
    assert code == 0, err


# -------------------------------------------------------------------------------- exact recovery
def test_a_noise_free_ur10_plant_gives_its_friction_and_rotor_inertia_exactly():
    """The realistic UR10 plant (Coulomb, viscous, reflected rotor inertia) with exact sensors at 1 kHz: the fit
    returns the plant's coefficients (the equations are exact for the semi-implicit plant), and the posterior
    interval of each is tiny and covers it."""
    from impactid.calibration.excitation import design_excitation
    from impactid.plant.presets import UR10_ARMATURE, UR10_COULOMB, UR10_VISCOUS

    spec = get_robot("ur10")
    design = design_excitation(spec, budget=150)
    scenario = excitation_scenario(np.random.default_rng(0), sensors="realistic", robot=spec, trajectory=design.trajectory)
    scenario = dataclasses.replace(scenario, sensors=SensorModel(torque_constant=scenario.sensors.torque_constant,
                                                                 measure_qdd=False))
    log = simulate(scenario, np.random.default_rng(1))
    nominal = nominal_model(spec)
    result = calibrate([log], nominal, fit="all")
    found = dict(zip(result.names, result.values))
    for prefix, truth in (("fv", UR10_VISCOUS), ("fc", UR10_COULOMB), ("arm", UR10_ARMATURE)):
        for j, value in enumerate(truth):
            if prefix == "arm" and j < 2:
                continue  # joints 1 and 2: only link k's inertia about joint k's axis moves with it (M_kk alone)
            assert found[f"{prefix}{j + 1}"] == pytest.approx(value, rel=1e-4), (prefix, j)
            lo, hi = result.interval(f"{prefix}{j + 1}")
            assert lo <= value <= hi and hi - lo < 1e-3 * value
    q = np.random.default_rng(5).uniform(-np.pi, np.pi, (30, 6))  # the plant's inertia matrix, rotors included
    np.testing.assert_allclose(result.model.mass_matrix(q), nominal.mass_matrix(q) + np.diag(UR10_ARMATURE), atol=1e-4)


def test_the_posterior_intervals_cover_the_realistic_plants_friction_and_the_floor_drops_threefold():
    """10 s of `impactid excite` motion on the realistic UR10 plant (its clock, currents, noise): at least 90 % of
    the friction and rotor-inertia coefficients lie within their 95 % posterior intervals (measured 17 of 18), and
    on a held-out free-motion run the calibrated model's error is at most a third of the nominal's on every joint
    (measured 0.02-0.05)."""
    from impactid.calibration.excitation import design_excitation
    from impactid.plant.presets import UR10_ARMATURE, UR10_COULOMB, UR10_VISCOUS

    spec = get_robot("ur10")
    design = design_excitation(spec, budget=300)
    log = simulate(excitation_scenario(np.random.default_rng(0), sensors="realistic", robot=spec,
                                       trajectory=design.trajectory), np.random.default_rng(1)).resampled()
    nominal = nominal_model(spec)
    result = calibrate([log], nominal, fit="auto")
    assert set(result.friction_forms) == {"coulomb"}  # the plant's form, chosen by held-out error
    inside, count = 0, 0
    for prefix, truth in (("fv", UR10_VISCOUS), ("fc", UR10_COULOMB), ("arm", UR10_ARMATURE)):
        for j, value in enumerate(truth):
            lo, hi = result.interval(f"{prefix}{j + 1}")
            inside += lo <= value <= hi
            count += 1
    assert inside >= 0.9 * count, (inside, count)
    test = simulate(free_scenario(np.random.default_rng(2), duration=6.0, sensors="realistic", robot=spec),
                    np.random.default_rng(3)).resampled()
    before = free_motion_floor(nominal, test, remove_bias=True)
    after = free_motion_floor(result.model, test, remove_bias=True)
    assert np.all(after <= before / 3), after / before


def test_the_panda_plants_sigmoid_friction_is_chosen_and_covered():
    """The realistic Panda plant carries Gaz et al.'s sigmoid friction on the link side: the held-out choice
    picks the sigmoid form on most joints and the posterior intervals cover the published phi1..phi3."""
    from impactid.calibration.excitation import design_excitation
    from impactid.plant.presets import GAZ_SIGMOID

    spec = get_robot("panda")
    design = design_excitation(spec, budget=200)
    log = simulate(excitation_scenario(np.random.default_rng(0), sensors="realistic", robot=spec,
                                       trajectory=design.trajectory), np.random.default_rng(1)).resampled()
    result = calibrate([log], nominal_model(spec), fit="auto")
    sigmoid = [j for j, f in enumerate(result.friction_forms) if f.startswith("sigmoid")]
    assert len(sigmoid) >= 5, result.friction_forms
    inside = sum(result.interval(f"phi{k + 1}_{j + 1}")[0] <= GAZ_SIGMOID[k][j] <= result.interval(f"phi{k + 1}_{j + 1}")[1]
                 for j in sigmoid for k in range(3))
    assert inside >= 0.9 * 3 * len(sigmoid)
    assert result.model.friction.sigmoid  # the estimators apply it


# ------------------------------------------------------------------------------ per-joint weights
def test_one_poorly_modelled_joint_does_not_hide_another_joints_friction():
    """A torque-sensed arm with a small Coulomb friction on its last joint; one joint carries 2 N m of unmodelled
    torque.  Weighted per joint, the small joint's friction keeps the standard error it has without the disturbance
    (pooled, it would grow with the disturbed joint's residual)."""
    n = 7
    sensors = SensorModel(name="t", encoder_bits=20, velocity_noise=2e-4, measure_qdd=False, torque_sensing="joint-torque",
                          torque_noise=0.02, torque_constant=(1.0,) * n)
    link = Friction((0.0,) * n, (0.0,) * 6 + (0.15,))
    preset = PlantPreset("t", sensors, Friction((0.0,) * n, (0.0,) * n), link)
    spec = get_robot("iiwa")
    log = simulate(with_plant(excitation_scenario(np.random.default_rng(0), robot=spec), preset), np.random.default_rng(1))
    disturbed = dataclasses.replace(log, tau_m=log.tau_m.copy())
    disturbed.tau_m[:, 1] += 2.0 * np.sin(2 * np.pi * 0.37 * log.t) * np.cos(2 * np.pi * 1.3 * log.t)
    nominal = nominal_model(spec)
    clean = calibrate([log], nominal, fit="all")
    noisy = calibrate([disturbed], nominal, fit="all")
    i = clean.names.index("fc7")
    assert noisy.joint_sigma_nm[1] > 20 * noisy.joint_sigma_nm[6]
    assert noisy.std_errors[i] < 1.5 * clean.std_errors[i]
    lo, hi = noisy.interval("fc7")
    assert lo <= 0.15 <= hi and hi - lo < 0.05


# ----------------------------------------------------------------------------------- refusals
def test_what_is_refused_is_named_by_its_real_cause():
    planar = nominal_model("planar3")
    rest = simulate(excitation_scenario(np.random.default_rng(0), robot="planar3"), np.random.default_rng(1))
    still = dataclasses.replace(rest, qd=np.zeros_like(rest.qd), q=np.repeat(rest.q[:1], rest.n_samples, axis=0))
    with pytest.raises(CalibrationError, match="no joint moves"):
        calibrate([still], planar)
    with pytest.raises(CalibrationError, match="too little collision-free data: 4 windows"):
        calibrate([rest.slice(0, 201)], planar)
    short = calibrate([rest.slice(0, 1500)], planar, fit="all")  # 1.5 s: nothing refused, what is missing is named
    assert "a1" in short.kept_nominal  # the data give a1 + joint 1's rotor inertia, not either alone
    check_physical(short.model)


# ------------------------------------------------------------------------ friction and armature
def test_estimators_apply_every_friction_form_and_the_rotor_inertia():
    """A URDF model with reflected rotor inertia and Stribeck, sigmoid and position-dependent friction: every
    estimator's batch run equals its streaming update; the model file keeps them; the momentum observer on a
    plant with exactly that rotor inertia and friction sees zero."""
    friction = JointFriction(viscous=(0.1,) * 7, coulomb=(0.2,) * 7, stribeck=(0.1,) * 7, stribeck_velocity=(0.05,) * 7,
                             sigmoid=((0.3,) * 7, (8.0,) * 7, (0.02,) * 7), position=((0.05,) * 7, (-0.03,) * 7))
    model = nominal_model("iiwa").with_armature([0.2, 0.2, 0.1, 0.1, 0.05, 0.05, 0.02]).with_friction(friction)
    back = model_from_dict(json.loads(json.dumps(model.to_dict())), "iiwa")
    assert back.armature == model.armature and back.friction == friction
    log = simulate(excitation_scenario(np.random.default_rng(0), robot="iiwa"), np.random.default_rng(1)).slice(0, 600)
    assert {"momentum", "kalman", "direct"} <= set(streaming_matches_batch(model, log, 200, 1e-8))
    q, qd, qdd = np.random.default_rng(1).normal(size=(3, 20, 7))
    tau = model.inverse_dynamics(q, qd, qdd)
    bare = nominal_model("iiwa").inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(tau - bare, np.asarray(model.armature) * qdd + friction.torque(qd, q), atol=1e-10)


# ----------------------------------------------------------------------------------- excite
def test_excite_writes_a_trajectory_inside_the_limits_at_rest_at_both_ends(tmp_path, capsys):
    from impactid.calibration.excitation import LIMITS, read_trajectory

    out = tmp_path / "traj.csv"
    code, printed, err = call(capsys, "excite", "--robot", "planar3", "--duration", "6", "--out", str(out), "--rate", "200")
    assert code == 0, err and "condition number" in printed
    rows = np.loadtxt(out, delimiter=",", skiprows=2)
    t, q, qd, qdd = rows[:, 0], rows[:, 1:4], rows[:, 4:7], rows[:, 7:10]
    assert t[0] == 0 and t[-1] == pytest.approx(6.0)
    np.testing.assert_allclose(qd[[0, -1]], 0, atol=1e-9)
    np.testing.assert_allclose(qdd[[0, -1]], 0, atol=1e-9)
    limits = LIMITS["planar3"]
    assert np.all(np.abs(qd) <= np.asarray(limits["velocity"]) + 1e-9)
    assert np.all(np.abs(qdd) <= np.asarray(limits["acceleration"]) + 1e-9)
    lo = np.asarray(limits["center"]) - np.asarray(limits["reach"])
    hi = np.asarray(limits["center"]) + np.asarray(limits["reach"])
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[5:-5], qd[5:-5], atol=0.02)  # consistent columns
    trajectory = read_trajectory(out)
    np.testing.assert_allclose(trajectory.evaluate(t)[0], q, atol=1e-12)
    log_path = tmp_path / "exc.csv"
    code, _, err = call(capsys, "simulate", "--scenario", "excitation", "--trajectory", str(out), "--out", str(log_path))
    assert code == 0, err
    code, _, err = call(capsys, "simulate", "--scenario", "free", "--trajectory", str(out), "--out", str(log_path))
    assert code == 2 and "--trajectory goes with --scenario excitation" in err


def test_the_designed_trajectory_excites_better_than_its_random_starts():
    from impactid.calibration.excitation import design_excitation

    design = design_excitation(get_robot("panda"), budget=150)
    assert design.condition_number < design.start_condition
    again = design_excitation(get_robot("panda"), budget=150)
    assert again.trajectory == design.trajectory  # seeded: the same trajectory


# ------------------------------------------------------------------------------- real clocks
def test_a_gap_beyond_the_tolerance_splits_the_log_into_segments(tmp_path, capsys):
    from impactid import api
    from impactid.io.log import Log

    log = simulate(excitation_scenario(np.random.default_rng(0), robot="planar3"), np.random.default_rng(1))
    t = log.t.copy()
    t[5000:] += 0.5  # half a second of nothing in the middle: 500 periods
    gapped = Log(t=t, q=log.q, qd=log.qd, tau_m=log.tau_m, meta={"robot": "planar3"})
    assert gapped.gaps == (5000,) and not gapped.uniform
    parts = gapped.segments()
    assert [p.n_samples for p in parts] == [5000, 5000] and parts[1].meta["segment"]["gap_before_s"] == pytest.approx(0.501)
    path = tmp_path / "gap.csv"
    gapped.save(path)
    run = api.open_log(path)
    assert len(run.parts) == 2 and "split into 2 segments" in run.note
    assert run.parts[1].t[0] == pytest.approx(t[5000])  # times on the log's own clock
    result = api.calibrate([run], fit="all")
    assert result.n_windows == 2 * 99  # both segments, 99 whole windows each
    code, printed, err = call(capsys, "identify", str(path), "--threshold-window", "4")  # a real log's thresholds: over its motion
    assert code == 0 and "split into 2 segments" in printed, err


# --------------------------------------------------------------------------- held-out validation
@needs_data
def test_calibrate_holdout_on_the_real_ur10_log_reports_floors_below_friction_only(tmp_path, capsys):
    """no_torque.csv, first half fitted, second half held out: the calibrated floor is below the friction-only
    floor of the README's real-UR10 table on joints 1-5 and ties it on joint 6, where the drive holds its static
    friction for the last 0.6 s at rest (no velocity-dependent friction model predicts it)."""
    friction_only = np.array([12.12, 14.38, 7.86, 3.45, 1.51, 2.02])
    out = tmp_path / "ur10.json"
    code, printed, err = call(capsys, "calibrate", str(DATA / "no_torque.csv"), "--columns", "ur10_ext_observer",
                              "--robot", "ur10", "--holdout", "0.5", "--out", str(out))
    assert code == 0, err
    assert "held-out floor per joint" in printed and "95 % interval" in printed
    doc = json.loads(out.read_text())["calibration"]
    floors = doc["validation"]["floor_p95_nm"]
    np.testing.assert_allclose(floors["nominal"], [42.26, 33.06, 16.72, 5.87, 4.63, 4.70], atol=0.01)
    calibrated = np.array(floors["calibrated"])
    assert np.all(calibrated[:5] < friction_only[:5]) and calibrated[5] < 1.02 * friction_only[5], calibrated
    for name in ("fc1", "fv1", "arm1"):
        lo, hi = doc["posterior"][name]["interval95"]
        assert lo < doc["posterior"][name]["value"] < hi
