"""Inputs a fuzzing review found (25 Dec) that escaped as Python errors, ran out of
memory, or gave a silently wrong result: each now gets the library's clear refusal (or
the right result).  One test per finding; the CLI ones run in-process."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from pushwiper.errors import CheckpointError, InvalidInputError, InvalidTypeError
from pushwiper.frames import CaptureFrame, default_capture_pose
from pushwiper.stroke import Stroke

DEEP = "[" * 100_000  # nested past the JSON decoder's recursion limit
HUGE = 10**400  # a Python int no float holds


def test_json_nested_past_the_recursion_limit_is_malformed_json(tmp_path):
    from pushwiper._io import read_json_object
    from pushwiper.mask import DetectorConfig
    from pushwiper.policy.checkpoint import read_meta
    from pushwiper.run_report import load_run

    with pytest.raises(InvalidInputError, match="malformed"):
        Stroke.from_json(DEEP)
    with pytest.raises(InvalidInputError, match="malformed"):
        DetectorConfig.from_json(DEEP)
    f = tmp_path / "deep.json"
    f.write_text(DEEP)
    with pytest.raises(InvalidInputError, match="not readable JSON"):
        read_json_object(f, InvalidInputError)
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text(DEEP)
    with pytest.raises(CheckpointError, match="not valid JSON"):
        read_meta(ckpt)
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(DEEP)
    with pytest.raises(InvalidInputError, match="not valid JSON"):
        load_run(run)


def test_detect_with_a_deeply_nested_config_exits_with_one_line(tmp_path, capsys):
    import cv2

    from pushwiper.cli import main

    img = tmp_path / "img.png"
    cv2.imwrite(str(img), np.full((8, 8, 3), 255, np.uint8))
    cfg = tmp_path / "deep.json"
    cfg.write_text(DEEP)
    capsys.readouterr()
    rc = main(["detect", str(img), "--config", str(cfg)])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_numbers_beyond_the_float_range_are_refused_by_name(tmp_path):
    from pushwiper.mask import ColorRule
    from pushwiper.run_report import RUN_FORMAT, load_run

    with pytest.raises(InvalidInputError, match="actions must be finite"):
        Stroke([[0, 0, 0], [HUGE, 0, 0]])
    with pytest.raises(InvalidInputError, match="actions must be finite"):
        Stroke.from_json(json.dumps({"actions": [[0, 0, 0], [HUGE, 0, 0]]}))
    with pytest.raises(InvalidInputError, match=r"lo\[0\] must be finite"):
        ColorRule("gray", (HUGE,), (5,))
    run = tmp_path / "run"
    run.mkdir()
    meta = {"format": RUN_FORMAT, "steps": [{"index": 0, "stain_pixels": 3, "time_s": HUGE}]}
    (run / "run.json").write_text(json.dumps(meta))
    with pytest.raises(InvalidInputError, match=r"steps\[0\]"):
        load_run(run)


def test_detector_config_json_of_the_wrong_type_or_encoding():
    from pushwiper.mask import DetectorConfig

    with pytest.raises(InvalidInputError, match="must be text"):
        DetectorConfig.from_json(None)
    with pytest.raises(InvalidInputError, match="malformed"):
        DetectorConfig.from_json(b"\xff")


def test_morphology_kernels_are_bounded_and_named_after_the_callers_argument():
    from pushwiper.mask import solid_cleaning_score
    from pushwiper.maskops import MAX_KERNEL_PX, close_gaps, open_specks

    m = np.zeros((20, 20), bool)
    m[5:10, 5:10] = True
    with pytest.raises(InvalidInputError, match=r"kernel_px must be in \[0, 255\]"):
        close_gaps(m, 10**6)  # asked OpenCV for 1 TB
    with pytest.raises(InvalidInputError, match="kernel_px"):
        open_specks(m, 2**31)
    with pytest.raises(InvalidInputError, match="close_px"):
        solid_cleaning_score(m, close_px=-1)
    assert close_gaps(m, MAX_KERNEL_PX).shape == m.shape  # the limit itself is taken


def test_image_shapes_are_bounded(capsys):
    from pushwiper.commands._args import stop_map
    from pushwiper.maskops import resize_mask

    m = np.zeros((20, 20), bool)
    with pytest.raises(InvalidInputError, match="too large"):
        resize_mask(m, (100_000, 100_000))  # 37 GiB before
    with pytest.raises(argparse.ArgumentTypeError, match="at most"):
        stop_map("100000,100000")
    assert resize_mask(m, (8192, 8192)).shape == (8192, 8192)
    assert stop_map("96,96") == (96, 96) and stop_map("full") is None


def test_votes_of_many_rules_are_counted_not_wrapped():
    from pushwiper.mask import MAX_RULES, ColorRule, DetectorConfig, detect_stain

    rule = ColorRule("gray", (0,), (255,))
    with pytest.raises(InvalidInputError, match="at most 255 rules"):
        DetectorConfig((rule,) * (MAX_RULES + 1), combine="vote", min_votes=1)
    cfg = DetectorConfig((rule,) * MAX_RULES, combine="vote", min_votes=MAX_RULES, min_area_px=0)
    assert detect_stain(np.zeros((4, 4, 3), np.uint8), cfg).sum() == 16  # 0 before, at 256


def test_gif_frame_rates_are_bounded_where_a_gif_can_store_them(tmp_path):
    from pushwiper.sim.video import MIN_FPS, VideoWriter

    with pytest.raises(InvalidInputError, match="fps must be in"):
        VideoWriter(tmp_path / "a.gif", fps=1e-3)
    w = VideoWriter(tmp_path / "b.gif", fps=MIN_FPS)  # a frame every 100 s
    for _ in range(2):
        w.add(np.zeros((16, 16, 3), np.uint8))
    assert w.close().is_file()


def test_aspi_refuses_absurd_strokes_before_its_solvers_do():
    from pushwiper import aspi

    T = default_capture_pose()
    with pytest.raises(InvalidInputError, match="MAX_SAMPLES"):  # ruckig raised its own
        aspi.interpolate([[0, 0, 0], [1e9, 0, 0]], T, None, aspi.ASPIConfig(profile="ruckig"))
    limited = aspi.ASPIConfig(max_turn_rate_radps=0.9, max_centripetal_mps2=0.25)
    far = [[0, 0, 0], [1e200, 0, 0], [1e200, 1e200, 0], [0, 1e200, 1]]
    with pytest.raises(InvalidInputError, match="MAX_SAMPLES"):  # scipy: infs or nans
        aspi.interpolate(far, T, None, limited)


def test_footprints_far_off_the_image_are_refused_not_wrapped():
    from pushwiper.maskops import rasterize_footprints

    f = CaptureFrame.orthographic((48, 64), (0.5, 0.4))
    near = rasterize_footprints([[0, 0, 0], [1e6, 0, 0]], f)
    assert near[:, 24:].any() and not near[:, :20].any()  # the swath runs to the right
    with pytest.raises(InvalidInputError, match="px from the image"):
        rasterize_footprints([[0, 0, 0], [1e7, 0, 0]], f)  # painted the left side before


def test_sim_executor_and_env_check_their_numbers():
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.sim import StainEnv

    for bad in (float("nan"), float("inf"), -5.0):
        with pytest.raises(InvalidInputError, match="force_setpoint_n"):
            SimExecutor(seed=0, force_setpoint_n=bad)
    env = StainEnv()
    with pytest.raises(InvalidTypeError, match="options must be a dict"):
        env.reset(seed=0, options="simple")
    env.reset(seed=0)
    with pytest.raises(InvalidTypeError, match="seconds"):
        env.add_time("1", "wait")
    with pytest.raises(InvalidInputError, match="fps"):
        env.start_recording(lambda frame: None, fps=float("nan"))
    env.dab(np.int64(0), 0)  # a numpy integer is a number (refused before)


def test_the_proxy_planners_take_a_uint8_mask_as_every_planner_does():
    from pushwiper.executor import Observation
    from pushwiper.proxy_scored import ProxyScoredPolicy

    m = np.zeros((480, 640), np.uint8)
    m[200:240, 300:340] = 255
    obs = Observation(m, default_capture_pose(), CaptureFrame.orthographic(), 0.0)
    got = ProxyScoredPolicy._stain_mask(obs)
    assert got.dtype == bool and got.sum() == 1600


def test_stroke_meta_is_a_dict_and_numpy_values_survive_json():
    from pushwiper.stroke import centre_limits

    a = [[0, 0, 0], [0.1, 0, 0]]
    with pytest.raises(InvalidTypeError, match="meta must be a dict"):
        Stroke(a, meta=[1])  # accepted before, refused by from_json
    with pytest.raises(InvalidTypeError, match="meta must be a dict"):
        Stroke.from_dict({"actions": a, "meta": [1]})
    assert Stroke(a, meta=None).meta == Stroke.from_dict({"actions": a, "meta": None}).meta == {}
    s = Stroke(a, meta={"x": np.float32(1.5), "arr": np.arange(3)})  # to_json raised
    assert Stroke.from_json(s.to_json()).meta == {"x": 1.5, "arr": [0, 1, 2]}
    with pytest.raises(InvalidInputError, match="cannot be written as JSON"):
        Stroke(a, meta={"o": object()}).to_json()
    with pytest.raises(InvalidInputError, match="bounds_m"):
        centre_limits((0, 1, 0), 0.0)  # a bare unpack error before


def test_calibration_percentiles_are_two_numbers():
    from pushwiper.mask import calibrate_detector

    clean = np.full((20, 20, 3), 255, np.uint8)
    stained = clean.copy()
    stained[5:15, 5:15] = (0, 0, 200)
    for bad in (5, (0, 50, 100)):
        with pytest.raises(InvalidInputError, match="percentiles must be two numbers"):
            calibrate_detector(clean, stained, percentiles=bad)


@pytest.mark.parametrize(
    "text", [DEEP, "{", '{"format": 1}', '{"format": 1, "materials": {"x": 3}}']
)
def test_a_malformed_material_file_is_refused_by_name(tmp_path, text):
    from pushwiper.sim.materials import load_materials

    f = tmp_path / f"materials_{len(text)}.json"  # a fresh path: the loader caches by path
    f.write_text(text)
    with pytest.raises(InvalidInputError, match="material file"):
        load_materials(f)


def test_full_cover_refuses_a_mask_that_does_not_match_its_frame():
    from pushwiper.baselines.full_cover import FullCoverPlanner
    from pushwiper.executor import Observation

    m = np.zeros((96, 96), bool)
    m[40:50, 40:50] = True
    obs = Observation(m, default_capture_pose(), CaptureFrame.orthographic(), 0.0)
    with pytest.raises(InvalidInputError, match="does not match"):
        FullCoverPlanner().plan(obs)
