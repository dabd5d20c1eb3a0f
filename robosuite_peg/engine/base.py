"""The engine's interface (:class:`Engine`, :class:`Task`, :class:`Resources`) and what runs inside a unit
(:func:`report_progress`, :func:`cached`, the single-threaded BLAS); see :mod:`robosuite_peg.engine`."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)

MAX_RETRIES = 2
"""Times a unit whose worker died is run again before :class:`WorkerDied` (3 attempts in all)."""
_POLL_S = 0.2
"""How often the driver looks for finished units and progress while it waits, s."""


class WorkerDied(RuntimeError):
    """A worker process (or node) died running a unit, ``max_retries`` + 1 times."""


@dataclass(frozen=True)
class Resources:
    """What one unit needs while it runs (Ray schedules by it; the local pool runs one unit per process)."""

    cpus: float = 1.0
    """CPU cores."""
    gpus: float = 0.0
    """GPUs (fractions share one)."""


@dataclass(frozen=True)
class Task:
    """One independent unit of work: ``fn(*args)`` in some worker process.

    ``fn`` must be a module-level function (it is pickled by reference) and ``args`` picklable.
    """

    fn: Callable
    args: tuple = ()
    key: Hashable = None
    """The unit's identity (shard index, ``(scenario, first episode)``, a trial's name): in messages and for sorting."""
    units: int = 1
    """Progress units the task stands for (samples of a shard, episodes of a chunk, 1 for a trial), >= 1."""
    resources: Resources = field(default_factory=Resources)


# ---------------------------------------------------------------------------------------- inside a unit

_REPORTER: list = [None]  # this process's progress sink for the running unit: callable(k) or None
_SINK: list = [None]  # a local pool worker's queue to the driver (set by the pool's initializer)
_CACHE: dict = {}


def report_progress(k: int = 1) -> None:
    """Advance the driver's progress bar by ``k`` units of the running task (no-op outside an engine)."""
    sink = _REPORTER[0]
    if sink is not None:
        sink(k)


def cached(key: Hashable, factory: Callable[[], Any]) -> Any:
    """``factory()``, built once per worker process and ``key`` and reused by later units there.

    One object is kept per process: another ``key`` closes the previous object (its ``close()``, if any)
    and builds a new one. The local engine drops its in-process cache when :meth:`Engine.run` ends.
    """
    if key not in _CACHE:
        clear_cache()
        _CACHE[key] = factory()
    return _CACHE[key]


def clear_cache() -> None:
    """Close and drop what :func:`cached` holds in this process."""
    for obj in _CACHE.values():
        close = getattr(obj, "close", None)
        if callable(close):
            try:
                close()
            except Exception:  # closing a half-broken env must not mask the real outcome
                log.debug("closing a cached object failed", exc_info=True)
    _CACHE.clear()


_BLAS_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "scipy_openblas_set_num_threads64_")
_BLAS_GETTERS = tuple(name.replace("_set_", "_get_") for name in _BLAS_SETTERS)


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the body with one OpenBLAS thread in every OpenBLAS this process has loaded (numpy's, scipy's).

    Why: the thread count changes OpenBLAS's floating-point results in the last bits (the collector's
    peg poses differed by 6e-11 between one and two threads), so a unit gets the same bits in the driver,
    in a pool process and in a Ray worker (Ray sets ``OMP_NUM_THREADS=1``) only with the count fixed.
    One thread per unit is also what a process per core wants. Linux (``/proc/self/maps``); elsewhere a no-op.
    """
    import ctypes

    restore = []
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and ".so" in line}
    except OSError:
        paths = set()
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in zip(_BLAS_SETTERS, _BLAS_GETTERS, strict=True):
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                setter.argtypes = [ctypes.c_int]
                restore.append((setter, int(getter())))
                setter(1)
                break
    try:
        yield
    finally:
        for setter, n in restore:
            setter(n)


def _execute(fn: Callable, args: tuple, tag: int, cwd: str | None = None) -> Any:
    """Run one unit in a worker, routing :func:`report_progress` to this process's queue to the driver, if any.

    ``cwd``: the driver's working directory, entered when this machine has it (a Ray worker starts
    elsewhere), so relative paths mean what they mean to the driver on a shared filesystem.
    """
    if cwd is not None and os.path.isdir(cwd):
        os.chdir(cwd)
    sink = _SINK[0]
    if sink is None:
        _REPORTER[0] = None
    else:
        pending = [0, time.monotonic()]

        def report(k: int) -> None:
            pending[0] += k
            if time.monotonic() - pending[1] > _POLL_S:
                sink.put((tag, pending[0]))
                pending[0], pending[1] = 0, time.monotonic()

        _REPORTER[0] = report
    try:
        with single_threaded_blas():
            return fn(*args)
    finally:
        if sink is not None and pending[0]:
            sink.put((tag, pending[0]))
        _REPORTER[0] = None


# ---------------------------------------------------------------------------------------- the interface


class Engine:
    """Runs :class:`Task` lists (see the module docstring). Use as a context manager, or call :meth:`close`."""

    name: str = ""
    workers: int | None = None
    """Units at most in flight (``None``: as many as the cluster's resources allow)."""
    max_retries: int = MAX_RETRIES
    shared_filesystem: bool = True
    """Whether the workers see the driver's files at the same paths by default (see the collector's ``shard_store``)."""
    distributed: bool = False
    """Whether the units spread over a cluster's resources, ``workers=None`` meaning as many as those allow (a
    class attribute: :func:`robosuite_peg.engine.engine_is_distributed` reads it from an engine's name). An engine
    that is not (the local one) runs ``workers`` processes: the callers then default to their config's count."""

    def run(self, tasks: Sequence[Task], *, desc: str = "", unit: str = "unit", progress: bool = True,
            initial: int = 0, total: int | None = None) -> Iterator[tuple[Task, Any]]:
        """Run ``tasks``; yields ``(task, result)`` as each one finishes (completion order).

        Args:
            desc, unit: the progress bar's label and unit name.
            progress: show the bar (tqdm, on stderr).
            initial, total: the bar's start (units done before this call, e.g. resumed shards) and total
                (default ``initial`` + the tasks' units).

        Raises:
            WorkerDied: a unit's worker died ``max_retries`` + 1 times (finished units were yielded before).
            Exception: whatever a unit raised, unchanged (the other units are cancelled).
        """
        tasks = list(tasks)
        for t in tasks:
            if isinstance(t.units, bool) or int(t.units) != t.units or t.units < 1:
                raise ValueError(f"task {t.key!r}: units={t.units!r} must be an integer >= 1")
        if not tasks:
            return
        bar = _Bar(progress, desc, unit, initial, initial + sum(t.units for t in tasks) if total is None else total, tasks)
        try:
            yield from self._run(tasks, bar)
        finally:
            bar.close()

    def _run(self, tasks: list[Task], bar: _Bar) -> Iterator[tuple[Task, Any]]:
        raise NotImplementedError

    def cluster_resources(self) -> dict[str, float]:
        """Resources the units can be spread over: ``{"CPU": n, "GPU": n, ...}``."""
        return {"CPU": float(self.workers or os.cpu_count() or 1), "GPU": 0.0}

    def close(self) -> None:
        """Release the workers (the local pool; Ray, if this engine started it)."""

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def describe(self) -> str:
        """One line for logs: the backend and its workers."""
        return f"{self.name} engine, {self.workers or 'all'} workers"


class _Bar:
    """One tqdm bar over all the units; a task's partial reports never count beyond its ``units``."""

    def __init__(self, show: bool, desc: str, unit: str, initial: int, total: int, tasks: list[Task]):
        self.units = {id(t): int(t.units) for t in tasks}
        self.tag = {i: id(t) for i, t in enumerate(tasks)}
        self.partial: dict[int, int] = {}
        self.base = initial
        self.bar = None
        if show:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit=unit, desc=desc, smoothing=0.1)

    def add(self, tag: int, k: int) -> None:
        t = self.tag[tag]
        self.partial[t] = min(self.units[t], self.partial.get(t, 0) + k)
        self._show()

    def done(self, task: Task) -> None:
        self.partial[id(task)] = self.units[id(task)]
        self._show()

    def restart(self, task: Task) -> None:
        """A retried task starts again from nothing."""
        self.partial[id(task)] = 0
        self._show()

    def _show(self) -> None:
        if self.bar is not None:
            self.bar.update(self.base + sum(self.partial.values()) - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r} must be an integer >= 1")
    return workers
