"""The contact particle filter on the planar arm's links (Manuelli & Tedrake 2016; Zurlo 2023's isolation).

The planar arm's contacts act on the links' axes (the plant's convention: a point at distance d from
the link's joint) and push from either side.  So the candidates are points d on links j..3 (a grid of
:data:`GRID_SPACING_M`), each on both sides, with the force in a friction cone about the inward normal
(two rays, half-angle atan(:data:`PLANAR_MU`)).  A candidate's likelihood at one tick is the fit of the
best force inside its cone to the residual torques, min_a ||(tau - J_c(d)^T V a) / sigma||, a >= 0 (the
two-ray NNLS, exact); the filter initializes from a scan of every candidate at the first tick, then per
tick moves particles to a neighbouring candidate, reweights and resamples (systematic, seeded), as the
3-D filter of :mod:`impactid.identification.spatial` does on surfaces.  The point stays fixed on its link
while the arm moves: time pins it down where one tick cannot (a contact on link 2 gives two equations
for three unknowns per tick).

Statuses, not guesses: a best single-contact misfit above ``max_misfit`` (``more than one contact``), a
posterior spread of the point above ``max_spread_m`` or of the force above :data:`MAX_FORCE_SPREAD` give
``ambiguous`` with the reason.  The settings are :class:`impactid.identification.spatial.SpatialConfig`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from impactid.identification.planar import PlanarResult

GRID_SPACING_M = 0.005
"""Spacing of the candidate points along each link, m."""
PLANAR_MU = 1.5
"""Tangent of the friction cone's half-angle (56 degrees) about each side's inward normal: wider than the
40-140 degrees from the link's axis the benchmark's planar forces are drawn in (50 degrees from the normal)."""


CHECK_TICKS = 12
"""Ticks of the window over which the posterior spread is accumulated (evenly thinned)."""

MAX_FORCE_SPREAD = 0.1
"""Largest posterior spread of the force, relative to its magnitude, of an identified contact."""


def _candidates(lengths: np.ndarray, links: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(link, d, side) of every candidate: links 1-based, d in m, side +1 (pushed from the +normal side,
    the force pointing along -n) or -1."""
    link, d, side = [], [], []
    for j in links:
        grid = np.linspace(0.0, lengths[j - 1], int(round(lengths[j - 1] / GRID_SPACING_M)) + 1)
        for s in (1.0, -1.0):
            link.append(np.full(grid.size, j))
            d.append(grid)
            side.append(np.full(grid.size, s))
    return np.concatenate(link), np.concatenate(d), np.concatenate(side)


def _lever_columns(q: np.ndarray, lengths: np.ndarray, link: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """For candidates (P,) at one pose q (3,): J_c^T as (P, 3, 2) (joint, force component x/z), and each
    candidate link's axis u and normal n (P, 2)."""
    phi = np.cumsum(q)
    normals = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)  # (3, 2)
    axes = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    weighted = lengths[:, None] * normals  # (3, 2)
    jt = np.zeros((link.size, 3, 2))
    for i in range(3):
        # tau_i = F . (sum_{k=i}^{j-1} l_k n_k + d n_j) for i <= j
        for k in range(i, 3):
            jt[:, i] += np.where((k < link - 1)[:, None], weighted[k][None, :], 0.0)
        jt[:, i] += np.where((i <= link - 1)[:, None], d[:, None] * normals[link - 1], 0.0)
    return jt, axes[link - 1], normals[link - 1]


def _score(q: np.ndarray, tau: np.ndarray, lengths: np.ndarray, link: np.ndarray, d: np.ndarray, side: np.ndarray,
           weights: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Weighted misfit (P,) and force (P, 2: Fx, Fz) of the best force in each candidate's cone at one tick."""
    jt, axis, normal = _lever_columns(q, lengths, link, d)
    inward = -side[:, None] * normal
    rays = np.stack([inward + mu * axis, inward - mu * axis], axis=-1)  # (P, 2, 2): component, ray
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    a = np.einsum("pic,pcr->pir", jt, rays) * weights[None, :, None]  # (P, 3, 2)
    b = tau * weights
    best = np.full(link.size, np.linalg.norm(b))
    coef = np.zeros((link.size, 2))
    # one ray at a time
    for r in range(2):
        col = a[:, :, r]
        norm2 = np.einsum("pi,pi->p", col, col)
        x = np.where(norm2 > 0, np.einsum("pi,i->p", col, b) / np.where(norm2 > 0, norm2, 1.0), 0.0)
        x = np.maximum(x, 0.0)
        res = np.linalg.norm(b[None, :] - col * x[:, None], axis=1)
        better = res < best
        best = np.where(better, res, best)
        coef[better] = 0.0
        coef[better, r] = x[better]
    # both rays
    ata = np.einsum("pir,pis->prs", a, a) + 1e-12 * np.eye(2)
    atb = np.einsum("pir,i->pr", a, b)
    x = np.linalg.solve(ata, atb[..., None])[..., 0]
    feasible = np.all(x >= 0.0, axis=1)
    res = np.linalg.norm(b[None, :] - np.einsum("pir,pr->pi", a, x), axis=1)
    better = feasible & (res < best)
    best = np.where(better, res, best)
    coef[better] = x[better]
    return best, np.einsum("pcr,pr->pc", rays, coef)


def _points(model: Any, q: np.ndarray, link: int, d: np.ndarray) -> np.ndarray:
    """World points (P, 3) at distances d (P,) along ``link`` at pose q (3,)."""
    d = np.asarray(d, dtype=float)
    return model.contact_point(np.broadcast_to(q, (d.size, 3)), link, d)


def contact_particle_filter(model: Any, link: int, q_rows: np.ndarray, tau_rows: np.ndarray, scale: np.ndarray,
                            config: Any) -> PlanarResult:
    """Locate a planar contact on links ``link``..3 from an event's window (see the module docstring).

    Parameters
    ----------
    model : Planar3Model
        Its link lengths.
    link : int
        The isolated link.
    q_rows, tau_rows : numpy.ndarray, shape (K, 3)
        Poses (already shifted by the residual's delay) and residual torques of the window.
    scale : numpy.ndarray, shape (3,)
        Per-joint residual scale (the detection thresholds), N m.
    config : SpatialConfig
        Particles, ticks, noise, motion, bounds and seed.

    Returns
    -------
    PlanarResult
        ``method`` ``"cpf"``; the point refers to the window's middle row.
    """
    lengths = np.asarray(model.lengths, dtype=float)
    links = list(range(link, 4))
    cand_link, cand_d, cand_side = _candidates(lengths, links)
    weights = 1.0 / (config.sigma * np.maximum(np.asarray(scale, dtype=float)[:3], 1e-9))
    rng = np.random.default_rng([config.seed, link, q_rows.shape[0], 3])
    k_total = q_rows.shape[0]
    ticks = np.unique(np.linspace(0, k_total - 1, min(config.ticks, k_total)).round().astype(int))
    mu = PLANAR_MU

    def score(tick: int, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _score(q_rows[tick], tau_rows[tick], lengths, cand_link[idx], cand_d[idx], cand_side[idx], weights, mu)

    every = np.arange(cand_link.size)
    res0, _ = score(int(ticks[0]), every)
    prob = np.exp(-0.5 * (res0**2 - (res0**2).min()))
    prob /= prob.sum()
    index = rng.choice(every.size, size=config.particles, p=prob)
    logw = np.zeros(config.particles)
    # neighbours: the next candidate along the same link and side (the grid is contiguous per link and side)
    group = cand_link * 10 + (cand_side > 0)
    for tick in ticks[1:]:
        move = rng.random(config.particles) < config.motion_probability
        if move.any():
            step = rng.choice([-1, 1], size=int(move.sum()))
            target = np.clip(index[move] + step, 0, every.size - 1)
            same = group[target] == group[index[move]]
            index[move] = np.where(same, target, index[move])
        res, _ = score(int(tick), index)
        logw += -0.5 * res**2
        w = np.exp(logw - logw.max())
        w /= w.sum()
        if 1.0 / np.sum(w**2) < 0.5 * config.particles:
            positions = (rng.random() + np.arange(config.particles)) / config.particles
            keep = np.minimum(np.searchsorted(np.cumsum(w), positions), config.particles - 1)
            index, logw = index[keep], logw[keep] - logw[keep].max()
    w = np.exp(logw - logw.max())
    w /= w.sum()
    mid = k_total // 2
    points = np.empty((index.size, 3))
    for s in np.unique(cand_link[index]):
        sel = cand_link[index] == s
        points[sel] = _points(model, q_rows[mid], int(s), cand_d[index[sel]])
    dist = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    medoid = int(index[int(np.argmin(dist @ w))])
    # refine: the grid around the medoid on its link and side, scored over every tick
    near = np.flatnonzero((group == group[medoid]) & (np.abs(cand_d - cand_d[medoid]) <= 3 * GRID_SPACING_M))
    fine_d = np.linspace(cand_d[near].min(), cand_d[near].max(), 4 * near.size + 1)
    fine_link = np.full(fine_d.size, cand_link[medoid])
    fine_side = np.full(fine_d.size, cand_side[medoid])
    total = np.zeros(fine_d.size)
    for tick in ticks:
        res, _ = _score(q_rows[tick], tau_rows[tick], lengths, fine_link, fine_d, fine_side, weights, mu)
        total += res**2
    best = int(np.argmin(total))
    best_link, best_d, best_side = int(fine_link[best]), float(fine_d[best]), float(fine_side[best])
    forces, squares = [], []
    for tick in ticks:
        res, force = _score(q_rows[tick], tau_rows[tick], lengths, np.array([best_link]), np.array([best_d]),
                            np.array([best_side]), weights, mu)
        forces.append(force[0])
        squares.append(res[0] ** 2)
    misfit = float(np.sqrt(np.mean(squares)))
    force2 = np.median(np.array(forces), axis=0)
    force = np.array([force2[0], 0.0, force2[1]])
    point = model.contact_point(q_rows[mid], best_link, best_d)
    # the posterior over every candidate (the point is fixed: the ticks' likelihoods multiply), for the spread
    check = ticks[np.unique(np.linspace(0, len(ticks) - 1, min(CHECK_TICKS, len(ticks))).round().astype(int))]
    total_all = np.zeros(every.size)
    f_all = np.zeros((every.size, 2))
    for tick in check:
        res, f_tick = score(int(tick), every)
        total_all += res**2
        f_all += f_tick / len(check)
    best_total = float(sum(_score(q_rows[t], tau_rows[t], lengths, np.array([best_link]), np.array([best_d]),
                                  np.array([best_side]), weights, mu)[0][0] ** 2 for t in check))
    post = np.exp(-0.5 * (total_all - min(best_total, total_all.min())))
    post /= post.sum()
    every_points = np.empty((every.size, 3))
    for s in links:
        sel = cand_link == s
        every_points[sel] = _points(model, q_rows[mid], s, cand_d[sel])
    spread = float(np.sqrt(post @ np.sum((every_points - point) ** 2, axis=1)))
    f_mean = np.mean(np.array(forces), axis=0)
    force_spread = float(np.sqrt(post @ np.sum((f_all - f_mean) ** 2, axis=1)) / max(np.linalg.norm(f_mean), 1e-9))
    length = float(lengths[best_link - 1])
    common = dict(method="cpf", spread_m=spread, misfit=misfit)
    if misfit > config.max_misfit:
        return PlanarResult(status="ambiguous", force=None, **common,
                            reason=(f"more than one contact: no single contact explains the residual (best misfit "
                                    f"{misfit:.1f} sigma > {config.max_misfit:g})"))
    if spread > config.max_spread_m:
        return PlanarResult(status="ambiguous", force=force, **common,
                            reason=(f"the contact point is not determined: posterior spread {100 * spread:.1f} cm > "
                                    f"{100 * config.max_spread_m:g} cm"))
    if force_spread > MAX_FORCE_SPREAD:
        return PlanarResult(status="ambiguous", force=None, **common,
                            reason=(f"the force is not determined: posterior spread {100 * force_spread:.0f} % of its "
                                    f"magnitude > {100 * MAX_FORCE_SPREAD:g} %"))
    return PlanarResult(status="identified", reason="", force=force, d_c=best_d, d_c_on_link=bool(0 <= best_d <= length),
                        point=point, link=best_link, **common)
