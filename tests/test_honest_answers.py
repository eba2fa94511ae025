"""Answers that mean what they say: no "collision-free" log with an impact in its own truth, no thresholds from a
quarter second of a real robot presented as meaningful, epoch clocks printed readably."""

from __future__ import annotations

import json

import numpy as np
import pytest

from impactid.io.log import Log

from conftest import call, simulated
from test_realdata import DATA, needs_data


def _meta_free(log: Log, shift: float = 0.0) -> Log:
    return Log(t=log.t + shift, q=log.q, qd=log.qd, tau_m=log.tau_m)


def test_replay_refuses_a_log_whose_truth_holds_an_impact_as_the_collision_free_one(tmp_path, capsys):
    impact = tmp_path / "impact.csv"
    simulated(3).save(impact)  # its own truth: a 200 N push on link 3
    code, out, err = call(capsys, "replay", str(impact), "--estimator", "momentum")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "impact.csv: its truth columns hold a contact (link 3" in err and "not collision-free" in err, err
    free = tmp_path / "free.csv"
    simulated(5, None).save(free)
    code, out, err = call(capsys, "replay", str(free), "--free", str(impact), "--estimator", "momentum")
    assert code == 2 and "impact.csv: its truth columns hold a contact" in err and "--free" in err, err
    code, out, err = call(capsys, "replay", str(free), str(impact), "--estimator", "momentum")
    assert code == 0 and "impact.csv, constant thresholds: 1 detection(s)" in out, (out, err)


@needs_data
def test_identify_refuses_thresholds_from_a_real_robot_at_rest_for_its_motion(capsys):
    code, out, err = call(capsys, "identify", str(DATA / "no_torque.csv"), "--columns", "ur10_ext_observer",
                          "--robot", "ur10")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "no_torque.csv: thresholds from the first 0.25 s cannot bound this log" in err and "1,040" not in out
    code, out, err = call(capsys, "identify", str(DATA / "no_torque.csv"), "--columns", "ur10_ext_observer",
                          "--robot", "ur10", "--threshold-window", "2", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert all(e["magnitude"] is None or e["magnitude"] < 500 for e in data["events"]), data["events"]


@needs_data
def test_a_window_of_few_samples_on_a_real_log_says_so(capsys):
    code, out, err = call(capsys, "identify", str(DATA / "ur-static.csv"), "--columns", "ur10_ext_observer",
                          "--robot", "ur10", "--json")
    assert code == 0, err
    notes = json.loads(out)["notes"]
    assert len(notes) == 1 and notes[0].startswith("thresholds from 25 samples"), notes


def test_a_simulated_log_is_judged_by_its_truth_not_refused(tmp_path, capsys):
    path = tmp_path / "run.csv"
    simulated(3).save(path)
    code, out, err = call(capsys, "identify", str(path), "--json")
    assert code == 0 and json.loads(out)["notes"] == [], err


def test_epoch_clocks_print_from_the_start_with_an_iso_date(tmp_path, capsys):
    path = tmp_path / "epoch.csv"
    log = simulated(3)
    Log(t=log.t + 1.7e9 + 1.29, q=log.q, qd=log.qd, tau_m=log.tau_m, meta=log.meta).save(path)
    code, out, err = call(capsys, "identify", str(path))
    assert code == 0, err
    assert "starts 2023-11-14T22:13:21.290Z (Unix 1700000001.290 s)" in out and "e+09" not in out, out
    assert "  t = +1.1" in out, out  # the impact, 1.1 s after the start
    code, out, err = call(capsys, "identify", str(path), "--json")
    assert abs(json.loads(out)["t_detect"] - (1.7e9 + 1.29) - 1.1) < 0.1  # JSON keeps the log's own clock


def test_a_plain_clock_prints_on_the_logs_own_clock(tmp_path, capsys):
    path = tmp_path / "late.csv"
    log = simulated(3)
    Log(t=log.t + 3017.18, q=log.q, qd=log.qd, tau_m=log.tau_m, meta=log.meta).save(path)
    code, out, err = call(capsys, "identify", str(path))
    assert code == 0 and "t = 3017.180..3019.198 s" in out and "  t = 3018.3" in out and " s  identified" in out, out


def test_replay_prints_epoch_times_from_the_start(tmp_path, capsys):
    free, impact = tmp_path / "free.csv", tmp_path / "impact.csv"
    _meta_free(simulated(5, None), 1.7e9).save(free)
    _meta_free(simulated(3), 1.7e9 + 1.29).save(impact)
    code, out, err = call(capsys, "replay", str(free), str(impact), "--estimator", "momentum", "--out",
                          str(tmp_path / "rp"))
    assert code == 0, err
    assert "impact.csv starts 2023-11-14T22:13:21.290Z" in out and "+1.1" in out and "1700000001.29 " not in out, out
    report = (tmp_path / "rp" / "replay.md").read_text()
    assert "impact.csv starts 2023-11-14T22:13:21.290Z" in report and "+1.1" in report


def test_the_clock_helpers():
    from impactid.util.clock import describe_clock, describe_time, is_epoch, iso

    assert is_epoch(1.7e9) and not is_epoch(3017.18) and not is_epoch(0.0)
    assert iso(0.0 + 946684800) == "2000-01-01T00:00:00.000Z"
    assert describe_time([1.7e9], 1.7e9 + 2.5) == "+2.500 s" and describe_time([333.4], 336.602) == "336.602 s"
    assert describe_clock(np.array([333.452, 378.882])) == "t = 333.452..378.882 s"


@needs_data
def test_a_spread_is_never_larger_than_the_surfaces_it_spreads_over():
    from impactid.estimators import make
    from impactid.identification import identify_log
    from impactid.io.bags import load_foreign
    from impactid.io.columnmap import MAPS_DIR
    from impactid.model import nominal_model

    flipped = (MAPS_DIR / "ur10_ext_observer.toml").read_text().replace(
        "constant =", "sign = [-1, -1, -1, -1, -1, -1]\nconstant =")
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        cmap = Path(d) / "flipped.toml"
        cmap.write_text(flipped)
        log = load_foreign(DATA / "ur-static.csv", columns=str(cmap), robot="ur10").resampled()
    result = identify_log(log, make("momentum"), nominal_model("ur10"))  # past the plausibility check on purpose
    spreads = [e.spread_m for e in result.collisions if e.spread_m is not None]
    assert spreads and max(spreads) < 3.0, spreads  # a UR10 reaches 1.3 m: no 883 m spread
    assert all("88300" not in e.reason and "cm > 3 cm" not in e.reason or e.spread_m < 3.0 for e in result.collisions)


def test_friction_never_explains_a_negative_share():
    from impactid.report.replay import explained

    entry = {"friction_explains": [0.92, 0.0, 0.5], "friction_worsens": [None, 3.2, None]}
    assert explained(entry, " ") == ["92 %", "none (x3.2 larger)", "50 %"]
    assert explained({"friction_explains": [0.81]}) == ["81%"]


def test_replay_shares_lie_between_0_and_1(tmp_path, capsys):
    free, other = tmp_path / "free.csv", tmp_path / "other.csv"
    simulated(5, None, "realistic").save(free)
    simulated(6, None, "realistic").save(other)
    code, out, err = call(capsys, "replay", str(free), str(other), "--estimator", "momentum", "--json")
    assert code == 0, err
    entry = json.loads(out)["per_estimator"]["momentum"]
    assert all(0.0 <= x <= 1.0 for x in entry["friction_explains"]), entry["friction_explains"]
    assert all(w is None or w > 1.0 for w in entry["friction_worsens"])
