"""Shared fixtures: small synthetic maps, a small real-map scenario set, and the default parameters."""
from __future__ import annotations

import os

# The suite compiles a few hundred small XLA programs and runs each briefly: compiling is three quarters of its
# time. XLA's optimisations change how fast a program runs, not what it computes, so the tests (and the
# subprocesses they start) compile with most of them off: the compile-heavy tests took half as long, the whole
# suite 937 s instead of 1,122.
# `JAX_DISABLE_MOST_OPTIMIZATIONS=0 python -m pytest` runs the suite on fully optimised programs; benchmarks,
# experiments and every `wta` command always run those.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

# Under pytest-xdist (the README's `-n 2`), each worker process keeps its own cache folder (XLA's compiled
# programs, the cached optima of sets): JAX writes a compiled program to its cache file in place, so a worker
# could read another's half-written file.
if os.environ.get("PYTEST_XDIST_WORKER"):
    from wta_jax.preprocessing.scenarios import default_cache_dir  # noqa: E402  (imports no JAX)

    os.environ["WTA_CACHE_DIR"] = os.path.join(default_cache_dir(), "xdist-" + os.environ["PYTEST_XDIST_WORKER"])

# JAX's persistent compilation cache stays off inside the test processes (a `wta` command run in-process turns it
# on for the rest of its process): writing one CPU executable to it crashed a worker with a segmentation fault, and
# the tests gained nothing from it (tests/test_guard.py 146 s without it, 156 s with it). The `wta` commands the
# tests start as subprocesses keep it, as users get it.
import jax  # noqa: E402

jax.config.update("jax_enable_compilation_cache", False)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from wta_jax.preprocessing.raster import Grid, build_layers  # noqa: E402
from wta_jax.preprocessing.scenarios import context_from_raster, generate_set, load_map  # noqa: E402
from wta_jax.params import Params  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ZUG = os.path.join(HERE, "data", "maps", "zug_bahnhof", "zug_bahnhof.shp")
AACHEN = os.path.join(HERE, "data", "maps", "aachen_melaten", "aachen_melaten.shp")


@pytest.fixture(scope="session")
def params() -> dict:
    return Params().to_dict()


def synthetic_context(image: np.ndarray, params: dict, name: str = "synthetic"):
    """A map context from a binary image (255 free, 0 building) at 1 m per pixel, origin (0, 0) top-left."""
    h, w = image.shape
    grid = Grid(origin_x=0.0, origin_y=0.0, res=1.0, height=h, width=w)
    blds = np.argwhere(image == 0)
    extent = float(max(np.ptp(blds[:, 0]), np.ptp(blds[:, 1]))) if len(blds) else float(max(h, w))
    raster = build_layers(image, grid, params["inflate_m"], extent, name)
    return context_from_raster(raster)


def px_to_m(ctx, cr) -> np.ndarray:
    return ctx.raster.grid.to_m(np.asarray(cr, np.float64))


@pytest.fixture(scope="session")
def blocks_image() -> np.ndarray:
    """A 260 x 260 m town: a 3 x 3 grid of 40 m blocks with 30 m streets, one block with a courtyard."""
    img = np.full((260, 260), 255, np.uint8)
    for r in range(3):
        for c in range(3):
            r0, c0 = 30 + r * 70, 30 + c * 70
            img[r0:r0 + 40, c0:c0 + 40] = 0
    img[115:135, 115:135] = 255  # courtyard of the centre block (closed: not reachable)
    return img


@pytest.fixture(scope="session")
def blocks_ctx(blocks_image, params):
    return synthetic_context(blocks_image, params, "blocks")


@pytest.fixture(scope="session")
def zug_ctx(params):
    return load_map(ZUG, params, cache_dir=None)


@pytest.fixture(scope="session")
def zug_set(zug_ctx, params):
    """A small real-map set: 3 scenarios, 4 units, 3 targets, 6 paths per pair."""
    return generate_set(zug_ctx, "s1", 3, 7, params, units=4, targets=3, paths=6, progress=False)


@pytest.fixture(scope="module")
def zug_env(zug_set):
    """``(params, EnvData)`` of :func:`zug_set` on the device."""
    from wta_jax.env import make_env_data
    from wta_jax.io import set_params
    from wta_jax.model import scenarios_from_set

    p = set_params(zug_set)
    return p, make_env_data(scenarios_from_set(zug_set), p)
