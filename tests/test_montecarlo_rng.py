"""The MC uniform draw split over threads is numpy's sequential stream, bit for bit."""

import numpy as np
import pytest

from harness.envmap import Environment
from harness.projection import montecarlo as mc


@pytest.mark.parametrize("n", [1, 1000, 70_000, 200_003])
def test_split_uniform_draw_is_the_sequential_stream(variant, n):
    import drjit as dr

    reference = np.random.default_rng(np.random.PCG64(7))
    expected = reference.random((n, 2))
    expected_next = reference.random(5)
    before = dr.thread_count()
    try:
        for threads in (1, 2, 3):
            dr.set_thread_count(threads)
            rng = np.random.default_rng(np.random.PCG64(7))
            got = mc._unit_square("uniform", n, rng)
            np.testing.assert_array_equal(got, expected)
            np.testing.assert_array_equal(rng.random(5), expected_next)  # rng left where the sequential draw leaves it
    finally:
        dr.set_thread_count(before)


def test_block_split_leaves_the_default_in_place(variant):
    functions = mc._llvm_block_size_functions()
    if functions is None:
        pytest.skip("drjit-core's block-size functions not found")
    get, _ = functions
    before = get()
    with mc._llvm_blocks(mc.BLOCK_LANES):
        assert get() == mc.BLOCK_LANES
    assert get() == before


def test_sorted_key_search_gives_numpys_cells():
    """The importance sampler searches its CDF with the keys sorted: the same cells as np.searchsorted,
    ties, duplicates and both ends included."""
    rng = np.random.default_rng(4)
    prob = rng.random(5000) * (rng.random(5000) < 0.7)  # empty cells: runs of equal CDF values
    cdf = np.cumsum(prob / prob.sum())
    keys = np.concatenate([rng.random(20_000) * cdf[-1], cdf[rng.integers(0, cdf.size, 300)], [0.0, cdf[-1]]])
    np.testing.assert_array_equal(mc._search_sorted_keys(cdf, keys),
                                  np.searchsorted(cdf, keys, side="right"))


def test_importance_table_is_the_maps_own():
    """The cell table is kept per map content: two maps of one shape never share it, and a kept one
    gives the directions of a fresh computation."""
    rng = np.random.default_rng(8)
    first, second = (Environment(rng.random((16, 32, 3)).astype(np.float32) ** 4, name=name) for name in "ab")
    mc._CELL_TABLES.clear()
    fresh = mc.sample_directions(first, "importance", 2000, 3)
    kept = mc.sample_directions(first, "importance", 2000, 3)
    other = mc.sample_directions(second, "importance", 2000, 3)
    for a, b in zip(fresh, kept):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(fresh[1], other[1])
    prob, *_ = mc._cell_distribution(second)
    np.testing.assert_array_equal(prob, mc._compute_cell_distribution(second)[0])


def test_a_ctrl_c_while_scipy_loads_the_sobol_direction_numbers_is_held_not_lost(monkeypatch):
    """scipy loads its Sobol' direction numbers in a Cython noexcept function: a KeyboardInterrupt there is
    swallowed and every point comes out the same. The draw holds Ctrl-C, so the points are right and the
    interrupt arrives when the draw is done; the SIGINT handler is the one in force before."""
    import os
    import signal

    _sobol = pytest.importorskip("scipy.stats._sobol")
    if not (hasattr(_sobol, "_poly_dict") and hasattr(_sobol, "_vinit_dict")):
        pytest.skip("this scipy keeps its direction numbers elsewhere")
    expected = mc._sobol_points(64, np.random.default_rng(3))
    assert len(np.unique(expected, axis=0)) == 64
    monkeypatch.setattr(_sobol, "_poly_dict", {})  # as in a fresh process: the numbers are loaded again
    monkeypatch.setattr(_sobol, "_vinit_dict", {})
    load = np.load

    def load_and_press_ctrl_c(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # Python runs the handler at the next bytecode, still inside the load
        return load(*args, **kwargs)

    monkeypatch.setattr(np, "load", load_and_press_ctrl_c)
    handler = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        mc._sobol_points(64, np.random.default_rng(3))
    assert signal.getsignal(signal.SIGINT) is handler
    assert _sobol._poly_dict and _sobol._vinit_dict  # the interrupted call loaded the numbers to the end, and kept them
    monkeypatch.setattr(np, "load", load)
    np.testing.assert_array_equal(mc._sobol_points(64, np.random.default_rng(3)), expected)  # with those numbers
