"""Mitsuba judges the references: a z-test of each sphere's noise-free image against path tracing.

For one truth, each sphere of the protocol is path traced by Mitsuba 3
(``path``, ``max_depth`` 2, the same camera, the analytic sphere with the
sphere's own BSDF dict, the map fed to the ``envmap`` emitter as is, box
filter) in ``passes`` independent renders of ``spp`` samples (seeds 0, 1, ...).
Their mean is the ground truth and the variance of the mean, from the passes'
spread, its noise. The reference is evaluated on a finer grid of sub-samples
(``subpixel`` x ``subpixel`` per pixel, so that its sub-sample mean is the box
filter's pixel integral where the image varies within a pixel: a mirror) and
compared on the pixels covered in every pass (alpha = 1) by
:func:`harness.metrics.error_statistics_batch`: ``z`` is the debiased z of
E||ref - GT||^2 - sigma^2 (|z| < 3: they agree within Mitsuba's noise).
"""

from __future__ import annotations

import time

import numpy as np


def mitsuba_sphere(protocol, sphere, env, *, spp: int, passes: int):
    """(mean (H, W, 3), variance of the mean (H, W, 3), covered (H, W) bool) of Mitsuba's render of ``sphere``."""
    import mitsuba as mi

    from .. import backend
    from ..scene import build_assets
    from ..scene.build import environment_to_world, mitsuba_sensor, mitsuba_shape

    backend.ensure_variant()
    spec = protocol.scene_spec()
    assets = build_assets(spec)
    shape = mitsuba_shape(assets)
    if not isinstance(shape, dict):
        raise ValueError("the scoring scene must be Mitsuba's analytic sphere")
    shape = dict(shape, bsdf=sphere.mitsuba_bsdf())
    scene = mi.load_dict({
        "type": "scene", "shape": shape, "sensor": mitsuba_sensor(spec, spp=int(spp)),
        "integrator": {"type": "path", "max_depth": 2, "hide_emitters": True},
        "emitter": {"type": "envmap", "bitmap": mi.Bitmap(np.array(env.bitmap)),
                    "to_world": mi.ScalarTransform4f(environment_to_world(env))}})
    images = []
    for seed in range(int(passes)):
        images.append(np.array(mi.render(scene, spp=int(spp), seed=seed), dtype=np.float64))
    stack = np.stack(images)  # (P, H, W, 4)
    covered = np.all(stack[..., 3] >= 1.0 - 1e-6, axis=0)
    rgb = stack[..., :3]
    return rgb.mean(axis=0), rgb.var(axis=0, ddof=1) / len(images), covered


MIRROR_SUBPIXEL = 16  # a mirror reflects a small sun into less than a pixel: 256 sub-samples per pixel


def validate_references(protocol, env, *, spp: int = 256, passes: int = 4, subpixel: int = 4) -> dict:
    """{sphere: {z, rel_rmse, noise_rel_rmse, pixels, spp, passes, subpixel, seconds}} for one truth.

    The mirror's reference is evaluated at :data:`MIRROR_SUBPIXEL` sub-samples per
    pixel side (a lookup each, cheap), the others at ``subpixel``.
    """
    from ..metrics import error_statistics_batch
    from .references import sphere_image, sphere_setup

    out = {}
    for s in protocol.spheres:
        t0 = time.perf_counter()
        side = max(subpixel, MIRROR_SUBPIXEL) if s.kind == "mirror" else subpixel
        setup = sphere_setup(protocol, subpixel=side)
        ref = sphere_image(setup, s, env)
        mean, var, covered = mitsuba_sphere(protocol, s, env, spp=spp, passes=passes)
        image = np.zeros((setup.gbuffer.height * setup.gbuffer.width, 3))
        image[setup.gbuffer.pixel_index] = ref.pixels
        image = image.reshape(setup.gbuffer.height, setup.gbuffer.width, 3)
        judged = covered & setup.gbuffer.mask
        stats = error_statistics_batch(mean[judged], image[judged][..., None], var[judged])
        out[s.name] = {"z": float(stats["debiased_z"][0]), "rel_rmse": float(stats["rel_rmse"][0]),
                       "rel_rmse_debiased": float(stats["rel_rmse_debiased"][0]),
                       "noise_rel_rmse": float(stats["gt_noise_rel_rmse"][0]),
                       "reference_accuracy": float(ref.accuracy), "pixels": int(judged.sum()), "spp": int(spp),
                       "passes": int(passes), "subpixel": int(side), "seconds": time.perf_counter() - t0}
    return out
