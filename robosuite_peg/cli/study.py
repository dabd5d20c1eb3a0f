"""``robosuite-peg study``: the multi-seed ablation study (:mod:`robosuite_peg.study`), resumable trial by trial."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from robosuite_peg.cli.common import add_config_args, add_engine_args, positive_int, recipe_set


def add_parser(sub) -> None:
    from robosuite_peg.study import PRESETS as STUDY_PRESETS

    p = sub.add_parser("study", help="multi-seed ablation study of the states under the paper's and the uncertain "
                                     "conditions, with robustness probes and statistics, resumable trial by trial")
    p.add_argument("--preset", choices=sorted(STUDY_PRESETS), default=None,
                   help="quick: ~2 h on 2 CPU cores; full: every state, paper budgets (cluster/GPU); smoke: minutes "
                        "(or the --config file's 'preset')")
    add_config_args(p)
    p.add_argument("--estimate", action="store_true", help="print the wall-time estimate and exit")
    p.add_argument("--timings-from", type=Path, default=None, metavar="DIR",
                   help="estimate from the per-unit costs measured in a finished study directory (e.g. a --preset smoke run)")
    p.add_argument("--out", type=Path, default=None, help="study directory (re-run the same command to resume)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="trials (and shards) run at once (default: the preset's; on Ray the cluster's CPUs)")
    add_engine_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from robosuite_peg.study import estimate, format_estimate, resolve_study_config, run_study

    config = resolve_study_config(args.preset, args.config, recipe_set(args))
    timings = None
    if args.timings_from is not None:
        from robosuite_peg.study import measure_timings

        timings = measure_timings(args.timings_from)
    if args.print_config:
        print(json.dumps(config.to_dict(), indent=2))
    if args.print_config or args.estimate:
        print(format_estimate(config, estimate(config, timings, workers=args.workers)))
        return 0
    run_study(args.out, config, progress=not args.quiet, device=args.device, workers=args.workers, engine=args.engine,
              ray_address=args.ray_address)
    print(f"study {args.out} ({config.name}): {Path(args.out) / 'study.md'}, {Path(args.out) / 'study.json'}")
    return 0
