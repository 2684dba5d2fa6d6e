"""Every fast path against a slow one: same numbers to the fast path's precision.

Fast paths (issue 6): the quadrature's direct low-frequency DFT, per-m
column weights and cached rotations (float64, so compared at float64
rounding); the fused Dr.Jit evaluator with numpy I/O read and written in place
and its Dr.Jit entry points (float32); the MC kernel with one lane per segment,
its frozen replay and in-kernel sphere mapping (float32 terms, float64 sums);
the bench's numpy and sphericart baselines (which are themselves slow paths
of the same quantities). No timings here: speed is the bench's business.
"""

import os
import signal

import numpy as np
import pytest
from conftest import random_directions
from slow_paths import (column_weights_dense, mc_rounding_scale, mc_terms, project_latlong_fft,
                        project_mc_numpy, project_mc_scatter, row_fourier_fft)

from harness.bench import baselines
from harness.conventions import n_coefficients
from harness.envmap import Environment, load_environment, synthetic
from harness.projection import quadrature
from harness.projection.montecarlo import SAMPLERS, project_mc
from harness.sh.basis import sh_basis
from harness.sh.convolution import clamped_cosine_per_coefficient
from harness.sh.rotation import rotation_matrix

EPS32 = float(np.finfo(np.float32).eps)
# Both quadratures are float64 sums of ~1e5 terms in different orders.
FLOAT64_SUMS = 1e-12


def relative_error(estimate, reference):
    return np.linalg.norm(estimate - reference) / np.linalg.norm(reference)


def evaluation_tolerance(degree: int) -> float:
    """Bound on |float32 fused sum - float64 sum| in units of sum_i |k_i c_i Y_i(n)|.

    Normals rounded to float32 (1 eps), the q_l^m recurrence (~l roundings)
    and one rounding per accumulated term: measured <= (L + 1) eps for
    L <= 24; 4 (L + 2) eps leaves room without hiding a wrong term (a wrong
    coefficient moves the sum by O(|c Y|), i.e. ~1e7 eps).
    """
    return 4 * (degree + 2) * EPS32


# ----------------------------------------------------------------- quadrature
@pytest.mark.parametrize("shape", [(17, 34), (2, 5), (3, 1), (33, 7), (64, 128), (65, 130)])
@pytest.mark.parametrize("degree", [0, 1, 2, 5, 8, 13])
def test_quadrature_equals_full_fft_version(rng, shape, degree):
    """Odd/tiny widths included: W < 2L+1 aliases frequencies, which the DFT table must reproduce."""
    bitmap = rng.uniform(0, 1, shape + (3,))
    fast = quadrature.project_latlong(bitmap, degree)
    slow = project_latlong_fft(bitmap, degree)
    assert relative_error(fast, slow) < FLOAT64_SUMS


def test_quadrature_with_rotation_and_high_degree_equals_full_fft_version(rng):
    bitmap = rng.uniform(0, 1, (40, 80, 3)).astype(np.float32)
    rot = rotation_matrix([0.3, -1, 2], 70)
    for degree in (20, 32):
        fast = quadrature.project_latlong(bitmap, degree, rot)
        slow = project_latlong_fft(bitmap, degree, rot)
        assert relative_error(fast, slow) < FLOAT64_SUMS


def test_quadrature_chunking_does_not_change_the_result(rng, monkeypatch):
    """Rows go through the DFT in chunks; one row per chunk must give the same numbers."""
    bitmap = rng.uniform(0, 1, (31, 64, 3))
    whole = quadrature.project_latlong(bitmap, 6)
    monkeypatch.setattr(quadrature, "CHUNK_ELEMENTS", 1)
    quadrature._column_weights_by_m.cache_clear()
    try:
        chunked = quadrature.project_latlong(bitmap, 6)
    finally:
        quadrature._column_weights_by_m.cache_clear()
    np.testing.assert_allclose(chunked, whole, rtol=0, atol=FLOAT64_SUMS * np.abs(whole).max())


def test_fft_rows_over_threads_give_the_bytes_of_one_thread(rng, monkeypatch):
    """The FFT row stage spreads its chunks of rows over threads: the same bits on 1, 2 and 3 of them."""
    bitmap = rng.uniform(0, 1, (40, 128, 3))
    monkeypatch.setattr(quadrature, "CHUNK_ELEMENTS", 7 * 128 * 3)  # 6 chunks, the last one short
    monkeypatch.setattr(quadrature, "FFT_THREAD_MIN_ELEMENTS", 1)
    results = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("SHBENCH_THREADS", threads)
        results.append(quadrature._row_spectrum(bitmap, 20, method="fft"))
    assert all(np.array_equal(results[0], r) for r in results[1:])
    dft = quadrature._row_spectrum(bitmap, 20, method="dft")
    np.testing.assert_allclose(results[0], dft, rtol=0, atol=1e-12 * np.abs(dft).max())


def test_legendre_fourier_stacks_in_depth_groups_equal_one_stack_per_class(rng, monkeypatch):
    """Grouping a class's m by depth (less zero padding) changes only the rounding of the projection."""
    bitmap = rng.uniform(0, 1, (64, 128, 3))
    caches = (quadrature._fourier_batched, quadrature._column_plan)
    results = {}
    for group_degree in (1000, 8, 3):  # one group per class; 5 groups; 8 (the most)
        monkeypatch.setattr(quadrature, "FOURIER_GROUP_DEGREE", group_degree)
        for cache in caches:
            cache.cache_clear()
        results[group_degree] = quadrature.project_latlong(bitmap, 40)
        groups = {len(batch[2]) for batch in quadrature._fourier_batched(40).values() if batch is not None}
        assert groups == {min(8, max(1, 40 // group_degree))}
    for cache in caches:
        cache.cache_clear()
    one = results[1000]
    for grouped in (results[8], results[3]):
        np.testing.assert_allclose(grouped, one, rtol=0, atol=FLOAT64_SUMS * np.abs(one).max())


@pytest.mark.parametrize("height,width,degree", [(512, 1024, 40), (257, 300, 40), (97, 256, 75), (3, 10, 4),
                                                 (2, 8, 3), (1001, 64, 16)])
def test_folded_row_spectrum_is_the_row_spectrum_folded_about_the_equator(rng, height, width, degree):
    """Each task folds its own northern rows and their mirrors: the fold of the whole spectrum, to
    float64 rounding (a row's bits may depend on its place in a chunk), an odd H's middle row exactly."""
    bitmap = rng.uniform(0, 1, (height, width, 3)).astype(np.float32)
    spectrum = quadrature._row_spectrum(bitmap, degree)
    north = (height - 1) // 2 + 1
    mirrored = spectrum[::-1][:north]
    plus, minus = quadrature._folded_row_spectrum(bitmap, degree)
    assert plus.shape == minus.shape == (north, spectrum.shape[1])
    scale = np.abs(spectrum).max()
    np.testing.assert_allclose(plus, spectrum[:north] + mirrored, rtol=0, atol=FLOAT64_SUMS * scale)
    np.testing.assert_allclose(minus, spectrum[:north] - mirrored, rtol=0, atol=FLOAT64_SUMS * scale)
    if height % 2:
        assert not minus[-1].any()


def test_run_parallel_keeps_its_pool_runs_nested_calls_in_place_and_raises():
    """The worker threads are kept between calls; a call from a worker runs there (no wait on its own
    pool); every item is done once; an item's exception reaches the caller."""
    import threading

    from harness import backend

    seen = []
    backend.run_parallel(lambda i: seen.append((i, threading.current_thread().name)), range(8), 2)
    again = []
    backend.run_parallel(lambda i: again.append(threading.current_thread().name), range(8), 2)
    assert sorted(i for i, _ in seen) == list(range(8))
    workers = {name for _, name in seen} | set(again)
    assert all(name.startswith("shbench-worker") for name in workers)
    assert workers <= {t.name for t in threading.enumerate()}  # still alive: the same pool served both calls
    nested = []

    def outer(i):
        backend.run_parallel(lambda j: nested.append((i, j, threading.current_thread().name)), range(3), 2)

    backend.run_parallel(outer, range(4), 2)
    assert sorted((i, j) for i, j, _ in nested) == [(i, j) for i in range(4) for j in range(3)]
    assert all(name.startswith("shbench-worker") for _, _, name in nested)

    def fail(i):
        if i == 5:
            raise ValueError("item 5")

    with pytest.raises(ValueError, match="item 5"):
        backend.run_parallel(fail, range(8), 2)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_run_parallel_works_in_a_forked_child():
    """A forked child inherits the pool objects but not their threads: it makes its own pool."""
    from harness import backend

    backend.run_parallel(lambda i: None, range(4), 2)  # the parent's pool exists
    pid = os.fork()
    if pid == 0:  # the child: exit 0 only if every item ran; killed by the alarm if it waits on dead threads
        signal.alarm(20)
        done = []
        backend.run_parallel(done.append, range(6), 2)
        os._exit(0 if sorted(done) == list(range(6)) else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


@pytest.mark.parametrize("height,degree", [(2, 3), (17, 8), (256, 16)])
def test_column_weights_equal_dense_basis_version(height, degree):
    fast = quadrature.column_weights(height, degree)
    slow = column_weights_dense(height, degree)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=FLOAT64_SUMS * np.abs(slow).max())


def test_row_fourier_equals_fft(rng):
    bitmap = rng.uniform(0, 1, (9, 50, 3))
    for fast, slow in zip(quadrature.row_fourier(bitmap, 30), row_fourier_fft(bitmap, 30)):
        np.testing.assert_allclose(fast, slow, rtol=0, atol=FLOAT64_SUMS * np.abs(slow).max())


def test_quadrature_accepts_any_channel_count(rng):
    bitmap = rng.uniform(0, 1, (9, 18, 5))
    np.testing.assert_allclose(quadrature.project_latlong(bitmap, 4), project_latlong_fft(bitmap, 4),
                               rtol=0, atol=FLOAT64_SUMS * 10)


# ------------------------------------------------------------------ evaluator
@pytest.mark.parametrize("degree", [0, 1, 2, 4, 8, 12])
def test_fused_evaluation_equals_float64_basis(variant, rng, degree):
    from harness.sh import irradiance, radiance

    n = random_directions(rng, 3000)
    c = rng.normal(size=(n_coefficients(degree), 3))
    Y = sh_basis(n, degree)
    for fn, k in ((radiance, np.ones(n_coefficients(degree))), (irradiance, clamped_cosine_per_coefficient(degree))):
        reference = Y @ (k[:, None] * c)
        scale = np.abs(Y) @ np.abs(k[:, None] * c)
        got = fn(n, c)
        assert got.shape == (n.shape[0], 3) and got.dtype == np.float32
        assert np.all(np.abs(got - reference) <= evaluation_tolerance(degree) * scale)


def test_numpy_and_drjit_entry_points_give_identical_numbers(variant, rng):
    """Same kernel arithmetic whether normals come from numpy (read in place) or an Array3f."""
    import drjit as dr

    from harness import backend
    from harness.sh import irradiance, irradiance_dr, shade_lambertian, shade_lambertian_dr

    m = backend.array_types()
    n = random_directions(rng, 1001).astype(np.float32)
    c = rng.normal(size=(25, 3))
    albedo = rng.uniform(0.1, 0.9, (1001, 3)).astype(np.float32)
    normals_dr = m.Array3f(*(m.Float(np.ascontiguousarray(n[:, k])) for k in range(3)))
    albedo_dr = m.Array3f(*(m.Float(np.ascontiguousarray(albedo[:, k])) for k in range(3)))
    e_dr = irradiance_dr(normals_dr, c)
    dr.eval(e_dr)
    np.testing.assert_array_equal(np.stack([np.asarray(v) for v in e_dr], -1), irradiance(n, c))
    np.testing.assert_array_equal(irradiance(normals_dr, c), irradiance(n, c))
    shaded = shade_lambertian_dr(normals_dr, c, albedo_dr)
    dr.eval(shaded)
    np.testing.assert_array_equal(np.asarray(shaded).T, shade_lambertian(n, c, albedo))


@pytest.mark.parametrize("degree", [2, 8])
def test_wide_vectors_shade_the_same_bits_and_leave_the_width_as_it_was(variant, rng, degree):
    """eval_wide's kernels (16 lanes or more) give the bits of the native width's; the width comes back after."""
    import drjit as dr

    from harness import backend
    from harness.sh import shade_lambertian_dr

    native = backend.llvm_vector_width()
    if native == 0 or variant.startswith("cuda"):
        pytest.skip("drjit-core's LLVM target functions not found, or not the LLVM back-end")
    m = backend.array_types()
    n = random_directions(rng, 1237).astype(np.float32)  # not a multiple of any width: a partial packet
    c = rng.normal(size=(n_coefficients(degree), 3))
    albedo = rng.uniform(0.1, 0.9, (1237, 3)).astype(np.float32)
    normals_dr = m.Array3f(*(m.Float(np.ascontiguousarray(n[:, k])) for k in range(3)))
    albedo_dr = m.Array3f(*(m.Float(np.ascontiguousarray(albedo[:, k])) for k in range(3)))
    shaded = shade_lambertian_dr(normals_dr, c, albedo_dr)
    dr.eval(shaded)
    expected = np.asarray(shaded)
    for lanes in (16, 2 * native):  # 2 x native: wider than the registers on any CPU
        with backend.wide_llvm_vectors(lanes):
            assert backend.llvm_vector_width() == max(native, lanes)
            wide = shade_lambertian_dr(normals_dr, c, albedo_dr)
            dr.eval(wide)
        assert backend.llvm_vector_width() == native
        np.testing.assert_array_equal(np.asarray(wide), expected)


def test_shading_equals_albedo_over_pi_times_irradiance(variant, rng):
    from harness.sh import irradiance, shade_lambertian

    n = random_directions(rng, 500)
    c = rng.normal(size=(16, 3))
    albedo = rng.uniform(0.1, 0.9, (500, 3)).astype(np.float32)
    e = irradiance(n, c).astype(np.float64)
    for a in (albedo, np.array([0.2, 0.5, 0.8], np.float32)):
        expected = a / np.pi * e
        np.testing.assert_allclose(shade_lambertian(n, c, a), expected, rtol=4 * EPS32, atol=4 * EPS32 * np.abs(e).max())


def test_evaluation_input_layouts(variant, rng):
    """float64, non-contiguous and list inputs are converted; an empty input gives (0, C)."""
    from harness.sh import irradiance, radiance

    n = random_directions(rng, 200)
    c = rng.normal(size=(9, 2))
    reference = irradiance(n.astype(np.float32), c)
    np.testing.assert_array_equal(irradiance(n, c), reference)
    wide = np.zeros((200, 6))
    wide[:, ::2] = n
    np.testing.assert_array_equal(irradiance(wide[:, ::2], c), reference)
    np.testing.assert_array_equal(radiance(n.tolist(), c[:, 0]), radiance(n, c[:, :1]))
    assert irradiance(np.zeros((0, 3)), c).shape == (0, 2)


def test_shading_validates_albedo(variant, rng):
    from harness.sh import shade_lambertian

    with pytest.raises(ValueError, match="albedo must have shape"):
        shade_lambertian(random_directions(rng, 10), np.zeros((9, 3)), np.ones((5, 3)))


def test_shading_does_not_recompile_per_coefficient_set_or_albedo(variant, rng):
    import drjit as dr

    from harness import backend
    from harness.sh import shade_lambertian_dr

    m = backend.array_types()
    n = random_directions(rng, 64)
    normals = m.Array3f(*(m.Float(np.ascontiguousarray(n[:, k], dtype=np.float32)) for k in range(3)))
    fresh = np.random.default_rng()  # unseeded: literal-baked values would never hit a cache
    dr.eval(shade_lambertian_dr(normals, fresh.normal(size=(16, 3)), fresh.uniform(size=3)))
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        dr.eval(shade_lambertian_dr(normals, fresh.normal(size=(16, 3)), fresh.uniform(size=3)))
        jit = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert jit and all(k["cache_hit"] for k in jit)


# ------------------------------------------------------------------------ MC
def mc_tolerance(scale):
    """float32 directions, lookup and basis: a few eps per term in units of
    :func:`slow_paths.mc_rounding_scale` on smooth maps; 64 eps of it is far
    below any MC error (1/sqrt(N) of the mean |term|)."""
    return 64 * EPS32 * scale


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_mc_equals_float64_numpy_estimator_on_smooth_map(variant, sampler):
    env = synthetic.gradient_sky(height=64).with_rotation(rotation_matrix([1, 2, 3], 50))
    for n in (1, 255, 257, 3000):
        reference, scale = project_mc_numpy(env, 6, sampler, n, 3)
        got = project_mc(env, 6, sampler, [n], 3)[n]
        assert np.all(np.abs(got - reference) <= mc_tolerance(scale))


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_mc_equals_scatter_reduce_version_on_a_sun(variant, sampler):
    """With a sun, float32 texel coordinates move the bilinear weights by ~W eps near its
    edge, so compare with the first implementation, which shares the float32 lookup."""
    env = load_environment("city").with_rotation(rotation_matrix([1, 2, 3], 50))
    n = 5000
    _, scale = project_mc_numpy(env, 6, sampler, n, 3)
    np.testing.assert_array_less(np.abs(project_mc(env, 6, sampler, [n], 3)[n] - project_mc_scatter(env, 6, sampler, n, 3)),
                                 mc_tolerance(scale))


def test_mc_nested_counts_equal_running_sums(variant):
    """Nested counts read a running float64 total of the segment sums: compare with numpy's terms."""
    env = synthetic.gradient_sky(height=32)
    counts = [1, 100, 256, 300, 1000]
    nested = project_mc(env, 4, "uniform", counts, 11)
    terms = mc_terms(env, 4, "uniform", counts[-1], 11)
    scale = mc_rounding_scale(env, 4, "uniform", counts[-1], 11) * counts[-1]
    for n in counts:
        assert np.all(np.abs(nested[n] - terms[:n].mean(0)) <= mc_tolerance(scale / n))


def test_mc_is_bitwise_reproducible_and_independent_of_thread_count(variant):
    import drjit as dr

    env = load_environment("sunset")
    first = project_mc(env, 8, "uniform", [1000, 40_000], 5)
    before = dr.thread_count()
    try:
        dr.set_thread_count(1)
        single = project_mc(env, 8, "uniform", [1000, 40_000], 5)
    finally:
        dr.set_thread_count(before)
    again = project_mc(env, 8, "uniform", [1000, 40_000], 5)
    for n in first:
        np.testing.assert_array_equal(first[n], again[n])
        np.testing.assert_array_equal(first[n], single[n])


def test_mc_replays_for_other_sizes_and_maps(variant):
    """The frozen kernel is replayed for new sample counts and another map of the same size."""
    a = Environment(np.random.default_rng(1).uniform(0, 1, (16, 32, 3)))
    b = Environment(np.random.default_rng(2).uniform(0, 1, (16, 32, 3)))
    for env in (a, b, a):
        for n in (700, 70, 7000):
            reference, scale = project_mc_numpy(env, 3, "uniform", n, 0)
            assert np.all(np.abs(project_mc(env, 3, "uniform", [n], 0)[n] - reference) <= mc_tolerance(scale))


# ------------------------------------------------------------------ baselines
def test_sphericart_basis_is_our_basis(rng):
    pytest.importorskip("sphericart")
    d = random_directions(rng, 500)
    for degree in (0, 3, 8, 16):
        np.testing.assert_allclose(baselines.SphericartBasis(degree)(d), sh_basis(d, degree), rtol=0, atol=1e-12)


def test_numpy_basis_in_float32_is_our_basis(rng):
    d = random_directions(rng, 500)
    got = baselines.numpy_basis(d, 8, np.float32)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, sh_basis(d, 8), rtol=0, atol=evaluation_tolerance(8) * 4)


def test_baseline_shading_equals_ours(variant, rng):
    from harness.sh import shade_lambertian

    n = random_directions(rng, 2000).astype(np.float32)
    c = rng.normal(size=(25, 3))
    albedo = rng.uniform(0.1, 0.9, (2000, 3)).astype(np.float32)
    ours = shade_lambertian(n, c, albedo)
    scale = (np.abs(sh_basis(n, 4)) @ np.abs(clamped_cosine_per_coefficient(4)[:, None] * c)) * albedo / np.pi
    assert np.all(np.abs(baselines.shade(n, c, albedo) - ours) <= 2 * evaluation_tolerance(4) * scale)


def test_baseline_mc_equals_ours(variant):
    env = synthetic.gradient_sky(height=64)
    reference, scale = project_mc_numpy(env, 8, "uniform", 4000, 2)
    np.testing.assert_allclose(baselines.project_mc_uniform(env, 8, 4000, 2), reference, rtol=0, atol=1e-12 * scale.max())
    assert np.all(np.abs(project_mc(env, 8, "uniform", [4000], 2)[4000] - reference) <= mc_tolerance(scale))


def test_baseline_texel_projection_converges_to_exact_quadrature():
    """The texel rule is the exact integral up to O(Delta^2): halving Delta divides the gap by ~4."""
    gaps = []
    for height in (32, 64):
        env, _ = synthetic.band_limited(4, seed=3, height=height)
        exact = quadrature.project_latlong(env.bitmap, 4, env.to_world)
        gaps.append(relative_error(baselines.project_texels(env, 4), exact))
    assert gaps[1] < 0.35 * gaps[0]


def test_ducc0_row_fft_equals_numpys_rfft(rng):
    """The rows' FFT is ducc0's (one implementation on every install); numpy's rfft agrees to float64 rounding."""
    rows = rng.uniform(0, 1, (12, 4096))
    out = np.empty((12, 2049), np.complex128)
    ours = quadrature._rfft_rows(rows, out)
    assert ours is out
    reference = np.fft.rfft(rows, axis=-1)
    assert np.abs(ours - reference).max() < 1e-13 * np.abs(reference).max()


@pytest.mark.parametrize("method", ["fft", "dft"])
def test_reused_row_buffers_do_not_carry_over_between_maps(rng, monkeypatch, method):
    """The row stage reuses its work buffers: a map after a larger and a smaller one gives its own bytes."""
    monkeypatch.setattr(quadrature, "FFT_THREAD_MIN_ELEMENTS", 1)
    monkeypatch.setenv("SHBENCH_THREADS", "2")
    first, large, small = rng.uniform(0, 1, (24, 96, 3)), rng.uniform(0, 9, (64, 256, 3)), rng.uniform(0, 1, (4, 32, 1))
    before = quadrature._row_spectrum(first, 12, method)
    quadrature._row_spectrum(large, 40, method)
    quadrature._row_spectrum(small, 5, method)
    assert np.array_equal(quadrature._row_spectrum(first, 12, method), before)


def test_aligned_copies_only_when_needed_and_keeps_values():
    from harness import backend

    raw = np.arange(37, dtype=np.float64)
    a = backend.aligned(raw[1:], np.float32)  # offset and other dtype: a copy
    assert a.ctypes.data % 64 == 0 and a.dtype == np.float32 and a.flags.c_contiguous
    assert np.array_equal(a, raw[1:].astype(np.float32))
    assert backend.aligned(a, np.float32) is a and backend.aligned(a) is a  # already aligned: as is
    t = backend.aligned(np.arange(12, dtype=np.int32).reshape(3, 4).T)  # own dtype, transposed
    assert t.dtype == np.int32 and t.flags.c_contiguous and t.ctypes.data % 64 == 0 and t[1, 2] == 9
    e = backend.aligned_empty((5, 3), np.uint32)
    assert e.shape == (5, 3) and e.ctypes.data % 64 == 0
