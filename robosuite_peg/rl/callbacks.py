"""SB3 callbacks of a SAC run and the episode log they write (``train_episodes.csv``).

* :class:`EpisodeLog`: one CSV row per finished training episode (the paper's reward, depth, peak force, outcome);
* :class:`TqdmProgress`: the progress bar;
* :class:`SuccessEvalCallback`: periodic evaluation keeping the best model by success rate;
* :class:`LatestCheckpoint`: model + replay buffer every ``freq`` steps (what ``resume`` continues from).

They import nothing of the trainer (SB3's layout: ``common/callbacks.py`` beside the algorithms), so the
overlapped learner (:mod:`robosuite_peg.rl.overlap`) can recognise them without an import circle.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

logger = logging.getLogger("robosuite_peg.rl.train")  # the trainer's logger: its lines read as before

EPISODE_COLUMNS = ("episode", "timesteps", "env", "paper_reward", "steps", "final_depth_mm", "final_distance_mm",
                   "peak_force_n", "force_penalty", "outcome", "success")
EVAL_SEED_OFFSET = 1_000_003
"""Seed offset of the periodic-evaluation env (its episodes never repeat the training episodes')."""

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
