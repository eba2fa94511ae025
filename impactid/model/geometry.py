"""Collision surfaces of a robot's links, in the links' own frames (trimesh).

Link ``k``'s surface is every ``<collision>`` shape of the bodies moved by joint ``k`` (fixed joints
merged), placed in joint ``k``'s frame: meshes (STL/OBJ) at their URDF scale, boxes, cylinders and
spheres.  The plant draws contact points on these surfaces; the identification stage intersects
lines of action with them and samples contact-particle candidates on them.

Sampling is area-weighted from a numpy Generator (seeded, reproducible); normals point outward.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np


EDGE_NORMAL_M = 1e-4
"""Closer than this to the mesh, a point's normal is its nearest face's (the direction to a point this close to
an edge is rounding, not geometry), m."""


@dataclass(frozen=True, eq=False)
class LinkSurface:
    """The collision surface of one link, in its frame.

    Attributes
    ----------
    link : int
        1-based link.
    vertices : numpy.ndarray, shape (V, 3)
        Vertex positions in the link's frame, m.
    faces : numpy.ndarray of int, shape (F, 3)
        Triangles (counter-clockwise seen from outside).
    """

    link: int
    vertices: np.ndarray
    faces: np.ndarray

    @functools.cached_property
    def _triangles(self) -> np.ndarray:
        return self.vertices[self.faces]

    @functools.cached_property
    def face_normals(self) -> np.ndarray:
        """Outward unit normal of every face, (F, 3)."""
        tri = self._triangles
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.where(norm > 0, norm, 1.0)

    @functools.cached_property
    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Each face's centroid (F, 3) and the radius (F,) of the ball about it that holds the face."""
        tri = self._triangles
        centres = tri.mean(axis=1)
        return centres, np.linalg.norm(tri - centres[:, None, :], axis=2).max(axis=1)

    @functools.cached_property
    def face_areas(self) -> np.ndarray:
        """Area of every face, (F,), m^2."""
        tri = self._triangles
        return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)

    @property
    def area(self) -> float:
        """Total area, m^2."""
        return float(self.face_areas.sum())

    def sample(self, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``count`` points drawn uniformly over the surface: points (count, 3), outward normals (count, 3)
        and the faces they lie on (count,)."""
        weights = self.face_areas / self.face_areas.sum()
        faces = rng.choice(len(weights), size=count, p=weights)
        u, v = rng.random(count), rng.random(count)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        tri = self._triangles[faces]
        points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        return points, self.face_normals[faces], faces

    @functools.cached_property
    def mesh(self) -> Any:
        """The surface as a ``trimesh.Trimesh`` (for ray casts and closest points)."""
        import trimesh

        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces, process=False)

    def ray_hits(self, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every crossing of the ray origin + s u (s >= 0) with the surface: distances s (H,) and faces (H,),
        sorted by distance (Moller-Trumbore, compiled: :func:`impactid.model.mesh_kernel.ray_triangles`)."""
        from impactid.model.mesh_kernel import ray_triangles

        dist, faces = ray_triangles(self._triangles_c, np.ascontiguousarray(origin, dtype=float),
                                    np.ascontiguousarray(direction, dtype=float))
        order = np.argsort(dist, kind="stable")
        return dist[order], faces[order]

    def ray_hits_reference(self, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`ray_hits` in numpy (Moller-Trumbore vectorized over the faces; the kernel's reference)."""
        tri = self._triangles
        u = np.asarray(direction, dtype=float)
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        pvec = np.cross(u, e2)
        det = np.einsum("fi,fi->f", e1, pvec)
        ok = np.abs(det) > 1e-14
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = np.asarray(origin, dtype=float) - tri[:, 0]
        bu = np.einsum("fi,fi->f", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        bv = (qvec @ u) * inv
        dist = np.einsum("fi,fi->f", e2, qvec) * inv
        hit = ok & (bu >= -1e-12) & (bv >= -1e-12) & (bu + bv <= 1 + 1e-12) & (dist >= 0)
        faces = np.flatnonzero(hit)
        order = np.argsort(dist[faces], kind="stable")
        return dist[faces][order], faces[order]

    def entry(self, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, int] | None:
        """The first point where the ray enters the surface (outward normal against the ray), or None."""
        dist, faces = self.ray_hits(origin, direction)
        u = np.asarray(direction, dtype=float)
        for s, face in zip(dist, faces):
            if self.face_normals[face] @ u < 0:
                return np.asarray(origin, dtype=float) + s * u, int(face)
        return None

    def faces_near(self, point: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the faces that come within ``radius`` of ``point`` (a superset: by their bounding balls)."""
        centres, radii = self._bounds
        gap = centres - np.asarray(point, dtype=float)
        return np.flatnonzero(np.sqrt(np.einsum("fi,fi->f", gap, gap)) - radii <= radius)

    def closest(self, point: np.ndarray, faces: Any = None) -> tuple[np.ndarray, np.ndarray, float]:
        """The mesh point nearest ``point`` (3,): that point (3,), the outward normal there (3,) and the signed
        distance (positive outside), m.

        Exact point-triangle distances (Ericson's region tests, compiled:
        :func:`impactid.model.mesh_kernel.closest_on_triangles`).  The sign and normal come from the nearest
        face: its normal when the nearest point is inside it (or the point is within :data:`EDGE_NORMAL_M` of the
        mesh); the direction to the point, signed by the face's normal, when it is off an edge or a corner.
        ``faces``: only these faces (indices from :meth:`faces_near`, or (indices, their triangles (K, 3, 3))),
        when the nearest one is known to be among them.
        """
        from impactid.model.mesh_kernel import closest_on_triangles

        p = np.ascontiguousarray(point, dtype=float)
        if faces is None:
            face, nearest, inside = closest_on_triangles(self._triangles_c, p)
        else:
            tri = faces[1] if isinstance(faces, tuple) else np.ascontiguousarray(self._triangles_c[faces])
            index = faces[0] if isinstance(faces, tuple) else faces
            face, nearest, inside = closest_on_triangles(tri, p)
            face = int(index[face])
        normal = self.face_normals[face]
        gap = p - nearest
        dist = float(np.sqrt(gap @ gap))
        side = 1.0 if gap @ normal >= 0 else -1.0
        if inside or dist < EDGE_NORMAL_M:
            return nearest, normal, side * dist
        return nearest, side * gap / dist, side * dist

    @functools.cached_property
    def _triangles_c(self) -> np.ndarray:
        return np.ascontiguousarray(self._triangles, dtype=float)

    @property
    def triangles(self) -> np.ndarray:
        """Every face's corners, (F, 3, 3), C-contiguous (what the compiled kernels take)."""
        return self._triangles_c

    @functools.cached_property
    def all_faces_index(self) -> np.ndarray:
        """0..F-1 as int64 (the face index of every triangle, for kernels that also take a subset)."""
        return np.arange(len(self.faces), dtype=np.int64)

    @functools.cached_property
    def face_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Each face's centroid (F, 3) and the radius (F,) of the ball about it that holds the face, C-contiguous
        float64 (what :meth:`faces_near` tests)."""
        centres, radii = self._bounds
        return np.ascontiguousarray(centres, dtype=float), np.ascontiguousarray(radii, dtype=float)

    @functools.cached_property
    def face_normals_c(self) -> np.ndarray:
        """:attr:`face_normals`, C-contiguous float64."""
        return np.ascontiguousarray(self.face_normals, dtype=float)

    def closest_reference(self, point: np.ndarray, faces: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """:meth:`closest` in numpy (the reference the compiled kernel is tested against).

        Exact point-triangle distances (Ericson's region tests, vectorized) over ``faces`` (indices; default
        every face).  The sign and normal come from the nearest face (its normal when the nearest point is
        inside it; the direction to the point, signed by the face's normal, when it is on an edge or corner).
        """
        p = np.asarray(point, dtype=float)
        if faces is None:
            # only faces that can hold the nearest point: within (nearest centre + radius) + their own radius
            centres, radii = self._bounds
            reach = np.sqrt(np.einsum("fi,fi->f", centres - p, centres - p))
            faces = np.flatnonzero(reach - radii <= float(np.min(reach + radii)))
        tri = self._triangles[faces]
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        ab, ac, ap = b - a, c - a, p - a
        d1, d2 = np.einsum("fi,fi->f", ab, ap), np.einsum("fi,fi->f", ac, ap)
        bp, cp = p - b, p - c
        d3, d4 = np.einsum("fi,fi->f", ab, bp), np.einsum("fi,fi->f", ac, bp)
        d5, d6 = np.einsum("fi,fi->f", ab, cp), np.einsum("fi,fi->f", ac, cp)
        va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
        denom = va + vb + vc
        safe = np.where(np.abs(denom) > 1e-300, denom, 1.0)
        v, w = vb / safe, vc / safe
        out = a + v[:, None] * ab + w[:, None] * ac  # inside the face
        inside = np.ones(len(tri), dtype=bool)

        def put(mask: np.ndarray, value: np.ndarray) -> None:
            nonlocal inside
            mask = mask & inside
            out[mask] = value[mask]
            inside = inside & ~mask

        def ratio(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return (x / np.where(np.abs(y) > 1e-300, y, 1.0))[:, None]

        put((d1 <= 0) & (d2 <= 0), a)
        put((d3 >= 0) & (d4 <= d3), b)
        put((d6 >= 0) & (d5 <= d6), c)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ratio(d1, d1 - d3) * ab)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ratio(d2, d2 - d6) * ac)
        put((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + ratio(d4 - d3, (d4 - d3) + (d5 - d6)) * (c - b))
        gap = p - out
        dist2 = np.einsum("fi,fi->f", gap, gap)
        best = int(np.argmin(dist2))
        normal = self.face_normals[faces][best]
        dist = float(np.sqrt(dist2[best]))
        side = 1.0 if gap[best] @ normal >= 0 else -1.0
        if inside[best] or dist < EDGE_NORMAL_M:  # off an edge or a corner: the direction to the point
            return out[best], normal, side * dist
        return out[best], side * gap[best] / dist, side * dist

    def line_distance(self, point: np.ndarray, direction: np.ndarray) -> float:
        """Distance of the line point + s u (any s) from the surface's vertices (how far a line misses), m."""
        rel = self.vertices - np.asarray(point, dtype=float)
        u = np.asarray(direction, dtype=float)
        perp = rel - np.outer(rel @ u, u)
        return float(np.sqrt(np.min(np.einsum("vi,vi->v", perp, perp))))


def _rpy(values: str | None) -> np.ndarray:
    r, p, y = (float(x) for x in (values or "0 0 0").split())
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _shape(geometry: ET.Element) -> Any:
    import trimesh

    mesh = geometry.find("mesh")
    if mesh is not None:
        filename = mesh.get("filename", "")
        try:
            loaded = trimesh.load(filename, force="mesh", process=True)
        except Exception as exc:  # noqa: BLE001 - trimesh raises many types for a file it cannot read
            raise ValueError(f"mesh {filename!r} cannot be read ({type(exc).__name__}: {exc})") from None
        scale = np.array([float(x) for x in (mesh.get("scale") or "1 1 1").split()])
        loaded.vertices = np.asarray(loaded.vertices) * scale
        return _orient_outward(loaded)
    box = geometry.find("box")
    if box is not None:
        return trimesh.creation.box(extents=[float(x) for x in box.get("size", "0 0 0").split()])
    cylinder = geometry.find("cylinder")
    if cylinder is not None:
        return trimesh.creation.cylinder(radius=float(cylinder.get("radius", 0)), height=float(cylinder.get("length", 0)),
                                         sections=32)
    sphere = geometry.find("sphere")
    if sphere is not None:
        return trimesh.creation.icosphere(subdivisions=2, radius=float(sphere.get("radius", 0)))
    return None


@functools.lru_cache(maxsize=8)
def _orient_outward(mesh: Any) -> Any:
    """The mesh with every face's normal pointing out of the body.

    A watertight mesh gets trimesh's consistent outward winding.  Collision meshes that are not closed
    (pybullet_data's iiwa) are fixed face by face: a ray from a face's centre along its normal that
    crosses the rest of the surface an odd number of times starts inside, so that face is flipped.
    """
    import trimesh

    mesh.update_faces(mesh.unique_faces())
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if mesh.is_watertight:
        trimesh.repair.fix_normals(mesh)
        return mesh
    centres = mesh.triangles_center
    normals = mesh.face_normals
    direction = normals + 1e-3 * np.array([0.577, 0.331, 0.747])  # off-axis, so rays miss edges
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    origins = centres + 1e-6 * direction
    _, index_ray, _ = mesh.ray.intersects_location(origins, direction, multiple_hits=True)
    crossings = np.bincount(index_ray, minlength=len(centres))
    inward = crossings % 2 == 1
    if inward.any():
        faces = np.array(mesh.faces)
        faces[inward] = faces[inward][:, ::-1]
        mesh = trimesh.Trimesh(vertices=mesh.vertices, faces=faces, process=False)
    return mesh


def urdf_surfaces(urdf: str) -> tuple[LinkSurface | None, ...]:
    """Collision surface of each link 1..n of a URDF (None for a link without collision shapes).

    Link k's shapes are placed in joint k's frame through Pinocchio's body frames (fixed joints merged).
    Cached per URDF text.
    """
    import pinocchio as pin
    import trimesh

    from impactid.util.quiet import native_output_silenced

    with native_output_silenced():
        pin_model = pin.buildModelFromXML(urdf)
    root = ET.fromstring(urdf)
    n = pin_model.nv
    parts: dict[int, list[Any]] = {k: [] for k in range(1, n + 1)}
    for link in root.findall("link"):
        name = link.get("name", "")
        if not pin_model.existFrame(name):
            continue
        frame = pin_model.frames[pin_model.getFrameId(name)]
        joint = int(frame.parentJoint)
        if joint == 0:
            continue  # fixed to the base: never moves, never a contact the residual sees
        placement = np.eye(4)
        placement[:3, :3] = np.asarray(frame.placement.rotation)
        placement[:3, 3] = np.asarray(frame.placement.translation)
        for collision in link.findall("collision"):
            geometry = collision.find("geometry")
            shape = None if geometry is None else _shape(geometry)
            if shape is None or len(shape.faces) == 0:
                continue
            origin = collision.find("origin")
            local = np.eye(4)
            if origin is not None:
                local[:3, :3] = _rpy(origin.get("rpy"))
                local[:3, 3] = [float(x) for x in (origin.get("xyz") or "0 0 0").split()]
            shape.apply_transform(placement @ local)
            parts[joint].append(shape)
    out: list[LinkSurface | None] = []
    for k in range(1, n + 1):
        if not parts[k]:
            out.append(None)
            continue
        merged = trimesh.util.concatenate(parts[k]) if len(parts[k]) > 1 else parts[k][0]
        out.append(LinkSurface(link=k, vertices=np.asarray(merged.vertices, dtype=float),
                               faces=np.asarray(merged.faces, dtype=np.int64)))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class Candidates:
    """Points drawn once on a link's surface for the contact particle filter.

    Attributes
    ----------
    link : int
    points, normals : numpy.ndarray, shape (C, 3)
        Positions and outward normals in the link's frame.
    neighbours : numpy.ndarray of int, shape (C, K)
        Each candidate's K nearest candidates (itself first): the particles' moves.
    spacing : float
        Median distance to the nearest other candidate, m.
    """

    link: int
    points: np.ndarray
    normals: np.ndarray
    neighbours: np.ndarray
    spacing: float


def candidates(surface: LinkSurface, count: int, neighbours: int = 9, seed: int = 0) -> Candidates:
    """``count`` area-uniform candidates on ``surface`` with their nearest-neighbour lists (seeded)."""
    from scipy.spatial import cKDTree

    points, normals, _ = surface.sample(np.random.default_rng([seed, surface.link]), count)
    tree = cKDTree(points)
    dist, index = tree.query(points, k=min(neighbours, count))
    spacing = float(np.median(dist[:, 1])) if count > 1 else 0.0
    return Candidates(link=surface.link, points=points, normals=normals, neighbours=np.asarray(index, dtype=np.int64),
                      spacing=spacing)


def cylinder_surfaces(lengths: tuple[float, ...], radius: float) -> tuple[LinkSurface, ...]:
    """The planar arm's links as solid cylinders along each link frame's x axis."""
    import trimesh

    out = []
    for k, length in enumerate(lengths, start=1):
        shape = trimesh.creation.cylinder(radius=radius, height=length, sections=32)
        turn = np.eye(4)
        turn[:3, :3] = _rpy(f"0 {np.pi / 2} 0")
        turn[:3, 3] = [length / 2, 0.0, 0.0]
        shape.apply_transform(turn)
        out.append(LinkSurface(link=k, vertices=np.asarray(shape.vertices), faces=np.asarray(shape.faces, dtype=np.int64)))
    return tuple(out)


@functools.lru_cache(maxsize=16)
def robot_surfaces(robot: Any) -> tuple[LinkSurface | None, ...]:
    """Collision surface of each link 1..n of a robot (a name or a
    :class:`~impactid.robots.registry.RobotSpec`; None where a link has no collision shape); the planar
    arm's links are its solid cylinders (r = 0.05 m)."""
    from impactid.robots import RobotError, get_robot
    from impactid.robots.planar_arm import RobotParams

    spec = get_robot(robot) if isinstance(robot, str) else robot
    if spec.planar:
        params = RobotParams()
        return cylinder_surfaces(params.lengths, params.radius)
    try:
        return urdf_surfaces(spec.urdf())
    except (OSError, ValueError) as exc:
        raise RobotError(f"{spec.name}: cannot read the collision meshes ({exc})") from None
