import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from impactid.calibration import CalibrationError, calibrate, free_motion_floor
from impactid.estimators import make
from impactid.model import JointFriction, Planar3Model, lumped_parameters
from impactid.model.regressor import PARAMETER_NAMES, increment_regressor, regressor
from impactid.plant import Scenario, TrapezoidalTrajectory, excitation_scenario, simulate
from impactid.robots.planar_arm import RobotParams

from conftest import DRIVE, joint_torque_test_preset, simulated, streaming_matches_batch, with_plant

TRUE = RobotParams()


@pytest.fixture(scope="module")
def excitation():
    """10 s collision-free excitation runs of the plant: ideal, and on the drive-effects test plant."""
    ideal = excitation_scenario(np.random.default_rng(0))
    return {"ideal": simulate(ideal, np.random.default_rng(1)),
            "drive": simulate(with_plant(ideal, DRIVE), np.random.default_rng(1))}


@pytest.fixture(scope="module")
def nominal():
    return Planar3Model.from_params(TRUE.perturbed(np.random.default_rng(3)))


def test_regressor_equals_the_analytic_model_at_random_states():
    rng = np.random.default_rng(0)
    base = Planar3Model.from_params(TRUE.perturbed(rng))
    model = base.with_friction(JointFriction(viscous=(0.2, 0.1, 0.05), coulomb=(0.3, 0.2, 0.1)))
    q, qd, qdd = rng.uniform(-3, 3, (200, 3)), rng.uniform(-3, 3, (200, 3)), rng.uniform(-20, 20, (200, 3))
    phi = np.concatenate([model.theta_array, model.friction.viscous, model.friction.coulomb])
    tau = model.inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(regressor(q, qd, qdd) @ phi, tau, rtol=1e-12, atol=1e-12 * np.abs(tau).max())
    np.testing.assert_allclose(regressor(q, qd, qdd, friction=False) @ base.theta_array, base.inverse_dynamics(q, qd, qdd),
                               rtol=1e-12, atol=1e-12 * np.abs(tau).max())
    assert regressor(q[0], qd[0], qdd[0]).shape == (3, len(PARAMETER_NAMES))


def test_increment_rows_are_exact_on_the_plant(excitation):
    log = excitation["ideal"]
    rows = increment_regressor(log.q, log.qd, log.dt)
    phi = np.concatenate([lumped_parameters(TRUE), np.zeros(6)])
    np.testing.assert_allclose(rows @ phi, log.dt * log.tau_m[:-1], atol=1e-9)


def test_ten_seconds_of_ideal_data_give_the_true_parameters(excitation, nominal):
    result = calibrate([excitation["ideal"]], nominal)
    true = lumped_parameters(TRUE)
    np.testing.assert_allclose(result.model.theta_array, true, rtol=1e-6)
    np.testing.assert_allclose(result.model.lengths[:2], TRUE.lengths[:2], rtol=1e-9)
    assert result.model.lengths[2] == nominal.lengths[2] and result.model.source == "calibrated"
    assert result.total_mass_kg == pytest.approx(23.0, rel=1e-9)
    assert np.abs(result.model.friction.viscous).max() < 1e-9 and result.condition_number < 1000


def test_drive_effects_calibration_drops_the_free_motion_floor_but_not_to_zero(excitation, nominal):
    """The drive-effects test plant has friction outside the model class (Stribeck, load-dependent) and a filtered,
    delayed, drifting current: calibration lowers the floor pooled over eight held-out runs about 3x, and a floor
    remains.  What 10 s of motion cannot tell stays with the prior and is named: a1 (one with joint 1's rotor
    inertia) and l2 (the prior's +-5 mm are tighter than what the torques say)."""
    result = calibrate([excitation["drive"]], nominal, fit="auto")
    assert {"a1", "l2"} <= set(result.kept_nominal)
    assert abs(result.model.lengths[1] - nominal.lengths[1]) < 0.005
    before, after = [], []
    for seed in range(30, 38):
        held_out = simulated(seed, None, "drive")
        before.append(free_motion_floor(nominal, held_out))
        after.append(free_motion_floor(result.model, held_out))
    before, after = np.array(before), np.array(after)
    pooled = np.sqrt((before**2).sum() / (after**2).sum())
    per_run = np.linalg.norm(before, axis=1) / np.linalg.norm(after, axis=1)
    assert pooled >= 2.5 and per_run.min() >= 2.0, (pooled, per_run)
    assert after.mean(axis=0)[0] > 0.1  # the floor the model class cannot remove


def test_load_friction_and_the_torque_path_recovered_from_drive_effects_data(excitation, nominal):
    """The test plant's gears lose 0.5 % of the transmitted torque (plus Stribeck friction, a 300 Hz
    current filter one tick late, a drifting offset).  Told the drive's filter and delay, the fit undoes
    them and finds the load term (measured fl1 0.00499 +- 0.00014, fl2 0.00481 +- 0.00027, fl3 0.0049 +-
    0.0007 against 0.005); the held-out floor then drops 7.3x pooled against 3.2x without (measured), and a
    floor remains (0.12 / 0.05 / 0.02 N m)."""
    plain = calibrate([excitation["drive"]], nominal, fit="auto")
    full = calibrate([excitation["drive"]], nominal, fit="auto", load=True, torque_delay_s=0.001,
                     torque_bandwidth_hz=300.0)
    found = dict(zip(full.names, full.values))
    std = dict(zip(full.names, full.std_errors))
    for j in (1, 2):
        assert found[f"fl{j}"] == pytest.approx(0.005, abs=max(0.0008, 3 * std[f"fl{j}"])), (j, found[f"fl{j}"])
    assert full.model.friction.load_active and not plain.model.friction.load_active
    before, plain_after, full_after = [], [], []
    for seed in range(30, 36):
        held_out = simulated(seed, None, "drive")
        before.append(free_motion_floor(nominal, held_out))
        plain_after.append(free_motion_floor(plain.model, held_out))
        full_after.append(free_motion_floor(full.model, held_out))
    before, plain_after, full_after = map(np.array, (before, plain_after, full_after))
    assert np.sqrt((before**2).sum() / (full_after**2).sum()) > 1.3 * np.sqrt((before**2).sum() / (plain_after**2).sum())
    assert full_after.mean(axis=0)[0] > 0.02  # Stribeck, the current path, noise: still a floor
    with pytest.raises(CalibrationError, match="torque_bandwidth_hz"):
        calibrate([excitation["drive"]], nominal, torque_bandwidth_hz=-1.0)


def test_a_model_with_load_friction_takes_it_off_the_measured_torque(excitation, nominal):
    """run(), update() and the offline smoother see tau_m - load |tau_m| tanh(q_dot / s): the same residual
    as a load-free model on a log whose torque was corrected by hand; round trip through JSON."""
    friction = JointFriction(viscous=(0.2, 0.1, 0.05), coulomb=(0.3, 0.2, 0.1), load=(0.005, 0.004, 0.0))
    with_load = nominal.with_friction(friction)
    without = nominal.with_friction(dataclasses.replace(friction, load=()))
    log = simulated(1, 3, "drive")
    corrected = dataclasses.replace(log, tau_m=friction.transmitted(log.tau_m, log.qd))
    assert not np.allclose(corrected.tau_m, log.tau_m)
    for name in ("momentum", "kalman", "direct", "momentum-rts"):
        a = make(name).reset(with_load, log.dt)
        b = make(name).reset(without, log.dt)
        np.testing.assert_allclose(a.run(log), b.run(corrected), atol=1e-9, err_msg=name)
        stream = np.array([a.update(s) for s in log.slice(0, 300).samples()])
        np.testing.assert_allclose(stream, a.run(log)[:300], atol=1e-9, err_msg=name)
        off_a, off_b = a.identification_residual(log), b.identification_residual(corrected)
        if off_a is not None:
            np.testing.assert_allclose(off_a, off_b, atol=1e-9, err_msg=name)
    assert Planar3Model.from_dict(json.loads(json.dumps(with_load.to_dict()))) == with_load
    with pytest.raises(ValueError, match="load coefficients"):
        JointFriction(viscous=(0.0,), coulomb=(0.0,), load=(-0.1,))


def test_calibrated_model_is_accepted_by_every_estimator(excitation, nominal):
    model = calibrate([excitation["drive"]], nominal, fit="auto").model
    log = simulated(1, 3, "drive")
    assert {"momentum", "kalman", "direct"} <= set(streaming_matches_batch(model, log, 400, 1e-9))
    assert Planar3Model.from_dict(json.loads(json.dumps(model.to_dict()))) == model


def test_under_excited_data_is_carried_by_the_prior_not_refused(nominal):
    """A point-to-point run does not excite every parameter: --fit all still fits (the prior carries what the
    motion leaves), names what the data did not determine, and writes a physical model that loads."""
    from impactid.model.files import model_from_dict

    result = calibrate([simulated(31, None, "drive")], nominal, fit="all")
    assert result.kept_nominal and not result.base_determined.all()
    assert result.base_determined.any()
    loaded = model_from_dict(json.loads(json.dumps(result.model.to_dict())))
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (500, 3))
    assert np.linalg.eigvalsh(loaded.mass_matrix(q)).min() > 0
    moved = np.abs(result.moved)[[result.names.index(k) for k in result.kept_nominal if k in result.names]]
    assert np.nanmax(moved) < 3.0  # what the data did not determine stays within a few prior deviations


@pytest.mark.parametrize("case", ["too short", "at rest"])
def test_too_little_or_unexciting_data_is_refused(case, excitation, nominal):
    if case == "too short":
        logs, needle = [excitation["drive"].slice(0, 300)], "too little collision-free data"
    else:
        hold = Scenario(trajectory=TrapezoidalTrajectory(start=(0.3, 1.0, -0.4), moves=(), delay=3.0))
        logs, needle = [simulate(hold, np.random.default_rng(0))], "does not excite"
    with pytest.raises(CalibrationError, match=needle) as info:
        calibrate(logs, nominal)
    assert "\n" not in str(info.value)


def test_contact_stretches_are_left_out(nominal):
    log = simulated(2)  # an impact on link 3: its samples must not bias the fit
    scen = excitation_scenario(np.random.default_rng(4))
    exc = simulate(scen, np.random.default_rng(5))
    result = calibrate([exc, log], nominal)
    np.testing.assert_allclose(result.model.theta_array, lumped_parameters(TRUE), rtol=1e-6)


def run_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "impactid", *args], capture_output=True, text=True)
    return proc.returncode, proc.stdout, proc.stderr


def test_calibrate_cli_writes_a_model_identify_uses(tmp_path):
    exc, model, run = tmp_path / "exc.csv", tmp_path / "model.json", tmp_path / "run.csv"
    assert run_cli("simulate", "--scenario", "excitation", "--sensors", "realistic", "--seed", "2", "--out", str(exc))[0] == 0
    code, out, err = run_cli("calibrate", str(exc), "--fit", "auto", "--out", str(model))
    assert code == 0, err
    assert "condition number" in out and "l1 =" in out
    doc = json.loads(model.read_text())
    assert set(doc) == {"model", "calibration"} and doc["model"]["source"] == "calibrated"
    assert doc["calibration"]["condition_number"] < 1000
    # a run of the same plant (its friction, rotor inertia and drive): the calibrated model identifies the impact
    assert run_cli("simulate", "--scenario", "paper", "--sensors", "realistic", "--seed", "3", "--out", str(run))[0] == 0
    code, out, err = run_cli("identify", str(run), "--model", str(model), "--json")
    assert code == 0, err
    found = json.loads(out)
    assert found["status"] == "identified" and found["link"] == 3
    assert abs(found["d_c"] - 0.108) < 0.02 and abs(found["angle_deg"] + 115.1) < 3.0


def test_calibrate_cli_refuses_bad_data_and_writes_nothing(tmp_path):
    short = tmp_path / "short.csv"
    simulated(31, None, "ideal").slice(0, 300).save(short)
    out = tmp_path / "model.json"
    code, _, err = run_cli("calibrate", str(short), "--out", str(out))
    assert code == 2 and "too little collision-free data" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    code, _, err = run_cli("calibrate", str(short), "--out", str(tmp_path / "model.txt"))
    assert code == 2 and "must end in .json" in err


# ------------------------------------------------------------------------------------ 7-DoF robot
@pytest.fixture(scope="module")
def iiwa_runs():
    """Two 10 s excitation runs and a 10 s point-to-point test run of the iiwa: ideal, and on a torque-sensed
    test plant whose effects are all in the model class (``noisy``: sensor noise and offsets, viscous and
    Coulomb friction)."""
    from impactid.plant import free_scenario

    out = {}
    for kind in ("ideal", "noisy"):
        plant = (lambda s: s) if kind == "ideal" else (lambda s: with_plant(s, joint_torque_test_preset(7)))
        out[kind] = (
            [simulate(plant(excitation_scenario(np.random.default_rng(s), robot="iiwa")), np.random.default_rng(s + 10))
             for s in range(2)],
            simulate(plant(free_scenario(np.random.default_rng(7), robot="iiwa", duration=10.0)), np.random.default_rng(8)),
        )
    return out


def test_seven_dof_base_parameters_from_ideal_data(iiwa_runs):
    from impactid.calibration import base_parameters
    from impactid.model import nominal_model

    true = nominal_model("iiwa")
    nominal = true.perturbed(np.random.default_rng(2))
    result = calibrate(iiwa_runs["ideal"][0][:1], nominal, fit="all")
    base = base_parameters(true, armature=True)  # the rotor inertia is fitted too (the truth has none)
    beta_true = base.reduce(np.concatenate([true.parameters(), np.zeros(7)]))
    beta = base.reduce(np.concatenate([result.model.parameters(), result.model.armature]))
    assert len(beta) == 48 and np.max(np.abs(beta - beta_true) / np.maximum(np.abs(beta_true), 1e-3)) < 1e-4
    q = np.random.default_rng(3).uniform(-2, 2, (50, 7))
    np.testing.assert_allclose(result.model.mass_matrix(q), true.mass_matrix(q), atol=1e-7)
    np.testing.assert_allclose(result.model.gravity_torque(q), true.gravity_torque(q), atol=1e-6)


def test_seven_dof_noisy_calibration_reaches_the_exact_models_floor(iiwa_runs):
    from impactid.model import nominal_model

    true = nominal_model("iiwa")
    nominal = true.perturbed(np.random.default_rng(2))
    logs, test = iiwa_runs["noisy"]
    result = calibrate(logs, nominal, fit="auto")
    biases = np.array([v for k, v in zip(result.names, result.values) if k.startswith("bias")]).reshape(2, 7)
    assert np.abs(biases).max() < 0.12  # the sensors' offsets are drawn within +-0.1 N m per run
    for remove_bias, factor in ((False, 2.5), (True, 20.0)):
        before = np.linalg.norm(free_motion_floor(nominal, test, remove_bias=remove_bias))
        after = free_motion_floor(result.model, test, remove_bias=remove_bias)
        exact = free_motion_floor(true, test, remove_bias=remove_bias)
        assert before > factor * np.linalg.norm(after)
        assert np.abs(after - exact).max() < 0.01  # as good as the true parameters: what is left is the sensors'


def test_a_short_motion_keeps_what_it_cannot_determine_near_nominal(iiwa_runs):
    """3 s of motion: the prior holds the directions the motion leaves (named, near nominal); --fit friction keeps
    the rigid body exactly nominal."""
    from impactid.model import nominal_model

    nominal = nominal_model("iiwa").perturbed(np.random.default_rng(2))
    short = iiwa_runs["noisy"][0][0].slice(0, 3000)
    result = calibrate([short], nominal, fit="all")
    assert result.kept_nominal and result.fit == "all" and not result.base_determined.all()
    undetermined = ~result.base_determined
    # an undetermined base parameter moved less than one prior deviation (the data's share is small)
    shift = np.abs(result.base_values - nominal_base(nominal, result)) / result.base_prior_std
    assert np.median(shift[undetermined]) < 1.0
    friction = calibrate([short], nominal, fit="friction")
    np.testing.assert_allclose(friction.model.parameters(), nominal.parameters(), rtol=1e-12)
    assert friction.model.friction.active and not any(friction.model.armature)


def nominal_base(nominal, result):
    from impactid.calibration import base_parameters

    base = base_parameters(nominal, armature=True)
    return base.reduce(np.concatenate([nominal.parameters(), np.zeros(nominal.n_joints)]))
