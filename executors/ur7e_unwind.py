"""Unwinding a wound wrist of the real UR7e: which turn, how fast, whether it is clear.

Strokes and scrapes that turn the tool the same way wind wrist_3 toward its +-2 pi
limit, and the Cartesian ``moveL`` between them keeps the winding, so every later
motion would be refused.  A whole turn of wrist_3 alone leaves the flange where it is
and ends at the same TCP pose; on the way a TCP off the flange axis circles it.  The
pre-motion checks (:mod:`pushwiper.executors.ur7e_checks`) plan such a turn with these
functions when it makes a motion pass (``UR7eConfig.unwind_wrist``), and the executor's
loop (:mod:`pushwiper.executors.ur7e_loop`) runs it as a ``moveJ`` before the free move.

Only wrist_3: a whole turn of any other joint sweeps the arm through the cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushwiper.executors.ur7e_model import TWO_PI

#: Angular step [rad] at which the TCP's circle is checked against the box and the
#: controller's safety limits.
CIRCLE_STEP_RAD = math.radians(5.0)


@dataclass(frozen=True)
class Unwinding:
    """A planned wrist unwinding.

    Attributes:
        from_q_rad: (6,) the arm's measured joints when it was planned [rad].
        to_q_rad: (6,) the same with wrist_3 a whole turn away [rad].
        speed_radps: wrist_3 speed of the ``moveJ`` [rad/s].
        duration_s: its expected duration, ramps included [s].
    """

    from_q_rad: np.ndarray
    to_q_rad: np.ndarray
    speed_radps: float
    duration_s: float

    @property
    def turn_rad(self) -> float:
        """The wrist_3 turn [rad]: +-2 pi."""
        return float(self.to_q_rad[5] - self.from_q_rad[5])


def candidate_turns(q5: float, lo: float, hi: float) -> list[int]:
    """Whole turns k (-1 or +1) that keep wrist_3 at ``q5 + 2 pi k`` [rad] inside
    ``[lo, hi]``, the one nearer the middle of the range first."""
    mid = 0.5 * (lo + hi)
    ks = [k for k in (-1, 1) if lo <= q5 + k * TWO_PI <= hi]
    return sorted(ks, key=lambda k: abs(q5 + k * TWO_PI - mid))


def tcp_radius_m(T_flange_tcp: np.ndarray) -> float:
    """Distance [m] of the TCP from the flange axis (the radius of its circle)."""
    return float(math.hypot(T_flange_tcp[0, 3], T_flange_tcp[1, 3]))


def wrist_speed(
    max_angular_radps: float, max_tcp_mps: float, joint_limit_radps: float, radius_m: float
) -> float:
    """The ``moveJ``'s wrist_3 speed [rad/s]: the TCP's turn rate limit, the joint's
    speed limit and, for a TCP ``radius_m`` off the axis, its linear speed limit."""
    v = min(max_angular_radps, joint_limit_radps)
    if radius_m > 0.0:
        v = min(v, max_tcp_mps / radius_m)
    return v


def turn_duration(turn_rad: float, speed_radps: float, accel_radps2: float) -> float:
    """Duration [s] of a rest-to-rest joint move of ``turn_rad`` under a trapezoid."""
    d = abs(turn_rad)
    if speed_radps * speed_radps / accel_radps2 >= d:  # a triangle: never at full speed
        return 2.0 * math.sqrt(d / accel_radps2)
    return d / speed_radps + speed_radps / accel_radps2


def tcp_circle(T_start: np.ndarray, T_flange_tcp: np.ndarray, turn_rad: float) -> np.ndarray:
    """(n, 4, 4) TCP poses (base frame) while wrist_3 turns by ``turn_rad`` [rad] from
    the TCP pose ``T_start``, every :data:`CIRCLE_STEP_RAD` and at both ends."""
    from scipy.spatial.transform import Rotation

    n = max(2, math.ceil(abs(turn_rad) / CIRCLE_STEP_RAD) + 1)
    T_flange = T_start @ np.linalg.inv(T_flange_tcp)
    spin = np.tile(np.eye(4), (n, 1, 1))
    spin[:, :3, :3] = Rotation.from_rotvec(
        np.outer(np.linspace(0.0, turn_rad, n), [0.0, 0.0, 1.0])
    ).as_matrix()
    return T_flange @ spin @ T_flange_tcp


__all__ = [
    "CIRCLE_STEP_RAD",
    "Unwinding",
    "candidate_turns",
    "tcp_circle",
    "tcp_radius_m",
    "turn_duration",
    "wrist_speed",
]
