"""The shared stage: residual -> detected / which link / where / what force.

It serves every estimator and never asks which one produced the residual: it reads only the
residual's kind (joint torques; a scalar; or joint torques plus a measured force), the measured
joint positions, and the model's link lengths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from impactid.identification import solve
from impactid.identification.detect import DetectorConfig, Detection, detect

STATUSES = ("identified", "isolated", "unidentifiable", "detected", "none")
"""``identified``: force and point found; ``isolated``: link found, force underdetermined;
``unidentifiable``: singular or unobservable (a reason says which); ``detected``: a scalar residual
saw a collision but cannot isolate it; ``none``: no collision."""


@dataclass(frozen=True)
class Prior:
    """What the caller knows of the contact, to solve cases joint torques alone leave open.

    Parameters
    ----------
    d : float or None
        Known contact point, m from the link's upstream joint.
    angle_deg : float or None
        Known force direction in the world Oxz plane, atan2(Fz, Fx), degrees.
    normal : bool
        The force is normal to the contact link (its sign is found from the data).
    """

    d: float | None = None
    angle_deg: float | None = None
    normal: bool = False

    def __post_init__(self) -> None:
        if self.normal and self.angle_deg is not None:
            raise ValueError("give either a force angle or normal=True, not both")
        if self.d is not None and not (math.isfinite(self.d) and self.d >= 0):
            raise ValueError(f"prior contact point must be a finite distance >= 0 m, got {self.d!r}")

    @property
    def empty(self) -> bool:
        """Whether nothing is known."""
        return self.d is None and self.angle_deg is None and not self.normal

    def describe(self) -> str | None:
        """Text for reports, or None when empty."""
        parts = []
        if self.d is not None:
            parts.append(f"contact point d={self.d:g} m")
        if self.angle_deg is not None:
            parts.append(f"force angle {self.angle_deg:g} deg")
        if self.normal:
            parts.append("force normal to the link")
        return ", ".join(parts) or None


@dataclass(frozen=True)
class StageConfig:
    """Settings of the shared stage.

    Parameters
    ----------
    detector : DetectorConfig
        Threshold calibration and event confirmation.
    window_fraction : float
        Identification uses the event's samples whose residual (relative to its threshold) is at least
        this fraction of the event's peak: the settled part, not an observer's rise.
    min_sin_q2 : float
        Below this |sin q2| links 1 and 2 count as aligned (Eq. 9 is singular there).
    min_normal_share : float
        Below this share |F . n_j| / |F| of force normal to the link, the contact point is unobservable.
    min_conditioning : float
        Below this inverse condition number a prior-based system counts as rank-deficient.
    on_link_tolerance : float
        Numerical slack of the on-link test, m (a point past the tip by more than this is flagged).
    """

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    window_fraction: float = 0.9
    min_sin_q2: float = 0.1
    min_normal_share: float = 0.1
    min_conditioning: float = 1e-3
    on_link_tolerance: float = 1e-6


@dataclass(frozen=True)
class Event:
    """What the stage found in one log.

    Attributes
    ----------
    detected : bool
    t_detect : float or None
        Detection time in s (first sample of the confirmed event).
    link : int or None
        Contact link, 1-based.
    status : str
        One of :data:`STATUSES`.
    reason : str
        Why the status (empty when identified cleanly).
    force : numpy.ndarray of shape (3,) or None
        (Fx, Fy, Fz) in N, world frame.
    d_c : float or None
        Contact point in m from the link's upstream joint.
    d_c_on_link : bool or None
        Whether d_c lies on the link, within [0, l_j].
    thresholds : numpy.ndarray, shape (m,)
        Detection thresholds per residual channel.
    window : tuple of int or None
        Samples [start, stop) of the residual the identification used.
    lag : int
        Samples by which the residual lags the contact (from the estimator's declared delay): the
        estimate describes the contact over ``window`` shifted back by ``lag``.
    prior : str or None
        The prior used, if any.
    n_events : int
        Confirmed events in the log (the first is reported).
    """

    detected: bool
    t_detect: float | None
    link: int | None
    status: str
    reason: str
    force: np.ndarray | None
    d_c: float | None
    d_c_on_link: bool | None
    thresholds: np.ndarray
    window: tuple[int, int] | None = None
    lag: int = 0
    event: tuple[int, int] | None = None
    prior: str | None = None
    n_events: int = 0

    @property
    def magnitude(self) -> float | None:
        """|F| in N."""
        return None if self.force is None else float(np.linalg.norm(self.force))

    @property
    def angle_deg(self) -> float | None:
        """atan2(Fz, Fx) in degrees."""
        return None if self.force is None else float(np.degrees(np.arctan2(self.force[2], self.force[0])))

    def to_dict(self, dt: float | None = None) -> dict[str, Any]:
        """JSON-friendly form (the ``impactid identify --json`` object)."""
        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        out: dict[str, Any] = {
            "detected": self.detected,
            "t_detect": num(self.t_detect),
            "link": self.link,
            "status": self.status,
            "reason": self.reason,
            "force": None if self.force is None else [float(x) for x in self.force],
            "magnitude": num(self.magnitude),
            "angle_deg": num(self.angle_deg),
            "d_c": num(self.d_c),
            "d_c_on_link": self.d_c_on_link,
            "thresholds": [float(x) for x in self.thresholds],
            "prior": self.prior,
            "n_events": self.n_events,
        }
        if dt is not None and self.window is not None:
            out["window_s"] = [self.window[0] * dt, self.window[1] * dt]
            out["describes_s"] = [(self.window[0] - self.lag) * dt, (self.window[1] - self.lag) * dt]
        return out


def _none(thresholds: np.ndarray) -> Event:
    return Event(detected=False, t_detect=None, link=None, status="none", reason="no residual exceeded its threshold",
                 force=None, d_c=None, d_c_on_link=None, thresholds=thresholds)


def _split(residual: np.ndarray, kind: str, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    if kind == "joint_torque_and_force":
        return residual[:, :n], residual[:, n:n + 2]
    return residual, None


def analyze(
    residual: np.ndarray,
    q: np.ndarray,
    lengths: tuple[float, ...],
    dt: float,
    thresholds: np.ndarray,
    kind: str = "joint_torque",
    config: StageConfig | None = None,
    prior: Prior | None = None,
    delay_s: float = 0.0,
) -> Event:
    """Detect, isolate and identify a collision in one residual.

    Parameters
    ----------
    residual : numpy.ndarray, shape (N, m)
        The estimator's output (N m; a scalar residual's unit; or torques then Fx, Fz in N).
    q : numpy.ndarray, shape (N, n)
        Measured joint positions, rad.
    lengths : tuple of float
        Link lengths of the model, m.
    dt : float
        Sample period, s.
    thresholds : numpy.ndarray, shape (m,)
        Detection thresholds per channel.
    kind : str
        ``"joint_torque"``, ``"scalar"`` or ``"joint_torque_and_force"``.
    config : StageConfig or None
        Settings (defaults when None).
    prior : Prior or None
        Known contact point and/or force direction.
    delay_s : float
        How far the residual lags the external torque (an estimator's ``residual_delay()``), s: each
        residual sample is solved with the pose that long before it.

    Returns
    -------
    Event
    """
    config = config or StageConfig()
    prior = prior or Prior()
    residual = np.asarray(residual, dtype=float)
    q = np.asarray(q, dtype=float)
    thresholds = np.asarray(thresholds, dtype=float)
    n = q.shape[1]
    if residual.ndim != 2 or residual.shape[0] != q.shape[0]:
        raise ValueError(f"residual of shape {residual.shape} does not match {q.shape[0]} samples")
    if not np.all(np.isfinite(residual)):
        raise ValueError("residual has non-finite values")
    found: Detection | None = detect(residual, thresholds, dt, config.detector)
    if found is None:
        return _none(thresholds)
    t_detect = found.start * dt
    common = dict(detected=True, t_detect=t_detect, thresholds=thresholds, event=(found.start, found.stop),
                  n_events=found.n_events, prior=prior.describe())
    if kind == "scalar":
        return Event(link=None, status="detected", reason="a scalar residual detects but cannot isolate",
                     force=None, d_c=None, d_c_on_link=None, **common)  # type: ignore[arg-type]
    torques, force_channels = _split(residual, kind, n)
    seg = slice(found.start, found.stop)
    ratio = np.abs(residual[seg]) / thresholds
    score = ratio.max(axis=1)
    rows = found.start + np.flatnonzero(score >= config.window_fraction * score.max())
    window = (int(rows[0]), int(rows[-1]) + 1)
    common["window"] = window
    # The paper's rule, on the settled part of the event: the last joint whose median residual over the
    # window exceeds its threshold.  (The maximum over the whole event would let an estimator's transient
    # cross-coupling between joints, e.g. a Kalman filter's at the contact's onset, decide the link.)
    settled = np.median(np.abs(torques[rows]), axis=0) / thresholds[:n]
    exceeded = np.flatnonzero(settled > 1.0)
    if exceeded.size == 0:
        # only a force channel is settled above threshold: a contact near joint 1, or torques too small
        exceeded = np.flatnonzero(ratio[:, :n].max(axis=0) > 1.0)
    link = int(exceeded[-1]) + 1 if exceeded.size else 1
    lag = int(round(max(delay_s, 0.0) / dt))
    common["lag"] = lag
    qw, tw = q[np.maximum(rows - lag, 0)], torques[rows]
    lengths_arr = np.asarray(lengths, dtype=float)
    length = float(lengths_arr[link - 1])

    def direction_of(rows_q: np.ndarray) -> np.ndarray:
        if prior.normal:
            phi = np.cumsum(rows_q, axis=-1)[:, link - 1]
            return np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        a = math.radians(prior.angle_deg)  # type: ignore[arg-type]
        return np.tile([math.cos(a), math.sin(a)], (rows_q.shape[0], 1))

    has_direction = prior.normal or prior.angle_deg is not None
    reason = ""
    if force_channels is not None:
        sol = solve.point_from_force(qw, tw, lengths_arr, link, force_channels[rows])
        if prior.d is not None:
            sol = solve.Solution(force=sol.force, d=np.full(rows.size, prior.d), conditioning=sol.conditioning,
                                 observability=np.ones(rows.size))
        method = "base wrench"
    elif prior.d is not None and has_direction:
        sol = solve.known_point_and_direction(qw, tw, lengths_arr, link, prior.d, direction_of(qw))
        method = "prior"
    elif prior.d is not None:
        sol = solve.known_point(qw, tw, lengths_arr, link, prior.d)
        method = "prior"
    elif has_direction:
        sol = solve.known_direction(qw, tw, lengths_arr, link, direction_of(qw))
        method = "prior"
    elif link == 3:
        sol = solve.link3_closed_form(qw, tw, lengths_arr)
        method = "eq9"
    else:
        return Event(link=link, status="isolated", force=None, d_c=None, d_c_on_link=None,
                     reason=(f"a contact on link {link} is underdetermined from joint torques alone "
                             "(give a contact point or force direction, or use a base wrench sensor)"),
                     **common)  # type: ignore[arg-type]

    conditioning = float(np.median(sol.conditioning))
    if method == "eq9" and conditioning < config.min_sin_q2:
        return Event(link=link, status="unidentifiable", force=None, d_c=None, d_c_on_link=None,
                     reason=f"singular: links 1 and 2 nearly aligned (|sin q2| = {conditioning:.3f} < {config.min_sin_q2})",
                     **common)  # type: ignore[arg-type]
    if method == "prior" and conditioning < config.min_conditioning:
        need = "both the contact point and the force direction" if link == 1 else "a better-posed prior"
        return Event(link=link, status="unidentifiable", force=None, d_c=None, d_c_on_link=None,
                     reason=f"rank-deficient contact Jacobian on link {link} (1/cond = {conditioning:.2g}); it needs {need}",
                     **common)  # type: ignore[arg-type]
    fx, fz = float(np.median(sol.force[:, 0])), float(np.median(sol.force[:, 1]))
    force = np.array([fx, 0.0, fz])
    observability = float(np.median(sol.observability))
    if prior.d is None and observability < config.min_normal_share:
        return Event(link=link, status="unidentifiable", force=force, d_c=None, d_c_on_link=None,
                     reason=(f"contact point unobservable: the force runs along link {link} "
                             f"(normal share {observability:.3f} < {config.min_normal_share})"),
                     **common)  # type: ignore[arg-type]
    d_c = float(np.median(sol.d))
    on_link = bool(-config.on_link_tolerance <= d_c <= length + config.on_link_tolerance)
    if not on_link:
        reason = f"contact point {d_c:.3f} m lies outside link {link} [0, {length:g}] m"
    return Event(link=link, status="identified", reason=reason, force=force, d_c=d_c, d_c_on_link=on_link,
                 **common)  # type: ignore[arg-type]
