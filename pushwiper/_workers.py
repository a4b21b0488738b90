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


__all__ = ["PARENT_POLL_S", "exit_with_parent", "worker_init"]
