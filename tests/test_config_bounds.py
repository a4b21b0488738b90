"""Inputs a second fuzzing review found (25 Dec, session 40) that a config or function
accepted and only failed later (in contact, mid-episode, inside numpy) or never: each is
now refused where it is given, by name.  One test per finding; each fails on the code
before it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pushwiper.errors import InvalidInputError, InvalidTypeError


# -- the controller: refused before any robot moves -----------------------------------------
@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("mass_kg", 1e-300, "admittance whose one-cycle map is not finite"),
        ("damping_nspm", 1e300, "damping_nspm must be <="),
        ("stiffness_npm", 1e300, "stiffness_npm must be <="),
        ("approach_speed_mps", 1e6, "approach_speed_mps must be <="),
        ("max_adm_disp_m", 1e6, "max_adm_disp_m must be <="),
        ("max_force_n", 1e12, "max_force_n must be <="),
    ],
)
def test_controller_config_refuses_a_non_finite_admittance_or_absurd_limits(field, value, match):
    from pushwiper.control import ControllerConfig

    with pytest.raises(InvalidInputError, match=match):
        ControllerConfig(**{field: value})


def test_controller_config_defaults_and_bounds_still_build_a_finite_admittance():
    from pushwiper.control import CONTROLLER_MAX, ControllerConfig

    A, B = ControllerConfig().discrete_admittance()
    assert np.isfinite(A).all() and np.isfinite(B).all()
    # every maximum itself is accepted on its own (where the other rules allow it)
    for name in ("mass_kg", "damping_nspm", "stiffness_npm", "max_adm_disp_m"):
        ControllerConfig(**{name: CONTROLLER_MAX[name]})


# -- ASPI and trajectories ---------------------------------------------------------------
def test_concatenate_refuses_a_nan_or_negative_tolerance_and_non_trajectories():
    from pushwiper import aspi

    a = aspi.hold(np.zeros(3), np.eye(3), 1.0)
    b = aspi.hold(np.ones(3), np.eye(3), 1.0)
    for tol in (float("nan"), float("inf"), -1.0):
        with pytest.raises(InvalidInputError, match="tol_m"):
            aspi.concatenate([a, b], tol_m=tol)
    with pytest.raises(InvalidInputError, match=r"parts\[1\] starts 1.732 m away"):
        aspi.concatenate([a, b])
    with pytest.raises(InvalidTypeError, match=r"parts\[0\] must be a PoseTrajectory"):
        aspi.concatenate([1, 2])


@pytest.mark.parametrize(("duration", "rate"), [(-1.0, 100.0), (1.0, 0.0), (1.0, -100.0)])
def test_sample_times_names_a_bad_duration_or_rate(duration, rate):
    from pushwiper import aspi

    with pytest.raises(InvalidInputError, match=r"duration_s|rate_hz"):
        aspi.sample_times(duration, rate)


def test_sample_times_still_ends_at_the_duration():
    from pushwiper import aspi

    t = aspi.sample_times(0.105, 100.0)
    assert t[0] == 0.0 and t[-1] == 0.105 and np.all(np.diff(t) > 0)


def test_an_explicit_speed_cannot_pass_the_aspi_cap():
    from pushwiper import aspi
    from pushwiper.postprocess import StationConfig

    with pytest.raises(InvalidInputError, match="v_max_mps must be <="):
        aspi.straight_segment(np.zeros(3), np.ones(3) * 0.1, np.eye(3), v_max_mps=1e9)
    with pytest.raises(InvalidInputError, match="transit_speed_mps must be <="):
        StationConfig(transit_speed_mps=1e6)


@pytest.mark.parametrize("normal", [(0.0, 0.0, 0.0), (0.0, 0.0, 2.0), (0.0, 0.0, math.nan)])
def test_frames_from_normals_refuses_a_normal_that_is_not_unit(normal):
    from pushwiper import aspi

    n = np.array([[0.0, 0.0, 1.0], normal])
    with pytest.raises(InvalidInputError, match=r"normals\[1\] must be a unit vector"):
        aspi.frames_from_normals(n, np.array([[1.0, 0.0, 0.0]] * 2))


def test_slerp_refuses_a_nan_time():
    from pushwiper.rotations import slerp

    q = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]])
    with pytest.raises(InvalidInputError, match="finite times"):
        slerp(np.array([0.0, 1.0]), q, np.array([0.5, math.nan]))


def _poses(n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n) * 0.01
    return T


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda T: T.__setitem__((1, slice(0, 3), slice(0, 3)), 2 * np.eye(3)), r"T\[1\]"),
        (lambda T: T.__setitem__((2, 3), np.array([1.0, 2.0, 3.0, 4.0])), r"T\[2\]"),
        (lambda T: T.__setitem__((0, 0, 0), -1.0), r"T\[0\]"),  # a reflection
    ],
)
def test_from_matrices_refuses_transforms_that_are_not_rigid(edit, match):
    from pushwiper.trajectory import PoseTrajectory

    T = _poses(3)
    edit(T)
    with pytest.raises(InvalidInputError, match=match):
        PoseTrajectory.from_matrices(np.arange(3) * 0.1, T)


def test_from_matrices_needs_one_transform_per_time_and_round_trips():
    from pushwiper.trajectory import PoseTrajectory

    with pytest.raises(InvalidInputError, match="one transform per time"):
        PoseTrajectory.from_matrices(np.arange(2) * 0.1, _poses(3))
    traj = PoseTrajectory.from_matrices(np.arange(3) * 0.1, _poses(3))
    np.testing.assert_allclose(traj.positions[:, 0], [0.0, 0.01, 0.02])


def test_shift_then_and_frame_are_checked_by_name():
    from pushwiper.trajectory import PoseTrajectory

    t = PoseTrajectory.from_matrices(np.arange(3) * 0.1, _poses(3))
    with pytest.raises(InvalidTypeError, match="dt must be a number"):
        t.shifted("a")
    with pytest.raises(InvalidInputError, match="dt must be finite"):
        t.shifted(math.nan)
    with pytest.raises(InvalidTypeError, match="other must be a PoseTrajectory"):
        t.then(5)
    with pytest.raises(InvalidTypeError, match="frame must be a non-empty frame name"):
        PoseTrajectory(t.times, t.positions, t.quaternions, frame=5)


# -- the proxy -------------------------------------------------------------------------------
def test_a_refused_reset_leaves_the_episode_as_it_was():
    from pushwiper.frames import capture_pose
    from pushwiper.sim import StainEnv

    env = StainEnv()
    env.reset(seed=0)
    before = (env.frame, env.T_base_cap.copy(), env.world, env.np_random.bit_generator.state)
    with pytest.raises(Exception, match="mayo"):
        env.reset(seed=1, options={"capture_pose": capture_pose(height_m=0.9), "material": "mayo"})
    assert env.frame == before[0]
    np.testing.assert_array_equal(env.T_base_cap, before[1])
    assert env.world is before[2]
    assert env.np_random.bit_generator.state == before[3]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("sponge_porosity", "0.5"),
        ("collision_radius_factor", "0.5"),
        ("collision_radius_factor", True),
        ("image_shape", ("a", "b")),
        ("image_shape", 5),
        ("image_shape", (math.nan, 640)),
        ("image_shape", (160_000, 160_000)),
        ("q_th_shape", (math.nan, 1)),
        ("q_th_shape", (10**9, 10**9)),
        ("solver_iterations", 10**9),
    ],
)
def test_sim_config_refuses_strings_nans_and_unbounded_sizes(field, value):
    from pushwiper.sim.config import SimConfig

    with pytest.raises((InvalidInputError, InvalidTypeError), match=field):
        SimConfig(**{field: value})


# -- the stop rule -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"max_regions": "2"}, InvalidTypeError),
        ({"max_regions": 1.9}, InvalidInputError),
        ({"max_regions": 0}, InvalidInputError),
        ({"max_regions": -1}, InvalidInputError),
        ({"max_regions": math.nan}, InvalidInputError),
        ({"min_area": "a"}, InvalidTypeError),
    ],
)
def test_gathered_takes_integer_counts_only(kwargs, error):
    from pushwiper.stop_rule import gathered

    m = np.zeros((32, 32), bool)
    m[4:8, 4:8] = True
    with pytest.raises(error, match=next(iter(kwargs))):
        gathered(m, **kwargs)


def test_gathered_counts_regions_against_brute_force():
    from pushwiper.stop_rule import gathered

    m = np.zeros((32, 32), bool)
    m[2:6, 2:6] = True
    m[20:24, 20:24] = True
    assert not gathered(m, 1, close_px=0)
    assert gathered(m, 2, close_px=0)
    assert gathered(m, np.int64(2), close_px=0)


# -- evaluation config -----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fc": "bogus"}, "fc must be a planner name"),
        ({"strip_case": ("mayo", "x", 99)}, "strip_case"),
        ({"strip_case": 5}, "strip_case"),
        ({"strip_case": ("ketchup", "simple", 12)}, "strip_case trial"),
        ({"sim_overrides": [("face_carry",)]}, r"sim_overrides\[0\]"),
        ({"material_scales": [("yield_stress_pa", "a")]}, "material_scales"),
        ({"jobs": 10**9}, "jobs"),
        ({"max_strokes": 10**12}, "max_strokes"),
    ],
)
def test_eval_config_refuses_what_would_fail_mid_run(kwargs, match):
    from pushwiper.eval_cases import EvalConfig

    with pytest.raises((InvalidInputError, InvalidTypeError), match=match):
        EvalConfig(**kwargs)


def test_eval_config_takes_numpy_integers_as_plain_ints():
    from pushwiper.eval_cases import EvalConfig

    c = EvalConfig(trials=np.int64(3), strip_case=["ketchup", "complex", np.int64(2)])
    assert c.trials == 3 and type(c.trials) is int
    assert c.strip_case == ("ketchup", "complex", 2)


# -- the UR7e configuration ------------------------------------------------------------------
def test_ur7e_config_refuses_a_string_frequency_and_lifted_limits():
    from executors.ur7e_config import LIMIT_MAX, UR7eConfig

    for f in ("100", "abc", True):
        with pytest.raises(InvalidInputError, match="frequency_hz"):
            UR7eConfig(host="x", frequency_hz=f)
    with pytest.raises(InvalidInputError, match="frequency_hz"):
        UR7eConfig(host="x", frequency_hz="100", watchdog_min_hz=None)
    with pytest.raises(InvalidInputError, match="max_tcp_speed_mps must be <="):
        UR7eConfig(host="x", max_tcp_speed_mps=1e9)
    with pytest.raises(InvalidInputError, match="max_force_n must be <="):
        UR7eConfig(host="x", max_force_n=LIMIT_MAX["max_force_n"] * 2)
    UR7eConfig(host="x", frequency_hz=500)


# -- the command line: no input replaced, no hang ----------------------------------------
def _mask_png(path):
    import cv2

    m = np.zeros((48, 64), np.uint8)
    m[10:30, 20:40] = 255
    cv2.imwrite(str(path), m)
    return path


def test_detect_and_synth_refuse_to_overwrite_their_input(tmp_path, capsys):
    from pushwiper.cli import main

    img = _mask_png(tmp_path / "in.png")
    data = img.read_bytes()
    for argv in (
        ["detect", str(img), "--output", str(img)],
        ["detect", str(img), "--output", str(tmp_path / "." / "in.png")],
        ["synth", str(img), "--output", str(img)],
    ):
        capsys.readouterr()
        assert main(argv) == 2, argv
        assert "the input" in capsys.readouterr().err
        assert img.read_bytes() == data
    assert main(["detect", str(img), "--output", str(tmp_path / "m.jpg")]) == 2
    assert "end it in .png" in capsys.readouterr().err
    assert not (tmp_path / "m.jpg").exists()


@pytest.mark.parametrize(
    "extra",
    [["--lane_spacing", "1e-9"], ["--work_area", "0.001", "0.001"]],
)
def test_synth_refuses_settings_that_would_run_for_ever(tmp_path, capsys, extra):
    import time

    from pushwiper.cli import main

    img = _mask_png(tmp_path / "in.png")
    t0 = time.perf_counter()
    rc = main(["synth", str(img), "--output", str(tmp_path / "p.png"), *extra])
    assert rc == 2 and time.perf_counter() - t0 < 10.0
    err = capsys.readouterr().err
    assert "lane_spacing_m" in err or "margin_m" in err, err


def test_stain_regions_refuses_a_dilation_past_the_kernel_limit():
    from pushwiper.baselines.po_synthesis import stain_regions
    from pushwiper.frames import CaptureFrame

    m = np.zeros((48, 64), bool)
    m[10:20, 10:20] = True
    frame = CaptureFrame.orthographic((48, 64), (0.001, 0.00075))
    with pytest.raises(InvalidInputError, match="merge_radius_m"):
        stain_regions(m, frame, merge_radius_m=0.015)


# -- surfaces, strokes and the planner entry point -----------------------------------------
@pytest.mark.parametrize("shape", [(-5, 5), ("a", 5), (3,), (2.7, 5.9), (10**6, 10**6), (1, 5)])
def test_height_field_grid_shape_is_checked(shape):
    from pushwiper.surfaces import HeightField

    with pytest.raises(InvalidInputError, match="shape"):
        HeightField.from_function(lambda x, y: 0 * x, (-0.1, 0.1), (-0.1, 0.1), shape=shape)


def test_aspi_refuses_a_surface_that_is_not_one():
    from pushwiper import aspi
    from pushwiper.frames import default_capture_pose
    from pushwiper.stroke import straight_stroke

    s = straight_stroke(np.array([-0.05, 0.0]), np.array([0.05, 0.0]))
    with pytest.raises(InvalidTypeError, match="surface must be a Surface"):
        aspi.interpolate(s, default_capture_pose(), surface="plane")
    with pytest.raises(InvalidTypeError, match="surface must be a Surface"):
        aspi.poses_from_actions(s.actions, default_capture_pose(), surface="plane")


def test_straight_stroke_names_a_non_finite_yaw():
    from pushwiper.stroke import straight_stroke

    with pytest.raises(InvalidInputError, match="yaw must be finite"):
        straight_stroke(np.zeros(2), np.array([0.1, 0.0]), yaw=math.nan)


def test_plan_stroke_refuses_a_policy_of_the_wrong_type_and_a_mask_too_large():
    from pushwiper import plan_stroke

    m = np.zeros((96, 96), bool)
    m[30:60, 30:60] = True
    with pytest.raises(InvalidTypeError, match="checkpoint must be a folder path"):
        plan_stroke(m, policy=123)
    big = np.lib.stride_tricks.as_strided(np.zeros(1, bool), (20_000, 20_000), (0, 0))
    with pytest.raises(InvalidInputError, match="too large"):
        plan_stroke(big)


# -- the controller at run time: faults a review found it missed ----------------------------
def _tracking_controller():
    from pushwiper.control import ControllerConfig, HybridController
    from pushwiper.rotations import matrix_to_quat

    R = np.diag([1.0, -1.0, -1.0])  # tool z down, into the table
    t = np.linspace(0.0, 2.0, 21)
    p = np.column_stack((np.linspace(0.40, 0.45, 21), np.zeros(21), np.zeros(21)))
    from pushwiper.trajectory import PoseTrajectory

    traj = PoseTrajectory(t, p, np.tile(matrix_to_quat(R[None]), (21, 1)))
    ctrl = HybridController(ControllerConfig())
    ctrl.reset(traj)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (0.40, 0.0, 0.002)
    return ctrl, T


@pytest.mark.parametrize(
    ("fx", "fault"), [(59.0, None), (1e6, "over_force"), (-61.0, "over_force")]
)
def test_a_force_across_tool_z_above_the_limit_aborts(fx, fault):
    """|F| is held to max_force_n (60 N), not only F_z: a collision across the tool."""
    ctrl, T = _tracking_controller()
    w = np.zeros(6)
    w[0] = fx
    ctrl.step(T, w, 0.0)
    assert ctrl.fault_reason == fault


def test_a_wrench_stamped_in_the_future_is_a_stale_measurement():
    ctrl, T = _tracking_controller()
    ctrl.step(T, np.zeros(6), 0.0)
    assert ctrl.fault_reason is None
    ctrl.step(T, np.zeros(6), 0.01, wrench_time_s=1000.0)
    assert ctrl.fault_reason == "stale_measurement"


# -- detector, registry, run reports -----------------------------------------------------
def test_color_rule_and_detector_config_refuse_wrong_types_by_name():
    from pushwiper.mask import ColorRule, DetectorConfig, default_detector_config

    with pytest.raises(InvalidInputError, match="space must be one of"):
        ColorRule(["hsv"], (0, 0, 0), (10, 10, 10))
    rules = default_detector_config().rules
    with pytest.raises(InvalidTypeError, match="meta must be a dict"):
        DetectorConfig(rules, meta=[1])
    with pytest.raises(InvalidInputError, match="meta cannot be written as JSON"):
        DetectorConfig(rules, meta={"x": object()}).to_json()
    # numpy numbers in meta are written as JSON numbers (calibration records counts)
    text = DetectorConfig(rules, meta={"n": np.int64(3)}).to_json()
    assert DetectorConfig.from_json(text).meta == {"n": 3}


def test_plane_table_names_its_height():
    from pushwiper.surfaces import Plane

    with pytest.raises(InvalidTypeError, match="height_m"):
        Plane.table("a")
    with pytest.raises(InvalidInputError, match="height_m"):
        Plane.table(math.nan)
    assert Plane.table(0.1).distance(np.array([[0.0, 0.0, 0.3]]))[0] == pytest.approx(0.2)


def test_registries_refuse_unhashable_names_and_non_callable_factories():
    from pushwiper.errors import UnknownNameError
    from pushwiper.planning import load_planner
    from pushwiper.registry import load_executor, register_executor

    with pytest.raises(UnknownNameError):
        load_executor(["sim"])
    with pytest.raises(UnknownNameError):
        load_planner(["policy"])
    with pytest.raises(InvalidTypeError, match="factory must be"):
        register_executor("x", 5)
    with pytest.raises(InvalidTypeError, match="name must be"):
        register_executor(5, dict)


@pytest.mark.parametrize(
    "step",
    [
        {"index": 0, "stain_pixels": 3, "time_s": math.nan},
        {"index": 0, "stain_pixels": math.inf, "time_s": 0.0},
        {"index": 0, "stain_pixels": -1, "time_s": 0.0},
    ],
)
def test_a_run_file_with_a_nan_time_or_negative_count_is_refused(tmp_path, step):
    import json

    from pushwiper.run_report import RUN_FORMAT, load_run

    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"format": RUN_FORMAT, "steps": [step]}))
    with pytest.raises(InvalidInputError, match=r"steps\[0\]"):
        load_run(run)
