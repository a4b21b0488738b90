"""Checkpoint integrity: the SHA-256 of the weights, sizes checked before allocation,
dtypes and finiteness of every tensor, and the shipped checkpoints' recorded hashes."""

from __future__ import annotations

import json
import logging
import shutil
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from pushwiper.errors import CheckpointError  # noqa: E402
from pushwiper.policy.checkpoint import (  # noqa: E402
    SHA256_KEY,
    WEIGHTS_NAME,
    load_checkpoint,
    read_meta,
    save_checkpoint,
    sha256_file,
)
from pushwiper.policy.planner import DEFAULT_CHECKPOINT, Planner  # noqa: E402

SHIPPED = [DEFAULT_CHECKPOINT, DEFAULT_CHECKPOINT.parent / "po_dp"]


@pytest.mark.parametrize("ckpt", SHIPPED, ids=lambda p: p.name)
def test_shipped_checkpoints_record_the_sha256_of_their_weights(ckpt):
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg[SHA256_KEY] == sha256_file(ckpt / WEIGHTS_NAME)
    load_checkpoint(ckpt)


def _copy(tmp_path, name="c"):
    d = tmp_path / name
    shutil.copytree(DEFAULT_CHECKPOINT, d)
    return d


def _rewrite_weights(d, fn):
    from safetensors.torch import load_file, save_file

    t = load_file(str(d / WEIGHTS_NAME))
    save_file({k: fn(v) for k, v in t.items()}, str(d / WEIGHTS_NAME))


@pytest.mark.parametrize(
    ("name", "fn"),
    [
        ("zeroed", lambda v: v * 0),
        ("int64", lambda v: v.to(torch.int64)),
        ("float64", lambda v: v.to(torch.float64)),
        ("scaled", lambda v: v * 1.0001),
    ],
)
def test_changed_weights_are_refused(tmp_path, name, fn):
    d = _copy(tmp_path)
    _rewrite_weights(d, fn)
    with pytest.raises(CheckpointError, match=SHA256_KEY):
        load_checkpoint(d)


@pytest.mark.parametrize(
    ("name", "fn", "match"),
    [
        ("int64", lambda v: v.to(torch.int64), "dtype"),
        ("nan", lambda v: v * float("nan"), "NaN"),
    ],
)
def test_without_a_hash_dtype_and_nan_are_still_refused(tmp_path, name, fn, match):
    d = _copy(tmp_path)
    cfg = json.loads((d / "config.json").read_text())
    del cfg[SHA256_KEY]
    (d / "config.json").write_text(json.dumps(cfg))
    _rewrite_weights(d, fn)
    with pytest.raises(CheckpointError, match=match):
        load_checkpoint(d)


def test_a_config_without_the_hash_loads_with_a_warning(tmp_path, caplog):
    d = _copy(tmp_path)
    cfg = json.loads((d / "config.json").read_text())
    del cfg[SHA256_KEY]
    (d / "config.json").write_text(json.dumps(cfg))
    with caplog.at_level(logging.WARNING, logger="pushwiper.policy.checkpoint"):
        load_checkpoint(d)
    assert SHA256_KEY in caplog.text
    mask = np.zeros((96, 96), bool)
    mask[30:60, 20:70] = True
    a = Planner(d).plan_mask(mask, seed=1).actions
    b = Planner(DEFAULT_CHECKPOINT).plan_mask(mask, seed=1).actions
    np.testing.assert_array_equal(a, b)


def test_save_records_the_hash_and_load_verifies_it(tmp_path):
    model, meta = load_checkpoint(DEFAULT_CHECKPOINT)
    d = save_checkpoint(tmp_path / "re", model.state_dict(), meta)
    cfg = json.loads((d / "config.json").read_text())
    assert cfg[SHA256_KEY] == sha256_file(d / WEIGHTS_NAME)
    load_checkpoint(d)


def test_huge_model_is_refused_before_allocating(tmp_path):
    d = _copy(tmp_path)
    cfg = json.loads((d / "config.json").read_text())
    cfg["policy"]["obs_feature_dim"] = 2**28  # ~103 GB if it were built
    (d / "config.json").write_text(json.dumps(cfg))
    t0 = time.perf_counter()
    with pytest.raises(CheckpointError, match="parameters"):
        load_checkpoint(d)
    assert time.perf_counter() - t0 < 20.0


@pytest.mark.parametrize(
    ("name", "raw"),
    [
        ("list", b"[]"),
        ("non_utf8", b"\xff\xfe\x00"),
        ("null", b"null"),
        ("normaliser_str", None),
    ],
)
def test_read_meta_refuses_malformed_configs(tmp_path, name, raw):
    d = _copy(tmp_path)
    if raw is None:
        cfg = json.loads((d / "config.json").read_text())
        cfg["normalizer"]["action"]["min"] = ["a", "b", "c"]
        raw = json.dumps(cfg).encode()
    (d / "config.json").write_bytes(raw)
    with pytest.raises(CheckpointError):
        read_meta(d)


def test_read_meta_refuses_a_directory_for_config(tmp_path):
    d = _copy(tmp_path)
    (d / "config.json").unlink()
    (d / "config.json").mkdir()
    with pytest.raises(CheckpointError, match="not a file"):
        read_meta(d)


def test_num_samples_is_checked_before_the_checkpoint_loads(tmp_path):
    from pushwiper.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="num_samples"):
        Planner(tmp_path / "no_checkpoint_here", num_samples=0)  # not a CheckpointError
    with pytest.raises(InvalidInputError, match="num_samples"):
        Planner(tmp_path / "no_checkpoint_here", num_samples=100_000)


def test_read_meta_on_random_json_is_a_checkpoint_error_or_a_valid_meta(tmp_path):
    """Fuzz config.json: random JSON values and random edits of the real config."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from pushwiper.policy.checkpoint import CheckpointMeta

    real = json.loads((DEFAULT_CHECKPOINT / "config.json").read_text())
    leaf = st.one_of(
        st.none(), st.booleans(), st.integers(-(2**40), 2**40), st.floats(), st.text(max_size=4)
    )
    anything = st.recursive(
        leaf,
        lambda c: st.one_of(
            st.lists(c, max_size=4), st.dictionaries(st.text(max_size=6), c, max_size=4)
        ),
        max_leaves=12,
    )
    paths = [
        ("policy", "horizon"),
        ("policy", "down_dims"),
        ("policy", "image_shape"),
        ("normalizer", "action", "min"),
        ("normalizer", "observation.state"),
        ("capture_frame", "sx"),
        ("capture_frame", "image_shape"),
        ("format_version",),
        ("weights_sha256",),
    ]
    d = tmp_path / "ckpt"
    d.mkdir()

    @settings(max_examples=150, deadline=None)
    @given(st.one_of(anything, st.tuples(st.sampled_from(paths), anything)))
    def check(case):
        if isinstance(case, tuple) and len(case) == 2 and isinstance(case[0], tuple):
            cfg = json.loads(json.dumps(real))
            node = cfg
            for k in case[0][:-1]:
                node = node[k]
            node[case[0][-1]] = case[1]
        else:
            cfg = case
        try:
            text = json.dumps(cfg, allow_nan=True)
        except (TypeError, ValueError):
            return
        (d / "config.json").write_text(text)
        try:
            meta = read_meta(d)
        except CheckpointError:
            return
        assert isinstance(meta, CheckpointMeta)
        assert meta.action_normalizer.dim == meta.policy.action_dim
        assert np.all(np.isfinite(meta.action_normalizer.min))

    check()


def test_planner_refuses_a_device_torch_cannot_use_by_name():
    """torch's own errors ("Torch not compiled with CUDA enabled", a list of device
    types) name no argument: the planner checks ``device`` before loading weights."""
    import torch

    from pushwiper.errors import InvalidInputError

    for bad in ("tpu", 3, "cuda:x", None):
        with pytest.raises(InvalidInputError, match="device must be 'cpu', 'cuda' or 'cuda:N'"):
            Planner(device=bad)
    n = torch.cuda.device_count() if torch.cuda.is_available() else 0
    with pytest.raises(InvalidInputError, match=f"torch sees {n} CUDA device"):
        Planner(device=f"cuda:{n}")
    assert Planner(device="cpu").device == "cpu"
