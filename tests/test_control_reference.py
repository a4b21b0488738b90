"""``HybridController.step`` against a straightforward numpy reference of the same law.

The reference below is written for reading, not speed: the state as a vector, the
admittance as ``A_d @ X + B_d u``, the reference pose by ``searchsorted`` + lerp/nlerp
(scipy's quaternion -> matrix) and the command as ``s_traj + x R_E e_z`` with
``R_cmd = R_traj`` (module docstring of :mod:`pushwiper.control`).  The fast step must
agree with it to ~1e-12 on every cycle of whole strokes, phase changes included.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pushwiper.aspi import ASPIConfig, interpolate
from pushwiper.control import ControllerConfig, HybridController, Phase
from pushwiper.frames import default_capture_pose
from pushwiper.stroke import Stroke
from pushwiper.trajectory import PoseTrajectory


class ReferenceController:
    """The control law of :mod:`pushwiper.control` in plain numpy (no fault latching
    beyond recording the first fault; time checks left out: the drives below are clean)."""

    def __init__(self, cfg: ControllerConfig, traj: PoseTrajectory) -> None:
        self.cfg = cfg
        self.Ad, self.Bd = cfg.discrete_admittance()
        self.alpha = cfg.filter_alpha()
        self.t = traj.times - traj.times[0]
        self.P = traj.positions
        self.Q = traj.quaternions
        self.phase = Phase.APPROACH
        self.X = np.zeros(2)  # (x [m], x' [m/s])
        self.ff = 0.0
        self.started = False
        self.t_phase = self.t_track0 = 0.0
        self.t_settled = self.t_low = math.nan
        self.x_end = 0.0
        self.fault: str | None = None
        self.index, self.p_ref, self.R_ref = self.reference(0.0)
        self.command = np.eye(4)

    def reference(self, tau: float) -> tuple[int, np.ndarray, np.ndarray]:
        n = len(self.t)
        i = int(np.clip(np.searchsorted(self.t, tau, side="right") - 1, 0, n - 2))
        h = float(np.clip((tau - self.t[i]) / (self.t[i + 1] - self.t[i]), 0.0, 1.0))
        p = self.P[i] + h * (self.P[i + 1] - self.P[i])
        q = self.Q[i] + h * (self.Q[i + 1] - self.Q[i])  # nlerp (from_quat normalises)
        return i, p, Rotation.from_quat(q).as_matrix()

    def enter(self, phase: Phase, t: float) -> None:
        self.phase, self.t_phase = phase, t
        self.t_settled = self.t_low = math.nan

    def step(self, T: np.ndarray, wrench: np.ndarray, t: float) -> None:
        if self.phase in (Phase.FAULT, Phase.DONE):
            return
        c = self.cfg
        fz = -wrench[2]
        self.ff += self.alpha * (fz - self.ff)
        if fz > c.max_force_n or float(np.linalg.norm(wrench[:3])) > c.max_force_n:
            self.phase, self.fault = Phase.FAULT, "over_force"
            return
        if not self.started:
            self.t_phase = t
            self.X = np.array([(T[:3, 3] - self.P[0]) @ self.R_ref[:, 2], c.approach_speed_mps])
            self.started = True
        if self.phase is Phase.APPROACH:
            if self.ff > c.contact_threshold_n:
                self.enter(Phase.CONTACT, t)
            else:
                self.X = np.array([self.X[0] + c.approach_speed_mps * c.dt_s, c.approach_speed_mps])
        if self.phase in (Phase.CONTACT, Phase.TRACK):
            if self.ff < c.contact_threshold_n:
                if math.isnan(self.t_low):
                    self.t_low = t
                elif t - self.t_low > c.contact_lost_after_s:
                    self.phase, self.fault = Phase.FAULT, "contact_lost"
                    return
            else:
                self.t_low = math.nan
            X = self.Ad @ self.X + self.Bd * (c.force_setpoint_n - self.ff)
            X[1] = np.clip(X[1], -c.max_adm_vel_mps, c.max_adm_vel_mps)
            if X[0] > c.max_adm_disp_m:
                X = np.array([c.max_adm_disp_m, min(X[1], 0.0)])
            elif X[0] < -c.max_adm_disp_m:
                X = np.array([-c.max_adm_disp_m, max(X[1], 0.0)])
            self.X = X
            if self.phase is Phase.TRACK:
                tau = t - self.t_track0
                if tau >= self.t[-1]:
                    _, self.p_ref, self.R_ref = self.reference(self.t[-1])
                    self.index = len(self.t) - 1
                    self.enter(Phase.RETRACT, t)
                    self.x_end = min(X[0], 0.0) - c.retract_height_m
                else:
                    self.index, self.p_ref, self.R_ref = self.reference(tau)
            else:
                if abs(self.ff - c.force_setpoint_n) <= c.settle_tolerance_n:
                    if math.isnan(self.t_settled):
                        self.t_settled = t
                    if t - self.t_settled >= c.settle_time_s:
                        self.enter(Phase.TRACK, t)
                else:
                    self.t_settled = math.nan
                if self.phase is Phase.CONTACT and t - self.t_phase >= c.contact_timeout_s:
                    self.enter(Phase.TRACK, t)
                if self.phase is Phase.TRACK:
                    self.t_track0 = t
                    self.index, self.p_ref, self.R_ref = self.reference(0.0)
        elif self.phase is Phase.RETRACT:
            x = self.X[0] - c.retract_speed_mps * c.dt_s
            self.X = np.array([x, -c.retract_speed_mps])
            if x <= self.x_end:
                self.X = np.array([self.x_end, 0.0])
                self.phase = Phase.DONE
        self.command = np.eye(4)
        self.command[:3, :3] = self.R_ref
        self.command[:3, 3] = self.p_ref + self.X[0] * T[:3, 2]


def _stroke() -> PoseTrajectory:
    th = np.linspace(0.0, math.pi, 16)
    acts = np.column_stack((0.1 * np.cos(th), 0.06 * np.sin(th), 0.5 * th))
    return interpolate(Stroke(acts), default_capture_pose(), None, ASPIConfig(rate_hz=100.0))


@pytest.mark.parametrize(
    ("rate_hz", "k_e", "lift_at_s"), [(100.0, 1e4, None), (500.0, 3e3, None), (100.0, 1e4, 1.5)]
)
def test_step_matches_the_numpy_reference_on_whole_strokes(rate_hz, k_e, lift_at_s):
    """Spring table under a noisy, slightly tilted measured pose; every cycle compared
    (command, phase, x, x', filtered force, trajectory index).  ``lift_at_s``: the table
    drops away then, so the contact-loss watchdog fires."""
    cfg = ControllerConfig(rate_hz=rate_hz)
    traj = _stroke()
    ctrl = HybridController(cfg)
    ctrl.reset(traj)
    ref = ReferenceController(cfg, traj)
    rng = np.random.default_rng(int(rate_hz + k_e))
    T = traj.as_matrices()[0]
    T[:3, 3] += T[:3, 2] * -0.003  # start 3 mm above the surface (tool z points into it)
    phases, t = set(), 0.0
    for k in range(int(12.0 * rate_hz)):
        t = k / rate_hz
        pen = -T[2, 3] if (lift_at_s is None or t < lift_at_s) else 0.0
        w = np.zeros(6)
        w[:3] = T[:3, :3].T @ np.array([0.0, 0.0, k_e * max(pen, 0.0)])
        w[:3] += rng.normal(0.0, 0.3, 3)
        ctrl.step(T, w, t)
        ref.step(T, w, t)
        assert ctrl.phase is ref.phase, (k, ctrl.phase, ref.phase)
        phases.add(ctrl.phase)
        if ctrl.phase is Phase.FAULT:
            assert ctrl.fault_reason == ref.fault
            break
        np.testing.assert_allclose(ctrl.command, ref.command, rtol=0.0, atol=1e-12)
        assert ctrl.adm_offset_m == pytest.approx(ref.X[0], abs=1e-12)
        assert ctrl.adm_velocity_mps == pytest.approx(ref.X[1], abs=1e-12)
        assert ctrl.force_z_filtered_n == pytest.approx(ref.ff, abs=1e-9)
        if ctrl.phase is Phase.TRACK:
            assert ctrl.trajectory_index == ref.index
        if ctrl.phase is Phase.DONE:
            break
        # the robot reaches the command, with a little rigid noise
        T = ctrl.command.copy()
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, 0.01, 3)).as_matrix() @ T[:3, :3]
        T[:3, 3] += rng.normal(0.0, 1e-5, 3)
    if lift_at_s is None:
        assert phases >= {Phase.APPROACH, Phase.CONTACT, Phase.TRACK, Phase.RETRACT, Phase.DONE}
    else:
        assert ctrl.phase is Phase.FAULT and ctrl.fault_reason == "contact_lost"
