"""Full-Cover sweeps: they cover the work area, stay inside it, ignore the stain."""

from __future__ import annotations

import numpy as np
import pytest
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
    covered = s.swept_region().intersection(area).area / area.area
    assert covered > 0.95, covered
    assert len(s) > 100  # dense waypoints (about one per cm)
    steps = np.linalg.norm(np.diff(s.positions, axis=0), axis=1)
    assert steps.max() <= 0.0101
    assert np.allclose(s.yaws, np.pi / 2)  # broadside along the rows (capture x)
    assert s.swept_region().difference(area).area < 0.002  # face stays (almost) inside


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
