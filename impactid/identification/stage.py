"""The shared stage: residual -> detected / which link / where / what force, for every event.

It serves every estimator and never asks which one produced the residual: it reads only the
residual's kind (joint torques; a scalar; or joint torques plus a measured force), the measured
joint positions and the log's clock, and the robot model.  Per link it chooses the method: the
planar arm's closed forms (Eq. 9, Eq. 4 with priors, the base wrench), and on an n-DoF robot the
line of action where the link has six or more joints upstream, the contact particle filter otherwise
(:mod:`impactid.identification.spatial`); the event says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from impactid.identification import planar, spatial
from impactid.identification.planar import Prior
from impactid.identification.window import SpatialPrior
from impactid.identification.detect import DetectorConfig, Detection, detect
from impactid.model.base import RobotModel

STATUSES = ("identified", "isolated", "unidentifiable", "ambiguous", "detected", "glitch", "none")
"""``identified``: force and point found; ``isolated``: link found, force underdetermined;
``unidentifiable``: singular or unobservable (a reason says which); ``ambiguous``: the data fit more
than one contact (a second contact, or a spread above its bound); ``detected``: a scalar residual saw a
collision but cannot isolate it; ``glitch``: an isolated one-sample spike in a measured signal (a
sensor glitch, repaired before estimation), not a collision; ``none``: no collision."""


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
    spatial : spatial.SpatialConfig
        Line of action and contact particle filter (n-DoF robots).
    """

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    window_fraction: float = 0.9
    min_sin_q2: float = 0.1
    min_normal_share: float = 0.1
    min_conditioning: float = 1e-3
    on_link_tolerance: float = 1e-6
    spatial: spatial.SpatialConfig = field(default_factory=spatial.SpatialConfig)


@dataclass(frozen=True)
class Event:
    """What the stage found for one event of a log.

    Attributes
    ----------
    detected : bool
    t_detect : float or None
        Detection time in s on the log's clock (first sample of the confirmed event).
    link : int or None
        Contact link, 1-based.
    status : str
        One of :data:`STATUSES`.
    reason : str
        Why the status (empty when identified cleanly).
    force : numpy.ndarray of shape (3,) or None
        (Fx, Fy, Fz) in N, world frame.
    d_c : float or None
        Planar arm: contact point in m from the link's upstream joint.
    d_c_on_link : bool or None
        Planar arm: whether d_c lies on the link, within [0, l_j].
    point : numpy.ndarray of shape (3,) or None
        Contact point in the world frame, m (at the middle of the identification window).
    method : str or None
        How the contact was solved: ``eq9``, ``prior``, ``base wrench``, ``line of action`` or ``cpf``.
    spread_m : float or None
        Spread of the contact point estimate (rms over the window or the particles), m.
    thresholds : numpy.ndarray, shape (m,)
        Detection thresholds per residual channel.
    window : tuple of int or None
        Samples [start, stop) of the residual the identification used.
    lag : int
        Samples by which the residual lags the contact (from the estimator's declared delay): the
        estimate describes the contact over ``window`` shifted back by ``lag``.
    event : tuple of int or None
        Samples [start, stop) of the confirmed event.
    prior : str or None
        The prior used, if any.
    times : tuple of float or None
        The log's clock at ``window`` start/stop and at the described span (4 values), s.
    n_events : int
        Confirmed events in the log.
    peak : float or None
        Largest absolute residual of the event (joint torques), N m.
    point_sample : int or None
        The sample whose pose ``point`` (world frame) refers to.
    offline : bool
        Whether the force and point come from the estimator's offline (non-causal) identification residual
        over the event's window (detection is causal either way).
    force_std : numpy.ndarray of shape (3,) or None
        Planar arm: standard uncertainty of ``force`` (N), the free-motion residual level (``residual_std``
        of :func:`analyze`) propagated through the identification as a bias over the window; None when no
        level was given or nothing was identified.
    magnitude_std, angle_std_deg, d_c_std : float or None
        The same for |F| (N), the force angle (degrees) and d_c (m).
    determinability : Determinability or None
        n-DoF: whether the window determines the contact's point and force on its link, at the estimate (the
        stage's own view: the conditioning of the window's stacked constraints, the point's and the force's
        standard uncertainty); None when nothing was fitted.
    misfit : float or None
        n-DoF: rms misfit per joint equation of the best single contact, in units of the residual's error.
    surface_offset_m : float or None
        n-DoF: signed distance of the fitted point from the model's mesh (positive outside), m.
    surface_tolerance_m : float or None
        n-DoF: the surface tolerance used, m.
    links_explaining : tuple of int
        n-DoF: the links on which some point explains the window as well as the best one.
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
    point: np.ndarray | None = None
    method: str | None = None
    spread_m: float | None = None
    window: tuple[int, int] | None = None
    lag: int = 0
    event: tuple[int, int] | None = None
    prior: str | None = None
    times: tuple[float, float, float, float] | None = None
    n_events: int = 0
    peak: float | None = None
    point_sample: int | None = None
    offline: bool = False
    force_std: np.ndarray | None = None
    magnitude_std: float | None = None
    angle_std_deg: float | None = None
    d_c_std: float | None = None
    determinability: Any = None
    misfit: float | None = None
    surface_offset_m: float | None = None
    surface_tolerance_m: float | None = None
    links_explaining: tuple[int, ...] = ()

    @property
    def determinable(self) -> bool | None:
        """n-DoF: whether the window determines the contact (the stage's own view), or None."""
        return None if self.determinability is None else bool(self.determinability.determined)

    @property
    def magnitude(self) -> float | None:
        """|F| in N."""
        return None if self.force is None else float(np.linalg.norm(self.force))

    @property
    def angle_deg(self) -> float | None:
        """atan2(Fz, Fx) in degrees (the planar arm's force angle)."""
        return None if self.force is None else float(np.degrees(np.arctan2(self.force[2], self.force[0])))

    def to_dict(self, planar: bool = True) -> dict[str, Any]:
        """JSON-friendly form (one event of ``impactid identify --json``)."""
        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        def vec(x: np.ndarray | None) -> list[float] | None:
            return None if x is None else [float(v) for v in x]

        out: dict[str, Any] = {
            "detected": self.detected,
            "t_detect": num(self.t_detect),
            "link": self.link,
            "status": self.status,
            "reason": self.reason,
            "method": self.method,
            "force": vec(self.force),
            "magnitude": num(self.magnitude),
            "point": vec(self.point),
            "spread_m": num(self.spread_m),
            "peak_residual": num(self.peak),
            "thresholds": [float(x) for x in self.thresholds],
            "prior": self.prior,
            "identified_offline": self.offline,
        }
        if planar:
            out["angle_deg"] = num(self.angle_deg)
            out["d_c"] = num(self.d_c)
            out["d_c_on_link"] = self.d_c_on_link
            out["force_std"] = vec(self.force_std)
            out["magnitude_std"] = num(self.magnitude_std)
            out["angle_std_deg"] = num(self.angle_std_deg)
            out["d_c_std"] = num(self.d_c_std)
        else:
            det = self.determinability
            out.update(det.to_dict() if det is not None else {
                "determinable": None, "point_std_m": None, "force_std_rel": None, "conditioning": None,
                "determinability_reason": None})
            out["misfit"] = num(self.misfit)
            out["surface_offset_m"] = num(self.surface_offset_m)
            out["surface_tolerance_m"] = num(self.surface_tolerance_m)
            out["links_explaining"] = list(self.links_explaining)
        if self.times is not None:
            out["window_s"] = [self.times[0], self.times[1]]
            out["describes_s"] = [self.times[2], self.times[3]]
        if self.point_sample is not None and self.times is not None:
            out["point_sample"] = self.point_sample
        return out


def no_event(thresholds: np.ndarray) -> Event:
    """The event of a log in which nothing was detected."""
    return Event(detected=False, t_detect=None, link=None, status="none", reason="no residual exceeded its threshold",
                 force=None, d_c=None, d_c_on_link=None, thresholds=thresholds)


def glitch_event(t: float, channel: str, thresholds: np.ndarray) -> Event:
    """The event of a one-sample spike in a measured signal (repaired before estimation)."""
    return Event(detected=True, t_detect=t, link=None, status="glitch",
                 reason=f"isolated one-sample spike in {channel} at t = {t:.6g} s: a sensor glitch, not a collision "
                        "(repaired by its neighbours' mean before estimation)",
                 force=None, d_c=None, d_c_on_link=None, thresholds=thresholds)


def _split(residual: np.ndarray, kind: str, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    if kind == "joint_torque_and_force":
        return residual[:, :n], residual[:, n:n + 3]
    return residual, None


def _clock(t: np.ndarray, k: int) -> float:
    """The log's clock at sample k (extrapolated one period past the end, or before the start)."""
    last = t.size - 1
    if 0 <= k <= last:
        return float(t[k])
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    return float(t[last] + (k - last) * dt) if k > last else float(t[0] + k * dt)


def analyze(
    residual: np.ndarray,
    q: np.ndarray,
    model: RobotModel,
    t: np.ndarray,
    thresholds: np.ndarray,
    kind: str = "joint_torque",
    config: StageConfig | None = None,
    prior: Prior | None = None,
    delay_s: float = 0.0,
    identify_with: np.ndarray | None = None,
    residual_std: np.ndarray | None = None,
    spatial_prior: SpatialPrior | None = None,
) -> list[Event]:
    """Detect, isolate and identify every collision in one residual.

    Parameters
    ----------
    residual : numpy.ndarray, shape (N, m)
        The estimator's output (N m; a scalar residual's unit; or torques then Fx, Fy, Fz in N).
    q : numpy.ndarray, shape (N, n)
        Measured joint positions, rad.
    model : RobotModel
        The robot model the stage solves with.
    t : numpy.ndarray, shape (N,)
        The log's clock, s (uniformly sampled).
    thresholds : numpy.ndarray, shape (m,) or (N, m)
        Detection thresholds per channel (per sample for a state-dependent band).
    kind : str
        ``"joint_torque"``, ``"scalar"`` or ``"joint_torque_and_force"``.
    config : StageConfig or None
        Settings (defaults when None).
    prior : Prior or None
        Known contact point and/or force direction (planar arm).
    delay_s : float
        How far the residual lags the external torque (an estimator's ``residual_delay()``), s: each
        residual sample is solved with the pose that long before it.
    identify_with : numpy.ndarray of shape (N, m) or None
        An offline (non-causal, lag-free) estimate to identify from instead of ``residual``.
    residual_std : numpy.ndarray of shape (m,) or (N, m), or None
        The residual's error level per channel in free motion (rms, the residual's units; per sample for
        one that depends on the motion, e.g. a threshold band's): model error and noise.  The planar arm's identified events carry it propagated into the force, angle and
        d_c (``force_std`` ...); None gives no uncertainty.  On an n-DoF robot it is the error the 3-D
        localization judges misfits and determinability by (None: ``config.spatial.sigma`` times the thresholds).
    spatial_prior : SpatialPrior or None
        n-DoF: what is known of the contact (a force direction or cone, a link or a region of it).

    Returns
    -------
    list of Event
        One per confirmed event, in time order (empty when nothing was detected).
    """
    config = config or StageConfig()
    prior = prior or Prior()
    residual = np.asarray(residual, dtype=float)
    q = np.asarray(q, dtype=float)
    t = np.asarray(t, dtype=float)
    thresholds = np.asarray(thresholds, dtype=float)
    n = q.shape[1]
    if residual.ndim != 2 or residual.shape[0] != q.shape[0] or t.shape != (q.shape[0],):
        raise ValueError(f"residual of shape {residual.shape} does not match {q.shape[0]} samples")
    if not np.all(np.isfinite(residual)):
        raise ValueError("residual has non-finite values")
    dt = float(t[1] - t[0]) if t.size > 1 else 1e-3
    found = detect(residual, thresholds, dt, config.detector)
    lag = int(round(max(delay_s, 0.0) / dt))
    if identify_with is not None:
        identify_with = np.asarray(identify_with, dtype=float)
        if identify_with.shape != residual.shape or not np.all(np.isfinite(identify_with)):
            raise ValueError(f"the identification residual of shape {identify_with.shape} does not match the residual "
                             f"{residual.shape} (or is not finite)")
    if residual_std is not None:
        residual_std = np.asarray(residual_std, dtype=float)
        if residual_std.shape not in ((residual.shape[1],), residual.shape) or not np.all(np.isfinite(residual_std)) \
                or np.any(residual_std < 0):
            raise ValueError(f"residual_std must be {residual.shape[1]} non-negative numbers (or one row per sample), "
                             f"got shape {residual_std.shape}")
    if spatial_prior is not None and not spatial_prior.empty and model.planar:
        raise ValueError("a 3-D prior (force direction, cone, region) applies to n-DoF robots; the planar arm "
                         "takes --prior-d, --prior-angle, --prior-normal")
    if spatial_prior is not None and spatial_prior.link is not None and spatial_prior.link > n:
        raise ValueError(f"prior link {spatial_prior.link} does not exist ({model.robot} has links 1-{n})")
    events = [_one(found_k, residual, q, model, t, thresholds, kind, config, prior, lag, identify_with, residual_std,
                   spatial_prior) for found_k in found]
    return [e if len(events) == 1 else _with_count(e, len(events)) for e in events]


def _planar_uncertainty(solve: Any, result: Any, tau_rows: np.ndarray, f_rows: np.ndarray | None,
                        residual_std: np.ndarray) -> dict[str, Any]:
    """Standard uncertainty of a planar identification from the residual's free-motion level.

    Model error drifts slowly against a contact's length, so each channel's error is taken as a bias over
    the window of one standard deviation (``residual_std``: the free-motion level, plus a causal residual's
    lag times its slope over the window): the identification is solved again with each channel shifted by
    its ``residual_std`` and the changes are added in quadrature (first-order propagation, channels
    independent).  Returns the :class:`Event` fields ``force_std``, ``magnitude_std``, ``angle_std_deg``
    and ``d_c_std``.
    """
    n = tau_rows.shape[1]
    base = np.array([result.force[0], result.force[2], np.linalg.norm(result.force),
                     np.degrees(np.arctan2(result.force[2], result.force[0])), result.d_c])
    var = np.zeros(5)
    for c, sigma in enumerate(residual_std):
        if sigma == 0 or (c >= n and f_rows is None):
            continue
        tau, forces = tau_rows.copy(), None if f_rows is None else f_rows.copy()
        if c < n:
            tau[:, c] += sigma
        else:
            forces[:, c - n] += sigma  # type: ignore[index]
        moved = solve(tau, forces)
        if moved.force is None or moved.d_c is None:
            return {}  # the shifted problem is no longer solvable: no honest first-order figure
        shifted = np.array([moved.force[0], moved.force[2], np.linalg.norm(moved.force),
                            np.degrees(np.arctan2(moved.force[2], moved.force[0])), moved.d_c])
        delta = shifted - base
        delta[3] = (delta[3] + 180.0) % 360.0 - 180.0
        var += delta**2
    std = np.sqrt(var)
    return {"force_std": np.array([std[0], 0.0, std[1]]), "magnitude_std": float(std[2]),
            "angle_std_deg": float(std[3]), "d_c_std": float(std[4])}


def _with_count(event: Event, count: int) -> Event:
    from dataclasses import replace

    return replace(event, n_events=count)


def _one(
    found: Detection, residual: np.ndarray, q: np.ndarray, model: RobotModel, t: np.ndarray, thresholds: np.ndarray,
    kind: str, config: StageConfig, prior: Prior, lag: int, identify_with: np.ndarray | None = None,
    residual_std: np.ndarray | None = None, spatial_prior: SpatialPrior | None = None,
) -> Event:
    n = q.shape[1]
    seg = slice(found.start, found.stop)
    band = thresholds.ndim == 2
    ratio = np.abs(residual[seg]) / (thresholds[seg] if band else thresholds)
    score = ratio.max(axis=1)
    here = thresholds[found.start] if band else thresholds  # the thresholds at the detection, (m,)
    common: dict[str, Any] = dict(detected=True, t_detect=float(t[found.start]), thresholds=here,
                                  event=(found.start, found.stop), prior=prior.describe(), n_events=1,
                                  peak=float(np.abs(residual[seg]).max()))
    if kind == "scalar":
        return Event(link=None, status="detected", reason="a scalar residual detects but cannot isolate",
                     force=None, d_c=None, d_c_on_link=None, **common)
    torques, force_channels = _split(residual, kind, n)
    rows = found.start + np.flatnonzero(score >= config.window_fraction * score.max())
    window = (int(rows[0]), int(rows[-1]) + 1)
    common["window"] = window
    common["lag"] = lag
    common["times"] = (_clock(t, window[0]), _clock(t, window[1]), _clock(t, window[0] - lag), _clock(t, window[1] - lag))
    common["peak"] = float(np.abs(torques[seg]).max())
    # The paper's rule, on the settled part of the event: the last joint whose median residual over the
    # window exceeds its threshold.  (The maximum over the whole event would let an estimator's transient
    # cross-coupling between joints, e.g. a Kalman filter's at the contact's onset, decide the link.)
    settled = np.median(np.abs(torques[rows]) / (thresholds[rows, :n] if band else thresholds[:n]), axis=0)
    exceeded = np.flatnonzero(settled > 1.0)
    if exceeded.size == 0:
        # only a force channel is settled above threshold: a contact near joint 1, or torques too small
        exceeded = np.flatnonzero(ratio[:, :n].max(axis=0) > 1.0)
    link = int(exceeded[-1]) + 1 if exceeded.size else 1
    q_rows = q[np.maximum(rows - lag, 0)]
    common["point_sample"] = int(max(rows[len(rows) // 2] - lag, 0))
    tau_rows = torques[rows]
    f_rows = None if force_channels is None else force_channels[rows]
    if identify_with is not None:
        # an offline estimate has no lag: the instants the causal rows describe are rows - lag
        smooth_torques, smooth_forces = _split(identify_with, kind, n)
        described = np.maximum(rows - lag, 0)
        tau_rows = smooth_torques[described]
        f_rows = None if smooth_forces is None else smooth_forces[described]
        common["offline"] = True
    if model.planar:
        def solve(tau: np.ndarray, forces: np.ndarray | None) -> planar.PlanarResult:
            return planar.identify(model, link, q_rows, tau, forces, prior, config.min_sin_q2,  # type: ignore[arg-type]
                                   config.min_conditioning, config.min_normal_share, config.on_link_tolerance)

        result = solve(tau_rows, f_rows)
        spread: dict[str, Any] = {}
        if result.status == "identified" and residual_std is not None:
            # a state-dependent level: its median over the samples the window describes
            level = np.median(residual_std[np.maximum(rows - lag, 0)], axis=0) if residual_std.ndim == 2 else residual_std
            if identify_with is None and 0 < lag < len(rows):
                # a causal residual trails a changing force by its delay: over the window that is a bias of
                # about how much the residual moves in one delay (zero for an offline estimate: no lag)
                used = tau_rows if f_rows is None else np.column_stack([tau_rows, f_rows])
                moved = np.median(np.abs(used[lag:] - used[:-lag]), axis=0)
                level = np.sqrt(level**2 + moved[:level.size] ** 2)
            spread = _planar_uncertainty(solve, result, tau_rows, f_rows, level)
        return Event(link=link, status=result.status, reason=result.reason, force=result.force, d_c=result.d_c,
                     d_c_on_link=result.d_c_on_link, point=result.point, method=result.method, **common, **spread)
    if not prior.empty:
        raise ValueError("priors (--prior-d, --prior-angle, --prior-normal) apply to the planar arm only")
    level = force_level = None
    if residual_std is not None:
        # a state-dependent level: its median over the samples the window describes
        lv = np.median(residual_std[np.maximum(rows - lag, 0)], axis=0) if residual_std.ndim == 2 else residual_std
        level = lv[:n]
        force_level = lv[n:n + 3] if f_rows is not None and lv.size >= n + 3 else None
    if spatial_prior is not None and not spatial_prior.empty:
        common["prior"] = spatial_prior.describe()
    found3 = spatial.identify(model, link, q_rows, tau_rows, f_rows, here[:n], config.spatial, level=level,
                              lag=lag if identify_with is None else 0, prior=spatial_prior, force_level=force_level)
    return Event(link=found3.link, status=found3.status, reason=found3.reason, force=found3.force, d_c=None,
                 d_c_on_link=None, point=found3.point, method=found3.method, spread_m=found3.spread_m,
                 determinability=found3.determinability, misfit=found3.misfit, surface_offset_m=found3.offset_m,
                 surface_tolerance_m=found3.tolerance_m, links_explaining=found3.links_explaining, **common)
