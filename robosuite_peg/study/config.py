"""The study's settings: the robustness probes, :class:`StudyConfig`, the presets and their layering."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from robosuite_peg.environments.randomization import DEFAULT_RANDOMIZATION
from robosuite_peg.exploration import CollectConfig
from robosuite_peg.fusion import TrainConfig
from robosuite_peg.rl.config import RECIPE_FIELDS, SACConfig, validate_condition, validate_task_kwargs
from robosuite_peg.rl.evaluate import PAPER_SCENARIOS, validate_scenarios
from robosuite_peg.rl.states import ENCODER_KINDS, get_state, validate_state
from robosuite_peg.rl.stats import N_BOOTSTRAP

REFERENCE_STATE = "fusion"
"""The state every other state is compared against (the paper's)."""


# ---------------------------------------------------------------------------------------- probes


@dataclass(frozen=True)
class Probe:
    """A robustness probe: evaluation episodes under changed settings the policy was not trained on.

    The settings apply on top of the trial's condition: ``task_kwargs`` (explicit task kwargs, e.g.
    ``clearance``), ``ft_noise_factor`` (the condition's F/T noise std times this; RGB and depth noise as
    the condition's), ``hole_offset_m`` (every episode's hole at this ``(dx, dy)`` from the nominal hole),
    ``camera_bias`` (``(shift_m, rotvec_rad)``, world-frame 3-vectors: the camera bumped by this, on top of the
    condition's own ``randomization``; :mod:`robosuite_peg.environments.randomization`).
    """

    name: str
    description: str
    task_kwargs: dict = field(default_factory=dict)
    ft_noise_factor: float | None = None
    hole_offset_m: tuple[float, float] | None = None
    camera_bias: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def settings(self, condition: str) -> tuple[dict, dict]:
        """``(task_kwargs, probe)`` of :func:`robosuite_peg.rl.evaluate.evaluate` under ``condition``."""
        probe: dict = {}
        if self.hole_offset_m is not None:
            probe["hole_offset_m"] = [float(v) for v in self.hole_offset_m]
        if self.ft_noise_factor is not None:
            from robosuite_peg.environments.peg_in_hole import CONDITIONS
            from robosuite_peg.sensors import SensorNoise

            noise = SensorNoise.from_spec(CONDITIONS[condition]["sensor_noise"])
            probe["sensor_noise"] = {"rgb": noise.rgb, "depth": noise.depth,
                                     "ft": [self.ft_noise_factor * noise.ft[0], self.ft_noise_factor * noise.ft[1]]}
        kwargs = dict(self.task_kwargs)
        if self.camera_bias is not None:
            from robosuite_peg.environments.peg_in_hole import CONDITIONS

            shift, rotvec = self.camera_bias
            kwargs["randomization"] = {**(CONDITIONS[condition]["randomization"] or {}),
                                       "camera_bias_m": [float(v) for v in shift],
                                       "camera_bias_rad": [float(v) for v in rotvec]}
        return kwargs, probe


PROBES: dict[str, Probe] = {}
"""The robustness probes by name (:func:`register_probe` adds one)."""


def register_probe(probe: Probe, overwrite: bool = False) -> Probe:
    if probe.name in PROBES and not overwrite:
        raise ValueError(f"probe {probe.name!r} is already registered (pass overwrite=True to replace it)")
    PROBES[probe.name] = probe
    return probe


for _p in (
    Probe("hole_5mm", "hole moved +5 mm in x (held out under paper)", hole_offset_m=(0.005, 0.0)),
    Probe("hole_15mm", "hole moved +15 mm in x", hole_offset_m=(0.015, 0.0)),
    Probe("hole_10mm_diag", "hole moved 10 mm diagonally (+7.07, +7.07 mm)", hole_offset_m=(0.00707, 0.00707)),
    Probe("hole_30mm", "hole moved +30 mm in x (beyond the uncertain condition's +-20 mm)", hole_offset_m=(0.030, 0.0)),
    Probe("clearance_2mm", "clearance 2 mm", task_kwargs={"clearance": 0.002}),
    Probe("clearance_1mm", "clearance 1 mm", task_kwargs={"clearance": 0.001}),
    Probe("clearance_0.5mm", "clearance 0.5 mm", task_kwargs={"clearance": 0.0005}),
    Probe("clearance_0.2mm", "clearance 0.2 mm", task_kwargs={"clearance": 0.0002}),
    Probe("friction_low", "sliding friction 0.1-0.2 (training 0.3-0.9)", task_kwargs={"friction_range": [0.1, 0.2]}),
    Probe("friction_high", "sliding friction 1.2-1.5 (training 0.3-0.9)", task_kwargs={"friction_range": [1.2, 1.5]}),
    Probe("ft_noise_x4", "F/T noise std x 4", ft_noise_factor=4.0),
    Probe("far_start", "starts 100-110 mm off in x, y and 120-200 mm above the entry (training 60-100 mm)",
          task_kwargs={"initial_offset_range": {"xy": [0.100, 0.110], "z": [0.120, 0.200]}}),
    # A camera that was bumped (issue 29): 5 mm sideways (world y) and/or 1 deg about world z, on top of the
    # condition's own jitter; and the randomized condition's spread for a policy trained without it.
    Probe("camera_5mm", "camera moved 5 mm sideways (world y)", camera_bias=((0.0, 0.005, 0.0), (0.0, 0.0, 0.0))),
    Probe("camera_1deg", "camera turned 1 deg about world z", camera_bias=((0.0, 0.0, 0.0), (0.0, 0.0, math.radians(1.0)))),
    Probe("camera_5mm_1deg", "camera moved 5 mm sideways and turned 1 deg",
          camera_bias=((0.0, 0.005, 0.0), (0.0, 0.0, math.radians(1.0)))),
    Probe("randomized", "the randomized condition's camera, lighting and dynamics spread",
          task_kwargs={"randomization": dict(DEFAULT_RANDOMIZATION)}),
):
    register_probe(_p)


def validate_probe(name: str) -> str:
    if name not in PROBES:
        raise ValueError(f"probe={name!r}; valid probes are {list(PROBES)}")
    return name


# ---------------------------------------------------------------------------------------- config


@dataclass(frozen=True)
class StudyConfig:
    """Every setting of a study (saved in ``study_state.json`` and ``study.json``; a directory belongs to one)."""

    name: str
    """The preset's name."""
    description: str
    collect: CollectConfig
    """Dataset of each condition (its ``condition`` is set per condition)."""
    fusion: TrainConfig
    """Training of each encoder (the encoder kind sets ``use_pose``)."""
    sac: SACConfig
    """SAC of every trial (``state``, ``seed`` and ``condition`` are set per trial: equal budgets for all states)."""
    conditions: tuple[str, ...] = ("paper", "uncertain")
    states: tuple[str, ...] = ("fusion", "pose_ft", "privileged")
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds of each state (>= 1; the issue asks for >= 3)."""
    scenarios: tuple[str, ...] = ("random",)
    """The paper's protocol scenarios evaluated per trial; the first is the headline success rate."""
    eval_episodes: int = 50
    """Episodes per scenario and seed (paper: 50)."""
    probes: tuple[str, ...] = tuple(PROBES)
    probe_episodes: int = 50
    """Episodes per probe and seed (random starts on the training shape)."""
    eval_seed: int = 0
    """Seed of the evaluation episodes: the same episodes for every state and training seed (paired)."""
    task_kwargs: dict = field(default_factory=dict)
    """Explicit task kwargs of every trial, on top of each condition's (training, the protocol and the probes;
    a probe's own kwargs win on a clash), e.g. the controller's anti-windup leash ``{"reference_lead_m": 0.01}``.
    The datasets and encoders keep the conditions' defaults. ``{}`` (default): the conditions as defined."""
    checkpoint: str = "final"
    """The model each trial evaluates: ``"final"`` (the policy after the last step) or ``"best"`` (the periodic
    evaluation with the highest success rate, ties broken by reward; needs ``sac.eval_freq`` > 0). Why
    ``"best"``: 30K-step SAC runs under a moving hole peaked and then collapsed (README, Ablation study)."""
    stochastic: bool = False
    """Every trial's evaluations sample the policy's actions as in training (:attr:`robosuite_peg.rl.agents.PolicySpec.stochastic`,
    seeded per episode, so paired) instead of acting with the mean action. Under ``tight`` a cloned actor's own noise
    is part of its finish: its sampled training episodes succeeded far more often than its mean action (eleventh
    session)."""
    search: dict | None = None
    """The touch search (:class:`robosuite_peg.policies.TouchSearch`) around every trial's policy in its
    evaluations (the protocol and the probes; training is unchanged): ``{}`` for its defaults, or
    :class:`~robosuite_peg.policies.SearchConfig` fields (stored with every field filled in); ``None`` (default):
    the policy alone."""
    workers: int = 2
    """Trials (and shards) run at once on the local engine."""
    n_boot: int = N_BOOTSTRAP
    stats_seed: int = 0
    """Seed of the bootstrap."""

    def __post_init__(self):
        for name in ("conditions", "states", "seeds", "scenarios"):
            value = getattr(self, name)
            if not isinstance(value, tuple) or not value:
                raise ValueError(f"study {name}={value!r} must be a non-empty list")
            if len(set(value)) != len(value):
                raise ValueError(f"study {name}={list(value)} repeats a value")
        for c in self.conditions:
            validate_condition(c)
        for s in self.states:
            validate_state(s)
        for s in self.states:
            if get_state(s).needs_hole_head:
                fixed = [c for c in self.conditions if encoder_config(self.fusion, c).hole_weight <= 0]
                if fixed:
                    why = ("fusion.hole_weight is 0" if self.fusion.hole_weight <= 0
                           else f"the hole of condition(s) {fixed} does not move (no hole to learn)")
                    raise ValueError(f"study state {s!r} needs encoders trained with the auxiliary hole loss, but {why}; "
                                     "set fusion.hole_weight=1 and only conditions whose hole moves "
                                     "(uncertain, tight, moving_hole), or drop the state")
        for s in self.seeds:
            if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                raise ValueError(f"study seeds={list(self.seeds)}: each seed must be an integer >= 0")
        validate_scenarios(self.scenarios)
        if not isinstance(self.probes, tuple) or len(set(self.probes)) != len(self.probes):
            raise ValueError(f"study probes={self.probes!r} must be a list without repeats")
        for p in self.probes:
            validate_probe(p)
        if not isinstance(self.task_kwargs, dict):
            raise ValueError(f"study task_kwargs={self.task_kwargs!r} must be a mapping of task kwargs")
        for c in self.conditions:
            validate_task_kwargs(self.task_kwargs, c)
        if self.checkpoint not in ("final", "best"):
            raise ValueError(f"study checkpoint={self.checkpoint!r}; valid checkpoints are ['final', 'best']")
        if self.checkpoint == "best" and self.sac.eval_freq <= 0:
            raise ValueError(f"study checkpoint='best' needs periodic evaluations to choose from: sac.eval_freq="
                             f"{self.sac.eval_freq} must be > 0")
        if not isinstance(self.stochastic, bool):
            raise ValueError(f"study stochastic={self.stochastic!r} must be true or false")
        if self.search is not None:
            from robosuite_peg.policies import SearchConfig

            # Every field, so the config hash pins the search's settings (a later default does not change a study).
            object.__setattr__(self, "search", SearchConfig.from_dict(self.search).to_dict())
        for name in ("eval_episodes", "probe_episodes", "workers", "n_boot"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"study {name}={value!r} must be an integer >= 1")

    @property
    def reference(self) -> str:
        """The state compared against every other: ``fusion`` if studied, else the first state."""
        return REFERENCE_STATE if REFERENCE_STATE in self.states else self.states[0]

    def encoder_kinds(self) -> tuple[str, ...]:
        return tuple(k for k in ENCODER_KINDS if any(get_state(s).encoder == k for s in self.states))

    def sac_config(self, condition: str, state: str, seed: int) -> SACConfig:
        return replace(self.sac, state=state, seed=seed, condition=condition, task_kwargs=dict(self.task_kwargs))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sac"], d["fusion"] = self.sac.to_dict(), self.fusion.to_dict()
        if not d["task_kwargs"]:
            del d["task_kwargs"]  # the default: studies from before the field keep their config hash (and resume)
        if d["search"] is None:
            del d["search"]  # likewise
        if not d["stochastic"]:
            del d["stochastic"]  # likewise
        if d["sac"]["recipe"] == "paper" and all(d["sac"].get(k) is None for k in RECIPE_FIELDS):
            # How every study before recipes trained: those keep their hash (resume with --recipe paper).
            for k in ("recipe", *RECIPE_FIELDS):
                d["sac"].pop(k, None)
        return json.loads(json.dumps(d))

    def trials(self) -> list[tuple[str, str, int]]:
        return [(c, s, seed) for c in self.conditions for s in self.states for seed in self.seeds]


def encoder_config(config: TrainConfig, condition: str) -> TrainConfig:
    """The fusion settings for ``condition``'s encoders: ``fusion.hole_weight`` (the auxiliary hole loss) applies
    only where the condition's hole moves; under a fixed hole (``paper``, ``tight_fit``) it is 0, and the head's
    target and fit (``hole_target``, ``hole_fit``) are their defaults (there is no head)."""
    from robosuite_peg.environments.peg_in_hole import resolve_condition

    if config.hole_weight > 0 and resolve_condition(condition)["hole_pose_range"] is None:
        return replace(config, hole_weight=0.0, hole_target="hole", hole_fit="sgd")
    return config


# 30K steps: at 10K (50 episodes) the fused-state policy had no success at all under ``paper`` (0/10 for each of
# seeds 0 and 1, no training success; measured 2026-12-15), and the pipeline's 40K-step fused run had its first
# success at episode 73. At this budget the quick study exceeds 2 h on 2 cores at today's SAC rate (--estimate).
_QUICK_SAC = SACConfig(total_steps=30_000, learning_starts=1_000, eval_freq=5_000, eval_episodes=5, checkpoint_freq=5_000)
PRESETS: dict[str, StudyConfig] = {
    "smoke": StudyConfig(
        name="smoke", description="a few minutes: every stage once at toy sizes (timings for the estimates)",
        collect=CollectConfig(samples=200, seed=0, shard_size=100, episode_steps=20),
        fusion=TrainConfig(epochs=1, batch_size=16, seed=0),
        sac=SACConfig(total_steps=300, learning_starts=100, batch_size=64, eval_freq=0, checkpoint_freq=0),
        seeds=(0, 1), eval_episodes=2, probes=("hole_15mm", "ft_noise_x4"), probe_episodes=2, workers=2,
    ),
    "quick": StudyConfig(
        name="quick", description="fusion, pose_ft and privileged x 3 seeds x paper and uncertain, 30K SAC steps "
                                  "each; several hours on a 2-core CPU (see the printed estimate)",
        collect=CollectConfig(samples=1_500, seed=0, shard_size=250),
        fusion=TrainConfig(epochs=5, batch_size=32, seed=0),
        sac=_QUICK_SAC,
        eval_episodes=10, probes=("hole_5mm", "hole_15mm", "clearance_1mm", "clearance_0.2mm", "ft_noise_x4", "far_start"),
        probe_episodes=4, workers=2, checkpoint="best",
    ),
    # The reliability measurements of the `demos` recipe (README "Reliable learning"): the settings of
    # benchmarks/learning_reliability.py's runs, as studies (same trial code, run_trial; eval_seed 777).
    "reliable-paper": StudyConfig(
        name="reliable-paper", description="the paper's task: the fused state x 5 seeds, demos recipe, 20K SAC steps, "
                                           "the paper's protocol with 50 episodes per scenario; ~2 h on 2 cores",
        collect=CollectConfig(samples=3_000, seed=0, shard_size=500),
        fusion=TrainConfig(epochs=10, batch_size=32, seed=0),
        sac=SACConfig(total_steps=20_000, eval_freq=5_000, eval_episodes=5, checkpoint_freq=5_000),
        conditions=("paper",), states=("fusion",), seeds=(0, 1, 2, 3, 4),
        scenarios=("random", *(s for s in PAPER_SCENARIOS if s != "random")), eval_episodes=50, probes=(),
        eval_seed=777, workers=2,
    ),
    "reliable-uncertain": StudyConfig(
        name="reliable-uncertain", description="uncertain: fusion_hole (the camera's hole estimate) against pose_ft x 3 "
                                               "seeds, demos recipe, 40K SAC steps, 50 random-start episodes",
        # 10-step episodes: the hole loss needs many holes (1 238 here; 50-step episodes gave 150 and a head that
        # learned them: docs/reliable-learning.md, fourth session).
        collect=CollectConfig(samples=12_000, seed=1, shard_size=500, episode_steps=10),
        # hole loss weight 5: the estimate inside the 1.25 mm capture radius on 78 % of steps (48 % at 1) and the
        # final policies 48 / 72 % at 20K on seeds 0 / 1 (18 / 32 % at 1); 40K beats 20K on every seed.
        fusion=TrainConfig(epochs=10, batch_size=32, seed=0, hole_weight=5.0),
        sac=SACConfig(total_steps=40_000, eval_freq=5_000, eval_episodes=5, checkpoint_freq=5_000),
        conditions=("uncertain",), states=("fusion_hole", "pose_ft"), seeds=(0, 1, 2), scenarios=("random",),
        eval_episodes=50, probes=(), eval_seed=777, workers=2,
        # The controller's 10 mm anti-windup leash, in training, the demonstrations and every evaluation: without it
        # a peg pressed on the block top beside the hole winds its reference 25-55 mm down and friction holds it
        # there (the contact failures; docs/reliable-learning.md, sixth session).
        task_kwargs={"reference_lead_m": 0.01},
    ),
    "full": StudyConfig(
        name="full", description="every state, 5 seeds, the paper's budgets and 50 episodes: for a cluster or a GPU",
        collect=CollectConfig(samples=110_000, seed=0, shard_size=1_000),
        fusion=TrainConfig(epochs=30, batch_size=64, seed=0, patience=5),
        sac=SACConfig(total_steps=100_000, eval_freq=0, checkpoint_freq=10_000),
        states=("fusion", "fusion_no_ft", "vision_ft", "pose_ft", "privileged"), seeds=(0, 1, 2, 3, 4),
        scenarios=("random", *(s for s in PAPER_SCENARIOS if s != "random")), eval_episodes=50,
        probes=tuple(PROBES), probe_episodes=50, workers=4,
    ),
}


# Issue 29, zero-shot shapes: the square-trained fused policy on the paper's shapes and on polygons it never saw
# (the Shape registry's pentagon, octagon and a 7-gon), with reliable-paper's settings on 3 seeds.
PRESETS["zero-shot"] = replace(
    PRESETS["reliable-paper"], name="zero-shot",
    description="paper: the square-trained fused state x 3 seeds, demos recipe, 20K SAC steps, 50 episodes on the "
                "paper's shapes and the unseen pentagon, octagon, 7-gon",
    seeds=(0, 1, 2), scenarios=("random", "circle", "triangle", "hexagon", "pentagon", "octagon", "ngon:7"))


# Issue 29, harder worlds. ``tight``: the hole turns (+-5 deg, 4-D action, 0.2 mm): the yaw-aware hole state, its
# touch ablation and the two baselines. ``randomized``: a policy trained under ``uncertain`` and one trained under
# ``randomized``, each evaluated nominal, under the spread and with the camera bumped.
# Tenth session: the `demos` recipe found the hole's yaw and lost it (0 / 50 at 40K); the cloning term on 50
# demonstrations learns it (4 / 50 alone at seed 0), and the touch search with its yaw sweep finishes (25 / 50). The
# yaw potential (`yaw_shaping`) measured no gain beside it (-6 points, p = 0.69), so it is not in the preset.
# Eleventh session: `demos-bc-warm` (100 demonstrations, the actor cloned from them, then held while the critics
# learn) at half the steps: 62 / 48 / 74 % with the search on seeds 0-2 (docs/harder-worlds.md), against
# 50 / 44 / 32 % for `demos-bc` at 40K. Twelfth session: `demos-bc-anchor` ties with it under the search (-1 point,
# p = 1, seeds 0-2), so the preset keeps the recipe measured first.
PRESETS["tight"] = replace(
    PRESETS["reliable-uncertain"], name="tight",
    description="tight: fusion_hole_yaw vs fusion_hole_yaw_no_ft vs pose_ft vs privileged x 3 seeds, demos-bc-warm "
                "recipe, 20K SAC steps, 50 random-start episodes with the touch search",
    fusion=TrainConfig(epochs=10, batch_size=32, seed=0, hole_weight=5.0),
    sac=SACConfig(recipe="demos-bc-warm", total_steps=20_000, eval_freq=5_000, eval_episodes=5, checkpoint_freq=5_000),
    conditions=("tight",), states=("fusion_hole_yaw", "fusion_hole_yaw_no_ft", "pose_ft", "privileged"), search={})
PRESETS["randomized"] = replace(
    PRESETS["reliable-uncertain"], name="randomized",
    description="uncertain vs randomized training: fusion_hole x 3 seeds, demos recipe, 40K SAC steps, evaluated "
                "nominal, under the randomized spread and with the camera bumped 5 mm / 1 deg",
    fusion=TrainConfig(epochs=10, batch_size=32, seed=0, hole_weight=5.0),
    conditions=("uncertain", "randomized"), states=("fusion_hole",),
    probes=("randomized", "camera_5mm", "camera_1deg", "camera_5mm_1deg"), probe_episodes=50)

# Issue 29, ninth session: the policy trained under ``randomized`` with the hole learned relative to the peg, and
# the touch search around it in every evaluation (the protocol and the 5 mm / 1 deg camera bump).
PRESETS["randomized-search"] = replace(
    PRESETS["randomized"], name="randomized-search",
    description="randomized: fusion_hole (hole head relative to the peg) x 3 seeds, demos recipe, 40K SAC steps, "
                "evaluated with the touch search under the spread and with the camera bumped 5 mm / 1 deg",
    fusion=replace(PRESETS["randomized"].fusion, hole_target="relative"), conditions=("randomized",),
    probes=("camera_5mm_1deg",), search={})


def get_study_preset(name: str) -> StudyConfig:
    if name not in PRESETS:
        raise ValueError(f"study preset={name!r}; valid presets are {sorted(PRESETS)}")
    return PRESETS[name]


def resolve_study_config(preset: str | None, config_file: str | Path | None = None, sets: list[str] | None = None) -> StudyConfig:
    """The study of ``--preset`` (or the ``--config`` file's ``preset:``), the file's keys, then ``--set`` on top
    (:func:`robosuite_peg.overrides.resolve`)."""
    from robosuite_peg import overrides

    config, _ = overrides.resolve(get_study_preset, preset, config_file, sets, presets=PRESETS)
    return config
