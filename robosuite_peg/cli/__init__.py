"""``robosuite-peg`` command line (also ``python -m robosuite_peg``).

Subcommands:

* ``collect --out DIR --samples N --workers W --seed S [--shapes ...]``: the multimodal dataset
  (reward-based random exploration), resumable: re-run the same command to finish an interrupted run.
* ``train-fusion --data DIR --out RUN [--epochs --batch-size --lr --device auto|cpu|cuda --seed --resume]``:
  the fusion network; writes ``RUN/fusion.pt``, ``metrics.json``, ``config.json`` and plots.
* ``train-sac --encoder RUN/fusion.pt --out RUN2 [--state fusion|fusion_hole|privileged|pose_ft|... --steps --shape --seed
  --device --n-envs --resume ...]``: SAC on a policy state; writes ``RUN2/policy.zip``, config, logs, plots.
* ``evaluate --policy RUN2|scripted|random --scenario S [S ...] --episodes 50 --seed S [--out DIR
  --success-force end|mean]``: the paper's evaluation protocol with force metrics; writes ``results.json``,
  per-scenario episodes and plots.
* ``pipeline --preset quick|paper --out RUN``: collect -> train-fusion -> train-sac (+ baselines) ->
  evaluate -> ``RUN/report.md``, resumable stage by stage (re-run the same command).
* ``study --preset quick|full --out DIR [--config FILE --set KEY=VALUE --estimate]``: the multi-seed ablation
  study (:mod:`robosuite_peg.study`): ``DIR/study.md``, ``DIR/study.json``, resumable trial by trial.
* ``export --data DIR --format robomimic --out FILE.hdf5 [--verify K]``: the dataset in robomimic's layout
  (:mod:`robosuite_peg.export.robomimic`); ``--verify`` replays K demos from their model and first state.
* ``export --data DIR --format lerobot --out DIR [--verify K]``: a LeRobot v3.0 dataset (parquet + MP4,
  :mod:`robosuite_peg.export.lerobot`); ``--verify`` reads K episodes back and compares them with the source.

The long commands (``collect``, ``evaluate``, ``pipeline``, ``study``) take ``--engine local|ray`` and
``--ray-address ADDR`` (or ``RAY_ADDRESS``; :mod:`robosuite_peg.engine`); every command takes
``--log-level`` and ``--verbose`` (robosuite's own import notices), and ``robosuite-peg --version``
prints the version.

Every one of them takes the task condition, ``--condition paper|uncertain|tight``, and explicit task
kwargs on top of it, ``--task-kwargs '{"clearance": 0.001}'`` (a JSON object; the valid names are
``robosuite_peg.rl.config.TASK_KWARGS``). ``collect``, ``train-sac`` and ``pipeline`` default to
their config's condition (``paper``); ``train-fusion`` records the dataset's (``--condition`` only
checks it); ``evaluate`` defaults to the policy's own (another one is a generalisation probe).
``train-sac --allow-condition-mismatch`` accepts an encoder trained under another condition.

Defaults come from the configs (:class:`CollectConfig`, :class:`TrainConfig`, :class:`SACConfig`,
the presets): one place to change them.

Each command group is a module of this package (``collect``, ``fusion``, ``sac``, ``evaluate``,
``pipeline``, ``study``, ``export``): its ``add_parser(sub)`` adds the subcommand(s) and their handler;
:mod:`.common` holds the options they share. :func:`build_parser` adds them in :data:`COMMANDS`' order.
"""

from __future__ import annotations

import argparse
import sys

from robosuite_peg.cli import collect, evaluate, export, fusion, pipeline, sac, study
from robosuite_peg.cli.common import add_common_args

COMMANDS = (collect, fusion, sac, evaluate, pipeline, study, export)
"""The command modules, in the order of ``robosuite-peg --help``."""


def build_parser() -> argparse.ArgumentParser:
    from robosuite_peg._version import __version__

    parser = argparse.ArgumentParser(prog="robosuite-peg", description="robosuite_peg: peg-in-hole benchmark tools")
    parser.add_argument("--version", action="version", version=f"robosuite-peg {__version__}")
    add_common_args(parser, top=True)
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    for subparser in sub.choices.values():
        add_common_args(subparser, top=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    from robosuite_peg.logging_utils import cli_logging

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command in ("pipeline", "study") and args.out is None and not args.print_config \
            and not getattr(args, "estimate", False):
        parser.error(f"{args.command}: the following arguments are required: --out")
    with cli_logging(args.log_level, verbose=args.verbose):  # restored afterwards (in-process callers)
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
