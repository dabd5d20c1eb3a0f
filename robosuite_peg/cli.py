"""``robosuite-peg`` command line (also ``python -m robosuite_peg``).

Subcommands:

* ``collect --out DIR --samples N --workers W --seed S [--shapes ...]``: the multimodal dataset
  (reward-based random exploration), resumable: re-run the same command to finish an interrupted run.
* ``train-fusion --data DIR --out RUN [--epochs --batch-size --lr --device auto|cpu|cuda --seed --resume]``:
  the fusion network; writes ``RUN/fusion.pt``, ``metrics.json``, ``config.json`` and plots.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _collect(args: argparse.Namespace) -> int:
    from robosuite_peg.exploration import CollectConfig, ExplorationConfig, collect

    config = CollectConfig(
        samples=args.samples, seed=args.seed, shard_size=args.shard_size, shapes=tuple(args.shapes),
        scenario_mix=tuple(args.scenario_mix), episode_steps=args.episode_steps,
        sensor_noise=None if args.no_noise else "default",
        exploration=ExplorationConfig(n_candidates=args.candidates, threshold=args.threshold),
    )
    summary = collect(args.out, config, workers=args.workers, progress=not args.quiet)
    (Path(args.out) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    rate = summary["collected_now"] / summary["wall_s"] if summary["wall_s"] > 0 and summary["collected_now"] else 0.0
    print(f"dataset {args.out}: {summary['samples']} samples, {summary['episodes']} episodes, "
          f"{summary['shards']} shards ({summary['collected_now']} collected now, {rate:.1f} samples/s)")
    print("  per scenario: " + ", ".join(f"{k} {v}" for k, v in summary["scenario_counts"].items()))
    print("  per shape   : " + ", ".join(f"{k} {v}" for k, v in summary["shape_counts"].items()))
    r = summary["reward"]
    print(f"  reward      : mean {r['mean']:.1f}, std {r['std']:.1f}, min {r['min']:.1f}, max {r['max']:.1f}; "
          f"contact in {100 * summary['contact_fraction']:.1f} % of samples")
    for line in summary["redone_shards"]:
        print(f"  redone      : {line}")
    return 0


def _train_fusion(args: argparse.Namespace) -> int:
    from robosuite_peg.fusion import TrainConfig, train_fusion

    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, device=args.device, seed=args.seed,
                         patience=args.patience, num_workers=args.num_workers, rgb_weight=args.rgb_weight,
                         depth_weight=args.depth_weight, pose_weight=args.pose_weight)
    metrics = train_fusion(args.data, args.out, config, resume=args.resume, progress=not args.quiet)
    t, p = metrics["test"], metrics["probe"]
    print(f"fusion run {args.out}: best epoch {metrics['best_epoch']}, test total {t['total']:.4g} "
          f"(rgb {t['rgb']:.4g}, depth {t['depth']:.4g}, pose {t['pose']:.4g})")
    print(f"  linear probe of the frozen code: tip offset R^2 {p['target_offset_r2']:.3f} "
          f"(RMSE {p['target_offset_rmse_mm']:.1f} mm), contact accuracy {p['contact_accuracy']:.3f} "
          f"(majority class {p['contact_majority_accuracy']:.3f})")
    print(f"  wrote {Path(args.out) / 'fusion.pt'}, metrics.json, loss_curves.png, predictions.png")
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def build_parser() -> argparse.ArgumentParser:
    from robosuite_peg.models.shapes import SHAPES

    parser = argparse.ArgumentParser(prog="robosuite-peg", description="robosuite_peg: peg-in-hole benchmark tools")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("collect", help="collect the multimodal dataset (reward-based random exploration)")
    p.add_argument("--out", type=Path, required=True, help="dataset directory (re-run the same command to resume)")
    p.add_argument("--samples", type=_positive_int, required=True, help="total samples (>= 1)")
    p.add_argument("--workers", type=_positive_int, default=1, help="processes (>= 1); the result does not depend on it")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shapes", nargs="+", choices=SHAPES, default=list(SHAPES))
    p.add_argument("--shard-size", type=_positive_int, default=500, help="samples per shard (>= 1)")
    p.add_argument("--episode-steps", type=_positive_int, default=50, help="steps per episode at most (1..200)")
    p.add_argument("--scenario-mix", type=float, nargs=3, default=[0.5, 0.3, 0.2], metavar=("WORKSPACE", "AROUND", "INSIDE"))
    p.add_argument("--candidates", type=_positive_int, default=50, help="random candidate actions per step (paper: 50)")
    p.add_argument("--threshold", type=float, default=0.65, help="random number above it takes the best candidate (paper: 0.65)")
    p.add_argument("--no-noise", action="store_true", help="collect without sensor noise")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_collect)

    p = sub.add_parser("train-fusion", help="train the visual-tactile fusion network on a collected dataset")
    p.add_argument("--data", type=Path, required=True, help="dataset directory (robosuite-peg collect --out)")
    p.add_argument("--out", type=Path, required=True, help="run directory: fusion.pt, metrics.json, plots, tb/")
    p.add_argument("--epochs", type=_positive_int, default=20)
    p.add_argument("--batch-size", type=_positive_int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--patience", type=_positive_int, default=5, help="early stopping on the test split")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-workers", type=int, default=0, help="DataLoader worker processes")
    p.add_argument("--rgb-weight", type=float, default=1.0, help="weight of the RGB loss in the total")
    p.add_argument("--depth-weight", type=float, default=1.0, help="weight of the depth loss in the total")
    p.add_argument("--pose-weight", type=float, default=1.0, help="weight of the pose loss in the total")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train_fusion)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:  # bad input: one clear line, no traceback (DatasetError is a ValueError)
        print(f"robosuite-peg {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # e.g. a collector worker died: say so, keep what is finished
        print(f"robosuite-peg {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"robosuite-peg {args.command}: interrupted; re-run the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
