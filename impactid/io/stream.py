"""Samples from a stream of text lines (``impactid watch``): CSV lines or JSON lines, one sample per line.

Three forms are read, line by line, each on its own:

- **native CSV**, as ``impactid simulate`` writes it: an optional ``# impactid {...}`` metadata line, a
  header naming the columns (``t,q1..qn,qd1..qn[,qdd1..qn],tau_m1..tau_mn[,base_...]``; other columns, such
  as a simulation's truth, are ignored), then one row per sample.  Without a header a row is taken as
  ``t, q1..qn, qd1..qn, tau_m1..tau_mn`` (1 + 3n values);
- **JSON lines** with the same keys (``{"t": 0.001, "q1": ..., ...}``), or arrays (``"q": [...]``);
- **a foreign CSV through a column map** (:mod:`impactid.io.columnmap`): its columns, units, torque constant
  and sign.  A stream cannot differentiate q on the fly, so the map must name velocity columns.

:meth:`SampleReader.read` returns a :class:`~impactid.io.log.Sample` for a data line, None for a header,
comment or blank line, and raises :class:`StreamError` naming what is wrong for a malformed one (the caller
counts it and goes on).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from impactid.io.log import PLANAR_WRENCH_COLUMNS, SPATIAL_WRENCH_COLUMNS, Sample

META_PREFIX = "# impactid "


class StreamError(ValueError):
    """A line of a stream that is not a sample (one line, naming the problem)."""


class StreamHeaderError(StreamError):
    """The stream's header (its first line that is not a number, before any sample) cannot be read: nothing
    after it can be, so this one is fatal."""


def _names(prefix: str, n: int) -> list[str]:
    return [f"{prefix}{i + 1}" for i in range(n)]


class SampleReader:
    """Turns lines of a stream into samples of an ``n``-joint robot.

    Parameters
    ----------
    n_joints : int
        Joints of the robot.
    columns : ColumnMap or None
        A column map for a foreign CSV (its ``velocity`` columns are required).

    Attributes
    ----------
    meta : dict
        The stream's ``# impactid {...}`` metadata, when it had one (robot, dt, ...).
    """

    def __init__(self, n_joints: int, columns: Any = None) -> None:
        self.n = int(n_joints)
        self.cmap = columns
        self.meta: dict[str, Any] = {}
        self._header: dict[str, int] | None = None
        self._seen = False  # a header or a sample was read: a later line of names is a bad line, not a header
        self._skip = 0
        if columns is not None:
            if not columns.position:
                raise StreamError(f"{columns.source}: names no CSV columns ([time], [position], [torque])")
            if not columns.velocity:
                raise StreamError(f"{columns.source}: a stream needs velocity columns ([velocity]): q cannot be "
                                  "differentiated sample by sample")
            if len(columns.position) != self.n:
                raise StreamError(f"{columns.source}: maps {len(columns.position)} joints, the robot has {self.n}")
            self._skip = columns.skip_rows
            self._map_cols: list[int] | None = None
            if not columns.header:
                self._map_cols = self._resolve({})

    # ------------------------------------------------------------------ lines
    def read(self, line: str) -> Sample | None:
        """The sample of one line (None for a header, comment or blank line); StreamError if malformed."""
        text = line.strip().lstrip("\ufeff")
        if self.cmap is not None:
            return self._read_mapped(text)
        if not text:
            return None
        if text.startswith("#"):
            if text.startswith(META_PREFIX.strip()) and not self.meta:
                try:
                    meta = json.loads(text[len(META_PREFIX.strip()):])
                except ValueError:
                    return None
                if isinstance(meta, dict):
                    self.meta = meta
            return None
        if text.startswith("{"):
            sample = self._read_json(text)
            self._seen = True
            return sample
        fields = [f.strip() for f in text.split(",")]
        if not _is_number(fields[0]):
            if self._seen:
                raise StreamError(f"a line of names ({text[:40]!r}) after the stream's start")
            self._set_header(fields)
            self._seen = True
            return None
        sample = self._read_row(fields)
        self._seen = True
        return sample

    def _set_header(self, names: list[str]) -> None:
        index: dict[str, int] = {}
        for i, name in enumerate(names):
            index.setdefault(name, i)
        need = ["t"] + _names("q", self.n) + _names("qd", self.n) + _names("tau_m", self.n)
        missing = [name for name in need if name not in index]
        if missing:
            raise StreamHeaderError(f"the header names no column {missing[0]!r} (a {self.n}-joint stream needs t, "
                                    f"q1..q{self.n}, qd1..qd{self.n}, tau_m1..tau_m{self.n})")
        self._header = index
        self._width = len(names)

    def _read_row(self, fields: list[str]) -> Sample:
        if self._header is None:
            if len(fields) != 1 + 3 * self.n:
                raise StreamError(f"a row of {len(fields)} values without a header (expected t, q, qd, tau_m: "
                                  f"{1 + 3 * self.n})")
            values = _floats(fields)
            n = self.n
            return _sample(values[0], values[1:1 + n], values[1 + n:1 + 2 * n], values[1 + 2 * n:], None, None)
        if len(fields) != self._width:
            raise StreamError(f"a row of {len(fields)} values under a header of {self._width}")
        index = self._header

        def pick(names: list[str] | tuple[str, ...]) -> list[float] | None:
            if not all(name in index for name in names):
                return None
            return _floats([fields[index[name]] for name in names])

        n = self.n
        return _sample(pick(["t"])[0], pick(_names("q", n)), pick(_names("qd", n)),  # type: ignore[index]
                       pick(_names("tau_m", n)), pick(_names("qdd", n)), self._wrench(pick))

    def _wrench(self, pick: Any) -> list[float] | None:
        return pick(SPATIAL_WRENCH_COLUMNS) or pick(PLANAR_WRENCH_COLUMNS)

    def _read_json(self, text: str) -> Sample:
        try:
            data = json.loads(text)
        except (ValueError, RecursionError):
            raise StreamError("not a JSON object") from None
        if not isinstance(data, dict):
            raise StreamError("not a JSON object")
        n = self.n

        def pick(names: list[str] | tuple[str, ...], key: str | None = None,
                 required: bool = True) -> list[float] | None:
            if key is not None and key in data:
                value = data[key]
                if not isinstance(value, list) or len(value) != len(names):
                    raise StreamError(f"{key!r} must be a list of {len(names)} numbers")
                return _numbers(value, key)
            if all(name in data for name in names):
                return _numbers([data[name] for name in names], names[0])
            if required:
                missing = next(name for name in names if name not in data)
                raise StreamError(f"no {key or missing!r} in the sample")
            return None

        t = pick(["t"])
        wrench = None
        if "base_wrench" in data:
            value = data["base_wrench"]
            if not isinstance(value, list) or len(value) not in (3, 6):
                raise StreamError("'base_wrench' must be a list of 3 or 6 numbers")
            wrench = _numbers(value, "base_wrench")
        else:
            wrench = pick(SPATIAL_WRENCH_COLUMNS, required=False) or pick(PLANAR_WRENCH_COLUMNS, required=False)
        return _sample(t[0], pick(_names("q", n), "q"), pick(_names("qd", n), "qd"),  # type: ignore[index]
                       pick(_names("tau_m", n), "tau_m"), pick(_names("qdd", n), "qdd", required=False), wrench)

    # ------------------------------------------------------------------ column maps
    def _resolve(self, index: dict[str, int]) -> list[int]:
        cmap = self.cmap
        out = []
        for c in (cmap.time, *cmap.position, *cmap.velocity, *cmap.torque):
            if isinstance(c, int):
                out.append(c)
            elif c in index:
                out.append(index[c])
            else:
                raise StreamHeaderError(f"no column named {c!r} in the stream's header (read through {cmap.source})")
        return out

    def _read_mapped(self, text: str) -> Sample | None:
        if self._skip > 0:
            self._skip -= 1
            return None
        if not text:
            return None
        cmap = self.cmap
        fields = [f.strip() for f in text.split(cmap.delimiter)]
        if self._map_cols is None:  # the header line
            index: dict[str, int] = {}
            for i, name in enumerate(fields):
                index.setdefault(name, i)
            self._map_cols = self._resolve(index)
            return None
        if max(self._map_cols) >= len(fields):
            raise StreamError(f"a row of {len(fields)} values; the map reads column {max(self._map_cols)}")
        values = _floats([fields[i] for i in self._map_cols])
        n = self.n
        scale = cmap.torque_scale if cmap.torque_scale is not None else np.ones(n)
        q = [v * cmap.position_scale for v in values[1:1 + n]]
        qd = [v * cmap.velocity_scale for v in values[1 + n:1 + 2 * n]]
        tau = (np.array(values[1 + 2 * n:1 + 3 * n]) * scale).tolist()
        return _sample(values[0] * cmap.time_scale, q, qd, tau, None, None)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _floats(fields: list[str]) -> list[float]:
    try:
        values = [float(f) for f in fields]
    except ValueError:
        bad = next(f for f in fields if not _is_number(f))
        raise StreamError(f"{bad[:40]!r} is not a number") from None
    if not all(math.isfinite(v) for v in values):
        raise StreamError("a value is not finite (NaN or infinite)")
    return values


def _numbers(values: list[Any], name: str) -> list[float]:
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise StreamError(f"{name!r}: not a number")
    out = [float(v) for v in values]
    if not all(math.isfinite(v) for v in out):
        raise StreamError(f"{name!r}: not finite (NaN or infinite)")
    return out


def _sample(t: float, q: list[float] | None, qd: list[float] | None, tau: list[float] | None,
            qdd: list[float] | None, wrench: list[float] | None) -> Sample:
    assert q is not None and qd is not None and tau is not None
    return Sample(t=float(t), q=np.array(q), qd=np.array(qd), tau_m=np.array(tau),
                  qdd=None if qdd is None else np.array(qdd), base_wrench=None if wrench is None else np.array(wrench))


# ------------------------------------------------------------------------------------------ UDP
MAX_DATAGRAM = 65536
RECEIVE_BUFFER = 4 * 1024 * 1024
"""Bytes of socket receive buffer asked for (the kernel may give less): bursts of datagrams wait there."""


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` as (host, port); StreamError naming the problem otherwise."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise StreamError(f"--udp {text!r}: expected HOST:PORT with a port 1..65535")
    return host.strip("[]"), int(port)


def udp_lines(host: str, port: int, idle_timeout: float | None = None) -> Any:
    """The lines of the datagrams that arrive on ``host:port`` (each datagram one or more lines), until no
    datagram came for ``idle_timeout`` s (None: forever)."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        except OSError:
            pass
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise OSError(f"--udp {host}:{port}: cannot listen there ({exc.strerror or exc})") from None
        sock.settimeout(idle_timeout)
        while True:
            try:
                data = sock.recv(MAX_DATAGRAM)
            except socket.timeout:
                return
            yield from data.decode("utf-8", errors="replace").splitlines()
    finally:
        sock.close()


__all__ = ["META_PREFIX", "SampleReader", "StreamError", "StreamHeaderError", "parse_address", "udp_lines"]
