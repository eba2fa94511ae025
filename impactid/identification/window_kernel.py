"""Compiled loops of the window's localization (:mod:`impactid.identification.window`), tested equal to its
numpy forms.

* :func:`scan_points` -- every candidate point of a link scored over a window's ticks (the widest loop:
  thousands of candidates times a few ticks, each a 3-unknown least squares): at each tick the point Jacobian
  J_p = J_v - [R p]x J_w, the weighted normal equations of the force, their solution (Cholesky with a tiny
  ridge) and the squared misfit b'b - (A'b)'F.
* :func:`tick_system` -- one Gauss-Newton step's terms of the point fit (forces eliminated per tick, Kaufman's
  Jacobian), for a fit without extra force rows.
"""

from __future__ import annotations

import numpy as np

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
