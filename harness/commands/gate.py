"""``shbench gate``: the CI accuracy gate (exit 0 all pass, 1 any fails, 2 usage or config error)."""

from __future__ import annotations

import argparse
import sys


def add_parser(sub):
    from ..gate.external import CONVENTIONS

    p = sub.add_parser(
        "gate", help="CI accuracy gate: a fixed small sweep checked against physics-derived limits",
        description="Run the gate's fixed sweep (default configs/gate.toml), check every rule (validation, "
                    "accuracy, noise budget, curve shapes, regression against a stored baseline) and print "
                    "a table. Writes gate.json and gate.md. Exit 0 when every check passes, 1 when any fails, "
                    "2 for a usage or configuration error.")
    p.add_argument("--config", metavar="FILE", help="gate TOML (default: configs/gate.toml)")
    p.add_argument("--baseline", metavar="FILE", help="regression baseline (default: the config's regression.baseline)")
    p.add_argument("--update-baseline", action="store_true",
                   help="rewrite the baseline from this run instead of checking against it")
    p.add_argument("-o", "--output", default="reports/gate", metavar="DIR",
                   help="folder for gate.json, gate.md and error maps of failures (default: reports/gate)")
    p.add_argument("--coefficients", metavar="FILE.json",
                   help="judge these SH coefficients (ours, or a plain list with --convention) against Mitsuba")
    p.add_argument("--convention", choices=CONVENTIONS,
                   help="convention of --coefficients: ours, three.js (SphericalHarmonics3.toArray()), babylon "
                        "(SphericalHarmonics triplets or SphericalPolynomial), filament (cmgen sh.txt: --sh-shader, "
                        "raw or irradiance) or unity (SphericalHarmonicsL2 27 floats, or unity_SHAr ... unity_SHC); "
                        "the engine's own file form is recognised")
    p.add_argument("--envmap", metavar="NAME|FILE",
                   help="envmap the --coefficients were computed from (default: the file's 'envmap' field)")
    p.add_argument("--sanitize", action="store_true",
                   help="set NaN/Inf/large negative envmap texels to 0 instead of refusing (config: sanitize = true)")
    p.add_argument("--brief", action="store_true", help="print only failed and unresolved checks")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
    p.add_argument("--mutate", metavar="NAME", help=argparse.SUPPRESS)  # demonstration: a broken pipeline
    p.add_argument("--derive-limits", action="store_true", help=argparse.SUPPRESS)  # maintainers: print limits
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..errors import UserError
    from ..gate import load_config, run_gate
    from ..gate.report import table, verdict

    if (args.convention or args.envmap) and not args.coefficients:
        raise UserError("--convention and --envmap describe --coefficients; give --coefficients FILE.json too")
    config = load_config(args.config)
    if args.sanitize:
        from dataclasses import replace

        config = replace(config, sanitize=True)
    external = None
    if args.coefficients:
        from ..gate.external import load_external

        external = load_external(args.coefficients, args.convention, args.envmap)

    def progress(text: str) -> None:
        print(f"gate: {text}", file=sys.stderr, flush=True)

    result = run_gate(config, output=args.output, baseline=args.baseline, update_baseline=args.update_baseline,
                      external=external, mutation=args.mutate, progress=None if args.quiet else progress)
    shown = [c for c in result.checks if c.status != "pass"] if args.brief else result.checks
    if shown:
        print(table(shown))
        print()
    if external is not None:
        print(_diagnosis(external, result))
    glossy = [c.detail.split("; diagnosis: ", 1)[1] for c in result.checks
              if c.rule == "glossy" and c.status == "fail" and "; diagnosis: " in c.detail]
    for note in dict.fromkeys(glossy):  # one line per distinct diagnosis (all failed glossy checks share it)
        print(f"glossy diagnosis: {note}")
    print(f"{verdict(result.checks)} ({len(result.checks)} checks, k = {result.k:.2f}, {result.seconds:.1f} s); "
          f"wrote {result.output}/gate.md and gate.json")
    if args.derive_limits:
        from ..gate.derive import limits_toml

        print("\n" + limits_toml(config, result.measurements))
    if result.baseline_written:
        print(f"baseline written to {result.baseline_written}")
    return result.exit_code


def _diagnosis(external, result) -> str:
    """The diagnosis line for brought coefficients, with the probe's gate error next to the exact projection's."""
    from ..gate.external import diagnosis_text
    from ..gate.measure import load_lighting
    from ..projection import project

    env = load_lighting(external.lighting)
    exact = project(env, external.degree).values
    text = diagnosis_text(external.values, exact, external=external, env=env)
    errors = "; ".join(f"{p.group.label}: gate error {p.error.rel_rmse_debiased:.4g} (exact projection "
                       f"{p.exact.rel_rmse_debiased:.4g}, unwindowed)" for p in result.measurements.external)
    return f"diagnosis ({external.lighting.label}, {external.convention}): {text}" + (f"\n  {errors}" if errors else "")
