"""``shbench bench``: time projection and shading against numpy, sphericart and ducc0; write JSON, print a table."""

from __future__ import annotations

import argparse
import sys

DEFAULT_OUTPUT = "reports/bench.json"


def add_parser(sub):
    p = sub.add_parser(
        "bench", help="time projection and shading side by side with numpy / sphericart / ducc0 baselines",
        description="Time exact quadrature, Monte Carlo projection, SH shading and brute-force irradiance "
                    "in one run (warm-up, median of repeats), beside plain numpy and sphericart + numpy "
                    "baselines; write every repeat, the machine, thread counts, versions, measured rates "
                    "and each case's floor to JSON, and print a table of times and ratios.")
    p.add_argument("-o", "--output", default=DEFAULT_OUTPUT,
                   help=f"results JSON to write (default: {DEFAULT_OUTPUT})")
    p.add_argument("--quick", action="store_true",
                   help="fewer repeats and a smaller time budget per implementation (same cases)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per implementation (default 9; 3 with --quick)")
    p.add_argument("--variant", default="auto", choices=("auto", "llvm_ad_rgb", "cuda_ad_rgb"),
                   help="Dr.Jit back-end (default: auto = CUDA if there is a GPU, else LLVM)")
    p.add_argument("--threads", type=int, default=None, help="threads for Dr.Jit and OpenMP; BLAS runs on one thread (default: all)")
    p.add_argument("--no-baselines", dest="baselines", action="store_false",
                   help="time only ours (skip numpy, sphericart and the brute force)")
    p.add_argument("--no-memory-check", dest="memory_check", action="store_false",
                   help="skip the 4096x2048 degree-16 peak-memory check in a fresh process")
    p.add_argument("--only", metavar="TEXT", default=None, help="run only cases whose id contains TEXT")
    p.add_argument("--large", action="store_true",
                   help="add the 4096x2048 quadrature at degrees 128 and 256 beside ducc0, and the degree-256 "
                        "first call in a fresh process (minutes on 2 cores)")
    p.add_argument("--scaling", action="store_true",
                   help="also measure warm quadrature time against degree (8-256) and map size (512x256-8192x4096) "
                        "with fitted exponents")
    # --scale shrinks every size: for smoke tests only, so not advertised
    p.add_argument("--scale", type=float, default=1.0, help=argparse.SUPPRESS)
    p.add_argument("--bigsweep", metavar="SIZES", nargs="?", const="10000,100000,1000000", default=None,
                   help="run the big-sweep case instead (issue 17, harness/bench/bigsweep.py): sweeps of SIZES points "
                        "(comma-separated; default 1e4,1e5,1e6), each in a fresh process; -o defaults to "
                        "reports/bigsweep/bench.json")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from pathlib import Path

    from ..backend import MAX_THREADS
    from ..bench import format_table, run_benchmark
    from ..errors import InputValueError
    from ..io_utils import write_json_atomic

    if args.repeats is not None and args.repeats < 1:
        raise InputValueError(f"--repeats must be >= 1, got {args.repeats}")
    if args.threads is not None and not 1 <= args.threads <= MAX_THREADS:
        raise InputValueError(f"--threads must be in 1..{MAX_THREADS}, got {args.threads}")
    if not args.scale > 0:
        raise InputValueError(f"--scale must be > 0, got {args.scale}")

    if args.bigsweep:
        from ..bench.bigsweep import main as bigsweep_main

        out = "reports/bigsweep/bench.json" if args.output == DEFAULT_OUTPUT else args.output
        return bigsweep_main(["-o", out, "--sizes", args.bigsweep])

    output = Path(args.output)
    if output.is_dir():  # checked now, not after minutes of timing
        raise InputValueError(f"-o {output} is a folder; name the JSON file to write")

    def progress(line):
        print(f"  {line}", file=sys.stderr, flush=True)

    result = run_benchmark(quick=args.quick, repeats=args.repeats, variant=args.variant, threads=args.threads,
                           baselines=args.baselines, memory_check=args.memory_check, scale=args.scale,
                           only=args.only, large=args.large, scaling=args.scaling,
                           progress=None if args.quiet else progress)
    write_json_atomic(args.output, result.to_json())
    print(format_table(result))
    print(f"\nresults: {args.output}")
    return 0
