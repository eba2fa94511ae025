"""One contact over an event's window: the noise it is judged by, the scan, the local fit and determinability.

A point contact at p (fixed on link k) with force F_t gives, at each tick t of the window,
tau_t = J_p(q_t)^T F_t.  Stacked over the window, the unknowns are p (3, in the link's frame) and one force per
tick (3 each); each tick brings n joint equations.  What the window holds decides what is determined: with k >= 6
joints upstream one tick fixes the force's line of action (the surface fixes the point on it, and the line's
turn with the link over the window fixes it without the surface); with 4-5 joints only the arm's motion over
the window (J_p changes while p stays on the link) can fix the point; with <= 3 joints the force (3T unknowns)
already takes every equation (3T) and no motion fixes the point unless the force is known better (a prior).

Three pieces, shared by the stage (its own view, at its estimate) and the benchmark (at the truth):

* :func:`noise_levels` -- the residual's error per joint over the window, in N m: its free-motion level (model
  error and sensor noise), how far a causal residual moves in one delay, and an error that grows with the
  contact's own torque (the model's inertia error times the acceleration the contact causes).
* :func:`scan` and :func:`fit_point` -- every candidate point of the links' surfaces scored over the whole window
  (best free force per tick), and a Gauss-Newton fit of the point in 3-D (variable projection: the per-tick forces
  eliminated) with the model's surface as a prior of standard deviation tolerance / 2: a contact off the mesh
  within the stated tolerance is fitted where it is, not refused.
* :func:`determinability` -- the conditioning of the window's stacked constraints at a contact: the standard
  uncertainty of the point (m, the surface prior included) and of the force (relative), from the residual's
  error taken both as a bias over the window (one draw per joint: model error drifts slowly against a contact's
  length) and as white noise.  Determined: both below the stated bounds.

Units: m, N, N m; points in the link's frame unless said; forces in the world frame.
"""

from __future__ import annotations

import functools

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from impactid.model.base import RobotModel


# --------------------------------------------------------------------------------------------- priors
@dataclass(frozen=True)
class SpatialPrior:
    """What the caller knows of a 3-D contact, to determine what joint torques alone leave open.

    Parameters
    ----------
    direction : tuple of 3 float or None
        The force's direction in the world frame (a unit vector is made of it): with ``cone_deg`` 0 the
        direction is known (e.g. a known contact normal); otherwise the force lies within ``cone_deg`` of it.
    cone_deg : float
        Half-angle of the cone about ``direction`` in which the force lies, degrees (0: known direction).
    link : int or None
        The contact's link (a region of the robot), 1-based.
    region : tuple of 3 float or None
        Centre of a region of ``link`` (link frame, m) the contact lies within ``region_radius_m`` of.
    region_radius_m : float
        Radius of that region, m.
    """

    direction: tuple[float, float, float] | None = None
    cone_deg: float = 0.0
    link: int | None = None
    region: tuple[float, float, float] | None = None
    region_radius_m: float = 0.05

    def __post_init__(self) -> None:
        if self.direction is not None:
            u = np.asarray(self.direction, dtype=float)
            if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) == 0:
                raise ValueError(f"prior force direction must be 3 finite numbers, not all zero, got {self.direction!r}")
        if not (math.isfinite(self.cone_deg) and 0.0 <= self.cone_deg < 90.0):
            raise ValueError(f"prior cone half-angle must be in [0, 90) degrees, got {self.cone_deg!r}")
        if self.link is not None and not (isinstance(self.link, (int, np.integer)) and self.link >= 1):
            raise ValueError(f"prior link must be a positive integer, got {self.link!r}")
        if self.region is not None:
            c = np.asarray(self.region, dtype=float)
            if c.shape != (3,) or not np.all(np.isfinite(c)):
                raise ValueError(f"prior region centre must be 3 finite numbers, got {self.region!r}")
            if self.link is None:
                raise ValueError("a prior region needs its link")
        if not (math.isfinite(self.region_radius_m) and self.region_radius_m > 0):
            raise ValueError(f"prior region radius must be positive, got {self.region_radius_m!r}")

    @property
    def empty(self) -> bool:
        """Whether nothing is known."""
        return self.direction is None and self.link is None

    @property
    def unit(self) -> np.ndarray | None:
        """The prior direction as a unit vector (3,), or None."""
        if self.direction is None:
            return None
        u = np.asarray(self.direction, dtype=float)
        return u / np.linalg.norm(u)

    def describe(self) -> str | None:
        """Text for reports, or None when empty."""
        parts = []
        if self.direction is not None:
            u = self.unit
            text = "(" + ", ".join(f"{x:.3g}" for x in u) + ")"  # type: ignore[union-attr]
            parts.append(f"force along {text}" if self.cone_deg == 0 else f"force within {self.cone_deg:g} deg of {text}")
        if self.link is not None:
            parts.append(f"contact on link {self.link}" + (
                "" if self.region is None else
                f" within {100 * self.region_radius_m:g} cm of (" + ", ".join(f"{x:.3g}" for x in self.region) + ") m"))
        return ", ".join(parts) or None


KNOWN_DIRECTION_DEG = 0.5
"""Transverse standard uncertainty of a "known" prior direction (cone 0), degrees: a direction known to this."""


# --------------------------------------------------------------------------------------------- noise
def noise_levels(tau_rows: np.ndarray, level: np.ndarray, lag: int = 0, relative: float = 0.0,
                 floor: float = 1e-4) -> np.ndarray:
    """The residual's error per joint over a window, N m.

    Parameters
    ----------
    tau_rows : numpy.ndarray, shape (T, n)
        The residual over the window (N m).
    level : numpy.ndarray, shape (n,)
        Its free-motion error level (rms: model error and noise), N m.
    lag : int
        Samples a causal residual lags the contact (0 for an offline estimate): the median change of the
        residual over one lag is added (a residual that trails a changing force by its delay).
    relative : float
        An error that grows with the contact's own torque, as a fraction of each joint's rms over the window
        (the model's inertia error times the acceleration the contact causes).
    floor : float
        Smallest level, N m.

    Returns
    -------
    numpy.ndarray, shape (n,)
    """
    tau_rows = np.asarray(tau_rows, dtype=float)
    var = np.asarray(level, dtype=float) ** 2
    if 0 < lag < len(tau_rows):
        var = var + np.median(np.abs(tau_rows[lag:] - tau_rows[:-lag]), axis=0) ** 2
    if relative > 0:
        var = var + (relative * np.sqrt(np.mean(tau_rows**2, axis=0))) ** 2
    return np.sqrt(np.maximum(var, floor**2))


# ------------------------------------------------------------------------------------------ kinematics
@dataclass(frozen=True, eq=False)
class Kinematics:
    """Link ``link``'s pose and frame Jacobian at the window's ticks.

    Attributes
    ----------
    link : int
    rot : numpy.ndarray, shape (T, 3, 3)
    origin : numpy.ndarray, shape (T, 3)
    frame : numpy.ndarray, shape (T, 6, n)
        World-aligned frame Jacobian at the link's origin (linear rows first).
    """

    link: int
    rot: np.ndarray
    origin: np.ndarray
    frame: np.ndarray

    @classmethod
    def of(cls, model: RobotModel, q_ticks: np.ndarray, link: int) -> "Kinematics":
        """Computed from the model at the ticks' poses (T, n) (in one pass where the model offers it)."""
        both = getattr(model, "link_kinematics", None)
        if both is not None:
            rot, origin, frame = both(q_ticks, link)
            return cls(link=link, rot=rot, origin=origin, frame=frame)
        rot, origin = model.link_pose(q_ticks, link)
        return cls(link=link, rot=rot, origin=origin, frame=model.frame_jacobian(q_ticks, link))

    def point_jacobians(self, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (T, P, 3) and point Jacobians (T, P, 3, n) of link-frame points (P, 3)."""
        r = np.einsum("tij,pj->tpi", self.rot, local)
        jv, jw = self.frame[:, None, :3, :], self.frame[:, None, 3:, :]
        jp = jv - np.cross(r[..., None], jw, axis=2)
        return r + self.origin[:, None, :], jp


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


# ---------------------------------------------------------------------------------------------- scan
def scan(kin: Kinematics, local: np.ndarray, tau_ticks: np.ndarray, weights: np.ndarray,
         force_ticks: np.ndarray | None = None, force_weights: np.ndarray | None = None
         ) -> tuple[np.ndarray, np.ndarray]:
    """Misfit of link-frame points over the window, each with its best force per tick.

    Parameters
    ----------
    kin : Kinematics
        The points' link at the ticks.
    local : numpy.ndarray, shape (P, 3)
        Candidate points, link frame, m.
    tau_ticks : numpy.ndarray, shape (T, n)
        Residual at the ticks, N m.
    weights : numpy.ndarray, shape (n,)
        1 / noise level per joint, 1/(N m).
    force_ticks, force_weights : numpy.ndarray of shape (T, 3) and (3,), or None
        A measured force (base-wrench residual) and 1 / its noise level: then it enters each tick's fit.

    Returns
    -------
    chi2 : numpy.ndarray, shape (P,)
        Mean over the ticks of the squared weighted misfit of the best force (unconstrained least squares).
    forces : numpy.ndarray, shape (T, P, 3)
        The best force at each tick, world frame, N.
    """
    _, jp = kin.point_jacobians(local)  # (T, P, 3, n)
    a = np.swapaxes(jp, 2, 3) * weights[None, None, :, None]  # (T, P, n, 3)
    b = tau_ticks * weights  # (T, n)
    ata = np.einsum("tpni,tpnj->tpij", a, a)
    atb = np.einsum("tpni,tn->tpi", a, b)
    bb = np.einsum("tn,tn->t", b, b)[:, None]
    if force_ticks is not None and force_weights is not None:
        w2 = force_weights**2
        ata = ata + np.diag(w2)[None, None]
        atb = atb + (force_ticks * w2)[:, None, :]
        bb = bb + np.einsum("ti,ti->t", force_ticks * force_weights, force_ticks * force_weights)[:, None]
    scale = np.maximum(np.einsum("tpii->tp", ata), 1e-300)
    f = np.linalg.solve(ata + 1e-12 * scale[..., None, None] * np.eye(3), atb[..., None])[..., 0]
    chi2 = np.maximum(bb - np.einsum("tpi,tpi->tp", atb, f), 0.0)
    return chi2.mean(axis=0), f


# ----------------------------------------------------------------------------------------- local fit
@dataclass(frozen=True)
class PointFit:
    """A contact fitted over the window.

    Attributes
    ----------
    link : int
    local : numpy.ndarray, shape (3,)
        The point, link frame, m.
    normal : numpy.ndarray, shape (3,)
        Outward normal of the nearest surface face, link frame.
    offset_m : float
        Signed distance of the point from the model's mesh (positive outside), m.
    forces : numpy.ndarray, shape (T, 3)
        Force at each tick, world frame, N.
    chi2 : float
        Mean over the ticks of the squared weighted misfit (the surface prior not included).
    cost : float
        What the fit minimized: the summed squared misfit plus the surface prior's term.
    chi2_on_mesh : float or None
        The same misfit with the point held on the mesh (its nearest mesh point), or None when not computed.
    dof : float
        Mean over the ticks of the equations the force leaves to the misfit (equations minus the rank of the
        tick's force system): what noise alone adds to ``chi2`` on average, in its units.
    """

    link: int
    local: np.ndarray
    normal: np.ndarray
    offset_m: float
    forces: np.ndarray
    chi2: float
    cost: float
    chi2_on_mesh: float | None = None
    dof: float = 0.0

    @property
    def excess(self) -> float:
        """``chi2`` beyond what noise alone gives (``chi2 - dof``): comparable between points whose forces fit
        different numbers of equations (a link with fewer joints upstream fits fewer)."""
        return self.chi2 - self.dof

    @property
    def misfit(self) -> float:
        """Rms misfit per equation left to it, in units of the residual's error."""
        return math.sqrt(self.chi2 / max(self.dof, 1.0))

    def world(self, kin: Kinematics, tick: int) -> np.ndarray:
        """The point in the world frame at one tick."""
        return kin.origin[tick] + kin.rot[tick] @ self.local

    def pushes(self, kin: Kinematics, mu: float, slack_deg: float = 10.0) -> bool:
        """Whether the median force lies in the friction cone (coefficient ``mu``, plus ``slack_deg``) about the
        inward normal: a contact pushes, it does not pull."""
        force = np.median(self.forces, axis=0)
        mag = float(np.linalg.norm(force))
        if mag == 0:
            return False
        inward = -(kin.rot[len(kin.rot) // 2] @ self.normal)
        limit = math.atan(mu) + math.radians(slack_deg)
        return float(force @ inward) / mag >= math.cos(min(limit, math.pi / 2))


@dataclass(frozen=True)
class ForceModel:
    """How each tick's force is constrained beside the joint torques.

    Attributes
    ----------
    measured : numpy.ndarray of shape (T, 3) or None
        A measured force per tick (N) ...
    measured_weights : numpy.ndarray of shape (3,) or None
        ... and 1 / its noise level (1/N).
    direction : numpy.ndarray of shape (3,) or None
        A prior direction (unit, world) ...
    transverse : float
        ... and the standard uncertainty of the force across it, as tan(angle) (relative to |F|).
    """

    measured: np.ndarray | None = None
    measured_weights: np.ndarray | None = None
    direction: np.ndarray | None = None
    transverse: float = 0.0

    @classmethod
    def of(cls, prior: SpatialPrior | None, force_ticks: np.ndarray | None, force_level: np.ndarray | None) -> "ForceModel":
        """From a spatial prior and a measured force (either may be None)."""
        measured = weights = None
        if force_ticks is not None:
            measured = np.asarray(force_ticks, dtype=float)
            level = np.ones(3) if force_level is None else np.maximum(np.asarray(force_level, dtype=float), 1e-3)
            weights = 1.0 / level
        direction, transverse = None, 0.0
        if prior is not None and prior.unit is not None:
            direction = prior.unit
            # a cone's half-angle is a 2-sigma bound on the angle; a known direction is known to KNOWN_DIRECTION_DEG
            transverse = math.tan(math.radians(max(prior.cone_deg / 2.0, KNOWN_DIRECTION_DEG)))
        return cls(measured=measured, measured_weights=weights, direction=direction, transverse=transverse)

    @property
    def empty(self) -> bool:
        return self.measured is None and self.direction is None

    def rows(self, forces: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Extra rows (T, m, 3) and right-hand sides (T, m) of each tick's force system, given the current
        forces (T, 3) (a cone's rows scale with |F|), or None."""
        blocks_a, blocks_b = [], []
        t = forces.shape[0]
        if self.measured is not None and self.measured_weights is not None:
            blocks_a.append(np.broadcast_to(np.diag(self.measured_weights), (t, 3, 3)))
            blocks_b.append(self.measured[:t] * self.measured_weights)
        if self.direction is not None:
            u = self.direction
            helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            e1 = np.cross(u, helper)
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(u, e1)
            mag = np.maximum(np.abs(forces @ u), 1e-6)
            s = (self.transverse * mag)[:, None, None]
            blocks_a.append(np.stack([np.broadcast_to(e1, (t, 3)), np.broadcast_to(e2, (t, 3))], axis=1) / s)
            blocks_b.append(np.zeros((t, 2)))
        if not blocks_a:
            return None
        return np.concatenate(blocks_a, axis=1), np.concatenate(blocks_b, axis=1)


def _tick_solve(kin: Kinematics, local: np.ndarray, tau_ticks: np.ndarray, weights: np.ndarray,
                force_model: ForceModel, forces_guess: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each tick's best force at a fixed point: (forces (T, 3), residuals (T, m), torque rows A_tau (T, n, 3),
    stacked rows A (T, m, 3), the cross-term D (T, n, 3) = d(J_p^T F)/dp_local, weighted)."""
    _, jp = kin.point_jacobians(local[None])
    jp = jp[:, 0]  # (T, 3, n)
    a_tau = np.swapaxes(jp, 1, 2) * weights[None, :, None]
    b_tau = tau_ticks * weights
    forces = forces_guess
    if forces is None and force_model.direction is not None:
        # a cone's rows scale with |F|: start from the best force along the prior direction
        u = force_model.direction
        col = np.einsum("tni,i->tn", a_tau, u)
        forces = (np.einsum("tn,tn->t", col, b_tau) / np.maximum(np.einsum("tn,tn->t", col, col), 1e-300))[:, None] * u
    for _ in range(2 if force_model.direction is not None else 1):  # ... and are solved again with the new |F|
        extra = force_model.rows(forces if forces is not None else np.ones((len(tau_ticks), 3)))
        a = a_tau if extra is None else np.concatenate([a_tau, extra[0]], axis=1)
        b = b_tau if extra is None else np.concatenate([b_tau, extra[1]], axis=1)
        ata = np.einsum("tmi,tmj->tij", a, a)
        scale = np.maximum(np.einsum("tii->t", ata), 1e-300)
        forces = np.linalg.solve(ata + 1e-12 * scale[:, None, None] * np.eye(3), np.einsum("tmi,tm->ti", a, b)[..., None])[..., 0]
    res = b - np.einsum("tmi,ti->tm", a, forces)
    # d tau / d p_local = -J_w^T [F]x R
    d = -np.einsum("tin,tij,tjk->tnk", kin.frame[:, 3:, :], _skew(forces), kin.rot) * weights[None, :, None]
    return forces, res, a_tau, a, d


_EYE3 = np.eye(3)
NEAR_FACES_M = 0.02
"""A fit looks for the nearest mesh point among the faces within twice this of its start while it stays within
this of the start (a point within this of it and of the mesh has its nearest face among them), m."""


def fit_point(kin: Kinematics, surface: Any, local0: np.ndarray, tau_ticks: np.ndarray, weights: np.ndarray,
              tolerance_m: float, force_model: ForceModel | None = None, region: tuple[np.ndarray, float] | None = None,
              iterations: int = 12, on_mesh: bool = True, kernel: bool = True) -> PointFit:
    """Gauss-Newton fit of a contact point on ``kin.link`` over the window, from ``local0``.

    The point moves in 3-D; the model's mesh enters as a prior on its distance d from the mesh,
    (d / (tolerance / 2))^2 (the tolerance a 2-sigma bound).  The forces are eliminated per tick (variable
    projection, Kaufman's Jacobian); Levenberg damping keeps each step downhill.

    Parameters
    ----------
    kin : Kinematics
        The link at the ticks.
    surface : LinkSurface
        Its collision surface (for the nearest mesh point).
    local0 : numpy.ndarray, shape (3,)
        Starting point, link frame.
    tau_ticks : numpy.ndarray, shape (T, n)
    weights : numpy.ndarray, shape (n,)
        1 / noise level per joint.
    tolerance_m : float
        The model surface's stated tolerance, m.
    force_model : ForceModel or None
        Measured forces or a prior direction.
    region : (centre (3,), radius) or None
        A prior region of the link (link frame): a prior of standard deviation radius / 2 about the centre.
    iterations : int
    on_mesh : bool
        Also compute the misfit with the point held on its nearest mesh point (``chi2_on_mesh``).
    kernel : bool
        Joint torques alone and no region: run the whole fit compiled
        (:func:`impactid.identification.window_kernel.fit_point_loop`); False: the same steps here, in numpy
        (the kernel's reference).
    """
    force_model = force_model or ForceModel()
    s_tol = max(tolerance_m / 2.0, 1e-4)
    t_count = len(tau_ticks)
    compiled = force_model.empty
    if compiled and region is None and kernel:
        return _fit_point_compiled(kin, surface, local0, tau_ticks, weights, s_tol, iterations, on_mesh)
    if compiled:
        from impactid.identification.window_kernel import tick_system

        rot_c, frame_c = np.ascontiguousarray(kin.rot), np.ascontiguousarray(kin.frame)
        tau_c, w_c = np.ascontiguousarray(tau_ticks, dtype=float), np.ascontiguousarray(weights, dtype=float)

    def terms(p: np.ndarray, guess: np.ndarray | None) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, float]:
        """Forces (T, 3), summed squared misfit, Gauss-Newton matrix (3, 3) and gradient (3,), dof."""
        if compiled:
            forces, chi, h, g, rank = tick_system(rot_c, frame_c, np.ascontiguousarray(p), tau_c, w_c)
            return forces, float(chi), h, g, len(w_c) - float(rank.sum()) / len(rank)
        forces, res, _, a, d = _tick_solve(kin, p, tau_ticks, weights, force_model, guess)
        # Kaufman: dr/dp = -(I - A A+) [D; 0]
        d_full = np.concatenate([d, np.zeros((t_count, a.shape[1] - d.shape[1], 3))], axis=1)
        ata = np.einsum("tmi,tmj->tij", a, a)
        scale = np.maximum(np.einsum("tii->t", ata), 1e-300)
        gain = np.linalg.solve(ata + 1e-12 * scale[:, None, None] * np.eye(3), np.einsum("tmi,tmj->tij", a, d_full))
        jr = -(d_full - np.einsum("tmi,tij->tmj", a, gain))  # (T, m, 3)
        eig = np.linalg.eigvalsh(ata)
        rank = np.sum(eig > 1e-9 * np.maximum(eig[:, -1:], 1e-300), axis=1)
        return (forces, float(np.sum(res**2)), np.einsum("tmi,tmj->ij", jr, jr), np.einsum("tmi,tm->i", jr, res),
                float(np.mean(a.shape[1] - rank)))

    # the nearest mesh point is sought among the faces near the start (all faces once the point leaves them)
    start = np.asarray(local0, dtype=float)
    reach = NEAR_FACES_M
    index = surface.faces_near(start, 2.0 * reach)
    near = (index, np.ascontiguousarray(surface.vertices[surface.faces[index]], dtype=float)) if index.size else None

    def nearest_on_mesh(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        d = p - start
        found = surface.closest(p, near if near is not None and d @ d < reach * reach else None)
        if near is not None and abs(found[2]) > reach:  # farther than the subset is sure to hold: every face
            found = surface.closest(p)
        return found

    def evaluate(p: np.ndarray, guess: np.ndarray | None) -> tuple[float, float, Any]:
        forces, chi, h, g, dof = terms(p, guess)
        closest, normal, dist = nearest_on_mesh(p)
        prior = (dist / s_tol) ** 2
        if region is not None:
            prior += float(np.sum((p - region[0]) ** 2)) / (region[1] / 2.0) ** 2
        return chi + prior, chi, (forces, h, g, dof, closest, normal, dist)

    p = np.asarray(local0, dtype=float).copy()
    cost, chi, state = evaluate(p, None)
    damping = 1e-3
    for _ in range(iterations):
        forces, h, g, dof, closest, normal, dist = state
        # surface prior: r = dist / s, dr/dp = normal / s (outward normal, signed distance)
        h = h + np.outer(normal, normal) / s_tol**2
        g = g + normal * dist / s_tol**2
        if region is not None:
            s_r = (region[1] / 2.0) ** 2
            h = h + np.eye(3) / s_r
            g = g + (p - region[0]) / s_r
        improved = False
        step = np.zeros(3)
        for _ in range(6):
            try:
                step = -np.linalg.solve(h + damping * (np.trace(h) / 3.0 + 1e-12) * _EYE3, g)
            except np.linalg.LinAlgError:
                break
            cand = p + step
            c_cost, c_chi, c_state = evaluate(cand, forces)
            if c_cost < cost:
                p, cost, chi, state = cand, c_cost, c_chi, c_state
                damping = max(damping / 3.0, 1e-6)
                improved = True
                break
            damping *= 10.0
        if not improved or np.linalg.norm(step) < 1e-6:
            break
    forces, _, _, dof, closest, normal, dist = state
    chi_mesh = None
    if on_mesh:
        _, chi_m, _ = evaluate(closest, forces)
        chi_mesh = chi_m / t_count
    return PointFit(link=kin.link, local=p, normal=np.asarray(normal, dtype=float), offset_m=float(dist),
                    forces=forces, chi2=chi / t_count, cost=cost, chi2_on_mesh=chi_mesh, dof=dof)


def _fit_point_compiled(kin: Kinematics, surface: Any, local0: np.ndarray, tau_ticks: np.ndarray, weights: np.ndarray,
                        s_tol: float, iterations: int, on_mesh: bool) -> PointFit:
    """:func:`fit_point` for joint torques alone and no region prior, in one compiled call."""
    from impactid.identification.window_kernel import fit_point_loop
    from impactid.model.geometry import EDGE_NORMAL_M

    start = np.ascontiguousarray(local0, dtype=float)
    centres, radii = surface.face_bounds
    p, cost, chi, forces, dof, _, normal, dist, chi_mesh = fit_point_loop(
        np.ascontiguousarray(kin.rot), np.ascontiguousarray(kin.frame), np.ascontiguousarray(tau_ticks, dtype=float),
        np.ascontiguousarray(weights, dtype=float), start, surface.triangles, surface.all_faces_index, centres, radii,
        surface.face_normals_c, s_tol, NEAR_FACES_M, EDGE_NORMAL_M, iterations, on_mesh)
    t_count = len(tau_ticks)
    return PointFit(link=kin.link, local=p, normal=normal, offset_m=float(dist), forces=forces, chi2=chi / t_count,
                    cost=float(cost), chi2_on_mesh=chi_mesh / t_count if on_mesh else None, dof=float(dof))


# ---------------------------------------------------------------------------------------- determinability
@dataclass(frozen=True)
class Determinability:
    """Whether a window determines a contact's point and force, and how well.

    Attributes
    ----------
    point_std_m : float
        Standard uncertainty of the point (root of the trace of its covariance, world frame), m; the surface
        prior (tolerance / 2) and any region prior included; inf when the constraints are singular.
    force_std : float
        Standard uncertainty of the force at the window's middle tick, relative to its magnitude.
    conditioning : float
        Inverse condition number of the point's information (the window's stacked constraints with the
        forces eliminated, whitened, priors included): 0 when singular.
    determined : bool
        Both uncertainties within their bounds (and, where the caller looked, no other point explains the window
        as well: the local uncertainties do not see a second solution).
    reason : str
        Why not (empty when determined).
    axis : numpy.ndarray of shape (3,) or None
        The point's least determined direction (link frame, unit): where a second solution would lie.
    """

    point_std_m: float
    force_std: float
    conditioning: float
    determined: bool
    reason: str = ""
    axis: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"determinable": self.determined, "point_std_m": num(self.point_std_m),
                "force_std_rel": num(self.force_std), "conditioning": float(self.conditioning),
                "determinability_reason": self.reason}

    def but(self, reason: str) -> "Determinability":
        """The same uncertainties, not determined for ``reason`` (another point explains the window as well)."""
        return Determinability(point_std_m=self.point_std_m, force_std=self.force_std, conditioning=self.conditioning,
                               determined=False, reason="; ".join(r for r in (self.reason, reason) if r),
                               axis=self.axis)

    def scaled(self, factor: float, max_point_m: float, max_force: float) -> "Determinability":
        """The same constraints with every error level multiplied by ``factor`` (the uncertainties scale with it)."""
        if factor == 1.0 or not math.isfinite(self.point_std_m):
            return self
        point, force = self.point_std_m * factor, self.force_std * factor
        problems = []
        if point > max_point_m:
            problems.append(f"the point's uncertainty {100 * point:.1f} cm > {100 * max_point_m:g} cm")
        if force > max_force:
            problems.append(f"the force's {100 * force:.0f} % > {100 * max_force:g} %")
        return Determinability(point_std_m=point, force_std=force, conditioning=self.conditioning,
                               determined=not problems, reason=" and ".join(problems), axis=self.axis)

    def describe(self) -> str:
        """One phrase for the text output."""
        point = "unbounded" if not math.isfinite(self.point_std_m) else f"+-{1e3 * self.point_std_m:.1f} mm"
        force = "unbounded" if not math.isfinite(self.force_std) else f"+-{100 * self.force_std:.0f} %"
        return f"{'determinable' if self.determined else 'not determinable'} (locally: point {point}, force {force})"


def determinability(kin: Kinematics, local: np.ndarray, normal: np.ndarray, forces: np.ndarray, weights: np.ndarray,
                    tolerance_m: float, max_point_m: float, max_force: float, force_model: ForceModel | None = None,
                    region: tuple[np.ndarray, float] | None = None) -> Determinability:
    """The conditioning of the window's stacked constraints at a contact (see the module docstring).

    Parameters
    ----------
    kin : Kinematics
        The contact's link at the ticks.
    local, normal : numpy.ndarray, shape (3,)
        The contact point and the surface's outward normal there, link frame.
    forces : numpy.ndarray, shape (T, 3)
        The force at each tick, world frame, N.
    weights : numpy.ndarray, shape (n,)
        1 / noise level per joint, 1/(N m).
    tolerance_m : float
        The surface's tolerance (its prior has standard deviation tolerance / 2).
    max_point_m, max_force : float
        Bounds of a determined point (m) and force (relative).
    force_model, region
        Measured forces or a prior direction; a prior region (as in :func:`fit_point`).
    """
    force_model = force_model or ForceModel()
    forces = np.asarray(forces, dtype=float)
    t_count = len(forces)
    s_tol = max(tolerance_m / 2.0, 1e-4)
    _, jp = kin.point_jacobians(np.asarray(local, dtype=float)[None])
    a_tau = np.swapaxes(jp[:, 0], 1, 2) * weights[None, :, None]  # (T, n, 3): d tau / d F, whitened
    d = -np.einsum("tin,tij,tjk->tnk", kin.frame[:, 3:, :], _skew(forces), kin.rot) * weights[None, :, None]
    extra = force_model.rows(forces)
    h_ff = np.einsum("tni,tnj->tij", a_tau, a_tau)
    if extra is not None:
        h_ff = h_ff + np.einsum("tmi,tmj->tij", extra[0], extra[0])
    h_pf = np.einsum("tni,tnj->tij", d, a_tau)  # (T, 3 p, 3 F)
    prior = np.outer(normal, normal) / s_tol**2
    if region is not None:
        prior = prior + np.eye(3) / (region[1] / 2.0) ** 2
    h_pp = np.einsum("tni,tnj->ij", d, d) + prior
    inf = Determinability(point_std_m=math.inf, force_std=math.inf, conditioning=0.0, determined=False,
                          reason="the window's constraints are singular: the torques do not fix the point and force")
    # a tick whose force the torques (and priors) leave free carries no information about the point
    eig_ff = np.linalg.eigvalsh(h_ff)
    if np.any(eig_ff[:, 0] <= 1e-10 * np.maximum(eig_ff[:, -1], 1e-300)):
        return inf
    h_ff_inv = np.linalg.inv(h_ff)
    schur = h_pp - np.einsum("tij,tjk,tlk->il", h_pf, h_ff_inv, h_pf)
    schur = 0.5 * (schur + schur.T)
    eig = np.linalg.eigvalsh(schur)
    conditioning = float(np.sqrt(max(eig[0], 0.0) / eig[-1])) if eig[-1] > 0 else 0.0
    if eig[0] <= 1e-12 * max(eig[-1], 1e-300):
        return inf
    s_inv = np.linalg.inv(schur)
    # white noise (and the priors' own spread): the inverse information
    cov_white = s_inv
    # a bias over the window: one draw per joint, the same at every tick (whitened: unit variance)
    k_mat = np.einsum("tni->in", d) - np.einsum("tij,tjk,tnk->in", h_pf, h_ff_inv, a_tau)  # (3, n)
    gain_p = s_inv @ k_mat
    cov_bias = gain_p @ gain_p.T
    cov_p = cov_white + cov_bias
    mid = t_count // 2
    rot = kin.rot[mid]
    point_std = float(np.sqrt(max(np.trace(rot @ cov_p @ rot.T), 0.0)))
    # the force at the middle tick: dF = H_ff^-1 (A^T e - H_fp dp)
    hi = h_ff_inv[mid]
    cross = hi @ h_pf[mid].T  # (3, 3)
    cov_f_white = hi + cross @ s_inv @ cross.T
    gain_f = hi @ a_tau[mid].T - cross @ gain_p  # (3, n)
    cov_f = cov_f_white + gain_f @ gain_f.T
    magnitude = float(np.linalg.norm(forces[mid]))
    force_std = float(np.sqrt(max(np.trace(cov_f), 0.0))) / max(magnitude, 1e-9)
    problems = []
    if point_std > max_point_m:
        problems.append(f"the point's uncertainty {100 * point_std:.1f} cm > {100 * max_point_m:g} cm")
    if force_std > max_force:
        problems.append(f"the force's {100 * force_std:.0f} % > {100 * max_force:g} %")
    eig_p, vec_p = np.linalg.eigh(0.5 * (cov_p + cov_p.T))
    return Determinability(point_std_m=point_std, force_std=force_std, conditioning=conditioning,
                           determined=not problems, reason=" and ".join(problems), axis=vec_p[:, -1])


def ticks_of(count: int, most: int) -> np.ndarray:
    """Up to ``most`` evenly spread indices of ``count`` rows (0-based, sorted, unique; read-only: the same
    few window lengths recur, and numpy's linspace and unique cost more than the event's arithmetic)."""
    return _ticks_of(int(count), int(most))


@functools.lru_cache(maxsize=4096)
def _ticks_of(count: int, most: int) -> np.ndarray:
    ticks = np.unique(np.linspace(0, count - 1, min(most, count)).round().astype(int))
    ticks.flags.writeable = False
    return ticks


__all__ = ["Determinability", "ForceModel", "Kinematics", "PointFit", "SpatialPrior", "determinability",
           "fit_point", "noise_levels", "scan", "ticks_of"]
