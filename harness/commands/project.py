"""``shbench project``: SH coefficients of one environment map, as our JSON or in an engine's own form."""

from __future__ import annotations

import json
import sys

from ..engines import FORMAT_CHOICES
from ..projection import METHODS, SAMPLERS


def add_parser(sub):
    p = sub.add_parser("project", help="project an environment map onto SH and write the coefficients (JSON)",
                       description="Project ENVMAP onto real SH up to --degree and write "
                                   '{"degree", "method", "sampler", "samples", "convention", "coefficients"}.')
    p.add_argument("envmap", metavar="ENVMAP", help="bundled name (see `shbench envmaps`), file path, cube:FILE or synthetic:NAME")
    p.add_argument("--degree", "-L", type=int, required=True, help="SH degree l_max >= 0")
    p.add_argument("--method", choices=METHODS, default="quadrature", help="exact quadrature (default) or Monte Carlo")
    p.add_argument("--sampler", choices=SAMPLERS, default="uniform", help="MC sampler (default: uniform)")
    p.add_argument("--samples", "-n", type=int, default=10_000, help="MC sample count (default: 10000)")
    p.add_argument("--seed", type=int, default=0, help="MC seed (default: 0)")
    p.add_argument("--sanitize", action="store_true",
                   help="set NaN/Inf/large negative texels to 0 instead of refusing the map (small negative "
                        "ones, lossy EXR compression noise, are always zeroed with a warning)")
    p.add_argument("--format", "-f", default="ours", choices=FORMAT_CHOICES, metavar="FORMAT",
                   help="ours (JSON, default); three.js (SphericalHarmonics3.toArray()); babylon (SphericalHarmonics "
                        "FromArray triplets) or babylon:polynomial (SphericalPolynomial); filament (cmgen sh.txt, "
                        "--sh-shader form), filament:raw or filament:irradiance; unity (SphericalHarmonicsL2, "
                        "27 floats) or unity:shader (unity_SHAr ... unity_SHC); pointar (PointAR's 27 channel-major "
                        "numbers); skylibs (pyshtools cilm per channel). Engine forms need --degree 2 "
                        "(filament:raw and skylibs any degree)")
    p.add_argument("-o", "--output", help="file to write (default: print to stdout)")
    p.add_argument("--plot-samples", metavar="FILE.png",
                   help="also draw the MC sample directions of every sampler at N = 100 and 1000 (seed --seed) "
                        "over the map, as the equirect and as a cube cross (the seed paper's Fig. 6)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from .. import backend
    from ..envmap import load_environment
    from ..io_utils import write_json_atomic
    from ..projection import project

    env = load_environment(args.envmap, sanitize=args.sanitize)
    if args.method == "mc":
        backend.ensure_variant()
    coeffs = project(env, args.degree, method=args.method, sampler=args.sampler,
                     n_samples=args.samples, seed=args.seed)
    if args.plot_samples:
        _plot_samples(env, args.seed, args.plot_samples)
    if args.format != "ours":
        from ..engines import split
        from ..io_utils import write_text_atomic

        fmt, variant = split(args.format)
        text = fmt.write(coeffs.values, variant, env.name)
        if args.output:
            write_text_atomic(args.output, text)
            print(f"wrote {args.output} ({fmt.name} {variant}, {env.name}); judge it with `shbench gate "
                  f"--coefficients {args.output} --convention {fmt.name} --envmap {args.envmap}`",
                  file=sys.stderr)
        else:
            sys.stdout.write(text)
        return 0
    doc = coeffs.to_json()
    doc["envmap"] = env.name
    if args.method != "mc":
        for key in ("sampler", "samples", "seed"):
            doc[key] = None
    if args.output:
        write_json_atomic(args.output, doc)
    else:
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    return 0


def _plot_samples(env, seed: int, path) -> None:
    """``--plot-samples``: the sample directions of every MC sampler at N = 100 and 1000 (seed Fig. 6)."""
    from .. import backend
    from ..errors import UserError
    from ..io_utils import write_bytes_atomic
    from ..projection import SAMPLERS
    from ..report.seed_figures import sample_figure

    if not str(path).lower().endswith(".png"):
        raise UserError(f"--plot-samples writes a PNG; give a FILE.png, got {path!r}")
    backend.ensure_variant()
    png, _ = sample_figure(env, SAMPLERS, seed=seed, title=f"{env.name}: MC sample directions (seed {seed})")
    try:
        write_bytes_atomic(path, png)
    except OSError as error:
        raise UserError(f"cannot write {path}: {error}") from None
