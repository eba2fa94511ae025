import io
import json
import os
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from impactid.io.log import Log, LogError

from conftest import call, simulated, simulated_robot


def _csv(log=None):
    """CSV text of a simulated log without its metadata line (as a user's file would come)."""
    log = log or simulated(0)
    lines = log.to_csv_bytes().decode().splitlines(keepends=True)
    return "".join(line for line in lines if not line.startswith("#"))


def test_csv_and_npz_round_trip_exactly(tmp_path):
    for log in (simulated(0), simulated_robot("iiwa", 6)):
        for name in ("a.csv", "a.npz"):
            log.save(tmp_path / name)
            back = Log.load(tmp_path / name)
            for key, col in log.columns().items():
                np.testing.assert_array_equal(back.columns()[key], col, err_msg=key)
            assert back.meta["robot"] == log.meta["robot"]
        assert Log.load(tmp_path / "a.npz").meta == log.meta


def test_layouts_planar_and_n_dof():
    header = _csv(simulated(1, 3, "realistic")).splitlines()[0].split(",")
    assert "qdd1" not in header and header[:4] == ["t", "q1", "q2", "q3"]
    assert header[-2:] == ["contact_link", "contact_d"] and "base_fz" in header and "base_fy" not in header
    header = _csv(simulated_robot("iiwa", 6)).splitlines()[0].split(",")
    assert header[:8] == ["t"] + [f"q{i}" for i in range(1, 8)]
    assert header[-4:] == ["contact_link", "contact_px", "contact_py", "contact_pz"]
    assert "base_mz" in header


def test_metadata_line_names_the_robot_and_its_urdf():
    text = simulated_robot("iiwa", 6).to_csv_bytes().decode()
    first = text.splitlines()[0]
    assert first.startswith("# impactid ")
    meta = json.loads(first[len("# impactid "):])
    assert meta["robot"] == "iiwa" and len(meta["urdf_sha256"]) == 64
    assert Log.from_csv_text(text).meta["urdf_sha256"] == meta["urdf_sha256"]


def _mutate_line(text, line, col, value):
    lines = text.splitlines()
    parts = lines[line].split(",")
    parts[col] = value
    lines[line] = ",".join(parts)
    return "\n".join(lines) + "\n"


def _ragged(text):
    lines = text.splitlines()
    lines[2] = lines[2] + ",0.5"
    return "\n".join(lines) + "\n"


def _drop_cols(text, name):
    rows = [r.split(",") for r in text.splitlines()]
    j = rows[0].index(name)
    return "\n".join(",".join(r[:j] + r[j + 1:]) for r in rows) + "\n"


def _drop(text):
    """3 samples missing: a dropped stretch, interpolated over."""
    lines = text.splitlines()
    return "\n".join(lines[:10] + lines[13:]) + "\n"


def _short_step(text):
    """A timestamp moved close to its predecessor: a step of a tenth of the period."""
    lines = text.splitlines()
    prev, nxt = float(lines[9].split(",")[0]), float(lines[10].split(",")[0])
    return _mutate_line(text, 10, 0, repr(prev + 0.1 * (nxt - prev)))


BAD = {
    "missing column": (lambda s: "\n".join(",".join(r.split(",")[:5] + r.split(",")[6:]) for r in s.splitlines()), "missing column 'qd2'"),
    "unknown column": (lambda s: s.replace("contact_d", "contact_x", 1), "unknown column 'contact_x'"),
    "nan": (lambda s: _mutate_line(s, 5, 2, "nan"), "line 6, column 'q2': non-finite value"),
    "inf": (lambda s: _mutate_line(s, 7, 10, "inf"), "line 8, column 'tau_m1': non-finite value"),
    "text": (lambda s: _mutate_line(s, 3, 1, "abc"), "line 4, column 'q1': 'abc' is not a number"),
    "underscores": (lambda s: _mutate_line(s, 3, 1, "1_2_8.7"), "'1_2_8.7' is not a number"),
    "non-ascii digits": (lambda s: _mutate_line(s, 3, 1, "١٢"), "is not a number"),
    "hex float": (lambda s: _mutate_line(s, 3, 1, "0x1p3"), "'0x1p3' is not a number"),
    "ragged": (lambda s: _ragged(s), "line 3 has"),
    "backwards": (lambda s: _mutate_line(s, 10, 0, "0.0"), "time does not increase"),
    "step too short": (_short_step, "time has a step too short at sample 9"),
    "empty": (lambda s: "", "empty file"),
    "header only": (lambda s: s.splitlines()[0] + "\n", "a header and no samples"),
    "partial truth": (lambda s: _drop_cols(s, "fx"), "missing column 'fx'"),
    "semicolons": (lambda s: s.replace(",", ";"), "separated by semicolons"),
    "duplicate column": (lambda s: s.replace("qd1", "q1", 1), "duplicate column 'q1'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_csv_is_refused_with_a_message_naming_the_problem(case, tmp_path):
    mutate, message = BAD[case]
    path = tmp_path / "bad.csv"
    path.write_text(mutate(_csv()))
    with pytest.raises(LogError) as info:
        Log.load(path)
    text = str(info.value)
    assert message in text and "\n" not in text and str(path) in text


def test_fast_and_strict_parsers_agree_bit_for_bit(tmp_path):
    from impactid.io.csvtable import read_table

    path = tmp_path / "a.csv"
    path.write_text(_csv(simulated(2, 3, "realistic")))
    fast, strict = read_table(path, fast=True), read_table(path, fast=False)
    assert fast.names == strict.names and fast.values.tobytes() == strict.values.tobytes()
    bad = tmp_path / "b.csv"
    bad.write_text(_mutate_line(_csv(), 40, 3, "nan"))
    with pytest.raises(ValueError, match="line 41, column 'q3': non-finite value"):
        read_table(bad, fast=True)  # the fast parser hands over to the strict one, which names the cell


def test_folders_and_fifos_are_named_as_such(tmp_path):
    folder = tmp_path / "log.csv"
    folder.mkdir()
    with pytest.raises(LogError, match="is a folder"):
        Log.load(folder)
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(LogError, match="not a regular file"):
        Log.load(fifo)
    with pytest.raises(LogError, match="no such file"):
        Log.load(tmp_path / "absent.csv")


def test_jittered_clocks_are_accepted_and_resampled_on_their_own_clock():
    log = simulated(0).slice(0, 600)
    rng = np.random.default_rng(0)
    t = 1.7e9 + np.cumsum(np.where(rng.random(log.n_samples) < 0.3, 1.2e-3, 1.0e-3))
    jittered = Log(t=t, q=log.q, qd=log.qd, tau_m=log.tau_m)
    assert not jittered.uniform and 0.15 < jittered.jitter < 0.25
    grid = jittered.resampled()
    assert grid.uniform and grid.t[0] == t[0] and grid.meta["resampled"]["from_samples"] == log.n_samples
    assert abs(grid.dt - 1e-3) < 1e-8  # float64 at 1.7e9 s resolves 2.4e-7 s
    # epoch timestamps with float rounding count as uniform
    epoch = Log(t=1.7e9 + np.arange(600) * 1e-3, q=log.q, qd=log.qd, tau_m=log.tau_m)
    assert epoch.uniform and epoch.resampled() is epoch


def test_a_dropped_stretch_is_counted_and_interpolated_a_longer_gap_splits_the_log(tmp_path, capsys):
    """A real-time log drops packets (a Panda's: 2-9 ms at 1 kHz): up to 20 periods the log loads, the drop is
    counted and resampled over on the log's own clock (the original samples kept); beyond, it is a gap, where
    the log splits into segments."""
    log = simulated(0).slice(0, 600)
    keep = np.r_[0:100, 105:300, 307:600]  # two drops: steps of 6 and 8 periods
    dropped = Log(t=log.t[keep], q=log.q[keep], qd=log.qd[keep], tau_m=log.tau_m[keep])
    assert not dropped.uniform and dropped.drops[0] == 2 and abs(dropped.drops[1] - 0.008) < 1e-9
    grid = dropped.resampled()
    assert grid.uniform and grid.n_samples == 600 and grid.meta["resampled"]["drops"] == 2
    np.testing.assert_array_equal(grid.q[keep], log.q[keep])  # the samples it had are kept as they were
    path = tmp_path / "dropped.csv"
    path.write_text(_drop(simulated(0).to_csv_bytes().decode()))  # with its metadata: a simulated log's thresholds
    code, out, err = call(capsys, "identify", str(path))
    assert code == 0 and "drops 1 stretch(es) of up to" in out, err
    far = np.r_[0:100, 125:600]
    parts = Log(t=log.t[far], q=log.q[far], qd=log.qd[far], tau_m=log.tau_m[far]).segments()
    assert [p.n_samples for p in parts] == [100, 475] and parts[1].t[0] == log.t[125]


def _npz(arrays, compressed=False):
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return buf.getvalue()


def test_npz_members_are_checked_before_loading(tmp_path):
    good = {k: v for k, v in zip(("t", "q", "qd", "tau_m"), (np.arange(5) * 1e-3, *[np.zeros((5, 3))] * 3))}
    cases = {
        "empty": ({}, "missing array 't'"),
        "structured": ({**good, "q": np.zeros(5, dtype=[("a", float), ("b", float)])}, "dtype"),
        "object meta": ({**good, "meta": np.frombuffer(b"[1, 2]", dtype=np.uint8)}, "must be a JSON object"),
        "unknown": ({**good, "extra": np.zeros(3)}, "unknown array 'extra'"),
    }
    for name, (arrays, message) in cases.items():
        path = tmp_path / f"{name}.npz"
        path.write_bytes(_npz(arrays))
        with pytest.raises(LogError, match=message):
            Log.load(path)
    bare = tmp_path / "bare.npz"
    np.save(bare.with_suffix(".npy"), np.zeros(3))
    bare.write_bytes(bare.with_suffix(".npy").read_bytes())
    with pytest.raises(LogError, match="not an NPZ archive"):
        Log.load(bare)


def test_an_npz_claiming_a_huge_array_is_refused_unread(tmp_path):
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("t.npy", header.getvalue() + b"\0" * 200_000_000)
    assert path.stat().st_size < 1_000_000
    with pytest.raises(LogError, match="refused unread"):
        Log.load(path)


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="t,q1d23_m0.5e-\n nai", max_size=300))
def test_loader_refuses_garbage_only_with_log_errors(text):
    try:
        Log.from_csv_text(text)
    except LogError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 19), st.integers(0, 12), st.sampled_from(["nan", "inf", "-inf", "", "x", "1_0"]))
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
    with pytest.raises(LogError, match="metadata must be a JSON object"):
        Log(t=t, q=z, qd=z, tau_m=z, meta=[1, 2])  # type: ignore[arg-type]


def test_readonly_views_refuse_writes():
    log = simulated(0).readonly()
    with pytest.raises(ValueError, match="read-only"):
        log.q[0, 0] = 1.0
