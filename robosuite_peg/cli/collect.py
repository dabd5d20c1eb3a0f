"""``robosuite-peg collect``: the multimodal dataset (reward-based random exploration), resumable."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from robosuite_peg.cli.common import add_engine_args, add_task_args, config_default, positive_int, task_kwargs_arg


def add_parser(sub) -> None:
    from robosuite_peg.exploration import CollectConfig, ExplorationConfig
    from robosuite_peg.models.shapes import SHAPES

    def col(name):  # the CLI's defaults are the configs' (one place to change them)
        return config_default(CollectConfig, name)

    p = sub.add_parser("collect", help="collect the multimodal dataset (reward-based random exploration)")
    p.add_argument("--out", type=Path, required=True, help="dataset directory (re-run the same command to resume)")
    p.add_argument("--samples", type=positive_int, required=True, help="total samples (>= 1)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="shards made at once (>= 1; default 1 on the local engine, the cluster's CPUs on Ray); "
                        "the result does not depend on it")
    p.add_argument("--seed", type=int, default=col("seed"))
    p.add_argument("--shapes", nargs="+", choices=SHAPES, default=list(col("shapes")))
    p.add_argument("--shard-size", type=positive_int, default=col("shard_size"), help="samples per shard (>= 1)")
    p.add_argument("--episode-steps", type=positive_int, default=col("episode_steps"),
                   help="steps per episode at most (1..200)")
    p.add_argument("--scenario-mix", type=float, nargs=3, default=list(col("scenario_mix")),
                   metavar=("WORKSPACE", "AROUND", "INSIDE"))
    p.add_argument("--candidates", type=positive_int, default=config_default(ExplorationConfig, "n_candidates"),
                   help="random candidate actions per step (paper: 50)")
    p.add_argument("--threshold", type=float, default=config_default(ExplorationConfig, "threshold"),
                   help="random number above it takes the best candidate (paper: 0.65)")
    p.add_argument("--no-noise", action="store_true", help="collect without sensor noise")
    add_task_args(p, col("condition"), col("condition"))
    add_engine_args(p, shard_store=True)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from robosuite_peg.exploration import CollectConfig, ExplorationConfig, collect
    from robosuite_peg.rl.config import validate_task_kwargs

    config = CollectConfig(
        samples=args.samples, seed=args.seed, shard_size=args.shard_size, shapes=tuple(args.shapes),
        scenario_mix=tuple(args.scenario_mix), episode_steps=args.episode_steps,
        sensor_noise=None if args.no_noise else "default",
        exploration=ExplorationConfig(n_candidates=args.candidates, threshold=args.threshold),
        condition=args.condition, task_kwargs=validate_task_kwargs(task_kwargs_arg(args) or {}, args.condition),
    )
    summary = collect(args.out, config, workers=args.workers, progress=not args.quiet, engine=args.engine,
                      ray_address=args.ray_address, shard_store=args.shard_store)
    (Path(args.out) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    rate = summary["collected_now"] / summary["wall_s"] if summary["wall_s"] > 0 and summary["collected_now"] else 0.0
    print(f"dataset {args.out} (condition {config.condition}): {summary['samples']} samples, {summary['episodes']} episodes, "
          f"{summary['shards']} shards ({summary['collected_now']} collected now, {rate:.1f} samples/s)")
    print("  per scenario: " + ", ".join(f"{k} {v}" for k, v in summary["scenario_counts"].items()))
    print("  per shape   : " + ", ".join(f"{k} {v}" for k, v in summary["shape_counts"].items()))
    r = summary["reward"]
    print(f"  reward      : mean {r['mean']:.1f}, std {r['std']:.1f}, min {r['min']:.1f}, max {r['max']:.1f}; "
          f"contact in {100 * summary['contact_fraction']:.1f} % of samples")
    for line in summary["redone_shards"]:
        print(f"  redone      : {line}")
    return 0
