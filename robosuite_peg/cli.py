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
  (:mod:`robosuite_peg.data.export`); ``--verify`` replays K demos from their model and first state.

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
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path


def _default(cls, name: str):
    """The default of dataclass field ``name`` of ``cls`` (the CLI's defaults are the configs')."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory()


def _task_kwargs(args: argparse.Namespace) -> dict | None:
    """``--task-kwargs`` parsed (``None``: not given); the configs check the names and values."""
    text = getattr(args, "task_kwargs", None)
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--task-kwargs {text!r} is not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"--task-kwargs {text!r} must be a JSON object of task kwargs, e.g. '{{\"clearance\": 0.001}}'")
    return value


def _collect(args: argparse.Namespace) -> int:
    from robosuite_peg.exploration import CollectConfig, ExplorationConfig, collect
    from robosuite_peg.rl.config import validate_task_kwargs

    config = CollectConfig(
        samples=args.samples, seed=args.seed, shard_size=args.shard_size, shapes=tuple(args.shapes),
        scenario_mix=tuple(args.scenario_mix), episode_steps=args.episode_steps,
        sensor_noise=None if args.no_noise else "default",
        exploration=ExplorationConfig(n_candidates=args.candidates, threshold=args.threshold),
        condition=args.condition, task_kwargs=validate_task_kwargs(_task_kwargs(args) or {}, args.condition),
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


def _train_fusion(args: argparse.Namespace) -> int:
    from robosuite_peg.fusion import TrainConfig, train_fusion

    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, device=args.device, seed=args.seed,
                         patience=args.patience, num_workers=args.num_workers, rgb_weight=args.rgb_weight,
                         depth_weight=args.depth_weight, pose_weight=args.pose_weight, hole_weight=args.hole_weight)
    metrics = train_fusion(args.data, args.out, config, resume=args.resume, progress=not args.quiet,
                           condition=args.condition, task_kwargs=_task_kwargs(args))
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
        print(f"  hole loss's head on the test split: RMSE {p['hole_head_rmse_mm']:.2f} mm")
    print(f"  wrote {Path(args.out) / 'fusion.pt'}, metrics.json, loss_curves.png, predictions.png")
    return 0


def _train_sac(args: argparse.Namespace) -> int:
    from robosuite_peg.rl import SACConfig, train_sac

    config = SACConfig(
        recipe=args.recipe, demo_episodes=args.demo_episodes, n_steps=args.n_steps, bc_weight=args.bc_weight, state=args.state, shape=args.shape, total_steps=args.steps, seed=args.seed, device=args.device,
        n_envs=args.n_envs, overlap=args.overlap, spin_wait=args.spin_wait, train_freq=args.train_freq, gradient_steps=args.gradient_steps,
        learning_rate=args.lr, batch_size=args.batch_size, gamma=args.gamma,
        learning_starts=args.learning_starts, reward_scale=args.reward_scale, lateral_shaping=args.lateral_shaping,
        success_bonus=args.success_bonus, force_penalty_weight=args.force_penalty_weight,
        force_penalty_threshold_n=args.force_penalty_threshold, eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes, eval_deterministic=not args.eval_stochastic, checkpoint_freq=args.checkpoint_freq,
        save_replay_buffer=not args.no_replay_buffer, torch_threads=args.torch_threads,
        condition=args.condition, task_kwargs=_task_kwargs(args) or {},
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


def _evaluate(args: argparse.Namespace) -> int:
    from robosuite_peg.rl import evaluate

    results = evaluate(args.policy, scenarios=args.scenario, episodes=args.episodes, seed=args.seed, out_dir=args.out,
                       workers=args.workers, device=args.device, shape=args.shape, video_episodes=args.video_episodes,
                       progress=not args.quiet, success_force=args.success_force, condition=args.condition,
                       task_kwargs=_task_kwargs(args), engine=args.engine, ray_address=args.ray_address,
                       stochastic=args.stochastic, checkpoint=args.checkpoint)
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


def _resolve_preset(args: argparse.Namespace):
    """The preset of ``--preset`` (or the ``--config`` file's ``preset:``) with the file's keys, then
    ``--set``, applied (:mod:`robosuite_peg.overrides`); the top-level keys ``condition`` and
    ``task_kwargs`` set every stage's task (as ``--condition``/``--task-kwargs`` do, which win)."""
    from robosuite_peg import overrides
    from robosuite_peg.pipeline import get_preset

    layers = []
    name = args.preset
    if args.config is not None:
        data = overrides.load_config_file(args.config)
        file_preset = data.pop("preset", None)
        if name is None:
            name = file_preset
        layers.append((f"--config {args.config}", overrides.flatten(data)))
    layers.append(("--set", overrides.parse_set(_recipe_set(args))))
    if name is None:
        raise ValueError("give --preset, or a --config file that names one (preset: quick)")
    preset = get_preset(name)
    condition, task_kwargs = None, None
    for where, keys in layers:
        if "condition" in keys:
            condition = keys.pop("condition")
        task = dict(keys.pop("task_kwargs", None) or {})
        for k in [k for k in keys if k.startswith("task_kwargs.")]:
            task = overrides.set_path(task, k.partition(".")[2], keys.pop(k))
        if task:
            task_kwargs = {**(task_kwargs or {}), **task}
        preset = overrides.apply_overrides(preset, keys, where=where)
    if args.condition is not None:
        condition = args.condition
    cli_task = _task_kwargs(args)
    if cli_task is not None:
        task_kwargs = cli_task
    if condition is not None or task_kwargs is not None:
        cond = preset.condition if condition is None else condition
        kwargs = task_kwargs if task_kwargs is not None else (preset.task_kwargs if cond == preset.condition else {})
        preset = preset.with_condition(cond, kwargs)
    return preset


def _pipeline(args: argparse.Namespace) -> int:
    from robosuite_peg.pipeline import run_pipeline

    preset = _resolve_preset(args)
    if args.print_config:
        print(json.dumps(preset.to_dict(), indent=2))
        return 0
    summary = run_pipeline(args.out, preset, progress=not args.quiet, device=args.device, workers=args.workers,
                           engine=args.engine, ray_address=args.ray_address)
    print(f"pipeline {args.out} ({preset.name}, condition {preset.condition}): done in {summary['wall_s']:.0f} s; report {Path(args.out) / 'report.md'}")
    return 0


def _study(args: argparse.Namespace) -> int:
    from robosuite_peg.study import estimate, format_estimate, resolve_study_config, run_study

    config = resolve_study_config(args.preset, args.config, _recipe_set(args))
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


def _export(args: argparse.Namespace) -> int:
    from robosuite_peg.data.export import export, verify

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


def _export_policy(args: argparse.Namespace) -> int:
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


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _scenario(text: str) -> str:
    from robosuite_peg.rl.evaluate import validate_scenario

    try:
        return validate_scenario(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _shape(text: str) -> str:
    from robosuite_peg.models.shapes import validate_shape

    try:
        validate_shape(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _add_task_args(p: argparse.ArgumentParser, default: str | None, what: str) -> None:
    from robosuite_peg.environments.peg_in_hole import CONDITIONS
    from robosuite_peg.rl.config import TASK_KWARGS

    p.add_argument("--condition", choices=list(CONDITIONS), default=default,
                   help=f"task condition ({', '.join(CONDITIONS)}; default: {what})")
    p.add_argument("--task-kwargs", default=None, metavar="JSON",
                   help="explicit task kwargs on top of the condition, a JSON object, e.g. '{\"clearance\": 0.001}'; "
                        f"valid names: {', '.join(TASK_KWARGS)}")


def _add_engine_args(p: argparse.ArgumentParser, shard_store: bool = False) -> None:
    """``--engine local|ray`` and ``--ray-address`` of the long commands (and the collector's ``--shard-store``)."""
    from robosuite_peg.engine import DEFAULT_ENGINE, ENGINES

    p.add_argument("--engine", choices=ENGINES, default=DEFAULT_ENGINE,
                   help="where the units of work run: local (this machine's processes) or ray (a Ray cluster, or an "
                        "embedded local Ray without --ray-address); the results do not depend on it")
    p.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                   help="the Ray cluster to use with --engine ray (HOST:PORT as `ray start --head` prints it, "
                        "ray://HOST:PORT, or auto; default: $RAY_ADDRESS, else an embedded local Ray)")
    if shard_store:
        from robosuite_peg.exploration.collector import SHARD_STORES

        p.add_argument("--shard-store", choices=SHARD_STORES, default=None,
                       help="who writes the shards: the workers, into --out (shared: one machine or shared storage) or "
                            "this process, from bytes the workers send back (driver: no shared filesystem needed); "
                            "default: shared on one machine, driver on a Ray cluster")


def _add_config_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE``, ``--set KEY=VALUE`` and ``--print-config`` of the long jobs (pipeline, study)."""
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="settings on top of the preset: JSON, or YAML (.yaml/.yml); nested or dotted keys as --set's, "
                        "and optionally 'preset: NAME'")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="one setting on top of the preset and --config, a dotted key and a JSON/YAML value, e.g. "
                        "--set collect.samples=600 --set sac.learning_rate=1e-4 (repeatable; unknown keys list the valid ones)")
    p.add_argument("--print-config", action="store_true", help="print the resolved settings as JSON and exit")
    from robosuite_peg.rl.config import RECIPES

    p.add_argument("--recipe", choices=sorted(RECIPES), default=None,
                   help="the SAC training recipe of every run (--set sac.recipe=NAME; default: the preset's)")


def _recipe_set(args: argparse.Namespace) -> list[str]:
    """``--set`` with ``--recipe`` appended as the last (winning) ``sac.recipe`` setting."""
    return [*args.set, *([f"sac.recipe={args.recipe}"] if args.recipe else [])]


def _add_common_args(p: argparse.ArgumentParser, top: bool) -> None:
    """``--log-level`` and ``--verbose``, before or after the subcommand (a subcommand's value wins)."""
    from robosuite_peg.logging_utils import LOG_LEVELS

    default = "INFO" if top else argparse.SUPPRESS
    p.add_argument("--log-level", type=str.upper, choices=LOG_LEVELS, default=default,
                   help="threshold of the log lines on stderr (default INFO)")
    p.add_argument("--verbose", action="store_true", default=False if top else argparse.SUPPRESS,
                   help="DEBUG log lines and robosuite's import-time notices (macro file, robosuite_models, mink)")


def build_parser() -> argparse.ArgumentParser:
    from robosuite_peg import __version__
    from robosuite_peg.exploration import CollectConfig, ExplorationConfig
    from robosuite_peg.fusion import TrainConfig
    from robosuite_peg.models.shapes import SHAPES

    parser = argparse.ArgumentParser(prog="robosuite-peg", description="robosuite_peg: peg-in-hole benchmark tools")
    parser.add_argument("--version", action="version", version=f"robosuite-peg {__version__}")
    _add_common_args(parser, top=True)
    sub = parser.add_subparsers(dest="command", required=True)

    def col(name):  # the CLI's defaults are the configs' (one place to change them)
        return _default(CollectConfig, name)

    p = sub.add_parser("collect", help="collect the multimodal dataset (reward-based random exploration)")
    p.add_argument("--out", type=Path, required=True, help="dataset directory (re-run the same command to resume)")
    p.add_argument("--samples", type=_positive_int, required=True, help="total samples (>= 1)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="shards made at once (>= 1; default 1 on the local engine, the cluster's CPUs on Ray); "
                        "the result does not depend on it")
    p.add_argument("--seed", type=int, default=col("seed"))
    p.add_argument("--shapes", nargs="+", choices=SHAPES, default=list(col("shapes")))
    p.add_argument("--shard-size", type=_positive_int, default=col("shard_size"), help="samples per shard (>= 1)")
    p.add_argument("--episode-steps", type=_positive_int, default=col("episode_steps"),
                   help="steps per episode at most (1..200)")
    p.add_argument("--scenario-mix", type=float, nargs=3, default=list(col("scenario_mix")),
                   metavar=("WORKSPACE", "AROUND", "INSIDE"))
    p.add_argument("--candidates", type=_positive_int, default=_default(ExplorationConfig, "n_candidates"),
                   help="random candidate actions per step (paper: 50)")
    p.add_argument("--threshold", type=float, default=_default(ExplorationConfig, "threshold"),
                   help="random number above it takes the best candidate (paper: 0.65)")
    p.add_argument("--no-noise", action="store_true", help="collect without sensor noise")
    _add_task_args(p, col("condition"), col("condition"))
    _add_engine_args(p, shard_store=True)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_collect)

    fus = TrainConfig()
    p = sub.add_parser("train-fusion", help="train the visual-tactile fusion network on a collected dataset")
    p.add_argument("--data", type=Path, required=True, help="dataset directory (robosuite-peg collect --out)")
    p.add_argument("--out", type=Path, required=True, help="run directory: fusion.pt, metrics.json, plots, tb/")
    p.add_argument("--epochs", type=_positive_int, default=fus.epochs)
    p.add_argument("--batch-size", type=_positive_int, default=fus.batch_size)
    p.add_argument("--lr", type=float, default=fus.lr)
    p.add_argument("--patience", type=_positive_int, default=fus.patience, help="early stopping on the test split")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default=fus.device)
    p.add_argument("--seed", type=int, default=fus.seed)
    p.add_argument("--num-workers", type=int, default=fus.num_workers, help="DataLoader worker processes")
    p.add_argument("--rgb-weight", type=float, default=fus.rgb_weight, help="weight of the RGB loss in the total")
    p.add_argument("--depth-weight", type=float, default=fus.depth_weight, help="weight of the depth loss in the total")
    p.add_argument("--pose-weight", type=float, default=fus.pose_weight, help="weight of the pose loss in the total")
    p.add_argument("--hole-weight", type=float, default=fus.hole_weight,
                   help="weight of an auxiliary loss: a linear head predicts the hole's (x, y) from the code "
                        "(0: the paper's network; needs a dataset whose hole moves)")
    _add_task_args(p, None, "the dataset's, recorded in fusion.pt; given, the dataset must have it")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train_fusion)

    from robosuite_peg.environments.peg_in_hole import SUCCESS_FORCE_RULES
    from robosuite_peg.rl.config import DEVICES, RECIPES, SACConfig
    from robosuite_peg.rl.evaluate import DEFAULT_SUCCESS_FORCE, SCENARIOS, START_SCENARIOS
    from robosuite_peg.rl.states import STATES

    sac = SACConfig()  # the CLI's defaults are the config's (one place to change them)

    p = sub.add_parser("train-sac", help="train a SAC insertion policy (fused state or a baseline state)")
    p.add_argument("--encoder", type=Path, default=None, help="fusion.pt of robosuite-peg train-fusion (the states with an encoder: fusion, fusion_no_ft, vision_ft, fusion_hole)")
    p.add_argument("--out", type=Path, required=True, help="run directory: policy.zip, config.json, logs, plots")
    p.add_argument("--state", choices=STATES, default=sac.state, help="policy input (fusion: the paper's 134-d state)")
    p.add_argument("--recipe", choices=sorted(RECIPES), default=sac.recipe,
                   help="training recipe: demos (scripted episodes seeded into the replay buffer) or paper (the paper's SAC)")
    p.add_argument("--demo-episodes", type=int, default=sac.demo_episodes,
                   help="scripted demonstration episodes in the replay buffer (default: the recipe's)")
    p.add_argument("--n-steps", type=_positive_int, default=sac.n_steps,
                   help="steps of the TD target (n-step returns; default: the recipe's)")
    p.add_argument("--bc-weight", type=float, default=sac.bc_weight,
                   help="weight of the Q-filtered behaviour cloning on the demonstrations (default: the recipe's)")
    p.add_argument("--steps", type=_positive_int, default=sac.total_steps, help="environment steps in total")
    p.add_argument("--shape", type=_shape, default=sac.shape, help="peg shape trained on (paper: square)")
    p.add_argument("--seed", type=int, default=sac.seed)
    p.add_argument("--device", choices=DEVICES, default=sac.device)
    p.add_argument("--n-envs", type=_positive_int, default=sac.n_envs, help="parallel envs (SubprocVecEnv when > 1)")
    p.add_argument("--overlap", action=argparse.BooleanOptionalAction, default=sac.overlap,
                   help="run each gradient step while the env steps in a subprocess (same learning, faster)")
    p.add_argument("--spin-wait", action=argparse.BooleanOptionalAction, default=sac.spin_wait,
                   help="busy-wait on the env processes' pipes (default: when there is a core per process)")
    p.add_argument("--train-freq", type=_positive_int, default=sac.train_freq,
                   help="env steps (per env) between updates; with --gradient-steps it sets the update-to-data ratio")
    p.add_argument("--gradient-steps", type=_positive_int, default=sac.gradient_steps,
                   help="gradient steps per update (update-to-data ratio = gradient_steps / (train_freq * n_envs))")
    p.add_argument("--lr", type=float, default=sac.learning_rate, help="learning rate")
    p.add_argument("--batch-size", type=_positive_int, default=sac.batch_size)
    p.add_argument("--gamma", type=float, default=sac.gamma)
    p.add_argument("--learning-starts", type=int, default=sac.learning_starts, help="random steps before learning")
    p.add_argument("--reward-scale", type=float, default=sac.reward_scale, help="multiplies the paper's reward for learning")
    p.add_argument("--lateral-shaping", type=float, default=sac.lateral_shaping,
                   help="weight (per mm) of the potential-based lateral shaping (0: the paper's reward only)")
    p.add_argument("--success-bonus", type=float, default=None,
                   help="bonus on the success step (default: 2 * reward_scale * 80 / (1 - gamma))")
    p.add_argument("--force-penalty-weight", type=float, default=sac.force_penalty_weight,
                   help="weight (per N, scaled reward) of the training penalty w * relu(peak force - threshold) (0: off)")
    p.add_argument("--force-penalty-threshold", type=float, default=sac.force_penalty_threshold_n,
                   metavar="N", help="force below which the penalty is zero, N")
    p.add_argument("--eval-freq", type=int, default=sac.eval_freq, help="steps between periodic evaluations (0: none)")
    p.add_argument("--eval-episodes", type=_positive_int, default=sac.eval_episodes)
    p.add_argument("--eval-stochastic", action="store_true", default=not sac.eval_deterministic,
                   help="periodic evaluations (and so best/) with sampled actions, as `evaluate --stochastic`")
    p.add_argument("--checkpoint-freq", type=int, default=sac.checkpoint_freq, help="steps between checkpoints (0: none)")
    p.add_argument("--no-replay-buffer", action="store_true", help="checkpoints without the replay buffer")
    p.add_argument("--torch-threads", type=_positive_int, default=sac.torch_threads)
    _add_task_args(p, sac.condition, sac.condition)
    p.add_argument("--allow-condition-mismatch", action="store_true",
                   help="accept an --encoder trained on a dataset of another condition")
    p.add_argument("--resume", action="store_true", help="continue RUN from its latest checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_train_sac)

    p = sub.add_parser("evaluate", help="evaluate a policy with the paper's protocol (Section 3.2)")
    p.add_argument("--policy", required=True, help="a train-sac run directory, or 'scripted' / 'random'")
    p.add_argument("--scenario", nargs="+", type=_scenario, default=list(SCENARIOS), metavar="SCENARIO",
                   help=f"one or more of {', '.join(START_SCENARIOS)} or a peg shape the task accepts "
                        f"(default: {' '.join(SCENARIOS)})")
    p.add_argument("--episodes", type=_positive_int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="output directory (default RUN/eval; required for baselines)")
    p.add_argument("--shape", type=_shape, default=None, help="training shape of a baseline policy (default square)")
    p.add_argument("--success-force", choices=SUCCESS_FORCE_RULES, default=DEFAULT_SUCCESS_FORCE,
                   help="force the success test reads: the end-of-step sample (the paper's) or the step's mean")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="episode chunks run at once (>= 1; default 1 on the local engine, the cluster's CPUs on Ray)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--video-episodes", type=int, default=3, help="episodes of the first scenario in rollouts.mp4 and rollouts.gif")
    p.add_argument("--checkpoint", choices=("final", "best"), default="final",
                   help="a SAC run's final policy.zip, or best/best_model.zip (the periodic evaluation with the highest "
                        "success rate; results named <state>_sac_best)")
    p.add_argument("--stochastic", action="store_true",
                   help="a SAC policy samples its actions as in training (seeded per episode) instead of the mean "
                        "action; results named <state>_sac_stochastic")
    _add_task_args(p, None, "the policy's training condition, paper for the baselines; another one is a "
                            "generalisation probe, written to RUN/eval-CONDITION")
    _add_engine_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_evaluate)

    from robosuite_peg.pipeline import PRESETS

    p = sub.add_parser("pipeline", help="collect -> fusion -> SAC (+ baselines) -> evaluate -> report, resumable")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="quick: ~1 h on 2 CPU cores; paper: full scale (or the --config file's 'preset')")
    _add_config_args(p)
    p.add_argument("--out", type=Path, default=None, help="run directory (re-run the same command to resume; not needed with --print-config)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="units run at once: shards, episode chunks, trials (default: the preset's; on Ray the cluster's CPUs)")
    _add_task_args(p, None, "the preset's, paper")
    _add_engine_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_pipeline)

    from robosuite_peg.study import PRESETS as STUDY_PRESETS

    p = sub.add_parser("study", help="multi-seed ablation study of the states under the paper's and the uncertain "
                                     "conditions, with robustness probes and statistics, resumable trial by trial")
    p.add_argument("--preset", choices=sorted(STUDY_PRESETS), default=None,
                   help="quick: ~2 h on 2 CPU cores; full: every state, paper budgets (cluster/GPU); smoke: minutes "
                        "(or the --config file's 'preset')")
    _add_config_args(p)
    p.add_argument("--estimate", action="store_true", help="print the wall-time estimate and exit")
    p.add_argument("--timings-from", type=Path, default=None, metavar="DIR",
                   help="estimate from the per-unit costs measured in a finished study directory (e.g. a --preset smoke run)")
    p.add_argument("--out", type=Path, default=None, help="study directory (re-run the same command to resume)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="trials (and shards) run at once (default: the preset's; on Ray the cluster's CPUs)")
    _add_engine_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_study)

    p = sub.add_parser("export", help="export a collected dataset to robomimic's HDF5 layout")
    p.add_argument("--data", type=Path, required=True, help="dataset directory (from 'collect')")
    p.add_argument("--format", choices=("robomimic",), default="robomimic")
    p.add_argument("--out", type=Path, required=True, help="output file, e.g. demo.hdf5")
    p.add_argument("--verify", type=int, default=0, metavar="K",
                   help="replay the first K demos from their model_file and states[0] and check every state")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_export)

    p = sub.add_parser("export-policy", help="export a trained policy (encoder + actor, raw inputs -> action) to ONNX")
    p.add_argument("--policy", type=Path, required=True, help="a train-sac run directory")
    p.add_argument("--format", choices=("onnx",), default="onnx")
    p.add_argument("--out", type=Path, required=True, help="output file, e.g. policy.onnx")
    p.add_argument("--checkpoint", choices=("final", "best"), default="final")
    p.add_argument("--check", type=int, default=0, metavar="K",
                   help="run K episodes with the torch policy and with the ONNX file; compare actions and outcomes")
    p.set_defaults(func=_export_policy)
    for subparser in sub.choices.values():
        _add_common_args(subparser, top=False)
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


if __name__ == "__main__":
    sys.exit(main())
