"""The shared stage: residual -> detected / which link / where / what force, for every event.

It serves every estimator and never asks which one produced the residual: it reads only the
residual's kind (joint torques; a scalar; joint torques plus a measured force; joint torques plus a
power residual that must fire with them; or the multi-contact residual of an in-chain force/torque
sensor), the measured joint positions and the log's clock, and the robot model.  Per link it chooses
the method: the planar arm's closed forms (Eq. 9, Eq. 4 with priors, the base wrench), and on an n-DoF
robot the line of action where the link has six or more joints upstream, the contact particle filter
otherwise (:mod:`impactid.identification.spatial`); an estimator that declares ``localization = "cpf"``
gets the particle filter on every link (:mod:`impactid.identification.planar_cpf` on the planar arm).
The event says which.

Every event counts its contacts (:attr:`Event.count`): ``"1"``; ``"2"`` when a multi-contact residual
shows one contact beyond its force/torque sensor and one before it (each a :class:`Contact` with its own
status); ``"more than one, unresolved"`` when no single contact explains the residual; ``"unknown"`` for
a scalar residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from impactid.identification import planar, planar_cpf, spatial
from impactid.identification.planar import Prior
from impactid.identification.window import SpatialPrior
from impactid.identification.detect import DetectorConfig, Detection, detect
from impactid.model.base import RobotModel

STATUSES = ("identified", "isolated", "unidentifiable", "ambiguous", "detected", "glitch", "none")
COUNTS = ("1", "2", "more than one, unresolved", "unknown")
"""How many contacts an event holds (see the module docstring)."""
MORE_THAN_ONE = "more than one, unresolved"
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
        Line of action and contact particle filter (n-DoF robots; the planar particle filter's settings too).
    localization : str
        ``"auto"`` (the method per link, see the module docstring) or ``"cpf"`` (the contact particle filter
        on every link, planar arm included).
    """

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    window_fraction: float = 0.9
    min_sin_q2: float = 0.1
    min_normal_share: float = 0.1
    min_conditioning: float = 1e-3
    on_link_tolerance: float = 1e-6
    spatial: spatial.SpatialConfig = field(default_factory=spatial.SpatialConfig)
    localization: str = "auto"

    def __post_init__(self) -> None:
        if self.localization not in ("auto", "cpf"):
            raise ValueError(f"localization must be 'auto' or 'cpf', got {self.localization!r}")


@dataclass(frozen=True)
class Contact:
    """One contact of an event (an event of a multi-contact residual may hold two).

    Attributes
    ----------
    link : int or None
        Contact link, 1-based.
    status, reason : str
        As :class:`Event`'s.
    force : numpy.ndarray of shape (3,) or None
        (Fx, Fy, Fz) in N, world frame.
    point : numpy.ndarray of shape (3,) or None
        World point, m (at the pose of the event's ``point_sample``).
    method : str or None
        How it was solved.
    spread_m : float or None
        Spread of the point estimate, m.
    d_c : float or None
        Planar arm: distance from the link's joint, m.
    where : str or None
        ``"beyond the sensor"`` or ``"before the sensor"`` (a multi-contact residual), else None.
    force_determined : bool
        Whether the force is determined: the contact is identified, or lies beyond a force/torque sensor that
        measures it (its point may still be undetermined).
    event_misfit : float or None
        An identified contact's rms misfit over the event's bulk, sigma units (see :func:`_explained`).
    window : (int, int) or None
        First and one-past-last sample of the residual this contact was solved over, when it has a window of its
        own (a multi-contact residual: two contacts need not peak together; its force is the median over it);
        None: the event's ``window``.
    """

    link: int | None
    status: str
    reason: str
    force: np.ndarray | None = None
    point: np.ndarray | None = None
    method: str | None = None
    spread_m: float | None = None
    d_c: float | None = None
    where: str | None = None
    force_determined: bool = False
    event_misfit: float | None = None
    window: tuple[int, int] | None = None

    @property
    def magnitude(self) -> float | None:
        """|F| in N."""
        return None if self.force is None else float(np.linalg.norm(self.force))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        def vec(x: np.ndarray | None) -> list[float] | None:
            return None if x is None else [float(v) for v in x]

        return {"link": self.link, "status": self.status, "reason": self.reason, "force": vec(self.force),
                "magnitude": self.magnitude, "point": vec(self.point), "method": self.method,
                "spread_m": self.spread_m, "d_c": self.d_c, "where": self.where,
                "force_determined": self.force_determined, "event_misfit": self.event_misfit,
                "window": None if self.window is None else [int(v) for v in self.window]}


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
    count : str
        How many contacts the event holds, one of :data:`COUNTS`.
    contacts : tuple of Contact
        Each contact found (the event's own link, status, force and point are the first one's).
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
    count: str = "1"
    contacts: tuple[Contact, ...] = ()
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
            "contact_count": self.count,
            "contacts": [c.to_dict() for c in self.contacts],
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
    if kind in ("joint_torque_and_energy", "multi_contact"):
        return residual[:, :n], None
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
    baseline: np.ndarray | None = None,
    sensor_link: int | None = None,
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
    baseline : numpy.ndarray of shape (N, m) or None
        The centre of adaptive thresholds (an estimator's ``detection_baseline``): detection compares
        |residual - baseline| with the thresholds, and each event is identified from the residual less the
        baseline frozen at its detection.
    sensor_link : int or None
        A multi-contact residual: the link the force/torque sensor sits at (the log's ``ft_link``); a contact
        beyond it lies on that link or a later one, a contact before it on an earlier one.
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
    raw = residual
    if baseline is not None:
        baseline = np.asarray(baseline, dtype=float)
        if baseline.shape != residual.shape or not np.all(np.isfinite(baseline)):
            raise ValueError(f"the detection baseline of shape {baseline.shape} does not match the residual "
                             f"{residual.shape} (or is not finite)")
        residual = residual - baseline
    if kind == "joint_torque_and_energy":
        found = detect_both(residual, thresholds, dt, config.detector, q.shape[1])
    else:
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
    events = []
    for found_k in found:
        frozen = None
        if baseline is not None and identify_with is None:
            frozen = raw - baseline[found_k.start]  # the adaptive thresholds' centre when the event began
        events.append(_one(found_k, residual, q, model, t, thresholds, kind, config, prior, lag, identify_with,
                           residual_std, frozen, sensor_link, spatial_prior))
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


def detect_both(residual: np.ndarray, thresholds: np.ndarray, dt: float, config: DetectorConfig, n: int) -> list[Detection]:
    """Events of a joint-torque-and-energy residual (n + 1 channels): a collision is declared when the power
    channel and some joint channel both exceed their thresholds; the event starts when the later of the two
    confirms and lasts while the joint channels' event does."""
    thresholds = np.asarray(thresholds, dtype=float)
    joint_thr = thresholds[..., :n]
    energy_thr = thresholds[..., n:]
    joints = detect(residual[:, :n], joint_thr, dt, config)
    energy = detect(residual[:, n:], energy_thr, dt, config)
    out = []
    for a in joints:
        overlapping = [e for e in energy if e.start < a.stop and e.stop > a.start]
        if overlapping:
            start = max(a.start, overlapping[0].start)
            out.append(Detection(start=start, stop=max(a.stop, start + 1)))
    return out


def _with_count(event: Event, count: int) -> Event:
    from dataclasses import replace

    return replace(event, n_events=count)


def _one(
    found: Detection, residual: np.ndarray, q: np.ndarray, model: RobotModel, t: np.ndarray, thresholds: np.ndarray,
    kind: str, config: StageConfig, prior: Prior, lag: int, identify_with: np.ndarray | None = None,
    residual_std: np.ndarray | None = None, frozen: np.ndarray | None = None, sensor_link: int | None = None,
    spatial_prior: SpatialPrior | None = None,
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
                     force=None, d_c=None, d_c_on_link=None, count="unknown", **common)
    torques, force_channels = _split(residual, kind, n)
    rows = found.start + np.flatnonzero(score >= config.window_fraction * score.max())
    window = (int(rows[0]), int(rows[-1]) + 1)
    common["window"] = window
    common["lag"] = lag
    common["times"] = (_clock(t, window[0]), _clock(t, window[1]), _clock(t, window[0] - lag), _clock(t, window[1] - lag))
    common["peak"] = float(np.abs(torques[seg]).max())
    q_rows = q[np.maximum(rows - lag, 0)]
    common["point_sample"] = int(max(rows[len(rows) // 2] - lag, 0))
    # the bulk of the event, for the check that the contact found over the settled window explains all of it
    bulk = found.start + np.flatnonzero(score >= EVENT_FRACTION * score.max())
    # from the settled window on, for as long again after it (an estimator's transients at a contact's onset
    # and after its end, e.g. a Kalman filter's cross-coupling, are not a second contact)
    bulk = bulk[(bulk >= rows[0]) & (bulk <= rows[-1] + (rows[-1] - rows[0]))]
    q_bulk = q[np.maximum(bulk - lag, 0)]
    if kind == "multi_contact":
        event, patterns = _multi(residual, thresholds, here, rows, q_rows, model, config, prior, common, sensor_link, bulk,
                                 q, (found.start, found.stop), lag)
        return _explained(event, model, patterns, config)
    # The paper's rule, on the settled part of the event: the last joint whose median residual over the
    # window exceeds its threshold.  (The maximum over the whole event would let an estimator's transient
    # cross-coupling between joints, e.g. a Kalman filter's at the contact's onset, decide the link.)
    settled = np.median(np.abs(torques[rows]) / (thresholds[rows, :n] if band else thresholds[:n]), axis=0)
    exceeded = np.flatnonzero(settled > 1.0)
    torques_settled = exceeded.size > 0
    if exceeded.size == 0:
        # only a force channel is settled above threshold: a contact near joint 1, or torques too small
        exceeded = np.flatnonzero(ratio[:, :n].max(axis=0) > 1.0)
    link = int(exceeded[-1]) + 1 if exceeded.size else 1
    tau_rows = torques[rows]
    f_rows = None if force_channels is None else force_channels[rows]
    tau_bulk, f_bulk = torques[bulk], None if force_channels is None else force_channels[bulk]
    if frozen is not None:  # less the adaptive thresholds' centre at the detection (causal, lagged like the residual)
        tau_rows, tau_bulk = _split(frozen, kind, n)[0][rows], _split(frozen, kind, n)[0][bulk]
    if identify_with is not None:
        # an offline estimate has no lag: the instants the causal rows describe are rows - lag
        smooth_torques, smooth_forces = _split(identify_with, kind, n)
        described = np.maximum(rows - lag, 0)
        tau_rows = smooth_torques[described]
        f_rows = None if smooth_forces is None else smooth_forces[described]
        tau_bulk = smooth_torques[np.maximum(bulk - lag, 0)]
        f_bulk = None if smooth_forces is None else smooth_forces[np.maximum(bulk - lag, 0)]
        common["offline"] = True
    patterns = [(tau_bulk, f_bulk, here[:n], q[common["point_sample"]], q_bulk)]
    event = _solve_one(link, tau_rows, f_rows, q_rows, model, config, prior, common, residual_std, rows, lag,
                       identify_with is not None, here, spatial_prior)
    if not torques_settled and event.status == "identified":
        event = _torques_below_thresholds(event)
    return _explained(event, model, patterns, config)


def _torques_below_thresholds(event: Event) -> Event:
    """An event only a force channel carries (no joint's torque settled above its threshold): the torques that
    would place the point are within their noise, so the point is not claimed (the force, measured, is kept)."""
    from dataclasses import replace as _replace

    reason = ("the point is not determined: no joint's torque is settled above its threshold (only the measured "
              "force is), so the torques that would place it are within their noise")
    contacts = tuple(_replace(c, status="isolated", reason=reason, point=None, d_c=None, spread_m=None,
                              force_determined=False) for c in event.contacts)
    det = event.determinability
    return _replace(event, status="isolated", reason=reason, point=None, d_c=None, d_c_on_link=None,
                    contacts=contacts, force_std=None, magnitude_std=None, angle_std_deg=None, d_c_std=None,
                    determinability=None if det is None else det.but("no joint's torque is settled above its threshold"))


EVENT_FRACTION = 0.3
"""The samples of an event from its settled window on, for as long again after it, whose residual (relative
to its threshold) is at least this fraction of its peak are its bulk: a contact found over the settled window
must explain them too (:func:`_explained`).  (The rise before the window and the tail long after it are left
out: an estimator's transient cross-coupling at a contact's onset or end, e.g. a Kalman filter's, is not a
second contact.)"""


EVENT_QUANTILE = 0.8
"""A contact fails to explain the event when its misfit exceeds ``max_misfit`` on more than 1 - this share of
the bulk: a second contact's torques last (a Kalman filter's transients at a contact's start and end are
spikes)."""


def _explained(event: Event, model: RobotModel,
               patterns: list[tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]],
               config: StageConfig) -> Event:
    """Each identified contact must explain its torques over the event's bulk, not only over the settled
    window: at its point (fixed on its link), with the best force at every sample (or the measured one), the
    misfit in units of sigma times the thresholds must stay within ``max_misfit`` on all but a short part of it
    (:data:`EVENT_QUANTILE`).  Two contacts that do
    not start and end together, or one that slides, fail it; the contact is then ``ambiguous`` and the event
    counts ``more than one, unresolved``.  n-DoF robots only (on the planar arm Eq. 9 has as many unknowns
    per sample as equations).
    """
    from dataclasses import replace as _replace

    if model.planar:
        # three joints, three unknowns per sample (Eq. 9): the bulk check would only measure the model's error
        # against thresholds that need not reflect it; two planar contacts show in a force/torque sensor only
        return event
    contacts = list(event.contacts)
    changed = flagged = False
    limit = config.spatial.max_misfit
    for i, (contact, (tau, forces, scale, q_point, q_bulk)) in enumerate(zip(contacts, patterns)):
        if contact.status != "identified" or contact.point is None or contact.link is None:
            continue
        misfit = _bulk_misfit(model, contact.link, contact.point, q_point, q_bulk, tau, forces, scale,
                              config.spatial.sigma)
        contacts[i] = contact = _replace(contact, event_misfit=misfit)
        changed = True
        if misfit > limit:
            contacts[i] = _replace(contact, status="ambiguous", force_determined=contact.where == "beyond the sensor",
                                   reason=(f"more than one contact: the contact found over the settled window does not "
                                           f"explain the whole event (misfit above {misfit:.1f} sigma > {limit:g} on "
                                           f"{100 * (1 - EVENT_QUANTILE):.0f} % of it); two contacts, or one that moved"))
            flagged = True
    if not changed:
        return event
    if not flagged:
        return _replace(event, contacts=tuple(contacts))
    first = contacts[0]
    return _replace(event, status=first.status, reason=first.reason, contacts=tuple(contacts), count=MORE_THAN_ONE,
                    point=first.point if first.status == "identified" else None,
                    force=first.force if first.force_determined else None,
                    d_c=first.d_c if first.status == "identified" else None,
                    d_c_on_link=event.d_c_on_link if first.status == "identified" else None,
                    force_std=None, magnitude_std=None, angle_std_deg=None, d_c_std=None)


def _bulk_misfit(model: RobotModel, link: int, point: np.ndarray, q_point: np.ndarray, q_bulk: np.ndarray,
                 tau: np.ndarray, forces: np.ndarray | None, scale: np.ndarray, sigma: float) -> float:
    """The :data:`EVENT_QUANTILE` quantile over the rows of the weighted misfit of the best force (or the
    measured one) at a point fixed on ``link`` (given in the world at pose ``q_point``)."""
    n = q_bulk.shape[1]
    rot, origin = model.link_pose(q_point, link)
    local = rot.T @ (np.asarray(point, dtype=float) - origin)
    world = model.world_point(q_bulk, link, local)
    jac = model.point_jacobian(q_bulk, link, world)  # (K, 3, n)
    weights = 1.0 / (sigma * np.maximum(np.asarray(scale, dtype=float)[:n], 1e-9))
    a = np.swapaxes(jac, 1, 2) * weights[None, :, None]  # (K, n, 3)
    b = tau[:, :n] * weights
    if forces is None:
        ata = np.einsum("kni,knj->kij", a, a) + 1e-9 * np.eye(3)
        force = np.linalg.solve(ata, np.einsum("kni,kn->ki", a, b)[..., None])[..., 0]
    else:
        force = forces
    res = b - np.einsum("kni,ki->kn", a, force)
    return float(np.quantile(np.sqrt(np.einsum("kn,kn->k", res, res)), EVENT_QUANTILE))


def _solve_one(link: int, tau_rows: np.ndarray, f_rows: np.ndarray | None, q_rows: np.ndarray, model: RobotModel,
               config: StageConfig, prior: Prior, common: dict[str, Any], residual_std: np.ndarray | None,
               rows: np.ndarray, lag: int, offline: bool, here: np.ndarray,
               spatial_prior: SpatialPrior | None = None) -> Event:
    """A single contact from its settled window: the particle filter, the planar closed forms or the 3-D choice."""
    n = q_rows.shape[1]
    identify_with = True if offline else None
    if model.planar and config.localization == "cpf":
        result = planar_cpf.contact_particle_filter(model, link, q_rows, tau_rows, here[:n], config.spatial)
        many = result.misfit is not None and result.misfit > config.spatial.max_misfit
        hit = result.link if result.status == "identified" and result.link is not None else link
        reason = result.reason + (f" (the filter's best candidate is on link {result.link})"
                                  if result.status != "identified" and result.link not in (None, link) else "")
        return Event(link=hit, status=result.status, reason=reason, force=result.force, d_c=result.d_c,
                     d_c_on_link=result.d_c_on_link, point=result.point, method=result.method, spread_m=result.spread_m,
                     count=MORE_THAN_ONE if many else "1",
                     contacts=(_contact_of(hit, result.status, reason, result.force, result.point, result.method,
                                           result.spread_m, result.d_c),), **common)
    if model.planar:
        def solve(tau: np.ndarray, forces: np.ndarray | None) -> planar.PlanarResult:
            return planar.identify(model, link, q_rows, tau, forces, prior, config.min_sin_q2,  # type: ignore[arg-type]
                                   config.min_conditioning, config.min_normal_share, config.on_link_tolerance,
                                   here[:n], config.spatial.sigma, config.spatial.max_misfit)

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
        many = result.misfit is not None and result.misfit > config.spatial.max_misfit
        return Event(link=link, status=result.status, reason=result.reason, force=result.force, d_c=result.d_c,
                     d_c_on_link=result.d_c_on_link, point=result.point, method=result.method,
                     count=MORE_THAN_ONE if many else "1",
                     contacts=(_contact_of(link, result.status, result.reason, result.force, result.point,
                                           result.method, None, result.d_c),), **common, **spread)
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
    found3 = _spatial(model, link, q_rows, tau_rows, f_rows, here[:n], config, level, 0 if offline else lag,
                      spatial_prior, force_level)
    many = found3.misfit is not None and found3.misfit > config.spatial.max_misfit
    return Event(link=found3.link, status=found3.status, reason=found3.reason, force=found3.force, d_c=None,
                 d_c_on_link=None, point=found3.point, method=found3.method, spread_m=found3.spread_m,
                 count=MORE_THAN_ONE if many else "1",
                 contacts=(_contact_of(found3.link, found3.status, found3.reason, found3.force, found3.point,
                                       found3.method, found3.spread_m, None),),
                 determinability=found3.determinability, misfit=found3.misfit, surface_offset_m=found3.offset_m,
                 surface_tolerance_m=found3.tolerance_m, links_explaining=found3.links_explaining, **common)

def _contact_of(link: int | None, status: str, reason: str, force: np.ndarray | None, point: np.ndarray | None,
                method: str | None, spread_m: float | None, d_c: float | None, where: str | None = None,
                measured_force: bool = False, window: tuple[int, int] | None = None) -> Contact:
    return Contact(link=link, status=status, reason=reason, force=force, point=point, method=method, spread_m=spread_m,
                   d_c=d_c, where=where, force_determined=bool(force is not None and (status == "identified" or measured_force)),
                   window=window)


def _spatial(model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, f_rows: np.ndarray | None,
             scale: np.ndarray, config: StageConfig, level: np.ndarray | None = None, lag: int = 0,
             spatial_prior: SpatialPrior | None = None, force_level: np.ndarray | None = None,
             last_link: int | None = None) -> spatial.SpatialResult:
    """The 3-D answer: the per-link choice of :func:`spatial.identify`, or the particle filter alone when the
    estimator asks for it (``localization = "cpf"``); candidates up to ``last_link`` (None: every link)."""
    if config.localization != "cpf":
        return spatial.identify(model, link, q_rows, tau_rows, f_rows, scale, config.spatial, level=level, lag=lag,
                                prior=spatial_prior, force_level=force_level, last_link=last_link)
    result = spatial.contact_particle_filter(model, link, q_rows, tau_rows, scale, config.spatial, f_rows,
                                             level=level, lag=lag, last_link=last_link)
    if result.status == "identified":
        return result
    guess = f" (the filter's best candidate is on link {result.link})" if result.link != link else ""
    return spatial.SpatialResult(status=result.status, reason=result.reason + guess, link=link, method=result.method,
                                 point=result.point, force=result.force, spread_m=result.spread_m, misfit=result.misfit)


def _multi(residual: np.ndarray, thresholds: np.ndarray, here: np.ndarray, rows: np.ndarray, q_rows: np.ndarray,
           model: RobotModel, config: StageConfig, prior: Prior, common: dict[str, Any],
           sensor_link: int | None = None, bulk: np.ndarray | None = None, q: np.ndarray | None = None,
           segment: tuple[int, int] | None = None, lag: int = 0,
           ) -> tuple[Event, list[tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]]]:
    """One event of a multi-contact residual (joint torques r, mismatch e, force beyond the sensor F; see
    :mod:`impactid.estimators.iskandar`): a contact beyond the sensor when F is settled above its threshold
    (isolated by r - e, which only it loads; identified with its force measured), one before the sensor when
    e is (isolated by e's last joint above threshold; identified from e where the data determine it); the
    single-contact rule on r when neither is.  Each group is judged and solved over its own settled window
    (the samples of the event where its channels are within ``window_fraction`` of their peak: two contacts
    need not peak together).  Returns the event and, per contact, its torques (and measured force) over its
    bulk with their scale and poses, for :func:`_explained`."""
    n = q_rows.shape[1]
    band = thresholds.ndim == 2
    r, e, f = residual[:, :n], residual[:, n:2 * n], residual[:, 2 * n:2 * n + 3]
    distal = r - e
    contacts: list[Contact] = []
    patterns: list[tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]] = []
    many = False
    a, b = segment if segment is not None else (int(rows[0]), int(rows[-1]) + 1)

    def group(cols: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The group's settled rows, their poses, its bulk rows and theirs."""
        ratio = np.abs(residual[a:b, cols]) / (thresholds[a:b, cols] if band else thresholds[cols])
        score = ratio.max(axis=1)
        own = a + np.flatnonzero(score >= config.window_fraction * score.max())
        wide = a + np.flatnonzero(score >= EVENT_FRACTION * score.max())
        wide = wide[(wide >= own[0]) & (wide <= own[-1] + (own[-1] - own[0]))]
        poses = q if q is not None else None
        if poses is None:
            return rows, q_rows, rows if bulk is None else bulk, q_rows
        return own, poses[np.maximum(own - lag, 0)], wide, poses[np.maximum(wide - lag, 0)]

    def settled(block: np.ndarray, cols: slice, at: np.ndarray) -> np.ndarray:
        level = thresholds[at] if band else thresholds
        return np.median(np.abs(block[at]) / level[..., cols], axis=0)

    q_ref = q[common["point_sample"]] if q is not None else q_rows[len(q_rows) // 2]

    def at_reference(point: np.ndarray | None, link: int | None, poses: np.ndarray) -> np.ndarray | None:
        """A point found at the middle of a group's window, moved with its link to the event's reference pose."""
        if point is None or link is None:
            return point
        rot, origin = model.link_pose(poses[len(poses) // 2], link)
        rot_ref, origin_ref = model.link_pose(q_ref, link)
        return origin_ref + rot_ref @ (rot.T @ (np.asarray(point) - origin))

    def solve(link: int, tau: np.ndarray, forces: np.ndarray | None, scale: np.ndarray, where: str | None,
              poses: np.ndarray, at: np.ndarray) -> None:
        nonlocal many
        span = (int(at[0]), int(at[-1]) + 1)
        if model.planar:
            result = planar.identify(model, link, poses, tau, forces, prior, config.min_sin_q2,  # type: ignore[arg-type]
                                     config.min_conditioning, config.min_normal_share, config.on_link_tolerance,
                                     scale, config.spatial.sigma, config.spatial.max_misfit)
            force = result.force if result.force is not None or forces is None else np.median(forces, axis=0)
            contacts.append(_contact_of(link, result.status, result.reason, force, at_reference(result.point, link, poses),
                                        result.method, None, result.d_c, where, measured_force=forces is not None,
                                        window=span))
            many = many or (result.misfit is not None and result.misfit > config.spatial.max_misfit)
            return
        # the mismatch holds the contacts before the sensor alone: none lies beyond it
        last = sensor_link - 1 if where == "before the sensor" and sensor_link is not None else None
        found3 = _spatial(model, link, poses, tau, forces, scale, config, last_link=last)
        force = found3.force if forces is None else np.median(forces, axis=0)  # beyond the sensor: measured
        contacts.append(_contact_of(found3.link, found3.status, found3.reason, force,
                                    at_reference(found3.point, found3.link, poses), found3.method, found3.spread_m,
                                    None, where, measured_force=forces is not None, window=span))
        many = many or (found3.misfit is not None and found3.misfit > config.spatial.max_misfit)

    def last_above(values: np.ndarray) -> int | None:
        above = np.flatnonzero(values > 1.0)
        return int(above[-1]) + 1 if above.size else None

    first_beyond = sensor_link or 1
    own, poses, wide, wide_poses = group(slice(2 * n, 2 * n + 3))
    if np.any(settled(f, slice(2 * n, 2 * n + 3), own) > 1.0):
        link = max(last_above(settled(distal, slice(0, n), own)) or n, first_beyond)
        solve(link, distal[own], f[own], here[:n], "beyond the sensor", poses, own)
        patterns.append((distal[wide], f[wide], here[:n], q_ref, wide_poses))
    own, poses, wide, wide_poses = group(slice(n, 2 * n))
    before = last_above(settled(e, slice(n, 2 * n), own))
    if before is not None and sensor_link is not None:
        before = min(before, sensor_link - 1) or None
    if before is not None:
        solve(before, e[own], None, here[n:2 * n], "before the sensor", poses, own)
        patterns.append((e[wide], None, here[n:2 * n], q_ref, wide_poses))
    if not contacts:
        link = last_above(settled(r, slice(0, n), rows)) or 1
        solve(link, r[rows], None, here[:n], None, q_rows, rows)
        patterns.append((r[rows if bulk is None else bulk], None, here[:n], q_ref,
                         q_rows if q is None or bulk is None else q[np.maximum(bulk - lag, 0)]))
    first = contacts[0]
    count = MORE_THAN_ONE if many else str(len(contacts))
    on_link = None
    if first.d_c is not None and first.link is not None and model.planar:
        on_link = bool(-config.on_link_tolerance <= first.d_c <= model.lengths[first.link - 1] + config.on_link_tolerance)
    return Event(link=first.link, status=first.status, reason=first.reason, force=first.force, d_c=first.d_c,
                 d_c_on_link=on_link, point=first.point, method=first.method,
                 spread_m=first.spread_m, count=count, contacts=tuple(contacts), **common), patterns
