"""The shipped checkpoint and plan_stroke: loading, validity of strokes, errors."""

from __future__ import annotations

import json
import shutil
import time

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from pushwiper.errors import CheckpointError, InvalidInputError, NothingToClean  # noqa: E402
from pushwiper.frames import CaptureFrame  # noqa: E402
from pushwiper.maskops import rasterize_footprints  # noqa: E402
from pushwiper.policy.planner import DEFAULT_CHECKPOINT, Planner, plan_stroke  # noqa: E402

FRAME = CaptureFrame.orthographic((480, 640), (0.50, 0.40))


def layout(seed: int) -> np.ndarray:
    """A seeded two- or three-blob stain (480 x 640)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((480, 640), np.uint8)
    for _ in range(2 + seed % 2):
        c = (int(rng.integers(150, 490)), int(rng.integers(120, 360)))
        cv2.circle(img, c, int(rng.integers(20, 45)), 1, -1)
    return img > 0


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(seed=0, num_threads=1)


def test_shipped_checkpoint_loads_and_plans_within_seconds_of_cpu():
    """Load + first plan (the trace included) at one thread: 0.59 s on one 2-core machine
    (docs/policy.md), 0.96-1.06 s of CPU time on a slower one.  The bound is 3 s of this
    process's CPU time, not wall time: on a shared machine another job's load stretched
    the wall time past the CPU time (1.27 s in one CI run)."""
    assert (DEFAULT_CHECKPOINT / "model.safetensors").stat().st_size <= 20e6
    c0, t0 = time.process_time(), time.perf_counter()
    p = Planner(num_threads=1)
    p.plan_mask(layout(0), seed=0)
    assert time.process_time() - c0 < 3.0
    assert time.perf_counter() - t0 < 20.0  # and it does not hang


@pytest.mark.parametrize("seed", range(6))
def test_strokes_are_finite_inside_and_start_at_the_stain_edge(planner, seed):
    m = layout(seed)
    s = planner.plan_mask(m, seed=seed, num_samples=4)
    a = s.actions
    assert a.shape == (16, 3) and np.all(np.isfinite(a))
    x0, x1, y0, y1 = FRAME.bounds_m
    assert np.all((a[:, 0] >= x0) & (a[:, 0] <= x1) & (a[:, 1] >= y0) & (a[:, 1] <= y1))
    first = rasterize_footprints(a[:1], FRAME, swept=False)
    assert (first & m).sum() <= 0.25 * first.sum()  # starts outside or at the edge
    swept = rasterize_footprints(a, FRAME)
    assert (swept & m).any()  # and pushes stain


def big_and_small(seed: int) -> np.ndarray:
    """A large blob and a small one 11-15 cm away in a seeded direction (480 x 640)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((480, 640), np.uint8)
    c = np.array([320, 240]) + rng.integers(-60, 60, 2)
    ang, d = rng.uniform(0, 2 * np.pi), rng.uniform(110, 150)
    c2 = c + d * np.array([np.cos(ang), np.sin(ang)])
    cv2.circle(img, (int(c[0]), int(c[1])), int(rng.integers(40, 55)), 1, -1)
    cv2.circle(img, (int(c2[0]), int(c2[1])), int(rng.integers(18, 28)), 1, -1)
    return img > 0


def test_moves_material_towards_the_rest_in_the_proxy(planner):
    """J = D + lambda K after one proxy push is lower than before on most of 8 seeded
    masks (K counts regions >= 200 px: film specks are not regions to gather)."""
    pytest.importorskip("pymunk")
    from pushwiper.objective import aggregation_cost
    from pushwiper.sim import StainEnv

    lower = 0
    for seed in range(8):
        env = StainEnv()
        obs, _ = env.reset(
            seed=seed, options={"layout": big_and_small(seed), "material": "ketchup"}
        )
        j0 = aggregation_cost(obs["mask"], frame=env.frame, min_area=200)
        obs, *_ = env.step(planner.plan_mask(obs["mask"], seed=seed, num_samples=8))
        lower += aggregation_cost(obs["mask"], frame=env.frame, min_area=200) < j0
    assert lower >= 6


def test_plan_stroke_defaults_any_size_and_frames(planner):
    m = layout(2)
    a = plan_stroke(m, seed=3, policy=planner).actions
    b = plan_stroke(m, seed=3, policy=planner).actions
    np.testing.assert_array_equal(a, b)  # seeded
    # a 120 x 160 mask and its 4x nearest upsampling to 480 x 640 see the same stain over
    # the same 0.50 x 0.40 m (the default frame): the same 96 x 96 map, the same stroke
    small = cv2.resize(m.astype(np.uint8), (160, 120), interpolation=cv2.INTER_AREA) > 0
    big4 = np.kron(small, np.ones((4, 4), bool))
    s = plan_stroke(small, seed=3, policy=planner)
    np.testing.assert_allclose(s.actions, plan_stroke(big4, seed=3, policy=planner).actions)
    # a frame twice as large in metres gives twice the metres
    big = CaptureFrame.orthographic((480, 640), (1.0, 0.8))
    s2 = plan_stroke(m, frame=big, seed=3, policy=planner)
    np.testing.assert_allclose(s2.actions[:, :2], 2 * a[:, :2], atol=1e-9)
    k = plan_stroke(m, seed=3, num_samples=8, policy=planner)
    assert "score" in k.meta


def test_errors(planner):
    with pytest.raises(NothingToClean):
        plan_stroke(np.zeros((480, 640), bool), policy=planner)
    with pytest.raises(ValueError, match="2-D"):
        plan_stroke(np.zeros((4, 4, 3), bool), policy=planner)
    with pytest.raises(ValueError, match="0/1 or 0/255"):
        plan_stroke(np.full((48, 64), 7, np.uint8), policy=planner)
    with pytest.raises(TypeError, match="dtype bool"):
        plan_stroke(np.zeros((48, 64), np.float32), policy=planner)
    with pytest.raises(InvalidInputError, match="does not match frame"):
        plan_stroke(layout(0), frame=CaptureFrame.orthographic((96, 96)), policy=planner)
    with pytest.raises(InvalidInputError, match="num_samples"):
        plan_stroke(layout(0), num_samples=0, policy=planner)


def test_checkpoint_errors(tmp_path):
    bad = tmp_path / "v"
    shutil.copytree(DEFAULT_CHECKPOINT, bad)
    cfg = json.loads((bad / "config.json").read_text())
    (bad / "config.json").write_text(json.dumps({**cfg, "format_version": 99}))
    with pytest.raises(CheckpointError, match="format_version 99"):
        Planner(bad)
    shape = tmp_path / "s"
    shutil.copytree(DEFAULT_CHECKPOINT, shape)
    cfg["policy"]["down_dims"] = [16, 32]
    (shape / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="shape"):
        Planner(shape)
    with pytest.raises(CheckpointError, match=r"config\.json is missing"):
        Planner(tmp_path / "nothing")


def test_responds_to_the_capture_pose_each_stroke_correct_in_its_frame(planner):
    """p_cap carries the view's scale: the same mask seen from 0.41 m and from 0.49 m is
    a smaller and a larger stain, and the sponge covers more or fewer of its pixels.  With
    the same noise the policy plans different strokes in pixels for the two poses (a
    policy blind to p_cap would plan the very same pixels), and each stroke, executed in
    the proxy seen from its own pose, starts at the stain's edge and gathers it."""
    pytest.importorskip("pymunk")
    from pushwiper.frames import capture_pose, view_from_height
    from pushwiper.sim import StainEnv

    # the demonstrations vary the capture pose: x, y, z and the yaw (qx, qy of a camera
    # looking down; qz = qw = 0) are not constant
    assert not planner.meta.state_normalizer.constant[:5].any()
    for seed in range(4):
        m = layout(seed)
        pixels = []
        for h in (0.41, 0.49):
            T = capture_pose(height_m=h)
            f = view_from_height(FRAME, h)
            s = planner.plan_mask(m, T, f, seed=seed)
            pixels.append(f.metres_to_pixels(s.actions[:, :2]))
            env = StainEnv()
            env.reset(seed=0, options={"layout": m, "material": "ketchup", "capture_pose": T})
            assert env.frame.sx == pytest.approx(f.sx)
            first = rasterize_footprints(s.actions[:1], env.frame, swept=False)
            assert (first & m).sum() <= 0.25 * first.sum()  # lowered at the edge in its frame
            *_, info = env.step(s)
            assert info["stain_pixels"] < m.sum()  # and it gathers
        assert np.abs(pixels[0] - pixels[1]).max() > 2.0, f"seed {seed}: p_cap ignored"


#: Capture (x [m], y [m], yaw [rad]) at the default 0.45 m height, besides the default
#: (0.45, 0, 0): inside the demonstrated range, the Pinocchio cell's x, beyond both.
MOVED_CAPTURES = ((0.40, 0.0, 0.0), (0.55, 0.0, 0.0), (0.45, 0.10, 0.0), (0.45, 0.0, 0.3),
                  (0.45, -0.08, 1.5), (0.62, 0.05, -2.5), (0.50, 0.0, 3.13),
                  (0.50, 0.0, -3.13))  # fmt: skip


def test_the_capture_position_and_yaw_do_not_move_the_stroke(planner):
    """Looking straight down at a plane, the camera sees the same mask wherever it is
    moved parallel to the table and however it is turned about its axis, so the right
    stroke in its frame is the same (the proxy's physics does not see x, y or yaw; the
    training draws them, pushwiper.policy.capture_augment).  The same mask and noise
    plan nearly the same stroke from each pose: the sponge paths' mean distance to the
    default pose's has a median under 5 mm and a mean under 12 mm over 8 masks x 8 poses
    (measured 1.6 and 4.9 mm; the 15 Dec checkpoint, trained on the demonstrated poses
    alone, 17.0 and 32.4 mm).  A sample that takes another mode costs the mean ~2 mm;
    the yaws near +-pi, where the condition's qy jumps from +1 to -1, move most (4.6
    and 18.8 mm)."""
    from pushwiper.frames import capture_pose

    dist = []
    for seed in range(8):
        m = layout(seed)
        ref = planner.plan_mask(m, capture_pose(), FRAME, seed=seed).actions[:, :2]
        for x, y, yaw in MOVED_CAPTURES:
            a = planner.plan_mask(m, capture_pose(x, y, 0.45, yaw), FRAME, seed=seed).actions
            dist.append(np.linalg.norm(a[:, :2] - ref, axis=1).mean())
    mm = 1000 * np.asarray(dist)
    assert np.median(mm) < 5.0 and mm.mean() < 12.0, (
        f"median {np.median(mm):.1f}, mean {mm.mean():.1f} mm"
    )


def test_an_out_of_range_capture_pose_is_warned_about_once_per_process(caplog, monkeypatch):
    """Twenty planners of one checkpoint (the curved table builds one a trial) at a p_cap
    beyond the demonstrations: one warning, the rest at debug level."""
    import logging

    from pushwiper.frames import default_capture_pose
    from pushwiper.policy import planner as planner_mod

    monkeypatch.setattr(planner_mod, "_P_CAP_WARNED", set())
    p_cap = default_capture_pose().copy()
    p_cap[0, 3] += 0.40  # 40 cm beyond the default; training draws x in 0.30..0.70 m
    mask = np.zeros((96, 96), bool)
    mask[30:60, 20:70] = True
    with caplog.at_level(logging.DEBUG, logger="pushwiper.policy.planner"):
        for _ in range(3):
            planner_mod.Planner().plan_mask(mask, p_cap, seed=0)
    recs = [r for r in caplog.records if "p_cap lies outside" in r.getMessage()]
    assert [r.levelno for r in recs] == [logging.WARNING, logging.DEBUG, logging.DEBUG]
    assert "x = " in recs[0].getMessage()
