"""Triangle-mesh generators and file loading (numpy; no Mitsuba needed).

Every mesh is returned in *object* space with counter-clockwise faces seen
from outside (Mitsuba's convention: geometric normal ``(v1 - v0) x (v2 - v0)``
points out), unit per-vertex shading normals pointing out, and texture
coordinates in [0, 1]^2 where a natural parameterisation exists.

The sphere parameterisation (used by the ``uv-sphere`` generator *and* by the
analytic sphere's texture, see :func:`sphere_direction`) is Mitsuba's sphere
``uv`` after the fixed rotation ``ANALYTIC_SPHERE_ROTATION`` that puts its
poles on +-Y: ``u = phi / 2 pi``, ``v = theta / pi`` with
``d = (sin theta cos phi, cos theta, -sin theta sin phi)`` (object frame,
+Y up).
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError

# Mitsuba's analytic sphere has its poles on its local +-Z; rotating local z to
# +Y (about +X by -90 degrees) gives textures the +Y-up layout of the envmaps.
ANALYTIC_SPHERE_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """An indexed triangle mesh.

    Attributes
    ----------
    vertices : ndarray (V, 3) float32
        Positions, world frame once the scene transform is applied [scene units].
    faces : ndarray (F, 3) uint32
        Vertex indices, counter-clockwise seen from outside.
    normals : ndarray (V, 3) float32
        Unit shading normals, pointing out.
    uv : ndarray (V, 2) float32 or None
        Texture coordinates in [0, 1]^2 (Mitsuba's ``vertex_texcoords``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    uv: np.ndarray | None = None

    def __post_init__(self):
        v = np.ascontiguousarray(self.vertices, dtype=np.float32)
        f = np.ascontiguousarray(self.faces, dtype=np.uint32)
        n = np.asarray(self.normals, dtype=np.float64)
        n = np.ascontiguousarray(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30), dtype=np.float32)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or n.shape != v.shape:
            raise ValueError(f"bad mesh arrays: vertices {v.shape}, faces {f.shape}, normals {n.shape}")
        if f.size and int(f.max()) >= v.shape[0]:
            raise ValueError("face index out of range")
        uv = None if self.uv is None else np.ascontiguousarray(self.uv, dtype=np.float32)
        if uv is not None and uv.shape != (v.shape[0], 2):
            raise ValueError(f"uv must have shape ({v.shape[0]}, 2), got {uv.shape}")
        for name, value in (("vertices", v), ("faces", f), ("normals", n), ("uv", uv)):
            if value is not None:
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def transformed(self, matrix: np.ndarray, translation: np.ndarray, scale: float) -> "TriangleMesh":
        """``x -> translation + scale * matrix @ x``; normals rotate with ``matrix``."""
        v = (self.vertices.astype(np.float64) @ matrix.T) * scale + translation
        n = self.normals.astype(np.float64) @ matrix.T
        return TriangleMesh(v, self.faces, n, self.uv)

    def face_normals(self) -> np.ndarray:
        """Geometric normals (F, 3), unit, from the winding."""
        v = self.vertices.astype(np.float64)
        a, b, c = (v[self.faces[:, k]] for k in range(3))
        g = np.cross(b - a, c - a)
        return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-30)

    def content_hash(self) -> str:
        h = hashlib.sha256(b"TriangleMesh/1")
        for a in (self.vertices, self.faces, self.normals, self.uv):
            h.update(b"none" if a is None else str(a.shape).encode() + a.tobytes())
        return h.hexdigest()


def sphere_direction(u, v) -> np.ndarray:
    """Object-frame unit direction (..., 3) of sphere texture coordinates (u, v)."""
    phi = 2.0 * np.pi * np.asarray(u, dtype=np.float64)
    theta = np.pi * np.asarray(v, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), np.cos(theta), -st * np.sin(phi)], axis=-1)


def _grid_faces(rows: int, cols: int, flip: bool = False) -> np.ndarray:
    """Two triangles per cell of a (rows+1) x (cols+1) vertex grid, row-major."""
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    a = r * (cols + 1) + c
    b = a + 1
    d = a + (cols + 1)
    e = d + 1
    if flip:
        tris = np.concatenate([np.stack([a, b, d], -1), np.stack([b, e, d], -1)])
    else:
        tris = np.concatenate([np.stack([a, d, b], -1), np.stack([b, d, e], -1)])
    return tris.reshape(-1, 3)


def uv_sphere(radius: float = 1.0, rings: int = 64, segments: int = 128) -> TriangleMesh:
    """Latitude-longitude sphere with the analytic sphere's (u, v) layout.

    Degenerate pole triangles are kept out: the pole rows are fans.
    """
    u = np.linspace(0.0, 1.0, segments + 1)
    v = np.linspace(0.0, 1.0, rings + 1)
    U, V = np.meshgrid(u, v)
    d = sphere_direction(U, V).reshape(-1, 3)
    faces = _grid_faces(rings, segments)
    # drop the zero-area triangles touching the poles
    pos = d[faces]
    area = np.linalg.norm(np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0]), axis=1)
    faces = faces[area > 1e-12]
    uv = np.stack([U.ravel(), V.ravel()], -1)
    return _oriented(TriangleMesh(d * radius, faces, d, uv))


def cube(size: float = 2.0) -> TriangleMesh:
    """Axis-aligned cube of edge ``size`` centred at the origin, flat normals."""
    h = 0.5 * size
    verts, norms, uvs, faces = [], [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            a1, a2 = [k for k in range(3) if k != axis]
            corners = []
            for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis] = sign * h
                p[a1] = s1 * h
                p[a2] = s2 * h
                corners.append(p)
            base = len(verts)
            verts += corners
            norms += [n] * 4
            uvs += [(0, 0), (1, 0), (1, 1), (0, 1)]
            faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return _oriented(TriangleMesh(np.array(verts), np.array(faces), np.array(norms), np.array(uvs)))


def torus(major_radius: float = 1.0, minor_radius: float = 0.4, segments: int = 128, sides: int = 48) -> TriangleMesh:
    """Torus around +Y (the seed's donut): analytic normals, (u, v) on the two angles."""
    if not 0 < minor_radius < major_radius:
        raise ValueError("torus needs 0 < minor_radius < major_radius")
    u = np.linspace(0.0, 1.0, segments + 1)
    v = np.linspace(0.0, 1.0, sides + 1)
    U, V = np.meshgrid(u, v, indexing="ij")
    a, b = 2 * np.pi * U, 2 * np.pi * V
    ring = np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], -1)
    n = ring * np.cos(b)[..., None] + np.array([0.0, 1.0, 0.0]) * np.sin(b)[..., None]
    p = ring * major_radius + n * minor_radius
    uv = np.stack([U, V], -1).reshape(-1, 2)
    return _oriented(TriangleMesh(p.reshape(-1, 3), _grid_faces(segments, sides), n.reshape(-1, 3), uv))


def torus_knot(p: int = 2, q: int = 3, radius: float = 1.0, tube_radius: float = 0.25,
               segments: int = 512, sides: int = 32) -> TriangleMesh:
    """A (p, q) torus-knot tube: strongly non-convex, it shadows itself.

    The centre curve is ``((R + r cos q t) cos p t, r sin q t, (R + r cos q t) sin p t)``
    with ``r = radius / 2``; the tube follows its Frenet frame, which closes
    because the curve is periodic and nowhere straight.
    """
    t = np.linspace(0.0, 2 * np.pi, segments + 1)
    r = 0.5 * radius

    def curve(t):
        rho = radius + r * np.cos(q * t)
        return np.stack([rho * np.cos(p * t), r * np.sin(q * t), rho * np.sin(p * t)], -1)

    eps = 1e-4
    c = curve(t)
    d1 = (curve(t + eps) - curve(t - eps)) / (2 * eps)
    d2 = (curve(t + eps) - 2 * c + curve(t - eps)) / eps**2
    tangent = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
    binormal = np.cross(d1, d2)
    binormal /= np.linalg.norm(binormal, axis=1, keepdims=True)
    normal = np.cross(binormal, tangent)
    s = np.linspace(0.0, 2 * np.pi, sides + 1)
    n = normal[:, None, :] * np.cos(s)[None, :, None] + binormal[:, None, :] * np.sin(s)[None, :, None]
    pos = c[:, None, :] + tube_radius * n
    U, V = np.meshgrid(t / (2 * np.pi), s / (2 * np.pi), indexing="ij")
    uv = np.stack([U, V], -1).reshape(-1, 2)
    return _oriented(TriangleMesh(pos.reshape(-1, 3), _grid_faces(segments, sides), n.reshape(-1, 3), uv))


def bumpy_blob(radius: float = 1.0, amplitude: float = 0.35, frequency: int = 5,
               rings: int = 128, segments: int = 256) -> TriangleMesh:
    """A sphere with deep bumps ``r = R (1 + a sin(f theta') sin(f phi))``: cavities shadow.

    Normals are the exact normals of the displaced parametric surface.
    """
    u = np.linspace(0.0, 1.0, segments + 1)
    v = np.linspace(0.0, 1.0, rings + 1)
    U, V = np.meshgrid(u, v)

    def surface(U, V):
        d = sphere_direction(U, V)
        bump = np.sin(frequency * np.pi * V) ** 2 * np.sin(frequency * 2 * np.pi * U)
        return d * (radius * (1.0 + amplitude * bump))[..., None]

    eps = 1e-5
    p = surface(U, V)
    # one-sided differences at the seams keep the parameters inside [0, 1]
    Vc = np.clip(V, eps, 1 - eps)
    du = surface(U + eps, Vc) - surface(U - eps, Vc)
    dv = surface(U, Vc + eps) - surface(U, Vc - eps)
    n = np.cross(dv, du)
    # at the poles the parametric normal degenerates: it is the pole axis
    pole = np.linalg.norm(n, axis=-1) < 1e-14
    n[pole] = sphere_direction(U, V)[pole]
    faces = _grid_faces(rings, segments)
    pos = p.reshape(-1, 3)
    tri = pos[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    faces = faces[area > 1e-14]
    uv = np.stack([U.ravel(), V.ravel()], -1)
    return _oriented(TriangleMesh(pos, faces, n.reshape(-1, 3), uv))


def load_mesh_file(path, *, normalize: bool = True) -> TriangleMesh:
    """An OBJ/PLY/GLB/STL/OFF mesh loaded with trimesh (scenes flattened to one mesh).

    Parameters
    ----------
    path : path-like
    normalize : bool
        Centre the bounding box at the origin and scale it to fit in the unit
        sphere, so the bundled cameras frame any model.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise UserError(f"mesh file {path} does not exist; give a path relative to the scene file")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as error:  # trimesh raises many kinds on bad files
        reason = ("its text is not UTF-8 (trimesh would need charset-normalizer to guess the encoding of what "
                  "is most likely not a mesh)" if isinstance(error, ImportError) else error)
        raise UserError(f"cannot load mesh {path} with trimesh: {reason}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise UserError(f"mesh file {path} contains no triangles")
    raw = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(raw)):
        bad = int((~np.isfinite(raw)).any(axis=1).sum())
        raise UserError(f"mesh file {path} has {bad} vertices with NaN or infinite coordinates; fix the file")
    mesh.merge_vertices()
    area = mesh.area_faces
    degenerate = ~(area > 1e-12 * max(float(area.max()), 1e-300))
    if degenerate.all():
        raise UserError(f"mesh file {path} has only degenerate (zero-area) triangles")
    if degenerate.any():
        warnings.warn(f"mesh {path}: dropped {int(degenerate.sum())} degenerate (zero-area) triangles", stacklevel=2)
        mesh.update_faces(~degenerate)
        mesh.remove_unreferenced_vertices()
    if not mesh.is_winding_consistent or not mesh.is_watertight:
        warnings.warn(f"mesh {path} is not a closed, consistently wound (manifold) surface; "
                      "it renders, but back faces are black (one-sided diffuse)", stacklevel=2)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if normalize:
        lo, hi = vertices.min(0), vertices.max(0)
        vertices = vertices - 0.5 * (lo + hi)
        vertices /= max(np.linalg.norm(vertices, axis=1).max(), 1e-30)
    uv = getattr(mesh.visual, "uv", None)
    if uv is not None and len(uv) != len(vertices):
        uv = None
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
    return TriangleMesh(vertices, np.asarray(mesh.faces), normals, None if uv is None else np.asarray(uv))


def _oriented(mesh: TriangleMesh) -> TriangleMesh:
    """Reverse every face whose winding disagrees with its vertices' shading normals.

    Generators know the true outward normal analytically; the winding is made
    to follow it face by face, so Mitsuba's geometric normal (used to offset
    shadow rays) points out too.
    """
    n = mesh.normals.astype(np.float64)
    avg = n[mesh.faces].mean(axis=1)
    flip = np.einsum("fk,fk->f", mesh.face_normals(), avg) < 0
    if not flip.any():
        return mesh
    faces = np.array(mesh.faces)
    faces[flip] = faces[flip][:, ::-1]
    return TriangleMesh(mesh.vertices, faces, mesh.normals, mesh.uv)


# ------------------------------------------------------------------ convexity

# Plane-test tolerance, relative to the bounding-box diagonal (float32 vertices
# carry ~6e-8 relative rounding; transformed meshes a few times that).
CONVEX_TOLERANCE = 1e-5
# Largest angle [degrees] between a face's vertex shading normals and its
# geometric normal for the unshadowed irradiance at the shading normal to be
# the shadowed truth: directions above the shading horizon but below the
# facet's plane are blocked by the mesh itself in the path tracer, a sliver
# of the cosine lobe worth ~ delta^2 / 2 of E (0.05 deg: 4e-7 relative; the
# cube's float32 facets deviate 0.01 deg, sphere-mesh's smooth normals 2 deg).
SHADING_NORMAL_TOLERANCE_DEG = 0.05
_PLANE_CHUNK = 1 << 22


def convexity_margin(mesh: TriangleMesh, stop: float = np.inf) -> float:
    """max over faces f and vertices v of ``g_f . (v - a_f)`` / bounding-box diagonal.

    ``<= tolerance`` proves that every vertex lies on or behind every face
    plane (outward winding), hence that no ray leaving a surface point into
    its facet's outer half-space meets the mesh again: no self-shadowing, no
    interreflection. Face planes in chunks of F x V float32 products about
    the centroid (rounding ~1e-7 of the diagonal, far below the tolerance);
    stops at the first chunk beyond ``stop`` (a non-convex mesh is rejected fast).
    """
    v = mesh.vertices.astype(np.float64)
    if v.shape[0] == 0 or mesh.n_faces == 0:
        return 0.0
    v = v - v.mean(axis=0)
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
    g = mesh.face_normals()
    offset = np.einsum("fk,fk->f", g, v[mesh.faces[:, 0]]).astype(np.float32)
    g32, vt = g.astype(np.float32), np.ascontiguousarray(v.T, dtype=np.float32)
    step = max(1, _PLANE_CHUNK // v.shape[0])
    worst = -np.inf
    for start in range(0, g.shape[0], step):
        d = g32[start:start + step] @ vt
        d -= offset[start:start + step, None]
        worst = max(worst, float(d.max()) / diag)
        if worst > stop:
            break
    return worst


def shading_normal_deviation_deg(mesh: TriangleMesh) -> float:
    """Largest angle [degrees] between a face's geometric normal and its vertices' shading normals."""
    if mesh.n_faces == 0:
        return 0.0
    g = mesh.face_normals()
    n = mesh.normals.astype(np.float64)[mesh.faces]  # (F, 3, 3)
    cos = np.clip(np.einsum("fk,fvk->fv", g, n), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


def geometry_convex_reason(geometry) -> str | None:
    """Why unshadowed irradiance is the path-traced truth of ``geometry``, or None if it is not proven.

    Parameters
    ----------
    geometry : TriangleMesh or AnalyticSphere
        (:func:`harness.scene.convex_reason` also takes a scene's assets or spec.)

    The analytic sphere is convex with exact normals. A triangle mesh
    qualifies when :func:`convexity_margin` <= :data:`CONVEX_TOLERANCE` *and*
    its shading normals are its facets' normals
    (:data:`SHADING_NORMAL_TOLERANCE_DEG`): with smooth normals on facets the
    path tracer's shadow rays meet the facet's own horizon, so the shadowed
    truth is not the unshadowed irradiance at the shading normal.
    """
    if not isinstance(geometry, TriangleMesh):
        if type(geometry).__name__ == "AnalyticSphere":
            return "analytic sphere"
        return None
    deviation = shading_normal_deviation_deg(geometry)
    if deviation > SHADING_NORMAL_TOLERANCE_DEG:
        return None
    margin = convexity_margin(geometry, stop=CONVEX_TOLERANCE)
    if margin > CONVEX_TOLERANCE:
        return None
    return (f"convex mesh (every vertex within {margin:.1e} of the bounding diagonal behind every face "
            f"plane; shading normals within {deviation:.1e} deg of the facets)")


GENERATORS = {
    "uv-sphere": uv_sphere,
    "cube": cube,
    "torus": torus,
    "torus-knot": torus_knot,
    "blob": bumpy_blob,
}
