"""``shbench representations``: irradiance over the sphere of every lighting representation (no scene, no path tracer)."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("representations",
                       help="irradiance error over the sphere of SH, ZH3, Geomerics L1, ambient cube/dice, SG",
                       description="Fit every registered lighting representation (harness.representations) to "
                                   "each envmap and print its irradiance error over 16384 uniform normals against "
                                   "the exact irradiance (Probulator's measurement), with floats per channel and "
                                   "min E / mean E.")
    p.add_argument("envmaps", nargs="*", metavar="ENVMAP", help="envmaps (default: every bundled one)")
    p.add_argument("--names", default=None, help="comma-separated representation names (default: all)")
    p.add_argument("--list", action="store_true", help="list the registered representations and exit")
    p.add_argument("--points", type=int, default=16384, help="uniform normals the error is taken over (default 16384)")
    p.add_argument("-o", "--output", default=None, help="also write the numbers as JSON to this file")
    p.add_argument("--compare-probulator", default=None, metavar="PROBE_DIR",
                   help="instead, compare with Probulator (troughton/Probulator zh3-solver): PROBE_DIR holds its "
                        "Data/Probes/*.hdr; prints Probulator's recorded RMS beside shbench's, and the ratios to L1")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..envmap import bundled_names, load_environment
    from ..envmap.environment import require_light
    from ..io_utils import write_json_atomic
    from ..representations import get_representation, representation_names
    from ..representations.sphere_metric import sphere_errors

    if args.compare_probulator:
        return _compare_probulator(args)
    if args.list:
        for name in representation_names():
            rep = get_representation(name)
            print(f"{name:<22} {rep.floats_per_channel:>3} floats/channel  {rep.citation}")
        return 0
    names = [n.strip() for n in args.names.split(",") if n.strip()] if args.names else list(representation_names())
    for n in names:
        get_representation(n)  # an unknown name is a one-line error before any work
    if args.points < 16:
        from ..errors import UserError

        raise UserError(f"--points must be >= 16, got {args.points}")
    envmaps = args.envmaps or list(bundled_names())
    doc = {}
    for env_name in envmaps:
        env = require_light(load_environment(env_name), env_name, "choose a map with light")
        rows = sphere_errors(env, names, points=args.points)
        doc[env_name] = [r.to_dict() for r in rows]
        print(f"{env_name}: relative RMS irradiance error over the sphere")
        print(f"  {'representation':<22} {'floats':>6} {'rel. RMS':>9} {'max':>8} {'min E/mean E':>12}")
        for r in rows:
            print(f"  {r.representation:<22} {r.floats_per_channel:>6} {100 * r.rel_rmse:>8.2f}% "
                  f"{100 * r.max_rel_error:>7.1f}% {r.min_irradiance_rel:>12.3f}")
    if args.output:
        write_json_atomic(args.output, {"metric": f"irradiance over the sphere ({args.points} Fibonacci normals, "
                                                  "exact irradiance of degree-64 quadrature SH)", "envmaps": doc})
    return 0


def _compare_probulator(args) -> int:
    """Side-by-side table: Probulator's recorded irradiance RMS, the same metric in shbench, shbench's sphere metric."""
    from pathlib import Path

    from ..errors import UserError
    from ..io_utils import write_json_atomic
    from ..representations import paper_probulator as pp

    results = pp.load_results()
    directory = Path(args.compare_probulator)
    paths = [directory / f"{name}.hdr" for name in pp.PROBES]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise UserError(f"--compare-probulator: missing probe files {', '.join(missing)} "
                        "(Probulator's Data/Probes directory holds them)")
    rows = [r for path in paths for r in pp.compare_probe(path, results=results, points=args.points)]
    print("Irradiance error: Probulator CLI (MCIS reference, RMS of E/pi over 256x128 pixels) | the same metric "
          "in shbench (exact reference) | that, area-weighted | shbench sphere metric (rel. RMS, Fibonacci)")
    print(f"  {'probe':<7} {'exp.':<6} {'representation':<21} {'Probulator':>11} {'shbench(P)':>11} "
          f"{'(P) area':>11} {'sphere':>8}")
    for r in rows:
        printed = f"{r.probulator_rms:11.5f}" if r.probulator_rms is not None else f"{'-':>11}"
        print(f"  {r.probe:<7} {r.experiment:<6} {r.representation:<21} {printed} "
              f"{r.shbench_probulator_rms:11.5f} {r.shbench_probulator_area_rms:11.5f} "
              f"{100 * r.shbench_sphere_rel_rmse:7.2f}%")
    table = pp.ratio_table(rows)
    exps = [e for e in pp.EXPERIMENTS if e != "SHL1"]
    print("Error / L1 error, and the fraction of the L1 -> L2 gap closed (mean: geometric mean of ratios over probes):")
    header = "".join(f"{e + '/L1':>10}" for e in exps) + "".join(f"{'gap ' + e:>10}" for e in exps if e != "SHL2")
    print(f"  {'metric':<23} {'probe':<7}{header}")
    for metric, per in table.items():
        for probe, entry in per.items():
            cells = "".join(f"{entry[e]:10.3f}" for e in exps) + "".join(
                f"{entry['gap:' + e]:10.3f}" for e in exps if e != "SHL2")
            print(f"  {metric:<23} {probe:<7}{cells}")
    if args.output:
        write_json_atomic(args.output, {"provenance": results.get("provenance"),
                                        "rows": [r.__dict__ for r in rows], "ratios": table})
    return 0
