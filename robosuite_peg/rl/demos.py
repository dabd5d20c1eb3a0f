"""Demonstrations in the replay buffer: the scripted inserter's episodes, seen through the policy's own state.

Why (issue 28, "learning that works on every seed"): under the paper's reward a peg resting 26-30 mm deep
earns ~+0.55 per step (scaled) for the rest of the episode, while the one step that succeeds ends it. The
success bonus makes success worth more in theory (:attr:`SACConfig.success_bonus`), but the critic has to
*see* successes to learn that, and a fused-state policy that reaches the hole first meets a plateau: one seed
of the quick preset had 1 success in 200 training episodes and ended hovering just short of 30 mm, other seeds
found success by episode 22-49. Which one a run gets is luck in exploration.

The fix at the source is to put successes into the replay buffer from the first update, recorded through the
same observation the policy sees: the privileged :class:`~robosuite_peg.policies.ScriptedInserter` drives the
robot (it reads the true tip and hole), and each transition is stored with the **state env's** observation
(fused code + F/T for ``fusion``), action, training reward and termination, exactly as an online step would be.
Nothing privileged reaches the actor: it learns from (observation, action, reward) tuples, and the deployed
policy runs on camera + pose reading + F/T alone. This is the replay seeding of DDPGfD (Vecerik et al., 2017)
and RLPD (Ball et al., ICML 2023), here with the demonstrations kept for the whole run (the buffer never evicts
them: :attr:`SACConfig.resolved_buffer_size` makes room) and sampled uniformly with the online data.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from robosuite_peg.rl.config import SACConfig

logger = logging.getLogger(__name__)

DEMO_SEED_OFFSET = 2_000_029
"""Seed offset of the demonstration episodes (apart from the training, periodic-evaluation and ``evaluate`` seeds)."""


def _force_reading(task) -> np.ndarray:
    """The task's current noisy F/T force reading (N), what the scripted inserter's force-guided search reads."""
    return np.asarray(task._observables["ft"].obs, dtype=float)[:3]


def collect_demonstrations(config: SACConfig, encoder: str | None, episodes: int, seed: int | None = None) -> dict:
    """Run the scripted inserter for ``episodes`` episodes in the run's training env; return its transitions.

    The env is :func:`robosuite_peg.rl.envs.build_env` with ``training=True``: the same state, task condition,
    horizon, shape and training reward (scale, shaping, bonus, force penalty) as the online steps, so a stored
    demonstration step is indistinguishable from one the policy could have taken.

    Returns:
        ``{"obs", "next_obs", "actions", "rewards", "dones", "timeouts"}`` (arrays, one row per transition;
        ``dones`` is ``terminated or truncated``, ``timeouts`` marks the truncated ones, which SB3's buffer
        bootstraps), plus ``"episodes"``, ``"successes"``, ``"steps"`` and ``"wall_s"``.
    """
    from robosuite_peg.policies import ScriptedInserter
    from robosuite_peg.rl.envs import build_env

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    seed = config.seed + DEMO_SEED_OFFSET if seed is None else int(seed)
    t0 = time.perf_counter()
    env = build_env(config, encoder, training=True)
    rows: dict[str, list] = {k: [] for k in ("obs", "next_obs", "actions", "rewards", "dones", "timeouts")}
    successes = 0
    try:
        task = env.unwrapped.robosuite_env
        scripted = ScriptedInserter()
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            scripted.reset()
            while True:
                action = np.asarray(scripted(task, _force_reading(task)), dtype=np.float32)
                next_obs, reward, terminated, truncated, info = env.step(action)
                rows["obs"].append(obs)
                rows["next_obs"].append(next_obs)
                rows["actions"].append(action)
                rows["rewards"].append(reward)
                rows["dones"].append(terminated or truncated)
                rows["timeouts"].append(truncated and not terminated)
                obs = next_obs
                if terminated or truncated:
                    successes += int(bool(info.get("is_success")))
                    break
    finally:
        env.close()
    out = {k: np.asarray(v, dtype=np.float32 if k not in ("dones", "timeouts") else bool) for k, v in rows.items()}
    out.update(episodes=episodes, successes=successes, steps=len(rows["rewards"]), wall_s=round(time.perf_counter() - t0, 2))
    logger.info("demonstrations: %d scripted episodes, %d successes, %d transitions in %.0f s", episodes, successes,
                out["steps"], out["wall_s"])
    return out


def add_to_replay_buffer(replay_buffer, demos: dict) -> int:
    """Store ``demos`` (:func:`collect_demonstrations`) in an SB3 ``ReplayBuffer`` with one env, as SB3's
    ``_store_transition`` would (a truncated step keeps ``done`` for its bootstrap through ``TimeLimit.truncated``).
    Returns the number of transitions stored."""
    if replay_buffer.n_envs != 1:
        raise ValueError(f"demonstrations go into a one-env replay buffer (this one has n_envs={replay_buffer.n_envs})")
    n = int(demos["steps"])
    free = replay_buffer.buffer_size - replay_buffer.size()
    if n > free:
        raise ValueError(f"{n} demonstration transitions do not fit the replay buffer ({free} free of "
                         f"{replay_buffer.buffer_size}); raise buffer_size")
    for i in range(n):
        info = {"TimeLimit.truncated": bool(demos["timeouts"][i])}
        replay_buffer.add(demos["obs"][i][None], demos["next_obs"][i][None], demos["actions"][i][None],
                          np.array([demos["rewards"][i]], dtype=np.float32), np.array([demos["dones"][i]]), [info])
    return n
