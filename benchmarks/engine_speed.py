"""Collection throughput on the local engine against Ray at 1 and 2 workers, and the per-task overhead.

Run: ``python benchmarks/engine_speed.py [--samples 240]``. Prints, from one run:

* collector samples/s (the whole ``collect`` call: start-up of the workers, env construction, every
  shard, the manifest), local vs an embedded Ray, at 1 and 2 workers;
* the same in steady state: the samples over the span from the first shard's start to the last one's
  end (the ``made`` timings of the summary), which leaves out process start-up and Ray's ``init``;
* the ratios Ray / local at equal workers (target: Ray's overhead <= 10 %, i.e. a ratio >= 0.90);
* the per-task overhead: the wall time of a no-op unit through each engine (many units, 2 workers),
  minus nothing: it is all overhead (submission, scheduling, pickling, the result's return);
* Ray's one-off start-up (``ray.init`` of an embedded instance).

The local engine runs a single worker in this process (no pool); Ray always runs units in worker
processes. Both use one BLAS thread per unit (results are byte-identical across engines).
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import os
import tempfile
import time
from pathlib import Path

from robosuite_peg.engine import LocalEngine, RayEngine, Task
from robosuite_peg.exploration import CollectConfig, collect


def _noop(i: int) -> int:
    return i


def collect_rate(root: Path, config: CollectConfig, engine) -> tuple[float, float]:
    """(samples/s over the whole call, samples/s from the first shard's start to the last one's end)."""
    t = time.perf_counter()
    made = collect(root, config, engine=engine, progress=False)["made"]
    whole = config.samples / (time.perf_counter() - t)
    span = max(e for _, e, _ in made.values()) - min(b for b, _, _ in made.values())
    return whole, config.samples / span


def task_overhead_ms(engine, n: int) -> float:
    """Mean wall time per no-op unit when ``n`` of them run through ``engine`` (ms)."""
    tasks = [Task(_noop, (i,), key=i) for i in range(n)]
    list(engine.run(tasks[:4], progress=False))  # warm: the workers exist, the function is exported
    t = time.perf_counter()
    out = list(engine.run(tasks, progress=False))
    assert len(out) == n
    return 1000 * (time.perf_counter() - t) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=240, help="samples per collection (8 shards)")
    parser.add_argument("--noop-tasks", type=int, default=400, help="no-op units for the per-task overhead")
    args = parser.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    config = CollectConfig(samples=args.samples, seed=0, shard_size=max(1, args.samples // 8), episode_steps=50)
    rates, overhead, init_s = {}, {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            with LocalEngine(workers) as engine:
                rates["local", workers] = collect_rate(Path(tmp) / f"local{workers}", config, engine)
                if workers == 2:
                    overhead["local"] = task_overhead_ms(engine, args.noop_tasks)
            t = time.perf_counter()
            with RayEngine(workers) as engine:  # embedded, sized to the workers
                init_s[workers] = time.perf_counter() - t
                rates["ray", workers] = collect_rate(Path(tmp) / f"ray{workers}", config, engine)
                if workers == 2:
                    overhead["ray"] = task_overhead_ms(engine, args.noop_tasks)
    print(f"collection of {config.samples} samples in {len(config.shard_sizes)} shards, episode_steps {config.episode_steps}")
    print(f"{'':24s} {'whole call':>12s} {'steady state':>14s}   (samples/s)")
    for workers in (1, 2):
        for name in ("local", "ray"):
            whole, steady = rates[name, workers]
            print(f"{name:5s}, {workers} worker{'s' if workers > 1 else ' '}        {whole:12.1f} {steady:14.1f}")
    for workers in (1, 2):
        w = rates["ray", workers][0] / rates["local", workers][0]
        s = rates["ray", workers][1] / rates["local", workers][1]
        print(f"ray / local, {workers} worker{'s' if workers > 1 else ' '}   : whole call {w:5.2f}, steady state {s:5.2f}"
              f"  (target >= 0.90: Ray's overhead <= 10 %)")
    for name in ("local", "ray"):
        print(f"scaling 1 -> 2 workers, {name:5s}: steady state {rates[name, 2][1] / rates[name, 1][1]:5.2f}x")
    print(f"per-task overhead, no-op unit, 2 workers: local pool {overhead['local']:6.2f} ms, ray {overhead['ray']:6.2f} ms")
    print(f"ray.init (embedded), one-off             : {init_s[1]:.1f} s (1 CPU), {init_s[2]:.1f} s (2 CPUs)")


if __name__ == "__main__":
    main()
