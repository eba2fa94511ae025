"""Real robot logs without editing them: foreign CSVs through a column map (bags: :mod:`impactid.io.bags`).

**Column maps.**  A small TOML file says which column of a headerless or foreign CSV is the time, each joint
position and velocity, and the torque source, with units, so a log straight from a controller loads as is::

    robot = "ur10"                  # optional; --robot must agree
    [csv]
    delimiter = ","                 # default ","
    header = false                  # true: columns are named by the file's first line
    skip_rows = 0                   # lines to skip before the header or the data
    [time]
    column = 0                      # 0-based index, or a header name
    unit = "s"                      # s | ms | us | ns
    [position]
    columns = [1, 2, 3, 4, 5, 6]    # one per joint, in the robot's joint order
    unit = "rad"                    # rad | deg
    [velocity]                      # optional: without it, qd is the derivative of q on the log's clock
    columns = [7, 8, 9, 10, 11, 12]
    unit = "rad/s"                  # rad/s | deg/s
    [torque]
    from = "current"                # "torque" (N m) or "current" (A, times a constant per joint)
    columns = [13, 14, 15, 16, 17, 18]
    unit = "A"                      # torque: N*m | N*mm ; current: A | mA
    constant = [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]   # N m per A, per joint (current only)
    sign = [1, 1, 1, 1, 1, 1]       # optional: -1 where the logged sign is opposite to the joint's

The shipped map for the ext_observer UR10 logs is ``impactid/io/maps/ur10_ext_observer.toml``
(``--columns ur10_ext_observer`` names it).

**ROS 2 bags and MCAP.**  ``sensor_msgs/msg/JointState`` messages (position, velocity, effort) are read with
`rosbags <https://gitlab.com/ternaris/rosbags>`_ from a rosbag2 folder (sqlite3 or MCAP storage) or a bare
``.mcap``/``.db3`` file; ``--topic`` selects the topic when the bag has several.  Joints are matched by
name to the robot's URDF joint names (or to the names a column map's ``[ros] joints`` lists, in the robot's
order); the time is each message's ``header.stamp`` (the bag's receive time if the stamp is zero).  A
column map's ``[torque]`` block converts an effort that is a current.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from impactid.io.log import Log, LogError

MAPS_DIR = Path(__file__).parent / "maps"
MAX_MAP_BYTES = 100_000
MAX_FOREIGN_BYTES = 4 * 1024**3

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180}
VELOCITY_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180}
TORQUE_UNITS = {"N*m": 1.0, "Nm": 1.0, "N m": 1.0, "N*mm": 1e-3}
CURRENT_UNITS = {"A": 1.0, "mA": 1e-3}
JOINT_STATE = "sensor_msgs/msg/JointState"

_KEYS = {
    "": {"robot", "csv", "time", "position", "velocity", "torque", "ros"},
    "csv": {"delimiter", "header", "skip_rows"},
    "time": {"column", "unit"},
    "position": {"columns", "unit"},
    "velocity": {"columns", "unit"},
    "torque": {"from", "columns", "unit", "constant", "sign"},
    "ros": {"topic", "joints"},
}


class ColumnMapError(ValueError):
    """A column map that cannot be used (one line naming the file and the key)."""


@dataclass(frozen=True)
class ColumnMap:
    """Where a foreign log keeps each quantity, and in which unit (see the module docstring).

    Attributes
    ----------
    source : str
        The map's file (for messages).
    robot : str or None
        Robot the map is for.
    delimiter : str
    header : bool
    skip_rows : int
    time : int or str
        Column of the time.
    time_scale : float
        Seconds per unit of the time column.
    position, velocity : tuple of (int or str)
        Columns of q and qd (``velocity`` empty: differentiate q).
    position_scale, velocity_scale : float
        Radians (per second) per unit.
    torque : tuple of (int or str)
        Columns of the torque source (empty for a bag's effort).
    torque_scale : numpy.ndarray, shape (n,) or None
        N m per unit of the torque source, per joint, with the sign (None: 1 for every joint).
    torque_from : str
        ``"torque"`` or ``"current"``.
    topic : str or None
        Default JointState topic of a bag.
    joints : tuple of str or None
        Joint names of a bag in the robot's order.
    """

    source: str
    robot: str | None = None
    delimiter: str = ","
    header: bool = False
    skip_rows: int = 0
    time: int | str = 0
    time_scale: float = 1.0
    position: tuple[int | str, ...] = ()
    position_scale: float = 1.0
    velocity: tuple[int | str, ...] = ()
    velocity_scale: float = 1.0
    torque: tuple[int | str, ...] = ()
    torque_scale: np.ndarray | None = None
    torque_from: str = "torque"
    topic: str | None = None
    joints: tuple[str, ...] | None = None

    @property
    def n_joints(self) -> int | None:
        """Joints the map names (None when it names no CSV columns)."""
        return len(self.position) or None


def _fail(source: str, message: str) -> ColumnMapError:
    return ColumnMapError(f"{source}: {message}")


def _table(data: dict[str, Any], key: str, source: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise _fail(source, f"[{key}] must be a table")
    unknown = sorted(set(value) - _KEYS[key])
    if unknown:
        raise _fail(source, f"unknown key {unknown[0]!r} in [{key}] (known: {', '.join(sorted(_KEYS[key]))})")
    return value


def _column(value: Any, where: str, source: str, header: bool) -> int | str:
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise _fail(source, f"{where} must be a 0-based column index or a header name")
    if isinstance(value, int):
        if not 0 <= value < 100_000:
            raise _fail(source, f"{where} = {value} is not a column index")
        return value
    if not header:
        raise _fail(source, f"{where} = {value!r} names a column, but [csv] header is false")
    if not value or len(value) > 200:
        raise _fail(source, f"{where}: {value!r} is not a column name")
    return value


def _columns(table: dict[str, Any], key: str, source: str, header: bool, n: int | None) -> tuple[int | str, ...]:
    value = table.get("columns")
    if not isinstance(value, list) or not value or len(value) > 64:
        raise _fail(source, f"[{key}] columns must be a list with one column per joint")
    cols = tuple(_column(v, f"[{key}] columns[{i}]", source, header) for i, v in enumerate(value))
    if n is not None and len(cols) != n:
        raise _fail(source, f"[{key}] names {len(cols)} columns, [position] {n}")
    return cols


def _unit(table: dict[str, Any], key: str, units: dict[str, float], default: str, source: str) -> float:
    unit = table.get("unit", default)
    if not isinstance(unit, str) or unit not in units:
        raise _fail(source, f"[{key}] unit {unit!r} is not one of {', '.join(units)}")
    return units[unit]


def _per_joint(table: dict[str, Any], key: str, n: int, source: str, default: float | None) -> np.ndarray:
    value = table.get(key)
    if value is None:
        if default is None:
            raise _fail(source, f"[torque] {key} is needed: one number per joint")
        return np.full(n, default)
    if not isinstance(value, list) or len(value) != n or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                             for v in value):
        raise _fail(source, f"[torque] {key} must be a list of {n} numbers")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise _fail(source, f"[torque] {key} must be finite")
    return arr


def parse_column_map(text: str, source: str) -> ColumnMap:
    """A column map from its TOML text (see the module docstring)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(source, f"not valid TOML ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise _fail(source, "nested too deeply to be a column map") from None
    unknown = sorted(set(data) - _KEYS[""])
    if unknown:
        raise _fail(source, f"unknown key {unknown[0]!r} (known: {', '.join(sorted(_KEYS['']))})")
    robot = data.get("robot")
    if robot is not None and (not isinstance(robot, str) or not robot):
        raise _fail(source, "robot must be a robot name")
    csv = _table(data, "csv", source)
    delimiter = csv.get("delimiter", ",")
    if not isinstance(delimiter, str) or len(delimiter) != 1 or delimiter in "\n\r\"0123456789.-+eE":
        raise _fail(source, f"[csv] delimiter must be one character such as ',' or ';', got {delimiter!r}")
    header = csv.get("header", False)
    if not isinstance(header, bool):
        raise _fail(source, "[csv] header must be true or false")
    skip = csv.get("skip_rows", 0)
    if isinstance(skip, bool) or not isinstance(skip, int) or not 0 <= skip <= 10_000:
        raise _fail(source, "[csv] skip_rows must be an integer 0..10000")
    ros = _table(data, "ros", source)
    topic = ros.get("topic")
    if topic is not None and (not isinstance(topic, str) or not topic.startswith("/")):
        raise _fail(source, "[ros] topic must be a topic name starting with '/'")
    joints = ros.get("joints")
    if joints is not None:
        if not isinstance(joints, list) or not joints or not all(isinstance(j, str) and j for j in joints):
            raise _fail(source, "[ros] joints must be a list of joint names")
        if len(set(joints)) != len(joints):
            raise _fail(source, "[ros] joints names a joint twice")
        joints = tuple(joints)
    time = _table(data, "time", source)
    position = _table(data, "position", source)
    velocity = _table(data, "velocity", source)
    torque = _table(data, "torque", source)
    csv_given = bool(position or time)
    pos_cols: tuple[int | str, ...] = ()
    vel_cols: tuple[int | str, ...] = ()
    tau_cols: tuple[int | str, ...] = ()
    if csv_given:
        if "column" not in time:
            raise _fail(source, "[time] column is needed")
        pos_cols = _columns(position, "position", source, header, None)
        if velocity:
            vel_cols = _columns(velocity, "velocity", source, header, len(pos_cols))
        if not torque:
            raise _fail(source, "[torque] is needed: the columns of the joint torques or motor currents")
        tau_cols = _columns(torque, "torque", source, header, len(pos_cols))
        used = [_column(time["column"], "[time] column", source, header), *pos_cols, *vel_cols, *tau_cols]
        if len(set(used)) != len(used):
            raise _fail(source, "a column is used twice")
    n = len(pos_cols) or (len(joints) if joints else None)
    source_kind = torque.get("from", "torque")
    if not isinstance(source_kind, str) or source_kind not in ("torque", "current"):
        raise _fail(source, f"[torque] from must be 'torque' or 'current', got {source_kind!r}")
    scale = None
    if torque:
        if "columns" in torque and not csv_given:
            raise _fail(source, "[torque] columns needs [time] and [position] (a bag's effort has no columns)")
        if source_kind == "current":
            if n is None:
                raise _fail(source, "[torque] from = 'current' needs the number of joints ([position] or [ros] joints)")
            unit = _unit(torque, "torque", CURRENT_UNITS, "A", source)
            constant = _per_joint(torque, "constant", n, source, None)
            if np.any(constant <= 0) or np.any(constant > 1e4):
                raise _fail(source, "[torque] constant must be positive N m per A (at most 1e4)")
            scale = unit * constant
        else:
            if "constant" in torque:
                raise _fail(source, "[torque] constant applies to from = 'current' only")
            unit = _unit(torque, "torque", TORQUE_UNITS, "N*m", source)
            scale = None if n is None else np.full(n, unit)
        if n is not None:
            sign = _per_joint(torque, "sign", n, source, 1.0)
            if not np.all(np.abs(sign) == 1):
                raise _fail(source, "[torque] sign must be 1 or -1 per joint")
            scale = (np.ones(n) if scale is None else scale) * sign
    return ColumnMap(
        source=source, robot=robot, delimiter=delimiter, header=header, skip_rows=skip,
        time=_column(time["column"], "[time] column", source, header) if csv_given else 0,
        time_scale=_unit(time, "time", TIME_UNITS, "s", source),
        position=pos_cols, position_scale=_unit(position, "position", ANGLE_UNITS, "rad", source),
        velocity=vel_cols, velocity_scale=_unit(velocity, "velocity", VELOCITY_UNITS, "rad/s", source),
        torque=tau_cols, torque_scale=scale, torque_from=source_kind, topic=topic, joints=joints,
    )


def load_column_map(name: str | Path) -> ColumnMap:
    """A column map from a file, or a shipped map by name (``ur10_ext_observer``)."""
    path = Path(name)
    if not path.exists() and not path.suffix and (MAPS_DIR / f"{name}.toml").is_file():
        path = MAPS_DIR / f"{name}.toml"
    if not path.exists():
        shipped = ", ".join(sorted(p.stem for p in MAPS_DIR.glob("*.toml")))
        raise ColumnMapError(f"{name}: no such column map (shipped maps: {shipped})")
    from impactid.io.inputfiles import read_text

    return parse_column_map(read_text(path, "column map", MAX_MAP_BYTES, ColumnMapError), str(path))


# ------------------------------------------------------------------------------------------ CSV
def _header_index(path: Path, cmap: ColumnMap) -> dict[str, int]:
    with path.open("r", encoding="utf-8-sig", errors="replace") as fh:  # a byte-order mark is not part of a name
        for _ in range(cmap.skip_rows):
            fh.readline()
        line = fh.readline(1_000_000).lstrip("\ufeff").rstrip("\r\n")
    names = [n.strip() for n in line.split(cmap.delimiter)]
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        index.setdefault(name, i)
    return index


def _resolve(cols: tuple[int | str, ...], index: dict[str, int] | None, path: Path) -> list[int]:
    out = []
    for c in cols:
        if isinstance(c, int):
            out.append(c)
        elif index is None or c not in index:
            raise LogError(f"{path}: no column named {c!r} in its header")
        else:
            out.append(index[c])
    return out


def read_mapped_csv(path: str | Path, cmap: ColumnMap, robot: str | None = None) -> Log:
    """A log from a foreign CSV through ``cmap``.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    cmap : ColumnMap
        Where each quantity is, and its unit.
    robot : str or None
        The robot it was recorded on (recorded in the log's metadata; the map's ``robot`` must agree).

    Returns
    -------
    Log
        t (s, the log's own clock), q (rad), qd (rad/s) and tau_m (N m), each of shape (N, n).
    """
    path = Path(path)
    if not cmap.position:
        raise ColumnMapError(f"{cmap.source}: names no CSV columns ([time], [position], [torque])")
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if not path.is_file():
        raise LogError(f"{path}: not a regular file")
    if path.stat().st_size > MAX_FOREIGN_BYTES:
        raise LogError(f"{path}: larger than {MAX_FOREIGN_BYTES >> 30} GiB")
    index = _header_index(path, cmap) if cmap.header else None
    t_col = _resolve((cmap.time,), index, path)
    q_cols = _resolve(cmap.position, index, path)
    v_cols = _resolve(cmap.velocity, index, path)
    m_cols = _resolve(cmap.torque, index, path)
    used = t_col + q_cols + v_cols + m_cols
    _check_distinct(path, cmap, used)
    try:
        with path.open("r", encoding="utf-8-sig", errors="strict") as fh:
            table = np.loadtxt(fh, delimiter=cmap.delimiter, skiprows=cmap.skip_rows + int(cmap.header),
                               usecols=used, ndmin=2, dtype=float, comments=None)
    except UnicodeDecodeError:
        raise LogError(f"{path}: not UTF-8 text") from None
    except (ValueError, IndexError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if "usecols" in message or "invalid column index" in message or isinstance(exc, IndexError):
            message = f"a column the map uses is beyond the file's last column ({max(used)} > {message})"
        raise LogError(f"{path}: {message} (read through {cmap.source})") from None
    if table.shape[0] < 2:
        raise LogError(f"{path}: fewer than 2 data rows")
    n = len(q_cols)
    t = table[:, 0] * cmap.time_scale
    q = table[:, 1:1 + n] * cmap.position_scale
    if v_cols:
        qd = table[:, 1 + n:1 + 2 * n] * cmap.velocity_scale
        k = 1 + 2 * n
    else:
        qd = derivative(t, q, path)
        k = 1 + n
    scale = cmap.torque_scale if cmap.torque_scale is not None else np.ones(n)
    tau = table[:, k:k + n] * scale
    meta = log_meta(cmap, robot, path, derived_velocity=not v_cols)
    return checked_log(path, t, q, qd, tau, meta)


def _check_distinct(path: Path, cmap: ColumnMap, used: list[int]) -> None:
    """Refuse one file column read as two quantities (a column named in one field and given by index in another)."""
    fields = ([("[time] column", cmap.time)] + [(f"[position] columns[{i}]", c) for i, c in enumerate(cmap.position)]
              + [(f"[velocity] columns[{i}]", c) for i, c in enumerate(cmap.velocity)]
              + [(f"[torque] columns[{i}]", c) for i, c in enumerate(cmap.torque)])
    first: dict[int, tuple[str, int | str]] = {}
    for (field, given), index in zip(fields, used):
        if index in first:
            other, was = first[index]
            raise ColumnMapError(f"{cmap.source}: {other} = {was!r} and {field} = {given!r} are the same column "
                                 f"({index}) of {path.name}")
        first[index] = (field, given)


def derivative(t: np.ndarray, q: np.ndarray, path: Path) -> np.ndarray:
    if t.size < 3 or not np.all(np.diff(t) > 0):
        raise LogError(f"{path}: the time must increase to differentiate q")
    return np.gradient(q, t, axis=0)


def log_meta(cmap: ColumnMap | None, robot: str | None, path: Path, derived_velocity: bool) -> dict[str, Any]:
    named = cmap.robot if cmap is not None else None
    if robot and named and robot != named:
        raise ColumnMapError(f"{cmap.source}: the map is for robot {named!r}, not {robot!r}")  # type: ignore[union-attr]
    meta: dict[str, Any] = {"source": path.name}
    if robot or named:
        meta["robot"] = robot or named
    if cmap is not None:
        meta["column_map"] = Path(cmap.source).name
        meta["torque_from"] = cmap.torque_from
    if derived_velocity:
        meta["velocity"] = "differentiated from q"
    return meta


def checked_log(path: Path, t: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, meta: dict[str, Any]) -> Log:
    try:
        return Log(t=t, q=q, qd=qd, tau_m=tau, meta=meta)
    except LogError as exc:
        raise LogError(f"{path}: {exc}") from None


__all__ = ["ColumnMap", "ColumnMapError", "checked_log", "derivative", "load_column_map", "log_meta", "parse_column_map",
           "read_mapped_csv"]
