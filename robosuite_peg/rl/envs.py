"""The envs a SAC run trains and evaluates on: the policy state's env, the training reward, the vector env.

``build_env(config, encoder, training)`` is one env of a run (the state's env from :mod:`robosuite_peg.rl.states`,
with :class:`TrainingReward` when ``training``); ``make_vec_env`` the SB3 vector env of them. The demonstrations
(:mod:`robosuite_peg.rl.demos`) and the trainer (:mod:`robosuite_peg.rl.train`) both build their envs here, so a
demonstration step is stored exactly as an online step would be.
"""

from __future__ import annotations

import functools
import math

import gymnasium
import numpy as np
import torch

from robosuite_peg.policies.scripted import yaw_error
from robosuite_peg.rl.config import SACConfig
from robosuite_peg.rl.states import make_state_env


def force_penalty(force_n: float, threshold_n: float, weight: float) -> float:
    """FORGE-style contact-force penalty ``weight * relu(force_n - threshold_n)`` (see
    :attr:`SACConfig.force_penalty_weight`); 0 at or below the threshold and when ``weight`` is 0."""
    return float(weight) * max(float(force_n) - float(threshold_n), 0.0)


class TrainingReward(gymnasium.Wrapper):
    """The reward SAC learns from: ``scale * (paper reward + shaping) + bonus - force penalty``.

    ``shaping = gamma * phi(s') - phi(s)`` with ``phi = -lateral_weight * lateral_mm - yaw_weight * yaw_deg``
    (``phi = 0`` once terminated), the potential-based terms of :attr:`SACConfig.lateral_shaping` and
    :attr:`SACConfig.yaw_shaping`; ``lateral_mm`` is read from ``info`` (``lateral_error_mm``) or, for the task,
    from the tip and the hole axis; ``yaw_deg`` from ``info`` (``yaw_error_deg``) or, for the task, the smallest
    turn that aligns the peg with the hole (modulo the shape's symmetry; 0 for the circle). ``bonus`` is
    paid on the success step only. The force penalty :func:`force_penalty` of the step's
    ``info["peak_force_n"]`` (:attr:`SACConfig.force_penalty_weight`; 0 when off) is subtracted after
    scaling. ``info["paper_reward"]`` keeps the paper's unscaled reward of the step and
    ``info["force_penalty"]`` the penalty subtracted (for logs and plots).
    """

    def __init__(self, env: gymnasium.Env, scale: float, bonus: float, lateral_weight: float = 0.0, gamma: float = 0.98,
                 force_weight: float = 0.0, force_threshold_n: float = 20.0, yaw_weight: float = 0.0):
        super().__init__(env)
        self.scale, self.bonus = float(scale), float(bonus)
        self.lateral_weight, self.yaw_weight, self.gamma = float(lateral_weight), float(yaw_weight), float(gamma)
        self.force_weight, self.force_threshold_n = float(force_weight), float(force_threshold_n)
        self._phi = 0.0

    def _lateral_mm(self, info: dict | None = None) -> float:
        if info is not None and "lateral_error_mm" in info:
            return float(info["lateral_error_mm"])
        task = self.env.unwrapped.robosuite_env
        return float(np.linalg.norm(task.peg_tip_pos[:2] - task.hole_entry_pos[:2]) * 1000.0)

    def _yaw_deg(self, info: dict) -> float:
        if "yaw_error_deg" in info:
            return abs(float(info["yaw_error_deg"]))
        task = self.env.unwrapped.robosuite_env
        return abs(math.degrees(yaw_error(task.peg_shape, float(task.hole_pose[2]), task.peg_yaw)))

    def _potential(self, info: dict) -> float:
        phi = -self.lateral_weight * self._lateral_mm(info) if self.lateral_weight else 0.0
        return phi - self.yaw_weight * self._yaw_deg(info) if self.yaw_weight else phi

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._phi = self._potential(info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["paper_reward"] = float(reward)
        shaping = 0.0
        if self.lateral_weight or self.yaw_weight:
            phi = 0.0 if terminated else self._potential(info)
            shaping = self.gamma * phi - self._phi
            self._phi = phi
        penalty = force_penalty(info.get("peak_force_n", 0.0), self.force_threshold_n, self.force_weight)
        info["force_penalty"] = penalty
        shaped = self.scale * (float(reward) + shaping) + (self.bonus if info.get("is_success") else 0.0) - penalty
        return obs, shaped, terminated, truncated, info


def build_env(config: SACConfig, encoder: str | None, training: bool, device: str | None = None, **env_kwargs) -> gymnasium.Env:
    """One env of a run: the policy state's env (paper reward), with :class:`TrainingReward` if ``training``."""
    torch.set_num_threads(config.torch_threads)
    env_kwargs = {"peg_shape": config.shape, "horizon": config.horizon, **config.task_env_kwargs(), **env_kwargs}
    env = make_state_env(config.state, encoder, device=device or config.device,
                         allow_condition_mismatch=config.allow_condition_mismatch, **env_kwargs)
    if training:
        env = TrainingReward(env, config.reward_scale, config.resolved_success_bonus, config.lateral_shaping, config.gamma,
                             config.force_penalty_weight, config.force_penalty_threshold_n, config.yaw_shaping)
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
