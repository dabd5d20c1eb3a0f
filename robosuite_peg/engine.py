"""Layer 1: one seam for fanning out independent units of work (shards, episode chunks, trials).

Two backends behind one interface, :class:`Engine`:

* ``local`` (the default): the units run in this process (``workers=1``, or a single unit) or in a
  pool of ``workers`` spawned processes on this machine. Needs nothing beyond the standard library.
* ``ray``: the units run as Ray tasks, on an embedded local Ray (``ray.init()`` in this process, no
  address) or on a running cluster (``address="HOST:PORT"``, ``"auto"``, or the ``RAY_ADDRESS``
  variable). Ray is an optional extra (``pip install robosuite_peg[ray]``), imported only here, only
  when this backend is used.

A unit is a :class:`Task`: a picklable module-level function and its arguments, the number of progress
units it stands for (samples, episodes, 1 for a trial) and the resources it needs (:class:`Resources`,
CPUs and GPUs; Ray schedules by them). :meth:`Engine.run` yields ``(task, result)`` as units finish,
in completion order, with one tqdm bar over all the units; callers that need an order sort by
``task.key``. Results do not depend on the engine or on the number of workers: the callers seed each
unit from its own identity (shard ``i`` from ``(seed, i)``, episode ``i`` from ``(seed, scenario, i)``).

Faults: a worker process (or a Ray node) that dies mid-unit has the unit run again, in a fresh process
or on another node, up to ``max_retries`` times (:class:`WorkerDied` after that); an exception the unit
itself raises is not retried (it would raise again) and reaches the caller unchanged. Units must
therefore be idempotent: the collector writes each shard atomically and a retried shard task that finds
its shard already complete returns it instead of writing it again; the driver alone writes the manifest.

Inside a unit, :func:`report_progress` advances the bar before the unit ends (the local backends pass it
through to the driver; under Ray the bar advances when a unit ends), and :func:`cached` keeps an
expensive object (an environment) per worker process across units.
"""

from __future__ import annotations

import logging
import os
import queue as queue_module
import socket
import time
from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)

ENGINES = ("local", "ray")
"""Names of the engines (``--engine``)."""
DEFAULT_ENGINE = "local"
MAX_RETRIES = 2
"""Times a unit whose worker died is run again before :class:`WorkerDied` (3 attempts in all)."""
ADDRESS_CHECK_TIMEOUT_S = 3.0
"""How long the reachability check of a Ray address waits before calling it unreachable, s."""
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


# ---------------------------------------------------------------------------------------- the interface


class Engine:
    """Runs :class:`Task` lists (see the module docstring). Use as a context manager, or call :meth:`close`."""

    name: str = ""
    workers: int | None = None
    """Units at most in flight (``None``: as many as the cluster's resources allow)."""
    max_retries: int = MAX_RETRIES
    shared_filesystem: bool = True
    """Whether the workers see the driver's files at the same paths by default (see the collector's ``shard_store``)."""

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


# ---------------------------------------------------------------------------------------- local


class LocalEngine(Engine):
    """Today's machine: in this process (1 worker, or one unit) or a pool of spawned processes.

    Spawned, not forked: fresh interpreters, no forked MuJoCo / GL state. A process that dies breaks the
    whole pool (``BrokenProcessPool``): the pool is rebuilt and the units that were in flight run again.
    """

    name = "local"

    def __init__(self, workers: int = 1, max_retries: int = MAX_RETRIES):
        self.workers = _check_workers(workers)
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


# ---------------------------------------------------------------------------------------- ray


class RayEngine(Engine):
    """Ray tasks on an embedded local Ray (no address) or a running cluster.

    Each unit is a Ray task with the unit's :class:`Resources`; at most ``workers`` are in flight
    (``None``: all, the cluster's resources decide). System failures (a worker process or a node dying)
    are retried here rather than by Ray, so the count is known (:attr:`retried`); the task's own
    exceptions are re-raised as they are.
    """

    name = "ray"
    shared_filesystem = False

    def __init__(self, workers: int | None = None, address: str | None = None, max_retries: int = MAX_RETRIES):
        self.workers = None if workers is None else _check_workers(workers)
        self.max_retries = max_retries
        self.retried = 0
        """Units run again because their worker or node died."""
        self.address = resolve_address(address)
        ray = _import_ray()
        self._started = False
        if ray.is_initialized():
            return  # a caller's Ray (e.g. the pipeline's engine): use it, leave it running
        kwargs: dict = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if self.address is None:
            # Embedded: this process starts a local Ray sized to the workers asked for (the machine's cores by default).
            kwargs["num_cpus"] = self.workers or os.cpu_count() or 1
            self.shared_filesystem = True  # one machine: the workers see the driver's files
        else:
            _check_reachable(self.address)
            kwargs["address"] = self.address
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ValueError(f"cannot connect to Ray at {self.address!r}: {exc}") from exc
        self._started = True
        log.info("Ray %s: %s", "embedded" if self.address is None else f"at {self.address}", ray.cluster_resources())

    def _run(self, tasks, bar):
        ray = _import_ray()
        from ray.exceptions import RayTaskError

        remote = ray.remote(_execute)
        cwd = os.getcwd()
        attempts = dict.fromkeys(range(len(tasks)), 0)
        waiting = list(range(len(tasks)))
        running: dict = {}

        def submit(i):
            t = tasks[i]
            attempts[i] += 1
            ref = remote.options(num_cpus=t.resources.cpus, num_gpus=t.resources.gpus, max_retries=0,
                                 retry_exceptions=False).remote(t.fn, t.args, i, cwd)
            running[ref] = i

        try:
            while waiting or running:
                while waiting and (self.workers is None or len(running) < self.workers):
                    submit(waiting.pop(0))
                done, _ = ray.wait(list(running), num_returns=1, timeout=_POLL_S)
                for ref in done:
                    i = running.pop(ref)
                    try:
                        result = ray.get(ref)
                    except RayTaskError as exc:  # the unit's own exception: re-raised as the unit raised it
                        cause = getattr(exc, "cause", None)
                        raise (cause if isinstance(cause, Exception) else exc.as_instanceof_cause()) from None
                    except ray.exceptions.RayError as exc:  # the worker or its node died, an object was lost
                        if attempts[i] > self.max_retries:
                            raise WorkerDied(f"a Ray worker died running unit {tasks[i].key!r} ({attempts[i]} "
                                             f"attempts): {type(exc).__name__}: {exc}") from exc
                        log.warning("unit %r: its Ray worker died (%s); running it again", tasks[i].key,
                                    type(exc).__name__)
                        self.retried += 1
                        bar.restart(tasks[i])
                        waiting.insert(0, i)
                        continue
                    bar.done(tasks[i])
                    yield tasks[i], result
        finally:
            for ref in running:
                ray.cancel(ref, force=True)

    def cluster_resources(self) -> dict[str, float]:
        return dict(_import_ray().cluster_resources())

    def close(self) -> None:
        if self._started:
            _import_ray().shutdown()
            self._started = False

    def describe(self) -> str:
        where = "embedded" if self.address is None else self.address
        return f"ray engine ({where}), {self.workers or 'all'} workers"


def _import_ray():
    # No telemetry from a library: Ray's usage stats stay off unless the user turned them on.
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError as exc:
        raise ValueError("engine 'ray' needs Ray: pip install 'robosuite_peg[ray]' (or pip install 'ray>=2.9,<3')") from exc
    return ray


def resolve_address(address: str | None) -> str | None:
    """The Ray address to connect to: ``address``, else ``$RAY_ADDRESS``, else ``None`` (embedded Ray).

    Accepted: ``HOST:PORT``, ``ray://HOST:PORT`` (Ray Client) and ``auto`` (the cluster ``ray start``
    left on this machine). Raises ``ValueError`` naming the bad value otherwise.
    """
    if address is None:
        address = os.environ.get("RAY_ADDRESS") or None
    if address is None:
        return None
    address = str(address).strip()
    if address == "auto":
        return address
    _split_address(address)
    return address


def _split_address(address: str) -> tuple[str, int]:
    rest = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"Ray address {address!r} is not HOST:PORT, ray://HOST:PORT or 'auto' "
                         "(e.g. 10.0.0.5:6379, the address `ray start --head` prints)")
    return host, int(port)


def _check_reachable(address: str) -> None:
    """Fail fast on an address nothing listens on (``ray.init`` would wait about a minute)."""
    if address == "auto":
        return
    host, port = _split_address(address)
    try:
        with socket.create_connection((host, port), timeout=ADDRESS_CHECK_TIMEOUT_S):
            pass
    except OSError as exc:
        raise ValueError(f"cannot reach Ray at {address!r} ({exc.strerror or exc}): start a cluster there with "
                         "`ray start --head --port PORT`, or use --engine ray without --ray-address for an "
                         "embedded local Ray") from None


def _check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r} must be an integer >= 1")
    return workers


def make_engine(engine: str | Engine = DEFAULT_ENGINE, workers: int | None = None, address: str | None = None) -> Engine:
    """An :class:`Engine` by name (``"local"`` or ``"ray"``); an :class:`Engine` is returned as it is.

    Args:
        workers: units in flight at most; ``None``: 1 for ``local``, the cluster's (or, embedded, the
            machine's) CPUs for ``ray``.
        address: Ray only: ``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``; ``None``: ``$RAY_ADDRESS``, else
            an embedded local Ray.
    """
    if isinstance(engine, Engine):
        return engine
    if engine == "local":
        if address is not None:
            raise ValueError(f"--ray-address {address!r} needs --engine ray (the local engine runs on this machine)")
        return LocalEngine(1 if workers is None else workers)
    if engine == "ray":
        return RayEngine(workers, address)
    raise ValueError(f"engine={engine!r}; valid engines are {list(ENGINES)}")


@contextmanager
def open_engine(engine: str | Engine = DEFAULT_ENGINE, workers: int | None = None,
                address: str | None = None) -> Iterator[Engine]:
    """``with open_engine("ray", 2) as e``: :func:`make_engine`'s engine, closed at the end only if made here."""
    made = make_engine(engine, workers, address)
    try:
        yield made
    finally:
        if made is not engine:
            made.close()
