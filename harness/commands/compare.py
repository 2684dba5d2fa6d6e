"""``shbench compare``: which points got significantly worse or better between two results folders.

Significance-aware, as asv's ``compare`` is (:mod:`harness.sweep.compare`): a
point is worse only when its difference exceeds both runs' combined
GT-noise uncertainty at one family-wise false-alarm rate (Sidak) *and* the
ratio threshold ``--factor``.
"""

from __future__ import annotations

import math
import warnings


def add_parser(sub):
    from ..sweep.compare import DEFAULT_ALPHA, DEFAULT_FACTOR

    p = sub.add_parser("compare", help="significant per-point changes between two results folders",
                       description="Match the points of DIR_A and DIR_B by (scene, envmap, method, sampler, "
                                   "n_samples, seed, window, transport, degree). For rel_rmse_debiased (default) a "
                                   "point is worse/better only when the change of its squared error exceeds both "
                                   "runs' GT-noise standard errors at one family-wise rate --alpha (Sidak over all "
                                   "points) and the ratio exceeds --factor; other metrics by --factor alone.")
    p.add_argument("a", metavar="DIR_A", help="results folder (before)")
    p.add_argument("b", metavar="DIR_B", help="results folder (after)")
    p.add_argument("--metric", default="rel_rmse_debiased", help="metric column (default: rel_rmse_debiased)")
    p.add_argument("--alpha", type=float, default=DEFAULT_ALPHA,
                   help=f"family-wise false-alarm rate over all points (default {DEFAULT_ALPHA:g})")
    p.add_argument("--factor", type=float, default=DEFAULT_FACTOR,
                   help=f"ratio a change must also exceed (default {DEFAULT_FACTOR:g}, as asv)")
    p.add_argument("--top", type=int, default=20, help="show the N first changes, worse first (default 20; 0 = all)")
    p.add_argument("--fail-on-worse", action="store_true", help="exit 1 when any point is worse")
    p.add_argument("-o", "--output", help="write every matched point as CSV (with z and verdict)")
    p.set_defaults(func=run)
    return p


def _fmt(value, width: int = 11) -> str:
    if value is None:
        return f"{'–':>{width}}"
    if math.isinf(value):
        return f"{'inf' if value > 0 else '-inf':>{width}}"
    return f"{value:{width}.4g}"


def _ground_truth_differences(a, b) -> str:
    """"resolution 32 vs 64, ..." for the ``ground_truth`` settings that differ between two results
    folders' results.json (empty where they agree, or where either has no readable results.json)."""
    import json
    from pathlib import Path

    settings = []
    for folder in (a, b):
        try:
            doc = json.loads((Path(folder) / "results.json").read_text())
            settings.append(dict(doc["provenance"]["config"]["ground_truth"]))
        except (OSError, ValueError, KeyError, TypeError):
            return ""
    keys = [k for k in settings[0] if k in settings[1] and settings[0][k] != settings[1][k] and k != "variant"]
    return ", ".join(f"{k} {settings[0][k]} vs {settings[1][k]}" for k in keys)


def run(args) -> int:
    from ..errors import UserError
    from ..io_utils import write_text_atomic
    from ..sweep.compare import compare_rows
    from ..sweep.results import IDENTITY, METRICS, read_csv

    if args.metric not in METRICS:
        raise UserError(f"unknown metric {args.metric!r}; choose one of {', '.join(METRICS)}")
    if not 0 < args.alpha < 1:
        raise UserError(f"--alpha must be in (0, 1), got {args.alpha}")
    if args.top < 0:
        raise UserError(f"--top must be >= 0 (0: all), got {args.top}")
    if not args.factor >= 1:
        raise UserError(f"--factor must be >= 1, got {args.factor}")
    rows_a = read_csv(f"{args.a}/results.csv")
    rows_b = read_csv(f"{args.b}/results.csv")
    differing = _ground_truth_differences(args.a, args.b)
    if differing:
        warnings.warn(f"the two sweeps' ground truths were made with other settings ({differing}): a matched "
                      "point compares SH against different renders", stacklevel=2)
    cmp = compare_rows(rows_a, rows_b, args.metric, alpha=args.alpha, factor=args.factor)
    if not cmp.changes:
        raise UserError(f"{args.a} and {args.b} share no point; were they run with overlapping configs?")
    ratios = [c.ratio for c in cmp.changes if c.ratio and 0 < c.ratio < math.inf]
    geo = math.exp(sum(math.log(r) for r in ratios) / len(ratios)) if ratios else float("nan")
    worse, better = cmp.count("worse"), cmp.count("better")
    test = (f"significant at family-wise alpha {cmp.alpha:g} (Sidak over {cmp.n_tested} points: |z| > "
            f"{cmp.z_crit:.2f}) and ratio > {cmp.factor:g}" if cmp.z_crit is not None else
            f"ratio > {cmp.factor:g} (no standard error for this metric: not significance-tested)")
    print(f"{len(cmp.changes)} matched points ({cmp.only_a} only in A, {cmp.only_b} only in B); {args.metric}: "
          f"{worse} worse, {better} better, {len(cmp.changes) - worse - better} unchanged; {test}; "
          f"geometric-mean ratio B/A {geo:.4g}")
    shown = cmp.changes if args.top == 0 else cmp.changes[: args.top]
    print(f"{'point':<70} {'A':>11} {'B':>11} {'B/A':>8} {'z':>8}  verdict")
    for c in shown:
        label = " ".join(f"{k}={v}" for k, v in zip(IDENTITY, c.key) if v is not None)
        print(f"{label:<70} {_fmt(c.a)} {_fmt(c.b)} {_fmt(c.ratio, 8)} {_fmt(c.z, 8)}  {c.verdict}")
    if args.output:
        lines = [",".join(IDENTITY + ("a", "b", "ratio", "z", "verdict"))]
        for c in cmp.changes:
            lines.append(",".join("" if v is None else repr(v) if isinstance(v, float) else str(v)
                                  for v in (*c.key, c.a, c.b, c.ratio, c.z, c.verdict)))
        write_text_atomic(args.output, "\n".join(lines) + "\n")
    return 1 if args.fail_on_worse and worse else 0
