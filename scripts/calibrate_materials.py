"""Calibrate the stain proxy's ketchup and peanut-butter parameters (DESIGN.md rule 9).

Starting from the physically argued values (:func:`pushwiper.sim.materials.physical_defaults`),
fit ONE parameter per training material, the adhesion scale ``a`` that multiplies the
three parameters by which material is left behind on the table (``film_deposit_m``: the
film a dragged blob leaves; ``smear_film_m``: the film a loaded sponge skin leaves;
``spill_fraction``: how fast a bow wave too big for the edge flows under it), so that
the Full-Cover baseline reproduces the paper's mean cleaning score:

    FC = boustrophedon sweep over the whole work area, repeated within a fixed 130 s
    budget with a sponge scrape after every pass; score = best CS over the stopping
    points (after each pass) within the budget; mean over a simple/complex mix.
    Targets: ketchup 53.99, peanut butter 11.28 (paper, Table I).

Nothing else is fitted and no other planner is ever run here.  The fit is a bisection on
log10(a) in [-2, 0.5] (CS falls monotonically as the film thickens).  Liquids, solids and
the unseen sauces keep their physical values.  The result is written atomically to
pushwiper/sim/materials.json with the residual and the rationale of every parameter.

Usage::

    python scripts/calibrate_materials.py            # fit and write (a few minutes, 2 cores)
    python scripts/calibrate_materials.py --physical # write the uncalibrated values only
    python scripts/calibrate_materials.py --check    # print FC CS of the frozen file
    python scripts/calibrate_materials.py --from-fit old.json  # re-freeze: reuse the fitted
        # adhesion scales of an earlier run, every other value from the physical defaults
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

TARGETS = {"ketchup": 53.99, "peanut_butter": 11.28}
BUDGET_S = 130.0
#: (layout kind, seed): the paper used 10 simple + 10 complex per material.
DEFAULT_CASES = tuple([("simple", s) for s in range(3)] + [("complex", s) for s in range(3)])


def fc_best_cs(
    material, layout: str, seed: int, budget_s: float = BUDGET_S, config=None
) -> tuple[float, list[float]]:
    """Best CS of repeated boustrophedon FC passes within ``budget_s`` (scrape after each)."""
    from pushwiper.baselines.full_cover import FullCoverPlanner
    from pushwiper.planar import PlanarPath
    from pushwiper.sim import SimConfig, StainEnv

    env = StainEnv(config or SimConfig())
    env.reset(seed=1000 + seed, options={"layout": layout, "material": material})
    planner = FullCoverPlanner("boustrophedon")
    path = PlanarPath.from_stroke(planner.plan(env.observation()))
    c = env.config
    cycle = path.duration + c.approach_retract_s + c.scrape_time_s + c.capture_plan_time_s
    scores: list[float] = []
    while env.sim_time_s + cycle <= budget_s + 1e-9:
        _, _, terminated, _, info = env.step(path)
        scores.append(info["cs"])
        if terminated:
            break
    return (max(scores) if scores else 0.0), scores


def mean_fc(material, cases=DEFAULT_CASES) -> tuple[float, list[float]]:
    best = [fc_best_cs(material, kind, seed)[0] for kind, seed in cases]
    return float(np.mean(best)), best


def scaled(base, a: float):
    """``base`` with film_deposit_m, smear_film_m and spill_fraction (capped at 1) times ``a``."""
    return replace(
        base,
        film_deposit_m=base.film_deposit_m * a,
        smear_film_m=base.smear_film_m * a,
        spill_fraction=min(1.0, base.spill_fraction * a),
    )


def fit(name: str, base, cases, iters: int, log) -> tuple[object, dict]:
    """Bisection on log10(a) so that the mean FC CS hits the target."""
    target = TARGETS[name]
    lo, hi = -2.0, 0.5
    history = []

    def score(loga: float) -> float:
        cs, per = mean_fc(scaled(base, 10.0**loga), cases)
        history.append({"adhesion_scale": 10.0**loga, "mean_cs": cs, "per_case": per})
        log(f"  {name}: a={10.0**loga:.4f} -> mean FC CS {cs:.2f} (target {target})")
        return cs

    s_lo, s_hi = score(lo), score(hi)
    if not (s_lo >= target >= s_hi):
        log(f"  {name}: target {target} outside [{s_hi:.2f}, {s_lo:.2f}]; taking the closest end")
    for _ in range(iters):
        if not (s_lo >= target >= s_hi):
            break
        mid = 0.5 * (lo + hi)
        s_mid = score(mid)
        if s_mid > target:
            lo, s_lo = mid, s_mid
        else:
            hi, s_hi = mid, s_mid
        if abs(s_mid - target) < 1.0:
            break
    best = min(history, key=lambda h: abs(h["mean_cs"] - target))
    fitted = scaled(base, best["adhesion_scale"])
    return fitted, {
        "parameter": "adhesion_scale a (film_deposit_m, smear_film_m, spill_fraction times a)",
        "fitted_value": best["adhesion_scale"],
        "film_deposit_m": [base.film_deposit_m, fitted.film_deposit_m],
        "smear_film_m": [base.smear_film_m, fitted.smear_film_m],
        "spill_fraction": [base.spill_fraction, fitted.spill_fraction],
        "target_mean_cs": target,
        "fitted_mean_cs": best["mean_cs"],
        "residual_cs": best["mean_cs"] - target,
        "per_case_cs": best["per_case"],
        "evaluations": history,
    }


def _fitted_rationale(why: dict, rep: dict) -> dict:
    name_target = rep["target_mean_cs"]
    note = (
        f"FITTED (adhesion scale a = {rep['fitted_value']:.4f} on the physical law) to the "
        f"paper's FC mean CS {name_target} (130 s budget, scrape after each pass; "
        f"residual {rep['residual_cs']:+.2f} CS). Physical start: "
    )
    why = dict(why)
    for key in ("film_deposit_m", "smear_film_m", "spill_fraction"):
        why[key] = note + why[key]
    return why


def main(argv: list[str] | None = None) -> int:
    from pushwiper._io import atomic_write_json
    from pushwiper.sim.materials import MATERIALS_JSON, _load, materials_document, physical_defaults

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--physical", action="store_true", help="write the physical values, no fit")
    ap.add_argument("--check", action="store_true", help="print FC CS of the frozen file")
    ap.add_argument("--iters", type=int, default=5, help="bisection steps per material")
    ap.add_argument("--cases", type=int, default=3, help="seeds per layout kind (simple, complex)")
    ap.add_argument("--out", default=str(MATERIALS_JSON))
    ap.add_argument("--from-fit", default=None, help="reuse the fit recorded in this file")
    args = ap.parse_args(argv)
    cases = tuple(
        [("simple", s) for s in range(args.cases)] + [("complex", s) for s in range(args.cases)]
    )

    def log(msg: str) -> None:
        print(msg, flush=True)

    if args.check:
        from pushwiper.sim import get_material

        for name in TARGETS:
            cs, per = mean_fc(get_material(name), cases)
            log(
                f"{name}: mean FC CS {cs:.2f} (paper {TARGETS[name]}), per case {np.round(per, 1).tolist()}"
            )
        return 0
    mats = physical_defaults()
    calibration: dict = {
        "method": __doc__.split("Usage::")[0].strip(),
        "budget_s": BUDGET_S,
        "cases": [list(c) for c in cases],
    }
    if args.from_fit:
        import json

        old = json.loads(open(args.from_fit).read())["calibration"]
        for name in TARGETS:
            base, why = mats[name]
            fitted = scaled(base, old[name]["fitted_value"])
            mats[name] = (fitted, _fitted_rationale(why, old[name]))
        calibration = dict(old)
        calibration["refrozen_from"] = str(args.from_fit)
    elif not args.physical:
        t0 = time.perf_counter()
        for name in TARGETS:
            base, why = mats[name]
            fitted, rep = fit(name, base, cases, args.iters, log)
            mats[name] = (fitted, _fitted_rationale(why, rep))
            calibration[name] = rep
        calibration["wall_time_s"] = time.perf_counter() - t0
        calibration["status"] = "calibrated"
    atomic_write_json(
        args.out, materials_document(mats, calibration if not args.physical else None)
    )
    _load.cache_clear()
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
