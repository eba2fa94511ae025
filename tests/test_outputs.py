"""Output folders of every command: no link followed out, no unlisted or changed file touched, locked from the start."""

from __future__ import annotations

import hashlib
import json
import time

import pytest

from impactid.io.outputs import LOCK, MANIFEST, OutputError, OutputFolder, owned_files

from conftest import call, simulated

TINY = '''
[[set]]
name = "tiny"
sensors = "ideal"
links = [3]
impact_runs = 2
free_runs = 1
calibration_runs = 2
quick_runs = [2, 1, 2]
estimators = ["momentum"]
'''

SPEC = '''
[base]
preset = "ideal"
impact_runs = 1
free_runs = 1
calibration_runs = 1
models = ["nominal"]
[[estimator]]
id = "momentum"
params = {gain = [50.0]}
'''


@pytest.fixture()
def free_log(tmp_path):
    path = tmp_path / "free.csv"
    simulated(5, None).save(path)
    return path


def _replay(capsys, log, out):
    return call(capsys, "replay", str(log), "--estimator", "momentum", "--out", str(out))


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_symlinked_subfolder_is_never_followed(tmp_path, free_log, capsys):
    out = tmp_path / "rp"
    assert _replay(capsys, free_log, out)[0] == 0
    victim = tmp_path / "victim"
    victim.mkdir()
    for png in (out / "figures").iterdir():
        (victim / png.name).write_bytes(b"the user's picture")
    for png in (out / "figures").iterdir():
        png.unlink()
    (out / "figures").rmdir()
    (out / "figures").symlink_to(victim)
    code, _, err = _replay(capsys, free_log, out)
    assert code == 2 and "figures is a symbolic link" in err and len(err.strip().splitlines()) == 1, err
    assert {p.read_bytes() for p in victim.iterdir()} == {b"the user's picture"}


def test_a_link_planted_as_a_file_impactid_writes_is_refused(tmp_path, free_log, capsys):
    out = tmp_path / "rp"
    assert _replay(capsys, free_log, out)[0] == 0
    secret = tmp_path / "secret.txt"
    secret.write_text("mine")
    (out / "replay.md").unlink()
    (out / "replay.md").symlink_to(secret)
    code, _, err = _replay(capsys, free_log, out)
    assert code == 2 and "replay.md is a symbolic link" in err
    assert secret.read_text() == "mine"


def test_another_commands_folder_and_an_unlisted_file_are_refused_before_any_work(tmp_path, free_log, capsys):
    out = tmp_path / "rp2"
    assert _replay(capsys, free_log, out)[0] == 0
    (out / "tune.md").write_text("my notes")
    before = {p.name: _sha(p) for p in out.iterdir() if p.is_file()}
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    t0 = time.perf_counter()
    code, _, err = call(capsys, "tune", "--config", str(cfg), "--impact-runs", "2", "--free-hours", "0.001",
                        "--workers", "1", "--out", str(out))
    assert code == 2 and "holds the results of impactid replay" in err, err
    assert time.perf_counter() - t0 < 5  # refused before simulating anything
    assert {p.name: _sha(p) for p in out.iterdir() if p.is_file()} == before
    tune = tmp_path / "tune"
    tune.mkdir()
    (tune / "tune.md").write_text("my notes")
    code, _, err = call(capsys, "tune", "--config", str(cfg), "--out", str(tune))
    assert code == 2 and "non-empty folder impactid did not write" in err


def test_a_listed_file_whose_digest_differs_is_the_users(tmp_path, free_log, capsys):
    out = tmp_path / "rp"
    assert _replay(capsys, free_log, out)[0] == 0
    manifest = json.loads((out / MANIFEST).read_text())
    (out / "user.txt").write_text("mine")
    manifest["files"]["user.txt"] = "0" * 64  # a manifest that lists a user's file
    (out / MANIFEST).write_text(json.dumps(manifest))
    assert _replay(capsys, free_log, out)[0] == 0
    assert (out / "user.txt").read_text() == "mine"
    assert "user.txt" not in json.loads((out / MANIFEST).read_text())["files"]
    (out / "replay.md").write_text("edited by the user")  # listed, but changed since impactid wrote it
    code, _, err = _replay(capsys, free_log, out)
    assert code == 2 and "refusing to replace replay.md: changed since impactid wrote it" in err, err
    assert (out / "replay.md").read_text() == "edited by the user"


def test_a_manifest_without_digests_proves_nothing(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "user.txt").write_text("mine")
    (out / MANIFEST).write_text(json.dumps({"written_by": "impactid", "kind": "bench", "files": ["user.txt"]}))
    with OutputFolder(out, "bench") as folder:
        folder.write_text("results.json", "{}")
        folder.commit()
    assert (out / "user.txt").read_text() == "mine"
    with pytest.raises(OutputError, match="refusing to replace user.txt"):
        with OutputFolder(out, "bench") as folder:
            folder.write_text("user.txt", "impactid's")
            folder.commit()
    assert (out / "user.txt").read_text() == "mine" and owned_files(out) == ["results.json"]


def test_stale_files_are_removed_only_while_they_are_impactids(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out, "bench") as folder:
        folder.write_text("a.txt", "1")
        folder.write_text("b.txt", "2")
        folder.commit()
    (out / "b.txt").write_text("now mine")
    with OutputFolder(out, "bench") as folder:
        folder.write_text("a.txt", "3")
        folder.commit()
    assert (out / "b.txt").read_text() == "now mine" and owned_files(out) == ["a.txt"]
    with OutputFolder(out, "bench") as folder:
        folder.write_text("c.txt", "4")
        folder.commit()
    assert not (out / "a.txt").exists() and (out / "b.txt").exists()


@pytest.mark.parametrize("command", ["tune", "sweep", "replay", "bench", "report"])
def test_every_command_locks_its_folder_before_any_work(command, tmp_path, free_log, capsys):
    out = tmp_path / "out"
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    args = {"tune": ["tune", "--config", str(cfg), "--out", str(out)],
            "sweep": ["sweep", str(spec), "--out", str(out)],
            "replay": ["replay", str(free_log), "--out", str(out)],
            "bench": ["bench", "--config", str(cfg), "--out", str(out)],
            "report": ["report", str(out)]}[command]
    kind = {"report": "bench"}.get(command, command)
    with OutputFolder(out, kind) as holder:  # another run holds the folder
        if command == "report":
            holder.write_text("results.json", "{}")
            holder.commit()
        t0 = time.perf_counter()
        code, _, err = call(capsys, *args)
        assert code == 2 and "another impactid run is writing this folder" in err, err
        assert time.perf_counter() - t0 < 5, "refused only after doing work"


def test_no_lock_file_is_left_behind_and_a_failed_run_leaves_no_folder(tmp_path, free_log, capsys):
    out = tmp_path / "rp"
    assert _replay(capsys, free_log, out)[0] == 0
    assert not (out / LOCK).exists()
    bad = tmp_path / "bad.csv"
    bad.write_text("t,q1\n0,1\n")
    code, _, err = call(capsys, "replay", str(bad), "--out", str(tmp_path / "new"))
    assert code == 2 and not (tmp_path / "new").exists()
    before = owned_files(out)
    code, _, err = call(capsys, "replay", str(bad), "--out", str(out))
    assert code == 2 and not (out / LOCK).exists() and owned_files(out) == before
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.replace("[base]", "[bsae]"))
    code, _, err = call(capsys, "sweep", str(spec), "--out", str(tmp_path / "sw"))
    assert code == 2 and "unknown key" in err and not (tmp_path / "sw").exists()


def test_report_rerenders_in_place_and_keeps_results_json(tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    out = tmp_path / "bench"
    assert call(capsys, "bench", "--config", str(cfg), "--workers", "1", "--out", str(out))[0] == 0
    results = _sha(out / "results.json")
    (out / "report.md").unlink()
    code, _, err = call(capsys, "report", str(out))
    assert code == 0, err
    assert (out / "report.md").is_file() and _sha(out / "results.json") == results
    assert "results.json" in owned_files(out) and not (out / LOCK).exists()


def test_bench_names_its_default_folder_after_the_presets():
    from impactid import api

    assert api.default_bench_out() == "reports/bench"
    assert api.default_bench_out(["iiwa"]) == "reports/bench-iiwa"
    assert api.default_bench_out(["ideal", "panda"]) == "reports/bench-ideal-panda"
    assert api.default_bench_out(None, "configs/mine.toml") == "reports/bench-mine"


def test_the_committed_reports_have_verifiable_manifests_and_no_lock_files():
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent / "reports"
    for manifest in root.rglob(MANIFEST):
        listed = json.loads(manifest.read_text())["files"]
        assert isinstance(listed, dict) and sorted(listed) == owned_files(manifest.parent), manifest
    assert not list(root.rglob(LOCK))


def test_a_terminated_run_unwinds_and_leaves_no_trace(tmp_path):
    import signal
    import subprocess
    import sys

    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.replace("impact_runs = 1", "impact_runs = 400"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "impactid", "sweep", str(spec), "--workers", "1", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any(p.name.startswith(".impactid-staging") for p in out.glob(".*")) and time.monotonic() < deadline:
        time.sleep(0.1)  # wait until the run holds its folder
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err, err
    assert not out.exists()


def test_a_run_killed_between_two_moves_leaves_every_file_recognised(tmp_path, monkeypatch):
    import os as os_module

    out = tmp_path / "out"
    with OutputFolder(out, "bench") as folder:
        folder.write_text("a.txt", "1")
        folder.write_text("b.txt", "1")
        folder.commit()
    real_replace, moves = os_module.replace, []

    def dying_replace(src, dst):
        if str(dst).endswith("b.txt"):
            raise KeyboardInterrupt  # killed after a.txt moved, before b.txt did
        moves.append(dst)
        return real_replace(src, dst)

    monkeypatch.setattr("impactid.io.outputs.os.replace", dying_replace)
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(out, "bench") as folder:
            folder.write_text("a.txt", "2")
            folder.write_text("b.txt", "2")
            folder.commit()
    monkeypatch.undo()
    assert (out / "a.txt").read_text() == "2" and (out / "b.txt").read_text() == "1"
    assert owned_files(out) == ["a.txt", "b.txt"]  # the new a.txt and the old b.txt are both impactid's
    with OutputFolder(out, "bench") as folder:
        folder.write_text("a.txt", "3")
        folder.write_text("b.txt", "3")
        folder.commit()
    assert (out / "b.txt").read_text() == "3" and "pending" not in json.loads((out / MANIFEST).read_text())
