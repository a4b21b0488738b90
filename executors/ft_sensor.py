"""Force/torque sources for the real UR7e executor.

Conventions (what the hybrid controller expects): a wrench is ``(Fx, Fy, Fz, Tx, Ty, Tz)``
[N, N m], the force and torque the **environment exerts on the tool**, referenced at the
TCP.  Pressing the sponge onto a table with the tool z axis pointing into it gives
``Fz < 0`` in the tool frame (the table pushes back along -tool z), i.e. the controller's
``force_z_n = -wrench_tool[2] > 0``.

Sources implement the :class:`FTSensor` protocol: ``read() -> (wrench (6,), timestamp [s])``
in the axes named by ``frame`` (``"tool"`` or ``"base"``), and ``zero()`` to remove the
current reading as a bias.  :func:`wrench_to_tool` rotates a reading into tool axes.

- :class:`RTDEForceSource`: the UR's built-in sensing through ``getActualTCPForce``.
  **Frame assumption (stated, not verified on hardware here):** URScript's
  ``get_tcp_force()`` documentation says the wrench is at the TCP in the axes of the
  *robot base*, payload-compensated, and is the *external* wrench acting on the tool;
  ``ur_rtde``'s docstring only says "generalized forces in the TCP".  Both the axes
  (``frame``) and the sign (``sign``: +1 = reading is the wrench on the tool) are
  configurable; check them once on the arm by pressing the sponge down by hand (see
  docs/ur7e.md).
- :class:`SerialFTSensor`: an external sensor on a serial line, e.g. the paper's
  Kunwei KWR75B (RS-422 over a USB adapter).  The byte-level frame format is isolated in
  :func:`parse_kwr75_frame` / :data:`KWR75_REQUEST`, written from one public ROS driver
  (ian-chuang/kwr75_force_sensor_ros2: request ``49 AA 0D 0A``, reply 28 bytes = ``49 AA``,
  six little-endian float32 Fx Fy Fz [N] Mx My Mz [N m], ``0D 0A``, 460800 baud).
  **Unverified**: nobody here has checked it against a sensor or its datasheet.
  ``pyserial`` is imported only when a port name (not a port object) is given.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from pushwiper._validate import as_array, positive
from pushwiper.errors import ExecutionFault, InvalidInputError

#: Axes a sensor can report in.
FRAMES = ("tool", "base")


@runtime_checkable
class FTSensor(Protocol):
    """A force/torque source: the wrench on the tool at the TCP, in ``frame`` axes."""

    frame: str

    def read(self) -> tuple[np.ndarray, float]:
        """``(wrench (6,) [N, N m], timestamp [s])``; the timestamp advances per new sample."""
        ...

    def zero(self) -> None:
        """Take the current reading as the zero (call with the tool free of contact)."""
        ...


def wrench_to_tool(wrench: np.ndarray, frame: str, R_base_tcp: np.ndarray) -> np.ndarray:
    """Express a TCP-referenced wrench (6,) in tool axes.

    ``frame="base"``: rotate force and torque by ``R_base_tcp.T`` (same reference point,
    the TCP, so no lever-arm term).  ``frame="tool"``: returned unchanged (a copy).
    """
    w = np.asarray(wrench, dtype=float)
    if frame == "tool":
        return w.copy()
    if frame != "base":
        raise InvalidInputError(f"frame must be one of {FRAMES}, got {frame!r}")
    Rt = np.asarray(R_base_tcp, dtype=float).T
    return np.concatenate((Rt @ w[:3], Rt @ w[3:]))


class RTDEForceSource:
    """``getActualTCPForce`` of an ``RTDEReceiveInterface`` as an :class:`FTSensor`.

    Args:
        rtde_receive: the receive interface (``getActualTCPForce``, ``getTimestamp``).
        rtde_control: the control interface, for ``zeroFtSensor`` (None: ``zero`` raises).
        frame: axes of the reading, ``"base"`` (default; see the module note) or ``"tool"``.
        sign: +1 if the reading is the wrench the environment exerts on the tool (the
            default assumption), -1 if it is the wrench the tool exerts on the environment.
    """

    def __init__(
        self,
        rtde_receive: object,
        rtde_control: object | None = None,
        *,
        frame: str = "base",
        sign: float = 1.0,
    ) -> None:
        if frame not in FRAMES:
            raise InvalidInputError(f"frame must be one of {FRAMES}, got {frame!r}")
        if sign not in (1.0, -1.0):
            raise InvalidInputError(f"sign must be +1 or -1, got {sign}")
        self.frame = frame
        self.sign = float(sign)
        self._r = rtde_receive
        self._c = rtde_control

    def read(self) -> tuple[np.ndarray, float]:
        w = np.asarray(self._r.getActualTCPForce(), dtype=float)
        return self.sign * w, float(self._r.getTimestamp())

    def zero(self) -> None:
        if self._c is None:
            raise InvalidInputError("zero() needs the RTDE control interface (zeroFtSensor)")
        if self._c.zeroFtSensor() is False:
            raise ExecutionFault("zeroFtSensor was rejected by the controller", "ft_zero")


# ---------------------------------------------------------------------------------------
# KWR75 frame format (unverified, see the module docstring)
# ---------------------------------------------------------------------------------------
#: Bytes asking the sensor for one conversion result.
KWR75_REQUEST = b"\x49\xaa\x0d\x0a"
#: First two bytes of a reply frame.
KWR75_HEADER = b"\x49\xaa"
#: Last two bytes of a reply frame.
KWR75_TAIL = b"\x0d\x0a"
#: Reply frame length [bytes]: header 2 + 6 float32 + tail 2.
KWR75_FRAME_LEN = 28


def parse_kwr75_frame(buffer: bytes | bytearray) -> tuple[np.ndarray | None, int]:
    """Find and decode the first complete KWR75 reply frame in ``buffer``.

    Returns ``(wrench, consumed)``: the (6,) wrench ``Fx, Fy, Fz [N], Mx, My, Mz [N m]``
    in the sensor's own axes (None if no complete valid frame is present yet) and how
    many bytes of ``buffer`` were used up (garbage before a frame, the frame itself, or a
    corrupt frame are consumed; an incomplete trailing frame is kept).
    """
    buf = bytes(buffer)
    start = 0
    while True:
        i = buf.find(KWR75_HEADER, start)
        if i < 0:
            # keep a trailing 0x49 that may be the first header byte of the next frame
            keep = 1 if buf.endswith(KWR75_HEADER[:1]) else 0
            return None, len(buf) - keep
        if len(buf) - i < KWR75_FRAME_LEN:
            return None, i
        frame = buf[i : i + KWR75_FRAME_LEN]
        if frame[-2:] != KWR75_TAIL:
            start = i + 1  # a header pattern inside garbage; resynchronise after it
            continue
        values = struct.unpack("<6f", frame[2:26])
        if not all(math.isfinite(v) for v in values):
            start = i + KWR75_FRAME_LEN
            continue
        return np.array(values, dtype=float), i + KWR75_FRAME_LEN


def encode_kwr75_frame(wrench: np.ndarray) -> bytes:
    """The reply frame :func:`parse_kwr75_frame` decodes to ``wrench`` (tests, emulators)."""
    w = as_array(wrench, "wrench", shape=(6,))
    return KWR75_HEADER + struct.pack("<6f", *w.tolist()) + KWR75_TAIL


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class SerialFTSensor:
    """An external F/T sensor on a serial line (KWR75 request/reply protocol by default).

    The reading is mapped to the TCP in tool axes with the fixed mounting
    ``R_tool_sensor`` (sensor axes -> tool axes) and ``p_tool_sensor`` (sensor origin in
    the tool frame [m]): ``F = R f``, ``T = R t + p x F`` (moment moved from the sensor
    origin to the TCP).  ``sign`` = +1 if the sensor reports the wrench acting on the
    tool side (check once by pressing the sponge; unverified for the KWR75).  No
    payload-gravity compensation: zero with the tool in the orientation it will work in
    (the executor zeroes right above the first contact point); a large change of tilt
    during a stroke then shows the sponge's weight as a force error.

    Args:
        port: a serial port object with ``write(bytes)`` and ``read(n) -> bytes`` (e.g. a
            ``serial.Serial``), or a device name such as ``"/dev/ttyUSB0"`` (opened with
            pyserial at ``baudrate``).
        baudrate: line speed for a device name.
        R_tool_sensor: (3, 3) rotation sensor axes -> tool axes.
        p_tool_sensor: (3,) sensor origin in the tool frame [m].
        sign: +1 or -1, see above.
        scale: multiplies the decoded values (units of the device -> N, N m).
        timeout_s: give up a read after this long without a frame [s].
        request: bytes sent before each read (None = the sensor streams on its own).
        parse: frame decoder, ``parse(buffer) -> (wrench | None, consumed)``.
        clock: timestamp source [s].
    """

    frame = "tool"

    def __init__(
        self,
        port: object,
        *,
        baudrate: int = 460800,
        R_tool_sensor: np.ndarray | None = None,
        p_tool_sensor: np.ndarray | None = None,
        sign: float = 1.0,
        scale: float = 1.0,
        timeout_s: float = 0.05,
        request: bytes | None = KWR75_REQUEST,
        parse: Callable[[bytes], tuple[np.ndarray | None, int]] = parse_kwr75_frame,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if isinstance(port, str):
            from pushwiper._deps import require

            serial = require("serial", extra="ft")
            port = serial.Serial(port, baudrate=baudrate, timeout=timeout_s)
        for name in ("read", "write"):
            if not callable(getattr(port, name, None)):
                raise InvalidInputError(f"port must have read(n) and write(bytes); no {name}")
        self._port = port
        R = (
            np.eye(3)
            if R_tool_sensor is None
            else as_array(R_tool_sensor, "R_tool_sensor", shape=(3, 3))
        )
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InvalidInputError("R_tool_sensor must be a rotation matrix")
        self.R_tool_sensor = R
        self.p_tool_sensor = (
            np.zeros(3)
            if p_tool_sensor is None
            else as_array(p_tool_sensor, "p_tool_sensor", shape=(3,))
        )
        if sign not in (1.0, -1.0):
            raise InvalidInputError(f"sign must be +1 or -1, got {sign}")
        self.sign = float(sign)
        self.scale = positive(scale, "scale")
        self.timeout_s = positive(timeout_s, "timeout_s")
        self.request = request
        self._parse = parse
        self._clock = clock
        self._buf = bytearray()
        self.bias = np.zeros(6)

    def read_raw(self) -> tuple[np.ndarray, float]:
        """One decoded sample in sensor axes (scaled, signed, no bias removed) and its time."""
        if self.request:
            self._port.write(self.request)
        deadline = self._clock() + self.timeout_s
        while True:
            w, used = self._parse(bytes(self._buf))
            del self._buf[:used]
            if w is not None:
                return self.sign * self.scale * w, self._clock()
            if self._clock() > deadline:
                raise ExecutionFault(
                    f"no valid F/T frame within {self.timeout_s} s", "stale_measurement"
                )
            chunk = self._port.read(KWR75_FRAME_LEN)
            if chunk:
                self._buf.extend(chunk)

    def _to_tool(self, w_sensor: np.ndarray) -> np.ndarray:
        F = self.R_tool_sensor @ w_sensor[:3]
        T = self.R_tool_sensor @ w_sensor[3:] + _skew(self.p_tool_sensor) @ F
        return np.concatenate((F, T))

    def read(self) -> tuple[np.ndarray, float]:
        w, ts = self.read_raw()
        return self._to_tool(w - self.bias), ts

    def zero(self, samples: int = 20) -> None:
        """Average ``samples`` readings as the bias (tool free of contact)."""
        if not isinstance(samples, int) or samples < 1:
            raise InvalidInputError(f"samples must be an int >= 1, got {samples!r}")
        self.bias = np.mean([self.read_raw()[0] for _ in range(samples)], axis=0)


__all__ = [
    "FRAMES",
    "KWR75_FRAME_LEN",
    "KWR75_REQUEST",
    "FTSensor",
    "RTDEForceSource",
    "SerialFTSensor",
    "encode_kwr75_frame",
    "parse_kwr75_frame",
    "wrench_to_tool",
]
