"""Collector throughput with 1 and 2 workers against the task's own camera steps/s, and the reader.

Run: ``python benchmarks/collect_speed.py [--samples 400]``. Prints, from one run:

* the env's own steps/s with the 128x128 RGB-D camera, driven by random actions with the same
  episode length and resets as the collector (the ceiling for one process);
* collector samples/s with 1 and 2 workers in steady state: each worker's samples over the span in
  which it was making shards, summed over workers (process start-up and env construction excluded;
  every collector cost included: exploration, frame buffering, compression, atomic writes, manifest
  updates), and over the first-to-last-shard span (which also counts the workers' staggered start);
* the ratios: collector overhead = 1 - (1-worker rate / env rate) (target <= 25 %; the two rates
  come from different minutes of a shared machine, so it is also given as the share of the
  collector's own time spent outside ``env.step`` / ``env.reset``), scaling from 1 to 2 workers
  (target >= 1.6x on 2 cores);
* the reader's samples/s through a shuffled ``DataLoader`` (batch 64) with 0 and 2 loader workers.
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from robosuite_peg.data import read_manifest
from robosuite_peg.exploration import CollectConfig, collect, load_dataset, make_collection_env
from _timing import Stopwatch


def env_rate(config: CollectConfig, steps: int) -> float:
    env = make_collection_env(config)
    rng = np.random.default_rng(0)
    env.reset()
    t = time.perf_counter()
    for i in range(steps):
        if i and i % config.episode_steps == 0:
            env.reset()
        env.step(rng.uniform(-1, 1, 3))
    rate = steps / (time.perf_counter() - t)
    env.close()
    return rate


def collector_rate(root: Path, config: CollectConfig, workers: int, made: dict | None = None) -> tuple[float, float]:
    """(steady-state samples/s = sum over workers of each one's samples / busy span, samples/s over
    the whole span from the first shard's start to the last one's end); ``made``: the summary's
    ``made`` of a collection into ``root`` already run (otherwise it is run here)."""
    if made is None:
        made = collect(root, config, workers=workers, progress=False)["made"]
    shards = read_manifest(root)["shards"]
    per_worker: dict[int, list] = {}
    for name, (start, end, pid) in made.items():
        w = per_worker.setdefault(pid, [0, start, end])
        w[0] += shards[name]["n_samples"]
        w[1], w[2] = min(w[1], start), max(w[2], end)
    steady = sum(n / (e - b) for n, b, e in per_worker.values())
    span = max(e for _, _, e in per_worker.values()) - min(b for _, b, _ in per_worker.values())
    return steady, config.samples / span


class EnvTimer(Stopwatch):
    """Accumulates the time spent inside the task's ``step`` and ``reset`` (class-level patch, so it
    sees the env a 1-worker ``collect`` builds in this process)."""

    def __init__(self):
        from robosuite_peg.environments.peg_in_hole import PegInHoleMultiShape

        super().__init__()
        self.cls = PegInHoleMultiShape
        self.saved = {name: getattr(self.cls, name) for name in ("step", "reset")}

    def __enter__(self):
        for name, fn in self.saved.items():
            setattr(self.cls, name, self.wrap(fn))
        return self

    def __exit__(self, *exc):
        for name, fn in self.saved.items():
            setattr(self.cls, name, fn)


def reader_rate(root: Path, workers: int, batches: int = 12) -> float:
    ds = load_dataset(root, split="all")
    loader = DataLoader(ds, batch_size=64, shuffle=True, num_workers=workers,
                        generator=torch.Generator().manual_seed(0))
    n, t = 0, time.perf_counter()
    for i, batch in enumerate(loader):
        n += batch["rgb"].shape[0]
        if i + 1 >= batches:
            break
    return n / (time.perf_counter() - t)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    # Long enough that the workers' staggered start (~0.5 s) does not dominate the 2-worker span.
    parser.add_argument("--samples", type=int, default=800, help="samples per collection (8 shards)")
    args = parser.parse_args()
    config = CollectConfig(samples=args.samples, seed=0, shard_size=max(1, args.samples // 8), episode_steps=50)
    with tempfile.TemporaryDirectory() as tmp:
        r_env = env_rate(config, args.samples // 2)
        with EnvTimer() as timer:
            made = collect(Path(tmp) / "w1", config, workers=1, progress=False)["made"]
        r1 = collector_rate(Path(tmp) / "w1", config, 1, made)
        busy = sum(end - start for start, end, _ in made.values())
        own = 1 - timer.total / busy
        r2 = collector_rate(Path(tmp) / "w2", config, 2)
        rd0 = reader_rate(Path(tmp) / "w1", 0)
        rd2 = reader_rate(Path(tmp) / "w1", 2)
    print(f"env with RGB-D camera, random actions : {r_env:7.1f} steps/s")
    print(f"collector, 1 worker                   : {r1[0]:7.1f} samples/s")
    print(f"collector, 2 workers, steady state    : {r2[0]:7.1f} samples/s  (first-to-last-shard span: {r2[1]:.1f})")
    print(f"collector overhead (1 - 1w / env)     : {100 * (1 - r1[0] / r_env):6.1f} %  (target <= 25 %)")
    print(f"  of which outside env.step/reset     : {100 * own:6.1f} %  (same run, immune to machine drift)")
    print(f"scaling 1 -> 2 workers, steady state  : {r2[0] / r1[0]:6.2f}x  (target >= 1.6x; span: {r2[1] / r1[1]:.2f}x)")
    print(f"reader, DataLoader batch 64, 0 workers: {rd0:7.0f} samples/s")
    print(f"reader, DataLoader batch 64, 2 workers: {rd2:7.0f} samples/s")


if __name__ == "__main__":
    main()
