"""Hybrid controller against a spring environment and the discretised second-order model."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from scipy.signal import cont2discrete
from scipy.spatial.transform import Rotation

from pushwiper.aspi import ASPIConfig, interpolate
from pushwiper.control import ControllerConfig, ControlStatus, HybridController, Phase
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import default_capture_pose
from pushwiper.stroke import Stroke
from pushwiper.surfaces import Plane, Sphere
from pushwiper.trajectory import PoseTrajectory

T_CAP = default_capture_pose()
DOWN_Q = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0])).as_quat()  # tool z = base -z


def _hold(duration: float = 3.0, p=(0.45, 0.0, 0.0)) -> PoseTrajectory:
    """A stationary contact trajectory on the table plane z = 0."""
    t = np.linspace(0.0, duration, 31)
    return PoseTrajectory(t, np.tile(p, (t.size, 1)), np.tile(DOWN_Q, (t.size, 1)))


def _stroke_traj(rate_hz: float = 100.0) -> PoseTrajectory:
    s = np.linspace(-0.05, 0.05, 16)
    acts = np.column_stack((s, 0.3 * s, np.full(16, 0.2)))
    return interpolate(Stroke(acts), T_CAP, None, ASPIConfig(rate_hz=rate_hz))


class Spring:
    """Contact spring along the surface normal: F = k_e * penetration (+ noise), >= 0."""

    def __init__(self, k_e: float, surface=None, noise_n: float = 0.0, seed: int = 0):
        self.k_e = k_e
        self.surface = surface if surface is not None else Plane.table()
        self.noise_n = noise_n
        self.rng = np.random.default_rng(seed)
        self.enabled = True

    def wrench(self, T: np.ndarray) -> np.ndarray:
        p = T[:3, 3][None]
        pen = -float(self.surface.distance(p)[0])
        f = self.k_e * pen if (self.enabled and pen > 0) else 0.0
        n = self.surface.normals(p)[0]
        force_tool = T[:3, :3].T @ (f * n)  # the surface pushes the tool along +n
        w = np.zeros(6)
        w[:3] = force_tool
        if self.noise_n:
            w[:3] += self.rng.normal(0.0, self.noise_n, 3)
        return w


def _run(ctrl, env, T0, t_max, hook=None):
    """Perfect position-controlled robot: the next measured pose is this cycle's command."""
    dt = ctrl.config.dt_s
    T = T0.copy()
    log = {"t": [], "f": [], "phase": [], "x": [], "cmd": [], "status": []}
    status = ControlStatus.WORKING
    k = 0
    while k * dt <= t_max:
        t = k * dt
        w = env.wrench(T)
        if hook is not None:
            w = hook(k, t, w)
        status = ctrl.step(T, w, t)
        log["t"].append(t)
        log["f"].append(-w[2])
        log["phase"].append(ctrl.phase)
        log["x"].append(ctrl.adm_offset_m)
        log["cmd"].append(ctrl.command.copy())
        log["status"].append(status)
        if status is not ControlStatus.WORKING:
            break
        T = ctrl.command.copy()
        k += 1
    return status, {k2: np.array(v) if k2 != "phase" else v for k2, v in log.items()}


def _start_pose(height: float = 0.004) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(DOWN_Q).as_matrix()
    T[:3, 3] = (0.45, 0.0, height)
    return T


# -- the independent prediction ---------------------------------------------------------------
def _model_trace(cfg: ControllerConfig, k_e: float, x0: float, v0: float, n: int) -> np.ndarray:
    """Discrete closed loop, built independently with scipy's ZOH (cont2discrete).

    State X_k = (x_k, x'_k) after cycle k; the robot sits at x_{k-1} during cycle k, so the
    measured force is F_k = k_e x_{k-1}.  Optional first-order filter as a third state.
    """
    m, b, k = cfg.mass_kg, cfg.damping_nspm, cfg.stiffness_npm
    A = np.array([[0.0, 1.0], [-k / m, -b / m]])
    B = np.array([[0.0], [1.0 / m]])
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), cfg.dt_s, method="zoh")
    a = (
        1.0
        if cfg.force_filter_hz is None
        else 1 - math.exp(-2 * math.pi * cfg.force_filter_hz * cfg.dt_s)
    )
    X = np.array([x0, v0])
    ff = None
    forces = []
    for _ in range(n):
        f = k_e * max(X[0], 0.0)
        ff = f if ff is None and a == 1.0 else (f if ff is None else ff + a * (f - ff))
        forces.append(f)
        X = Ad @ X + Bd[:, 0] * (cfg.force_setpoint_n - ff)
    return np.array(forces)


def _overshoot_settling(f: np.ndarray, fdes: float, dt: float, band: float = 0.02):
    over = max(f.max() - fdes, 0.0) / fdes
    outside = np.nonzero(np.abs(f - fdes) > band * fdes)[0]
    ts = (outside[-1] + 1) * dt if outside.size else 0.0
    return over, ts


@pytest.mark.parametrize("rate", [100.0, 500.0])
@pytest.mark.parametrize("k_e", [2e3, 1e4, 5e4])
def test_force_response_matches_discrete_second_order_model(rate, k_e):
    cfg = ControllerConfig(rate_hz=rate, mass_kg=2.0, damping_nspm=250.0, force_filter_hz=None)
    ctrl = HybridController(cfg)
    ctrl.reset(_hold(4.0))
    status, log = _run(ctrl, Spring(k_e), _start_pose(), 3.0)
    assert status is ControlStatus.WORKING
    c = next(i for i, ph in enumerate(log["phase"]) if ph is Phase.CONTACT)
    # the state the admittance starts from: the offset after the last approach cycle, and
    # the approach speed; the first contact force is measured at that offset
    x0 = log["x"][c - 1]
    f_model = _model_trace(cfg, k_e, x0, cfg.approach_speed_mps, len(log["f"]) - c)
    f_ctrl = log["f"][c:]
    np.testing.assert_allclose(f_ctrl, f_model, atol=1e-9)
    # prediction from m, b, k_e: the continuous second-order system it discretises
    over_d, ts_d = _overshoot_settling(f_model, 20.0, cfg.dt_s)
    wn = math.sqrt(k_e / cfg.mass_kg)
    zeta = cfg.damping_nspm / (2 * math.sqrt(cfg.mass_kg * k_e))
    over_c = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)) if zeta < 1 else 0.0
    over_m, ts_m = _overshoot_settling(f_ctrl, 20.0, cfg.dt_s)
    assert over_m == pytest.approx(over_d, abs=1e-9)
    assert ts_m == pytest.approx(ts_d, abs=1e-12)
    if rate == 500.0 and wn * cfg.dt_s < 0.2:
        # fine sampling: the discrete loop is close to the continuous prediction
        assert over_m == pytest.approx(over_c, abs=0.06)
    assert f_ctrl[-1] == pytest.approx(20.0, abs=0.05)  # k = 0: no steady-state error


@pytest.mark.parametrize("rate", [100.0, 500.0])
@pytest.mark.parametrize("k_e", [2e3, 1e4, 5e4])
def test_default_controller_on_noisy_spring_tracks_a_stroke(rate, k_e):
    cfg = ControllerConfig(rate_hz=rate)
    ctrl = HybridController(cfg)
    traj = _stroke_traj()
    ctrl.reset(traj)
    T0 = _start_pose()
    T0[:3, 3] = traj.positions[0] + [0.0, 0.0, 0.004]
    status, log = _run(ctrl, Spring(k_e, noise_n=0.5, seed=1), T0, 20.0)
    assert status is ControlStatus.FINISHED, ctrl.fault_message
    assert log["f"].max() < cfg.max_force_n
    track = np.array([ph is Phase.TRACK for ph in log["phase"]])
    f_track = log["f"][track]
    assert abs(f_track.mean() - 20.0) < 0.3
    # noise-free model with the filter predicts the transient; noise adds < 3 N
    c = next(i for i, ph in enumerate(log["phase"]) if ph is Phase.CONTACT)
    f_model = _model_trace(cfg, k_e, log["x"][c - 1], cfg.approach_speed_mps, 3 * int(rate))
    assert log["f"][c:].max() <= f_model.max() + 3.0
    # x-y tracking: the command follows the reference in time
    i_track = np.nonzero(track)[0]
    t_rel = log["t"][i_track] - log["t"][i_track[0]]
    ref, _ = traj.sample(t_rel)
    cmd = log["cmd"][i_track][:, :3, 3]
    assert np.abs(cmd[:, :2] - ref[:, :2]).max() < 1e-12
    # the trajectory is played in real time, then retract lifts the tool
    assert log["cmd"][-1][2, 3] == pytest.approx(ctrl.config.retract_height_m, abs=1e-9)


def test_curved_surface_force_along_the_normal():
    sphere = Sphere(np.array([0.45, 0.0, -0.3]), 0.35)
    s = np.linspace(-0.06, 0.06, 16)
    traj = interpolate(Stroke(np.column_stack((s, 0.5 * s, np.zeros(16)))), T_CAP, sphere)
    ctrl = HybridController()
    ctrl.reset(traj)
    T0 = traj.as_matrices()[0]
    T0[:3, 3] -= 0.003 * T0[:3, 2]  # 3 mm above, along -tool z
    status, log = _run(ctrl, Spring(1e4, sphere, noise_n=0.3), T0, 20.0)
    assert status is ControlStatus.FINISHED, ctrl.fault_message
    track = np.array([ph is Phase.TRACK for ph in log["phase"]])
    assert abs(log["f"][track].mean() - 20.0) < 0.3
    # the pressing offset is along the surface normal: penetration 20 N / k_e
    pen = -sphere.distance(log["cmd"][track][:, :3, 3])
    assert abs(np.median(pen) - 20.0 / 1e4) < 2e-4


# -- command composition (paper Eqs. 3-4) ---------------------------------------------------------
def test_command_is_the_papers_composition():
    ctrl = HybridController(ControllerConfig(force_filter_hz=None))
    traj = _hold()
    ctrl.reset(traj)
    rng = np.random.default_rng(0)
    R_E = Rotation.from_quat(DOWN_Q) * Rotation.from_rotvec(rng.normal(0, 0.05, 3))
    T = np.eye(4)
    T[:3, :3] = R_E.as_matrix()
    T[:3, 3] = traj.positions[0] + rng.normal(0, 0.003, 3)
    ctrl.step(T, np.zeros(6), 0.0)
    x = ctrl.adm_offset_m
    s_E, R = T[:3, 3], T[:3, :3]
    e = R.T @ (traj.positions[0] - s_E)
    ds_track = np.array([e[0], e[1], 0.0])
    dz = e[2] + x  # the increment from the measured pose to the admittance offset
    s_cmd = s_E + R @ (ds_track + np.array([0.0, 0.0, dz]))
    np.testing.assert_allclose(ctrl.command[:3, 3], s_cmd, atol=1e-15)
    np.testing.assert_allclose(ctrl.command[:3, :3], traj.rotation_matrices()[0], atol=1e-12)
    # the admittance offset moves along +tool z of the measured pose (into the surface)
    np.testing.assert_allclose(ctrl.command[:3, 3], traj.positions[0] + x * R[:, 2], atol=1e-15)


def test_zoh_discretisation_matches_scipy():
    cfg = ControllerConfig(rate_hz=500.0, stiffness_npm=300.0)
    Ad, Bd = cfg.discrete_admittance()
    m, b, k = cfg.mass_kg, cfg.damping_nspm, cfg.stiffness_npm
    A = np.array([[0.0, 1.0], [-k / m, -b / m]])
    B = np.array([[0.0], [1.0 / m]])
    Ad2, Bd2, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), 1 / 500, method="zoh")
    np.testing.assert_allclose(Ad, Ad2, atol=1e-14)
    np.testing.assert_allclose(Bd, Bd2[:, 0], atol=1e-14)
    assert np.all(np.abs(np.linalg.eigvals(Ad)) < 1.0)


def test_zoh_discretisation_is_computed_once_per_setting_and_returned_as_copies(monkeypatch):
    """scipy's expm wakes OpenBLAS's spinning worker threads, so a controller built per
    stroke must not call it again for the same setting; the cached matrix must not leak."""
    import scipy.linalg

    calls = []
    real = scipy.linalg.expm
    monkeypatch.setattr(scipy.linalg, "expm", lambda M: calls.append(1) or real(M))
    cfg = ControllerConfig(rate_hz=250.0, stiffness_npm=123.0)  # a setting no other test uses
    Ad, Bd = cfg.discrete_admittance()
    HybridController(cfg)
    HybridController(ControllerConfig(rate_hz=250.0, stiffness_npm=123.0))
    assert len(calls) == 1
    Ad[:] = 0.0  # the caller's copy: the next controller still gets the true matrix
    Bd[:] = 0.0
    Ad2, Bd2 = cfg.discrete_admittance()
    assert np.all(np.abs(np.linalg.eigvals(Ad2)) < 1.0) and np.any(Bd2 != 0.0)
    assert len(calls) == 1


def test_stiffness_gives_the_predicted_steady_state():
    cfg = ControllerConfig(stiffness_npm=1e4, force_filter_hz=None, contact_timeout_s=5.0)
    ctrl = HybridController(cfg)
    ctrl.reset(_hold(6.0))
    _, log = _run(ctrl, Spring(1e4), _start_pose(), 4.0)
    # x_ss = F_des / (k + k_e) -> F_ss = k_e x_ss = 10 N
    assert log["f"][-1] == pytest.approx(20.0 * 1e4 / 2e4, abs=0.05)


# -- faults -------------------------------------------------------------------------------------
def _in_track(cfg: ControllerConfig | None = None):
    ctrl = HybridController(cfg)
    ctrl.reset(_hold(5.0))
    env = Spring(1e4)
    T = _start_pose()
    t = 0.0
    dt = ctrl.config.dt_s
    while ctrl.phase is not Phase.TRACK:
        assert ctrl.step(T, env.wrench(T), t) is ControlStatus.WORKING
        T = ctrl.command.copy()
        t += dt
    return ctrl, env, T, t


def test_force_spike_aborts_cleanly():
    ctrl, env, T, t = _in_track()
    prev = ctrl.command.copy()
    w = env.wrench(T)
    w[2] = -75.0  # 75 N pressing spike
    assert ctrl.step(T, w, t) is ControlStatus.FAULT
    assert ctrl.fault_reason == "over_force" and ctrl.phase is Phase.FAULT
    # safe hold: the last command lifted 5 mm along -tool z (up, here)
    np.testing.assert_allclose(ctrl.command[:3, 3], prev[:3, 3] + [0, 0, 0.005], atol=1e-12)
    held = ctrl.command.copy()
    assert ctrl.step(T, env.wrench(T), t + 0.01) is ControlStatus.FAULT  # latched
    np.testing.assert_array_equal(ctrl.command, held)


@pytest.mark.parametrize(
    ("what", "reason"),
    [
        ("nan_pose", "nan_input"),
        ("nan_wrench", "nan_input"),
        ("inf_time", "nan_input"),
        ("gap", "stale_measurement"),
        ("old_wrench", "stale_measurement"),
        ("regress", "time_regression"),
        ("shape", "bad_input"),
        ("garbage", "bad_input"),
    ],
)
def test_faults_never_raise(what, reason):
    ctrl, env, T, t = _in_track()
    w = env.wrench(T)
    kwargs = {}
    if what == "nan_pose":
        T = T.copy()
        T[0, 3] = np.nan
    elif what == "nan_wrench":
        w[4] = np.nan
    elif what == "inf_time":
        t = math.inf
    elif what == "gap":
        t += 0.2
    elif what == "old_wrench":
        kwargs["wrench_time_s"] = t - 0.2
    elif what == "regress":
        t -= 0.02
    elif what == "shape":
        w = np.zeros(3)
    elif what == "garbage":
        T = "not a pose"
    assert ctrl.step(T, w, t, **kwargs) is ControlStatus.FAULT
    assert ctrl.fault_reason == reason


def test_contact_loss_is_detected_after_the_configured_time():
    ctrl, env, T, t = _in_track(ControllerConfig(force_filter_hz=None, max_adm_vel_mps=0.01))
    env.enabled = False  # the surface vanishes (e.g. the sponge slips off an edge)
    t_drop = t
    dt = ctrl.config.dt_s
    status = ControlStatus.WORKING
    while status is ControlStatus.WORKING:
        status = ctrl.step(T, env.wrench(T), t)
        T = ctrl.command.copy()
        t += dt
    assert ctrl.fault_reason == "contact_lost"
    lost_after = (t - dt) - t_drop
    assert (
        ctrl.config.contact_lost_after_s < lost_after <= ctrl.config.contact_lost_after_s + 2 * dt
    )


def test_no_contact_and_start_too_far():
    ctrl = HybridController()
    ctrl.reset(_hold())
    env = Spring(1e4)
    env.enabled = False
    status, _ = _run(ctrl, env, _start_pose(), 10.0)
    assert status is ControlStatus.FAULT and ctrl.fault_reason == "no_contact"
    ctrl.reset(_hold())
    assert ctrl.step(_start_pose(0.2), np.zeros(6), 0.0) is ControlStatus.FAULT
    assert ctrl.fault_reason == "start_too_far"


# -- real-time properties ------------------------------------------------------------------------
def test_step_allocates_nothing():
    """No per-step arrays: traced memory stays flat over thousands of TRACK cycles."""
    ctrl = HybridController(ControllerConfig(rate_hz=500.0))
    traj = _stroke_traj(rate_hz=100.0)
    long = PoseTrajectory(traj.times * 10.0, traj.positions, traj.quaternions)  # 20 s
    ctrl.reset(long)
    T = _start_pose()
    T[:3, 3] = long.positions[0] + [0, 0, 0.002]
    dt = ctrl.config.dt_s
    w = np.zeros(6)
    w[2] = -20.0  # a steady 20 N: the controller settles and tracks
    t = 0.0
    for _ in range(200):
        ctrl.step(T, w, t)
        t += dt
    assert ctrl.phase is Phase.TRACK

    def traced(n_steps: int, t0: float) -> tuple[int, int]:
        times = [t0 + i * dt for i in range(n_steps)]
        tracemalloc.start()
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for ti in times:
            ctrl.step(T, w, ti)
        after, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return after - before, peak - before

    kept_small, peak_small = traced(200, t)
    kept, peak = traced(1500, t + 200 * dt)
    assert ctrl.phase is Phase.TRACK and ctrl.fault_reason is None
    # only a handful of Python floats (24 B each) change hands; a single (4, 4) float
    # array would take 240 B, one per step would take 360 kB
    assert kept < 1024 and peak < 2048
    assert peak <= peak_small + 512  # independent of the number of steps
    assert kept_small < 1024


def test_validation():
    with pytest.raises(InvalidInputError, match="rate_hz"):
        ControllerConfig(rate_hz=2000.0)
    with pytest.raises(InvalidInputError, match="force_setpoint_n"):
        ControllerConfig(force_setpoint_n=80.0)
    with pytest.raises(InvalidInputError, match="mass_kg"):
        ControllerConfig(mass_kg=0.0)
    with pytest.raises(InvalidInputError, match="force_filter_hz"):
        ControllerConfig(force_filter_hz=60.0)
    with pytest.raises(InvalidInputError, match="stale_after_s"):
        ControllerConfig(stale_after_s=0.001)
    with pytest.raises(InvalidTypeError, match="config"):
        HybridController({"rate_hz": 100})
    with pytest.raises(InvalidTypeError, match="trajectory"):
        HybridController().reset(np.zeros((3, 3)))
    ctrl = HybridController()
    assert ctrl.step(np.eye(4), np.zeros(6), 0.0) is ControlStatus.FINISHED  # not reset yet


# -- the fault command: the last valid measured pose lifted ------------------------------------
def _lifted(T: np.ndarray, back: float) -> np.ndarray:
    out = T.copy()
    out[:3, 3] -= back * T[:3, 2]  # along -tool z: away from the surface
    return out


@pytest.mark.parametrize(
    ("height", "fz", "reason"),
    [(0.01, 100.0, "over_force"), (0.10, 0.0, "start_too_far"), (-0.008, 100.0, "over_force")],
)
def test_first_step_fault_lifts_the_measured_pose(height, fz, reason):
    """ControllerConfig: "on a fault the command is the measured pose lifted by
    fault_backoff_m" -- on the very first step too (it used to stay at the first reference
    pose, on or in the surface)."""
    ctrl = HybridController()
    ctrl.reset(_hold())
    T = _start_pose(height)
    w = np.zeros(6)
    w[2] = -fz
    assert ctrl.step(T, w, 0.0) is ControlStatus.FAULT and ctrl.fault_reason == reason
    np.testing.assert_allclose(ctrl.command, _lifted(T, ctrl.config.fault_backoff_m), atol=1e-15)


def test_fault_lifts_the_measured_pose_not_the_command():
    """In TRACK with the arm lagging 3 mm above the command (and slightly tilted), an
    over-force lifts the *measured* pose; a later bad-input fault after a reset uses the
    last valid measured pose; with none since reset the first reference pose is lifted."""
    ctrl, env, T, t = _in_track()
    back = ctrl.config.fault_backoff_m
    T_meas = T.copy()
    T_meas[:3, :3] = Rotation.from_rotvec([0.02, -0.01, 0.0]).as_matrix() @ T[:3, :3]
    T_meas[2, 3] += 0.003
    w = env.wrench(T)
    w[2] = -75.0
    assert ctrl.step(T_meas, w, t) is ControlStatus.FAULT
    np.testing.assert_allclose(ctrl.command, _lifted(T_meas, back), atol=1e-15)
    assert ctrl.command[2, 3] > T_meas[2, 3]  # up, away from the table
    # a valid step, then a NaN pose: the valid one is lifted
    ctrl.reset(_hold())
    T0 = _start_pose()
    assert ctrl.step(T0, np.zeros(6), 0.0) is ControlStatus.WORKING
    bad = T0.copy()
    bad[0, 3] = np.nan
    assert ctrl.step(bad, np.zeros(6), 0.01) is ControlStatus.FAULT
    assert ctrl.fault_reason == "nan_input"
    np.testing.assert_allclose(ctrl.command, _lifted(T0, back), atol=1e-15)
    # nothing valid measured since reset: the first reference pose, lifted
    ctrl.reset(_hold())
    assert ctrl.step(bad, np.zeros(6), 0.0) is ControlStatus.FAULT
    ref = np.eye(4)
    ref[:3, :3] = Rotation.from_quat(DOWN_Q).as_matrix()
    ref[:3, 3] = (0.45, 0.0, 0.0)
    np.testing.assert_allclose(ctrl.command, _lifted(ref, back), atol=1e-12)
