"""Pool workers end when the job that started them is killed (pushwiper._workers)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: A job as eval and collect run theirs: a spawn pool with the library's initializer,
#: one worker busy for a minute.  It prints the worker's pid, then waits.
JOB = textwrap.dedent(
    """
    import multiprocessing as mp, os, sys, time
    from functools import partial
    from pushwiper._workers import worker_init

    if __name__ == "__main__":
        ctx = mp.get_context("spawn")
        pool = ctx.Pool(1, initializer=partial(worker_init, 0.05))
        print(pool.apply(os.getpid), flush=True)
        pool.apply_async(time.sleep, (60,))
        time.sleep(60)
    """
)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, exited but not yet reaped, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_worker_exits_soon_after_its_job_is_killed(sig):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    job = subprocess.Popen([sys.executable, "-c", JOB], stdout=subprocess.PIPE, text=True, env=env)
    try:
        worker = int(job.stdout.readline())
        assert _alive(worker)
        job.send_signal(sig)
        job.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(worker), "the worker outlived its killed job"
    finally:
        if job.poll() is None:
            job.kill()
            job.wait()


def test_worker_init_keeps_the_headless_settings(monkeypatch):
    from pushwiper import _workers

    started = []
    monkeypatch.setattr(_workers, "exit_with_parent", lambda poll_s: started.append(poll_s))
    for k in ("SDL_VIDEODRIVER", "SDL_AUDIODRIVER", "OMP_NUM_THREADS"):
        monkeypatch.delenv(k, raising=False)
    _workers.worker_init()
    assert os.environ["SDL_VIDEODRIVER"] == "dummy" and os.environ["OMP_NUM_THREADS"] == "1"
    assert started == [_workers.PARENT_POLL_S]


def test_pool_map_returns_results_in_order_and_reraises_a_failure():
    import math

    from pushwiper._workers import pool_map

    heard = []
    assert pool_map(math.sqrt, [1.0, 4.0, 9.0], 2, lambda k, r: heard.append((k, r))) == [
        1.0,
        2.0,
        3.0,
    ]
    assert sorted(heard) == [(0, 1.0), (1, 2.0), (2, 3.0)]
    with pytest.raises(ValueError, match="math domain"):
        pool_map(math.sqrt, [1.0, -1.0], 2)


def test_pool_map_runs_here_for_one_job_or_one_item():
    """No pool: a lambda (which a spawn worker could not unpickle) runs in this process."""
    from pushwiper._workers import pool_map

    assert pool_map(lambda x: x + 1, [1, 2, 3], 1) == [2, 3, 4]
    assert pool_map(lambda x: x * 2, [5], 4) == [10]
