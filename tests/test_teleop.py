"""Demonstration recording on the (fake) UR7e: segmentation, capture-frame strokes, crash safety.

Truth: the scripted operator's own path, expressed in the capture frame by hand
(capture x = base x - 0.45, capture y = -base y for the default capture pose) and
resampled analytically.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fake_rtde import FakeUR7e
from hypothesis import given
from hypothesis import strategies as st

from pushwiper.camera import StillCamera
from pushwiper.errors import ExecutionFault
from pushwiper.executors.ur7e import UR7eConfig, UR7eExecutor
from pushwiper.frames import CaptureFrame, default_capture_pose
from pushwiper.stroke import resample_polyline
from pushwiper.teleop import (
    DemoRecorder,
    SpaceMouseInput,
    TeleopConfig,
    path_in_capture_frame,
    segment_contacts,
)

pytest.importorskip("pyarrow")
from pushwiper.policy.dataset import DemoDataset, DemoWriter

CAP = (0.45, 0.0, 0.45, math.pi, 0.0, 0.0)
FRAME = CaptureFrame.pinhole((48, 64), 60.0, 60.0, 31.5, 23.5, 0.45)


def _lerp(a, b, s):
    s = min(max(s, 0.0), 1.0)
    return np.asarray(a) + s * (np.asarray(b) - np.asarray(a))


def _pose(x, y, z, psi):
    """UR pose of a tool pointing down with yaw ``psi`` about base z."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("z", psi).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    return np.array([x, y, z, *Rotation.from_matrix(R).as_rotvec()])


def push_xy_psi(s):
    """The push path at progress s in [0, 1]: base x, y [m] and yaw psi [rad]."""
    return 0.40 + 0.10 * s, -0.05 + 0.03 * math.sin(math.pi * s), 0.3 * s


class Operator:
    """A scripted hand in freedrive: descend, push (4 mm deep = 20 N), lift, wait."""

    def __init__(self, raise_on_push: int | None = None) -> None:
        self.pushes, self._last_t, self.raise_on_push = 0, math.inf, raise_on_push

    def __call__(self, t: float) -> np.ndarray:
        if t < self._last_t:
            self.pushes += 1
        self._last_t = t
        if self.raise_on_push == self.pushes and t > 2.0:
            raise KeyboardInterrupt
        x0, y0, _ = push_xy_psi(0.0)
        x1, y1, p1 = push_xy_psi(1.0)
        if t < 1.0:
            x, y, z = _lerp(CAP[:3], (x0, y0, 0.02), t)
            return _pose(x, y, z, 0.0)
        if t < 1.5:
            return _pose(x0, y0, float(_lerp([0.02], [-0.004], (t - 1.0) / 0.5)[0]), 0.0)
        if t < 3.5:
            x, y, psi = push_xy_psi((t - 1.5) / 2.0)
            return _pose(x, y, -0.004, psi)
        return _pose(x1, y1, float(_lerp([-0.004], [0.03], (t - 3.5) / 0.5)[0]), p1)


def _setup(tmp_path, operator=None, masks_left=10, **cell_kw):
    cell = FakeUR7e(CAP, stiffness_n_per_m=5e3, operator=operator, **cell_kw)
    img = np.full((48, 64, 3), 200, np.uint8)
    calls = {"n": 0}

    def detector(image):
        calls["n"] += 1
        m = np.zeros((48, 64), bool)
        if calls["n"] <= masks_left:
            m[10:20, 20:30] = True
        return m

    ex = UR7eExecutor.fake(
        UR7eConfig(host="fake"), cell=cell, camera=StillCamera(img), frame=FRAME, detector=detector
    )
    writer = DemoWriter(tmp_path / "demos", frame=FRAME, robot_type="ur7e")
    return ex, cell, writer


def _truth_actions():
    s = np.linspace(0.0, 1.0, 2001)
    x, y, psi = np.vectorize(push_xy_psi)(s)
    xy_cap = np.column_stack((x - 0.45, -y))  # capture frame of the default capture pose
    return resample_polyline(xy_cap, -psi, n=16).actions


def test_freedrive_push_is_stored_as_the_operators_stroke(tmp_path):
    ex, cell, writer = _setup(tmp_path, Operator(), masks_left=2)
    rec = DemoRecorder(ex, writer, log=lambda _m: None)
    pushes = rec.record_episode("task-0", material="ketchup", layout="simple")
    writer.close()
    assert len(pushes) == 2  # the third observation found no stain
    truth = _truth_actions()
    for p in pushes:
        a = p.stroke.actions
        np.testing.assert_allclose(a[:, :2], truth[:, :2], atol=2e-3)
        np.testing.assert_allclose(a[:, 2], truth[:, 2], atol=0.03)
        assert 15.0 < p.force_z_n[p.segment[0] : p.segment[1]].max() < 25.0
    # the dataset the trainer reads back: same strokes, p_cap, masks at 96x96
    arr = DemoDataset(tmp_path / "demos").arrays()
    assert arr.actions.shape == (2, 16, 3) and arr.masks.shape == (2, 96, 96)
    np.testing.assert_allclose(arr.actions[0], pushes[0].stroke.actions, atol=1e-6)
    np.testing.assert_allclose(arr.states[0][:3], CAP[:3], atol=1e-3)
    assert arr.masks[0].any()
    # teach mode around every push, ended before the next move to p_cap
    m = [x for x in cell.methods("control") if x in ("teachMode", "endTeachMode", "moveL")]
    assert m == ["moveL", "teachMode", "endTeachMode"] * 2 + ["moveL"]


def test_interrupted_session_keeps_finished_pushes(tmp_path):
    ex, cell, writer = _setup(tmp_path, Operator(raise_on_push=3))
    rec = DemoRecorder(ex, writer, log=lambda _m: None)
    with pytest.raises(KeyboardInterrupt):
        rec.record_episode("task-1", material="peanut_butter")
    assert cell.methods("control")[-1] == "endTeachMode"  # freedrive ended in the finally
    ds = DemoDataset(tmp_path / "demos")
    assert len(ds) == 2 and ds.episodes[0]["interrupted"]


def test_killed_process_keeps_staged_pushes(tmp_path):
    ex, _, writer = _setup(tmp_path, Operator())
    rec = DemoRecorder(ex, writer, log=lambda _m: None)
    writer.begin_episode("task-2")
    rec.record_push()
    rec.record_push()
    del writer, rec  # no end_episode, no close: as if the process died here
    reopened = DemoWriter(tmp_path / "demos")
    assert reopened.num_pushes == 2
    assert len(DemoDataset(tmp_path / "demos").arrays()) == 2


class FakeSpaceMouse:
    """Scripted SpaceMouse states: +x with button 0 for 100 reads, +y for 50, then done."""

    def __init__(self, script):
        self.script, self.n = script, 0

    def read(self):
        from types import SimpleNamespace

        self.n += 1
        x, y, z, yaw, b0, b1 = self.script(self.n)
        return SimpleNamespace(x=x, y=y, z=z, yaw=yaw, buttons=[b0, b1])


def test_spacemouse_records_the_button_segment(tmp_path):
    def script(n):
        if n <= 20:
            return (0.0, 0.0, 0.0, 0.0, 0, 0)  # idle
        if n <= 120:
            return (1.0, 0.0, 0.0, 0.0, 1, 0)  # +x at full speed, recording
        if n <= 170:
            return (0.0, 1.0, 0.0, 0.0, 1, 0)  # +y, recording
        return (0.0, 0.0, 0.0, 0.0, 0, 1)  # done

    ex, cell, writer = _setup(tmp_path, table_z_m=-0.5)
    cfg = TeleopConfig(max_speed_mps=0.05)
    rec = DemoRecorder(
        ex, writer, SpaceMouseInput(FakeSpaceMouse(script), cfg), cfg, log=lambda _m: None
    )
    writer.begin_episode("sm")
    p = rec.record_push()
    writer.close()
    speeds = np.array([a[0] for m, a in cell.motion_calls() if m == "speedL"])
    assert np.abs(speeds[:, :3]).max() <= 0.05 + 1e-12
    # the path: 1 s at 5 cm/s along base +x, then 0.5 s along base +y (capture -y)
    a = p.stroke.actions
    np.testing.assert_allclose(a[0, :2], [0.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(a[-1, :2], [0.05, -0.025], atol=3e-3)
    length = np.linalg.norm(np.diff(a[:, :2], axis=0), axis=1).sum()
    assert length == pytest.approx(0.075, abs=4e-3)
    assert "speedStop" in cell.methods("control")


def test_spacemouse_stops_at_the_workspace_box(tmp_path):
    ex, cell, writer = _setup(tmp_path, table_z_m=-0.5)
    dev = FakeSpaceMouse(lambda n: (0.0, 0.0, 1.0, 0.0, 1, 0))  # up forever
    rec = DemoRecorder(ex, writer, SpaceMouseInput(dev), log=lambda _m: None)
    writer.begin_episode("box")
    with pytest.raises(ExecutionFault, match="workspace"):
        rec.record_push()
    assert cell.methods("control")[-1] == "speedStop"
    assert ex.config.inside_workspace(cell.pose()[:3])[0]


class OutsideOperator(Operator):
    """Like :class:`Operator`, but the push runs on to base x = 0.75 m (capture x = 0.30 m),
    beyond the camera's work area (capture x <= 0.24 m)."""

    def __call__(self, t: float) -> np.ndarray:
        if 1.5 <= t < 3.5:
            x = float(_lerp([0.40], [0.75], (t - 1.5) / 2.0)[0])
            return _pose(x, -0.05, -0.004, 0.0)
        if t >= 3.5:
            return _pose(0.75, -0.05, float(_lerp([-0.004], [0.03], (t - 3.5) / 0.5)[0]), 0.0)
        if t < 1.0:
            x, y, z = _lerp(CAP[:3], (0.40, -0.05, 0.02), t)
            return _pose(x, y, z, 0.0)
        return _pose(0.40, -0.05, float(_lerp([0.02], [-0.004], (t - 1.0) / 0.5)[0]), 0.0)


def test_push_leaving_the_work_area_is_a_fault_and_not_stored(tmp_path):
    ex, _, writer = _setup(tmp_path, OutsideOperator())
    rec = DemoRecorder(ex, writer, log=lambda _m: None)
    with pytest.raises(ExecutionFault, match="work area") as exc:
        rec.record_episode("outside")
    assert exc.value.reason == "outside_work_area"
    ds = DemoDataset(tmp_path / "demos")
    assert len(ds) == 0 and ds.episodes[0]["interrupted"]


def test_recorded_rotation_in_place_keeps_its_actions():
    # the operator pushes 0.1 m along base x, then turns the tool by 0.6 rad on the spot
    # (the TCP wobbling by a micrometre, as a hand on the arm does)
    from pushwiper.executors.ur7e_math import pose_to_matrix
    from pushwiper.teleop import stroke_from_path

    push = [_pose(0.40 + 0.1 * s, -0.05, -0.004, 0.0) for s in np.linspace(0, 1, 101)]
    turn = [_pose(0.50 + 1e-6 * math.sin(9 * p), -0.05, -0.004, p) for p in np.linspace(0, 0.6, 61)]
    T = np.array([pose_to_matrix(p) for p in push + turn[1:]])
    xy, yaw = path_in_capture_frame(T, pose_to_matrix(np.array(CAP)))
    s = stroke_from_path(xy, yaw, n=16, bounds_m=FRAME.bounds_m)
    # capture yaw = -tool yaw (the capture frame looks down); the push keeps yaw 0
    turned = np.abs(s.yaws) > 1e-6
    assert 2 <= turned.sum() <= 6 and s.yaws[-1] == pytest.approx(-0.6)
    np.testing.assert_allclose(s.positions[turned, 0], 0.05, atol=1e-5)  # on the spot


def test_segment_contacts_with_hysteresis():
    t = np.arange(20) * 0.1
    f = np.array([0, 0, 6, 8, 4, 8, 2, 1, 1, 0, 0, 7, 7, 7, 0, 0, 0, 0, 0, 7], float)
    # 4 N is above the release level (2.5 N): the first contact continues through it
    assert segment_contacts(f, t, 5.0, 0.2) == [(2, 6), (11, 14), (19, 20)]
    assert segment_contacts(np.zeros(5), t[:5], 5.0, 0.2) == []


@given(
    x0=st.floats(-0.2, 0.2),
    y0=st.floats(-0.2, 0.2),
    psi=st.floats(-3.0, 3.0),
    height=st.floats(0.2, 0.6),
    cap_yaw=st.floats(-math.pi, math.pi),
)
def test_path_in_capture_frame_inverts_the_capture_pose(x0, y0, psi, height, cap_yaw):
    from scipy.spatial.transform import Rotation

    C = default_capture_pose(height)
    C[:3, :3] = Rotation.from_euler("z", cap_yaw).as_matrix() @ C[:3, :3]
    # a TCP at capture-frame (x0, y0) on the table, yawed by psi from capture x
    T = np.eye(4)
    T[:3, :3] = C[:3, :3] @ Rotation.from_euler("z", psi).as_matrix()
    T[:3, 3] = C[:3, :3] @ np.array([x0, y0, height]) + C[:3, 3]
    xy, yaw = path_in_capture_frame(T[None], C)
    np.testing.assert_allclose(xy[0], [x0, y0], atol=1e-9)
    assert math.isclose(math.remainder(yaw[0] - psi, 2 * math.pi), 0.0, abs_tol=1e-9)


@pytest.mark.slow
def test_pushwiper_train_reads_a_recorded_dataset(tmp_path):
    """`pushwiper train` runs unchanged on demonstrations recorded on the (fake) arm."""
    pytest.importorskip("torch")
    from pushwiper.cli import main

    ex, _, writer = _setup(tmp_path, Operator(), masks_left=3)
    DemoRecorder(ex, writer, log=lambda _m: None).record_episode("t", material="ketchup")
    writer.close()
    out = tmp_path / "train"
    argv = ["train", "--dataset.root", str(tmp_path / "demos"), "--output_dir", str(out)]
    argv += ["--steps", "2", "--batch_size", "2", "--augment", "1", "--no_progress"]
    assert main(argv) == 0
    assert any(out.rglob("*.safetensors"))
