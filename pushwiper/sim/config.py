"""``SimConfig``: every knob of the stain proxy, with units and documented defaults.

Imports nothing heavy.  Times are *simulated* seconds.  The time-accounting defaults
are set so that one Push-Wiper cycle (capture + plan, approach, a ~4 s push, retract,
scrape) takes about 12 s, i.e. the paper's ~130 s per trial for 8-12 strokes with a
scrape after each.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pushwiper._validate import MAX_SHAPE_PX, count, hw_shape, in_range, positive
from pushwiper.errors import InvalidInputError, InvalidTypeError
from pushwiper.frames import DEFAULT_IMAGE_SHAPE, DEFAULT_WORK_AREA_M, CaptureFrame
from pushwiper.stop_rule import Q_TH_PX, Q_TH_SHAPE
from pushwiper.stroke import SPONGE, SpongeSize

#: SimConfig's simulated durations [s] of the robot's own motions (each >= 0).
TIMING_FIELDS = (
    "approach_retract_s",
    "scrape_time_s",
    "capture_plan_time_s",
    "dab_time_s",
    "rinse_time_s",
    "squeeze_time_s",
)


@dataclass(frozen=True)
class SimConfig:
    """Configuration of :class:`pushwiper.sim.StainEnv`.

    Geometry:
        image_shape: (H, W) of the scoring mask [px] (default 480 x 640).
        work_area_m: (width along capture x, height along capture y) [m] seen by the
            capture camera; material cannot leave it (soft walls at its border).
        sponge: sponge face size (0.11 x 0.07 m; tool x = long side).
        layout_border_m: generated layouts keep every stain pixel at least this far
            inside the work area [m] (default: one sponge width, so the sponge can be
            lowered on clean table behind any stain from every side).  User masks are
            used as given.

    Discretisation:
        physics_dt_s: physics step [s] (the 100 Hz path is resampled at this step;
            0.02 s moves a 0.06 m/s sponge by 1.2 mm, under a film cell).
        solver_iterations: pymunk solver iterations per step.
        collision_slop_m: allowed penetration [m] (pymunk's default 0.1 is in metres here!).
        sleep_time_s: a blob at rest this long sleeps (no solver cost) until touched.
        blob_cell_px: side of the square layout patch one blob stands for [px].
        film_cell_px: side of a film-grid cell [px] (2 px = 1.6 mm at the default scale).
        film_visible_m: film thickness [m] above which a film cell shows as stain.
        collision_radius_factor: pymunk circle radius / footprint radius of a blob (< 1
            so freshly laid blobs do not overlap).
        min_blob_volume_m3: a blob smaller than this dissolves into the film cell under it.
        wall_margin_m: blob footprints are kept this far inside the work area (soft wall).
        material_tick_m: sponge travel [m] (corner travel of rotations included) between
            two applications of the material rules (film, pick-up, smear, coalescence).
        bow_zone_m: depth [m] in front of the leading edge within which blobs compressed
            together coalesce.

    Sponge pores and contact (pushwiper.sim.contact; docs/sim.md "Contact laws"):
        sponge_height_m: thickness of the sponge block [m]: the pores end there and a
            vertical side face is this tall (a kitchen sponge: 2-3 cm).
        sponge_porosity: open pore volume fraction (cellulose/PU kitchen sponges 0.85-0.95).
        sponge_pore_radius_m: mean pore radius [m] (kitchen sponges: 0.1-0.5 mm pores).
        sponge_permeability_m2: Darcy permeability [m^2] (bundle of tortuous tubes:
            phi r_p^2 / (8 tau) with tau ~3 gives 1.5e-9 m^2 for 0.2 mm pores).
        press_force_n: normal force of the pressed sponge [N] (the controller's 20 N);
            the pore-filling pressure is this over the face area.
        press_settle_s: contact time [s] of material under the face when the sponge is
            lowered onto it (half of the approach/retract time).
        face_carry: paste touching the side faces at lift-off leaves with the sponge
            (the law of pushwiper.sim.contact; False only for sensitivity studies).
        face_contact_m: a blob footprint within this distance of a face touches it [m].

    Episode:
        q_th_px: stop gathering when fewer stain pixels remain (paper: 100), counted on
            a map of ``q_th_shape``.
        q_th_shape: (H, W) of the map the stop rule counts on (default (96, 96), the
            policy's observation map: the paper's CS of 86-94 with < 100 px left imply
            ~700-1,700 stain px at the start, a low-resolution count); None counts on
            the full ``image_shape``.
        scrape_after_step: ``step()`` scrapes the sponge after the push (paper protocol).
        time_budget_s: ``step()`` reports ``truncated`` once sim time reaches it (None: never).

    Time accounting [simulated s]:
        approach_retract_s: lowering onto and lifting off the surface, per pressed path.
        scrape_time_s: one sponge scrape.
        capture_plan_time_s: moving to p_cap, capturing and planning, per ``step()``.
        dab_time_s, rinse_time_s, squeeze_time_s: post-processing primitives.
    """

    image_shape: tuple[int, int] = DEFAULT_IMAGE_SHAPE
    work_area_m: tuple[float, float] = DEFAULT_WORK_AREA_M
    sponge: SpongeSize = field(default_factory=lambda: SPONGE)
    layout_border_m: float | None = None

    physics_dt_s: float = 0.02
    solver_iterations: int = 6
    collision_slop_m: float = 1e-4
    sleep_time_s: float = 0.1
    blob_cell_px: int = 8
    film_cell_px: int = 2
    film_visible_m: float = 20e-6
    collision_radius_factor: float = 0.85
    min_blob_volume_m3: float = 2e-9
    wall_margin_m: float = 0.002
    material_tick_m: float = 0.008
    bow_zone_m: float = 0.02

    sponge_height_m: float = 0.025
    sponge_porosity: float = 0.9
    sponge_pore_radius_m: float = 2e-4
    sponge_permeability_m2: float = 1.5e-9
    press_force_n: float = 20.0
    press_settle_s: float = 1.0
    face_carry: bool = True
    face_contact_m: float = 1e-3

    q_th_px: int = Q_TH_PX
    q_th_shape: tuple[int, int] | None = Q_TH_SHAPE
    scrape_after_step: bool = True
    time_budget_s: float | None = None

    approach_retract_s: float = 2.0
    scrape_time_s: float = 5.0
    capture_plan_time_s: float = 2.0
    dab_time_s: float = 3.0
    rinse_time_s: float = 8.0
    squeeze_time_s: float = 4.0

    def __post_init__(self) -> None:
        shape = hw_shape(self.image_shape, "image_shape")
        if min(shape) < 8:
            raise InvalidInputError(
                f"image_shape must be two integers >= 8 (H, W), got {self.image_shape}"
            )
        object.__setattr__(self, "image_shape", shape)
        if isinstance(self.work_area_m, (str, bytes)) or len(self.work_area_m) != 2:
            raise InvalidInputError(
                f"work_area_m must be (width, height) [m], got {self.work_area_m}"
            )
        positive(self.work_area_m[0], "work_area_m[0]")
        positive(self.work_area_m[1], "work_area_m[1]")
        object.__setattr__(
            self, "work_area_m", (float(self.work_area_m[0]), float(self.work_area_m[1]))
        )
        if not isinstance(self.sponge, SpongeSize):
            raise InvalidTypeError(f"sponge must be a SpongeSize, got {type(self.sponge).__name__}")
        if (
            self.sponge.length_m >= self.work_area_m[0]
            or self.sponge.width_m >= self.work_area_m[1]
        ):
            raise InvalidInputError(
                f"sponge {self.sponge} must be smaller than work_area_m {self.work_area_m}"
            )
        if positive(self.physics_dt_s, "physics_dt_s") > 0.05:
            raise InvalidInputError(f"physics_dt_s must be <= 0.05 s, got {self.physics_dt_s}")
        count(self.solver_iterations, "solver_iterations", 1, 1000)
        for name in ("blob_cell_px", "film_cell_px"):
            count(getattr(self, name), name, 1, min(self.image_shape))
        count(self.q_th_px, "q_th_px", 1, MAX_SHAPE_PX)
        for name in ("blob_cell_px", "film_cell_px"):
            v = getattr(self, name)
            if self.image_shape[0] % v or self.image_shape[1] % v:
                raise InvalidInputError(
                    f"{name} must divide image_shape {self.image_shape}, got {v}"
                )
        positive(self.collision_slop_m, "collision_slop_m")
        if self.collision_slop_m > 1e-3:
            raise InvalidInputError(
                f"collision_slop_m must be <= 1e-3 m (world units are metres), got {self.collision_slop_m}"
            )
        positive(self.film_visible_m, "film_visible_m")
        positive(self.sleep_time_s, "sleep_time_s")
        in_range(self.collision_radius_factor, "collision_radius_factor", 0.3, 1.0)
        positive(self.min_blob_volume_m3, "min_blob_volume_m3")
        positive(self.wall_margin_m, "wall_margin_m", allow_zero=True)
        if not 0 < positive(self.material_tick_m, "material_tick_m") <= 0.02:
            raise InvalidInputError(
                f"material_tick_m must be in (0, 0.02] m, got {self.material_tick_m}"
            )
        if positive(self.bow_zone_m, "bow_zone_m") > 0.1:
            raise InvalidInputError(f"bow_zone_m must be in (0, 0.1] m, got {self.bow_zone_m}")
        if self.time_budget_s is not None:
            positive(self.time_budget_s, "time_budget_s")
        for name in TIMING_FIELDS:
            positive(getattr(self, name), name, allow_zero=True)
        if self.layout_border_m is None:
            object.__setattr__(self, "layout_border_m", float(self.sponge.width_m))
        border = positive(self.layout_border_m, "layout_border_m", allow_zero=True)
        if 2 * border >= min(self.work_area_m) * 0.8:
            raise InvalidInputError(
                f"layout_border_m must leave room for a stain: 2 x {border} m vs work area "
                f"{self.work_area_m} m"
            )
        positive(self.sponge_height_m, "sponge_height_m")
        if not 0 < in_range(self.sponge_porosity, "sponge_porosity", 0.0, 1.0) < 1:
            raise InvalidInputError(
                f"sponge_porosity must be in (0, 1), got {self.sponge_porosity}"
            )
        positive(self.sponge_pore_radius_m, "sponge_pore_radius_m")
        positive(self.sponge_permeability_m2, "sponge_permeability_m2")
        positive(self.press_force_n, "press_force_n")
        positive(self.press_settle_s, "press_settle_s", allow_zero=True)
        positive(self.face_contact_m, "face_contact_m", allow_zero=True)
        if not isinstance(self.face_carry, bool):
            raise InvalidTypeError(
                f"face_carry must be a bool, got {type(self.face_carry).__name__}"
            )
        object.__setattr__(
            self, "q_th_shape", hw_shape(self.q_th_shape, "q_th_shape", allow_none=True)
        )
        if not isinstance(self.scrape_after_step, bool):
            raise InvalidTypeError(
                f"scrape_after_step must be a bool, got {type(self.scrape_after_step).__name__}"
            )

    @property
    def press_pressure_pa(self) -> float:
        """Mean contact pressure of the pressed face [Pa]: ``press_force_n`` / face area."""
        return self.press_force_n / (self.sponge.length_m * self.sponge.width_m)

    @property
    def frame(self) -> CaptureFrame:
        """The proxy camera: orthographic, ``work_area_m`` over ``image_shape``."""
        return CaptureFrame.orthographic(self.image_shape, self.work_area_m)

    @property
    def film_shape(self) -> tuple[int, int]:
        """(rows, cols) of the film grid."""
        return (self.image_shape[0] // self.film_cell_px, self.image_shape[1] // self.film_cell_px)
