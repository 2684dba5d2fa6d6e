"""Bench cases of glossy materials (issue 29): SH glossy shading beside diffuse shading, and the glossy reference.

``glossy_shade``
    A zonal SH glossy method (:func:`harness.render.glossy_shading.benchmark_implementations`:
    random normals, a view direction on each normal's hemisphere, the city map's
    coefficients) against today's Lambertian kernel on the same normals and
    coefficients, timed in paired rounds (:func:`harness.bench.suite.time_paired`);
    the target judges ``diffuse / ours`` (:data:`harness.bench.results.RATIO_TARGETS`).
``glossy_reference``
    :func:`harness.render.glossy_reference.glossy_reference_image` of the bundled
    sphere as the sweep calls it (accuracy check included) under the city map.
    Every call starts from a cold Python cache (the memo of the map's light
    tree is cleared: it is rebuilt inside the timing) but finds Dr.Jit's
    kernels compiled: the warm-up call
    compiles them, or they come from the on-disk kernel cache. The full bench
    times at least 3 repeats (``min_repeats``) and reports their median; under
    ``--quick``'s budget a call longer than the budget is its one figure.
"""

from __future__ import annotations

from .. import conventions as cv
from .cases import Case, Floor


def glossy_shade_case(case: Case, sphericart: bool):
    """(implementations, floor, notes) of a ``glossy_shade`` case: params width, height, degree, alpha, method."""
    from .. import backend
    from ..render.glossy_shading import benchmark_implementations

    p = case.params
    K = cv.n_coefficients(p["degree"])
    n = p["width"] * p["height"]
    implementations = benchmark_implementations(p["width"], p["height"], p["degree"], p["alpha"])
    impl = {"ours": implementations[p["method"]], "diffuse": implementations["diffuse"]}
    for fn in impl.values():  # compile both kernels here: a compiling first call would cut the paired rounds
        fn()
    floor = Floor(flops=n * (2.0 * 3 * K + 3.0 * K + 40.0), bytes=4.0 * 9 * n, flop_rate="float32_flops",
                  formula="per pixel: 2*3K dot products + 3K basis + ~40 reflection, normalisation and DFG lerp "
                          "flops; normals and wo read, RGB written, float32")
    notes = [f"ours: glossy method {p['method']!r} at alpha {p['alpha']:g} "
             "(harness.render.glossy_shading.shade_glossy_dr: lookup direction, Lambda_l-scaled SH, DFG albedo); "
             "diffuse: harness.sh.evaluate.shade_lambertian_dr on the same normals and coefficients (white albedo); "
             f"both Dr.Jit Array3f in and out, evaluated by eval_wide ({backend.llvm_vector_width()} lanes natively); "
             "kernels compiled while the case is built, so first_call_s is a warm call"]
    return impl, floor, notes


def glossy_reference_case(case: Case, sphericart: bool):
    """(implementations, floor, notes) of a ``glossy_reference`` case: params size, subpixel, material, envmap."""
    from ..envmap import load_environment
    from ..materials import parse_material
    from ..render import glossy_reference
    from ..render.gbuffer import build_gbuffer
    from ..scene import build_assets, load_scene

    p = case.params
    material = parse_material(p["material"])
    spec = load_scene("sphere").with_resolution(p["size"]).with_material(material)
    assets = build_assets(spec)
    gbuffer = build_gbuffer(assets, subpixel=p["subpixel"])
    env = spec.light(load_environment(p["envmap"]))
    eye = glossy_reference.camera_origin(assets)
    source = glossy_reference.as_radiance(env)
    tree = glossy_reference.light_tree(source)
    roots = tree.nodes // ((4 ** (tree.depth + 1) - 1) // 3)
    samples = gbuffer.n_covered * gbuffer.samples_per_pixel
    components = len(glossy_reference.lobes(material))

    def call():
        glossy_reference._TREES.clear()  # cold Python cache: the map's light tree is rebuilt
        return glossy_reference.glossy_reference_image(gbuffer, env, material, eye=eye)

    impl = {"ours": call}
    # the least a cut can do: open every root once, five bsdf.eval of ~150 flops each (D, G1 twice, the frame)
    floor = Floor(flops=samples * components * roots * 5 * 150.0, bytes=4.0 * 12 * samples,
                  flop_rate="float32_flops",
                  formula=f"{samples} sub-samples x {components} component(s) x {roots} tree roots x 5 GGX evals "
                          "(a block's centre and its four children) x ~150 flops: the coarsest cut, a lower bound; "
                          "normals, hit points read, RGB written")
    notes = [f"ours: glossy_reference_image (accuracy check and refinement included) of the sphere at "
             f"{p['size']}x{p['size']}, {p['subpixel']}x{p['subpixel']} sub-samples ({samples} of them), "
             f"{p['material']} under {p['envmap']}; rule {glossy_reference.method_name(material, source)}; "
             "cold Python cache (the map's light tree rebuilt every call), warm Dr.Jit kernel cache "
             "(kernels compiled by the warm-up call); median of the repeats"]
    return impl, floor, notes


def glossy_cases(px, full: bool) -> list[Case]:
    """The glossy cases of :func:`harness.bench.suite.default_cases` (``px`` scales a size; targets at full size)."""
    w, h = px(1920), px(1080)
    size = px(128)
    return [
        Case(f"glossy-shade/{w}x{h}/L8/zonal-vs-diffuse", "glossy_shade",
             {"width": w, "height": h, "degree": 8, "alpha": 0.3, "method": "zonal"}),
        Case(f"glossy-reference/{size}x{size}/ggx-0.3", "glossy_reference",
             {"size": size, "subpixel": 2, "material": "ggx:0.3", "envmap": "city", "min_repeats": 3},
             2.0 if full else None),
    ]

