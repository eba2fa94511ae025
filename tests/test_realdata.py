"""Real robot logs: column maps, ROS 2 bags / MCAP, and what replay shows on the real UR10 logs."""

import json
from pathlib import Path

import numpy as np
import pytest

from impactid.io.log import Log
from impactid.io.bags import load_foreign
from impactid.io.columnmap import ColumnMapError, load_column_map, parse_column_map

from conftest import call, simulated_robot

KEPT = Path(__file__).resolve().parent / "data" / "ur10-ext_observer"
"""The copy kept with the tests (MIT licence, see its README): every checkout has the real logs."""


def _data_candidates() -> list[Path]:
    """Where the real UR10 logs are looked for, first first: $IMPACTID_SHARED_DATA, a ``shared/data`` beside
    any parent of this checkout, the copy kept with the tests."""
    import os

    found = [Path(os.environ["IMPACTID_SHARED_DATA"]) / "ur10-ext_observer"] if os.environ.get("IMPACTID_SHARED_DATA") else []
    found += [parent / "shared" / "data" / "ur10-ext_observer" for parent in Path(__file__).resolve().parents]
    return found + [KEPT]


def _find_data() -> Path:
    """The first candidate that holds both logs (the kept copy when none does, so a skip names it)."""
    for candidate in _data_candidates():
        if (candidate / "no_torque.csv").is_file() and (candidate / "ur-static.csv").is_file():
            return candidate
    return KEPT


DATA = _find_data()
K = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])
needs_data = pytest.mark.skipif(
    not (DATA / "no_torque.csv").is_file(),
    reason=f"the real UR10 logs are in none of: {', '.join(map(str, dict.fromkeys(_data_candidates())))}")


def test_the_real_logs_are_there_so_no_real_data_test_skips():
    """The copy kept with the tests holds both logs, so the real-data tests run in every checkout (a skip would
    name where it looked); $IMPACTID_SHARED_DATA, when set, must hold them (a wrong path is an error, not a
    silent fallback to the copy)."""
    import os

    assert (KEPT / "no_torque.csv").is_file() and (KEPT / "ur-static.csv").is_file() and (KEPT / "LICENSE").is_file()
    assert (DATA / "no_torque.csv").is_file() and (DATA / "ur-static.csv").is_file()
    shared = os.environ.get("IMPACTID_SHARED_DATA")
    if shared:
        assert DATA == Path(shared) / "ur10-ext_observer", f"$IMPACTID_SHARED_DATA={shared} holds no ur10-ext_observer logs"
    assert len((DATA / "no_torque.csv").read_text().splitlines()) == 531


def one_line(err):
    return len(err.strip().splitlines()) == 1 and "Traceback" not in err


# ------------------------------------------------------------------------------------ column maps
@needs_data
def test_the_shipped_map_reads_the_real_log_as_it_is():
    raw = np.loadtxt(DATA / "no_torque.csv", delimiter=",")
    log = load_foreign(DATA / "no_torque.csv", columns="ur10_ext_observer", robot="ur10")
    assert log.n_samples == 531 and log.n_joints == 6 and log.robot == "ur10"
    np.testing.assert_array_equal(log.t, raw[:, 0])  # the log's own clock, jitter and all
    np.testing.assert_array_equal(log.q, raw[:, 1:7])
    np.testing.assert_array_equal(log.tau_m, raw[:, 13:19] * K)
    assert not log.uniform and set(np.round(np.diff(log.t), 3)) == {0.01, 0.012}


def test_units_signs_and_header_names(tmp_path):
    log = simulated_robot("ur5", 3).slice(0, 300)
    header = ["time_ms"] + [f"pos{j}" for j in range(6)] + [f"vel{j}" for j in range(6)] + [f"cur{j}" for j in range(6)] + ["junk"]
    rows = np.column_stack([log.t * 1e3, np.degrees(log.q), np.degrees(log.qd), -log.tau_m / 2.0 * 1e3, np.zeros(log.n_samples)])
    path = tmp_path / "foreign.csv"
    path.write_text(";".join(header) + "\n" + "\n".join(";".join(repr(float(v)) for v in r) for r in rows) + "\n")
    cmap = tmp_path / "map.toml"
    cmap.write_text('''
robot = "ur5"
[csv]
delimiter = ";"
header = true
[time]
column = "time_ms"
unit = "ms"
[position]
columns = ["pos0", "pos1", "pos2", "pos3", "pos4", "pos5"]
unit = "deg"
[velocity]
columns = ["vel0", "vel1", "vel2", "vel3", "vel4", "vel5"]
unit = "deg/s"
[torque]
from = "current"
columns = ["cur0", "cur1", "cur2", "cur3", "cur4", "cur5"]
unit = "mA"
constant = [2, 2, 2, 2, 2, 2]
sign = [-1, -1, -1, -1, -1, -1]
''')
    got = load_foreign(path, columns=str(cmap), robot="ur5")
    np.testing.assert_allclose(got.t, log.t, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(got.q, log.q, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(got.tau_m, log.tau_m, rtol=1e-13, atol=1e-13)
    with pytest.raises(ColumnMapError, match="is for robot 'ur5', not 'ur10'"):
        load_foreign(path, columns=str(cmap), robot="ur10")


MAP = load_column_map("ur10_ext_observer").source


@pytest.mark.parametrize(
    "edit,needle",
    [
        (lambda t: t.replace('unit = "rad"\n', 'unit = "grad"\n'), "unit 'grad' is not one of rad, deg"),
        (lambda t: t.replace("[13, 14, 15, 16, 17, 18]", "[13, 14, 15]"), "names 3 columns, [position] 6"),
        (lambda t: t.replace("[1, 2, 3, 4, 5, 6]", "[1, 2, 3, 4, 5, 5]"), "a column is used twice"),
        (lambda t: t.replace('from = "current"', 'from = "voltage"'), "from must be 'torque' or 'current'"),
        (lambda t: t.replace("constant = [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]", "constant = [1, 2]"),
         "constant must be a list of 6 numbers"),
        (lambda t: t.replace("constant = [10.0,", "constant = [-10.0,"), "constant must be positive"),
        (lambda t: t.replace("[time]", "[time]\nzone = 1"), "unknown key 'zone' in [time]"),
        (lambda t: t + "\ncolour = 'red'\n", "unknown key 'colour'"),
        (lambda t: t.replace("column = 0 ", 'column = "t" '), "names a column, but [csv] header is false"),
        (lambda t: t.replace("[1, 2, 3, 4, 5, 6]", "[1, 2, 3, 4, 5, 99]"), "beyond the file's last column"),
        (lambda t: t.replace("[csv]", "[csv"), "not valid TOML"),
        (lambda t: t.replace('delimiter = ","', 'delimiter = "ab"'), "delimiter must be one character"),
    ],
)
@needs_data
def test_bad_column_maps_are_one_line_errors(edit, needle, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(Path(MAP).read_text()))
    code, out, err = call(capsys, "identify", str(DATA / "no_torque.csv"), "--columns", str(bad), "--robot", "ur10")
    assert code == 2 and needle in err and one_line(err) and out == "", err


def test_a_missing_map_names_the_shipped_ones(capsys, tmp_path):
    log = tmp_path / "x.csv"
    log.write_text("1,2\n")
    code, _, err = call(capsys, "identify", str(log), "--columns", "no_such_map", "--robot", "ur10")
    assert code == 2 and "shipped maps: ur10_ext_observer" in err and one_line(err)


# ------------------------------------------------------------------------------------ ROS 2 bags
def _write_bag(path, log, names, storage="sqlite3", topic="/joint_states", extra_topic=None, stamp_ns=None):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    joint_state = ts.types["sensor_msgs/msg/JointState"]
    header, time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection(topic, joint_state.__msgtype__, typestore=ts)
        other = writer.add_connection(extra_topic, joint_state.__msgtype__, typestore=ts) if extra_topic else None
        order = np.random.default_rng(0).permutation(len(names))  # the bag lists joints in its own order
        for k in range(log.n_samples):
            ns = int(stamp_ns[k])
            msg = joint_state(header=header(stamp=time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                              name=[names[i] for i in order], position=log.q[k, order], velocity=log.qd[k, order],
                              effort=log.tau_m[k, order])
            writer.write(conn, ns, ts.serialize_cdr(msg, joint_state.__msgtype__))
            if other is not None:
                writer.write(other, ns, ts.serialize_cdr(msg, joint_state.__msgtype__))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_bag_gives_the_same_log_as_the_equivalent_csv_bit_for_bit(storage, tmp_path):
    from impactid.model import nominal_model

    sim = simulated_robot("ur5", 4).slice(0, 400)
    stamp_ns = 1_700_000_000_000_000_000 + np.arange(sim.n_samples, dtype=np.int64) * 1_000_000
    t = stamp_ns / 1e9
    base = Log(t=t, q=sim.q, qd=sim.qd, tau_m=sim.tau_m, meta={"robot": "ur5"})
    csv = tmp_path / "run.csv"
    base.save(csv)
    from_csv = Log.load(csv)
    names = nominal_model("ur5").joint_names
    bag = tmp_path / "bag"
    _write_bag(bag, base, names, storage, stamp_ns=stamp_ns)
    targets = [bag] + ([next(bag.glob("*.mcap"))] if storage == "mcap" else [])
    for target in targets:
        from_bag = load_foreign(target, robot="ur5")
        for key in ("t", "q", "qd", "tau_m"):
            a, b = getattr(from_bag, key), getattr(from_csv, key)
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), key
        assert from_bag.robot == "ur5" and from_bag.meta["topic"] == "/joint_states"


def test_bag_errors_are_one_line(tmp_path, capsys):
    sim = simulated_robot("ur5", 4).slice(0, 50)
    stamp_ns = 10**9 + np.arange(sim.n_samples, dtype=np.int64) * 1_000_000
    bag = tmp_path / "two"
    from impactid.model import nominal_model

    _write_bag(bag, sim, nominal_model("ur5").joint_names, extra_topic="/other_states", stamp_ns=stamp_ns)
    code, _, err = call(capsys, "identify", str(bag), "--robot", "ur5")
    assert code == 2 and "several JointState topics" in err and "--topic" in err and one_line(err)
    code, _, err = call(capsys, "identify", str(bag), "--robot", "ur5", "--topic", "/nope")
    assert code == 2 and "no topic '/nope'" in err and one_line(err)
    code, _, err = call(capsys, "identify", str(bag), "--robot", "ur10", "--topic", "/joint_states")
    assert code == 2 and one_line(err)  # UR10 joint names are not UR5's (same here) or the dynamics disagree
    wrong = tmp_path / "wrong"
    _write_bag(wrong, sim, tuple(f"j{i}" for i in range(6)), stamp_ns=stamp_ns)
    code, _, err = call(capsys, "identify", str(wrong), "--robot", "ur5")
    assert code == 2 and "none of the robot's" in err and "[ros] joints" in err and one_line(err)
    cmap = tmp_path / "names.toml"
    cmap.write_text('[ros]\njoints = ["j0", "j1", "j2", "j3", "j4", "j5"]\n')
    named = load_foreign(wrong, columns=str(cmap), robot="ur5")  # the map names them: they are found
    np.testing.assert_array_equal(named.q, sim.q)
    half = tmp_path / "half.toml"
    half.write_text('[ros]\njoints = ["j0", "j1", "j2", "j3", "j4", "jX"]\n')
    code, _, err = call(capsys, "identify", str(wrong), "--robot", "ur5", "--columns", str(half))
    assert code == 2 and "lack joint(s) jX" in err and one_line(err)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    code, _, err = call(capsys, "identify", str(broken), "--robot", "ur5")
    assert code == 2 and "not a readable ROS 2 bag" in err and one_line(err)
    code, _, err = call(capsys, "identify", str(bag))
    assert code == 2 and "needs --robot" in err and one_line(err)


# ------------------------------------------------------------------------------------ replay
def _replay(capsys, *logs, free=None, out=None):
    """``impactid replay`` of ``logs`` (momentum observer) as JSON; ``free``: the collision-free log to tune on."""
    args = ["replay", *map(str, logs), "--columns", "ur10_ext_observer", "--robot", "ur10", "--estimator", "momentum",
            "--json"] + (["--free", str(free)] if free else []) + (["--out", str(out)] if out else [])
    code, stdout, err = call(capsys, *args)
    assert code == 0, err
    return json.loads(stdout)["per_estimator"]["momentum"]


def _static_events(band: dict) -> list[tuple[float, int, float, float]]:
    """What the static log itself shows, without any estimator: the events of the direct static estimate
    g(q) - tau_m at the replay's band of thresholds, each as (start on the log's clock, the link it points to:
    the last joint whose static torque exceeds its threshold at the event's peak, as a contact on link k loads
    joints 1..k only; its peak in units of the thresholds; its end on the log's clock)."""
    from impactid import api
    from impactid.identification.detect import DetectorConfig, detect
    from impactid.tuning import ThresholdBand

    run = api.open_log(DATA / "ur-static.csv", robot="ur10", columns="ur10_ext_observer")
    log = run.log
    direct = run.model.gravity_torque(log.q) - log.tau_m
    thr = ThresholdBand.from_dict(band, 6, "replay").along(log)
    out = []
    for ev in detect(direct, thr, log.dt, DetectorConfig()):
        ratio = np.abs(direct[ev.start:ev.stop]) / thr[ev.start:ev.stop]
        score = ratio.max(axis=1)
        peak = ratio[score >= 0.9 * score.max()]
        loaded = np.flatnonzero(np.median(peak, axis=0) > 1.0)
        if loaded.size == 0:
            loaded = np.flatnonzero(ratio.max(axis=0) > 1.0)
        out.append((float(log.t[ev.start]), int(loaded[-1]) + 1, float(score.max()), float(log.t[ev.stop - 1])))
    return out


@needs_data
def test_replay_on_the_real_ur10_logs(tmp_path, capsys):
    """Friction explains most of the free-motion floor (held-out half); at rest the residual equals the static
    estimate within twice the at-rest floor (the measured torque's own spread, well under a N m, not the
    floor in motion); the band's detections on the static log are the events the static estimate shows, when
    it shows them (within the observer's lag) and on the link it points to."""
    out = tmp_path / "replay"
    est = _replay(capsys, DATA / "no_torque.csv", DATA / "ur-static.csv", out=out)
    nominal, fitted = np.array(est["floor_nominal"]["p95"]), np.array(est["floor_friction"]["p95"])
    assert np.all(fitted[:3] < 0.6 * nominal[:3])  # fitted friction explains most of joints 1-3's floor
    static = est["logs"]["ur-static.csv"]
    check = static["static_check"]
    rest, motion = np.array(check["floor_p95"]), np.array(check["floor_motion_p95"])
    assert np.all(rest < 1.0) and np.all(rest < 0.2 * motion)  # the at-rest floor, not the one in motion
    assert check["within_floor"] and np.all(np.array(check["diff_p95"]) <= 2 * rest), check
    shown = _static_events(est["band"])
    found = static["band"]["detections"]
    # a clear event (30 % above its threshold) is found when the static estimate shows it, on its link; one that
    # peaks within rounding of the threshold may fall on either side of it for an observer whose residual at rest
    # differs from the static estimate by its at-rest floor (checked above), and is not paired
    clear = [s for s in shown if s[2] >= 1.3]
    assert len(clear) >= 3, shown
    lag = 3 * check["aligned_by_s"] + 0.02  # the observer's delay, and two samples of confirmation
    for t_data, link, _, _ in clear:
        on_time = [ev for ev in found if t_data <= ev["t_detect"] <= t_data + lag]  # on the log's own clock
        assert len(on_time) == 1 and on_time[0]["link"] == link, (t_data, link, found)
    for ev in found:  # and nothing the static estimate does not show
        assert any(a <= ev["t_detect"] <= b for a, _, _, b in shown), (ev["t_detect"], shown)
    written = sorted(p.name for p in out.iterdir())
    assert {"replay.md", "replay.json", "figures"} <= set(written)
    text = (out / "replay.md").read_text()
    assert "Free-motion residual floor" in text and "at-rest floor" in text
    assert "0 (in-sample)" in text  # no_torque.csv's own detections: its thresholds were tuned on it


@needs_data
def test_false_alarms_held_out_on_the_half_of_the_free_motion_the_thresholds_did_not_see(tmp_path, capsys):
    """On the log that tuned them, thresholds cannot show a false alarm (none is below that log's largest
    excursion): replay's 0 on no_torque.csv is in-sample.  Held out, both ways: thresholds (and friction) from
    one half of no_torque.csv, detections counted on the other.  Tuned on the second half (joints 2-4 reverse
    8-12 times there), the first (2-4 reversals) shows none at constant thresholds (at most one at the velocity
    band's); tuned on the first, the second half's reversals exceed them (its residual peaks at 2-5 times the
    first's): 2.8 s of motion does not support 1 alarm per hour, and the README says so."""
    rows = (DATA / "no_torque.csv").read_text().splitlines()
    half = len(rows) // 2
    first, second = tmp_path / "first_half.csv", tmp_path / "second_half.csv"
    first.write_text("\n".join(rows[:half]) + "\n")
    second.write_text("\n".join(rows[half:]) + "\n")
    held_first = _replay(capsys, first, free=second)["logs"]["first_half.csv"]
    held_second = _replay(capsys, second, free=first)["logs"]["second_half.csv"]
    assert held_first["constant"]["n_detections"] == 0  # the quieter half stays under the busier half's thresholds
    assert held_first["band"]["n_detections"] <= 1  # a band (per velocity bin) extrapolates to speeds it saw less of
    assert held_second["constant"]["n_detections"] >= 1 and held_second["band"]["n_detections"] >= 1


@needs_data
def test_load_friction_is_not_claimed_where_it_only_absorbs_model_error():
    """On the real UR10's 5.7 s with the nominal rigid body, the data do not determine a load term (it scales
    with |tau_m|, as the nominal model's gravity error does): every load coefficient is named as not determined,
    stays within its prior's spread of zero (bounded by 0.1), and the held-out floor is no worse than without it; with
    the rigid body fitted too, none reaches the bound (one that did would be left out, and said so)."""
    from impactid.calibration import CalibrationError, calibrate, free_motion_floor
    from impactid.model import nominal_model

    log = load_foreign(DATA / "no_torque.csv", columns="ur10_ext_observer", robot="ur10").resampled()
    model = nominal_model("ur10")
    half = [log.slice(0, log.n_samples // 2)]
    plain = calibrate(half, model, window_s=0.05, fit="friction")
    loaded = calibrate(half, model, window_s=0.05, fit="friction", load=True)
    assert {f"fl{j}" for j in range(1, 7)} <= set(loaded.kept_nominal)
    assert max(loaded.model.friction.load) < 0.05
    test = log.slice(log.n_samples // 2, log.n_samples)
    assert np.all(free_motion_floor(loaded.model, test, 0.05) <= 1.05 * free_motion_floor(plain.model, test, 0.05))
    full = calibrate([log], model, window_s=0.05, fit="all", load=True)
    assert all(v < 0.099 for k, v in zip(full.names, full.values) if k.startswith("fl"))
