"""``robosuite-peg pipeline``: collect -> fusion -> SAC (+ baselines) -> evaluate -> report, resumable."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from robosuite_peg.cli.common import (
    add_config_args,
    add_engine_args,
    add_task_args,
    positive_int,
    recipe_set,
    task_kwargs_arg,
)


def add_parser(sub) -> None:
    from robosuite_peg.pipeline import PRESETS

    p = sub.add_parser("pipeline", help="collect -> fusion -> SAC (+ baselines) -> evaluate -> report, resumable")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="quick: ~1 h on 2 CPU cores; paper: full scale (or the --config file's 'preset')")
    add_config_args(p)
    p.add_argument("--out", type=Path, default=None, help="run directory (re-run the same command to resume; not needed with --print-config)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="units run at once: shards, episode chunks, trials (default: the preset's; on Ray the cluster's CPUs)")
    add_task_args(p, None, "the preset's, paper")
    add_engine_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=handle)


def resolve_preset(args: argparse.Namespace):
    """The preset of ``--preset`` (or the ``--config`` file's ``preset:``) with the file's keys, then
    ``--set``, applied (:func:`robosuite_peg.overrides.resolve`); the top-level keys ``condition`` and
    ``task_kwargs`` set every stage's task (as ``--condition``/``--task-kwargs`` do, which win)."""
    from robosuite_peg import overrides
    from robosuite_peg.pipeline import PRESETS, get_preset

    preset, task = overrides.resolve(get_preset, args.preset, args.config, recipe_set(args), presets=PRESETS,
                                     aside=("condition", "task_kwargs"))
    cli_task = task_kwargs_arg(args)
    return preset.with_task(args.condition if args.condition is not None else task.get("condition"),
                            cli_task if cli_task is not None else task.get("task_kwargs"))


def handle(args: argparse.Namespace) -> int:
    from robosuite_peg.pipeline import run_pipeline

    preset = resolve_preset(args)
    if args.print_config:
        print(json.dumps(preset.to_dict(), indent=2))
        return 0
    summary = run_pipeline(args.out, preset, progress=not args.quiet, device=args.device, workers=args.workers,
                           engine=args.engine, ray_address=args.ray_address)
    print(f"pipeline {args.out} ({preset.name}, condition {preset.condition}): done in {summary['wall_s']:.0f} s; report {Path(args.out) / 'report.md'}")
    return 0
