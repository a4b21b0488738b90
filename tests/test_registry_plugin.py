"""A third-party executor registers through a real ``pushwiper.executors`` entry point.

The test writes a tiny distribution (a module plus a ``.dist-info`` with
``entry_points.txt``) into a temporary folder on ``sys.path``, exactly what ``pip install``
of a plugin package leaves in site-packages, and checks that the registry lists and
loads it and that it passes the shipped conformance suite.  Then every executor
registered in this installation that can be built here without arguments is checked too
(a real-robot executor needs a host: it is checked on its ``fake()`` arm when it has one,
as ``UR7eExecutor.fake()`` is; sim and pinocchio are also checked directly in their own
test files).
"""

from __future__ import annotations

import inspect
import sys
import textwrap

import numpy as np
import pytest

from pushwiper.check_executor import ExecutorCheckError, check_executor
from pushwiper.errors import PushWiperError
from pushwiper.registry import available_executors, load_executor, make_executor

PLUGIN_SOURCE = textwrap.dedent(
    '''
    """A minimal executor: a square stain that the sponge path wipes off where it passes."""

    import numpy as np

    from pushwiper.errors import TrajectoryRefused
    from pushwiper.executor import ExecutionReport, Observation
    from pushwiper.frames import CaptureFrame, default_capture_pose
    from pushwiper.planar import PlanarPath


    class DummyExecutor:
        name = "dummy"
        surface = None
        stations = None

        def __init__(self, reach_m=1.0):
            self.reach_m = reach_m
            self.frame = CaptureFrame.orthographic((60, 80))
            self.T_base_cap = default_capture_pose()
            self.mask = np.zeros((60, 80), dtype=bool)
            self.mask[20:40, 30:50] = True
            self.clock = 0.0

        @property
        def elapsed_s(self):
            return self.clock

        def observe(self):
            return Observation(self.mask.copy(), self.T_base_cap.copy(), self.frame, self.clock)

        def execute(self, trajectory):
            far = np.linalg.norm(trajectory.positions, axis=1) > self.reach_m
            if far.any():
                i = int(np.argmax(far))
                raise TrajectoryRefused(f"sample {i} is out of reach", index=i)
            path = PlanarPath.from_pose_trajectory(trajectory, self.T_base_cap)
            uv = np.round(self.frame.metres_to_pixels(path.xy)).astype(int)
            for u, v in uv:
                self.mask[max(v - 3, 0) : v + 4, max(u - 5, 0) : u + 6] = False
            self.clock += trajectory.duration
            n = len(trajectory)
            return ExecutionReport(
                times=trajectory.times - trajectory.times[0],
                achieved_positions=np.array(trajectory.positions),
                commanded_positions=np.array(trajectory.positions),
                force_z_n=np.full(n, 20.0),
                tracking_error_m=np.zeros(n),
                force_error_n=np.zeros(n),
                duration_s=trajectory.duration,
            )

        def run_primitive(self, primitive):
            self.clock += max(primitive.trajectory.duration, 1.0)
            return ExecutionReport(duration_s=max(primitive.trajectory.duration, 1.0))

        def close(self):
            pass
    '''
)


@pytest.fixture
def plugin_on_path(tmp_path, monkeypatch):
    (tmp_path / "pw_dummy_plugin.py").write_text(PLUGIN_SOURCE)
    dist = tmp_path / "pw_dummy_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: pw-dummy-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[pushwiper.executors]\ndummy = pw_dummy_plugin:DummyExecutor\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("pw_dummy_plugin", None)


def test_entry_point_plugin_is_listed_loaded_and_conforms(plugin_on_path):
    assert "dummy" in available_executors()
    assert "pw_dummy_plugin" not in sys.modules  # listing does not import the plugin
    cls = load_executor("dummy")
    assert cls.__name__ == "DummyExecutor"
    ex = make_executor("dummy", reach_m=1.0)
    passed = check_executor(ex)
    assert passed == ["protocol", "observe", "execute", "refuse", "primitive"]
    assert ex.observe().mask.sum() < 400  # the probe stroke wiped part of the square


def test_plugin_disappears_with_its_distribution():
    assert "dummy" not in available_executors()


def test_check_executor_catches_a_plugin_that_moves_before_refusing(plugin_on_path):
    ex = make_executor("dummy", reach_m=1e6)  # never refuses: the refusal check must fail
    with pytest.raises(ExecutorCheckError, match=r"\[refuse\]"):
        check_executor(ex)


def _fake_ur7e(factory):
    """``UR7eExecutor.fake()`` with a still camera seeing one red blob (the fake's clock)."""
    from pushwiper.camera import StillCamera
    from pushwiper.executors.ur7e_fake import FakeUR7e
    from pushwiper.frames import CaptureFrame

    img = np.full((48, 64, 3), 200, np.uint8)
    img[20:30, 20:40] = (30, 30, 200)
    cell = FakeUR7e()
    return factory.fake(
        cell=cell,
        camera=StillCamera(img, clock=cell.clock),
        frame=CaptureFrame.pinhole((48, 64), 60.0, 60.0, 31.5, 23.5, 0.45),
        detector=lambda im: im[:, :, 2].astype(int) > im[:, :, 0].astype(int) + 50,
    )


#: real-robot executors, checked on their fake arms (no host needed)
_FAKE_ARMS = {"ur7e": _fake_ur7e}


def _constructible(name: str):
    try:
        factory = load_executor(name)
    except ImportError as exc:
        pytest.skip(f"executor {name!r} needs a missing dependency: {exc}")
    required = [
        p.name
        for p in inspect.signature(factory).parameters.values()
        if p.default is p.empty and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    ]
    if name in _FAKE_ARMS:  # a real-robot executor is checked on its fake arm
        return _FAKE_ARMS[name](factory)
    if required:
        pytest.skip(f"executor {name!r} needs arguments to be built: {', '.join(required)}")
    try:
        return factory()
    except (PushWiperError, ImportError, OSError, RuntimeError, ConnectionError) as exc:
        pytest.skip(f"executor {name!r} cannot be constructed here: {exc}")


@pytest.mark.parametrize("name", available_executors())
def test_every_registered_executor_that_can_be_built_here_conforms(name):
    ex = _constructible(name)
    try:
        # an executor is never mistaken for a planner (StrokePlanner.plan(obs))
        assert not hasattr(ex, "plan")
        assert check_executor(ex) == ["protocol", "observe", "execute", "refuse", "primitive"]
    finally:
        ex.close()


def test_executors_check_names_the_runtime_dependency_an_import_does_not_need(capsys, monkeypatch):
    """`pushwiper executors --check`: the UR7e executor imports without ur_rtde (its fake
    runs), but its hardware needs it, which the check must say instead of "ok"."""
    from pushwiper import _deps
    from pushwiper.cli import main

    real = _deps.is_available
    monkeypatch.setattr(_deps, "is_available", lambda m: m not in ("rtde_control",) and real(m))
    assert main(["executors", "--check"]) == 0
    lines = dict(line.split("\t", 1) for line in capsys.readouterr().out.splitlines())
    assert lines["ur7e"].startswith("imports, but its hardware needs rtde_control")
    assert "pushwiper[ur]" in lines["ur7e"]
    monkeypatch.setattr(_deps, "is_available", lambda m: True)
    assert main(["executors", "--check"]) == 0
    lines = dict(line.split("\t", 1) for line in capsys.readouterr().out.splitlines())
    assert lines["ur7e"] == "ok"
