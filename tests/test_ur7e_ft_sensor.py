"""F/T sources: frame conversion, the KWR75 frame parser (on synthetic bytes), the
serial sensor's mounting transform, and the fast rotation-vector maths of the loop."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pushwiper.errors import ExecutionFault, InvalidInputError
from pushwiper.executors.ft_sensor import (
    KWR75_REQUEST,
    FTSensor,
    RTDEForceSource,
    SerialFTSensor,
    encode_kwr75_frame,
    parse_kwr75_frame,
    wrench_to_tool,
)
from pushwiper.executors.ur7e_math import (
    matrix_to_pose,
    matrix_to_rotvec,
    pose_to_matrix,
    rotvec_to_matrix,
)

finite = st.floats(-500.0, 500.0, allow_nan=False)
wrenches = st.lists(finite, min_size=6, max_size=6).map(np.array)
rotations = (
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: Rotation.from_quat(q).as_matrix())
)


@given(w=wrenches, R=rotations)
def test_wrench_to_tool_rotates_force_and_torque(w, R):
    out = wrench_to_tool(w, "base", R)
    np.testing.assert_allclose(R @ out[:3], w[:3], atol=1e-9)
    np.testing.assert_allclose(R @ out[3:], w[3:], atol=1e-9)
    np.testing.assert_array_equal(wrench_to_tool(w, "tool", R), w)


def test_table_reaction_is_negative_tool_z():
    # the table pushes the tool up (base +z); the tool points down: force_z_n = -w_tool[2] > 0
    R_down = np.diag([1.0, -1.0, -1.0])
    w = wrench_to_tool(np.array([0, 0, 20.0, 0, 0, 0]), "base", R_down)
    assert -w[2] == pytest.approx(20.0)


class _Recv:
    def __init__(self):
        self.t = 0.0

    def getActualTCPForce(self):
        return [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]

    def getTimestamp(self):
        self.t += 0.002
        return self.t


def test_rtde_force_source_sign_and_frame():
    src = RTDEForceSource(_Recv(), None, frame="base", sign=-1.0)
    assert isinstance(src, FTSensor)
    w, t = src.read()
    np.testing.assert_array_equal(w, [-1, -2, -3, -0.1, -0.2, -0.3])
    assert t == pytest.approx(0.002)
    with pytest.raises(InvalidInputError, match="zeroFtSensor"):
        src.zero()
    with pytest.raises(InvalidInputError, match="frame"):
        RTDEForceSource(_Recv(), frame="flange")


@given(w=st.lists(st.floats(-300, 300, width=32), min_size=6, max_size=6))
def test_kwr75_frame_round_trip(w):
    frame = encode_kwr75_frame(np.array(w))
    assert len(frame) == 28 and frame[:2] == b"\x49\xaa" and frame[-2:] == b"\r\n"
    out, used = parse_kwr75_frame(b"\x00\x13" + frame + b"\x49")
    assert used == 30
    np.testing.assert_array_equal(out, np.array(w, dtype=np.float32).astype(float))


def test_kwr75_parser_resynchronises_and_waits_for_partial_frames():
    good = encode_kwr75_frame(np.arange(6.0))
    # a header pattern inside garbage with a wrong tail must be skipped
    junk = b"\x49\xaa" + b"\x01" * 26
    out, used = parse_kwr75_frame(junk + good)
    np.testing.assert_array_equal(out, np.arange(6.0))
    assert used == len(junk) + len(good)
    out, used = parse_kwr75_frame(good[:20])
    assert out is None and used == 0  # incomplete: keep everything
    nan_frame = b"\x49\xaa" + struct.pack("<6f", *[math.nan] * 6) + b"\r\n"
    out, used = parse_kwr75_frame(nan_frame + good)
    np.testing.assert_array_equal(out, np.arange(6.0))


class _Port:
    """A serial port that answers each request with one frame, split into small chunks."""

    def __init__(self, wrench):
        self.wrench, self.buf, self.writes = np.asarray(wrench, float), b"", []

    def write(self, data):
        self.writes.append(bytes(data))
        self.buf += encode_kwr75_frame(self.wrench)

    def read(self, n):
        chunk, self.buf = self.buf[:5], self.buf[5:]
        return chunk


def test_serial_sensor_mounting_transform_and_zero():
    # sensor rotated 90 deg about z relative to the tool, origin 0.1 m up the tool z axis
    R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    p = np.array([0.0, 0.0, -0.1])
    f_s = np.array([2.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    port = _Port(f_s)
    sensor = SerialFTSensor(
        port, R_tool_sensor=R, p_tool_sensor=p, clock=iter(np.arange(0.0, 100.0, 1e-4)).__next__
    )
    w, _ = sensor.read()
    F = R @ f_s[:3]
    np.testing.assert_allclose(w[:3], F, atol=1e-6)
    np.testing.assert_allclose(w[3:], np.cross(p, F), atol=1e-6)  # moment moved to the TCP
    assert port.writes[0] == KWR75_REQUEST
    sensor.zero(samples=3)
    np.testing.assert_allclose(sensor.read()[0], 0.0, atol=1e-6)


def test_serial_sensor_times_out_as_stale():
    class Silent:
        def write(self, d):
            pass

        def read(self, n):
            return b""

    clock = iter(np.arange(0.0, 10.0, 0.01)).__next__
    with pytest.raises(ExecutionFault, match="no valid F/T frame") as info:
        SerialFTSensor(Silent(), clock=clock).read()
    assert info.value.reason == "stale_measurement"


rotvecs = st.tuples(
    st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3),
    st.one_of(
        st.floats(0.0, math.pi),
        st.floats(math.pi - 1e-3, math.pi),
        st.floats(0.0, 1e-6),
        st.just(math.pi),
    ),
).map(lambda a: np.asarray(a[0]) / np.linalg.norm(a[0]) * a[1])


@given(rv=rotvecs)
def test_fast_rotvec_maths_matches_scipy(rv):
    R = rotvec_to_matrix(rv)
    np.testing.assert_allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-12)
    back = matrix_to_rotvec(R)
    np.testing.assert_allclose(rotvec_to_matrix(back), R, atol=1e-12)
    assert np.linalg.norm(back) <= math.pi + 1e-12
    pose = np.concatenate(([0.1, -0.2, 0.3], rv))
    np.testing.assert_allclose(
        pose_to_matrix(matrix_to_pose(pose_to_matrix(pose))), pose_to_matrix(pose), atol=1e-12
    )
