"""Post-processing primitives (paper Sec. III-C, Fig. 4): dab, scrape, rinse, squeeze, wipe.

After the gathering phase has aggregated the stain into a compact pile, the robot runs a
fixed set of motion primitives with the same hybrid force-position controller:

* ``dab``: press the sponge onto the pile a few times to lift the residue;
* ``scrape``: drag the sponge face across a fixed scraper edge (empties the sponge);
* ``rinse``: dip into the rinse station and swirl;
* ``squeeze``: press the sponge onto a plate to wring it out;
* ``final_wipe``: a full-coverage boustrophedon over the work area (the paper's yellow
  dashed path).

Each generator returns a :class:`Primitive` holding

* ``trajectory``: what an executor runs.  For the surface primitives (``dab``,
  ``final_wipe``) it is a *contact* trajectory on the work surface, run under
  :class:`~pushwiper.control.HybridController` exactly like a pushing stroke (the
  controller adds approach and retract): one dab is a pose held ``dab_dwell_s`` on the
  pile.  For the station primitives (``scrape``, ``rinse``, ``squeeze``) it is the whole
  position-level motion, from and back to ``transit_height_m`` above the station;
* ``contact``: every piece that runs under the hybrid controller (all ``dab_count`` dab
  holds, the drags across the scraper edge, the squeeze holds, the wipe) - empty for the
  rinse;
* ``motion``: the whole position-level motion, for every kind (for the surface
  primitives it adds the approach, the repeated presses and the retract), for plots and
  for executors without force control;
* ``params``: what a simplified executor (the 2D proxy) needs: site, counts, depths.

Where a primitive touches the work surface (dab, final wipe) its poses come from ASPI,
so they follow curved surfaces with tool z = -n.  Station poses are configuration
(:class:`StationConfig`), by default beside the work area of ``default_capture_pose()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pushwiper import aspi
from pushwiper._validate import as_array, in_range, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import CaptureFrame, as_transform
from pushwiper.rotations import matrix_to_quat
from pushwiper.stroke import SPONGE, SpongeSize, Stroke
from pushwiper.surfaces import Surface
from pushwiper.trajectory import PoseTrajectory

KINDS = ("dab", "scrape", "rinse", "squeeze", "final_wipe")
#: The paper's order of the post-processing phase.
SEQUENCE = ("dab", "scrape", "rinse", "squeeze", "final_wipe")


@dataclass(frozen=True, eq=False)
class Primitive:
    """One post-processing motion (see the module docstring)."""

    kind: str
    trajectory: PoseTrajectory
    params: dict = field(default_factory=dict)
    contact: tuple[PoseTrajectory, ...] = ()
    motion: PoseTrajectory | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InvalidInputError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if not isinstance(self.trajectory, PoseTrajectory):
            raise InvalidTypeError(
                f"trajectory must be a PoseTrajectory, got {type(self.trajectory).__name__}"
            )
        if not isinstance(self.params, dict):
            raise InvalidTypeError(f"params must be a dict, got {type(self.params).__name__}")
        contact = tuple(self.contact)
        for i, c in enumerate(contact):
            if not isinstance(c, PoseTrajectory):
                raise InvalidTypeError(f"contact[{i}] must be a PoseTrajectory")
        object.__setattr__(self, "contact", contact)
        if self.motion is None:
            object.__setattr__(self, "motion", self.trajectory)
        elif not isinstance(self.motion, PoseTrajectory):
            raise InvalidTypeError(
                f"motion must be a PoseTrajectory or None, got {type(self.motion).__name__}"
            )

    @property
    def duration_s(self) -> float:
        """Duration of the whole position-level motion [s]."""
        return self.motion.duration


def _vec3(v: object, name: str) -> np.ndarray:
    a = as_array(v, name, shape=(3,)).copy()
    a.setflags(write=False)
    return a


def _axis_yaw(value: float, name: str) -> float:
    """A yaw [rad] in [-pi, pi] that is a multiple of pi/2 (sponge sides along capture x, y)."""
    v = in_range(value, name, -math.pi, math.pi)
    if abs(v / (0.5 * math.pi) - round(v / (0.5 * math.pi))) > 1e-9:
        raise InvalidInputError(
            f"{name} must be a multiple of pi/2 (0, +-pi/2, +-pi): at another yaw the rows "
            f"of the wipe leave gaps along the borders; got {value}"
        )
    return v


@dataclass(frozen=True, eq=False)
class StationConfig:
    """Where the stations are and how the primitives move (base frame, SI units).

    Defaults sit beside the default work area (capture pose 0.45 m above (0.45, 0, 0),
    work area x in [0.20, 0.70] m, y in [-0.20, 0.20] m): a row of stations at y = -0.32 m.
    Horizontal stations are assumed (tool z = base -z there).

    Attributes:
        scraper_edge_m: midpoint of the top of the scraper edge [m].
        scraper_edge_dir: direction of the edge (horizontal); the sponge long axis is
            laid along it and the face is dragged across it.
        scrape_count: drags across the edge.
        scrape_press_m: how far below the edge top the position-level path runs [m].
        scrape_overtravel_m: drag beyond the sponge face on each side of the edge [m].
        rinse_water_surface_m: centre of the rinse basin's water surface [m].
        rinse_depth_m: immersion of the sponge face below the water surface [m].
        rinse_circles: swirl turns; rinse_radius_m: swirl radius [m].
        squeeze_plate_m: centre of the squeeze plate's top [m].
        squeeze_count, squeeze_depth_m: presses and their position-level depth [m].
        squeeze_force_n: force set-point for the squeeze presses [N].
        squeeze_dwell_s: hold time of one press [s].
        dab_count, dab_depth_m, dab_dwell_s, dab_lift_m: dabs on the pile, their
            position-level depth below the surface [m], hold [s] and lift between dabs [m].
        transit_height_m: clearance above a site where every primitive starts and ends [m].
        transit_speed_mps: speed of the free moves [m/s].
        wipe_overlap: fraction of the sponge length by which wipe rows overlap.
        wipe_margin_m: extra inset of the wipe from the work-area border [m].
        wipe_yaw_rad: sponge yaw of the wipe, a multiple of pi/2 (pi/2: long side across
            the rows; 0: along them); see :func:`wipe_path`.
        squeeze_lift_m: lift above the plate between squeeze presses [m].
    """

    scraper_edge_m: np.ndarray = field(default_factory=lambda: np.array([0.30, -0.32, 0.04]))
    scraper_edge_dir: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    scrape_count: int = 2
    scrape_press_m: float = 0.004
    scrape_overtravel_m: float = 0.02
    rinse_water_surface_m: np.ndarray = field(default_factory=lambda: np.array([0.45, -0.32, 0.05]))
    rinse_depth_m: float = 0.02
    rinse_circles: int = 3
    rinse_radius_m: float = 0.015
    squeeze_plate_m: np.ndarray = field(default_factory=lambda: np.array([0.60, -0.32, 0.03]))
    squeeze_count: int = 2
    squeeze_depth_m: float = 0.01
    squeeze_force_n: float = 40.0
    squeeze_dwell_s: float = 0.5
    dab_count: int = 3
    dab_depth_m: float = 0.008
    dab_dwell_s: float = 0.3
    dab_lift_m: float = 0.01
    transit_height_m: float = 0.05
    transit_speed_mps: float = 0.1
    wipe_overlap: float = 0.2
    wipe_margin_m: float = 0.0
    wipe_yaw_rad: float = math.pi / 2
    squeeze_lift_m: float = 0.01

    def __post_init__(self) -> None:
        for name in ("scraper_edge_m", "rinse_water_surface_m", "squeeze_plate_m"):
            object.__setattr__(self, name, _vec3(getattr(self, name), name))
        d = as_array(self.scraper_edge_dir, "scraper_edge_dir", shape=(3,)).copy()
        d[2] = 0.0
        nd = float(np.linalg.norm(d))
        if nd < 1e-9:
            raise InvalidInputError("scraper_edge_dir must have a horizontal component")
        object.__setattr__(self, "scraper_edge_dir", _vec3(d / nd, "scraper_edge_dir"))
        for name in ("scrape_count", "rinse_circles", "squeeze_count", "dab_count"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"{name} must be an integer >= 1, got {v!r}")
        for name in (
            "scrape_press_m",
            "rinse_depth_m",
            "rinse_radius_m",
            "squeeze_depth_m",
            "squeeze_force_n",
            "squeeze_dwell_s",
            "dab_depth_m",
            "dab_dwell_s",
            "dab_lift_m",
            "squeeze_lift_m",
            "transit_height_m",
            "transit_speed_mps",
        ):
            positive(getattr(self, name), name)
        if self.transit_speed_mps > aspi.CONFIG_MAX["approach_speed_mps"]:
            raise InvalidInputError(
                f"transit_speed_mps must be <= {aspi.CONFIG_MAX['approach_speed_mps']} m/s, "
                f"got {self.transit_speed_mps}"
            )
        positive(self.scrape_overtravel_m, "scrape_overtravel_m", allow_zero=True)
        positive(self.wipe_margin_m, "wipe_margin_m", allow_zero=True)
        in_range(self.wipe_overlap, "wipe_overlap", 0.0, 0.9)
        _axis_yaw(self.wipe_yaw_rad, "wipe_yaw_rad")
        for name in ("dab_lift_m", "squeeze_lift_m"):
            if getattr(self, name) >= self.transit_height_m:
                raise InvalidInputError(
                    f"{name} ({getattr(self, name)}) must be below transit_height_m "
                    f"({self.transit_height_m})"
                )


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------
def _cfgs(stations: StationConfig | None, aspi_config: aspi.ASPIConfig | None):
    st = StationConfig() if stations is None else stations
    if not isinstance(st, StationConfig):
        raise InvalidTypeError(f"stations must be a StationConfig, got {type(st).__name__}")
    cfg = aspi.ASPIConfig() if aspi_config is None else aspi_config
    if not isinstance(cfg, aspi.ASPIConfig):
        raise InvalidTypeError(f"aspi_config must be an ASPIConfig, got {type(cfg).__name__}")
    return st, cfg


def _unused_site(T_base_cap: np.ndarray | None) -> None:
    """Station primitives ignore the capture pose, but still refuse a malformed one."""
    if T_base_cap is not None:
        as_transform(T_base_cap, "T_base_cap")


def _down(yaw_rad: float, x_axis: np.ndarray | None = None) -> np.ndarray:
    """Tool pointing down (z = base -z) with its x axis at ``yaw_rad`` from base x."""
    if x_axis is None:
        x_axis = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack((x_axis, np.cross(z, x_axis), z))


def _moves(points: list[np.ndarray], R: np.ndarray, speeds: list[float], cfg) -> PoseTrajectory:
    """A chain of straight rest-to-rest moves through ``points`` at a fixed orientation."""
    parts = [
        aspi.straight_segment(a, b, R, v_max_mps=v, config=cfg)
        for a, b, v in zip(points[:-1], points[1:], speeds, strict=True)
    ]
    return aspi.concatenate(parts)


def _press_cycle(
    site: np.ndarray,
    R: np.ndarray,
    count: int,
    depth_m: float,
    dwell_s: float,
    lift_m: float,
    st: StationConfig,
    cfg: aspi.ASPIConfig,
) -> PoseTrajectory:
    """Down from transit height, ``count`` presses to ``depth_m`` with dwell, back up.

    Moves are along the tool z axis (``R[:, 2]``, into the surface).
    """
    z = R[:, 2]
    top = site - st.transit_height_m * z
    low = site + depth_m * z
    lifted = site - lift_m * z
    parts = [aspi.straight_segment(top, lifted, R, v_max_mps=st.transit_speed_mps, config=cfg)]
    for i in range(count):
        parts.append(aspi.straight_segment(lifted, low, R, config=cfg))
        parts.append(aspi.hold(low, R, dwell_s, cfg.rate_hz))
        nxt = lifted if i < count - 1 else top
        v = cfg.approach_speed_mps if i < count - 1 else st.transit_speed_mps
        parts.append(aspi.straight_segment(low, nxt, R, v_max_mps=v, config=cfg))
    return aspi.concatenate(parts)


# ---------------------------------------------------------------------------------------
# primitives
# ---------------------------------------------------------------------------------------
def dab(
    pile_xy_m: np.ndarray | tuple[float, float],
    T_base_cap: np.ndarray,
    surface: Surface | None = None,
    *,
    yaw_rad: float = 0.0,
    stations: StationConfig | None = None,
    aspi_config: aspi.ASPIConfig | None = None,
) -> Primitive:
    """Dab the sponge onto the gathered pile at capture-plane ``pile_xy_m`` [m].

    The site pose comes from ASPI's PointInSurface / GetSurfaceNormal / GeneratePose
    (``aspi.poses_from_actions``), so on a curved surface the dabs run along the normal.
    ``trajectory`` is one dab (the site pose held ``dab_dwell_s``), ``contact`` holds all
    ``dab_count`` of them and ``motion`` the position-level press cycle.
    """
    st, cfg = _cfgs(stations, aspi_config)
    xy = as_array(pile_xy_m, "pile_xy_m", shape=(2,))
    yaw = in_range(yaw_rad, "yaw_rad", -math.pi, math.pi)
    T = as_transform(T_base_cap, "T_base_cap")
    P = aspi.poses_from_actions(np.array([[xy[0], xy[1], yaw]]), T, surface)[0]
    site, R = P[:3, 3], P[:3, :3]
    motion = _press_cycle(
        site, R, st.dab_count, st.dab_depth_m, st.dab_dwell_s, st.dab_lift_m, st, cfg
    )
    one = aspi.hold(site, R, st.dab_dwell_s, cfg.rate_hz)
    contact = (one,) * st.dab_count
    params = {
        "pile_xy_m": (float(xy[0]), float(xy[1])),
        "yaw_rad": yaw,
        "site_m": site.tolist(),
        "count": st.dab_count,
        "depth_m": st.dab_depth_m,
        "dwell_s": st.dab_dwell_s,
    }
    return Primitive("dab", one, params, contact, motion)


def scrape(
    T_base_cap: np.ndarray | None = None,
    surface: Surface | None = None,
    *,
    stations: StationConfig | None = None,
    aspi_config: aspi.ASPIConfig | None = None,
    sponge: SpongeSize = SPONGE,
) -> Primitive:
    """Drag the sponge face across the fixed scraper edge ``scrape_count`` times.

    The sponge's long axis lies along the edge; every drag crosses the edge
    perpendicularly from ``width/2 + overtravel`` on one side to as far on the other,
    with the face ``scrape_press_m`` below the edge top (position level).  The contact
    trajectories are the drags on the edge-top plane.  ``T_base_cap`` and ``surface`` are
    accepted for a uniform primitive signature and not used (the edge is a fixed station).
    """
    st, cfg = _cfgs(stations, aspi_config)
    _unused_site(T_base_cap)
    e = st.scraper_edge_dir
    R = _down(0.0, x_axis=e)
    across = np.cross(np.array([0.0, 0.0, 1.0]), e)  # horizontal, perpendicular to the edge
    half = sponge.width_m / 2.0 + st.scrape_overtravel_m
    top = st.scraper_edge_m
    a_on, b_on = top - half * across, top + half * across  # on the edge-top plane
    down = np.array([0.0, 0.0, -st.scrape_press_m])
    up = np.array([0.0, 0.0, st.transit_height_m])
    pts, speeds = [a_on + up], []
    for _ in range(st.scrape_count):
        pts += [a_on + down, b_on + down, b_on + up, a_on + up]
        speeds += [cfg.approach_speed_mps, cfg.v_max_mps, cfg.approach_speed_mps]
        speeds += [st.transit_speed_mps]
    traj = _moves(pts, R, speeds, cfg)
    drag = aspi.straight_segment(a_on, b_on, R, v_max_mps=cfg.v_max_mps, config=cfg)
    params = {
        "edge_m": top.tolist(),
        "edge_dir": e.tolist(),
        "count": st.scrape_count,
        "drag_m": 2.0 * half,
        "press_m": st.scrape_press_m,
    }
    return Primitive("scrape", traj, params, (drag,) * st.scrape_count)


def rinse(
    T_base_cap: np.ndarray | None = None,
    surface: Surface | None = None,
    *,
    stations: StationConfig | None = None,
    aspi_config: aspi.ASPIConfig | None = None,
) -> Primitive:
    """Dip the sponge ``rinse_depth_m`` under the rinse water and swirl ``rinse_circles``.

    No contact with a solid: position control only (``contact`` is empty).
    ``T_base_cap`` and ``surface`` are accepted for a uniform signature and not used.
    """
    st, cfg = _cfgs(stations, aspi_config)
    _unused_site(T_base_cap)
    R = _down(0.0)
    c = st.rinse_water_surface_m
    low = c - np.array([0.0, 0.0, st.rinse_depth_m])
    top = c + np.array([0.0, 0.0, st.transit_height_m])
    r = st.rinse_radius_m
    start = low + np.array([r, 0.0, 0.0])
    dip = _moves([top, low, start], R, [st.transit_speed_mps, cfg.approach_speed_mps], cfg)
    # swirl: circles at constant speed v = v_max with smooth start/stop over the angle
    phi_total = 2.0 * math.pi * st.rinse_circles
    prof = aspi.TrapezoidProfile(r * phi_total, cfg.v_max_mps, cfg.a_max_mps2)
    t = aspi.sample_times(prof.duration, cfg.rate_hz)
    s, sdot = prof(t)
    phi = s / r
    pos = low + r * np.column_stack((np.cos(phi), np.sin(phi), np.zeros_like(phi)))
    vel = sdot[:, None] * np.column_stack((-np.sin(phi), np.cos(phi), np.zeros_like(phi)))
    q = np.repeat(matrix_to_quat(R[None]), t.size, axis=0)
    swirl = PoseTrajectory(t, pos, q, vel)
    out = _moves([start, low, top], R, [cfg.approach_speed_mps, st.transit_speed_mps], cfg)
    traj = aspi.concatenate([dip, swirl, out])
    params = {
        "water_surface_m": c.tolist(),
        "depth_m": st.rinse_depth_m,
        "circles": st.rinse_circles,
        "radius_m": r,
    }
    return Primitive("rinse", traj, params, ())


def squeeze(
    T_base_cap: np.ndarray | None = None,
    surface: Surface | None = None,
    *,
    stations: StationConfig | None = None,
    aspi_config: aspi.ASPIConfig | None = None,
) -> Primitive:
    """Press the sponge onto the squeeze plate ``squeeze_count`` times (wring it out).

    ``params["force_n"]`` is the set-point for the contact holds (higher than wiping).
    ``T_base_cap`` and ``surface`` are accepted for a uniform signature and not used.
    """
    st, cfg = _cfgs(stations, aspi_config)
    _unused_site(T_base_cap)
    R = _down(0.0)
    plate = st.squeeze_plate_m
    traj = _press_cycle(
        plate,
        R,
        st.squeeze_count,
        st.squeeze_depth_m,
        st.squeeze_dwell_s,
        st.squeeze_lift_m,
        st,
        cfg,
    )
    contact = tuple(
        aspi.hold(plate, R, st.squeeze_dwell_s, cfg.rate_hz) for _ in range(st.squeeze_count)
    )
    params = {
        "plate_m": plate.tolist(),
        "count": st.squeeze_count,
        "depth_m": st.squeeze_depth_m,
        "force_n": st.squeeze_force_n,
    }
    return Primitive("squeeze", traj, params, contact)


def wipe_path(
    bounds_m: tuple[float, float, float, float],
    *,
    yaw_rad: float = math.pi / 2,
    overlap: float = 0.2,
    margin_m: float = 0.0,
    sponge: SpongeSize = SPONGE,
    corner_radius_m: float = 0.015,
    step_m: float = 0.01,
) -> np.ndarray:
    """(M, 3) capture-plane actions of a full-coverage back-and-forth path over ``bounds_m``.

    Rows run along capture x, joined by connectors along the left/right border; the
    sponge (constant yaw ``yaw_rad``, a multiple of pi/2 so that its sides lie along the
    borders) sweeps its extent across the row direction and rows are spaced by at most
    that extent times ``1 - overlap`` (``overlap`` in [0, 0.9]).  The sponge centre path
    keeps the whole sponge ``margin_m`` inside ``bounds_m``; its 90 degree corners are
    rounded with ``corner_radius_m`` (default 15 mm ~ v^2 / a at ASPI's default limits)
    so the spline stays on the path; rows are added where needed so that neighbouring
    rows overlap by at least twice the rounding radius, which keeps the side borders
    covered at the turns.  All that is left uncovered is a patch within
    ``corner_radius_m`` of the two work-area corners where the first and the last row
    turn.  Points every ``step_m`` (at least 4 per corner).
    """
    b = as_array(bounds_m, "bounds_m", shape=(4,))
    x0, x1, y0, y1 = (float(v) for v in b)
    if not (x0 < x1 and y0 < y1):
        raise InvalidInputError(f"bounds_m must be (x_min, x_max, y_min, y_max), got {bounds_m}")
    yaw_rad = _axis_yaw(yaw_rad, "yaw_rad")
    in_range(overlap, "overlap", 0.0, 0.9)
    positive(margin_m, "margin_m", allow_zero=True)
    positive(corner_radius_m, "corner_radius_m")
    positive(step_m, "step_m")
    c, s = abs(math.cos(yaw_rad)), abs(math.sin(yaw_rad))
    hl, hw = sponge.length_m / 2.0, sponge.width_m / 2.0
    half_x = hl * c + hw * s  # sponge half extent along capture x
    half_y = hl * s + hw * c  # ... along capture y (half the swept width of a row)
    xa, xb = x0 + margin_m + half_x, x1 - margin_m - half_x
    ya, yb = y0 + margin_m + half_y, y1 - margin_m - half_y
    if xb - xa < 2 * corner_radius_m or yb < ya:
        raise InvalidInputError(
            f"bounds_m {bounds_m} are too small for the sponge with margin {margin_m} m"
        )
    n_rows = max(2, math.ceil((yb - ya) / (2.0 * half_y * (1.0 - overlap)) - 1e-9) + 1)
    while True:  # a turn pulls the face off the side border by up to rho: rows that
        # overlap by at least 2 rho keep the border covered between the turns
        ys = np.linspace(ya, yb, n_rows)
        rho = min(corner_radius_m, (ys[1] - ys[0]) / 2.0)
        if ys[1] - ys[0] + 2.0 * rho <= 2.0 * half_y + 1e-12:
            break
        n_rows += 1
    # corner polyline: (xa, y0) -> (xb, y0) -> (xb, y1) -> (xa, y1) -> (xa, y2) ...
    verts = []
    for i, y in enumerate(ys):
        ends = (xa, xb) if i % 2 == 0 else (xb, xa)
        verts += [(ends[0], y), (ends[1], y)]
    V = np.array(verts)
    pts = [V[:1]]
    for k in range(1, len(V)):
        a, b = V[k - 1], V[k]
        d = (b - a) / np.linalg.norm(b - a)
        start = a + (rho * d if k > 1 else 0.0)
        end = b - (rho * d if k < len(V) - 1 else 0.0)
        n = max(2, math.ceil(np.linalg.norm(end - start) / step_m) + 1)
        seg = start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)
        pts.append(seg[1:] if np.allclose(seg[0], pts[-1][-1]) else seg)
        if k < len(V) - 1:  # fillet the corner at b
            d_out = (V[k + 1] - b) / np.linalg.norm(V[k + 1] - b)
            centre = end + rho * d_out
            m = max(4, math.ceil(0.5 * math.pi * rho / step_m))
            phi = np.linspace(0.0, 0.5 * math.pi, m + 1)[1:, None]
            pts.append(centre + rho * (-d_out * np.cos(phi) + d * np.sin(phi)))
    xy = np.vstack(pts)
    return np.column_stack((xy, np.full(xy.shape[0], yaw_rad)))


def final_wipe(
    T_base_cap: np.ndarray,
    frame: CaptureFrame,
    surface: Surface | None = None,
    *,
    stations: StationConfig | None = None,
    aspi_config: aspi.ASPIConfig | None = None,
    sponge: SpongeSize = SPONGE,
) -> Primitive:
    """Full-coverage wipe of the work area ``frame.bounds_m`` (the paper's yellow path).

    The back-and-forth path (:func:`wipe_path`) goes through ASPI on ``surface``;
    ``trajectory`` is that ASPI output (a contact trajectory), ``motion`` adds the approach
    and retract along the normal (``transit_height_m``).
    """
    st, cfg = _cfgs(stations, aspi_config)
    if not isinstance(frame, CaptureFrame):
        raise InvalidTypeError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
    T = as_transform(T_base_cap, "T_base_cap")
    actions = wipe_path(
        frame.bounds_m,
        yaw_rad=st.wipe_yaw_rad,
        overlap=st.wipe_overlap,
        margin_m=st.wipe_margin_m,
        sponge=sponge,
    )
    stroke = Stroke(actions, frame.bounds_m)
    contact = aspi.interpolate(stroke, T, surface, cfg)
    R0, R1 = contact.rotation_matrices()[[0, -1]]
    p0, p1 = contact.positions[0], contact.positions[-1]
    h = st.transit_height_m
    approach = aspi.straight_segment(p0 - h * R0[:, 2], p0, R0, config=cfg)
    retract = aspi.straight_segment(p1, p1 - h * R1[:, 2], R1, config=cfg)
    motion = aspi.concatenate([approach, contact, retract])
    params = {
        "bounds_m": tuple(float(b) for b in frame.bounds_m),
        "yaw_rad": st.wipe_yaw_rad,
        "rows": int(np.sum(np.unique(actions[:, 1], return_counts=True)[1] >= 3)),
        "path_length_m": stroke.length_m,
        "overlap": st.wipe_overlap,
    }
    return Primitive("final_wipe", contact, params, (contact,), motion)


def post_processing_sequence(
    pile_xy_m: np.ndarray | tuple[float, float],
    T_base_cap: np.ndarray,
    frame: CaptureFrame,
    surface: Surface | None = None,
    *,
    stations: StationConfig | None = None,
    aspi_config: aspi.ASPIConfig | None = None,
) -> list[Primitive]:
    """The paper's post-processing phase: dab, scrape, rinse, squeeze, final wipe."""
    kw = {"stations": stations, "aspi_config": aspi_config}
    return [
        dab(pile_xy_m, T_base_cap, surface, **kw),
        scrape(T_base_cap, surface, **kw),
        rinse(T_base_cap, surface, **kw),
        squeeze(T_base_cap, surface, **kw),
        final_wipe(T_base_cap, frame, surface, **kw),
    ]


__all__ = [
    "KINDS",
    "SEQUENCE",
    "Primitive",
    "StationConfig",
    "dab",
    "final_wipe",
    "post_processing_sequence",
    "rinse",
    "scrape",
    "squeeze",
    "wipe_path",
]
