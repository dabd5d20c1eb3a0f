"""Parallel, resumable collector of the multimodal (o_t, a_t, o_t+1) dataset.

The requested ``samples`` are planned up front as shards of ``shard_size`` samples (the last one
takes the remainder). Shard ``i`` is generated from its own seed stream ``(seed, i, episode)``, so its
contents do not depend on which worker makes it, in what order, or how many workers there are: the
dataset for a seed is the same with 1 or N workers. A shard is written atomically (temporary file,
then rename) and recorded in ``manifest.json`` afterwards; re-running the same command skips the
shards that are complete and valid and makes the rest, so an interrupted run finishes with exactly
the requested number of samples and none twice.

Episodes (up to ``episode_steps`` steps, ending early on success) start in one of three scenarios
(paper Section 2.2.3), drawn with probabilities ``scenario_mix``:

* ``workspace``: the task's own random start (tip > 60 mm from the hole entry on every axis);
* ``around``: the tip within ``around_xy_m`` of the hole axis, ``around_z_m`` above the entry;
* ``inside``: the tip in the hole, ``inside_depth_m`` below the entry, laterally within
  ``inside_xy_fraction`` of the clearance (so the peg starts free of the walls).

Starts come from the task's one placement seam (:class:`robosuite_peg.environments.placement.PlacementSampler`),
relative to the episode's hole, which moves under the ``uncertain`` and ``tight`` conditions: the
dataset covers the hole-pose range, so the fusion code can learn where the hole is (each sample
records ``hole_pose``).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robosuite_peg.data.schema import (
    EPISODE_STRIDE,
    FORMAT,
    IMAGE_CONVENTION,
    IMAGE_SIZE,
    SCENARIOS,
    SCHEMA_VERSION,
    shard_name,
)
from robosuite_peg.data.shards import (
    DatasetError,
    atomic_write_bytes,
    read_manifest,
    validate_shard,
    write_manifest,
    write_shard,
)
from robosuite_peg.environments.observations import upright_images
from robosuite_peg.exploration.strategy import ExplorationConfig, RewardExplorer
from robosuite_peg.models.shapes import SHAPES

if TYPE_CHECKING:
    from robosuite_peg.engine import Engine

log = logging.getLogger(__name__)

CAMERA = "workspace"


@dataclass(frozen=True)
class CollectConfig:
    """Everything that determines a dataset's contents (saved in its manifest).

    ``workers`` is deliberately not here: it changes only how fast the same dataset is made.
    """

    samples: int
    """Samples to collect in total (>= 1)."""
    seed: int = 0
    """Seed of every episode's stream and of the train/test split."""
    shard_size: int = 500
    """Samples per shard (the unit of atomic writes and of resuming)."""
    shapes: tuple[str, ...] = SHAPES
    """Peg shapes, one drawn per episode."""
    scenario_mix: tuple[float, float, float] = (0.5, 0.3, 0.2)
    """Probabilities of the workspace / around / inside scenarios (normalised)."""
    episode_steps: int = 50
    """Steps per episode at most (episodes end early on success), 1..200."""
    test_fraction: float = 0.2
    """Fraction of episodes in the test split (paper: 80/20)."""
    around_xy_m: float = 0.02
    """'around' start: lateral offset from the hole axis, uniform in +-this, m."""
    around_z_m: tuple[float, float] = (0.005, 0.03)
    """'around' start: height above the hole entry, m."""
    inside_depth_m: tuple[float, float] = (0.002, 0.03)
    """'inside' start: depth below the hole entry, m."""
    inside_xy_fraction: float = 0.7
    """'inside' start: lateral offset up to this fraction of clearance / 2."""
    sensor_noise: str | None = "default"
    """The task's ``sensor_noise`` (``"default"``: the condition's, or ``None``: off)."""
    condition: str = "paper"
    """The task condition (``paper``, ``uncertain``, ``tight``): hole pose, fit, in-hand error, noise."""
    task_kwargs: dict = field(default_factory=dict)
    """Explicit task kwargs on top of the condition (e.g. ``{"clearance": 0.001}``), JSON values."""
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    """Constants of the reward-based random exploration strategy."""

    def __post_init__(self):
        if isinstance(self.samples, bool) or int(self.samples) != self.samples or self.samples < 1:
            raise ValueError(f"samples={self.samples!r} must be an integer >= 1")
        if int(self.shard_size) != self.shard_size or not 1 <= self.shard_size <= EPISODE_STRIDE:
            # Episode ids are shard * EPISODE_STRIDE + episode: a larger shard could reuse ids.
            raise ValueError(f"shard_size={self.shard_size!r} must be an integer in [1, {EPISODE_STRIDE}]")
        if not self.shapes:
            raise ValueError(f"shapes={self.shapes!r} must name at least one of {list(SHAPES)}")
        for s in self.shapes:
            if s not in SHAPES:
                raise ValueError(f"unknown shape {s!r}; valid shapes are {list(SHAPES)}")
        mix = np.asarray(self.scenario_mix, dtype=float)
        if mix.shape != (len(SCENARIOS),) or np.any(mix < 0) or not np.isfinite(mix).all() or mix.sum() <= 0:
            raise ValueError(f"scenario_mix={self.scenario_mix!r} must be {len(SCENARIOS)} non-negative weights "
                             f"for {list(SCENARIOS)} with a positive sum")
        if not 1 <= self.episode_steps <= 200:
            raise ValueError(f"episode_steps={self.episode_steps!r} must be in [1, 200]")
        if not 0.0 <= self.test_fraction < 1.0:
            raise ValueError(f"test_fraction={self.test_fraction!r} must be in [0, 1)")
        for name in ("around_z_m", "inside_depth_m"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name}={getattr(self, name)!r} must be (low, high) with 0 <= low <= high")
        if not 0 < self.inside_xy_fraction < 1:
            raise ValueError(f"inside_xy_fraction={self.inside_xy_fraction!r} must be in (0, 1)")
        if self.sensor_noise not in (None, "default"):
            raise ValueError(f"sensor_noise={self.sensor_noise!r} must be 'default' or None")
        from robosuite_peg.environments.conditions import validate_task_kwargs

        # Names, JSON values and ranges checked before any worker builds an env.
        validate_task_kwargs(self.task_kwargs, self.condition)

    @property
    def shard_sizes(self) -> list[int]:
        n = math.ceil(self.samples / self.shard_size)
        return [min(self.shard_size, self.samples - i * self.shard_size) for i in range(n)]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["shapes"] = list(self.shapes)
        d["scenario_mix"] = list(self.scenario_mix)
        d["around_z_m"] = list(self.around_z_m)
        d["inside_depth_m"] = list(self.inside_depth_m)
        d["shapes_all"] = list(SHAPES)  # what samples/shape indexes into
        from robosuite_peg.environments.conditions import ACTION_SCALE_M

        # The collection env uses the task's default action scale (make_collection_env), so it is
        # known before any shard exists and a partly collected manifest is never missing it.
        d["env"] = {"camera": CAMERA, "image_size": IMAGE_SIZE, "action_scale_m": ACTION_SCALE_M}
        return d


# ---------------------------------------------------------------------------------------- one shard


def collection_env_kwargs(config: CollectConfig) -> dict:
    """``robosuite.make("PegInHoleMultiShape", **kwargs)`` kwargs of the collector's env (JSON-serialisable;
    the robomimic export stores them as ``env_args``)."""
    noise = {} if config.sensor_noise == "default" else {"sensor_noise": None}
    return dict(robots="UR5e", peg_shape=list(config.shapes), condition=config.condition, camera_names=CAMERA,
                camera_heights=IMAGE_SIZE, camera_widths=IMAGE_SIZE, horizon=200, seed=config.seed,
                action_scale_m=config.to_dict()["env"]["action_scale_m"], **noise, **config.task_kwargs)


def make_collection_env(config: CollectConfig):
    """The task as the collector runs it: camera on, the configured noise, all configured shapes."""
    import robosuite


    return robosuite.make("PegInHoleMultiShape", **collection_env_kwargs(config))


def _start_offset(env, scenario: str, config: CollectConfig, rng: np.random.Generator) -> np.ndarray | None:
    """The start's offset from the episode's hole entry (m) from the placement seam; ``None``: the task's own."""
    if scenario == "workspace":
        return None
    return env.placement.start(rng, np.zeros(3), scenario, around_xy_m=config.around_xy_m, around_z_m=config.around_z_m,
                               inside_radius_m=config.inside_xy_fraction * env.clearance / 2,
                               inside_depth_m=config.inside_depth_m)


def collect_shard(env, config: CollectConfig, index: int, n_samples: int,
                  progress: Callable[[int], None] | None = None) -> tuple[dict, dict, dict]:
    """Run episodes until shard ``index`` has ``n_samples`` samples; returns (frames, samples, episodes, stats)."""
    import zlib

    frames = {k: [] for k in ("rgb", "depth", "pose", "ft", "sim_state")}
    episodes = {"id": [], "model_xml": []}
    samples = {k: [] for k in ("frame", "action", "command", "reward", "episode", "step", "shape", "scenario",
                               "contact", "target_offset", "hole_pose")}
    mix = np.asarray(config.scenario_mix, dtype=float)
    mix = mix / mix.sum()
    scale = env.action_scale_m
    episode = 0
    while len(samples["frame"]) < n_samples:
        rng = np.random.default_rng([config.seed, index, episode])
        # robosuite still draws from the global np.random (init noise): seed it per episode too.
        np.random.seed(int(rng.integers(2**31)))
        env.rng = np.random.default_rng(int(rng.integers(2**63)))
        scenario = int(rng.choice(len(SCENARIOS), p=mix))
        start_offset = _start_offset(env, SCENARIOS[scenario], config, rng)
        if start_offset is not None:
            env.set_next_start(offset=start_offset)
        obs = env.reset()
        hole_pose = env.hole_pose
        explorer = RewardExplorer(config.exploration, rng, action_dim=env.action_dim)
        shape = SHAPES.index(env.peg_shape)
        gid = index * EPISODE_STRIDE + episode
        # The episode's model and per-frame MuJoCo states: (model, first state, commands) replay it exactly.
        episodes["id"].append(gid)
        episodes["model_xml"].append(zlib.compress(env.episode_xml().encode(), 6))

        def add_frame(o):
            # Datasets hold upright images whatever robosuite's IMAGE_CONVENTION (those of every version do).
            o = upright_images(o, env.image_convention, (CAMERA,))
            frames["rgb"].append(o[f"{CAMERA}_image"])
            frames["depth"].append(o[f"{CAMERA}_depth"])
            frames["pose"].append(o["peg_pose"])
            frames["ft"].append(o["ft"])
            frames["sim_state"].append(env.sim.get_state().flatten())

        add_frame(obs)
        for t in range(config.episode_steps):
            if len(samples["frame"]) >= n_samples:
                break
            tip = env.peg_tip_pos
            command, _ = explorer.select(tip, lambda c, tip=tip: env.reward_at(tip + c[..., :3] * scale))
            contact, offset = env.in_contact, tip - env.hole_target_pos
            # Stepped with the command exactly as stored (float32): the recorded actions replay the episode.
            command = np.asarray(command, dtype=np.float32)
            next_obs, reward, done, info = env.step(command)
            samples["frame"].append(len(frames["rgb"]) - 1)
            samples["action"].append(next_obs["peg_pose"][:3] - obs["peg_pose"][:3])
            samples["command"].append(command)
            samples["reward"].append(reward)
            samples["episode"].append(gid)
            samples["step"].append(t)
            samples["shape"].append(shape)
            samples["scenario"].append(scenario)
            samples["contact"].append(contact)
            samples["target_offset"].append(offset)
            samples["hole_pose"].append(hole_pose)
            add_frame(next_obs)
            obs = next_obs
            if progress is not None:
                progress(1)
            if done or info["is_success"] or "sim_error" in info:
                break
        episode += 1
    dtypes = {"rgb": np.uint8, "depth": np.float32, "pose": np.float32, "ft": np.float32, "sim_state": np.float64}
    frames = {k: np.asarray(v, dtype=dtypes[k]) for k, v in frames.items()}
    sdt = {"frame": np.int64, "action": np.float32, "command": np.float32, "reward": np.float32, "episode": np.int64,
           "step": np.int32, "shape": np.uint8, "scenario": np.uint8, "contact": bool, "target_offset": np.float32,
           "hole_pose": np.float32}
    samples = {k: np.asarray(v, dtype=sdt[k]) for k, v in samples.items()}
    stats = _shard_stats(samples)
    episodes["id"] = np.asarray(episodes["id"], dtype=np.int64)
    return frames, samples, episodes, stats


# ---------------------------------------------------------------------------------------- workers

def _shard_task(config_dict: dict, index: int, n: int, root: str, store: str) -> dict:
    """Make shard ``index`` in a worker (any engine); returns ``{"stats"}``, plus ``"data"`` (its bytes) under ``store="driver"``.

    ``store="shared"``: the worker writes the shard into ``root`` itself (atomically), which the driver
    must see at the same path. A unit run again after its worker died finds its shard there, complete,
    when the first attempt got as far as writing it, and returns it instead of writing it twice.
    ``store="driver"``: the worker writes the shard to a local temporary folder and returns its bytes;
    the driver writes them into ``root`` (for workers without the driver's filesystem).
    """
    import json
    import tempfile

    from robosuite_peg.engine import cached, report_progress

    config = _config_from_dict(config_dict)
    if store == "shared":
        path = Path(root) / shard_name(index)
        if _shard_is_valid(path, config, index, n):
            return {"stats": {**_stats_from_shard(path), "index": index}}
    env = cached(("collect", json.dumps(config_dict, sort_keys=True)), lambda: make_collection_env(config))
    if store == "shared":
        return {"stats": _make_shard(env, config, index, n, Path(root), report_progress)}
    with tempfile.TemporaryDirectory(prefix="robosuite_peg_shard_") as tmp:
        stats = _make_shard(env, config, index, n, Path(tmp), report_progress)
        return {"stats": stats, "data": (Path(tmp) / shard_name(index)).read_bytes()}


def _shard_is_valid(path: Path, config: CollectConfig, index: int, n: int) -> bool:
    """Whether ``path`` is a complete shard ``index`` of ``n`` samples made for ``config``'s seed (raises on a foreign one)."""
    if not path.exists():
        return False
    try:
        validate_shard(path, n)
    except DatasetError:
        return False
    seed, stored = _shard_attrs(path, "seed", "shard_index")
    if int(seed) != config.seed or int(stored) != index:
        raise DatasetError(f"shard {path} was made for seed {seed}, shard {stored}, not seed {config.seed}, shard {index}")
    return True


def _make_shard(env, config: CollectConfig, index: int, n: int, root: Path, progress) -> dict:
    started = time.time()
    frames, samples, episodes, stats = collect_shard(env, config, index, n, progress)
    write_shard(root / shard_name(index), frames, samples,
                attrs={"shard_index": index, "seed": config.seed, "action_scale_m": env.action_scale_m},
                episodes=episodes)
    stats["index"] = index
    # Wall-clock span of making the shard (informational: benchmarks/collect_speed.py uses it).
    stats["made"] = [started, time.time(), os.getpid()]
    return stats


def config_from_dict(d: dict) -> CollectConfig:
    """The :class:`CollectConfig` a manifest's ``config`` records."""
    return _config_from_dict(d)


def _config_from_dict(d: dict) -> CollectConfig:
    d = dict(d)
    d.pop("shapes_all", None)
    d.pop("env", None)
    d["exploration"] = ExplorationConfig(**d["exploration"])
    for k in ("shapes", "scenario_mix", "around_z_m", "inside_depth_m"):
        d[k] = tuple(d[k])
    return CollectConfig(**d)


# ---------------------------------------------------------------------------------------- driver


def _comparable(config: dict) -> dict:
    c = dict(config)
    c.pop("env", None)
    return c


SHARD_STORES = ("shared", "driver")
"""Where shards are written: by the workers into the dataset folder (``shared``), or returned to the driver (``driver``)."""


def collect(out: str | Path, config: CollectConfig, workers: int | None = None, progress: bool = True,
            engine: str | Engine = "local", ray_address: str | None = None, shard_store: str | None = None) -> dict:
    """Collect (or finish collecting) the dataset ``config`` describes into ``out``; returns the summary.

    Args:
        out: dataset directory (created; must not be a file). Re-running with the same config resumes.
        config: what to collect.
        workers: shards in flight at most, each worker with its own environment (>= 1; default 1 for the
            local engine, the cluster's CPUs for Ray). Does not change the result.
        progress: show a progress bar (samples/s, ETA).
        engine: ``"local"`` (this machine's processes), ``"ray"``, or an :class:`~robosuite_peg.engine.Engine`.
            Does not change the result: the shards and the manifest are byte-identical.
        ray_address: the Ray cluster (``HOST:PORT``; default ``$RAY_ADDRESS``, else an embedded Ray).
        shard_store: ``"shared"``: the workers write the shards into ``out`` (it must be the same path on
            every node: one machine, or shared storage); ``"driver"``: the workers send each shard's bytes
            back and this process writes them (no shared filesystem needed). Default: ``shared`` on one
            machine (the local engine, an embedded Ray), ``driver`` on a Ray cluster.

    Raises:
        ValueError: bad arguments, ``out`` is a file, or ``out`` holds a dataset with another config.
        DatasetError: ``out`` holds a dataset of another schema version.
        RuntimeError: a worker died on every retry of a shard (the finished shards are kept: re-run to resume).
    """
    from robosuite_peg.engine import open_engine

    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise ValueError(f"workers={workers!r} must be an integer >= 1")
    if shard_store is not None and shard_store not in SHARD_STORES:
        raise ValueError(f"shard_store={shard_store!r}; valid stores are {list(SHARD_STORES)}")
    # The engine first: a bad engine name or an unreachable Ray address fails before any file is touched.
    with open_engine(engine, workers, ray_address) as eng:
        return _collect_into(Path(out), config, eng, progress, shard_store)


def _collect_into(root: Path, config: CollectConfig, eng: Engine, progress: bool, shard_store: str | None) -> dict:
    from robosuite_peg.engine import Task, WorkerDied

    if root.exists() and not root.is_dir():
        raise ValueError(f"--out {root} is a file; give a directory for the dataset")
    root.mkdir(parents=True, exist_ok=True)
    _remove_strays(root)  # left by a killed run; the shard itself is redone below
    wanted = config.to_dict()
    if (root / "manifest.json").exists():
        manifest = read_manifest(root)
        have = manifest["config"]
        if _comparable(have) != _comparable(wanted):
            diff = sorted(k for k in set(have) | set(wanted) if k != "env" and have.get(k) != wanted.get(k))
            raise ValueError(f"{root} holds a dataset collected with different settings ({', '.join(diff)}); "
                             "re-run with the same settings to resume, or choose another --out")
        wanted = have
    else:
        manifest = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "config": wanted, "shards": {},
                    "complete": False, "image_convention": IMAGE_CONVENTION}
    sizes = config.shard_sizes
    todo, redone = [], []
    for i, n in enumerate(sizes):
        name = shard_name(i)
        path = root / name
        if path.exists():
            try:
                if not _shard_is_valid(path, config, i, n):
                    validate_shard(path, n)  # raises, with the reason
                if name not in manifest["shards"]:  # written, but the run died before the manifest update
                    manifest["shards"][name] = _stats_from_shard(path)
                continue
            except DatasetError as exc:
                redone.append(f"{name}: {exc}")
                path.unlink()
        manifest["shards"].pop(name, None)
        todo.append((i, n))
    manifest["complete"] = False
    write_manifest(root, manifest)
    done_samples = sum(manifest["shards"][shard_name(i)]["n_samples"] for i in range(len(sizes))
                       if shard_name(i) in manifest["shards"])

    t0 = time.perf_counter()
    made = {}
    store = shard_store or ("shared" if eng.shared_filesystem else "driver")
    log.info("collect %s: %d shards to make on the %s, shards written by the %s", root, len(todo), eng.describe(),
             "workers" if store == "shared" else "driver")
    # Absolute: a Ray worker's working directory is not the driver's.
    tasks = [Task(_shard_task, (config.to_dict(), i, n, str(root.resolve()), store), key=i, units=n) for i, n in todo]
    try:
        for _, result in eng.run(tasks, desc="collect", unit="sample", progress=progress, initial=done_samples,
                                 total=config.samples):
            stats = result["stats"]
            index = stats.pop("index")
            name = shard_name(index)
            if "data" in result:
                atomic_write_bytes(root / name, result["data"])
            elif not (root / name).is_file():
                raise RuntimeError(f"shard {name} was made but is not in {root}: the workers do not share this "
                                   "folder with the driver; use shard_store='driver' (--shard-store driver)")
            # The manifest holds only what the config determines (byte-identical on any engine); the wall-clock
            # span of making the shard goes to the summary (benchmarks/collect_speed.py reads it).
            if "made" in stats:
                made[name] = stats.pop("made")
            manifest["shards"][name] = stats
            write_manifest(root, manifest)  # the driver alone writes the manifest
    except WorkerDied as exc:
        raise RuntimeError(f"a collector worker died ({exc}); the finished shards are kept, "
                           "re-run the same command to resume") from exc
    _remove_strays(root)  # a retried unit's first attempt may have died mid-write
    manifest["complete"] = True
    write_manifest(root, manifest)
    summary = summarize(manifest)
    summary["wall_s"] = time.perf_counter() - t0
    summary["collected_now"] = config.samples - done_samples
    summary["redone_shards"] = redone
    summary["made"] = made
    return summary


def _remove_strays(root: Path) -> None:
    for stray in root.glob(".shard_*.tmp"):
        stray.unlink(missing_ok=True)


def _shard_attrs(path: Path, *keys: str) -> tuple:
    import h5py

    with h5py.File(path, "r") as f:
        return tuple(f.attrs[k] for k in keys)


def _shard_stats(samples: dict[str, np.ndarray]) -> dict:
    """What the manifest records of a shard: sample count, episodes, per-scenario/shape counts, reward sums."""
    r = samples["reward"].astype(float)
    return {
        "n_samples": int(len(r)),
        "episodes": sorted(int(e) for e in np.unique(samples["episode"])),
        "scenario_counts": {n: int((samples["scenario"] == i).sum()) for i, n in enumerate(SCENARIOS)},
        "shape_counts": {n: int((samples["shape"] == i).sum()) for i, n in enumerate(SHAPES)},
        "reward": {"sum": float(r.sum()), "sq_sum": float((r**2).sum()), "min": float(r.min()), "max": float(r.max())},
        "contact": int(samples["contact"].sum()),
    }


def _stats_from_shard(path: Path) -> dict:
    """:func:`_shard_stats` of a shard read back from its file (for a shard the manifest missed)."""
    import h5py

    with h5py.File(path, "r") as f:
        return _shard_stats({k: f["samples"][k][:] for k in ("reward", "episode", "scenario", "shape", "contact")})


def summarize(manifest: dict) -> dict:
    """Per-scenario and per-shape sample counts, episodes, contact fraction and reward statistics."""
    shards = manifest["shards"].values()
    n = sum(s["n_samples"] for s in shards)
    total = sum(s["reward"]["sum"] for s in shards)
    sq = sum(s["reward"]["sq_sum"] for s in shards)
    mean = total / n if n else float("nan")
    return {
        "samples": n,
        "shards": len(manifest["shards"]),
        "episodes": sum(len(s["episodes"]) for s in shards),
        "scenario_counts": {k: sum(s["scenario_counts"][k] for s in shards) for k in SCENARIOS},
        "shape_counts": {k: sum(s["shape_counts"][k] for s in shards) for k in SHAPES},
        "contact_fraction": sum(s["contact"] for s in shards) / n if n else float("nan"),
        "reward": {"mean": mean, "std": math.sqrt(max(0.0, sq / n - mean**2)) if n else float("nan"),
                   "min": min((s["reward"]["min"] for s in shards), default=float("nan")),
                   "max": max((s["reward"]["max"] for s in shards), default=float("nan"))},
    }
