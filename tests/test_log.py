import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from impactid.log import Log, LogError

from conftest import simulated


def _csv(log=None):
    log = log or simulated(0)
    return log.to_csv_bytes().decode()


def test_csv_and_npz_round_trip_exactly(tmp_path):
    log = simulated(0)
    for name in ("a.csv", "a.npz"):
        log.save(tmp_path / name)
        back = Log.load(tmp_path / name)
        for key, col in log.columns().items():
            np.testing.assert_array_equal(back.columns()[key], col, err_msg=key)
    assert Log.load(tmp_path / "a.npz").meta == log.meta


def test_realistic_log_has_no_qdd_columns():
    header = _csv(simulated(1, 3, "realistic")).splitlines()[0].split(",")
    assert "qdd1" not in header and header[:4] == ["t", "q1", "q2", "q3"]
    assert header[-2:] == ["contact_link", "contact_d"]


def _mutate_line(text, line, col, value):
    lines = text.splitlines()
    parts = lines[line].split(",")
    parts[col] = value
    lines[line] = ",".join(parts)
    return "\n".join(lines) + "\n"


BAD = {
    "missing column": (lambda s: "\n".join(",".join(l.split(",")[:5] + l.split(",")[6:]) for l in s.splitlines()), "missing column 'qd2'"),
    "unknown column": (lambda s: s.replace("contact_d", "contact_x", 1), "unknown column 'contact_x'"),
    "nan": (lambda s: _mutate_line(s, 5, 2, "nan"), "line 6, column 'q2': non-finite value"),
    "inf": (lambda s: _mutate_line(s, 7, 10, "inf"), "line 8, column 'tau_m1': non-finite value"),
    "text": (lambda s: _mutate_line(s, 3, 1, "abc"), "line 4, column 'q1': 'abc' is not a number"),
    "ragged": (lambda s: _ragged(s), "line 3 has"),
    "backwards": (lambda s: _mutate_line(s, 10, 0, "0.0"), "time does not increase"),
    "skip": (lambda s: _mutate_line(s, 10, 0, "0.0095"), "time is not uniformly sampled"),
    "empty": (lambda s: "", "empty file"),
    "header only": (lambda s: s.splitlines()[0] + "\n", "a header and no samples"),
    "partial truth": (lambda s: _drop_cols(s, "fx"), "missing column 'fx'"),
}


def _ragged(text):
    lines = text.splitlines()
    lines[2] = lines[2] + ",0.5"
    return "\n".join(lines) + "\n"


def _drop_cols(text, name):
    rows = [l.split(",") for l in text.splitlines()]
    j = rows[0].index(name)
    return "\n".join(",".join(r[:j] + r[j + 1:]) for r in rows) + "\n"


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_csv_is_refused_with_a_message_naming_the_problem(case, tmp_path):
    mutate, message = BAD[case]
    path = tmp_path / "bad.csv"
    path.write_text(mutate(_csv()))
    with pytest.raises(LogError) as info:
        Log.load(path)
    text = str(info.value)
    assert message in text and "\n" not in text and str(path) in text


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="t,q1d23_m0.5e-\n nai", max_size=300))
def test_loader_refuses_garbage_only_with_log_errors(text):
    try:
        Log.from_csv_text(text)
    except LogError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 19), st.integers(0, 12), st.sampled_from(["nan", "inf", "-inf", "", "x"]))
def test_any_corrupted_cell_is_refused(row, col, value):
    small = _csv(simulated(0).slice(0, 20))
    with pytest.raises(LogError):
        Log.from_csv_text(_mutate_line(small, row + 1, col, value))


def test_log_validates_arrays_directly():
    t = np.arange(5) * 1e-3
    z = np.zeros((5, 3))
    with pytest.raises(LogError, match="qd has shape"):
        Log(t=t, q=z, qd=np.zeros((4, 3)), tau_m=z)
    with pytest.raises(LogError, match="truth is partial"):
        Log(t=t, q=z, qd=z, tau_m=z, tau_ext=z)
    bad = z.copy()
    bad[2, 1] = np.nan
    with pytest.raises(LogError, match="tau_m has a non-finite value at sample 2"):
        Log(t=t, q=z, qd=z, tau_m=bad)
