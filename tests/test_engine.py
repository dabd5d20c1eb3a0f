"""The executor seam (robosuite_peg/engine/): local and Ray engines give the same datasets and records.

Fast tests (no Ray): bad input, the local pool (results, progress, a dead worker retried, a unit's own
exception unchanged), the episode chunking. ``@pytest.mark.ray`` tests: a real two-node Ray cluster on
this machine (``ray start --head`` and ``ray start --address``, 1 CPU each, in a temporary folder of their
own, stopped at the end): collection byte-identical to the local engine, a worker node's raylet killed
mid-collection, evaluation records identical, an embedded Ray from the CLI, bad and unreachable addresses.
"""

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from robosuite_peg.cli import main as cli_main
from robosuite_peg.engine import (
    MAX_RETRIES,
    Engine,
    LocalEngine,
    Resources,
    Task,
    WorkerDied,
    make_engine,
    report_progress,
    resolve_address,
)
from robosuite_peg.exploration import CollectConfig, collect, load_dataset
from robosuite_peg.rl.evaluate import episode_chunks, evaluate

# ---------------------------------------------------------------------------------------- units of the tests
# Module-level: a spawned pool worker imports them by name.


def _square(x: int) -> int:
    for _ in range(x):
        report_progress(1)
    return x * x


def _die_once(marker: str) -> str:
    """Kills its worker process the first time (no marker yet), returns the second time."""
    if not os.path.exists(marker):
        Path(marker).write_text("died")
        os._exit(1)
    return "survived"


def _always_die() -> None:
    os._exit(1)


def _raise(message: str) -> None:
    raise KeyError(message)


# ---------------------------------------------------------------------------------------- no Ray


@pytest.mark.parametrize("kwargs, match", [
    ({"engine": "spark"}, r"engine='spark'; valid engines are \['local', 'ray'\]"),
    ({"engine": "local", "workers": 0}, "workers=0 must be an integer >= 1"),
    ({"engine": "local", "workers": True}, "workers=True must be an integer >= 1"),
    ({"engine": "local", "workers": "2"}, "workers='2' must be an integer >= 1"),
    ({"engine": "local", "address": "10.0.0.1:6379"}, "needs --engine ray"),
])
def test_make_engine_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_engine(**kwargs)


def test_an_engine_is_a_registered_factory_and_says_whether_it_is_distributed():
    from robosuite_peg.engine import ENGINES, engine_is_distributed, register_engine

    class ClusterEngine(LocalEngine):  # stands in for a new backend's module
        name = "cluster"
        distributed = True

    register_engine("cluster", ClusterEngine)
    try:
        engine = make_engine("cluster", 2)
        assert isinstance(engine, ClusterEngine) and engine.workers == 2 and engine_is_distributed("cluster")
        assert engine_is_distributed("ray") and engine_is_distributed(engine)
        assert not engine_is_distributed("local") and not engine_is_distributed(LocalEngine(1))
        with pytest.raises(ValueError, match="engine 'local' is already registered"):
            register_engine("local", ClusterEngine)
        with pytest.raises(ValueError, match=r"engine='spark'; valid engines are \['local', 'ray', 'cluster'\]"):
            engine_is_distributed("spark")
    finally:
        del ENGINES["cluster"]


@pytest.mark.parametrize("address", ["nohost", "host:", ":6379", "host:port", "host:70000", "ray://host"])
def test_bad_address_format_names_the_value(address):
    with pytest.raises(ValueError, match=f"Ray address {address!r} is not HOST:PORT"):
        resolve_address(address)


def test_address_from_the_environment(monkeypatch):
    monkeypatch.setenv("RAY_ADDRESS", "10.1.2.3:6379")
    assert resolve_address(None) == "10.1.2.3:6379"
    assert resolve_address("auto") == "auto" and resolve_address("ray://h:10001") == "ray://h:10001"
    monkeypatch.delenv("RAY_ADDRESS")
    assert resolve_address(None) is None  # embedded


@pytest.mark.slow  # spawns a process pool (~3-10 s)
@pytest.mark.parametrize("workers", [1, 2])
def test_local_engine_runs_every_unit_once_with_one_progress_bar(workers, capsys):
    tasks = [Task(_square, (k,), key=k, units=max(k, 1)) for k in range(5)]
    with LocalEngine(workers) as engine:
        out = dict((t.key, r) for t, r in engine.run(tasks, desc="squares", unit="step", progress=True))
    assert out == {k: k * k for k in range(5)}
    err = capsys.readouterr().err
    assert "squares: 100%" in err and "11/11" in err  # one bar over all the units declared: 1 + 1 + 2 + 3 + 4
    assert engine.pool_starts == (0 if workers == 1 else 1)


@pytest.mark.slow  # spawns a process pool (~3-10 s)
def test_local_engine_reruns_a_unit_whose_worker_died(tmp_path):
    engine = LocalEngine(2)
    tasks = [Task(_die_once, (str(tmp_path / "marker"),), key="dies"), Task(_square, (3,), key="fine")]
    out = {t.key: r for t, r in engine.run(tasks, progress=False)}
    assert out == {"dies": "survived", "fine": 9}
    assert engine.pool_starts == 2  # the pool broke once and was rebuilt once


@pytest.mark.slow  # spawns a process pool (~3-10 s)
def test_local_engine_gives_up_after_max_retries():
    engine = LocalEngine(2)
    with pytest.raises(WorkerDied, match=f"unit 'doomed' \\({MAX_RETRIES + 1} attempts"):
        list(engine.run([Task(_always_die, key="doomed"), Task(_square, (1,), key="fine")], progress=False))
    assert engine.pool_starts == MAX_RETRIES + 1


@pytest.mark.slow  # spawns a process pool (~3-10 s)
@pytest.mark.parametrize("workers", [1, 2])
def test_a_units_own_exception_is_not_retried_and_arrives_unchanged(workers):
    engine = LocalEngine(workers)
    with pytest.raises(KeyError, match="boom"):
        list(engine.run([Task(_raise, ("boom",), key=0), Task(_raise, ("boom",), key=1)], progress=False))
    assert engine.pool_starts == (0 if workers == 1 else 1)


def test_episode_chunks_cover_every_episode_once():
    assert episode_chunks(50, 5, 1) == [(0, 50)]  # one worker: one unit per scenario
    chunks = episode_chunks(50, 5, 4)  # 250 episodes over 4 workers: ~12 units of >= 5 episodes
    assert [a for a, _ in chunks] == list(range(0, 50, chunks[0][1])) and sum(n for _, n in chunks) == 50
    assert min(n for _, n in chunks[:-1]) >= 5
    assert episode_chunks(7, 1, 2, chunk=3) == [(0, 3), (3, 3), (6, 1)]
    with pytest.raises(ValueError, match="chunk_episodes=0"):
        episode_chunks(7, 1, 2, chunk=0)


class _Cluster(Engine):
    """An engine that only reports resources (what a trial asks for depends on them)."""

    def __init__(self, resources: dict):
        self.resources = resources

    def cluster_resources(self) -> dict:
        return self.resources


def test_trials_ask_for_what_the_cluster_can_give():
    from robosuite_peg.pipeline import SAC_GPU_SHARE, trial_resources

    assert trial_resources(_Cluster({"CPU": 2.0}), "auto", cpus=4) == Resources(cpus=2.0, gpus=0.0)  # never unschedulable
    assert trial_resources(_Cluster({"CPU": 8.0, "GPU": 1.0}), "auto", 4, SAC_GPU_SHARE) == Resources(4.0, SAC_GPU_SHARE)
    assert trial_resources(_Cluster({"CPU": 8.0}), "cuda") == Resources(1.0, 1.0)
    assert trial_resources(_Cluster({"CPU": 8.0, "GPU": 2.0}), "cpu") == Resources(1.0, 0.0)


def test_cli_engine_flags_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["collect", "--out", str(tmp_path / "x"), "--samples", "4", "--engine", "spark"])
    assert exc.value.code == 2 and "invalid choice: 'spark' (choose from 'local', 'ray')" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(["evaluate", "--policy", "scripted", "--out", str(tmp_path / "e"), "--workers", "0"])
    assert "--workers: 0 must be >= 1" in capsys.readouterr().err
    rc = cli_main(["collect", "--out", str(tmp_path / "x"), "--samples", "4", "--ray-address", "h:1", "--quiet"])
    assert rc == 2 and "--ray-address 'h:1' needs --engine ray" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing written before the engine exists


# ---------------------------------------------------------------------------------------- a Ray cluster

CFG = CollectConfig(samples=120, seed=4, shard_size=30, episode_steps=10)
"""4 shards: 2 per node of the cluster, so a killed node is busy with one."""
RAY_ENV = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "disabled"}
"""No telemetry; no token (the nodes and the driver of the test share a machine and a temporary folder)."""
# Node failure noticed within ~10 s instead of the default ~30 s (not faster: on a loaded 2-core machine a
# tighter check declared the live worker node dead, and the kill point was never reached).
HEALTH = {"health_check_period_ms": 1000, "health_check_timeout_ms": 5000, "health_check_failure_threshold": 5}
KILL_POINT_TIMEOUT_S = 600
"""How long the kill test waits for its trigger, and then for the collection to finish, s (generous: a busy CI box)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _processes() -> dict[int, tuple[int, str]]:
    """``{pid: (ppid, cmdline)}`` of this machine's processes."""
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                ppid = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
                out[int(d)] = (ppid, Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _raylets(temp_dir: str) -> set[int]:
    return {pid for pid, (_, cmd) in _processes().items() if "raylet/raylet" in cmd and temp_dir in cmd}


def _cluster_pids(temp_dir: str) -> set[int]:
    """Every process of the test's cluster: those naming its folder, and their descendants (workers, agents)."""
    return _with_descendants({pid for pid, (_, cmd) in _processes().items() if temp_dir in cmd})


def _with_descendants(pids: set[int]) -> set[int]:
    procs = _processes()
    grew = True
    while grew:
        more = {pid for pid, (ppid, _) in procs.items() if ppid in pids} - pids
        grew = bool(more)
        pids |= more
    return pids


def _busy_workers(raylet: int) -> list[int]:
    """Worker processes of ``raylet`` running one of our units (Ray titles a busy worker ``ray::<function>``)."""
    return [pid for pid, (ppid, cmd) in _processes().items() if ppid == raylet and cmd.startswith("ray::_execute")]


def _freeze_if_busy(raylet: int) -> list[int]:
    """Stop (SIGSTOP) the node of ``raylet`` whole, then look again: its busy workers, frozen mid-unit, or ``[]``
    with the node resumed (SIGCONT) when its unit ended in between.

    A frozen busy worker cannot deliver its unit: Ray gives a worker back its idle title as the unit's execution
    ends, before the core worker sends the reply that carries the result. Without the freeze, a unit that ended between seeing the busy worker and killing the node (once
    in CI under load, 2026-12-17) left the kill nothing to interrupt."""
    tree = _with_descendants({raylet})
    _signal(tree, signal.SIGSTOP)
    busy = _busy_workers(raylet)
    if not busy:
        _signal(tree, signal.SIGCONT)
    return busy


def _signal(pids, sig: int) -> None:
    """Send ``sig`` to each of ``pids``, skipping those that have exited meanwhile."""
    for pid in pids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


def _h5_digest(path: Path) -> str:
    """SHA-256 of an HDF5 file's contents: every group and dataset by name, its attributes, and each dataset's
    dtype, shape, chunking, filters and raw bytes (variable-length elements one by one).

    Not of the file's bytes: the contents of the same shard are bit-identical from every engine, but HDF5's
    layout of them is not always: once in a fresh-clone test run under load (2026-12-15) an embedded-Ray shard
    was 6 bytes longer than the local engine's with every array and attribute bit for bit equal."""
    import h5py
    import numpy as np

    h = hashlib.sha256()

    def add(name, obj):
        h.update(f"{name}|{type(obj).__name__}|".encode())
        for key in sorted(obj.attrs):
            h.update(f"{key}={np.asarray(obj.attrs[key]).tobytes()!r}|".encode())
        if isinstance(obj, h5py.Dataset):
            h.update(f"{obj.dtype.str}|{obj.shape}|{obj.chunks}|{obj.compression}|{obj.shuffle}|".encode())
            data = obj[()]
            if data.dtype == object:
                for item in data:
                    h.update(np.asarray(item).tobytes())
            else:
                h.update(np.ascontiguousarray(data).tobytes())

    with h5py.File(path, "r") as f:
        add("/", f)
        f.visititems(add)
    return h.hexdigest()


def _digests(root: Path) -> dict[str, str]:
    """Per file of a dataset directory: the SHA-256 of its bytes (``manifest.json``), of its contents (shards)."""
    return {f.name: _h5_digest(f) if f.suffix == ".h5" else hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(root.iterdir()) if f.name != "summary.json"}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The dataset of CFG made by the local engine."""
    root = tmp_path_factory.mktemp("local") / "ds"
    collect(root, CFG, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def cluster():
    """A head and a worker node (1 CPU each) started with ``ray start`` in their own temporary folder."""
    pytest.importorskip("ray", reason="the ray tests need the [ray] extra")  # make setup installs it
    temp_dir = tempfile.mkdtemp(prefix="rpeg_ray_", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    saved = {k: os.environ.get(k) for k in RAY_ENV}
    os.environ.update(RAY_ENV)
    ray_cli = str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--num-cpus", "1", "--temp-dir", temp_dir, "--disable-usage-stats"]
    try:
        subprocess.run([ray_cli, "start", "--head", "--port", str(port), "--include-dashboard", "false",
                        "--ray-client-server-port", str(_free_port()), "--system-config", json.dumps(HEALTH), *common],
                       check=True, capture_output=True, timeout=120)
        head = _raylets(temp_dir)
        subprocess.run([ray_cli, "start", "--address", address, *common], check=True, capture_output=True, timeout=120)
        (worker_raylet,) = _raylets(temp_dir) - head
        yield {"address": address, "worker_raylet": worker_raylet, "temp_dir": temp_dir}
    finally:
        import ray

        if ray.is_initialized():
            ray.shutdown()
        _signal(_cluster_pids(temp_dir), signal.SIGKILL)  # only this test's processes, by id
        shutil.rmtree(temp_dir, ignore_errors=True)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.mark.ray
def test_cluster_collection_is_byte_identical_to_local(cluster, reference, tmp_path):
    from robosuite_peg.engine import RayEngine

    with RayEngine(address=cluster["address"]) as engine:
        assert engine.cluster_resources()["CPU"] == 2  # both nodes joined
        summary = collect(tmp_path / "ds", CFG, engine=engine, progress=False)  # default on a cluster: shard_store driver
    assert summary["samples"] == CFG.samples
    assert _digests(tmp_path / "ds") == _digests(reference)  # every shard's contents and the manifest, bit for bit
    assert len(_digests(reference)) == 5


@pytest.mark.ray
def test_cluster_evaluation_records_are_identical_to_local(cluster, tmp_path):
    from robosuite_peg.engine import RayEngine

    kwargs = dict(scenarios=("fixed", "triangle"), episodes=3, seed=2, video_episodes=0)
    local = evaluate("scripted", out_dir=tmp_path / "local", **kwargs)
    with RayEngine(address=cluster["address"]) as engine:
        remote = evaluate("scripted", out_dir=tmp_path / "ray", engine=engine, chunk_episodes=1, **kwargs)
    assert remote == local
    for sc in kwargs["scenarios"]:
        a, b = (json.loads((tmp_path / d / sc / "episodes.json").read_text()) for d in ("local", "ray"))
        assert a["records"] == b["records"] and [r["episode"] for r in a["records"]] == [0, 1, 2]
    assert {r["outcome"] for sc in kwargs["scenarios"] for r in json.loads(
        (tmp_path / "ray" / sc / "episodes.json").read_text())["records"]} <= {"success", "inserted", "contact", "failure"}


@pytest.mark.ray
def test_unreachable_or_bad_address_is_a_clear_error_within_seconds(tmp_path, capsys, monkeypatch):
    pytest.importorskip("ray", reason="the ray tests need the [ray] extra")
    port = _free_port()  # nothing listens there
    t = time.monotonic()
    with pytest.raises(ValueError, match=f"cannot reach Ray at '127.0.0.1:{port}'.*ray start --head"):
        make_engine("ray", address=f"127.0.0.1:{port}")
    assert time.monotonic() - t < 10
    rc = cli_main(["collect", "--out", str(tmp_path / "x"), "--samples", "4", "--engine", "ray",
                   "--ray-address", "not-an-address", "--quiet"])
    assert rc == 2 and "Ray address 'not-an-address' is not HOST:PORT" in capsys.readouterr().err
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    assert cli_main(["evaluate", "--policy", "scripted", "--out", str(tmp_path / "e"), "--engine", "ray",
                     "--episodes", "1", "--quiet"]) == 2
    assert f"cannot reach Ray at '127.0.0.1:{port}'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.ray
def test_embedded_ray_from_the_cli_gives_the_same_dataset(reference, tmp_path, monkeypatch):
    pytest.importorskip("ray", reason="the ray tests need the [ray] extra")
    for k, v in RAY_ENV.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out = tmp_path / "ds"
    args = ["collect", "--out", str(out), "--samples", str(CFG.samples), "--seed", str(CFG.seed), "--shard-size",
            str(CFG.shard_size), "--episode-steps", str(CFG.episode_steps), "--engine", "ray", "--workers", "2", "--quiet"]
    assert cli_main(args) == 0
    assert _digests(out) == _digests(reference)


@pytest.mark.heavy
@pytest.mark.ray
def test_killing_a_worker_node_mid_collection_loses_and_repeats_nothing(cluster, reference, tmp_path):
    """Last of the cluster tests: it kills the worker node."""
    from robosuite_peg.engine import RayEngine

    out = tmp_path / "ds"
    engine = RayEngine(address=cluster["address"])
    result: dict = {}

    def run() -> None:
        try:
            # shared: the nodes share this machine's disk; the workers write the shards themselves.
            result["summary"] = collect(out, CFG, engine=engine, progress=False, shard_store="shared")
        except BaseException as exc:  # noqa: BLE001  (re-raised in the test's thread below)
            result["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    try:
        # Deterministic trigger: the driver has a finished shard, and the worker node is running another one.
        deadline = time.monotonic() + KILL_POINT_TIMEOUT_S
        busy: list[int] = []
        while not busy:
            assert time.monotonic() < deadline and thread.is_alive(), f"no kill point reached: {result}"
            time.sleep(0.02)
            if list(out.glob("shard_*.h5")) and _busy_workers(cluster["worker_raylet"]):
                busy = _freeze_if_busy(cluster["worker_raylet"])
        # The node dies whole: its raylet and every process under it, the worker running a shard included
        # (a worker that outlived its raylet could still hand its result to the driver).
        _signal(_with_descendants({cluster["worker_raylet"]}), signal.SIGKILL)
        thread.join(timeout=KILL_POINT_TIMEOUT_S)
        assert not thread.is_alive(), "the collection did not finish after the node died"
    finally:
        thread.join()
        engine.close()
    if "error" in result:
        raise result["error"]
    assert busy and engine.retried >= 1  # the unit the dead node held ran again elsewhere
    assert result["summary"]["samples"] == CFG.samples
    labels = load_dataset(out, split="all").labels()
    pairs = set(zip(labels["episode"].tolist(), labels["step"].tolist(), strict=True))
    assert len(labels["episode"]) == CFG.samples and len(pairs) == CFG.samples  # exactly N unique samples
    assert not list(out.glob(".*.tmp"))
    assert _digests(out) == _digests(reference)


@pytest.mark.slow  # spawns a process pool (~3-10 s)
def test_local_pool_workers_exit_when_their_driver_is_killed(tmp_path):
    """A SIGKILLed driver leaves no orphan worker running its unit on (a SAC trial would hold a core for minutes)."""
    (tmp_path / "unitmod.py").write_text(
        "import os, time\nfrom pathlib import Path\n\n"
        "def hold(path):\n    Path(path).write_text(str(os.getpid()))\n    time.sleep(300)\n")
    pidfile = tmp_path / "worker.pid"
    driver = subprocess.Popen([sys.executable, "-c",
                               "import sys; sys.path.insert(0, sys.argv[1]); from unitmod import hold\n"
                               "from robosuite_peg.engine import LocalEngine, Task\n"
                               "list(LocalEngine(2).run([Task(hold, (sys.argv[2],), key=0), Task(hold, (sys.argv[2] + '2',), key=1)],"
                               " progress=False))\n", str(tmp_path), str(pidfile)])
    deadline = time.monotonic() + 120
    while not (pidfile.exists() and pidfile.read_text()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert pidfile.exists(), "the unit never started"
    worker = int(pidfile.read_text())
    # Every process the driver started (both pool workers, the second one possibly still starting, and
    # multiprocessing's resource tracker), not only the one whose unit is known to run.
    children = {worker} | _children(driver.pid)
    driver.kill()
    driver.wait()
    deadline = time.monotonic() + 30
    alive = set(children)
    while alive and time.monotonic() < deadline:
        alive = {pid for pid in alive if _running(pid)}
        time.sleep(0.2)
    assert not alive, f"processes {sorted(alive)} of {sorted(children)} outlived their killed driver"


def _children(pid: int) -> set[int]:
    """The pids whose parent is ``pid``."""
    return {child for child, (ppid, _) in _processes().items() if ppid == pid}


def _running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] != "Z"


def test_a_pool_worker_whose_driver_is_gone_exits_at_its_start():
    """A worker that starts after its driver died (the driver's pid is no longer its parent) exits at once
    instead of watching init for ever (the orphan the kill test above left on a slow machine)."""
    proc = subprocess.run([sys.executable, "-c",
                           "import os\nfrom robosuite_peg.engine import _worker_init\n"
                           "_worker_init(None, os.getpid())\nprint('still running')\n"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "still running" not in proc.stdout, (proc.returncode, proc.stdout, proc.stderr)
