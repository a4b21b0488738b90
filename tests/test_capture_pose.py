"""Capture poses other than the default: the view they give, and actions between views."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pushwiper.errors import InvalidInputError
from pushwiper.frames import (
    DEFAULT_CAPTURE_HEIGHT_M,
    CaptureFrame,
    capture_height,
    capture_pose,
    default_capture_pose,
    map_actions,
    view_from_height,
)

scales = st.floats(1e-4, 1e-2)
frame_pairs = st.tuples(
    st.tuples(st.integers(8, 600), st.integers(8, 600)), scales, scales, scales, scales
).map(
    lambda a: (
        CaptureFrame(a[0], a[1], a[2], a[0][1] / 2.0, a[0][0] / 2.0),
        CaptureFrame(a[0], a[3], a[4], a[0][1] / 3.0, a[0][0] / 2.5),
    )
)
action_sets = arrays(
    np.float64, st.tuples(st.integers(1, 16), st.just(3)), elements=st.floats(-0.3, 0.3)
)


def test_capture_pose_geometry_against_a_rotation_about_base_z():
    T = capture_pose(0.42, -0.03, 0.47, 0.3)
    np.testing.assert_allclose(T[:3, 3], [0.42, -0.03, 0.47])
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-15)  # looks straight down
    # capture x turned by +0.3 rad about base z from the default's base x
    np.testing.assert_allclose(T[:3, 0], [math.cos(0.3), math.sin(0.3), 0], atol=1e-15)
    np.testing.assert_allclose(capture_pose(), default_capture_pose())
    assert capture_height(T) == pytest.approx(0.47)


def test_capture_height_refuses_a_tilted_or_buried_camera():
    T = capture_pose()
    tilted = T.copy()
    c, s = math.cos(0.1), math.sin(0.1)
    tilted[:3, :3] = T[:3, :3] @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    with pytest.raises(InvalidInputError, match="straight down"):
        capture_height(tilted)
    below = T.copy()
    below[2, 3] = -0.1
    with pytest.raises(InvalidInputError, match="above the table"):
        capture_height(below)
    with pytest.raises(InvalidInputError, match="yaw_rad must be finite"):
        capture_pose(yaw_rad=float("nan"))


@given(frame_pairs, action_sets)
def test_map_actions_keeps_pixels_and_round_trips(pair, a):
    src, dst = pair
    out = map_actions(a, src, dst)
    np.testing.assert_allclose(
        dst.metres_to_pixels(out[:, :2]), src.metres_to_pixels(a[:, :2]), atol=1e-6
    )
    # a yaw keeps its direction in pixels and stays continuous (no 2 pi jumps)
    d_src = np.column_stack((np.cos(a[:, 2]) / src.sx, np.sin(a[:, 2]) / src.sy))
    d_dst = np.column_stack((np.cos(out[:, 2]) / dst.sx, np.sin(out[:, 2]) / dst.sy))
    cross = d_src[:, 0] * d_dst[:, 1] - d_src[:, 1] * d_dst[:, 0]
    assert np.all(np.abs(cross) <= 1e-6 * np.linalg.norm(d_src, axis=1) ** 2 * 1e3)
    assert np.all((d_src * d_dst).sum(axis=1) > 0)
    assert np.all(np.abs(out[:, 2] - a[:, 2]) < math.pi / 2)
    np.testing.assert_allclose(map_actions(out, dst, src), a, atol=1e-9)


def test_map_actions_validation():
    f = CaptureFrame.orthographic()
    with pytest.raises(InvalidInputError, match="share image_shape"):
        map_actions(np.zeros((16, 3)), f, f.resized((96, 96)))
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3\)"):
        map_actions(np.zeros((16, 2)), f, f)


def test_view_from_height_is_a_pinhole_camera():
    """A pixel's footprint grows in proportion to the distance to the table."""
    f = CaptureFrame.orthographic()
    v = view_from_height(f, 0.54)
    assert v.sx == pytest.approx(f.sx * 0.54 / DEFAULT_CAPTURE_HEIGHT_M)
    assert v.sy == pytest.approx(f.sy * 1.2)
    assert (v.cx, v.cy, v.image_shape) == (f.cx, f.cy, f.image_shape)
    assert view_from_height(f, DEFAULT_CAPTURE_HEIGHT_M) is f


def test_env_reset_from_a_higher_capture_pose_sees_a_larger_stain():
    from pushwiper.sim import StainEnv

    a, b = StainEnv(), StainEnv()
    a.reset(seed=4, options={"layout": "complex", "material": "ketchup"})
    T = capture_pose(0.48, 0.02, 0.495, -0.2)
    obs, _ = b.reset(
        seed=4, options={"layout": "complex", "material": "ketchup", "capture_pose": T}
    )
    np.testing.assert_array_equal(obs["p_cap"], T)
    np.testing.assert_array_equal(b.observation().T_base_cap, T)
    assert b.frame.sx == pytest.approx(a.frame.sx * 1.1) and b.frame.sy == pytest.approx(
        a.frame.sy * 1.1
    )
    assert b.config.work_area_m == pytest.approx((0.55, 0.44))
    assert b.base_config == a.config  # the view is derived, the configuration kept
    # each pixel covers 1.21 x the area, and the laid volume follows the area (the same
    # layer thickness); the layout's border is metric, so it holds fewer pixels
    per_px = [e.world.ledger()["initial"] / e.layout_mask.sum() for e in (a, b)]
    assert per_px[1] == pytest.approx(per_px[0] * 1.21, rel=0.03)
    b.reset(seed=4, options={"layout": "complex", "material": "ketchup"})  # back to default
    assert b.frame == a.frame and b.config is b.base_config
    with pytest.raises(InvalidInputError, match="straight down"):
        b.reset(seed=4, options={"capture_pose": np.eye(4)})


def test_protocol_tasks_draw_capture_poses_in_the_ranges_reproducibly():
    from pushwiper.policy.closed_loop import CAPTURE_RANGES, protocol_tasks

    a = protocol_tasks(30, 2, vary_capture=True)
    assert a == protocol_tasks(30, 2, vary_capture=True)
    assert all(t.capture is None for t in protocol_tasks(30, 2))
    caps = np.array([t.capture for t in a])
    for j, (lo, hi) in enumerate(CAPTURE_RANGES.values()):
        assert np.all((caps[:, j] >= lo) & (caps[:, j] <= hi))
        assert caps[:, j].std() > 0.15 * (hi - lo)  # spread, not constant
    assert [t.key for t in a] == [t.key for t in protocol_tasks(30, 2)]


def test_cell_tasks_are_the_benchs_held_out_seeds_disjoint_from_the_demonstrations():
    from pushwiper.errors import InvalidInputError
    from pushwiper.policy.closed_loop import CELLS, cell_tasks, draw_capture, protocol_tasks

    tasks = cell_tasks(3, 4, prefix="x/")
    assert len(tasks) == 3 * len(CELLS) == 12
    t = tasks[3 + 2]  # cell 1 (ketchup complex), i = 2
    assert (t.key, t.material, t.layout, t.seed, t.capture) == (
        "x/ketchup/complex/2",
        "ketchup",
        "complex",
        401002,
        None,
    )
    assert len({t.seed for t in cell_tasks(1000, 1)}) == 4000  # no seed shared by two cells
    demo_seeds = {t.seed for t in protocol_tasks(150, 0)}
    assert demo_seeds.isdisjoint(t.seed for t in cell_tasks(40, 1))
    varied = cell_tasks(2, 1, vary_capture=True)
    assert [t.capture for t in varied] == [draw_capture(t.seed) for t in varied]
    for bad in (0, 1001):
        with pytest.raises(InvalidInputError, match="per_cell"):
            cell_tasks(bad, 1)


# -- the policy's p_cap condition: one value per physical pose ------------------------
def _tilted(T: np.ndarray, rotvec) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix() @ T[:3, :3]
    return out


def test_capture_state_is_one_value_per_pose_whatever_the_quaternion_sign():
    """A camera looking down is a half turn about a horizontal axis: w = 0, where the
    w >= 0 rule flips the whole quaternion with rounding.  q, -q, a 1e-9 rad tilt and
    the UR rotation vectors (pi, 0, 0) and (-pi, 0, 0) must all give one condition."""
    from pushwiper.frames import capture_state, pose_to_vector, ur_pose_to_transform

    T = default_capture_pose()
    ref = capture_state(T)
    np.testing.assert_allclose(ref[3:], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    q = ref[3:]
    forms = {
        "tilted 1e-9 rad": _tilted(T, [1e-9, 0.0, 0.0]),
        "UR (pi, 0, 0)": ur_pose_to_transform([*T[:3, 3], math.pi, 0.0, 0.0]),
        "UR (-pi, 0, 0)": ur_pose_to_transform([*T[:3, 3], -math.pi, 0.0, 0.0]),
        "(7,) q": np.concatenate((T[:3, 3], q)),
        "(7,) -q": np.concatenate((T[:3, 3], -q)),
        "(7,) q, norm 1.0005": np.concatenate((T[:3, 3], 1.0005 * q)),
    }
    for name, p in forms.items():
        np.testing.assert_allclose(capture_state(p), ref, atol=1e-8, err_msg=name)
    # the plain w >= 0 rule is what flipped (the defect this guards against)
    assert pose_to_vector(forms["UR (-pi, 0, 0)"])[3] < 0


@given(
    st.floats(0.40, 0.50),
    st.floats(-0.05, 0.05),
    st.floats(0.41, 0.49),
    st.floats(-0.35, 0.35),
    st.floats(-1e-6, 1e-6),
    st.floats(-1e-6, 1e-6),
)
def test_capture_state_is_continuous_over_the_capture_cell(x, y, h, yaw, tx, ty):
    """Over the cell the demonstrations are drawn from, tilted by up to 1e-6 rad either
    way, the condition stays in one hemisphere and moves by no more than the tilt."""
    from pushwiper.frames import capture_state

    T = capture_pose(x, y, h, yaw)
    s0, s1 = capture_state(T), capture_state(_tilted(T, [tx, ty, 0.0]))
    assert s0[3] > 0.98 and s1[3] > 0.98  # qx = cos(yaw / 2) >= cos(0.175)
    assert np.abs(s1 - s0).max() <= 2e-6
    np.testing.assert_allclose(np.linalg.norm(s1[3:]), 1.0, atol=1e-12)


def test_capture_state_validation_names_p_cap():
    from pushwiper.frames import capture_state

    T = default_capture_pose()
    bad = T.copy()
    bad[:3, :3] *= 2.0
    cases = [
        (np.array([0.45, 0.0, 0.45, 5.0, 0.0, 0.0, 0.0]), "unit quaternion"),
        (np.array([0.45, 0.0, 0.45, math.nan, 0.0, 0.0, 1.0]), "finite"),
        (bad, "rotation"),
        (np.zeros(6), "4x4 transform or a \\(7,\\)"),
    ]
    for p, match in cases:
        with pytest.raises(InvalidInputError, match=match) as info:
            capture_state(p)
        assert "p_cap" in str(info.value)


def test_policy_plans_the_same_stroke_for_q_and_minus_q():
    from pushwiper import plan_stroke
    from pushwiper.frames import ur_pose_to_transform

    mask = np.zeros((96, 96), bool)
    mask[30:60, 35:65] = True
    T = default_capture_pose()
    a = plan_stroke(mask, T, seed=0).actions
    for p in (
        ur_pose_to_transform([*T[:3, 3], -math.pi, 0.0, 0.0]),
        [*T[:3, 3], -1.0, 0.0, 0.0, 0.0],
    ):
        np.testing.assert_allclose(plan_stroke(mask, p, seed=0).actions, a, atol=1e-6)


def test_a_capture_pose_outside_the_demonstrations_is_warned_once(caplog):
    """In the demonstrated cell: silent.  A camera 0.3 m higher, or tilted (qz, qw are 0
    in every demonstration, so the normaliser drops them): one warning per planner,
    naming the dimension."""
    import logging

    from scipy.spatial.transform import Rotation

    from pushwiper.policy.planner import Planner

    mask = np.zeros((96, 96), bool)
    mask[30:60, 35:65] = True
    pl = Planner(seed=0)
    with caplog.at_level(logging.WARNING, logger="pushwiper.policy.planner"):
        pl.plan_mask(mask, capture_pose(0.42, 0.03, 0.45, -0.2))
        assert not caplog.records
        pl.plan_mask(mask, capture_pose(0.45, 0.0, 0.75, 0.0))
        pl.plan_mask(mask, capture_pose(0.45, 0.0, 0.80, 0.0))
    assert len(caplog.records) == 1 and "z = 0.75" in caplog.text
    caplog.clear()
    tilted = default_capture_pose()
    tilted[:3, :3] = Rotation.from_rotvec([0.0, 0.2, 0.0]).as_matrix() @ tilted[:3, :3]
    with caplog.at_level(logging.WARNING, logger="pushwiper.policy.planner"):
        Planner(seed=0).plan_mask(mask, tilted)
    assert len(caplog.records) == 1 and "qz" in caplog.text
