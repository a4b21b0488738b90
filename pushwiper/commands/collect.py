"""Collect expert demonstrations in the stain proxy (the paper's 150-task protocol).

Every push is recorded with the mask it was planned from and p_cap in a
LeRobotDataset v3 folder (see docs/policy.md).  Re-running with the same
--output_dir resumes: finished tasks are skipped, and a task whose recording was
interrupted (the process killed between two of its pushes) is collected again from
scratch, so a resumed run holds exactly what an uninterrupted one would.  The flags of
each seed block are recorded (``meta/pushwiper_collect.json``) and a resume with other
flags is refused; other seed blocks (and DAgger rounds) join the same folder.
"""

from __future__ import annotations

import argparse
import logging

from pushwiper.commands import _args

logger = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--output_dir", required=True, help="dataset folder (created or resumed)")
    parser.add_argument(
        "--tasks",
        type=_args.int_in(1, 100_000),
        default=150,
        help="tasks: half ketchup, half peanut butter, 1/3 simple",
    )
    parser.add_argument(
        "--seed", type=_args.int_in(0, 40_000), default=0, help="task seeds are seed*100000 + i"
    )
    parser.add_argument("--jobs", type=_args.int_in(1, 256), default=1, help="worker processes")
    parser.add_argument(
        "--max_strokes", type=_args.int_in(1, 1000), default=6, help="pushes per task at most"
    )
    parser.add_argument(
        "--teacher",
        choices=TEACHERS,
        default="expert",
        help="demonstrator: the scripted expert, the look-ahead teacher (beam search in "
        "copies of the proxy; ~2-3 s per push on 2 cores, use --jobs 2), or policy_proxy "
        "(the diffusion policy of --policy with its samples scored in a proxy rebuilt from "
        "the mask: a self-distillation round; ~2 s per push)",
    )
    parser.add_argument(
        "--policy",
        metavar="CHECKPOINT",
        default=None,
        help="checkpoint (or training folder) whose samples --teacher policy_proxy scores "
        "(default: the shipped one)",
    )
    parser.add_argument(
        "--capture",
        choices=("varied", "fixed"),
        default="varied",
        help="capture pose per task: drawn from the reachable cell (p_cap then carries "
        "the view's scale to the policy) or the default pose for every task",
    )
    parser.add_argument(
        "--dagger",
        metavar="CHECKPOINT",
        default=None,
        help="DAgger round: roll out the diffusion policy of CHECKPOINT (a checkpoint or "
        "training folder) and record the --teacher's push at every state it visits; the "
        "episodes are keyed dagger/s<seed>/..., so they join an existing dataset (use a "
        "seed block of their own)",
    )
    parser.add_argument(
        "--coach",
        metavar="SLACK",
        type=_args.float_in(0.0, 0.99),
        default=0.0,
        help="with --dagger and --teacher lookahead: label each state with the push "
        "nearest the rolled-out policy's among those whose line keeps at least 1-SLACK of "
        "the best line's gain (coaching; the policy's own push is one candidate); "
        "0: the best line",
    )
    _args.add_stop_map_argument(parser)
    parser.add_argument("--no_progress", action="store_true", help="no progress bar")


#: demonstrators ``pushwiper collect --teacher`` offers
TEACHERS = ("expert", "lookahead", "policy_proxy")


_POLICIES: dict = {}


def _episode(args: tuple):
    from pushwiper.policy.closed_loop import run_task
    from pushwiper.sim import SimConfig

    task, max_strokes, teacher, dagger, policy, q_th_shape, coach = args
    sim_config = SimConfig(q_th_shape=q_th_shape)
    if teacher == "policy_proxy":
        key = ("policy_proxy", policy)
        if key not in _POLICIES:  # one load per worker process
            from pushwiper.proxy_scored import ProxyScoredPolicy

            _POLICIES[key] = ProxyScoredPolicy(policy)
        demonstrator = _POLICIES[key]
        demonstrator.reset(task.seed)  # deterministic per task (resumable); bound per episode
    elif teacher == "lookahead":
        from pushwiper.teacher import LookaheadTeacher, TeacherConfig

        # no policy samples: the demonstrations must not depend on an earlier checkpoint
        demonstrator = LookaheadTeacher(
            config=TeacherConfig(policy_samples=0, coach_slack=coach), seed=task.seed
        )
    else:
        from pushwiper.expert import ExpertPlanner

        demonstrator = ExpertPlanner(seed=task.seed)
    if dagger is None:
        return run_task(task, demonstrator, max_strokes=max_strokes, sim_config=sim_config)
    if dagger not in _POLICIES:  # one load per worker process
        from pushwiper.policy.planner import Planner

        _POLICIES[dagger] = Planner(dagger, num_threads=1)
    rollout = _POLICIES[dagger]
    rollout.reset(task.seed)  # the rollout is deterministic per task (resumable)
    return run_task(
        task, rollout, max_strokes=max_strokes, labeler=demonstrator, sim_config=sim_config
    )


#: Per dataset: the settings of each collection run (seed block, DAgger or not) in it.
RUNS_PATH = "meta/pushwiper_collect.json"


def _runs_path(output_dir):
    from pathlib import Path

    return Path(output_dir) / RUNS_PATH


def _checkpoint_argument(path, name: str) -> str:
    """``path`` (a checkpoint or training folder) as an absolute path, its config read."""
    from pathlib import Path

    from pushwiper.errors import CheckpointError, InvalidInputError
    from pushwiper.policy.checkpoint import read_meta
    from pushwiper.policy.planner import _resolve

    if not Path(path).exists():
        raise InvalidInputError(f"{name} checkpoint {str(path)!r} does not exist")
    try:
        read_meta(_resolve(path))
    except CheckpointError as exc:
        raise InvalidInputError(f"{name} is not a policy checkpoint: {exc}") from exc
    return str(Path(path).resolve())


def _check_settings(output_dir, run_key: str, settings: dict) -> dict:
    """The runs recorded in ``output_dir``; refuses a resume of ``run_key`` with other
    settings (its tasks, their material and layout, and its demonstrator follow them,
    so a mix would not be what one uninterrupted run writes)."""
    from pushwiper._io import read_json_object
    from pushwiper.errors import InvalidInputError

    path = _runs_path(output_dir)
    runs = read_json_object(path, InvalidInputError) if path.exists() else {}
    old = runs.get(run_key)
    if old is not None and old != settings:

        def flag(k: str, v: object) -> str:
            return f"without --{k}" if v is None else f"--{k} {v!r}"

        diff = ", ".join(
            f"{flag(k, old.get(k))} (now {flag(k, settings[k])})"
            for k in settings
            if old.get(k) != settings[k]
        )
        raise InvalidInputError(
            f"{output_dir} holds seed block {run_key} collected with {diff}: resume it with "
            "the same flags, or collect into a new --output_dir or with another --seed"
        )
    return runs


def collect(
    output_dir,
    *,
    tasks: int = 150,
    seed: int = 0,
    jobs: int = 1,
    max_strokes: int = 6,
    progress=True,
    teacher: str = "expert",
    capture: str = "varied",
    dagger=None,
    policy=None,
    q_th_shape: tuple[int, int] | None = (96, 96),
    coach: float = 0.0,
) -> dict:
    """Run a demonstrator (``teacher``: "expert", "lookahead" or "policy_proxy") on the
    protocol tasks and write the dataset; returns totals.  Each is deterministic per task
    (policy_proxy is reseeded by the task seed), so a resumed
    run re-collects an unfinished task exactly.  ``capture``: "varied" draws each task's
    capture pose from :data:`~pushwiper.policy.closed_loop.CAPTURE_RANGES`, "fixed" keeps
    the default one.  ``dagger``: a policy checkpoint to roll out while the demonstrator
    labels every visited state (a DAgger round; episode keys ``dagger/<task key>``).
    ``policy``: the checkpoint whose samples ``teacher="policy_proxy"`` scores (None: the
    shipped one); that demonstrator depends on it, so a dataset it writes is one round of
    self-distillation of that checkpoint.  ``q_th_shape``: where the episodes' stop rule
    counts (:attr:`pushwiper.sim.SimConfig.q_th_shape`; None = the full mask).
    ``coach``: with ``dagger`` and ``teacher="lookahead"``, the teacher's
    :attr:`~pushwiper.teacher.TeacherConfig.coach_slack` (its label is the good push
    nearest the rolled-out policy's; 0: the best push)."""
    from pushwiper.errors import InvalidInputError
    from pushwiper.policy.closed_loop import protocol_tasks
    from pushwiper.policy.dataset import DemoWriter
    from pushwiper.sim import SimConfig
    from pushwiper.stop_rule import check_shape

    if teacher not in TEACHERS:
        raise InvalidInputError(f"teacher must be one of {TEACHERS}, got {teacher!r}")
    if capture not in ("varied", "fixed"):
        raise InvalidInputError(f"capture must be 'varied' or 'fixed', got {capture!r}")
    q_th_shape = check_shape(q_th_shape)
    if tasks < 1 or jobs < 1 or max_strokes < 1:
        raise InvalidInputError(
            f"tasks, jobs and max_strokes must be >= 1, got {tasks}, {jobs}, {max_strokes}"
        )
    if not (isinstance(coach, int | float) and not isinstance(coach, bool) and 0 <= coach < 1):
        raise InvalidInputError(f"coach must be a number in [0, 1), got {coach!r}")
    if coach and (dagger is None or teacher != "lookahead"):
        raise InvalidInputError("coach needs dagger (a checkpoint) and teacher='lookahead'")
    # every argument is checked before the dataset folder is created or touched
    if dagger is not None:
        dagger = _checkpoint_argument(dagger, "dagger")
    if policy is not None:
        if teacher != "policy_proxy":
            raise InvalidInputError(f"policy is for teacher='policy_proxy', not {teacher!r}")
        policy = _checkpoint_argument(policy, "policy")
    all_tasks = protocol_tasks(tasks, seed, vary_capture=capture == "varied")
    if dagger is not None:
        import dataclasses

        all_tasks = [dataclasses.replace(t, key=f"dagger/{t.key}") for t in all_tasks]
    settings = {
        "tasks": int(tasks),
        "max_strokes": int(max_strokes),
        "teacher": teacher,
        "capture": capture,
        "q_th_shape": None if q_th_shape is None else list(q_th_shape),
        "dagger": dagger,
        "policy": policy,
    }
    if coach:  # recorded only when used: runs recorded before the flag resume as they were
        settings["coach"] = float(coach)
    run_key = f"{'dagger/' if dagger is not None else ''}s{int(seed)}"
    runs = _check_settings(output_dir, run_key, settings)
    # the expert is deterministic per task: an unfinished episode is dropped and re-collected
    writer = DemoWriter(
        output_dir, frame=SimConfig().frame, robot_type="pushwiper_proxy", on_partial="discard"
    )
    if run_key not in runs:
        from pushwiper._io import atomic_write_json

        if any(writer.has_episode(t.key) for t in all_tasks):
            logger.warning(
                "%s holds episodes of seed block %s collected before their settings were "
                "recorded; recording this run's",
                output_dir,
                run_key,
            )
        atomic_write_json(_runs_path(output_dir), {**runs, run_key: settings})
    todo = [t for t in all_tasks if not writer.has_episode(t.key)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="collect", unit="task")
    work = [(t, max_strokes, teacher, dagger, policy, q_th_shape, float(coach)) for t in todo]
    if jobs > 1:
        import multiprocessing as mp

        from pushwiper._workers import worker_init

        pool = mp.get_context("spawn").Pool(jobs, initializer=worker_init)
        results = pool.imap(_episode, work)
    else:
        pool = None
        results = map(_episode, work)
    try:
        for res in results:
            t = res.task
            writer.begin_episode(t.key, material=t.material, layout=t.layout, seed=t.seed)
            for m, a in zip(res.masks, res.actions, strict=True):
                writer.add(m, res.p_cap, a, frame=res.frame)
            writer.end_episode(
                cs=res.cs,
                initial_pixels=res.initial_pixels,
                final_pixels=res.final_pixels,
                strokes=len(res.actions),
                stop_reason=res.stop_reason,
            )
            logger.info(
                "task %s: %d pushes, CS %.1f (%s)",
                t.key,
                len(res.actions),
                res.cs,
                res.stop_reason,
                extra={
                    "data": {
                        "task": t.key,
                        "pushes": len(res.actions),
                        "cs": res.cs,
                        "stop_reason": res.stop_reason,
                        "total_pushes": writer.num_pushes,
                    }
                },
            )
            if bar is not None:
                bar.update(1)
                bar.set_postfix(pushes=writer.num_pushes)
    except BaseException:
        writer.discard_episode()  # an unfinished task is collected again on resume
        raise
    finally:
        if pool is not None:
            pool.terminate()
        if bar is not None:
            bar.close()
        writer.close()
    return {
        "episodes": writer.num_episodes,
        "pushes": writer.num_pushes,
        "frames": writer.num_frames,
        "new_tasks": len(todo),
    }


def run(args: argparse.Namespace) -> int:
    from pushwiper.logs import job_arguments, job_log

    with job_log(args.output_dir, "collect", job_arguments(args)) as log:
        totals = collect(
            args.output_dir,
            tasks=args.tasks,
            seed=args.seed,
            jobs=args.jobs,
            max_strokes=args.max_strokes,
            progress=not args.no_progress,
            teacher=args.teacher,
            capture=args.capture,
            dagger=args.dagger,
            policy=args.policy,
            q_th_shape=args.q_th_shape,
            coach=args.coach,
        )
        log.info("collected", extra={"data": totals})
    print(
        f"{args.output_dir}: {totals['episodes']} episodes, {totals['pushes']} pushes "
        f"({totals['new_tasks']} tasks collected now)"
    )
    return 0
