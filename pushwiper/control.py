"""Hybrid force-position controller: admittance along tool z, position on the rest.

Length (~760 lines), one module: one controller.  Its config, the admittance state, the
100 Hz step (inlined for speed and checked against a numpy reference), the fault and
safe-stop logic and the state machine act on the same state and tolerances, so they
are read together.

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
no arrays, writes ``self.command`` and returns a :class:`ControlStatus`.  A measured pose
that is not a rigid transform (``R^T R = I``, ``det R = +1`` to ~1e-6, last row
``0 0 0 1``) or holds a NaN/inf faults (``bad_input`` / ``nan_input``), and so does a
command that would not be finite; faults latch until the next ``reset``.

Speed: the step reads each input once (``struct`` unpack of a C-contiguous float64 pose,
``tolist`` otherwise), works on Python floats with the per-interval reference
differences precomputed by ``reset``, reads phases and statuses from module constants
(an ``Enum`` class attribute costs ~8x a global), computes the TRACK reference inline
(no call) and writes the command's first three rows with one ``struct.pack_into``: no
array is created per step.  ``tests/test_control_reference.py`` holds it to a plain
numpy version of the same law to 1e-12.

Length (~760 lines): one real-time object; the config, the status enums, the set-up and
the hand-inlined step must be read together to check the allocation-free cycle.
"""

from __future__ import annotations

import enum
import functools
import math
import struct
from dataclasses import dataclass

import numpy as np

from pushwiper import paper
from pushwiper._validate import positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.trajectory import PoseTrajectory

#: Squared residual of R^T R = I, det R = 1 accepted as a rigid measured pose (~1e-6 each).
RIGID_TOL2 = 1e-12
_SHAPE_MESSAGE = "T_base_tcp must be a (4, 4) and wrench_tool a (6,) array"
_F64 = np.dtype(np.float64)
_UNPACK16 = struct.Struct("16d").unpack_from  # a C-contiguous float64 (4, 4) in one call
_PACK12 = struct.Struct("12d").pack_into  # the command's first three rows in one call
_UNPACK12 = struct.Struct("12d").unpack_from
_NAN12 = (math.nan,) * 12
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
_SHAPE_T = (4, 4)
_SHAPE_W = (6,)
_isfinite = math.isfinite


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


# module constants for step(): an Enum member read as a global costs ~1/8 of Phase.X
_APPROACH, _CONTACT, _TRACK = Phase.APPROACH, Phase.CONTACT, Phase.TRACK
_RETRACT, _DONE, _FAULT = Phase.RETRACT, Phase.DONE, Phase.FAULT
_ST_WORKING, _ST_FINISHED = ControlStatus.WORKING, ControlStatus.FINISHED
_ST_FAULT = ControlStatus.FAULT


#: Sanity maxima of :class:`ControllerConfig`'s physical settings (SI units): far above
#: any sponge-cleaning setting, low enough that a mistyped exponent is refused.
CONTROLLER_MAX = {
    "force_setpoint_n": 500.0,
    "max_force_n": 1000.0,
    "contact_threshold_n": 500.0,
    "settle_tolerance_n": 500.0,
    "mass_kg": 1e3,
    "damping_nspm": 1e6,
    "stiffness_npm": 1e7,
    "max_adm_disp_m": 0.5,
    "max_adm_vel_mps": 2.0,
    "approach_speed_mps": 1.0,
    "retract_speed_mps": 1.0,
    "max_start_offset_m": 1.0,
    "retract_height_m": 1.0,
    "fault_backoff_m": 0.1,
    "contact_lost_after_s": 3600.0,
    "stale_after_s": 3600.0,
    "settle_time_s": 3600.0,
    "contact_timeout_s": 3600.0,
}


@dataclass(frozen=True)
class ControllerConfig:
    """Hybrid controller settings (SI units).

    Attributes:
        force_setpoint_n: F_z^des [N] (paper: 20 N).
        rate_hz: control rate [Hz] (paper: 100 Hz; a UR e-series allows 500 Hz).
        mass_kg, damping_nspm, stiffness_npm: admittance m [kg], b [N s/m], k [N/m].
        force_filter_hz: cutoff of the first-order force low-pass [Hz]; None = off.
        max_force_n: raw contact force that aborts at once ("over_force") [N]: the
            measured F_z, and the magnitude of the whole force vector.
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
        fault_backoff_m: on a fault the command is the last valid measured pose lifted by
            this along -tool z, away from the surface [m] (the first reference pose lifted
            when no valid pose has been measured since ``reset``).
    """

    force_setpoint_n: float = paper.FORCE_SETPOINT_N
    rate_hz: float = paper.CONTROL_RATE_HZ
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
        for name, hi in CONTROLLER_MAX.items():
            if getattr(self, name) > hi:
                raise InvalidInputError(f"{name} must be <= {hi}, got {getattr(self, name)}")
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
        # checked here, before any robot moves: an admittance whose one-cycle map is not
        # finite would first show as a non-finite command in contact
        A, B = self.discrete_admittance()
        if not (np.isfinite(A).all() and np.isfinite(B).all()):
            raise InvalidInputError(
                "mass_kg, damping_nspm and stiffness_npm give an admittance whose one-cycle "
                f"map is not finite (m {self.mass_kg}, b {self.damping_nspm}, "
                f"k {self.stiffness_npm}, dt {self.dt_s} s)"
            )

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def discrete_admittance(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH of ``m x'' + b x' + k x = u``: ``(A_d (2, 2), B_d (2,))`` per cycle."""
        E = _zoh_matrix(self.mass_kg, self.damping_nspm, self.stiffness_npm, self.dt_s)
        return E[:2, :2].copy(), E[:2, 2].copy()

    def filter_alpha(self) -> float:
        """Per-cycle gain of the force low-pass (1 = no filtering)."""
        if self.force_filter_hz is None:
            return 1.0
        return 1.0 - math.exp(-2.0 * math.pi * self.force_filter_hz * self.dt_s)


@functools.lru_cache(maxsize=64)
def _zoh_matrix(m: float, b: float, k: float, dt: float) -> np.ndarray:
    """``expm`` of the admittance's augmented 3 x 3 system over one cycle (read-only).

    Cached per (m, b, k, dt): scipy's ``expm`` wakes OpenBLAS's worker threads even for a
    3 x 3, and they then busy-wait about 0.1 s on another core; once per setting a
    process keeps that off every controller an executor builds per stroke.
    """
    from scipy.linalg import expm

    M = np.zeros((3, 3))
    M[0, 1] = 1.0
    M[1, 0], M[1, 1], M[1, 2] = -k / m, -b / m, 1.0 / m
    E = expm(M * dt)
    E.flags.writeable = False
    return E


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
        # the first three rows of the last valid measured pose (12 float64; NaN = none since
        # reset), packed by step() without holding Python floats: what a fault lifts
        self._meas = bytearray(96)
        self._seg: list[tuple[float, ...]] = []
        self._last: tuple[float, ...] = ()
        # step() reads these as attributes / one tuple (cheaper than the config's fields)
        self._fmax2 = cfg.max_force_n * cfg.max_force_n
        self._params = (
            cfg.force_setpoint_n,
            cfg.max_force_n,
            cfg.contact_threshold_n,
            cfg.stale_after_s,
            cfg.dt_s,
            self._alpha,
        )
        # admittance: A_d, B_d, then the bounds on |x'| and |x|
        self._adm = (
            self._a11,
            self._a12,
            self._a21,
            self._a22,
            self._b1,
            self._b2,
            cfg.max_adm_vel_mps,
            cfg.max_adm_disp_m,
        )
        self._approach_v = cfg.approach_speed_mps
        self._retract_v = cfg.retract_speed_mps
        self._settle_tol = cfg.settle_tolerance_n
        self._settle_s = cfg.settle_time_s
        self._contact_timeout = cfg.contact_timeout_s
        self._lost_s = cfg.contact_lost_after_s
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
        _PACK12(self._meas, 0, *_NAN12)  # no measured pose yet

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
        # per interval: (t0, 1 / (t1 - t0), p0, p1 - p0, q0, q1 - q0), read once per step
        tt, pp, qq = self._times, self._pos, self._quat
        self._seg = [
            (
                tt[k],
                1.0 / (tt[k + 1] - tt[k]),
                *pp[k],
                *(b - a for a, b in zip(pp[k], pp[k + 1], strict=True)),
                *qq[k],
                *(b - a for a, b in zip(qq[k], qq[k + 1], strict=True)),
            )
            for k in range(len(tt) - 1)
        ]
        self._last = (*pp[-1], *qq[-1])
        self._t_end = tt[-1]  # TRACK ends at this trajectory time [s]
        self._last_i = len(tt) - 2  # index of the last interval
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
        # The whole step in one frame (no inner call on the TRACK path), on Python floats;
        # enum members are read from module constants (a class attribute of an Enum costs
        # ~10x a global).  Anything unexpected is a fault (see the except clause).
        try:
            phase = self.phase
            if phase is _FAULT:
                return _ST_FAULT
            if phase is _DONE:
                return _ST_FINISHED
            if T_base_tcp.shape != _SHAPE_T or wrench_tool.shape != _SHAPE_W:
                return self._fault("bad_input", _SHAPE_MESSAGE)
            # one read of each input (Python floats from here on: no per-step arrays)
            try:  # a C-contiguous float64 array: its buffer in one call
                if T_base_tcp.dtype is not _F64:
                    raise TypeError
                vals = _UNPACK16(T_base_tcp)
            except (TypeError, ValueError, BufferError, struct.error):
                vals = T_base_tcp.ravel().tolist()
            r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz, l0, l1, l2, l3 = vals
            if l3 != 1.0 or l0 != 0.0 or l1 != 0.0 or l2 != 0.0:  # NaN fails too
                return self._non_rigid(T_base_tcp)
            # (dropping the floats not needed further keeps the float free list short:
            # test_step_allocates_nothing counts what it holds)
            del vals, l0, l1, l2, l3
            w0, w1, w2, w3, w4, w5 = wrench_tool.tolist()
            try:
                t = float(t)
                tw = t if wrench_time_s is None else float(wrench_time_s)
            except (TypeError, ValueError):
                return self._fault("bad_input", "t and wrench_time_s must be numbers")
            if not _isfinite(px + py + pz + (w0 + w1 + w2 + w3 + w4 + w5) + t + tw):
                return self._fault("nan_input", "NaN or inf in the measured pose, wrench or time")
            fz = -w2
            # |F|^2 against max_force_n^2: a collision across tool z aborts too (a bool,
            # so no float is held; the magnitude is computed again only for the message)
            over = w0 * w0 + w1 * w1 + w2 * w2 > self._fmax2
            del w0, w1, w2, w3, w4, w5
            # rigid pose: x, y orthonormal, z = x cross y (so det = +1), last row (0, 0, 0, 1);
            # a NaN anywhere in the rotation fails the comparison too
            e = r00 * r00 + r10 * r10 + r20 * r20 - 1.0
            res = e * e
            e = r01 * r01 + r11 * r11 + r21 * r21 - 1.0
            res += e * e
            e = r00 * r01 + r10 * r11 + r20 * r21
            res += e * e
            e = r10 * r21 - r20 * r11 - r02
            res += e * e
            e = r20 * r01 - r00 * r21 - r12
            res += e * e
            e = r00 * r11 - r10 * r01 - r22
            res += e * e
            if not res <= RIGID_TOL2:
                return self._non_rigid(T_base_tcp)
            # a valid measured pose: kept for the fault command (see _fault)
            _PACK12(self._meas, 0, r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz)
            fdes, fmax, thresh, stale, dt, alpha = self._params
            if self._started:
                t_prev = self.time_s
                if t <= t_prev:
                    return self._fault("time_regression", f"t = {t} <= previous t = {t_prev}")
                if t - t_prev > stale:
                    return self._fault(
                        "stale_measurement", f"{t - t_prev:.4f} s since the previous step"
                    )
            if t - tw > stale:
                return self._fault("stale_measurement", f"wrench sample is {t - tw:.4f} s old")
            if tw - t > stale:
                return self._fault(
                    "stale_measurement",
                    f"wrench sample is stamped {tw - t:.4f} s after t (clocks out of step)",
                )
            self.time_s = t
            self.force_z_n = fz
            ff = self.force_z_filtered_n
            ff += alpha * (fz - ff)
            self.force_z_filtered_n = ff
            if fz > fmax:
                return self._fault("over_force", f"contact force {fz:.1f} N > {fmax} N")
            if over:
                mag = math.hypot(*wrench_tool[:3].tolist())  # no overflow warning
                return self._fault("over_force", f"contact force magnitude {mag:.1f} N > {fmax} N")

            x = self.adm_offset_m
            v = self.adm_velocity_mps
            if not self._started:
                self._t_phase = t
                # start offset of the measured pose from the first reference pose
                sx, sy, sz = self._pos[0]
                ex, ey, ez = px - sx, py - sy, pz - sz
                rot = self._ref_R
                zx, zy, zz = rot[2], rot[5], rot[8]  # tool z of the first reference pose
                along = ex * zx + ey * zy + ez * zz
                across2 = ex * ex + ey * ey + ez * ez - along * along
                lim = self.config.max_start_offset_m
                if abs(along) > lim or across2 > lim * lim:
                    return self._fault(
                        "start_too_far",
                        f"measured pose is {along:.4f} m along / {math.sqrt(max(across2, 0.0)):.4f} m "
                        f"across tool z from the first reference pose (limit {lim} m)",
                    )
                x = along
                v = self._approach_v
                self._started = True

            if phase is _APPROACH:
                if ff > thresh:
                    phase = self._enter(_CONTACT, t)
                else:
                    approach_v = self._approach_v
                    x += approach_v * dt
                    v = approach_v
                    dadm = self._adm[7]
                    if x > dadm:
                        return self._fault(
                            "no_contact",
                            f"no contact within {dadm} m beyond the reference surface",
                        )
            if phase is _TRACK or phase is _CONTACT:
                # contact-loss watchdog on the filtered force
                if ff < thresh:
                    t_low = self._t_low
                    if t_low != t_low:  # NaN: first cycle below the threshold
                        self._t_low = t
                    elif t - t_low > self._lost_s:
                        return self._fault(
                            "contact_lost",
                            f"force below {thresh} N for {t - t_low:.3f} s",
                        )
                elif self._t_low == self._t_low:
                    self._t_low = math.nan
                # admittance update (exact ZOH), then saturation with anti-windup
                u = fdes - ff
                a11, a12, a21, a22, b1, b2, vadm, dadm = self._adm
                xn = a11 * x + a12 * v + b1 * u
                vn = a21 * x + a22 * v + b2 * u
                if vn > vadm:
                    vn = vadm
                elif vn < -vadm:
                    vn = -vadm
                if xn > dadm:
                    xn, vn = dadm, min(vn, 0.0)
                elif xn < -dadm:
                    xn, vn = -dadm, max(vn, 0.0)
                x, v = xn, vn
                if phase is _TRACK:
                    tau = t - self._t_track0
                    if tau >= self._t_end:
                        times = self._times
                        self._set_reference(len(times) - 1, times[-1])
                        phase = self._enter(_RETRACT, t)
                        self._x_retract_end = min(x, 0.0) - self.config.retract_height_m
                    else:
                        # the reference at tau (lerp + nlerp in the interval holding tau),
                        # inlined from _set_reference (same arithmetic, same order); TRACK
                        # leaves _ref_p / _ref_R stale (only RETRACT reads them next, after
                        # setting them itself)
                        i = self.trajectory_index
                        times = self._times
                        last = self._last_i
                        while i < last and times[i + 1] <= tau:
                            i += 1
                        self.trajectory_index = i
                        self.trajectory_time_s = tau
                        t0, inv, sx, sy, sz, dpx, dpy, dpz, qx, qy, qz, qw, dqx, dqy, dqz, dqw = (
                            self._seg[i]
                        )
                        h = (tau - t0) * inv
                        h = 0.0 if h < 0.0 else (1.0 if h > 1.0 else h)
                        sx = sx + h * dpx
                        sy = sy + h * dpy
                        sz = sz + h * dpz
                        qx += h * dqx
                        qy += h * dqy
                        qz += h * dqz
                        qw += h * dqw
                        s = 2.0 / (qx * qx + qy * qy + qz * qz + qw * qw)
                        xs, ys, zs = qx * s, qy * s, qz * s
                        q00 = 1.0 - (qy * ys + qz * zs)
                        q01 = qx * ys - qw * zs
                        q02 = qx * zs + qw * ys
                        q10 = qx * ys + qw * zs
                        q11 = 1.0 - (qx * xs + qz * zs)
                        q12 = qy * zs - qw * xs
                        q20 = qx * zs - qw * ys
                        q21 = qy * zs + qw * xs
                        q22 = 1.0 - (qx * xs + qy * ys)
                        # command: s_cmd = s_traj + x R_E e_z (see below)
                        cx, cy, cz = sx + x * r02, sy + x * r12, sz + x * r22
                        if not _isfinite(cx + cy + cz + v):
                            return self._fault(
                                "bad_input", "the command is not finite (input out of range)"
                            )
                        self.adm_offset_m = x
                        self.adm_velocity_mps = v
                        _PACK12(
                            self._cmd, 0, q00, q01, q02, cx, q10, q11, q12, cy, q20, q21, q22, cz
                        )
                        return _ST_WORKING
                else:  # CONTACT
                    if abs(ff - fdes) <= self._settle_tol:
                        if self._t_settled != self._t_settled:
                            self._t_settled = t
                        if t - self._t_settled >= self._settle_s:
                            phase = self._enter(_TRACK, t)
                            self._t_track0 = t
                    else:
                        self._t_settled = math.nan
                    if phase is _CONTACT and t - self._t_phase >= self._contact_timeout:
                        phase = self._enter(_TRACK, t)
                        self._t_track0 = t
                    if phase is _TRACK:
                        self._set_reference(0, 0.0)
            elif phase is _RETRACT:
                retract_v = self._retract_v
                x -= retract_v * dt
                v = -retract_v
                if x <= self._x_retract_end:
                    x, v = self._x_retract_end, 0.0
                    phase = _DONE

            # command: s_cmd = s_E + R_E (ds_track + ds_adm) = s_traj + x R_E e_z (rigid R_E)
            sx, sy, sz = self._ref_p
            cx, cy, cz = sx + x * r02, sy + x * r12, sz + x * r22
            if not _isfinite(cx + cy + cz + v):
                return self._fault("bad_input", "the command is not finite (input out of range)")
            self.adm_offset_m, self.adm_velocity_mps = x, v
            q00, q01, q02, q10, q11, q12, q20, q21, q22 = self._ref_R
            _PACK12(self._cmd, 0, q00, q01, q02, cx, q10, q11, q12, cy, q20, q21, q22, cz)
            self.phase = phase
            if phase is _DONE:
                return _ST_FINISHED
            return _ST_WORKING
        except Exception as exc:  # never raise in the loop
            if not (isinstance(T_base_tcp, np.ndarray) and isinstance(wrench_tool, np.ndarray)):
                return self._fault("bad_input", _SHAPE_MESSAGE)
            return self._fault("bad_input", f"{type(exc).__name__}: {exc}")

    def _non_rigid(self, T: np.ndarray) -> ControlStatus:
        """Fault for a measured pose that is not a rigid transform (slow path)."""
        if not np.all(np.isfinite(T)):
            return self._fault("nan_input", "NaN or inf in the measured pose")
        R = T[:3, :3]
        with np.errstate(over="ignore", invalid="ignore"):  # a huge R reports inf, quietly
            err = float(np.abs(R.T @ R - np.eye(3)).max())
            det = float(np.linalg.det(R))
        return self._fault(
            "bad_input",
            f"T_base_tcp is not a rigid transform (|R^T R - I| = {err:.3g}, "
            f"det R = {det:.3g}, last row {T[3].tolist()})",
        )

    # -- internals ------------------------------------------------------------------------
    def _enter(self, phase: Phase, t: float) -> Phase:
        self._t_phase = t
        self._t_settled = math.nan
        self._t_low = math.nan
        return phase

    def _set_reference(self, i: int, tau: float) -> None:
        """Reference pose at trajectory time ``tau`` in interval ``i`` (lerp + nlerp):
        ``_ref_p`` and the rotation matrix ``_ref_R`` (row-major 3 x 3) of the nlerp."""
        self.trajectory_index = i
        self.trajectory_time_s = tau
        seg = self._seg
        if i >= len(seg):
            px, py, pz, qx, qy, qz, qw = self._last
            self._ref_p = (px, py, pz)
        else:
            t0, inv, px, py, pz, dpx, dpy, dpz, qx, qy, qz, qw, dqx, dqy, dqz, dqw = seg[i]
            h = (tau - t0) * inv
            h = 0.0 if h < 0.0 else (1.0 if h > 1.0 else h)
            self._ref_p = (px + h * dpx, py + h * dpy, pz + h * dpz)
            qx += h * dqx
            qy += h * dqy
            qz += h * dqz
            qw += h * dqw
        # rotation of the (not yet unit) quaternion: R = I + s [...], s = 2 / |q|^2
        s = 2.0 / (qx * qx + qy * qy + qz * qz + qw * qw)
        xs, ys, zs = qx * s, qy * s, qz * s
        self._ref_R = (
            1.0 - (qy * ys + qz * zs), qx * ys - qw * zs, qx * zs + qw * ys,
            qx * ys + qw * zs, 1.0 - (qx * xs + qz * zs), qy * zs - qw * xs,
            qx * zs - qw * ys, qy * zs + qw * xs, 1.0 - (qx * xs + qy * ys),
        )  # fmt: skip

    def _write_rotation(self) -> None:
        self._cmd[[0, 1, 2, 4, 5, 6, 8, 9, 10]] = self._ref_R

    def _fault(self, reason: str, message: str) -> ControlStatus:
        """Enter FAULT: the command becomes the last valid measured pose (this step's if it
        was a rigid finite pose, else the latest earlier one) lifted by ``fault_backoff_m``
        along its -tool z, i.e. away from the surface, with the measured orientation.

        The lift starts from where the tool *is*, not from the last command, which the
        admittance may have pushed up to ``max_adm_disp_m`` into the surface; a fault on
        the first step (over-force, start too far, ...) lifts the measured pose too.
        Only when no valid pose has been measured since ``reset`` (bad input from the very
        first step) is the current command, the first reference pose, lifted instead.
        The executor must stop on FAULT; the lifted command is a safe hold pose for
        executors that keep streaming.
        """
        self.phase = Phase.FAULT
        self.fault_reason = reason
        self.fault_message = message
        c = self._cmd
        back = self.config.fault_backoff_m
        m = _UNPACK12(self._meas)
        if m[3] == m[3]:  # a measured pose (NaN: none since reset)
            r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz = m
            _PACK12(
                c,
                0,
                r00,
                r01,
                r02,
                px - back * r02,
                r10,
                r11,
                r12,
                py - back * r12,
                r20,
                r21,
                r22,
                pz - back * r22,
            )
        else:  # lift the command along -tool z of its orientation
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
