"""Compiled queries on a triangle mesh (the 3-D localization asks them at every step of a fit).

:func:`closest_on_triangles` runs the region tests of
:meth:`impactid.model.geometry.LinkSurface.closest_reference` (Ericson, *Real-Time Collision Detection*,
5.1.5) and :func:`ray_triangles` the Moller-Trumbore test of :meth:`~impactid.model.geometry.LinkSurface.ray_hits`,
one triangle after another: microseconds for a link's mesh instead of the numpy forms' fraction of a millisecond
(which is all call overhead on a few thousand faces).
"""

from __future__ import annotations

import numpy as np

from impactid.util.jit import jit


@jit
def closest_on_triangles(tri: np.ndarray, p: np.ndarray) -> tuple:  # pragma: no cover - compiled
    """Nearest point on triangles ``tri`` (F, 3, 3) to ``p`` (3,): (face index, point (3,), inside the face)."""
    best = np.inf
    best_face = -1
    best_point = np.zeros(3)
    best_inside = False
    out = np.empty(3)
    for f in range(tri.shape[0]):
        ax, ay, az = tri[f, 0, 0], tri[f, 0, 1], tri[f, 0, 2]
        abx, aby, abz = tri[f, 1, 0] - ax, tri[f, 1, 1] - ay, tri[f, 1, 2] - az
        acx, acy, acz = tri[f, 2, 0] - ax, tri[f, 2, 1] - ay, tri[f, 2, 2] - az
        apx, apy, apz = p[0] - ax, p[1] - ay, p[2] - az
        d1 = abx * apx + aby * apy + abz * apz
        d2 = acx * apx + acy * apy + acz * apz
        bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        va = d3 * d6 - d5 * d4
        vb = d5 * d2 - d1 * d6
        vc = d1 * d4 - d3 * d2
        inside = False
        if d1 <= 0.0 and d2 <= 0.0:
            out[0], out[1], out[2] = ax, ay, az
        elif d3 >= 0.0 and d4 <= d3:
            out[0], out[1], out[2] = ax + abx, ay + aby, az + abz
        elif d6 >= 0.0 and d5 <= d6:
            out[0], out[1], out[2] = ax + acx, ay + acy, az + acz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            out[0], out[1], out[2] = ax + v * abx, ay + v * aby, az + v * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            out[0], out[1], out[2] = ax + w * acx, ay + w * acy, az + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            out[0] = ax + abx + w * (acx - abx)
            out[1] = ay + aby + w * (acy - aby)
            out[2] = az + abz + w * (acz - abz)
        else:
            denom = va + vb + vc
            if denom == 0.0:
                denom = 1e-300
            v = vb / denom
            w = vc / denom
            out[0] = ax + v * abx + w * acx
            out[1] = ay + v * aby + w * acy
            out[2] = az + v * abz + w * acz
            inside = True
        dx, dy, dz = p[0] - out[0], p[1] - out[1], p[2] - out[2]
        dist = dx * dx + dy * dy + dz * dz
        if dist < best:
            best = dist
            best_face = f
            best_point[0], best_point[1], best_point[2] = out[0], out[1], out[2]
            best_inside = inside
    return best_face, best_point, best_inside


@jit
def ray_triangles(tri: np.ndarray, origin: np.ndarray, u: np.ndarray) -> tuple:  # pragma: no cover - compiled
    """Every crossing of the ray origin + s u (s >= 0) with triangles ``tri`` (F, 3, 3): distances (H,) and faces
    (H,), unsorted (Moller-Trumbore, edges included to 1e-12)."""
    count = tri.shape[0]
    dist = np.empty(count)
    faces = np.empty(count, dtype=np.int64)
    h = 0
    for f in range(count):
        e1x, e1y, e1z = tri[f, 1, 0] - tri[f, 0, 0], tri[f, 1, 1] - tri[f, 0, 1], tri[f, 1, 2] - tri[f, 0, 2]
        e2x, e2y, e2z = tri[f, 2, 0] - tri[f, 0, 0], tri[f, 2, 1] - tri[f, 0, 1], tri[f, 2, 2] - tri[f, 0, 2]
        px, py, pz = u[1] * e2z - u[2] * e2y, u[2] * e2x - u[0] * e2z, u[0] * e2y - u[1] * e2x
        det = e1x * px + e1y * py + e1z * pz
        if abs(det) <= 1e-14:
            continue
        inv = 1.0 / det
        tx, ty, tz = origin[0] - tri[f, 0, 0], origin[1] - tri[f, 0, 1], origin[2] - tri[f, 0, 2]
        bu = (tx * px + ty * py + tz * pz) * inv
        if bu < -1e-12:
            continue
        qx, qy, qz = ty * e1z - tz * e1y, tz * e1x - tx * e1z, tx * e1y - ty * e1x
        bv = (qx * u[0] + qy * u[1] + qz * u[2]) * inv
        if bv < -1e-12 or bu + bv > 1 + 1e-12:
            continue
        s = (e2x * qx + e2y * qy + e2z * qz) * inv
        if s < 0:
            continue
        dist[h] = s
        faces[h] = f
        h += 1
    return dist[:h], faces[:h]
