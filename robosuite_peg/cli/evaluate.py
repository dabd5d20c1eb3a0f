"""``robosuite-peg evaluate``: a policy under the paper's protocol (Section 3.2), with force metrics."""

from __future__ import annotations

import argparse
from pathlib import Path

from robosuite_peg.cli.common import (
    add_engine_args,
    add_task_args,
    json_object_arg,
    positive_int,
    scenario_arg,
    shape_arg,
    task_kwargs_arg,
)


def add_parser(sub) -> None:
    from robosuite_peg.environments.peg_in_hole import SUCCESS_FORCE_RULES
    from robosuite_peg.rl.evaluate import DEFAULT_SUCCESS_FORCE, SCENARIOS, START_SCENARIOS

    p = sub.add_parser("evaluate", help="evaluate a policy with the paper's protocol (Section 3.2)")
    p.add_argument("--policy", required=True, help="a train-sac run directory, or 'scripted' / 'random'")
    p.add_argument("--scenario", nargs="+", type=scenario_arg, default=list(SCENARIOS), metavar="SCENARIO",
                   help=f"one or more of {', '.join(START_SCENARIOS)} or a peg shape the task accepts "
                        f"(default: {' '.join(SCENARIOS)})")
    p.add_argument("--episodes", type=positive_int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="output directory (default RUN/eval; required for baselines)")
    p.add_argument("--shape", type=shape_arg, default=None, help="training shape of a baseline policy (default square)")
    p.add_argument("--success-force", choices=SUCCESS_FORCE_RULES, default=DEFAULT_SUCCESS_FORCE,
                   help="force the success test reads: the end-of-step sample (the paper's) or the step's mean")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="episode chunks run at once (>= 1; default 1 on the local engine, the cluster's CPUs on Ray)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--video-episodes", type=int, default=3, help="episodes of the first scenario in rollouts.mp4 and rollouts.gif")
    p.add_argument("--checkpoint", choices=("final", "best"), default="final",
                   help="a SAC run's final policy.zip, or best/best_model.zip (the periodic evaluation with the highest "
                        "success rate; results named <state>_sac_best)")
    p.add_argument("--stochastic", action="store_true",
                   help="a SAC policy samples its actions as in training (seeded per episode) instead of the mean "
                        "action; results named <state>_sac_stochastic")
    p.add_argument("--search", nargs="?", const="{}", default=None, metavar="JSON",
                   help="wrap the policy's actions in the touch search (robosuite_peg.policies.TouchSearch): feel for the "
                        "hole where the peg stalls on the block; optional JSON of SearchConfig fields (default: its "
                        "defaults); results named <name>_search in RUN/eval...-search")
    add_task_args(p, None, "the policy's training condition, paper for the baselines; another one is a "
                            "generalisation probe, written to RUN/eval-CONDITION")
    add_engine_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from robosuite_peg.rl import evaluate

    results = evaluate(args.policy, scenarios=args.scenario, episodes=args.episodes, seed=args.seed, out_dir=args.out,
                       workers=args.workers, device=args.device, shape=args.shape, video_episodes=args.video_episodes,
                       progress=not args.quiet, success_force=args.success_force, condition=args.condition,
                       task_kwargs=task_kwargs_arg(args), engine=args.engine, ray_address=args.ray_address,
                       stochastic=args.stochastic, checkpoint=args.checkpoint, search=json_object_arg("--search", args.search, "SearchConfig fields"))
    first = next(iter(results.values()))
    trained = first["train_condition"]
    print(f"condition {first['condition']}" + (f", task kwargs {first['task_kwargs']}" if first["task_kwargs"] else "")
          + ("" if trained is None else f" (policy trained under {trained})"))
    print(f"success test reads the {args.success_force!r} force; peak force: median / p95 of the per-episode peak (N)")
    print(f"{'scenario':9s} {'success':>8s} {'95 % CI':>12s} {'ins':>4s} {'cont':>4s} {'fail':>4s} {'steps min/med/max':>18s} "
          f"{'peak N med/p95':>15s} {'succ end/mean':>14s}")
    for sc, r in results.items():
        lo, hi = r["success_rate_ci95"]
        st = r["steps"]
        steps = "-" if st is None else f"{st['min']}/{st['median']:.0f}/{st['max']}"
        peak = f"{r['peak_force_n']['median']:.0f}/{r['peak_force_n']['p95']:.0f}"
        rules = f"{100 * r['success_rate_end']:.0f}/{100 * r['success_rate_mean']:.0f} %"
        print(f"{sc:9s} {100 * r['success_rate']:7.1f}% {f'[{100 * lo:.0f}, {100 * hi:.0f}]':>12s} {r['inserted']:4d} "
              f"{r['contact']:4d} {r['failure']:4d} {steps:>18s} {peak:>15s} {rules:>14s}")
    return 0
