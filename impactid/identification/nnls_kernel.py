"""Compiled exact NNLS for many tiny problems (the particle filter scores every particle every tick).

Same algorithm as :func:`impactid.identification.spatial.nnls_small`'s reference form: every support set of
the r <= 5 columns is solved by its (ridged) normal equations, the feasible solutions are kept and the one
with the smallest residual wins; the NNLS optimum is a feasible unconstrained optimum on its support, so
this is exact.  Compiled, one problem after another, it costs microseconds for a hundred particles
instead of a dozen numpy solves per support set.  :func:`cone_scores` builds each particle's friction-cone
problem (its point Jacobian and the pyramid's rays) in the same loop.
"""

from __future__ import annotations

import numpy as np

from impactid.util.jit import jit


@jit
def _nnls_one(a: np.ndarray, b: np.ndarray, x_out: np.ndarray) -> float:  # pragma: no cover - compiled
    """x_out (r,) >= 0 minimizing ||a x - b|| for a (m, r), b (m,); returns the residual norm."""
    m, r = a.shape
    g = np.empty((r, r))
    rhs = np.empty(r)
    x = np.empty(r)
    idx = np.empty(r, dtype=np.int64)
    res0 = 0.0
    for i in range(m):
        res0 += b[i] * b[i]
    best = np.sqrt(res0)
    for j in range(r):
        x_out[j] = 0.0
    scale = 0.0
    for j in range(r):
        for i in range(m):
            scale += a[i, j] * a[i, j]
    scale = max(scale, 1e-300)
    for mask in range(1, 1 << r):
        k = 0
        for j in range(r):
            if mask & (1 << j):
                idx[k] = j
                k += 1
        for u in range(k):
            s = 0.0
            for i in range(m):
                s += a[i, idx[u]] * b[i]
            rhs[u] = s
            for v in range(k):
                s = 0.0
                for i in range(m):
                    s += a[i, idx[u]] * a[i, idx[v]]
                g[u, v] = s
            g[u, u] += 1e-12 * scale
        # Gaussian elimination with partial pivoting on the k x k system
        for c in range(k):
            piv = c
            for rr in range(c + 1, k):
                if abs(g[rr, c]) > abs(g[piv, c]):
                    piv = rr
            if piv != c:
                for cc in range(k):
                    tmp = g[c, cc]
                    g[c, cc] = g[piv, cc]
                    g[piv, cc] = tmp
                tmp = rhs[c]
                rhs[c] = rhs[piv]
                rhs[piv] = tmp
            d = g[c, c]
            if d == 0.0:
                d = 1e-300
            for rr in range(c + 1, k):
                f = g[rr, c] / d
                for cc in range(c, k):
                    g[rr, cc] -= f * g[c, cc]
                rhs[rr] -= f * rhs[c]
        feasible = True
        for c in range(k - 1, -1, -1):
            s = rhs[c]
            for cc in range(c + 1, k):
                s -= g[c, cc] * x[cc]
            x[c] = s / (g[c, c] if g[c, c] != 0.0 else 1e-300)
            if x[c] < -1e-12:
                feasible = False
        if not feasible:
            continue
        res = 0.0
        for i in range(m):
            e = -b[i]
            for u in range(k):
                e += a[i, idx[u]] * max(x[u], 0.0)
            res += e * e
        res = np.sqrt(res)
        if res < best - 1e-15:
            best = res
            for j in range(r):
                x_out[j] = 0.0
            for u in range(k):
                x_out[idx[u]] = max(x[u], 0.0)
    return best


@jit
def nnls_batch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """x (P, r) >= 0 minimizing ||a[p] x - b[p]|| for a (P, m, r), b (P, m); and the residual norms (P,)."""
    p_count, m, r = a.shape
    best_x = np.zeros((p_count, r))
    best_res = np.empty(p_count)
    for p in range(p_count):
        best_res[p] = _nnls_one(a[p], b[p], best_x[p])
    return best_x, best_res


@jit
def cone_scores(rot: np.ndarray, frame: np.ndarray, local: np.ndarray, normals: np.ndarray, tau: np.ndarray,
                weights: np.ndarray, mu: float) -> tuple:  # pragma: no cover - compiled
    """Each link-frame point's best force in the 4-ray friction pyramid about its inward normal: weighted misfit
    (P,) and force (P, 3, world), for the link's rotation (3, 3) and world-aligned frame Jacobian (6, n)."""
    n = frame.shape[1]
    p_count = local.shape[0]
    res = np.empty(p_count)
    forces = np.zeros((p_count, 3))
    jp = np.empty((3, n))
    rays = np.empty((3, 4))
    a = np.empty((n, 4))
    b = np.empty(n)
    alpha = np.empty(4)
    for j in range(n):
        b[j] = tau[j] * weights[j]
    for p in range(p_count):
        r = np.empty(3)
        inward = np.empty(3)
        for i in range(3):
            r[i] = rot[i, 0] * local[p, 0] + rot[i, 1] * local[p, 1] + rot[i, 2] * local[p, 2]
            inward[i] = -(rot[i, 0] * normals[p, 0] + rot[i, 1] * normals[p, 1] + rot[i, 2] * normals[p, 2])
        for j in range(n):
            wx, wy, wz = frame[3, j], frame[4, j], frame[5, j]
            jp[0, j] = frame[0, j] - (r[1] * wz - r[2] * wy)
            jp[1, j] = frame[1, j] - (r[2] * wx - r[0] * wz)
            jp[2, j] = frame[2, j] - (r[0] * wy - r[1] * wx)
        hx, hy, hz = (1.0, 0.0, 0.0) if abs(inward[0]) < 0.9 else (0.0, 1.0, 0.0)
        t1x = inward[1] * hz - inward[2] * hy
        t1y = inward[2] * hx - inward[0] * hz
        t1z = inward[0] * hy - inward[1] * hx
        norm = np.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
        t1x, t1y, t1z = t1x / norm, t1y / norm, t1z / norm
        t2x = inward[1] * t1z - inward[2] * t1y
        t2y = inward[2] * t1x - inward[0] * t1z
        t2z = inward[0] * t1y - inward[1] * t1x
        for k in range(4):
            sgn = 1.0 if k % 2 == 0 else -1.0
            ex, ey, ez = (t1x, t1y, t1z) if k < 2 else (t2x, t2y, t2z)
            vx, vy, vz = inward[0] + sgn * mu * ex, inward[1] + sgn * mu * ey, inward[2] + sgn * mu * ez
            norm = np.sqrt(vx * vx + vy * vy + vz * vz)
            rays[0, k], rays[1, k], rays[2, k] = vx / norm, vy / norm, vz / norm
        for j in range(n):
            for k in range(4):
                a[j, k] = (jp[0, j] * rays[0, k] + jp[1, j] * rays[1, k] + jp[2, j] * rays[2, k]) * weights[j]
        res[p] = _nnls_one(a, b, alpha)
        for i in range(3):
            forces[p, i] = rays[i, 0] * alpha[0] + rays[i, 1] * alpha[1] + rays[i, 2] * alpha[2] + rays[i, 3] * alpha[3]
    return res, forces
