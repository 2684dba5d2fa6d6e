"""``shbench score``: lighting estimates against ground-truth HDRIs on three noise-free spheres.

Exit 0 when scored (and every ``--fail-above`` limit holds), 1 when the set's
mean exceeds a ``--fail-above`` limit, 2 for bad input.
"""

from __future__ import annotations

import sys


def add_parser(sub):
    from ..gate.external import CONVENTIONS
    from ..scoring.metrics import METRICS
    from ..scoring.protocols import PROTOCOLS

    p = sub.add_parser(
        "score", help="score lighting predictions (SH or envmaps) against true HDRIs on three spheres",
        description="Render a diffuse, a glossy and a mirror sphere under each true HDRI and under every "
                    "prediction matched to it by file stem, with deterministic noise-free references (SH "
                    "predictions shaded as SH), and report RMSE, si-RMSE, angular error, PSNR and relative "
                    "RMSE per prediction and over the set. Writes results.csv, results.parquet, bands.csv, "
                    "score.json, summary.md and report.html.")
    p.add_argument("--truth", nargs="+", required=True, metavar="T",
                   help="ground-truth HDRIs: a folder of .exr/.hdr files, or the files")
    p.add_argument("--predictions", required=True, metavar="DIR",
                   help="folder of predictions matched to the truths by file stem (STEM.json, STEM-anything.exr, "
                        "in subfolders too): SH coefficient files or envmaps")
    p.add_argument("--convention", choices=CONVENTIONS,
                   help="convention of coefficient files that do not state theirs (as gate --convention)")
    p.add_argument("--protocol", default="shbench", choices=tuple(PROTOCOLS),
                   help="scoring protocol (default shbench: linear HDR; stylelight: their published settings)")
    p.add_argument("-o", "--output", default="reports/score", metavar="DIR",
                   help="folder for the results (default: reports/score)")
    p.add_argument("--fail-above", action="append", default=[], metavar="METRIC=VALUE",
                   help=f"exit 1 when the set's mean of METRIC ({', '.join(METRICS)}; SPHERE.METRIC for one "
                        "sphere) exceeds VALUE; repeatable")
    p.add_argument("--validate", type=int, default=1, metavar="N",
                   help="Mitsuba z-test of the references on N truths, evenly spread (default 1; 0: none)")
    p.add_argument("--no-diagnosis", action="store_true", help="skip the hypothesis-testing diagnosis")
    p.add_argument("--diagnose", type=int, default=50, metavar="N",
                   help="diagnose at most N SH predictions, evenly spread over the set (default 50; a second or "
                        "two each)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local (in process, default) or dask (a LocalCluster, or --scheduler): one task per truth")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="join an existing Dask cluster")
    p.add_argument("--workers", type=int, metavar="N", help="LocalCluster workers (default: cores / 2)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..errors import UserError
    from ..scoring.protocols import get_protocol
    from ..scoring.score import ScoreConfig, parse_thresholds, score, write_results
    from ..sweep.executors import make_executor

    protocol = get_protocol(args.protocol)
    thresholds = parse_thresholds(args.fail_above, protocol)
    if args.validate < 0:
        raise UserError(f"--validate must be >= 0, got {args.validate}")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if args.diagnose < 0:
        raise UserError(f"--diagnose must be >= 0, got {args.diagnose}")
    config = ScoreConfig(protocol=protocol.name, convention=args.convention,
                         diagnose=not args.no_diagnosis and args.diagnose > 0, diagnose_limit=args.diagnose)
    progress = None if args.quiet else (lambda text: print(f"shbench score: {text}", file=sys.stderr))
    executor = make_executor(args.executor, scheduler=args.scheduler, n_workers=args.workers)
    try:
        result = score(args.truth, args.predictions, protocol=protocol.name, convention=args.convention,
                       executor=executor, validate=args.validate, config=config, progress=progress)
    finally:
        executor.close()
    write_results(result, args.output)
    n = len({(r["truth"], r["prediction"]) for r in result.rows})
    print(f"scored {n} predictions against {len(result.truths)} truths in {result.seconds:.1f} s "
          f"(protocol {protocol.name}): {args.output}/summary.md")
    for problem in result.errors + result.failures:
        print(f"shbench score: warning: not scored: {problem}", file=sys.stderr)
    failed = result.failed_thresholds(thresholds)
    if failed:
        print("score gate failed: " + "; ".join(failed), file=sys.stderr)
        return 1
    return 0
