"""The README shows what the project ships: its Quick start and the reference run's Table 3."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_start_has_exactly_two_commands_and_ci_runs_the_second():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start\s+```bash\n(.*?)```", text, re.S)
    assert block, "no Quick start block"
    commands = [line for line in block.group(1).splitlines() if line.strip()]
    assert len(commands) == 2
    assert commands[0].endswith("impactid bench")
    assert commands[1] in (ROOT / ".ci" / "run").read_text()


def test_readme_table3_is_the_committed_reference_run():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- table3:begin -->\n(.*?)<!-- table3:end -->", text, re.S)
    assert block, "README has no Table 3 block"
    reference = (ROOT / "reports" / "reference" / "table3.md").read_text()
    assert block.group(1) == reference, "README's Table 3 differs from reports/reference/table3.md"


def test_every_generated_readme_block_equals_its_committed_report():
    """Table 3, the robots table and the real-UR10 section are what tools/readme_blocks.py makes of the
    committed reports (run it after regenerating one)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("readme_blocks", ROOT / "tools" / "readme_blocks.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    text = (ROOT / "README.md").read_text()
    assert tool.filled(text, tool.blocks(ROOT)) == text, "a README block differs: run python tools/readme_blocks.py"


def _plugin_source():
    text = (ROOT / "README.md").read_text()
    guide = text[text.index("## Writing an estimator"):]
    return re.search(r"```python\n(.*?)```", guide, re.S).group(1)


def test_the_reports_the_readme_cites_are_in_the_repository():
    """The README's measured tables come from committed result files (a clean clone has them)."""
    import re

    text = (ROOT / "README.md").read_text()
    cited = {c for c in re.findall(r"`(reports/[\w./-]+)`", text)
             if not c.startswith("reports/bench")}  # bench, bench-PRESET: the user's own output
    assert cited and all((ROOT / c).exists() for c in cited), sorted(c for c in cited if not (ROOT / c).exists())
    for robot in ("iiwa", "panda", "ur5"):
        results = ROOT / "reports" / "robots" / robot / "results.json"
        assert results.is_file() and (results.parent / "report.md").is_file(), robot
    assert (ROOT / "reports" / "real-ur10" / "replay.json").is_file()
    assert (ROOT / "reports" / "reference" / "results.json").is_file()


def test_the_worked_plugin_typed_from_the_readme_passes_conformance_and_runs_in_bench(tmp_path, monkeypatch):
    import json
    import subprocess
    import sys
    import warnings

    (tmp_path / "second_order.py").write_text(_plugin_source())
    monkeypatch.syspath_prepend(str(tmp_path))
    from second_order import SecondOrderObserver

    from impactid.testing import check_estimator

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # it declares its residual dynamics: no warning either
        check_estimator(SecondOrderObserver())
        check_estimator(SecondOrderObserver(), robot="iiwa")
    est = SecondOrderObserver(bandwidth=60.0)
    from impactid.model import Planar3Model
    from impactid.robots.planar_arm import RobotParams

    est.reset(Planar3Model.from_params(RobotParams()), 1e-3)
    assert abs(est.residual_delay() - 2 / 60.0) < 2e-3  # two first-order stages: about 2 / w
    cfg = tmp_path / "bench.toml"
    cfg.write_text('[[set]]\nname = "tiny"\nsensors = "realistic"\nlinks = [3]\nforce_range_n = [150.0, 300.0]\n'
                   'impact_runs = 3\nfree_runs = 1\n'
                   'calibration_runs = 2\nestimators = ["momentum", "second_order:SecondOrderObserver"]\n')
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-m", "impactid", "bench", "--config", str(cfg), "--workers", "1", "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    est = json.loads((tmp_path / "out" / "results.json").read_text())["scenarios"]["tiny"]["estimators"]
    label = "second_order:SecondOrderObserver"
    assert "failed" not in est[label] and est[label]["detection"]["k"] == 3 and "warning" not in proc.stdout


def test_a_plugin_without_residual_dynamics_is_warned_about(tmp_path, monkeypatch):
    import warnings

    source = _plugin_source()
    cut = source.index("    def residual_matrices")
    (tmp_path / "second_order_bare.py").write_text(source[:cut])
    monkeypatch.syspath_prepend(str(tmp_path))
    from second_order_bare import SecondOrderObserver

    from impactid.testing import check_estimator

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_estimator(SecondOrderObserver())
    assert any("declares no residual dynamics" in str(w.message) for w in caught)


def test_the_readme_api_snippet_runs_and_prints_the_events(capsys, monkeypatch):
    """The "Python API" section's example, run as written from the repository root."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python API"):]
    source = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(ROOT)
    exec(compile(source, "README.md (Python API)", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("ur10 4544 samples; the clock jitters")
    events = out[1:]
    assert events and all(" s  " in line and "link " in line and "|F| = " in line for line in events)


def test_the_readme_online_snippet_streams_identifys_events(capsys, monkeypatch):
    """The "Online use" section's Monitor example (at most 10 lines), run as written: a detection, then the
    identification that ``api.identify`` gives for the same log."""
    from impactid import api

    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Online use"):]
    source = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(source.strip().splitlines()) <= 10
    monkeypatch.chdir(ROOT)
    exec(compile(source, "README.md (Online use)", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == ["detection", "identification"]
    log, _ = api.simulate("paper", seed=0)
    offline = api.identify(api.RobotLog(log=log, robot=api.robot_of(log), model=api.model_for(api.robot_of(log)),
                                        note=None, source="simulated")).collisions
    assert len(offline) == 1
    first = offline[0]
    assert f"t = {first.t_detect:.3f} s  link {first.link}  {first.status}" in out[1]


def _robots_rows():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- robots:begin -->\n(.*?)<!-- robots:end -->", text, re.S).group(1)
    rows = [line.split(" | ") for line in block.splitlines()[2:] if line.startswith("| `")]
    return [([c.strip(" |`") for c in row]) for row in rows]


def test_the_readme_robot_table_counts_every_impact_and_no_simulator_check():
    """Headlines over every impact: each row's detection and points-claimed denominators are the set's impact
    runs, its isolation denominator the detected ones; no row whose model has the plant's exact structure."""
    import json

    rows = _robots_rows()
    assert rows
    for name, label, detected, _, isolated, _, claimed, *_ in rows:
        robot = name.split("-")[0]
        s = json.loads((ROOT / "reports" / "robots" / robot / "results.json").read_text())["scenarios"][name]
        m = s["estimators"][label]
        k, n = (int(x) for x in detected.split(" ")[0].split("/"))
        assert n == s["runs"]["impact"] == m["detection"]["n"] and k == m["detection"]["k"], (name, label)
        assert int(claimed.split(" ")[0].split("/")[1]) == s["runs"]["impact"], (name, label)
        assert int(isolated.split(" ")[0].split("/")[1]) == k, (name, label)
        assert not m.get("structure_match") and not name.endswith("exact"), (name, label)


_UNITS = r"(?:\s?(?:N·m|N\b|%|ms\b|µs|s\b|cm\b|mm\b|×|Hz\b|kg\b|rad\b|°|dB))"


def _prose(text):
    """The README without code blocks, generated blocks and inline code."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"<!-- (\w+):begin -->.*?<!-- \1:end -->", "", text, flags=re.S)
    return re.sub(r"`[^`]*`", "", text)


def test_every_measured_figure_in_the_readme_prose_is_held_by_a_report_or_the_code():
    """A number with a unit or a decimal point in the README's prose (outside the generated blocks, which
    tools/readme_blocks.py writes from the committed reports) must appear in a committed report, the
    package's source (a preset's or the paper's figure) or the paper: prose cannot drift from the reports."""
    sources = []
    for pattern in ("reports/**/*.md", "impactid/**/*.py", "impactid/**/*.toml", "pyproject.toml"):
        sources += [p.read_text(errors="ignore") for p in ROOT.glob(pattern)]
    paper = ROOT.parent / "shared" / "paper"
    sources += [p.read_text(errors="ignore") for p in paper.glob("*.md")] if paper.is_dir() else []
    corpus = "\n".join(sources)
    found = re.findall(r"(?<![\w.])(\d+\.\d+|\d+(?=" + _UNITS + "))", _prose((ROOT / "README.md").read_text()))
    missing = sorted({x for x in found if x not in corpus})
    assert not missing, f"README prose figures no report or source holds: {missing[:20]}"
