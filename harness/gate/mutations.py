"""Deliberately broken pipelines: proof that the gate can fail.

Each :class:`Mutation` replaces exactly one pipeline function (named by its
dotted ``target``) with a version carrying one classic SH-lighting bug
(DESIGN.md section 5), for the duration of a ``with applied(name):`` block,
and names the rule that must catch it. The tests run the gate under every
mutation and require exit status 1 with that rule failing; ``shbench gate
--mutate NAME`` (hidden) does the same by hand. The glossy ones
(:data:`GLOSSY_MUTATIONS`) also name the mistake the ``glossy`` rule's
diagnosis (:mod:`harness.gate.glossy`) must report.

The replaced functions are looked up on their modules at call time by the
gate's measurements (:mod:`harness.gate.measure`), so the patch takes effect
everywhere the real pipeline would use the function.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Mutation:
    """One bug, injected by replacing ``target`` with ``make(original)``.

    Attributes
    ----------
    name : str
        ``--mutate`` name.
    target : str
        Dotted path ``package.module.attribute`` of the one function replaced.
    rule : str
        The rule that must fail under this mutation.
    description : str
        The bug, as a user would meet it.
    make : callable(original) -> replacement
    diagnosis : str
        Key of :data:`harness.gate.glossy.MISTAKES` the gate's diagnosis must name
        (empty: the rule alone is required).
    """

    name: str
    target: str
    rule: str
    description: str
    make: Callable
    diagnosis: str = ""


def _mirrored_phi(original):
    # u -> 1 - u: the map read with phi mirrored (local x negated)
    @functools.wraps(original)
    def uv_to_direction(u, v):
        return original(-np.asarray(u, dtype=np.float64), v)

    return uv_to_direction


def _swapped_yz(original):
    # the SH evaluator reads (x, z, y): coefficients of a +Y-polar basis evaluated as +Z-polar
    @functools.wraps(original)
    def sh_basis_dr(direction, degree):
        array3 = type(direction)
        return original(array3(direction.x, direction.z, direction.y), degree)

    return sh_basis_dr


def _condon_shortley(original):
    # Dr.Jit's dr.sh_eval convention used without converting: odd m negated
    @functools.wraps(original)
    def sh_basis_dr(direction, degree):
        from ..conventions import sh_lm

        terms = original(direction, degree)
        return [-t if sh_lm(i)[1] % 2 else t for i, t in enumerate(terms)]

    return sh_basis_dr


def _missing_inv_pi(original):
    # Lambertian radiance albedo * E instead of albedo / pi * E
    @functools.wraps(original)
    def unshadowed_transfer(gbuffer, degree):
        transfer = original(gbuffer, degree)
        return replace(transfer, matrix=transfer.matrix * np.float32(math.pi))

    return unshadowed_transfer


def _missing_4pi(original):
    # the seed's estimator c = 4 pi / N sum L Y written as 1/N sum L Y (uniform-sphere samplers)
    @functools.wraps(original)
    def project_mc(env, degree, sampler, n_samples, seed):
        values = original(env, degree, sampler, n_samples, seed)
        if sampler == "importance":  # divides by its pdf, so it has no 4 pi to forget
            return values
        return {n: v / (4.0 * math.pi) for n, v in values.items()}

    return project_mc


def _texel_centre_rows(original):
    # rows at v = (j + 0.5) / H with sin-theta weights, the usual lat-long assumption
    def centre_rows(height, width):
        v = (np.arange(height) + 0.5) / height
        return v, np.sin(np.pi * v) * (np.pi / height) * (2.0 * np.pi / width)

    @functools.wraps(original)
    def texel_quadrature(env, *, subdivisions=None, rows=None):
        return original(env, subdivisions=0, rows=centre_rows)

    return texel_quadrature


def _half_pixel(original):
    # G-buffer rays through pixel corners (i / W) instead of the centres the GT samples around
    @functools.wraps(original)
    def film_positions(width, height, subpixel=1):
        pos = original(width, height, subpixel)
        return pos - np.array([0.5 / width, 0.5 / height])

    return film_positions


MUTATIONS = {m.name: m for m in (
    Mutation("mirrored-phi", "harness.conventions.uv_to_direction", "validation",
             "envmap phi mirrored (u -> 1 - u): the map read as its mirror image", _mirrored_phi),
    Mutation("swapped-yz", "harness.sh.basis.sh_basis_dr", "accuracy",
             "SH evaluated with y and z swapped (a Y-up basis fed Z-up coefficients)", _swapped_yz),
    Mutation("condon-shortley", "harness.sh.basis.sh_basis_dr", "accuracy",
             "Condon-Shortley sign on odd m in the evaluator (dr.sh_eval used unconverted)", _condon_shortley),
    Mutation("missing-inv-pi", "harness.render.transfer.unshadowed_transfer", "accuracy",
             "Lambert's 1/pi missing from the shading", _missing_inv_pi),
    Mutation("mc-missing-4pi", "harness.projection.project_mc", "curve.mc_slope",
             "Monte Carlo estimator without its 4 pi (uniform-sphere samplers)", _missing_4pi),
    Mutation("texel-centre-rows", "harness.render.bruteforce.texel_quadrature", "validation",
             "lat-long rows at v = (j + 0.5)/H instead of Mitsuba's j/(H - 1)", _texel_centre_rows),
    Mutation("gbuffer-half-pixel", "harness.render.gbuffer.film_positions", "validation",
             "G-buffer rays off by half a pixel (corners, not centres)", _half_pixel),
)}


def _zh3_axis_unordered(original):
    # the linear band read as (x, y, z) = (L_1-1, L_10, L_11): its storage order, not the axes it multiplies
    @functools.wraps(original)
    def zonal_axes(coefficients, shared):
        c = np.asarray(coefficients, dtype=np.float64)
        swapped = c.copy()
        swapped[3], swapped[1], swapped[2] = c[1], c[2], c[3]
        return original(swapped, shared)

    return zonal_axes


def _sg_unnormalised(original):
    # the lobe's integral 2 pi / lambda dropped from Hill's fitted irradiance (normalised-lobe amplitudes)
    @functools.wraps(original)
    def fitted_cosine(mu_dot_n, sharpness, xp=np):
        return original(mu_dot_n, sharpness, xp) * (sharpness / (2.0 * math.pi))

    return fitted_cosine


def _cube_swapped_faces(original):
    # the ambient cube's -X and +X faces read the other way round
    return ((original[0][1], original[0][0]),) + tuple(original[1:])


# Issue 15: broken lighting representations; they fail the ``representations`` rule (which runs when the
# gate config has a gate-representations.toml beside it, as configs/gate.toml has)
REPRESENTATION_MUTATIONS = {m.name: m for m in (
    Mutation("zh3-wrong-axis", "harness.representations.zh3.zonal_axes", "representations",
             "ZH3 zonal axis taken from the linear band in storage order (y, z, x read as x, y, z)",
             _zh3_axis_unordered),
    Mutation("sg-wrong-normalisation", "harness.representations.spherical_gaussians.fitted_cosine",
             "representations", "SG irradiance without the lobe integral 2 pi / lambda", _sg_unnormalised),
    Mutation("ambient-cube-swapped-faces", "harness.representations.ambient_cube.FACE_INDEX", "representations",
             "ambient cube with its -X and +X faces swapped", _cube_swapped_faces),
)}


def _roughness_as_alpha(original):
    # the engines' roughness R = sqrt(alpha) given where Mitsuba's alpha is expected
    @functools.wraps(original)
    def material_alpha(material):
        return math.sqrt(original(material))

    return material_alpha


def _dfg_missing(original):
    # no env-BRDF factor: A = 1 for every (mu, alpha)
    @functools.wraps(original)
    def default_dfg():
        table = original()
        return replace(table, scale=np.ones_like(table.scale), bias=np.zeros_like(table.bias), shadowing="none")

    return default_dfg


def _dfg_height_correlated(original):
    # the DFG table of Filament / UE4 (height-correlated Smith G), not Mitsuba's separable G
    @functools.wraps(original)
    def default_dfg():
        from ..materials.dfg import dfg_table

        return dfg_table(shadowing="height-correlated")

    return default_dfg


def _phong_for_ggx(original):
    # Phong's closed-form Lambda_l with the exponent matching the lobe, s = 2 / alpha^2 - 2
    @functools.wraps(original)
    def ggx_zonal_coefficients(alpha, l_max):
        from ..materials.lobes import phong_zonal_coefficients

        return phong_zonal_coefficients(2.0 / float(alpha) ** 2 - 2.0, l_max)

    return ggx_zonal_coefficients


def _normal_lookup(original):
    # the filtered SH read at the normal n (t = 0) instead of the reflection vector r
    @functools.wraps(original)
    def lookup_directions(gbuffer, t):
        return original(gbuffer, 0.0)

    return lookup_directions


# Issue 29: broken glossy shading; they fail the ``glossy`` rule, and its diagnosis names each
GLOSSY_MUTATIONS = {m.name: m for m in (
    Mutation("glossy-roughness-as-alpha", "harness.render.glossy_shading.material_alpha", "glossy",
             "the engines' roughness passed where alpha is expected (alpha = sqrt(alpha_true))",
             _roughness_as_alpha, "roughness-as-alpha"),
    Mutation("glossy-dfg-missing", "harness.render.glossy_shading._default_dfg", "glossy",
             "the DFG (env-BRDF) table missing: A = 1", _dfg_missing, "dfg-missing"),
    Mutation("glossy-dfg-height-correlated", "harness.render.glossy_shading._default_dfg", "glossy",
             "the DFG table made with the height-correlated Smith G, not Mitsuba's separable one",
             _dfg_height_correlated, "dfg-height-correlated"),
    Mutation("glossy-phong-lobe", "harness.materials.lobes.ggx_zonal_coefficients", "glossy",
             "Phong's Lambda_l (s = 2/alpha^2 - 2) used for the GGX lobe", _phong_for_ggx, "phong-lobe"),
    Mutation("glossy-normal-lookup", "harness.render.glossy_transfer.lookup_directions", "glossy",
             "the glossy lobe looked up at the normal instead of the reflection vector", _normal_lookup,
             "normal-lookup"),
)}


def _resolve(target: str):
    module_name, _, attribute = target.rpartition(".")
    return importlib.import_module(module_name), attribute


@contextlib.contextmanager
def applied(name: str):
    """Run the block with mutation ``name`` in place; the original is restored on exit."""
    from ..errors import UserError

    known = {**MUTATIONS, **REPRESENTATION_MUTATIONS, **GLOSSY_MUTATIONS}
    if name not in known:
        raise UserError(f"unknown mutation {name!r}; choose one of {', '.join(known)}")
    mutation = known[name]
    module, attribute = _resolve(mutation.target)
    original = getattr(module, attribute)
    setattr(module, attribute, mutation.make(original))
    try:
        yield mutation
    finally:
        setattr(module, attribute, original)
