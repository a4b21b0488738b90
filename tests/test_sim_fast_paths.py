"""The proxy's fast paths give the results of the plain ones, bit for bit (issue 16).

* retired blobs removed with direct Chipmunk calls == pymunk's ``Space.remove``, and
  pymunk's own bookkeeping stays consistent;
* the partition percentile of the merge == ``np.percentile``;
* the memo of the face cells == a fresh computation, and never serves a stale pose.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pymunk")

from pushwiper.planar import PlanarPath
from pushwiper.sim import StainEnv
from pushwiper.sim import world as world_mod


def slab_mask(n: int = 300, shape=(480, 640), cell: int = 8) -> np.ndarray:
    """A solid rectangle of ``n`` blob cells in the middle of the image."""
    cols = math.ceil(math.sqrt(n * 1.3))
    rows = math.ceil(n / cols)
    m = np.zeros(shape, bool)
    r0 = (shape[0] - rows * cell) // 2 // cell * cell
    c0 = (shape[1] - cols * cell) // 2 // cell * cell
    m[r0 : r0 + rows * cell, c0 : c0 + cols * cell] = True
    return m


def broadside_path() -> PlanarPath:
    t = np.linspace(0.0, 2.5, 251)
    x = np.linspace(-0.15, 0.0, t.size)
    return PlanarPath(t, np.column_stack((x, np.zeros(t.size))), np.full(t.size, math.pi / 2))


def _state(env: StainEnv) -> tuple:
    w = env.world
    arrays = (w.pos, w.vol, w.alive, w.fresh, w.film, w.r_fp, w.r_col, w.coef, env.mask())
    return (
        *tuple(a.tobytes() for a in arrays),
        w.load,
        w.face_load,
        w.removed,
        tuple(sorted(w.counters.items())),
    )


def _run(direct: bool) -> tuple[tuple, StainEnv]:
    world_mod._DIRECT_REMOVE[0] = direct
    try:
        env = StainEnv()
        env.reset(seed=0, options={"layout": slab_mask(), "material": "ketchup"})
        assert env.world._direct is direct
        env.execute_path(broadside_path())
        env.scrape()
        env.execute_path(broadside_path())
        return _state(env), env
    finally:
        world_mod._DIRECT_REMOVE[0] = True


def test_direct_removal_equals_pymunk_remove_and_keeps_its_bookkeeping():
    direct, env = _run(True)
    plain, _ = _run(False)
    assert env.world.counters["merges"] > 50  # the slab coalesces: many removals
    assert direct == plain
    w = env.world
    alive = np.nonzero(w.alive)[0]
    assert len(w.space.bodies) == alive.size and len(w.space.shapes) == alive.size
    assert all(w.bodies[i].space is w.space for i in alive.tolist())
    dead = np.nonzero(~w.alive)[0].tolist()
    assert all(w.bodies[i].space is None and w.shapes[i].space is None for i in dead)
    twin = env.clone()  # a clone rebuilds from the arrays and steps like the original
    env.execute_path(broadside_path())
    twin.execute_path(broadside_path())
    assert _state(env) == _state(twin)


def test_percentile_equals_numpy_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in [*list(range(1, 40)), 97, 128, 501]:
        for _ in range(5):
            a = rng.lognormal(-6.0, 0.5, n)
            if n > 3:
                a[: n // 3] = a[0]  # ties
            for pct in (90, 50, 25, 99.9):  # q = pct / 100, as np.percentile forms it
                assert world_mod._percentile_linear(a, pct / 100) == float(np.percentile(a, pct))


def test_face_cells_memo_equals_a_fresh_computation():
    env = StainEnv()
    env.reset(seed=1, options={"layout": "simple", "material": "ketchup"})
    w = env.world
    rng = np.random.default_rng(2)
    for _ in range(50):
        pose = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), rng.uniform(-3, 3)])
        d = rng.normal(size=2)
        direction = None if rng.random() < 0.3 else d / np.hypot(*d)
        for _ in range(2):  # the second call is served from the memo
            got = w._face_cells(pose, direction)
            want = w._face_cells_uncached(pose, direction)
            np.testing.assert_array_equal(got.rows, want.rows)
            np.testing.assert_array_equal(got.cols, want.cols)
            if direction is None:
                assert got.along is None
            else:
                np.testing.assert_array_equal(got.along, want.along)
            assert (got.extent, got.extent_perp) == (want.extent, want.extent_perp)
