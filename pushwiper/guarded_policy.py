"""The diffusion policy with a one-push guard against ending the gathering early.

Where the plain policy loses its peanut-butter points (docs/policy_experiments.md,
"Where the plain policy's peanut-butter points go"): a third of its first pushes bring
the stain below the stop rule's threshold in one push while a quarter of it is still on
the table, and the gathering ends there with a large pile.  :class:`GuardedPolicy` draws
policy samples one at a time (at most ``num_samples``), pushes each (push + scrape) in a
proxy rebuilt from the binary mask, as :class:`~pushwiper.proxy_scored.ProxyScoredPolicy`
does, and plays the first one that does not end the gathering with more than
``max_left`` of the current stain pixels left; if every draw would, the one that leaves
the fewest.

Solid pieces keep their area, so no push of theirs ends the gathering early; ending it
(the pieces forming one region) is the goal.  The paper views every push as a local step
that lowers the aggregation objective J = D + lambda K (Sec. III-B), and for pieces the
guard holds the policy to it: it plays the first draw that, in the rebuilt proxy, joins
the pieces into one region or lowers J (counted after the detector's closing, as the
solid stop rule counts), else the draw that leaves the lowest J.  Without it the policy,
which has seen only pastes, plays many strokes that move no piece (docs/policy.md).

Like ProxyScoredPolicy it reads only what a camera gives (the mask, the capture pose,
the material's name), so a robot could run it; it is not the paper's one-sample policy,
which stays the default Push-Wiper planner.  Given ``material="peanut_butter"`` it
rebuilds every paste as peanut butter and needs the stain's name only to tell solid
pieces: on the training pastes that keeps its gain (docs/policy.md, "Without the
stain's name").  Cost per plan: one rebuild plus 1 to
``num_samples`` simulated pushes, against ``num_samples`` for ProxyScoredPolicy at
depth 1 and ``num_samples x (1 + child_samples)`` at depth 2.  Measured in
docs/policy.md ("Closed loop in the proxy").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pushwiper._validate import in_range, require_observation
from pushwiper.frames import map_actions
from pushwiper.maskops import close_gaps
from pushwiper.proxy_scored import ProxyScoredPolicy
from pushwiper.stop_rule import SOLID_CLOSE_PX
from pushwiper.stroke import Stroke

if TYPE_CHECKING:
    from pushwiper.executor import Observation

#: Default share of the current stain a push may leave when it ends the gathering.
MAX_LEFT = 0.10


class GuardedPolicy(ProxyScoredPolicy):
    """Diffusion-policy samples, the first that does not end the gathering early.

    Args:
        checkpoint_dir: policy checkpoint (None: the shipped one).
        num_samples: most samples drawn per plan, 1..256.
        max_left: a paste push that ends the gathering (the stop rule holds after it in
            the rebuilt proxy) is refused when it leaves more than this fraction of the
            current stain pixels, in [0, 1] (1: no paste push is refused, the plain
            policy's first sample).  Solid pushes are refused when they do not lower J,
            whatever ``max_left``.
        material, seed, env: as for :class:`~pushwiper.proxy_scored.ProxyScoredPolicy`.
    """

    name = "policy_guard"

    def __init__(
        self,
        checkpoint_dir=None,
        *,
        num_samples: int = 4,
        max_left: float = MAX_LEFT,
        material=None,
        seed: int | None = None,
        env=None,
    ) -> None:
        self.max_left = in_range(max_left, "max_left", 0.0, 1.0)
        super().__init__(
            checkpoint_dir,
            num_samples=num_samples,
            depth=1,
            material=material,
            seed=seed,
            env=env,
        )
        self.stats["refused"] = 0

    def plan(self, obs: Observation) -> Stroke:
        """The first policy sample that does not end the gathering early; for solid
        pieces the first that gathers them (see the module)."""
        require_observation(obs, "GuardedPolicy")
        mask = self._stain_mask(obs)
        base = self._rebuild(obs)
        view = base.frame
        n_now = int(mask.sum())
        ref = (n_now, 1.0)  # the teacher's score is not used here: no J of the mask now
        rigid = bool(base.material.rigid)
        first = fewest = best_solid = None
        j_now = self._solid_cost(base.mask(), view) if rigid else 0.0
        for k in range(self.num_samples):
            a = self._samples(mask, obs, 1)[0]
            first = a if first is None else first
            a_view = a if view == obs.frame else map_actions(a, obs.frame, view)
            twin, _, terminal = self._simulate(base, Stroke(a_view, view.bounds_m), ref)
            if twin is None:  # the proxy refused it (it leaves the work area)
                continue
            if rigid:  # pieces: the first push that gathers them, else the most gathering
                j = self._solid_cost(twin.mask(), view)
                if terminal or j < j_now:
                    return self._stroke(a, obs, k + 1, None, j)
                self.stats["refused"] += 1
                if best_solid is None or j < best_solid[0]:
                    best_solid = (j, a, k + 1)
                continue
            left = int(np.count_nonzero(twin.mask())) / n_now
            if not terminal or left <= self.max_left:
                return self._stroke(a, obs, k + 1, left)
            self.stats["refused"] += 1
            if fewest is None or left < fewest[0]:
                fewest = (left, a, k + 1)
        if best_solid is not None:
            return self._stroke(best_solid[1], obs, self.num_samples, None, best_solid[0])
        if fewest is None:  # every draw left the work area in the proxy: the first one
            return self._stroke(first, obs, self.num_samples, None)
        return self._stroke(fewest[1], obs, self.num_samples, fewest[0])

    @staticmethod
    def _solid_cost(mask: np.ndarray, frame) -> float:
        """J = D + lambda K [m] of solid pieces, counted after the detector's closing."""
        from pushwiper.objective import aggregation_cost

        return aggregation_cost(close_gaps(mask, SOLID_CLOSE_PX), frame=frame)

    def _stroke(
        self, a: np.ndarray, obs, draws: int, left: float | None, j: float | None = None
    ) -> Stroke:
        self._remember(self._stain_mask(obs))
        self.stats["plans"] += 1
        meta = {"planner": self.name, "draws": int(draws), "max_left": self.max_left}
        if left is not None:
            meta["left_in_proxy"] = float(left)  # share of the stain pixels left
        if j is not None:
            meta["j_in_proxy"] = float(j)  # solid pieces: J [m] after the push
        return Stroke(a, obs.frame.bounds_m, meta)


__all__ = ["MAX_LEFT", "GuardedPolicy"]
