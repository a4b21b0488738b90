"""Crash safety of ``pushwiper train`` and ``pushwiper eval``: each is killed by PID
(SIGKILL, no clean-up possible) mid-run, then resumed; what is on disk must be either
complete and verified or refused, never silently wrong, and the resumed run must end
with the same results as an uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pushwiper.cli import main

pytest.importorskip("pymunk")

EVAL = ["eval", "--quick", "--table", "unseen", "--trials", "3", "--push_wiper", "expert"]
EVAL += ["--max_strokes", "2", "--no_progress"]


def _env() -> dict:
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", MPLBACKEND="Agg")
    env["OMP_NUM_THREADS"] = "1"
    return env


def _spawn(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "pushwiper.cli", *argv],
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def _wait_for(pred, proc: subprocess.Popen, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if proc.poll() is not None:
            raise AssertionError(f"child ended early: {proc.stderr.read().decode()[-2000:]}")
        if time.monotonic() > end:
            proc.kill()
            raise AssertionError("timed out waiting for the child")
        time.sleep(0.05)


def _kill(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL


def _cases(out: Path) -> list[Path]:
    return sorted(p for p in (out / "cases").glob("*.json") if p.name != "config.json")


def _scores(results_json: Path) -> list:
    data = json.loads(results_json.read_text())
    return [
        (r["table"], r["material"], r["trial"], r["episodes"]["push_wiper"]["cs"])
        for r in data["results"]
    ]


def test_eval_killed_mid_run_resumes_to_the_same_results(tmp_path, capsys):
    ref, out = tmp_path / "ref", tmp_path / "killed"
    assert main([*EVAL, "--output_dir", str(ref)]) == 0
    n_cases = len(_cases(ref))
    assert n_cases >= 6
    proc = _spawn([*EVAL, "--output_dir", str(out)])
    _wait_for(lambda: len(_cases(out)) >= 2, proc, 120)
    _kill(proc)
    finished = _cases(out)
    assert 2 <= len(finished) < n_cases  # killed mid-run, the finished cases are on disk
    for f in finished:  # each one complete (written atomically)
        json.loads(f.read_text())
    assert not (out / "results.json").exists()
    capsys.readouterr()
    assert main([*EVAL, "--output_dir", str(out), "--resume"]) == 0
    timing = json.loads((out / "results.json").read_text())["timing"]
    assert timing["resumed_cases"] == len(finished)
    new = n_cases - len(finished)
    assert (
        f"for {new} new cases ({len(finished)} of {n_cases} resumed"
        in (out / "tables.md").read_text()
    )
    assert _scores(out / "results.json") == _scores(ref / "results.json")


def test_eval_resume_refuses_another_configuration(tmp_path, capsys):
    out = tmp_path / "e"
    assert main([*EVAL[:5], "1", *EVAL[6:], "--output_dir", str(out)]) == 0
    capsys.readouterr()
    assert main([*EVAL, "--output_dir", str(out), "--resume", "--seed", "7"]) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and err.count("\n") == 1


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    sys.path.insert(0, str(Path(__file__).parent))
    from test_policy_train import _demos

    return _demos(tmp_path_factory.mktemp("demos") / "d", n=20)


TRAIN = ["train", "--batch_size", "8", "--augment", "1", "--num_threads", "1", "--no_progress"]


def test_train_killed_mid_run_leaves_a_verified_checkpoint_and_resumes(demos, tmp_path, capsys):
    pytest.importorskip("torch")
    from pushwiper.errors import CheckpointError
    from pushwiper.policy.checkpoint import load_checkpoint, read_meta

    out = tmp_path / "run"
    ckpt = out / "last" / "pretrained_model"
    state = out / "last" / "training_state" / "state.pt"
    argv = [*TRAIN, "--dataset.root", str(demos), "--output_dir", str(out)]
    proc = _spawn([*argv, "--steps", "5000", "--val_every", "10"])
    _wait_for(state.exists, proc, 180)
    time.sleep(1.0)  # a few more checkpoints: the kill lands at an arbitrary point
    _kill(proc)
    step = read_meta(ckpt).extra["training"]["step"]
    assert 10 <= step < 5000 and step % 10 == 0
    try:  # complete and hash-verified, or refused as torn: never loaded silently wrong
        load_checkpoint(ckpt)
    except CheckpointError as exc:
        assert "weights_sha256" in str(exc)
    # a fresh run into the folder is refused, one line, exit 2
    capsys.readouterr()
    assert main([*argv, "--steps", "20"]) == 2
    err = capsys.readouterr().err
    assert "--overwrite" in err and err.count("\n") == 1
    # resuming continues from the saved state to the new step count
    assert main([*argv, "--steps", str(step + 20), "--policy.path", str(out)]) == 0
    _model, meta = load_checkpoint(ckpt)
    assert meta.extra["training"]["step"] == step + 20
    # --overwrite starts again from step 0
    assert main([*argv, "--steps", "10", "--overwrite"]) == 0
    assert read_meta(ckpt).extra["training"]["step"] == 10


def test_train_resume_from_a_corrupt_state_is_one_line(demos, tmp_path, capsys):
    pytest.importorskip("torch")
    out = tmp_path / "run"
    state = out / "last" / "training_state" / "state.pt"
    state.parent.mkdir(parents=True)
    state.write_bytes(b"\x00not a torch file")
    argv = [*TRAIN, "--dataset.root", str(demos), "--output_dir", str(out), "--steps", "5"]
    assert main([*argv, "--policy.path", str(out)]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and err.count("\n") == 1


def test_train_resuming_another_run_into_an_existing_folder_is_refused(demos, tmp_path):
    pytest.importorskip("torch")
    from pushwiper.errors import InvalidInputError
    from pushwiper.policy.train import train

    (tmp_path / "existing" / "last").mkdir(parents=True)
    with pytest.raises(InvalidInputError, match="already holds a training run"):
        train(demos, tmp_path / "existing", resume=tmp_path / "other_run", progress=False)
    with pytest.raises(InvalidInputError, match="already holds a training run"):
        train(demos, tmp_path / "existing", progress=False)
