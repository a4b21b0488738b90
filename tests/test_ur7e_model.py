"""UR7e Pinocchio model: FK against an independent DH product, Jacobian, IK, pre-motion checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("pinocchio")

from pushwiper.errors import InvalidInputError, TrajectoryRefused
from pushwiper.executors.ur7e_model import UR7eConfig, UR7eModel

# Universal Robots' published UR5e DH table (= UR7e), typed in again on purpose.
D = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
A = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
ALPHA = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]


def _rotz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rotx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _trans(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_fk(q, T_flange_tcp=None, T_world_base=None):
    """Standard DH product Rz(q) Tz(d) Tx(a) Rx(alpha), built from elementary matrices."""
    T = np.eye(4) if T_world_base is None else T_world_base.copy()
    for i in range(6):
        T = T @ _rotz(q[i]) @ _trans(0, 0, D[i]) @ _trans(A[i], 0, 0) @ _rotx(ALPHA[i])
    return T if T_flange_tcp is None else T @ T_flange_tcp


def _rotvec_matrix(rv):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rv).as_matrix()


@pytest.fixture(scope="module")
def model():
    return UR7eModel()


joint_vectors = st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6)


@settings(max_examples=40)
@given(q=joint_vectors)
def test_flange_fk_matches_independent_dh_product(model, q):
    np.testing.assert_allclose(model.fk(np.array(q), frame="flange"), dh_fk(q), atol=1e-12)


@settings(max_examples=25)
@given(
    q=joint_vectors,
    tcp=st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6),
    mount=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
)
def test_tcp_fk_with_offset_and_mount_matches_dh(q, tcp, mount):
    m = UR7eModel(UR7eConfig(tcp_pose=tcp, mount_pose=mount))
    T_ft = np.eye(4)
    T_ft[:3, :3], T_ft[:3, 3] = _rotvec_matrix(tcp[3:]), tcp[:3]
    T_wb = np.eye(4)
    T_wb[:3, :3], T_wb[:3, 3] = _rotvec_matrix(mount[3:]), mount[:3]
    np.testing.assert_allclose(m.fk(np.array(q)), dh_fk(q, T_ft, T_wb), atol=1e-12)


def test_zero_configuration_reach_is_the_sum_of_link_lengths(model):
    # at q = 0 the UR arm is stretched along base -x: x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    T = model.fk(np.zeros(6), frame="flange")
    np.testing.assert_allclose(T[:3, 3], [-0.425 - 0.3922, -0.1333 - 0.0996, 0.1625 - 0.0997])


def test_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-math.pi, math.pi, 6)
        J = model.jacobian(q)
        T0 = model.fk(q)
        h = 1e-6
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            T1 = model.fk(q + dq)
            np.testing.assert_allclose((T1[:3, 3] - T0[:3, 3]) / h, J[:3, j], atol=1e-5)
            dR = T1[:3, :3] @ T0[:3, :3].T  # world-frame rotation increment
            w = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2
            np.testing.assert_allclose(w / h, J[3:, j], atol=1e-5)


def _well_conditioned_q(rng, model, margin=0.05):
    while True:
        q = rng.uniform(-math.pi, math.pi, 6)
        q[2] = rng.uniform(-2.8, 2.8)
        if model.singular_values(q)[-1] > margin:
            return q


def test_ik_round_trip_over_random_reachable_poses(model):
    rng = np.random.default_rng(7)
    for _ in range(60):
        q_true = _well_conditioned_q(rng, model)
        T = model.fk(q_true)
        q, ok = model.ik(T, q_seed=q_true + rng.normal(0.0, 0.15, 6))
        assert ok
        Tq = model.fk(q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
        cos = (np.trace(Tq[:3, :3].T @ T[:3, :3]) - 1.0) / 2.0
        assert math.acos(min(1.0, cos)) < 1e-5


def test_cold_ik_from_home_reaches_the_work_area_tool_down(model):
    rng = np.random.default_rng(11)
    for _ in range(30):
        T = np.eye(4)
        yaw = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = (rng.uniform(0.2, 0.7), rng.uniform(-0.2, 0.2), rng.uniform(0.0, 0.1))
        q, ok = model.ik(T)
        assert ok
        np.testing.assert_allclose(model.fk(q)[:3, 3], T[:3, 3], atol=1e-6)


def _line_targets(n=300, x0=0.3, x1=0.6, yaw1=0.8):
    from scipy.spatial.transform import Rotation

    s = np.linspace(0.0, 1.0, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = x0 + (x1 - x0) * s
    T[:, 1, 3] = -0.1 + 0.2 * s
    rot = Rotation.from_euler("z", yaw1 * s[:, None]) * Rotation.from_matrix(np.diag([1.0, -1, -1]))
    T[:, :3, :3] = rot.as_matrix()
    return T


def test_ik_trajectory_is_continuous_and_exact(model):
    T = _line_targets()
    res = model.ik_trajectory(T)
    assert res.converged.all()
    assert res.position_error_m.max() < 1e-6
    # 1 mm steps: no joint jumps more than a few milliradians (no branch switch)
    assert np.abs(np.diff(res.q, axis=0)).max() < 0.02
    np.testing.assert_allclose(model.fk_many(res.q)[:, :3, 3], T[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(res.jacobians[10], model.jacobian(res.q[10]), atol=1e-12)


def test_solve_checked_accepts_a_slow_stroke(model):
    T = _line_targets()
    times = np.arange(T.shape[0]) * 0.02
    res = model.solve_checked(T, times)
    assert res.q.shape == (T.shape[0], 6)


def test_unreachable_sample_is_refused_by_index(model):
    T = _line_targets(n=200, x0=0.5, x1=1.3)  # the arm reaches ~0.9 m
    times = np.arange(200) * 0.05
    with pytest.raises(TrajectoryRefused) as exc:
        model.solve_checked(T, times)
    k = exc.value.index
    assert exc.value.reason == "unreachable"
    assert f"sample {k}" in str(exc.value)
    # independent truth: the flange must stay within a2 + a3 + wrist offsets of the shoulder
    shoulder = np.array([0.0, 0.0, 0.1625])
    flange = T[:, :3, 3] + np.array([0.0, 0.0, 0.15])  # tool points down, TCP 0.15 m below
    dist = np.linalg.norm(flange - shoulder, axis=1)
    assert dist[k] > 0.85 - 0.1  # the first refused sample is near the outer boundary
    q_ok = model.ik_trajectory(T[:k]).q  # and every earlier sample really is reachable
    np.testing.assert_allclose(model.fk_many(q_ok)[:, :3, 3], T[:k, :3, 3], atol=1e-6)


def test_too_fast_trajectory_is_refused_with_the_first_fast_sample(model):
    T = _line_targets(n=100)
    times = np.arange(100) * 0.02
    times[60:] = times[60] + (np.arange(40) + 1) * 1e-4  # 3 mm steps in 0.1 ms from 61 on
    times[60] = times[59] + 0.02
    with pytest.raises(TrajectoryRefused) as exc:
        model.solve_checked(T, times)
    assert exc.value.reason == "joint_speed"
    q = model.ik_trajectory(T).q
    speed = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
    first = int(np.nonzero((speed > math.pi).any(axis=1))[0][0]) + 1
    assert exc.value.index == first


def test_joint_limit_is_refused(model):
    T = _line_targets(n=50)
    q = model.ik_trajectory(T).q
    q_max = (q[25, 0], 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi)
    m = UR7eModel(UR7eConfig(q_max_rad=q_max, q_home_rad=q[0]))
    assert np.all(np.diff(q[:, 0]) > 0)  # the pan joint sweeps monotonically here
    with pytest.raises(TrajectoryRefused) as exc:
        m.check_joint_path(q, np.arange(50) * 0.05)
    expected = int(np.nonzero(q[:, 0] > q[25, 0])[0][0])
    assert exc.value.reason == "joint_limit" and exc.value.index == expected
    assert "shoulder_pan" in str(exc.value)


def test_wrist_singularity_is_refused_at_the_first_singular_sample(model):
    n = 60
    q = np.tile(np.array([math.pi, -1.3, 1.6, -1.9, -0.6, 0.0]), (n, 1))
    q[:, 4] = np.linspace(-0.6, 0.0, n)  # wrist 2 -> 0: wrist singularity
    sigma = np.array([np.linalg.svd(model.jacobian(qk), compute_uv=False)[-1] for qk in q])
    expected = int(np.nonzero(sigma < model.config.min_singular_value)[0][0])
    with pytest.raises(TrajectoryRefused) as exc:
        model.check_joint_path(q, np.arange(n) * 0.1)
    assert exc.value.reason == "singularity" and exc.value.index == expected
    assert abs(model.manipulability(q[-1])) < 1e-12


def test_config_validation_names_the_field():
    with pytest.raises(InvalidInputError, match="q_min_rad"):
        UR7eConfig(q_min_rad=(0.0,) * 6, q_max_rad=(0.0,) * 6)
    with pytest.raises(InvalidInputError, match="tcp_pose"):
        UR7eConfig(tcp_pose=(0.0, 0.0, 0.1))
    with pytest.raises(InvalidInputError, match="speed_margin"):
        UR7eConfig(speed_margin=1.5)
    with pytest.raises(InvalidInputError, match="ik_max_iter_warm"):
        UR7eConfig(ik_max_iter_warm=0)
    with pytest.raises(InvalidInputError, match="q"):
        UR7eModel().fk(np.zeros(5))


def _nearest_inside_turn(model, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Brute force: per joint, every whole turn of q inside the limits, nearest the seed."""
    out = q.copy()
    for j in range(6):
        turns = [q[j] + 2.0 * math.pi * k for k in range(-4, 5)]
        inside = [c for c in turns if model.q_min[j] <= c <= model.q_max[j]]
        if inside:
            out[j] = min(inside, key=lambda c: abs(c - seed[j]))
    return out


def test_cold_ik_takes_each_joints_turn_inside_the_limits_nearest_the_seed(model):
    """A seed whose wrist is half a turn from the solution (a free move to a station): the
    damped iterations follow the rotation error and, measured on 267 such solves, left a
    joint past its limit in 94 although the same pose had an in-limit turn of it (example
    02 with po_synth: wrist_3 at -9.03 rad for the scrape after a sweep)."""
    rng = np.random.default_rng(0)
    solved = 0
    while solved < 40:
        q_true = _well_conditioned_q(rng, model)
        seed = q_true.copy()
        seed[5] = np.clip(
            seed[5]
            + rng.choice([-1, 1]) * rng.uniform(2.5, 3.1)
            + 2 * math.pi * rng.integers(-1, 2),
            -6.2,
            6.2,
        )
        seed[:5] += rng.normal(0.0, 0.1, 5)
        T = model.fk(q_true)
        q, ok = model.ik(T, q_seed=seed)
        if not ok:
            continue
        solved += 1
        assert np.all((q >= model.q_min) & (q <= model.q_max))
        np.testing.assert_allclose(q, _nearest_inside_turn(model, q, seed), atol=1e-12)
        np.testing.assert_allclose(model.fk(q), T, atol=1e-6)  # the same pose
        first = model.ik_trajectory(T[None], seed).q[0]  # the trajectory's cold solve too
        np.testing.assert_allclose(first, _nearest_inside_turn(model, first, seed), atol=1e-12)


def test_a_path_from_joints_outside_the_limits_is_refused_before_any_ik(model):
    """The arm measured with its elbow at 3.2 rad (limit pi): a 2 cm move from there was
    approved once the cold solve took the in-limit turn of the elbow, a joint path that
    does not start where the arm is (found by review).  It is refused, naming the joint."""
    q_arm = np.array([0.3, -1.2, 3.2, -1.5, -1.57, 0.2])
    T = np.repeat(model.fk(q_arm)[None], 30, axis=0)
    T[:, 0, 3] += np.linspace(0.0, 0.02, 30)
    with pytest.raises(TrajectoryRefused, match=r"starts with joint elbow = 3\.2000") as err:
        model.solve_checked(T, np.linspace(0.0, 1.0, 30), q_arm)
    assert err.value.reason == "joint_limit" and err.value.index == 0
    q_in = q_arm.copy()
    q_in[2] = 3.0
    T = np.repeat(model.fk(q_in)[None], 30, axis=0)
    T[:, 0, 3] += np.linspace(0.0, 0.02, 30)
    assert abs(model.solve_checked(T, np.linspace(0.0, 1.0, 30), q_in).q[0, 2] - 3.0) < 1e-6


def _brute_path_turns(model, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Brute force: per joint, every whole-turn shift of its whole path that stays inside
    the limits; of those, the one whose first sample is nearest the seed."""
    out = q.copy()
    for j in range(6):
        fits = [
            k
            for k in range(-4, 5)
            if model.q_min[j] <= q[:, j].min() + 2 * math.pi * k
            and q[:, j].max() + 2 * math.pi * k <= model.q_max[j]
        ]
        if fits:
            k = min(fits, key=lambda k: abs(q[0, j] + 2 * math.pi * k - seed[j]))
            out[:, j] = q[:, j] + 2 * math.pi * k
    return out


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    sweep=st.floats(0.0, 14.0),
    n=st.integers(1, 40),
)
def test_path_turns_matches_brute_force(seed, sweep, n):
    model = UR7eModel()
    rng = np.random.default_rng(seed)
    start = rng.uniform(-9.0, 9.0, 6)
    q = start + np.linspace(0.0, 1.0, n)[:, None] * rng.uniform(-sweep, sweep, 6)
    arm = rng.uniform(model.q_min, model.q_max)
    got = model.path_turns(q, arm)
    np.testing.assert_allclose(got, _brute_path_turns(model, q, arm), atol=1e-12)
    shift = (got - q) / (2 * math.pi)
    np.testing.assert_allclose(shift, np.round(shift[:1]).repeat(n, axis=0), atol=1e-9)


def test_a_wound_wrist_unwinds_in_a_joint_move_and_is_refused_without_one(model):
    """The arm's wrist wound near -2 pi by earlier strokes, and a stroke that turns it on
    by 0.6 rad (example 02 with po_synth: wrist_3 = -6.2843 at sample 1545 of a sweep).
    Continuing from the arm's turn the path breaks the limit; reached by a joint move
    (the simulated executor's transfer) it is the same poses one turn up, all inside."""
    q0 = np.array([2.9, -1.4, 1.5, -1.7, -1.57, -5.9])
    n = 60
    q_path = np.repeat(q0[None], n, axis=0)
    q_path[:, 5] = np.linspace(-5.9, -6.5, n)
    q_path[:, 0] += np.linspace(0.0, 0.05, n)
    T = model.fk_many(q_path)
    times = np.linspace(0.0, 3.0, n)
    with pytest.raises(TrajectoryRefused, match="wrist_3") as err:
        model.solve_checked(T, times, q0)
    assert err.value.reason == "joint_limit"
    res = model.solve_checked(T, times, q0, joint_move_start=True)
    assert np.all((res.q >= model.q_min) & (res.q <= model.q_max))
    np.testing.assert_allclose(res.q[:, 5], q_path[:, 5] + 2 * math.pi, atol=1e-4)  # IK tol
    np.testing.assert_allclose(res.q[:, :5], q_path[:, :5], atol=1e-4)
    assert np.all(res.position_error_m <= model.config.ik_tol_m)
    # a path already inside its limits is what it was without the flag, bit for bit
    inside = model.solve_checked(T[:20], times[:20], q0)
    again = model.solve_checked(T[:20], times[:20], q0, joint_move_start=True)
    np.testing.assert_array_equal(inside.q, again.q)
