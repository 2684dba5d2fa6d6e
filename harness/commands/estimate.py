"""``shbench estimate``: SH lighting from an HDR image of a Lambertian object of known geometry (a baseline)."""

from __future__ import annotations

import json
import sys


def add_parser(sub):
    p = sub.add_parser("estimate", help="estimate SH lighting from an HDR image of a Lambertian scene (least squares)",
                       description="Recover the SH lighting of IMAGE, a linear HDR render (EXR/HDR; alpha = "
                                   "coverage) of the Lambertian scene --scene seen through its own camera: least "
                                   "squares through Ahat_l over the fully covered pixels (Ramamoorthi and Hanrahan "
                                   "2001). Odd l >= 3 are invisible (Ahat_l = 0) and flagged unobservable. Writes "
                                   "our coefficient JSON, as `shbench project` does, readable by `shbench gate "
                                   "--coefficients` and `shbench score`.")
    p.add_argument("image", metavar="IMAGE", help="linear HDR image (.exr, .hdr) rendered with the scene's camera")
    p.add_argument("--scene", "-s", required=True, help="bundled scene name (scenes/*.toml) or a scene TOML file")
    p.add_argument("--degree", "-L", type=int, default=2,
                   help="highest SH degree estimated (default 2: the part a Lambertian image reveals in practice)")
    p.add_argument("--subpixel", type=int, default=None,
                   help="G-buffer sub-samples per pixel side (default 4: a render's box-filtered pixels; 1 for "
                        "pixel-centre images such as harness's exact references)")
    p.add_argument("--envmap", help="name of the lighting, written into the JSON for `gate` and `score` (optional)")
    p.add_argument("-o", "--output", help="JSON file to write (default: print to stdout)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..io_utils import write_json_atomic
    from ..scoring.estimate import estimate_from_file

    from ..scoring.estimate import DEFAULT_SUBPIXEL

    estimate = estimate_from_file(args.image, args.scene, degree=args.degree,
                                  subpixel=DEFAULT_SUBPIXEL if args.subpixel is None else args.subpixel)
    doc = estimate.to_json(envmap=args.envmap, image=str(args.image))
    if args.output:
        write_json_atomic(args.output, doc)
        hidden = len(doc["unobservable"])
        print(f"wrote {args.output}: degree {estimate.degree} from {estimate.pixels} pixels of {estimate.scene}, "
              f"residual {estimate.residual_rel_rmse:.3g} (relative RMS)"
              + (f"; {hidden} coefficients unobservable (set to 0)" if hidden else ""), file=sys.stderr)
    else:
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    return 0
