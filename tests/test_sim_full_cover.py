"""Full-Cover sweeps: they cover the work area, stay inside it, ignore the stain."""

from __future__ import annotations

import numpy as np
import pytest
from shapely import contains_xy
from shapely.geometry import box

from pushwiper.baselines.full_cover import FullCoverPlanner, arched, boustrophedon
from pushwiper.errors import InvalidInputError, NothingToClean
from pushwiper.executor import Observation
from pushwiper.frames import CaptureFrame, default_capture_pose


@pytest.mark.parametrize("sweep", [boustrophedon, arched])
def test_sweep_covers_the_work_area_and_stays_inside(sweep):
    frame = CaptureFrame.orthographic()
    s = sweep(frame)
    x0, x1, y0, y1 = frame.bounds_m
    area = box(x0, y0, x1, y1)
    # every pixel centre of the work area (inset_m = 0.004 inside the border) is wiped
    h, w = frame.image_shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    xy = frame.pixels_to_metres(np.column_stack((u.ravel(), v.ravel())))
    inset = box(x0 + 0.004, y0 + 0.004, x1 - 0.004, y1 - 0.004)
    inside = contains_xy(inset, xy[:, 0], xy[:, 1])
    wiped = contains_xy(s.swept_region().buffer(1e-9), xy[:, 0], xy[:, 1])
    assert inside.sum() > 0.95 * h * w
    assert int((inside & ~wiped).sum()) == 0
    assert len(s) > 100  # dense waypoints (about one per cm)
    steps = np.linalg.norm(np.diff(s.positions, axis=0), axis=1)
    assert steps.max() <= 0.0101
    assert np.allclose(s.yaws, np.pi / 2)  # broadside along the rows (capture x)
    assert s.swept_region().difference(area).area < 0.002  # face stays (almost) inside


@pytest.mark.parametrize("work_area_m", [(0.4, 0.3), (0.6, 0.5), (0.5, 0.12)])  # 3, 5, 1 rows
def test_arched_sweep_wipes_every_pixel_centre_for_any_row_count(work_area_m):
    frame = CaptureFrame.orthographic((240, 320), work_area_m)
    s = arched(frame)
    x0, x1, y0, y1 = frame.bounds_m
    u, v = np.meshgrid(np.arange(320), np.arange(240))
    xy = frame.pixels_to_metres(np.column_stack((u.ravel(), v.ravel())))
    inside = contains_xy(box(x0 + 0.004, y0 + 0.004, x1 - 0.004, y1 - 0.004), *xy.T)
    wiped = contains_xy(s.swept_region().buffer(1e-9), *xy.T)
    assert int((inside & ~wiped).sum()) == 0
    assert s.swept_region().difference(box(x0, y0, x1, y1)).area < 1e-9


@pytest.mark.parametrize("sweep", [boustrophedon, arched])
@pytest.mark.parametrize("inset_m", [float("nan"), -0.05])
def test_sweep_refuses_a_bad_inset_naming_it(sweep, inset_m):
    with pytest.raises(InvalidInputError, match="inset_m"):
        sweep(CaptureFrame.orthographic(), inset_m=inset_m)


def test_planner_returns_the_same_fixed_sweep_and_refuses_empty_masks():
    frame = CaptureFrame.orthographic()
    p = FullCoverPlanner("arched")
    m1 = np.zeros((480, 640), bool)
    m1[100:120, 200:260] = True
    m2 = np.zeros((480, 640), bool)
    m2[300:340, 10:20] = True
    obs = [Observation(m, default_capture_pose(), frame) for m in (m1, m2)]
    a, b = p.plan(obs[0]), p.plan(obs[1])
    assert np.array_equal(a.actions, b.actions)  # planner-independent of the stain
    with pytest.raises(NothingToClean):
        p.plan(Observation(np.zeros((480, 640), bool), default_capture_pose(), frame))
    with pytest.raises(InvalidInputError):
        FullCoverPlanner("spiral")
