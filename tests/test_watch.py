"""``impactid watch``: a stream of samples (file, standard input, UDP) in, one JSON line per event out, the
same events as ``impactid identify`` on the same log; bad samples counted, never a crash."""

import io
import json
import math
import socket
import threading
import time

import numpy as np
import pytest

from conftest import call, simulated


@pytest.fixture(scope="module")
def paper_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("watch") / "paper.csv"
    simulated(0).save(path)
    return path


def _lines(out):
    return [json.loads(line) for line in out.splitlines()]


def _same_as_identify(capsys, path, records):
    code, out, _ = call(capsys, "identify", str(path), "--json")
    assert code == 0
    offline = json.loads(out)["events"]
    online = [r for r in records if r["kind"] == "identification"]
    assert offline and len(online) == len(offline)
    for a, b in zip(offline, online):
        assert (a["t_detect"], a["link"], a["status"], a["method"]) == (b["t_detect"], b["link"], b["status"], b["method"])
        assert np.allclose(a["force"], b["force"], rtol=1e-9) and np.allclose(a["point"], b["point"], rtol=1e-9)


def test_watch_a_file_prints_identifys_events_then_a_summary(paper_log, capsys):
    code, out, err = call(capsys, "watch", str(paper_log))
    assert code == 0 and err == ""
    records = _lines(out)
    assert [r["kind"] for r in records] == ["detection", "identification", "summary"]
    _same_as_identify(capsys, paper_log, records)
    summary = records[-1]
    assert summary["samples"] == 1923 and summary["bad_samples"] == 0 and summary["late_samples"] is None
    assert summary["identify_in"] == "step"  # a file replayed as fast as it reads: each event at a fixed sample
    assert summary["robot"] == "planar3" and summary["dt"] == pytest.approx(1e-3)
    assert 0 < summary["step_us"]["p50"] <= summary["step_us"]["p99"] <= summary["step_us"]["max"]
    assert [e["delay_samples"] for e in summary["events"]] == [summary["detection_delay_samples"],
                                                               records[1]["delay_samples"]]


def _json_lines(log):
    cols = log.columns()
    names = ["t"] + [c for c in cols if c[:2] in ("q1", "q2", "q3", "qd") or c.startswith("tau_m")]
    return [json.dumps({name: float(cols[name][k]) for name in names}) for k in range(log.n_samples)]


def test_json_lines_on_stdin_with_bad_and_out_of_order_samples_are_counted(paper_log, capsys, monkeypatch):
    lines = _json_lines(simulated(0))
    noisy = lines[:100] + ["{not json", '{"t": 0.5}', lines[50], json.dumps({"t": 0.1005, "q1": math.inf}),
                           "t,q1,q2,q3"] + lines[100:]
    monkeypatch.setattr("sys.stdin", io.StringIO("\n".join(noisy) + "\n"))
    code, out, err = call(capsys, "watch", "--robot", "planar3")
    assert code == 0
    records = _lines(out)
    summary = records[-1]
    assert (summary["samples"], summary["bad_samples"], summary["out_of_order_samples"]) == (1923, 4, 1)
    assert len(err.strip().splitlines()) == 5 and all(line.startswith("impactid: warning: line ") for line in err.splitlines())
    assert "Traceback" not in err
    # the events do not depend on the bad lines: the log's own (identify reads qdd too: the JSON lines carry none,
    # the momentum observer needs none)
    _same_as_identify(capsys, paper_log, records)


def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_watch_udp_on_the_loopback(paper_log, capsys):
    port = _free_port()
    text = paper_log.read_text().splitlines()

    def send():
        time.sleep(0.3)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i in range(0, len(text), 20):  # the metadata line and header first, then 20 rows a datagram
                s.sendto(("\n".join(text[i:i + 20]) + "\n").encode(), ("127.0.0.1", port))
                time.sleep(0.002)

    sender = threading.Thread(target=send)
    sender.start()
    code, out, err = call(capsys, "watch", "--udp", f"127.0.0.1:{port}", "--idle-timeout", "1")
    sender.join()
    assert code == 0, err
    records = _lines(out)
    assert records[-1]["samples"] == 1923 and records[-1]["robot"] == "planar3"
    _same_as_identify(capsys, paper_log, records)


def test_watch_realtime_replays_on_the_logs_clock(paper_log, capsys):
    start = time.perf_counter()
    code, out, _ = call(capsys, "watch", str(paper_log), "--realtime")
    elapsed = time.perf_counter() - start
    assert code == 0
    records = _lines(out)
    assert elapsed >= 1.9 and isinstance(records[-1]["late_samples"], int)
    assert [r["kind"] for r in records] == ["detection", "identification", "summary"]
    assert records[-1]["identify_in"] == "process"  # a live stream: no step waits for the solver
    _same_as_identify(capsys, paper_log, records)  # the worker's event is the step's
    code, out, _ = call(capsys, "watch", str(paper_log), "--realtime", "--identify-in", "step")
    assert code == 0 and _lines(out)[-1]["identify_in"] == "step"


def test_watch_reads_a_foreign_csv_through_a_column_map(tmp_path, paper_log, capsys):
    log = simulated(0)
    rows = np.column_stack([1e3 * log.t, np.degrees(log.q), log.qd, -log.tau_m])
    (tmp_path / "arm.csv").write_text("\n".join(";".join(repr(float(v)) for v in row) for row in rows) + "\n")
    (tmp_path / "map.toml").write_text(
        'robot = "planar3"\n[csv]\ndelimiter = ";"\n[time]\ncolumn = 0\nunit = "ms"\n[position]\ncolumns = [1, 2, 3]\n'
        'unit = "deg"\n[velocity]\ncolumns = [4, 5, 6]\n[torque]\ncolumns = [7, 8, 9]\nsign = [-1, -1, -1]\n')
    code, out, err = call(capsys, "watch", str(tmp_path / "arm.csv"), "--columns", str(tmp_path / "map.toml"),
                          "--dt", "0.001")
    assert code == 0, err
    records = _lines(out)
    ident = [r for r in records if r["kind"] == "identification"]
    assert len(ident) == 1 and ident[0]["link"] == 3 and ident[0]["status"] == "identified"
    assert ident[0]["t_detect"] == pytest.approx(0.725)


@pytest.mark.parametrize("args, needle", [
    (["--udp", "localhost"], "HOST:PORT"),
    (["run.csv", "--udp", "127.0.0.1:9"], "not both"),
    (["--idle-timeout", "1"], "--udp only"),
    (["--udp", "127.0.0.1:9", "--realtime"], "--realtime"),
    (["--estimator", "momentum-rts"], "offline smoother"),
    (["--estimator", "nosuch"], "nosuch"),
    (["--threshold-window", "-1"], "--threshold-window"),
    (["--thresholds", "1,2"], "3 positive numbers"),
    (["no-such-file.csv"], "no such file"),
])
def test_bad_watch_arguments_give_one_line_and_exit_2(args, needle, paper_log, capsys):
    if not any(a.startswith("--udp") for a in args) and "no-such-file.csv" not in args:
        args = [str(paper_log)] + args
    code, out, err = call(capsys, "watch", *args)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_a_header_without_the_joints_columns_is_refused(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("t,q1,q2\n0.0,0.1,0.2\n")
    code, _, err = call(capsys, "watch", str(path))
    assert code == 2 and "no column 'q3'" in err and len(err.strip().splitlines()) == 1


def test_hostile_lines_inside_a_stream_are_counted_never_fatal(paper_log, tmp_path, capsys):
    """Garbage after the header — wrong counts, NaN, overflow, booleans, deep nesting, control characters,
    a stray line of names — is each one counted bad line; the events are the clean log's."""
    text = paper_log.read_text().splitlines()
    n = 3
    garbage = ["1,2,3", "nan," + ",".join(["0"] * (len(text[1].split(",")) - 1)), "[" * 100_000, "{" + '"a":' * 50_000,
               json.dumps({"t": 1e300, "q": [True] * n, "qd": [0] * n, "tau_m": [0] * n}),
               '{"t": 1e999, "q": [0, 0, 0], "qd": [0, 0, 0], "tau_m": [0, 0, 0]}', "\x00\x7f\ufffd", "t,q1,q2,q3",
               ",".join(["1e999"] * len(text[1].split(",")))]
    path = tmp_path / "hostile.csv"
    path.write_text("\n".join(text[:300] + garbage + text[300:]) + "\n")
    code, out, err = call(capsys, "watch", str(path))
    assert code == 0 and "Traceback" not in err
    records = _lines(out)
    assert records[-1]["bad_samples"] == len(garbage) and records[-1]["samples"] == 1923
    _same_as_identify(capsys, paper_log, records)
