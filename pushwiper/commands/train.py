"""Train the diffusion policy on a demonstration dataset (LeRobot-style flags).

Writes OUTPUT_DIR/last/pretrained_model/{model.safetensors, config.json} (load it with
``Planner(dir)`` or ``plan_stroke(mask, policy=dir)``) and a resumable training state.

Every field of the two configs is a flag: ``--policy.<field>`` (PolicyConfig, e.g.
``--policy.down_dims 64,128``) and ``--train.<field>`` (TrainConfig, e.g.
``--train.warmup_steps 50``); ``--config FILE`` starts from a saved config (a
checkpoint's config.json: its "policy" and "train" objects) and flags override it.
A new step count (``--steps``) drops the saved ``warmup_steps``, so that the default
warm-up (``min(200, steps // 10)``) follows it; give ``--train.warmup_steps`` to keep one.
A saved train config without ``capture_augment`` (written before it existed) trains
without the capture-pose draws, as its run did.
The short LeRobot-style flags (``--steps``, ``--batch_size``, ``--lr``, ...) set the
same fields; defaults live in the dataclasses only.
"""

from __future__ import annotations

import argparse
import logging

from pushwiper.commands import _args

#: short flag (argparse dest) -> TrainConfig field
SHORT_FLAGS = {
    "steps": "steps",
    "batch_size": "batch_size",
    "seed": "seed",
    "lr": "lr",
    "augment": "augment_factor",
    "val_every": "val_every",
    "device": "device",
    "num_threads": "num_threads",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset.root", dest="dataset_root", required=True, help="dataset folder")
    parser.add_argument("--output_dir", required=True, help="training output folder")
    # LeRobot-style short flags for the common TrainConfig fields (bounded before any work)
    for flag, dest, kind, text in (
        ("--steps", "steps", _args.int_in(1, 10_000_000), "optimiser steps"),
        ("--batch_size", "batch_size", _args.int_in(1, 65_536), "samples per step"),
        ("--seed", "seed", _args.seed, "seeds data split, augmentation, noise, init"),
        ("--lr", "lr", _args.float_in(0.0, 1.0, open_lo=True), "peak learning rate"),
        ("--augment", "augment", _args.int_in(1, 100), "augmentation factor, 6 = paper"),
        ("--val_every", "val_every", _args.int_in(1, 10_000_000), "steps between val/checkpoints"),
        ("--num_threads", "num_threads", _args.int_in(0, 1024), "torch CPU threads, 0 = default"),
    ):
        field = SHORT_FLAGS[dest]
        parser.add_argument(
            flag,
            dest=dest,
            type=kind,
            default=argparse.SUPPRESS,
            help=f"{text} (= --train.{field})",
        )
    parser.add_argument(
        "--policy.device",
        dest="device",
        default=argparse.SUPPRESS,
        choices=("auto", "cpu", "cuda"),
        help="= --train.device",
    )
    parser.add_argument(
        "--policy.path",
        dest="policy_path",
        default=None,
        help="resume from this run (output folder, its last/ or pretrained_model/ folder); "
        "it keeps its stored configs and continues to its own step count, or to --steps "
        "(--train.steps) when given",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a training run already in --output_dir (default: refuse)",
    )
    parser.add_argument("--no_progress", action="store_true")
    parser.add_argument(
        "--config",
        default=None,
        help="start from a saved config JSON (its 'policy' and 'train' objects)",
    )
    from pushwiper.commands._config_args import add_config_arguments
    from pushwiper.policy.config import PolicyConfig, TrainConfig

    add_config_arguments(parser, PolicyConfig, "policy")
    add_config_arguments(parser, TrainConfig, "train")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pushwiper.commands._config_args import config_from_args, read_config_file
    from pushwiper.policy.config import PolicyConfig, TrainConfig
    from pushwiper.policy.train import train

    saved = read_config_file(args.config) if args.config else {}
    train_base = dict(saved.get("train", {}))
    if (
        args.config
        and "warmup_steps" in train_base
        and any(k in vars(args) for k in ("steps", "train__steps"))
    ):
        dropped = train_base.pop("warmup_steps")  # the default warm-up follows the new count
        logging.getLogger("pushwiper.train").info(
            "--config %s with a new step count: its warmup_steps %s is replaced by the "
            "default for the new count (give --train.warmup_steps to keep it)",
            args.config,
            dropped,
        )
    if args.config and train_base and "capture_augment" not in train_base:
        # a config saved before the option existed: its run trained without the draws
        train_base["capture_augment"] = False
        logging.getLogger("pushwiper.train").info(
            "--config %s predates capture_augment: training without the capture-pose "
            "draws, as its run did (give --train.capture_augment true to draw them)",
            args.config,
        )
    train_base.update(
        {field: getattr(args, dest) for dest, field in SHORT_FLAGS.items() if dest in args}
    )
    cfg = config_from_args(TrainConfig, args, "train", train_base)
    policy_cfg = config_from_args(PolicyConfig, args, "policy", saved.get("policy"))
    from pushwiper.logs import job_arguments, job_log

    resume = False if args.policy_path is None else Path(args.policy_path)
    # a resumed run keeps its stored configs and continues to its own step count unless
    # a step count is given (--steps, --train.steps or --config's train.steps), exactly
    # as train(resume=...) with config=None from the API
    steps_given = "steps" in train_base or "train__steps" in vars(args)
    if resume is not False and not steps_given:
        cfg = None
    with job_log(args.output_dir, "train", job_arguments(args)) as log:
        res = train(
            args.dataset_root,
            args.output_dir,
            config=cfg,
            policy=policy_cfg,
            resume=resume,
            overwrite=args.overwrite,
            progress=not args.no_progress,
        )
        log.info(
            "trained",
            extra={
                "data": {
                    "steps": res.steps,
                    "train_loss": res.train_loss,
                    "val_loss": res.val_loss,
                    "seconds": res.seconds,
                    "checkpoint": str(res.checkpoint_dir),
                }
            },
        )
    val = "n/a" if res.val_loss is None else f"{res.val_loss:.4f}"
    print(
        f"trained {res.steps} steps on {res.num_train_samples} samples in {res.seconds:.0f} s: "
        f"train loss {res.train_loss:.4f}, val loss {val}; checkpoint {res.checkpoint_dir}"
    )
    return 0
