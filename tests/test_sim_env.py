"""StainEnv API contract: observations, masks at any size, strokes via ASPI, rendering, video."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pymunk")

from pushwiper.errors import InvalidInputError, InvalidTypeError, UnknownNameError
from pushwiper.executor import Observation
from pushwiper.frames import default_capture_pose
from pushwiper.planar import PlanarPath
from pushwiper.sim import StainEnv, downsample_mask
from pushwiper.stroke import Stroke


def test_reset_contract():
    env = StainEnv()
    obs, info = env.reset(seed=0, options={"layout": "complex", "material": "ketchup"})
    assert set(obs) == {"mask", "p_cap"}
    assert obs["mask"].shape == (480, 640) and obs["mask"].dtype == np.bool_
    assert np.allclose(obs["p_cap"], default_capture_pose())
    for key in ("stain_pixels", "diameter_m", "components", "ledger", "sim_time_s"):
        assert key in info
    assert set(info["ledger"]) == {"blobs", "film", "sponge_load", "removed", "initial"}
    assert info["components"] >= 1 and 0 < info["diameter_m"] < math.hypot(0.5, 0.4)
    assert env.frame.image_shape == (480, 640) and env.frame.sx == pytest.approx(0.5 / 640)


def test_mask_any_resolution_and_observation():
    env = StainEnv()
    env.reset(seed=2, options={"layout": "simple"})
    full = env.mask()
    small = env.mask((96, 96))
    assert small.shape == (96, 96) and small.dtype == np.bool_
    assert np.array_equal(small, downsample_mask(full, (96, 96)))
    # area is preserved to within a few percent by INTER_AREA + 0.5 threshold
    assert small.mean() == pytest.approx(full.mean(), rel=0.15)
    obs = env.observation()
    assert isinstance(obs, Observation) and np.array_equal(obs.mask, full)
    assert obs.frame == env.frame and obs.time_s == 0.0


def test_step_with_a_stroke_through_aspi():
    env = StainEnv()
    env.reset(seed=0, options={"layout": "simple"})
    xs = np.linspace(-0.15, 0.1, 16)
    stroke = Stroke(np.column_stack((xs, np.zeros(16), np.full(16, math.pi / 2))))
    _obs, reward, terminated, truncated, info = env.step(stroke)
    rep = info["execution"]
    assert rep["steps"] > 0 and rep["duration_s"] > 0.25 / 0.06  # no faster than v_max
    assert np.allclose(rep["start_pose"][:2], [-0.15, 0.0], atol=1e-6)
    assert np.allclose(rep["end_pose"][:2], [0.1, 0.0], atol=1e-6)
    assert isinstance(reward, float) and not truncated
    assert terminated == (info["stop_pixels"] < env.config.q_th_px)
    assert info["stop_pixels"] == env.stop_pixels()


def test_bad_arguments():
    env = StainEnv()
    with pytest.raises(InvalidInputError, match="reset"):
        env.mask()
    env.reset(seed=0)
    with pytest.raises(InvalidTypeError):
        env.step(np.zeros((16, 3)))
    with pytest.raises(InvalidInputError, match="unknown reset option"):
        env.reset(options={"colour": "red"})
    with pytest.raises(UnknownNameError):
        env.reset(options={"material": "mayonnaise"})
    with pytest.raises(InvalidInputError, match="x must be"):
        env.dab(float("nan"), 0.0)
    with pytest.raises(InvalidTypeError):
        StainEnv(config={"physics_dt_s": 0.01})


def test_render_draws_sponge_start_blue_and_end_green():
    env = StainEnv()
    env.reset(seed=0, options={"layout": "simple", "material": "peanut_butter"})
    img0 = env.render()
    assert img0.shape == (480, 640, 3) and img0.dtype == np.uint8
    t = np.linspace(0, 3, 301)
    env.step(
        PlanarPath(t, np.column_stack((-0.15 + 0.06 * t, np.zeros_like(t))), np.full(301, 1.5708))
    )
    img = env.render()
    blue = (img[:, :, 2] > 200) & (img[:, :, 0] < 60)
    green = (img[:, :, 1] > 150) & (img[:, :, 0] < 60) & (img[:, :, 2] < 100)
    assert blue.sum() > 300 and green.sum() > 300
    # the start rectangle is drawn around x = -0.15 m, the end one around x = +0.03 m
    u_blue = np.nonzero(blue)[1].mean()
    u_green = np.nonzero(green)[1].mean()
    u = env.frame.metres_to_pixels(np.array([[-0.15, 0.0], [0.03, 0.0]]))[:, 0]
    assert abs(u_blue - u[0]) < 5 and abs(u_green - u[1]) < 5


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_video_writer(tmp_path, suffix):
    import cv2

    from pushwiper.sim.video import VideoWriter

    env = StainEnv()
    env.reset(seed=0, options={"layout": "simple"})
    w = VideoWriter(tmp_path / f"ep{suffix}", fps=10)
    env.start_recording(w.add, fps=5)
    t = np.linspace(0, 2, 201)
    env.execute_path(
        PlanarPath(t, np.column_stack((-0.1 + 0.06 * t, np.zeros_like(t))), np.zeros(201))
    )
    env.stop_recording()
    n = w.frame_count
    assert n >= 10  # 2 s at 5 fps + start/end frames
    out = w.close()
    assert out.exists() and out.stat().st_size > 1000
    cap = cv2.VideoCapture(str(out))
    ok, frame = cap.read()
    assert ok and frame.shape == (480, 640, 3)
    with pytest.raises(InvalidInputError):
        VideoWriter(tmp_path / "x.avi")


def test_cli_sim_command_prints_cs_and_records(tmp_path, capsys):
    from pushwiper.cli import main

    out = tmp_path / "ep.gif"
    rc = main(
        [
            "sim",
            "--layout",
            "simple",
            "--material",
            "ketchup",
            "--strokes",
            "2",
            "--planner",
            "inward",
            "--record",
            str(out),
            "--fps",
            "2",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "CS " in text and out.exists()
