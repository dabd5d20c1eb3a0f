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
import math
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


class BehaviourCloningTerm:
    """A Q-filtered behaviour-cloning term added to SAC's actor loss on demonstration transitions.

    ``loss = weight * mean|Q| * mean_i( [Q(s_i, a_i) > Q(s_i, pi(s_i))] * ||pi(s_i) - a_i||^2 )`` over a batch of
    the demonstrations (the replay buffer's first ``n_demo`` slots), ``pi`` the actor's mean action and ``Q`` the
    smaller of the twin critics; ``mean|Q|`` (of the batch, no gradient) makes ``weight`` independent of the
    reward's scale, as TD3+BC's normalisation does (Fujimoto & Gu, NeurIPS 2021). The filter: the actor imitates a demonstrated action only where the critic rates it above
    its own (the Q-filter of Nair et al., "Overcoming exploration in RL with demonstrations", ICRA 2018), so the
    term fades wherever the policy has learned to do better than the script. With ``q_filter=False`` every
    demonstration counts (TD3+BC's term): the ``demos-bc-anchor`` recipe, where a young critic's errors switched the
    filter off just where a cloned actor needed holding (docs/harder-worlds.md, twelfth session).

    It is installed as :meth:`install` on the model's actor optimizer: each ``step()`` first back-propagates the
    term into the gradients SB3's actor loss left, so both are one Adam step of one loss. The demonstration
    batch is drawn from a generator seeded by ``(seed, gradient steps so far)``: the same run learns the same policy,
    a resumed one included, and SB3's own draws from the global ``np.random`` are untouched.
    """

    def __init__(self, model, n_demo: int, weight: float, batch_size: int, seed: int, q_filter: bool = True):
        if n_demo < 1:
            raise ValueError(f"behaviour cloning needs demonstrations in the replay buffer (n_demo={n_demo})")
        self.model, self.n_demo, self.weight, self.q_filter = model, int(n_demo), float(weight), bool(q_filter)
        self.batch_size, self.seed = int(batch_size), int(seed)
        self.calls = int(model._n_updates)  # SB3 counts gradient steps: equal to the calls so far, after a resume too
        self.last_filter_rate = None
        """Fraction of the last batch whose demonstrated action the critic preferred (a training log value)."""

    def __call__(self) -> None:
        import torch

        model = self.model
        rng = np.random.default_rng([self.seed, self.calls])
        self.calls += 1
        idx = rng.integers(0, self.n_demo, size=self.batch_size)
        buf = model.replay_buffer
        obs = torch.as_tensor(buf.observations[idx, 0], device=model.device)
        demo_actions = torch.as_tensor(buf.actions[idx, 0], device=model.device)
        actions = model.actor(obs, deterministic=True)
        with torch.no_grad():
            q_demo = torch.min(torch.cat(model.critic(obs, demo_actions), dim=1), dim=1).values
            q_pi = torch.min(torch.cat(model.critic(obs, actions.detach()), dim=1), dim=1).values
            keep = (q_demo > q_pi).float() if self.q_filter else torch.ones_like(q_demo)
        self.last_filter_rate = float(keep.mean())
        scale = q_pi.abs().mean()
        loss = self.weight * scale * (keep * ((actions - demo_actions) ** 2).sum(dim=1)).mean()
        loss.backward()

    def install(self) -> None:
        """Wrap the actor's optimizer so that its ``step()`` adds this term's gradient first."""
        self.model.actor.optimizer = _StepHook(self.model.actor.optimizer, self)


def pretrain_actor(model, n_demo: int, steps: int, batch_size: int, seed: int, learning_rate: float = 1e-3) -> dict:
    """Fit the actor's mean action to the demonstrations (the replay buffer's first ``n_demo`` slots) by plain
    behaviour cloning: ``steps`` Adam steps of ``mean ||pi(s) - a||^2`` on batches drawn from a generator seeded
    by ``seed``, with an optimizer of its own (SB3's actor optimizer starts the online run fresh). The log-std head
    is fitted at the same time to the noise of SAC's target entropy (``exp(H / dim(A) - ln(2 pi e) / 2)``, 0.09 of
    the pre-squash unit for ``H = -dim(A)``): a fresh head samples with a std near 1, which buried the clone's
    actions in noise, so its training episodes failed (0 successes in 50, eleventh session).

    The warm start of the ``demos-bc-warm`` recipe: under ``tight`` the Q-filtered term alone leaves the policy
    1-5 mm and a few tenths of a degree off the script (docs/harder-worlds.md, tenth session), so the online run
    starts from the script's actions, seen through the policy's own state.

    Returns ``{"steps", "log_std_target", "loss_first", "loss_last", "wall_s"}`` (the cloning loss of the first and of
    the last 100 steps).
    """
    import torch

    if n_demo < 1:
        raise ValueError(f"behaviour cloning needs demonstrations in the replay buffer (n_demo={n_demo})")
    t0 = time.perf_counter()
    rng = np.random.default_rng([int(seed), 7])
    buf, actor = model.replay_buffer, model.actor
    obs_all = torch.as_tensor(buf.observations[:n_demo, 0], device=model.device)
    act_all = torch.as_tensor(buf.actions[:n_demo, 0], device=model.device)
    optimizer = torch.optim.Adam(actor.parameters(), lr=learning_rate)
    dim = act_all.shape[1]
    log_std_target = float(model.target_entropy) / dim - 0.5 * math.log(2.0 * math.pi * math.e)
    losses = []
    actor.set_training_mode(True)
    for _ in range(int(steps)):
        idx = torch.as_tensor(rng.integers(0, n_demo, size=batch_size), device=model.device)
        mean, log_std, _ = actor.get_action_dist_params(obs_all[idx])
        loss = ((torch.tanh(mean) - act_all[idx]) ** 2).sum(dim=1).mean()
        std_loss = ((log_std - log_std_target) ** 2).sum(dim=1).mean()
        optimizer.zero_grad()
        (loss + std_loss).backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    actor.set_training_mode(False)
    window = max(1, min(100, len(losses)))
    return {"steps": int(steps), "log_std_target": round(log_std_target, 4), "loss_first": round(float(np.mean(losses[:window])), 5) if losses else None,
            "loss_last": round(float(np.mean(losses[-window:])), 5) if losses else None,
            "wall_s": round(time.perf_counter() - t0, 2)}


def clone_entropy(model, n_demo: int) -> float:
    """The actor's entropy on the demonstrations (the replay buffer's first ``n_demo`` slots), nats:
    ``-mean log pi(a | s)`` of one sampled action per state, squash correction included (the action drawn from the
    run's torch generator, so a run with the same seed measures the same value).

    The target entropy of ``target_entropy="clone"``: the script's actions are often full scale, so a clone fitted
    to them sits in the tanh's saturation, and its entropy (-7.4 nats for the 4-D ``tight`` clone) lies far below
    SB3's ``-dim(A)``, and against that target the temperature winds up (1 -> 4 while the actor was held, eleventh
    session)."""
    import torch

    if n_demo < 1:
        raise ValueError(f"the clone's entropy needs demonstrations in the replay buffer (n_demo={n_demo})")
    obs = torch.as_tensor(model.replay_buffer.observations[:n_demo, 0], device=model.device)
    with torch.no_grad():
        _, logp = model.actor.action_log_prob(obs)
    return float(-logp.mean())


class ActorFreeze:
    """Hold the actor for the first ``steps`` gradient steps of the online run: its optimizer's ``step()`` does
    nothing then (SB3 zeroes the gradients before each backward pass, so nothing carries over), while the critics
    and the temperature learn as usual. The critic thus first learns the value of the pre-trained actor
    (:func:`pretrain_actor`) before its gradient moves that actor, the critic warm-up of warm-started RL.

    The temperature is left free, as measured: it winds up while the actor is held (1 -> 4 over 5 000 updates: a
    clone's saturated, squashed actions read as an entropy below the target), but holding it too changed nothing
    once the actor was freed (the same collapse of training successes, 27 / 38 -> 1 / 20; its policy 2 % with the
    search at 10K; docs/harder-worlds.md, eleventh session), so the recipe keeps the version measured on 3 seeds.
    Counted from ``model._n_updates``, so a resumed run holds exactly the steps left. Install it before the
    :class:`BehaviourCloningTerm`, which then wraps it: the term still draws its batch each update (its generator
    stays in step with the update count), and the freeze drops its gradient with SB3's."""

    def __init__(self, model, steps: int):
        self.model, self.steps = model, int(steps)
        self.calls = int(model._n_updates)

    @property
    def frozen(self) -> bool:
        return self.calls < self.steps

    def install(self) -> None:
        self.model.actor.optimizer = _StepHook(self.model.actor.optimizer, None, self)


class _StepHook:
    """An optimizer whose ``step`` first calls ``hook()``, or, with ``freeze`` (an :class:`ActorFreeze`) still
    frozen, does nothing; everything else (state_dict, param_groups) is the wrapped one's."""

    def __init__(self, optimizer, hook, freeze=None):
        self._optimizer, self._hook, self._freeze = optimizer, hook, freeze

    def step(self, closure=None):
        if self._freeze is not None:
            frozen = self._freeze.frozen
            self._freeze.calls += 1
            if frozen:
                return None
        if self._hook is not None:
            self._hook()
        return self._optimizer.step(closure)

    def __getattr__(self, name):
        return getattr(self._optimizer, name)
