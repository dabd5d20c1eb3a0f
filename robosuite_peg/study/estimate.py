"""The study's wall-time estimate (``study --estimate``) and the per-unit costs it is made from."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from robosuite_peg.rl.states import get_state
from robosuite_peg.study.config import StudyConfig

MEASURED_SMOKE_TIMINGS = {
    "collect_s_per_sample": 0.1995, "fusion_s_per_sample_epoch": 0.2583, "fusion_overhead_s": 29.1,
    "sac_s_per_step": {"camera": 0.13286, "lowdim": 0.11799}, "eval_s_per_step": {"camera": 0.08408, "lowdim": 0.05999},
    "trial_overhead_s": {"camera": 5.94, "lowdim": 2.96}, "eval_call_overhead_s": 3.85, "eval_steps_per_episode": 150,
}
"""Per-unit costs measured (:func:`measure_timings`) from ``robosuite-peg study --preset smoke --device cpu`` on the
2-core development machine on 2026-12-14, 2 workers, while other jobs held the cores (load average 5-7 on 2
cores): SAC ran at 7.5 (fused) / 8.5 (12-d) steps/s per worker, ~5x below the same machine's quiet
``benchmarks/sac_speed.py`` (35 / 45 steps/s, README "Speed"). ``study --estimate --timings-from DIR``
estimates from another measured smoke directory."""
SMOKE_TIMINGS = {
    "collect_s_per_sample": 0.05,
    "fusion_s_per_sample_epoch": 0.015,
    "fusion_overhead_s": 20.0,
    "sac_s_per_step": {"camera": 0.055, "lowdim": 0.045},
    "eval_s_per_step": {"camera": 0.025, "lowdim": 0.012},
    "trial_overhead_s": {"camera": 10.0, "lowdim": 5.0},
    "eval_call_overhead_s": 4.0,
    "eval_steps_per_episode": 150,
}
"""The default per-unit costs of :func:`estimate`: the 2-core machine, one process per core. SAC: the default
``demos`` recipe's 40K-step ``uncertain`` trials (2026-12-22), wall time per step divided by the SAC processes per
core they ran at (2.3-2.5): 0.053-0.058 s (fused, camera) and ~0.045 s (12-d). The n-step buffer rules out
``--overlap``, so this is ~1.5x what the estimate used before (the quiet ``benchmarks/sac_speed.py`` rates slowed
1.3x for two trials; the ``paper`` recipe with ``--overlap`` still gets near those). The rest:
:data:`MEASURED_SMOKE_TIMINGS` divided by its ~5x load factor (fusion training: the README's 66-117 samples/s).
Evaluation episodes of untrained policies run to the 200-step
limit, trained ones end earlier: ``eval_steps_per_episode`` is a middle value."""


def _kind(state: str) -> str:
    return "camera" if get_state(state).needs_camera else "lowdim"


def estimate(config: StudyConfig, timings: dict | None = None, workers: int | None = None,
             cores: int | None = None) -> dict:
    """Wall time of a study from per-unit costs (default :data:`SMOKE_TIMINGS`): ``{stage: s, "total_s"}``.

    Datasets and encoders run one after another (the collector spreads its shards over the workers);
    the trials are list-scheduled, longest first, over ``workers`` (default the config's). The per-unit costs
    are those of at most one process per core: with more workers than ``cores`` (default this machine's),
    the workers share them and every parallel stage is slowed by ``workers / cores``.
    """
    t = {**SMOKE_TIMINGS, **(timings or {})}
    w = workers or config.workers
    n_cores = cores or os.cpu_count() or 1
    share = max(1.0, w / n_cores)  # 3 trials on 2 cores: each at 2/3 of its one-core speed
    collect = len(config.conditions) * config.collect.samples * t["collect_s_per_sample"] / min(
        w, n_cores, max(1, math.ceil(config.collect.samples / config.collect.shard_size)))
    train_samples = 0.8 * config.collect.samples
    fusion = len(config.conditions) * len(config.encoder_kinds()) * (
        t["fusion_overhead_s"] + config.fusion.epochs * train_samples * t["fusion_s_per_sample_epoch"])
    episodes = config.eval_episodes * len(config.scenarios) + config.probe_episodes * len(config.probes)
    costs = []
    for _, state, _ in config.trials():
        k = _kind(state)
        calls = 1 + len(config.probes)  # one evaluation per trial for the protocol, one per probe
        periodic = (config.sac.total_steps // config.sac.eval_freq) * config.sac.eval_episodes if config.sac.eval_freq > 0 else 0
        demos = config.sac.resolved_demo_episodes  # the recipe's scripted episodes: env steps without an update, as an evaluation's
        costs.append(t["trial_overhead_s"][k] + config.sac.total_steps * t["sac_s_per_step"][k]
                     + (episodes + periodic + demos) * t["eval_steps_per_episode"] * t["eval_s_per_step"][k]
                     + calls * t["eval_call_overhead_s"])
    slots = [0.0] * w
    for c in sorted(costs, reverse=True):
        slots[slots.index(min(slots))] += c
    out = {"collect_s": round(collect), "fusion_s": round(fusion), "trials_s": round(max(slots) * share),
           "trial_cpu_s": round(sum(costs)), "workers": w, "cores": n_cores, "trials": len(costs), "eval_episodes_per_trial": episodes}
    out["total_s"] = out["collect_s"] + out["fusion_s"] + out["trials_s"]
    return out


def measure_timings(study_dir: str | Path) -> dict:
    """Per-unit costs (the keys of :data:`SMOKE_TIMINGS`) measured from a finished study directory."""
    run = Path(study_dir)
    state = json.loads((run / "study_state.json").read_text())
    config = state["config"]
    stages = state["stages"]
    n_cond = len(config["conditions"])
    collect_wall = sum(v["wall_s"] for k, v in stages.items() if k.startswith("data/"))
    shards = max(1, math.ceil(config["collect"]["samples"] / config["collect"]["shard_size"]))
    per_sample = collect_wall * min(config["workers"], shards) / (n_cond * config["collect"]["samples"])
    enc = {k: v for k, v in stages.items() if k.startswith("encoder/")}
    samples_epochs = 0.8 * config["collect"]["samples"] * config["fusion"]["epochs"]
    rates, overheads = [], []
    for key, v in enc.items():  # the training loop's speed from its metrics; the rest (probes, plots) is overhead
        _, cond, kind = key.split("/")
        m = json.loads((run / cond / f"encoder-{kind}" / "metrics.json").read_text())
        rates.append(1.0 / m["train_samples_per_s"])
        overheads.append(max(0.0, v["wall_s"] - samples_epochs / m["train_samples_per_s"]))
    out = {"collect_s_per_sample": round(per_sample, 4),
           "fusion_s_per_sample_epoch": round(sum(rates) / max(len(rates), 1), 5),
           "fusion_overhead_s": round(sum(overheads) / max(len(overheads), 1), 1)}
    sac, ev, over, calls = {}, {}, {}, []
    for path in sorted(run.glob("*/trials/*/seed-*/result.json")):
        r = json.loads(path.read_text())
        k = _kind(r["state"])
        # The SAC loop's own time per step (metrics.json); env building and model setup count as overhead.
        # Per gradient update (each step of a long run has one; the smoke's random first steps are cheaper).
        m = json.loads((path.parent / "sac" / "metrics.json").read_text())
        learn_s = m["wall_s"]
        sac.setdefault(k, []).append(learn_s / max(m["gradient_updates"], 1))
        # The episodes' own time (episodes.json's wall_s) per step; the rest of an evaluation call (policy and
        # env loading, plots) is its overhead.
        episodes = list(path.parent.glob("eval/*/*/episodes.json"))
        run_s = sum(json.loads(e.read_text())["wall_s"] for e in episodes)
        ev.setdefault(k, []).append(run_s / max(r["eval_steps"], 1))
        calls.append((r["wall_s"]["eval"] - run_s) / max(len(list(path.parent.glob("eval/*"))), 1))
        over.setdefault(k, []).append(r["wall_s"]["total"] - learn_s - r["wall_s"]["eval"])
    missing = sorted({"camera", "lowdim"} - set(sac))
    if missing:
        raise ValueError(f"--timings-from {run}: no finished trial of a {' or '.join(missing)} state yet (finished: "
                         f"{sorted(p.parent.relative_to(run).as_posix() for p in run.glob('*/trials/*/seed-*/result.json'))}); "
                         "run the smoke preset to completion first")
    out["sac_s_per_step"] = {k: round(sum(v) / len(v), 5) for k, v in sac.items()}
    out["eval_s_per_step"] = {k: round(sum(v) / len(v), 5) for k, v in ev.items()}
    out["trial_overhead_s"] = {k: round(sum(v) / len(v), 2) for k, v in over.items()}
    out["eval_call_overhead_s"] = round(sum(calls) / max(len(calls), 1), 2)
    return out


def format_estimate(config: StudyConfig, est: dict) -> str:
    return (f"estimate for study {config.name!r} ({est['trials']} trials of {config.sac.total_steps} SAC steps and "
            f"{est['eval_episodes_per_trial']} evaluation episodes each, {est['workers']} workers on {est['cores']} cores): datasets "
            f"{est['collect_s'] / 60:.0f} min, encoders {est['fusion_s'] / 60:.0f} min, trials {est['trials_s'] / 60:.0f} min; "
            f"total {est['total_s'] / 3600:.2f} h")
