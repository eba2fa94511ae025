import subprocess
import sys

import pytest

from impactid.cli import main

from conftest import simulated


def run_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "impactid.cli", *args], capture_output=True, text=True)
    return proc.returncode, proc.stdout, proc.stderr


def test_simulate_writes_byte_identical_logs_for_a_seed(tmp_path):
    for name in ("a.csv", "b.csv", "c.csv"):
        seed = "5" if name != "c.csv" else "6"
        assert main(["simulate", "--scenario", "paper", "--sensors", "realistic", "--seed", seed, "--out", str(tmp_path / name)]) == 0
    a, b, c = ((tmp_path / n).read_bytes() for n in ("a.csv", "b.csv", "c.csv"))
    assert a == b and a != c
    assert main(["simulate", "--seed", "5", "--out", str(tmp_path / "a.npz")]) == 0
    assert main(["simulate", "--seed", "5", "--out", str(tmp_path / "b.npz")]) == 0
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["simulate", "--out", "x.txt"], "unknown log format '.txt'"),
        (["simulate", "--scenario", "moon"], "unknown scenario 'moon'"),
        (["simulate", "--sensors", "perfect"], "invalid choice: 'perfect'"),
        (["simulate", "--seed", "abc"], "invalid int value: 'abc'"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(args, needle, tmp_path):
    code, out, err = run_cli(*args)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("case", ["missing column", "unknown column", "nan", "inf", "text", "ragged", "backwards", "skip", "empty", "header only", "partial truth"])
def test_every_bad_log_is_refused_by_the_cli_with_one_line_and_exit_2(case, tmp_path):
    from test_log import BAD, _csv

    mutate, message = BAD[case]
    path = tmp_path / "bad.csv"
    path.write_text(mutate(_csv()))
    code, out, err = run_cli("identify", str(path))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert out == ""
