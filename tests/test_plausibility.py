"""Sign, units and robot identity checked physically: the measured torque against the model's momentum balance
(gravity at rest), each refusal one line naming the file and the evidence, and a note when the data cannot tell."""

from __future__ import annotations

import numpy as np
import pytest

from impactid.io.log import Log, LogError
from impactid.io.plausibility import check_log, check_physics, fit_torque_scale
from impactid.model import nominal_model

from conftest import call, simulated_robot
from test_realdata import DATA, needs_data, one_line
from urdfs import chain_urdf



def _shipped_map() -> str:
    from impactid.io.columnmap import MAPS_DIR

    return (MAPS_DIR / "ur10_ext_observer.toml").read_text()


def _map(tmp_path, name, edit):
    path = tmp_path / f"{name}.toml"
    path.write_text(edit(_shipped_map()))
    return path


def _deg(text):
    return text.replace('unit = "rad"\n', 'unit = "deg"\n').replace('unit = "rad/s"', 'unit = "deg/s"')


def _flipped(text):
    return text.replace("constant =", "sign = [-1, -1, -1, -1, -1, -1]\nconstant =")


def _without_meta(log: Log) -> Log:
    return Log(t=log.t, q=log.q, qd=log.qd, tau_m=log.tau_m)


# ------------------------------------------------------------------------------ the real UR10 logs
@needs_data
def test_the_real_logs_fit_the_ur10_model():
    from impactid import api

    for name in ("no_torque.csv", "ur-static.csv"):
        run = api.open_log(DATA / name, robot="ur10", columns="ur10_ext_observer")
        fit = fit_torque_scale(run.log, run.model)
        judged = np.flatnonzero(fit.judged)
        assert list(judged) == [1, 2], (name, fit.scale)  # the joints gravity loads
        assert np.all((fit.scale[judged] > 0.75) & (fit.scale[judged] < 1.25)), (name, fit.scale)


@needs_data
@pytest.mark.parametrize("log", ["ur-static.csv", "no_torque.csv"])
def test_degrees_declared_for_radian_data_are_refused(log, tmp_path, capsys):
    cmap = _map(tmp_path, "deg_on_rad", _deg)
    code, out, err = call(capsys, "identify", str(DATA / log), "--columns", str(cmap), "--robot", "ur10")
    assert code == 2 and one_line(err) and out == "", err
    assert log in err and "radians read as degrees" in err and "x its" in err, err


@needs_data
@pytest.mark.parametrize("log", ["ur-static.csv", "no_torque.csv"])
def test_a_flipped_torque_sign_is_refused(log, tmp_path, capsys):
    cmap = _map(tmp_path, "flipped", _flipped)
    code, out, err = call(capsys, "identify", str(DATA / log), "--columns", str(cmap), "--robot", "ur10")
    assert code == 2 and one_line(err), err
    assert log in err and "sign looks flipped on joints 2, 3" in err and "tau_m is -" in err, err


@needs_data
def test_a_flipped_sign_on_one_joint_is_named(tmp_path, capsys):
    cmap = _map(tmp_path, "one", lambda t: t.replace("constant =", "sign = [1, -1, 1, 1, 1, 1]\nconstant ="))
    code, _, err = call(capsys, "identify", str(DATA / "ur-static.csv"), "--columns", str(cmap), "--robot", "ur10")
    assert code == 2 and "sign looks flipped on joint 2:" in err, err


# --------------------------------------------------------------------------- the wrong robot
@pytest.mark.parametrize("recorded,claimed", [("ur5", "ur10"), ("panda", "iiwa"), ("iiwa", "panda"), ("ur10", "ur5")])
def test_the_wrong_robot_with_as_many_joints_is_named(recorded, claimed, tmp_path, capsys):
    path = tmp_path / f"{recorded}.csv"
    _without_meta(simulated_robot(recorded, None)).save(path)
    code, _, err = call(capsys, "identify", str(path), "--robot", claimed)
    assert code == 2 and one_line(err), err
    assert f"{recorded}.csv" in err and f"looks like a log of {recorded}, not of {claimed}" in err, err


def test_a_six_joint_log_against_any_six_joint_urdf_is_refused(tmp_path, capsys):
    urdf = tmp_path / "six.urdf"
    urdf.write_text(chain_urdf(6))
    path = tmp_path / "ur10.csv"
    _without_meta(simulated_robot("ur10", None)).save(path)
    code, _, err = call(capsys, "identify", str(path), "--robot", str(urdf))
    assert code == 2 and one_line(err) and "do not fit" in err and "ur10.csv" in err, err


def test_the_right_robot_passes_and_a_calm_log_says_the_data_cannot_tell(tmp_path, capsys):
    for robot in ("ur5", "ur10", "panda", "iiwa"):
        log = simulated_robot(robot, None)
        assert check_physics(log, nominal_model(robot)) is None, robot
    # the UR10 upright and still: gravity loads no joint, nothing moves
    n = 300
    q = np.tile([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0], (n, 1))
    rng = np.random.default_rng(0)
    calm = Log(t=np.arange(n) * 0.01, q=q, qd=np.zeros((n, 6)), tau_m=rng.normal(0, 0.2, (n, 6)))
    notes = check_log(calm, nominal_model("ur10"), nominal_model("ur10").position_limits)
    assert len(notes) == 1 and "not checked physically" in notes[0], notes
    path = tmp_path / "calm.csv"
    calm.save(path)
    code, out, err = call(capsys, "identify", str(path), "--robot", "ur10")
    assert code == 0 and "note: sign, units and robot not checked physically" in out, (out, err)


def test_positions_in_degrees_within_the_range_are_named_as_degrees():
    model = nominal_model("ur10")
    n = 200
    pose = np.array([0.02, -0.04, 0.05, -0.03, 0.01, 0.0])  # rad: the arm nearly stretched out
    q = np.tile(pose, (n, 1))
    tau = np.tile(model.gravity_torque(pose), (n, 1))
    log = Log(t=np.arange(n) * 0.01, q=np.degrees(q), qd=np.zeros((n, 6)), tau_m=tau)
    with pytest.raises(LogError, match="degrees read as radians"):
        check_physics(log, model)
