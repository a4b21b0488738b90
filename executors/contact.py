"""Simulated contact between the sponge and any surface, seen through a force sensor.

The sponge is a spring-damper along the surface normal: with ``delta`` the penetration
of the TCP below the surface [m] (measured along the normal) and ``delta_dot`` its rate,
the normal force is ``F_n = max(0, k delta + c delta_dot)`` while ``delta > 0`` and zero
otherwise (the sponge pushes, never pulls).  Sliding adds Coulomb friction
``-mu F_n v_t / |v_t|``, regularised by ``tanh(|v_t| / v_eps)`` so it is smooth at rest.

The surface is anything with the :class:`pushwiper.surfaces.Surface` protocol.  The
surface point under the TCP is found by casting a ray along the tool z axis from a probe
point ``probe_height_m`` behind the TCP, so only ``ray_intersect`` is needed.  Ray casts
are the expensive part, so the tangent plane at the last hit is reused while the TCP
stays within ``requery_distance_m`` of it: the depth error of that approximation is
about ``r^2 / (2 R)`` for a curvature radius ``R`` (2.5 um for r = 1 mm, R = 0.2 m, i.e.
0.01 N at the default stiffness).

The force/torque sensor sees the true wrench through a first-order low-pass
(``sensor_tau_s``), a pure delay (``sensor_delay_s``, rounded to whole physics steps)
and additive Gaussian noise (``noise_std_n``), from a seeded generator.  Wrenches follow
the controller's convention: force/torque the *environment exerts on the tool*, in the
tool frame, so pressing gives ``wrench[2] < 0`` and ``force_z_n = -wrench[2] > 0``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from pushwiper._validate import positive
from pushwiper.errors import SurfaceMissError


@dataclass(frozen=True)
class ContactConfig:
    """Sponge contact and force-sensor parameters (SI units).

    Attributes:
        stiffness_npm: normal stiffness of the sponge [N/m] (20 N at 5 mm by default).
        damping_nspm: normal damping [N s/m].
        friction_coeff: Coulomb friction coefficient between sponge and surface [-].
        friction_v_eps_mps: speed [m/s] over which friction ramps up (tanh regularisation).
        noise_std_n: standard deviation of the sensor noise on each force axis [N].
        torque_noise_std_nm: standard deviation of the noise on each torque axis [N m].
        sensor_tau_s: time constant of the sensor's first-order low-pass [s] (0 = none).
        sensor_delay_s: pure transport delay of the measurement [s].
        probe_height_m: the ray that finds the surface starts this far behind the TCP,
            along -tool z [m]; must exceed the deepest penetration expected.
        requery_distance_m: the surface is ray-cast again once the TCP has moved this far
            (tangentially) from the last hit; in between its tangent plane is used [m]
            (0 = cast every step).
    """

    stiffness_npm: float = 4000.0
    damping_nspm: float = 30.0
    friction_coeff: float = 0.4
    friction_v_eps_mps: float = 0.005
    noise_std_n: float = 0.2
    torque_noise_std_nm: float = 0.005
    sensor_tau_s: float = 0.004
    sensor_delay_s: float = 0.002
    probe_height_m: float = 0.05
    requery_distance_m: float = 0.001

    def __post_init__(self) -> None:
        positive(self.stiffness_npm, "stiffness_npm")
        positive(self.damping_nspm, "damping_nspm", allow_zero=True)
        positive(self.friction_coeff, "friction_coeff", allow_zero=True)
        positive(self.friction_v_eps_mps, "friction_v_eps_mps")
        positive(self.noise_std_n, "noise_std_n", allow_zero=True)
        positive(self.torque_noise_std_nm, "torque_noise_std_nm", allow_zero=True)
        positive(self.sensor_tau_s, "sensor_tau_s", allow_zero=True)
        positive(self.sensor_delay_s, "sensor_delay_s", allow_zero=True)
        positive(self.probe_height_m, "probe_height_m")
        positive(self.requery_distance_m, "requery_distance_m", allow_zero=True)


@dataclass(frozen=True)
class ContactState:
    """True contact at one instant (base frame).

    Attributes:
        penetration_m: depth of the TCP below the surface along the normal [m] (< 0 above).
        normal: (3,) unit surface normal under the TCP (out of the material), or NaN if
            the probe ray missed the surface.
        point: (3,) surface point under the TCP [m] (NaN on a miss).
        force_base_n: (3,) force the surface exerts on the tool [N], base frame.
        normal_force_n: magnitude of the normal force [N] (>= 0).
    """

    penetration_m: float
    normal: np.ndarray
    point: np.ndarray
    force_base_n: np.ndarray
    normal_force_n: float

    @property
    def in_contact(self) -> bool:
        return self.normal_force_n > 0.0


class ContactModel:
    """Spring-damper sponge contact on a surface plus a lagged, delayed, noisy F/T sensor.

    Call :meth:`advance` once per physics step with the true TCP pose and velocity, and
    :meth:`measured_wrench` whenever the controller reads the sensor.
    """

    def __init__(self, surface, config: ContactConfig | None = None, *, seed: int | None = None):
        self.surface = surface
        self.config = config or ContactConfig()
        self._seed = seed
        self.reset(seed=seed)

    def reset(self, *, seed: int | None = None) -> None:
        """Zero the sensor state and reseed the noise (``seed=None`` keeps the constructor's)."""
        cfg = self.config
        self._rng = np.random.default_rng(self._seed if seed is None else seed)
        self._filtered = [0.0] * 6
        self._buffer: deque[tuple[float, ...]] = deque()
        self._delay_steps: int | None = None
        self._noise_scale = np.array([cfg.noise_std_n] * 3 + [cfg.torque_noise_std_nm] * 3)
        self._noisy = bool(self._noise_scale.any())
        self.state = _NO_CONTACT
        # cached surface hit: (sx, sy, sz, nx, ny, nz) floats + the same as arrays
        self._hit: tuple[float, ...] | None = None
        self._hit_arrays: tuple[np.ndarray, np.ndarray] = (_NAN3, _NAN3)
        self.ray_casts = 0

    # -- physics (hot path: plain floats, no small-array numpy calls) -------------------
    def _surface_under(self, px: float, py: float, pz: float, zx: float, zy: float, zz: float):
        """(sx, sy, sz, nx, ny, nz) of the surface under the TCP; the cached tangent plane
        while the TCP stays within ``requery_distance_m`` of the last hit."""
        cfg = self.config
        hit = self._hit
        if hit is not None:
            sx, sy, sz, nx, ny, nz = hit
            dx, dy, dz = px - sx, py - sy, pz - sz
            dn = dx * nx + dy * ny + dz * nz
            tx, ty, tz = dx - dn * nx, dy - dn * ny, dz - dn * nz
            if tx * tx + ty * ty + tz * tz <= cfg.requery_distance_m**2:
                return hit
        h = cfg.probe_height_m
        origin = np.array([[px - h * zx, py - h * zy, pz - h * zz]])
        self.ray_casts += 1
        try:
            pts, nrm = self.surface.ray_intersect(origin, np.array([zx, zy, zz]))
        except SurfaceMissError:
            self._hit = None
            return None
        s_arr, n_arr = pts[0].copy(), nrm[0].copy()
        s_arr.setflags(write=False)
        n_arr.setflags(write=False)
        self._hit_arrays = (s_arr, n_arr)
        self._hit = (*map(float, s_arr), *map(float, n_arr))
        return self._hit

    def contact(self, T_base_tcp: np.ndarray, v_base_mps: np.ndarray) -> ContactState:
        """True contact for the TCP pose (4x4, tcp -> base) moving at ``v_base_mps`` (3,)."""
        cfg = self.config
        T = T_base_tcp
        px, py, pz = T.item(3), T.item(7), T.item(11)
        hit = self._surface_under(px, py, pz, T.item(2), T.item(6), T.item(10))
        if hit is None:
            return _NO_CONTACT
        sx, sy, sz, nx, ny, nz = hit
        s_arr, n_arr = self._hit_arrays
        depth = (sx - px) * nx + (sy - py) * ny + (sz - pz) * nz  # > 0: below the tangent plane
        if depth <= 0.0:
            return ContactState(depth, n_arr, s_arr, _ZERO3, 0.0)
        vx, vy, vz = v_base_mps.item(0), v_base_mps.item(1), v_base_mps.item(2)
        v_n = vx * nx + vy * ny + vz * nz
        f_n = cfg.stiffness_npm * depth - cfg.damping_nspm * v_n
        if f_n <= 0.0:
            return ContactState(depth, n_arr, s_arr, _ZERO3, 0.0)
        fx, fy, fz = f_n * nx, f_n * ny, f_n * nz
        tx, ty, tz = vx - v_n * nx, vy - v_n * ny, vz - v_n * nz
        speed_t = math.sqrt(tx * tx + ty * ty + tz * tz)
        if speed_t > 1e-12 and cfg.friction_coeff > 0.0:
            k = cfg.friction_coeff * f_n * math.tanh(speed_t / cfg.friction_v_eps_mps) / speed_t
            fx, fy, fz = fx - k * tx, fy - k * ty, fz - k * tz
        return ContactState(depth, n_arr, s_arr, np.array((fx, fy, fz)), f_n)

    def advance(self, dt_s: float, T_base_tcp: np.ndarray, v_base_mps: np.ndarray) -> ContactState:
        """Step the contact and the sensor dynamics by ``dt_s`` seconds; returns the true state."""
        cfg = self.config
        st = self.contact(T_base_tcp, v_base_mps)
        self.state = st
        T = T_base_tcp
        if st.normal_force_n > 0.0:
            fx, fy, fz = st.force_base_n.tolist()
            # R^T f: the force on the tool in tool axes (torque zero: contact at the TCP)
            w = (
                T.item(0) * fx + T.item(4) * fy + T.item(8) * fz,
                T.item(1) * fx + T.item(5) * fy + T.item(9) * fz,
                T.item(2) * fx + T.item(6) * fy + T.item(10) * fz,
                0.0,
                0.0,
                0.0,
            )
        else:
            w = (0.0,) * 6
        f = self._filtered
        if cfg.sensor_tau_s > 0.0:
            alpha = 1.0 - math.exp(-dt_s / cfg.sensor_tau_s)
            for i in range(6):
                f[i] += alpha * (w[i] - f[i])
        else:
            f[:] = w
        if self._delay_steps is None:  # the sensor has read zero before the first step
            self._delay_steps = round(cfg.sensor_delay_s / dt_s)
            self._buffer.extend((0.0,) * 6 for _ in range(self._delay_steps))
        self._buffer.append(tuple(f))
        while len(self._buffer) > self._delay_steps + 1:
            self._buffer.popleft()
        return st

    # -- sensor -------------------------------------------------------------------------
    def measured_wrench(self) -> np.ndarray:
        """(6,) sensor reading: filtered, delayed true wrench plus noise (tool frame)."""
        out = np.array(self._buffer[0]) if self._buffer else np.zeros(6)
        if self._noisy:
            out += self._rng.standard_normal(6) * self._noise_scale
        return out


_NAN3 = np.full(3, np.nan)
_NAN3.setflags(write=False)
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
_NO_CONTACT = ContactState(-math.inf, _NAN3, _NAN3, _ZERO3, 0.0)


__all__ = ["ContactConfig", "ContactModel", "ContactState"]
