"""Layer 1: one seam for fanning out independent units of work (shards, episode chunks, trials).

Two backends behind one interface, :class:`Engine`:

* ``local`` (the default): the units run in this process (``workers=1``, or a single unit) or in a
  pool of ``workers`` spawned processes on this machine. Needs nothing beyond the standard library.
* ``ray``: the units run as Ray tasks, on an embedded local Ray (``ray.init()`` in this process, no
  address) or on a running cluster (``address="HOST:PORT"``, ``"auto"``, or the ``RAY_ADDRESS``
  variable). Ray is an optional extra (``pip install robosuite_peg[ray]``), imported only by
  :mod:`.ray`, only when this backend is used.

Modules: :mod:`.base` (the interface and what runs inside a unit), :mod:`.local`, :mod:`.ray`; here the
registry :data:`ENGINES` (a new backend is a module with an :class:`Engine` subclass and one
:func:`register_engine` call), :func:`make_engine` and :func:`open_engine`.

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

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from robosuite_peg.engine.base import (
    MAX_RETRIES,
    Engine,
    Resources,
    Task,
    WorkerDied,
    cached,
    clear_cache,
    report_progress,
    single_threaded_blas,
)
from robosuite_peg.engine.local import LocalEngine, _worker_init
from robosuite_peg.engine.ray import RayEngine, resolve_address
from robosuite_peg.registry import Registry

EngineFactory = Callable[[int | None, str | None], Engine]
"""What :func:`register_engine` takes: ``factory(workers, address)`` -> an :class:`Engine` (an Engine subclass
whose constructor takes those two is one; its class attribute :attr:`Engine.distributed` is then read by name)."""
ENGINES: Registry = Registry("engine")
"""The engines by name (``--engine``): :func:`register_engine` adds one."""
DEFAULT_ENGINE = "local"


def register_engine(name: str, factory: EngineFactory, overwrite: bool = False) -> EngineFactory:
    """Make ``factory`` the engine called ``name`` (``make_engine(name, workers, address)``, ``--engine name``)."""
    return ENGINES.register(name, factory, overwrite)


register_engine("local", LocalEngine)
register_engine("ray", RayEngine)


def _factory(engine: str) -> EngineFactory:
    return ENGINES.get_checked(engine)


def engine_is_distributed(engine: str | Engine) -> bool:
    """:attr:`Engine.distributed` of an engine, or of the engine a name makes (before making it)."""
    if isinstance(engine, Engine):
        return engine.distributed
    return bool(getattr(_factory(engine), "distributed", False))


def make_engine(engine: str | Engine = DEFAULT_ENGINE, workers: int | None = None, address: str | None = None) -> Engine:
    """An :class:`Engine` by name (a key of :data:`ENGINES`); an :class:`Engine` is returned as it is.

    Args:
        workers: units in flight at most; ``None``: 1 for ``local``, the cluster's (or, embedded, the
            machine's) CPUs for ``ray``.
        address: Ray only: ``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``; ``None``: ``$RAY_ADDRESS``, else
            an embedded local Ray.
    """
    if isinstance(engine, Engine):
        return engine
    return _factory(engine)(workers, address)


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


__all__ = [
    "DEFAULT_ENGINE", "ENGINES", "MAX_RETRIES", "Engine", "EngineFactory", "LocalEngine", "RayEngine", "Resources", "Task",
    "WorkerDied", "cached", "clear_cache", "engine_is_distributed", "make_engine", "open_engine", "register_engine",
    "report_progress", "resolve_address", "single_threaded_blas",
    "_worker_init",  # the tests start a pool worker by hand
]
