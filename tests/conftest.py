"""Test configuration: float64 and strict dtype promotion, switched on here only.

The library never flips these flags on import; it checks for float64 where it matters.
"""
import os
import sys
from pathlib import Path

import jax

# The command line, called in this process (cli.main), would otherwise switch JAX's
# persistent cache on for every later test, kept in the user's ~/.cache: a later test
# then finds solves compiled by an earlier run. Tests that want a cache set their own.
os.environ["MESHOPT_JAX_CACHE"] = ""
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(Path(__file__).parent))  # tests import shared helpers from each other
jax.config.update("jax_numpy_dtype_promotion", "strict")

import numpy as np
import pytest
from scipy.spatial import Delaunay


def _random_delaunay(n: int = 300, seed: int = 0, jitter: float = 0.25):
    """A Delaunay mesh of jittered lattice points in [0, 1000] x [0, 800] metres (ccw)."""
    from meshopt_jax._mesh import Mesh

    rng = np.random.default_rng(seed)
    k = int(np.ceil(np.sqrt(n)))
    gx, gz = np.meshgrid(np.linspace(0, 1000, k), np.linspace(0, 800, k))
    pts = np.c_[gx.ravel(), gz.ravel()]
    pts = pts + rng.uniform(-jitter, jitter, pts.shape) * np.array([1000, 800]) / (k - 1)
    tri = Delaunay(pts).simplices
    return Mesh(pts, tri, orient=True)


@pytest.fixture
def random_mesh():
    """Factory: ``random_mesh(n=300, seed=0)`` gives a random Delaunay Mesh."""
    return _random_delaunay
