"""Worker processes that do not outlive the job that started them.

``pushwiper eval --jobs N`` and ``pushwiper collect --jobs N`` run their cases in a
``spawn`` process pool.  When the parent is killed (``kill``, a scheduler's SIGTERM or
SIGKILL, an out-of-memory kill), nothing runs its cleanup: the workers are re-parented
and, blocked on a queue whose writers they hold themselves, would wait for ever with the
proxy and the policy in memory (1.5 GB each, seen on 24 Dec).  :func:`worker_init` makes
each worker watch its parent and exit as soon as it is gone.
"""

from __future__ import annotations

import os
import threading
import time

#: Seconds between two checks of the parent process.
PARENT_POLL_S = 1.0


def exit_with_parent(poll_s: float = PARENT_POLL_S) -> threading.Thread:
    """Start a daemon thread that ends this process once its parent process is gone.

    The parent is the process that ran this call's process (``os.getppid()`` now); when
    the OS re-parents this process, the thread calls ``os._exit(1)`` (no cleanup: the
    job's results are the parent's to write, and it is dead).  Returns the thread.
    """
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    thread = threading.Thread(target=watch, name="pushwiper-parent-watch", daemon=True)
    thread.start()
    return thread


def worker_init(poll_s: float = PARENT_POLL_S) -> None:
    """Initializer of the library's process pools: headless SDL, one OpenMP thread
    (unless set), and :func:`exit_with_parent`."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    exit_with_parent(poll_s)


def pool_map(fn, items: list, jobs: int, on_result=None) -> list:
    """``fn(item)`` for every item, in ``jobs`` spawn worker processes (initialised by
    :func:`worker_init`), or here, one after another, when ``jobs <= 1`` or there is one
    item at most; the results in ``items``' order.

    ``fn`` and the items must be picklable (``fn`` a module-level function).
    ``on_result(k, result)`` runs in this process as item ``k`` finishes (completion
    order).  When an item raises (or on Ctrl-C) the items not yet started are cancelled
    and the error is re-raised once the running ones end."""
    out: list = [None] * len(items)
    if jobs <= 1 or len(items) <= 1:
        for k, item in enumerate(items):
            out[k] = fn(item)
            if on_result is not None:
                on_result(k, out[k])
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=max(1, min(jobs, len(items))), mp_context=ctx, initializer=worker_init
    ) as pool:
        futures = {pool.submit(fn, item): k for k, item in enumerate(items)}
        try:
            for fut in as_completed(futures):
                k = futures[fut]
                out[k] = fut.result()
                if on_result is not None:
                    on_result(k, out[k])
        except BaseException:  # an item failed (or Ctrl-C): do not start the others
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return out


__all__ = ["PARENT_POLL_S", "exit_with_parent", "pool_map", "worker_init"]
