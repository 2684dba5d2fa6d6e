"""G-buffer from the sensor's own rays, so SH shading covers exactly the GT's pixels.

For pixel (i, j) of a W x H film and sub-sample (a, b) of an s x s grid, the
film position is ``((i + (a + 0.5)/s) / W, (j + (b + 0.5)/s) / H)``; with
``s = 1`` that is the pixel centre (DESIGN.md section 3). Each ray is
intersected with the same Mitsuba scene the path tracer renders, giving
shading normal ``si.sh_frame.n``, position ``si.p`` and albedo
``bsdf.eval_diffuse_reflectance(si)`` -- the BSDF's own texture lookup.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import backend


@dataclass(frozen=True, eq=False)
class GBuffer:
    """Per-pixel surface data of the covered pixels.

    ``M`` covered pixels (every sub-sample hits the shape), ``S = subpixel^2``
    sub-samples each, pixel-major.

    Attributes
    ----------
    width, height : int
        Film size [pixels].
    subpixel : int
        Sub-samples per pixel side.
    mask : ndarray (H, W) bool
        Covered pixels.
    hit_fraction : ndarray (H, W) float32
        Fraction of the pixel's sub-sample rays that hit the shape.
    pixel_index : ndarray (M,) int64
        Row-major flat index ``j W + i`` of each covered pixel.
    normals : ndarray (M, S, 3) float32
        Unit shading normals, world frame.
    positions : ndarray (M, S, 3) float32
        Hit points, world frame [scene units].
    albedo : ndarray (M, S, 3) float32
        Diffuse albedo, linear RGB in [0, 1].
    view_directions : ndarray (H, W, 3) float32
        Unit direction of each pixel-centre camera ray, world frame (for
        environment backgrounds).
    sample_directions : ndarray (M, S, 3) float32 or None
        Unit direction of each sub-sample's camera ray, world frame (towards
        the surface; glossy shading's ``wo`` is its negative). None in a
        G-buffer built without it: :meth:`outgoing_dr` then uses the pixel's
        ``view_directions`` for every sub-sample.
    """

    width: int
    height: int
    subpixel: int
    mask: np.ndarray
    hit_fraction: np.ndarray
    pixel_index: np.ndarray
    normals: np.ndarray
    positions: np.ndarray
    albedo: np.ndarray
    view_directions: np.ndarray
    sample_directions: np.ndarray | None = None
    _device: dict = field(default_factory=dict, repr=False)

    @property
    def n_covered(self) -> int:
        return int(self.pixel_index.shape[0])

    @property
    def samples_per_pixel(self) -> int:
        return self.subpixel * self.subpixel

    def scatter(self, values, fill: float = 0.0) -> np.ndarray:
        """Image (H, W, C) with ``values`` (M, C) at the covered pixels."""
        values = np.asarray(values)
        out = np.full((self.height * self.width,) + values.shape[1:], fill, dtype=np.float32)
        out[self.pixel_index] = values
        return out.reshape((self.height, self.width) + values.shape[1:])

    def normals_dr(self):
        """Shading normals as a Dr.Jit ``Array3f`` of width M S (kept on the device)."""
        if "normals" not in self._device:
            m = backend.array_types()
            flat = self.normals.reshape(-1, 3)
            self._device["normals"] = m.Array3f(backend.aligned(flat.T))
        return self._device["normals"]

    def albedo_dr(self):
        """Albedo as a Dr.Jit ``Array3f`` of width M S."""
        if "albedo" not in self._device:
            m = backend.array_types()
            self._device["albedo"] = m.Array3f(backend.aligned(self.albedo.reshape(-1, 3).T))
        return self._device["albedo"]

    def outgoing_directions(self) -> np.ndarray:
        """Unit directions wo (M, S, 3) float32 from each hit point towards the camera, world frame."""
        if self.sample_directions is not None:
            return -self.sample_directions
        view = self.view_directions.reshape(-1, 3)[self.pixel_index]
        return np.ascontiguousarray(np.broadcast_to(-view[:, None, :], self.normals.shape), dtype=np.float32)

    def outgoing_dr(self):
        """:meth:`outgoing_directions` as a Dr.Jit ``Array3f`` of width M S (kept on the device)."""
        if "outgoing" not in self._device:
            m = backend.array_types()
            flat = self.outgoing_directions().reshape(-1, 3)
            self._device["outgoing"] = m.Array3f(backend.aligned(flat.T))
        return self._device["outgoing"]


def film_positions(width: int, height: int, subpixel: int = 1) -> np.ndarray:
    """Film sample positions (H W S, 2) in [0, 1]^2, pixel-major, row-major pixels."""
    offsets = (np.arange(subpixel) + 0.5) / subpixel
    ob, oa = np.meshgrid(offsets, offsets, indexing="ij")  # (b rows, a columns)
    j, i = np.mgrid[0:height, 0:width]
    x = (i[..., None] + oa.ravel()[None, None, :]) / width
    y = (j[..., None] + ob.ravel()[None, None, :]) / height
    return np.stack([x.reshape(-1), y.reshape(-1)], axis=-1)


def build_gbuffer(assets, *, subpixel: int = 1, scene=None) -> GBuffer:
    """Trace the sensor's rays through ``assets`` and keep the covered pixels.

    Parameters
    ----------
    assets : harness.scene.SceneAssets
    subpixel : int
        1 (pixel centres, default: what the SH image is compared at) or more
        for an s x s grid per pixel, whose shaded mean approaches the box
        filter's pixel integral.
    scene : mi.Scene, optional
        An already loaded scene of ``assets`` (any emitter); else one is built.
    """
    import mitsuba as mi

    if isinstance(subpixel, bool) or not isinstance(subpixel, (int, np.integer)) or subpixel < 1:
        raise ValueError(f"subpixel must be an integer >= 1, got {subpixel!r}")
    backend.ensure_variant()
    if scene is None:
        from ..scene.build import mitsuba_scene

        scene = mitsuba_scene(assets)
    sensor = scene.sensors()[0]
    width, height = (int(x) for x in sensor.film().size())
    s = int(subpixel)
    n_samples = s * s
    pos = film_positions(width, height, s).astype(np.float32)
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(np.ascontiguousarray(pos.T)), mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    valid = np.array(si.is_valid(), dtype=bool).reshape(height, width, n_samples)
    bsdf = si.bsdf(ray)
    albedo = bsdf.eval_diffuse_reflectance(si, si.is_valid())
    normals = np.array(si.sh_frame.n, dtype=np.float32).T.reshape(height, width, n_samples, 3)
    positions = np.array(si.p, dtype=np.float32).T.reshape(height, width, n_samples, 3)
    albedo = np.array(albedo, dtype=np.float32).T.reshape(height, width, n_samples, 3)
    directions = np.array(ray.d, dtype=np.float32).T.reshape(height, width, n_samples, 3)
    # pixel-centre view direction: the mean of the sub-sample directions, renormalised
    view = directions.mean(axis=2)
    view /= np.linalg.norm(view, axis=-1, keepdims=True)
    hit_fraction = valid.mean(axis=2).astype(np.float32)
    mask = valid.all(axis=2)
    index = np.flatnonzero(mask.ravel())

    def flat(a):
        return np.ascontiguousarray(a.reshape(height * width, n_samples, 3)[index])

    return GBuffer(width, height, s, mask, hit_fraction, index, flat(normals), flat(positions),
                   flat(albedo), view.astype(np.float32), flat(directions))
