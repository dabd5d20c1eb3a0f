"""``robosuite-peg export`` (a dataset in robomimic's HDF5 layout or as a LeRobot v3.0 dataset) and
``export-policy`` (a policy to ONNX)."""

from __future__ import annotations

import argparse
from pathlib import Path

EXPORT_FORMATS = ("robomimic", "lerobot")
"""``robosuite_peg.export.FORMATS``, written out so that building the parser imports no exporter (a test checks they agree)."""
LEROBOT_OPTIONS = ("fps", "vcodec", "crf", "pix_fmt")


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="export a collected dataset to robomimic's HDF5 layout or a LeRobot v3.0 dataset")
    p.add_argument("--data", type=Path, required=True, help="dataset directory (from 'collect')")
    p.add_argument("--format", choices=EXPORT_FORMATS, default="robomimic")
    p.add_argument("--out", type=Path, required=True,
                   help="robomimic: output file, e.g. demo.hdf5; lerobot: a new (or empty) directory")
    p.add_argument("--verify", type=int, default=0, metavar="K",
                   help="robomimic: replay the first K demos from their model_file and states[0] and check every "
                        "state; lerobot: read the first K episodes back and compare them with the dataset")
    p.add_argument("--overwrite", action="store_true",
                   help="lerobot: replace --out when it is a previous LeRobot export of robosuite_peg")
    p.add_argument("--fps", type=int, default=None, help="lerobot: frames per second (default 10, the env's control_freq)")
    p.add_argument("--vcodec", choices=("h264", "libsvtav1"), default=None,
                   help="lerobot: video encoder (default h264; libsvtav1 is LeRobot's AV1 default)")
    p.add_argument("--crf", type=int, default=None, help="lerobot: video quality, lower is better (default 18)")
    p.add_argument("--pix-fmt", choices=("yuv420p", "yuv444p"), default=None,
                   help="lerobot: video pixel format (default yuv420p; yuv444p keeps the colour detail, h264 only)")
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


def _handle_lerobot(args: argparse.Namespace) -> int:
    from robosuite_peg.export import check_lerobot, export
    from robosuite_peg.export.lerobot import VIDEO_TOLERANCE

    options = {k: getattr(args, k) for k in LEROBOT_OPTIONS if getattr(args, k) is not None}
    summary = export(args.data, args.out, fmt="lerobot", progress=not args.quiet, overwrite=args.overwrite, **options)
    size = summary["bytes"]
    print(f"exported {args.data} -> {args.out} (lerobot {summary['codebase_version']}): {summary['episodes']} episodes, "
          f"{summary['frames']} frames (train {summary['train']}, test {summary['test']} episodes), {summary['tasks']} "
          f"tasks; data {size['data'] / 1e6:.1f} MB, videos {size['videos'] / 1e6:.2f} MB")
    if args.verify:
        res = check_lerobot(args.out, args.data, episodes=args.verify)
        columns = "exact" if res["exact"] else "DIFFERENT (" + ", ".join(res["mismatches"][:3]) + ")"
        print(f"  read back {res['episodes']} episodes ({res['frames']} frames): data columns {columns}; video mean "
              f"abs error {res['video_mean_abs_error']:.2f}/255 (worst frame {res['video_max_frame_error']:.2f})")
        if not res["exact"] or not res["video_mean_abs_error"] <= VIDEO_TOLERANCE:
            return 1
    return 0


def handle_export(args: argparse.Namespace) -> int:
    from robosuite_peg.export import export, verify

    if args.format == "lerobot":
        return _handle_lerobot(args)
    given = [f"--{k.replace('_', '-')}" for k in LEROBOT_OPTIONS if getattr(args, k) is not None]
    if given or args.overwrite:
        raise ValueError(f"{', '.join(given + (['--overwrite'] if args.overwrite else []))}: options of --format lerobot, "
                         f"not --format {args.format}")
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
