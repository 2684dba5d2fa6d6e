"""The same bytes every time: ground truth, G-buffer, PRT, projection and shading on any run and thread count.

``mi.render``'s film scatter-adds samples into pixels with atomics in thread
order: the same 64^2 render at 128 spp per half differed by 1 ulp in 1-4
pixels in 5 of 7 repeats. The GT now replays Mitsuba's render loop and sums
each pixel in a fixed order (:func:`harness.render.groundtruth.render_pass`);
these tests check that it traces Mitsuba's very samples, that repeated renders
are byte-identical at a size that shows the race, and that every stage's
output is the same bytes with 1 or 2 Dr.Jit threads, BLAS/OpenMP thread
variables set or unset, and the optional extras (sphericart,
dask, polars) importable or not.
"""

from __future__ import annotations


import numpy as np
import pytest

from test_determinism_probe import RACE_RES, RACE_SPP, _scene, run_probe


def _mitsuba_scene(res, spp, sampler="multijitter"):
    from harness.envmap import load_environment
    from harness.scene.build import mitsuba_scene

    _, assets = _scene("sphere", res)
    return mitsuba_scene(assets, load_environment("city"), integrator={"type": "path", "max_depth": 2,
                                                                        "hide_emitters": True},
                         sampler=sampler, spp=spp)


@pytest.mark.parametrize("sampler", ["multijitter", "independent"])
def test_render_pass_traces_mitsubas_own_samples(variant, sampler):
    """At 1 spp no pixel has two samples, so mi.render's film is exact: our replay must equal it bit for bit."""
    import mitsuba as mi

    from harness.render.groundtruth import render_pass

    scene = _mitsuba_scene(32, 1, sampler)
    sums, used = render_pass(scene, 1, 123)
    reference = np.array(mi.render(scene, spp=1, seed=123))
    assert used == 1 and sums.shape == reference.shape == (32, 32, 4)
    assert np.array_equal(sums.astype(np.float32), reference)
    assert 0 < reference[..., 3].mean() < 1  # the sphere covers part of the image: alpha is exercised


def test_render_pass_is_mi_renders_mean_up_to_rounding(variant):
    """At 10 spp (multijitter rounds it up to its grid) the means differ from mi.render's by float32 rounding only."""
    import mitsuba as mi

    from harness.render.groundtruth import render_pass

    scene = _mitsuba_scene(32, 10)
    sums, used = render_pass(scene, 10, 9)
    reference = np.array(mi.render(scene, spp=10, seed=9), dtype=np.float64)
    assert used == scene.sensors()[0].sampler().sample_count() > 10
    mean = sums / used
    scale = np.abs(reference).max()
    assert np.abs(mean - reference).max() <= 16 * np.finfo(np.float32).eps * scale
    # and it is not a different estimate that happens to be close: another seed differs by noise
    other = np.array(mi.render(scene, spp=10, seed=10), dtype=np.float64)
    assert np.abs(other - reference).max() > 1e3 * np.abs(mean - reference).max()


def test_ground_truth_is_the_same_bytes_on_every_run(variant):
    """Three cold renders of a GT that showed the race on 3 of 3 runs with mi.render's film."""
    from harness.envmap import load_environment
    from harness.render import GroundTruthSettings, render_ground_truth

    _, assets = _scene("sphere", RACE_RES)
    env = load_environment("city")
    settings = GroundTruthSettings(spp=RACE_SPP, variant="llvm_ad_rgb")
    first = render_ground_truth(assets, env, settings, cache=False)
    for _ in range(2):
        again = render_ground_truth(assets, env, settings, cache=False)
        assert again.halves.tobytes() == first.halves.tobytes()
    assert not np.array_equal(first.halves[0], first.halves[1])  # two independent halves


def test_film_atomic_cache_entries_are_not_reused(tmp_path, variant):
    """Entries of format 2 (mi.render's film, thread-order bytes) are another key, and unreadable under this one."""
    import warnings

    from harness.envmap.synthetic import constant
    from harness.render import GroundTruthCache, GroundTruthSettings, cache_key, ground_truth_inputs
    from harness.render.cache import ArrayCache

    _, assets = _scene("sphere", 8)
    env = constant((0.5, 1.0, 2.0), 16, 32)
    inputs = ground_truth_inputs(assets, env, GroundTruthSettings(spp=8, variant="llvm_ad_rgb"), "llvm_ad_rgb")
    assert inputs["format"] == 3
    key = cache_key(inputs)
    assert cache_key(dict(inputs, format=2)) != key  # an old entry is never looked up ...
    old = ArrayCache(tmp_path, label="ground-truth", format=2)
    old.store_arrays(key, {"batches": np.zeros((1, 2, 8, 8, 4), np.float32), "used": np.ones((1, 2), np.int64)},
                     {"inputs": inputs})
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert GroundTruthCache(tmp_path).load(key) is None  # ... and one filed under a new key is refused


# ------------------------------------------------------------ across thread counts and installs


def _same_except(a: dict, b: dict, *ignored) -> list[str]:
    return [k for k in a if k not in ignored and a[k] != b[k]]


def test_every_stage_is_the_same_bytes_across_threads_blas_settings_and_extras():
    """1 Dr.Jit thread, BLAS/OpenMP on 1 thread, extras present  vs  2 threads, variables unset, extras absent."""
    one = run_probe({"SHBENCH_THREADS": 1, "OPENBLAS_NUM_THREADS": 1, "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1})
    two = run_probe({"SHBENCH_THREADS": 2, "SHBENCH_PROBE_NO_EXTRAS": 1})
    assert (one["threads"], two["threads"]) == (1, 2)
    assert two["extras"] == []
    assert _same_except(one, two, "threads", "extras") == []




_STATISTICS_PROBE = """
import hashlib, numpy as np
from harness.metrics import error_statistics_batch
rng = np.random.default_rng(0)
y = rng.uniform(0.1, 2.0, (20000, 3))                      # a 128^2 sweep's judged pixels, 28 points a unit
x = y[..., None] + rng.normal(0.0, 0.05, (20000, 3, 28))
out = error_statistics_batch(y, x, rng.uniform(1e-4, 2e-4, (20000, 3)))
print(hashlib.sha256(b"".join(np.ascontiguousarray(out[k]).tobytes() for k in sorted(out))).hexdigest())
"""


def test_point_statistics_are_the_same_bytes_on_one_and_two_blas_threads():
    """A Dask worker runs 1 BLAS thread, the in-process sweep 2: a BLAS product over the (M*3) pixel values
    (OpenBLAS splits it across threads) gave rel_mse bits that depended on which (the default sweep on a
    LocalCluster differed from the in-process one in 1575 MC rows)."""
    import os
    import subprocess
    import sys

    digests = set()
    for threads in ("1", "2"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads)
        digests.add(subprocess.run([sys.executable, "-c", _STATISTICS_PROBE], env=env, check=True,
                                   capture_output=True, text=True).stdout.strip())
    assert len(digests) == 1


_BLAS_PROBE = """
import harness, scipy.linalg, threadpoolctl, os
print(sorted({i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"}),
      os.environ["OPENBLAS_NUM_THREADS"])
"""


def test_blas_runs_on_one_thread_whatever_the_thread_variables():
    """``import harness`` pins every BLAS to one thread, numpy's loaded before it and scipy's loaded after
    (OpenBLAS's multi-threaded products are other bits than one-threaded ones on some CPUs)."""
    import os
    import subprocess
    import sys

    for threads in ("2", "4"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
        out = subprocess.run([sys.executable, "-c", _BLAS_PROBE], env=env, check=True, capture_output=True,
                             text=True).stdout.split()
        assert out == ["[1]", "1"]
