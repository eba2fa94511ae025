"""tools/calibration_report.py: the standstill split's bound is a lower bound of the held-out p95, and the report
renders what it measured."""

import importlib.util
from pathlib import Path

import numpy as np

from impactid.io.log import Log
from impactid.model import Planar3Model
from impactid.robots.planar_arm import RobotParams

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("calibration_report", ROOT / "tools" / "calibration_report.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def _log():
    """A planar arm that moves, then stands still for the last 30 % of the log while its drives hold torques the
    model does not know (static friction against a controller)."""
    model = Planar3Model.from_params(RobotParams())
    dt, n = 1e-3, 4000
    t = np.arange(n) * dt
    q = np.zeros((n, 3))
    qd = np.zeros((n, 3))
    moving = t < 0.7 * t[-1]
    phase = np.where(moving, t, 0.7 * t[-1])
    q[:] = 0.3 * np.sin(2 * np.pi * 0.5 * phase)[:, None] * np.array([1.0, 0.5, 0.2])
    qd[:] = np.gradient(q, dt, axis=0)
    qd[~moving] = 0.0
    qdd = np.gradient(qd, dt, axis=0)
    tau = model.inverse_dynamics(q, qd, qdd)
    rng = np.random.default_rng(0)
    tau[~moving] += np.linspace(0.5, 3.0, int((~moving).sum()))[:, None] * np.array([1.0, -1.0, 0.5])
    tau += 0.01 * rng.standard_normal(tau.shape)
    return model, Log(t=t, q=q, qd=qd, tau_m=tau, meta={"robot": "planar3"})


def test_the_standstill_bound_is_below_the_held_out_p95_and_tight_when_standstill_sets_it():
    from impactid.calibration.validate import GAIN
    from impactid.estimators import make

    tool = _tool()
    model, log = _log()
    start = log.n_samples // 2
    split = tool._standstill_split({"model": model}, log, start)
    r = np.abs(make("momentum", gain=GAIN).reset(model, log.dt).run(log.readonly())[start:, :3])
    p95 = np.percentile(r, 95, axis=0)
    share = np.asarray(split["standstill_share"])
    assert np.allclose(share, 0.6, atol=0.01)  # the last 30 % of the log is 60 % of its second half
    bound = np.asarray(split["model"]["p95_bound_from_standstill_nm"])
    assert np.all(bound <= p95 + 1e-9)
    # the held torque dominates: the p95 is the standstill bound (within the quantiles' interpolation)
    assert np.allclose(bound, p95, rtol=0.02)
    assert split["model"]["moving_p95_nm"][0] < 0.5 * p95[0]


def test_the_markdown_renders_a_joint_without_standstill():
    tool = _tool()
    model, log = _log()
    split = tool._standstill_split({"nominal": model, "friction_only": model, "calibrated": model}, log, 0)
    split["standstill_abs_torque_mean_nm"][1] = None  # a joint that never stands still renders as a dash
    floors = [1.0, 2.0, 3.0]
    doc = {"real_ur10": {"log": "x", "command": "c", "friction_only_command": "f", "held_out_s": 2.0, "base_determined": 1,
                         "base_count": 2, "friction_forms": ["coulomb"] * 3, "standstill_rad_s": 1e-3,
                         "floor_p95_nm": {k: floors for k in ("nominal", "friction_only", "friction_only_replay",
                                                              "calibrated")},
                         "standstill": split, "posterior": {}},
           "simulated": []}
    text = tool.markdown(doc)
    assert "| calibrated below friction only | **no** | **no** | **no** |" in text
    assert "| – |" in text
