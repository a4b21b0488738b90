"""``plan_stroke(mask)`` and the :class:`Planner` behind it.

The planner loads a checkpoint once (the shipped default lazily, cached) and owns its
RNG.  One plan: resize the mask to 96 x 96 (:func:`pushwiper.maskops.resize_mask`: area
average, a cell is stain when more than half of it is), encode
it once, compute every block's FiLM for all 10 DDIM steps in one batch, run the 10 U-Net
steps on K noise samples in one batch, unnormalise, map from the training frame to the caller's frame
and, for K > 1, return the sample whose mask-space predicted push
(:func:`pushwiper.maskops.predict_push`) gives the lowest ``J = D + lambda K``:
the policy's multimodality is used, not averaged away.  The mask is validated once, in
:meth:`Planner.plan_mask`; the resampling and the ranking use the trusted kernels of
:mod:`pushwiper.maskops` and :mod:`pushwiper.objective`.

Speed (see :mod:`pushwiper.policy.fast`): each plan runs at its own intra-op thread count
(``num_threads``; by default 1 for K <= 8 on CPU, restored afterwards), and the U-Net
step is traced + frozen per batch size on first use (``jit=True``; ``jit=False`` runs the
eager modules).  Both paths give the same actions for the same seed (bit-identical at
K = 1, within 1e-6 of the normalised actions at K > 1).
"""

from __future__ import annotations

import functools
import logging
import os
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pushwiper._validate import as_array, as_mask, require_observation, seed_value
from pushwiper.errors import InvalidInputError, InvalidTypeError, NothingToClean
from pushwiper.frames import (
    DEFAULT_WORK_AREA_M,
    CaptureFrame,
    capture_state,
    default_capture_pose,
    map_actions,
)
from pushwiper.maskops import _predict, _resize, _start_overlap
from pushwiper.objective import _cost
from pushwiper.stroke import Stroke

if TYPE_CHECKING:
    from pushwiper.executor import Observation

_LOG = logging.getLogger(__name__)

#: A sample whose first sponge face covers more stain than this fraction is ranked last.
MAX_START_OVERLAP = 0.1
#: Largest ``num_samples`` accepted (each sample costs a U-Net batch row per DDIM step).
MAX_SAMPLES = 256
#: Largest ``num_threads`` accepted.
MAX_THREADS = 256
#: The checkpoint shipped in the package.
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "pushwiper_dp"


def _resolve(checkpoint_dir: str | os.PathLike | None) -> Path:
    """Accept a pretrained_model dir, a training output dir, or None (shipped default)."""
    if checkpoint_dir is None:
        return DEFAULT_CHECKPOINT
    if not isinstance(checkpoint_dir, (str, os.PathLike)):
        raise InvalidTypeError(
            f"the checkpoint must be a folder path (str or os.PathLike), got "
            f"{type(checkpoint_dir).__name__}"
        )
    p = Path(checkpoint_dir)
    for cand in (p, p / "pretrained_model", p / "last" / "pretrained_model"):
        if (cand / "config.json").exists():
            return cand
    return p  # load_checkpoint raises a CheckpointError naming it


def _check_device(device: object, torch) -> None:
    """``device`` must be ``"cpu"``, ``"cuda"`` or ``"cuda:N"`` that torch can use, as
    :class:`~pushwiper.policy.config.TrainConfig` takes them (checked before any
    weight is loaded: torch's own errors name no argument)."""
    if not isinstance(device, str) or not (
        device in ("cpu", "cuda") or (device.startswith("cuda:") and device[5:].isdigit())
    ):
        raise InvalidInputError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    if device.startswith("cuda"):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = int(device[5:]) if ":" in device else 0
        if index >= count:
            raise InvalidInputError(
                f"device {device!r} was asked for but torch sees {count} CUDA device(s)"
            )


class Planner:
    """Diffusion-policy stroke planner.

    Args:
        checkpoint_dir: checkpoint folder (``config.json`` + ``model.safetensors``), a
            ``pushwiper train`` output folder, or None for the shipped default.
        device: torch device, ``"cpu"``, ``"cuda"`` or ``"cuda:N"`` (refused by name
            when torch cannot use it).
        seed: seeds the planner's RNG (per-call ``seed`` overrides it for that call).
        num_threads: torch intra-op threads used while sampling, restored after each
            call (torch's inter-op pool is untouched).  None = automatic: 1 for K <= 8
            samples on CPU (a small network is fastest on one thread, and robust to a
            busy machine), torch's current setting otherwise.
        num_samples: samples drawn per :meth:`plan` call (best by predicted J).
        jit: trace + freeze the U-Net step per batch size on first use (eager if
            tracing fails); False runs the eager modules.
    """

    name = "policy"

    def __init__(
        self,
        checkpoint_dir: str | os.PathLike | None = None,
        *,
        device: str = "cpu",
        seed: int | None = None,
        num_threads: int | None = None,
        num_samples: int = 1,
        jit: bool = True,
    ) -> None:
        if num_threads is not None and (
            isinstance(num_threads, bool)
            or not isinstance(num_threads, (int, np.integer))
            or not 1 <= num_threads <= MAX_THREADS
        ):
            raise InvalidInputError(
                f"num_threads must be None or an integer in [1, {MAX_THREADS}], got {num_threads!r}"
            )
        _check_num_samples(num_samples)
        if not isinstance(jit, bool):
            raise InvalidInputError(f"jit must be a bool, got {jit!r}")
        seed_value(seed)
        from pushwiper._deps import require

        torch = require("torch", extra="policy")  # an ImportError naming the extra
        _check_device(device, torch)
        from pushwiper.policy.checkpoint import load_checkpoint
        from pushwiper.policy.ddim import DDIM

        self.num_threads = None if num_threads is None else int(num_threads)
        self.jit = jit
        self.checkpoint_dir = _resolve(checkpoint_dir)
        self.model, self.meta = load_checkpoint(self.checkpoint_dir, device)
        self.config = self.meta.policy
        self.device = device
        c = self.config
        self.ddim = DDIM(
            c.num_train_timesteps, c.num_inference_steps, c.beta_schedule, c.clip_sample
        )
        self.train_frame96 = self.meta.frame.resized(tuple(c.image_shape))
        self._torch_gen = torch.Generator(device=device)
        self.rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._warned_p_cap = False  # _state warns once per planner
        self.num_samples = int(num_samples)
        self._history: list[np.ndarray] = []  # plan()'s previous masks, newest first
        self._denoiser = None
        if jit:
            from pushwiper.policy.fast import TracedDenoiser

            self._denoiser = TracedDenoiser(self.model.unet)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, **kwargs) -> Planner:
        """Load a checkpoint folder written by :meth:`save_pretrained` or ``pushwiper train``
        (``config.json`` + ``model.safetensors``); ``kwargs`` go to :class:`Planner`."""
        return cls(path, **kwargs)

    def save_pretrained(self, path: str | os.PathLike) -> Path:
        """Write this planner's checkpoint (``model.safetensors`` + ``config.json``, the
        same format as training writes; nothing pickled, no traced artefact) to ``path``.

        Returns the folder.  :meth:`from_pretrained` of it plans the same strokes.
        """
        from pushwiper.policy.checkpoint import save_checkpoint

        return save_checkpoint(path, self.model.state_dict(), self.meta)

    # -- public -------------------------------------------------------------------------
    def plan(self, obs: Observation) -> Stroke:
        """StrokePlanner protocol: plan from an Observation (mask, T_base_cap, frame).

        A checkpoint with ``n_obs_steps > 1`` also sees the masks of this planner's
        earlier :meth:`plan` calls since the last :meth:`reset` (one episode)."""
        require_observation(obs, "Planner")
        history = self._history if self.config.n_obs_steps > 1 else None
        stroke = self.plan_mask(
            obs.mask, obs.T_base_cap, obs.frame, num_samples=self.num_samples, history=history
        )
        self._history = remember(self._history, obs.mask, self.config.n_obs_steps)
        return stroke

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reseed the planner's RNG and forget the masks :meth:`plan`
        saw (the loaded weights are kept)."""
        self.rng = np.random.default_rng(seed_value(seed))
        self._history = []

    def plan_mask(
        self,
        mask: np.ndarray,
        p_cap: np.ndarray | None = None,
        frame: CaptureFrame | None = None,
        *,
        seed: int | None = None,
        num_samples: int = 1,
        history: Sequence[np.ndarray] | None = None,
    ) -> Stroke:
        """Plan one stroke for ``mask`` (bool H x W, True = stain); see :func:`plan_stroke`.

        ``history``: the episode's earlier masks, newest first, each of ``mask``'s shape
        and frame; read only by a checkpoint with ``n_obs_steps > 1`` (missing ones
        repeat the oldest given, or ``mask`` itself)."""
        m, frame = self._check_input(mask, frame, num_samples, seed)
        past = self._check_history(history, m.shape)
        m96, f96, actions = self._strokes(
            m, self._state(p_cap), frame, int(num_samples), seed, past
        )
        best = 0
        scores = None
        if num_samples > 1:
            scores = self._score(m96, actions, f96)
            best = int(np.argmin(scores))
        out = actions[best]
        meta = {
            "planner": "policy",
            "checkpoint": str(self.checkpoint_dir),
            "num_samples": int(num_samples),
        }
        if scores is not None:
            meta["score"] = float(scores[best])
        return Stroke(out, frame.bounds_m, meta)

    def sample_strokes(
        self,
        mask: np.ndarray,
        p_cap: np.ndarray | None = None,
        frame: CaptureFrame | None = None,
        *,
        num_samples: int = 1,
        seed: int | None = None,
        history: Sequence[np.ndarray] | None = None,
    ) -> np.ndarray:
        """(K, 16, 3) policy strokes for ``mask`` in metres of ``frame``, unranked: the
        samples :meth:`plan_mask` chooses among (same arguments and defaults)."""
        m, frame = self._check_input(mask, frame, num_samples, seed)
        past = self._check_history(history, m.shape)
        return self._strokes(m, self._state(p_cap), frame, int(num_samples), seed, past)[2]

    def sample(
        self, mask96: np.ndarray, state7: np.ndarray, num_samples: int, seed: int | None = None
    ) -> np.ndarray:
        """(K, 16, 3) float64 strokes in metres of the *training* frame.

        ``mask96`` is (H, W) at the policy's resolution, or (n_obs_steps, H, W) for a
        checkpoint with an observation horizon (current mask first).  Runs at the
        planner's intra-op thread count (``num_threads``; None: 1 for K <= 8 on CPU)
        and restores torch's setting afterwards."""
        import torch

        from pushwiper.policy.fast import default_threads, intra_op_threads

        seed = int(self.rng.integers(2**63 - 1)) if seed is None else int(seed)
        threads = self.num_threads
        if threads is None:
            threads = default_threads(num_samples, self.device)
        with self._lock, intra_op_threads(threads), torch.inference_mode():
            self._torch_gen.manual_seed(seed)
            c = self.config
            mt = torch.as_tensor(mask96, dtype=torch.float32, device=self.device)
            mt = mt[None, None] if mt.ndim == 2 else mt[None]
            if mt.ndim != 4 or mt.shape[1] != c.n_obs_steps:
                raise InvalidInputError(
                    f"mask96 must hold {c.n_obs_steps} mask(s) for this checkpoint, got "
                    f"shape {tuple(mask96.shape)}"
                )
            st = torch.as_tensor(
                self.meta.state_normalizer.normalize(state7)[None],
                dtype=torch.float32,
                device=self.device,
            )
            cond = self.model.encode(mt, st)  # (1, G): the mask is encoded once
            x = torch.randn(
                (num_samples, c.horizon, c.action_dim),
                generator=self._torch_gen,
                device=self.device,
            )
            steps = self.ddim.timesteps.tolist()
            if self._denoiser is None:
                # FiLM of every block for all DDIM steps at once: (steps * K, C, 1) per block
                ts = torch.as_tensor(steps, device=self.device).repeat_interleave(num_samples)
                films = self.model.unet.films(ts, cond.expand(len(steps) * num_samples, -1))
                per_step = {
                    t: [
                        (
                            sc[i * num_samples : (i + 1) * num_samples],
                            b[i * num_samples : (i + 1) * num_samples],
                        )
                        for sc, b in films
                    ]
                    for i, t in enumerate(steps)
                }
                x = self.ddim.sample(lambda xt, t: self.model.unet(xt, films=per_step[t]), x)
            else:
                # the FiLM does not depend on the sample: (1, C, 1) per block and step,
                # broadcast over the K samples inside the traced step
                ts = torch.as_tensor(steps, device=self.device)
                films = self.model.unet.films(ts, cond.expand(len(steps), -1))
                split = {
                    t: ([sc[i : i + 1] for sc, _ in films], [b[i : i + 1] for _, b in films])
                    for i, t in enumerate(steps)
                }
                den = self._denoiser
                x = self.ddim.sample(lambda xt, t: den(xt, *split[t]), x)
            if c.clip_sample:
                x = x.clamp(-1.0, 1.0)
            y = x.cpu().numpy().astype(np.float64)
        return self.meta.action_normalizer.unnormalize(y)

    def score(
        self, mask96: np.ndarray, actions: np.ndarray, frame96: CaptureFrame | None = None
    ) -> np.ndarray:
        """(K,) ranking cost of candidate strokes on the policy-resolution mask.

        ``actions`` are in metres of ``frame96`` (the capture frame at the policy's
        resolution; None: the training frame).  The cost is the predicted J [m] after the
        push (:func:`pushwiper.maskops.predict_push`), plus 1 for a stroke whose first
        sponge face covers more than ``MAX_START_OVERLAP`` of stain (it would not start
        outside the stain): such a stroke wins only if every sample does so.
        """
        f96 = self.train_frame96 if frame96 is None else frame96
        if not isinstance(f96, CaptureFrame):
            raise InvalidInputError(f"frame96 must be a CaptureFrame, got {type(f96).__name__}")
        m = as_mask(mask96, "mask96")
        a = as_array(actions, "actions", shape=(None, None, 3))
        if a.shape[1] < 2:
            raise InvalidInputError(f"actions must hold at least 2 per stroke, got {a.shape[1]}")
        if m.shape != f96.image_shape:
            raise InvalidInputError(
                f"mask96 shape {m.shape} does not match the frame's image_shape {f96.image_shape}"
            )
        return self._score(m, a, f96)

    def _score(self, m96: np.ndarray, actions: np.ndarray, f96: CaptureFrame) -> np.ndarray:
        """:meth:`score` of a validated mask and (K, n, 3) float actions."""
        out = np.empty(len(actions))
        for i, a in enumerate(actions):
            pred = _predict(m96, a, f96)
            j = _cost(pred, None, f96, 1, 8) if pred.any() else 0.0
            overlap = _start_overlap(m96, a, f96)
            out[i] = j + (1.0 if overlap > MAX_START_OVERLAP else 0.0)
        return out

    # -- internals ----------------------------------------------------------------------
    def _check_input(self, mask, frame, num_samples, seed) -> tuple[np.ndarray, CaptureFrame]:
        """The validated mask and its frame (None: the proxy's orthographic frame)."""
        m = as_mask(mask)
        if not m.any():
            raise NothingToClean("the mask holds no stain pixel: nothing to plan")
        if frame is None:
            frame = CaptureFrame.orthographic(m.shape, DEFAULT_WORK_AREA_M)
        elif not isinstance(frame, CaptureFrame):
            raise InvalidInputError(f"frame must be a CaptureFrame, got {type(frame).__name__}")
        elif frame.image_shape != m.shape:
            raise InvalidInputError(
                f"mask shape {m.shape} does not match frame.image_shape {frame.image_shape}"
            )
        _check_num_samples(num_samples)
        seed_value(seed)
        return m, frame

    def _check_history(self, history, shape: tuple[int, int]) -> list[np.ndarray]:
        """The validated earlier masks (newest first) a checkpoint with an observation
        horizon reads ([] when it has none); ``history`` is checked either way."""
        if history is None:
            return []
        if isinstance(history, np.ndarray) or not isinstance(history, Sequence):
            raise InvalidInputError(
                f"history must be a sequence of masks (newest first), got {type(history).__name__}"
            )
        past = [as_mask(h, f"history[{i}]") for i, h in enumerate(history)]
        for i, h in enumerate(past):
            if h.shape != shape:
                raise InvalidInputError(
                    f"history[{i}] has shape {h.shape}, expected the mask's {shape}"
                )
        return past[: self.config.n_obs_steps - 1]

    def _strokes(
        self,
        m: np.ndarray,
        state: np.ndarray,
        frame: CaptureFrame,
        k: int,
        seed,
        past: Sequence[np.ndarray] = (),
    ):
        """(mask96, frame96, (k, 16, 3) strokes in metres of ``frame``) for a valid mask
        (and, for an observation horizon, its validated earlier masks)."""
        shape = tuple(self.config.image_shape)
        m96 = _policy_mask(m, shape)
        obs = m96
        if self.config.n_obs_steps > 1:
            stack = [m96, *(_policy_mask(h, shape) for h in past)]
            stack += [stack[-1]] * (self.config.n_obs_steps - len(stack))
            obs = np.stack(stack)
        actions = self.sample(obs, state, k, seed)  # (K, 16, 3), training frame
        f96 = frame.resized(shape)
        return m96, f96, map_actions(actions, self.train_frame96, f96)  # frame's metres

    def _state(self, p_cap: object) -> np.ndarray:
        """(7,) condition of ``p_cap`` (None: the default capture pose), its quaternion's
        sign fixed as in the demonstrations (:func:`~pushwiper.frames.capture_state`)."""
        state = capture_state(default_capture_pose() if p_cap is None else p_cap)
        if not self._warned_p_cap:
            far = _outside_demonstrations(state, self.meta.state_normalizer)
            if far:
                self._warned_p_cap = True
                key = (str(self.checkpoint_dir), tuple(f.split(" ", 1)[0] for f in far))
                first = key not in _P_CAP_WARNED
                _P_CAP_WARNED.add(key)
                _LOG.log(
                    logging.WARNING if first else logging.DEBUG,
                    "p_cap lies outside the capture poses this checkpoint was trained on "
                    "(%s); the policy extrapolates (warned once per checkpoint and "
                    "dimension in this process)",
                    "; ".join(far),
                )
        return state


#: (checkpoint folder, dimensions) whose out-of-range p_cap was warned about.
_P_CAP_WARNED: set[tuple[str, tuple[str, ...]]] = set()

#: Names of the (7,) p_cap condition's dimensions.
STATE_NAMES = ("x", "y", "z", "qx", "qy", "qz", "qw")
#: _outside_demonstrations: share of a dimension's demonstrated span it may lie beyond it.
STATE_RANGE_SLACK = 0.25
#: _outside_demonstrations: tolerance of a dimension constant in the demonstrations.
STATE_CONSTANT_TOL = 1e-3


def _outside_demonstrations(state: np.ndarray, normalizer) -> list[str]:
    """Dimensions of ``state`` (p_cap, as :func:`~pushwiper.frames.capture_state`) more
    than ``STATE_RANGE_SLACK`` of their span outside the demonstrations' range, or, for
    a dimension constant there (a camera looking straight down has qz = qw = 0), more
    than ``STATE_CONSTANT_TOL`` from its value: each as "name = value (range lo..hi)"."""
    lo, hi = normalizer.min, normalizer.max
    span = hi - lo
    const = normalizer.constant
    slack = np.where(const, STATE_CONSTANT_TOL, STATE_RANGE_SLACK * span)
    out = (state < lo - slack) | (state > hi + slack)
    return [
        f"{STATE_NAMES[i]} = {state[i]:.4g} (trained on {lo[i]:.4g}..{hi[i]:.4g})"
        for i in np.nonzero(out)[0].tolist()
    ]


def remember(history: list[np.ndarray], mask: np.ndarray, n_obs_steps: int) -> list[np.ndarray]:
    """``history`` (an episode's earlier masks, newest first) with a copy of ``mask``
    put in front, kept to the ``n_obs_steps - 1`` masks a policy reads ([] for 1)."""
    if n_obs_steps <= 1:
        return []
    return [np.array(mask, dtype=bool), *history][: n_obs_steps - 1]


def _policy_mask(m: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``m`` resized to the policy's ``shape``; a stain smaller than half a policy pixel
    keeps any coverage (so a non-empty mask stays non-empty)."""
    m96 = _resize(m, shape)
    if not m96.any() and m.any():
        m96 = _resize(m, shape, threshold=0.0)
    return m96


def _check_num_samples(num_samples: object, name: str = "num_samples") -> None:
    if isinstance(num_samples, bool) or not isinstance(num_samples, (int, np.integer)):
        raise InvalidInputError(f"{name} must be an integer >= 1, got {num_samples!r}")
    if not 1 <= num_samples <= MAX_SAMPLES:
        raise InvalidInputError(f"{name} must be in [1, {MAX_SAMPLES}], got {num_samples}")


@functools.lru_cache(maxsize=4)
def _cached_planner(path: str) -> Planner:
    return Planner(path)


def default_planner() -> Planner:
    """The shipped checkpoint's planner, loaded on first use and cached."""
    return _cached_planner(str(DEFAULT_CHECKPOINT))


def plan_stroke(
    mask: np.ndarray,
    p_cap: np.ndarray | None = None,
    frame: CaptureFrame | None = None,
    *,
    seed: int | None = None,
    num_samples: int = 1,
    policy: Planner | str | os.PathLike | None = None,
) -> Stroke:
    """Plan one segmented push for a stain mask with the diffusion policy.

    Args:
        mask: (H, W) bool, True = stain (uint8 0/1 or 0/255 accepted); any size,
            resized to 96 x 96 by :func:`pushwiper.maskops.resize_mask` (a cell is
            stain when more than half of it is).
        p_cap: capture pose as 4x4 ``T_base_cap`` or (7,) (x, y, z, qx, qy, qz, qw);
            None = :func:`pushwiper.frames.default_capture_pose`.
        frame: pixel <-> metre map of ``mask``; None = the proxy's orthographic
            0.50 x 0.40 m frame of the mask's shape.
        seed: makes this call deterministic (None: the planner's RNG).
        num_samples: K strokes drawn in one batch; the one with the lowest predicted
            J after a mask-space push, among those starting outside the stain, is
            returned (:meth:`Planner.score`).
        policy: a :class:`Planner` or a checkpoint folder; None = the shipped default.

    Returns:
        A :class:`~pushwiper.stroke.Stroke` of 16 actions (x [m], y [m], dtheta [rad]) in
        the capture frame of ``frame``, inside its work area.

    Raises:
        NothingToClean: the mask has no stain pixel.
        InvalidInputError (ValueError): wrong mask shape/values, frame shape mismatch,
            bad num_samples.  InvalidTypeError (TypeError): mask not a bool/uint8 array.
        CheckpointError: the checkpoint is missing, of another version or shape.
    """
    if policy is None:
        planner = default_planner()
    elif isinstance(policy, Planner):
        planner = policy
    else:
        planner = _cached_planner(str(_resolve(policy)))
    return planner.plan_mask(mask, p_cap, frame, seed=seed, num_samples=num_samples)
