"""Typed settings of SAC training (saved in ``RUN/config.json`` beside every policy)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields

from robosuite_peg.environments.peg_in_hole import TASK_KWARGS, validate_condition, validate_task_kwargs  # noqa: F401
from robosuite_peg.models.shapes import validate_shape
from robosuite_peg.rl.states import validate_state

DEVICES = ("auto", "cpu", "cuda")
_RECIPE_BASE = {"bc_weight": 0.0, "bc_q_filter": True, "bc_pretrain_steps": 0, "actor_freeze_steps": 0, "temperature_init": 1.0,
                "target_entropy": "auto"}
RECIPES = {
    "paper": {**_RECIPE_BASE, "demo_episodes": 0, "n_steps": 1},
    "demos": {**_RECIPE_BASE, "demo_episodes": 20, "n_steps": 5},
    "demos-bc": {**_RECIPE_BASE, "demo_episodes": 50, "n_steps": 5, "bc_weight": 1.0},
    "demos-bc-warm": {**_RECIPE_BASE, "demo_episodes": 100, "n_steps": 5, "bc_weight": 1.0, "bc_pretrain_steps": 5000,
                      "actor_freeze_steps": 5000},
    "demos-bc-anchor": {**_RECIPE_BASE, "demo_episodes": 100, "n_steps": 5, "bc_weight": 20.0, "bc_q_filter": False,
                        "bc_pretrain_steps": 5000, "actor_freeze_steps": 5000},
}
"""Training recipes: the fields each one sets (where the config leaves them at ``None``). ``paper``: the paper's
learner (SAC from an empty replay buffer); ``demos``: the replay buffer seeded with 20 scripted episodes (~1 250
transitions) through the policy's own state, and 5-step TD targets (README, "Reliable learning"); ``demos-bc``:
50 scripted episodes and the Q-filtered behaviour-cloning term at weight 1 on them, for ``tight``, where
``demos`` found the hole's yaw and lost it again (docs/harder-worlds.md, tenth session); ``demos-bc-warm``:
``demos-bc`` on 100 scripted episodes, with the actor first fitted to them by behaviour cloning (5 000 steps) and
then held while the critics learn its value (5 000 updates), a warm start (eleventh session); ``demos-bc-anchor``:
``demos-bc-warm`` with the cloning term at weight 20 and unfiltered, so the freed actor stays anchored to the clone
(twelfth session: SAC took ``demos-bc-warm``'s clone apart once the actor was freed)."""
RECIPE_FIELDS = ("demo_episodes", "n_steps", "bc_weight", "bc_q_filter", "bc_pretrain_steps", "actor_freeze_steps",
                 "temperature_init", "target_entropy")
"""The :class:`SACConfig` fields a recipe sets (where the config leaves them at ``None``)."""
LATER_RECIPE_FIELDS = ("bc_q_filter", "temperature_init", "target_entropy")
"""Recipe fields added after runs and studies were made: :meth:`SACConfig.to_dict` leaves them out while ``None``,
so the configs (and study hashes) written before them are unchanged."""
TARGET_ENTROPIES = ("auto", "clone")
MAX_TEMPERATURE = 100.0
MAX_PRETRAIN_STEPS = 200_000
MAX_DEMO_EPISODES = 1000
MAX_N_STEPS = 50
MAX_N_ENVS = 32
"""Most parallel training envs (one process each)."""


@dataclass(frozen=True)
class SACConfig:
    """SAC hyperparameters and the task it trains on (SB3's ``SAC`` with automatic temperature).

    The losses are SB3's (the paper's: twin soft-Q critics with a target network, a
    reparameterised Gaussian actor, and the temperature loss against ``target_entropy = -dim(A)``).
    """

    recipe: str = "demos"
    """Named training recipe (:data:`RECIPES`): ``"demos"`` (default: the replay buffer starts with the privileged
    scripted inserter's episodes recorded through the policy's own state, :mod:`robosuite_peg.rl.demos`; a deviation
    from the paper, issue 28) or ``"paper"`` (the paper's learner as before: SAC from an empty buffer, bit for bit
    the runs of earlier versions). A recipe sets the fields left at ``None`` below (``demo_episodes``, ``n_steps``, ``bc_weight``)."""
    demo_episodes: int | None = None
    """Scripted demonstration episodes put into the replay buffer before the first step (0: none; ``None``: the
    recipe's). Privileged only in training: the actor never sees what the script read."""
    n_steps: int | None = None
    """Steps of the TD target (SB3's ``NStepReplayBuffer`` when > 1; ``None``: the recipe's). The success bonus
    reaches back ``n_steps`` steps per update instead of one, so a few demonstrated successes shape the
    critic along the whole approach quickly. Runs with ``n_steps > 1`` do not overlap their updates
    (``overlap`` then falls back to the serial loop: same learning, no speed-up)."""
    bc_weight: float | None = None
    """Weight of the behaviour-cloning term on the demonstrations in the actor loss, Q-filtered unless
    ``bc_q_filter`` is off (:class:`robosuite_peg.rl.demos.BehaviourCloningTerm`; 0: off; ``None``: the recipe's).
    Needs demonstrations."""
    bc_q_filter: bool | None = None
    """Apply the cloning term only where the critic prefers the demonstrated action to the actor's (the Q-filter;
    ``None``: the recipe's, on). Off, the term clones every demonstration, as TD3+BC's does: under ``tight`` the
    critic's errors switched the filter off where the clone needed holding (docs/harder-worlds.md, twelfth session)."""
    bc_pretrain_steps: int | None = None
    """Gradient steps of plain behaviour cloning that fit the new actor's mean action to the demonstrations before
    the first online step (:func:`robosuite_peg.rl.demos.pretrain_actor`; 0: none; ``None``: the recipe's). Needs
    demonstrations."""
    actor_freeze_steps: int | None = None
    """Online gradient steps during which only the critics (and the temperature) learn and the actor is held, so
    that a pre-trained actor meets a critic that has learned its value before the critic's gradient moves it
    (:class:`robosuite_peg.rl.demos.ActorFreeze`; 0: none; ``None``: the recipe's)."""
    temperature_init: float | None = None
    """SAC's temperature (entropy coefficient) at the first update, learned from there (SB3's ``ent_coef="auto_X"``;
    ``None``: the recipe's, 1.0, SB3's default). The scaled reward is ~0.5 a step, while a cloned actor's actions
    (the script's, often full scale) have a squashed log-density of +7 to +20 a step, so at 1 the entropy term is
    the larger part of the actor's loss. Started at 0.01 it did not keep the ``tight`` clone, though: the same
    collapse once the actor was freed (docs/harder-worlds.md, twelfth session)."""
    target_entropy: str | float | None = None
    """The temperature's target entropy: ``"auto"`` (``-dim(A)``, SB3's and the paper's), ``"clone"`` (the cloned
    actor's own entropy on the demonstrations, measured after ``bc_pretrain_steps``, so the temperature does not
    wind up against a target the saturated clone cannot reach), or a number (nats); ``None``: the recipe's. With
    ``temperature_init=0.01`` it, too, left the ``tight`` clone's collapse as it was (twelfth session)."""
    state: str = "fusion"
    """Policy input, a registered state (:data:`robosuite_peg.rl.states.STATES`): ``fusion`` (134-d, paper),
    ``fusion_no_ft``, ``vision_ft``, ``privileged`` or ``pose_ft`` (12-d baselines), ``fusion_hole`` (137-d: fusion plus
    the encoder's hole estimate relative to the tip), ``fusion_hole_yaw`` (138-d: and the hole's yaw, for ``tight``)
    and their ``_no_ft`` ablations."""
    shape: str = "square"
    """Peg shape trained on (paper: square)."""
    condition: str = "paper"
    """Task condition trained (and by default evaluated) under: a key of
    :data:`robosuite_peg.environments.conditions.CONDITIONS` (``tight`` has the 4-D action ``[dx, dy, dz, dyaw]``, so the policy's action space is 4-D)."""
    task_kwargs: dict = field(default_factory=dict)
    """Explicit task kwargs on top of the condition (names in :data:`TASK_KWARGS`, JSON values),
    e.g. ``{"clearance": 0.001}``."""
    allow_condition_mismatch: bool = False
    """Train the fused state on an encoder whose dataset was collected under another condition
    (refused otherwise: the code would describe scenes it never saw)."""
    total_steps: int = 30_000
    """Environment steps in total (10 Hz policy steps, summed over ``n_envs``)."""
    learning_rate: float = 3e-4
    """Adam learning rate of actor, critics and temperature."""
    buffer_size: int | None = None
    """Replay buffer capacity; ``None``: ``total_steps`` (nothing is ever evicted)."""
    learning_starts: int = 1_000
    """Uniform random steps before learning starts."""
    batch_size: int = 256
    """Transitions per gradient step."""
    tau: float = 0.005
    """Polyak factor of the target critics."""
    gamma: float = 0.98
    """Discount (an effective horizon of ~50 steps against the 200-step episode limit)."""
    train_freq: int = 1
    """Environment steps (per env) between updates. A learning-dynamics option: the update-to-data ratio
    is ``gradient_steps / (train_freq * n_envs)`` (default 1, the paper's one update per env step)."""
    gradient_steps: int = 1
    """Gradient steps per update (see ``train_freq``). The gradient step is the largest share of a fused-state
    training step on a CPU (``benchmarks/sac_speed.py``): a ratio below 1 trades learning per env step for speed."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layers of the actor and each critic."""
    reward_scale: float = 0.01
    """The paper's reward (-260 .. +80 per step) times this is what SAC learns from."""
    success_bonus: float | None = None
    """Added (after scaling) on the step that succeeds. ``None``: ``2 * reward_scale * 80 / (1 - gamma)``,
    twice the discounted value of staying in the hole at the best reward forever. Success ends the
    episode, so without such a bonus, hovering in the hole (pushing > 2 N) pays more than succeeding;
    with a bonus of only 1x that value a privileged-state policy learned to hover (ties are not enough)."""
    lateral_shaping: float = 2.0
    """Weight ``w`` (per mm) of a potential-based shaping term ``gamma * phi(s') - phi(s)`` with
    ``phi = -w * (tip's lateral distance from the hole axis, mm)`` and ``phi = 0`` at termination (times
    ``reward_scale``). Near the entry the paper's ``-d`` barely changes with lateral error (``d`` is
    dominated by the 30 mm depth to the target), so centring the peg gets almost no signal; potential-based
    shaping restores it without changing the optimal policy (Ng, Harada & Russell, ICML 1999). 0: off."""
    yaw_shaping: float = 0.0
    """Weight ``w`` (per degree) of the same potential-based term for the peg's yaw error, ``phi -= w * |yaw error|``
    (the smallest turn that aligns the peg with the hole, modulo the shape's symmetry; true values, training
    only). Where the hole turns (``tight``, 4-D action) the paper's reward does not change with the yaw until the
    peg is in, and a square peg at 0.2 mm clearance goes in only within ~0.3-0.6 deg (docs/harder-worlds.md):
    without it the yaw is learned from successes alone. 0: off (the paper's reward)."""
    force_penalty_weight: float = 0.0
    """Weight ``w`` (per N, in the scaled reward's units) of a FORGE-style contact-force penalty
    ``w * relu(F - force_penalty_threshold_n)`` subtracted from the training reward after scaling
    (Noseworthy et al., "FORGE", 2024), with ``F`` the step's largest single-substep force
    (``info["peak_force_n"]``): impacts last a few 2 ms substeps, so the step mean dilutes them and the
    end-of-step sample misses them, while the peak is what trips a real robot's force limit or overloads
    its wrist sensor. Scale: the scaled paper reward is -2.6 .. +0.8 per step, so ``w = 0.01`` charges
    a 100 N spike above the threshold as much as the best step earns. 0 (default): off, the paper's reward."""
    force_penalty_threshold_n: float = 20.0
    """Force ``F_thr`` (N) below which the penalty is zero: above the ~2-10 N of a compliant insertion,
    below the 50 N minimum tool-force limit of a UR controller."""
    horizon: int = 200
    """Steps per episode at most (paper: 200)."""
    sensor_noise: str | None = "default"
    """``"default"`` (the condition's sensor noise) or ``None`` (no noise)."""
    seed: int = 0
    """Seed of the networks, the exploration and the episodes."""
    device: str = "auto"
    """Torch device of SAC and of the fusion encoder: ``auto``, ``cpu`` or ``cuda``."""
    n_envs: int = 1
    """Parallel training envs (``> 1``: SB3's ``SubprocVecEnv``, one process per env; at most
    :data:`MAX_N_ENVS`). A learning-dynamics option, not a speed one: each vec step collects ``n_envs``
    transitions and runs ``gradient_steps`` updates, so the update-to-data ratio is ``gradient_steps / n_envs``
    (raise ``gradient_steps`` with it to keep the default's 1 update per transition)."""
    overlap: bool = False
    """Speed only, same learning: run each gradient step while the env steps in a subprocess
    (:mod:`robosuite_peg.rl.overlap`; the update whose batch needs the transition being collected waits
    for it), so the replay buffer, the updates and the policy equal the serial loop's step for step.
    The env (render and fusion encoder included) then runs in its own process beside the learner: worth it
    with a free core for it (1.3-1.9x on two idle cores), not where other runs hold the cores (two runs on
    two cores, both overlapped: 1.06-1.25x slower than serial, ``benchmarks`` in the README)."""
    spin_wait: bool | None = None
    """Speed only: with ``overlap`` or ``n_envs > 1``, busy-wait on the pipes between the learner and the env
    processes instead of blocking (:class:`robosuite_peg.rl.overlap.SpinConnection`; on a virtual machine a
    blocked process loses its core, and the next env step ran 1.5-2x slower). ``None``: where there is a
    CPU for each of those processes, and only while the machine's load average leaves room (a run sharing
    the cores with other jobs blocks instead of taking their time); ``True``: always; ``False``: never."""
    eval_freq: int = 5_000
    """Steps between SB3 ``EvalCallback`` evaluations (0: none)."""
    eval_episodes: int = 5
    """Episodes per periodic evaluation (their seeds apart from the training episodes' and from the
    ``evaluate`` command's)."""
    eval_deterministic: bool = True
    """Periodic evaluations act with the policy's mean action (SB3's default); ``False``: with sampled
    actions, as in training, so the best checkpoint (``best/``) is chosen by how it does with sampled actions
    (for runs reported with ``evaluate --stochastic``: under ``uncertain`` the policy's noise is part of the
    search for the last millimetre, and mean actions can freeze into fixed points or 2-cycles)."""
    checkpoint_freq: int = 5_000
    """Steps between checkpoints (model + replay buffer) that ``resume`` continues from (0: none)."""
    save_replay_buffer: bool = True
    """Keep the replay buffer with each checkpoint (resume then continues exactly)."""
    torch_threads: int = 1
    """Torch CPU threads per process (SB3's small MLPs gain ~20 % at best from a second one)."""

    def __post_init__(self):
        self._validate_recipe_fields()
        validate_state(self.state)
        try:
            validate_shape(self.shape)
        except ValueError as exc:
            raise ValueError(f"shape={self.shape!r}: {exc}") from None
        for name in ("total_steps", "batch_size", "train_freq", "gradient_steps", "horizon", "n_envs", "eval_episodes",
                     "torch_threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r} must be an integer >= 1")
        for name in ("learning_starts", "eval_freq", "checkpoint_freq"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}={value!r} must be an integer >= 0")
        if self.n_envs > MAX_N_ENVS:
            raise ValueError(f"n_envs={self.n_envs} must lie in [1, {MAX_N_ENVS}] (one process per env)")
        if self.resolved_demo_episodes and self.n_envs != 1:
            raise ValueError(f"demo_episodes={self.resolved_demo_episodes} (recipe {self.recipe!r}) needs n_envs=1, not "
                             f"{self.n_envs}; pass demo_episodes=0 or recipe='paper' for parallel envs")
        for name in ("overlap", "eval_deterministic"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} must be True or False")
        if self.spin_wait is not None and not isinstance(self.spin_wait, bool):
            raise ValueError(f"spin_wait={self.spin_wait!r} must be True, False or None (when there is a core per process)")
        if self.horizon > 1000:
            raise ValueError(f"horizon={self.horizon} must lie in [1, 1000] steps")
        if self.buffer_size is not None and (not isinstance(self.buffer_size, int) or self.buffer_size < self.batch_size):
            raise ValueError(f"buffer_size={self.buffer_size!r} must be None or an integer >= batch_size ({self.batch_size})")
        for name, lo, hi in (("learning_rate", 0.0, 1.0), ("tau", 0.0, 1.0), ("gamma", 0.0, 1.0), ("reward_scale", 0.0, 1e3)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo < value <= hi) or (name == "gamma" and value >= 1):
                raise ValueError(f"{name}={value!r} must lie in ({lo}, {hi}{')' if name == 'gamma' else ']'}")
        for name in ("lateral_shaping", "yaw_shaping"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r} must be a finite number >= 0 (valid range [0, inf))")
        for name in ("force_penalty_weight", "force_penalty_threshold_n"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r} must be a finite number >= 0 (valid range [0, inf))")
        if self.success_bonus is not None and not (math.isfinite(self.success_bonus) and self.success_bonus >= 0):
            raise ValueError(f"success_bonus={self.success_bonus!r} must be None or finite and >= 0")
        if not self.net_arch or any(not isinstance(n, int) or n < 1 for n in self.net_arch):
            raise ValueError(f"net_arch={self.net_arch!r} must be a non-empty tuple of layer widths >= 1")
        if self.device not in DEVICES:
            raise ValueError(f"device={self.device!r}; valid devices are {list(DEVICES)}")
        if self.sensor_noise not in ("default", None):
            raise ValueError(f"sensor_noise={self.sensor_noise!r}; valid values are ['default', None]")
        validate_task_kwargs(self.task_kwargs, self.condition)
        if not isinstance(self.allow_condition_mismatch, bool):
            raise ValueError(f"allow_condition_mismatch={self.allow_condition_mismatch!r} must be True or False")

    def task_env_kwargs(self) -> dict:
        """The task kwargs of this run's envs: condition, explicit task kwargs, and noise off if asked."""
        return {"condition": self.condition, **self.task_kwargs, **({"sensor_noise": None} if self.sensor_noise is None else {})}

    def _validate_recipe_fields(self) -> None:
        """The recipe and the fields it sets: each in its range, and the ones that need demonstrations have them."""
        if self.recipe not in RECIPES:
            raise ValueError(f"recipe={self.recipe!r}; valid recipes are {sorted(RECIPES)}")
        for name, lo, hi in (("demo_episodes", 0, MAX_DEMO_EPISODES), ("n_steps", 1, MAX_N_STEPS),
                             ("bc_pretrain_steps", 0, MAX_PRETRAIN_STEPS), ("actor_freeze_steps", 0, MAX_PRETRAIN_STEPS)):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi):
                raise ValueError(f"{name}={value!r} must be None or an integer in [{lo}, {hi}]")
        if self.bc_weight is not None and (isinstance(self.bc_weight, bool) or not isinstance(self.bc_weight, (int, float))
                                           or not (math.isfinite(self.bc_weight) and self.bc_weight >= 0)):
            raise ValueError(f"bc_weight={self.bc_weight!r} must be None or a finite number >= 0 (valid range [0, inf))")
        if self.bc_q_filter is not None and not isinstance(self.bc_q_filter, bool):
            raise ValueError(f"bc_q_filter={self.bc_q_filter!r} must be None, True or False")
        temperature = self.temperature_init
        if temperature is not None and (isinstance(temperature, bool) or not isinstance(temperature, (int, float))
                                        or not (math.isfinite(temperature) and 0 < temperature <= MAX_TEMPERATURE)):
            raise ValueError(f"temperature_init={temperature!r} must be None or a number in (0, {MAX_TEMPERATURE:g}]")
        target = self.target_entropy
        if target is not None and not (target in TARGET_ENTROPIES or (isinstance(target, (int, float)) and not isinstance(target, bool)
                                                                      and math.isfinite(target))):
            raise ValueError(f"target_entropy={target!r} must be None, one of {list(TARGET_ENTROPIES)} or a finite number (nats)")
        if self.resolved_target_entropy == "clone" and not self.resolved_bc_pretrain_steps:
            raise ValueError("target_entropy='clone' needs a cloned actor (bc_pretrain_steps >= 1; "
                             f"recipe {self.recipe!r} has {self.resolved_bc_pretrain_steps})")
        if self.resolved_bc_pretrain_steps and not self.resolved_demo_episodes:
            raise ValueError(f"bc_pretrain_steps={self.resolved_bc_pretrain_steps} needs demonstrations (demo_episodes >= 1; "
                             f"recipe {self.recipe!r} has {self.resolved_demo_episodes})")
        if self.resolved_bc_weight and not self.resolved_demo_episodes:
            raise ValueError(f"bc_weight={self.resolved_bc_weight} needs demonstrations (demo_episodes >= 1; recipe {self.recipe!r} has "
                             f"{self.resolved_demo_episodes})")

    def _recipe_value(self, name: str):
        """A recipe field of this run: the config's own value, or, where it is ``None``, the recipe's."""
        value = getattr(self, name)
        return RECIPES[self.recipe][name] if value is None else value

    @property
    def resolved_demo_episodes(self) -> int:
        """Demonstration episodes of this run: ``demo_episodes``, or the recipe's."""
        return self._recipe_value("demo_episodes")

    @property
    def resolved_n_steps(self) -> int:
        """TD-target steps of this run: ``n_steps``, or the recipe's."""
        return self._recipe_value("n_steps")

    @property
    def resolved_bc_weight(self) -> float:
        """Behaviour-cloning weight of this run: ``bc_weight``, or the recipe's."""
        return float(self._recipe_value("bc_weight"))

    @property
    def resolved_bc_q_filter(self) -> bool:
        """Whether this run's cloning term is Q-filtered: ``bc_q_filter``, or the recipe's."""
        return bool(self._recipe_value("bc_q_filter"))

    @property
    def resolved_bc_pretrain_steps(self) -> int:
        """Behaviour-cloning steps before the online run: ``bc_pretrain_steps``, or the recipe's."""
        return self._recipe_value("bc_pretrain_steps")

    @property
    def resolved_actor_freeze_steps(self) -> int:
        """Online gradient steps with the actor held: ``actor_freeze_steps``, or the recipe's."""
        return self._recipe_value("actor_freeze_steps")

    @property
    def resolved_temperature_init(self) -> float:
        """SAC's first temperature in this run: ``temperature_init``, or the recipe's."""
        return float(self._recipe_value("temperature_init"))

    @property
    def resolved_target_entropy(self) -> str | float:
        """The temperature's target in this run: ``target_entropy``, or the recipe's (``"auto"``, ``"clone"`` or nats)."""
        value = self._recipe_value("target_entropy")
        return value if isinstance(value, str) else float(value)

    @property
    def resolved_buffer_size(self) -> int:
        """Replay capacity: ``buffer_size``, or room for every online step and every demonstration step."""
        if self.buffer_size is not None:
            return self.buffer_size
        return self.total_steps + self.resolved_demo_episodes * self.horizon

    @property
    def resolved_success_bonus(self) -> float:
        if self.success_bonus is not None:
            return self.success_bonus
        return SUCCESS_BONUS_MARGIN * self.reward_scale * BEST_STEP_REWARD / (1.0 - self.gamma)

    def to_dict(self) -> dict:
        d = {**asdict(self), "net_arch": list(self.net_arch)}
        for name in LATER_RECIPE_FIELDS:
            if d[name] is None:
                del d[name]  # the recipe's: configs and study hashes from before the field are unchanged
        return d

    def __hash__(self) -> int:  # task_kwargs is a dict: hash the JSON form
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    @classmethod
    def from_dict(cls, data: dict) -> SACConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"SAC config has unknown keys {sorted(unknown)}; valid keys are {sorted(known)}")
        data = dict(data)
        # Runs written before recipes existed trained the paper's way (their config has no "recipe").
        data.setdefault("recipe", "paper")
        if "net_arch" in data:
            data["net_arch"] = tuple(data["net_arch"])
        return cls(**data)


SUCCESS_BONUS_MARGIN = 2.0
"""The default success bonus is this many times the discounted value of hovering at the best reward."""
BEST_STEP_REWARD = 80.0
"""Upper bound of the paper's per-step reward for the default geometry and ``v = 1`` (tip at the hole's
bottom: ``-(50 - 30) + 2 * 50``)."""
