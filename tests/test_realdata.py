"""Real robot logs: column maps, ROS 2 bags / MCAP, and what replay shows on the real UR10 logs."""

import json
from pathlib import Path

import numpy as np
import pytest

from impactid.io.log import Log
from impactid.io.bags import load_foreign
from impactid.io.columnmap import ColumnMapError, load_column_map, parse_column_map

from conftest import call, simulated_robot

def _find_data() -> Path:
    """The real UR10 logs: $IMPACTID_SHARED_DATA, else a ``shared/data`` beside any parent of this checkout,
    else the copy kept with the tests (``tests/data``, MIT licence, see its README)."""
    import os

    if os.environ.get("IMPACTID_SHARED_DATA"):
        return Path(os.environ["IMPACTID_SHARED_DATA"]) / "ur10-ext_observer"
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "shared" / "data" / "ur10-ext_observer"
        if candidate.is_dir():
            return candidate
    return Path(__file__).resolve().parent / "data" / "ur10-ext_observer"


DATA = _find_data()
K = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])
needs_data = pytest.mark.skipif(not (DATA / "no_torque.csv").is_file(),
                                reason=f"the real UR10 logs are not in {DATA} ($IMPACTID_SHARED_DATA)")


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
@needs_data
def test_replay_on_the_real_ur10_logs(tmp_path, capsys):
    out = tmp_path / "replay"
    code, stdout, err = call(capsys, "replay", str(DATA / "no_torque.csv"), str(DATA / "ur-static.csv"),
                             "--columns", "ur10_ext_observer", "--robot", "ur10", "--estimator", "momentum",
                             "--out", str(out), "--json")
    assert code == 0, err
    res = json.loads(stdout)
    est = res["per_estimator"]["momentum"]
    assert res["friction"]["fitted"]
    nominal, fitted = np.array(est["floor_nominal"]["p95"]), np.array(est["floor_friction"]["p95"])
    assert np.all(fitted[:3] < 0.6 * nominal[:3])  # fitted friction explains most of joints 1-3's floor
    free = est["logs"]["no_torque.csv"]
    assert free["constant"]["n_detections"] == 0 and free["band"]["n_detections"] == 0
    static = est["logs"]["ur-static.csv"]
    assert static["static_check"]["within_floor"] and static["band"]["n_detections"] >= 1
    first = static["band"]["detections"][0]
    assert 333.4 < first["t_detect"] < 378.9 and 1 <= first["link"] <= 6  # on the log's own clock
    written = sorted(p.name for p in out.iterdir())
    assert {"replay.md", "replay.json", "figures"} <= set(written)
    assert "Free-motion residual floor" in (out / "replay.md").read_text()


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
