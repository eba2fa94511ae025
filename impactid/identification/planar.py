"""The planar arm's contact force and point: Eq. (9) in closed form, Eq. (4) with priors, the base wrench.

Notation: phi_i = q1 + ... + qi is the absolute angle of link i, u_i = (cos phi_i, sin phi_i) its
axis and n_i = (-sin phi_i, cos phi_i) its normal in the (x, z) plane.  A force F = (Fx, Fz) at
distance d along link j gives the joint torques

    tau_i = F . (sum_{k=i}^{j-1} l_k n_k + d n_j)   for i <= j,   tau_i = 0 for i > j   (Eq. 2)

Every function takes K samples at once: ``q`` of shape (K, 3) and ``tau`` of shape (K, 3), and
returns per-sample arrays; the stage aggregates them robustly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from impactid.model.planar3 import Planar3Model


@dataclass(frozen=True)
class Prior:
    """What the caller knows of the contact, to solve cases joint torques alone leave open (planar arm).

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
        if self.angle_deg is not None and not math.isfinite(self.angle_deg):
            raise ValueError(f"prior force angle must be finite, got {self.angle_deg!r}")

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
class Solution:
    """Per-sample contact estimates.

    Attributes
    ----------
    force : numpy.ndarray, shape (K, 2)
        (Fx, Fz) in N, world frame.
    d : numpy.ndarray, shape (K,)
        Contact point in m from the link's upstream joint.
    conditioning : numpy.ndarray, shape (K,)
        How well posed each sample is, in [0, 1] (|sin q2| for Eq. 9, the inverse condition number of
        the linear system otherwise): small means near singular.
    observability : numpy.ndarray, shape (K,)
        For the contact point: |F . n_j| / |F|, the share of the force normal to the link (d is
        unobservable when the force runs along the link).  1 where d was given.
    """

    force: np.ndarray
    d: np.ndarray
    conditioning: np.ndarray
    observability: np.ndarray


def _frames(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    phi = np.cumsum(q, axis=-1)
    normals = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)  # (K, 3, 2)
    axes = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    return normals, axes


def _lever(q: np.ndarray, lengths: np.ndarray, link: int) -> np.ndarray:
    """sum_{k=i}^{j-1} l_k n_k for i = 1..j: shape (K, j, 2)."""
    normals, _ = _frames(q)
    weighted = lengths[None, :, None] * normals  # (K, 3, 2)
    out = np.zeros((q.shape[0], link, 2))
    for i in range(link):
        out[:, i] = weighted[:, i:link - 1].sum(axis=1)
    return out


def _observability(force: np.ndarray, normal: np.ndarray) -> np.ndarray:
    mag = np.linalg.norm(force, axis=-1)
    return np.where(mag > 0, np.abs(np.einsum("ki,ki->k", force, normal)) / np.where(mag > 0, mag, 1.0), 0.0)


def link3_closed_form(q: np.ndarray, tau: np.ndarray, lengths: np.ndarray) -> Solution:
    """Eq. (9) solved in closed form for a contact on link 3 (no prior needed).

    tau1 - tau2 = l1 F . n_1 and tau2 - tau3 = l2 F . n_2 give F from a 2x2 system of determinant
    l1 l2 sin q2; then d = tau3 / (F . n_3).
    """
    q, tau, lengths = np.asarray(q, float), np.asarray(tau, float), np.asarray(lengths, float)
    normals, _ = _frames(q)
    a = np.stack([lengths[0] * normals[:, 0], lengths[1] * normals[:, 1]], axis=1)  # (K, 2, 2)
    b = np.stack([tau[:, 0] - tau[:, 1], tau[:, 1] - tau[:, 2]], axis=1)
    sin_q2 = np.abs(np.sin(q[:, 1]))
    safe = sin_q2 > 1e-12
    force = np.full((q.shape[0], 2), np.nan)
    if safe.any():
        force[safe] = np.linalg.solve(a[safe], b[safe][..., None])[..., 0]
    f_normal = np.einsum("ki,ki->k", force, normals[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        d = tau[:, 2] / f_normal
    return Solution(force=force, d=d, conditioning=sin_q2, observability=_observability(force, normals[:, 2]))


def _lstsq_batch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares per sample, a (K, m, p), b (K, m); returns x (K, p) and 1/cond (K,)."""
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    smax = s[:, :1]
    keep = s > 1e-12 * np.maximum(smax, 1e-300)
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    x = np.einsum("kji,kj,klj,kl->ki", vt, s_inv, u, b)
    inv_cond = np.where(smax[:, 0] > 0, s[:, -1] / np.where(smax[:, 0] > 0, smax[:, 0], 1.0), 0.0)
    return x, inv_cond


def known_point(q: np.ndarray, tau: np.ndarray, lengths: np.ndarray, link: int, d: float) -> Solution:
    """Eq. (4): F = (J_c^T)^+ tau for a known contact point d on ``link``.

    Uses the rows of joints 1..link (the others carry no information).  ``conditioning`` is the
    inverse condition number of J_c^T: zero for link 1, whose single equation cannot give two force
    components.
    """
    q, tau, lengths = np.asarray(q, float), np.asarray(tau, float), np.asarray(lengths, float)
    normals, _ = _frames(q)
    jac_t = _lever(q, lengths, link) + d * normals[:, link - 1][:, None, :]  # (K, link, 2)
    force, inv_cond = _lstsq_batch(jac_t, tau[:, :link])
    if link == 1:
        inv_cond = np.zeros(q.shape[0])
    return Solution(force=force, d=np.full(q.shape[0], float(d)), conditioning=inv_cond,
                    observability=np.ones(q.shape[0]))


def known_direction(q: np.ndarray, tau: np.ndarray, lengths: np.ndarray, link: int, direction: np.ndarray) -> Solution:
    """Force along a known unit direction u (K, 2): tau_i = f (u . lever_i) + (f d) (u . n_j); solve f, d.

    Linear in (f, f d); ``conditioning`` is the inverse condition number of that system (zero for link 1,
    where one equation cannot give two unknowns).
    """
    q, tau, lengths = np.asarray(q, float), np.asarray(tau, float), np.asarray(lengths, float)
    u = np.asarray(direction, float)
    normals, _ = _frames(q)
    lever = _lever(q, lengths, link)
    a = np.stack([np.einsum("kic,kc->ki", lever, u), np.broadcast_to(np.einsum("kc,kc->k", u, normals[:, link - 1])[:, None], lever.shape[:2])], axis=-1)
    x, inv_cond = _lstsq_batch(a, tau[:, :link])
    if link == 1:
        inv_cond = np.zeros(q.shape[0])
    f, fd = x[:, 0], x[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        d = fd / f
    force = f[:, None] * u
    return Solution(force=force, d=d, conditioning=inv_cond, observability=_observability(force, normals[:, link - 1]))


def known_point_and_direction(
    q: np.ndarray, tau: np.ndarray, lengths: np.ndarray, link: int, d: float, direction: np.ndarray
) -> Solution:
    """Force magnitude only, for a known point and direction: tau = f J_c^T u (least squares in f)."""
    q, tau, lengths = np.asarray(q, float), np.asarray(tau, float), np.asarray(lengths, float)
    u = np.asarray(direction, float)
    normals, _ = _frames(q)
    jac_t = _lever(q, lengths, link) + d * normals[:, link - 1][:, None, :]
    col = np.einsum("kic,kc->ki", jac_t, u)[..., None]  # (K, link, 1)
    x, _ = _lstsq_batch(col, tau[:, :link])
    norm = np.linalg.norm(col[..., 0], axis=1)
    scale = np.linalg.norm(jac_t.reshape(q.shape[0], -1), axis=1)
    return Solution(force=x[:, :1] * u, d=np.full(q.shape[0], float(d)),
                    conditioning=np.where(scale > 0, norm / np.where(scale > 0, scale, 1.0), 0.0),
                    observability=np.ones(q.shape[0]))


def point_from_force(q: np.ndarray, tau: np.ndarray, lengths: np.ndarray, link: int, force: np.ndarray) -> Solution:
    """Contact point d on ``link`` for a measured force (the base-wrench pipeline).

    tau_i - F . lever_i = d (F . n_j) for i = 1..j: least squares in d.  ``observability`` is
    |F . n_j| / |F| (the force must not run along the link).
    """
    q, tau, lengths = np.asarray(q, float), np.asarray(tau, float), np.asarray(lengths, float)
    force = np.asarray(force, float)
    normals, _ = _frames(q)
    lever = _lever(q, lengths, link)
    rhs = tau[:, :link] - np.einsum("kic,kc->ki", lever, force)
    coef = np.einsum("kc,kc->k", force, normals[:, link - 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        d = rhs.sum(axis=1) * coef / (link * coef**2)
    return Solution(force=force, d=d, conditioning=np.ones(q.shape[0]),
                    observability=_observability(force, normals[:, link - 1]))


MULTIPLE_SHARE = 0.1
"""With a measured force, a misfit above this share of the torques (and above the noise) means more than one
contact."""

OFF_LINK_M = 0.05
"""A solved contact point farther than this off its link (before its joint or past its tip, m) is no contact on
that link: the status is ``ambiguous`` (a contact on another link, more than one contact, or torques the model's
error dominates), never a point claimed metres off the arm.  Within it the point is claimed and flagged (the
link's end cap and the estimate's own uncertainty)."""


@dataclass(frozen=True)
class PlanarResult:
    """The planar arm's answer for one event: status, reason, force (3,) and contact point; the particle filter
    adds the link it found (it may lie beyond the isolated one), its spread (m) and misfit (sigma units)."""

    status: str
    reason: str
    method: str | None
    force: np.ndarray | None = None
    d_c: float | None = None
    d_c_on_link: bool | None = None
    point: np.ndarray | None = None
    link: int | None = None
    spread_m: float | None = None
    misfit: float | None = None


def identify(
    model: "Planar3Model",
    link: int,
    q_rows: np.ndarray,
    tau_rows: np.ndarray,
    force_rows: np.ndarray | None,
    prior: Prior,
    min_sin_q2: float,
    min_conditioning: float,
    min_normal_share: float,
    on_link_tolerance: float,
    scale: np.ndarray | None = None,
    sigma: float = 0.5,
    max_misfit: float = 3.0,
) -> PlanarResult:
    """Eq. (9), Eq. (4) with priors, or the base-wrench solution, on an event's settled samples.

    Parameters
    ----------
    model : Planar3Model
        The planar model (its link lengths).
    link : int
        The isolated link.
    q_rows, tau_rows : numpy.ndarray, shape (K, 3)
        Poses (already shifted by the residual's delay) and residual torques of the window.
    force_rows : numpy.ndarray of shape (K, 3) or None
        The base-wrench force channels (Fx, Fy, Fz), when the residual has them.
    prior : Prior
        Known contact point and/or direction.
    scale : numpy.ndarray of shape (3,) or None
        The residual's per-joint scale (the detection thresholds), N m: with a measured force the link's
        joints over-determine the point, and a misfit above ``max_misfit`` (in units of ``sigma`` times the
        scale) and above :data:`MULTIPLE_SHARE` of the torques means no single contact explains them (status
        ``ambiguous``, more than one contact).
    """
    lengths = np.asarray(model.lengths, dtype=float)
    length = float(lengths[link - 1])

    def direction_of(rows_q: np.ndarray) -> np.ndarray:
        if prior.normal:
            phi = np.cumsum(rows_q, axis=-1)[:, link - 1]
            return np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        a = np.radians(prior.angle_deg)  # type: ignore[arg-type]
        return np.tile([np.cos(a), np.sin(a)], (rows_q.shape[0], 1))

    has_direction = prior.normal or prior.angle_deg is not None
    k = q_rows.shape[0]
    if force_rows is not None:
        sol = point_from_force(q_rows, tau_rows, lengths, link, force_rows[:, [0, 2]])
        if prior.d is not None:
            sol = Solution(force=sol.force, d=np.full(k, prior.d), conditioning=sol.conditioning, observability=np.ones(k))
        method = "base wrench"
    elif prior.d is not None and has_direction:
        sol = known_point_and_direction(q_rows, tau_rows, lengths, link, prior.d, direction_of(q_rows))
        method = "prior"
    elif prior.d is not None:
        sol = known_point(q_rows, tau_rows, lengths, link, prior.d)
        method = "prior"
    elif has_direction:
        sol = known_direction(q_rows, tau_rows, lengths, link, direction_of(q_rows))
        method = "prior"
    elif link == 3:
        sol = link3_closed_form(q_rows, tau_rows, lengths)
        method = "eq9"
    else:
        return PlanarResult(
            status="isolated", method=None,
            reason=(f"a contact on link {link} is underdetermined from joint torques alone: give the contact point "
                    "and the force direction (--prior-d with --prior-angle or --prior-normal)"
                    + (" or either one of them" if link == 2 else "") + ", or use a base wrench sensor (--estimator base-wrench)"))
    conditioning = float(np.median(sol.conditioning))
    if method == "eq9" and conditioning < min_sin_q2:
        return PlanarResult(status="unidentifiable", method=method,
                            reason=f"singular: links 1 and 2 nearly aligned (|sin q2| = {conditioning:.3f} < {min_sin_q2})")
    if method == "prior" and conditioning < min_conditioning:
        need = "both the contact point and the force direction" if link == 1 else "a better-posed prior"
        return PlanarResult(status="unidentifiable", method=method,
                            reason=f"rank-deficient contact Jacobian on link {link} (1/cond = {conditioning:.2g}); it needs {need}")
    misfit = None
    if method == "base wrench" and scale is not None and link > 1:
        # the measured force at one point d on the link must give every one of the link's joint torques
        normals, _ = _frames(q_rows)
        lever = _lever(q_rows, lengths, link) + sol.d[:, None, None] * normals[:, link - 1][:, None, :]
        predicted = np.einsum("kic,kc->ki", lever, sol.force)
        weights = 1.0 / (sigma * np.maximum(np.asarray(scale, dtype=float)[:link], 1e-9))
        misfit = float(np.sqrt(np.mean(np.sum(((tau_rows[:, :link] - predicted) * weights) ** 2, axis=1))))
        size = float(np.sqrt(np.mean(np.sum((tau_rows[:, :link] * weights) ** 2, axis=1))))
        # beyond the noise (sigma units) and of the contact's own size (a model error of a few per cent on a
        # large torque, under thresholds set at rest, is not a second contact)
        if misfit > max_misfit and misfit > MULTIPLE_SHARE * size:
            return PlanarResult(status="ambiguous", method=method, misfit=misfit,
                                reason=(f"more than one contact: no single point on link {link} with the measured "
                                        f"force explains the torques (misfit {misfit:.1f} sigma > {max_misfit:g})"))
    fx, fz = float(np.median(sol.force[:, 0])), float(np.median(sol.force[:, 1]))
    force = np.array([fx, 0.0, fz])
    observability = float(np.median(sol.observability))
    if prior.d is None and observability < min_normal_share:
        return PlanarResult(status="unidentifiable", method=method, force=force,
                            reason=(f"contact point unobservable: the force runs along link {link} "
                                    f"(normal share {observability:.3f} < {min_normal_share})"))
    d_c = float(np.median(sol.d))
    on_link = bool(-on_link_tolerance <= d_c <= length + on_link_tolerance)
    if not -OFF_LINK_M <= d_c <= length + OFF_LINK_M:
        return PlanarResult(status="ambiguous", method=method, force=force if method == "base wrench" else None,
                            misfit=misfit,
                            reason=(f"no single contact on link {link} explains the residual: the point that would "
                                    f"lies at {d_c:.3f} m, off the link [0, {length:g}] m by more than "
                                    f"{100 * OFF_LINK_M:.0f} cm (a contact on another link, more than one contact, "
                                    "or torques the model's error dominates)"))
    reason = "" if on_link else f"contact point {d_c:.3f} m lies outside link {link} [0, {length:g}] m"
    point = model.contact_point(q_rows[len(q_rows) // 2], link, d_c)
    return PlanarResult(status="identified", reason=reason, method=method, force=force, d_c=d_c, d_c_on_link=on_link,
                        point=point, misfit=misfit)
