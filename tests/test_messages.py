"""Wrong causes are not named: each refusal says what is actually wrong, before any work where it can."""

from __future__ import annotations

import re
import time

from conftest import call

SPEC = '''
[base]
preset = "ideal"
impact_runs = 1
free_runs = 1
calibration_runs = 1
models = ["nominal"]
[[estimator]]
id = "momentum"
params = {gain = [50.0, -1.0]}
'''


def test_a_negative_gain_in_a_sweep_is_named_before_any_simulation(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    t0 = time.perf_counter()
    code, out, err = call(capsys, "sweep", str(spec), "--workers", "1", "--out", str(tmp_path / "out"))
    assert code == 2 and "gain=-1.0" in err and "gain must be positive" in err, err
    assert "calibration runs" not in err and time.perf_counter() - t0 < 10
    assert not (tmp_path / "out").exists()


def test_a_bad_hyperparameter_in_a_bench_config_is_named_before_any_simulation(tmp_path, capsys):
    cfg = tmp_path / "bench.toml"
    cfg.write_text('''[[set]]
name = "tiny"
impact_runs = 2
free_runs = 1
calibration_runs = 2
estimators = [{ id = "momentum", params = { gain = 0.0 } }]
''')
    code, _, err = call(capsys, "bench", "--config", str(cfg), "--out", str(tmp_path / "out"))
    assert code == 2 and "set 'tiny', estimator 'momentum' (gain=0.0)" in err, err


def test_calibrate_on_an_excitation_run_does_not_advise_recording_one(tmp_path, capsys):
    log = tmp_path / "exc.csv"
    assert call(capsys, "simulate", "--scenario", "excitation", "--robot", "ur5", "--sensors", "realistic",
                "--out", str(log))[0] == 0
    code, out, err = call(capsys, "calibrate", str(log), "--robot", "ur5", "--fit", "all", "--out", str(tmp_path / "m.json"))
    # what one run cannot determine stays near the nominal model (the prior) and is named: no refusal, and no
    # advice to record the excitation run it was given
    assert code == 0 and (tmp_path / "m.json").is_file(), err
    said = re.search(r"the data determined (\d+) of (\d+) base parameters", out)
    assert said and int(said.group(1)) < int(said.group(2)) and "stay near nominal: " in out, out
    assert "simulate --scenario excitation" not in out + err and "impactid excite" not in out + err
