"""``shbench compare``: per-point differences between two results folders (before/after)."""

from __future__ import annotations

import math


def add_parser(sub):
    p = sub.add_parser("compare", help="per-point metric differences between two results folders",
                       description="Match the points of DIR_A and DIR_B by (scene, envmap, method, sampler, "
                                   "n_samples, seed, window, degree) and print the change of --metric.")
    p.add_argument("a", metavar="DIR_A", help="results folder (before)")
    p.add_argument("b", metavar="DIR_B", help="results folder (after)")
    p.add_argument("--metric", default="rel_rmse_debiased", help="metric column (default: rel_rmse_debiased)")
    p.add_argument("--top", type=int, default=20, help="show the N largest changes (default 20; 0 = all)")
    p.add_argument("-o", "--output", help="write every matched point as CSV")
    p.set_defaults(func=run)
    return p


def compare_rows(rows_a, rows_b, metric: str):
    """Matched points: list of (key, a, b, b - a, b / a), plus counts of unmatched keys."""
    from ..sweep.results import point_key

    a = {point_key(r): r.get(metric) for r in rows_a}
    b = {point_key(r): r.get(metric) for r in rows_b}
    matched = []
    for key in a.keys() & b.keys():
        va, vb = a[key], b[key]
        diff = vb - va if va is not None and vb is not None else None
        ratio = vb / va if va not in (None, 0) and vb is not None else None
        matched.append((key, va, vb, diff, ratio))
    matched.sort(key=lambda m: -abs(math.log(m[4])) if m[4] and m[4] > 0 else 0)
    return matched, len(a.keys() - b.keys()), len(b.keys() - a.keys())


def run(args) -> int:
    from ..errors import UserError
    from ..io_utils import write_text_atomic
    from ..sweep.results import IDENTITY, METRICS, read_csv

    if args.metric not in METRICS:
        raise UserError(f"unknown metric {args.metric!r}; choose one of {', '.join(METRICS)}")
    rows_a = read_csv(f"{args.a}/results.csv")
    rows_b = read_csv(f"{args.b}/results.csv")
    matched, only_a, only_b = compare_rows(rows_a, rows_b, args.metric)
    if not matched:
        raise UserError(f"{args.a} and {args.b} share no point; were they run with overlapping configs?")
    ratios = [m[4] for m in matched if m[4] and m[4] > 0]
    worse = sum(1 for r in ratios if r > 1)
    better = sum(1 for r in ratios if r < 1)
    geo = math.exp(sum(math.log(r) for r in ratios) / len(ratios)) if ratios else float("nan")
    print(f"{len(matched)} matched points ({only_a} only in A, {only_b} only in B); {args.metric}: "
          f"{worse} worse, {better} better, {len(matched) - worse - better} unchanged; geometric-mean ratio B/A {geo:.4g}")
    shown = matched if args.top == 0 else matched[: args.top]
    print(f"{'point':<70} {'A':>11} {'B':>11} {'B/A':>8}")
    for key, va, vb, _, ratio in shown:
        label = " ".join(f"{k}={v}" for k, v in zip(IDENTITY, key) if v is not None)
        fmt = lambda v: f"{v:11.4g}" if v is not None else f"{'–':>11}"  # noqa: E731
        print(f"{label:<70} {fmt(va)} {fmt(vb)} {ratio:8.3f}" if ratio else f"{label:<70} {fmt(va)} {fmt(vb)} {'–':>8}")
    if args.output:
        lines = [",".join(IDENTITY + ("a", "b", "difference", "ratio"))]
        for key, va, vb, diff, ratio in matched:
            lines.append(",".join("" if v is None else repr(v) if isinstance(v, float) else str(v)
                                  for v in (*key, va, vb, diff, ratio)))
        write_text_atomic(args.output, "\n".join(lines) + "\n")
    return 0
