"""Threshold tuning, sweeps and the executors: rates that hold, bands that help, the same rows anywhere."""

import json
import math
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from impactid.comparison.executors import Executor
from impactid.identification.detect import DetectorConfig, detect
from impactid.tuning import ThresholdBand, fit_band, threshold_for_rate

from conftest import call, simulated


def _ar_noise(rng, n, dt=1e-3, tau=0.02, sigma=0.3):
    """Coloured noise like an observer's free-motion residual: AR(1) with time constant tau."""
    from impactid.util.signals import first_order

    a = np.exp(-dt / tau)
    return first_order(rng.normal(0, sigma * np.sqrt(1 - a * a), (n, 1)), a, 1.0)


def _count_bounds(target: float, fresh_hours: float, choice, p: float = 1e-3) -> tuple[int, int]:
    """The alarms a threshold tuned for ``target`` per hour may give in ``fresh_hours`` (two-sided, ``p`` out).

    Upper: the Poisson quantile of the expected count target x T (the tuner promises at most the target; its
    exponential tail errs towards fewer).  Lower: the same quantile of the count at the fit's lower bound:
    with n excursion peaks over tau hours and L = ln(n / (tau target)), the fitted rate at the threshold,
    (n / tau) exp(-L), has a log-standard error sqrt((1 + L^2) / n) (the count n and the mean excess, each
    1/sqrt(n) relative), so the true rate may be exp(-z sqrt((1 + L^2) / n)) of the target.
    """
    from scipy.stats import norm, poisson

    expected = target * fresh_hours
    log_rate = math.log(choice.n_peaks / (choice.hours * target))
    sigma = math.sqrt((1.0 + log_rate**2) / choice.n_peaks)
    low = poisson.ppf(p / 2, expected * math.exp(-norm.ppf(1 - p / 2) * sigma))
    return int(low), int(poisson.ppf(1 - p / 2, expected))


def test_extrapolated_thresholds_keep_their_rate_on_fresh_data():
    rng = np.random.default_rng(0)
    dt = 1e-3
    short = [_ar_noise(rng, 180_000)]  # 3 min to tune on
    fresh = _ar_noise(rng, 7_200_000)  # 2 h to check on
    for target in (1.0, 100.0):
        (choice,) = threshold_for_rate(short, dt, target, DetectorConfig(floor=1e-6))
        assert choice.method == "extrapolated" and choice.n_peaks >= 10
        count = len(detect(fresh, np.array([choice.value]), dt, DetectorConfig(floor=1e-6)))
        low, high = _count_bounds(target, 2.0, choice)
        assert low <= count <= high, (target, count, low, high)  # 1/h: 0..8 of 2 expected; 100/h: 51..248 of 200
    (counted,) = threshold_for_rate([fresh], dt, 100.0, DetectorConfig(floor=1e-6))
    assert counted.method == "counted"
    assert 150 <= len(detect(fresh, np.array([counted.value]), dt, DetectorConfig(floor=1e-6))) <= 200


def test_a_band_is_tight_at_rest_and_wide_in_motion():
    rng = np.random.default_rng(1)
    dt, n = 1e-3, 120_000
    t = np.arange(n) * dt
    qd = np.column_stack([np.clip(np.sin(2 * np.pi * 0.1 * t), 0, None) * 2.0, np.zeros(n)])  # half the time at rest
    scale = 0.05 + 0.5 * np.abs(qd[:, 0])
    residual = _ar_noise(rng, n) * scale[:, None] / 0.3
    band = fit_band([residual], [qd], dt, 10.0, DetectorConfig(floor=1e-6))
    (constant,) = threshold_for_rate([residual], dt, 10.0, DetectorConfig(floor=1e-6))
    rest = band.at_rest()[0]
    assert rest < 0.3 * constant.value  # far tighter at rest
    fast = band.at(np.array([2.0]), np.array([0.0]))[0, 0]
    assert fast > rest * 3
    # the same false-alarm target on fresh data of the same kind
    fresh = _ar_noise(np.random.default_rng(2), n) * scale[:, None] / 0.3
    from impactid.tuning import motion_features

    thr = band.at(*motion_features(qd, dt))
    assert len(detect(fresh, thr, dt, DetectorConfig(floor=1e-6))) <= 5
    doc = band.to_dict()
    again = ThresholdBand.from_dict(json.loads(json.dumps(doc)), 1, "band.json")
    np.testing.assert_array_equal(again.level, band.level)
    # the error level the band implies follows the true standard deviation (0.05 at rest, 1.05 at 2 rad/s)
    from types import SimpleNamespace

    level = band.error_level(SimpleNamespace(qd=qd, dt=dt))[:, 0]
    rest_rows, fast_rows = qd[:, 0] == 0, qd[:, 0] > 1.9
    assert 0.5 < np.median(level[rest_rows]) / 0.05 < 2.0
    assert 0.5 < np.median(level[fast_rows]) / np.median(scale[fast_rows]) < 2.0


TINY = '''
[[set]]
name = "tiny"
sensors = "realistic"
links = [2, 3]
impact_runs = 6
free_runs = 1
calibration_runs = 1
force_range_n = [50, 300]
estimators = ["momentum", "direct", "energy"]
'''


def test_tune_writes_thresholds_that_identify_and_bench_use(tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    out = tmp_path / "tune"
    code, stdout, err = call(capsys, "tune", "--config", str(cfg), "--impact-runs", "6", "--free-hours", "0.01",
                             "--workers", "1", "--out", str(out))
    assert code == 0, err
    doc = json.loads((out / "thresholds.json").read_text())
    assert set(doc["estimators"]) == {"momentum", "direct", "energy"} and doc["robot"] == "planar3"
    res = json.loads((out / "tune.json").read_text())
    mom = res["estimators"]["momentum"]
    assert len(mom["curves"]["constant"]) == len(mom["curves"]["band"]) > 5
    point = mom["at_target"]["constant"]
    assert {"k", "n", "ci95_low", "ci95_high"} <= set(point["detection"]) and "per_hour_ci95_high" in point["false_alarms"]
    assert (out / "figures" / "operating_curves.png").is_file() and "Operating" not in stdout
    log = tmp_path / "run.csv"
    simulated(3, 3, "realistic").save(log)
    code, stdout, err = call(capsys, "identify", str(log), "--thresholds", str(out / "thresholds.json"), "--json")
    assert code == 0, err
    used = json.loads(stdout)["thresholds"]
    if mom["use"] == "constant":
        np.testing.assert_allclose(used, mom["constant"])
    bench = tmp_path / "bench"
    code, _, err = call(capsys, "bench", "--config", str(cfg), "--thresholds", str(out / "thresholds.json"),
                        "--workers", "1", "--out", str(bench))
    assert code == 0, err
    stored = json.loads((bench / "results.json").read_text())
    assert stored["scenarios"]["tiny"]["thresholds"]["momentum"] == pytest.approx(mom["constant"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**doc, "robot": "iiwa"}))
    code, _, err = call(capsys, "identify", str(log), "--thresholds", str(bad))
    assert code == 2 and "tuned on 'iiwa'" in err and len(err.strip().splitlines()) == 1
    code, _, err = call(capsys, "identify", str(log), "--estimator", "kalman", "--thresholds", str(out / "thresholds.json"))
    assert code == 2 and "no thresholds for estimator 'kalman'" in err


SPEC = '''
[base]
preset = "realistic"
impact_runs = 6
free_runs = 1
calibration_runs = 1
models = ["nominal"]

[grid]
inertia_error_rel = [0.0, 0.2]

[[estimator]]
id = "momentum"
params = {gain = [20.0, 80.0]}
'''


def _without_timing(csv_text):
    lines = csv_text.splitlines()
    col = lines[0].split(",").index("cost_us_per_sample")
    return [",".join(c for i, c in enumerate(line.split(",")) if i != col) for line in lines]


def test_a_sweep_gives_the_same_rows_on_the_local_pool_and_on_dask(tmp_path, capsys):
    spec = tmp_path / "sweep.toml"
    spec.write_text(SPEC)
    code, local_out, err = call(capsys, "sweep", str(spec), "--workers", "2", "--out", str(tmp_path / "local"))
    assert code == 0, err
    code, dask_out, err = call(capsys, "sweep", str(spec), "--executor", "dask", "--workers", "2", "--out",
                               str(tmp_path / "dask"))
    assert code == 0, err
    a, b = (tmp_path / "local" / "sweep.csv").read_text(), (tmp_path / "dask" / "sweep.csv").read_text()
    assert _without_timing(a) == _without_timing(b) and len(a.splitlines()) == 1 + 4 * (6 + 1)
    meta = json.loads((tmp_path / "dask" / "sweep.json").read_text())["meta"]
    assert meta["points"] == 4 and meta["overhead_fraction"] >= 0 and "dask" in meta["executor"]
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "local" / "sweep.parquet")
    assert table.num_rows == len(a.splitlines()) - 1 and "estimator0.gain" in table.column_names


@pytest.mark.parametrize(
    "text,needle",
    [
        (SPEC.replace("[grid]", "[gird]"), "unknown key 'gird'"),
        (SPEC.replace("inertia_error_rel = [0.0, 0.2]", "inertia_error_rel = 0.1"), "must be a non-empty list"),
        (SPEC.replace("inertia_error_rel = [0.0, 0.2]", "inertia_error_rel = [0.0, 0.9]"), "'inertia_error_rel' must be"),
        (SPEC.replace('id = "momentum"', 'id = "nope"'), "unknown estimator 'nope'"),
        (SPEC.replace("gain = [20.0, 80.0]", "gain = {low = 1, high = 5}"), "needs [random] samples"),
        (SPEC + "\n[random]\nsamples = 0\n", "[random] needs samples"),
    ],
)
def test_bad_sweep_specs_are_one_line_errors(text, needle, tmp_path, capsys):
    spec = tmp_path / "sweep.toml"
    spec.write_text(text)
    code, _, err = call(capsys, "sweep", str(spec), "--out", str(tmp_path / "out"))
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def _kill_once(item):
    """Kill the worker running the first attempt at item 3 (a marker file makes the retry succeed)."""
    value, marker = item
    if value == 3 and not Path(marker).exists():
        Path(marker).write_text("killed")
        os.kill(os.getpid(), signal.SIGKILL)
    return value * value


@pytest.mark.parametrize("kind", ["local", "dask"])
def test_a_killed_worker_is_retried_and_reported(kind, tmp_path):
    items = [(k, str(tmp_path / "marker")) for k in range(8)]
    with Executor(kind, 2, chunk=1) as ex:
        out = ex.map(_kill_once, items, progress=False)
        retried = ex.retried + ex.lost_workers
    assert out == [k * k for k in range(8)] and retried >= 1
