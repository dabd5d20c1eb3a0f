"""The local engine: the units in this process (1 worker, or one unit) or in a pool of spawned processes."""

from __future__ import annotations

import os
import queue as queue_module
import time

from robosuite_peg.engine.base import (
    _POLL_S,
    _REPORTER,
    _SINK,
    MAX_RETRIES,
    Engine,
    WorkerDied,
    _check_workers,
    _execute,
    clear_cache,
    log,
    single_threaded_blas,
)

PARENT_CHECK_S = 1.0
"""How often a local pool worker checks that its driver is alive, s."""


def _exit_with_parent(parent: int) -> None:
    # A driver killed outright (SIGKILL, or SIGTERM before the pool shuts down) cannot stop its pool: without
    # this the workers would finish their units (a SAC trial: many minutes) as orphans, holding the cores.
    while True:
        time.sleep(PARENT_CHECK_S)
        if os.getppid() != parent:
            os._exit(1)


def _worker_init(sink, driver: int) -> None:
    """A pool worker's start: its BLAS threads, the progress queue, and the watch on ``driver`` (the pid of the
    process that started the pool)."""
    # A driver killed while this worker was still starting (a spawned interpreter takes seconds to import)
    # has already left it to init (pid 1): reading the parent here would watch init for ever and leave the
    # worker blocked on its call queue as an orphan. Hence the driver's own pid, checked now and every second.
    if os.getppid() != driver:
        os._exit(1)
    # One unit per process and core: keep BLAS/torch from oversubscribing the machine.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _SINK[0] = sink  # a queue reaches a pool worker only through its initializer
    import threading

    threading.Thread(target=_exit_with_parent, args=(driver,), daemon=True, name="exit-with-driver").start()


class LocalEngine(Engine):
    """Today's machine: in this process (1 worker, or one unit) or a pool of spawned processes.

    Spawned, not forked: fresh interpreters, no forked MuJoCo / GL state. A process that dies breaks the
    whole pool (``BrokenProcessPool``): the pool is rebuilt and the units that were in flight run again.
    """

    name = "local"

    def __init__(self, workers: int | None = 1, address: str | None = None, *, max_retries: int = MAX_RETRIES):
        """``workers``: processes at most (``None``: 1, in this process); ``address`` must be ``None`` (this
        machine: the argument is there for :func:`robosuite_peg.engine.make_engine`'s one factory signature)."""
        if address is not None:
            raise ValueError(f"--ray-address {address!r} needs --engine ray (the local engine runs on this machine)")
        self.workers = _check_workers(1 if workers is None else workers)
        self.max_retries = max_retries
        self.pool_starts = 0
        """Process pools started so far (1 + the times a dead worker broke one)."""

    def _run(self, tasks, bar):
        if self.workers == 1 or len(tasks) == 1:
            try:
                for i, t in enumerate(tasks):
                    _REPORTER[0] = lambda k, i=i: bar.add(i, k)
                    try:
                        with single_threaded_blas():
                            result = t.fn(*t.args)
                    finally:
                        _REPORTER[0] = None
                    bar.done(t)
                    yield t, result
            finally:
                clear_cache()  # the env lives as long as this run, not as long as the driver
            return
        yield from self._pool(tasks, bar)

    def _pool(self, tasks, bar):
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        from concurrent.futures.process import BrokenProcessPool

        ctx = mp.get_context("spawn")
        sink = ctx.Queue()
        attempts = dict.fromkeys(range(len(tasks)), 0)
        todo = list(range(len(tasks)))

        def drain():
            while True:
                try:
                    tag, k = sink.get_nowait()
                except (queue_module.Empty, OSError, EOFError):
                    return
                bar.add(tag, k)

        while todo:
            self.pool_starts += 1
            pool = ProcessPoolExecutor(min(self.workers, len(todo)), mp_context=ctx, initializer=_worker_init,
                                      initargs=(sink, os.getpid()))
            try:
                futures = {}
                for i in todo:
                    attempts[i] += 1
                    futures[pool.submit(_execute, tasks[i].fn, tasks[i].args, i)] = i
                broken = None
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                    drain()
                    for f in done:
                        i = futures[f]
                        try:
                            result = f.result()
                        except BrokenProcessPool as exc:
                            broken = exc
                            continue
                        todo.remove(i)
                        bar.done(tasks[i])
                        yield tasks[i], result
                    if broken is not None:
                        break
                drain()
                if broken is not None:
                    for i in todo:
                        bar.restart(tasks[i])
                    worst = max(todo, key=lambda i: attempts[i])
                    if attempts[worst] > self.max_retries:
                        raise WorkerDied(
                            f"a worker process died running unit {tasks[worst].key!r} ({attempts[worst]} attempts; "
                            f"it crashed, was killed, or could not start: {broken})") from broken
                    log.warning("a worker process died; re-running %d unfinished unit(s) in a new pool", len(todo))
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
