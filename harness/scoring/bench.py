"""The ``score`` cases of ``shbench bench``: scoring many SH or envmap predictions on the three spheres.

The case writes ``n_predictions`` SH prediction files (perturbed exact
projections, degree 2 and 4: per-coefficient noise, yaws, global scales and
exact copies, cycling) of the five bundled HDRIs into a temporary folder and
times :func:`harness.scoring.score.score` on them, protocol ``shbench``, no
Mitsuba validation, the diagnosis on ``n_predictions x 50 / 2000`` of them
(the share ``shbench score``'s default 50 diagnoses are of 2,000
predictions). The bench's warm-up call fills the truth-side cache (sphere
images per HDRI, SH transfers per degree): that first call is the cold
figure (``first_call_s``), the timed calls are warm. The target is
``600 s x n_predictions / 2000``: 2,000 predictions in 10 minutes, scaled
linearly (every call includes the per-truth work, so a linear extrapolation
over-states the fixed part and errs on the safe side).

The ``envmap`` kind (``params["kind"] = "envmap"``) writes EXR predictions of
``params["map_size"]`` instead (perturbed copies of the truths, each its own
content) and times the same call, no diagnosis: at 256 x 128 and 24 maps or
more their diffuse and GGX images are texel transfers
(:mod:`harness.scoring.transfers`), built in the first call.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

TARGET_2000_S = 600.0
TRUTHS = ("city", "courtyard", "forest", "studio", "sunset")


def write_predictions(folder, n: int, *, truth_size: tuple | None = None, seed: int = 0, kind: str = "sh",
                      map_size: tuple = (256, 128)) -> Path:
    """Write ``n`` predictions of the bundled truths (and the truths, resized when asked) under ``folder``.

    ``kind`` ``sh``: SH coefficient files (below); ``envmap``: EXR maps of
    ``map_size`` (width, height), each a truth block-averaged to that size, yawed
    by a random whole number of texels, scaled by 0.5-2 and with 10 % noise per
    texel (every file's content is its own: no cache serves another).
    Returns the truth folder; the predictions are in ``folder / "predictions"``.
    """
    from ..conventions import rotation_matrix
    from ..engines.base import transform
    from ..envmap import load_environment
    from ..projection import project
    from ..projection.coefficients import SHCoefficients
    from ..render.output import write_exr
    from .protocols import resize_environment

    folder = Path(folder)
    truths, predictions = folder / "truths", folder / "predictions"
    truths.mkdir(parents=True, exist_ok=True)
    predictions.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    exact = {}
    for name in TRUTHS:
        env = load_environment(name)
        if truth_size is not None:
            env = resize_environment(env, *truth_size)
        write_exr(truths / f"{name}.exr", env.bitmap)
        exact[name] = project(env, 4).values
    if kind == "envmap":
        small = {name: resize_environment(load_environment(name), *map_size).bitmap.astype(np.float64)
                 for name in TRUTHS}
        for i in range(int(n)):
            name = TRUTHS[i % len(TRUTHS)]
            b = np.roll(small[name], int(rng.integers(0, map_size[0])), axis=1) * float(rng.uniform(0.5, 2.0))
            b = np.maximum(b * (1.0 + 0.1 * rng.standard_normal(b.shape)), 0.0)
            write_exr(predictions / f"{name}-{i:05d}.exr", b.astype(np.float32))
        return truths
    for i in range(int(n)):
        name = TRUTHS[i % len(TRUTHS)]
        degree = 4 if i % 3 == 0 else 2
        c = exact[name][: (degree + 1) ** 2].copy()
        kind = i % 4
        if kind == 0:
            c = c * (1.0 + 0.1 * rng.standard_normal(c.shape))
        elif kind == 1:
            c = transform(c, rotation_matrix([0, 1, 0], float(rng.uniform(-90.0, 90.0))))
        elif kind == 2:
            c = c * float(rng.uniform(0.5, 2.0))
        (predictions / f"{name}-{i:05d}.json").write_text(json.dumps(SHCoefficients(c, "quadrature").to_json()))
    return truths


def score_case(case, sphericart: bool = False):
    """(implementations, floor, notes) of a ``score`` bench case (:mod:`harness.bench.suite`'s builder form)."""
    from .score import ScoreConfig, score

    p = case.params
    n = int(p["n_predictions"])
    folder = Path(tempfile.mkdtemp(prefix="shbench-score-bench-"))
    size = p.get("truth_size")
    kind = p.get("kind", "sh")
    map_size = tuple(p.get("map_size", (256, 128)))
    truths = write_predictions(folder, n, truth_size=tuple(size) if size else None, kind=kind, map_size=map_size)
    if kind == "envmap":
        return _envmap_case(truths, folder, n, size, map_size)
    diagnosed = int(round(n * 50 / 2000))
    config = ScoreConfig(diagnose_limit=diagnosed, diagnose=diagnosed > 0)

    def ours():
        return score(truths, folder / "predictions", validate=0, config=config)

    from ..bench.cases import Floor
    from .protocols import get_protocol
    from .references import sphere_setup

    pixels = sphere_setup(get_protocol("shbench")).gbuffer.n_covered
    k = (9 * 2 + 25) / 3  # mean coefficients per prediction: degrees 2, 2, 4 cycling
    floor = Floor(flops=n * 3 * pixels * 3 * (2 * k + 20), bytes=n * 3 * pixels * k * 8.0, flop_rate="float32_flops",
                  formula=f"per prediction and sphere: the SH image (2 K flops per pixel and channel, K = {k:.3g} "
                          f"on average, {pixels} pixels) and ~20 flops per value for the metrics; bytes: the "
                          "float64 transfer read once per prediction; file reading and the diagnosis not counted")

    notes = [f"ours: shbench score's Python API on {n} SH predictions (degree 2 and 4) of the {len(TRUTHS)} bundled "
             f"HDRIs{'' if not size else f' resized to {size[0]} x {size[1]}'}, protocol shbench, three spheres, "
             f"{diagnosed} diagnosed, no Mitsuba validation; first_call_s fills the truth-side cache (cold), the "
             "timed calls read it (warm)",
             f"target: {TARGET_2000_S:g} s x {n} / 2000 (2,000 predictions in 10 minutes, scaled linearly)"]
    return {"ours": ours}, floor, notes


def _envmap_case(truths, folder, n: int, size, map_size):
    """The envmap form of :func:`score_case`: ``n`` EXR predictions of ``map_size``, texel transfers when enough."""
    from ..bench.cases import Floor
    from .protocols import get_protocol
    from .references import sphere_setup
    from .score import ScoreConfig, score

    config = ScoreConfig(diagnose=False)

    def ours():
        return score(truths, folder / "predictions", validate=0, config=config)

    pixels = sphere_setup(get_protocol("shbench")).gbuffer.n_covered
    texels = map_size[0] * map_size[1]
    floor = Floor(flops=n * 2 * pixels * texels * 3 * 2, bytes=n * 4.0 * texels * 3, flop_rate="float32_flops",
                  formula=f"per prediction: the diffuse and GGX images as matrix products ({pixels} pixels x "
                          f"{texels} texels x 3 channels, 2 flops each; the mirror's lookup not counted); bytes: the "
                          "map read once (the transfers stay in cache across a batch); building the transfers, "
                          "file reading and the metrics not counted")
    notes = [f"ours: shbench score's Python API on {n} envmap predictions ({map_size[0]} x {map_size[1]} EXR) of the "
             f"{len(TRUTHS)} bundled HDRIs{'' if not size else f' resized to {size[0]} x {size[1]}'}, protocol "
             "shbench, three spheres, no Mitsuba validation; first_call_s fills the truth-side cache and builds the "
             "texel transfers (cold; harness.scoring.transfers), the timed calls reuse both (warm)",
             f"target: {TARGET_2000_S:g} s x {n} / 2000 (2,000 predictions in 10 minutes, scaled linearly)"]
    return {"ours": ours}, floor, notes
