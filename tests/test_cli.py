"""The command line: one line and exit 2 for bad input, never a traceback, nothing half-written."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from impactid.cli import main

from conftest import call, simulated


def run_cli(*args, **kw):
    proc = subprocess.run([sys.executable, "-m", "impactid", *args], capture_output=True, text=True, **kw)
    return proc.returncode, proc.stdout, proc.stderr


def one_line(err):
    return len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_simulate_writes_byte_identical_logs_for_a_seed(tmp_path, capsys):
    for name in ("a.csv", "b.csv", "c.csv"):
        seed = "5" if name != "c.csv" else "6"
        assert call(capsys, "simulate", "--scenario", "paper", "--sensors", "realistic", "--seed", seed,
                    "--out", str(tmp_path / name))[0] == 0
    a, b, c = ((tmp_path / n).read_bytes() for n in ("a.csv", "b.csv", "c.csv"))
    assert a == b and a != c
    assert call(capsys, "simulate", "--seed", "5", "--out", str(tmp_path / "a.npz"))[0] == 0
    assert call(capsys, "simulate", "--seed", "5", "--out", str(tmp_path / "b.npz"))[0] == 0
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def test_version_help_and_python_m():
    code, out, _ = run_cli("--version")
    assert code == 0 and out.startswith("impactid ")
    code, out, _ = run_cli("--help")
    assert code == 0 and "calibrate" in out and "replay" in out and ".. " not in out  # no raw RST
    code, out, _ = run_cli("identify", "--help")
    assert code == 0 and "(default: momentum)" in out and "--threshold-window" in out


@pytest.mark.parametrize(
    "args,needle",
    [
        (["simulate", "--out", "x.txt"], "unknown log format '.txt'"),
        (["simulate", "--scenario", "moon"], "invalid choice: 'moon'"),
        (["simulate", "--sensors", "perfect"], "invalid choice: 'perfect'"),
        (["simulate", "--seed", "abc"], "invalid int value: 'abc'"),
        (["simulate", "--seed", "-1"], "--seed must be in"),
        (["simulate", "--robot", "iiwa", "--scenario", "paper"], "--scenario impact --link K"),
        (["simulate", "--robot", "iiwa", "--scenario", "impact", "--link", "9"], "--link must be 1..7"),
        (["speed", "--repeats", "0"], "--repeats must be"),
        (["bench", "--workers", "0"], "--workers must be"),
        (["bench", "--time-limit", "inf"], "--time-limit must be a positive finite number"),
        (["calibrate", "x.csv", "--window", "inf"], "--window must be a positive finite number"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(args, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = call(capsys, *args)
    assert code == 2 and needle in err and one_line(err), err
    assert not [p for p in tmp_path.iterdir() if p.suffix in (".csv", ".npz")]


@pytest.mark.parametrize("case", ["missing column", "unknown column", "nan", "inf", "text", "ragged", "backwards",
                                  "step too short", "empty", "header only", "partial truth", "semicolons", "underscores"])
def test_every_bad_log_is_refused_by_the_cli_with_one_line_and_exit_2(case, tmp_path, capsys):
    from test_log import BAD, _csv

    mutate, message = BAD[case]
    path = tmp_path / "bad.csv"
    path.write_text(mutate(_csv()))
    code, out, err = call(capsys, "identify", str(path))
    assert code == 2 and message in err and one_line(err) and out == ""


def _log_with(tmp_path, name="run.csv", **changes):
    log = simulated(3)
    cols = log.columns()
    for key, fn in changes.items():
        fn(cols)
    import io

    buf = io.StringIO()
    names = list(cols)
    buf.write("# impactid " + json.dumps(log.meta, sort_keys=True) + "\n")  # a simulated log, and says so
    buf.write(",".join(names) + "\n")
    for row in zip(*(cols[n].tolist() for n in names)):
        buf.write(",".join(str(int(v)) if n == "contact_link" else repr(float(v)) for n, v in zip(names, row)) + "\n")
    path = tmp_path / name
    path.write_text(buf.getvalue())
    return path


def _scale(keys, factor):
    def apply(cols):
        for k in keys:
            cols[k] = cols[k] * factor
    return apply


@pytest.mark.parametrize(
    "changes,needle",
    [
        ({"deg": _scale(["q1", "q2", "q3", "qd1", "qd2", "qd3"], 180 / np.pi)}, "q looks like degrees"),
        ({"qd_deg": _scale(["qd1", "qd2", "qd3"], 180 / np.pi)}, "qd looks like degrees per second"),
        ({"ms": _scale(["t"], 1000.0)}, "t looks like milliseconds"),
        ({"nmm": _scale(["tau_m1", "tau_m2", "tau_m3"], 1000.0)}, "tau_m looks like N mm"),
        ({"amps": _scale(["tau_m1", "tau_m2", "tau_m3"], 0.1)}, "motor currents"),
    ],
)
def test_implausible_units_are_named(changes, needle, tmp_path, capsys):
    path = _log_with(tmp_path, **changes)
    code, out, err = call(capsys, "identify", str(path))
    assert code == 2 and needle in err and one_line(err), err


def test_the_logs_own_clock_is_reported(tmp_path, capsys):
    base = json.loads(call(capsys, "identify", str(_log_with(tmp_path)), "--json")[1])
    shifted = json.loads(call(capsys, "identify", str(_log_with(tmp_path, "late.csv", t=lambda c: c.__setitem__(
        "t", c["t"] + 100.0))), "--json")[1])
    assert abs(shifted["t_detect"] - base["t_detect"] - 100.0) < 1e-9
    assert abs(shifted["window_s"][0] - base["window_s"][0] - 100.0) < 1e-9
    epoch = json.loads(call(capsys, "identify", str(_log_with(tmp_path, "epoch.csv", t=lambda c: c.__setitem__(
        "t", c["t"] + 1.7e9))), "--json")[1])
    assert abs(epoch["t_detect"] - base["t_detect"] - 1.7e9) < 1e-3 and epoch["resampled"] is None


def test_jittered_clock_is_resampled_and_says_so(tmp_path, capsys):
    rng = np.random.default_rng(0)

    def jitter(cols):
        steps = np.where(rng.random(cols["t"].size) < 0.3, 1.2e-3, 1.0e-3)
        cols["t"] = np.concatenate([[0.0], np.cumsum(steps[1:])])

    data = json.loads(call(capsys, "identify", str(_log_with(tmp_path, **{"t": jitter})), "--json")[1])
    assert data["detected"] and "resampled" in data["resampled"] and data["link"] == 3


def test_every_event_is_reported_and_a_glitch_does_not_hide_the_impact(tmp_path, capsys):
    def glitch(cols):
        cols["tau_m2"] = cols["tau_m2"].copy()
        cols["tau_m2"][500] = 1e6

    path = _log_with(tmp_path, **{"g": glitch})
    code, out, err = call(capsys, "identify", str(path), "--json")
    data = json.loads(out)
    statuses = [e["status"] for e in data["events"]]
    assert code == 0 and "glitch" in statuses and data["status"] == "identified" and data["link"] == 3
    assert data["n_glitches"] == 1 and "tau_m2" in data["events"][statuses.index("glitch")]["reason"]
    code, out, _ = call(capsys, "identify", str(path))
    assert "sensor glitch" in out and "1 collision event(s)" in out


def test_json_is_strict_and_a_closed_pipe_is_quiet(tmp_path):
    path = tmp_path / "run.csv"
    simulated(3, None).save(path)
    code, out, err = run_cli("identify", str(path), "--json")
    assert code == 0 and "Infinity" not in out and "NaN" not in out
    json.loads(out)
    proc = subprocess.run(f"{sys.executable} -m impactid identify {path} --json | head -1", shell=True,
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "BrokenPipe" not in proc.stderr and proc.stderr == ""


def test_too_few_joints_for_the_robot(tmp_path, capsys):
    log = simulated(3).slice(0, 800)
    from impactid.io.log import Log

    two = Log(t=log.t, q=log.q[:, :2], qd=log.qd[:, :2], tau_m=log.tau_m[:, :2])
    path = tmp_path / "two.csv"
    two.save(path)
    code, out, err = call(capsys, "identify", str(path))
    assert code == 2 and "the log has 2 joints, the robot planar3 has 3" in err and one_line(err)


@pytest.mark.parametrize(
    "edit,needle",
    [
        (lambda m: m["theta"].__setitem__("a1", -1.0), "a1, a2, a3 must be positive"),
        (lambda m: m.__setitem__("gravity", -9.81), "is not a magnitude of Earth's gravity"),
        (lambda m: m.__setitem__("lengths", [0.0, 0.4, 0.4]), "lengths must be positive"),
        (lambda m: m.__setitem__("total_mass", float("nan")), "total_mass"),
        (lambda m: m["friction"].__setitem__("viscous", [-1e6, 0, 0]), "non-negative"),
        (lambda m: m["theta"].__setitem__("b12", 50.0), "not positive definite"),
        (lambda m: m.__setitem__("theta", [1, 2]), "must be a table"),
    ],
)
def test_tampered_model_files_are_refused_naming_the_file(edit, needle, tmp_path, capsys, exact_model):
    doc = {"model": exact_model.to_dict()}
    edit(doc["model"])
    path = tmp_path / "model.json"
    path.write_text(json.dumps(doc))
    run = tmp_path / "run.csv"
    simulated(3).save(run)
    code, out, err = call(capsys, "identify", str(run), "--model", str(path))
    assert code == 2 and needle in err and str(path) in err and one_line(err), err


def test_deeply_nested_inputs_are_one_line_errors(tmp_path, capsys):
    deep = tmp_path / "model.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    run = tmp_path / "run.csv"
    simulated(3).save(run)
    code, _, err = call(capsys, "identify", str(run), "--model", str(deep))
    assert code == 2 and "nested too deeply" in err and one_line(err)
    toml = tmp_path / "bench.toml"
    toml.write_text("a = " + "[" * 100_000 + "]" * 100_000)
    code, _, err = call(capsys, "bench", "--config", str(toml), "--out", str(tmp_path / "out"))
    assert code == 2 and one_line(err) and not (tmp_path / "out").exists()


def test_unexpected_errors_are_one_line_naming_the_input_with_debug_for_more(tmp_path, capsys, monkeypatch):
    import impactid.api as api

    run = tmp_path / "run.csv"
    simulated(3).save(run)
    monkeypatch.setattr(api, "prepare_segments", lambda *a: (_ for _ in ()).throw(ZeroDivisionError("boom")))
    code, _, err = call(capsys, "identify", str(run))
    assert code == 1 and "unexpected error" in err and str(run) in err and "--debug" in err and one_line(err)
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "identify", str(run)])
