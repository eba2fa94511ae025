import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from impactid.estimators import Estimator, EstimatorLoadError, available, get_class, make, refresh
from impactid.estimators.direct import DirectEstimator
from impactid.model import Planar3Model
from impactid.plant import Impact, Scenario, TrapezoidalTrajectory, random_scenario, simulate
from impactid.robots.planar_arm import RobotParams
from impactid.testing import CHECKS, ROBOTS, check_estimator, robot_model, synthetic_log

from conftest import DRIVE, simulated, simulated_robot, with_plant

EXAMPLE_SRC = Path(__file__).resolve().parents[1] / "examples" / "impactid_lowpass_direct" / "src"


@pytest.fixture(autouse=True)
def _fresh_registry():
    """Plugins come and go with sys.path in these tests: forget cached entry points around each."""
    refresh()
    yield
    refresh()


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("name", available())
@pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.__name__)
def test_conformance_of_every_registered_estimator(name, check, robot):
    check(make(name), robot)


@pytest.mark.parametrize("design", ["disturbance", "kinematic"])
@pytest.mark.parametrize("robot,sensors", [("planar3", "ideal"), ("planar3", "realistic"), ("iiwa", "realistic")])
def test_compiled_kalman_equals_filterpy(design, robot, sensors):
    """The numba kernel (any number of joints) and filterpy, the reference, agree to 1e-9 N m."""
    log = (simulated(3, 3, sensors) if robot == "planar3" else simulated_robot(robot, 6, 1, sensors)).slice(0, 1500)
    model = robot_model(robot)
    fast = make("kalman", design=design).reset(model, log.dt).run(log)
    ref = make("kalman", design=design, engine="filterpy").reset(model, log.dt).run(log)
    assert np.abs(fast - ref).max() <= 1e-9
    assert np.abs(ref).max() > 0.1  # not a vacuous comparison


class OffsetDirect(DirectEstimator):
    """Deliberately wrong: Eq. (3) plus 0.5 N m."""

    id = "offset-direct"

    def _update(self, sample):
        return super()._update(sample) + 0.5

    def _run(self, log):
        return super()._run(log) + 0.5


def test_check_estimator_fails_a_wrong_estimator_and_names_the_checks():
    with pytest.raises(AssertionError) as info:
        check_estimator(OffsetDirect())
    text = str(info.value)
    assert "check_free_motion_near_zero" in text and "check_constant_torque_tracked" in text
    assert "check_determinism" not in text


class Sloppy(Estimator):
    """Wrong in other ways: work in __init__, hidden randomness, no NaN guard."""

    id = "sloppy"
    method = "sloppy"

    def __init__(self, gain: float = 1.0) -> None:
        self.gain = gain * 2
        self.state_ = 0

    def _update(self, sample):
        return np.zeros(3) + np.random.default_rng().normal(0, 1e-3)


def test_check_estimator_catches_parameters_state_and_determinism():
    with pytest.raises(AssertionError) as info:
        check_estimator(Sloppy())
    text = str(info.value)
    for check in ("check_params_stored_and_clone", "check_determinism", "check_streaming_equals_batch"):
        assert check in text


def test_builtins_pass_the_whole_suite():
    for name in ("direct", "momentum", "kalman", "energy"):
        check_estimator(make(name))


# ------------------------------------------------------------------------------ registry & plugins
def _dist_info(root: Path, dist: str, entries: dict[str, str]) -> None:
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    lines = "\n".join(f"{k} = {v}" for k, v in entries.items())
    (info / "entry_points.txt").write_text(f"[impactid.estimators]\n{lines}\n")


def test_plugin_by_entry_point_is_listed_conforms_and_runs(tmp_path, monkeypatch):
    _dist_info(tmp_path, "impactid_lowpass_direct", {"lowpass-direct": "impactid_lowpass_direct:LowpassDirect"})
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(EXAMPLE_SRC))
    assert "lowpass-direct" in available()
    est = make("lowpass-direct", time_constant=0.02)
    check_estimator(est)
    log = simulated(0)
    est.reset(Planar3Model.from_params(RobotParams()), log.dt)
    r = est.run(log)
    assert np.abs(r).max() > 1.0
    env = {"PYTHONPATH": f"{tmp_path}:{EXAMPLE_SRC}", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-m", "impactid", "estimators"], capture_output=True, text=True, env=env)
    assert out.returncode == 0 and "lowpass-direct" in out.stdout and "example plugin" in out.stdout


def test_plugin_by_module_class_string(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE_SRC))
    est = make("impactid_lowpass_direct:LowpassDirect")
    assert est.id == "lowpass-direct"
    check_estimator(est)


@pytest.mark.parametrize(
    "entries,message",
    [
        ({"direct": "impactid_lowpass_direct:LowpassDirect"}, "duplicates a built-in"),
    ],
)
def test_duplicate_ids_are_an_error(tmp_path, monkeypatch, entries, message):
    _dist_info(tmp_path, "dup_plugin", entries)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(EstimatorLoadError, match=message):
        available()


def test_two_plugins_with_one_id_are_an_error(tmp_path, monkeypatch):
    _dist_info(tmp_path, "plugin_a", {"same": "impactid_lowpass_direct:LowpassDirect"})
    _dist_info(tmp_path, "plugin_b", {"same": "impactid.estimators.direct:DirectEstimator"})
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(EstimatorLoadError, match="duplicate estimator id 'same'"):
        available()


@pytest.mark.parametrize(
    "spec,message",
    [
        ("nope", "unknown estimator 'nope'"),
        ("no_such_module_xyz:Thing", "cannot import 'no_such_module_xyz'"),
        ("impactid.estimators.direct:Missing", "has no 'Missing'"),
        ("impactid.io.log:Log", "not a subclass"),
    ],
)
def test_unloadable_estimators_give_one_line_errors(spec, message):
    with pytest.raises(EstimatorLoadError, match=message) as info:
        get_class(spec)
    assert "\n" not in str(info.value)


def test_unknown_hyperparameter_is_named():
    with pytest.raises(ValueError, match="unknown parameter 'gian'"):
        make("momentum", gian=3)


# --------------------------------------------------------------------------------- accuracy
@pytest.fixture(scope="module")
def exact():
    return Planar3Model.from_params(RobotParams(), source="exact")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_direct_recovers_tau_ext_exactly_and_momentum_is_its_filtered_truth(seed, exact):
    log = simulated(seed)
    direct = make("direct").reset(exact, log.dt).run(log)
    assert np.abs(direct - log.tau_ext).max() < 1e-6
    mom = make("momentum").reset(exact, log.dt)
    r = mom.run(log)
    # r[k] = a r[k-1] + (1 - a) tau_ext[k-1]: the observer is exact on the plant
    a = float(np.exp(-100.0 * log.dt))
    shifted = np.vstack([np.zeros((1, 3)), log.tau_ext[:-1]])
    np.testing.assert_allclose(r, signal.lfilter([1 - a], [1, -a], shifted, axis=0), rtol=0, atol=1e-9)


def test_momentum_settles_on_tau_ext_within_1e3_on_a_held_push(exact):
    """The arm holds still while pushed (tau_ext constant): after settling every estimator is on it."""
    hold = TrapezoidalTrajectory(start=(0.3, 1.1, -0.7), moves=(), delay=2.0)
    push = Impact(link=3, d=0.3, magnitude=120.0, angle_deg=10.0, t_start=0.3, duration=1.5)
    log = simulate(Scenario(trajectory=hold, impacts=(push,)), np.random.default_rng(0))
    on = np.flatnonzero(log.contact_link)
    settled = slice(on[-1] - 200, on[-1] + 1)  # the PD controller has yielded and settled by then
    assert np.abs(log.tau_ext[settled]).max() > 20
    for name, params in (("momentum", {}), ("momentum", {"discretization": "trapezoidal"}), ("direct", {}), ("kalman", {"velocity_noise": 1e-6})):
        r = make(name, **params).reset(exact, log.dt).run(log)
        assert np.abs(r[settled] - log.tau_ext[settled]).max() < 1e-3, (name, params)


def test_trapezoidal_momentum_sees_only_the_integrators_first_order_error(exact):
    log = simulated(1)
    r = make("momentum", discretization="trapezoidal").reset(exact, log.dt).run(log)
    free = np.arange(log.n_samples) < np.flatnonzero(log.contact_link)[0]
    assert 1e-4 < np.abs(r[free]).max() < 0.1


@pytest.fixture(scope="module")
def realistic_runs():
    """150 N rectangular impacts roughly normal to link 3 at five poses, on the drive-effects test plant."""
    runs = []
    for seed in range(5):
        scen = with_plant(random_scenario(
            np.random.default_rng(seed), profiles=("rectangular",), contact_time=(0.2, 0.25), force_range=(150.0, 150.0),
        ), DRIVE)
        runs.append(simulate(scen, np.random.default_rng(100 + seed)))
    return runs


def _errors(est, runs, exact):
    """Per run: (worst error over the settled contact, error of the estimated peak), both % of the true peak."""
    band, peak_err = [], []
    for log in runs:
        on = np.flatnonzero(log.contact_link)
        window = slice(on[0] + 100, on[-1] + 1)
        r = est.reset(exact, log.dt).run(log)
        peak = np.abs(log.tau_ext).max()
        j = int(np.argmax(np.abs(log.tau_ext).max(axis=0)))
        band.append(100 * np.abs(r[window] - log.tau_ext[window]).max() / peak)
        peak_err.append(100 * abs(np.abs(r[window, j]).max() - np.abs(log.tau_ext[window, j]).max()) / peak)
    return np.array(band), np.array(peak_err)


def test_drive_effects_observers_hold_the_friction_floor_direct_does_not(realistic_runs, exact):
    # the test plant's Stribeck and load-dependent friction and its filtered, delayed, drifting current
    # are outside every model here: the observers keep within that floor (a few %), direct without a filter
    # adds its differentiation noise on top
    for name in ("momentum", "kalman"):
        band, peak_err = _errors(make(name), realistic_runs, exact)
        assert peak_err.max() < 4.0, (name, peak_err)
        assert np.median(band) < 3.0, (name, band)
    band, peak_err = _errors(make("direct"), realistic_runs, exact)
    assert band.min() > 6.0, (band, peak_err)
    band_filtered, _ = _errors(make("direct", cutoff_hz=30.0), realistic_runs, exact)
    assert np.median(band_filtered) < np.median(band) / 3


def test_kinematic_kalman_lags_at_phase_changes_disturbance_kalman_does_not(exact):
    log = simulated(11, None, "drive")
    kin = make("kalman", design="kinematic").reset(exact, log.dt).run(log)
    dist = make("kalman").reset(exact, log.dt).run(log)
    later = slice(300, None)
    assert np.abs(kin[later]).max() > 3 * np.abs(dist[later]).max()


# ------------------------------------------------------------------------- residual dynamics
def _centroid_delay(t, u, y):
    """How far y (N,) trails u (N,) in time, s: the shift of its time centroid (the low-frequency group delay
    of a unit-gain LTI system from u to y, computed from the signals, not from the system)."""
    return float(np.sum(t * y) / np.sum(y) - np.sum(t * u) / np.sum(u))


def _declared_delays(matrices, dt):
    """Per-channel low-frequency delays (m,) of a declared residual system, s; ``residual_delay`` is their mean."""
    from impactid.estimators.base import frequency_response

    omega = 1e-3 / dt
    return -np.angle(np.diagonal(frequency_response(matrices, dt, np.array([omega]))[0])) / omega


@pytest.mark.parametrize("params", [{}, {"discretization": "trapezoidal"}, {"gain": (50.0, 80.0, 120.0)}])
def test_momentum_residual_system_reproduces_the_observer(params, exact):
    """The declared system, driven by the plant's tau_ext, gives the observer's residual on the plant's log:
    exactly for the semi-implicit form; within the trapezoidal integrator's own first-order error (0.2 % of
    the peak torque; it shows up to 0.1 N m in free motion, see above) for the trapezoidal one.  And each
    joint's residual trails its tau_ext by that joint's declared delay (1/K; the centroid shift of the actual
    signals), whose mean is ``residual_delay``."""
    import control

    log = simulated(2)
    est = make("momentum", **params).reset(exact, log.dt)
    sys_ = est.residual_system()
    assert sys_.ninputs == 3 and sys_.noutputs == 3 and sys_.dt == log.dt
    np.testing.assert_allclose(np.diag(control.dcgain(sys_)), 1.0, atol=1e-12)
    resp = control.forced_response(sys_, T=log.t, U=log.tau_ext.T).outputs.T
    r = est.run(log)
    peak = np.abs(log.tau_ext).max()
    trapezoidal = params.get("discretization") == "trapezoidal"
    assert np.abs(resp - r).max() <= (2e-3 if trapezoidal else 1e-9) * peak
    declared = _declared_delays(est.residual_matrices(), log.dt)
    assert est.residual_delay() == pytest.approx(declared.mean(), rel=1e-9)
    if not trapezoidal:  # (1 - a) / (z - a), a = exp(-K dt): 1 / (1 - a) samples, about 1/K + dt/2
        np.testing.assert_allclose(declared, log.dt / (1 - np.exp(-np.broadcast_to(est.gain, 3) * log.dt)), rtol=1e-3)
        for j in range(3):
            assert abs(_centroid_delay(log.t, log.tau_ext[:, j], r[:, j]) - declared[j]) <= 0.01 * log.dt


def test_residual_systems_of_the_other_estimators_reproduce_their_response_on_the_plant(exact):
    """Each declared system (the one ``residual_delay`` is computed from), driven by the plant's contact, gives
    the estimator's actual residual on the plant's log, and that residual trails its input by
    ``residual_delay``:

    * direct (Eq. 3 is exact on ideal data), direct low-passed, base-wrench (joint and force channels):
      exact (1e-9 of the peak) and, per channel, the centroid delay to 1 % of a sample;
    * kalman (disturbance design), time-varying with M(q): its system linearized at the contact's pose, to
      2 % of the peak torque; the declared delay (at the default pose) is the per-joint mean delay at the
      contact's pose to 10 %;
    * energy, whose input is the power of the contact over each step: to 10 % of the peak power and a third
      of a sample in delay (the plant's semi-implicit integrator does not conserve energy exactly while
      forces act; in free motion the residual shows 0.03 W).
    """
    import control

    log = simulated(2)
    dt = log.dt
    on = np.flatnonzero(log.contact_link)
    mid = on[len(on) // 2]
    power = np.zeros(log.n_samples)  # the work of tau_ext over the step that follows each sample, per second
    power[:-1] = np.einsum("ni,ni->n", log.tau_ext[:-1], np.diff(log.q, axis=0)) / dt
    cases = (("direct", {}, log.tau_ext, 1e-9, 0.01), ("direct", {"cutoff_hz": 20.0}, log.tau_ext, 1e-9, 0.01),
             ("base-wrench", {}, np.hstack([log.tau_ext, log.force]), 1e-9, 0.01),
             ("energy", {}, power[:, None], 0.1, 1 / 3), ("kalman", {}, log.tau_ext, 0.02, None))
    for name, params, u, tol, delay_tol in cases:
        est = make(name, **params).reset(exact, dt)
        np.testing.assert_allclose(np.diag(np.atleast_2d(control.dcgain(est.residual_system()))), 1.0, atol=1e-6,
                                   err_msg=name)
        matrices = est.residual_matrices(log.q[mid]) if name == "kalman" else est.residual_matrices()
        sys_ = control.ss(*matrices, dt=dt)
        resp = np.atleast_2d(control.forced_response(sys_, T=log.t, U=u.T).outputs).reshape(sys_.noutputs, -1).T
        r = est.run(log)
        assert np.abs(resp - r).max() <= tol * np.abs(u).max(), (name, params, np.abs(resp - r).max())
        declared = _declared_delays(matrices, dt)
        if delay_tol is not None:
            assert est.residual_delay() == pytest.approx(declared.mean(), rel=1e-9, abs=1e-12)
            for j in np.flatnonzero(np.abs(u).max(axis=0) > 0.01 * np.abs(u).max()):
                got = _centroid_delay(log.t, u[:, j], r[:, j])
                assert abs(got - declared[j]) <= delay_tol * dt, (name, params, j, got, declared[j])
        else:  # one delay for every joint: the mean of the per-joint delays, nearly the same at any pose
            at_contact = float(declared.mean())
            assert abs(at_contact - est.residual_delay()) <= 0.1 * est.residual_delay(), (at_contact, est.residual_delay())
    assert make("kalman", design="kinematic").reset(exact, 1e-3).residual_system() is None


def test_energy_observer_is_blind_at_rest(exact):
    """Once the arm stands still under a constant push, no power flows: sigma -> 0 while tau_ext is large."""
    hold = TrapezoidalTrajectory(start=(0.3, 1.1, -0.7), moves=(), delay=2.0)
    push = Impact(link=3, d=0.3, magnitude=120.0, angle_deg=10.0, t_start=0.3, duration=1.5)
    log = simulate(Scenario(trajectory=hold, impacts=(push,)), np.random.default_rng(0))
    sigma = make("energy").reset(exact, log.dt).run(log)[:, 0]
    on = np.flatnonzero(log.contact_link)
    still = slice(on[-1] - 200, on[-1] + 1)
    assert np.abs(sigma[on[0]:on[0] + 100]).max() > 1.0  # it does see the yielding at the start
    assert np.abs(sigma[still]).max() < 0.05 and np.abs(log.tau_ext[still]).min() > 5


class NeedsBase(DirectEstimator):
    id = "needs-base"
    needs = frozenset({"q", "qd", "tau_m", "base_wrench"})


def test_estimators_refuse_logs_without_their_signals(exact):
    log = simulated(1, 3, "realistic")
    make("direct").reset(exact, log.dt).run(log)  # qdd is optional for direct
    bare = log.without_truth()
    bare.base_wrench = None
    with pytest.raises(ValueError, match="needs-base: the log does not measure base_wrench"):
        NeedsBase().reset(exact, log.dt).run(bare)
    with pytest.raises(ValueError, match="sampled at"):
        make("momentum").reset(exact, 2e-3).run(log)
    with pytest.raises(ValueError, match="the log has 7 joints, the model \\(planar3\\) has 3"):
        make("momentum").reset(exact, 1e-3).run(simulated_robot("iiwa", 6))
    with pytest.raises(RuntimeError, match="call reset"):
        make("momentum").run(log)


def test_synthetic_plant_matches_the_oracle():
    log = synthetic_log(tau_ext=np.array([1.0, 2.0, 3.0]))
    model = Planar3Model.from_params(RobotParams())
    np.testing.assert_allclose(model.inverse_dynamics(log.q, log.qd, log.qdd) - log.tau_m, log.tau_ext, atol=1e-9)


# ------------------------------------------------------------------------------- offline smoothers
def test_rts_smoother_returns_the_exact_increments_on_ideal_data(exact):
    log = simulated(3)
    est = make("momentum-rts").reset(exact, log.dt)
    offline = est.identification_residual(log.without_truth())
    contact = np.flatnonzero(log.contact_link)
    assert np.abs(offline[:-1] - log.tau_ext[:-1]).max() < 1e-9  # no noise: no smoothing, no lag
    causal = est.run(log.without_truth())
    assert np.abs(causal[contact] - log.tau_ext[contact]).max() > 1.0  # the causal residual lags


def test_rts_smoother_beats_the_causal_observer_on_changing_forces(exact):
    """Half-sine contacts on the drive-effects test plant: the offline force of base-wrench-rts has a smaller error than
    base-wrench's (its first-order lag attenuates a changing force)."""
    from impactid.identification import identify_log

    errors = {"base-wrench": [], "base-wrench-rts": []}
    for seed in range(6):
        scen = with_plant(random_scenario(np.random.default_rng(seed), profiles=("half-sine",)), DRIVE)
        log = simulate(scen, np.random.default_rng(200 + seed))
        for name in errors:
            event = identify_log(log, make(name), exact, thresholds=np.array([2.0, 1.0, 1.0, 5.0, 5.0, 5.0])).first
            a, b = event.window
            described = slice(max(a - event.lag, 0), max(b - event.lag, 1))
            errors[name].append(abs(event.magnitude - np.linalg.norm(np.median(log.force[described], axis=0))))
            assert event.to_dict()["identified_offline"] == name.endswith("-rts")
    assert np.mean(errors["base-wrench-rts"]) < 0.5 * np.mean(errors["base-wrench"]), errors


@pytest.mark.parametrize("name", ["momentum-rts", "base-wrench-rts"])
@pytest.mark.parametrize("params,needle", [({"disturbance_rate": -1.0}, "disturbance_rate"),
                                           ({"torque_delay_s": 1.0}, "torque_delay_s"),
                                           ({"torque_bandwidth_hz": -2.0}, "torque_bandwidth_hz")])
def test_smoother_hyperparameters_are_checked_at_reset(name, params, needle, exact):
    with pytest.raises(ValueError, match=needle):
        make(name, **params).reset(exact, 1e-3)


def test_smoother_undoes_a_known_current_filter_and_delay_exactly(exact):
    """tau_m logged through a first-order filter one tick late: with the drive's bandwidth and delay the
    offline residual equals the one on the unfiltered log (to the first samples the inversion cannot know)."""
    from impactid.util.signals import first_order

    log = simulated(2, 3, "ideal")
    pole = np.exp(-2 * np.pi * 300.0 * log.dt)
    filtered = first_order(log.tau_m - log.tau_m[0], pole, 1.0 - pole) + log.tau_m[0]
    late = np.vstack([filtered[:1], filtered[:-1]])
    import dataclasses

    measured = dataclasses.replace(log, tau_m=late)
    clean = make("momentum-rts").reset(exact, log.dt).identification_residual(log)
    undone = make("momentum-rts", torque_delay_s=log.dt, torque_bandwidth_hz=300.0).reset(exact, log.dt)
    np.testing.assert_allclose(undone.identification_residual(measured)[5:-5], clean[5:-5], atol=1e-6)
