"""The MC uniform draw split over threads is numpy's sequential stream, bit for bit."""

import numpy as np
import pytest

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
