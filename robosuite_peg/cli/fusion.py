"""``robosuite-peg train-fusion``: the visual-tactile fusion network on a collected dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from robosuite_peg.cli.common import add_task_args, positive_int, task_kwargs_arg


def add_parser(sub) -> None:
    from robosuite_peg.fusion import TrainConfig

    fus = TrainConfig()
    p = sub.add_parser("train-fusion", help="train the visual-tactile fusion network on a collected dataset")
    p.add_argument("--data", type=Path, required=True, help="dataset directory (robosuite-peg collect --out)")
    p.add_argument("--out", type=Path, required=True, help="run directory: fusion.pt, metrics.json, plots, tb/")
    p.add_argument("--epochs", type=positive_int, default=fus.epochs)
    p.add_argument("--batch-size", type=positive_int, default=fus.batch_size)
    p.add_argument("--lr", type=float, default=fus.lr)
    p.add_argument("--patience", type=positive_int, default=fus.patience, help="early stopping on the test split")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default=fus.device)
    p.add_argument("--seed", type=int, default=fus.seed)
    p.add_argument("--num-workers", type=int, default=fus.num_workers, help="DataLoader worker processes")
    p.add_argument("--rgb-weight", type=float, default=fus.rgb_weight, help="weight of the RGB loss in the total")
    p.add_argument("--depth-weight", type=float, default=fus.depth_weight, help="weight of the depth loss in the total")
    p.add_argument("--pose-weight", type=float, default=fus.pose_weight, help="weight of the pose loss in the total")
    p.add_argument("--hole-weight", type=float, default=fus.hole_weight,
                   help="weight of an auxiliary loss: a linear head predicts the hole's (x, y) from the code "
                        "(0: the paper's network; needs a dataset whose hole moves)")
    p.add_argument("--hole-target", choices=("hole", "aim", "relative"), default=fus.hole_target,
                   help="what that head learns: the hole's (x, y); the aim point (the hole less the in-hand "
                        "offset: the fusion_hole state then reads the true tip's offset); or the hole relative to "
                        "the peg (the same aim point, learned as the hole less the true tip: a camera that moved "
                        "shifts both alike)")
    p.add_argument("--hole-fit", choices=("sgd", "ridge"), default=fus.hole_fit,
                   help="the head fusion.pt serves: as trained with the encoder, or refitted after training by "
                        "ridge regression on the frozen code of the training split (sharper; the probe reports both)")
    p.add_argument("--init-from", default=None, metavar="FUSION_PT",
                   help="warm start from this run's weights (same architecture); the optimiser starts afresh")
    p.add_argument("--torch-threads", type=positive_int, default=None,
                   help="torch CPU threads while training (default: torch's, one per core; 1 beside another busy "
                        "process on a small machine: docs/performance.md)")
    add_task_args(p, None, "the dataset's, recorded in fusion.pt; given, the dataset must have it")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from robosuite_peg.fusion import TrainConfig, train_fusion

    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, device=args.device, seed=args.seed,
                         patience=args.patience, num_workers=args.num_workers, rgb_weight=args.rgb_weight,
                         depth_weight=args.depth_weight, pose_weight=args.pose_weight, hole_weight=args.hole_weight,
                         hole_target=args.hole_target, hole_fit=args.hole_fit, init_from=args.init_from,
                         torch_threads=args.torch_threads)
    metrics = train_fusion(args.data, args.out, config, resume=args.resume, progress=not args.quiet,
                           condition=args.condition, task_kwargs=task_kwargs_arg(args))
    t, p = metrics["test"], metrics["probe"]
    print(f"fusion run {args.out} (dataset condition {metrics['condition']}): best epoch {metrics['best_epoch']}, "
          f"test total {t['total']:.4g} (rgb {t['rgb']:.4g}, depth {t['depth']:.4g}, pose {t['pose']:.4g})")
    print(f"  linear probe of the frozen code: tip offset R^2 {p['target_offset_r2']:.3f} "
          f"(RMSE {p['target_offset_rmse_mm']:.1f} mm), contact accuracy {p['contact_accuracy']:.3f} "
          f"(majority class {p['contact_majority_accuracy']:.3f})")
    if p["hole_xy_r2"] is None:
        print(f"  hole position probe: none ({p['hole_xy_note']})")
    else:
        print(f"  hole position probe: R^2 {p['hole_xy_r2']:.3f} (RMSE {p['hole_xy_rmse_mm']:.1f} mm, hole std "
              f"{' / '.join(f'{v:.1f}' for v in p['hole_xy_std_mm'])} mm in x / y)")
    if "hole_head_rmse_mm" in p:
        aim = f", against the aim point {p['aim_rmse_mm']:.2f} mm" if "aim_rmse_mm" in p else ""
        if "hole_head_sgd_rmse_mm" in p:
            aim += f" (ridge-refitted; {p['hole_head_sgd_rmse_mm']:.2f} mm as trained with the encoder)"
        print(f"  hole loss's head on the test split: RMSE {p['hole_head_rmse_mm']:.2f} mm against the hole{aim}")
    print(f"  wrote {Path(args.out) / 'fusion.pt'}, metrics.json, loss_curves.png, predictions.png")
    return 0
