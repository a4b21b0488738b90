"""A fake UR7e at the ``rtde_control`` / ``rtde_receive`` Python API boundary.

Length (~710 lines), one module: one fake arm.  Its servo model, contact, force
reading, watchdog, clock and fault injection act on the same simulated state that the
two ``ur_rtde`` interfaces read and write.

There is no mock mode in ``ur_rtde`` and URSim needs Docker, so the real-robot executor
is tested against this fake instead.  It models what matters for the executor's logic:

- a **position-servoed arm**: ``servoL`` sets a target that the TCP follows with a
  first-order lag (time constant ``lag_s``); ``moveL`` moves linearly at the requested
  speed (blocking, or asynchronously while the clock advances); ``teachMode`` lets a
  scripted "operator" (``operator(t) -> UR pose``) move the arm; ``speedL`` integrates a
  tool velocity;
- **joints**: ``getActualQ`` reports :data:`FAKE_Q` with wrist_3 (the last joint)
  following the tool's turns about its own z axis (a turn the Cartesian moves wind
  up); ``moveJ`` turns wrist_3 only, the one joint whose move keeps the flange in
  place (the fake has no kinematic model for any other joint move);
- a **spring contact**: a table plane ``z = table_z_m`` in the base frame; the sponge face
  (the TCP) penetrating it by ``d`` gets the force ``k d`` along base +z and Coulomb
  friction ``mu k d`` against its sliding direction.  The arm is infinitely stiff (a
  position-controlled UR ignores contact forces), so the force follows the command;
- the **force reading** ``getActualTCPForce``: the wrench the environment exerts on the
  tool at the TCP, in base-frame axes (``ft_frame="base"``, what the executor assumes by
  default) or tool axes, plus a constant sensor bias (removed by ``zeroFtSensor``) and
  optional Gaussian noise;
- the **RTDE watchdog**: after ``setWatchdog(f)`` the control script stops (the arm
  halts and motion commands return False) when no control input arrives for ``1/f`` s;
- a **simulated clock**: ``initPeriod``/``waitPeriod`` and :meth:`FakeUR7e.sleep`
  advance simulated time, so a 3 s trajectory runs in milliseconds;
- **injected faults** (:class:`InjectedFault`): a force spike, connection loss
  (``RuntimeError`` from a call, like ``ur_rtde``), a NaN pose, stale data (timestamps
  and values stop advancing).

Every call on either interface is recorded in :attr:`FakeUR7e.calls` as
``(interface, method, args)`` with ``interface`` ``"control"`` or ``"receive"``, so tests
can assert the exact call sequence.  Method names and positional signatures follow
``ur_rtde`` 1.6 (checked against the 1.6.5 wheel's docstrings).

This module is numpy/scipy only and ships with the package so that
``examples/05_clean_ur7e.py --fake`` runs on a fresh install.

Length (~710 lines): the two interfaces act on one simulated cell (arm, contact, clock,
watchdog, faults), which they must share to stay consistent.
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import as_array, positive
from pushwiper.errors import InvalidInputError
from pushwiper.executors.ur7e_math import matrix_to_rotvec, rotvec_to_matrix

#: Fault kinds understood by :class:`InjectedFault`.
FAULT_KINDS = (
    "force_spike",
    "connection_loss",
    "nan_pose",
    "stale",
    "protective_stop",
    "emergency_stop",
    "reject_motion",
)
#: ``getSafetyMode`` the fake reports during a stop fault (UR: 3 protective, 7 robot e-stop).
STOP_SAFETY_MODES = {"protective_stop": 3, "emergency_stop": 7}
#: Joint vector the fake starts at [rad] (elbow up, tool down); only wrist_3 moves.
FAKE_Q = (math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
#: RTDE runs at 500 Hz on e-series: the fake's timestamps tick with this period [s].
RTDE_TICK_S = 0.002


@dataclass(frozen=True)
class InjectedFault:
    """A fault that starts at simulated time ``at_s`` [s].

    Attributes:
        kind: ``"force_spike"`` (``magnitude_n`` added along base +z for ``duration_s``),
            ``"connection_loss"`` (calls on ``interface`` raise ``RuntimeError``; the next
            ``calls`` calls, or all of them if None), ``"nan_pose"`` (``getActualTCPPose``
            and ``getActualQ`` return NaN from then on), ``"stale"`` (timestamp, pose,
            joints and force freeze),
            ``"protective_stop"`` / ``"emergency_stop"`` (the controller halts the arm and
            stops the script; ``getSafetyMode`` reports 3 / 7, motion commands and
            ``reuploadScript`` return False), ``"reject_motion"`` (``moveL`` and
            ``servoL`` return False, the script keeps running).
        at_s: simulated time [s] the fault starts.
        magnitude_n: force spike size [N].
        duration_s: force spike duration [s].
        interface: ``"receive"``, ``"control"`` or ``"both"`` (connection loss).
        calls: number of calls that fail for a connection loss (None = every later call).
    """

    kind: str
    at_s: float
    magnitude_n: float = 150.0
    duration_s: float = math.inf
    interface: str = "receive"
    calls: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise InvalidInputError(f"kind must be one of {FAULT_KINDS}, got {self.kind!r}")
        positive(self.at_s, "at_s", allow_zero=True)
        if not self.duration_s > 0:  # inf allowed: the fault lasts
            raise InvalidInputError(f"duration_s must be > 0, got {self.duration_s}")
        if self.interface not in ("receive", "control", "both"):
            raise InvalidInputError(
                f"interface must be 'receive', 'control' or 'both', got {self.interface!r}"
            )
        if self.calls is not None and (not isinstance(self.calls, int) or self.calls < 1):
            raise InvalidInputError(f"calls must be None or an int >= 1, got {self.calls!r}")


def _rot(rv: np.ndarray) -> np.ndarray:
    return rotvec_to_matrix(np.asarray(rv, dtype=float))


def _rotvec(R: np.ndarray) -> np.ndarray:
    return matrix_to_rotvec(R)


class FakeUR7e:
    """The simulated robot cell shared by one fake control and one fake receive interface.

    Args:
        initial_pose: starting TCP pose, UR ``(x, y, z, rx, ry, rz)`` [m, rad] in base.
        table_z_m: height of the table plane in the base frame [m].
        stiffness_n_per_m: contact stiffness of the sponge on the table [N/m].
        friction: Coulomb friction coefficient of the sponge on the table.
        lag_s: time constant of the servo tracking (first-order lag) [s].
        ft_frame: axes of ``getActualTCPForce``: ``"base"`` or ``"tool"``.
        ft_bias: (6,) constant offset of the force reading before zeroing [N, N m].
        force_noise_n: standard deviation of Gaussian force noise [N].
        faults: injected faults.
        operator: in teach mode the TCP follows ``operator(t_since_teach_start)`` (a UR pose).
        seed: RNG seed of the noise.
        tcp_offset: (6,) TCP in the flange frame (UR pose) that ``getTCPOffset`` reports;
            a joint move turns the TCP about the flange axis it defines.
        safety_limits: the controller's safety limits, ``safety_limits(kind, value) ->
            bool`` with ``kind`` ``"pose"`` (a UR pose, ``isPoseWithinSafetyLimits``) or
            ``"joints"`` (``isJointsWithinSafetyLimits``); None: everything is inside.
        initial_q: (6,) joints ``getActualQ`` starts at [rad] (default :data:`FAKE_Q`);
            pass the kinematic model's IK at ``initial_pose`` for a cell whose wrist_3
            is the model's.
        substep_s: longest integration step [s].  The servo lag and the linear moves are
            integrated exactly over a step (the target is constant between commands), so
            the step only sets the time resolution of friction and of the watchdog.

    Read by tests: ``max_penetration_m``, ``max_force_n``, ``wrist_range_rad`` (the
    lowest and highest wrist_3 seen [rad]), ``q`` (the joints now [rad]).
    """

    def __init__(
        self,
        initial_pose: np.ndarray | tuple[float, ...] = (0.45, 0.0, 0.30, math.pi, 0.0, 0.0),
        *,
        table_z_m: float = 0.0,
        stiffness_n_per_m: float = 5.0e3,
        friction: float = 0.3,
        lag_s: float = 0.02,
        ft_frame: str = "base",
        ft_bias: np.ndarray | tuple[float, ...] = (1.5, -0.8, 3.0, 0.02, -0.01, 0.005),
        force_noise_n: float = 0.0,
        faults: tuple[InjectedFault, ...] | list[InjectedFault] = (),
        operator: Callable[[float], np.ndarray] | None = None,
        seed: int = 0,
        tcp_offset: np.ndarray | tuple[float, ...] = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0),
        safety_limits: Callable[[str, np.ndarray], bool] | None = None,
        initial_q: np.ndarray | tuple[float, ...] = FAKE_Q,
        substep_s: float = 0.01,
    ) -> None:
        pose = as_array(initial_pose, "initial_pose", shape=(6,))
        self.p = pose[:3].copy()
        self.R = _rot(pose[3:])
        self.v = np.zeros(3)
        self.safety_limits = safety_limits
        self.tcp_offset = as_array(tcp_offset, "tcp_offset", shape=(6,)).copy()
        self._R_ft = _rot(self.tcp_offset[3:])  # flange -> TCP rotation
        self.q = as_array(initial_q, "initial_q", shape=(6,)).copy()
        self.table_z_m = float(table_z_m)
        self.stiffness = positive(stiffness_n_per_m, "stiffness_n_per_m")
        self.friction = positive(friction, "friction", allow_zero=True)
        self.lag_s = positive(lag_s, "lag_s")
        if ft_frame not in ("base", "tool"):
            raise InvalidInputError(f"ft_frame must be 'base' or 'tool', got {ft_frame!r}")
        self.ft_frame = ft_frame
        self.ft_bias = as_array(ft_bias, "ft_bias", shape=(6,)).copy()
        self.ft_zero = np.zeros(6)
        self.force_noise_n = positive(force_noise_n, "force_noise_n", allow_zero=True)
        self.faults = list(faults)
        self.operator = operator
        self.rng = np.random.default_rng(seed)
        self.substep_s = positive(substep_s, "substep_s")

        self.t = 0.0  # simulated seconds
        self.boot_s = 1000.0  # controller uptime at t = 0 (getTimestamp)
        self.calls: list[tuple[str, str, tuple]] = []
        self.script_running = True
        self.mode = "idle"  # idle | servo | move | joint | teach | speed
        self.servo_target: tuple[np.ndarray, np.ndarray] | None = None
        self._move: dict | None = None
        self._speed = np.zeros(6)
        self._teach_t0 = 0.0
        self.async_progress = -1
        self.watchdog_min_hz: float | None = None
        self._last_input_t = 0.0
        self.watchdog_tripped = False
        self._failures_left: dict[int, int | None] = {}
        self._frozen: dict | None = None
        self.period_s = 0.01
        self.max_penetration_m = 0.0
        self.wrist_range_rad = (float(self.q[5]), float(self.q[5]))  # lowest, highest seen
        self.max_force_n = 0.0
        self.safety_mode = 1  # NORMAL

    # -- factories with the ur_rtde constructor signatures ------------------------------
    def control_factory(self, hostname: str, frequency: float = -1.0) -> FakeRTDEControl:
        """Stands in for ``rtde_control.RTDEControlInterface(hostname, frequency)``."""
        self.calls.append(("control", "RTDEControlInterface", (hostname, frequency)))
        if frequency > 0:
            self.period_s = 1.0 / frequency
        return FakeRTDEControl(self)

    def receive_factory(self, hostname: str, frequency: float = -1.0) -> FakeRTDEReceive:
        """Stands in for ``rtde_receive.RTDEReceiveInterface(hostname, frequency)``."""
        self.calls.append(("receive", "RTDEReceiveInterface", (hostname, frequency)))
        return FakeRTDEReceive(self)

    # -- clock ----------------------------------------------------------------------------
    def clock(self) -> float:
        """Simulated time [s] (use as the executor's ``clock``)."""
        return self.t

    def sleep(self, seconds: float) -> None:
        """Advance simulated time (use as the executor's ``sleep``)."""
        self.advance(max(0.0, float(seconds)))

    def advance(self, dt: float) -> None:
        """Integrate the arm and the watchdog over ``dt`` seconds."""
        end = self.t + dt
        while end - self.t > 1e-9:
            h = min(self.substep_s, end - self.t)
            self._substep(h)
            self.t += h
            self._check_watchdog()
            self._check_safety()
        self.t = max(self.t, end)

    def _check_safety(self) -> None:
        """Enter an injected protective / emergency stop: halt the arm, stop the script."""
        for kind, mode in STOP_SAFETY_MODES.items():
            if self._active(kind) is not None and self.safety_mode == 1:
                self.safety_mode = mode
                self._halt()
                self.script_running = False

    def _check_watchdog(self) -> None:
        if (
            self.script_running
            and self.watchdog_min_hz is not None
            and self.t - self._last_input_t > 1.0 / self.watchdog_min_hz + 1e-9
        ):
            self.script_running = False
            self.watchdog_tripped = True
            self._halt()

    def _halt(self) -> None:
        self.mode = "idle"
        self.servo_target = None
        self._move = None
        self._speed[:] = 0.0
        if self.async_progress >= 0:
            self.async_progress = -1

    def _substep(self, h: float) -> None:
        p_old, R_old = self.p.copy(), self.R  # R is replaced, never written in place
        if self.mode == "servo" and self.servo_target is not None:
            a = 1.0 - math.exp(-h / self.lag_s)
            p_t, R_t = self.servo_target
            self.p = self.p + a * (p_t - self.p)
            dR = self.R.T @ R_t
            if abs(dR[0, 0] + dR[1, 1] + dR[2, 2] - 3.0) > 1e-15:  # orientation error left
                self.R = self.R @ _rot(a * _rotvec(dR))
        elif self.mode == "move" and self._move is not None:
            m = self._move
            s = min(1.0, (self.t + h - m["t0"]) / m["duration"])
            self.p = m["p0"] + s * (m["p1"] - m["p0"])
            self.R = m["R0"] @ _rot(s * m["rv01"])
            if s >= 1.0:
                self._move = None
                self.mode = "idle"
                self.async_progress = -1
        elif self.mode == "joint" and self._move is not None:
            m = self._move
            s = min(1.0, (self.t + h - m["t0"]) / m["duration"])
            # the TCP turns about the flange axis: flange0 @ Rz(s dq) @ (flange -> TCP)
            R_ft, p_ft = self._R_ft, self.tcp_offset[:3]
            R_f0 = m["R0"] @ R_ft.T
            R_f = R_f0 @ _rot(np.array([0.0, 0.0, s * m["dq"]]))
            self.R = R_f @ R_ft
            self.p = m["p0"] - R_f0 @ p_ft + R_f @ p_ft
            if s >= 1.0:
                self._move = None
                self.mode = "idle"
                self.async_progress = -1
        elif self.mode == "teach" and self.operator is not None:
            pose = as_array(self.operator(self.t + h - self._teach_t0), "operator pose", shape=(6,))
            self.p = pose[:3].copy()
            self.R = _rot(pose[3:])
        elif self.mode == "speed":
            self.p = self.p + h * self._speed[:3]
            self.R = _rot(h * self._speed[3:]) @ self.R
        self.v = (self.p - p_old) / h
        # wrist_3 follows the flange's turn about its own z axis (the share of that turn
        # of the other joints, which the fake does not model, is a fraction of a radian
        # across the workspace)
        if self.R is not R_old:
            R_ft = self._R_ft
            self.q[5] += float(_rotvec(R_ft @ R_old.T @ self.R @ R_ft.T)[2])
            lo, hi = self.wrist_range_rad
            self.wrist_range_rad = (min(lo, self.q[5]), max(hi, self.q[5]))
        pen = self.table_z_m - self.p[2]
        self.max_penetration_m = max(self.max_penetration_m, pen)

    def _start_move(self, mode: str, move: dict, duration: float, asynchronous: bool) -> bool:
        """Start a ``moveL`` (``mode`` "move") or ``moveJ`` ("joint") of ``duration`` [s]
        from now; a blocking one runs to its end.  Returns what ur_rtde returns."""
        self.servo_target = None
        self._move = {**move, "t0": self.t, "duration": duration}
        self.mode = mode
        if asynchronous:
            self.async_progress = 0
            return True
        self.advance(duration + self.substep_s)
        return self.script_running

    # -- measurements ---------------------------------------------------------------------
    def contact_force_base(self) -> np.ndarray:
        """(3,) force of the table on the tool [N], base frame (no bias, no noise)."""
        pen = self.table_z_m - self.p[2]
        if pen <= 0:
            return np.zeros(3)
        fn = self.stiffness * pen
        v_t = self.v[:2]
        speed = float(np.hypot(*v_t))
        f = np.array([0.0, 0.0, fn])
        if speed > 0:
            f[:2] = -self.friction * fn * math.tanh(speed / 1e-3) * v_t / speed
        return f

    def _active(self, kind: str) -> InjectedFault | None:
        for f in self.faults:
            if f.kind == kind and self.t >= f.at_s - 1e-12:
                if kind == "force_spike" and self.t > f.at_s + f.duration_s:
                    continue
                return f
        return None

    def _stale(self) -> dict | None:
        if self._active("stale") is None:
            return None
        if self._frozen is None:
            self._frozen = {
                "ts": self._timestamp_now(),
                "pose": self._pose_now(),
                "force": self._force_now(),
                "q": self._q_now(),
            }
        return self._frozen

    def _timestamp_now(self) -> float:
        return self.boot_s + math.floor(self.t / RTDE_TICK_S + 1e-9) * RTDE_TICK_S

    def _pose_now(self) -> list[float]:
        if self._active("nan_pose") is not None:
            return [math.nan] * 6
        return [*self.p.tolist(), *_rotvec(self.R).tolist()]

    def _q_now(self) -> list[float]:
        if self._active("nan_pose") is not None:  # the same corrupted receive packet
            return [math.nan] * 6
        return self.q.tolist()

    def _force_now(self) -> list[float]:
        f = self.contact_force_base()
        spike = self._active("force_spike")
        if spike is not None:
            f = f + np.array([0.0, 0.0, spike.magnitude_n])
        w = np.concatenate((f, np.zeros(3)))
        if self.ft_frame == "tool":
            w = np.concatenate((self.R.T @ w[:3], self.R.T @ w[3:]))
        w = w + self.ft_bias - self.ft_zero
        if self.force_noise_n > 0:
            w[:3] += self.rng.normal(0.0, self.force_noise_n, 3)
        self.max_force_n = max(self.max_force_n, float(np.linalg.norm(f)))
        return w.tolist()

    def _raw_force_for_zero(self) -> np.ndarray:
        w = np.array(self._force_now()) + self.ft_zero
        return w

    # -- call bookkeeping -----------------------------------------------------------------
    def record(self, interface: str, method: str, args: tuple, *, is_input: bool) -> None:
        """Record a call, raise for a connection loss, count control inputs (watchdog)."""
        self.calls.append((interface, method, args))
        self._check_safety()
        for i, f in enumerate(self.faults):
            if (
                f.kind == "connection_loss"
                and self.t >= f.at_s
                and f.interface in (interface, "both")
            ):
                left = self._failures_left.setdefault(i, f.calls)
                if left is None or left > 0:
                    if left is not None:
                        self._failures_left[i] = left - 1
                    raise RuntimeError(f"fake RTDE: connection lost ({interface}.{method})")
        if is_input and self.script_running:
            self._last_input_t = self.t

    def motion_calls(self) -> list[tuple[str, tuple]]:
        """``(method, args)`` of the control calls that command or stop motion."""
        return [(m, a) for i, m, a in self.calls if i == "control" and m in MOTION_METHODS]

    def methods(self, interface: str | None = None) -> list[str]:
        """Method names of the recorded calls (optionally of one interface)."""
        return [m for i, m, _ in self.calls if interface is None or i == interface]

    def pose(self) -> np.ndarray:
        """(6,) true TCP pose (UR pose), bypassing faults and recording."""
        return np.concatenate((self.p, _rotvec(self.R)))


#: Control-interface methods that start, change or stop motion.
MOTION_METHODS = frozenset(
    {
        "moveL",
        "moveJ",
        "servoL",
        "servoJ",
        "speedL",
        "servoStop",
        "stopL",
        "stopJ",
        "speedStop",
        "stopScript",
        "teachMode",
        "endTeachMode",
        "forceMode",
        "forceModeStop",
        "triggerProtectiveStop",
    }
)


def _pose_arg(pose: object, name: str) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (6,):
        raise TypeError(f"{name}: incompatible function arguments (expected 6 floats)")
    return arr[:3].copy(), _rot(arr[3:])


class FakeRTDEControl:
    """Fake ``rtde_control.RTDEControlInterface`` bound to a :class:`FakeUR7e`."""

    def __init__(self, cell: FakeUR7e) -> None:
        self._cell = cell

    def _rec(self, method: str, *args: object, is_input: bool = True) -> FakeUR7e:
        self._cell.record("control", method, args, is_input=is_input)
        return self._cell

    # -- timing ---------------------------------------------------------------------------
    def initPeriod(self) -> datetime.timedelta:
        c = self._rec("initPeriod", is_input=False)
        return datetime.timedelta(seconds=c.t)

    def waitPeriod(self, t_cycle_start: datetime.timedelta) -> None:
        c = self._rec("waitPeriod", t_cycle_start, is_input=False)
        end = t_cycle_start.total_seconds() + c.period_s
        if end > c.t:
            c.advance(end - c.t)

    # -- state ----------------------------------------------------------------------------
    def isConnected(self) -> bool:
        self._rec("isConnected", is_input=False)
        return True

    def isProgramRunning(self) -> bool:
        return self._rec("isProgramRunning", is_input=False).script_running

    def getAsyncOperationProgress(self) -> int:
        return self._rec("getAsyncOperationProgress", is_input=False).async_progress

    def getTCPOffset(self) -> list[float]:
        return self._rec("getTCPOffset").tcp_offset.tolist()

    def isPoseWithinSafetyLimits(self, pose: list[float]) -> bool:
        c = self._rec("isPoseWithinSafetyLimits", list(pose))
        return c.safety_limits is None or bool(c.safety_limits("pose", np.asarray(pose, float)))

    def isJointsWithinSafetyLimits(self, q: list[float]) -> bool:
        c = self._rec("isJointsWithinSafetyLimits", list(q))
        return c.safety_limits is None or bool(c.safety_limits("joints", np.asarray(q, float)))

    # -- watchdog -------------------------------------------------------------------------
    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        c = self._rec("setWatchdog", min_frequency)
        c.watchdog_min_hz = float(min_frequency)
        return True

    def kickWatchdog(self) -> bool:
        self._rec("kickWatchdog")
        return True

    def reuploadScript(self) -> bool:
        c = self._rec("reuploadScript")
        if c.safety_mode != 1:  # the controller refuses until the stop is cleared
            return False
        if not c.script_running:
            c.script_running = True
            c.watchdog_tripped = False
            c.watchdog_min_hz = None
            c._last_input_t = c.t
        return True

    # -- motion ---------------------------------------------------------------------------
    def moveL(
        self,
        pose: list[float],
        speed: float = 0.25,
        acceleration: float = 1.2,
        asynchronous: bool = False,
    ) -> bool:
        c = self._rec("moveL", list(pose), speed, acceleration, asynchronous)
        if not c.script_running or c._active("reject_motion") is not None:
            return False
        p1, R1 = _pose_arg(pose, "moveL")
        dist = float(np.linalg.norm(p1 - c.p))
        ang = float(np.linalg.norm(_rotvec(c.R.T @ R1)))
        duration = max(dist / speed, ang / 1.0, 1e-3)
        move = {"p0": c.p.copy(), "p1": p1, "R0": c.R.copy(), "rv01": _rotvec(c.R.T @ R1)}
        return c._start_move("move", move, duration, asynchronous)

    def moveJ(
        self,
        q: list[float],
        speed: float = 1.05,
        acceleration: float = 1.4,
        asynchronous: bool = False,
    ) -> bool:
        """A joint move.  The fake models the wrist_3 turn only (every other joint of
        ``q`` must equal the reported one): the TCP turns about the flange axis by the
        wrist_3 difference at ``speed`` [rad/s] (``acceleration`` is recorded only)."""
        c = self._rec("moveJ", list(q), speed, acceleration, asynchronous)
        if not c.script_running or c._active("reject_motion") is not None:
            return False
        target = np.asarray(q, dtype=float)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise RuntimeError(f"fake RTDE: moveJ needs 6 finite joints, got {list(q)}")
        if np.any(np.abs(target[:5] - c.q[:5]) > 1e-9):
            raise RuntimeError("fake RTDE: moveJ models a wrist_3 turn only")
        dq = float(target[5] - c.q[5])
        move = {"p0": c.p.copy(), "R0": c.R.copy(), "dq": dq}
        return c._start_move("joint", move, max(abs(dq) / speed, 1e-3), asynchronous)

    def servoL(
        self,
        pose: list[float],
        speed: float,
        acceleration: float,
        time: float,
        lookahead_time: float,
        gain: float,
    ) -> bool:
        c = self._rec("servoL", list(pose), speed, acceleration, time, lookahead_time, gain)
        if not c.script_running or c._active("reject_motion") is not None:
            return False
        if not 0.03 <= lookahead_time <= 0.2 or not 100 <= gain <= 2000:
            raise RuntimeError("fake RTDE: servoL lookahead_time/gain out of range")
        c.servo_target = _pose_arg(pose, "servoL")
        c._move = None
        c.mode = "servo"
        return True

    def servoStop(self, a: float = 10.0) -> bool:
        c = self._rec("servoStop", a)
        if c.mode == "servo":
            c.servo_target = None
            c.mode = "idle"
        return True

    def stopL(self, a: float = 10.0, asynchronous: bool = False) -> None:
        c = self._rec("stopL", a, asynchronous)
        c._halt()

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        c = self._rec("stopJ", a, asynchronous)
        c._halt()

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        c = self._rec("speedL", list(xd), acceleration, time)
        if not c.script_running:
            return False
        c._speed = np.asarray(xd, dtype=float).copy()
        c.mode = "speed"
        return True

    def speedStop(self, a: float = 10.0) -> bool:
        c = self._rec("speedStop", a)
        c._speed[:] = 0.0
        if c.mode == "speed":
            c.mode = "idle"
        return True

    def teachMode(self) -> bool:
        c = self._rec("teachMode")
        if not c.script_running:
            return False
        c.mode = "teach"
        c._teach_t0 = c.t
        return True

    def endTeachMode(self) -> bool:
        c = self._rec("endTeachMode")
        if c.mode == "teach":
            c.mode = "idle"
        return True

    def zeroFtSensor(self) -> bool:
        c = self._rec("zeroFtSensor")
        c.ft_zero = c._raw_force_for_zero()
        return True

    def stopScript(self) -> None:
        c = self._rec("stopScript")
        c._halt()
        c.script_running = False

    def disconnect(self) -> None:
        self._rec("disconnect", is_input=False)


class FakeRTDEReceive:
    """Fake ``rtde_receive.RTDEReceiveInterface`` bound to a :class:`FakeUR7e`."""

    def __init__(self, cell: FakeUR7e) -> None:
        self._cell = cell

    def _rec(self, method: str, *args: object) -> FakeUR7e:
        self._cell.record("receive", method, args, is_input=False)
        return self._cell

    def getTimestamp(self) -> float:
        c = self._rec("getTimestamp")
        frozen = c._stale()
        return frozen["ts"] if frozen else c._timestamp_now()

    def getActualTCPPose(self) -> list[float]:
        c = self._rec("getActualTCPPose")
        frozen = c._stale()
        return list(frozen["pose"]) if frozen else c._pose_now()

    def getActualTCPForce(self) -> list[float]:
        c = self._rec("getActualTCPForce")
        frozen = c._stale()
        return list(frozen["force"]) if frozen else c._force_now()

    def getActualQ(self) -> list[float]:
        c = self._rec("getActualQ")
        frozen = c._stale()
        return list(frozen["q"]) if frozen else c._q_now()

    def getRobotMode(self) -> int:
        self._rec("getRobotMode")
        return 7  # ROBOT_MODE_RUNNING

    def getSafetyMode(self) -> int:
        return self._rec("getSafetyMode").safety_mode  # 1 NORMAL unless a stop was injected

    def isProtectiveStopped(self) -> bool:
        return self._rec("isProtectiveStopped").safety_mode == STOP_SAFETY_MODES["protective_stop"]

    def isEmergencyStopped(self) -> bool:
        return self._rec("isEmergencyStopped").safety_mode == STOP_SAFETY_MODES["emergency_stop"]

    def isConnected(self) -> bool:
        self._rec("isConnected")
        return True

    def disconnect(self) -> None:
        self._rec("disconnect")


__all__ = [
    "FAULT_KINDS",
    "MOTION_METHODS",
    "FakeRTDEControl",
    "FakeRTDEReceive",
    "FakeUR7e",
    "InjectedFault",
]
