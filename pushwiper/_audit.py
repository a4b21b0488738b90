"""The reliability audit: public entry points called with bad (and good) input.

Length (~720 lines), one module: a catalogue rather than logic.  The classifier is
~60 lines; the rest is one generator of cases per group of public entry points, read as
one list (the regression record of the reliability issue) and selected by group name in
:func:`run_audit`.

Every call is classified as

- ``clear``: refused with a :class:`~pushwiper.errors.PushWiperError` (bad input);
- ``correct``: returned a result that passes the call's independent check;
- ``silent``: returned although the input must be refused, or a result that fails its
  check (silently wrong or silently accepted);
- ``crash``: raised anything else (a raw internal exception) or ran past the time limit.

``python -m pushwiper._audit`` prints the counts per class and entry point (and the
CLI matrix of ``tests/test_cli_errors.py`` is the CLI half of the audit).  The test
``tests/test_reliability_audit.py`` runs it and requires 0 ``silent`` and 0 ``crash``.
Internal module: its cases are the regression record of the reliability issue.
"""

from __future__ import annotations

import json
import math
import signal
import tempfile
import threading
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Seconds one call may take before it counts as a hang (a crash).
CALL_LIMIT_S = 10.0


@dataclass
class Case:
    """One audited call: ``expect`` is "error" (must be refused), "ok" (must succeed and
    pass ``check``) or "either" (a clear error or a checked result)."""

    entry: str
    label: str
    call: Callable[[], object]
    expect: str = "error"
    check: Callable[[object], bool] | None = None


class _Hang(Exception):
    pass


def classify(case: Case) -> tuple[str, str]:
    """-> (class, detail) of one call."""
    from pushwiper.errors import PushWiperError

    use_alarm = threading.current_thread() is threading.main_thread()
    if use_alarm:

        def on_alarm(signum, frame):
            raise _Hang

        old = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, CALL_LIMIT_S)
    try:
        result = case.call()
    except _Hang:
        return "crash", f"hang over {CALL_LIMIT_S} s"
    except PushWiperError as exc:
        if case.expect == "ok":
            return "silent", f"refused a valid input: {exc}"
        return "clear", str(exc)
    except Exception as exc:
        return "crash", f"{type(exc).__name__}: {exc}"
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
    if case.expect == "error":
        return "silent", f"accepted: returned {type(result).__name__}"
    if case.check is not None:
        try:
            passed = bool(case.check(result))
        except Exception as exc:  # a result the check cannot even read
            passed = False
            return "silent", f"the result fails its check ({type(exc).__name__}: {exc})"
        if not passed:
            return "silent", "the result fails its check"
    return "correct", ""


# ---------------------------------------------------------------------------------------
# bad values by kind of argument
# ---------------------------------------------------------------------------------------
def _ro(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.setflags(write=False)
    return a


BAD_SCALARS: dict[str, object] = {
    "None": None,
    "str": "1",
    "nan": math.nan,
    "inf": math.inf,
    "-inf": -math.inf,
    "negative": -1.0,
    "zero": 0.0,
    "bool": True,
    "complex": 1 + 1j,
    "list": [1.0],
    "huge": 1e300,
}
BAD_SHAPES: dict[str, object] = {
    "zero_h": (0, 5),
    "zero_w": (5, 0),
    "negative": (-1, 5),
    "one_dim": (5,),
    "three_dim": (5, 5, 5),
    "str_entry": ("a", 5),
    "fractional": (5.5, 5),
    "huge": (10**9, 5),
    "nan": (math.nan, 5),
    "None": None,
    "str": "ab",
    "bool": (True, 5),
}
BAD_SEEDS: dict[str, object] = {
    "negative": -1,
    "very_negative": -(2**70),
    "too_big": 2**64,
    "float": 1.5,
    "str": "1",
    "bool": True,
    "list": [1],
}


def _bad_points(n_cols: int) -> dict[str, object]:
    good = np.arange(6.0).reshape(3, 2) if n_cols == 2 else np.zeros((3, n_cols))
    return {
        "None": None,
        "str": "abc",
        "scalar": 3.0,
        "empty_list": [],
        "wrong_cols": np.zeros((3, n_cols + 1)),
        "one_dim": np.zeros(n_cols),
        "three_dim": np.zeros((2, 3, n_cols)),
        "nan": np.full((3, n_cols), np.nan),
        "inf": np.full((3, n_cols), np.inf),
        "object": np.array([[object()] * n_cols] * 3, dtype=object),
        "bool": np.zeros((3, n_cols), bool),
        "complex": good.astype(complex) + 1j,
        "strings": np.array([["a"] * n_cols] * 3),
        "_ok_strided": np.arange(12.0 * n_cols).reshape(-1, n_cols)[::4],
        "_ok_read_only": _ro(good),
        "_ok_int8": good.astype(np.int8),
        "_ok_float32": good.astype(np.float32),
        "_ok_list": good.tolist(),
        "_ok_fortran": np.asfortranarray(good),
    }


# ---------------------------------------------------------------------------------------
# the cases
# ---------------------------------------------------------------------------------------
def _frame_cases() -> Iterator[Case]:
    from pushwiper.frames import CaptureFrame

    def frame_ok(f) -> bool:
        return (
            isinstance(f, CaptureFrame)
            and all(isinstance(s, int) and s >= 1 for s in f.image_shape)
            and all(math.isfinite(v) and v > 0 for v in (f.sx, f.sy))
        )

    for k, shape in BAD_SHAPES.items():
        yield Case(
            "CaptureFrame.orthographic",
            f"image_shape={k}",
            lambda s=shape: CaptureFrame.orthographic(s),
        )
        yield Case(
            "CaptureFrame",
            f"image_shape={k}",
            lambda s=shape: CaptureFrame(s, 1e-3, 1e-3, 0.0, 0.0),
        )
        yield Case(
            "CaptureFrame.resized",
            f"image_shape={k}",
            lambda s=shape: CaptureFrame.orthographic().resized(s),
        )
    for k, v in BAD_SCALARS.items():
        for i in (0, 1):
            area = [0.5, 0.4]
            area[i] = v  # type: ignore[call-overload]
            expect = "error"
            yield Case(
                "CaptureFrame.orthographic",
                f"work_area_m[{i}]={k}",
                lambda a=tuple(area): CaptureFrame.orthographic((48, 64), a),
                expect,
            )
        for name in ("sx", "sy", "cx", "cy"):
            kw = {"sx": 1e-3, "sy": 1e-3, "cx": 0.0, "cy": 0.0, name: v}
            expect = "either" if name in ("cx", "cy") and k in ("negative", "zero") else "error"
            if name in ("cx", "cy") and k == "huge":
                expect = "either"
            yield Case(
                "CaptureFrame",
                f"{name}={k}",
                lambda kw=kw: CaptureFrame((48, 64), **kw),
                expect,
                frame_ok,
            )
    yield Case(
        "CaptureFrame.orthographic",
        "float shape (48.0, 64.0)",
        lambda: CaptureFrame.orthographic((48.0, 64.0)),
        "ok",
        frame_ok,
    )
    yield Case(
        "CaptureFrame.orthographic",
        "numpy shape",
        lambda: CaptureFrame.orthographic(np.array([48, 64])),
        "ok",
        frame_ok,
    )
    f = CaptureFrame.orthographic((48, 64))
    for k, pts in _bad_points(2).items():
        ok = k.startswith("_ok")
        for meth in ("pixels_to_metres", "metres_to_pixels", "contains"):

            def check(out, pts=pts, meth=meth) -> bool:
                p = np.asarray(pts, dtype=float)
                if meth == "contains":
                    return out.shape == (p.shape[0],) and out.dtype == bool
                want = (
                    np.column_stack(((p[:, 0] - f.cx) * f.sx, (p[:, 1] - f.cy) * f.sy))
                    if meth == "pixels_to_metres"
                    else np.column_stack((p[:, 0] / f.sx + f.cx, p[:, 1] / f.sy + f.cy))
                )
                return np.allclose(out, want)

            yield Case(
                f"CaptureFrame.{meth}",
                f"points={k}",
                lambda m=meth, p=pts: getattr(f, m)(p),
                "ok" if ok else "error",
                check,
            )
    for k, v in {
        "None": None,
        "list": [[1]],
        "wrong_shape": np.zeros((3, 3), bool),
        "str": "mask",
    }.items():
        yield Case("CaptureFrame.mask_points_m", f"mask={k}", lambda v=v: f.mask_points_m(v))
    for k, v in BAD_SCALARS.items():
        if k in ("zero", "huge"):
            continue
        yield Case(
            "CaptureFrame.contains", f"margin_m={k}", lambda v=v: f.contains(np.zeros((2, 2)), v)
        )
    for k, d in {
        "list": [],
        "None": None,
        "missing_key": {"image_shape": [4, 4], "sx": 1.0},
        "bad_shape": {"image_shape": [0, 4], "sx": 1.0, "sy": 1.0, "cx": 0, "cy": 0},
        "str_scale": {"image_shape": [4, 4], "sx": "1", "sy": 1.0, "cx": 0, "cy": 0},
        "shape_str": {"image_shape": "44", "sx": 1.0, "sy": 1.0, "cx": 0, "cy": 0},
    }.items():
        yield Case("CaptureFrame.from_dict", f"d={k}", lambda d=d: CaptureFrame.from_dict(d))
    yield Case(
        "CaptureFrame.from_dict",
        "round trip",
        lambda: CaptureFrame.from_dict(f.to_dict()),
        "ok",
        lambda g: g == f,
    )


def _pose_cases() -> Iterator[Case]:
    from pushwiper import frames

    rot_scaled = np.eye(4)
    rot_scaled[:3, :3] *= 1e160
    for k, v in {
        "None": None,
        "str": "T",
        "shape": np.eye(3),
        "nan": np.full((4, 4), np.nan),
        "scaled_rotation": rot_scaled,
        "reflection": np.diag([1.0, 1.0, -1.0, 1.0]),
        "bad_last_row": np.ones((4, 4)),
        "bool": np.eye(4, dtype=bool),
    }.items():
        yield Case("as_transform", f"T={k}", lambda v=v: frames.as_transform(v))
        yield Case("pose_to_vector", f"T={k}", lambda v=v: frames.pose_to_vector(v))
        yield Case("transform_to_ur_pose", f"T={k}", lambda v=v: frames.transform_to_ur_pose(v))
    for k, v in {
        "None": None,
        "short": np.zeros(5),
        "nan": np.full(6, np.nan),
        "str": "pose",
        "2d": np.zeros((2, 6)),
    }.items():
        yield Case("ur_pose_to_transform", f"pose={k}", lambda v=v: frames.ur_pose_to_transform(v))
    for k, v in {
        "None": None,
        "short": np.zeros(6),
        "nan": np.full(7, np.nan),
        "zero_quat": np.zeros(7),
    }.items():
        yield Case("vector_to_pose", f"v={k}", lambda v=v: frames.vector_to_pose(v))
    for k, v in BAD_SCALARS.items():
        if k == "huge":
            continue
        yield Case(
            "default_capture_pose", f"height_m={k}", lambda v=v: frames.default_capture_pose(v)
        )


def _stroke_cases() -> Iterator[Case]:
    from pushwiper.stroke import Stroke, resample_polyline

    good = np.column_stack((np.linspace(-0.1, 0.1, 16), np.zeros(16), np.zeros(16)))
    for k, a in _bad_points(3).items():
        ok = k.startswith("_ok")
        yield Case(
            "Stroke",
            f"actions={k}",
            lambda a=a: Stroke(a),
            "ok" if ok else "error",
            lambda s: s.actions.shape[1] == 3 and not s.actions.flags.writeable,
        )
    for k, b in {
        "short": (0.0, 1.0),
        "str": "bounds",
        "nan": (np.nan, 1, 0, 1),
        "inverted": (1, 0, 0, 1),
        "strs": ("a", "b", "c", "d"),
        "None_entry": (None, 1, 0, 1),
        "outside": (1, 2, 1, 2),
        "scalar": 3.0,
        "five": (0, 1, 0, 1, 0),
    }.items():
        yield Case("Stroke", f"bounds_m={k}", lambda b=b: Stroke(good, b))
    for k, d in {
        "list": [],
        "no_actions": {"format": 1},
        "str_actions": {"actions": "abc"},
        "nested_str": {"actions": [["a", "b", "c"]] * 3},
        "bad_format": {"actions": good.tolist(), "format": 9},
        "bad_bounds": {"actions": good.tolist(), "bounds_m": ["x"]},
        "bad_meta": {"actions": good.tolist(), "meta": [1]},
        "ragged": {"actions": [[0, 0, 0], [1, 1]]},
    }.items():
        yield Case("Stroke.from_dict", f"d={k}", lambda d=d: Stroke.from_dict(d))
    for k, t in {"None": None, "int": 3, "bad": "{", "non_utf8": b"\xff\xfe", "list": "[]"}.items():
        yield Case("Stroke.from_json", f"text={k}", lambda t=t: Stroke.from_json(t))
    yield Case(
        "Stroke.from_json",
        "round trip",
        lambda: Stroke.from_json(Stroke(good).to_json()),
        "ok",
        lambda s: np.allclose(s.actions, good),
    )
    pts = np.column_stack((np.linspace(0, 0.1, 5), np.zeros(5)))
    for k, n in {
        "one": 1,
        "zero": 0,
        "negative": -3,
        "float": 2.5,
        "str": "16",
        "bool": True,
        "huge": 10**9,
        "nan": math.nan,
        "None": None,
    }.items():
        yield Case("resample_polyline", f"n={k}", lambda n=n: resample_polyline(pts, n=n))
    for k, p in _bad_points(2).items():
        ok = k.startswith("_ok")
        yield Case(
            "resample_polyline",
            f"points_m={k}",
            lambda p=p: resample_polyline(p),
            "ok" if ok else "error",
            lambda s: len(s) == 16,
        )
    yield Case(
        "resample_polyline", "coincident points", lambda: resample_polyline(np.zeros((4, 2)))
    )


def _validate_cases() -> Iterator[Case]:
    from pushwiper._validate import count, seed_value

    for k, s in BAD_SEEDS.items():
        yield Case("seed_value", f"seed={k}", lambda s=s: seed_value(s))
    yield Case("seed_value", "numpy int", lambda: seed_value(np.int64(3)), "ok", lambda v: v == 3)
    for k, v in {**BAD_SEEDS, "above": 11}.items():
        yield Case("count", f"value={k}", lambda v=v: count(v, "n", 0, 10))


def _mask_cases() -> Iterator[Case]:
    from pushwiper.mask import DetectorConfig, default_detector_config

    rules = default_detector_config().rules
    for name in ("blur_px", "open_px", "close_px", "max_hole_px", "min_area_px", "min_votes"):
        for k, v in {
            "negative": -1,
            "huge": 100001,
            "float": 2.5,
            "str": "3",
            "None": None,
            "bool": True,
        }.items():
            if name in ("max_hole_px", "min_area_px") and k == "huge":
                continue  # an area of 1e5 px is a valid setting
            yield Case(
                "DetectorConfig",
                f"{name}={k}",
                lambda n=name, v=v: DetectorConfig(rules=rules, **{n: v}),
            )
    for k, text in {"list": "[]", "bad": "{", "str": '"x"', "unknown": '{"nope": 1}'}.items():
        yield Case(
            "DetectorConfig.from_json", f"text={k}", lambda t=text: DetectorConfig.from_json(t)
        )


def _checkpoint_cases(tmp: Path) -> Iterator[Case]:
    import shutil

    from pushwiper.policy.checkpoint import WEIGHTS_NAME, load_checkpoint, read_meta
    from pushwiper.policy.planner import DEFAULT_CHECKPOINT

    cfg = json.loads((DEFAULT_CHECKPOINT / "config.json").read_text())

    def variant(name: str, config: object = None, raw: bytes | None = None, weights=None) -> Path:
        d = tmp / name
        shutil.copytree(DEFAULT_CHECKPOINT, d)
        if raw is not None:
            (d / "config.json").write_bytes(raw)
        elif config is not None:
            (d / "config.json").write_text(json.dumps(config))
        if weights is not None:
            weights(d / WEIGHTS_NAME)
        return d

    def edit(**changes) -> dict:
        c = json.loads(json.dumps(cfg))
        for path, value in changes.items():
            node = c
            keys = path.split("__")
            for key in keys[:-1]:
                node = node[key]
            if value is _DELETE:
                node.pop(keys[-1], None)
            else:
                node[keys[-1]] = value
        return c

    def zero_weights(p: Path) -> None:
        from safetensors.torch import load_file, save_file

        t = load_file(str(p))
        save_file({k: v * 0 for k, v in t.items()}, str(p))

    def int64_weights(p: Path) -> None:
        from safetensors.torch import load_file, save_file

        t = load_file(str(p))
        save_file({k: v.to(__import__("torch").int64) for k, v in t.items()}, str(p))

    def truncate(p: Path) -> None:
        p.write_bytes(p.read_bytes()[:1000])

    def flip_byte(p: Path) -> None:
        b = bytearray(p.read_bytes())
        b[-100] ^= 0xFF
        p.write_bytes(bytes(b))

    variants = {
        "list": variant("list", raw=b"[]"),
        "non_utf8": variant("non_utf8", raw=b"\xff\xfe{}"),
        "truncated_json": variant("truncated_json", raw=json.dumps(cfg).encode()[:200]),
        "empty": variant("empty", raw=b""),
        "null": variant("null", raw=b"null"),
        "format_2": variant("format_2", edit(format_version=2)),
        "no_policy": variant("no_policy", edit(policy=_DELETE)),
        "policy_list": variant("policy_list", edit(policy=[1, 2])),
        "unknown_policy_key": variant("unknown_policy_key", edit(policy__nope=1)),
        "horizon_str": variant("horizon_str", edit(policy__horizon="16")),
        "horizon_0": variant("horizon_0", edit(policy__horizon=0)),
        "obs_2_28": variant("obs_2_28", edit(policy__obs_feature_dim=2**28)),
        "down_dims_huge": variant("down_dims_huge", edit(policy__down_dims=[2**14, 2**15])),
        "normaliser_str": variant("normaliser_str", edit(normalizer__action__min=["a", "b", "c"])),
        "normaliser_nan": variant("normaliser_nan", edit(normalizer__action__min=[None, 0, 0])),
        "normaliser_short": variant("normaliser_short", edit(normalizer__action__min=[0.0])),
        "normaliser_list": variant("normaliser_list", edit(normalizer=[])),
        "frame_missing": variant("frame_missing", edit(capture_frame=_DELETE)),
        "frame_zero": variant("frame_zero", edit(capture_frame__image_shape=[0, 5])),
        "sha_bad": variant("sha_bad", edit(weights_sha256="0" * 64)),
        "sha_not_hex": variant("sha_not_hex", edit(weights_sha256="xyz")),
        "zeroed_weights": variant("zeroed_weights", weights=zero_weights),
        "int64_weights": variant("int64_weights", weights=int64_weights),
        "truncated_weights": variant("truncated_weights", weights=truncate),
        "flipped_byte": variant("flipped_byte", weights=flip_byte),
        "no_weights": variant("no_weights", weights=lambda p: p.unlink()),
        "weights_dir": variant("weights_dir", weights=lambda p: (p.unlink(), p.mkdir())),
    }
    d = tmp / "config_dir"
    shutil.copytree(DEFAULT_CHECKPOINT, d)
    (d / "config.json").unlink()
    (d / "config.json").mkdir()
    variants["config_is_dir"] = d
    variants["missing_dir"] = tmp / "nowhere"
    for k, path in variants.items():
        yield Case(
            "read_meta+load_checkpoint", k, lambda p=path: (read_meta(p), load_checkpoint(p))
        )
    # a config without the hash still loads (with a warning) and plans the same
    nohash = variant("no_sha", edit(weights_sha256=_DELETE))
    yield Case(
        "load_checkpoint",
        "no weights_sha256 (warning)",
        lambda: load_checkpoint(nohash),
        "ok",
        lambda r: r[1].extra.get("weights_sha256") is None,
    )
    yield Case(
        "load_checkpoint",
        "shipped",
        lambda: load_checkpoint(DEFAULT_CHECKPOINT),
        "ok",
        lambda r: len(r[1].extra["weights_sha256"]) == 64,
    )


class _Delete:
    pass


_DELETE = _Delete()


def _planner_cases() -> Iterator[Case]:
    from pushwiper.policy.planner import Planner

    mask = np.zeros((48, 64), bool)
    mask[10:30, 10:40] = True
    for k, v in {**BAD_SEEDS}.items():
        yield Case("Planner", f"seed={k}", lambda v=v: Planner(seed=v))
    for k, v in {
        "zero": 0,
        "negative": -1,
        "huge": 100000,
        "float": 2.0,
        "str": "4",
        "bool": True,
    }.items():
        yield Case("Planner", f"num_samples={k}", lambda v=v: Planner(num_samples=v))
    p = Planner(seed=0)
    for k, v in {"zero": 0, "huge": 100000, "float": 2.0, "None": None}.items():
        yield Case(
            "Planner.plan_mask", f"num_samples={k}", lambda v=v: p.plan_mask(mask, num_samples=v)
        )
    for k, v in BAD_SEEDS.items():
        yield Case("Planner.plan_mask", f"seed={k}", lambda v=v: p.plan_mask(mask, seed=v))
        yield Case("Planner.reset", f"seed={k}", lambda v=v: p.reset(v))
    for k, v in {
        "an array, not a list": mask,
        "wrong shape": [np.zeros((10, 10), bool)],
        "float mask": [mask.astype(float) * 0.5],
        "None entry": [None],
    }.items():
        yield Case("Planner.plan_mask", f"history={k}", lambda v=v: p.plan_mask(mask, history=v))
    yield Case(
        "Planner.plan_mask",
        "seed=7",
        lambda: p.plan_mask(mask, seed=7),
        "ok",
        lambda s: len(s) == 16 and np.all(np.isfinite(s.actions)),
    )


def _expert_cases() -> Iterator[Case]:
    from pushwiper.expert import ExpertPlanner

    for k, v in BAD_SEEDS.items():
        yield Case("ExpertPlanner", f"seed={k}", lambda v=v: ExpertPlanner(seed=v))
    yield Case("ExpertPlanner", "seed=None", lambda: ExpertPlanner(seed=None), "ok")


def _env_cases() -> Iterator[Case]:
    from pushwiper.planar import PlanarPath
    from pushwiper.sim import StainEnv

    env = StainEnv()
    for k, v in BAD_SEEDS.items():
        yield Case("StainEnv.reset", f"seed={k}", lambda v=v: env.reset(seed=v))
    env.reset(seed=0)
    long_path = PlanarPath(np.array([0.0, 1e9]), np.zeros((2, 2)), np.zeros(2))
    yield Case("StainEnv.step", "1e9-second path", lambda: env.step(long_path))
    yield Case(
        "StainEnv.reset",
        "seed=3",
        lambda: env.reset(seed=3),
        "ok",
        lambda r: r[1]["stain_pixels"] > 0,
    )


def _runner_cases() -> Iterator[Case]:
    from pushwiper.executors.sim import SimExecutor
    from pushwiper.expert import ExpertPlanner
    from pushwiper.runner import clean

    def run(**kw):
        return clean(SimExecutor(seed=1, layout="simple"), ExpertPlanner(seed=1), **kw)

    for name, bad in {
        "post_process": ["no", 1, None, "False"],
        "scrape_after_stroke": ["yes", 0],
        "max_strokes": [-1, 1.5, "3", 10**9],
        "dab_rounds": [-1, 10**6],
        "max_refusals": [-1, 10**9, "3"],
        "q_th_px": [-1, "100"],
        "time_budget_s": [-1.0, math.nan, "10"],
        "score": ["cs"],
        "meta": [[1]],
    }.items():
        for v in bad:
            yield Case("runner.clean", f"{name}={v!r}", lambda n=name, v=v: run(**{n: v}))


def _ur7e_cases() -> Iterator[Case]:
    from pushwiper.executors.ur7e import UR7eConfig

    for name, bad in {
        "frequency_hz": [250.0, -1.0],
        "servo_lookahead_s": [0.5, math.nan],
        "max_force_n": [-1.0, math.inf, "60"],
        "retract_m": [0.0, -0.05],
        "safety_limit_stride": [-1, 1.5],
        "dry_run": ["yes"],
        "host": ["", None],
    }.items():
        for v in bad:
            kw = {"host": "x", name: v}
            yield Case("UR7eConfig", f"{name}={v!r}", lambda kw=kw: UR7eConfig(**kw))


GROUPS: dict[str, Callable[..., Iterator[Case]]] = {
    "frames": _frame_cases,
    "poses": _pose_cases,
    "stroke": _stroke_cases,
    "validate": _validate_cases,
    "mask": _mask_cases,
    "checkpoint": _checkpoint_cases,
    "planner": _planner_cases,
    "expert": _expert_cases,
    "env": _env_cases,
    "runner": _runner_cases,
    "ur7e": _ur7e_cases,
}


def run_audit(groups: tuple[str, ...] | None = None) -> list[tuple[Case, str, str]]:
    """Run the audit groups (default: all) -> [(case, class, detail)]."""
    import logging

    out = []
    root = logging.getLogger("pushwiper")
    old_level = root.level
    root.setLevel(logging.ERROR)  # the no-hash warning of the damaged checkpoints
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for name in groups or tuple(GROUPS):
                gen = GROUPS[name]
                cases = gen(Path(tmp)) if name == "checkpoint" else gen()
                for case in cases:
                    cls, detail = classify(case)
                    out.append((case, cls, detail))
    finally:
        root.setLevel(old_level)  # leave the caller's logging as it was
    return out


def summary(rows: list[tuple[Case, str, str]]) -> str:
    """Counts per class, then every silent / crash row."""
    total = Counter(cls for _, cls, _ in rows)
    per_entry: dict[str, Counter] = {}
    for case, cls, _ in rows:
        per_entry.setdefault(case.entry, Counter())[cls] += 1
    lines = [
        f"{len(rows)} API calls: {total['clear']} clear errors, {total['correct']} correct, "
        f"{total['silent']} silently wrong/accepted, {total['crash']} crashes"
    ]
    for entry, c in sorted(per_entry.items()):
        lines.append(
            f"  {entry:34s} clear {c['clear']:3d}  correct {c['correct']:3d}  "
            f"silent {c['silent']:3d}  crash {c['crash']:3d}"
        )
    for case, cls, detail in rows:
        if cls in ("silent", "crash"):
            lines.append(f"  {cls.upper():6s} {case.entry} [{case.label}]: {detail}")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    sys.stdout.write(summary(run_audit()) + "\n")
