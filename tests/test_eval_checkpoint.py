"""``pushwiper eval --checkpoint``: the policy planners run a checkpoint other than the
shipped one, and a resumed run refuses cases of another checkpoint; the policy planners'
other options (samples, beam width, the proxy's material) reach them alone."""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("torch")

from pushwiper.errors import InvalidInputError, UnknownNameError
from pushwiper.eval_report import markdown_tables
from pushwiper.eval_run import make_method_planner
from pushwiper.eval_store import CaseStore, fingerprint
from pushwiper.evaluation import EvalConfig
from pushwiper.policy.planner import DEFAULT_CHECKPOINT


@pytest.fixture
def train_folder(tmp_path):
    """A copy of the shipped checkpoint laid out as a ``pushwiper train`` output."""
    ckpt = tmp_path / "run" / "last" / "pretrained_model"
    shutil.copytree(DEFAULT_CHECKPOINT, ckpt)
    return tmp_path / "run", ckpt


def test_checkpoint_resolves_and_reaches_every_policy_planner(train_folder):
    run, ckpt = train_folder
    for name in ("policy", "policy_proxy", "policy_guard"):
        cfg = EvalConfig(tables=("unseen",), push_wiper=name, checkpoint=str(run))
        assert cfg.checkpoint == str(ckpt.resolve())
        planner = make_method_planner("push_wiper", cfg, seed=0)
        policy = getattr(planner, "policy", planner)  # the proxy planners wrap a Planner
        assert policy.checkpoint_dir == ckpt.resolve()
    shipped = make_method_planner("push_wiper", EvalConfig(tables=("unseen",)), seed=0)
    assert shipped.checkpoint_dir == DEFAULT_CHECKPOINT
    text = markdown_tables({}, EvalConfig(tables=("unseen",), checkpoint=str(run)))
    assert f"(checkpoint `{ckpt.resolve()}`)" in text
    assert "checkpoint" not in markdown_tables({}, EvalConfig(tables=("unseen",)))


def test_bad_checkpoints_are_refused_by_name(tmp_path):
    with pytest.raises(InvalidInputError, match=r"checkpoint .*no config\.json"):
        EvalConfig(checkpoint=str(tmp_path))
    with pytest.raises(InvalidInputError, match="not by 'teacher'"):
        EvalConfig(push_wiper="teacher", checkpoint=str(DEFAULT_CHECKPOINT))
    with pytest.raises(InvalidInputError, match="checkpoint must be None or a folder"):
        EvalConfig(checkpoint=3)


def test_resume_refuses_cases_of_another_checkpoint(train_folder, tmp_path):
    run, ckpt = train_folder
    cfg = EvalConfig(tables=("unseen",), checkpoint=str(run))
    before = fingerprint(cfg)
    assert before != fingerprint(EvalConfig(tables=("unseen",)))
    out = tmp_path / "eval"
    CaseStore(out, cfg)
    CaseStore(out, cfg, resume=True)  # the same checkpoint: resumable
    weights = ckpt / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 1  # retrained in place: the same path, other weights
    weights.write_bytes(bytes(data))
    assert fingerprint(cfg) != before
    with pytest.raises(InvalidInputError, match="another configuration"):
        CaseStore(out, cfg, resume=True)


def test_num_samples_reaches_the_policy_planners_and_is_validated():
    for name, default in (("policy", 1), ("policy_proxy", 8), ("policy_guard", 4)):
        plain = make_method_planner("push_wiper", EvalConfig(push_wiper=name), seed=0)
        assert plain.num_samples == default
        cfg = EvalConfig(push_wiper=name, num_samples=3)
        assert make_method_planner("push_wiper", cfg, seed=0).num_samples == 3
    assert "3 samples per plan" in markdown_tables({}, EvalConfig(num_samples=3))
    for bad in (0, 257, 2.0, True):
        with pytest.raises(InvalidInputError, match="num_samples"):
            EvalConfig(num_samples=bad)
    with pytest.raises(InvalidInputError, match="not by 'expert'"):
        EvalConfig(push_wiper="expert", num_samples=2)


def test_width_reaches_policy_proxy_alone_and_is_validated():
    plain = make_method_planner("push_wiper", EvalConfig(push_wiper="policy_proxy"), seed=0)
    assert plain.width is None
    cfg = EvalConfig(push_wiper="policy_proxy", width=3, num_samples=6)
    planner = make_method_planner("push_wiper", cfg, seed=0)
    assert (planner.width, planner.num_samples) == (3, 6)
    assert "a beam of 3" in markdown_tables({}, cfg)
    assert "beam" not in markdown_tables({}, EvalConfig(push_wiper="policy_proxy"))
    for bad in (0, 257, 3.0, True):
        with pytest.raises(InvalidInputError, match="width"):
            EvalConfig(push_wiper="policy_proxy", width=bad)
    for name in ("policy", "policy_guard", "teacher"):
        with pytest.raises(InvalidInputError, match=f"not by '{name}'"):
            EvalConfig(push_wiper=name, width=3)
    assert fingerprint(cfg) != fingerprint(EvalConfig(push_wiper="policy_proxy", num_samples=6))


def test_eval_cli_passes_width(monkeypatch, tmp_path):
    import pushwiper.evaluation as evaluation
    from pushwiper.cli import main

    seen = []

    def fake_evaluate(cfg, output_dir, progress, resume):
        seen.append(cfg)
        return {"markdown": "", "files": {}}

    monkeypatch.setattr(evaluation, "evaluate", fake_evaluate)
    argv = ["eval", "--push_wiper", "policy_proxy", "--width", "3", "--table", "main"]
    assert main([*argv, "--output_dir", str(tmp_path / "e"), "--no_progress"]) == 0
    assert [(c.push_wiper, c.width, c.tables) for c in seen] == [("policy_proxy", 3, ("main",))]


def test_unset_new_options_keep_the_fingerprints_of_earlier_runs():
    """The fingerprints pushwiper 63056d3 (before ``checkpoint`` and ``num_samples``)
    wrote, so an older output folder still resumes."""
    assert fingerprint(EvalConfig()) == (
        "3a97d721206abc31311073b7b0b8c4f80cc9825abec60f026b348550b584cc7b"
    )
    cfg = EvalConfig(tables=("main",), seed=7301, push_wiper="policy_guard")
    assert fingerprint(cfg) == "d7744f4c856b3e5d954b86435827d2563084cf0c5aab4a8091ed7b3416e5be85"
    assert fingerprint(EvalConfig(num_samples=1)) != fingerprint(EvalConfig())


def test_proxy_material_reaches_the_proxy_planners_alone_and_is_validated(monkeypatch, tmp_path):
    """``--proxy_material``: the two proxy planners rebuild every paste as the material
    named, solid pieces as themselves; the other planners refuse it by name."""
    import pushwiper.evaluation as evaluation
    from pushwiper.cli import main
    from pushwiper.sim import StainEnv

    for name in ("policy_proxy", "policy_guard"):
        cfg = EvalConfig(push_wiper=name, proxy_material="peanut_butter")
        planner = make_method_planner("push_wiper", cfg, seed=0)
        ketchup = StainEnv()
        ketchup.reset(seed=3, options={"layout": "simple", "material": "ketchup"})
        assert planner.bind(ketchup).material.name == "peanut_butter"
        solid = StainEnv()
        solid.reset(seed=3, options={"layout": "solid", "material": "solid"})
        assert planner.bind(solid).material.name == "solid"
        assert "rebuilt as peanut_butter" in markdown_tables({}, cfg)
        plain = make_method_planner("push_wiper", EvalConfig(push_wiper=name), seed=0)
        assert plain.bind(ketchup).material.name == "ketchup"
    assert fingerprint(cfg) != fingerprint(EvalConfig(push_wiper="policy_guard"))
    # a policy planner as another method takes only what it accepts
    for extra in ({"proxy_material": "peanut_butter"}, {"width": 3, "num_samples": 6}):
        push_wiper = "policy_proxy" if "width" in extra else "policy_guard"
        other = EvalConfig(push_wiper=push_wiper, fc="policy", **extra)
        assert make_method_planner("fc", other, seed=0).name == "policy"
        guard_fc = EvalConfig(push_wiper=push_wiper, fc="policy_guard", **extra)
        assert make_method_planner("fc", guard_fc, seed=0).name == "policy_guard"
    for name in ("policy", "teacher", "expert"):
        with pytest.raises(InvalidInputError, match=f"not by '{name}'"):
            EvalConfig(push_wiper=name, proxy_material="ketchup")
    with pytest.raises(InvalidInputError, match="rigid"):
        EvalConfig(push_wiper="policy_guard", proxy_material="solid")
    with pytest.raises(InvalidInputError, match="proxy_material"):
        EvalConfig(push_wiper="policy_guard", proxy_material=3)
    with pytest.raises(UnknownNameError, match="no_such"):
        EvalConfig(push_wiper="policy_guard", proxy_material="no_such")

    seen = []

    def fake_evaluate(cfg, output_dir, progress, resume):
        seen.append(cfg)
        return {"markdown": "", "files": {}}

    monkeypatch.setattr(evaluation, "evaluate", fake_evaluate)
    argv = ["eval", "--push_wiper", "policy_guard", "--proxy_material", "peanut_butter"]
    assert main([*argv, "--output_dir", str(tmp_path / "e"), "--no_progress"]) == 0
    assert [(c.push_wiper, c.proxy_material) for c in seen] == [("policy_guard", "peanut_butter")]
