"""``StainEnv``: the pymunk stain proxy in the Gymnasium style.

::

    env = StainEnv(SimConfig())
    obs, info = env.reset(seed=0, options={"layout": "complex", "material": "ketchup"})
    obs, reward, terminated, truncated, info = env.step(stroke)   # Stroke or PlanarPath

``obs = {"mask": bool (H, W), "p_cap": (4, 4) T_base_cap}``.  A ``Stroke`` goes through
ASPI on a plane (:meth:`pushwiper.planar.PlanarPath.from_stroke`); a ``PlanarPath``
(capture frame, metres, radians, seconds) is executed as given.  ``step`` = press the
sponge along the path, scrape (``SimConfig.scrape_after_step``), capture + plan
overhead; the reward is the change of the cleaning score [percentage points].

Time is simulated seconds (``env.sim_time_s``, broken down in ``env.time_log``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from pushwiper._validate import hw_shape, positive, seed_value
from pushwiper.errors import InvalidInputError, InvalidTypeError, TrajectoryRefused
from pushwiper.frames import (
    DEFAULT_CAPTURE_HEIGHT_M,
    CaptureFrame,
    as_transform,
    capture_height,
    default_capture_pose,
)
from pushwiper.maskops import _resize
from pushwiper.planar import PlanarPath
from pushwiper.sim.config import SimConfig
from pushwiper.sim.layouts import resolve_layout
from pushwiper.sim.materials import Material, get_material
from pushwiper.stroke import Stroke

#: Largest sponge displacement per physics substep [m] (corner travel included).
MAX_SUBSTEP_M = 0.002
#: Longest path one execute_path simulates [s] (a stroke takes seconds).
MAX_PATH_S = 3600.0


def _view_from(config: SimConfig, height_m: float) -> SimConfig:
    """``config`` as seen from a capture ``height_m`` above the table (``work_area_m``
    scaled by ``height_m / DEFAULT_CAPTURE_HEIGHT_M``); the default height keeps it."""
    import dataclasses

    if height_m == DEFAULT_CAPTURE_HEIGHT_M:
        return config
    k = height_m / DEFAULT_CAPTURE_HEIGHT_M
    wx, wy = config.work_area_m
    return dataclasses.replace(config, work_area_m=(wx * k, wy * k))


class StainEnv:
    """The 2D stain proxy: blobs, film and a pressed sponge in the capture plane."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"]}

    def __init__(self, config: SimConfig | None = None) -> None:
        if config is None:
            config = SimConfig()
        if not isinstance(config, SimConfig):
            raise InvalidTypeError(f"config must be a SimConfig, got {type(config).__name__}")
        self.config = config
        #: the configuration as given; ``config`` is its view from the episode's capture pose
        self.base_config = config
        self.frame: CaptureFrame = config.frame
        self.T_base_cap: np.ndarray = default_capture_pose()
        self.np_random = np.random.default_rng()
        self.world = None
        self.material: Material | None = None
        self.sim_time_s = 0.0
        self.time_log: dict[str, float] = {}
        self.strokes_done = 0
        self.initial_pixels = 0
        self.layout_mask: np.ndarray | None = None
        self.last_stroke: tuple[np.ndarray, np.ndarray] | None = None
        self._recorder: Callable[[np.ndarray], None] | None = None
        self._record_dt = 0.0
        self._next_frame_t = 0.0
        #: simulated time [s] of the frame being recorded (for captions)
        self.frame_time_s = 0.0
        self._pixels = 0

    # ------------------------------------------------------------------ episode --
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict, dict]:
        """Lay a new stain.

        Args:
            seed: seeds ``np_random`` (layout draw); the same seed gives the same episode.
            options: ``{"layout": "simple" | "complex" | "solid" | bool mask | PNG path,
                "material": name or Material, "capture_pose": 4x4 T_base_cap}``
                (defaults: "simple", "ketchup", :func:`~pushwiper.frames.default_capture_pose`).
                A rigid material with a layout kind name gets the five-disk solid layout.
                The capture pose must look straight down at the table (z = 0); its
                height h scales the view like a pinhole camera's: the image covers
                ``work_area_m * h / DEFAULT_CAPTURE_HEIGHT_M`` (``config`` and ``frame``
                become that view, ``base_config`` keeps the one given), so the same
                mask is a larger stain seen from higher up.
        """
        from pushwiper.sim.world import World

        # everything is resolved into locals first and assigned once it all holds, so a
        # refused reset leaves the episode (view, capture pose, world, RNG) as it was
        rng = self.np_random if seed is None else np.random.default_rng(seed_value(seed))
        if options is not None and not isinstance(options, dict):
            raise InvalidTypeError(
                f"options must be a dict (e.g. {{'layout': 'simple'}}) or None, "
                f"got {type(options).__name__}"
            )
        options = dict(options or {})
        unknown = set(options) - {"layout", "material", "capture_pose"}
        if unknown:
            raise InvalidInputError(
                f"unknown reset option(s) {sorted(unknown)}; known: layout, material, capture_pose"
            )
        T_cap = options.get("capture_pose")
        T_cap = default_capture_pose() if T_cap is None else as_transform(T_cap, "capture_pose")
        config = _view_from(self.base_config, capture_height(T_cap, "capture_pose"))
        frame = config.frame
        material = get_material(options.get("material", "ketchup"))
        layout = options.get("layout", "simple")
        if material.rigid and isinstance(layout, str) and layout in ("simple", "complex"):
            layout = "solid"
        border_m = config.layout_border_m
        border_px = (
            math.ceil(border_m / frame.sy - 1e-9),
            math.ceil(border_m / frame.sx - 1e-9),
        )
        mask = resolve_layout(layout, rng, config.image_shape, border_px=border_px)
        if not mask.any():
            raise InvalidInputError("layout holds no stain pixel")
        world = World(config, material, mask)
        self.np_random = rng
        self.config = config
        self.frame = frame
        self.T_base_cap = T_cap.copy()
        self.material = material
        self.layout_mask = mask
        self.world = world
        self.sim_time_s = 0.0
        self.time_log = {}
        self.strokes_done = 0
        self.last_stroke = None
        m = self.world.mask()
        self.initial_pixels = int(m.sum())
        self._pixels = self.initial_pixels
        return self._obs(m), self._info(m)

    def clone(self) -> StainEnv:
        """An independent copy of the whole episode state, for look-ahead planning.

        Copies the world (blobs, film grid, sponge load, ledger, counters; its pymunk
        space rebuilt from the arrays), the RNG state, the clock and time log, and the
        stroke count.  The copy and the original, given the same strokes, give
        bit-identical masks and ledgers; stepping one leaves the other untouched.
        Cloning rebuilds the *original's* pymunk space too (:meth:`World.clone`: no
        contact cache, velocity or sleep timer carries over), so an episode that is
        cloned between strokes (the look-ahead teacher's) steps slightly differently
        from the same strokes replayed without cloning (CS within about 3 points in
        one measurement; docs/sim.md).  A recording sink is not copied.  Costs well under
        one stroke (benchmarks/bench_sim.py).
        """
        import copy

        self._require()
        new = object.__new__(StainEnv)
        new.__dict__.update(self.__dict__)
        new.world = self.world.clone()
        new.np_random = copy.deepcopy(self.np_random)
        new.T_base_cap = self.T_base_cap.copy()
        new.time_log = dict(self.time_log)
        new.last_stroke = (
            None
            if self.last_stroke is None
            else (self.last_stroke[0].copy(), self.last_stroke[1].copy())
        )
        new._recorder = None
        return new

    def _require(self) -> None:
        if self.world is None:
            raise InvalidInputError("call reset() before using the environment")

    def add_time(self, seconds: float, reason: str) -> None:
        """Account ``seconds`` of simulated time under ``reason``."""
        seconds = positive(seconds, "seconds", allow_zero=True)
        self.sim_time_s += float(seconds)
        self.time_log[reason] = self.time_log.get(reason, 0.0) + float(seconds)

    # ------------------------------------------------------------- observations --
    def mask(self, shape: tuple[int, int] | None = None) -> np.ndarray:
        """Current stain mask, bool (H, W); ``shape`` (H, W) resamples it with the library's
        one rule (:func:`pushwiper.maskops.resize_mask`: a cell is stain when more than
        half of it is)."""
        self._require()
        m = self.world.mask()
        return m if shape is None else _resize(m, hw_shape(shape))

    def observation(self):
        """The current view as a :class:`pushwiper.executor.Observation`."""
        from pushwiper.executor import Observation

        return Observation(self.mask(), self.T_base_cap.copy(), self.frame, self.sim_time_s)

    def _obs(self, m: np.ndarray) -> dict:
        return {"mask": m, "p_cap": self.T_base_cap.copy()}

    def _info(self, m: np.ndarray) -> dict:
        from pushwiper.mask import DetectorConfig
        from pushwiper.objective import _components, _diameter

        n = int(m.sum())
        return {
            "stain_pixels": n,
            "stop_pixels": self.stop_pixels(m) if n else 0,
            "diameter_m": float(_diameter(m, self.frame).metres) if n else 0.0,
            # K as the detector counts it: regions under its minimum size are dropped
            "components": int(_components(m, min_area=DetectorConfig.min_area_px)) if n else 0,
            "ledger": self.world.ledger(),
            "sim_time_s": self.sim_time_s,
            "cs": self.cleaning_score(n),
            "material": self.material.name,
        }

    def stop_pixels(self, mask: np.ndarray | None = None) -> int:
        """Stain pixels counted at the stop rule's resolution ``SimConfig.q_th_shape``."""
        from pushwiper.stop_rule import stop_pixels

        self._require()
        return stop_pixels(self.world.mask() if mask is None else mask, self.config.q_th_shape)

    def cleaning_score(self, pixels: int | None = None) -> float:
        """CS = (1 - N_now / N_initial) x 100 on stain pixels (negative when smeared)."""
        self._require()
        n = int(self.world.mask().sum()) if pixels is None else pixels
        return (1.0 - n / self.initial_pixels) * 100.0

    # ------------------------------------------------------------------- acting --
    def step(self, stroke_or_path: Stroke | PlanarPath) -> tuple[dict, float, bool, bool, dict]:
        """Push along a stroke or path, scrape, re-capture.

        Returns ``(obs, reward, terminated, truncated, info)``: reward = CS gain [points];
        terminated = fewer than ``q_th_px`` stain pixels at ``q_th_shape``
        (:meth:`stop_pixels`); truncated = the time budget is
        spent.  ``info["execution"]`` is the :meth:`execute_path` report.
        """
        self._require()
        if isinstance(stroke_or_path, Stroke):
            path = PlanarPath.from_stroke(stroke_or_path)
        elif isinstance(stroke_or_path, PlanarPath):
            path = stroke_or_path
        else:
            raise InvalidTypeError(
                f"stroke_or_path must be a Stroke or a PlanarPath, got {type(stroke_or_path).__name__}"
            )
        report = self.execute_path(path, pressed=True)
        if self.config.scrape_after_step:
            self.scrape()
        self.add_time(self.config.capture_plan_time_s, "capture_plan")
        self.strokes_done += 1
        m = self.world.mask()
        before = self._pixels
        self._pixels = int(m.sum())
        reward = (before - self._pixels) / self.initial_pixels * 100.0
        info = self._info(m)
        terminated = info["stop_pixels"] < self.config.q_th_px  # counted once, in _info
        budget = self.config.time_budget_s
        truncated = budget is not None and self.sim_time_s >= budget
        info["execution"] = report
        return self._obs(m), reward, terminated, truncated, info

    def check_path(self, path: PlanarPath) -> None:
        """Refuse (TrajectoryRefused, before anything moves) a path leaving the work area."""
        x0, x1, y0, y1 = self.frame.bounds_m
        xy = path.xy
        bad = np.nonzero((xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1))[0]
        if bad.size:
            i = int(bad[0])
            raise TrajectoryRefused(
                f"path sample {i} at ({xy[i, 0]:.4f}, {xy[i, 1]:.4f}) m puts the sponge centre "
                f"outside the work area x in [{x0:.3f}, {x1:.3f}], y in [{y0:.3f}, {y1:.3f}] m",
                index=i,
            )

    def execute_path(self, path: PlanarPath, pressed: bool = True) -> dict:
        """Drive the sponge along ``path`` (capture frame), pressed onto the surface or lifted.

        Returns a report: ``duration_s`` (path time), ``steps`` (physics substeps),
        ``start_pose``/``end_pose`` (x, y, yaw) and the volumes [m^3] moved by each rule
        during the path (``picked_m3``, ``smeared_m3``, ``spilled_m3``, ``trail_m3``),
        ``merges``, ``absorbed_blobs``.
        """
        self._require()
        if not isinstance(path, PlanarPath):
            raise InvalidTypeError(f"path must be a PlanarPath, got {type(path).__name__}")
        if path.duration > MAX_PATH_S:
            raise InvalidInputError(
                f"path lasts {path.duration:.4g} s; at most MAX_PATH_S = {MAX_PATH_S} s is simulated"
            )
        self.check_path(path)
        w = self.world
        poses = np.column_stack((path.xy, path.yaw))
        before = dict(w.counters)
        steps = 0
        if pressed:
            dt = self.config.physics_dt_s
            t = path.times - path.times[0]
            n = max(1, math.ceil(t[-1] / dt - 1e-9)) if t[-1] > 0 else 0
            tk = np.linspace(0.0, t[-1], n + 1) if n else np.zeros(1)
            samples = np.column_stack([np.interp(tk, t, poses[:, k]) for k in range(3)])
            w.place_sponge(*samples[0])
            self._maybe_record(force=True)
            travel = (
                np.hypot(*np.diff(samples[:, :2], axis=0).T)
                + np.abs(np.diff(samples[:, 2])) * w.half_l
            )
            nsub = np.maximum(1, np.ceil(travel / MAX_SUBSTEP_M)).astype(np.int64)
            # substep targets: interval k split into nsub[k] equal parts
            k_of = np.repeat(np.arange(nsub.size), nsub)
            frac = (np.arange(k_of.size) - np.repeat(np.cumsum(nsub) - nsub, nsub) + 1) / nsub[k_of]
            targets = samples[k_of] + (samples[k_of + 1] - samples[k_of]) * frac[:, None]
            hs = (np.diff(tk) / nsub)[k_of]
            last_of_interval = np.cumsum(nsub) - 1
            is_last = np.zeros(k_of.size, bool)
            is_last[last_of_interval] = True
            record = self._recorder is not None
            for (x, y, a), h, k, end in zip(
                targets.tolist(), hs.tolist(), k_of.tolist(), is_last.tolist(), strict=True
            ):
                w.step(x, y, a, h)
                steps += 1
                if record and end:
                    self._maybe_record(t_offset=float(tk[k + 1]))
            w.lift_sponge()
            self.add_time(path.duration, "push")
            self.add_time(self.config.approach_retract_s, "approach_retract")
        else:
            self.add_time(path.duration, "transit")
        self.last_stroke = (poses[0].copy(), poses[-1].copy())
        report = {
            "duration_s": path.duration,
            "steps": steps,
            "pressed": bool(pressed),
            "start_pose": poses[0].copy(),
            "end_pose": poses[-1].copy(),
        }
        for key, value in w.counters.items():
            report[key] = value - before[key]
        self._maybe_record(force=True)
        return report

    def scrape(self) -> float:
        """Scrape the sponge: ``scrape_efficiency`` of its load goes to "removed" [m^3 returned]."""
        self._require()
        self.add_time(self.config.scrape_time_s, "scrape")
        return self.world.unload(self.material.scrape_efficiency)

    def rinse(self) -> float:
        """Rinse the sponge in water: all of its load goes to "removed"."""
        self._require()
        self.add_time(self.config.rinse_time_s, "rinse")
        return self.world.unload(1.0)

    def squeeze(self) -> float:
        """Squeeze the sponge: 90 % of the (absorbed) load goes to "removed"."""
        self._require()
        self.add_time(self.config.squeeze_time_s, "squeeze")
        return self.world.unload(0.9)

    def dab(self, x: float, y: float, yaw: float = 0.0) -> float:
        """Press the sponge at (x, y) [m], yaw [rad] and lift it: material under the face is
        absorbed up to capacity (pile material first).  Returns the volume lifted [m^3]."""
        self._require()
        for name, v in (("x", x), ("y", y), ("yaw", yaw)):
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float, np.integer, np.floating))
                or not math.isfinite(v)
            ):
                raise InvalidInputError(f"{name} must be a finite number, got {v!r}")
        self.check_path(PlanarPath(np.zeros(1), np.array([[x, y]]), np.array([yaw])))
        self.add_time(self.config.dab_time_s, "dab")
        lifted = self.world.dab(float(x), float(y), float(yaw))
        self.last_stroke = (np.array([x, y, yaw]), np.array([x, y, yaw]))
        return lifted

    # ---------------------------------------------------------------- rendering --
    def render(self) -> np.ndarray:
        """RGB uint8 (H, W, 3) camera image: table, film, blobs, the last stroke's sponge
        (blue rectangle at its start, green at its end) and the sponge if pressed."""
        from pushwiper.sim.render import render_frame

        self._require()
        return render_frame(self)

    def start_recording(self, sink: Callable[[np.ndarray], None], fps: float = 10.0) -> None:
        """Call ``sink(render())`` every 1/fps simulated seconds while paths execute."""
        fps = positive(fps, "fps")  # NaN never recorded again, a string raised TypeError
        if not callable(sink):
            raise InvalidTypeError(f"sink must be callable, got {type(sink).__name__}")
        self._recorder = sink
        self._record_dt = 1.0 / fps
        self._next_frame_t = self.sim_time_s

    def stop_recording(self) -> None:
        self._recorder = None

    def _maybe_record(self, t_offset: float = 0.0, force: bool = False) -> None:
        if self._recorder is None:
            return
        now = self.sim_time_s + t_offset
        if force or now >= self._next_frame_t:
            self.frame_time_s = now
            self._recorder(self.render())
            self._next_frame_t = now + self._record_dt
