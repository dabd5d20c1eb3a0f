"""SAC training (SB3) on a policy state, with checkpoints, exact resume, periodic evaluation and logs.

``train_sac(run_dir, config, encoder)`` writes into ``run_dir``:

* ``config.json``: the run's format/version, the resolved :class:`SACConfig` (task ``condition`` and
  ``task_kwargs`` included), and the fusion encoder it used (absolute path and SHA-256, checked again
  when the policy is loaded, and ``encoder_condition``, the condition of its dataset);
* ``policy.zip``: the final SB3 model (``SAC.load``); ``best/best_model.zip``: the best periodic
  evaluation by success rate (mean actions; sampled ones with ``eval_deterministic=False``), ties broken
  by mean reward (:class:`SuccessEvalCallback`; ``best/best.json`` says which), ``eval/evaluations.npz``
  the evaluations' history (SB3's ``EvalCallback`` format);
* ``checkpoints/``: the latest model, replay buffer and step count, what ``resume=True`` continues from;
* ``train_episodes.csv``: one row per training episode (the paper's reward, steps, final insertion
  depth, peak force, the episode's sum of the force penalty, outcome): the data of the paper's Fig. 6,
  plotted in ``training_curves.png``;
* ``metrics.json``: wall time, steps, update rate and the training success rate; TensorBoard under ``tb/``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from robosuite_peg.rl.callbacks import (  # noqa: F401  (EpisodeLog ... read_episodes: this module's names before the split)
    EPISODE_COLUMNS,
    EVAL_SEED_OFFSET,
    EpisodeLog,
    LatestCheckpoint,
    SuccessEvalCallback,
    TqdmProgress,
    _truncate_episodes,
    read_episodes,
    save_checkpoint,
)
from robosuite_peg.rl.config import SACConfig
from robosuite_peg.rl.envs import TrainingReward, build_env, force_penalty, make_vec_env  # noqa: F401

logger = logging.getLogger(__name__)

RUN_FORMAT = "robosuite_peg.sac"
RUN_VERSION = 1
RESUMABLE_FIELDS = ("total_steps", "device", "eval_freq", "eval_episodes", "checkpoint_freq", "save_replay_buffer",
                    "torch_threads", "overlap", "spin_wait")
"""Settings a resumed run may change (the rest must match the run being resumed)."""


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------- run config


def _run_record(config: SACConfig, encoder: str | None, encoder_condition: str | None = None) -> dict:
    record = {"format": RUN_FORMAT, "version": RUN_VERSION, "config": config.to_dict(), "encoder": None, "encoder_sha256": None,
              "encoder_condition": encoder_condition}
    if encoder is not None:
        record["encoder"] = str(Path(encoder).resolve())
        record["encoder_sha256"] = file_sha256(encoder)
    return record


def read_run_config(run_dir: str | Path) -> dict:
    """``RUN/config.json`` of a SAC run, checked (format, version, config)."""
    run = Path(run_dir)
    path = run / "config.json"
    if not run.is_dir():
        raise ValueError(f"policy run {run} does not exist (train one with robosuite-peg train-sac)")
    if not path.is_file():
        raise ValueError(f"{run} is not a SAC run: {path.name} is missing")
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc})") from exc
    if not isinstance(record, dict) or record.get("format") != RUN_FORMAT:
        raise ValueError(f"{run} is not a robosuite_peg SAC run ({path} has format {record.get('format') if isinstance(record, dict) else None!r})")
    if record.get("version") != RUN_VERSION:
        raise ValueError(f"{run} was written by run format version {record.get('version')}; this robosuite_peg reads {RUN_VERSION}")
    record["config"] = SACConfig.from_dict(record["config"])
    return record


def check_encoder(record: dict, run: Path) -> str | None:
    """The run's encoder path, after checking that the file still exists and is unchanged."""
    enc = record.get("encoder")
    if enc is None:
        return None
    if not Path(enc).is_file():
        raise ValueError(f"{run} was trained on the fusion encoder {enc}, which no longer exists")
    if file_sha256(enc) != record.get("encoder_sha256"):
        raise ValueError(f"the fusion encoder {enc} changed after {run} was trained on it (SHA-256 differs); "
                         "retrain the policy or restore the encoder")
    return enc


# ---------------------------------------------------------------------------------------- training


def _replay_buffer_args(config: SACConfig) -> dict:
    """SB3's replay buffer of the run: the default one, or ``NStepReplayBuffer`` for ``n_steps > 1``."""
    if config.resolved_n_steps == 1:
        return {}
    from stable_baselines3.common.buffers import NStepReplayBuffer

    return {"replay_buffer_class": NStepReplayBuffer,
            "replay_buffer_kwargs": {"n_steps": config.resolved_n_steps, "gamma": config.gamma}}


def _seed_with_demonstrations(model, config: SACConfig, encoder: str | None) -> dict:
    """Fill a new model's replay buffer with the recipe's scripted episodes (:mod:`robosuite_peg.rl.demos`).

    The demonstration env's seeded resets re-seed the global ``np.random`` (which SB3's replay sampling draws
    from): its state is restored afterwards, so the online run starts from the generator SB3 seeded."""
    from robosuite_peg.rl.demos import add_to_replay_buffer, collect_demonstrations

    state = np.random.get_state()
    try:
        demos = collect_demonstrations(config, encoder, config.resolved_demo_episodes)
    finally:
        np.random.set_state(state)
    stored = add_to_replay_buffer(model.replay_buffer, demos)
    return {"episodes": demos["episodes"], "successes": demos["successes"], "transitions": stored,
            "wall_s": demos["wall_s"], "policy": "scripted"}



def _check_encoder(config: SACConfig, encoder: str | Path | None) -> str | None:
    """The encoder's condition (``None`` without one); a clear error for a missing, incompatible or unasked-for encoder
    before any env is built."""
    from robosuite_peg.fusion.checkpoint import check_condition, checkpoint_condition, read_checkpoint
    from robosuite_peg.rl.states import ENCODER_KINDS, get_state

    spec = get_state(config.state)
    if not spec.needs_encoder:
        if encoder is not None:
            raise ValueError(f"state={config.state!r} does not use an encoder; drop --encoder {encoder}")
        return None
    if encoder is None:
        raise ValueError(f"state={config.state!r} needs --encoder RUN/fusion.pt (robosuite-peg train-fusion) of a "
                         f"{spec.encoder!r} encoder")
    ckpt = read_checkpoint(encoder)
    use_pose = bool(ckpt["arch"].get("use_pose", True))
    if use_pose != ENCODER_KINDS[spec.encoder]["use_pose"]:
        raise ValueError(f"state {config.state!r} needs a {spec.encoder!r} encoder (use_pose="
                         f"{ENCODER_KINDS[spec.encoder]['use_pose']}), but {encoder} was trained with use_pose={use_pose}")
    encoder_condition = checkpoint_condition(ckpt)[0]
    check_condition(encoder_condition, config.condition, config.allow_condition_mismatch, f"the fusion encoder {encoder}")
    return encoder_condition


def _open_run(run: Path, config: SACConfig, record: dict, resume: bool) -> dict:
    """Write ``config.json`` (checking a resumed run's settings first); returns the previous ``metrics.json`` ({} if none)."""
    if (run / "config.json").exists():
        if not resume:
            raise ValueError(f"{run} already holds a SAC run; pass --resume to continue it or choose another --out")
        saved = read_run_config(run)
        old, new = saved["config"].to_dict(), config.to_dict()
        diff = [k for k in new if k not in RESUMABLE_FIELDS and old[k] != new[k]]
        if diff:
            raise ValueError(f"cannot resume {run}: its settings differ in {', '.join(f'{k}={old[k]!r} (asked {new[k]!r})' for k in diff)}")
        if saved.get("encoder_sha256") != record["encoder_sha256"]:
            raise ValueError(f"cannot resume {run}: it was trained on encoder {saved.get('encoder')}, not {record['encoder']}")
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.json").write_text(json.dumps(record, indent=2) + "\n")
    metrics_path = run / "metrics.json"
    return json.loads(metrics_path.read_text()) if (resume and metrics_path.exists()) else {}


def _build_model(run: Path, config: SACConfig, env, enc: str | None, resume: bool):
    """The SAC model: loaded from the run's latest checkpoint (``resume``), or new (seeded with demonstrations when the
    recipe asks); returns ``(model, steps already done)``."""
    from robosuite_peg.rl.overlap import LeanSAC, OverlapSAC

    algo = OverlapSAC if config.overlap else LeanSAC  # LeanSAC: SB3's SAC, exactly, with a cheaper update
    ckpt_dir = run / "checkpoints"
    state_path = ckpt_dir / "state.json"
    done_steps, demo_record = 0, None
    if resume and state_path.exists():
        state = json.loads(state_path.read_text())
        done_steps = int(state["timesteps"])
        model = algo.load(ckpt_dir / "model.zip", env=env, device=config.device,
                          tensorboard_log=str(run / "tb"), custom_objects={"learning_starts": config.learning_starts})
        if state.get("replay_buffer") and (ckpt_dir / "replay_buffer.pkl").exists():
            model.load_replay_buffer(ckpt_dir / "replay_buffer.pkl")
        _truncate_episodes(run / "train_episodes.csv", done_steps)
    else:
        (run / "train_episodes.csv").unlink(missing_ok=True)  # a fresh start: no rows of an unsaved attempt
        model = algo(
            "MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.resolved_buffer_size,
            learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau, gamma=config.gamma,
            train_freq=config.train_freq, gradient_steps=config.gradient_steps, ent_coef=_ent_coef(config), target_entropy=_target_entropy(config),
            policy_kwargs={"net_arch": list(config.net_arch)}, tensorboard_log=str(run / "tb"), seed=config.seed,
            device=config.device, verbose=0, **_replay_buffer_args(config),
        )
        if config.resolved_demo_episodes:
            demo_record = _seed_with_demonstrations(model, config, enc)
    _install_demo_terms(run, config, model, demo_record)
    return model, done_steps


def _ent_coef(config: SACConfig) -> str:
    """SB3's ``ent_coef`` of this run: the temperature learned from ``resolved_temperature_init``."""
    init = config.resolved_temperature_init
    return "auto" if init == 1.0 else f"auto_{init!r}"  # "auto": SB3's 1.0, the runs from before the field


def _target_entropy(config: SACConfig) -> str | float:
    """SB3's ``target_entropy`` at construction; ``"clone"`` starts at SB3's and is set after the warm start."""
    target = config.resolved_target_entropy
    return "auto" if target in ("auto", "clone") else float(target)


def _install_demo_terms(run: Path, config: SACConfig, model, fresh_record: dict | None) -> None:
    """The recipe's uses of the demonstrations beyond the replay buffer: a new model's behaviour-cloning warm start
    (``fresh_record``: its demonstrations' record, written to ``demos.json`` here, with the warm start), the Q-filtered
    cloning term, and the actor held for the first online updates. A resumed run (``None``) reads ``demos.json``."""
    from robosuite_peg.rl.demos import ActorFreeze, BehaviourCloningTerm, clone_entropy, pretrain_actor

    demo_path = run / "demos.json"
    if fresh_record is not None:
        if config.resolved_bc_pretrain_steps:
            fresh_record["pretrain"] = pretrain_actor(model, fresh_record["transitions"], config.resolved_bc_pretrain_steps,
                                                      config.batch_size, config.seed)
            if config.resolved_target_entropy == "clone":  # saved with the model: a resumed run keeps it
                model.target_entropy = fresh_record["pretrain"]["target_entropy"] = clone_entropy(model, fresh_record["transitions"])
        demo_path.write_text(json.dumps(fresh_record, indent=2) + "\n")
    if not (config.resolved_bc_weight or config.resolved_actor_freeze_steps):
        return
    record = fresh_record if fresh_record is not None else json.loads(demo_path.read_text())
    n_demo = record["transitions"]
    if config.resolved_actor_freeze_steps:  # inside the cloning term's hook: both count every update, resumed or not
        ActorFreeze(model, config.resolved_actor_freeze_steps).install()
    if config.resolved_bc_weight:
        BehaviourCloningTerm(model, n_demo, config.resolved_bc_weight, config.batch_size, config.seed,
                             config.resolved_bc_q_filter).install()


def _callbacks(run: Path, config: SACConfig, eval_env, progress: bool) -> list:
    """The training callbacks: the episode log, the progress bar, the latest checkpoint, the periodic evaluation."""
    log = EpisodeLog(run / "train_episodes.csv", config.total_steps, progress, config.state)
    callbacks = [log]
    if progress:
        callbacks.append(TqdmProgress(config.total_steps, config.state, log))
    if config.checkpoint_freq:
        callbacks.append(LatestCheckpoint(run / "checkpoints", config.checkpoint_freq, config.save_replay_buffer, log))
    if eval_env is not None:
        callbacks.append(SuccessEvalCallback(eval_env, n_eval_episodes=config.eval_episodes,
                                             eval_freq=max(config.eval_freq // config.n_envs, 1),
                                             log_path=str(run / "eval"), best_model_save_path=str(run / "best"),
                                             seed=config.seed, deterministic=config.eval_deterministic, verbose=0))
    return callbacks


def _run_metrics(run: Path, config: SACConfig, model, session: dict, previous: dict, periodic: bool) -> dict:
    """``metrics.json``'s content after training (``session``: this call's wall time, steps, updates, overlap stats)."""
    episodes = read_episodes(run / "train_episodes.csv") if (run / "train_episodes.csv").exists() else []
    wall, remaining = session["wall_s"], session["remaining"]
    metrics = {
        "state": config.state,
        "shape": config.shape,
        "condition": config.condition,
        "timesteps": int(model.num_timesteps),
        "gradient_updates": session["updates"],
        "wall_s": round(previous.get("wall_s", 0.0) + wall, 2),
        "steps_per_s_this_session": round(remaining / wall, 2) if remaining > 0 and wall > 0 else None,
        "episodes": len(episodes),
        "train_success_rate_last20": float(np.mean([e["success"] for e in episodes[-20:]])) if episodes else None,
        "first_success_episode": next((int(e["episode"]) for e in episodes if e["success"]), None),
        "device": str(model.device),
        "resumed_from_step": session["resumed_from_step"],
        "overlap": config.overlap,
        "recipe": config.recipe,
    }
    if (run / "demos.json").exists():
        metrics["demonstrations"] = json.loads((run / "demos.json").read_text())
    if session["overlap_stats"]:
        metrics["overlap_updates"] = session["overlap_stats"]  # updates run during the env step ("ahead") / that waited for it
    if periodic and (run / "eval" / "evaluations.npz").exists():
        ev = np.load(run / "eval" / "evaluations.npz")
        metrics["periodic_eval"] = {"timesteps": ev["timesteps"].tolist(),
                                    "mean_reward": ev["results"].mean(axis=1).round(3).tolist()}
        if "successes" in ev.files and ev["successes"].size:
            metrics["periodic_eval"]["success_rate"] = ev["successes"].mean(axis=1).round(3).tolist()
    if episodes:
        from robosuite_peg.rl.plots import plot_training_curves

        plot_training_curves(episodes, run / "training_curves.png", title=f"SAC on {config.state} state, {config.shape}, {config.condition}")
    return metrics


def train_sac(run_dir: str | Path, config: SACConfig | None = None, encoder: str | Path | None = None,
              resume: bool = False, progress: bool = False) -> dict:
    """Train (or, with ``resume``, continue) a SAC policy; returns ``metrics.json``'s content.

    Raises:
        ValueError: the state needs an encoder and none is given (or the encoder is not a fusion
            checkpoint), ``run_dir`` already holds a run and ``resume`` is off, or ``resume`` is on and
            the saved run has other settings than ``config`` (beyond :data:`RESUMABLE_FIELDS`).
    """
    from stable_baselines3.common.callbacks import CallbackList

    from robosuite_peg.fusion.checkpoint import resolve_device

    config = config or SACConfig()
    run = Path(run_dir)
    encoder_condition = _check_encoder(config, encoder)
    resolve_device(config.device)
    previous = _open_run(run, config, _run_record(config, encoder, encoder_condition), resume)

    torch.set_num_threads(config.torch_threads)
    enc = None if encoder is None else str(Path(encoder).resolve())
    env = make_vec_env(config, enc, training=True)
    eval_env = make_vec_env(replace(config, n_envs=1), enc, training=False, n_envs=1, subprocess=False) if config.eval_freq else None
    try:
        model, done_steps = _build_model(run, config, env, enc, resume)
        if eval_env is not None:
            eval_env.seed(config.seed + EVAL_SEED_OFFSET)
        remaining = config.total_steps - done_steps
        t0 = time.perf_counter()
        if remaining > 0:
            model.learn(remaining, callback=CallbackList(_callbacks(run, config, eval_env, progress)),
                        reset_num_timesteps=done_steps == 0, tb_log_name="sac", progress_bar=False)
            if config.checkpoint_freq:
                save_checkpoint(model, run / "checkpoints", config.save_replay_buffer)
        wall = time.perf_counter() - t0
        tmp = run / "policy.tmp.zip"
        model.save(tmp)
        tmp.replace(run / "policy.zip")
        session = {"wall_s": wall, "remaining": remaining, "updates": int(model._n_updates),
                   "overlap_stats": dict(getattr(model, "overlap_stats", {})),
                   "resumed_from_step": done_steps if resume else None}
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()
    metrics = _run_metrics(run, config, model, session, previous, periodic=eval_env is not None)
    (run / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
