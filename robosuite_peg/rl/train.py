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

import csv
import functools
import hashlib
import json
import logging
import math
import os
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from robosuite_peg.rl.config import SACConfig
from robosuite_peg.rl.states import make_state_env

logger = logging.getLogger(__name__)

RUN_FORMAT = "robosuite_peg.sac"
RUN_VERSION = 1
EPISODE_COLUMNS = ("episode", "timesteps", "env", "paper_reward", "steps", "final_depth_mm", "final_distance_mm",
                   "peak_force_n", "force_penalty", "outcome", "success")
RESUMABLE_FIELDS = ("total_steps", "device", "eval_freq", "eval_episodes", "checkpoint_freq", "save_replay_buffer",
                    "torch_threads", "overlap", "spin_wait")
"""Settings a resumed run may change (the rest must match the run being resumed)."""
EVAL_SEED_OFFSET = 1_000_003
"""Seed offset of the periodic-evaluation env (its episodes never repeat the training episodes')."""


def force_penalty(force_n: float, threshold_n: float, weight: float) -> float:
    """FORGE-style contact-force penalty ``weight * relu(force_n - threshold_n)`` (see
    :attr:`SACConfig.force_penalty_weight`); 0 at or below the threshold and when ``weight`` is 0."""
    return float(weight) * max(float(force_n) - float(threshold_n), 0.0)


class TrainingReward(gymnasium.Wrapper):
    """The reward SAC learns from: ``scale * (paper reward + shaping) + bonus - force penalty``.

    ``shaping = gamma * phi(s') - phi(s)`` with ``phi = -lateral_weight * lateral_mm`` (``phi = 0`` once
    terminated), the potential-based term of :attr:`SACConfig.lateral_shaping`; ``lateral_mm`` is read
    from ``info`` (``lateral_error_mm``) or, for the task, from the tip and the hole axis. ``bonus`` is
    paid on the success step only. The force penalty :func:`force_penalty` of the step's
    ``info["peak_force_n"]`` (:attr:`SACConfig.force_penalty_weight`; 0 when off) is subtracted after
    scaling. ``info["paper_reward"]`` keeps the paper's unscaled reward of the step and
    ``info["force_penalty"]`` the penalty subtracted (for logs and plots).
    """

    def __init__(self, env: gymnasium.Env, scale: float, bonus: float, lateral_weight: float = 0.0, gamma: float = 0.98,
                 force_weight: float = 0.0, force_threshold_n: float = 20.0):
        super().__init__(env)
        self.scale, self.bonus = float(scale), float(bonus)
        self.lateral_weight, self.gamma = float(lateral_weight), float(gamma)
        self.force_weight, self.force_threshold_n = float(force_weight), float(force_threshold_n)
        self._phi = 0.0

    def _lateral_mm(self, info: dict | None = None) -> float:
        if info is not None and "lateral_error_mm" in info:
            return float(info["lateral_error_mm"])
        task = self.env.unwrapped.robosuite_env
        return float(np.linalg.norm(task.peg_tip_pos[:2] - task.hole_entry_pos[:2]) * 1000.0)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._phi = -self.lateral_weight * self._lateral_mm(info) if self.lateral_weight else 0.0
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["paper_reward"] = float(reward)
        shaping = 0.0
        if self.lateral_weight:
            phi = 0.0 if terminated else -self.lateral_weight * self._lateral_mm(info)
            shaping = self.gamma * phi - self._phi
            self._phi = phi
        penalty = force_penalty(info.get("peak_force_n", 0.0), self.force_threshold_n, self.force_weight)
        info["force_penalty"] = penalty
        shaped = self.scale * (float(reward) + shaping) + (self.bonus if info.get("is_success") else 0.0) - penalty
        return obs, shaped, terminated, truncated, info


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build_env(config: SACConfig, encoder: str | None, training: bool, device: str | None = None, **env_kwargs) -> gymnasium.Env:
    """One env of a run: the policy state's env (paper reward), with :class:`TrainingReward` if ``training``."""
    torch.set_num_threads(config.torch_threads)
    env_kwargs = {"peg_shape": config.shape, "horizon": config.horizon, **config.task_env_kwargs(), **env_kwargs}
    env = make_state_env(config.state, encoder, device=device or config.device,
                         allow_condition_mismatch=config.allow_condition_mismatch, **env_kwargs)
    if training:
        env = TrainingReward(env, config.reward_scale, config.resolved_success_bonus, config.lateral_shaping, config.gamma,
                             config.force_penalty_weight, config.force_penalty_threshold_n)
    return env


def _monitored_env(config: SACConfig, encoder: str | None, training: bool) -> gymnasium.Env:
    from stable_baselines3.common.monitor import Monitor

    return Monitor(build_env(config, encoder, training))


def make_vec_env(config: SACConfig, encoder: str | None, training: bool = True, n_envs: int | None = None,
                 subprocess: bool | None = None):
    """``DummyVecEnv`` (one env, in this process) or a ``SubprocVecEnv`` (one process per env) of the run's env.

    ``subprocess``: ``None`` picks processes when ``n_envs > 1`` or ``config.overlap`` (what the overlapped
    update runs beside)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from robosuite_peg.rl.overlap import SPIN_S, SeededSubprocVecEnv

    n = config.n_envs if n_envs is None else n_envs
    factory = functools.partial(_monitored_env, config, encoder, training)
    if subprocess is None:
        subprocess = n > 1 or config.overlap
    if not subprocess:
        return DummyVecEnv([factory] * n)
    # forkserver: children do not inherit this process's GL contexts or torch thread pools.
    spin_s = None if config.spin_wait is None else (SPIN_S if config.spin_wait else 0.0)
    return SeededSubprocVecEnv([factory] * n, start_method="forkserver", spin_s=spin_s)


# ---------------------------------------------------------------------------------------- callbacks


class EpisodeLog(BaseCallback):
    """Appends one row per finished training episode to ``train_episodes.csv``; logs a rolling success rate."""

    def __init__(self, path: Path, total_steps: int, progress: bool, label: str):
        super().__init__()
        self.path, self.total_steps, self.progress, self.label = path, total_steps, progress, label
        self.recent: list[bool] = []
        self._t0 = time.perf_counter()
        self._steps0 = 0

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._returns = np.zeros(n)
        self._peaks = np.zeros(n)
        self._penalties = np.zeros(n)
        new = not self.path.exists()
        if not new:
            _upgrade_columns(self.path)
        self._file = open(self.path, "a", newline="")
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(EPISODE_COLUMNS)
        self._episodes = count_rows(self.path)
        self._steps0 = self.num_timesteps
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        for i, (info, done) in enumerate(zip(self.locals["infos"], self.locals["dones"], strict=True)):
            self._returns[i] += info.get("paper_reward", 0.0)
            self._peaks[i] = max(self._peaks[i], info.get("peak_force_n", 0.0))
            self._penalties[i] += info.get("force_penalty", 0.0)
            if not done:
                continue
            success = bool(info.get("is_success", False))
            self._episodes += 1
            self._writer.writerow([self._episodes, self.num_timesteps, i, round(float(self._returns[i]), 3), info["step"],
                                   round(info["insertion_depth_mm"], 3), round(info["distance_mm"], 3),
                                   round(float(self._peaks[i]), 3), round(float(self._penalties[i]), 4), info["outcome"],
                                   int(success)])
            self.recent = (self.recent + [success])[-20:]
            self.logger.record("train/success_rate_last20", float(np.mean(self.recent)))
            self.logger.record("train/paper_return", float(self._returns[i]))
            self.logger.record("train/final_depth_mm", float(info["insertion_depth_mm"]))
            self.logger.record("train/peak_force_n", float(self._peaks[i]))
            self.logger.record("train/force_penalty", float(self._penalties[i]))
            self._returns[i] = self._peaks[i] = self._penalties[i] = 0.0
            if self.progress and self._episodes % 10 == 0:
                rate = (self.num_timesteps - self._steps0) / max(time.perf_counter() - self._t0, 1e-9)
                logger.debug("sac[%s] %d/%d steps, %d episodes, success (last 20) %.0f %%, %.0f steps/s", self.label,
                          self.num_timesteps, self.total_steps, self._episodes, 100 * np.mean(self.recent), rate)
        return True

    def _on_training_end(self) -> None:
        self._file.close()

    def flush(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())


class TqdmProgress(BaseCallback):
    """A tqdm bar of the environment steps (rate and ETA), with the episodes and the recent success rate.

    A tqdm callback rather than SB3's ``progress_bar=True``, which needs ``rich`` as well. On resume the
    bar starts at the steps already done. Off a terminal (a log file) it redraws every 30 s, not 1 s.
    """

    def __init__(self, total_steps: int, label: str, episode_log: EpisodeLog, file=None):
        super().__init__()
        self.total_steps, self.label, self.episode_log, self.file = total_steps, label, episode_log, file
        self.bar = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        stream = sys.stderr if self.file is None else self.file
        tty = hasattr(stream, "isatty") and stream.isatty()
        self.bar = tqdm(total=self.total_steps, initial=self.num_timesteps, desc=f"sac[{self.label}]", unit="step",
                        file=stream, dynamic_ncols=True, mininterval=1.0 if tty else 30.0, smoothing=0.05)
        self._last = self.num_timesteps
        self._episodes = None

    def _on_step(self) -> bool:
        n = self.num_timesteps
        if n > self._last:
            self.bar.update(n - self._last)
            self._last = n
        episodes = self.episode_log._episodes
        if episodes != self._episodes and self.episode_log.recent:
            self._episodes = episodes
            self.bar.set_postfix_str(f"{episodes} episodes, success (last 20) "
                                     f"{100 * np.mean(self.episode_log.recent):.0f} %", refresh=False)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class SuccessEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` whose best model is the evaluation with the highest success rate, ties broken by
    the mean reward (SB3 keeps the highest mean reward alone).

    Why: the paper's reward pays every step a peg spends in the hole (``2 h`` per step), so a policy that
    jams 20 mm deep for all 200 steps earns more (e.g. +4 500) than one that succeeds in 40-60 steps (-1 000
    to +600 in a privileged ``moving_hole`` run: the approach costs -260 to -140 per step), and SB3's criterion
    keeps jammers. ``best/best.json``
    records the chosen evaluation (timesteps, success rate, mean reward) and is read back on resume, so a
    resumed run keeps comparing against the best so far.

    An evaluation does not change what training does: it runs on copies of the global ``np.random`` and torch
    generators, restored afterwards (SB3's replay buffer samples its batches from the global ``np.random``,
    which the evaluation env's resets draw from, and sampled evaluation actions draw from torch's), and
    its sampled actions (``deterministic=False``) come from torch seeded with ``seed`` and the step count. So
    the same seed learns the same policy whatever ``eval_freq`` is (before this, a run with evaluations every
    5K steps and one without parted at the first evaluation).
    """

    def __init__(self, eval_env, best_model_save_path: str | Path | None = None, seed: int = 0, **kwargs):
        super().__init__(eval_env, best_model_save_path=None, **kwargs)
        self.seed = int(seed)
        self.best_dir = None if best_model_save_path is None else Path(best_model_save_path)
        self.best_key = (-math.inf, -math.inf)
        record = None if self.best_dir is None else self.best_dir / "best.json"
        if record is not None and record.exists():
            best = json.loads(record.read_text())
            self.best_key = (float(best["success_rate"]), float(best["mean_reward"]))

    def _init_callback(self) -> None:
        # SB3 warns when the training and evaluation VecEnvs differ in type; with ``--overlap`` the training env
        # is a SubprocVecEnv and the evaluation runs in this process on purpose (a DummyVecEnv).
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
            super()._init_callback()

    def _on_step(self) -> bool:
        evaluates = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if not evaluates:
            return super()._on_step()
        np_state, cuda = np.random.get_state(), torch.cuda.is_initialized()
        eval_seed = (self.seed + EVAL_SEED_OFFSET + int(self.num_timesteps)) % 2**63
        try:
            with torch.random.fork_rng(devices=range(torch.cuda.device_count()) if cuda else []):
                torch.random.default_generator.manual_seed(eval_seed)
                if cuda:
                    torch.cuda.manual_seed_all(eval_seed)
                keep_going = super()._on_step()
        finally:
            np.random.set_state(np_state)
        success = float(np.mean(self._is_success_buffer)) if self._is_success_buffer else 0.0
        key = (success, float(self.last_mean_reward))
        if key > self.best_key:
            self.best_key = key
            if self.best_dir is not None:
                self.best_dir.mkdir(parents=True, exist_ok=True)
                self.model.save(self.best_dir / "best_model")
                record = {"timesteps": int(self.num_timesteps), "success_rate": success,
                          "mean_reward": float(self.last_mean_reward)}
                (self.best_dir / "best.json").write_text(json.dumps(record) + "\n")
        return keep_going


class LatestCheckpoint(BaseCallback):
    """Every ``freq`` steps: model, replay buffer and step count into ``checkpoints/`` (atomically, latest only)."""

    def __init__(self, folder: Path, freq: int, save_buffer: bool, episode_log: EpisodeLog):
        super().__init__()
        self.folder, self.freq, self.save_buffer, self.episode_log = folder, freq, save_buffer, episode_log
        self._next = None

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self.save()
            self._next = (self.num_timesteps // self.freq + 1) * self.freq
        return True

    def save(self) -> None:
        save_checkpoint(self.model, self.folder, self.save_buffer)
        self.episode_log.flush()


def save_checkpoint(model, folder: Path, save_buffer: bool) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    state = folder / "state.json"
    state.unlink(missing_ok=True)  # the checkpoint is invalid until every file is written
    tmp = folder / "model.tmp.zip"
    model.save(tmp)
    tmp.replace(folder / "model.zip")
    if save_buffer:
        tmp = folder / "replay_buffer.tmp.pkl"
        model.save_replay_buffer(tmp)
        tmp.replace(folder / "replay_buffer.pkl")
    else:
        (folder / "replay_buffer.pkl").unlink(missing_ok=True)
    state.write_text(json.dumps({"timesteps": int(model.num_timesteps), "replay_buffer": save_buffer}) + "\n")


def count_rows(path: Path) -> int:
    with open(path, newline="") as f:
        return max(sum(1 for _ in f) - 1, 0)


def _upgrade_columns(path: Path) -> None:
    """Give a ``train_episodes.csv`` of an older run the columns it lacks (resumed runs append new rows).

    The only column added since the first format is ``force_penalty``, 0 in runs that predate it."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) == EPISODE_COLUMNS:
        return
    header = rows[0]
    missing = [c for c in EPISODE_COLUMNS if c not in header]
    unknown = [c for c in header if c not in EPISODE_COLUMNS]
    if unknown or any(c != "force_penalty" for c in missing):
        raise ValueError(f"{path} has columns {header}; expected {list(EPISODE_COLUMNS)}")
    index = {c: k for k, c in enumerate(header)}
    upgraded = [list(EPISODE_COLUMNS)] + [[r[index[c]] if c in index else "0" for c in EPISODE_COLUMNS] for r in rows[1:]]
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        csv.writer(f).writerows(upgraded)
    tmp.replace(path)


def read_episodes(path: str | Path) -> list[dict]:
    """Rows of a ``train_episodes.csv`` as dicts with numeric fields converted."""
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rows.append({k: (v if k == "outcome" else float(v)) for k, v in row.items()})
    return rows


def _truncate_episodes(path: Path, timesteps: int) -> None:
    """Drop rows logged after the checkpoint being resumed (those episodes are re-run)."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    kept = [rows[0]] + [r for r in rows[1:] if int(r[1]) <= timesteps]
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        csv.writer(f).writerows(kept)
    tmp.replace(path)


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



def train_sac(run_dir: str | Path, config: SACConfig | None = None, encoder: str | Path | None = None,
              resume: bool = False, progress: bool = False) -> dict:
    """Train (or, with ``resume``, continue) a SAC policy; returns ``metrics.json``'s content.

    Raises:
        ValueError: the state needs an encoder and none is given (or the encoder is not a fusion
            checkpoint), ``run_dir`` already holds a run and ``resume`` is off, or ``resume`` is on and
            the saved run has other settings than ``config`` (beyond :data:`RESUMABLE_FIELDS`).
    """
    from stable_baselines3.common.callbacks import CallbackList

    from robosuite_peg.fusion.checkpoint import check_condition, checkpoint_condition, read_checkpoint, resolve_device
    from robosuite_peg.rl.overlap import LeanSAC, OverlapSAC
    from robosuite_peg.rl.states import ENCODER_KINDS, get_state

    config = config or SACConfig()
    run = Path(run_dir)
    encoder_condition = None
    spec = get_state(config.state)
    if spec.needs_encoder:
        if encoder is None:
            raise ValueError(f"state={config.state!r} needs --encoder RUN/fusion.pt (robosuite-peg train-fusion) of a "
                             f"{spec.encoder!r} encoder")
        # A clear error for a missing or incompatible file, or one of another condition or kind, before any env is built.
        ckpt = read_checkpoint(encoder)
        use_pose = bool(ckpt["arch"].get("use_pose", True))
        if use_pose != ENCODER_KINDS[spec.encoder]["use_pose"]:
            raise ValueError(f"state {config.state!r} needs a {spec.encoder!r} encoder (use_pose="
                             f"{ENCODER_KINDS[spec.encoder]['use_pose']}), but {encoder} was trained with use_pose={use_pose}")
        encoder_condition = checkpoint_condition(ckpt)[0]
        check_condition(encoder_condition, config.condition, config.allow_condition_mismatch,
                        f"the fusion encoder {encoder}")
    elif encoder is not None:
        raise ValueError(f"state={config.state!r} does not use an encoder; drop --encoder {encoder}")
    resolve_device(config.device)
    record = _run_record(config, encoder, encoder_condition)
    ckpt_dir = run / "checkpoints"
    saved = None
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
    previous = json.loads(metrics_path.read_text()) if (resume and metrics_path.exists()) else {}

    torch.set_num_threads(config.torch_threads)
    enc = None if encoder is None else str(Path(encoder).resolve())
    env = make_vec_env(config, enc, training=True)
    eval_env = make_vec_env(replace(config, n_envs=1), enc, training=False, n_envs=1, subprocess=False) if config.eval_freq else None
    algo = OverlapSAC if config.overlap else LeanSAC  # LeanSAC: SB3's SAC, exactly, with a cheaper update
    state_path = ckpt_dir / "state.json"
    done_steps = 0
    try:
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
                train_freq=config.train_freq, gradient_steps=config.gradient_steps, ent_coef="auto", target_entropy="auto",
                policy_kwargs={"net_arch": list(config.net_arch)}, tensorboard_log=str(run / "tb"), seed=config.seed,
                device=config.device, verbose=0,
            )
            if config.resolved_demo_episodes:
                demo_record = _seed_with_demonstrations(model, config, enc)
                (run / "demos.json").write_text(json.dumps(demo_record, indent=2) + "\n")
        if eval_env is not None:
            eval_env.seed(config.seed + EVAL_SEED_OFFSET)
        remaining = config.total_steps - done_steps
        t0 = time.perf_counter()
        if remaining > 0:
            log = EpisodeLog(run / "train_episodes.csv", config.total_steps, progress, config.state)
            callbacks = [log]
            if progress:
                callbacks.append(TqdmProgress(config.total_steps, config.state, log))
            if config.checkpoint_freq:
                callbacks.append(LatestCheckpoint(ckpt_dir, config.checkpoint_freq, config.save_replay_buffer, log))
            if eval_env is not None:
                callbacks.append(SuccessEvalCallback(eval_env, n_eval_episodes=config.eval_episodes,
                                              eval_freq=max(config.eval_freq // config.n_envs, 1),
                                              log_path=str(run / "eval"), best_model_save_path=str(run / "best"),
                                              seed=config.seed,
                                              deterministic=config.eval_deterministic, verbose=0))
            model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=done_steps == 0,
                        tb_log_name="sac", progress_bar=False)
            if config.checkpoint_freq:
                save_checkpoint(model, ckpt_dir, config.save_replay_buffer)
        wall = time.perf_counter() - t0
        tmp = run / "policy.tmp.zip"
        model.save(tmp)
        tmp.replace(run / "policy.zip")
        updates = int(model._n_updates)
        overlap_stats = dict(getattr(model, "overlap_stats", {}))
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()

    episodes = read_episodes(run / "train_episodes.csv") if (run / "train_episodes.csv").exists() else []
    metrics = {
        "state": config.state,
        "shape": config.shape,
        "condition": config.condition,
        "timesteps": int(model.num_timesteps),
        "gradient_updates": updates,
        "wall_s": round(previous.get("wall_s", 0.0) + wall, 2),
        "steps_per_s_this_session": round(remaining / wall, 2) if remaining > 0 and wall > 0 else None,
        "episodes": len(episodes),
        "train_success_rate_last20": float(np.mean([e["success"] for e in episodes[-20:]])) if episodes else None,
        "first_success_episode": next((int(e["episode"]) for e in episodes if e["success"]), None),
        "device": str(model.device),
        "resumed_from_step": done_steps if resume else None,
        "overlap": config.overlap,
        "recipe": config.recipe,
    }
    if (run / "demos.json").exists():
        metrics["demonstrations"] = json.loads((run / "demos.json").read_text())
    if overlap_stats:
        metrics["overlap_updates"] = overlap_stats  # updates run during the env step ("ahead") / that waited for it
    if eval_env is not None and (run / "eval" / "evaluations.npz").exists():
        ev = np.load(run / "eval" / "evaluations.npz")
        metrics["periodic_eval"] = {"timesteps": ev["timesteps"].tolist(),
                                    "mean_reward": ev["results"].mean(axis=1).round(3).tolist()}
        if "successes" in ev.files and ev["successes"].size:
            metrics["periodic_eval"]["success_rate"] = ev["successes"].mean(axis=1).round(3).tolist()
    metrics_path.write_text(json.dumps(metrics, indent=2) + "\n")
    if episodes:
        from robosuite_peg.rl.plots import plot_training_curves

        plot_training_curves(episodes, run / "training_curves.png", title=f"SAC on {config.state} state, {config.shape}, {config.condition}")
    return metrics
