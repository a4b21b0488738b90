"""Simulated sponge contact and F/T sensor: spring-damper, friction, lag, delay, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pushwiper.errors import InvalidInputError
from pushwiper.executors.contact import ContactConfig, ContactModel
from pushwiper.surfaces import Cylinder, Plane

QUIET = dict(noise_std_n=0.0, torque_noise_std_nm=0.0, sensor_tau_s=0.0, sensor_delay_s=0.0)


def _tool_down(x=0.4, y=0.0, z=0.0, yaw=0.0):
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (x, y, z)
    return T


@settings(max_examples=40)
@given(depth=st.floats(0.0, 0.02), yaw=st.floats(-math.pi, math.pi))
def test_static_force_is_stiffness_times_depth_along_the_normal(depth, yaw):
    cfg = ContactConfig(stiffness_npm=3000.0, **QUIET)
    c = ContactModel(Plane.table(), cfg)
    T = _tool_down(z=-depth, yaw=yaw)
    st_ = c.advance(0.002, T, np.zeros(3))
    assert st_.penetration_m == pytest.approx(depth, abs=1e-12)
    assert st_.normal_force_n == pytest.approx(3000.0 * depth, abs=1e-9)
    np.testing.assert_allclose(st_.force_base_n, [0.0, 0.0, 3000.0 * depth], atol=1e-9)
    w = c.measured_wrench()
    # environment on the tool, tool frame: the table pushes back along -tool z
    assert -w[2] == pytest.approx(3000.0 * depth, abs=1e-9)
    np.testing.assert_allclose(w[[0, 1, 3, 4, 5]], 0.0, atol=1e-9)


def test_no_force_above_the_surface_and_no_pull_when_retracting_fast():
    cfg = ContactConfig(damping_nspm=100.0, **QUIET)
    c = ContactModel(Plane.table(), cfg)
    assert c.advance(0.002, _tool_down(z=0.01), np.zeros(3)).normal_force_n == 0.0
    # 1 mm deep (4 N of spring) but leaving at 0.1 m/s: damping would pull -> clamped at 0
    st_ = c.advance(0.002, _tool_down(z=-0.001), np.array([0.0, 0.0, 0.1]))
    assert st_.normal_force_n == 0.0
    # entering at 0.05 m/s adds c * v
    st_ = c.advance(0.002, _tool_down(z=-0.001), np.array([0.0, 0.0, -0.05]))
    assert st_.normal_force_n == pytest.approx(4000.0 * 0.001 + 100.0 * 0.05)


def test_friction_opposes_sliding_with_coulomb_magnitude():
    cfg = ContactConfig(friction_coeff=0.5, friction_v_eps_mps=1e-4, **QUIET)
    c = ContactModel(Plane.table(), cfg)
    v = np.array([0.03, -0.04, 0.0])  # 5 cm/s >> v_eps: full Coulomb
    st_ = c.advance(0.002, _tool_down(z=-0.005), v)
    ft = st_.force_base_n[:2]
    assert np.linalg.norm(ft) == pytest.approx(0.5 * 20.0, rel=1e-6)
    assert np.dot(ft, v[:2]) / (np.linalg.norm(ft) * np.linalg.norm(v[:2])) == pytest.approx(-1.0)


def test_sensor_first_order_lag_and_delay_match_the_discrete_solution():
    h, tau, delay = 0.002, 0.01, 0.006
    cfg = ContactConfig(
        noise_std_n=0.0, torque_noise_std_nm=0.0, sensor_tau_s=tau, sensor_delay_s=delay
    )
    c = ContactModel(Plane.table(), cfg)
    T = _tool_down(z=-0.005)  # 20 N step at step 1
    a = 1.0 - math.exp(-h / tau)
    d = round(delay / h)
    readings = []
    for _ in range(40):
        c.advance(h, T, np.zeros(3))
        readings.append(-c.measured_wrench()[2])
    n = np.arange(1, 41)
    expected = 20.0 * (1.0 - (1.0 - a) ** np.maximum(n - d, 0))
    np.testing.assert_allclose(readings, expected, atol=1e-9)


def test_noise_is_seeded_and_has_the_configured_spread():
    cfg = ContactConfig(noise_std_n=0.5, sensor_tau_s=0.0, sensor_delay_s=0.0)
    T = _tool_down(z=-0.005)

    def run(seed):
        c = ContactModel(Plane.table(), cfg, seed=seed)
        c.advance(0.002, T, np.zeros(3))
        return np.array([-c.measured_wrench()[2] for _ in range(4000)])

    a, b = run(3), run(3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(4))
    assert a.mean() == pytest.approx(20.0, abs=0.05)
    assert a.std() == pytest.approx(0.5, rel=0.06)


@pytest.mark.parametrize("convex", [True, False])
def test_tangent_plane_cache_stays_within_the_curvature_bound(convex):
    R = 0.3
    axis_point = np.array([0.45, 0.0, -R if convex else R])
    cyl = Cylinder(axis_point, np.array([0.0, 1.0, 0.0]), R, convex=convex)
    cfg = ContactConfig(requery_distance_m=0.002, **QUIET)
    c = ContactModel(cyl, cfg)
    exact = ContactModel(cyl, ContactConfig(requery_distance_m=0.0, **QUIET))
    worst = 0.0
    for phi in np.linspace(-0.3, 0.3, 301):  # slide 18 cm around the cylinder, 0.6 mm steps
        e = np.array([math.sin(phi), 0.0, math.cos(phi) if convex else -math.cos(phi)])
        n = e if convex else -e  # out of the material
        p = axis_point + R * e - 0.005 * n  # 5 mm into the sponge's contact
        z, x = -n, np.array([0.0, 1.0, 0.0])
        T = np.eye(4)
        T[:3, :3] = np.column_stack((x, np.cross(z, x), z))
        T[:3, 3] = p
        f = c.advance(0.002, T, np.zeros(3)).normal_force_n
        f_exact = exact.advance(0.002, T, np.zeros(3)).normal_force_n
        assert f_exact == pytest.approx(20.0, abs=1e-6)  # 5 mm deep everywhere
        worst = max(worst, abs(f - f_exact))
    # tangent-plane depth error r^2 / (2 rho), rho >= R - 5 mm, r <= requery distance
    bound = 4000.0 * cfg.requery_distance_m**2 / (2 * (R - 0.005))
    assert worst <= bound * 1.01
    assert worst > 0.0  # the cache was really used
    assert c.ray_casts < exact.ray_casts / 2


def test_config_validation_names_the_field():
    with pytest.raises(InvalidInputError, match="stiffness_npm"):
        ContactConfig(stiffness_npm=0.0)
    with pytest.raises(InvalidInputError, match="sensor_delay_s"):
        ContactConfig(sensor_delay_s=-1.0)
