"""Stage probe for the determinism tests: SHA-256 of every stage's output, run in a fresh interpreter.

``python tests/test_determinism_probe.py`` prints one JSON line; :func:`run_probe`
runs it with chosen thread variables and, optionally, another install's
python. No pytest import here: the bare install of
tests/test_determinism_install.py has only shbench's required dependencies.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# The optional extras whose presence could change a code path. ducc0 and threadpoolctl are not: the
# quadrature's row FFT is ducc0's and BLAS is pinned to one thread through threadpoolctl on every
# install (required dependencies).
EXTRAS = ("sphericart", "polars", "dask", "distributed")
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "SHBENCH_THREADS")
# A GT that shows the film's race today: sphere under city, 64^2, 256 spp (two halves of 128).
RACE_RES, RACE_SPP = 64, 256


def _scene(name, res):
    from harness.scene import build_assets, load_scene

    spec = load_scene(name).with_resolution(res)
    return spec, build_assets(spec)


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


class _BlockExtras:
    """Meta-path finder that makes the optional extras unimportable (an install without them)."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in EXTRAS:
            raise ImportError(f"{name} blocked: probing an install without the optional extras")
        return None


def _upsampled(env, factor: int):
    """``env`` with every texel repeated ``factor`` x ``factor`` times (a larger map of the same kind)."""
    from harness.envmap.environment import Environment

    bitmap = np.repeat(np.repeat(env.bitmap, factor, axis=0), factor, axis=1)
    return Environment(np.ascontiguousarray(bitmap), env.to_world, f"{env.name}x{factor}", env.source)


def probe() -> dict:
    """SHA-256 of every stage's output on a small, race-revealing workload (run in a subprocess)."""
    if os.environ.get("SHBENCH_PROBE_NO_EXTRAS"):
        sys.meta_path.insert(0, _BlockExtras())
    import drjit as dr

    from harness import backend
    from harness.envmap import load_environment
    from harness.projection import project
    from harness.render import (
        GroundTruthSettings,
        build_gbuffer,
        render_ground_truth,
        shade_sh,
    )
    from harness.render.prt import PRTSettings, prt_transfer

    backend.use_variant("llvm_ad_rgb")
    env = load_environment("city")
    _, sphere = _scene("sphere", RACE_RES)
    gt = render_ground_truth(sphere, env, GroundTruthSettings(spp=RACE_SPP, variant="llvm_ad_rgb"), cache=False)
    gbuffer = build_gbuffer(sphere, subpixel=2)
    quadrature = project(env, 8, method="quadrature")
    # 2048 x 1024: the row stage's chunks on two threads, the DFT product at degree 16, ducc0's FFT at 64
    wide_map = _upsampled(load_environment("sunset"), 2)
    wide = project(wide_map, 16, method="quadrature")
    wide_fft = project(wide_map, 64, method="quadrature")
    mc = {s: project(env, 8, method="mc", sampler=s, n_samples=20_000, seed=3) for s in ("uniform", "importance")}
    _, donut = _scene("donut", 24)
    donut_gbuffer = build_gbuffer(donut, subpixel=1)
    prt = prt_transfer(donut, donut_gbuffer, 3, PRTSettings(rays=16, bounces=-1), cache=False)
    from harness.scene import rotation_matrix
    from harness.sh.rotation import rotate_coefficients

    rotated = rotate_coefficients(wide.values, rotation_matrix((1.0, 2.0, 0.5), 70.0))

    return {
        "threads": int(dr.thread_count()),
        "extras": sorted(m for m in EXTRAS if m in sys.modules),
        "ground_truth": _digest(gt.halves),
        "gbuffer": _digest(gbuffer.normals, gbuffer.positions, gbuffer.albedo, gbuffer.hit_fraction,
                           gbuffer.view_directions),
        "quadrature": _digest(quadrature.values),
        "quadrature_wide": _digest(wide.values),
        "quadrature_fft": _digest(wide_fft.values),
        "mc": {s: _digest(c.values) for s, c in mc.items()},
        "shading": _digest(shade_sh(gbuffer, quadrature)),
        "rotation": _digest(rotated),
        "prt": _digest(prt.matrix, prt.difference),
        "prt_shading": _digest(prt.shade(quadrature.values[: prt.matrix.shape[2]])),
    }


def run_probe(env_changes: dict, python: str = sys.executable, timeout: float = 600) -> dict:
    """Run :func:`probe` in a fresh interpreter with ``env_changes`` (None: unset the variable)."""
    env = dict(os.environ)
    for name in THREAD_VARS + ("SHBENCH_PROBE_NO_EXTRAS",):
        env.pop(name, None)
    for name, value in env_changes.items():
        if value is not None:
            env[name] = str(value)
    result = subprocess.run([python, str(Path(__file__).resolve())], cwd=ROOT, env=env,
                            capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])



if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    print(json.dumps(probe()))
