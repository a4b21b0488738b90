"""PO baseline planners (synthesis oracle and the trained PO checkpoint) and the PO dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pushwiper.baselines.po import POPlanner, POSynthPlanner, po_checkpoint_dir
from pushwiper.baselines.po_synthesis import SweepConfig, synthesise_sweep
from pushwiper.errors import CheckpointError, InvalidTypeError, NothingToClean, TrajectoryRefused
from pushwiper.executor import Observation
from pushwiper.frames import CaptureFrame, default_capture_pose

FRAME = CaptureFrame.orthographic()


def _obs(mask: np.ndarray) -> Observation:
    return Observation(mask, default_capture_pose(), FRAME, 0.0)


def _masks(n: int = 6) -> list[np.ndarray]:
    from pushwiper.sim import make_layout

    return [make_layout(("simple", "complex")[i % 2], seed=100 + i) for i in range(n)]


def test_po_synth_planner_is_the_synthesis_tool():
    mask = np.zeros(FRAME.image_shape, bool)
    mask[100:200, 150:400] = True
    mask[300:350, 450:500] = True
    cfg = SweepConfig(lane_spacing_m=0.07)
    stroke = POSynthPlanner(cfg).plan(_obs(mask))
    np.testing.assert_array_equal(stroke.actions, synthesise_sweep(mask, FRAME, cfg).actions)
    assert stroke.meta["planner"] == "po_synth"
    assert stroke.bounds_m == FRAME.bounds_m


def test_po_synth_keeps_aspis_path_inside_the_footprint_where_the_spline_swings_out():
    """The residue after four sweeps of seed 5's complex peanut butter (flat proxy, a
    saved mask): the synthesised waypoints keep 4 cm inside the image, but ASPI's spline
    through a lane reversal swings 9.6 mm past its edge, and the executor refused the
    sweep three times and ended the run.  The planner widens the margin instead."""
    import cv2

    from pushwiper.baselines.po import _overshoot_m
    from pushwiper.planar import PlanarPath
    from pushwiper.sim import StainEnv

    png = Path(__file__).parent / "data" / "po_synth_overshoot_mask.png"
    mask = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE) > 127
    raw = synthesise_sweep(mask, FRAME)
    assert _overshoot_m(raw, FRAME.bounds_m) > 0.005  # the premise
    env = StainEnv()
    env.reset(seed=0)
    assert env.frame.bounds_m == FRAME.bounds_m
    with pytest.raises(TrajectoryRefused, match="outside the work area"):
        env.check_path(PlanarPath.from_stroke(raw))
    stroke = POSynthPlanner().plan(_obs(mask))
    env.check_path(PlanarPath.from_stroke(stroke))  # accepted
    assert _overshoot_m(stroke, FRAME.bounds_m) <= 0.0
    assert stroke.meta["margin_m"] > SweepConfig().margin_m
    x0, x1, y0, y1 = FRAME.bounds_m
    m = stroke.meta["margin_m"]
    a = stroke.actions
    assert np.all((a[:, 0] >= x0 + m - 1e-12) & (a[:, 0] <= x1 - m + 1e-12))
    assert np.all((a[:, 1] >= y0 + m - 1e-12) & (a[:, 1] <= y1 - m + 1e-12))
    for layout in _masks(4):  # where the path stays inside, the synthesis as it is
        np.testing.assert_array_equal(
            POSynthPlanner().plan(_obs(layout)).actions, synthesise_sweep(layout, FRAME).actions
        )


def test_planners_refuse_empty_and_bad_observations(tmp_path):
    with pytest.raises(NothingToClean):
        POSynthPlanner().plan(_obs(np.zeros(FRAME.image_shape, bool)))
    with pytest.raises(InvalidTypeError, match="obs"):
        POSynthPlanner().plan(np.zeros(FRAME.image_shape, bool))
    with pytest.raises(InvalidTypeError, match="config"):
        POSynthPlanner(config={"lane_spacing_m": 0.1})
    with pytest.raises(CheckpointError, match="build_po_checkpoint"):
        POPlanner(tmp_path)


def test_po_checkpoint_lives_in_the_package():
    import pushwiper

    assert (
        po_checkpoint_dir().parent.parent == __import__("pathlib").Path(pushwiper.__file__).parent
    )


# -- the PO dataset -------------------------------------------------------------------------
def test_po_dataset_mirrors_the_demo_masks(tmp_path):
    pytest.importorskip("pyarrow")
    from pushwiper.baselines.po_dataset import build_po_dataset
    from pushwiper.policy.dataset import DemoDataset, DemoWriter

    masks = _masks(4)
    demo = tmp_path / "demo"
    with DemoWriter(demo, frame=FRAME) as w:
        for e in range(2):
            w.begin_episode(f"ep{e}", material="ketchup", layout="complex", seed=e)
            for k in range(2):
                # the demo actions do not matter here: PO relabels the masks
                w.add(masks[2 * e + k], default_capture_pose(), np.zeros((16, 3)))
            w.end_episode()
    counts = build_po_dataset(demo, tmp_path / "po", progress=False)
    assert counts == {"episodes": 2, "frames": 4, "skipped_empty": 0}
    po = DemoDataset(tmp_path / "po")
    arr = po.arrays()
    assert len(arr) == 4 and po.frame == FRAME
    for i, m in enumerate(masks):
        want = synthesise_sweep(m, FRAME).actions
        np.testing.assert_allclose(arr.actions[i], want, atol=1e-6)  # float32 storage
    np.testing.assert_array_equal(arr.masks, DemoDataset(demo).arrays().masks)
    # resuming writes nothing new
    again = build_po_dataset(demo, tmp_path / "po", progress=False)
    assert again["frames"] == 0 and len(DemoDataset(tmp_path / "po")) == 4


# -- the shipped PO checkpoint --------------------------------------------------------------
needs_po_checkpoint = pytest.mark.skipif(
    not (po_checkpoint_dir() / "model.safetensors").is_file(),
    reason="PO checkpoint not built (scripts/build_po_checkpoint.sh)",
)


@needs_po_checkpoint
def test_po_checkpoint_plans_global_sweeps():
    """The trained PO policy plans valid strokes that are *global*: much longer paths
    than Push-Wiper's segmented pushes (the expert's) on the same masks, close to its
    teacher's length.  Measured at 400 training steps: PO 0.45 m, synthesis 0.65 m,
    expert 0.14 m (mean path length over these 6 masks)."""
    pytest.importorskip("torch")
    from pushwiper.expert import ExpertPlanner

    po = POPlanner(seed=0, num_threads=1)
    pw = ExpertPlanner(seed=0)
    po_len, pw_len, synth_len = [], [], []
    for m in _masks(6):
        s = po.plan(_obs(m))
        assert s.actions.shape == (16, 3) and np.all(np.isfinite(s.actions))
        x0, x1, y0, y1 = FRAME.bounds_m
        assert np.all((s.positions[:, 0] >= x0) & (s.positions[:, 0] <= x1))
        assert np.all((s.positions[:, 1] >= y0) & (s.positions[:, 1] <= y1))
        assert s.meta["planner"] == "po"
        po_len.append(s.length_m)
        pw_len.append(pw.plan(_obs(m)).length_m)
        synth_len.append(synthesise_sweep(m, FRAME).length_m)
    po_len, pw_len, synth_len = map(np.mean, (po_len, pw_len, synth_len))
    assert po_len > 1.5 * pw_len, (po_len, pw_len)
    assert 0.5 * synth_len < po_len < 1.5 * synth_len, (po_len, synth_len)


def test_every_registered_planner_takes_the_registry_seed():
    """``make_planner(name, seed=...)`` (the examples' and eval's call) builds every
    built-in planner; FC once took ``seed`` as a sweep argument and failed at the first
    plan.  FC checks its sweep arguments when it is built."""
    from pushwiper.baselines.full_cover import FullCoverPlanner
    from pushwiper.errors import InvalidInputError
    from pushwiper.planning import make_planner, planner_names

    for name in planner_names():
        kwargs = {"material": "ketchup"} if name in ("policy_guard", "policy_proxy") else {}
        assert make_planner(name, seed=3, **kwargs) is not None, name
    fc = make_planner("fc", seed=3)
    assert fc.plan(_obs(np.ones((480, 640), bool))).actions.shape[1] == 3
    with pytest.raises(InvalidInputError, match="takes sponge, overlap_m"):
        FullCoverPlanner(overlap=0.01)
    with pytest.raises(InvalidInputError, match="spacing_m"):
        FullCoverPlanner(spacing_m=-1.0)
