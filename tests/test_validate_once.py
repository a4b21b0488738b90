"""Validate once, at the public boundary: a public call checks its mask once and the
internal path (planner -> maskops / objective kernels) never checks it again, while bad
input to every public entry point is still refused naming the argument."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from pushwiper import _validate
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import CaptureFrame
from pushwiper.sim.layouts import make_layout

FRAME = CaptureFrame.orthographic((480, 640))
ON_THE_PATHS = (
    "pushwiper.expert",
    "pushwiper.maskops",
    "pushwiper.objective",
    "pushwiper.stop_rule",
    "pushwiper.policy.planner",
)


@pytest.fixture
def as_mask_calls(monkeypatch):
    """Count every ``as_mask`` call, wherever a module looks the name up."""
    # load the modules on the paths first: one imported while patched would keep the
    # counting wrapper bound after the test
    for name in ON_THE_PATHS:
        try:
            importlib.import_module(name)
        except ImportError:  # torch missing: the plan_stroke tests skip
            pass

    calls: list[tuple[int, ...]] = []
    real = _validate.as_mask

    def counting(mask, *args, **kwargs):
        calls.append(getattr(mask, "shape", ()))
        return real(mask, *args, **kwargs)

    for name, mod in list(sys.modules.items()):
        if name.startswith("pushwiper") and getattr(mod, "as_mask", None) is real:
            monkeypatch.setattr(mod, "as_mask", counting)
    return calls


@pytest.mark.parametrize("num_samples", [1, 4])
def test_plan_stroke_validates_its_mask_once(as_mask_calls, num_samples):
    """One plan_stroke of a 480 x 640 uint8 mask: one as_mask call (in
    Planner.plan_mask), with K = 1 and with the K = 4 ranking by predicted J."""
    pytest.importorskip("torch")
    from pushwiper.policy.planner import default_planner, plan_stroke

    default_planner()  # load outside the count
    mask = make_layout("complex", seed=3).astype(np.uint8) * 255
    stroke = plan_stroke(mask, seed=0, num_samples=num_samples)
    assert stroke.actions.shape == (16, 3)
    assert as_mask_calls == [(480, 640)]


def test_the_expert_validates_its_mask_once(as_mask_calls):
    from pushwiper.expert import ExpertPlanner

    ExpertPlanner(seed=0).plan_mask(make_layout("complex", seed=3), FRAME)
    assert as_mask_calls == [(480, 640)]


def test_public_entry_points_still_refuse_bad_masks_naming_the_argument():
    from pushwiper.expert import ExpertPlanner
    from pushwiper.maskops import predict_push, resize_mask, start_overlap
    from pushwiper.objective import aggregation_cost, components, diameter
    from pushwiper.stop_rule import stop_pixels

    bad_values = np.full((480, 640), 7, np.uint8)
    bad_dtype = np.zeros((480, 640), np.float32)
    a = np.zeros((16, 3))
    calls = {
        "resize_mask": lambda m: resize_mask(m, (96, 96)),
        "predict_push": lambda m: predict_push(m, a, FRAME),
        "start_overlap": lambda m: start_overlap(m, a, FRAME),
        "aggregation_cost": lambda m: aggregation_cost(m, frame=FRAME),
        "components": components,
        "diameter": diameter,
        "stop_pixels": stop_pixels,
        "expert": lambda m: ExpertPlanner().plan_mask(m, FRAME),
    }
    for name, call in calls.items():
        with pytest.raises(InvalidInputError, match="mask"):
            call(bad_values)
        with pytest.raises(InvalidTypeError, match="mask"):
            call(bad_dtype)
        with pytest.raises(InvalidTypeError, match="mask"):
            call([[True]])
        assert name


def test_plan_stroke_still_refuses_bad_masks():
    pytest.importorskip("torch")
    from pushwiper.policy.planner import plan_stroke

    with pytest.raises(InvalidInputError, match="mask"):
        plan_stroke(np.full((480, 640), 7, np.uint8))
    with pytest.raises(InvalidTypeError, match="mask"):
        plan_stroke(np.zeros((480, 640), np.float32))
    with pytest.raises(InvalidInputError, match="mask must be 2-D"):
        plan_stroke(np.zeros((4, 480, 640), bool))
