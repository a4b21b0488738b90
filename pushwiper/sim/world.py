"""The physical world of the stain proxy: pymunk blobs, a kinematic sponge, a film grid.

Length (~1,110 lines), one module: the rules below act on one state (the pymunk space,
the blobs, the film grid, the sponge's pore and face loads) within one step, and the
mass ledger (rule 6) must balance across all of them; splitting the rules into modules
would pass that state around and hide where the ledger is kept.  The contact laws and
the film operations already live in :mod:`pushwiper.sim.contact` and
:mod:`pushwiper.sim.film`.

All coordinates are metres in the capture frame (x along image columns, y along rows).
Volumes are m^3.  The rules (docs/sim.md, DESIGN.md "The stain proxy"):

1. The kinematic sponge pushes dynamic blob bodies with its edges; velocities are reset
   every step (``space.damping = 0``), so motion is quasi-static.
2. A blob of volume V has footprint area ``coef * V^(2/3)``; ``coef`` is set so a fresh
   blob covers exactly its layout patch (which it renders until it is touched).  Blobs
   compressed together in front of the moving sponge coalesce (volume conserved).
3. A blob dragged a distance ds deposits ``film_deposit_m * width * ds`` of film.
4. The sponge absorbs film under its face up to its capacity and a loaded skin
   re-deposits film behind its trailing edge (smear).  Blobs whose centre gets under
   the face enter the pores as far as Darcy flow of a Bingham paste carries them in the
   contact time (:mod:`pushwiper.sim.contact`); the rest is squeezed out behind the
   sponge.  The capacity is the open pore volume down to the depth the press can push
   the paste, ``phi x min(P r_p / (2 tau_y), sponge height) x face area``.
5. Bow-wave volume above what the leading edge holds spills under the leading edge as
   film (which the face then picks up, capacity permitting, or leaves behind).
5b. Lift-off: the part of every blob touching a side face that lies within the layer a
   vertical face holds, ``tau_y / (rho g)``, leaves with the sponge on its faces, and the
   film under the face splits half and half; the scrape removes it with the pore load.
6. Mass ledger: blobs + film + sponge load (pores + faces) + removed = initial, exactly
   (float rounding).
7. Blob centres are kept inside the work area by a soft positional wall (no static wall
   shapes, so a sponge pressing material into the border cannot blow up).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from pushwiper.errors import ExecutionFault
from pushwiper.sim import contact
from pushwiper.sim import film as filmops
from pushwiper.sim.config import SimConfig
from pushwiper.sim.materials import Material

_BLOB = 1
_SPONGE = 2
#: Switch of the direct removal of retired blobs (tests turn it off to compare with
#: pymunk's ``Space.remove``); used only where :func:`_space_internals_ok` holds.
_DIRECT_REMOVE = [True]


def _space_internals_ok(space) -> bool:
    """Whether a pymunk ``Space`` keeps the bookkeeping :meth:`World._kill` and
    :meth:`World._build_space` update directly (pymunk 7.x: ``_bodies``/``_shapes``
    dicts, the ``_bodies_to_check`` set, the ``_locked`` flag); else the public API."""
    return (
        isinstance(getattr(space, "_bodies", None), dict)
        and isinstance(getattr(space, "_shapes", None), dict)
        and isinstance(getattr(space, "_bodies_to_check", None), set)
        and getattr(space, "_locked", None) is False
    )


class World:
    """Blobs + sponge + film for one episode, laid from a bool layout ``mask``.

    State: ``vol``/``coef``/``pos``/``r_fp``/``alive``/``fresh`` per blob slot (numpy),
    ``film`` (volume per cell), ``load`` and ``removed`` [m^3].  The environment drives it
    with :meth:`place_sponge`, :meth:`step` (many times), :meth:`lift_sponge`.
    """

    def __init__(self, config: SimConfig, material: Material, mask: np.ndarray) -> None:
        import pymunk
        import pymunk.batch
        from pymunk._chipmunk import lib

        self._pymunk = pymunk
        self._batch = pymunk.batch
        self._lib = lib
        self.config = config
        self.material = material
        self.frame = config.frame
        x0, x1, y0, y1 = self.frame.bounds_m
        self.bounds = (x0, x1, y0, y1)
        fc = config.film_cell_px
        self.grid = filmops.FilmGrid(
            config.film_shape, x0, y0, self.frame.sx * fc, self.frame.sy * fc
        )
        self.film = np.zeros(self.grid.shape)
        self._xc, self._yc = self.grid.centres()
        self.half_l = config.sponge.length_m / 2.0
        self.half_w = config.sponge.width_m / 2.0
        self.face_area = config.sponge.length_m * config.sponge.width_m
        self._contact_constants()
        self.load = 0.0
        self.face_load = 0.0
        self.removed = 0.0
        self.counters = {
            "merges": 0,
            "squeezed_blobs": 0,
            "spilled_m3": 0.0,
            "smeared_m3": 0.0,
            "picked_m3": 0.0,
            "trail_m3": 0.0,
            "absorbed_m3": 0.0,
            "carried_m3": 0.0,
            "bank_m3": 0.0,
        }

        self.sponge_pressed = False
        self.sponge_pose = np.array([0.0, 0.0, 0.0])
        self._pose_t = (0.0, 0.0, 0.0)
        self._tick_travel = 0.0
        self._tick_time = 0.0
        self._spread_time = 0.0
        self._fc_memo: tuple | None = None
        self._build_blobs(mask)
        self._build_space()
        self.initial = self.total_volume()

    # ------------------------------------------------------------------ construction --
    def _contact_constants(self) -> None:
        """Pore and face constants of the contact laws (pushwiper.sim.contact)."""
        cfg, mat = self.config, self.material
        self.porosity = cfg.sponge_porosity
        if mat.rigid:
            self.darcy_rate = 0.0
            self.yield_depth = 0.0
            self.max_depth = 0.0
            self.face_layer = 0.0
        else:
            p = cfg.press_pressure_pa
            self.darcy_rate = contact.darcy_rate_m2_s(
                p, cfg.sponge_permeability_m2, self.porosity, mat.viscosity_pa_s
            )
            self.yield_depth = contact.yield_depth_m(
                p, cfg.sponge_pore_radius_m, mat.yield_stress_pa
            )
            self.max_depth = min(self.yield_depth, cfg.sponge_height_m)
            self.face_layer = contact.face_layer_m(mat.yield_stress_pa, mat.density_kg_m3)
        #: pore volume the press can fill [m^3]
        self.capacity = self.porosity * self.max_depth * self.face_area
        #: the skin: the outermost pore layer (one pore diameter); a loaded skin smears
        self.skin = min(
            self.capacity, self.porosity * 2.0 * cfg.sponge_pore_radius_m * self.face_area
        )

    def _build_blobs(self, mask: np.ndarray) -> None:
        import cv2

        cfg, mat = self.config, self.material
        px_area = self.frame.pixel_area_m2
        rows, cols = np.nonzero(mask)
        if mat.rigid:
            _, labels = cv2.connectedComponents(mask.view(np.uint8), connectivity=8)
            key = labels[rows, cols].astype(np.int64)
        else:
            c = cfg.blob_cell_px
            key = (rows // c).astype(np.int64) * (mask.shape[1] // c + 1) + cols // c
        uniq, pix_blob, counts = np.unique(key, return_inverse=True, return_counts=True)
        n = uniq.size
        self.n = n
        self.pix_rows, self.pix_cols, self.pix_blob = rows, cols, pix_blob
        cx = np.bincount(pix_blob, weights=cols, minlength=n) / counts
        cy = np.bincount(pix_blob, weights=rows, minlength=n) / counts
        pos = self.frame.pixels_to_metres(np.column_stack((cx, cy)))
        area = counts * px_area
        self.vol = area * mat.layer_thickness_m
        self.coef = area / self.vol ** (2.0 / 3.0)
        self.pos = pos.copy()
        self.pos0 = pos.copy()
        self.alive = np.ones(n, bool)
        self.fresh = np.ones(n, bool)
        r_fp = np.sqrt(area / np.pi)
        self.r_fp = r_fp.copy()
        self._col_factor = 1.0 if mat.rigid else cfg.collision_radius_factor
        r_col = self._col_factor * r_fp
        #: radius the soft wall keeps inside the work area (rigid: the piece's circumradius)
        self.r_wall = np.zeros(n)
        if mat.rigid:
            # a rigid piece collides with its circumcircle plus one pixel, so two pieces
            # pushed together never overlap in the rendered mask (each keeps its area)
            xy = self.frame.pixels_to_metres(np.column_stack((cols, rows)).astype(float))
            d_pix = np.hypot(*(xy - pos[pix_blob]).T)
            r_circ = np.zeros(n)
            np.maximum.at(r_circ, pix_blob, d_pix)
            r_col = r_circ + max(self.frame.sx, self.frame.sy)
            self.r_wall = r_col.copy()
        if n > 1:
            from scipy.spatial import cKDTree

            d, _ = cKDTree(pos).query(pos, k=2)
            r_col = np.minimum(r_col, 0.49 * d[:, 1])
        self.r_col = np.maximum(r_col, 1e-4)

    def _new_space(self):
        cfg = self.config
        space = self._pymunk.Space()
        space.damping = 0.0
        space.iterations = cfg.solver_iterations
        space.collision_slop = cfg.collision_slop_m
        # resting blobs sleep (velocities are zeroed every step, so they idle at once)
        space.sleep_time_threshold = cfg.sleep_time_s
        space.idle_speed_threshold = 1e-4
        return space

    def _build_space(self) -> None:
        """Build the pymunk space from the blob arrays: one new body per alive slot, in
        slot order, plus the (lifted) kinematic sponge.

        The space is a pure function of ``pos``/``vol``/``r_col``/``alive``, so two
        worlds built from the same arrays step bit-identically: what makes
        :meth:`clone` exact.
        """
        pm = self._pymunk
        cfg, mat = self.config, self.material
        space = self._new_space()
        self.space = space
        self._space_ptr = space._space
        self.sponge = pm.Body(body_type=pm.Body.KINEMATIC)
        self.sponge_shape = pm.Poly.create_box(
            self.sponge, (cfg.sponge.length_m, cfg.sponge.width_m)
        )
        self.sponge_shape.friction = mat.friction
        self.sponge_shape.collision_type = _SPONGE
        self.bodies: list = [None] * self.n
        self.shapes: list = [None] * self.n
        slots = np.nonzero(self.alive)[0]
        added = []
        for i, x, y, r, v in zip(
            slots.tolist(),
            self.pos[slots, 0].tolist(),
            self.pos[slots, 1].tolist(),
            self.r_col[slots].tolist(),
            self.vol[slots].tolist(),
            strict=True,
        ):
            b = pm.Body(max(mat.density_kg_m3 * v, 1e-9), float("inf"))
            b.position = (x, y)
            c = pm.Circle(b, r)
            c.friction = mat.friction
            c.elasticity = 0.0
            c.collision_type = _BLOB
            self.bodies[i] = b
            self.shapes[i] = c
            added.append(b)
            added.append(c)
        if added:
            space.add(*added)
        self._direct = _DIRECT_REMOVE[0] and _space_internals_ok(space)
        if self._direct:
            # pymunk re-checks every added body (mass, moment) in the next step(), ~2.5 us
            # each from Python: these were built with mass > 0 and an infinite moment
            space._bodies_to_check.difference_update(added[::2])
        ids = np.array([self.bodies[i].id for i in slots.tolist()], dtype=np.uintp)
        order = np.argsort(ids, kind="stable")
        self._sorted_ids = ids[order]
        self._sorted_slots = slots[order].astype(np.int64)
        self._buf = self._batch.Buffer()
        self._fields = self._batch.BodyFields.BODY_ID | self._batch.BodyFields.POSITION
        self._order_dirty = True
        self._refresh_order()
        #: the space is as _build_space left it (nothing has stepped or moved since)
        self._space_fresh = True

    def clone(self) -> World:
        """An independent copy of the whole world (blobs, film, sponge load, counters).

        Only allowed while the sponge is lifted (between strokes).  The pymunk space of
        the copy *and of the original* is built anew from the blob arrays
        (:meth:`_build_space`: no contact cache, bias velocity or sleep timer carries
        over), so both step bit-identically from here on.  Cloning therefore resets the
        original's solver state, which a world that is never cloned keeps.
        """
        if self.sponge_pressed:
            raise ExecutionFault("clone() needs the sponge lifted", reason="clone_pressed")
        if not self._space_fresh:  # stepped since it was last built
            self._read_positions()
            self._build_space()
        new = object.__new__(World)
        skip = {"space", "_space_ptr", "sponge", "sponge_shape", "bodies", "shapes", "_buf"}
        skip |= {"_fields", "_sorted_ids", "_sorted_slots", "_order", "_order_valid"}
        for key, value in self.__dict__.items():
            if key in skip:
                continue
            if isinstance(value, np.ndarray):
                value = value.copy()
            elif isinstance(value, dict):
                value = dict(value)
            new.__dict__[key] = value
        new._build_space()
        return new

    def _refresh_order(self) -> None:
        """Map the native body order of the space to blob slots (after add/remove)."""
        self._buf.clear()
        self._batch.get_space_bodies(self.space, self._fields, self._buf)
        ids = np.frombuffer(self._buf.int_buf(), dtype=np.uintp)
        if self._sorted_ids.size == 0:  # no blob left (only the sponge, if pressed)
            self._order = np.full(ids.size, -1, np.int64)
            self._order_valid = np.zeros(ids.size, bool)
            return
        k = np.searchsorted(self._sorted_ids, ids)
        k = np.minimum(k, self._sorted_ids.size - 1)
        found = self._sorted_ids[k] == ids
        self._order = np.where(found, self._sorted_slots[k], -1)
        self._order_valid = self._order >= 0

    # ----------------------------------------------------------------------- ledger --
    def footprint_radius(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Footprint radius [m] of blobs: area = coef * V^(2/3)."""
        return np.sqrt(self.coef[idx] * np.maximum(self.vol[idx], 0.0) ** (2.0 / 3.0) / np.pi)

    def total_volume(self) -> float:
        return (
            float(self.vol[self.alive].sum())
            + float(self.film.sum())
            + self.load
            + self.face_load
            + self.removed
        )

    def ledger(self) -> dict[str, float]:
        """Volumes [m^3]: blobs + film + sponge_load (pores + faces) + removed (== initial)."""
        return {
            "blobs": float(self.vol[self.alive].sum()),
            "film": float(self.film.sum()),
            "sponge_load": self.load + self.face_load,
            "removed": self.removed,
            "initial": self.initial,
        }

    # ---------------------------------------------------------------- body helpers --
    def _read_positions(self) -> None:
        """Batch-read all body positions; map them to slots by body id (sleeping bodies
        change pymunk's native order, so the map is rebuilt on every read)."""
        self._refresh_order()
        f = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, 2)
        self.pos[self._order[self._order_valid]] = f[self._order_valid]

    def _kill(self, slots: np.ndarray) -> None:
        """Remove retired blobs (merged or dissolved) from the space.

        Direct path (``self._direct``): the same Chipmunk calls in the same order as
        ``Space.remove(body, shape)`` (body, then shape) and the same updates of pymunk's
        dicts, without its per-object Python dispatch (~3x the C work).  Outside a step
        nothing is left pending for pymunk's ``step()``, so the hot C step stays in use.
        """
        alive = self.alive
        if not self._direct:
            for i in slots.tolist():
                if alive[i]:
                    self.space.remove(self.bodies[i], self.shapes[i])
                    alive[i] = False
            self._order_dirty = True
            return
        space, ptr, lib = self.space, self._space_ptr, self._lib
        bodies, shapes = space._bodies, space._shapes
        to_check = space._bodies_to_check
        setattr_ = object.__setattr__  # (pymunk's typing mixin only forwards to it)
        for i in slots.tolist():
            if alive[i]:
                b, c = self.bodies[i], self.shapes[i]
                setattr_(b, "_space", None)  # Space._remove_body
                to_check.discard(b)
                lib.cpSpaceRemoveBody(ptr, b._body)
                del bodies[b]
                setattr_(c, "_space", None)  # Space._remove_shape
                lib.cpSpaceRemoveShape(ptr, c._shape)
                del shapes[c]
                alive[i] = False

    def _sync_radius(self, slots: np.ndarray) -> None:
        """Resize pymunk circles and masses of changed blobs (only if off by > 2 %)."""
        if slots.size == 0:
            return
        r_new = self._col_factor * self.r_fp[slots]
        r_new = np.maximum(r_new, 1e-4)
        big = np.abs(r_new - self.r_col[slots]) > 0.02 * self.r_col[slots]
        for i, r in zip(slots[big].tolist(), r_new[big].tolist(), strict=True):
            self.shapes[i].unsafe_set_radius(r)
            self.bodies[i].mass = max(self.material.density_kg_m3 * float(self.vol[i]), 1e-9)
            self.r_col[i] = r

    # -------------------------------------------------------------------- sponge --
    def place_sponge(
        self,
        x: float,
        y: float,
        yaw: float,
        *,
        flatten: bool = True,
        contact_s: float | None = None,
    ) -> None:
        """Press the sponge down at (x, y, yaw).

        Blobs whose centre is under the face enter the pores for ``contact_s`` seconds
        (default ``SimConfig.press_settle_s``; Darcy law, capacity permitting); the rest is
        squeezed out past the nearest edge (``flatten``) or stays where it is, smaller
        (a dab).
        """
        self._space_fresh = False
        if not self.sponge_pressed:
            self.space.add(self.sponge, self.sponge_shape)
            self.sponge_pressed = True
            self._order_dirty = True
        self.sponge.position = (x, y)
        self.sponge.angle = yaw
        self.sponge.velocity = (0.0, 0.0)
        self.sponge.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(self.sponge)
        self.sponge_pose = np.array([x, y, yaw], dtype=float)
        self._pose_t = (float(x), float(y), float(yaw))
        t_c = self.config.press_settle_s if contact_s is None else float(contact_s)
        self._under_face(flatten=flatten, contact_s=t_c)
        self._tick_pos = self.pos.copy()
        self._tick_pose = self.sponge_pose.copy()
        self._tick_travel = 0.0
        self._tick_time = 0.0

    def lift_sponge(self) -> None:
        """Finish the pending material update and lift the sponge off the surface.

        Lift-off (rule 5b): paste touching the side faces within the layer a vertical face
        holds leaves with the sponge, and the film under the face splits half and half.
        """
        if self.sponge_pressed:
            self.flush()
            under, side, gap = self._contacts_at_lift()
            self.counters["bank_m3"] += float(self.vol[side].sum())
            if self.config.face_carry:
                self._carry_on_faces(under, side, gap)
            self.space.remove(self.sponge, self.sponge_shape)
            self.sponge_pressed = False
            self._order_dirty = True

    def _face_cells(self, pose, direction: np.ndarray | None):
        """Film cells under the sponge face at ``pose`` (x, y, yaw), moving along ``direction``.

        A pure function of the pose and direction (the grid is fixed): the last result is
        kept, as a tick asks twice (spill, then pick-up/smear).  Callers only read it.
        """
        key = (
            float(pose[0]),
            float(pose[1]),
            float(pose[2]),
            None if direction is None else (float(direction[0]), float(direction[1])),
        )
        memo = self._fc_memo
        if memo is not None and memo[0] == key:
            return memo[1]
        fc = self._face_cells_uncached(pose, direction)
        self._fc_memo = (key, fc)
        return fc

    def _face_cells_uncached(self, pose, direction: np.ndarray | None):
        return filmops.face_cells(
            self.grid,
            self._xc,
            self._yc,
            (pose[0], pose[1]),
            pose[2],
            self.half_l,
            self.half_w,
            direction,
        )

    def _local(self, pts: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = pts[:, 0] - pose[0], pts[:, 1] - pose[1]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return dx * c + dy * s, -dx * s + dy * c

    def _near(self, pose: np.ndarray, margin: float) -> np.ndarray:
        """Alive blob slots within the sponge's circumradius + margin (+ own radius) of its centre."""
        rad = math.hypot(self.half_l, self.half_w) + margin
        d2 = (self.pos[:, 0] - pose[0]) ** 2 + (self.pos[:, 1] - pose[1]) ** 2
        lim = rad + self.r_fp
        return np.nonzero(self.alive & (d2 < lim * lim))[0]

    # ------------------------------------------------------------------ one step --
    def step(self, x: float, y: float, yaw: float, dt: float) -> None:
        """Move the pressed sponge from its pose to (x [m], y [m], yaw [rad]) over ``dt`` [s].

        The pymunk space advances every call; the material rules (film, pick-up, smear,
        coalescence, spill) run once the sponge has travelled ``SimConfig.material_tick_m``
        (distances, not steps, drive them, so the result hardly depends on the step).
        """
        x0, y0, a0 = self._pose_t
        lib = self._lib
        self._space_fresh = False
        body = self.sponge._body
        lib.cpBodySetVelocity(body, ((x - x0) / dt, (y - y0) / dt))
        lib.cpBodySetAngularVelocity(body, (yaw - a0) / dt)
        if self._order_dirty:  # bodies were added/retired: let pymunk do its bookkeeping
            self._order_dirty = False
            self.space.step(dt)
        else:  # hot path: the C step directly (pymunk's wrapper costs ~20 us per call)
            lib.cpSpaceStep(self._space_ptr, dt)
        self._pose_t = (x, y, yaw)
        self._tick_travel += math.hypot(x - x0, y - y0) + abs(yaw - a0) * self.half_l
        self._tick_time += dt
        if self._tick_travel >= self.config.material_tick_m:
            self.tick()

    def flush(self) -> None:
        """Run the pending material update (end of a path)."""
        if self.sponge_pressed and (self._tick_travel > 0 or self._tick_time > 0):
            self.tick()
        self._spread(0.0, force=True)

    def tick(self) -> None:
        """Apply the material rules for the motion since the last tick."""
        self.sponge_pose = np.array(self._pose_t, dtype=float)
        self._read_positions()
        if not np.all(np.isfinite(self.pos[self.alive])):
            raise ExecutionFault("physics produced NaN positions", reason="nan_input")
        self._soft_wall()
        prev = self._tick_pos
        disp = self.pos - prev
        ds = np.hypot(disp[:, 0], disp[:, 1])
        move = self.sponge_pose[:2] - self._tick_pose[:2]
        norm = math.hypot(move[0], move[1])
        direction = move / norm if norm > 1e-6 else None
        ds_sponge = self._tick_travel
        self._drag_film(prev, ds)
        self._spread(self._tick_time)
        self._under_face(
            flatten=True, direction=direction, contact_s=self._pass_time(direction, ds_sponge)
        )
        if direction is not None:
            self._coalesce_and_spill(direction, ds_sponge)
        self._face_film(direction, ds_sponge)
        self._tick_pos = self.pos.copy()
        self._tick_pose = self.sponge_pose.copy()
        self._tick_travel = 0.0
        self._tick_time = 0.0

    def _pass_time(self, direction: np.ndarray | None, ds_sponge: float) -> float:
        """Time [s] a table point spends under the face moving along ``direction``.

        The face's extent along the motion over the sponge speed of the last tick; a
        sponge that did not translate (pure rotation or none) gives the tick's duration.
        """
        if direction is None or ds_sponge <= 0 or self._tick_time <= 0:
            return self._tick_time
        c, s = math.cos(self.sponge_pose[2]), math.sin(self.sponge_pose[2])
        along = 2.0 * (
            self.half_l * abs(direction[0] * c + direction[1] * s)
            + self.half_w * abs(-direction[0] * s + direction[1] * c)
        )
        speed = ds_sponge / self._tick_time
        return along / speed

    def _contacts_at_lift(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Blobs in contact with the pressed sponge: (under the face, touching a side face,
        the side blobs' gap [m] from the face rectangle)."""
        empty = np.zeros(0, np.int64)
        if self.material.rigid:
            return empty, empty, np.zeros(0)
        pose = self.sponge_pose
        idx = self._near(pose, self.config.face_contact_m)
        if idx.size == 0:
            return empty, empty, np.zeros(0)
        lx, ly = self._local(self.pos[idx], pose)
        gap = np.hypot(
            np.maximum(np.abs(lx) - self.half_l, 0.0),
            np.maximum(np.abs(ly) - self.half_w, 0.0),
        )
        touching = (gap > 0) & (gap < self.r_fp[idx] + self.config.face_contact_m)
        return idx[gap <= 0], idx[touching], gap[touching]

    def _carry_on_faces(self, under: np.ndarray, side: np.ndarray, gap: np.ndarray) -> None:
        """Rule 5b at lift-off: the face layer of the touching bank (``side``) leaves with
        the sponge, and the paste (``under``) and film left under the face split half and
        half (FILM_SPLIT)."""
        if self.material.rigid:
            return
        pose = self.sponge_pose
        carried = 0.0
        if under.size:  # paste left under the face (a dab): the layer splits
            dv = self.vol[under] * contact.FILM_SPLIT
            self.vol[under] -= dv
            carried += float(dv.sum())
            self.fresh[under] = False
        if side.size and self.face_layer > 0:
            v = self.vol[side]
            area = self.coef[side] * np.maximum(v, 1e-300) ** (2.0 / 3.0)
            frac = contact.face_carry_fraction(
                self.r_fp[side],
                gap,
                v / area,
                layer_m=self.face_layer,
                face_height_m=self.config.sponge_height_m,
            )
            dv = v * frac
            self.vol[side] = v - dv
            carried += float(dv.sum())
            self.fresh[side[dv > 0]] = False
        self._changed(np.concatenate((under, side)))
        fc = self._face_cells(pose, None)
        if fc.rows.size:
            under_film = self.film[fc.rows, fc.cols]
            split = under_film * contact.FILM_SPLIT
            self.film[fc.rows, fc.cols] = under_film - split
            carried += float(split.sum())
        self.face_load += carried
        self.counters["carried_m3"] += carried

    def _wall_clamp(self) -> tuple[np.ndarray, np.ndarray]:
        x0, x1, y0, y1 = self.bounds
        m = self.config.wall_margin_m
        r = np.minimum(np.maximum(self.r_fp, self.r_wall), min(x1 - x0, y1 - y0) / 2 - m)
        cx = np.minimum(np.maximum(self.pos[:, 0], x0 + m + r), x1 - m - r)
        cy = np.minimum(np.maximum(self.pos[:, 1], y0 + m + r), y1 - m - r)
        return cx, cy

    def _soft_wall_positions(self) -> None:
        """Clamp the position arrays only (the caller syncs the pymunk bodies)."""
        cx, cy = self._wall_clamp()
        self.pos[:, 0] = np.where(self.alive, cx, self.pos[:, 0])
        self.pos[:, 1] = np.where(self.alive, cy, self.pos[:, 1])

    def _soft_wall(self) -> None:
        cx, cy = self._wall_clamp()
        bad = np.nonzero(self.alive & ((cx != self.pos[:, 0]) | (cy != self.pos[:, 1])))[0]
        for i in bad.tolist():
            b = self.bodies[i]
            b.position = (float(cx[i]), float(cy[i]))
            b.velocity = (0.0, 0.0)
        self.pos[bad, 0] = cx[bad]
        self.pos[bad, 1] = cy[bad]

    def _drag_film(self, prev: np.ndarray, ds: np.ndarray) -> None:
        """Rule 3: dragged blobs leave a film trail of thickness film_deposit_m."""
        mat = self.material
        moving = np.nonzero(self.alive & (ds > 1e-5))[0]
        if moving.size == 0:
            return
        if mat.rigid:
            return
        self.fresh[moving] = False
        if mat.film_deposit_m <= 0:
            return
        r = self.r_fp[moving]
        dv = np.minimum(mat.film_deposit_m * 2.0 * r * ds[moving], self.vol[moving])
        self.vol[moving] -= dv
        mid = 0.5 * (prev[moving] + self.pos[moving])
        self.counters["trail_m3"] += filmops.deposit(self.film, self.grid, mid, dv, r)
        self._changed(moving)

    def _spread(self, dt: float, force: bool = False) -> None:
        """Liquids creep: a fraction of each blob spreads into the film around it.

        Applied every 0.5 s of pressed time (and at the end of a path)."""
        rate = self.material.spread_rate_per_s
        if rate <= 0:
            return
        self._spread_time += dt
        if self._spread_time < 0.5 and not force:
            return
        dt, self._spread_time = self._spread_time, 0.0
        if dt <= 0:
            return
        idx = np.nonzero(self.alive)[0]
        if idx.size == 0:
            return
        dv = self.vol[idx] * (1.0 - math.exp(-rate * dt))
        self.vol[idx] -= dv
        self.fresh[idx] = False
        filmops.deposit(self.film, self.grid, self.pos[idx], dv, 1.6 * self.r_fp[idx])
        self._changed(idx)

    def _changed(self, idx: np.ndarray) -> None:
        """After volume changes: dissolve tiny blobs, update radii and pymunk shapes."""
        small = idx[self.alive[idx] & (self.vol[idx] < self.config.min_blob_volume_m3)]
        if small.size:
            v = self.vol[small].copy()
            self.vol[small] = 0.0
            filmops.deposit(self.film, self.grid, self.pos[small], v, np.zeros(small.size))
            self._kill(small)
        live = idx[self.alive[idx]]
        self.r_fp[live] = self.footprint_radius(live)
        self._sync_radius(live)

    def _absorb(self, under: np.ndarray, contact_s: float) -> float:
        """Take from the blobs ``under`` the face what enters the pores in ``contact_s`` [s].

        The pores, filled to ``load / (phi A_face)``, fill deeper by Darcy flow of a Bingham
        paste (:func:`pushwiper.sim.contact.penetration_depth_m`); each blob gives
        ``phi x (new depth - old depth) x its contact area`` (at most its volume), and the
        whole never exceeds the room left in the pores.  Returns the volume taken [m^3].
        """
        room = self.capacity - self.load
        if room <= 0 or contact_s <= 0:
            return 0.0
        area0 = self.porosity * self.face_area
        d0 = self.load / area0
        d1 = contact.penetration_depth_m(
            d0,
            contact_s,
            rate_m2_s=self.darcy_rate,
            yield_depth=self.yield_depth,
            max_depth_m=self.max_depth,
        )
        if d1 <= d0:
            return 0.0
        v = self.vol[under]
        a = np.minimum(self.coef[under] * v ** (2.0 / 3.0), self.face_area)
        want = np.minimum(v, self.porosity * (d1 - d0) * a)
        total = float(want.sum())
        if total <= 0:
            return 0.0
        if total > room:
            want = want * (room / total)
        self.vol[under] = v - want
        return float(want.sum())

    def _under_face(
        self,
        *,
        flatten: bool,
        direction: np.ndarray | None = None,
        contact_s: float = 0.0,
    ) -> None:
        """Rule 4: blobs whose centre is under the pressed face.

        The sponge absorbs what Darcy flow carries into its pores in ``contact_s`` seconds
        (:meth:`_absorb`); the rest is squeezed out under the face: the blob reappears just
        behind the trailing edge (or past the nearest edge when the sponge is not moving),
        leaving a film on the way.  With ``flatten=False`` (a dab) it stays where it is.
        """
        mat = self.material
        if not self.sponge_pressed:
            return
        idx = self._near(self.sponge_pose, 0.0)
        if idx.size == 0:
            return
        lx, ly = self._local(self.pos[idx], self.sponge_pose)
        inside = (np.abs(lx) < self.half_l) & (np.abs(ly) < self.half_w)
        under, lx, ly = idx[inside], lx[inside], ly[inside]
        if under.size == 0:
            return
        if not mat.rigid and self.capacity > 0:
            taken = self._absorb(under, contact_s)
            self.load += taken
            self.counters["picked_m3"] += taken
            self.counters["absorbed_m3"] += taken
            self.fresh[under] = False
            self._changed(under)
            keep = self.alive[under]
            under, lx, ly = under[keep], lx[keep], ly[keep]
        if not flatten or under.size == 0:
            return
        c, s = math.cos(self.sponge_pose[2]), math.sin(self.sponge_pose[2])
        r = self.r_col[under] + 1e-3
        if direction is not None:
            # exit along -direction (local frame): the sponge rides over the blob
            dx, dy = -(direction[0] * c + direction[1] * s), -(-direction[0] * s + direction[1] * c)
            with np.errstate(divide="ignore", invalid="ignore"):
                tx = np.where(abs(dx) > 1e-12, (np.sign(dx) * (self.half_l + r) - lx) / dx, np.inf)
                ty = np.where(abs(dy) > 1e-12, (np.sign(dy) * (self.half_w + r) - ly) / dy, np.inf)
            t = np.minimum(tx, ty)
            ex, ey = lx + t * dx, ly + t * dy
        else:
            gap_x = self.half_l - np.abs(lx)
            gap_y = self.half_w - np.abs(ly)
            along_x = gap_x < gap_y
            ex = np.where(along_x, np.sign(lx + 1e-15) * (self.half_l + r), lx)
            ey = np.where(along_x, ly, np.sign(ly + 1e-15) * (self.half_w + r))
        new = np.column_stack(
            (self.sponge_pose[0] + ex * c - ey * s, self.sponge_pose[1] + ex * s + ey * c)
        )
        old = self.pos[under].copy()
        dist = np.hypot(*(new - old).T)
        if mat.film_deposit_m > 0:
            dv = np.minimum(mat.film_deposit_m * 2.0 * self.r_fp[under] * dist, self.vol[under])
            self.vol[under] -= dv
            self.counters["trail_m3"] += filmops.deposit(
                self.film, self.grid, 0.5 * (old + new), dv, self.r_fp[under]
            )
        self.pos[under] = new
        for i, (px, py) in zip(under.tolist(), new.tolist(), strict=True):
            self.bodies[i].position = (px, py)
            self.bodies[i].velocity = (0.0, 0.0)
        self.counters["squeezed_blobs"] += int(under.size)
        self._soft_wall()
        if mat.rigid:
            self._separate_rigid()
        self._changed(under)

    def _separate_rigid(self, iterations: int = 200) -> None:
        """Push overlapping rigid pieces apart (after a squeeze put one onto another).

        Position-based relaxation: each overlapping pair moves apart by half the overlap
        along the line of centres, then the soft wall; a rigid piece never overlaps
        another, so the mask keeps every piece's area.
        """
        from scipy.spatial import cKDTree

        idx = np.nonzero(self.alive)[0]
        if idx.size < 2:
            return
        r = self.r_col[idx]
        moved = np.zeros(idx.size, bool)
        for _ in range(iterations):
            p = self.pos[idx]
            pairs = cKDTree(p).query_pairs(2.0 * float(r.max()), output_type="ndarray")
            if pairs.size == 0:
                break
            a, b = pairs[:, 0], pairs[:, 1]
            d_vec = p[b] - p[a]
            d = np.hypot(d_vec[:, 0], d_vec[:, 1])
            over = r[a] + r[b] - d
            hit = over > 1e-7
            if not hit.any():
                break
            a, b, d_vec, d, over = a[hit], b[hit], d_vec[hit], d[hit], over[hit]
            n = np.where(d[:, None] > 1e-12, d_vec / np.maximum(d, 1e-12)[:, None], [1.0, 0.0])
            shift = 0.5 * (over + 1e-6)[:, None] * n
            delta = np.zeros_like(p)
            np.add.at(delta, a, -shift)
            np.add.at(delta, b, shift)
            self.pos[idx] = p + delta
            moved[a] = moved[b] = True
            self._soft_wall_positions()
        for k in np.nonzero(moved)[0].tolist():
            i = int(idx[k])
            self.bodies[i].position = (float(self.pos[i, 0]), float(self.pos[i, 1]))
            self.bodies[i].velocity = (0.0, 0.0)

    def _coalesce_and_spill(self, direction: np.ndarray, ds_sponge: float) -> None:
        """Rules 2 and 5: merge touching blobs in the bow wave; spill what the edge cannot hold."""
        mat = self.material
        pose = self.sponge_pose
        zone = self.config.bow_zone_m

        def front() -> tuple[np.ndarray, np.ndarray]:
            idx = self._near(pose, zone)
            lx, ly = self._local(self.pos[idx], pose)
            dist = np.hypot(
                np.maximum(np.abs(lx) - self.half_l, 0.0), np.maximum(np.abs(ly) - self.half_w, 0.0)
            )
            ahead = ((self.pos[idx] - pose[:2]) @ direction) > 0
            return idx[ahead], dist[ahead]

        idx, dist = front()
        if idx.size == 0:
            return
        if mat.coalesce:
            cand = idx[dist < zone + self.r_col[idx]]
            if cand.size > 1 and self._merge(cand, direction):
                idx, dist = front()
        touching = idx[dist < self.r_col[idx] + 0.002]
        if touching.size == 0 or mat.rigid:
            return
        v_bow = float(self.vol[touching].sum())
        c, s = math.cos(pose[2]), math.sin(pose[2])
        n0, n1 = -direction[1], direction[0]
        width = 2 * self.half_l * abs(n0 * c + n1 * s) + 2 * self.half_w * abs(-n0 * s + n1 * c)
        excess = v_bow - mat.edge_hold_m2 * width
        if excess <= 0 or mat.spill_fraction <= 0:
            return
        f = 1.0 - (1.0 - mat.spill_fraction) ** (ds_sponge / (2 * self.half_w))
        dv = self.vol[touching] * (excess * f / v_bow)
        self.vol[touching] -= dv
        self.fresh[touching] = False
        # the spilled material flows under the leading edge: film on the front strip of
        # the face, which the whole face then passes over (pick-up) before leaving it
        spilled = float(dv.sum())
        fc = self._face_cells(pose, direction)
        front = fc.along > fc.extent - 0.3 * 2 * fc.extent if fc.rows.size else fc.rows
        n_front = int(np.count_nonzero(front))
        if n_front:
            self.film[fc.rows[front], fc.cols[front]] += spilled / n_front
        else:  # the face lies off the grid (cannot happen inside the work area)
            filmops.deposit(
                self.film, self.grid, pose[None, :2], np.array([spilled]), np.array([0.0])
            )
        self.counters["spilled_m3"] += spilled
        self._changed(touching)

    def _merge(self, cand: np.ndarray, direction: np.ndarray) -> bool:
        """Coalesce touching candidates (connected groups of contacts); True if any merged.

        Each group becomes its largest member: volume summed, position and area
        coefficient volume-weighted, so volume is conserved exactly.
        """
        from scipy.spatial import cKDTree

        pts = self.pos[cand]
        rc = self.r_col[cand]
        tree = cKDTree(pts)
        # small-small pairs in one query; the few big piles are queried one by one (a
        # single radius sized for the biggest pile would list O(n^2) pairs)
        r_small = _percentile_linear(rc, 0.9)  # = float(np.percentile(rc, 90)), cheaper
        pair_list = [tree.query_pairs(2.1 * r_small + 1e-4, output_type="ndarray")]
        # (pairs may repeat and come in any order: the groups below do not depend on it)
        big = np.nonzero(rc > r_small)[0]
        if big.size:
            hits = tree.query_ball_point(pts[big], 1.05 * (rc[big] + rc.max()) + 1e-4)
            counts = [len(h) for h in hits]
            nb = np.fromiter(itertools.chain.from_iterable(hits), np.int64, sum(counts))
            own = np.repeat(big, counts)
            ok = nb != own
            nb, own = nb[ok], own[ok]
            pair_list.append(np.column_stack((np.minimum(nb, own), np.maximum(nb, own))))
        pairs = np.concatenate(pair_list).reshape(-1, 2)
        if pairs.size == 0:
            return False
        d = np.hypot(*(pts[pairs[:, 0]] - pts[pairs[:, 1]]).T)
        pairs = pairs[d <= 1.05 * (rc[pairs[:, 0]] + rc[pairs[:, 1]]) + 1e-4]
        if pairs.size == 0:
            return False
        m = cand.size
        ngroups, lab = _connected_labels(m, pairs)
        size = np.bincount(lab, minlength=ngroups)
        v = self.vol[cand]
        vt = np.bincount(lab, weights=v, minlength=ngroups)
        px = np.bincount(lab, weights=v * pts[:, 0], minlength=ngroups) / vt
        py = np.bincount(lab, weights=v * pts[:, 1], minlength=ngroups) / vt
        coef = np.bincount(lab, weights=v * self.coef[cand], minlength=ngroups) / vt
        # survivor of each group: its largest member (ties: the lowest slot)
        order = np.lexsort((cand, -v, lab))
        first = np.ones(m, bool)
        first[1:] = lab[order][1:] != lab[order][:-1]
        keep_of = np.empty(ngroups, np.int64)
        keep_of[lab[order][first]] = cand[order][first]
        merged = np.nonzero(size > 1)[0]
        if merged.size == 0:
            return False
        in_merged = size[lab] > 1
        others = cand[in_merged & (cand != keep_of[lab])]
        keep = keep_of[merged]
        self.vol[others] = 0.0
        self.vol[keep] = vt[merged]
        self.coef[keep] = coef[merged]
        self.fresh[keep] = False
        self.r_fp[keep] = self.footprint_radius(keep)
        # keep the new piles clear of the sponge face
        p = np.column_stack((px[merged], py[merged]))
        r_new = self._col_factor * self.r_fp[keep]
        lx, ly = self._local(p, self.sponge_pose)
        gap = np.hypot(
            np.maximum(np.abs(lx) - self.half_l, 0.0), np.maximum(np.abs(ly) - self.half_w, 0.0)
        )
        push = np.maximum(r_new - gap, 0.0)
        p = p + push[:, None] * direction[None, :]
        self.pos[keep] = p
        for i, (x, y) in zip(keep.tolist(), p.tolist(), strict=True):
            self.bodies[i].position = (x, y)
        self.counters["merges"] += int(others.size)
        self._sync_radius(keep)
        self._kill(others)
        return True

    def _face_film(self, direction: np.ndarray | None, ds_sponge: float) -> None:
        """Rule 4: pick-up of film under the face and smear of the load behind it."""
        mat = self.material
        if mat.rigid or ds_sponge <= 0:
            return
        pose = self.sponge_pose
        fc = self._face_cells(pose, direction)
        if fc.rows.size == 0:
            return
        width = 2 * self.half_w
        f_pick = 1.0 - (1.0 - mat.pickup_fraction) ** (ds_sponge / width)
        room = max(self.capacity - self.load, 0.0)
        if f_pick > 0 and room > 0:
            under = self.film[fc.rows, fc.cols]
            want = under * f_pick
            total = float(want.sum())
            if total > 0:
                if total > room:
                    want *= room / total
                self.film[fc.rows, fc.cols] = under - want
                got = float(want.sum())
                self.load += got
                self.counters["picked_m3"] += got
        if direction is None or self.load <= 0 or mat.smear_film_m <= 0 or self.skin <= 0:
            return
        rear = fc.along < -fc.extent + 0.3 * 2 * fc.extent
        n_rear = int(rear.sum())
        if n_rear == 0:
            return
        # a loaded skin transfers smear_film_m x (load / capacity) over the swept area
        swept = 2.0 * fc.extent_perp * ds_sponge
        dep = min(self.load, mat.smear_film_m * min(1.0, self.load / self.skin) * swept)
        per = dep / n_rear
        self.film[fc.rows[rear], fc.cols[rear]] += per  # face cells are distinct
        self.load -= per * n_rear
        self.counters["smeared_m3"] += per * n_rear

    # --------------------------------------------------------------- primitives --
    def dab(self, x: float, y: float, yaw: float) -> float:
        """Press the sponge at (x, y, yaw) without moving: lift material under it up to capacity."""
        before = self.load + self.face_load
        self.place_sponge(x, y, yaw, flatten=False, contact_s=self.config.dab_time_s)
        fc = self._face_cells((x, y, yaw), None)
        room = max(self.capacity - self.load, 0.0)
        under = self.film[fc.rows, fc.cols]
        total = float(under.sum())
        if total > 0 and room > 0:
            want = under * min(1.0, room / total)
            self.film[fc.rows, fc.cols] = under - want
            self.load += float(want.sum())
        self.lift_sponge()
        return self.load + self.face_load - before

    def unload(self, fraction: float) -> float:
        """Move ``fraction`` of the sponge load (pores and faces) to "removed"
        (scrape / rinse / squeeze).  Returns the volume removed [m^3]."""
        from_pores = self.load * fraction
        from_faces = self.face_load * fraction
        self.load -= from_pores
        self.face_load -= from_faces
        amount = from_pores + from_faces
        self.removed += amount
        return amount

    # -------------------------------------------------------------------- masks --
    def blob_mask(self) -> np.ndarray:
        """(H, W) bool: pixels covered by blobs (fresh: own patch shifted; else a disk)."""
        h, w = self.config.image_shape
        out = np.zeros((h, w), np.uint8)
        fresh = self.alive & self.fresh
        sel = fresh[self.pix_blob]
        if sel.any():
            b = self.pix_blob[sel]
            du = np.round((self.pos[b, 0] - self.pos0[b, 0]) / self.frame.sx).astype(np.int64)
            dv = np.round((self.pos[b, 1] - self.pos0[b, 1]) / self.frame.sy).astype(np.int64)
            r = np.clip(self.pix_rows[sel] + dv, 0, h - 1)
            c = np.clip(self.pix_cols[sel] + du, 0, w - 1)
            out[r, c] = 1
        disks = np.nonzero(self.alive & ~self.fresh)[0]
        if disks.size:
            uv = self.frame.metres_to_pixels(self.pos[disks])
            rad = self.r_fp[disks]
            rasterise_ellipses(out, uv, rad / self.frame.sx, rad / self.frame.sy)
        return out.astype(bool)

    def film_visible(self) -> np.ndarray:
        """(rows, cols) bool: film cells thicker than the visibility threshold."""
        return self.film > self.config.film_visible_m * self.grid.cell_area_m2

    def mask(self) -> np.ndarray:
        """(H, W) bool stain mask: blobs | visible film."""
        fc = self.config.film_cell_px
        fv = np.repeat(np.repeat(self.film_visible(), fc, axis=0), fc, axis=1)
        return self.blob_mask() | fv


def rasterise_ellipses(out: np.ndarray, uv: np.ndarray, ax: np.ndarray, ay: np.ndarray) -> None:
    """Set the pixels of ``out`` whose centre lies inside axis-aligned ellipses.

    ``uv`` (N, 2) centres (column, row) [px], ``ax``/``ay`` (N,) semi-axes [px].  Pixel-
    centre sampling is unbiased: the covered count is pi * ax * ay on average.
    """
    h, w = out.shape
    for (u, v), a, b in zip(uv.tolist(), ax.tolist(), ay.tolist(), strict=True):
        c0, c1 = max(0, math.ceil(u - a)), min(w - 1, math.floor(u + a))
        r0, r1 = max(0, math.ceil(v - b)), min(h - 1, math.floor(v + b))
        if c0 > c1 or r0 > r1:
            continue
        cols = (np.arange(c0, c1 + 1) - u) / a
        rows = (np.arange(r0, r1 + 1) - v) / b
        inside = rows[:, None] ** 2 + cols[None, :] ** 2 <= 1.0
        out[r0 : r1 + 1, c0 : c1 + 1] |= inside.view(np.uint8)


def _percentile_linear(a: np.ndarray, q: float) -> float:
    """``float(np.quantile(a, q))`` of a finite 1-D array (numpy's default "linear"
    method, the same arithmetic: virtual index ``(n - 1) q``, lerp with the ``t >= 0.5``
    form) from a partition instead of numpy's general machinery."""
    n = a.size
    v = (n - 1) * q
    if v >= n - 1:
        return float(a.max())
    k = math.floor(v)
    part = np.partition(a, (k, k + 1))
    lo, hi = float(part[k]), float(part[k + 1])
    g = v - k
    diff = hi - lo
    if g >= 0.5:
        return hi - diff * (1 - g)
    return lo + diff * g


def _connected_labels(m: int, pairs: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of ``m`` nodes joined by ``pairs`` (K, 2): (count, labels 0..count-1).

    Min-label propagation with pointer jumping, vectorised (the groups are small, so a
    few sweeps converge); labels are numbered in order of their smallest node.
    """
    lab = np.arange(m)
    a, b = pairs[:, 0], pairs[:, 1]
    while True:
        low = np.minimum(lab[a], lab[b])
        new = lab.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new = new[new]  # pointer jumping
        if np.array_equal(new, lab):
            break
        lab = new
    uniq, inv = np.unique(lab, return_inverse=True)
    return int(uniq.size), inv
