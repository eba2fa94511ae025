"""Logs: measurements, optional ground truth and metadata; strict CSV and NPZ input/output.

CSV layout (header row, SI units, full double precision), for a robot with n joints::

    t, q1..qn, qd1..qdn, [qdd1..qddn], tau_m1..tau_mn, [tau_j1..tau_jn], [base wrench],
    [ft_fx, ft_fy, ft_fz, ft_mx, ft_my, ft_mz],
    [tau_ext1..tau_extn, fx, fy, fz, contact_link, contact_d | contact_px, contact_py, contact_pz]

The base wrench is ``base_fx, base_fz, base_my`` for the planar arm or ``base_fx, base_fy, base_fz,
base_mx, base_my, base_mz`` for a 6-axis sensor.  A robot with sensing redundancy logs, beside the motor
torques ``tau_m`` (from the currents), the link-side joint torques ``tau_j`` (joint-torque sensors, after
the gear) and the reading ``ft_*`` of a 6-axis force/torque sensor in the chain, which sits at the origin
of link ``ft_link``'s frame and measures in that frame the wrench the links before it apply to links
``ft_link``..n (forces in N, moments in N m about that origin; ``ft_link = 1`` is a sensor at the base).
In a CSV the link is the metadata line's ``"ft_link"`` (required with ``ft_*`` columns); in an NPZ it is
the array ``ft_link``.  The truth locates the contact by ``contact_d`` (the
planar arm: m along the link from its joint) or by its world point ``contact_p*`` (m).  A first line
``# impactid {json}`` may carry metadata (the robot, its URDF hash, the scenario).

Loading is strict: a missing or unknown column, a NaN or inf, a ragged row, a token that is not a
decimal number, time that does not increase, a step far shorter than the others, or an empty file is refused
with a :class:`LogError` whose one-line message names the problem.

Time is the log's own clock.  Real controllers sample with jitter (the UR10 logs in shared/data step
10 and 12 ms; a Panda's real-time log steps 0.7-1.6 ms) and drop packets now and then (the Panda's: 2-9
ms): every step within ``[MIN_STEP_RATIO, MAX_STEP_RATIO]`` times the median step is jitter; a step up
to ``MAX_DROP_RATIO`` times the median is a drop, counted (:attr:`Log.drops`) and interpolated over
when the log is resampled; a longer step is a **gap**: the log is read whole, and :meth:`Log.segments`
splits it there into stretches that are processed apart (:attr:`Log.gaps`, each segment's
``meta["segment"]``).  Steps within ``UNIFORM_TOLERANCE`` of the median (floating-point rounding of epoch
timestamps) count as uniform; a log with more jitter or with drops is resampled onto a uniform grid on its
own clock by :meth:`Log.resampled`, which records that it did.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from impactid.io.csvtable import META_PREFIX, TableError, check_regular_file, read_table

UNIFORM_TOLERANCE = 1e-3
"""Largest relative deviation of a time step from the median that still counts as uniform sampling."""
MIN_STEP_RATIO = 0.4
"""Shortest accepted time step, as a fraction of the median step."""
MAX_STEP_RATIO = 1.6
"""Longest step that is jitter, as a multiple of the median step (a longer one is a drop)."""
MAX_DROP_RATIO = 20.0
"""Longest step interpolated over as a dropped stretch (times the median step): 20 ms at 1 kHz, 0.2 s at 100
Hz; a longer step is a gap, where :meth:`Log.segments` splits the log."""
MAX_NPZ_BYTES = 8 * 1024**3
"""Largest uncompressed NPZ content accepted."""
MAX_NPZ_RATIO = 50
"""Largest uncompressed / compressed size ratio of an NPZ archive (a larger one is refused unread)."""

PLANAR_WRENCH_COLUMNS = ("base_fx", "base_fz", "base_my")
SPATIAL_WRENCH_COLUMNS = ("base_fx", "base_fy", "base_fz", "base_mx", "base_my", "base_mz")
FORCE_COLUMNS = ("fx", "fy", "fz")
POINT_COLUMNS = ("contact_px", "contact_py", "contact_pz")
FT_COLUMNS = ("ft_fx", "ft_fy", "ft_fz", "ft_mx", "ft_my", "ft_mz")
ARRAYS = ("t", "q", "qd", "tau_m", "qdd", "base_wrench", "tau_ext", "force", "contact_link", "contact_d", "contact_point",
          "tau_j", "ft_wrench")


class LogError(ValueError):
    """A log that cannot be used; the message is one line naming the problem."""


def _names(prefix: str, n: int) -> list[str]:
    return [f"{prefix}{i + 1}" for i in range(n)]


@dataclass
class Sample:
    """One sample of measurements, as an estimator's streaming ``update`` receives it.

    Attributes
    ----------
    t : float
        Time in s (the log's clock).
    q, qd : numpy.ndarray, shape (n,)
        Joint positions (rad) and velocities (rad/s).
    qdd : numpy.ndarray, shape (n,) or None
        Joint accelerations (rad/s^2), when measured.
    tau_m : numpy.ndarray, shape (n,)
        Motor (or joint-torque-sensor) torques, N m.
    base_wrench : numpy.ndarray, shape (3,) or (6,), or None
        Base force/torque sensor reading, when there is one (see :class:`Log`).
    tau_j : numpy.ndarray, shape (n,), or None
        Link-side joint torques (joint-torque sensors beside the motor currents), N m, when measured.
    ft_wrench : numpy.ndarray, shape (6,), or None
        Reading of the in-chain force/torque sensor in its own frame (N, N m), when there is one.
    ft_link : int or None
        The link at whose frame origin the force/torque sensor sits (1-based).
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray | None
    tau_m: np.ndarray
    base_wrench: np.ndarray | None = None
    tau_j: np.ndarray | None = None
    ft_wrench: np.ndarray | None = None
    ft_link: int | None = None


def base_force(wrench: np.ndarray) -> np.ndarray:
    """World force (..., 3) in N from a base wrench of 3 (planar: Fx, Fz, My) or 6 (F, M) components."""
    wrench = np.asarray(wrench, dtype=float)
    if wrench.shape[-1] == 3:
        out = np.zeros(wrench.shape[:-1] + (3,))
        out[..., 0] = wrench[..., 0]
        out[..., 2] = wrench[..., 1]
        return out
    return wrench[..., :3]


@dataclass
class Log:
    """A run of a robot: measurements plus optional truth.

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Sample times in s on the log's own clock, increasing (jitter within tolerance, see module docstring).
    q, qd : numpy.ndarray, shape (N, n)
        Measured joint positions (rad) and velocities (rad/s).
    tau_m : numpy.ndarray, shape (N, n)
        Measured motor torques in N m (or link-side torques for joint-torque sensors).
    qdd : numpy.ndarray, shape (N, n) or None
        Measured joint accelerations (rad/s^2), if the robot measures them.
    base_wrench : numpy.ndarray, shape (N, 3) or (N, 6), or None
        Wrench the arm exerts on its base, at the base origin, world frame: planar (Fx, Fz in N, My in
        N m) or spatial (Fx, Fy, Fz in N, Mx, My, Mz in N m).
    tau_ext : numpy.ndarray, shape (N, n) or None
        Truth: external joint torque in N m.
    force : numpy.ndarray, shape (N, 3) or None
        Truth: external force (Fx, Fy, Fz) in N, world frame.
    contact_link : numpy.ndarray of int, shape (N,) or None
        Truth: link in contact (1-based), 0 when there is none.
    contact_d : numpy.ndarray, shape (N,) or None
        Truth (planar arm): distance of the contact point from the link's joint, m (0 when none).
    contact_point : numpy.ndarray, shape (N, 3) or None
        Truth: world position of the contact point, m (0 when none).
    meta : dict
        JSON-serializable metadata (robot, scenario, sensors, seed, ...).
    tau_j : numpy.ndarray, shape (N, n) or None
        Measured link-side joint torques (joint-torque sensors after the gear, beside ``tau_m`` from the
        currents), N m.
    ft_wrench : numpy.ndarray, shape (N, 6) or None
        Reading of the in-chain force/torque sensor: force (N) and moment about its origin (N m), in the
        frame of link ``ft_link`` (see the module docstring).
    ft_link : int or None
        The link at whose frame origin the force/torque sensor sits, 1..n (required with ``ft_wrench``).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau_m: np.ndarray
    qdd: np.ndarray | None = None
    base_wrench: np.ndarray | None = None
    tau_ext: np.ndarray | None = None
    force: np.ndarray | None = None
    contact_link: np.ndarray | None = None
    contact_d: np.ndarray | None = None
    contact_point: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    tau_j: np.ndarray | None = None
    ft_wrench: np.ndarray | None = None
    ft_link: int | None = None

    def __post_init__(self) -> None:
        self.t = _as1d(self.t, "t", None)
        n_samples = self.t.size
        if n_samples == 0:
            raise LogError("log is empty (no samples)")
        self.q = _as2d(self.q, "q", n_samples, None)
        n = self.q.shape[1]
        if n == 0:
            raise LogError("log has no joints")
        self.qd = _as2d(self.qd, "qd", n_samples, n)
        self.tau_m = _as2d(self.tau_m, "tau_m", n_samples, n)
        if self.qdd is not None:
            self.qdd = _as2d(self.qdd, "qdd", n_samples, n)
        if self.base_wrench is not None:
            self.base_wrench = _as2d(self.base_wrench, "base_wrench", n_samples, None)
            if self.base_wrench.shape[1] not in (3, 6):
                raise LogError(f"base_wrench has {self.base_wrench.shape[1]} columns; expected 3 (planar) or 6")
        if self.tau_j is not None:
            self.tau_j = _as2d(self.tau_j, "tau_j", n_samples, n)
        if self.ft_wrench is not None:
            self.ft_wrench = _as2d(self.ft_wrench, "ft_wrench", n_samples, 6)
            link = self.ft_link
            if isinstance(link, np.integer) or (isinstance(link, np.ndarray) and link.shape == ()
                                                and link.dtype.kind in "iu"):
                link = int(link)
            if not (isinstance(link, int) and not isinstance(link, bool) and 1 <= link <= n):
                raise LogError(f"ft_wrench needs the sensor's link ft_link, an integer in 1..{n} (got {link!r})")
            self.ft_link = int(link)
        elif self.ft_link is not None:
            raise LogError("ft_link is given but the log has no ft_wrench")
        truth = [self.tau_ext, self.force, self.contact_link]
        located = self.contact_d is not None or self.contact_point is not None
        if (any(x is not None for x in truth) or located) and not (all(x is not None for x in truth) and located):
            raise LogError("truth is partial: tau_ext, force, contact_link and contact_d (or contact_p*) go together")
        if self.tau_ext is not None:
            self.tau_ext = _as2d(self.tau_ext, "tau_ext", n_samples, n)
            self.force = _as2d(self.force, "force", n_samples, 3)
            if self.contact_d is not None:
                self.contact_d = _as1d(self.contact_d, "contact_d", n_samples)
            if self.contact_point is not None:
                self.contact_point = _as2d(self.contact_point, "contact_point", n_samples, 3)
            link = _as1d(self.contact_link, "contact_link", n_samples)
            if np.any(link != np.round(link)) or np.any((link < 0) | (link > n)):
                raise LogError(f"contact_link must be integers in 0..{n}")
            self.contact_link = link.astype(np.int64)
        if not isinstance(self.meta, dict):
            raise LogError("log metadata must be a JSON object")
        self._clock = _check_time(self.t)

    # ------------------------------------------------------------------ views
    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.t.size)

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self.q.shape[1])

    @property
    def dt(self) -> float:
        """Sample period in s: the mean of the steps near the median one (so the rounding of epoch
        timestamps averages out); a single-sample log reports meta['dt'] or 1 ms."""
        if self.t.size < 2:
            value = self.meta.get("dt", 1e-3)
            return float(value) if isinstance(value, (int, float)) and value > 0 else 1e-3
        return self._clock[0]

    @property
    def jitter(self) -> float:
        """Largest relative deviation of a time step from the median step (0 for a uniform clock)."""
        return self._clock[1]

    @property
    def drops(self) -> tuple[int, float]:
        """Dropped stretches of the clock: (count, longest step in s); steps longer than
        ``MAX_STEP_RATIO`` times the period, up to ``MAX_DROP_RATIO`` times (see the module docstring)."""
        return self._clock[2], self._clock[3]

    @property
    def gaps(self) -> tuple[int, ...]:
        """Samples that start a new segment: the step before each is longer than ``MAX_DROP_RATIO`` times the
        period (empty when the clock has no gap)."""
        return self._clock[4]

    @property
    def uniform(self) -> bool:
        """Whether the clock is uniform within :data:`UNIFORM_TOLERANCE`, drops nothing and has no gap."""
        return self.jitter <= UNIFORM_TOLERANCE and self._clock[2] == 0 and not self._clock[4]

    def segments(self) -> list["Log"]:
        """The stretches between the clock's gaps, each a log of its own (copies) whose ``meta["segment"]``
        says which part of this log it is (index from 1, count, first and last sample, start and end time on
        the log's clock, the gap before it in s); ``[self]`` when there is no gap."""
        if not self.gaps:
            return [self]
        bounds = [0, *self.gaps, self.n_samples]
        out = []
        for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            part = self.slice(a, b)
            part.meta["segment"] = {"index": k + 1, "of": len(bounds) - 1, "samples": [a, b - 1],
                                    "t": [float(self.t[a]), float(self.t[b - 1])],
                                    "gap_before_s": None if a == 0 else round(float(self.t[a] - self.t[a - 1]), 6)}
            out.append(part)
        return out

    @property
    def has_truth(self) -> bool:
        """Whether the log carries ground truth."""
        return self.tau_ext is not None

    @property
    def robot(self) -> str | None:
        """Robot named in the metadata, if any."""
        value = self.meta.get("robot")
        return value if isinstance(value, str) else None

    @property
    def measured(self) -> frozenset[str]:
        """Names of the measured signals (a subset of q, qd, qdd, tau_m, base_wrench, tau_j, ft_wrench)."""
        names = {"q", "qd", "tau_m"}
        for name in ("qdd", "base_wrench", "tau_j", "ft_wrench"):
            if getattr(self, name) is not None:
                names.add(name)
        return frozenset(names)

    def base_force(self) -> np.ndarray | None:
        """The base sensor's force in 3-D world coordinates (N, 3), N (None without a base sensor)."""
        return None if self.base_wrench is None else base_force(self.base_wrench)

    def samples(self) -> Iterator[Sample]:
        """Iterate over the samples, as a streaming estimator sees them."""
        for k in range(self.n_samples):
            yield self.sample(k)

    def sample(self, k: int) -> Sample:
        """Sample ``k`` (views into the log's arrays)."""
        return Sample(
            t=float(self.t[k]), q=self.q[k], qd=self.qd[k], qdd=None if self.qdd is None else self.qdd[k],
            tau_m=self.tau_m[k], base_wrench=None if self.base_wrench is None else self.base_wrench[k],
            tau_j=None if self.tau_j is None else self.tau_j[k],
            ft_wrench=None if self.ft_wrench is None else self.ft_wrench[k], ft_link=self.ft_link,
        )

    def _arrays(self) -> dict[str, np.ndarray | None]:
        return {name: getattr(self, name) for name in ARRAYS}

    def slice(self, start: int, stop: int) -> "Log":
        """Samples ``start:stop`` as a new log (copies)."""
        cut = {k: None if v is None else np.array(v[start:stop]) for k, v in self._arrays().items()}
        return Log(**cut, meta=dict(self.meta), ft_link=self.ft_link)  # type: ignore[arg-type]

    def without_truth(self) -> "Log":
        """The same measurements with the truth removed (what an estimator may see)."""
        return Log(t=self.t, q=self.q, qd=self.qd, tau_m=self.tau_m, qdd=self.qdd, base_wrench=self.base_wrench,
                   tau_j=self.tau_j, ft_wrench=self.ft_wrench, ft_link=self.ft_link, meta=dict(self.meta))

    def readonly(self) -> "Log":
        """The measurements as read-only views (an estimator that writes into them gets an error)."""
        def view(x: np.ndarray | None) -> np.ndarray | None:
            if x is None:
                return None
            v = x.view()
            v.flags.writeable = False
            return v

        return Log(t=view(self.t), q=view(self.q), qd=view(self.qd), tau_m=view(self.tau_m), qdd=view(self.qdd),
                   base_wrench=view(self.base_wrench), tau_j=view(self.tau_j), ft_wrench=view(self.ft_wrench),
                   ft_link=self.ft_link, meta=dict(self.meta))

    def resampled(self) -> "Log":
        """The log on a uniform grid t0 + k dt (dt the median step, same clock), linear interpolation.

        A uniform log is returned unchanged.  Otherwise every signal is interpolated linearly onto the
        grid (the contact link and the contact location take the nearest sample) and
        ``meta["resampled"]`` records the original jitter and sample count.
        """
        if self.uniform:
            return self
        if self.gaps:
            raise LogError(f"the clock has {len(self.gaps)} gap(s) longer than {MAX_DROP_RATIO:g} x its period (the "
                           f"first before sample {self.gaps[0]}): resample each of Log.segments() instead")
        dt = self.dt
        t0 = float(self.t[0])
        count = int(np.floor((float(self.t[-1]) - t0) / dt + 1e-9)) + 1
        grid = t0 + dt * np.arange(count)

        def lerp(x: np.ndarray | None) -> np.ndarray | None:
            if x is None:
                return None
            return np.column_stack([np.interp(grid, self.t, x[:, j]) for j in range(x.shape[1])])

        nearest = np.clip(np.searchsorted(self.t, grid - 0.5 * dt), 0, self.n_samples - 1)
        meta = dict(self.meta)
        meta["resampled"] = {"from_samples": self.n_samples, "jitter": round(self.jitter, 6), "dt": dt,
                             "drops": self.drops[0], "longest_drop_s": round(self.drops[1], 6),
                             "method": "linear interpolation onto t0 + k dt"}
        return Log(
            t=grid, q=lerp(self.q), qd=lerp(self.qd), tau_m=lerp(self.tau_m), qdd=lerp(self.qdd),
            base_wrench=lerp(self.base_wrench), tau_ext=lerp(self.tau_ext), force=lerp(self.force),
            tau_j=lerp(self.tau_j), ft_wrench=lerp(self.ft_wrench), ft_link=self.ft_link,
            contact_link=None if self.contact_link is None else self.contact_link[nearest],
            contact_d=None if self.contact_d is None else self.contact_d[nearest],
            contact_point=None if self.contact_point is None else self.contact_point[nearest], meta=meta,
        )

    # --------------------------------------------------------------- columns
    def columns(self) -> dict[str, np.ndarray]:
        """The log as named 1-D columns in CSV order."""
        n = self.n_joints
        cols: dict[str, np.ndarray] = {"t": self.t}
        for prefix, arr in (("q", self.q), ("qd", self.qd), ("qdd", self.qdd), ("tau_m", self.tau_m), ("tau_j", self.tau_j)):
            if arr is not None:
                for i, name in enumerate(_names(prefix, n)):
                    cols[name] = arr[:, i]
        if self.base_wrench is not None:
            names = PLANAR_WRENCH_COLUMNS if self.base_wrench.shape[1] == 3 else SPATIAL_WRENCH_COLUMNS
            for i, name in enumerate(names):
                cols[name] = self.base_wrench[:, i]
        if self.ft_wrench is not None:
            for i, name in enumerate(FT_COLUMNS):
                cols[name] = self.ft_wrench[:, i]
        if self.tau_ext is not None:
            assert self.force is not None and self.contact_link is not None
            for i, name in enumerate(_names("tau_ext", n)):
                cols[name] = self.tau_ext[:, i]
            for i, name in enumerate(FORCE_COLUMNS):
                cols[name] = self.force[:, i]
            cols["contact_link"] = self.contact_link
            if self.contact_d is not None:
                cols["contact_d"] = self.contact_d
            if self.contact_point is not None:
                for i, name in enumerate(POINT_COLUMNS):
                    cols[name] = self.contact_point[:, i]
        return cols

    # -------------------------------------------------------------------- I/O
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the log to ``path`` (``.csv`` or ``.npz``) atomically: a temporary file, then rename."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".csv":
            data = self.to_csv_bytes()
        elif suffix == ".npz":
            data = self.to_npz_bytes()
        else:
            raise LogError(f"{path}: unknown log format {path.suffix!r} (use .csv or .npz)")
        atomic_write_bytes(path, data)

    def to_csv_bytes(self) -> bytes:
        """CSV text (metadata line, header, rows with the shortest exact repr) as bytes."""
        cols = self.columns()
        names = list(cols)
        buf = io.StringIO()
        meta = dict(self.meta)
        if self.ft_link is not None:
            meta["ft_link"] = self.ft_link  # the sensor's place travels in the metadata line
        if meta:
            buf.write(META_PREFIX + json.dumps(meta, sort_keys=True, allow_nan=False) + "\n")
        buf.write(",".join(names) + "\n")
        int_cols = {"contact_link"}
        rows = zip(*(cols[name].tolist() for name in names))
        for row in rows:
            buf.write(
                ",".join(str(int(v)) if name in int_cols else repr(float(v)) for name, v in zip(names, row)) + "\n"
            )
        return buf.getvalue().encode()

    def to_npz_bytes(self) -> bytes:
        """NPZ archive bytes, deterministic (fixed timestamps), loadable with ``numpy.load``."""
        arrays = {k: v for k, v in self._arrays().items() if v is not None}
        if self.ft_link is not None:
            arrays["ft_link"] = np.array([self.ft_link], dtype=np.int64)
        arrays["meta"] = np.frombuffer(json.dumps(self.meta, sort_keys=True).encode(), dtype=np.uint8)
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
            for name, arr in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                inner = io.BytesIO()
                np.lib.format.write_array(inner, np.ascontiguousarray(arr), allow_pickle=False)
                zf.writestr(info, inner.getvalue())
        return buf.getvalue()

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Log":
        """Load a ``.csv`` or ``.npz`` log, strictly (see the module docstring)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".csv", ".npz"):
            raise LogError(f"{path}: unknown log format {path.suffix!r} (use .csv or .npz)")
        try:
            check_regular_file(path)
            if suffix == ".csv":
                return cls._from_table(read_table(path), str(path))
            return cls._from_npz(path)
        except (LogError, TableError) as exc:
            msg = str(exc)
            raise LogError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None

    @classmethod
    def from_csv_text(cls, text: str, source: str = "<csv>") -> "Log":
        """Parse CSV text strictly (through a temporary file; for tests and small inputs)."""
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "log.csv"
            path.write_text(text)
            try:
                return cls._from_table(read_table(path, source=source), source)
            except TableError as exc:
                raise LogError(str(exc)) from None

    @classmethod
    def _from_table(cls, table: Any, source: str) -> "Log":
        header = table.names
        counts: dict[str, int] = {}
        for h in header:
            counts[h] = counts.get(h, 0) + 1
        dup = sorted(h for h, c in counts.items() if c > 1)
        if dup:
            raise LogError(f"{source}: duplicate column {dup[0]!r}")
        n = sum(1 for h in header if h.startswith("q") and h[1:].isdigit() and h[1:].isascii())
        if n == 0:
            raise LogError(f"{source}: missing column 'q1' (the header is: {','.join(header)[:80]})")
        expected = ["t", *_names("q", n), *_names("qd", n)]
        present = set(header)
        if "qdd1" in present:
            expected += _names("qdd", n)
        expected += _names("tau_m", n)
        if "tau_j1" in present:
            expected += _names("tau_j", n)
        if any(h in present for h in SPATIAL_WRENCH_COLUMNS):
            spatial = any(h in present for h in ("base_fy", "base_mx", "base_mz"))
            expected += list(SPATIAL_WRENCH_COLUMNS if spatial else PLANAR_WRENCH_COLUMNS)
        if any(h in present for h in FT_COLUMNS):
            expected += list(FT_COLUMNS)
        truth = [*_names("tau_ext", n), *FORCE_COLUMNS, "contact_link"]
        if any(h in present for h in truth + ["contact_d", *POINT_COLUMNS]):
            expected += truth
            expected += list(POINT_COLUMNS) if any(h in present for h in POINT_COLUMNS) else ["contact_d"]
        allowed = set(expected)
        for name in header:
            if name not in allowed:
                raise LogError(f"{source}: unknown column {name!r}")
        for name in expected:
            if name not in present:
                raise LogError(f"{source}: missing column {name!r}")
        if header != expected:
            raise LogError(f"{source}: columns out of order; expected {','.join(expected)}")
        values = table.values
        col = {name: values[:, j] for j, name in enumerate(header)}

        def block(names: list[str] | tuple[str, ...]) -> np.ndarray:
            # the layout keeps every group contiguous: a view of the table, not a copy
            first = header.index(names[0])
            return values[:, first:first + len(names)]

        wrench = None
        if "base_fx" in col:
            wrench = block(SPATIAL_WRENCH_COLUMNS if "base_fy" in col else PLANAR_WRENCH_COLUMNS)
        meta = dict(table.meta)
        meta.setdefault("source", source)
        ft_link = meta.pop("ft_link", None)
        if "ft_fx" in col and ft_link is None:
            raise LogError(f"{source}: ft_* columns need the sensor's link: a first line # impactid {{\"ft_link\": k}}")
        try:
            return cls(
                tau_j=block(_names("tau_j", n)) if "tau_j1" in col else None,
                ft_wrench=block(FT_COLUMNS) if "ft_fx" in col else None, ft_link=ft_link if "ft_fx" in col else None,
                t=col["t"], q=block(_names("q", n)), qd=block(_names("qd", n)), tau_m=block(_names("tau_m", n)),
                qdd=block(_names("qdd", n)) if "qdd1" in col else None, base_wrench=wrench,
                tau_ext=block(_names("tau_ext", n)) if "tau_ext1" in col else None,
                force=block(FORCE_COLUMNS) if "fx" in col else None,
                contact_link=col.get("contact_link"), contact_d=col.get("contact_d"),
                contact_point=block(POINT_COLUMNS) if "contact_px" in col else None, meta=meta,
            )
        except LogError as exc:
            raise LogError(f"{source}: {exc}") from None

    @classmethod
    def _from_npz(cls, path: Path) -> "Log":
        data = read_npz(path)
        for key in ("t", "q", "qd", "tau_m"):
            if key not in data:
                raise LogError(f"missing array {key!r}")
        meta: dict[str, Any] = {}
        if "meta" in data:
            raw = data.pop("meta")
            if raw.dtype != np.uint8 or raw.ndim != 1:
                raise LogError("array 'meta' must be JSON text as uint8 bytes")
            try:
                meta = json.loads(bytes(raw).decode())
            except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
                raise LogError("array 'meta' is not valid JSON") from None
            if not isinstance(meta, dict):
                raise LogError("array 'meta' must be a JSON object")
        ft_link = data.pop("ft_link", None)
        if ft_link is not None and (ft_link.size != 1 or ft_link.ndim > 1 or ft_link.dtype.kind not in "iu"):
            raise LogError("array 'ft_link' must be one integer")
        unknown = sorted(set(data) - set(ARRAYS))
        if unknown:
            raise LogError(f"unknown array {unknown[0]!r}")
        return cls(meta=meta, ft_link=None if ft_link is None else int(ft_link.ravel()[0]), **data)


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an NPZ archive, each checked before it is read: numeric dtype (no objects, no
    structured types), a header consistent with the member's size, and limits on the total size and
    on the compression ratio (so a small file cannot claim gigabytes)."""
    size = path.stat().st_size
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise LogError(f"not an NPZ archive ({exc})") from None
    out: dict[str, np.ndarray] = {}
    with zf:
        infos = zf.infolist()
        total = sum(info.file_size for info in infos)
        if total > MAX_NPZ_BYTES or total > max(64 * 1024**2, MAX_NPZ_RATIO * size):
            raise LogError(f"the archive claims {total} bytes uncompressed from {size} on disk; refused unread")
        for info in infos:
            name = info.filename
            if not name.endswith(".npy") or "/" in name:
                raise LogError(f"member {name!r} is not a .npy array")
            key = name[:-4]
            try:
                with zf.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = reader(member)
                    if dtype.hasobject or dtype.fields is not None or dtype.kind not in "fiub":
                        raise LogError(f"array {key!r} has dtype {dtype}; numbers only")
                    if len(shape) > 2 or int(np.prod(shape, dtype=np.int64)) * dtype.itemsize > info.file_size:
                        raise LogError(f"array {key!r} claims shape {shape}, more than its {info.file_size} bytes")
                with zf.open(info) as member:
                    arr = np.lib.format.read_array(member, allow_pickle=False)
            except LogError:
                raise
            except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
                raise LogError(f"array {key!r} is unreadable ({exc})") from None
            if key in out:
                raise LogError(f"array {key!r} appears twice")
            out[key] = arr
    return out


def _as2d(x: Any, name: str, n_samples: int, width: int | None) -> np.ndarray:
    arr = _numeric(x, name)
    if arr.ndim != 2 or arr.shape[0] != n_samples or (width is not None and arr.shape[1] != width):
        want = f"({n_samples}, {width if width is not None else 'n'})"
        raise LogError(f"{name} has shape {arr.shape}, expected {want}")
    _check_finite(arr, name)
    return arr


def _as1d(x: Any, name: str, n_samples: int | None) -> np.ndarray:
    arr = _numeric(x, name)
    if arr.ndim != 1 or (n_samples is not None and arr.shape != (n_samples,)):
        raise LogError(f"{name} has shape {arr.shape}, expected ({n_samples if n_samples is not None else 'N'},)")
    _check_finite(arr, name)
    return arr


def _numeric(x: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise LogError(f"{name} is not numeric") from None
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    finite = np.isfinite(arr)
    if not finite.all():
        idx = np.argwhere(~finite)[0]
        raise LogError(f"{name} has a non-finite value at sample {int(idx[0])}")


def _check_time(t: np.ndarray) -> tuple[float, float, int, float, tuple[int, ...]]:
    """Check the clock; return (period, jitter, drops, longest drop in s, gaps) (see :attr:`Log.dt`,
    :attr:`Log.jitter`, :attr:`Log.drops` and :attr:`Log.gaps`)."""
    if t.size < 2:
        return 1e-3, 0.0, 0, 0.0, ()
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise LogError(f"time does not increase at sample {k} (t={float(t[k])!r} after {float(t[k - 1])!r})")
    dt = float(np.median(steps))
    ratio = steps / dt
    short = np.flatnonzero(ratio < MIN_STEP_RATIO)
    if short.size:
        k = int(short[0]) + 1
        raise LogError(
            f"time has a step too short at sample {k} (step {float(steps[k - 1]):.6g} s, median {dt:.6g} s; steps "
            f"within {MIN_STEP_RATIO:g}-{MAX_STEP_RATIO:g} x the median are jitter, up to {MAX_DROP_RATIO:g} x a dropped "
            "stretch, longer ones split the log into segments)"
        )
    gap = ratio > MAX_DROP_RATIO
    dropped = (ratio > MAX_STEP_RATIO) & ~gap
    kept = ratio[~dropped & ~gap]
    jitter = float(np.max(np.abs(kept - 1.0))) if t.size >= 3 and kept.size else 0.0
    regular = steps[np.abs(ratio - 1.0) <= 0.05]
    longest = float(steps[dropped].max()) if dropped.any() else 0.0
    gaps = tuple(int(k) + 1 for k in np.flatnonzero(gap))
    return float(regular.mean()) if regular.size else dt, jitter, int(dropped.sum()), longest, gaps


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then rename.

    A reader never sees a half-written file, and a failure leaves nothing behind.  The file gets the
    permissions an ordinary new file would (0666 minus the umask), not mkstemp's private 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
