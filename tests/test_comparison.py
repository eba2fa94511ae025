import json
import math
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from impactid.util.names import PRESET_NAMES, ROBOT_PRESETS
from impactid.report import render as report_mod
from impactid.comparison.metrics import error_stats
from impactid.util.stats import per_hour, rate
from impactid.comparison.scenarios import ConfigError, parse_config, preset
from impactid.report.table3 import needed_measurements

from conftest import call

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

PLUGINS = Path(__file__).parent / "plugins"


def run_cli(*args, cwd=None, env=None):
    proc = subprocess.run([sys.executable, "-m", "impactid", *args], capture_output=True, text=True, cwd=cwd, env=env)
    return proc.returncode, proc.stdout, proc.stderr


def test_presets_load_and_cover_the_issue():
    sets = {n: preset(n) for n in PRESET_NAMES + ROBOT_PRESETS}
    assert sets["ideal"].sensors == "ideal" and sets["ideal"].links == (3,)
    assert sets["ideal"].length_error_m == 0.002 and sets["ideal"].mass_error_kg == 0.01
    assert sets["realistic"].sensors == "realistic" and sets["realistic"].free_run_s >= 30
    assert set(sets["links12"].links) == {1, 2}
    for name in PRESET_NAMES:
        s = sets[name]
        assert s.force_range_n == (20.0, 300.0) and s.free_runs > 0
        assert "momentum" in {e.id for e in s.estimators}  # the reference every set is read against
    for name in ("ideal", "realistic", "links12", "contact", "two-contact"):  # every estimator on the same runs
        assert {"direct", "momentum", "kalman", "energy", "base-wrench"} <= {e.id for e in sets[name].estimators}
    assert {"iskandar"} <= {e.id for e in sets["redundant"].estimators} and sets["realistic-accel"].sensors == "realistic-accel"
    from impactid.robots import get_robot

    for name in ROBOT_PRESETS:
        assert sets[name].robot == name and sets[name].force_range_n == (50.0, 300.0)
        assert sets[name].links == tuple(range(1, get_robot(name).n_joints + 1))
    assert sets["contact"].contact == "body" and set(sets["contact"].contact_kinds) == {"transient", "clamping"}


@pytest.mark.parametrize(
    "mutation,message",
    [
        (lambda t: t.replace('sensors = "ideal"', 'sensors = "ideal"\ncolour = "red"'), "unknown key 'colour'"),
        (lambda t: t.replace('sensors = "ideal"', 'sensors = "perfect"'), "unknown sensors 'perfect'"),
        (lambda t: t.replace('sensors = "ideal"', 'sensors = ["ideal"]'), "unknown sensors"),
        (lambda t: t.replace("links = [3]", "links = [4]"), "'links' must be"),
        (lambda t: t.replace('label = "momentum K=80"', 'label = "direct"'), "duplicate estimator label 'direct'"),
        (lambda t: t.replace('params = {gain = 80.0}', 'prams = {gain = 80.0}'), "unknown estimator key 'prams'"),
        (lambda t: t.replace('params = {gain = 80.0}', 'params = {gain = {a = 1}}'), "must be a number"),
        (lambda t: t.replace("impact_runs = 2", "impact_runs = -1"), "'impact_runs' must be"),
        (lambda t: t.replace("impact_runs = 2", "impact_runs = 9223372036854775807"), "'impact_runs' must be"),
        (lambda t: t.replace("links = [3]", "links = [3]\nforce_range_n = [20, inf]"), "two finite numbers"),
        (lambda t: t.replace('name = "tiny"', 'name = "x/../../../tmp/ESCAPED"'), "cannot name a file"),
        (lambda t: t.replace('name = "tiny"', 'name = ".hidden"'), "cannot name a file"),
        (lambda t: t.replace('name = "tiny"', 'name = "tiny"\nrobot = "moon"'), "unknown robot 'moon'"),
        (lambda t: t + "\n[extra]\nx = 1\n", "unknown key 'extra'"),
        (lambda t: t.replace("[[set]]", "[[set]\n"), "not valid TOML"),
        (lambda t: "", "no [[set]] table"),
    ],
)
def test_bad_configs_are_refused_naming_the_key(mutation, message):
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        parse_config(mutation(GOOD), "bench.toml")
    assert "\n" not in str(info.value)


def test_rates_have_exact_intervals_and_errors_bands_and_mean_intervals():
    r = rate(55, 60)
    assert r["k"] == 55 and r["n"] == 60 and abs(r["ci95_low"] - 0.816) < 0.005 and abs(r["ci95_high"] - 0.972) < 0.005
    zero = rate(0, 10)
    assert zero["rate"] == 0 and abs(zero["ci95_high"] - 0.308) < 0.005  # 0 of 10 still allows 31 %
    assert rate(0, 0)["rate"] is None
    rng = np.random.default_rng(0)
    values = rng.normal(1.0, 2.0, 400)
    m = error_stats(values, np.random.default_rng(1))
    assert m["band95"] == pytest.approx(1.96 * values.std(ddof=1))
    lo, hi = m["mean_ci95"]
    assert lo < values.mean() < hi and 0.2 < hi - lo < 0.6  # about 2 x 1.96 x 2 / sqrt(400)
    assert m == error_stats(values, np.random.default_rng(1))  # seeded: same bytes
    alarms = per_hour(0, 0.5)
    assert alarms["per_hour"] == 0 and alarms["per_hour_ci95_high"] == pytest.approx(2 * 3.689, rel=1e-3)


def _scored_runs(sensors, estimator, seeds=(1, 2, 3)):
    """Records of impacts on link 3 (the plant's own model), as the bench scores them."""
    from impactid.comparison.runner import _score_impact
    from impactid.estimators import make
    from impactid.identification import identify_log
    from impactid.model import Planar3Model
    from impactid.plant import random_scenario, simulate
    from impactid.robots.planar_arm import RobotParams

    model = Planar3Model.from_params(RobotParams(), source="exact")
    records = []
    for seed in seeds:
        scenario_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        if sensors == "drive":  # the drive-effects test plant (conftest.DRIVE): noise of a few tenths of N m
            from conftest import DRIVE, with_plant

            scenario = with_plant(random_scenario(scenario_rng, link=3), DRIVE)
        else:
            scenario = random_scenario(scenario_rng, link=3, sensors=sensors)
        log = simulate(scenario, noise_rng)
        found = identify_log(log, make(estimator), model)
        records.append(_score_impact(estimator, "joint_torque", found.residual, log, found.collisions, scenario,
                                     found.thresholds, True))
    return records


def test_error_bar_coverage_never_counts_bars_at_rounding_level():
    """Ideal sensors and the plant's own model, direct estimation (no lag): the residual, and so every error bar
    and every error, is rounding; coverage is then not applicable (never a k/n that another machine's
    arithmetic changes).  On noisy sensors (the drive-effects test plant, momentum observer) the bars are
    physical and counted.  Each side is orders of magnitude from the floor."""
    from impactid.comparison.metrics import ERROR_BAR_FLOOR, _coverage, has_error_bar
    from impactid.report.render import _error_bar_table

    ideal, realistic = _scored_runs("ideal", "direct"), _scored_runs("drive", "momentum")
    assert all("magnitude_std" in r for r in ideal + realistic)
    assert all(r["magnitude_std"] <= 1e-3 * ERROR_BAR_FLOOR * r["true_magnitude"] for r in ideal)
    assert all(r["magnitude_std"] >= 1e3 * ERROR_BAR_FLOOR * r["true_magnitude"] for r in realistic)
    assert not any(has_error_bar(r) for r in ideal) and all(has_error_bar(r) for r in realistic)
    none = _coverage(ideal)
    assert none["applicable"] is False and none["rounding_level"] == 3
    assert all(none[q]["n"] == 0 and none[q]["rate"] is None and none[q]["median_std"] is None
               for q in ("magnitude", "angle", "d_c"))
    counted = _coverage(realistic)
    assert counted["applicable"] and counted["rounding_level"] == 0 and counted["magnitude"]["n"] == 3
    assert counted["magnitude"]["median_std"] > 0.01
    mixed = _coverage(ideal + realistic)
    assert mixed["rounding_level"] == 3 and mixed["magnitude"]["n"] == 3
    assert mixed["magnitude"]["k"] == counted["magnitude"]["k"]
    results = {"scenarios": {"s": {"planar": True, "estimators": {"direct": {"error_bars": none, "structure_match": True}}}},
               "order": {"estimators": ["direct"]}}
    table = _error_bar_table(results, "s")
    assert "n/a: σ at rounding level (3 contacts)" in table[-1] and not re.search(r"\d+/\d+", table[-1])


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


def test_quick_bench_writes_everything_with_intervals(quick_runs):
    out = quick_runs[0]
    for name in ("results.json", "table3.md", "report.md", "report.html", ".impactid.json"):
        assert (out / name).is_file(), name
    figures = {p.name for p in (out / "figures").iterdir()}
    for s in PRESET_NAMES:
        assert {f"snapshot_{s}.png", f"residuals_{s}.png", f"errors_{s}.png", f"delay_{s}.png"} <= figures
    assert "frequency_response.png" in figures
    results = json.loads((out / "results.json").read_text())
    assert set(results["scenarios"]) == set(PRESET_NAMES)
    m = results["scenarios"]["ideal"]["estimators"]["direct"]
    for key in ("detection", "isolation", "identification", "early_detection"):
        assert set(m[key]) == {"k", "n", "rate", "ci95_low", "ci95_high"}, key
    assert len(m["tau_ext_error_nm"]) == 3  # per joint, not pooled
    for key in ("force_error_n", "angle_error_deg", "d_c_error_m"):
        assert {"band95", "mean_ci95", "n", "mean", "paper_score"} <= set(m[key]) and m[key]["n"] > 0
    assert {"per_hour", "per_hour_ci95_high", "hours", "k"} <= set(m["false_alarms"])
    assert set(results["timing"]["phases_s"]) >= {"excitation", "calibration", "evaluation", "speed", "report"}
    assert results["timing"]["cpu_s"]["simulate"] > 0
    checked = 0
    for sc in results["scenarios"].values():  # every interval of every set and estimator holds its value
        for label, m in sc["estimators"].items():
            for key in ("detection", "detection_detectable", "early_detection", "isolation", "identification"):
                if m.get(key) is not None:
                    _check_rate(m[key], f"{label} {key}")
                    checked += 1
            for key in ("tau_ext_error_nm", "force_error_n", "angle_error_deg", "d_c_error_m"):
                for e in (m[key] if isinstance(m.get(key), list) else [m.get(key)]):
                    if e is not None and e["n"]:
                        _check_error(e, f"{label} {key}")
                        checked += 1
            _check_per_hour(m["false_alarms"], label)
    assert checked > 100


def _check_rate(r, what):
    """k of n, its rate, and the exact (Clopper-Pearson) interval, recomputed from the beta quantiles."""
    from scipy.stats import beta

    k, n = r["k"], r["n"]
    assert isinstance(k, int) and isinstance(n, int) and 0 <= k <= n, (what, r)
    if n == 0:
        assert r["rate"] is None and r["ci95_low"] is None and r["ci95_high"] is None, (what, r)
        return
    low = 0.0 if k == 0 else beta.ppf(0.025, k, n - k + 1)
    high = 1.0 if k == n else beta.ppf(0.975, k + 1, n - k)
    assert r["rate"] == pytest.approx(k / n, rel=1e-12), (what, r)
    assert 0.0 <= r["ci95_low"] <= r["rate"] <= r["ci95_high"] <= 1.0, (what, r)
    assert r["ci95_low"] == pytest.approx(low, abs=1e-9) and r["ci95_high"] == pytest.approx(high, abs=1e-9), (what, r)


def _check_error(e, what):
    """An error's spread band, the interval of its mean (holding the mean) and |mean| + band95."""
    assert e["n"] >= 1 and math.isfinite(e["mean"]) and e["std"] >= 0, (what, e)
    assert e["band95"] == pytest.approx(1.96 * e["std"], rel=1e-12, abs=1e-300), (what, e)
    low, high = e["mean_ci95"]
    assert low <= e["mean"] <= high, (what, e)
    if e["n"] > 1 and e["std"] > 0:  # a bootstrap interval of the mean spans about 2 x 1.96 sigma / sqrt(n)
        assert 0 < high - low <= 4 * 1.96 * e["std"] / math.sqrt(e["n"]), (what, e)
    assert e["paper_score"] == pytest.approx(abs(e["mean"]) + e["band95"], rel=1e-12, abs=1e-300), (what, e)


def _check_per_hour(f, what):
    """k false alarms in T hours: k / T and the exact Poisson interval, recomputed from the gamma quantiles."""
    from scipy.stats import gamma

    k, hours = f["k"], f["hours"]
    assert k >= 0 and hours > 0, (what, f)
    assert f["per_hour"] == pytest.approx(k / hours, rel=1e-12), (what, f)
    assert f["per_hour_ci95_high"] == pytest.approx(gamma.ppf(0.975, k + 1) / hours, rel=1e-9), (what, f)
    assert f["per_hour_ci95_low"] <= f["per_hour"] <= f["per_hour_ci95_high"], (what, f)


def test_excitation_runs_report_their_simulation_and_the_bench_counts_it():
    """``simulation_only_s`` is every simulation the bench ran: an excitation run times its simulation (not its
    calibration), and the results add it to the evaluation's."""
    from impactid.comparison.results import build_results
    from impactid.comparison.runner import Task, run_excitation

    out = run_excitation(Task(0, preset("realistic"), "excitation", 0, 0))
    assert out["model"] is not None and 0 < out["phase_s"]["simulate"]
    raw = {"sets": (), "runs": {}, "calibrated": {}, "thresholds": {}, "tuned": {}, "failed_tasks": 0,
           "phases_s": {}, "wall_s": 1.0, "excitation_cpu_s": {"simulate": 3.0}}
    assert build_results(raw, seed=0, quick=True, workers=2, speed={})["timing"]["simulation_only_s"] == 1.5


def test_quick_bench_is_identical_outside_timing_whatever_the_workers(quick_runs):
    a, b = (json.loads((o / "results.json").read_text()) for o in quick_runs)
    assert a["timing"]["workers"] == 2 and b["timing"]["workers"] == 1
    assert json.dumps(_strip_timing(a), sort_keys=True) == json.dumps(_strip_timing(b), sort_keys=True)


def test_quick_bench_no_false_alarms_and_the_realistic_trade_off(quick_runs):
    """No false alarm anywhere; the realistic plant (a real robot's friction, rotor inertia and noise, scaled
    from the UR10 anchor) needs thresholds an order of magnitude above the paper's ideal set-up, the more for
    direct without a filter (it differentiates noisy velocities)."""
    results = json.loads((quick_runs[0] / "results.json").read_text())
    for name, sc in results["scenarios"].items():
        for label, m in sc["estimators"].items():
            assert m["false_alarms"]["k"] == 0, (name, label)
    thr = results["scenarios"]["realistic"]["thresholds"]
    ideal = results["scenarios"]["ideal"]["thresholds"]
    for label in ("momentum", "kalman", "direct"):
        assert min(a / b for a, b in zip(thr[label], ideal[label])) > 10.0, label
    assert thr["direct"][0] > 2 * thr["momentum"][0] and thr["direct"][0] > 2 * thr["kalman"][0]
    body = results["scenarios"]["contact"]["estimators"]["momentum"]["body_contacts"]["all"]
    assert body["contacts"] > 0 and body["limit_reached"]["n"] == body["contacts"]


def test_detectable_contacts_split_at_threshold_plus_floor(quick_runs):
    """Guaranteed + marginal = detectable; a contact above threshold + free-motion floor is never missed."""
    results = json.loads((quick_runs[0] / "results.json").read_text())
    for name, sc in results["scenarios"].items():
        for label, m in sc["estimators"].items():
            if m.get("isolation") is None:  # a scalar residual: its threshold is not in N m
                continue
            if label.startswith("zurlo"):  # energy AND momentum: above the joint thresholds guarantees nothing
                assert "detection_guaranteed" not in m, (name, label)
                continue
            if m.get("two_contact"):  # two contacts at once: scored by what the event reports of each
                continue
            assert "detection_guaranteed" in m, (name, label, sorted(m))
            sure, marginal = m["detection_guaranteed"], m["detection_marginal"]
            assert sure["n"] + marginal["n"] == m["detection_detectable"]["n"], (name, label)
            assert sure["k"] + marginal["k"] == m["detection_detectable"]["k"], (name, label)
            assert sure["k"] == sure["n"], (name, label)


def test_table3_separates_the_papers_marks_from_measurements_on_one_line_each(quick_runs):
    """The paper's five columns, its rows first (marked "(paper)"), then what is implemented and measured; every
    other estimator in a second table, never as a column of the paper's."""
    text = (quick_runs[0] / "table3.md").read_text()
    paper_table, _, rest = text.partition("\n\n")
    lines = [line for line in paper_table.splitlines() if line.startswith("|")]
    header = lines[0]
    columns = ("This paper", "De Luca 2006", "Buondonno 2016", "Iskandar 2021", "Zurlo 2023")
    assert all(column in header for column in columns) and header.count("|") == len(columns) + 2, header
    rows = [line.split(" | ")[0].strip("| ") for line in lines[2:]]
    assert rows[:5] == ["Detection (paper)", "Isolation (paper)", "Identification (paper)", "Method (paper)",
                        "Needed measurements (paper)"], rows
    for row in ("Implemented as", "Measurements used", "Measured on", "Detection, measured", "False alarms, measured"):
        assert row in rows, row
    assert "not implemented" not in text and "τ_m, Q, Q̇, F_base, T_base" in paper_table
    assert "| kalman |" in rest and "| direct 30 Hz |" in rest  # the other estimators: rows of the second table


def test_calibrated_rows_on_ideal_sensors_are_labelled_as_measuring_the_simulator(quick_runs):
    results = json.loads((quick_runs[0] / "results.json").read_text())
    ideal = results["scenarios"]["ideal"]
    assert ideal["estimators"]["direct · calibrated"]["structure_match"] is True
    assert ideal["estimators"]["direct"]["structure_match"] is False
    report = (quick_runs[0] / "report.md").read_text()
    assert "| direct · calibrated ‡ |" in report and "measure the" in report


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.open, self.tables = [], [], 0

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append(dict(attrs)["src"])
        elif tag not in ("br", "hr", "meta"):
            self.open.append(tag)
        if tag == "table":
            self.tables += 1

    def handle_endtag(self, tag):
        assert self.open and self.open[-1] == tag, (tag, self.open[-3:])
        self.open.pop()


def test_html_report_parses_embeds_every_figure_and_does_not_overflow(quick_runs):
    import base64

    html_text = (quick_runs[0] / "report.html").read_text()
    page = _Page()
    page.feed(html_text)
    assert page.open == [] and page.tables >= 4
    md_figures = re.findall(r"\]\((figures/[^)]+)\)", (quick_runs[0] / "report.md").read_text())
    assert len(page.images) == len(md_figures) > 0
    for src in page.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    for rel in md_figures:
        assert (quick_runs[0] / rel).is_file()
    # wide tables scroll inside their box instead of overflowing the page
    assert "overflow-x:auto" in html_text


def test_report_rerenders_from_results_without_simulating(quick_runs, tmp_path, monkeypatch):
    """Rendering reads results.json only: PyBullet never steps (whatever name a caller binds the simulation
    by, and though the plant reuses an open client, every simulated sample is a stepSimulation) and no
    estimator is reset.  The counters are shown to see a simulation and an estimator first, so the guard can
    trigger."""
    import shutil
    from collections import Counter

    import pybullet

    import impactid.plant
    from impactid.estimators import make
    from impactid.estimators.base import Estimator
    from impactid.model import Planar3Model
    from impactid.robots.planar_arm import RobotParams

    work: Counter[str] = Counter()
    step, reset = pybullet.stepSimulation, Estimator.reset

    def counted_step(*a, **k):
        work["pybullet.stepSimulation"] += 1
        return step(*a, **k)

    def counted_reset(self, *a, **k):
        work[f"{self.id}.reset"] += 1
        return reset(self, *a, **k)

    monkeypatch.setattr(pybullet, "stepSimulation", counted_step)
    monkeypatch.setattr(Estimator, "reset", counted_reset)
    for _ in range(2):  # the second run reuses the process's open client: still counted
        log = impactid.plant.simulate(impactid.plant.free_scenario(np.random.default_rng(0), duration=0.05),
                                      np.random.default_rng(1))
    make("momentum").reset(Planar3Model.from_params(RobotParams()), log.dt)
    assert work["pybullet.stepSimulation"] >= 2 * log.n_samples and work["momentum.reset"] == 1, work  # they see both
    work.clear()

    folder = tmp_path / "copy"
    shutil.copytree(quick_runs[0], folder)
    (folder / "report.md").unlink()
    report_mod.render(folder)
    assert not work, work
    assert (folder / "report.md").read_text() == (quick_runs[0] / "report.md").read_text()


def test_tampered_results_are_one_line_errors(quick_runs, tmp_path, capsys):
    import shutil

    folder = tmp_path / "copy"
    shutil.copytree(quick_runs[0], folder)
    results = json.loads((folder / "results.json").read_text())
    results["order"]["sets"] = ["../../ESCAPED"]
    results["scenarios"] = {"../../ESCAPED": results["scenarios"]["ideal"]}
    (folder / "results.json").write_text(json.dumps(results))
    code, _, err = call(capsys, "report", str(folder))
    assert code == 2 and "cannot name a file" in err and not (tmp_path / "ESCAPED").exists()
    (folder / "results.json").write_text(json.dumps({**results, "scenarios": {"x": {"estimators": 3}}, "order": {"sets": ["x"], "estimators": []}}))
    code, _, err = call(capsys, "report", str(folder))
    assert code == 2 and len(err.strip().splitlines()) == 1


# ---------------------------------------------------------------------------------- output folders
def test_outputs_never_touch_what_impactid_did_not_write(tmp_path, capsys):
    cfg = tmp_path / "bench.toml"
    cfg.write_text(GOOD)
    user = tmp_path / "thesis"
    user.mkdir()
    (user / "thesis.tex").write_text("my thesis")
    code, _, err = call(capsys, "bench", "--config", str(cfg), "--out", str(user))
    assert code == 2 and "non-empty folder impactid did not write" in err
    assert (user / "thesis.tex").read_text() == "my thesis" and sorted(p.name for p in user.iterdir()) == ["thesis.tex"]
    afile = tmp_path / "results"
    afile.write_text("x")
    code, _, err = call(capsys, "bench", "--config", str(cfg), "--out", str(afile))
    assert code == 2 and "is a file" in err and afile.read_text() == "x"
    out = tmp_path / "out"
    assert call(capsys, "bench", "--config", str(cfg), "--workers", "1", "--out", str(out))[0] == 0
    (out / "notes.txt").write_text("mine")  # a user's file in an impactid folder survives a rerun
    assert call(capsys, "bench", "--config", str(cfg), "--workers", "1", "--out", str(out))[0] == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert not [p for p in out.iterdir() if p.name.startswith(".impactid-staging")]
    mode = (out / "results.json").stat().st_mode & 0o777
    assert mode == 0o644 or mode & 0o044  # the umask's permissions, not mkstemp's 0600


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path):
    from impactid.io.outputs import OutputError, OutputFolder

    with OutputFolder(tmp_path / "out", "bench") as first:
        first.write_text("a.txt", "1")
        with pytest.raises(OutputError, match="another impactid run is writing"):
            OutputFolder(tmp_path / "out", "bench").__enter__()
        first.commit()
    assert (tmp_path / "out" / "a.txt").read_text() == "1"


def test_bad_config_one_line_exit_2_nothing_written(tmp_path, capsys):
    cfg = tmp_path / "bench.toml"
    cfg.write_text(GOOD.replace('sensors = "ideal"', 'sensors = "ideal"\nspeed = 3'))
    out = tmp_path / "out"
    code, stdout, stderr = call(capsys, "bench", "--config", str(cfg), "--out", str(out))
    assert code == 2 and "unknown key 'speed'" in stderr and len(stderr.strip().splitlines()) == 1
    assert not out.exists()
    cfg.write_text(GOOD.replace('"direct", {', '"no_such_estimator", {'))
    code, _, stderr = call(capsys, "bench", "--config", str(cfg), "--out", str(out))
    assert code == 2 and "unknown estimator 'no_such_estimator'" in stderr and not out.exists()
    code, _, stderr = call(capsys, "bench", "--preset", "moon", "--out", str(out))
    assert code == 2 and "invalid choice: 'moon'" in stderr and not out.exists()
    code, _, stderr = call(capsys, "report", str(tmp_path / "nowhere"))
    assert code == 2 and "no results.json" in stderr


# ---------------------------------------------------------------------------------- plugin isolation
def test_a_bad_plugin_is_marked_failed_and_the_others_complete(tmp_path):
    cfg = tmp_path / "bench.toml"
    entries = ", ".join(f'"bad_plugins:{name}"' for name in ("Raises", "Exits", "Sleeps", "WrongShape", "Writes", "Nan"))
    cfg.write_text(GOOD.replace('"direct", {', f'"direct", {entries}, {{'))
    out = tmp_path / "out"
    env = {"PYTHONPATH": str(PLUGINS), "PATH": "/usr/bin:/bin"}
    code, stdout, stderr = run_cli("bench", "--config", str(cfg), "--workers", "1", "--time-limit", "2", "--out", str(out),
                                   env=env)
    assert code == 0, stderr
    est = json.loads((out / "results.json").read_text())["scenarios"]["tiny"]["estimators"]
    assert est["direct"]["detection"]["n"] == 2 and "failed" not in est["direct"]
    reasons = {label: est[label].get("failed", "") for label in est if label.startswith("bad_plugins")}
    assert "RuntimeError: plugin bug" in reasons["bad_plugins:Raises"]
    assert "SystemExit(0)" in reasons["bad_plugins:Exits"]
    assert "time limit of 2 s" in reasons["bad_plugins:Sleeps"]
    assert "shape (" in reasons["bad_plugins:WrongShape"] and "expected" in reasons["bad_plugins:WrongShape"]
    assert "read-only" in reasons["bad_plugins:Writes"]
    assert "non-finite" in reasons["bad_plugins:Nan"]
    assert "failed" in (out / "report.md").read_text()


def test_custom_config_runs_with_labels_and_params(tmp_path, capsys):
    cfg = tmp_path / "bench.toml"
    cfg.write_text(GOOD)
    out = tmp_path / "out"
    code, stdout, stderr = call(capsys, "bench", "--config", str(cfg), "--workers", "1", "--out", str(out))
    assert code == 0, stderr
    results = json.loads((out / "results.json").read_text())
    assert set(results["scenarios"]["tiny"]["estimators"]) == {"direct", "momentum K=80"}
    assert results["estimators"]["momentum K=80"]["params"] == {"gain": 80.0}
    assert "not run" in (out / "table3.md").read_text()  # no kalman in this benchmark: not run, not "not implemented"


def test_a_non_finite_figure_is_written_as_null_and_listed():
    """results.json is strict JSON: a figure that is not finite is null, and its path is listed."""
    from impactid.comparison.results import dumps

    data = json.loads(dumps({"scenarios": {"s": {"ratio": float("nan"), "band": [1.0, float("inf")]}}, "ok": 2.0}))
    assert data["scenarios"]["s"]["ratio"] is None and data["scenarios"]["s"]["band"] == [1.0, None]
    assert data["non_finite"] == ["/scenarios/s/band/1", "/scenarios/s/ratio"] and data["ok"] == 2.0
