"""Where and how hard, in 3-D: the line of action and the contact particle filter (n-DoF robots).

A point contact with force F at p on link k gives tau = J_p(q)^T F, zero on the joints past k.  The stage
locates every event's contact over its whole window (:mod:`impactid.identification.window` holds the
pieces):

* **Seeds.**  Where the isolated link has k >= 6 joints upstream the residual fixes the link's wrench and
  with it the force's **line of action** (Haddadin et al. 2017): every crossing of the line with a link's
  surface -- or, where the line passes within the surface tolerance of a link without crossing it, its
  nearest approach -- is a seed.  Elsewhere, and beside it, the **contact particle filter** (Manuelli &
  Tedrake 2016): candidates drawn on the surfaces of links k..n are scored over the whole window (the best
  force per tick, summed over the window's ticks), the particles start from that window posterior, move to
  neighbouring candidates between ticks, are reweighted by a friction-cone fit (NNLS) and resampled; the
  best candidates of every link (a few distinct ones each) are seeds too.
* **Fit.**  Each seed is refined in 3-D over the window (the per-tick forces eliminated), with the model's
  surface as a prior of standard deviation tolerance / 2: the stated **surface tolerance** (the robot's,
  unless the config gives one) is how far a real surface (a cover, paint, PyBullet's convex hull with its
  margin) may lie from the model's mesh.  A contact within it is fitted where it is, not refused.
* **Judgement.**  The best fit's misfit is judged against the residual's error over the window (its
  free-motion level, how far a causal residual moves in one delay, and an error proportional to the
  contact's own torque), never against sensor noise alone; a pull (force outside the friction cone) is no
  contact.  Its **determinability** -- the conditioning of the window's stacked constraints at the estimate,
  the uncertainty of the point (the surface tolerance included) and of the force, from the residual's error
  as a bias over the window and as noise -- decides whether the point is claimed.  Another point (on this or
  another link) that explains the window as well makes the point ``ambiguous``; when every point that
  explains it lies on one link the link is still found (``isolated``), and when several links explain it (a
  push through the axes of the joints between them) the reason names them.

Statuses, not guesses: a singular or unobservable case, a misfit no single contact explains, a rival, or an
undetermined point gives ``ambiguous``, ``isolated`` or ``unidentifiable`` with the reason, never one
confident point.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np

from impactid.identification.window import (
    Determinability, ForceModel, Kinematics, PointFit, SpatialPrior, determinability, fit_point, noise_levels, scan,
    ticks_of,
)
from impactid.model.base import RobotModel
from impactid.util.small import cross3, median0

DEFAULT_SURFACE_TOLERANCE_M = 0.005
"""Surface tolerance of a robot whose source states none, m."""


@dataclass(frozen=True)
class SpatialConfig:
    """Settings of 3-D localization.

    Parameters
    ----------
    min_conditioning : float
        Smallest inverse condition number of J_k^T (k x 6) for the line of action.
    surface_tolerance_m : float or None
        How far the real surface may lie from the model's mesh, m (a 2-sigma bound: the surface prior has
        standard deviation tolerance / 2).  None: the robot's stated tolerance
        (:attr:`impactid.robots.RobotSpec.surface_tolerance_m`), else :data:`DEFAULT_SURFACE_TOLERANCE_M`.
    particles : int
        Particles of the contact particle filter.
    candidates_per_link : int
        Candidate points drawn on each link's surface.
    ticks : int
        Most ticks of the window used by the filter, the fit and determinability (evenly thinned).
    scan_ticks : int
        Ticks over which every candidate is scored (the filter's window posterior, and the seeds).
    modes_per_link : int
        Distinct best candidates of each link that are refined.
    mu : float
        Friction coefficient of the cone (4 rays in the filter; the fitted force must lie within it).
    sigma : float
        Without a residual level (``residual_std``), the residual's error per joint in units of its threshold.
    relative_error : float
        Part of the residual's error that grows with the contact's own torque, as a fraction of each joint's
        rms over the window (the model's inertia error times the acceleration the contact causes).
    motion_probability : float
        Chance that a particle moves to a neighbouring candidate between ticks.
    max_spread_m : float
        Largest spread of the lines of action about their meeting point for a line-of-action seed, m.
    max_misfit : float
        Largest rms misfit per joint equation of the best single contact, in units of the residual's error,
        before the event counts as more than one contact (or a contact off the surfaces by more than the
        tolerance).
    determined_point_m : float
        Largest standard uncertainty of a claimed (determined) point, m.
    determined_force : float
        Largest relative standard uncertainty of a claimed (determined) force.
    rival_chi2 : float
        Another contact explains the window as well when its mean squared misfit per tick, beyond what noise
        alone gives, exceeds the best's by at most this (units of the residual's error squared): its torques
        differ from the best's by about two error levels or less.
    error_scale_floor : float
        The stage judges points of one link, and the point's uncertainty, by the error the window shows (its best
        fit's misfit per equation), down to this fraction of the stated level: a free-motion level describes the
        whole motion, and a contact's window is often quieter.
    rival_distance_m : float
        Distinct points: farther apart than this (or two of the claim's standard uncertainties), m.
    seed : int
        Seed of the filter's randomness (the same event gives the same answer).
    """

    min_conditioning: float = 1e-3
    surface_tolerance_m: float | None = None
    particles: int = 100
    candidates_per_link: int = 3000
    ticks: int = 24
    scan_ticks: int = 8
    modes_per_link: int = 3
    mu: float = 1.0
    sigma: float = 0.5
    relative_error: float = 0.05
    motion_probability: float = 0.5
    max_spread_m: float = 0.03
    max_misfit: float = 3.0
    determined_point_m: float = 0.02
    determined_force: float = 0.25
    rival_chi2: float = 4.0
    error_scale_floor: float = 0.3
    rival_distance_m: float = 0.03
    seed: int = 0

    def __post_init__(self) -> None:
        tol = self.surface_tolerance_m
        if tol is not None and not (isinstance(tol, (int, float)) and math.isfinite(tol) and 0 <= tol <= 0.1):
            raise ValueError(f"surface tolerance must be between 0 and 0.1 m, got {tol!r}")


@dataclass(frozen=True)
class SpatialResult:
    """One event's 3-D answer.

    Attributes
    ----------
    status, reason : str
    link : int
        The contact's link (the located one when claimed or when only one link explains the window).
    method : str or None
        ``line of action`` or ``cpf`` (which seed gave the answer).
    point : numpy.ndarray of shape (3,) or None
        World point at the window's middle row, m.
    force : numpy.ndarray of shape (3,) or None
        Median force over the window, world frame, N.
    spread_m : float or None
        The point's standard uncertainty (the surface tolerance included), m.
    misfit : float or None
        Rms misfit per equation left to it (joint equations minus the force's rank) of the best contact, in
        units of the residual's error.
    determinability : Determinability or None
        The window's conditioning at the estimate (the stage's own view).
    offset_m : float or None
        Signed distance of the point from the model's mesh (positive outside), m.
    tolerance_m : float or None
        The surface tolerance used, m.
    links_explaining : tuple of int
        Links on which some point explains the window as well as the best.
    """

    status: str
    reason: str
    link: int
    method: str | None
    point: np.ndarray | None = None
    force: np.ndarray | None = None
    spread_m: float | None = None
    misfit: float | None = None
    determinability: Determinability | None = None
    offset_m: float | None = None
    tolerance_m: float | None = None
    links_explaining: tuple[int, ...] = ()


# ------------------------------------------------------------------------------- geometry access
@functools.lru_cache(maxsize=8)
def _surfaces(urdf: str) -> tuple[Any, ...]:
    from impactid.model.geometry import urdf_surfaces

    return urdf_surfaces(urdf)


@functools.lru_cache(maxsize=64)
def _candidates(urdf: str, link: int, count: int) -> Any:
    from impactid.model.geometry import candidates

    surface = _surfaces(urdf)[link - 1]
    return None if surface is None else candidates(surface, count)


def link_surfaces(model: RobotModel) -> tuple[Any, ...]:
    """The collision surface of each link of ``model`` (None where a link has none)."""
    urdf = getattr(model, "urdf", None)
    if urdf is None:
        raise ValueError(f"{model.robot}: no collision geometry to localize contacts on")
    return _surfaces(urdf)




def surface_tolerance(model: RobotModel, config: SpatialConfig) -> float:
    """The surface tolerance in force: the config's, else the robot's stated one, else the default (m)."""
    if config.surface_tolerance_m is not None:
        return float(config.surface_tolerance_m)
    try:
        from impactid.robots import get_robot

        stated = getattr(get_robot(model.robot), "surface_tolerance_m", None)
    except (ValueError, OSError):
        stated = None
    return float(stated) if stated is not None else DEFAULT_SURFACE_TOLERANCE_M


# ------------------------------------------------------------------------------------ small NNLS
def nnls_small(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact non-negative least squares min ||a x - b||, x >= 0, for many small problems at once.

    a (P, m, r) with r <= 5, b (P, m).  Every support set is solved by its normal equations (with a
    tiny ridge for rank-deficient sets) and the best feasible one kept: the NNLS optimum is a feasible
    unconstrained optimum on its support, so this is exact.  Returns x (P, r) and the residual norms (P,).
    """
    p, m, r = a.shape
    if p >= 8:  # the compiled form of the same enumeration (impactid.identification.nnls_kernel)
        from impactid.identification.nnls_kernel import nnls_batch

        return nnls_batch(np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float))
    best_x = np.zeros((p, r))
    best = np.linalg.norm(b, axis=1)
    ata = np.einsum("pmi,pmj->pij", a, a)
    atb = np.einsum("pmi,pm->pi", a, b)
    scale = np.maximum(np.einsum("pii->p", ata), 1e-300)
    for size in range(1, r + 1):
        for subset in combinations(range(r), size):
            idx = np.array(subset)
            g = ata[:, idx[:, None], idx[None, :]] + (1e-12 * scale)[:, None, None] * np.eye(size)
            x_s = np.linalg.solve(g, atb[:, idx][..., None])[..., 0]
            feasible = np.all(x_s >= -1e-12, axis=1)
            if not feasible.any():
                continue
            res = np.linalg.norm(np.einsum("pmi,pi->pm", a[:, :, idx], x_s) - b, axis=1)
            better = feasible & (res < best - 1e-15)
            if better.any():
                best = np.where(better, res, best)
                full = np.zeros((p, r))
                full[:, idx] = np.maximum(x_s, 0.0)
                best_x = np.where(better[:, None], full, best_x)
    return best_x, best


def cone_rays(normals: np.ndarray, mu: float) -> np.ndarray:
    """Unit rays (P, 3, 4) of a 4-sided friction pyramid about the inward normals -normals (P, 3)."""
    inward = -np.asarray(normals, dtype=float)
    helper = np.where(np.abs(inward[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = np.cross(inward, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(inward, t1)
    rays = np.stack([inward + mu * t1, inward - mu * t1, inward + mu * t2, inward - mu * t2], axis=-1)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


# ----------------------------------------------------------------------------- line of action
@dataclass(frozen=True)
class Lines:
    """The contact's lines of action over an event's window, from the wrench at the isolated link.

    Attributes
    ----------
    link : int
        The isolated link k (the wrench was solved with its Jacobian).
    rows : numpy.ndarray of int, shape (R,)
        Rows of the window the lines belong to.
    points, directions : numpy.ndarray, shape (R, 3)
        World point of each row's line (the one closest to link k's origin) and its unit direction.
    forces : numpy.ndarray, shape (R, 3)
        Each row's force, world frame, N.
    kinematics : tuple or None
        Link k's rotation (R, 3, 3), origin (R, 3) and frame Jacobian (R, 6, n) at those rows (reused).
    poses : numpy.ndarray of shape (R, n) or None
        The joint positions at those rows.
    """

    link: int
    rows: np.ndarray
    points: np.ndarray
    directions: np.ndarray
    forces: np.ndarray
    kinematics: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    poses: np.ndarray | None = None

    def in_frame(self, rot: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lines in a link's frame, given that link's pose at each row (rot (R, 3, 3), origin (R, 3))."""
        pts = np.einsum("rji,rj->ri", rot, self.points - origin)
        dirs = np.einsum("rji,rj->ri", rot, self.directions)
        return pts, dirs


def line_of_action(
    model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, config: SpatialConfig, max_rows: int = 60,
    kinematics: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> Lines | str:
    """The contact's lines of action from tau = J_k^T w, or why they are not determined.

    The wrench w = (f, m) at link k's origin is solved at up to ``max_rows`` rows of the window (least
    squares, 6 unknowns from k equations); each gives a line (f x m) / |f|^2 + s f.  The contact point
    is fixed on its link while the world-fixed force turns with respect to it as the arm moves, so in
    the contact link's frame every line passes through the contact point.  ``kinematics``: the rows (R,) and
    link k's rotation, origin and frame Jacobian there, when already computed.
    """
    if link < 6:
        return f"no line of action: the isolated link {link} has {link} joints upstream, it needs 6"
    if kinematics is not None:
        rows, rot, origin, frame = kinematics
    else:
        rows = np.unique(np.linspace(0, len(q_rows) - 1, min(max_rows, len(q_rows))).round().astype(int))
        frame = model.frame_jacobian(q_rows[rows], link)
        rot, origin = model.link_pose(q_rows[rows], link)
    from impactid.identification.window_kernel import wrench_lines

    # tau[:k] = J^T w with J (6, k) = frame[:, :k] at each row; the conditioning varies slowly over a window: it is
    # judged at every (R // 8)-th row
    cond, f, points, directions, keep = wrench_lines(
        np.ascontiguousarray(frame, dtype=float), np.ascontiguousarray(tau_rows[rows], dtype=float),
        np.ascontiguousarray(origin, dtype=float), link, max(1, len(rows) // 8))
    cond = float(cond)
    if not cond >= config.min_conditioning:
        return f"link {link}'s Jacobian is singular here (1/cond = {cond:.2g}); the wrench is not determined"
    if not keep.any():
        return "the wrench has no force"
    return Lines(link=link, rows=rows[keep], points=points[keep], directions=directions[keep],
                 forces=f[keep], kinematics=(rot[keep], origin[keep], frame[keep]), poses=q_rows[rows[keep]])


def _meeting(pts: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares meeting point of lines (R, 3) in one frame (along them where they are parallel: the
    minimum-norm solution) and their median direction."""
    direction = median0(dirs)
    direction /= np.linalg.norm(direction)
    projector = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]
    normal_matrix = projector.sum(axis=0)
    center = np.linalg.lstsq(normal_matrix, np.einsum("rij,rj->i", projector, pts), rcond=1e-6)[0]
    return center, direction


def line_seeds(model: RobotModel, lines: Lines, tolerance_m: float, config: SpatialConfig,
               poses: Any = None, last_link: int | None = None) -> tuple[list[tuple[int, np.ndarray]], float]:
    """Seeds on the lines of action: (link, link-frame point) for every crossing of the lines' meeting line with
    the surfaces of links ``lines.link``..n (..``last_link`` when given), and, for a link the line passes within
    ``tolerance_m`` of without
    crossing it, its nearest approach.  Also returns how far the line missed the nearest surface (m; 0 when it
    met one).

    In a link's frame the contact point is fixed while the world-fixed force turns with respect to it as the arm
    moves, so on the contact's link every row's line passes through the point; their meeting line is the one
    closest to all of them.  Lines that spread more than ``max_spread_m`` about it (they do not meet: the contact
    is not on this link) give no seed there.
    """
    from impactid.identification.window_kernel import meeting_in_frame

    surfaces = link_surfaces(model)
    seeds: list[tuple[int, np.ndarray]] = []
    nearest = math.inf
    for link in range(lines.link, (model.n_joints if last_link is None else last_link) + 1):
        surface = surfaces[link - 1]
        if surface is None:
            continue
        if link == lines.link and lines.kinematics is not None:
            rot, origin = lines.kinematics[0], lines.kinematics[1]
        elif poses is not None:
            rot, origin = poses(link)
        else:
            rot, origin = model.link_pose(lines.poses, link)
        center, u, spread = meeting_in_frame(np.ascontiguousarray(rot, dtype=float),
                                             np.ascontiguousarray(origin, dtype=float), lines.points, lines.directions)
        if spread > config.max_spread_m:
            continue
        dist, faces = surface.ray_hits(center - 2.0 * u, u)
        if dist.size:
            nearest = 0.0
            # every crossing is a seed (entries and exits alike: the force turns in the link's frame as the link
            # turns, and a mesh with double-sided parts or inner walls has faces of both orientations; the fits'
            # push test decides); coincident faces give one seed
            kept = np.unique(np.round(dist, 6))
            seeds += [(link, center + (float(d) - 2.0) * u) for d in kept]
            continue
        # no crossing: the line's point nearest the surface, if within the tolerance
        rel_v = surface.vertices - center
        along = rel_v @ u
        perp = rel_v - np.outer(along, u)
        i = int(np.argmin(np.einsum("vi,vi->v", perp, perp)))
        approach = center + along[i] * u
        gap = abs(surface.closest(approach)[2])
        nearest = min(nearest, gap)
        if gap <= tolerance_m:
            seeds.append((link, approach))
    return seeds, nearest


# ----------------------------------------------------------------------- contact particle filter
def _point_terms(model: RobotModel, q: np.ndarray, link: int, local: np.ndarray,
                 pose: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points (P, 3), point Jacobians (P, 3, n) and the link's rotation for link-frame points (P, 3); ``pose``:
    the link's rotation, origin and frame Jacobian at ``q`` when already computed."""
    rot, origin, jac = pose if pose is not None else (*model.link_pose(q, link), model.frame_jacobian(q, link))
    world = origin + local @ rot.T
    r = world - origin
    j_p = jac[None, :3, :] - np.cross(r[:, :, None], jac[None, 3:, :], axis=1)  # J_v - [r]x J_w
    return world, j_p, rot


def _score(model: RobotModel, q: np.ndarray, tau: np.ndarray, link: int, local: np.ndarray, normals: np.ndarray,
           weights: np.ndarray, mu: float, force: np.ndarray | None,
           pose: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted misfit (P,) and force (P, 3, world) of the best contact force at each link-frame point:
    inside the friction cone about the inward normal (NNLS over its 4 rays: compiled,
    :func:`impactid.identification.nnls_kernel.cone_scores`; :func:`_score_reference` is its numpy form), or the
    measured ``force``."""
    if force is None:
        from impactid.identification.nnls_kernel import cone_scores

        rot, _, jac = pose if pose is not None else (*model.link_pose(q, link), model.frame_jacobian(q, link))
        return cone_scores(np.ascontiguousarray(rot), np.ascontiguousarray(jac), np.ascontiguousarray(local),
                           np.ascontiguousarray(normals), np.ascontiguousarray(tau, dtype=float),
                           np.ascontiguousarray(weights, dtype=float), float(mu))
    _, j_p, _ = _point_terms(model, q, link, local, pose)
    pred = np.einsum("pin,i->pn", j_p, force)
    return np.linalg.norm((tau[None, :] - pred) * weights, axis=1), np.broadcast_to(force, (local.shape[0], 3))


def _score_reference(model: RobotModel, q: np.ndarray, tau: np.ndarray, link: int, local: np.ndarray,
                     normals: np.ndarray, weights: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_score`'s friction-cone fit in numpy (the compiled kernel's reference)."""
    _, j_p, rot = _point_terms(model, q, link, local)
    rays = cone_rays(normals @ rot.T, mu)  # (P, 3, 4) world
    a = np.einsum("pin,pir->pnr", j_p, rays) * weights[None, :, None]
    b = np.ascontiguousarray(np.broadcast_to(tau * weights, (local.shape[0], tau.size)))
    alpha, res = nnls_small(a, b)
    return res, np.einsum("pir,pr->pi", rays, alpha)


def _score_particles(model: RobotModel, q: np.ndarray, tau: np.ndarray, links: list[int], cands: list[Any],
                     index: np.ndarray, which: np.ndarray, weights: np.ndarray, mu: float,
                     force: np.ndarray | None, poses: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """One tick of the filter's scoring: every particle's cone-fit misfit (P,) and force (P, 3); ``poses``: each
    link's rotation, origin and frame Jacobian at ``q`` when already computed."""
    res = np.empty(index.size)
    forces = np.empty((index.size, 3))
    for s, (link, cand) in enumerate(zip(links, cands)):
        sel = np.flatnonzero(which == s)
        if sel.size:
            res[sel], forces[sel] = _score(model, q, tau, link, cand.points[index[sel]], cand.normals[index[sel]],
                                           weights, mu, force, None if poses is None else poses[link])
    return res, forces


KNOWN_CONE_SLACK_DEG = 10.0
"""A fitted force within this angle of a prior direction counts as along it, degrees."""
SAME_SEED_M = 0.002
"""Seeds on one link closer than this are fitted once, m."""
OFFSET_LIMIT = 1.5
"""A fitted point farther from the mesh than this many surface tolerances is not on the robot's surface (the
surface prior is soft: a contact at the tolerance may fit a little beyond it)."""
PULL_SLACK_DEG = 10.0
"""A fitted force may point this far outward of a surface's tangent plane and still count as pushing, degrees."""
NEAR_NORMALS_M = 0.01
"""The surface normals within this distance of a fitted point (or 1.5 candidate spacings) are the ones its force
may push against: a fit a few millimetres off, near an edge, sees the next face's normal."""


# ------------------------------------------------------------------------------------ the window
class Window:
    """One event's window, prepared for localization: its ticks, the residual's error per joint, the force
    model, the surface tolerance, the candidates and the links' kinematics (computed once, reused).

    Parameters
    ----------
    model : RobotModel
    q_rows, tau_rows : numpy.ndarray, shape (K, n)
        Poses and residual torques of the window's rows.
    force_rows : numpy.ndarray of shape (K, 3) or None
        A measured force (base-wrench residual).
    weights : numpy.ndarray, shape (n,)
        1 / the residual's error per joint over the window, 1/(N m).
    config : SpatialConfig
    prior : SpatialPrior or None
    force_level : numpy.ndarray of shape (3,) or None
        The measured force's error level, N.
    level_known : bool
        Whether ``weights`` come from a stated error level (else from the thresholds: an exact residual is then
        judged by its own precision).
    last_link : int or None
        The last link a contact may lie on (None: the last link of the arm): a residual of the contacts before a
        force/torque sensor has none beyond it.
    """

    def __init__(self, model: RobotModel, q_rows: np.ndarray, tau_rows: np.ndarray, force_rows: np.ndarray | None,
                 weights: np.ndarray, config: SpatialConfig, prior: SpatialPrior | None = None,
                 force_level: np.ndarray | None = None, level_known: bool = True, last_link: int | None = None) -> None:
        self.model = model
        self.last_link = model.n_joints if last_link is None else int(last_link)
        self.q_rows, self.tau_rows = np.asarray(q_rows, dtype=float), np.asarray(tau_rows, dtype=float)
        self.force_rows = None if force_rows is None else np.asarray(force_rows, dtype=float)
        self.weights = np.asarray(weights, dtype=float)
        self.config = config
        self.level_known = level_known
        self.prior = prior or SpatialPrior()
        self.tolerance = surface_tolerance(model, config)
        self.ticks = ticks_of(len(self.q_rows), config.ticks)
        self.scan_ticks = ticks_of(len(self.q_rows), config.scan_ticks)
        self.mid = len(self.q_rows) // 2
        self.surfaces = link_surfaces(model)
        self.urdf = getattr(model, "urdf")
        force_ticks = None if self.force_rows is None else self.force_rows[self.ticks]
        self.force_model = ForceModel.of(self.prior, force_ticks, force_level)
        self._kin: dict[tuple[int, str], Kinematics] = {}

    def kin(self, link: int, which: str = "fit") -> Kinematics:
        """Link ``link`` at the fit's ticks (``"fit"``), the scan's (``"scan"``) or the middle row (``"mid"``)."""
        key = (link, which)
        if key not in self._kin:
            rows = {"fit": self.ticks, "scan": self.scan_ticks, "mid": np.array([self.mid])}[which]
            self._kin[key] = Kinematics.of(self.model, self.q_rows[rows], link)
        return self._kin[key]

    def region(self, link: int) -> tuple[np.ndarray, float] | None:
        """The prior region on ``link`` (centre, radius), or None."""
        if self.prior.region is None or self.prior.link != link:
            return None
        return np.asarray(self.prior.region, dtype=float), float(self.prior.region_radius_m)

    def inside_region(self, fit: PointFit) -> bool:
        """Whether a fit lies where the prior allows (on the prior's link, within its region)."""
        if self.prior.link is not None and fit.link != self.prior.link:
            return False
        region = self.region(fit.link)
        return region is None or float(np.linalg.norm(fit.local - region[0])) <= region[1]

    def links_from(self, link: int) -> list[int]:
        """Candidate links: ``link``..n with a surface (only the prior's link when one is given)."""
        if self.prior.link is not None:
            return [self.prior.link] if self.surfaces[self.prior.link - 1] is not None else []
        return [k for k in range(link, self.last_link + 1) if self.surfaces[k - 1] is not None]

    def candidates(self, link: int) -> Any:
        """The link's candidates (restricted to the prior region, when one is given)."""
        cands = _candidates(self.urdf, link, self.config.candidates_per_link)
        region = self.region(link)
        if region is None or cands is None:
            return cands
        from impactid.model.geometry import Candidates

        keep = np.flatnonzero(np.linalg.norm(cands.points - region[0], axis=1) <= region[1])
        if keep.size == 0:
            return None
        remap = -np.ones(len(cands.points), dtype=np.int64)
        remap[keep] = np.arange(keep.size)
        neighbours = remap[cands.neighbours[keep]]
        neighbours = np.where(neighbours >= 0, neighbours, np.arange(keep.size)[:, None])
        return Candidates(link=link, points=cands.points[keep], normals=cands.normals[keep], neighbours=neighbours,
                          spacing=cands.spacing)

    def scan(self, link: int) -> tuple[Any, np.ndarray, np.ndarray]:
        """Every candidate of ``link`` over the scan's ticks: (candidates, mean chi2 (P,), whether the best force at
        the middle tick does not pull on the candidate's face (P,), and lies within a prior's cone)."""
        cands = self.candidates(link)
        if cands is None:
            return None, np.empty(0), np.empty(0, dtype=bool)
        kin = self.kin(link, "scan")
        mid = len(self.scan_ticks) // 2
        if self.force_rows is None:
            from impactid.identification.window_kernel import scan_points

            chi2, f_mid = scan_points(np.ascontiguousarray(kin.rot), np.ascontiguousarray(kin.frame),
                                      np.ascontiguousarray(cands.points), np.ascontiguousarray(self.tau_rows[self.scan_ticks]),
                                      np.ascontiguousarray(self.weights), mid)
        else:
            chi2, forces = scan(kin, cands.points, self.tau_rows[self.scan_ticks], self.weights,
                                self.force_rows[self.scan_ticks], self.force_model.measured_weights)
            f_mid = forces[mid]
        inward = -(cands.normals @ kin.rot[mid].T)
        mag = np.maximum(np.linalg.norm(f_mid, axis=1), 1e-12)
        pushes = np.einsum("pi,pi->p", f_mid, inward) / mag >= -math.sin(math.radians(PULL_SLACK_DEG))
        if self.prior.unit is not None:  # a prior direction: and within its cone
            cone = math.radians(max(self.prior.cone_deg, KNOWN_CONE_SLACK_DEG))
            pushes = pushes & (f_mid @ self.prior.unit / mag >= math.cos(cone))
        return cands, chi2, pushes

    def fit(self, link: int, local0: np.ndarray) -> PointFit:
        """Refine a seed on ``link`` over the window (:func:`impactid.identification.window.fit_point`)."""
        return fit_point(self.kin(link), self.surfaces[link - 1], local0, self.tau_rows[self.ticks], self.weights,
                         self.tolerance, self.force_model, self.region(link))

    def determinability(self, fit: PointFit) -> Determinability:
        """The stage's own view: the window's conditioning at the fit (the surface prior along its nearest face's
        normal: only its direction matters, not the face's orientation; near an edge the next face's may be the
        nearest, which is the cautious choice)."""
        return determinability(self.kin(fit.link), fit.local, fit.normal, fit.forces, self.weights,
                               self.tolerance,
                               self.config.determined_point_m, self.config.determined_force, self.force_model,
                               self.region(fit.link))

    def world(self, fit: PointFit) -> np.ndarray:
        """The fit's point at the window's middle row, world frame."""
        kin = self.kin(fit.link, "mid")
        return kin.origin[0] + kin.rot[0] @ fit.local

    def contact_normal(self, fit: PointFit, slack_deg: float = PULL_SLACK_DEG) -> tuple[np.ndarray, bool]:
        """The surface normal the fit's force pushes against (link frame), and whether it pushes.

        The normals near the point are its nearest face's and those of the candidates within
        :data:`NEAR_NORMALS_M` or 1.5 candidate spacings (a fit a few millimetres off near an edge; a collision shape made of overlapping pieces, or a thin shell, has faces of either orientation
        near a point); the contact's is the one whose inward direction is closest to the force at the window's
        middle tick.  It pushes when, at some tick, the force has an inward component against one of them (to
        within :data:`PULL_SLACK_DEG`) and, with a prior direction, lies within the prior's cone."""
        force = median0(fit.forces)
        mag = float(np.linalg.norm(force))
        normals = [fit.normal[None]]
        cands = _candidates(self.urdf, fit.link, self.config.candidates_per_link)
        if cands is not None:
            near = np.linalg.norm(cands.points - fit.local, axis=1) <= max(1.5 * cands.spacing, NEAR_NORMALS_M)
            normals.append(cands.normals[near])
        normals_all = np.concatenate(normals)
        kin = self.kin(fit.link)
        if mag == 0:
            return fit.normal, False
        inward = -np.einsum("tij,nj->tni", kin.rot, normals_all)  # (T, N, 3) world, at every tick
        f_unit = fit.forces / np.maximum(np.linalg.norm(fit.forces, axis=1, keepdims=True), 1e-12)
        cosines = np.einsum("tni,ti->tn", inward, f_unit)
        best = int(np.argmax(cosines[len(cosines) // 2]))
        along = True
        if self.prior.unit is not None:
            cone = math.radians(max(self.prior.cone_deg, KNOWN_CONE_SLACK_DEG))
            along = float(force @ self.prior.unit) / mag >= math.cos(cone)
        # a contact cannot pull: the force must have an inward component (to within PULL_SLACK_DEG of the
        # tangent plane) at some tick (a world-fixed force on a turning link leaves any friction cone of the
        # link's normal as the link turns, so the cone itself is no test)
        return normals_all[best], along and bool(cosines.max() >= -math.sin(math.radians(slack_deg)))

    def pushes(self, fit: PointFit, slack_deg: float = PULL_SLACK_DEG) -> bool:
        """Whether the fit's force pushes into the surface (:meth:`contact_normal`)."""
        return self.contact_normal(fit, slack_deg)[1]


def window_modes(win: Window, links: list[int], scans: dict[int, tuple[Any, np.ndarray, np.ndarray]] | None = None
                 ) -> list[tuple[int, np.ndarray]]:
    """Seeds from the window scan: the ``modes_per_link`` best distinct candidates of each link (farther apart
    than ``rival_distance_m``), pushing ones first."""
    seeds: list[tuple[int, np.ndarray]] = []
    for link in links:
        cands, chi2, pushes = scans[link] if scans is not None and link in scans else win.scan(link)
        if cands is None or chi2.size == 0:
            continue
        order = np.argsort(np.where(pushes, chi2, chi2 + 1e12), kind="stable")
        kept: list[np.ndarray] = []
        for i in order[: 200]:
            p = cands.points[i]
            if all(np.linalg.norm(p - k) > win.config.rival_distance_m for k in kept):
                kept.append(p)
                if len(kept) >= win.config.modes_per_link:
                    break
        seeds += [(link, p) for p in kept]
    return seeds


def _cpf_seed(win: Window, links: list[int], scans: dict[int, tuple[Any, np.ndarray, np.ndarray]],
              rng: np.random.Generator) -> tuple[int, np.ndarray] | None:
    """The particle filter over the window: particles drawn from the window scan's posterior, moved, reweighted
    by the friction-cone fit at every tick and resampled; the weighted medoid at the middle row is the seed."""
    config = win.config
    cands = [scans[k][0] for k in links]
    keep = [s for s, c in enumerate(cands) if c is not None]
    if not keep:
        return None
    links = [links[s] for s in keep]
    cands = [cands[s] for s in keep]
    chi2 = np.concatenate([scans[k][1] for k in links])
    pushes = np.concatenate([scans[k][2] for k in links])
    all_which = np.concatenate([np.full(len(c.points), s) for s, c in enumerate(cands)])
    all_index = np.concatenate([np.arange(len(c.points)) for c in cands])
    loglik = -0.5 * len(win.scan_ticks) * np.where(pushes, chi2, chi2 + 1e6)
    prob = np.exp(loglik - loglik.max())
    prob /= prob.sum()
    pick = rng.choice(all_index.size, size=config.particles, p=prob)
    index, which = all_index[pick].copy(), all_which[pick].copy()
    logw = np.zeros(config.particles)
    ticks = win.ticks
    kins = {k: win.kin(k) for k in links}
    for i, tick in enumerate(ticks[1:], start=1):
        move = rng.random(config.particles) < config.motion_probability
        if move.any():
            neighbours = np.array([cands[s].neighbours[i_] for s, i_ in zip(which[move], index[move])])
            choice = rng.integers(1, neighbours.shape[1], size=neighbours.shape[0])
            index[move] = neighbours[np.arange(neighbours.shape[0]), choice]
        force = None if win.force_rows is None else win.force_rows[tick]
        poses = {k: (kin.rot[i], kin.origin[i], kin.frame[i]) for k, kin in kins.items()}
        res, _ = _score_particles(win.model, win.q_rows[tick], win.tau_rows[tick], links, cands, index, which,
                                  win.weights, config.mu, force, poses)
        logw += -0.5 * res**2
        w = np.exp(logw - logw.max())
        w /= w.sum()
        if 1.0 / np.sum(w**2) < 0.5 * config.particles:
            positions = (rng.random() + np.arange(config.particles)) / config.particles
            chosen = np.minimum(np.searchsorted(np.cumsum(w), positions), config.particles - 1)
            index, which = index[chosen], which[chosen]
            logw = logw[chosen] - logw[chosen].max()
    w = np.exp(logw - logw.max())
    w /= w.sum()
    points = np.empty((config.particles, 3))
    for s, (lk, cand) in enumerate(zip(links, cands)):
        sel = np.flatnonzero(which == s)
        if sel.size:
            kin = win.kin(lk, "mid")
            points[sel] = kin.origin[0] + cand.points[index[sel]] @ kin.rot[0].T
    dist = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    medoid = int(np.argmin(dist @ w))
    s_best = int(which[medoid])
    return links[s_best], cands[s_best].points[index[medoid]]


# ------------------------------------------------------------------------------------ the choice
def _fits(win: Window, seeds: list[tuple[str, int, np.ndarray]]) -> list[tuple[str, PointFit]]:
    """Every seed refined; fits that end within 1 mm of a better one on the same link dropped."""
    out: list[tuple[str, PointFit]] = []
    started: list[tuple[int, np.ndarray]] = []
    for method, link, local in seeds:
        if any(k == link and np.linalg.norm(p - local) < SAME_SEED_M for k, p in started):
            continue  # a coincident shell's crossing, or a mode the filter also found: one fit is enough
        started.append((link, np.asarray(local, dtype=float)))
        fit = win.fit(link, local)
        if not np.all(np.isfinite(fit.local)) or not math.isfinite(fit.cost):
            continue
        same = [i for i, (_, f) in enumerate(out) if f.link == link and np.linalg.norm(f.local - fit.local) < 1e-3]
        if same:
            i = same[0]
            if fit.cost < out[i][1].cost - 1e-9:
                out[i] = (method, fit)
            continue
        out.append((method, fit))
    return out


VALLEY_STEPS = (1.2, 2.0)
"""Along the point's least determined direction, seeds this many ``rival_distance_m`` away on either side (on the
surface) look for a second solution the local uncertainty does not see (a flat valley of the misfit)."""


def valley_seeds(win: Window, fit: PointFit, det: Determinability,
                 steps: tuple[float, ...] = VALLEY_STEPS) -> list[tuple[str, int, np.ndarray]]:
    """Seeds along ``fit``'s least determined direction (see :data:`VALLEY_STEPS`), put on the mesh."""
    if det.axis is None:
        return []
    surface = win.surfaces[fit.link - 1]
    out = []
    for step in steps:
        for sign in (1.0, -1.0):
            probe = fit.local + sign * step * win.config.rival_distance_m * det.axis
            out.append(("cpf", fit.link, surface.closest(probe)[0]))
    return out


def decide(win: Window, fits: list[tuple[str, PointFit]], isolated: int, note: str = "") -> SpatialResult:
    """The event's answer from its refined fits (see the module docstring)."""
    config = win.config
    n = win.last_link
    tol_mm = 1e3 * win.tolerance
    if not fits:
        reason = f"links {isolated}-{n} have no candidate point that explains the residual"
        return SpatialResult(status="isolated", reason=reason + (f"; {note}" if note else ""), link=isolated,
                             method=None, tolerance_m=win.tolerance)
    fits = [(m, f) for m, f in fits if win.inside_region(f)]
    physical = [(m, f) for m, f in fits if win.pushes(f)]
    pool = physical or fits
    order = sorted(pool, key=lambda mf: mf[1].cost)
    method, best = order[0]
    # the window is judged by the error it shows where that is sound: between points of one link (the same
    # equations left to the misfit) and for the point's uncertainty, the error scale is the best fit's own misfit
    # per equation, at most the stated level and at least error_scale_floor of it (the stand-in's, 1e-5, without
    # a stated level: an exact residual is judged by its own precision); between links (a more distal link's
    # force fits more of the noise) the stated level is kept
    floor = config.error_scale_floor if win.level_known else 1e-5
    scale2 = min(1.0, max(best.chi2 / max(best.dof, 1.0), floor**2))

    def as_well(fit: PointFit) -> bool:
        """Whether ``fit`` explains the window about as well as the best (see ``rival_chi2``)."""
        if fit.link == best.link:
            return (fit.chi2 - best.chi2) / scale2 <= config.rival_chi2
        return fit.excess <= best.excess + config.rival_chi2

    misfit = best.misfit
    det = win.determinability(best).scaled(math.sqrt(scale2), config.determined_point_m, config.determined_force)
    if det.determined:  # look along the valley for a second solution the local uncertainty cannot see
        extra = [mf for mf in _fits(win, valley_seeds(win, best, det)) if win.pushes(mf[1]) and win.inside_region(mf[1])]
        pool = pool + extra
        order = sorted(pool, key=lambda mf: mf[1].cost)
    point = win.world(best)
    force = median0(best.forces)
    common = dict(method=method, misfit=misfit, determinability=det, offset_m=best.offset_m,
                  tolerance_m=win.tolerance)
    # links on which some point explains the window as well as the best
    explaining = sorted({f.link for _, f in pool if as_well(f)})
    common["links_explaining"] = tuple(explaining)
    if not physical:
        common["determinability"] = det.but("the best fits pull")
        return SpatialResult(status="ambiguous", link=isolated, point=None, force=None, spread_m=None,
                             reason=("no contact on links "
                                     f"{isolated}-{n} pushes into the surface and explains the residual (the best "
                                     "fits pull)") + (f"; {note}" if note else ""), **common)
    if misfit > config.max_misfit:
        common["determinability"] = det.but("no single contact explains the residual")
        return SpatialResult(status="ambiguous", link=isolated, spread_m=det.point_std_m, **common,
                             reason=(f"no single contact explains the residual (best misfit {misfit:.1f} > "
                                     f"{config.max_misfit:g} times the residual's error, with the surface tolerance "
                                     f"of {tol_mm:.0f} mm): more than one contact, or a contact off the model's "
                                     "surfaces by more than the tolerance") + (f"; {note}" if note else ""))
    if abs(best.offset_m) > OFFSET_LIMIT * win.tolerance + 1e-4:
        side = "outside" if best.offset_m > 0 else "inside"
        common["determinability"] = det.but("the best point lies beyond the surface tolerance")
        return SpatialResult(status="ambiguous", link=isolated, spread_m=det.point_std_m, **common,
                             reason=(f"the contact that explains the residual lies {1e3 * abs(best.offset_m):.0f} mm "
                                     f"{side} link {best.link}'s mesh, beyond the surface tolerance of {tol_mm:.0f} mm: a "
                                     "contact off the model's surfaces, or more than one contact")
                             + (f"; {note}" if note else ""))
    radius = max(config.rival_distance_m, 2.0 * det.point_std_m if math.isfinite(det.point_std_m) else 0.0)
    rivals = [(m, f) for m, f in order[1:] if as_well(f)
              and (f.link != best.link or np.linalg.norm(win.world(f) - point) > radius)]
    # points of the best's own mode that explain the window as well (the line's crossings of a mesh's coincident
    # shells or inner walls, a flat stretch of the valley) spread the point as far as they lie, whatever the local
    # uncertainty at the best says
    spread = max([float(np.linalg.norm(win.world(f) - point)) for _, f in order[1:]
                  if as_well(f) and f.link == best.link and np.linalg.norm(win.world(f) - point) <= radius] + [0.0])
    if math.isfinite(det.point_std_m) and spread > max(det.point_std_m, config.determined_point_m):
        det = det.but(f"points {100 * spread:.1f} cm apart explain the window as well")
        common["determinability"] = det
    link_found = len(explaining) == 1
    link = best.link if link_found else isolated
    where = ("link " + str(explaining[0])) if link_found else ("links " + ", ".join(map(str, explaining)))
    axes = ""
    if not link_found and len(explaining) > 1:
        lo, hi = min(explaining), max(explaining)
        axes = (f" (a push through the axes of joints {lo + 1}-{hi} explains them alike)" if hi > lo + 1 else
                f" (a push through joint {hi}'s axis explains them alike)")
    if rivals:
        _, rival = rivals[0]
        gap = float(np.linalg.norm(win.world(rival) - point))
        common["determinability"] = det.but(f"a point on link {rival.link} {100 * gap:.1f} cm away explains the "
                                            "window as well")
        reason = (f"the contact point is not determined: a point on link {rival.link} {100 * gap:.1f} cm away explains "
                  f"the window as well" + ("" if link_found else f"; {where} explain it{axes}"))
        return SpatialResult(status="isolated" if link_found else "ambiguous", link=link, point=None,
                             force=force if det.force_std <= config.determined_force else None,
                             spread_m=max(gap, det.point_std_m), reason=reason + (f"; {note}" if note else ""),
                             **common)
    if not det.determined:
        reason = f"the window does not determine the contact: {det.reason}"
        return SpatialResult(status="isolated" if link_found else "ambiguous", link=link, point=None,
                             force=force if det.force_std <= config.determined_force else None,
                             spread_m=max(det.point_std_m, spread), reason=reason + (f"; {note}" if note else ""),
                             **common)
    reason = ""
    on_mesh = best.chi2_on_mesh
    if on_mesh is not None and math.sqrt(on_mesh / max(best.dof, 1.0)) > config.max_misfit:
        reason = (f"claimed within the surface tolerance: the point lies {1e3 * abs(best.offset_m):.1f} mm "
                  f"{'outside' if best.offset_m > 0 else 'inside'} link {best.link}'s mesh (tolerance {tol_mm:.0f} mm); "
                  f"on the mesh the misfit would be {math.sqrt(on_mesh / max(best.dof, 1.0)):.1f} > {config.max_misfit:g}")
    return SpatialResult(status="identified", reason=reason, link=best.link, point=point, force=force,
                         spread_m=max(det.point_std_m, spread), **common)


def identify(
    model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, force_rows: np.ndarray | None,
    scale: np.ndarray, config: SpatialConfig, level: np.ndarray | None = None, lag: int = 0,
    prior: SpatialPrior | None = None, force_level: np.ndarray | None = None, last_link: int | None = None,
) -> SpatialResult:
    """Locate the contact of one event (see the module docstring).  The point refers to the pose of the
    window's middle row.

    Parameters
    ----------
    model : RobotModel
    link : int
        The isolated link (the last joint above its threshold): candidates lie on links ``link``..n.
    q_rows, tau_rows : numpy.ndarray, shape (K, n)
        Poses and residual torques of the window's rows (N m).
    force_rows : numpy.ndarray of shape (K, 3) or None
        A measured force (base-wrench residual), N.
    scale : numpy.ndarray, shape (n,)
        Detection thresholds per joint, N m (the error level's stand-in when ``level`` is None).
    config : SpatialConfig
    level : numpy.ndarray of shape (n,) or None
        The residual's free-motion error level per joint (rms), N m.
    lag : int
        Samples a causal residual lags the contact (0 for an offline estimate).
    prior : SpatialPrior or None
        What the caller knows of the contact.
    force_level : numpy.ndarray of shape (3,) or None
        The measured force's error level, N.
    last_link : int or None
        Candidates lie on links ``link``..``last_link`` (None: ..n): the mismatch residual of the contacts before
        a force/torque sensor has none beyond it.
    """
    win = prepare(model, q_rows, tau_rows, force_rows, scale, config, level, lag, prior, force_level, last_link)
    links = win.links_from(link)
    if not links:
        return SpatialResult(status="isolated", reason=f"links {link}-{win.last_link} have no collision surface",
                             link=link, method=None)
    seeds: list[tuple[str, int, np.ndarray]] = []
    note = ""
    if force_rows is None and link >= 6 and win.prior.empty:
        found, note = line_of_action_seeds(win, link)
        seeds += found
    scans = {k: win.scan(k) for k in links}
    rng = np.random.default_rng([config.seed, link, len(win.q_rows)])
    cpf = _cpf_seed(win, links, scans, rng)
    if cpf is not None:
        seeds.append(("cpf", cpf[0], cpf[1]))
    seeds += [("cpf", k, p) for k, p in window_modes(win, links, scans)]
    return decide(win, _fits(win, seeds), link, note)


def line_of_action_seeds(win: Window, link: int) -> tuple[list[tuple[str, int, np.ndarray]], str]:
    """The line of action's seeds for an event isolated on ``link`` (>= 6 joints upstream), or why there are
    none (text; empty when there are seeds)."""
    kin = win.kin(link)
    lines = line_of_action(win.model, link, win.q_rows, win.tau_rows, win.config,
                           kinematics=(win.ticks, kin.rot, kin.origin, kin.frame))
    if not isinstance(lines, Lines):
        return [], lines
    keep = np.searchsorted(win.ticks, lines.rows)  # the lines' rows among the ticks

    def poses(k: int) -> tuple[np.ndarray, np.ndarray]:
        other = win.kin(k)
        return other.rot[keep], other.origin[keep]

    found, missed = line_seeds(win.model, lines, win.tolerance, win.config, poses, win.last_link)
    if found:
        return [("line of action", k, p) for k, p in found], ""
    if math.isfinite(missed):
        return [], (f"the line of action misses the surfaces of links {link}-{win.last_link} by "
                    f"{1e3 * missed:.0f} mm (tolerance {1e3 * win.tolerance:.0f} mm)")
    return [], "the lines of action do not meet on a surface"


def prepare(model: RobotModel, q_rows: np.ndarray, tau_rows: np.ndarray, force_rows: np.ndarray | None,
            scale: np.ndarray, config: SpatialConfig, level: np.ndarray | None = None, lag: int = 0,
            prior: SpatialPrior | None = None, force_level: np.ndarray | None = None,
            last_link: int | None = None) -> Window:
    """The :class:`Window` of an event: the residual's error per joint from ``level`` (else ``sigma`` times the
    thresholds), the lag and the contact's own torque (:func:`impactid.identification.window.noise_levels`);
    candidates on links up to ``last_link`` (None: every link)."""
    scale = np.asarray(scale, dtype=float)
    base = np.asarray(level, dtype=float) if level is not None else config.sigma * np.maximum(scale, 1e-9)
    sigma = noise_levels(tau_rows, base, lag, config.relative_error)
    return Window(model, q_rows, tau_rows, force_rows, 1.0 / sigma, config, prior, force_level,
                  level_known=level is not None, last_link=last_link)


def contact_particle_filter(
    model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, scale: np.ndarray, config: SpatialConfig,
    force_rows: np.ndarray | None = None, level: np.ndarray | None = None, lag: int = 0, last_link: int | None = None,
) -> SpatialResult:
    """The particle filter alone over an event's window (its seed and the window scan's, refined and judged
    as :func:`identify` does, without line-of-action seeds); candidates up to ``last_link`` (None: every link)."""
    win = prepare(model, q_rows, tau_rows, force_rows, scale, config, level, lag, last_link=last_link)
    links = win.links_from(link)
    if not links:
        return SpatialResult(status="isolated", reason=f"links {link}-{win.last_link} have no collision surface",
                             link=link, method=None)
    scans = {k: win.scan(k) for k in links}
    cpf = _cpf_seed(win, links, scans, np.random.default_rng([config.seed, link, len(win.q_rows)]))
    seeds = ([] if cpf is None else [("cpf", cpf[0], cpf[1])]) + [("cpf", k, p) for k, p in window_modes(win, links, scans)]
    return decide(win, _fits(win, seeds), link)


# ------------------------------------------------------------------------------- the bench's view
TRUTH_NOISE_MARGIN = 1.0
"""The bench's view counts a rival whose torques differ from the truth's by up to this many error levels beyond the
stage's own test (rms per tick): the stage sees the difference through the residual's error, which can shrink it by
about two levels (a 2-sigma fluctuation of the bias's projection on it)."""


TRUTH_PULL_SLACK_DEG = 60.0
"""The bench's view takes a rival whose force points up to this far outward of the tangent plane for a push (the
stage's test allows PULL_SLACK_DEG, but it fits the rival's free force to noisy torques: on the Panda a rival that
pulls by 30-60 degrees on the true torques was seen to push on the measured ones), degrees."""
TRUTH_VALLEY_STEPS = (0.7, 1.2, 2.0)
"""The bench's view probes the valley a little nearer the truth than the stage does about its estimate."""


@dataclass(frozen=True)
class TruthView:
    """Whether a window determines a known contact (the benchmark's view, from the log's truth).

    Attributes
    ----------
    determinability : Determinability
        The window's conditioning at the true contact (point, forces, poses), with the stage's error model.
    rival_m : float or None
        Distance of the nearest other point (on any link) that explains the true torques as well, m; None when
        there is none.
    rival_link : int or None
        Its link.
    link_determined : bool
        No point on another link explains the true torques as well.
    rival_chi2 : float
        How well the best distinct other point explains the true torques: its mean squared misfit per tick (beyond
        what noise alone adds, for another link), in units of the residual's error; inf when none was found.
    """

    determinability: Determinability
    rival_m: float | None
    rival_link: int | None
    link_determined: bool
    rival_chi2: float = math.inf

    @property
    def determined(self) -> bool:
        """Point and force determined, and no rival."""
        return self.determinability.determined and self.rival_m is None


def truth_view(model: RobotModel, link: int, local: np.ndarray, q_rows: np.ndarray, force_rows: np.ndarray,
               tau_rows: np.ndarray, level: np.ndarray, lag: int, config: SpatialConfig,
               from_link: int | None = None, error_scale: float = 1.0) -> TruthView:
    """The bench's view of a contact's determinability over a window (see :class:`TruthView`).

    Parameters
    ----------
    model : RobotModel
        The model the stage solves with (its kinematics are the plant's).
    link : int
        The true contact link.
    local : numpy.ndarray, shape (3,)
        The true contact point, link frame.
    q_rows : numpy.ndarray, shape (K, n)
        The poses the window describes.
    force_rows : numpy.ndarray, shape (K, 3)
        The true force at those rows, world frame.
    tau_rows : numpy.ndarray, shape (K, n)
        The true external torques at those rows (noise-free).
    level : numpy.ndarray, shape (n,)
        The residual's free-motion error level the stage uses.
    lag : int
        The residual's lag (samples), for its error model.
    config : SpatialConfig
    from_link : int or None
        Rivals are sought on links ``from_link``..n; None: from the last joint whose true torque exceeds what a
        rival may leave unexplained (``sqrt(rival_chi2) + TRUTH_NOISE_MARGIN`` error levels).
    error_scale : float
        The residual's actual error over the window in units of the error model's (the bench measures it
        against the truth; clipped to ``error_scale_floor``..1 as the stage clips its own estimate): points of the
        true link and the point's uncertainty are judged at that scale, as the stage judges them at its own.
    """
    win = prepare(model, q_rows, tau_rows, None, np.ones(model.n_joints), config, level, lag)
    if from_link is None:
        # a point on link m leaves the torques of joints past m to the residual's error: links before the last
        # joint whose true torque exceeds what a rival may leave unexplained cannot explain it
        bound = math.sqrt(config.rival_chi2) + TRUTH_NOISE_MARGIN
        above = np.flatnonzero(np.sqrt(np.mean(np.asarray(tau_rows) ** 2, axis=0)) * win.weights > bound)
        from_link = int(above[-1]) + 1 if above.size else 1
    surface = win.surfaces[link - 1]
    local = np.asarray(local, dtype=float)
    forces = np.asarray(force_rows, dtype=float)[win.ticks]
    normal = surface.closest(local)[1] if surface is not None else np.array([0.0, 0.0, 1.0])
    truth_fit = PointFit(link=link, local=local, normal=normal, offset_m=0.0, forces=forces, chi2=0.0, cost=0.0)
    kappa = min(1.0, max(float(error_scale), config.error_scale_floor))
    det = determinability(win.kin(link), local, normal, forces, win.weights, win.tolerance, config.determined_point_m,
                          config.determined_force).scaled(kappa, config.determined_point_m, config.determined_force)
    truth = win.kin(link, "mid")
    true_point = truth.origin[0] + truth.rot[0] @ local
    links = win.links_from(max(1, from_link))
    scans = {k: win.scan(k) for k in links}
    seeds = line_of_action_seeds(win, from_link)[0] if from_link >= 6 else []
    if surface is not None:
        seeds += valley_seeds(win, truth_fit, det, TRUTH_VALLEY_STEPS)
    fits = _fits(win, seeds + [("cpf", k, p) for k, p in window_modes(win, links, scans)])
    # the stage's distance less one standard uncertainty: the stage measures it from its own estimate, which sits
    # about that far from the truth (and anywhere in a flat valley of the misfit about it)
    std = det.point_std_m if math.isfinite(det.point_std_m) else 0.0
    radius = max(config.rival_distance_m, 2.0 * std) - std
    # the true contact explains the true torques exactly; another point explains them as well when the stage's
    # test could say so of it on noisy data: its torques differ from the truth's by less than the test's bound
    # (``rival_chi2``; between links, beyond what noise alone adds) plus TRUTH_NOISE_MARGIN error levels
    true_dof = win.fit(link, local).dof if surface is not None else 0.0
    bound = math.sqrt(config.rival_chi2) + TRUTH_NOISE_MARGIN
    rival_m, rival_link, other_link, nearest, spread = None, None, False, math.inf, 0.0
    for _, fit in fits:
        gap = float(np.linalg.norm(win.world(fit) - true_point))
        if not win.pushes(fit, TRUTH_PULL_SLACK_DEG):
            continue
        if fit.link == link and gap <= radius:
            if math.sqrt(max(fit.chi2, 0.0)) / kappa <= bound:
                spread = max(spread, gap)  # the truth's own mode: as far as equally good points lie
            continue
        excess = fit.chi2 / kappa**2 if fit.link == link else fit.excess + true_dof
        nearest = min(nearest, excess)
        if math.sqrt(max(excess, 0.0)) > bound:
            continue
        if fit.link != link:
            other_link = True
        if rival_m is None or gap < rival_m:
            rival_m, rival_link = gap, fit.link
    if math.isfinite(det.point_std_m) and spread > max(det.point_std_m, config.determined_point_m):
        det = det.but(f"points {100 * spread:.1f} cm apart explain the true torques as well")
    return TruthView(determinability=det, rival_m=rival_m, rival_link=rival_link, link_determined=not other_link,
                     rival_chi2=nearest)
