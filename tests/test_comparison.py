import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from impactid.comparison import report as report_mod
from impactid.comparison.metrics import band, estimator_metrics
from impactid.comparison.scenarios import ConfigError, PRESET_NAMES, parse_config, preset
from impactid.comparison.table3 import needed_measurements

GOOD = '''
[[set]]
name = "tiny"
sensors = "ideal"
links = [3]
impact_runs = 2
free_runs = 1
calibration_runs = 2
quick_runs = [2, 1, 2]
estimators = ["direct", {id = "momentum", label = "momentum K=80", params = {gain = 80.0}}]
'''


def run_cli(*args, cwd=None):
    proc = subprocess.run([sys.executable, "-m", "impactid.cli", *args], capture_output=True, text=True, cwd=cwd)
    return proc.returncode, proc.stdout, proc.stderr


def test_presets_load_and_cover_the_issue():
    sets = {n: preset(n) for n in PRESET_NAMES}
    assert sets["paper"].sensors == "ideal" and sets["paper"].links == (3,)
    assert sets["paper"].length_error_m == 0.002 and sets["paper"].mass_error_kg == 0.01
    assert sets["realistic"].sensors == "realistic"
    assert set(sets["links12"].links) == {1, 2}
    for s in sets.values():
        assert s.force_range_n == (20.0, 300.0) and s.free_runs > 0
        assert {"direct", "momentum", "kalman", "energy", "base-wrench"} <= {e.id for e in s.estimators}


@pytest.mark.parametrize(
    "mutation,message",
    [
        (lambda t: t.replace('sensors = "ideal"', 'sensors = "ideal"\ncolour = "red"'), "unknown key 'colour'"),
        (lambda t: t.replace('sensors = "ideal"', 'sensors = "perfect"'), "unknown sensors 'perfect'"),
        (lambda t: t.replace("links = [3]", "links = [4]"), "'links' must be"),
        (lambda t: t.replace('label = "momentum K=80"', 'label = "direct"'), "duplicate estimator label 'direct'"),
        (lambda t: t.replace('params = {gain = 80.0}', 'prams = {gain = 80.0}'), "unknown estimator key 'prams'"),
        (lambda t: t.replace("impact_runs = 2", "impact_runs = -1"), "'impact_runs' must be"),
        (lambda t: t + "\n[extra]\nx = 1\n", "unknown key 'extra'"),
        (lambda t: t.replace("[[set]]", "[[set]\n"), "not valid TOML"),
        (lambda t: "", "no [[set]] table"),
    ],
)
def test_bad_configs_are_refused_naming_the_key(mutation, message):
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        parse_config(mutation(GOOD), "bench.toml")
    assert "\n" not in str(info.value)


def test_band_is_the_papers_statistic():
    m = band([1.0, 2.0, 3.0, 6.0])
    assert m["mean"] == 3.0 and m["n"] == 4
    assert m["ci95"] == pytest.approx(1.96 * np.std([1, 2, 3, 6], ddof=1))
    assert band([]) == {"mean": None, "ci95": None, "n": 0}


def test_rates_count_what_they_say():
    impacts = [
        {"detected": True, "valid_detection": True, "status": "identified", "isolated_correctly": True,
         "detection_delay_ms": 2.0, "force_error_n": 0.5, "angle_error_deg": 0.1, "d_c_error_m": 0.001, "tau_ext_error_nm": [0.1, 0.2]},
        {"detected": True, "valid_detection": True, "status": "isolated", "isolated_correctly": False, "detection_delay_ms": 4.0},
        {"detected": True, "valid_detection": False, "early": True, "status": "identified"},
        {"detected": False, "status": "none"},
    ]
    free = [{"detected": False, "status": "none"}, {"detected": True, "status": "identified"}]
    m = estimator_metrics(impacts, free, "joint_torque")
    assert m["detection_rate"] == 0.5 and m["early_detection_rate"] == 0.25 and m["false_alarm_rate"] == 0.5
    assert m["isolation_accuracy"] == 0.5 and m["identification_rate"] == 0.25
    assert m["detection_delay_ms"]["median"] == 3.0 and m["tau_ext_error_nm"]["n"] == 2
    assert estimator_metrics(impacts, free, "scalar")["isolation_accuracy"] is None


def test_needed_measurements_follow_the_declarations():
    assert needed_measurements(["q", "qd", "tau_m"], ["qdd"]) == "τ_m, Q, Q̇ (Q̈ if measured)"
    assert needed_measurements(["q", "qd", "tau_m", "base_wrench"], []) == "τ_m, Q, Q̇, F_base, T_base"


def _strip_timing(results):
    return {k: v for k, v in results.items() if k != "timing"}


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory):
    """impactid bench --quick --seed 0, twice: with 2 workers and with 1."""
    base = tmp_path_factory.mktemp("bench")
    outs = []
    for workers in ("2", "1"):
        out = base / f"w{workers}"
        code, stdout, stderr = run_cli("bench", "--quick", "--seed", "0", "--workers", workers, "--out", str(out))
        assert code == 0, stderr
        outs.append(out)
    return outs


def test_quick_bench_writes_everything(quick_runs):
    out = quick_runs[0]
    for name in ("results.json", "table3.md", "report.md", "report.html"):
        assert (out / name).is_file(), name
    figures = {p.name for p in (out / "figures").iterdir()}
    for s in PRESET_NAMES:
        assert {f"snapshot_{s}.png", f"residuals_{s}.png", f"errors_{s}.png", f"delay_{s}.png"} <= figures
    assert "frequency_response.png" in figures
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "src='figures/" not in html  # self-contained
    results = json.loads((out / "results.json").read_text())
    assert set(results["scenarios"]) == set(PRESET_NAMES)
    m = results["scenarios"]["paper"]["estimators"]["direct"]
    for key in ("tau_ext_error_nm", "force_error_n", "angle_error_deg", "d_c_error_m"):
        assert set(m[key]) == {"mean", "ci95", "n"} and m[key]["n"] > 0
    for key in ("detection_delay_ms", "detection_rate", "false_alarm_rate", "isolation_accuracy", "identification_rate"):
        assert key in m
    assert set(m["detection_delay_ms"]) >= {"median", "p95"}


def test_quick_bench_is_identical_outside_timing_whatever_the_workers(quick_runs):
    a, b = (json.loads((o / "results.json").read_text()) for o in quick_runs)
    assert a["timing"]["workers"] == 2 and b["timing"]["workers"] == 1
    assert json.dumps(_strip_timing(a), sort_keys=True) == json.dumps(_strip_timing(b), sort_keys=True)
    assert (quick_runs[0] / "table3.md").read_text().split("| Cost")[0] == (quick_runs[1] / "table3.md").read_text().split("| Cost")[0]


def test_quick_bench_no_false_alarms_and_the_realistic_trade_off(quick_runs):
    results = json.loads((quick_runs[0] / "results.json").read_text())
    for name, sc in results["scenarios"].items():
        for label, m in sc["estimators"].items():
            assert m["false_alarm_rate"] == 0.0, (name, label)
    real = results["scenarios"]["realistic"]["estimators"]
    paper = results["scenarios"]["paper"]["estimators"]
    # direct without a filter needs thresholds ~20x higher on realistic sensors than the observers
    thr = results["scenarios"]["realistic"]["thresholds"]
    assert thr["direct"][0] > 5 * thr["momentum"][0] and thr["direct"][0] > 5 * thr["kalman"][0]
    # its angle error grows from paper to realistic; the observers' do not blow up
    assert real["direct"]["angle_error_deg"]["ci95"] > 3 * paper["direct"]["angle_error_deg"]["ci95"]
    for label in ("momentum", "kalman"):
        assert real[label]["angle_error_deg"]["ci95"] < real["direct"]["angle_error_deg"]["ci95"]


def test_table3_has_the_papers_columns_and_says_what_is_not_implemented(quick_runs):
    text = (quick_runs[0] / "table3.md").read_text()
    header = text.splitlines()[0]
    for column in ("This paper", "De Luca 2006", "Buondonno 2016", "Iskandar 2021", "Zurlo 2023", "Kalman variant", "direct 30 Hz"):
        assert column in header
    for row in ("| Detection |", "| Isolation |", "| Identification |", "| Method |", "| Needed measurements |",
                "False alarms", "Detection delay", "Cost"):
        assert row in text
    assert "not implemented" in text and "τ_m, Q, Q̇, F_base, T_base" in text


def test_report_rerenders_from_results_without_simulating(quick_runs, tmp_path, monkeypatch):
    import shutil

    folder = tmp_path / "copy"
    shutil.copytree(quick_runs[0], folder)
    (folder / "report.md").unlink()
    import impactid.plant.sim as sim

    monkeypatch.setattr(sim, "simulate", lambda *a, **k: (_ for _ in ()).throw(AssertionError("simulated")))
    report_mod.render(folder)
    assert (folder / "report.md").read_text() == (quick_runs[0] / "report.md").read_text()


def test_bad_config_one_line_exit_2_nothing_written(tmp_path):
    cfg = tmp_path / "bench.toml"
    cfg.write_text(GOOD.replace('sensors = "ideal"', 'sensors = "ideal"\nspeed = 3'))
    out = tmp_path / "out"
    code, stdout, stderr = run_cli("bench", "--config", str(cfg), "--out", str(out))
    assert code == 2 and "unknown key 'speed'" in stderr and len(stderr.strip().splitlines()) == 1
    assert not out.exists() and not any(p.name.startswith(".out") for p in tmp_path.iterdir())
    cfg.write_text(GOOD.replace('"direct", {', '"no_such_estimator", {'))
    code, _, stderr = run_cli("bench", "--config", str(cfg), "--out", str(out))
    assert code == 2 and "unknown estimator 'no_such_estimator'" in stderr and not out.exists()
    code, _, stderr = run_cli("bench", "--preset", "moon", "--out", str(out))
    assert code == 2 and "unknown preset 'moon'" in stderr and not out.exists()
    code, _, stderr = run_cli("report", str(tmp_path / "nowhere"))
    assert code == 2 and "no results.json" in stderr


def test_custom_config_runs_with_labels_and_params(tmp_path):
    cfg = tmp_path / "bench.toml"
    cfg.write_text(GOOD)
    out = tmp_path / "out"
    code, stdout, stderr = run_cli("bench", "--config", str(cfg), "--workers", "1", "--out", str(out))
    assert code == 0, stderr
    results = json.loads((out / "results.json").read_text())
    assert set(results["scenarios"]["tiny"]["estimators"]) == {"direct", "momentum K=80"}
    assert results["estimators"]["momentum K=80"]["params"] == {"gain": 80.0}


def test_calibrated_direct_is_five_times_better_than_the_papers_bands(quick_runs):
    from impactid.comparison.metrics import paper_band_score
    from impactid.comparison.report import PAPER_BANDS

    results = json.loads((quick_runs[0] / "results.json").read_text())
    paper = results["scenarios"]["paper"]
    m = paper["estimators"]["direct · calibrated"]
    for key, band_ in PAPER_BANDS.items():
        score = paper_band_score(m[key])
        assert score is not None and score <= band_["ci95"] / 5, (key, score)
    floor = paper["free_motion_floor_nm"]
    assert np.linalg.norm(floor["calibrated"]["median"]) < np.linalg.norm(floor["nominal"]["median"]) / 5
    assert "Self-calibrated model" in (quick_runs[0] / "report.md").read_text()
