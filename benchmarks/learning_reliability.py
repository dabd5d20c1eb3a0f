"""Learning reliability: several seeds of one state, condition and recipe on one shared encoder.

Run (the README's "Reliable learning" tables)::

    python benchmarks/learning_reliability.py --encoder RUN/fusion/fusion.pt --out runs/reliability \\
        --recipe demos --seeds 0 1 2 3 4 --steps 20000 [--condition paper] [--state fusion] [--workers 2]

Each seed is one trial of the study's (:func:`robosuite_peg.study.run_trial`: SAC, then the paper's protocol on
``--scenarios`` with ``--episodes`` episodes each, the same episodes for every seed and recipe), run through the
local engine (``--workers`` trials at a time) and resumable: a finished seed is read back, an interrupted one
continues from its checkpoint. Prints per seed: the first training success (episode), the periodic evaluation
curve, the training success over the last ``--tail-steps`` steps, the final policy's success per scenario, the
best periodic checkpoint's success on ``--best-scenarios`` (the same episodes), per-episode peak forces (median / p95 / max over all scenarios)
and the wall time; then the recipe's median first success and its worst seed per scenario. Writes the same
into ``OUT/<recipe>-<condition>-<state>/reliability.json``.
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import hashlib
import json
import statistics
from dataclasses import replace
from pathlib import Path

import numpy as np

from robosuite_peg.engine import Resources, Task, make_engine
from robosuite_peg.rl.config import RECIPES, SACConfig
from robosuite_peg.rl.evaluate import SCENARIOS
from robosuite_peg.rl.train import read_episodes
from robosuite_peg.study import run_trial

EVAL_SEED = 777
"""Seed of the evaluation episodes (the same episodes for every seed and recipe)."""


def reliability_trial(folder: str, key: str, sha: str, sac: dict, encoder: str | None, scenarios: tuple[str, ...],
                      episodes: int, best_scenarios: tuple[str, ...]) -> dict:
    """One seed: the study's trial (SAC, then the final policy on ``scenarios``), then the best periodic checkpoint
    on ``best_scenarios`` with the same episodes (``folder/eval/best``; skipped when finished)."""
    from robosuite_peg.rl.evaluate import evaluate

    result = run_trial(folder, key, sha, sac, encoder, scenarios, episodes, [], 1, EVAL_SEED, "cpu")
    run = Path(folder) / "sac"
    best = {}
    if best_scenarios and (run / "best" / "best_model.zip").exists():
        cfg = SACConfig.from_dict(sac)
        res = evaluate(run, scenarios=best_scenarios, episodes=episodes, seed=EVAL_SEED, out_dir=Path(folder) / "eval" / "best",
                       workers=1, device="cpu", video_episodes=0, condition=cfg.condition, task_kwargs=dict(cfg.task_kwargs),
                       checkpoint="best")
        best = {sc: r["success_rate"] for sc, r in res.items()}
    return {**result, "best_checkpoint_eval": best}


def seed_summary(folder: Path, result: dict, tail_steps: int) -> dict:
    """The per-seed figures from a finished trial's folder and its ``result.json``."""
    run = folder / "sac"
    metrics = json.loads((run / "metrics.json").read_text())
    episodes = read_episodes(run / "train_episodes.csv")
    last = metrics["timesteps"]
    tail = [e for e in episodes if e["timesteps"] > last - tail_steps]
    peaks = []
    for sc in result["scenarios"]:
        recs = json.loads((folder / "eval" / "main" / sc / "episodes.json").read_text())["records"]
        peaks += [r["peak_force_n"] for r in recs]
    best = run / "best" / "best.json"
    curve = metrics.get("periodic_eval", {})
    return {
        "first_success_episode": metrics["first_success_episode"],
        "episodes": metrics["episodes"],
        "timesteps": last,
        "periodic_eval": {"timesteps": curve.get("timesteps", []), "success_rate": curve.get("success_rate", [])},
        "best_checkpoint": json.loads(best.read_text()) if best.exists() else None,
        "train_success_tail": float(np.mean([e["success"] for e in tail])) if tail else None,
        "train_episodes_tail": len(tail),
        "final": {sc: r["success_rate"] for sc, r in result["scenarios"].items()},
        "best": result.get("best_checkpoint_eval", {}),
        "outcomes": {sc: r["outcome_counts"] for sc, r in result["scenarios"].items()},
        "peak_force_n": {"median": float(np.median(peaks)), "p95": float(np.percentile(peaks, 95)),
                         "max": float(np.max(peaks))},
        "demonstrations": metrics.get("demonstrations"),
        "wall_s": result["wall_s"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--encoder", type=Path, default=None, help="fusion.pt shared by every seed (states with an encoder)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--recipe", choices=sorted(RECIPES), default=SACConfig.recipe)
    p.add_argument("--state", default="fusion")
    p.add_argument("--condition", default="paper")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--eval-freq", type=int, default=5_000)
    p.add_argument("--eval-episodes-periodic", type=int, default=5)
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    p.add_argument("--episodes", type=int, default=50, help="evaluation episodes per scenario")
    p.add_argument("--best-scenarios", nargs="*", default=["random"],
                   help="scenarios the best periodic checkpoint is also evaluated on (same episodes; none: skip)")
    p.add_argument("--tail-steps", type=int, default=5_000, help="training success is also reported over these last steps")
    p.add_argument("--workers", type=int, default=2, help="seeds trained at once")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=JSON", help="another SACConfig field, e.g. gamma=0.99")
    args = p.parse_args()

    extra = {}
    for item in args.set:
        key, _, value = item.partition("=")
        extra[key] = json.loads(value)
    base = SACConfig(recipe=args.recipe, state=args.state, condition=args.condition, total_steps=args.steps,
                     eval_freq=args.eval_freq, eval_episodes=args.eval_episodes_periodic, checkpoint_freq=5_000,
                     device="cpu", **extra)
    name = f"{args.recipe}-{args.condition}-{args.state}" + "".join(f"-{k}{v}" for k, v in sorted(extra.items()))
    root = args.out / name
    root.mkdir(parents=True, exist_ok=True)
    encoder = None if args.encoder is None else str(args.encoder.resolve())
    tasks = []
    for seed in args.seeds:
        cfg = replace(base, seed=seed)
        sha = hashlib.sha256(json.dumps([cfg.to_dict(), encoder, args.scenarios, args.episodes, EVAL_SEED]).encode()).hexdigest()[:16]
        folder = root / f"seed{seed}"
        tasks.append(Task(reliability_trial, (str(folder.resolve()), f"seed{seed}", sha, cfg.to_dict(), encoder,
                                              tuple(args.scenarios), args.episodes, tuple(args.best_scenarios)),
                          key=seed, resources=Resources(cpus=1)))
    seeds = {}
    with make_engine("local", workers=min(args.workers, len(tasks))) as engine:
        for task, result in engine.run(tasks, desc=f"reliability {name}", unit="seed"):
            seeds[task.key] = seed_summary(root / f"seed{task.key}", result, args.tail_steps)
    firsts = [s["first_success_episode"] for s in seeds.values()]
    report = {
        "format": "robosuite_peg.reliability", "recipe": args.recipe, "state": args.state, "condition": args.condition,
        "steps": args.steps, "episodes": args.episodes, "eval_seed": EVAL_SEED, "encoder": encoder,
        "config": base.to_dict(),
        "seeds": {str(k): seeds[k] for k in sorted(seeds)},
        "median_first_success_episode": statistics.median(f if f is not None else float("inf") for f in firsts),
        "worst_seed": {sc: min(s["final"][sc] for s in seeds.values()) for sc in args.scenarios},
        "mean": {sc: float(np.mean([s["final"][sc] for s in seeds.values()])) for sc in args.scenarios},
    }
    (root / "reliability.json").write_text(json.dumps(report, indent=2) + "\n")

    print(f"learning reliability: recipe {args.recipe}, state {args.state}, condition {args.condition}, {args.steps} steps, "
          f"{args.episodes} evaluation episodes per scenario (seed {EVAL_SEED})")
    header = ["seed", "1st success", "periodic eval (success per 5K)", f"train last {args.tail_steps // 1000}K",
              *args.scenarios, *(f"best: {sc}" for sc in args.best_scenarios), "peak med/p95/max N", "wall min"]
    print(" | ".join(header))
    for k in sorted(seeds):
        s = seeds[k]
        curve = " ".join(f"{100 * v:.0f}" for v in s["periodic_eval"]["success_rate"])
        tail = "-" if s["train_success_tail"] is None else f"{100 * s['train_success_tail']:.0f} % of {s['train_episodes_tail']}"
        pk = s["peak_force_n"]
        best = [f"{100 * s['best'][sc]:.0f} %" if sc in s["best"] else "-" for sc in args.best_scenarios]
        print(" | ".join([str(k), str(s["first_success_episode"]), curve, tail, *(f"{100 * s['final'][sc]:.0f} %" for sc in args.scenarios),
                          *best,
                          f"{pk['median']:.0f}/{pk['p95']:.0f}/{pk['max']:.0f}", f"{s['wall_s']['total'] / 60:.0f}"]))
    print(f"median first success: episode {report['median_first_success_episode']}; worst seed per scenario: "
          + ", ".join(f"{sc} {100 * v:.0f} %" for sc, v in report["worst_seed"].items()))
    print(f"wrote {root / 'reliability.json'}")


if __name__ == "__main__":
    main()
