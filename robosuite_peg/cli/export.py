"""``robosuite-peg export`` (a dataset in robomimic's HDF5 layout) and ``export-policy`` (a policy to ONNX)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="export a collected dataset to robomimic's HDF5 layout")
    p.add_argument("--data", type=Path, required=True, help="dataset directory (from 'collect')")
    p.add_argument("--format", choices=("robomimic",), default="robomimic")
    p.add_argument("--out", type=Path, required=True, help="output file, e.g. demo.hdf5")
    p.add_argument("--verify", type=int, default=0, metavar="K",
                   help="replay the first K demos from their model_file and states[0] and check every state")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=handle_export)

    p = sub.add_parser("export-policy", help="export a trained policy (encoder + actor, raw inputs -> action) to ONNX")
    p.add_argument("--policy", type=Path, required=True, help="a train-sac run directory")
    p.add_argument("--format", choices=("onnx",), default="onnx")
    p.add_argument("--out", type=Path, required=True, help="output file, e.g. policy.onnx")
    p.add_argument("--checkpoint", choices=("final", "best"), default="final")
    p.add_argument("--check", type=int, default=0, metavar="K",
                   help="run K episodes with the torch policy and with the ONNX file; compare actions and outcomes")
    p.set_defaults(func=handle_export_policy)


def handle_export(args: argparse.Namespace) -> int:
    from robosuite_peg.export import export, verify

    summary = export(args.data, args.out, fmt=args.format, progress=not args.quiet)
    print(f"exported {args.data} -> {args.out} ({args.format}): {summary['demos']} demos, {summary['samples']} samples "
          f"(train {summary['train']}, valid {summary['valid']} demos)")
    if args.verify:
        results = verify(args.out, demos=args.verify)
        exact = sum(r["exact"] for r in results)
        worst = max(r["max_abs_error"] for r in results)
        print(f"  replay from (model_file, states[0], actions): {exact}/{len(results)} demos bit-exact "
              f"(max state error {worst:.3g})")
        if exact != len(results):
            return 1
    return 0


def handle_export_policy(args: argparse.Namespace) -> int:
    from robosuite_peg.rl.policy_export import check_export, export_policy

    meta = export_policy(args.policy, args.out, checkpoint=args.checkpoint, fmt=args.format)
    print(f"exported {args.policy} ({meta['state']}, condition {meta['condition']}, {meta['checkpoint']} policy) -> {args.out}")
    if args.check:
        res = check_export(args.policy, args.out, episodes=args.check, checkpoint=args.checkpoint)
        print(f"  {res['steps']} observations: max |torch - onnx| action difference {res['max_abs_diff']:.2g}; outcomes "
              f"torch {res['torch_outcomes']}, onnx {res['onnx_outcomes']} ({'same' if res['same_outcomes'] else 'DIFFERENT'})")
        if res["max_abs_diff"] > 1e-5 or not res["same_outcomes"]:
            return 1
    return 0
