"""``robosuite-peg train-sac``: a SAC insertion policy on the fused state or a baseline state."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from robosuite_peg.cli.common import add_task_args, positive_int, shape_arg, task_kwargs_arg


def add_parser(sub) -> None:
    from robosuite_peg.rl.config import DEVICES, RECIPES, SACConfig
    from robosuite_peg.rl.states import STATES

    sac = SACConfig()  # the CLI's defaults are the config's (one place to change them)

    p = sub.add_parser("train-sac", help="train a SAC insertion policy (fused state or a baseline state)")
    p.add_argument("--encoder", type=Path, default=None, help="fusion.pt of robosuite-peg train-fusion (the states with an encoder: fusion, fusion_no_ft, vision_ft and the fusion_hole states)")
    p.add_argument("--out", type=Path, required=True, help="run directory: policy.zip, config.json, logs, plots")
    p.add_argument("--state", choices=STATES, default=sac.state, help="policy input (fusion: the paper's 134-d state)")
    p.add_argument("--recipe", choices=sorted(RECIPES), default=sac.recipe,
                   help="training recipe: demos (scripted episodes seeded into the replay buffer), demos-bc (and cloned), demos-bc-warm (and a cloned warm start), demos-bc-anchor (and the cloning held on at weight 20, unfiltered) or paper (the paper's SAC)")
    p.add_argument("--demo-episodes", type=int, default=sac.demo_episodes,
                   help="scripted demonstration episodes in the replay buffer (default: the recipe's)")
    p.add_argument("--n-steps", type=positive_int, default=sac.n_steps,
                   help="steps of the TD target (n-step returns; default: the recipe's)")
    p.add_argument("--bc-weight", type=float, default=sac.bc_weight,
                   help="weight of the behaviour cloning on the demonstrations, Q-filtered unless --no-bc-q-filter (default: the recipe's)")
    p.add_argument("--bc-q-filter", action=argparse.BooleanOptionalAction, default=sac.bc_q_filter,
                   help="clone a demonstration only where the critic prefers it to the actor's action (default: the recipe's, on)")
    p.add_argument("--bc-pretrain-steps", type=int, default=sac.bc_pretrain_steps,
                   help="behaviour-cloning steps fitting the new actor to the demonstrations first (default: the recipe's)")
    p.add_argument("--actor-freeze-steps", type=int, default=sac.actor_freeze_steps,
                   help="online updates with the actor held while the critics learn (default: the recipe's)")
    p.add_argument("--temperature-init", type=float, default=sac.temperature_init,
                   help="SAC's temperature at the first update, learned from there (default: the recipe's, 1.0)")
    p.add_argument("--target-entropy", type=_target_entropy_arg, default=sac.target_entropy,
                   help="the temperature's target entropy: auto (-dim(A)), clone (the cloned actor's own) or nats (default: the recipe's)")
    p.add_argument("--steps", type=positive_int, default=sac.total_steps, help="environment steps in total")
    p.add_argument("--shape", type=shape_arg, default=sac.shape, help="peg shape trained on (paper: square)")
    p.add_argument("--seed", type=int, default=sac.seed)
    p.add_argument("--device", choices=DEVICES, default=sac.device)
    p.add_argument("--n-envs", type=positive_int, default=sac.n_envs, help="parallel envs (SubprocVecEnv when > 1)")
    p.add_argument("--overlap", action=argparse.BooleanOptionalAction, default=sac.overlap,
                   help="run each gradient step while the env steps in a subprocess (same learning, faster)")
    p.add_argument("--spin-wait", action=argparse.BooleanOptionalAction, default=sac.spin_wait,
                   help="busy-wait on the env processes' pipes (default: when there is a core per process)")
    p.add_argument("--train-freq", type=positive_int, default=sac.train_freq,
                   help="env steps (per env) between updates; with --gradient-steps it sets the update-to-data ratio")
    p.add_argument("--gradient-steps", type=positive_int, default=sac.gradient_steps,
                   help="gradient steps per update (update-to-data ratio = gradient_steps / (train_freq * n_envs))")
    p.add_argument("--lr", type=float, default=sac.learning_rate, help="learning rate")
    p.add_argument("--batch-size", type=positive_int, default=sac.batch_size)
    p.add_argument("--gamma", type=float, default=sac.gamma)
    p.add_argument("--learning-starts", type=int, default=sac.learning_starts, help="random steps before learning")
    p.add_argument("--reward-scale", type=float, default=sac.reward_scale, help="multiplies the paper's reward for learning")
    p.add_argument("--lateral-shaping", type=float, default=sac.lateral_shaping,
                   help="weight (per mm) of the potential-based lateral shaping (0: the paper's reward only)")
    p.add_argument("--yaw-shaping", type=float, default=sac.yaw_shaping,
                   help="weight (per degree) of the potential-based yaw shaping, for a turning hole (0: off)")
    p.add_argument("--success-bonus", type=float, default=None,
                   help="bonus on the success step (default: 2 * reward_scale * 80 / (1 - gamma))")
    p.add_argument("--force-penalty-weight", type=float, default=sac.force_penalty_weight,
                   help="weight (per N, scaled reward) of the training penalty w * relu(peak force - threshold) (0: off)")
    p.add_argument("--force-penalty-threshold", type=float, default=sac.force_penalty_threshold_n,
                   metavar="N", help="force below which the penalty is zero, N")
    p.add_argument("--eval-freq", type=int, default=sac.eval_freq, help="steps between periodic evaluations (0: none)")
    p.add_argument("--eval-episodes", type=positive_int, default=sac.eval_episodes)
    p.add_argument("--eval-stochastic", action="store_true", default=not sac.eval_deterministic,
                   help="periodic evaluations (and so best/) with sampled actions, as `evaluate --stochastic`")
    p.add_argument("--checkpoint-freq", type=int, default=sac.checkpoint_freq, help="steps between checkpoints (0: none)")
    p.add_argument("--no-replay-buffer", action="store_true", help="checkpoints without the replay buffer")
    p.add_argument("--torch-threads", type=positive_int, default=sac.torch_threads)
    add_task_args(p, sac.condition, sac.condition)
    p.add_argument("--allow-condition-mismatch", action="store_true",
                   help="accept an --encoder trained on a dataset of another condition")
    p.add_argument("--resume", action="store_true", help="continue RUN from its latest checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=handle)


def _target_entropy_arg(text: str) -> str | float:
    """``--target-entropy``: ``auto``, ``clone`` or a number (nats)."""
    if text in ("auto", "clone"):
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not auto, clone or a number (nats)") from None


def handle(args: argparse.Namespace) -> int:
    from robosuite_peg.rl import SACConfig, train_sac

    config = SACConfig(
        recipe=args.recipe, demo_episodes=args.demo_episodes, n_steps=args.n_steps, bc_weight=args.bc_weight, bc_q_filter=args.bc_q_filter,
        bc_pretrain_steps=args.bc_pretrain_steps, actor_freeze_steps=args.actor_freeze_steps,
        temperature_init=args.temperature_init, target_entropy=args.target_entropy, state=args.state,
        shape=args.shape, total_steps=args.steps, seed=args.seed, device=args.device,
        n_envs=args.n_envs, overlap=args.overlap, spin_wait=args.spin_wait, train_freq=args.train_freq, gradient_steps=args.gradient_steps,
        learning_rate=args.lr, batch_size=args.batch_size, gamma=args.gamma,
        learning_starts=args.learning_starts, reward_scale=args.reward_scale, lateral_shaping=args.lateral_shaping,
        yaw_shaping=args.yaw_shaping, success_bonus=args.success_bonus, force_penalty_weight=args.force_penalty_weight,
        force_penalty_threshold_n=args.force_penalty_threshold, eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes, eval_deterministic=not args.eval_stochastic, checkpoint_freq=args.checkpoint_freq,
        save_replay_buffer=not args.no_replay_buffer, torch_threads=args.torch_threads,
        condition=args.condition, task_kwargs=task_kwargs_arg(args) or {},
        allow_condition_mismatch=args.allow_condition_mismatch,
    )
    from robosuite_peg.rl.states import get_state

    needs_encoder = get_state(args.state).needs_encoder
    encoder = args.encoder if needs_encoder else None
    if not needs_encoder and args.encoder is not None:
        print(f"robosuite-peg train-sac: note: --encoder is not used by state {args.state!r}", file=sys.stderr)
    metrics = train_sac(args.out, config, encoder=encoder, resume=args.resume, progress=not args.quiet)
    rate = metrics["train_success_rate_last20"]
    print(f"SAC run {args.out} (condition {config.condition}): {metrics['timesteps']} steps, {metrics['episodes']} episodes in {metrics['wall_s']:.0f} s; "
          f"training success (last 20 episodes) {'-' if rate is None else f'{100 * rate:.0f} %'}, "
          f"first success at episode {metrics['first_success_episode']}")
    print(f"  wrote {Path(args.out) / 'policy.zip'}, config.json, metrics.json, train_episodes.csv, training_curves.png, tb/")
    return 0
