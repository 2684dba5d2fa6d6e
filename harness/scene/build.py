"""From a :class:`SceneSpec` to geometry, albedo and a Mitsuba scene.

:func:`build_assets` makes the numpy-side content once (and memoises it);
:func:`mitsuba_scene` turns it into a ``mi.Scene`` for the active variant, with
the envmap emitter fed the exact :class:`Environment` bitmap.
"""

from __future__ import annotations

import functools
import hashlib
import json
import warnings
from dataclasses import asdict, dataclass

import numpy as np

from . import albedo as albedo_mod
from . import meshes
from .spec import SceneSpec


@dataclass(frozen=True, eq=False)
class AnalyticSphere:
    """Mitsuba's analytic ``sphere`` shape.

    ``to_world`` (4, 4) maps the unit sphere (poles on local +-Z) to the world;
    it includes :data:`meshes.ANALYTIC_SPHERE_ROTATION` so that texture
    (u, v) follow :func:`meshes.sphere_direction`.
    """

    to_world: np.ndarray

    def content_hash(self) -> str:
        return hashlib.sha256(b"AnalyticSphere/1" + np.round(self.to_world, 12).tobytes()).hexdigest()


@dataclass(frozen=True, eq=False)
class SceneAssets:
    """Everything of a scene that is not the lighting: geometry, albedo, camera."""

    spec: SceneSpec
    geometry: "AnalyticSphere | meshes.TriangleMesh"
    albedo: albedo_mod.Albedo

    def fingerprint(self) -> dict:
        """JSON-able description of every input that changes the rendered pixels.

        The material is named only when it is not ``diffuse``, so the
        fingerprints (and the ground-truth cache keys) of the diffuse scenes
        made before materials existed stay what they were.
        """
        fingerprint = {
            "geometry": type(self.geometry).__name__,
            "geometry_hash": self.geometry.content_hash(),
            "albedo_hash": self.albedo.content_hash(),
            "camera": asdict(self.spec.camera),
        }
        if self.spec.material.is_glossy:
            fingerprint["material"] = self.spec.material.name
            fingerprint["bsdf"] = _describe_bsdf(self.spec.material.mitsuba_bsdf({"type": "albedo"}))
        return fingerprint

    def fingerprint_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.fingerprint(), sort_keys=True).encode()).hexdigest()


def _describe_bsdf(bsdf: dict) -> dict:
    """The material's BSDF dict with its parameters only (JSON-able; the albedo is hashed apart)."""
    return {k: (_describe_bsdf(v) if isinstance(v, dict) else v) for k, v in bsdf.items()}


def _affine(rotation: np.ndarray, translation, scale: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation * scale
    m[:3, 3] = translation
    return m


@functools.lru_cache(maxsize=16)
def build_assets(spec: SceneSpec) -> SceneAssets:
    """Geometry (object transform applied) and albedo of ``spec``; memoised."""
    mesh = spec.mesh
    tf = mesh.transform
    params = dict(mesh.parameters)
    if mesh.type == "sphere":
        local = _affine(meshes.ANALYTIC_SPHERE_ROTATION, params["center"], params["radius"])
        geometry = AnalyticSphere(_affine(tf.rotation, tf.translate, tf.scale) @ local)
    else:
        if mesh.type == "file":
            with warnings.catch_warnings():
                if params["open"]:  # the scene declares the surface open: no warning that it is
                    warnings.filterwarnings("ignore", message=r".*not a closed, consistently wound")
                tri = meshes.load_mesh_file(params["path"], normalize=params["normalize"])
        else:
            tri = meshes.GENERATORS[mesh.type](**params)
        geometry = tri.transformed(tf.rotation, np.asarray(tf.translate), tf.scale)
    return SceneAssets(spec, geometry, _build_albedo(spec, geometry))


def _build_albedo(spec: SceneSpec, geometry) -> albedo_mod.Albedo:
    a = spec.albedo
    if a.type == "constant":
        return albedo_mod.Albedo(value=np.asarray(a.value), description=f"constant {list(a.value)}")
    if isinstance(geometry, meshes.TriangleMesh) and geometry.uv is None:
        from ..errors import UserError

        raise UserError(f"scene {spec.name}: albedo type {a.type!r} needs texture coordinates, "
                        "and the mesh has none; use a constant albedo or a mesh with UVs")
    if a.type == "texture":
        return albedo_mod.Albedo(texture=albedo_mod.load_texture(a.path), description=f"texture {a.path}")
    if a.type == "pokeball":
        return albedo_mod.Albedo(texture=albedo_mod.bake_on_sphere(albedo_mod.pokeball), description="pokeball")
    if a.type == "checker":
        tex = albedo_mod.bake(lambda u, v: albedo_mod.checker(u, v, squares=a.squares))
        return albedo_mod.Albedo(texture=tex, description=f"checker {a.squares}")
    raise AssertionError(a.type)


def environment_to_world(env) -> np.ndarray:
    """(4, 4) ``to_world`` of the envmap emitter for ``env.to_world``."""
    m = np.eye(4)
    m[:3, :3] = env.to_world
    return m


def mitsuba_shape(assets: SceneAssets):
    """The scene's shape as a Mitsuba dict (analytic sphere) or ``mi.Mesh``.

    Its BSDF is the scene's material (:meth:`harness.materials.Material.mitsuba_bsdf`)
    with the albedo's texture; ``diffuse`` gives the ``diffuse`` BSDF every
    scene had before materials.
    """
    import drjit as dr
    import mitsuba as mi

    bsdf = assets.spec.material.mitsuba_bsdf(assets.albedo.mitsuba_dict())
    g = assets.geometry
    if isinstance(g, AnalyticSphere):
        return {"type": "sphere", "to_world": mi.ScalarTransform4f(g.to_world), "bsdf": bsdf}
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(assets.spec.name, g.vertices.shape[0], g.faces.shape[0], props=props,
                   has_vertex_normals=True, has_vertex_texcoords=g.uv is not None)
    p = mi.traverse(mesh)
    p["vertex_positions"] = dr.ravel(mi.Point3f(np.ascontiguousarray(g.vertices.T)))
    p["faces"] = dr.ravel(mi.Vector3u(np.ascontiguousarray(g.faces.T)))
    p["vertex_normals"] = dr.ravel(mi.Normal3f(np.ascontiguousarray(g.normals.T)))
    if g.uv is not None:
        p["vertex_texcoords"] = dr.ravel(mi.Point2f(np.ascontiguousarray(g.uv.T)))
    p.update()
    return mesh


def mitsuba_sensor(spec: SceneSpec, *, sampler: str = "independent", spp: int = 1) -> dict:
    """Perspective sensor, ``hdrfilm`` with coverage alpha and a ``box`` filter.

    The box filter keeps a pixel's value the mean over its own square (the
    default gaussian spreads coverage over ~2 px and breaks pixel alignment).
    """
    import mitsuba as mi

    c = spec.camera
    return {
        "type": "perspective",
        "fov": c.fov,
        "fov_axis": c.fov_axis,
        "near_clip": 1e-3,
        "far_clip": 1e5,
        "to_world": mi.ScalarTransform4f().look_at(origin=list(c.origin), target=list(c.target), up=list(c.up)),
        "film": {
            "type": "hdrfilm",
            "width": c.width,
            "height": c.height,
            "pixel_format": "rgba",
            "component_format": "float32",
            "rfilter": {"type": "box"},
        },
        "sampler": {"type": sampler, "sample_count": int(spp)},
    }


def mitsuba_scene(assets: SceneAssets, env=None, *, integrator: dict | None = None,
                  sampler: str = "independent", spp: int = 1):
    """Load a ``mi.Scene`` (active variant) of ``assets`` lit by ``env``.

    Parameters
    ----------
    env : Environment or None
        Fed to the ``envmap`` emitter as is: its bitmap and ``to_world``. None
        for geometry-only scenes (G-buffers).
    integrator : dict or None
        Mitsuba integrator dict; default a ``path`` integrator with
        ``hide_emitters`` (so alpha is coverage).
    """
    import mitsuba as mi

    scene = {
        "type": "scene",
        "shape": mitsuba_shape(assets),
        "sensor": mitsuba_sensor(assets.spec, sampler=sampler, spp=spp),
        "integrator": integrator or {"type": "path", "max_depth": 2, "hide_emitters": True},
    }
    if env is not None:
        scene["emitter"] = {
            "type": "envmap",
            "bitmap": mi.Bitmap(np.array(env.bitmap)),  # mi.Bitmap refuses read-only arrays
            "to_world": mi.ScalarTransform4f(environment_to_world(env)),
        }
    return mi.load_dict(scene)


def convex_reason(subject) -> str | None:
    """Why unshadowed irradiance is the path-traced truth of a scene, or None if it is not proven.

    ``subject``: a :class:`SceneSpec` (built with :func:`build_assets`,
    memoised), its :class:`SceneAssets`, or a geometry; the test itself is
    :func:`harness.scene.meshes.geometry_convex_reason`.
    """
    if isinstance(subject, SceneSpec):
        subject = build_assets(subject)
    return meshes.geometry_convex_reason(getattr(subject, "geometry", subject))
