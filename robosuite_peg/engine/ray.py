"""The Ray engine: the units as Ray tasks on an embedded local Ray or a running cluster (the ``[ray]`` extra)."""

from __future__ import annotations

import os
import socket

from robosuite_peg.engine.base import _POLL_S, MAX_RETRIES, Engine, WorkerDied, _check_workers, _execute, log

ADDRESS_CHECK_TIMEOUT_S = 3.0
"""How long the reachability check of a Ray address waits before calling it unreachable, s."""


class RayEngine(Engine):
    """Ray tasks on an embedded local Ray (no address) or a running cluster.

    Each unit is a Ray task with the unit's :class:`Resources`; at most ``workers`` are in flight
    (``None``: all, the cluster's resources decide). System failures (a worker process or a node dying)
    are retried here rather than by Ray, so the count is known (:attr:`retried`); the task's own
    exceptions are re-raised as they are.
    """

    name = "ray"
    shared_filesystem = False
    distributed = True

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
