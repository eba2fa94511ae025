"""Every network wait has a deadline: a scheduler that accepts and never answers, one that answers garbage, an
address that is no network address; each is one line and exit 2, quickly, with no output folder left behind."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from impactid.comparison import executors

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
params = {gain = [50.0]}
'''


class FakeServer:
    """A TCP port that accepts connections and either never answers or answers garbage."""

    def __init__(self, answer: bytes | None) -> None:
        self.answer = answer
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.held: list[socket.socket] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.held.append(conn)
            if self.answer is not None:
                try:
                    conn.sendall(self.answer)
                except OSError:
                    pass

    def __enter__(self) -> str:
        self.thread.start()
        return f"tcp://127.0.0.1:{self.port}"

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        for conn in self.held:
            conn.close()
        self.sock.close()


@pytest.fixture()
def spec(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture()
def short_deadline(monkeypatch):
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 2.0)


@pytest.mark.parametrize("answer,needle", [(None, "no answer within 2 s"),
                                           (b"\x00\xff" * 4000 + b"HTTP/1.1 200 OK\r\n\r\n", "is not a Dask scheduler's")])
@pytest.mark.parametrize("command", ["sweep", "bench"])
def test_a_scheduler_that_never_answers_or_talks_garbage_is_one_line(answer, needle, command, spec, tmp_path, capsys,
                                                                       short_deadline):
    out = tmp_path / "out"
    with FakeServer(answer) as address:
        args = (["sweep", str(spec)] if command == "sweep" else ["bench", "--quick"]) + ["--scheduler", address,
                                                                                         "--out", str(out)]
        t0 = time.perf_counter()
        code, stdout, err = call(capsys, *args)
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert "memory" not in err and time.perf_counter() - t0 < 30
    assert not out.exists()  # no folder, no staging folder, no lock left


@pytest.mark.parametrize("address,needle", [
    ("inproc://x", "inproc:// is not a network address"),
    ("ucx://host:1", "ucx:// is not a network address"),
    ("nonsense", "expected tcp://HOST:PORT"),
    ("tcp://127.0.0.1:99999", "port 99999 is not in 1..65535"),
    ("tcp://127.0.0.1:1", "nothing listens there"),
    ("tcp://no-such-host.invalid:8786", "unknown host"),
])
def test_addresses_that_are_no_scheduler_are_named(address, needle, spec, tmp_path, capsys):
    code, _, err = call(capsys, "sweep", str(spec), "--scheduler", address, "--out", str(tmp_path / "out"))
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert "unpack" not in err and not (tmp_path / "out").exists()


def test_a_real_scheduler_passes_the_probe_and_runs_the_sweep(spec, tmp_path, capsys):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://", dashboard_address=None,
                      silence_logs=50) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        assert executors.probe_scheduler(cluster.scheduler_address)["type"] == "Scheduler"
        code, out, err = call(capsys, "sweep", str(spec), "--scheduler", cluster.scheduler_address,
                              "--out", str(tmp_path / "out"))
    assert code == 0, err
    assert (tmp_path / "out" / "sweep.csv").is_file()


def test_a_deadline_returns_or_raises_in_time():
    assert executors.within(1.0, lambda: 7, "x") == 7
    with pytest.raises(executors.SchedulerError, match="slow: no answer within 0.2 s"):
        executors.within(0.2, lambda: time.sleep(2), "slow")
    with pytest.raises(ZeroDivisionError):
        executors.within(1.0, lambda: 1 / 0, "x")
