"""Example predictions for ``shbench score``: estimates of the bundled maps from renders of the sphere,
and deliberately perturbed copies (yaw 37 deg, odd-band flip, channel swap, x pi, Babylon.js clamp).

    python examples/estimate_predictions.py OUTPUT_DIR [--render reference|mitsuba] [--maps city studio ...]

Writes OUTPUT_DIR/estimate/<map>.json, OUTPUT_DIR/<perturbation>/<map>.json and
OUTPUT_DIR/manifest.json (each copy's diagnosis); score them with
``shbench score --truth envmaps --predictions OUTPUT_DIR/yaw37 -o ...``.
"""

import argparse
import json

from harness.scoring.estimate import example_predictions

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("output", help="folder to write")
parser.add_argument("--render", choices=("reference", "mitsuba"), default="reference",
                    help="exact irradiance image (noise-free, default) or a Mitsuba ground truth")
parser.add_argument("--spp", type=int, default=256, help="Mitsuba samples per pixel (--render mitsuba)")
parser.add_argument("--maps", nargs="*", help="bundled maps (default: all)")
parser.add_argument("--scene", default="sphere")
args = parser.parse_args()
manifest = example_predictions(args.output, args.maps, scene=args.scene, render=args.render, spp=args.spp)
for name, entry in manifest["maps"].items():
    print(f"{name}: estimate {entry['estimate_rel_error']:.3g} from the exact projection")
    for copy, diagnosis in entry["copies"].items():
        if diagnosis is None:
            print(f"  {copy}: (not made: the map never exceeds the clamp)")
            continue
        for side in ("against_truth", "against_estimate"):
            d = diagnosis[side]
            print(f"  {copy} {side}: {d['hypothesis']}{' (partial)' if d['partial'] else ''} "
                  f"{json.dumps(d['parameters'])} given {d['given']:.3g} -> {d['residual']:.3g}")
print("sets (one parameter for all maps):")
for copy, entry in manifest["sets"].items():
    for side in ("against_truth", "against_estimate"):
        d = entry[side]
        print(f"  {copy} ({entry['maps']} maps) {side}: {d['hypothesis']}{' (partial)' if d['partial'] else ''} "
              f"{json.dumps(d['parameters'])} given {d['given']:.3g} -> {d['residual']:.3g}")
