"""``shbench envmaps``: the bundled environment maps."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("envmaps", help="list the bundled environment maps (size, peak, mean radiance)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..envmap import EnvmapSummary, bundled_names, load_environment

    print(f"{'name':<12} {'size':>10} {'peak lum.':>12} {'mean radiance':>14}")
    for name in bundled_names():
        s = EnvmapSummary.of(load_environment(name))
        print(f"{s.name:<12} {s.width:>5}x{s.height:<4} {s.peak:>12.4g} {s.mean_radiance:>14.4g}")
    return 0
