import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Ground-truth cache in a temporary folder unless the caller set one."""
    if "SHBENCH_CACHE_DIR" not in os.environ:
        os.environ["SHBENCH_CACHE_DIR"] = str(tmp_path_factory.mktemp("shbench-cache"))
    yield


@pytest.fixture(scope="session")
def variant():
    from harness import backend

    return backend.use_variant("llvm_ad_rgb")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_directions(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)
