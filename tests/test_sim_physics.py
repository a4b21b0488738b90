"""Physics rules of the pymunk stain proxy (DESIGN.md "The stain proxy"), with numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pymunk")

import itertools

from pushwiper.errors import TrajectoryRefused
from pushwiper.planar import PlanarPath
from pushwiper.sim import SimConfig, StainEnv, get_material

FRAME_SHAPE = (480, 640)


def line_path(p0, p1, yaw=math.pi / 2, speed=0.06, rate=100.0) -> PlanarPath:
    """Constant-speed straight sponge path from p0 to p1 [m] at fixed yaw [rad]."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    T = float(np.linalg.norm(p1 - p0)) / speed
    t = np.linspace(0.0, T, max(2, int(T * rate) + 1))
    return PlanarPath(t, p0 + (p1 - p0) * (t / T)[:, None], np.full(t.size, yaw))


def disk_mask(centres_m, radius_m, env: StainEnv | None = None) -> np.ndarray:
    frame = (env or StainEnv()).frame
    h, w = FRAME_SHAPE
    rows, cols = np.mgrid[0:h, 0:w]
    x = (cols - frame.cx) * frame.sx
    y = (rows - frame.cy) * frame.sy
    m = np.zeros((h, w), bool)
    for cx, cy in centres_m:
        m |= (x - cx) ** 2 + (y - cy) ** 2 <= radius_m**2
    return m


def ledger_error(info: dict) -> float:
    led = info["ledger"]
    total = led["blobs"] + led["film"] + led["sponge_load"] + led["removed"]
    return abs(total - led["initial"]) / led["initial"]


@pytest.mark.parametrize("layout", ["simple", "complex"])
@pytest.mark.parametrize("material", ["ketchup", "solid"])
def test_first_render_equals_layout(layout, material):
    env = StainEnv()
    obs, info = env.reset(seed=3, options={"layout": layout, "material": material})
    assert obs["mask"].dtype == np.bool_ and obs["mask"].shape == FRAME_SHAPE
    assert np.array_equal(obs["mask"], env.layout_mask)
    assert info["stain_pixels"] == int(env.layout_mask.sum())
    assert info["ledger"]["film"] == 0.0 and info["ledger"]["blobs"] == info["ledger"]["initial"]


def test_user_mask_first_render_exact():
    env = StainEnv()
    m = disk_mask([(0.05, -0.02)], 0.04, env) | disk_mask([(-0.1, 0.1)], 0.01, env)
    obs, _ = env.reset(seed=0, options={"layout": m, "material": "peanut_butter"})
    assert np.array_equal(obs["mask"], m)


def test_ledger_conserved_over_random_actions():
    """Mass ledger closes to 1e-9 (relative) after random strokes, scrapes, dabs, rinses."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        env = StainEnv()
        env.reset(
            seed=seed,
            options={"layout": "complex", "material": ["ketchup", "peanut_butter", "liquid"][seed]},
        )
        for _ in range(6):
            kind = rng.choice(["stroke", "stroke", "scrape", "dab", "rinse", "squeeze"])
            if kind == "stroke":
                p0 = rng.uniform([-0.2, -0.15], [0.2, 0.15])
                p1 = np.clip(p0 + rng.uniform(-0.12, 0.12, 2), [-0.24, -0.19], [0.24, 0.19])
                if np.linalg.norm(p1 - p0) < 0.02:
                    continue
                _, _, _, _, info = env.step(line_path(p0, p1, yaw=rng.uniform(-math.pi, math.pi)))
            elif kind == "dab":
                env.dab(*rng.uniform([-0.2, -0.15], [0.2, 0.15]), rng.uniform(-1, 1))
            else:
                getattr(env, str(kind))()
            info = env._info(env.mask())
            assert ledger_error(info) < 1e-9, (seed, kind, info["ledger"])
            led = info["ledger"]
            assert min(led.values()) >= 0.0


def test_same_seed_bit_identical_masks():
    masks = []
    for _ in range(2):
        env = StainEnv()
        env.reset(seed=11, options={"layout": "complex", "material": "peanut_butter"})
        out = []
        for y in (-0.1, 0.0, 0.1):
            obs, *_ = env.step(line_path((-0.2, y), (0.15, y)))
            out.append(obs["mask"].copy())
        masks.append(out)
    for a, b in zip(*masks, strict=True):
        assert np.array_equal(a, b)


def push_compact_blob(material, *, face_carry: bool = True):
    env = StainEnv(SimConfig(face_carry=face_carry))
    m = disk_mask([(-0.06, 0.0)], 0.025, env)
    _, info0 = env.reset(seed=0, options={"layout": m, "material": material})
    c0 = np.argwhere(m).mean(axis=0)
    _, _, _, _, info = env.step(line_path((-0.16, 0.0), (0.12, 0.0)))
    return env, info0, info, c0


def test_straight_push_moves_blob_and_film_grows_with_adhesion():
    film, trail = {}, {}
    from pushwiper.sim.materials import physical_defaults

    phys = physical_defaults()  # the laws, before the FC fit rescales each paste's film
    for material in ("peanut_butter", "ketchup", "liquid", "solid"):
        # the pushing geometry alone: the lift-off carry is tested in test_sim_contact.py
        env, _info0, info, c0 = push_compact_blob(phys[material][0], face_carry=False)
        mask = env.mask()
        _rows, cols = np.nonzero(env.world.blob_mask())
        # the material ends in front of the sponge: at least 10 cm further along +x
        dx_m = (cols.mean() - c0[1]) * env.frame.sx
        assert dx_m > 0.10, (material, dx_m)
        assert mask.sum() > 0
        film[material] = info["ledger"]["film"]
        trail[material] = info["execution"]["trail_m3"]  # film left by the dragged blob
    assert trail["peanut_butter"] > trail["ketchup"] > trail["liquid"] > trail["solid"] == 0.0
    assert film["peanut_butter"] > film["ketchup"] and film["solid"] == 0.0


def test_solid_disk_keeps_its_mass_and_leaves_no_film():
    env, info0, info, _ = push_compact_blob("solid")
    led0, led = info0["ledger"], info["ledger"]
    assert led["film"] == 0.0 and led["sponge_load"] == 0.0 and led["removed"] == 0.0
    assert led["blobs"] == led0["blobs"]
    assert env.world.alive.sum() == 1
    # a rigid disk keeps its footprint exactly (it is drawn as its own shifted patch)
    assert int(env.mask().sum()) == info0["stain_pixels"]


def no_film(material: str):
    """The material with film and spill switched off: isolates the aggregation law."""
    return get_material(material).replace(film_deposit_m=0.0, smear_film_m=0.0, edge_hold_m2=1.0)


def pile_pixels(n: int) -> tuple[int, int, int]:
    """Push n equal disks lying in a row along +x into one pile (no film).

    Returns (pile pixels, initial pixels, surviving blobs)."""
    env = StainEnv()
    m = disk_mask([(-0.06 + 0.03 * k, 0.0) for k in range(n)], 0.009, env)
    _, info0 = env.reset(seed=0, options={"layout": m, "material": no_film("ketchup")})
    env.step(line_path((-0.12, 0.0), (0.18, 0.0)))
    return int(env.mask().sum()), info0["stain_pixels"], int(env.world.alive.sum())


def test_gathering_n_blobs_follows_two_thirds_law():
    """N equal blobs pushed into one pile: pile area / one-blob pile area -> N^(2/3) (<= 10 %)."""
    one, _, alive = pile_pixels(1)
    assert alive == 1
    for n in (2, 4, 8):
        pile, initial, alive = pile_pixels(n)
        assert alive == 1, f"{n} blobs should end in one pile, got {alive}"
        ratio = pile / one
        assert abs(ratio / n ** (2.0 / 3.0) - 1.0) < 0.10, (n, ratio, n ** (2.0 / 3.0))
        assert pile < initial  # gathering shrinks the visible area


def test_gathering_two_blobs_reduces_stain_pixels_with_real_ketchup():
    env = StainEnv()
    m = disk_mask([(-0.02, -0.03), (-0.02, 0.03)], 0.02, env)
    _, info0 = env.reset(seed=0, options={"layout": m, "material": "ketchup"})
    _, _, _, _, info = env.step(line_path((-0.1, 0.0), (0.12, 0.0)))
    assert info["components"] >= 1
    assert info["stain_pixels"] < 0.9 * info0["stain_pixels"], (
        info0["stain_pixels"],
        info["stain_pixels"],
    )


def wipe_passes(material: str, layout, passes: int = 2) -> list[int]:
    """Repeated boustrophedon wipes over the stain's neighbourhood (scrape after each)."""
    env = StainEnv()
    _, info = env.reset(seed=0, options={"layout": layout, "material": material})
    pts = []
    for k, y in enumerate(np.arange(-0.10, 0.101, 0.05)):
        a, b = (-0.16, float(y)), (0.16, float(y))
        pts.extend([a, b] if k % 2 == 0 else [b, a])
    seg = [line_path(p, q) for p, q in itertools.pairwise(pts)]
    t = [seg[0].times]
    for s in seg[1:]:
        t.append(s.times[1:] + t[-1][-1] - s.times[0])
    path = PlanarPath(
        np.concatenate(t),
        np.vstack([seg[0].xy] + [s.xy[1:] for s in seg[1:]]),
        np.full(sum(len(x) for x in t), math.pi / 2),
    )
    out = [info["stain_pixels"]]
    for _ in range(passes):
        _, _, _, _, info = env.step(path)
        out.append(info["stain_pixels"])
    return out


def full_cover_passes(material: str, passes: int, seed: int = 1000) -> list[int]:
    """Stain pixels before and after each Full-Cover boustrophedon pass (scrape after each)."""
    from pushwiper.baselines.full_cover import boustrophedon

    env = StainEnv()
    _, info = env.reset(seed=seed, options={"layout": "simple", "material": material})
    path = PlanarPath.from_stroke(boustrophedon(env.frame))
    out = [info["stain_pixels"]]
    for _ in range(passes):
        _, _, _, _, info = env.step(path)
        out.append(info["stain_pixels"])
    return out


def test_wiping_peanut_butter_contaminates_but_wiping_a_liquid_absorbs():
    """The same layout (simple, seed 1000: a thick letter) wiped by FC boustrophedon passes."""
    pb = full_cover_passes("peanut_butter", 1)
    assert pb[1] > 1.3 * pb[0], pb  # secondary contamination: > 30 % more stained pixels
    liq = full_cover_passes("liquid", 1)
    assert liq[1] < 0.1 * liq[0], liq  # absorption: one wipe takes up the spill


def test_wiping_a_small_liquid_puddle_absorbs_it():
    env = StainEnv()
    liq = wipe_passes("liquid", disk_mask([(0.0, 0.0)], 0.05, env), passes=2)
    assert liq[1] < 0.7 * liq[0] and liq[2] <= liq[1] * 1.05, liq


def test_pressing_material_into_the_wall_stays_finite_and_inside():
    env = StainEnv()
    m = disk_mask([(0.20, 0.0)], 0.02, env)
    env.reset(seed=0, options={"layout": m, "material": "peanut_butter"})
    x1 = env.frame.bounds_m[1]
    _, _, _, _, info = env.step(line_path((0.05, 0.0), (x1, 0.0)))
    w = env.world
    assert np.all(np.isfinite(w.pos[w.alive]))
    assert ledger_error(info) < 1e-9
    assert info["stain_pixels"] > 0
    r = w.r_fp[w.alive]
    assert np.all(w.pos[w.alive, 0] + r <= x1 + 1e-9)


def test_path_leaving_the_work_area_is_refused_before_moving():
    env = StainEnv()
    env.reset(seed=0, options={"layout": "simple"})
    before = env.mask().copy()
    with pytest.raises(TrajectoryRefused) as exc:
        env.step(line_path((0.0, 0.0), (0.30, 0.0)))
    assert exc.value.index is not None and "outside the work area" in str(exc.value)
    assert np.array_equal(env.mask(), before) and env.sim_time_s == 0.0


def test_time_accounting_of_one_step():
    cfg = SimConfig()
    env = StainEnv(cfg)
    env.reset(seed=0, options={"layout": "simple"})
    path = line_path((-0.1, 0.0), (0.1, 0.0))
    env.step(path)
    expected = path.duration + cfg.approach_retract_s + cfg.scrape_time_s + cfg.capture_plan_time_s
    assert env.sim_time_s == pytest.approx(expected, abs=1e-9)
    assert set(env.time_log) == {"push", "approach_retract", "scrape", "capture_plan"}


def test_scrape_empties_load_into_removed_and_dab_lifts_pile():
    env = StainEnv()
    m = disk_mask([(0.0, 0.0)], 0.02, env)
    env.reset(seed=0, options={"layout": m, "material": "ketchup"})
    lifted = env.dab(0.0, 0.0, 0.0)
    w = env.world
    assert 0 < lifted <= w.initial
    assert w.load + w.face_load == pytest.approx(lifted, rel=1e-12)
    removed = env.scrape()
    assert removed == pytest.approx(lifted * env.material.scrape_efficiency, rel=1e-12)
    env.rinse()
    assert w.load == 0.0 and w.face_load == 0.0
    assert w.removed == pytest.approx(lifted, rel=1e-12)


def test_solid_pieces_pushed_together_keep_their_area_and_stay_in_view():
    """Twenty rigid disks swept together (and into the border): no piece overlaps another
    or leaves the image, so the stain area stays that of the pieces."""
    env = StainEnv()
    centres = [(x, y) for x in np.linspace(-0.12, 0.12, 5) for y in np.linspace(-0.08, 0.08, 4)]
    m = disk_mask(centres, 0.014, env)
    _, info = env.reset(seed=0, options={"layout": m, "material": "solid"})
    n0 = info["stain_pixels"]
    for p0, p1 in [
        ((-0.22, 0.0), (0.2, 0.0)),
        ((0.0, -0.17), (0.0, 0.17)),
        ((0.22, 0.1), (-0.22, 0.1)),
        ((0.1, 0.17), (0.1, -0.17)),
    ]:
        _, _, _, _, info = env.step(line_path(p0, p1))
        assert abs(info["stain_pixels"] - n0) <= 0.002 * n0, (info["stain_pixels"], n0)
    w = env.world
    x0, x1, y0, y1 = env.frame.bounds_m
    r = w.r_wall[w.alive]
    assert np.all(w.pos[w.alive, 0] - r >= x0) and np.all(w.pos[w.alive, 0] + r <= x1)
    assert np.all(w.pos[w.alive, 1] - r >= y0) and np.all(w.pos[w.alive, 1] + r <= y1)
    d = np.hypot(*(w.pos[w.alive][:, None] - w.pos[w.alive][None]).transpose(2, 0, 1))
    rr = w.r_col[w.alive][:, None] + w.r_col[w.alive][None]
    np.fill_diagonal(d, np.inf)
    assert np.all(d >= rr - 2e-4)  # pymunk's slop: no two pieces overlap


def test_components_are_counted_as_the_detector_would():
    """Film specks smaller than the detector's minimum region do not count in K."""
    from pushwiper.mask import DetectorConfig
    from pushwiper.objective import components

    env = StainEnv()
    _, info = env.reset(seed=0, options={"layout": disk_mask([(0.0, 0.0)], 0.03, env)})
    w = env.world
    cell = w.grid.cell_area_m2
    for r, c in [(10, 10), (20, 200), (200, 20), (230, 300)]:  # four one-cell specks
        w.film[r, c] = 2 * env.config.film_visible_m * cell
    m = env.mask()
    info = env._info(m)
    assert components(m) == 5
    assert info["components"] == 1 == components(m, min_area=DetectorConfig.min_area_px)


def test_solid_pieces_pushed_together_count_as_one_region_as_the_detector_sees_them():
    """Two disks pushed into contact: each collides with its circumcircle plus a pixel,
    so the raw mask keeps a gap between them (nearest pixels 2-5 px apart) (two regions, each piece its own
    area); counted after the detector's closing, as the solid rule and score count,
    they are one.  The same disks 20 px apart stay two under either count."""
    from pushwiper.mask import DetectorConfig, solid_cleaning_score
    from pushwiper.objective import components
    from pushwiper.stop_rule import gathered

    env = StainEnv()
    r = 0.012
    apart = disk_mask([(-0.02, 0.0), (0.02 + 2 * r, 0.0)], r, env)
    _, info0 = env.reset(seed=0, options={"layout": apart, "material": "solid"})
    assert components(env.mask()) == 2 and not gathered(env.mask(), 1, min_area=40)
    env.step(line_path((-0.12, 0.0), (-0.02 + r, 0.0)))  # push the left disk into the right
    w = env.world
    p = w.pos[w.alive]
    assert np.hypot(*(p[0] - p[1])) == pytest.approx(w.r_col[w.alive].sum(), abs=3e-4)  # touching
    m = env.mask()
    assert int(m.sum()) == info0["stain_pixels"]  # no overlap: both keep their area
    assert components(m) == 2  # the raw render keeps the collision gap
    assert gathered(m, 1, min_area=40)
    kw = {"min_area": DetectorConfig.min_area_px}
    assert solid_cleaning_score(m, close_px=DetectorConfig.close_px, **kw) == 100.0
    assert solid_cleaning_score(m, **kw) == 0.0  # without the closing: two regions
    assert not gathered(m, 1, min_area=40, close_px=0)
