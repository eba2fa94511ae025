"""Logs: measurements, optional ground truth and metadata; strict CSV and NPZ input/output.

CSV layout (header row, SI units, full double precision)::

    t, q1..qn, qd1..qdn, [qdd1..qddn], tau_m1..tau_mn, [base_fx, base_fz, base_my],
    [tau_ext1..tau_extn, fx, fy, fz, contact_link, contact_d]

Real robot logs come in this layout, so loading is strict: a missing or unknown column, a NaN or inf,
a ragged row, time that does not increase uniformly, or an empty file is refused with a
:class:`LogError` whose one-line message names the problem.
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

TIME_STEP_TOLERANCE = 1e-6
"""Relative tolerance on the spacing of the time column (uniform sampling is required)."""

BASE_WRENCH_COLUMNS = ("base_fx", "base_fz", "base_my")
FORCE_COLUMNS = ("fx", "fy", "fz")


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
        Time in s.
    q, qd : numpy.ndarray, shape (n,)
        Joint positions (rad) and velocities (rad/s).
    qdd : numpy.ndarray, shape (n,) or None
        Joint accelerations (rad/s^2), when measured.
    tau_m : numpy.ndarray, shape (n,)
        Motor torques in N m.
    base_wrench : numpy.ndarray, shape (3,) or None
        Planar base wrench (Fx, Fz in N, My in N m), when a base sensor exists.
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray | None
    tau_m: np.ndarray
    base_wrench: np.ndarray | None = None


@dataclass
class Log:
    """A run of the arm: uniformly sampled measurements plus optional truth.

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Sample times in s, uniformly spaced and increasing.
    q, qd : numpy.ndarray, shape (N, n)
        Measured joint positions (rad) and velocities (rad/s).
    tau_m : numpy.ndarray, shape (N, n)
        Measured motor torques in N m.
    qdd : numpy.ndarray, shape (N, n) or None
        Measured joint accelerations (rad/s^2), if the robot measures them.
    base_wrench : numpy.ndarray, shape (N, 3) or None
        Planar wrench measured by a base force/torque sensor: the force (Fx, Fz) in N and the moment
        My in N m that the arm exerts on its base, about the base origin, in the world frame.
    tau_ext : numpy.ndarray, shape (N, n) or None
        Truth: external joint torque J_c^T F in N m.
    force : numpy.ndarray, shape (N, 3) or None
        Truth: external force (Fx, Fy, Fz) in N, world frame.
    contact_link : numpy.ndarray of int, shape (N,) or None
        Truth: link in contact (1-based), 0 when there is none.
    contact_d : numpy.ndarray, shape (N,) or None
        Truth: distance of the contact point from the link's upstream joint in m (0 when none).
    meta : dict
        JSON-serializable metadata (scenario, sensors, seed, ...).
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
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        if self.t.ndim != 1 or self.t.size == 0:
            raise LogError("log is empty (no samples)")
        n_samples = self.t.size
        self.q = _as2d(self.q, "q", n_samples, None)
        n = self.q.shape[1]
        self.qd = _as2d(self.qd, "qd", n_samples, n)
        self.tau_m = _as2d(self.tau_m, "tau_m", n_samples, n)
        if self.qdd is not None:
            self.qdd = _as2d(self.qdd, "qdd", n_samples, n)
        if self.base_wrench is not None:
            self.base_wrench = _as2d(self.base_wrench, "base_wrench", n_samples, 3)
        truth = [self.tau_ext, self.force, self.contact_link, self.contact_d]
        if any(x is not None for x in truth) and not all(x is not None for x in truth):
            raise LogError("truth is partial: tau_ext, force, contact_link and contact_d go together")
        if self.tau_ext is not None:
            self.tau_ext = _as2d(self.tau_ext, "tau_ext", n_samples, n)
            self.force = _as2d(self.force, "force", n_samples, 3)
            self.contact_d = _as1d(self.contact_d, "contact_d", n_samples)
            link = _as1d(self.contact_link, "contact_link", n_samples)
            if np.any(link != np.round(link)) or np.any((link < 0) | (link > n)):
                raise LogError(f"contact_link must be integers in 0..{n}")
            self.contact_link = link.astype(np.int64)
        _check_time(self.t)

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
        """Sample period in s (the median spacing; a single-sample log reports meta['dt'] or 1 ms)."""
        if self.t.size < 2:
            return float(self.meta.get("dt", 1e-3))
        return float(np.median(np.diff(self.t)))

    @property
    def has_truth(self) -> bool:
        """Whether the log carries ground truth."""
        return self.tau_ext is not None

    @property
    def measured(self) -> frozenset[str]:
        """Names of the measured signals (a subset of q, qd, qdd, tau_m, base_wrench)."""
        names = {"q", "qd", "tau_m"}
        if self.qdd is not None:
            names.add("qdd")
        if self.base_wrench is not None:
            names.add("base_wrench")
        return frozenset(names)

    def samples(self) -> Iterator[Sample]:
        """Iterate over the samples, as a streaming estimator sees them."""
        for k in range(self.n_samples):
            yield self.sample(k)

    def sample(self, k: int) -> Sample:
        """Sample ``k`` (views into the log's arrays)."""
        return Sample(
            t=float(self.t[k]),
            q=self.q[k],
            qd=self.qd[k],
            qdd=None if self.qdd is None else self.qdd[k],
            tau_m=self.tau_m[k],
            base_wrench=None if self.base_wrench is None else self.base_wrench[k],
        )

    def slice(self, start: int, stop: int) -> "Log":
        """Samples ``start:stop`` as a new log (copies)."""
        def cut(x: np.ndarray | None) -> np.ndarray | None:
            return None if x is None else np.array(x[start:stop])

        return Log(
            t=cut(self.t), q=cut(self.q), qd=cut(self.qd), tau_m=cut(self.tau_m), qdd=cut(self.qdd),
            base_wrench=cut(self.base_wrench), tau_ext=cut(self.tau_ext), force=cut(self.force),
            contact_link=cut(self.contact_link), contact_d=cut(self.contact_d), meta=dict(self.meta),
        )

    def without_truth(self) -> "Log":
        """The same measurements with the truth removed (what an estimator may see)."""
        return Log(
            t=self.t, q=self.q, qd=self.qd, tau_m=self.tau_m, qdd=self.qdd,
            base_wrench=self.base_wrench, meta=dict(self.meta),
        )

    # --------------------------------------------------------------- columns
    def columns(self) -> dict[str, np.ndarray]:
        """The log as named 1-D columns in CSV order."""
        n = self.n_joints
        cols: dict[str, np.ndarray] = {"t": self.t}
        for prefix, arr in (("q", self.q), ("qd", self.qd), ("qdd", self.qdd), ("tau_m", self.tau_m)):
            if arr is not None:
                for i, name in enumerate(_names(prefix, n)):
                    cols[name] = arr[:, i]
        if self.base_wrench is not None:
            for i, name in enumerate(BASE_WRENCH_COLUMNS):
                cols[name] = self.base_wrench[:, i]
        if self.tau_ext is not None:
            assert self.force is not None and self.contact_link is not None and self.contact_d is not None
            for i, name in enumerate(_names("tau_ext", n)):
                cols[name] = self.tau_ext[:, i]
            for i, name in enumerate(FORCE_COLUMNS):
                cols[name] = self.force[:, i]
            cols["contact_link"] = self.contact_link
            cols["contact_d"] = self.contact_d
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
        """CSV text (header + rows, 17 significant digits) as bytes."""
        cols = self.columns()
        names = list(cols)
        buf = io.StringIO()
        buf.write(",".join(names) + "\n")
        int_cols = {"contact_link"}
        rows = zip(*(cols[name].tolist() for name in names))
        for row in rows:
            buf.write(
                ",".join(str(int(v)) if name in int_cols else repr(float(v)) for name, v in zip(names, row))
                + "\n"
            )
        return buf.getvalue().encode()

    def to_npz_bytes(self) -> bytes:
        """NPZ archive bytes, deterministic (fixed timestamps), loadable with ``numpy.load``."""
        arrays: dict[str, np.ndarray] = {"t": self.t, "q": self.q, "qd": self.qd, "tau_m": self.tau_m}
        for name in ("qdd", "base_wrench", "tau_ext", "force", "contact_link", "contact_d"):
            value = getattr(self, name)
            if value is not None:
                arrays[name] = value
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
        if not path.is_file():
            raise LogError(f"{path}: no such file")
        suffix = path.suffix.lower()
        try:
            if suffix == ".csv":
                return cls.from_csv_text(path.read_text(), source=str(path))
            if suffix == ".npz":
                return cls._from_npz(path)
        except LogError as exc:
            msg = str(exc)
            raise LogError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
        raise LogError(f"{path}: unknown log format {path.suffix!r} (use .csv or .npz)")

    @classmethod
    def _from_npz(cls, path: Path) -> "Log":
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise LogError(f"not a readable NPZ archive ({exc})") from None
        for key in ("t", "q", "qd", "tau_m"):
            if key not in data:
                raise LogError(f"missing array {key!r}")
        meta = json.loads(bytes(data.pop("meta")).decode()) if "meta" in data else {}
        known = {"t", "q", "qd", "tau_m", "qdd", "base_wrench", "tau_ext", "force", "contact_link", "contact_d"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise LogError(f"unknown array {unknown[0]!r}")
        return cls(meta=meta, **data)

    @classmethod
    def from_csv_text(cls, text: str, source: str = "<csv>") -> "Log":
        """Parse CSV text strictly; see the module docstring for the layout."""
        lines = text.splitlines()
        while lines and not lines[-1].strip():
            lines.pop()
        if not lines:
            raise LogError(f"{source}: empty file")
        header = [h.strip() for h in lines[0].split(",")]
        if len(lines) < 2:
            raise LogError(f"{source}: log is empty (a header and no samples)")
        dup = sorted({h for h in header if header.count(h) > 1})
        if dup:
            raise LogError(f"{source}: duplicate column {dup[0]!r}")
        n = sum(1 for h in header if h.startswith("q") and h[1:].isdigit())
        if n == 0:
            raise LogError(f"{source}: missing column 'q1'")
        expected = ["t", *_names("q", n), *_names("qd", n)]
        if "qdd1" in header:
            expected += _names("qdd", n)
        expected += _names("tau_m", n)
        if any(h in header for h in BASE_WRENCH_COLUMNS):
            expected += list(BASE_WRENCH_COLUMNS)
        truth_names = [*_names("tau_ext", n), *FORCE_COLUMNS, "contact_link", "contact_d"]
        if any(h in header for h in truth_names):
            expected += truth_names
        for name in header:
            if name not in expected:
                raise LogError(f"{source}: unknown column {name!r}")
        for name in expected:
            if name not in header:
                raise LogError(f"{source}: missing column {name!r}")
        if header != expected:
            raise LogError(f"{source}: columns out of order; expected {','.join(expected)}")
        width = len(header)
        values = np.empty((len(lines) - 1, width))
        for i, line in enumerate(lines[1:]):
            parts = line.split(",")
            if len(parts) != width:
                raise LogError(
                    f"{source}: line {i + 2} has {len(parts)} values, the header has {width} (ragged row)"
                )
            try:
                values[i] = [float(p) for p in parts]
            except ValueError:
                bad = next(j for j, p in enumerate(parts) if not _is_float(p))
                raise LogError(
                    f"{source}: line {i + 2}, column {header[bad]!r}: {parts[bad].strip()!r} is not a number"
                ) from None
        finite = np.isfinite(values)
        if not finite.all():
            row, col = np.argwhere(~finite)[0]
            raise LogError(
                f"{source}: line {row + 2}, column {header[col]!r}: non-finite value {values[row, col]!r}"
            )
        col = {name: values[:, j] for j, name in enumerate(header)}

        def block(prefix: str) -> np.ndarray:
            return np.column_stack([col[name] for name in _names(prefix, n)])

        try:
            return cls(
                t=col["t"], q=block("q"), qd=block("qd"), tau_m=block("tau_m"),
                qdd=block("qdd") if "qdd1" in col else None,
                base_wrench=np.column_stack([col[c] for c in BASE_WRENCH_COLUMNS]) if "base_fx" in col else None,
                tau_ext=block("tau_ext") if "tau_ext1" in col else None,
                force=np.column_stack([col[c] for c in FORCE_COLUMNS]) if "fx" in col else None,
                contact_link=col.get("contact_link"), contact_d=col.get("contact_d"),
                meta={"source": source},
            )
        except LogError as exc:
            raise LogError(f"{source}: {exc}") from None


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _as2d(x: Any, name: str, n_samples: int, width: int | None) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 2 or arr.shape[0] != n_samples or (width is not None and arr.shape[1] != width):
        want = f"({n_samples}, {width if width is not None else 'n'})"
        raise LogError(f"{name} has shape {arr.shape}, expected {want}")
    _check_finite(arr, name)
    return arr


def _as1d(x: Any, name: str, n_samples: int) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n_samples,):
        raise LogError(f"{name} has shape {arr.shape}, expected ({n_samples},)")
    _check_finite(arr, name)
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        idx = np.argwhere(~np.isfinite(arr))[0]
        raise LogError(f"{name} has a non-finite value at sample {int(idx[0])}")


def _check_time(t: np.ndarray) -> None:
    if t.size < 2:
        return
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise LogError(f"time does not increase at sample {k} (t={t[k]!r} after {t[k - 1]!r})")
    dt = float(np.median(steps))
    off = np.flatnonzero(np.abs(steps - dt) > TIME_STEP_TOLERANCE * dt + 1e-12)
    if off.size:
        k = int(off[0]) + 1
        raise LogError(
            f"time is not uniformly sampled at sample {k} (step {steps[k - 1]!r} s, expected {dt!r} s)"
        )


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then rename.

    A reader never sees a half-written file, and a failure leaves nothing behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
