"""The diffusion policy with its samples scored in a proxy rebuilt from the mask.

The policy proposes, a physics model disposes: :class:`ProxyScoredPolicy` draws
``num_samples`` strokes from the diffusion policy for the observed mask, simulates each
(push + scrape) in a :class:`~pushwiper.sim.StainEnv` built from that binary mask alone,
and returns the stroke whose simulated line scores lowest by the look-ahead teacher's
score (:func:`pushwiper.teacher.state_score`: stain pixels and J = D + lambda K relative
to now, 1 for an unchanged state).  With ``depth=2`` (the default) every simulated
state where the stop rule does not yet hold is expanded once more by
``child_samples`` policy strokes drawn for its own mask, and a first stroke is valued by
the best state its line reaches (its own, or a child's); a state at the stop rule ends
its line, as in the teacher (both simulate through :func:`pushwiper.teacher.simulate_push`:
for solid pieces the stop is the pieces forming one region).

The rebuilt proxy knows only what a camera gives: the mask, the capture pose and the
material's name (its default layer thickness, a clean sponge).  It does not see the
episode's hidden state (paste volume per blob, film, what the sponge carries), which the
teacher reads; so it is a planner a real robot could run, given a stain type
(``material=``; kept for every stain but rigid pieces, so one paste's name can stand for
all of them).  Unbound, the proxy is rebuilt on the mask's pixel grid at the frame's
metres per pixel, centred; strokes go between ``obs.frame`` and that view at the same
pixels (:func:`pushwiper.frames.map_actions`), so a camera frame whose principal point is
off the image centre plans the same strokes in pixels.  It is
not the paper's method (the paper runs one policy sample); it is measured beside it
(docs/policy.md, "Closed loop in the proxy").

Cost per plan: one rebuild plus ``num_samples x (1 + child_samples)`` simulated pushes
at depth 2 (40 at the defaults; median 1.7 s for the first plan of 6 complex layouts on
the idle 2-core machine), ``num_samples`` at depth 1 (0.42 s), against ~10 ms for one
policy sample.  ``width=W`` expands only the W first strokes whose own state scores best
(``num_samples + W x child_samples`` pushes; ``width=3``: 0.52-0.69x the default's plan time
in ``benchmarks/bench_policy_proxy.py``, within noise of its cleaning scores).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from pushwiper._validate import as_mask, require_observation, seed_value
from pushwiper.errors import InvalidInputError, InvalidTypeError, NothingToClean, UnknownNameError
from pushwiper.frames import map_actions
from pushwiper.objective import _cost
from pushwiper.sim.config import TIMING_FIELDS
from pushwiper.stroke import Stroke
from pushwiper.teacher import simulate_push

if TYPE_CHECKING:
    from pushwiper.executor import Observation

log = logging.getLogger(__name__)

#: Regions below this [px] do not count in K (the detector's minimum, as the teacher).
MIN_REGION_PX = 40
#: First strokes a plan draws by default (``num_samples``).
NUM_SAMPLES = 8
#: Relative weight of J in the score (the teacher's default).
J_WEIGHT = 0.25
#: The SimConfig fields :meth:`ProxyScoredPolicy.bind` takes from the episode: what a
#: robot knows (camera, stop rule, its sponge, its timings); the contact physics and the
#: layout generator stay at their defaults, whatever the episode's overrides.
KNOWN_CONFIG_FIELDS = (
    "image_shape",
    "work_area_m",
    "sponge",
    "q_th_px",
    "q_th_shape",
    "scrape_after_step",
    "time_budget_s",
    *TIMING_FIELDS,
)


class ProxyScoredPolicy:
    """Diffusion-policy samples ranked by pushes simulated in a proxy rebuilt from the mask.

    Args:
        checkpoint_dir: policy checkpoint (None: the shipped one).
        num_samples: first strokes drawn per plan (K), 1..256.
        depth: pushes looked ahead, 1 or 2.
        child_samples: strokes drawn per expanded state at depth 2, 1..256.
        width: at depth 2, expand only the ``width`` first strokes whose own simulated
            state scores best (a beam; None: every first stroke not at the stop rule).
        material: stain material (name or :class:`~pushwiper.sim.Material`) the proxy is
            rebuilt with; None: the bound environment's (:meth:`bind`).  A paste or
            liquid given is kept by :meth:`bind` for every stain but rigid pieces, whose
            own material the solid stop rule reads too (a rigid one given is used only
            unbound): the planner then needs no stain type on pastes
            (``pushwiper eval --proxy_material``; docs/policy.md, "Without the stain's
            name").
        seed: seeds the policy's noise.
        env: a StainEnv (or sim executor) to :meth:`bind` to now.
    """

    name = "policy_proxy"

    def __init__(
        self,
        checkpoint_dir=None,
        *,
        num_samples: int = NUM_SAMPLES,
        depth: int = 2,
        child_samples: int = 4,
        width: int | None = None,
        material=None,
        seed: int | None = None,
        env=None,
    ) -> None:
        from pushwiper.policy.planner import Planner, _check_num_samples

        _check_num_samples(num_samples)
        _check_num_samples(child_samples, "child_samples")
        if isinstance(depth, bool) or depth not in (1, 2):
            raise InvalidInputError(f"depth must be 1 or 2, got {depth!r}")
        seed_value(seed)
        self.policy = Planner(checkpoint_dir, seed=seed, num_threads=1)
        self.num_samples = int(num_samples)
        self.depth = int(depth)
        self.child_samples = int(child_samples)
        if width is not None:
            _check_num_samples(width, "width")
            if width > num_samples:
                raise InvalidInputError(
                    f"width {width} is more than the num_samples {num_samples} first strokes; "
                    "a beam as wide as all of them is no beam: leave width None"
                )
        self.width = None if width is None else int(width)
        if material is not None:
            from pushwiper.sim import get_material

            material = get_material(material)  # an unknown name fails here, not at plan()
        self.material = material
        self._given_material = material  # kept by bind() unless the stain is rigid
        self._config = None
        self.stats = {"plans": 0, "simulated_strokes": 0}
        self._history: list[np.ndarray] = []  # earlier masks of the episode, newest first
        if env is not None:
            self.bind(env)

    def bind(self, env) -> ProxyScoredPolicy:
        """Take what a robot knows of ``env`` (a StainEnv, or a sim executor holding one
        as ``.env``): the material's *name* (its catalogue values, not a scaled copy the
        episode may run with; the ``material`` given at construction instead, unless the
        episode's is rigid), the camera, the stop rule, the sponge and the timings
        (:data:`KNOWN_CONFIG_FIELDS`; every other field at its default, not the
        episode's overrides); nothing of its state (each plan is seen from its observation's
        capture pose)."""
        from pushwiper.sim import SimConfig, StainEnv, get_material

        env = getattr(env, "env", env) if not isinstance(env, StainEnv) else env
        if not isinstance(env, StainEnv):
            raise InvalidTypeError(
                f"env must be a StainEnv or a sim executor, got {type(env).__name__}"
            )
        given = self._given_material
        if given is not None and not given.rigid and not env.material.rigid:
            self.material = given  # one paste's name standing for every paste
        else:
            try:
                self.material = get_material(env.material.name)
            except UnknownNameError:  # a material the catalogue does not hold: the one given
                self.material = env.material
        cfg = env.base_config
        self._config = SimConfig(**{k: getattr(cfg, k) for k in KNOWN_CONFIG_FIELDS})
        return self

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reseed the policy's noise and forget the masks seen."""
        self.policy.reset(seed)
        self._history = []

    def _remember(self, mask: np.ndarray) -> None:
        """Keep ``mask`` as the newest earlier mask, for a policy with an observation
        horizon (``n_obs_steps > 1``; nothing is kept otherwise)."""
        from pushwiper.policy.planner import remember

        self._history = remember(self._history, mask, self.policy.config.n_obs_steps)

    # -- the planner protocol ----------------------------------------------------------
    def plan(self, obs: Observation) -> Stroke:
        """The policy sample whose simulated line scores lowest (see the module)."""
        require_observation(obs, "ProxyScoredPolicy")
        mask = self._stain_mask(obs)
        base = self._rebuild(obs)
        view = base.frame  # the proxy's view: the same pixels as obs.frame
        if view == obs.frame:
            to_view = np.asarray
        else:  # a camera's frame (principal point off centre): same pixels, shifted metres

            def to_view(a):
                return map_actions(a, obs.frame, view)

        ref = (int(mask.sum()), max(float(_cost(mask, None, view, MIN_REGION_PX, 8)), 1e-9))
        firsts = self._samples(mask, obs, self.num_samples)
        lines = [self._simulate(base, Stroke(to_view(a), view.bounds_m), ref) for a in firsts]
        open_ = [
            i for i, (twin, _, terminal) in enumerate(lines) if twin is not None and not terminal
        ]
        if self.depth == 1:
            open_ = []
        elif self.width is not None and len(open_) > self.width:  # the beam: best own scores
            keep = sorted(open_, key=lambda i: lines[i][1])[: self.width]
            open_ = sorted(keep)  # expanded in draw order: the same noise as without a beam
        scores = [np.inf if twin is None else score for twin, score, _ in lines]
        for i in open_:
            twin = lines[i][0]
            for a2 in self._samples(twin.mask(), obs, self.child_samples, [mask, *self._history]):
                _, s2, _ = self._simulate(twin, Stroke(to_view(a2), view.bounds_m), ref)
                if s2 is not None:
                    scores[i] = min(scores[i], s2)
        # the first lowest; the first sample if every one left the work area in the proxy
        i = int(np.argmin(scores))
        self._remember(mask)
        self.stats["plans"] += 1
        meta = {"planner": self.name, "proxy_score": float(scores[i])}
        return Stroke(firsts[i], obs.frame.bounds_m, {**meta, "num_samples": self.num_samples})

    @staticmethod
    def _stain_mask(obs) -> np.ndarray:
        """``obs.mask`` checked (:func:`~pushwiper._validate.as_mask`: bool, or uint8 0/1 or
        0/255 as every planner takes it) and holding stain (NothingToClean if none)."""
        mask = as_mask(obs.mask, "obs.mask")
        if not mask.any():
            raise NothingToClean("the mask holds no stain pixel: nothing to plan")
        return mask

    def _samples(self, mask: np.ndarray, obs, k: int, history=None) -> np.ndarray:
        """(k, 16, 3) policy strokes for ``mask`` in metres of ``obs.frame``; ``history``
        (the masks before ``mask``, newest first) defaults to the episode's so far."""
        past = self._history if history is None else history
        return self.policy.sample_strokes(
            mask, obs.T_base_cap, obs.frame, num_samples=k, history=past
        )

    def _simulate(self, env, stroke: Stroke, ref: tuple[int, float]):
        """(twin, score, terminal) after ``stroke`` in a clone of ``env``; Nones if refused."""
        out = simulate_push(env, stroke, ref, min_region_px=MIN_REGION_PX, j_weight=J_WEIGHT)
        if out is None:
            return None, None, None
        self.stats["simulated_strokes"] += 1
        return out

    # -- internals ---------------------------------------------------------------------
    def _rebuild(self, obs):
        """A fresh proxy holding ``obs.mask`` as its layout, seen as ``obs`` is."""
        from pushwiper.sim import SimConfig, StainEnv

        if self.material is None:
            raise InvalidInputError(
                "ProxyScoredPolicy needs the stain's material: pass material= or bind(env)"
            )
        if self._config is not None:
            # the observation's capture pose (a camera gives it), which is the bound one
            # unless the episode moved the camera since bind()
            config, capture = self._config, np.asarray(obs.T_base_cap, dtype=float)
            if tuple(config.image_shape) != tuple(obs.frame.image_shape):
                raise InvalidInputError(
                    f"obs.frame's image_shape {obs.frame.image_shape} is not the bound "
                    f"proxy's {tuple(config.image_shape)}"
                )
        else:  # an orthographic view of the capture plane, as the proxy's camera
            f = obs.frame
            h, w = f.image_shape
            config = SimConfig(image_shape=(h, w), work_area_m=(w * f.sx, h * f.sy))
            capture = None
        env = StainEnv(config)
        options = {"layout": np.asarray(obs.mask, dtype=bool), "material": self.material}
        if capture is not None:
            options["capture_pose"] = capture
        env.reset(seed=0, options=options)
        return env


__all__ = ["ProxyScoredPolicy"]
