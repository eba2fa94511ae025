"""Compiled loops of the window's localization (:mod:`impactid.identification.window`), tested equal to its
numpy forms.

* :func:`scan_points` -- every candidate point of a link scored over a window's ticks (the widest loop:
  thousands of candidates times a few ticks, each a 3-unknown least squares): at each tick the point Jacobian
  J_p = J_v - [R p]x J_w, the weighted normal equations of the force, their solution (Cholesky with a tiny
  ridge) and the squared misfit b'b - (A'b)'F.
* :func:`tick_system` -- one Gauss-Newton step's terms of the point fit (forces eliminated per tick, Kaufman's
  Jacobian), for a fit without extra force rows.
* :func:`fit_point_loop` -- the whole Gauss-Newton fit of a point (its steps, damping, the nearest mesh point at
  each step) in one call, for a fit without extra force rows or a region prior.
"""

from __future__ import annotations

import math

import numpy as np

from impactid.model.mesh_kernel import closest_on_triangles
from impactid.util.jit import jit


@jit
def scan_points(rot: np.ndarray, frame: np.ndarray, local: np.ndarray, tau: np.ndarray, weights: np.ndarray,
                mid: int) -> tuple:  # pragma: no cover - compiled
    """Mean squared misfit (P,) over the ticks and the best force at tick ``mid`` (P, 3).

    rot (T, 3, 3), frame (T, 6, n) world-aligned at the link's origin, local (P, 3) link-frame points,
    tau (T, n) residual, weights (n,) 1 / error level.
    """
    t_count, _, n = frame.shape
    p_count = local.shape[0]
    chi2 = np.zeros(p_count)
    f_mid = np.zeros((p_count, 3))
    a = np.empty((n, 3))
    b = np.empty(n)
    for t in range(t_count):
        bb = 0.0
        for j in range(n):
            b[j] = tau[t, j] * weights[j]
            bb += b[j] * b[j]
        for p in range(p_count):
            rx = rot[t, 0, 0] * local[p, 0] + rot[t, 0, 1] * local[p, 1] + rot[t, 0, 2] * local[p, 2]
            ry = rot[t, 1, 0] * local[p, 0] + rot[t, 1, 1] * local[p, 1] + rot[t, 1, 2] * local[p, 2]
            rz = rot[t, 2, 0] * local[p, 0] + rot[t, 2, 1] * local[p, 1] + rot[t, 2, 2] * local[p, 2]
            for j in range(n):
                wx, wy, wz = frame[t, 3, j], frame[t, 4, j], frame[t, 5, j]
                # J_p = J_v - r x J_w
                a[j, 0] = (frame[t, 0, j] - (ry * wz - rz * wy)) * weights[j]
                a[j, 1] = (frame[t, 1, j] - (rz * wx - rx * wz)) * weights[j]
                a[j, 2] = (frame[t, 2, j] - (rx * wy - ry * wx)) * weights[j]
            g00 = g01 = g02 = g11 = g12 = g22 = 0.0
            h0 = h1 = h2 = 0.0
            for j in range(n):
                g00 += a[j, 0] * a[j, 0]
                g01 += a[j, 0] * a[j, 1]
                g02 += a[j, 0] * a[j, 2]
                g11 += a[j, 1] * a[j, 1]
                g12 += a[j, 1] * a[j, 2]
                g22 += a[j, 2] * a[j, 2]
                h0 += a[j, 0] * b[j]
                h1 += a[j, 1] * b[j]
                h2 += a[j, 2] * b[j]
            ridge = 1e-12 * max(g00 + g11 + g22, 1e-300)
            g00 += ridge
            g11 += ridge
            g22 += ridge
            # Cholesky of the 3 x 3 normal matrix
            l00 = np.sqrt(g00)
            l10 = g01 / l00
            l20 = g02 / l00
            d11 = g11 - l10 * l10
            l11 = np.sqrt(d11 if d11 > 1e-300 else 1e-300)
            l21 = (g12 - l20 * l10) / l11
            d22 = g22 - l20 * l20 - l21 * l21
            l22 = np.sqrt(d22 if d22 > 1e-300 else 1e-300)
            y0 = h0 / l00
            y1 = (h1 - l10 * y0) / l11
            y2 = (h2 - l20 * y0 - l21 * y1) / l22
            f2 = y2 / l22
            f1 = (y1 - l21 * f2) / l11
            f0 = (y0 - l10 * f1 - l20 * f2) / l00
            res = bb - (h0 * f0 + h1 * f1 + h2 * f2)
            chi2[p] += res if res > 0.0 else 0.0
            if t == mid:
                f_mid[p, 0], f_mid[p, 1], f_mid[p, 2] = f0, f1, f2
    for p in range(p_count):
        chi2[p] /= t_count
    return chi2, f_mid


@jit
def _solve3(g: np.ndarray, h: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """out = g^-1 h for a symmetric positive (semi)definite 3 x 3 ``g`` (Cholesky, tiny ridge); h (3, k)."""
    ridge = 1e-12 * max(g[0, 0] + g[1, 1] + g[2, 2], 1e-300)
    l00 = np.sqrt(g[0, 0] + ridge)
    l10 = g[1, 0] / l00
    l20 = g[2, 0] / l00
    d11 = g[1, 1] + ridge - l10 * l10
    l11 = np.sqrt(d11 if d11 > 1e-300 else 1e-300)
    l21 = (g[2, 1] - l20 * l10) / l11
    d22 = g[2, 2] + ridge - l20 * l20 - l21 * l21
    l22 = np.sqrt(d22 if d22 > 1e-300 else 1e-300)
    for c in range(h.shape[1]):
        y0 = h[0, c] / l00
        y1 = (h[1, c] - l10 * y0) / l11
        y2 = (h[2, c] - l20 * y0 - l21 * y1) / l22
        out[2, c] = y2 / l22
        out[1, c] = (y1 - l21 * out[2, c]) / l11
        out[0, c] = (y0 - l10 * out[1, c] - l20 * out[2, c]) / l00


@jit
def tick_system(rot: np.ndarray, frame: np.ndarray, local: np.ndarray, tau: np.ndarray,
                weights: np.ndarray) -> tuple:  # pragma: no cover - compiled
    """At a link-frame point ``local`` (3,): each tick's best force (T, 3), the summed squared misfit, and the
    Gauss-Newton normal matrix (3, 3) and gradient (3,) of the misfit with respect to the point (the forces
    eliminated, Kaufman's approximation), and each tick's rank of the force system (T,).

    rot (T, 3, 3), frame (T, 6, n), tau (T, n), weights (n,).
    """
    t_count, _, n = frame.shape
    forces = np.zeros((t_count, 3))
    rank = np.zeros(t_count, dtype=np.int64)
    hess = np.zeros((3, 3))
    grad = np.zeros(3)
    chi = 0.0
    a = np.empty((n, 3))
    d = np.empty((n, 3))
    b = np.empty(n)
    g = np.empty((3, 3))
    rhs = np.empty((3, 4))
    sol = np.empty((3, 4))
    for t in range(t_count):
        r = np.empty(3)
        for i in range(3):
            r[i] = rot[t, i, 0] * local[0] + rot[t, i, 1] * local[1] + rot[t, i, 2] * local[2]
        for j in range(n):
            wx, wy, wz = frame[t, 3, j], frame[t, 4, j], frame[t, 5, j]
            a[j, 0] = (frame[t, 0, j] - (r[1] * wz - r[2] * wy)) * weights[j]
            a[j, 1] = (frame[t, 1, j] - (r[2] * wx - r[0] * wz)) * weights[j]
            a[j, 2] = (frame[t, 2, j] - (r[0] * wy - r[1] * wx)) * weights[j]
            b[j] = tau[t, j] * weights[j]
        for u in range(3):
            for v in range(3):
                s = 0.0
                for j in range(n):
                    s += a[j, u] * a[j, v]
                g[u, v] = s
            s = 0.0
            for j in range(n):
                s += a[j, u] * b[j]
            rhs[u, 0] = s
        # the force's rank: the normal matrix's eigenvalues against its largest (a Gram determinant test)
        tr = g[0, 0] + g[1, 1] + g[2, 2]
        m2 = g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0] + g[0, 0] * g[2, 2] - g[0, 2] * g[2, 0] + g[1, 1] * g[2, 2] - g[1, 2] * g[2, 1]
        det = (g[0, 0] * (g[1, 1] * g[2, 2] - g[1, 2] * g[2, 1]) - g[0, 1] * (g[1, 0] * g[2, 2] - g[1, 2] * g[2, 0])
               + g[0, 2] * (g[1, 0] * g[2, 1] - g[1, 1] * g[2, 0]))
        if tr <= 1e-300:
            rank[t] = 0
        elif m2 <= 1e-9 * tr * tr:
            rank[t] = 1
        elif det <= 1e-9 * tr * m2:
            rank[t] = 2
        else:
            rank[t] = 3
        _solve3(g, rhs[:, :1], sol[:, :1])
        f0, f1, f2 = sol[0, 0], sol[1, 0], sol[2, 0]
        forces[t, 0], forces[t, 1], forces[t, 2] = f0, f1, f2
        # residual and d(J_p^T F)/dp = -J_w^T [F]x R, weighted
        for j in range(n):
            e = b[j] - (a[j, 0] * f0 + a[j, 1] * f1 + a[j, 2] * f2)
            chi += e * e
            # row j of -J_w^T [F]x R: w_j^T [F]x v = v . (w_j x F), so the row is -(w_j x F)^T R
            wx, wy, wz = frame[t, 3, j], frame[t, 4, j], frame[t, 5, j]
            c0 = wy * f2 - wz * f1
            c1 = wz * f0 - wx * f2
            c2 = wx * f1 - wy * f0
            for k in range(3):
                d[j, k] = -(c0 * rot[t, 0, k] + c1 * rot[t, 1, k] + c2 * rot[t, 2, k]) * weights[j]
        # Kaufman: jr = -(D - A g^-1 A^T D)
        for u in range(3):
            for k in range(3):
                s = 0.0
                for j in range(n):
                    s += a[j, u] * d[j, k]
                rhs[u, k + 1] = s
        _solve3(g, rhs[:, 1:], sol[:, 1:])
        for j in range(n):
            e = b[j] - (a[j, 0] * f0 + a[j, 1] * f1 + a[j, 2] * f2)
            jr0 = -(d[j, 0] - (a[j, 0] * sol[0, 1] + a[j, 1] * sol[1, 1] + a[j, 2] * sol[2, 1]))
            jr1 = -(d[j, 1] - (a[j, 0] * sol[0, 2] + a[j, 1] * sol[1, 2] + a[j, 2] * sol[2, 2]))
            jr2 = -(d[j, 2] - (a[j, 0] * sol[0, 3] + a[j, 1] * sol[1, 3] + a[j, 2] * sol[2, 3]))
            hess[0, 0] += jr0 * jr0
            hess[0, 1] += jr0 * jr1
            hess[0, 2] += jr0 * jr2
            hess[1, 1] += jr1 * jr1
            hess[1, 2] += jr1 * jr2
            hess[2, 2] += jr2 * jr2
            grad[0] += jr0 * e
            grad[1] += jr1 * e
            grad[2] += jr2 * e
    hess[1, 0] = hess[0, 1]
    hess[2, 0] = hess[0, 2]
    hess[2, 1] = hess[1, 2]
    return forces, chi, hess, grad, rank


@jit
def _nearest(tri: np.ndarray, index: np.ndarray, normals: np.ndarray, p: np.ndarray,
             edge_m: float) -> tuple:  # pragma: no cover - compiled
    """:meth:`impactid.model.geometry.LinkSurface.closest` on triangles ``tri`` (K, 3, 3) whose faces are
    ``index`` (K,) of the mesh (face normals ``normals`` (F, 3)): nearest point (3,), normal (3,), signed distance."""
    face, nearest, inside = closest_on_triangles(tri, p)
    face = index[face]
    gx, gy, gz = p[0] - nearest[0], p[1] - nearest[1], p[2] - nearest[2]
    dist = math.sqrt(gx * gx + gy * gy + gz * gz)
    nx, ny, nz = normals[face, 0], normals[face, 1], normals[face, 2]
    side = 1.0 if gx * nx + gy * ny + gz * nz >= 0.0 else -1.0
    normal = np.empty(3)
    if inside or dist < edge_m:
        normal[0], normal[1], normal[2] = nx, ny, nz
    else:
        normal[0], normal[1], normal[2] = side * gx / dist, side * gy / dist, side * gz / dist
    return nearest, normal, side * dist


@jit
def _solve_general3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> bool:  # pragma: no cover - compiled
    """out = a^-1 b for a 3 x 3 ``a`` (Gaussian elimination with partial pivoting, as LAPACK's gesv); False when
    a pivot is exactly zero (what makes numpy's solve raise)."""
    m = np.empty((3, 4))
    for i in range(3):
        for j in range(3):
            m[i, j] = a[i, j]
        m[i, 3] = b[i]
    for c in range(3):
        piv = c
        for r in range(c + 1, 3):
            if abs(m[r, c]) > abs(m[piv, c]):
                piv = r
        if m[piv, c] == 0.0:
            return False
        if piv != c:
            for j in range(4):
                m[c, j], m[piv, j] = m[piv, j], m[c, j]
        for r in range(c + 1, 3):
            f = m[r, c] / m[c, c]
            for j in range(c, 4):
                m[r, j] -= f * m[c, j]
    for i in range(2, -1, -1):
        s = m[i, 3]
        for j in range(i + 1, 3):
            s -= m[i, j] * out[j]
        out[i] = s / m[i, i]
    return True


@jit
def fit_point_loop(rot: np.ndarray, frame: np.ndarray, tau: np.ndarray, weights: np.ndarray, start: np.ndarray,
                   all_tri: np.ndarray, all_index: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                   normals: np.ndarray, s_tol: float, reach: float, edge_m: float, iterations: int,
                   on_mesh: bool) -> tuple:  # pragma: no cover - compiled
    """The Gauss-Newton fit of :func:`impactid.identification.window.fit_point` (joint torques only, no region
    prior) in one compiled call: the same steps, damping and stopping rule, the point's nearest mesh point sought
    among the faces within ``2 reach`` of ``start`` (by their bounding balls: ``centres`` (F, 3), ``radii`` (F,);
    :meth:`impactid.model.geometry.LinkSurface.faces_near`) while it stays within ``reach`` of it, among every
    face otherwise.

    Returns the point (3,), cost, summed squared misfit, forces (T, 3), dof, nearest mesh point (3,), normal
    (3,), signed distance, and the summed squared misfit on the mesh (-1 when not computed).
    """
    t_count = tau.shape[0]
    n = weights.shape[0]
    count = 0
    chosen = np.empty(all_tri.shape[0], dtype=np.int64)
    for f in range(all_tri.shape[0]):
        gx, gy, gz = centres[f, 0] - start[0], centres[f, 1] - start[1], centres[f, 2] - start[2]
        if math.sqrt(gx * gx + gy * gy + gz * gz) - radii[f] <= 2.0 * reach:
            chosen[count] = f
            count += 1
    near_index = chosen[:count].copy()
    near_tri = np.empty((count, 3, 3))
    for c in range(count):
        near_tri[c] = all_tri[near_index[c]]
    has_near = count > 0
    inv_s2 = 1.0 / (s_tol * s_tol)

    def nearest_on_mesh(p):
        dx, dy, dz = p[0] - start[0], p[1] - start[1], p[2] - start[2]
        if has_near and dx * dx + dy * dy + dz * dz < reach * reach:
            closest, normal, dist = _nearest(near_tri, near_index, normals, p, edge_m)
            if abs(dist) > reach:  # farther than the subset is sure to hold: every face
                closest, normal, dist = _nearest(all_tri, all_index, normals, p, edge_m)
        else:
            closest, normal, dist = _nearest(all_tri, all_index, normals, p, edge_m)
        return closest, normal, dist

    p = start.copy()
    forces, chi, h, g, rank = tick_system(rot, frame, p, tau, weights)
    closest, normal, dist = nearest_on_mesh(p)
    cost = chi + (dist / s_tol) ** 2
    damping = 1e-3
    hd = np.empty((3, 3))
    rhs = np.empty(3)
    step = np.zeros(3)
    cand = np.empty(3)
    for _ in range(iterations):
        for i in range(3):
            for j in range(3):
                h[i, j] += normal[i] * normal[j] * inv_s2
            g[i] += normal[i] * dist * inv_s2
        improved = False
        step[:] = 0.0
        for _try in range(6):
            diag = damping * ((h[0, 0] + h[1, 1] + h[2, 2]) / 3.0 + 1e-12)
            for i in range(3):
                for j in range(3):
                    hd[i, j] = h[i, j]
                hd[i, i] += diag
                rhs[i] = -g[i]
            if not _solve_general3(hd, rhs, step):
                break
            for i in range(3):
                cand[i] = p[i] + step[i]
            c_forces, c_chi, c_h, c_g, c_rank = tick_system(rot, frame, cand, tau, weights)
            c_closest, c_normal, c_dist = nearest_on_mesh(cand)
            c_cost = c_chi + (c_dist / s_tol) ** 2
            if c_cost < cost:
                p = cand.copy()
                cost, chi, forces, h, g, rank = c_cost, c_chi, c_forces, c_h, c_g, c_rank
                closest, normal, dist = c_closest, c_normal, c_dist
                damping = max(damping / 3.0, 1e-6)
                improved = True
                break
            damping *= 10.0
        if not improved or math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2) < 1e-6:
            break
    dof = n - float(rank.sum()) / t_count
    chi_mesh = -1.0
    if on_mesh:
        _, chi_mesh, _, _, _ = tick_system(rot, frame, closest, tau, weights)
    return p, cost, chi, forces, dof, closest, normal, dist, chi_mesh


@jit
def wrench_lines(frame: np.ndarray, tau: np.ndarray, origin: np.ndarray, link: int,
                 step: int) -> tuple:  # pragma: no cover - compiled
    """The lines of action of :func:`impactid.identification.spatial.line_of_action` at rows (R,): link k's
    world-aligned frame Jacobians ``frame`` (R, 6, n) (the first ``link`` columns used), the residual ``tau``
    (R, >= link) and the link's origin (R, 3).  Each row's wrench w = (f, m) at the origin solves
    (J J^T) w = J tau; its line passes through origin + f x m / |f|^2 along f.

    Returns the conditioning (median over every ``step``-th row of sqrt(lambda_min / lambda_max) of J J^T),
    the forces (R, 3), the lines' points (R, 3) and unit directions (R, 3), and which rows have a force (R,).
    """
    r_count = frame.shape[0]
    normal = np.empty((r_count, 6, 6))
    rhs = np.empty((r_count, 6))
    for r in range(r_count):
        for i in range(6):
            s = 0.0
            for m in range(link):
                s += frame[r, i, m] * tau[r, m]
            rhs[r, i] = s
            for j in range(i, 6):
                s = 0.0
                for m in range(link):
                    s += frame[r, i, m] * frame[r, j, m]
                normal[r, i, j] = s
                normal[r, j, i] = s
    picks = np.arange(0, r_count, step)
    conds = np.empty(picks.size)
    for c in range(picks.size):
        eig = np.linalg.eigvalsh(normal[picks[c]])
        conds[c] = math.sqrt(max(eig[0], 0.0) / max(eig[5], 1e-300))
    conds.sort()
    mid = conds.size // 2
    cond = conds[mid] if conds.size % 2 else (conds[mid - 1] + conds[mid]) / 2.0
    forces = np.zeros((r_count, 3))
    points = np.zeros((r_count, 3))
    dirs = np.zeros((r_count, 3))
    keep = np.zeros(r_count, dtype=np.bool_)
    if not cond > 0.0:
        return cond, forces, points, dirs, keep
    for r in range(r_count):
        w = np.linalg.solve(normal[r], rhs[r])
        f0, f1, f2, m0, m1, m2 = w[0], w[1], w[2], w[3], w[4], w[5]
        mag2 = f0 * f0 + f1 * f1 + f2 * f2
        if mag2 > 0.0:
            keep[r] = True
            forces[r, 0], forces[r, 1], forces[r, 2] = f0, f1, f2
            points[r, 0] = origin[r, 0] + (f1 * m2 - f2 * m1) / mag2
            points[r, 1] = origin[r, 1] + (f2 * m0 - f0 * m2) / mag2
            points[r, 2] = origin[r, 2] + (f0 * m1 - f1 * m0) / mag2
            mag = math.sqrt(mag2)
            dirs[r, 0], dirs[r, 1], dirs[r, 2] = f0 / mag, f1 / mag, f2 / mag
    return cond, forces, points, dirs, keep


@jit
def meeting_in_frame(rot: np.ndarray, origin: np.ndarray, points: np.ndarray,
                     directions: np.ndarray) -> tuple:  # pragma: no cover - compiled
    """Lines (world points (R, 3), unit directions (R, 3)) in a link's frame (its rotation (R, 3, 3) and origin
    (R, 3) at each line's row), their least-squares meeting point (the minimum-norm solution, rcond 1e-6), their
    median direction (unit) and the rms lateral distance of the lines from the meeting point: what
    :func:`impactid.identification.spatial.line_seeds` asks of each link."""
    r_count = points.shape[0]
    pts = np.empty((r_count, 3))
    dirs = np.empty((r_count, 3))
    for r in range(r_count):
        for i in range(3):
            sp = 0.0
            sd = 0.0
            for j in range(3):
                sp += rot[r, j, i] * (points[r, j] - origin[r, j])
                sd += rot[r, j, i] * directions[r, j]
            pts[r, i] = sp
            dirs[r, i] = sd
    u = np.empty(3)
    mid = r_count // 2
    for i in range(3):
        col = np.sort(dirs[:, i])
        u[i] = col[mid] if r_count % 2 else (col[mid - 1] + col[mid]) / 2.0
    norm = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    for i in range(3):
        u[i] /= norm
    normal = np.zeros((3, 3))
    rhs = np.zeros(3)
    for r in range(r_count):
        for i in range(3):
            s = 0.0
            for j in range(3):
                proj = (1.0 if i == j else 0.0) - dirs[r, i] * dirs[r, j]
                normal[i, j] += proj
                s += proj * pts[r, j]
            rhs[i] += s
    center = np.linalg.lstsq(normal, rhs, rcond=1e-6)[0]
    total = 0.0
    for r in range(r_count):
        rel0, rel1, rel2 = center[0] - pts[r, 0], center[1] - pts[r, 1], center[2] - pts[r, 2]
        along = rel0 * dirs[r, 0] + rel1 * dirs[r, 1] + rel2 * dirs[r, 2]
        l0, l1, l2 = rel0 - along * dirs[r, 0], rel1 - along * dirs[r, 1], rel2 - along * dirs[r, 2]
        total += l0 * l0 + l1 * l1 + l2 * l2
    return center, u, math.sqrt(total / r_count)
