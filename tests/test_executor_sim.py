"""SimExecutor: the stain proxy behind the executor protocol (plane and curved surface)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymunk")

from pushwiper import aspi
from pushwiper.errors import TrajectoryRefused, UnknownNameError
from pushwiper.executors.sim import SimExecutor
from pushwiper.planar import PlanarPath
from pushwiper.sim import StainEnv
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Cylinder
from pushwiper.trajectory import PoseTrajectory


def _stroke_through_stain(obs, half_m=0.06):
    ys, xs = np.nonzero(obs.mask)
    c = obs.frame.pixels_to_metres(np.array([[xs.mean(), ys.mean()]]))[0]
    s = np.linspace(-half_m, half_m, 16)
    return Stroke(
        np.column_stack((np.full(16, c[0]), np.clip(c[1] + s, -0.15, 0.15), np.zeros(16)))
    )


@pytest.fixture(scope="module")
def twins():
    """Two identical proxies: one behind the executor, one driven directly."""
    ex = SimExecutor(seed=5, layout="simple", material="peanut_butter")
    env = StainEnv()
    env.reset(seed=5, options={"layout": "simple", "material": "peanut_butter"})
    return ex, env


def test_observe_is_the_proxy_view(twins):
    ex, env = twins
    obs = ex.observe()
    np.testing.assert_array_equal(obs.mask, env.mask())
    np.testing.assert_array_equal(obs.T_base_cap, env.T_base_cap)
    assert obs.frame == env.frame and obs.time_s == ex.elapsed_s == 0.0


def test_execute_is_the_proxy_path_of_the_trajectory_with_time_accounted(twins):
    ex, env = twins
    obs = ex.observe()
    traj = aspi.interpolate(_stroke_through_stain(obs), obs.T_base_cap)
    rep = ex.execute(traj)
    env.execute_path(PlanarPath.from_pose_trajectory(traj, env.T_base_cap), pressed=True)
    np.testing.assert_array_equal(ex.observe().mask, env.mask())  # bit-identical physics
    assert not np.array_equal(ex.observe().mask, obs.mask)
    cfg = ex.env.config
    assert ex.elapsed_s == pytest.approx(
        traj.duration + cfg.approach_retract_s + cfg.capture_plan_time_s
    )
    assert rep.ok and rep.duration_s == pytest.approx(traj.duration)
    np.testing.assert_allclose(rep.force_z_n, 20.0)
    assert rep.extra["force_model"] == "ideal"


def _assert_refused_unchanged(ex, traj, match):
    m0, t0 = ex.observe().mask.copy(), ex.elapsed_s
    with pytest.raises(TrajectoryRefused, match=match):
        ex.execute(traj)
    np.testing.assert_array_equal(ex.observe().mask, m0)
    assert ex.elapsed_s == t0


def test_paths_leaving_the_area_or_too_fast_are_refused_before_motion():
    ex = SimExecutor(seed=1)
    obs = ex.observe()
    traj = aspi.interpolate(_stroke_through_stain(obs), obs.T_base_cap)
    off = PoseTrajectory(traj.times, traj.positions + np.array([0.4, 0.0, 0.0]), traj.quaternions)
    _assert_refused_unchanged(ex, off, "outside the work area")
    fast = PoseTrajectory(traj.times / 20.0, traj.positions, traj.quaternions)  # ~1.2 m/s
    _assert_refused_unchanged(ex, fast, "speed")


def test_unknown_primitive_kind_is_named():
    class Fake:
        kind = "polish"

    with pytest.raises(UnknownNameError, match="polish"):
        SimExecutor(seed=0).run_primitive(Fake())


def test_curved_surface_stain_lives_in_the_chart():
    R = 0.5
    cyl = Cylinder(np.array([0.45, 0.0, -R]), np.array([0.0, -1.0, 0.0]), R, convex=True)
    ex = SimExecutor.on_surface(cyl, seed=2, layout="simple", material="ketchup")
    env = ex.env
    # the proxy's work area covers the chart seen by the 0.50 m wide camera: 2 R asin(0.25 / R)
    assert env.frame.bounds_m[1] - env.frame.bounds_m[0] >= 2 * R * np.arcsin(0.25 / R)
    obs = ex.observe()
    assert obs.mask.shape == (480, 640) and obs.mask.any()
    # seen from above the stain is compressed across the axis: fewer pixels than in the chart
    assert obs.mask.sum() <= env.mask().sum()
    traj = aspi.interpolate(_stroke_through_stain(obs), obs.T_base_cap, cyl)
    ex.execute(traj)
    assert not np.array_equal(ex.observe().mask, obs.mask)


def test_sim_executor_passes_the_conformance_suite():
    from pushwiper.check_executor import CHECKS, check_executor

    assert tuple(check_executor(SimExecutor(seed=3))) == CHECKS


def test_execute_refuses_a_trajectory_not_in_the_base_frame():
    """As the Pinocchio and UR7e executors: capture-frame poses are not read as base poses."""
    from pushwiper.errors import InvalidInputError
    from pushwiper.stroke import straight_stroke

    ex = SimExecutor(seed=0)
    T = ex.observe().T_base_cap
    tr = aspi.interpolate(straight_stroke(np.array([-0.1, 0.0]), np.array([0.1, 0.0])), T)
    cap = PoseTrajectory(tr.times, tr.positions, tr.quaternions, frame="capture")
    t0 = ex.elapsed_s
    with pytest.raises(InvalidInputError, match="'base' frame, got 'capture'"):
        ex.execute(cap)
    assert ex.elapsed_s == t0  # nothing moved
