"""The study's units of work (a dataset, an encoder, a trial) and the trial folders they write."""

from __future__ import annotations

import json
import os
import time
import uuid
from dataclasses import replace
from pathlib import Path

from robosuite_peg.exploration import CollectConfig
from robosuite_peg.fusion import TrainConfig
from robosuite_peg.rl.config import SACConfig
from robosuite_peg.rl.states import ENCODER_KINDS
from robosuite_peg.study.config import encoder_config

TRIAL_FORMAT = "robosuite_peg.study_trial"


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def trial_dir(run: Path, condition: str, state: str, seed: int) -> Path:
    return run / condition / "trials" / state / f"seed-{seed}"


def trial_key(condition: str, state: str, seed: int) -> str:
    return f"{condition}/{state}/seed-{seed}"


def _collect_unit(out: str, config: CollectConfig, engine, progress: bool) -> dict:
    from robosuite_peg.exploration import collect

    return collect(out, config, engine=engine, progress=progress)


def _encoder_unit(data: str, out: str, config: TrainConfig, kind: str, condition: str) -> dict:
    """One encoder (a unit of the engine): the fusion network of ``kind`` on a condition's dataset."""
    from robosuite_peg.fusion.model import ArchConfig
    from robosuite_peg.fusion.train import train_fusion

    resume = (Path(out) / "last.pt").exists()
    metrics = train_fusion(data, out, encoder_config(config, condition), arch=ArchConfig(**ENCODER_KINDS[kind]),
                           resume=resume, progress=False, condition=condition, task_kwargs={})
    return {"test": metrics["test"], "best_epoch": metrics["best_epoch"], "hole_xy_r2": metrics["probe"].get("hole_xy_r2")}


def _outcomes(summary_dir: Path, scenario: str) -> dict:
    """One scenario of a trial's ``result.json``: the evaluator's statistics of its episodes
    (:func:`robosuite_peg.rl.evaluate.summarize`, as in ``results.json``) and the per-episode outcomes, seeds
    and steps that the paired comparisons and the timings need."""
    from robosuite_peg.environments.peg_in_hole import OUTCOMES
    from robosuite_peg.rl.evaluate import summarize

    recs = json.loads((summary_dir / scenario / "episodes.json").read_text())["records"]
    summary = summarize(recs)
    return {"success_rate": summary["success_rate"], "episodes": summary["episodes"],
            "success_ci95": summary["success_rate_ci95"], "outcome_counts": {c: summary[c] for c in OUTCOMES},
            "outcomes": [int(bool(r["success"])) for r in recs], "episode_seeds": [int(r["seed"]) for r in recs],
            "peak_force_n_median": summary["peak_force_n"]["median"], "steps": [int(r["steps"]) for r in recs]}


def run_trial(out: str, key: str, config_sha: str, sac: dict, encoder: str | None, scenarios: tuple[str, ...],
              episodes: int, probes: list[tuple[str, dict, dict]], probe_episodes: int, eval_seed: int,
              device: str, checkpoint: str = "final", search: dict | None = None, stochastic: bool = False) -> dict:
    """One trial (a unit of the engine): SAC, the protocol, the probes; ``result.json`` written last, atomically.

    A trial whose ``result.json`` exists with the same key and study settings returns it unchanged.
    """
    from robosuite_peg.rl.evaluate import evaluate
    from robosuite_peg.rl.train import train_sac

    t_start = time.perf_counter()
    folder = Path(out)
    done = _finished_trial(folder, key, config_sha)
    if done is not None:
        return done
    cfg = replace(SACConfig.from_dict(sac), device=device)
    run = folder / "sac"
    t0 = time.perf_counter()
    metrics = train_sac(run, cfg, encoder=encoder, resume=True, progress=False)
    train_wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    name = f"{cfg.state}_sac"
    common = dict(seed=eval_seed, workers=1, device=device, video_episodes=0, progress=False, name=name,
                  condition=cfg.condition, engine="local", checkpoint=checkpoint, search=search, stochastic=stochastic)
    evaluate(run, scenarios=scenarios, episodes=episodes, out_dir=folder / "eval" / "main",
             task_kwargs=dict(cfg.task_kwargs), **common)
    result_scenarios = {sc: _outcomes(folder / "eval" / "main", sc) for sc in scenarios}
    result_probes = {}
    for pname, kwargs, probe in probes:
        pdir = folder / "eval" / f"probe-{pname}"
        evaluate(run, scenarios=("random",), episodes=probe_episodes, out_dir=pdir,
                 task_kwargs={**cfg.task_kwargs, **kwargs}, probe=probe, **common)
        result_probes[pname] = _outcomes(pdir, "random")
    eval_wall = time.perf_counter() - t0
    eval_steps = sum(sum(r["steps"]) for r in (*result_scenarios.values(), *result_probes.values()))
    result = {"format": TRIAL_FORMAT, "key": key, "config_sha": config_sha, "state": cfg.state, "seed": cfg.seed,
              "condition": cfg.condition, "encoder": encoder,
              "train": {k: metrics[k] for k in ("timesteps", "episodes", "train_success_rate_last20", "first_success_episode")},
              "scenarios": result_scenarios, "probes": result_probes, "eval_steps": eval_steps,
              "wall_s": {"train": round(train_wall, 2), "eval": round(eval_wall, 2),
                         "total": round(time.perf_counter() - t_start, 2)},
              "run_id": uuid.uuid4().hex, "pid": os.getpid(), "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")}
    _write_json(folder / "result.json", result)
    return result


def _finished_trial(folder: Path, key: str, config_sha: str) -> dict | None:
    path = folder / "result.json"
    if not path.exists():
        return None
    try:
        result = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None  # never complete: written atomically, so this is not ours; run the trial again
    if result.get("format") != TRIAL_FORMAT or result.get("key") != key:
        raise ValueError(f"{path} is not the result of trial {key} (it holds {result.get('key')!r})")
    if result.get("config_sha") != config_sha:
        raise ValueError(f"{path} was made with other study settings (config {result.get('config_sha')}, this study "
                         f"{config_sha}); choose another --out")
    return result
