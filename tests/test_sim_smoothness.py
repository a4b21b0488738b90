"""The proxy's outcome is a smooth function of where a push goes (physical invariant).

Look-ahead planning (the teacher, policy_proxy, policy_guard) and imitation both assume
that a push moved by a millimetre does about what the push did: a proxy that is chaotic
at the scale of an imitation error would reward lucky noise.  Measured on the expert's
first push of 12 seeded cases (ketchup and peanut butter, simple and complex): a 1 mm
rigid shift changes the CS after the push by 0.7-2.2 points on average, a 3 cm shift by
3.9-13.3 (``scripts/push_outcome_spread.py`` gives the same comparison for policy
samples).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymunk")

from pushwiper.expert import ExpertPlanner
from pushwiper.sim import StainEnv
from pushwiper.stroke import Stroke

SHIFTS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))  # unit directions


def _shift_response(material: str, seed: int, step_m: float) -> float:
    """Mean |CS change| of one expert push (+ scrape) shifted rigidly by ``step_m`` along
    +-x and +-y of the capture frame, each in its own clone of the same state."""
    env = StainEnv()
    env.reset(seed=seed, options={"material": material, "layout": ("simple", "complex")[seed % 2]})
    stroke = ExpertPlanner(seed=seed).plan(env.observation())
    actions = np.asarray(stroke.actions)

    def cs_after(a: np.ndarray) -> float:
        twin = env.clone()
        _, _, _, _, info = twin.step(Stroke(a, bounds_m=stroke.bounds_m))
        return float(info["cs"])

    base = cs_after(actions)
    deltas = []
    for ux, uy in SHIFTS:
        moved = actions.copy()
        moved[:, 0] += ux * step_m
        moved[:, 1] += uy * step_m
        deltas.append(abs(cs_after(moved) - base))
    return float(np.mean(deltas))


@pytest.mark.parametrize("material", ["ketchup", "peanut_butter"])
def test_a_millimetre_moves_the_outcome_little_and_centimetres_move_it_more(material):
    near = [_shift_response(material, seed, 1e-3) for seed in (0, 1, 2)]
    far = [_shift_response(material, seed, 3e-2) for seed in (0, 1, 2)]
    assert max(near) < 4.0, f"1 mm shifts change one push's CS by {near} points"
    assert np.mean(near) < 2.5
    # and the outcome does depend on where the push goes (not a flat response)
    assert np.mean(far) > 3.0 * np.mean(near), (near, far)
