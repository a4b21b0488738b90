"""Shared validators, the exception family, optional dependencies, the executor registry,
and one table of bad inputs to every public mask-space function."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pushwiper import _deps, errors, registry
from pushwiper._validate import as_array, as_mask, in_range, positive, wrap_angle
from pushwiper.errors import (
    InvalidInputError,
    InvalidTypeError,
    PushWiperError,
    UnknownNameError,
)
from pushwiper.frames import (
    CaptureFrame,
    as_transform,
    pose_to_vector,
    transform_to_ur_pose,
    ur_pose_to_transform,
    vector_to_pose,
)
from pushwiper.mask import (
    calibrate_detector,
    classify_layout,
    cleaning_score,
    detect_stain,
    rule_votes,
    solid_cleaning_score,
)
from pushwiper.objective import aggregation_cost, component_areas, components, diameter
from pushwiper.planar import PlanarPath
from pushwiper.stroke import Stroke, resample_polyline
from pushwiper.trajectory import PoseTrajectory

# ---------------------------------------------------------------------------------------
# validators
# ---------------------------------------------------------------------------------------


def test_as_mask_accepts_bool_and_binary_uint8() -> None:
    b = np.array([[True, False]])
    assert as_mask(b) is b
    np.testing.assert_array_equal(as_mask(np.array([[1, 0]], np.uint8)), b)
    np.testing.assert_array_equal(as_mask(np.array([[255, 0]], np.uint8)), b)
    np.testing.assert_array_equal(as_mask(np.zeros((2, 2), np.uint8)), np.zeros((2, 2), bool))


@pytest.mark.parametrize(
    ("value", "error", "match"),
    [
        ([[True]], InvalidTypeError, "m must be a numpy array"),
        (np.zeros(3, bool), InvalidInputError, r"m must be 2-D \(H, W\)"),
        (np.zeros((2, 2, 1), bool), InvalidInputError, "m must be 2-D"),
        (np.zeros((0, 2), bool), InvalidInputError, "m must be non-empty"),
        (np.array([[0, 1, 255]], np.uint8), InvalidInputError, "only 0/1 or 0/255"),
        (np.array([[0, 7]], np.uint8), InvalidInputError, "m of dtype uint8"),
        (np.zeros((2, 2)), InvalidTypeError, "m must have dtype bool"),
        (np.zeros((2, 2), np.int64), InvalidTypeError, "m must have dtype bool"),
    ],
)
def test_as_mask_rejects(value, error, match) -> None:
    with pytest.raises(error, match=match):
        as_mask(value, "m")


def test_as_mask_allow_empty() -> None:
    with pytest.raises(InvalidInputError, match="m holds no stain"):
        as_mask(np.zeros((3, 3), bool), "m", allow_empty=False)


def test_as_array() -> None:
    a = as_array([[1, 2], [3, 4]], "a", shape=(None, 2))
    assert a.dtype == np.float64 and a.shape == (2, 2)
    with pytest.raises(InvalidInputError, match=r"a must have shape \(N, 3\), got \(2, 2\)"):
        as_array(a, "a", shape=(None, 3))
    with pytest.raises(InvalidInputError, match=r"a must have shape \(2,\)"):
        as_array(np.zeros((2, 1)), "a", shape=(2,))
    with pytest.raises(InvalidInputError, match="a must be finite"):
        as_array([1.0, np.nan], "a")
    assert np.isnan(as_array([np.nan], "a", finite=False)[0])
    with pytest.raises(InvalidTypeError, match="a must be numeric, got dtype bool"):
        as_array(np.ones(2, bool), "a")
    with pytest.raises(InvalidTypeError, match="a must be numeric"):
        as_array(["x"], "a")
    with pytest.raises(InvalidTypeError, match="a must be numeric"):
        as_array([[1.0], [1.0, 2.0]], "a")  # ragged


def test_positive_and_in_range() -> None:
    assert positive(2, "k") == 2.0
    assert positive(0.0, "k", allow_zero=True) == 0.0
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(InvalidInputError, match="k must be finite and > 0"):
            positive(bad, "k")
    with pytest.raises(InvalidInputError, match=">= 0"):
        positive(-1e-9, "k", allow_zero=True)
    for bad in (True, "1", None, [1.0]):
        with pytest.raises(InvalidTypeError, match="k must be a number"):
            positive(bad, "k")
    assert in_range(np.float32(0.5), "r", 0, 1) == 0.5
    assert in_range(1, "r", 0, 1) == 1.0
    for bad in (-0.1, 1.1, math.nan):
        with pytest.raises(InvalidInputError, match=r"r must be in \[0, 1\]"):
            in_range(bad, "r", 0, 1)
    with pytest.raises(InvalidTypeError, match="r must be a number"):
        in_range(False, "r", 0, 1)


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_scalar_and_array(a: float) -> None:
    w = wrap_angle(a)
    assert isinstance(w, float)
    assert -math.pi <= w < math.pi
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9
    arr = wrap_angle(np.array([a, a + 2 * math.pi]))
    assert isinstance(arr, np.ndarray)
    assert np.all((arr >= -math.pi) & (arr < math.pi))


def test_wrap_angle_known_values() -> None:
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(0.25) == pytest.approx(0.25)


# ---------------------------------------------------------------------------------------
# exception family
# ---------------------------------------------------------------------------------------
def test_exception_hierarchy() -> None:
    assert issubclass(InvalidInputError, ValueError) and issubclass(
        InvalidInputError, PushWiperError
    )
    assert issubclass(InvalidTypeError, TypeError) and issubclass(InvalidTypeError, PushWiperError)
    assert issubclass(UnknownNameError, KeyError)
    assert issubclass(errors.SurfaceMissError, ValueError)
    for name in ("NothingToClean", "CheckpointError", "TrajectoryRefused", "ExecutionFault"):
        assert issubclass(getattr(errors, name), PushWiperError)
    assert str(UnknownNameError("unknown x; registered: a, b")) == "unknown x; registered: a, b"
    assert errors.TrajectoryRefused("too fast", index=4).index == 4
    assert errors.ExecutionFault("F > 60 N", reason="over_force").reason == "over_force"


# ---------------------------------------------------------------------------------------
# optional dependencies
# ---------------------------------------------------------------------------------------
def test_require_returns_installed_module() -> None:
    assert _deps.require("math") is math
    assert _deps.is_available("numpy")
    assert not _deps.is_available("pushwiper_no_such_module_xyz")
    assert not _deps.is_available("")


def test_require_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(_deps.OPTIONAL, "pushwiper_fake_dep", ("fake-dist", "sim"))
    with pytest.raises(ImportError, match=r"pushwiper\[sim\]") as exc:
        _deps.require("pushwiper_fake_dep")
    assert "'pushwiper_fake_dep' is needed" in str(exc.value)
    assert "-c constraints.txt" in str(exc.value)
    with pytest.raises(ImportError, match=r"pushwiper\[robot\]"):
        _deps.require("pushwiper_fake_dep", extra="robot")
    with pytest.raises(ImportError, match=r"pip install pushwiper_unlisted_dep$"):
        _deps.require("pushwiper_unlisted_dep")


def test_missing_optional_names_the_extra_only_for_an_absent_optional_module(monkeypatch):
    monkeypatch.setitem(_deps.OPTIONAL, "pushwiper_fake_dep", ("fake-dist", "sim"))
    absent = ModuleNotFoundError("No module named 'pushwiper_fake_dep.sub'")
    absent.name = "pushwiper_fake_dep.sub"
    msg = _deps.missing_optional(absent)
    assert msg is not None and "'pushwiper_fake_dep' is needed" in msg and "pushwiper[sim]" in msg
    with pytest.raises(ImportError) as exc:  # require's error chains the absent module
        _deps.require("pushwiper_fake_dep")
    assert _deps.missing_optional(exc.value) == _deps.missing_optional(exc.value.__cause__)
    other = ModuleNotFoundError("No module named 'pushwiper_typo'")
    other.name = "pushwiper_typo"
    assert _deps.missing_optional(other) is None  # not an extra: a bug
    broken = ImportError("DLL load failed", name="pushwiper_fake_dep")
    assert _deps.missing_optional(broken) is None  # installed and broken, not absent
    assert _deps.missing_optional(ValueError("x")) is None


@pytest.mark.parametrize(
    ("module", "code", "extra"),
    [
        ("pymunk", "from pushwiper.cli import main; raise SystemExit(main(['demo']))", "sim"),
        (
            "torch",
            "from pushwiper.cli import main; raise SystemExit(main(['eval', '--quick']))",
            "policy",
        ),
        (
            "torch",
            "import numpy as np; from pushwiper import plan_stroke; plan_stroke(np.ones((9, 9), bool))",
            "policy",
        ),
    ],
)
def test_a_missing_extra_is_named_with_its_install_command(module, code, extra, tmp_path):
    """On a core install (``pip install .``) a command or ``plan_stroke`` that needs an
    extra says which one and how to install it; the CLI exits 2 with one line (it said
    "internal error ... please report it")."""
    import subprocess
    import sys

    blocked = f"import sys; sys.modules[{module!r}] = None; " + code  # import fails: absent
    proc = subprocess.run(
        [sys.executable, "-c", blocked],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "PATH": "/usr/bin:/bin"},
    )
    want = f"install it with: pip install 'pushwiper[{extra}]' -c constraints.txt"
    assert want in proc.stderr, proc.stderr
    if "main(" in code:
        last = proc.stderr.strip().splitlines()[-1]  # after a progress bar, if one began
        assert proc.returncode == 2 and last.startswith("pushwiper ") and want in last
        assert "internal error" not in proc.stderr and "Traceback" not in proc.stderr


def test_every_listed_optional_dependency_has_an_extra() -> None:
    for module, (dist, extra) in _deps.OPTIONAL.items():
        assert module and dist and extra


# ---------------------------------------------------------------------------------------
# executor registry
# ---------------------------------------------------------------------------------------
class _FakeExecutor:
    name = "fake"

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = speed


def test_registry_local_registration(monkeypatch) -> None:
    monkeypatch.setattr(registry, "_LOCAL", {})
    registry.register_executor("fake_test_exec", _FakeExecutor)
    assert "fake_test_exec" in registry.available_executors()
    assert registry.load_executor("fake_test_exec") is _FakeExecutor
    ex = registry.make_executor("fake_test_exec", speed=2.0)
    assert isinstance(ex, _FakeExecutor) and ex.speed == 2.0
    registry.unregister_executor("fake_test_exec")
    registry.unregister_executor("fake_test_exec")  # twice is fine
    assert "fake_test_exec" not in registry.available_executors()


def test_registry_unknown_name_lists_registered(monkeypatch) -> None:
    monkeypatch.setattr(registry, "_LOCAL", {})
    registry.register_executor("alpha_exec", _FakeExecutor)
    with pytest.raises(UnknownNameError) as exc:
        registry.load_executor("ur5")
    msg = str(exc.value)
    assert msg.startswith("unknown executor 'ur5'; registered: ")
    listed = msg.split("registered: ", 1)[1].split(", ")
    assert listed == registry.available_executors()
    assert "alpha_exec" in listed


def test_registry_sees_entry_points() -> None:
    from importlib.metadata import entry_points

    names = {ep.name for ep in entry_points(group=registry.GROUP)}
    assert names <= set(registry.available_executors())
    assert registry.available_executors() == sorted(registry.available_executors())


# ---------------------------------------------------------------------------------------
# bad input to every public function: ValueError / TypeError naming the argument
# ---------------------------------------------------------------------------------------
MASK = np.ones((4, 4), bool)
IMG = np.full((8, 8, 3), 200, np.uint8)
FRAME = CaptureFrame.orthographic((4, 4), (0.1, 0.1))
Q1 = [[0.0, 0.0, 0.0, 1.0]]

BAD_CALLS = [
    # (label, callable, exception, argument named in the message)
    ("diameter shape", lambda: diameter(np.ones(4, bool)), ValueError, "mask"),
    ("diameter dtype", lambda: diameter(np.ones((4, 4))), TypeError, "mask"),
    ("diameter empty", lambda: diameter(np.ones((0, 4), bool)), ValueError, "mask"),
    ("diameter frame", lambda: diameter(MASK, frame=3), TypeError, "frame"),
    ("components dtype", lambda: components(np.ones((4, 4), np.int32)), TypeError, "mask"),
    ("components min_area", lambda: components(MASK, min_area=-2), ValueError, "min_area"),
    (
        "component_areas shape",
        lambda: component_areas(np.ones((2, 2, 2), bool)),
        ValueError,
        "mask",
    ),
    ("cost lam nan", lambda: aggregation_cost(MASK, lam=math.nan), ValueError, "lam"),
    ("cost lam type", lambda: aggregation_cost(MASK, lam="1"), TypeError, "lam"),
    (
        "cost frame shape",
        lambda: aggregation_cost(np.ones((5, 5), bool), frame=FRAME),
        ValueError,
        "frame",
    ),
    ("detect dtype", lambda: detect_stain(IMG.astype(np.float64)), TypeError, "image_bgr"),
    ("detect shape", lambda: detect_stain(IMG[..., :2]), ValueError, "image_bgr"),
    ("detect empty", lambda: detect_stain(IMG[:0]), ValueError, "image_bgr"),
    ("detect type", lambda: detect_stain(IMG.tolist()), TypeError, "image_bgr"),
    ("votes config", lambda: rule_votes(IMG, config="default"), TypeError, "config"),
    ("calibrate shape", lambda: calibrate_detector(IMG, IMG[:4]), ValueError, "stained_bgr"),
    (
        "calibrate dtype",
        lambda: calibrate_detector(IMG, IMG.astype(np.int16)),
        TypeError,
        "stained_bgr",
    ),
    ("cs empty before", lambda: cleaning_score(~MASK, MASK), ValueError, "before"),
    ("cs shape", lambda: cleaning_score(MASK, np.ones((4, 5), bool)), ValueError, "shape"),
    ("cs nan mask", lambda: cleaning_score(MASK, np.full((4, 4), np.nan)), TypeError, "after"),
    ("solid dtype", lambda: solid_cleaning_score(np.ones((4, 4), np.float32)), TypeError, "after"),
    ("layout empty", lambda: classify_layout(~MASK), ValueError, "mask"),
    ("layout min_area", lambda: classify_layout(MASK, min_area=0), ValueError, "min_area"),
    ("frame uv nan", lambda: FRAME.pixels_to_metres([[math.nan, 0]]), ValueError, "uv"),
    ("frame uv shape", lambda: FRAME.pixels_to_metres([1.0, 2.0]), ValueError, "uv"),
    ("frame xy dtype", lambda: FRAME.metres_to_pixels(np.ones((1, 2), bool)), TypeError, "xy"),
    ("frame contains", lambda: FRAME.contains(np.zeros((2, 3))), ValueError, "xy"),
    ("frame mask shape", lambda: FRAME.mask_points_m(np.ones((3, 3), bool)), ValueError, "mask"),
    ("as_transform", lambda: as_transform(np.eye(4)[:3], "T_base_cap"), ValueError, "T_base_cap"),
    ("pose_to_vector", lambda: pose_to_vector(np.full((4, 4), math.nan)), ValueError, "T"),
    ("vector_to_pose", lambda: vector_to_pose(np.zeros(3)), ValueError, "v"),
    ("ur_pose", lambda: ur_pose_to_transform([0, 0, 0, math.nan, 0, 0]), ValueError, "pose"),
    ("ur_pose out", lambda: transform_to_ur_pose(np.zeros((4, 4))), ValueError, "T"),
    ("stroke shape", lambda: Stroke(np.zeros((16, 4))), ValueError, "actions"),
    ("stroke nan", lambda: Stroke(np.full((16, 3), math.nan)), ValueError, "actions"),
    ("stroke empty", lambda: Stroke(np.zeros((0, 3))), ValueError, "actions"),
    ("stroke dtype", lambda: Stroke(np.zeros((16, 3), bool)), TypeError, "actions"),
    ("resample empty", lambda: resample_polyline(np.zeros((0, 2))), ValueError, "points_m"),
    ("resample nan", lambda: resample_polyline([[0, 0], [math.nan, 1]]), ValueError, "points_m"),
    ("resample yaws", lambda: resample_polyline(np.eye(2), [0.0]), ValueError, "yaws"),
    (
        "traj empty",
        lambda: PoseTrajectory([], np.zeros((0, 3)), np.zeros((0, 4))),
        ValueError,
        "times",
    ),
    ("traj shape", lambda: PoseTrajectory([0.0], np.zeros((1, 2)), Q1), ValueError, "positions"),
    (
        "traj nan",
        lambda: PoseTrajectory([0.0], np.zeros((1, 3)), [[0, 0, 0, math.nan]]),
        ValueError,
        "quaternions",
    ),
    (
        "traj dtype",
        lambda: PoseTrajectory(np.zeros(1, bool), np.zeros((1, 3)), Q1),
        TypeError,
        "times",
    ),
    ("planar empty", lambda: PlanarPath([], np.zeros((0, 2)), []), ValueError, "times"),
    ("planar shape", lambda: PlanarPath([0.0], np.zeros((1, 3)), [0.0]), ValueError, "xy"),
    ("planar nan", lambda: PlanarPath([0.0], np.zeros((1, 2)), [math.nan]), ValueError, "yaw"),
]


@pytest.mark.parametrize(
    ("call", "error", "argument"), [c[1:] for c in BAD_CALLS], ids=[c[0] for c in BAD_CALLS]
)
def test_bad_input_names_the_argument(call, error, argument) -> None:
    with pytest.raises(error) as exc:
        call()
    assert isinstance(exc.value, PushWiperError)  # raised on purpose, not by numpy
    assert argument in str(exc.value)
