"""Where and how hard, in 3-D: the line of action and the contact particle filter (n-DoF robots).

A point contact with force F at p on link k gives tau = J_p(q)^T F, zero on the joints past k.  Two
methods recover (p, F) from an event's residual, and the stage picks per event:

**Line of action** (link k with k >= 6 joints upstream; Haddadin et al. 2017, as in
SchapplM/robotics-paper_icra2017).  tau = J_k^T w with w = (f, m) the contact's wrench at link k's
origin (6 unknowns, k equations) gives the wrench; the contact lies on the line
p(s) = (f x m) / |f|^2 + s f, and a pushing force acts where the line enters the surface along f
(the compressive intersection).  Solved per sample of the window in the link's frame, where the point
does not move, then the median.  It is exact on exact data; when J_k is rank-deficient or the line misses
every candidate surface (by more than its spread), the contact particle filter takes over.

**Contact particle filter** (Manuelli & Tedrake 2016; Zurlo 2023's isolation), for every link.
Candidates are drawn once on the collision surfaces of links k..n (area-uniform, with nearest-neighbour
lists).  Each particle is a candidate point; its likelihood at one tick is the fit of the best force in
a friction cone (4 rays about the inward normal, coefficient ``mu``) to the residual,
min_a ||(tau - J_p^T V a) / sigma||, a >= 0 (non-negative least squares, solved exactly for every
particle at once).  The filter initializes from a scan of every candidate at the first tick, then per
tick moves particles to neighbouring candidates, reweights and resamples (systematic; seeded).  As
the arm moves, J_p changes while the point stays fixed on the link: time is what pins the point down.

Statuses, not guesses: a rank-deficient wrench with no CPF answer, a posterior spread above
``max_spread_m``, or a best single-contact misfit above ``max_misfit`` (two contacts cannot be fit by
one) give ``ambiguous`` or ``unidentifiable`` with the reason, never one confident point.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np

from impactid.model.base import RobotModel


@dataclass(frozen=True)
class SpatialConfig:
    """Settings of 3-D localization.

    Parameters
    ----------
    min_conditioning : float
        Smallest inverse condition number of J_k^T (k x 6) for the line of action.
    line_tolerance_m : float
        A line of action that passes farther than this from every candidate surface counts as a miss.
    particles : int
        Particles of the contact particle filter.
    candidates_per_link : int
        Candidate points drawn on each link's surface.
    ticks : int
        Most ticks of the filter per event (the window's samples, evenly thinned).
    mu : float
        Friction coefficient of the cone (4 rays).
    sigma : float
        Measurement noise of the filter, in units of each joint's detection threshold.
    motion_probability : float
        Chance that a particle moves to a neighbouring candidate between ticks.
    max_spread_m : float
        Largest posterior spread (rms distance of the particles from the estimate) of a claimed point, m.
    max_misfit : float
        Largest rms misfit of the best single contact, in units of sigma, before the event counts as
        more than one contact.
    max_force_spread : float
        Largest posterior spread of the force, relative to its magnitude, of a claimed contact.
    check_candidates, check_ticks : int
        Candidates (drawn over every candidate link) and ticks on which the posterior spread is
        checked, beside the particles.
    seed : int
        Seed of the filter's randomness (the same event gives the same answer).
    """

    min_conditioning: float = 1e-3
    line_tolerance_m: float = 0.01
    particles: int = 100
    candidates_per_link: int = 3000
    ticks: int = 40
    mu: float = 1.0
    sigma: float = 0.5
    motion_probability: float = 0.5
    max_spread_m: float = 0.03
    max_misfit: float = 3.0
    max_force_spread: float = 0.1
    check_candidates: int = 600
    check_ticks: int = 12
    seed: int = 0


@dataclass(frozen=True)
class SpatialResult:
    """One event's 3-D answer."""

    status: str
    reason: str
    link: int
    method: str | None
    point: np.ndarray | None = None
    force: np.ndarray | None = None
    spread_m: float | None = None
    misfit: float | None = None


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
    """

    link: int
    rows: np.ndarray
    points: np.ndarray
    directions: np.ndarray
    forces: np.ndarray
    kinematics: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def in_frame(self, rot: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lines in a link's frame, given that link's pose at each row (rot (R, 3, 3), origin (R, 3))."""
        pts = np.einsum("rji,rj->ri", rot, self.points - origin)
        dirs = np.einsum("rji,rj->ri", rot, self.directions)
        return pts, dirs


def line_of_action(
    model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, config: SpatialConfig, max_rows: int = 60
) -> Lines | str:
    """The contact's lines of action from tau = J_k^T w, or why they are not determined.

    The wrench w = (f, m) at link k's origin is solved at up to ``max_rows`` rows of the window (least
    squares, 6 unknowns from k equations); each gives a line (f x m) / |f|^2 + s f.  The contact point
    is fixed on its link while the world-fixed force turns with respect to it as the arm moves, so in
    the contact link's frame every line passes through the contact point.
    """
    if link < 6:
        return f"no line of action: the isolated link {link} has {link} joints upstream, it needs 6"
    rows = np.unique(np.linspace(0, len(q_rows) - 1, min(max_rows, len(q_rows))).round().astype(int))
    frame = model.frame_jacobian(q_rows[rows], link)
    jac = frame[:, :, :link]  # (R, 6, k): tau[:k] = J^T w
    rot, origin = model.link_pose(q_rows[rows], link)
    normal = np.einsum("rim,rjm->rij", jac, jac)
    eig = np.linalg.eigvalsh(normal[:: max(1, len(rows) // 8)])  # the conditioning varies slowly over a window
    cond = float(np.median(np.sqrt(np.maximum(eig[:, 0], 0.0) / np.maximum(eig[:, -1], 1e-300))))
    if cond < config.min_conditioning:
        return f"link {link}'s Jacobian is singular here (1/cond = {cond:.2g}); the wrench is not determined"
    w = np.linalg.solve(normal, np.einsum("rim,rm->ri", jac, tau_rows[rows, :link])[..., None])[..., 0]
    f, m = w[:, :3], w[:, 3:]
    mag2 = np.einsum("ri,ri->r", f, f)
    keep = mag2 > 0
    if not keep.any():
        return "the wrench has no force"
    points = origin[keep] + np.cross(f[keep], m[keep]) / mag2[keep, None]
    return Lines(link=link, rows=rows[keep], points=points, directions=f[keep] / np.sqrt(mag2[keep])[:, None],
                 forces=f[keep], kinematics=(rot[keep], origin[keep], frame[keep]))


def _meeting(pts: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Least-squares meeting point of lines (R, 3) in one frame, their median direction, and whether the
    directions spread enough (about 2 degrees) to fix the point along them."""
    direction = np.median(dirs, axis=0)
    direction /= np.linalg.norm(direction)
    projector = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]
    normal_matrix = projector.sum(axis=0)
    crossing = bool(np.linalg.eigvalsh(normal_matrix)[0] > 1e-3 * len(pts))
    center = np.linalg.lstsq(normal_matrix, np.einsum("rij,rj->i", projector, pts), rcond=1e-6)[0]
    return center, direction, crossing


def _misfit(model: RobotModel, link: int, local: np.ndarray, q_rows: np.ndarray, tau_rows: np.ndarray,
            weights: np.ndarray, kinematics: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
            ) -> tuple[float, np.ndarray]:
    """Rms weighted misfit over the rows of the best force at a fixed point (link frame) on ``link``, using
    every joint, and the median force (world, N).  ``kinematics``: the link's (rotation, origin, frame
    Jacobian) at the rows, when already computed."""
    rot, origin, frame = kinematics if kinematics is not None else (
        *model.link_pose(q_rows, link), model.frame_jacobian(q_rows, link))
    world = origin + np.einsum("rij,j->ri", rot, local)
    r = world - origin
    jac = frame[:, :3, :] - np.cross(r[:, :, None], frame[:, 3:, :], axis=1)  # (R, 3, n): v_o - r x w
    a = np.einsum("rin,n->rni", jac, weights)
    b = tau_rows * weights
    ata = np.einsum("rni,rnj->rij", a, a) + 1e-12 * np.eye(3)
    force = np.linalg.solve(ata, np.einsum("rni,rn->ri", a, b)[..., None])[..., 0]
    res = b - np.einsum("rni,ri->rn", a, force)
    return float(np.sqrt(np.mean(np.einsum("rn,rn->r", res, res)))), np.median(force, axis=0)


def _entry_on(model: RobotModel, lines: Lines, q_rows: np.ndarray, tau_rows: np.ndarray, weights: np.ndarray,
              config: SpatialConfig) -> tuple[int, np.ndarray, float, np.ndarray] | str:
    """The contact on the lines: (link, world point at the middle row, spread of the lines there, force).

    For each link from the isolated one to the last, the lines are expressed in that link's frame; the
    candidates are every point where their central line crosses that link's surface.  Every candidate is scored by
    the misfit of its best force to all joints' residuals (a point on a more distal link explains the
    torques of the joints past the isolated link, a point on it does not), and the best kept.
    """
    surfaces = link_surfaces(model)
    q_sub, tau_sub = q_rows[lines.rows], tau_rows[lines.rows]
    mid = len(lines.rows) // 2
    candidates: list[tuple[float, int, np.ndarray, float, np.ndarray]] = []
    nearest = np.inf
    for link in range(lines.link, model.n_joints + 1):
        surface = surfaces[link - 1]
        if surface is None:
            continue
        if link == lines.link and lines.kinematics is not None:
            rot, origin, frame = lines.kinematics
        else:
            rot, origin = model.link_pose(q_sub, link)
            frame = None
        pts, dirs = lines.in_frame(rot, origin)
        center, u, crossing = _meeting(pts, dirs)
        dist, faces = surface.ray_hits(center - 2.0 * u, u)
        if dist.size == 0:
            nearest = min(nearest, surface.line_distance(center, u))
            continue
        # every crossing of the line with the surface is a candidate; their misfit over the window's rows
        # (which the arm's motion makes differ) decides, and the ambiguity check judges the decision (a
        # link whose collision shape is a union of overlapping pieces has crossings that are neither a clean
        # entry nor a clean exit, so the normals do not decide)
        along = [float(d - 2.0) for d in dist]
        kinematics = (rot, origin, frame if frame is not None else model.frame_jacobian(q_sub, link))
        for a in along:
            local = center + a * u
            rel = local[None, :] - pts
            lateral = rel - np.einsum("ri,ri->r", rel, dirs)[:, None] * dirs
            spread = float(np.sqrt(np.mean(np.einsum("ri,ri->r", lateral, lateral))))
            misfit, force = _misfit(model, link, local, q_sub, tau_sub, weights, kinematics)
            candidates.append((misfit, link, origin[mid] + rot[mid] @ local, spread, force))
    if not candidates:
        return f"the line of action misses the surfaces of links {lines.link}-{model.n_joints} (by {nearest * 1e3:.0f} mm)"
    misfit, link, point, spread, force = min(candidates, key=lambda c: c[0])
    return link, point, spread, force


# ----------------------------------------------------------------------- contact particle filter
def _point_terms(model: RobotModel, q: np.ndarray, link: int, local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points (P, 3), point Jacobians (P, 3, n) and the link's rotation for link-frame points (P, 3)."""
    rot, origin = model.link_pose(q, link)
    jac = model.frame_jacobian(q, link)
    world = origin + local @ rot.T
    r = world - origin
    j_p = jac[None, :3, :] - np.cross(r[:, :, None], jac[None, 3:, :], axis=1)  # J_v - [r]x J_w
    return world, j_p, rot


def _score(model: RobotModel, q: np.ndarray, tau: np.ndarray, link: int, local: np.ndarray, normals: np.ndarray,
           weights: np.ndarray, mu: float, force: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted misfit (P,) and force (P, 3, world) of the best contact force at each link-frame point:
    inside the friction cone about the inward normal (NNLS over its 4 rays), or the measured ``force``."""
    _, j_p, rot = _point_terms(model, q, link, local)
    if force is not None:
        pred = np.einsum("pin,i->pn", j_p, force)
        return np.linalg.norm((tau[None, :] - pred) * weights, axis=1), np.broadcast_to(force, (local.shape[0], 3))
    rays = cone_rays(normals @ rot.T, mu)  # (P, 3, 4) world
    a = np.einsum("pin,pir->pnr", j_p, rays) * weights[None, :, None]
    b = np.ascontiguousarray(np.broadcast_to(tau * weights, (local.shape[0], tau.size)))
    alpha, res = nnls_small(a, b)
    return res, np.einsum("pir,pr->pi", rays, alpha)


def _score_particles(model: RobotModel, q: np.ndarray, tau: np.ndarray, links: list[int], cands: list[Any],
                     index: np.ndarray, which: np.ndarray, weights: np.ndarray, mu: float,
                     force: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    res = np.empty(index.size)
    forces = np.empty((index.size, 3))
    for s, (link, cand) in enumerate(zip(links, cands)):
        sel = np.flatnonzero(which == s)
        if sel.size:
            res[sel], forces[sel] = _score(model, q, tau, link, cand.points[index[sel]], cand.normals[index[sel]],
                                           weights, mu, force)
    return res, forces


def contact_particle_filter(
    model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, scale: np.ndarray, config: SpatialConfig,
    force_rows: np.ndarray | None = None,
) -> SpatialResult:
    """Run the filter over an event's window (see the module docstring).

    Parameters
    ----------
    model : RobotModel
    link : int
        The isolated link: candidates lie on links ``link``..n.
    q_rows, tau_rows : numpy.ndarray, shape (K, n)
        Poses and residual torques of the window.
    scale : numpy.ndarray, shape (n,)
        Per-joint residual scale (the detection thresholds), N m: sigma is in these units.
    force_rows : numpy.ndarray of shape (K, 3) or None
        A measured force (base-wrench residual): the fit then uses it instead of the cone.

    Returns
    -------
    SpatialResult
        The estimate refers to the pose of the window's middle row.
    """
    surfaces_ = link_surfaces(model)
    urdf = getattr(model, "urdf")
    links = [k for k in range(link, model.n_joints + 1) if surfaces_[k - 1] is not None]
    if not links:
        return SpatialResult(status="isolated", reason=f"links {link}-{model.n_joints} have no collision surface",
                             link=link, method=None)
    cands = [_candidates(urdf, k, config.candidates_per_link) for k in links]
    rng = np.random.default_rng([config.seed, link, q_rows.shape[0]])
    weights = 1.0 / (config.sigma * np.maximum(np.asarray(scale, dtype=float), 1e-9))
    k_total = q_rows.shape[0]
    ticks = np.unique(np.linspace(0, k_total - 1, min(config.ticks, k_total)).round().astype(int))

    def force_at(tick: int) -> np.ndarray | None:
        return None if force_rows is None else force_rows[tick]

    # initialization: every candidate, scored at the first tick
    all_which = np.concatenate([np.full(len(c.points), s) for s, c in enumerate(cands)])
    all_index = np.concatenate([np.arange(len(c.points)) for c in cands])
    res0, _ = _score_particles(model, q_rows[ticks[0]], tau_rows[ticks[0]], links, cands, all_index, all_which,
                               weights, config.mu, force_at(ticks[0]))
    loglik0 = -0.5 * res0**2
    prob = np.exp(loglik0 - loglik0.max())
    prob /= prob.sum()
    pick = rng.choice(all_index.size, size=config.particles, p=prob)
    index, which = all_index[pick].copy(), all_which[pick].copy()
    logw = np.zeros(config.particles)
    for tick in ticks[1:]:
        move = rng.random(config.particles) < config.motion_probability
        if move.any():
            neighbours = np.array([cands[s].neighbours[i] for s, i in zip(which[move], index[move])])
            choice = rng.integers(1, neighbours.shape[1], size=neighbours.shape[0])
            index[move] = neighbours[np.arange(neighbours.shape[0]), choice]
        res, _ = _score_particles(model, q_rows[tick], tau_rows[tick], links, cands, index, which, weights,
                                  config.mu, force_at(tick))
        logw += -0.5 * res**2
        w = np.exp(logw - logw.max())
        w /= w.sum()
        if 1.0 / np.sum(w**2) < 0.5 * config.particles:
            positions = (rng.random() + np.arange(config.particles)) / config.particles
            keep = np.minimum(np.searchsorted(np.cumsum(w), positions), config.particles - 1)
            index, which = index[keep], which[keep]
            logw = logw[keep] - logw[keep].max()
    w = np.exp(logw - logw.max())
    w /= w.sum()
    # the estimate: the weighted medoid of the particles at the window's middle pose, refined locally
    mid = k_total // 2
    points = np.empty((config.particles, 3))
    for s, (lk, cand) in enumerate(zip(links, cands)):
        sel = np.flatnonzero(which == s)
        if sel.size:
            points[sel] = _point_terms(model, q_rows[mid], lk, cand.points[index[sel]])[0]
    dist = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    medoid = int(np.argmin(dist @ w))
    spread = float(np.sqrt(w @ dist[medoid] ** 2))
    s_best = int(which[medoid])
    best_link, cand = links[s_best], cands[s_best]
    local, normal = _refine(model, q_rows, tau_rows, ticks, best_link, cand.points[index[medoid]],
                            cand.normals[index[medoid]], cand.spacing, surfaces_[best_link - 1], weights, config,
                            force_rows, rng)
    sq, forces = [], []
    for tick in ticks:
        res, force = _score(model, q_rows[tick], tau_rows[tick], best_link, local[None], normal[None], weights,
                            config.mu, force_at(tick))
        sq.append(res[0] ** 2)
        forces.append(force[0])
    misfit = float(np.sqrt(np.mean(sq)))
    force = np.median(np.array(forces), axis=0)
    point = _point_terms(model, q_rows[mid], best_link, local[None])[0][0]
    # an honest spread: the posterior over the particles and a stratified draw of every candidate,
    # accumulated over the ticks (particles alone collapse onto one cluster after resampling)
    draws = rng.choice(all_index.size, size=min(config.check_candidates, all_index.size), replace=False)
    check_index = np.concatenate([index, all_index[draws]])
    check_which = np.concatenate([which, all_which[draws]])
    check_ticks = ticks[np.unique(np.linspace(0, len(ticks) - 1, min(config.check_ticks, len(ticks))).round().astype(int))]
    total = np.zeros(check_index.size)
    check_forces = np.zeros((check_index.size, 3))
    for tick in check_ticks:
        res, f_tick = _score_particles(model, q_rows[tick], tau_rows[tick], links, cands, check_index, check_which,
                                       weights, config.mu, force_at(tick))
        total += res**2
        check_forces += f_tick / len(check_ticks)
    best_total = sum(_score(model, q_rows[tick], tau_rows[tick], best_link, local[None], normal[None], weights,
                            config.mu, force_at(tick))[0][0] ** 2 for tick in check_ticks)
    post = np.exp(-0.5 * (total - min(best_total, total.min())))
    post /= post.sum()
    check_points = np.empty((check_index.size, 3))
    for s_i, (lk, cd) in enumerate(zip(links, cands)):
        sel = np.flatnonzero(check_which == s_i)
        if sel.size:
            check_points[sel] = _point_terms(model, q_rows[mid], lk, cd.points[check_index[sel]])[0]
    spread = float(np.sqrt(post @ np.sum((check_points - point) ** 2, axis=1)))
    mean_force = np.mean(np.array(forces), axis=0)
    force_spread = float(np.sqrt(post @ np.sum((check_forces - mean_force) ** 2, axis=1)) / max(np.linalg.norm(mean_force), 1e-9))
    local_point, local_force = _laplace(model, q_rows, ticks, best_link, local, normal, np.array(forces), weights)
    # a point on the candidate surfaces cannot be farther from the estimate than the farthest candidate: a
    # local (Laplace) spread beyond that means the residual does not fix the point at all, not 880 m
    extent = float(np.sqrt(np.max(np.sum((check_points - point) ** 2, axis=1))))
    unbounded = local_point > extent
    spread = max(spread, min(local_point, extent))
    force_spread = max(force_spread, local_force)
    if misfit > config.max_misfit:
        return SpatialResult(status="ambiguous", link=best_link, method="cpf", spread_m=spread, misfit=misfit,
                             reason=(f"no single contact explains the residual (best misfit {misfit:.1f} sigma > "
                                     f"{config.max_misfit:g}): more than one contact, or a contact off the model's surfaces"))
    if spread > config.max_spread_m or unbounded:
        detail = (f"the residual does not fix it on the surfaces (spread over every candidate, {spread * 100:.1f} cm)"
                  if unbounded else f"posterior spread {spread * 100:.1f} cm > {config.max_spread_m * 100:g} cm")
        return SpatialResult(status="ambiguous", link=best_link, method="cpf", spread_m=spread, misfit=misfit,
                             force=force, reason=f"the contact point is not determined: {detail}")
    if force_spread > config.max_force_spread:
        return SpatialResult(status="ambiguous", link=best_link, method="cpf", spread_m=spread, misfit=misfit,
                             reason=(f"the force is not determined: posterior spread {100 * force_spread:.0f} % of its "
                                     f"magnitude > {100 * config.max_force_spread:g} % (the contact acts near the joints' axes)"))
    return SpatialResult(status="identified", reason="", link=best_link, method="cpf", point=point, force=force,
                         spread_m=spread, misfit=misfit)


def _laplace(model: RobotModel, q_rows: np.ndarray, ticks: np.ndarray, link: int, local: np.ndarray,
             normal: np.ndarray, forces: np.ndarray, weights: np.ndarray) -> tuple[float, float]:
    """Local (Laplace) uncertainty of a contact: the point's spread on the surface (m) and the force's
    relative spread, from the sensitivity of the weighted residuals to moving the point in its tangent
    plane and to each tick's force (unit noise in the weighted residual)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    info = np.zeros((2, 2))
    blocks = []
    for tick, force in zip(ticks, forces):
        _, j_p, rot = _point_terms(model, q_rows[tick], link, local[None])
        jac = model.frame_jacobian(q_rows[tick], link)
        c = (j_p[0].T * weights[:, None])  # (n, 3): d r / d F
        b = np.column_stack([weights * (jac[3:].T @ np.cross(rot @ e, force)) for e in (e1, e2)])  # (n, 2)
        ctc = c.T @ c + 1e-12 * np.eye(3)
        gain = np.linalg.solve(ctc, c.T @ b)
        info += b.T @ b - b.T @ c @ gain
        blocks.append((ctc, gain))
    try:
        cov_point = np.linalg.inv(info + 1e-18 * np.eye(2))
    except np.linalg.LinAlgError:
        return float("inf"), float("inf")
    point_spread = float(np.sqrt(max(np.trace(cov_point), 0.0)))
    ctc, gain = blocks[len(blocks) // 2]
    cov_force = np.linalg.inv(ctc) + gain @ cov_point @ gain.T
    magnitude = float(np.linalg.norm(forces[len(forces) // 2]))
    return point_spread, float(np.sqrt(max(np.trace(cov_force), 0.0))) / max(magnitude, 1e-9)


def _refine(model: RobotModel, q_rows: np.ndarray, tau_rows: np.ndarray, ticks: np.ndarray, link: int,
            local: np.ndarray, normal: np.ndarray, spacing: float, surface: Any, weights: np.ndarray,
            config: SpatialConfig, force_rows: np.ndarray | None, rng: np.random.Generator,
            count: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """The best point near ``local`` on the link's surface: dense samples on the faces within three candidate
    spacings, scored over every tick (the candidates' spacing bounds the filter's resolution)."""
    tri = surface.vertices[surface.faces]
    centres = tri.mean(axis=1)
    near = np.flatnonzero(np.linalg.norm(centres - local, axis=1) <= 3.0 * max(spacing, 1e-3))
    if near.size == 0:
        return local, normal
    areas = surface.face_areas[near]
    faces = near[rng.choice(near.size, size=count, p=areas / areas.sum())]
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[faces]
    pts = np.vstack([local[None], t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])])
    nrm = np.vstack([normal[None], surface.face_normals[faces]])
    total = np.zeros(len(pts))
    for tick in ticks:
        res, _ = _score(model, q_rows[tick], tau_rows[tick], link, pts, nrm, weights, config.mu,
                        None if force_rows is None else force_rows[tick])
        total += res**2
    best = int(np.argmin(total))
    return pts[best], nrm[best]


# ------------------------------------------------------------------------------------ the choice
AMBIGUITY_TICKS = 12
"""Rows of the window at which a second entry of the line of action is scored."""


LINE_WIDTH_M = 0.015
"""Surface points this close to a claimed line of action are the alternatives it could have entered at."""


def _free_force_misfit(model: RobotModel, q: np.ndarray, tau: np.ndarray, link: int, local: np.ndarray,
                       weights: np.ndarray, force: np.ndarray | None) -> np.ndarray:
    """Squared weighted misfit (P,) of the best unconstrained force (or the measured one) at link-frame points."""
    _, j_p, _ = _point_terms(model, q, link, local)
    a = np.swapaxes(j_p, 1, 2) * weights[None, :, None]  # (P, n, 3)
    b = tau * weights
    if force is None:
        ata = np.einsum("pni,pnj->pij", a, a) + 1e-12 * np.eye(3)
        atb = np.einsum("pni,n->pi", a, b)
        f = np.linalg.solve(ata, atb[..., None])[..., 0]
    else:
        f = np.broadcast_to(force, (local.shape[0], 3))
    res = b[None, :] - np.einsum("pni,pi->pn", a, f)
    return np.einsum("pn,pn->p", res, res)


def _unless_the_line_enters_twice(model: RobotModel, result: SpatialResult, q_rows: np.ndarray, tau_rows: np.ndarray,
                                  scale: np.ndarray, config: SpatialConfig, force_rows: np.ndarray | None) -> SpatialResult:
    """The torques fix the force's line of action, not the point on it: every surface point on the line where
    the force pushes inwards (within the friction cone of its normal) explains them equally at one pose, and
    only the arm's motion over the window can tell them apart.  The link's surface samples within
    :data:`LINE_WIDTH_M` of the claimed line, with such normals and farther than ``max_spread_m`` along it,
    are scored over the window, each with its best force (free: the torques alone must tell the points apart);
    if one fits the torques about as well as the claim (summed squared misfit
    within 2x + 9 s^2 of the claim's, in sigma units, with s^2 the claim's own misfit per equation capped at 1:
    an exact residual is held to its own precision), the point is ``ambiguous``, with the distance in the
    reason.  (Sampling the surface, not ray-casting it, also covers links whose collision shape is a union of
    overlapping pieces.)"""
    if result.point is None or result.force is None or np.linalg.norm(result.force) <= 0:
        return result
    cands = _candidates(getattr(model, "urdf"), result.link, config.candidates_per_link)
    if cands is None:
        return result
    mid = len(q_rows) // 2
    rot, origin = model.link_pose(q_rows[mid], result.link)
    local = rot.T @ (np.asarray(result.point) - origin)
    u = rot.T @ (np.asarray(result.force) / np.linalg.norm(result.force))
    rel = cands.points - local
    along = rel @ u
    lateral = np.linalg.norm(rel - along[:, None] * u, axis=1)
    pushes = cands.normals @ u <= -1.0 / np.sqrt(1.0 + config.mu**2)
    rivals = np.flatnonzero((lateral <= LINE_WIDTH_M) & pushes & (np.abs(along) > config.max_spread_m))
    if rivals.size == 0:
        return result
    weights = 1.0 / (config.sigma * np.maximum(np.asarray(scale, dtype=float), 1e-9))
    ticks = np.unique(np.linspace(0, len(q_rows) - 1, min(AMBIGUITY_TICKS, len(q_rows))).round().astype(int))
    pts = np.vstack([local[None], cands.points[rivals]])
    total = np.zeros(len(pts))
    for tick in ticks:
        total += _free_force_misfit(model, q_rows[tick], tau_rows[tick], result.link, pts, weights,
                                    None if force_rows is None else force_rows[tick])
    rival = 1 + int(np.argmin(total[1:]))
    # noise scale: the claim's own misfit per equation, at most sigma (an exact residual is judged exactly)
    noise2 = min(1.0, float(total[0]) / max(len(ticks) * len(scale) - 5, 1))
    if total[rival] > 2.0 * total[0] + 9.0 * noise2:
        return result
    gap = float(np.linalg.norm(pts[rival] - pts[0]))
    return SpatialResult(
        status="ambiguous", link=result.link, method=result.method, point=None, force=result.force, spread_m=gap,
        reason=(f"the line of action meets link {result.link}'s surface again {100 * gap:.1f} cm away, and that point "
                "explains the torques as well: the contact point is not determined (the force is)"),
        misfit=result.misfit,
    )


def identify(
    model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, force_rows: np.ndarray | None,
    scale: np.ndarray, config: SpatialConfig,
) -> SpatialResult:
    """Locate the contact of one event: the line of action where it is determined, else the particle filter.

    The point refers to the pose of the window's middle row.
    """
    note = ""
    if force_rows is None:
        found = _by_line_of_action(model, link, q_rows, tau_rows, scale, config)
        if isinstance(found, SpatialResult):
            if found.status == "identified":
                return found
            return SpatialResult(status=found.status, reason=found.reason, link=link, method=found.method,
                                 point=found.point, force=found.force, spread_m=found.spread_m)
        note = found
    result = contact_particle_filter(model, link, q_rows, tau_rows, scale, config, force_rows)
    if result.status == "identified" and force_rows is None and link < 6 <= result.link:
        # the filter placed the contact on a link with >= 6 joints upstream (the isolated link was lower: the
        # torques of the joints between were small): there the line of action is exact, so it refines the
        # filter's point when it lands on the same link, near it
        refined = _by_line_of_action(model, result.link, q_rows, tau_rows, scale, config)
        if (isinstance(refined, SpatialResult) and refined.status == "identified" and refined.link == result.link
                and result.point is not None and np.linalg.norm(refined.point - result.point) <= config.max_spread_m):
            return refined
    if result.status == "identified":
        result = _unless_the_line_enters_twice(model, result, q_rows, tau_rows, scale, config, force_rows)
    if result.status != "identified":
        # not confident: the link is the one the torque pattern shows (the last joint above threshold);
        # the filter's best guess, possibly a more distal link, goes into the reason
        guess = f" (the filter's best candidate is on link {result.link})" if result.link != link else ""
        reason = result.reason + guess + (f"; {note}" if note else "")
        return SpatialResult(status=result.status, reason=reason, link=link, method=result.method, point=result.point,
                             force=result.force, spread_m=result.spread_m, misfit=result.misfit)
    return result


def _by_line_of_action(model: RobotModel, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, scale: np.ndarray,
                       config: SpatialConfig) -> SpatialResult | str:
    """The contact from the lines of action of link ``link``'s wrench (a result, possibly ``ambiguous``), or
    why they do not give one (text)."""
    lines = line_of_action(model, link, q_rows, tau_rows, config)
    if isinstance(lines, Lines):
        weights = 1.0 / (config.sigma * np.maximum(np.asarray(scale, dtype=float), 1e-9))
        entry = _entry_on(model, lines, q_rows, tau_rows, weights, config)
        if not isinstance(entry, str) and entry[2] <= config.max_spread_m:
            hit_link, point, spread, force = entry
            rot_mid, origin_mid = model.link_pose(q_rows[lines.rows[len(lines.rows) // 2]], hit_link)
            rot_c, origin_c = model.link_pose(q_rows[len(q_rows) // 2], hit_link)
            point = origin_c + rot_c @ (rot_mid.T @ (point - origin_mid))  # at the window's middle row
            found = SpatialResult(status="identified", reason="", link=hit_link, method="line of action",
                                  point=point, force=np.median(lines.forces, axis=0), spread_m=spread)
            return _unless_the_line_enters_twice(model, found, q_rows, tau_rows, scale, config, None)
        return entry if isinstance(entry, str) else (
            f"the lines of action do not meet on a surface (spread {entry[2] * 100:.1f} cm)")
    return lines
