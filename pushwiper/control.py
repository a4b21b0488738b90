"""Hybrid force-position controller: admittance along tool z, position on the rest.

The paper's control law (Sec. III, Eqs. 2-4).  Along the tool z axis (the surface
normal, pointing into the surface) an admittance

    m x'' + b x' + k x = F_des - F_z

turns the contact-force error into a displacement ``x`` of the command from the
reference trajectory (``x > 0`` = deeper, into the surface).  The other translations and
the orientation follow the reference trajectory under position control.  The command
is composed exactly as in the paper, in the measured TCP frame E:

    ds_track = [R_E^T (s_traj - s_E)]_xy,   ds_adm = (0, 0, dz),
    s_cmd = s_E + R_E (ds_track + ds_adm),   R_cmd = R_traj,

with the admittance increment measured from the measured pose,
``dz = [R_E^T (s_traj - s_E)]_z + x``; algebraically ``s_cmd = s_traj + x R_E e_z``.
Against a spring environment of stiffness ``k_e`` and a robot that reaches each
command by the next cycle, the closed loop is the second-order system
``m x'' + b x' + (k + k_e) x = F_des - k_e p0`` (``p0``: penetration of the reference);
with the default ``k = 0`` the force converges to ``F_des`` exactly.

Discretisation: exact zero-order hold of the admittance (the force error is held over
the cycle), computed once with a matrix exponential; stable at any rate for ``m, b > 0``,
``k >= 0``.  The force low-pass is the exact discretisation of a first-order filter.

Sign convention: ``wrench_tool`` is the force/torque the *environment exerts on the
tool*, in the tool frame; the contact force is ``F_z = -wrench_tool[2]`` (> 0 when
pressing).

The real-time API follows ruckig's: ``reset(trajectory)`` is set-up and may raise;
``step(T_base_tcp, wrench_tool, t)`` is called once per cycle, never raises, allocates
no arrays, writes ``self.command`` and returns a :class:`ControlStatus`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.trajectory import PoseTrajectory

#: Fault reasons written to ``HybridController.fault_reason``.
FAULT_REASONS = (
    "over_force",
    "contact_lost",
    "stale_measurement",
    "nan_input",
    "time_regression",
    "bad_input",
    "no_contact",
    "start_too_far",
)


class ControlStatus(enum.Enum):
    """Result of one ``step``."""

    WORKING = "working"
    FINISHED = "finished"
    FAULT = "fault"


class Phase(enum.Enum):
    """Controller state machine: APPROACH -> CONTACT -> TRACK -> RETRACT -> DONE (or FAULT)."""

    APPROACH = "approach"
    CONTACT = "contact"
    TRACK = "track"
    RETRACT = "retract"
    DONE = "done"
    FAULT = "fault"


@dataclass(frozen=True)
class ControllerConfig:
    """Hybrid controller settings (SI units).

    Attributes:
        force_setpoint_n: F_z^des [N] (paper: 20 N).
        rate_hz: control rate [Hz] (paper: 100 Hz; a UR e-series allows 500 Hz).
        mass_kg, damping_nspm, stiffness_npm: admittance m [kg], b [N s/m], k [N/m].
        force_filter_hz: cutoff of the first-order force low-pass [Hz]; None = off.
        max_force_n: raw contact force that aborts at once ("over_force") [N].
        max_adm_disp_m: bound on |x|, the admittance displacement from the reference [m].
        max_adm_vel_mps: bound on |x'| [m/s].
        contact_threshold_n: filtered force that counts as contact [N].
        contact_lost_after_s: below the threshold this long while pressing -> fault [s].
        stale_after_s: a measurement older than this, or a gap between steps longer than
            this, is stale -> fault [s].
        approach_speed_mps: speed of the approach along +tool z (contact search) [m/s].
        retract_speed_mps: speed of the retract along -tool z [m/s].
        max_start_offset_m: the first measured pose must lie within this distance of the
            first reference pose (along and across tool z) [m].
        settle_tolerance_n, settle_time_s: CONTACT -> TRACK once the filtered force stays
            within this band of the setpoint this long...
        contact_timeout_s: ...or after this long in CONTACT [s].
        retract_height_m: the retract ends this far above the reference surface, along
            -tool z [m].
        fault_backoff_m: on a fault the command is the measured pose lifted by this [m].
    """

    force_setpoint_n: float = 20.0
    rate_hz: float = 100.0
    mass_kg: float = 2.0
    damping_nspm: float = 600.0
    stiffness_npm: float = 0.0
    force_filter_hz: float | None = 20.0
    max_force_n: float = 60.0
    max_adm_disp_m: float = 0.02
    max_adm_vel_mps: float = 0.1
    contact_threshold_n: float = 2.0
    contact_lost_after_s: float = 0.2
    stale_after_s: float = 0.05
    approach_speed_mps: float = 0.01
    retract_speed_mps: float = 0.03
    max_start_offset_m: float = 0.05
    settle_tolerance_n: float = 2.0
    settle_time_s: float = 0.1
    contact_timeout_s: float = 3.0
    retract_height_m: float = 0.02
    fault_backoff_m: float = 0.005

    def __post_init__(self) -> None:
        for name in (
            "force_setpoint_n",
            "mass_kg",
            "damping_nspm",
            "max_force_n",
            "max_adm_disp_m",
            "max_adm_vel_mps",
            "contact_threshold_n",
            "contact_lost_after_s",
            "stale_after_s",
            "approach_speed_mps",
            "retract_speed_mps",
            "max_start_offset_m",
            "settle_tolerance_n",
            "contact_timeout_s",
            "retract_height_m",
        ):
            positive(getattr(self, name), name)
        for name in ("stiffness_npm", "settle_time_s", "fault_backoff_m"):
            positive(getattr(self, name), name, allow_zero=True)
        rate = positive(self.rate_hz, "rate_hz")
        if rate > 1000.0:
            raise InvalidInputError(f"rate_hz must be <= 1000 Hz, got {self.rate_hz}")
        if self.force_filter_hz is not None:
            fc = positive(self.force_filter_hz, "force_filter_hz")
            if fc >= rate / 2.0:
                raise InvalidInputError(
                    f"force_filter_hz must be below the Nyquist rate {rate / 2} Hz, got {fc}"
                )
        if not self.contact_threshold_n < self.force_setpoint_n < self.max_force_n:
            raise InvalidInputError(
                "need contact_threshold_n < force_setpoint_n < max_force_n, got "
                f"{self.contact_threshold_n} < {self.force_setpoint_n} < {self.max_force_n}"
            )
        if self.stale_after_s < 1.0 / rate:
            raise InvalidInputError(
                f"stale_after_s must be at least one cycle (1 / rate_hz = {1.0 / rate} s), "
                f"got {self.stale_after_s}"
            )

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def discrete_admittance(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH of ``m x'' + b x' + k x = u``: ``(A_d (2, 2), B_d (2,))`` per cycle."""
        from scipy.linalg import expm

        m, b, k = self.mass_kg, self.damping_nspm, self.stiffness_npm
        M = np.zeros((3, 3))
        M[0, 1] = 1.0
        M[1, 0], M[1, 1], M[1, 2] = -k / m, -b / m, 1.0 / m
        E = expm(M * self.dt_s)
        return E[:2, :2].copy(), E[:2, 2].copy()

    def filter_alpha(self) -> float:
        """Per-cycle gain of the force low-pass (1 = no filtering)."""
        if self.force_filter_hz is None:
            return 1.0
        return 1.0 - math.exp(-2.0 * math.pi * self.force_filter_hz * self.dt_s)


class HybridController:
    """Admittance along tool z + position control of the rest (see the module docstring).

    Public state after each ``step``: ``command`` (4, 4) pose to send, ``phase``,
    ``fault_reason`` (None or one of :data:`FAULT_REASONS`), ``fault_message``,
    ``force_z_n`` (raw), ``force_z_filtered_n``, ``adm_offset_m`` (x),
    ``adm_velocity_mps`` (x'), ``trajectory_index`` (reference sample in use),
    ``trajectory_time_s``.

    ``reset`` expects a *contact* trajectory (poses on the surface, e.g. ASPI with
    ``include_approach=False``): approaching, finding contact and retracting are the
    controller's own phases.  APPROACH holds the first reference pose and moves the
    command along +tool z at ``approach_speed_mps`` until the filtered force exceeds
    ``contact_threshold_n``; CONTACT runs the admittance at the first pose until the force
    settles; TRACK plays the trajectory in real time; RETRACT lifts the tool to
    ``retract_height_m`` above the reference surface; DONE returns FINISHED.
    """

    def __init__(self, config: ControllerConfig | None = None) -> None:
        cfg = ControllerConfig() if config is None else config
        if not isinstance(cfg, ControllerConfig):
            raise InvalidTypeError(f"config must be a ControllerConfig, got {type(cfg).__name__}")
        self.config = cfg
        Ad, Bd = cfg.discrete_admittance()
        self._a11, self._a12 = float(Ad[0, 0]), float(Ad[0, 1])
        self._a21, self._a22 = float(Ad[1, 0]), float(Ad[1, 1])
        self._b1, self._b2 = float(Bd[0]), float(Bd[1])
        self._alpha = cfg.filter_alpha()
        self.command = np.eye(4)
        self._cmd = self.command.reshape(16)  # a view: writes go into ``command``
        self._times: list[float] = []
        self._pos: list[tuple[float, float, float]] = []
        self._quat: list[tuple[float, float, float, float]] = []
        self._clear()

    def _clear(self) -> None:
        self.phase = Phase.DONE
        self.fault_reason: str | None = None
        self.fault_message = ""
        self.force_z_n = 0.0
        self.force_z_filtered_n = 0.0
        self.adm_offset_m = 0.0
        self.adm_velocity_mps = 0.0
        self.trajectory_index = 0
        self.trajectory_time_s = 0.0
        self.time_s = math.nan
        self._started = False
        self._t_phase = 0.0
        self._t_track0 = 0.0
        self._t_settled = math.nan
        self._t_low = math.nan
        self._x_retract_end = 0.0

    # -- set-up ----------------------------------------------------------------------
    def reset(self, trajectory: PoseTrajectory) -> None:
        """Load a contact trajectory and enter APPROACH.  Raises on bad input."""
        if not isinstance(trajectory, PoseTrajectory):
            raise InvalidTypeError(
                f"trajectory must be a PoseTrajectory, got {type(trajectory).__name__}"
            )
        if len(trajectory) < 2:
            raise InvalidInputError("trajectory must hold at least 2 samples")
        self._times = [float(t) for t in trajectory.times - trajectory.times[0]]
        self._pos = [tuple(map(float, p)) for p in trajectory.positions]
        self._quat = [tuple(map(float, q)) for q in trajectory.quaternions]
        self._clear()
        self.phase = Phase.APPROACH
        self._set_reference(0, 0.0)
        # until the first step the command is the first reference pose
        p = self._ref_p
        self._cmd[3], self._cmd[7], self._cmd[11] = p
        self._write_rotation()

    # -- real-time loop ------------------------------------------------------------------
    def step(
        self,
        T_base_tcp: np.ndarray,
        wrench_tool: np.ndarray,
        t: float,
        wrench_time_s: float | None = None,
    ) -> ControlStatus:
        """One control cycle.  Never raises; on a fault returns FAULT with a reason.

        Args:
            T_base_tcp: (4, 4) measured TCP pose (tool -> base), float array.
            wrench_tool: (6,) measured force [N] and torque [N m] on the tool, tool frame.
            t: controller clock [s], strictly increasing.
            wrench_time_s: timestamp of the wrench sample [s] (None = ``t``).
        """
        try:
            return self._step(T_base_tcp, wrench_tool, t, wrench_time_s)
        except Exception as exc:  # never raise in the loop: anything unexpected is a fault
            return self._fault("bad_input", f"{type(exc).__name__}: {exc}")

    def _step(
        self, T_base_tcp: np.ndarray, wrench_tool: np.ndarray, t: float, wrench_time_s: float | None
    ) -> ControlStatus:
        phase = self.phase
        if phase is Phase.FAULT:
            return ControlStatus.FAULT
        if phase is Phase.DONE:
            return ControlStatus.FINISHED
        if not (
            isinstance(T_base_tcp, np.ndarray)
            and isinstance(wrench_tool, np.ndarray)
            and T_base_tcp.shape == (4, 4)
            and wrench_tool.shape == (6,)
        ):
            return self._fault(
                "bad_input", "T_base_tcp must be a (4, 4) and wrench_tool a (6,) array"
            )
        T = T_base_tcp
        r00, r01, r02, px = T.item(0), T.item(1), T.item(2), T.item(3)
        r10, r11, r12, py = T.item(4), T.item(5), T.item(6), T.item(7)
        r20, r21, r22, pz = T.item(8), T.item(9), T.item(10), T.item(11)
        W = wrench_tool
        fz = -W.item(2)
        try:
            t = float(t)
            tw = t if wrench_time_s is None else float(wrench_time_s)
        except (TypeError, ValueError):
            return self._fault("bad_input", "t and wrench_time_s must be numbers")
        total = (
            r00 + r01 + r02 + px + r10 + r11 + r12 + py + r20 + r21 + r22 + pz
            + W.item(0) + W.item(1) + fz + W.item(3) + W.item(4) + W.item(5) + t + tw
        )  # fmt: skip
        if not math.isfinite(total):
            return self._fault("nan_input", "NaN or inf in the measured pose, wrench or time")
        cfg = self.config
        t_prev = self.time_s
        if self._started:
            if t <= t_prev:
                return self._fault("time_regression", f"t = {t} <= previous t = {t_prev}")
            if t - t_prev > cfg.stale_after_s:
                return self._fault(
                    "stale_measurement", f"{t - t_prev:.4f} s since the previous step"
                )
        if t - tw > cfg.stale_after_s:
            return self._fault("stale_measurement", f"wrench sample is {t - tw:.4f} s old")
        dt = cfg.dt_s
        self.time_s = t
        self.force_z_n = fz
        ff = self.force_z_filtered_n + self._alpha * (fz - self.force_z_filtered_n)
        self.force_z_filtered_n = ff
        if fz > cfg.max_force_n:
            return self._fault("over_force", f"contact force {fz:.1f} N > {cfg.max_force_n} N")

        x, v = self.adm_offset_m, self.adm_velocity_mps
        if not self._started:
            self._t_phase = t
            # start offset of the measured pose from the first reference pose
            sx, sy, sz = self._pos[0]
            ex, ey, ez = px - sx, py - sy, pz - sz
            zx, zy, zz = self._ref_z
            along = ex * zx + ey * zy + ez * zz
            across2 = ex * ex + ey * ey + ez * ez - along * along
            lim = cfg.max_start_offset_m
            if abs(along) > lim or across2 > lim * lim:
                return self._fault(
                    "start_too_far",
                    f"measured pose is {along:.4f} m along / {math.sqrt(max(across2, 0.0)):.4f} m "
                    f"across tool z from the first reference pose (limit {lim} m)",
                )
            x = along
            v = cfg.approach_speed_mps
            self._started = True

        if phase is Phase.APPROACH:
            if ff > cfg.contact_threshold_n:
                phase = self._enter(Phase.CONTACT, t)
            else:
                x += cfg.approach_speed_mps * dt
                v = cfg.approach_speed_mps
                if x > cfg.max_adm_disp_m:
                    return self._fault(
                        "no_contact",
                        f"no contact within {cfg.max_adm_disp_m} m beyond the reference surface",
                    )
        if phase is Phase.CONTACT or phase is Phase.TRACK:
            # contact-loss watchdog on the filtered force
            if ff < cfg.contact_threshold_n:
                if self._t_low != self._t_low:  # NaN: first cycle below the threshold
                    self._t_low = t
                elif t - self._t_low > cfg.contact_lost_after_s:
                    return self._fault(
                        "contact_lost",
                        f"force below {cfg.contact_threshold_n} N for {t - self._t_low:.3f} s",
                    )
            else:
                self._t_low = math.nan
            # admittance update (exact ZOH), then saturation with anti-windup
            u = cfg.force_setpoint_n - ff
            xn = self._a11 * x + self._a12 * v + self._b1 * u
            vn = self._a21 * x + self._a22 * v + self._b2 * u
            vmax = cfg.max_adm_vel_mps
            if vn > vmax:
                vn = vmax
            elif vn < -vmax:
                vn = -vmax
            dmax = cfg.max_adm_disp_m
            if xn > dmax:
                xn, vn = dmax, min(vn, 0.0)
            elif xn < -dmax:
                xn, vn = -dmax, max(vn, 0.0)
            x, v = xn, vn
            if phase is Phase.CONTACT:
                if abs(ff - cfg.force_setpoint_n) <= cfg.settle_tolerance_n:
                    if self._t_settled != self._t_settled:
                        self._t_settled = t
                    if t - self._t_settled >= cfg.settle_time_s:
                        phase = self._enter(Phase.TRACK, t)
                        self._t_track0 = t
                else:
                    self._t_settled = math.nan
                if phase is Phase.CONTACT and t - self._t_phase >= cfg.contact_timeout_s:
                    phase = self._enter(Phase.TRACK, t)
                    self._t_track0 = t
            if phase is Phase.TRACK:
                tau = t - self._t_track0
                if tau >= self._times[-1]:
                    self._set_reference(len(self._times) - 1, self._times[-1])
                    phase = self._enter(Phase.RETRACT, t)
                    self._x_retract_end = min(x, 0.0) - cfg.retract_height_m
                else:
                    self._advance(tau)
        elif phase is Phase.RETRACT:
            x -= cfg.retract_speed_mps * dt
            v = -cfg.retract_speed_mps
            if x <= self._x_retract_end:
                x, v = self._x_retract_end, 0.0
                phase = Phase.DONE

        self.adm_offset_m, self.adm_velocity_mps = x, v
        # command: s_cmd = s_E + R_E (ds_track + ds_adm) = s_traj + x R_E e_z
        sx, sy, sz = self._ref_p
        ex, ey, ez = sx - px, sy - py, sz - pz
        tx = r00 * ex + r10 * ey + r20 * ez  # R_E^T (s_traj - s_E)
        ty = r01 * ex + r11 * ey + r21 * ez
        dz = r02 * ex + r12 * ey + r22 * ez + x
        c = self._cmd
        c[3] = px + r00 * tx + r01 * ty + r02 * dz
        c[7] = py + r10 * tx + r11 * ty + r12 * dz
        c[11] = pz + r20 * tx + r21 * ty + r22 * dz
        self._write_rotation()
        self.phase = phase
        if phase is Phase.DONE:
            return ControlStatus.FINISHED
        return ControlStatus.WORKING

    # -- internals ------------------------------------------------------------------------
    def _enter(self, phase: Phase, t: float) -> Phase:
        self._t_phase = t
        self._t_settled = math.nan
        self._t_low = math.nan
        return phase

    def _advance(self, tau: float) -> None:
        """Move ``trajectory_index`` forward to the sample interval holding ``tau``."""
        times = self._times
        i = self.trajectory_index
        last = len(times) - 2
        while i < last and times[i + 1] <= tau:
            i += 1
        self._set_reference(i, tau)

    def _set_reference(self, i: int, tau: float) -> None:
        """Reference pose at trajectory time ``tau`` in interval ``i`` (lerp + nlerp)."""
        times = self._times
        n = len(times)
        self.trajectory_index = i
        self.trajectory_time_s = tau
        if i >= n - 1:
            self._ref_p = self._pos[n - 1]
            qx, qy, qz, qw = self._quat[n - 1]
        else:
            t0, t1 = times[i], times[i + 1]
            h = (tau - t0) / (t1 - t0)
            h = 0.0 if h < 0.0 else (1.0 if h > 1.0 else h)
            p0, p1 = self._pos[i], self._pos[i + 1]
            self._ref_p = (
                p0[0] + h * (p1[0] - p0[0]),
                p0[1] + h * (p1[1] - p0[1]),
                p0[2] + h * (p1[2] - p0[2]),
            )
            a, b = self._quat[i], self._quat[i + 1]
            qx = a[0] + h * (b[0] - a[0])
            qy = a[1] + h * (b[1] - a[1])
            qz = a[2] + h * (b[2] - a[2])
            qw = a[3] + h * (b[3] - a[3])
            nq = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
            qx, qy, qz, qw = qx / nq, qy / nq, qz / nq, qw / nq
        self._ref_q = (qx, qy, qz, qw)
        self._ref_z = (
            2 * (qx * qz + qy * qw),
            2 * (qy * qz - qx * qw),
            1 - 2 * (qx * qx + qy * qy),
        )

    def _write_rotation(self) -> None:
        x, y, z, w = self._ref_q
        c = self._cmd
        c[0] = 1 - 2 * (y * y + z * z)
        c[1] = 2 * (x * y - z * w)
        c[2] = 2 * (x * z + y * w)
        c[4] = 2 * (x * y + z * w)
        c[5] = 1 - 2 * (x * x + z * z)
        c[6] = 2 * (y * z - x * w)
        c[8] = 2 * (x * z - y * w)
        c[9] = 2 * (y * z + x * w)
        c[10] = 1 - 2 * (x * x + y * y)

    def _fault(self, reason: str, message: str) -> ControlStatus:
        """Enter FAULT: the command becomes the last command lifted by ``fault_backoff_m``.

        The executor must stop on FAULT; the lifted command is a safe hold pose for
        executors that keep streaming.  Before the first accepted step it is unchanged.
        """
        self.phase = Phase.FAULT
        self.fault_reason = reason
        self.fault_message = message
        c = self._cmd
        if self._started:
            # lift along -tool z of the command orientation (away from the surface)
            back = self.config.fault_backoff_m
            c[3] -= back * c[2]
            c[7] -= back * c[6]
            c[11] -= back * c[10]
        return ControlStatus.FAULT


__all__ = [
    "FAULT_REASONS",
    "ControlStatus",
    "ControllerConfig",
    "HybridController",
    "Phase",
]
