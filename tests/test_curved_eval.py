"""The curved-surface table through the Pinocchio executor (tiny configuration)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pinocchio")
pytest.importorskip("pymunk")

from pushwiper.curved_eval import curved_surface, curved_table
from pushwiper.errors import InvalidInputError
from pushwiper.frames import default_capture_pose
from pushwiper.paper import TABLE_II_CURVED


@pytest.mark.parametrize("kind", ["convex", "concave", "plane"])
def test_curved_surface_passes_under_the_camera(kind):
    T = default_capture_pose()
    surf = curved_surface(kind, 0.5, T)
    p, n = surf.ray_intersect(T[:3, 3][None, :], T[:3, 2])
    np.testing.assert_allclose(p[0], [0.45, 0.0, 0.0], atol=1e-12)  # apex / bottom line at z = 0
    np.testing.assert_allclose(n[0], [0.0, 0.0, 1.0], atol=1e-12)
    # 0.2 m to the side the surface is R (1 - cos) lower (convex) or higher (concave)
    p, n = surf.ray_intersect(np.array([[0.65, 0.0, 0.45]]), T[:3, 2])
    dz = 0.5 - math.sqrt(0.5**2 - 0.2**2)
    expected = {"convex": -dz, "concave": dz, "plane": 0.0}[kind]
    assert p[0, 2] == pytest.approx(expected, abs=1e-12)


def test_curved_table_runs_the_cycle_and_reports_execution_quality():
    table = curved_table(
        surfaces=("concave",), materials=("ketchup",), trials=1, planner="expert", max_strokes=2
    )
    cell = table.cells[("concave", "ketchup")]
    assert len(cell.cs) == 1 and cell.strokes == [2]
    assert math.isfinite(cell.cs[0])
    assert 0.0 < cell.force_rms_n[0] < 2.0  # force held near 20 N after contact settles
    assert cell.alignment_max_deg[0] < 0.5  # tool z stays on -n
    text = table.format()
    assert "concave" in text and f"{TABLE_II_CURVED[('concave', 'ketchup')][0]:6.2f}" in text
    d = table.to_dict()
    assert d["cells"][0]["cs"] == cell.cs and d["settings"]["planner"] == "expert"


def test_curved_table_in_parallel_is_the_serial_table(monkeypatch):
    """Each trial is seeded on its own: two worker processes give the serial table, bit
    for bit, and progress hears of every trial.  The parallel run cannot have run here:
    this process's run_trial raises (spawned workers import the module afresh)."""
    from pushwiper import curved_eval

    kw = dict(surfaces=("concave",), materials=("ketchup",), trials=2, planner="expert")
    heard = []
    serial = curved_table(**kw, max_strokes=1)

    def not_here(*args, **kwargs):
        raise AssertionError("a trial ran in the parent process")

    monkeypatch.setattr(curved_eval, "run_trial", not_here)
    parallel = curved_table(
        **kw, max_strokes=1, jobs=2, progress=lambda s, m, i, res, st: heard.append((s, m, i))
    )
    assert serial.to_dict() == parallel.to_dict()
    assert sorted(heard) == [("concave", "ketchup", 0), ("concave", "ketchup", 1)]
    with pytest.raises(InvalidInputError, match="jobs"):
        curved_table(**kw, jobs=0)
    with pytest.raises(InvalidInputError, match="picklable"):
        curved_table(**kw, jobs=2, planner_kwargs={"hook": lambda: None})


def test_curved_table_validates_its_arguments():
    with pytest.raises(InvalidInputError, match="surfaces"):
        curved_table(surfaces=("saddle",), trials=1)
    with pytest.raises(InvalidInputError, match="trials"):
        curved_table(trials=0)


def test_curved_table_runs_a_planner_that_rebuilds_its_proxy_and_refuses_the_teacher():
    """policy_guard rebuilds its proxy from the camera's mask and is given the stain's
    material per trial (it raised 'needs the stain's material' before); the teacher,
    which plans in copies of a flat episode, is refused with a reason."""
    pytest.importorskip("torch")
    table = curved_table(
        surfaces=("convex",),
        materials=("peanut_butter",),
        trials=1,
        planner="policy_guard",
        max_strokes=1,
    )
    cell = table.cells[("convex", "peanut_butter")]
    assert cell.strokes == [1] and math.isfinite(cell.cs[0])
    with pytest.raises(InvalidInputError, match="teacher"):
        curved_table(surfaces=("convex",), trials=1, planner="teacher")
