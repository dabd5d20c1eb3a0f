"""Layer 5: what each sense buys, a multi-seed ablation study with robustness probes (beside :mod:`.pipeline`).

``run_study(out_dir, config)`` (CLI ``robosuite-peg study --preset quick|full --out DIR``) runs, per task
condition of :attr:`StudyConfig.conditions`:

1. a dataset (``DIR/<cond>/data``, the pipeline's collector under that condition);
2. one fusion encoder per encoder kind the states need (``DIR/<cond>/encoder-<kind>/fusion.pt``): ``fusion``
   (the paper's network, pose input) and ``vision`` (trained without the pose input, for ``vision_ft``);
3. one *trial* per state x seed (``DIR/<cond>/trials/<state>/seed-<s>/``): SAC with the same step budget for
   every state (``sac/``), then the paper's protocol (:attr:`StudyConfig.scenarios`, ``eval/main``) and the
   robustness probes (:data:`PROBES`, ``eval/probe-<name>``), all on the same episode seeds for every state
   and seed, so comparisons are paired; the trial's ``result.json`` is written atomically, last;
4. ``DIR/study.json`` (the layout of DESIGN.md), ``DIR/study.md``, ``success_<cond>.png`` (success per
   state with 95 % intervals, seeds as dots, the paper's number beside) and ``robustness.png`` (state x probe).

Resume: ``DIR/study_state.json`` records the config, each finished dataset and encoder, and one line per
trial run (``trial_runs``). Re-running the same command skips everything finished; a trial directory with
a complete ``result.json`` is never run again; an interrupted trial continues from its SAC checkpoint.
A directory of another study (other preset or settings), of a pipeline, or a non-empty one is refused.

Statistics (:mod:`robosuite_peg.rl.stats`): per seed the Wilson interval; across seeds the mean and a
seeded two-level bootstrap interval; the reference state (``fusion``) against each other state, paired
on the same episodes: the difference with a paired bootstrap interval and the exact McNemar p-value.

Test hook: with ``ROBOSUITE_PEG_STUDY_EXIT_AFTER=N`` in the environment the driver process exits
(``os._exit`` with :data:`KILL_EXIT_CODE`) right after the N-th trial that it ran finishes, as a kill would.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
import uuid
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from robosuite_peg.engine import Engine, Task, open_engine
from robosuite_peg.exploration import CollectConfig
from robosuite_peg.fusion import TrainConfig
from robosuite_peg.rl.config import SACConfig, validate_condition, validate_task_kwargs
from robosuite_peg.rl.evaluate import PAPER_SCENARIOS, validate_scenarios
from robosuite_peg.rl.states import ENCODER_KINDS, get_state, validate_state
from robosuite_peg.rl.stats import N_BOOTSTRAP, paired_comparison, seed_mean_ci, wilson_interval

log = logging.getLogger(__name__)

STUDY_FORMAT = "robosuite_peg.study"
STATE_FORMAT = "robosuite_peg.study_state"
TRIAL_FORMAT = "robosuite_peg.study_trial"
KILL_AFTER_ENV = "ROBOSUITE_PEG_STUDY_EXIT_AFTER"
"""Environment variable of the test hook: exit after this many trials have finished in this process."""
KILL_EXIT_CODE = 75
REFERENCE_STATE = "fusion"
"""The state every other state is compared against (the paper's)."""


# ---------------------------------------------------------------------------------------- probes


@dataclass(frozen=True)
class Probe:
    """A robustness probe: evaluation episodes under changed settings the policy was not trained on.

    The settings apply on top of the trial's condition: ``task_kwargs`` (explicit task kwargs, e.g.
    ``clearance``), ``ft_noise_factor`` (the condition's F/T noise std times this; RGB and depth noise as
    the condition's), ``hole_offset_m`` (every episode's hole at this ``(dx, dy)`` from the nominal hole).
    """

    name: str
    description: str
    task_kwargs: dict = field(default_factory=dict)
    ft_noise_factor: float | None = None
    hole_offset_m: tuple[float, float] | None = None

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
        return dict(self.task_kwargs), probe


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
        d["sac"] = self.sac.to_dict()
        if not d["task_kwargs"]:
            del d["task_kwargs"]  # the default: studies from before the field keep their config hash (and resume)
        if d["sac"]["recipe"] == "paper" and d["sac"]["demo_episodes"] is None and d["sac"]["n_steps"] is None:
            # How every study before recipes trained: those keep their hash (resume with --recipe paper).
            del d["sac"]["recipe"], d["sac"]["demo_episodes"], d["sac"]["n_steps"]
        return json.loads(json.dumps(d))

    def trials(self) -> list[tuple[str, str, int]]:
        return [(c, s, seed) for c in self.conditions for s in self.states for seed in self.seeds]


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


def get_study_preset(name: str) -> StudyConfig:
    if name not in PRESETS:
        raise ValueError(f"study preset={name!r}; valid presets are {sorted(PRESETS)}")
    return PRESETS[name]


def resolve_study_config(preset: str | None, config_file: str | Path | None = None, sets: list[str] | None = None) -> StudyConfig:
    """The study of ``--preset`` (or the ``--config`` file's ``preset:``), the file's keys, then ``--set`` on top."""
    from robosuite_peg import overrides

    layers = []
    name = preset
    if config_file is not None:
        data = overrides.load_config_file(config_file)
        file_preset = data.pop("preset", None)
        name = name or file_preset
        layers.append((f"--config {config_file}", overrides.flatten(data)))
    layers.append(("--set", overrides.parse_set(sets)))
    if name is None:
        raise ValueError(f"give --preset ({', '.join(sorted(PRESETS))}), or a --config file that names one (preset: quick)")
    config = get_study_preset(name)
    for where, keys in layers:
        config = overrides.apply_overrides(config, keys, where=where)
    return config


# ---------------------------------------------------------------------------------------- estimate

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
    "sac_s_per_step": {"camera": 0.038, "lowdim": 0.029},
    "eval_s_per_step": {"camera": 0.025, "lowdim": 0.012},
    "trial_overhead_s": {"camera": 10.0, "lowdim": 5.0},
    "eval_call_overhead_s": 4.0,
    "eval_steps_per_episode": 150,
}
"""The default per-unit costs of :func:`estimate`: the quiet 2-core machine with 2 workers. SAC: the quiet
``benchmarks/sac_speed.py`` rates (35 fused / 45 12-d steps/s in one process) slowed 1.3x for two trials
sharing the two cores; the rest: :data:`MEASURED_SMOKE_TIMINGS` divided by its ~5x load factor (fusion
training: the README's 66-117 samples/s). Evaluation episodes of untrained policies run to the 200-step
limit, trained ones end earlier: ``eval_steps_per_episode`` is a middle value."""


def _kind(state: str) -> str:
    return "camera" if get_state(state).needs_camera else "lowdim"


def estimate(config: StudyConfig, timings: dict | None = None, workers: int | None = None) -> dict:
    """Wall time of a study from per-unit costs (default :data:`SMOKE_TIMINGS`): ``{stage: s, "total_s"}``.

    Datasets and encoders run one after another (the collector spreads its shards over the workers);
    the trials are list-scheduled, longest first, over ``workers`` (default the config's).
    """
    t = {**SMOKE_TIMINGS, **(timings or {})}
    w = workers or config.workers
    collect = len(config.conditions) * config.collect.samples * t["collect_s_per_sample"] / min(
        w, max(1, math.ceil(config.collect.samples / config.collect.shard_size)))
    train_samples = 0.8 * config.collect.samples
    fusion = len(config.conditions) * len(config.encoder_kinds()) * (
        t["fusion_overhead_s"] + config.fusion.epochs * train_samples * t["fusion_s_per_sample_epoch"])
    episodes = config.eval_episodes * len(config.scenarios) + config.probe_episodes * len(config.probes)
    costs = []
    for _, state, _ in config.trials():
        k = _kind(state)
        calls = 1 + len(config.probes)  # one evaluation per trial for the protocol, one per probe
        periodic = (config.sac.total_steps // config.sac.eval_freq) * config.sac.eval_episodes if config.sac.eval_freq > 0 else 0
        costs.append(t["trial_overhead_s"][k] + config.sac.total_steps * t["sac_s_per_step"][k]
                     + (episodes + periodic) * t["eval_steps_per_episode"] * t["eval_s_per_step"][k]
                     + calls * t["eval_call_overhead_s"])
    slots = [0.0] * w
    for c in sorted(costs, reverse=True):
        slots[slots.index(min(slots))] += c
    out = {"collect_s": round(collect), "fusion_s": round(fusion), "trials_s": round(max(slots)),
           "trial_cpu_s": round(sum(costs)), "workers": w, "trials": len(costs), "eval_episodes_per_trial": episodes}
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
            f"{est['eval_episodes_per_trial']} evaluation episodes each, {est['workers']} workers): datasets "
            f"{est['collect_s'] / 60:.0f} min, encoders {est['fusion_s'] / 60:.0f} min, trials {est['trials_s'] / 60:.0f} min; "
            f"total {est['total_s'] / 3600:.2f} h")


# ---------------------------------------------------------------------------------------- state file


def _config_sha(config: StudyConfig) -> str:
    return hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def _read_state(run: Path, config: StudyConfig) -> dict:
    path = run / "study_state.json"
    if not path.exists():
        if (run / "pipeline.json").exists():
            raise ValueError(f"{run} is a pipeline run (pipeline.json), not a study: choose another --out for the study")
        if run.exists() and any(run.iterdir()):
            raise ValueError(f"{run} is not empty and holds no study_state.json: choose a new --out for the study")
        return {"format": STATE_FORMAT, "preset": config.name, "config_sha": _config_sha(config),
                "config": config.to_dict(), "stages": {}, "trial_runs": []}
    try:
        state = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise ValueError(f"{run} is not a robosuite_peg study ({path} has format "
                         f"{state.get('format') if isinstance(state, dict) else None!r})")
    if state.get("preset") != config.name:
        raise ValueError(f"{run} is a study of preset {state.get('preset')!r}, not {config.name!r}: re-run with "
                         f"--preset {state.get('preset')} to resume it, or choose another --out")
    if state.get("config") != config.to_dict():
        old, new = state.get("config", {}), config.to_dict()
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ValueError(f"{run} is a study of preset {config.name!r} with other settings (they differ in "
                         f"{', '.join(diff)}); re-run with its settings to resume it, or choose another --out")
    return state


# ---------------------------------------------------------------------------------------- units


def trial_dir(run: Path, condition: str, state: str, seed: int) -> Path:
    return run / condition / "trials" / state / f"seed-{seed}"


def trial_key(condition: str, state: str, seed: int) -> str:
    return f"{condition}/{state}/seed-{seed}"


def _collect_unit(out: str, config: CollectConfig, engine, progress: bool) -> dict:
    from robosuite_peg.exploration import collect

    return collect(out, config, engine=engine, progress=progress)


def encoder_config(config: TrainConfig, condition: str) -> TrainConfig:
    """The fusion settings for ``condition``'s encoders: ``fusion.hole_weight`` (the auxiliary hole loss) applies
    only where the condition's hole moves; under a fixed hole (``paper``, ``tight_fit``) it is 0."""
    from robosuite_peg.environments.peg_in_hole import resolve_condition

    if config.hole_weight > 0 and resolve_condition(condition)["hole_pose_range"] is None:
        return replace(config, hole_weight=0.0)
    return config


def _encoder_unit(data: str, out: str, config: TrainConfig, kind: str, condition: str) -> dict:
    """One encoder (a unit of the engine): the fusion network of ``kind`` on a condition's dataset."""
    from robosuite_peg.fusion.model import ArchConfig
    from robosuite_peg.fusion.train import train_fusion

    resume = (Path(out) / "last.pt").exists()
    metrics = train_fusion(data, out, encoder_config(config, condition), arch=ArchConfig(**ENCODER_KINDS[kind]),
                           resume=resume, progress=False, condition=condition, task_kwargs={})
    return {"test": metrics["test"], "best_epoch": metrics["best_epoch"], "hole_xy_r2": metrics["probe"].get("hole_xy_r2")}


def _outcomes(summary_dir: Path, scenario: str) -> dict:
    from robosuite_peg.environments.peg_in_hole import OUTCOMES

    saved = json.loads((summary_dir / scenario / "episodes.json").read_text())
    recs = saved["records"]
    k = sum(bool(r["success"]) for r in recs)
    lo, hi = wilson_interval(k, len(recs))
    peaks = sorted(r["peak_force_n"] for r in recs)
    counts = {c: sum(r["outcome"] == c for r in recs) for c in OUTCOMES}
    return {"success_rate": k / len(recs), "episodes": len(recs), "success_ci95": [lo, hi], "outcome_counts": counts,
            "outcomes": [int(bool(r["success"])) for r in recs], "episode_seeds": [int(r["seed"]) for r in recs],
            "peak_force_n_median": peaks[len(peaks) // 2], "steps": [int(r["steps"]) for r in recs]}


def run_trial(out: str, key: str, config_sha: str, sac: dict, encoder: str | None, scenarios: tuple[str, ...],
              episodes: int, probes: list[tuple[str, dict, dict]], probe_episodes: int, eval_seed: int,
              device: str, checkpoint: str = "final") -> dict:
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
                  condition=cfg.condition, engine="local", checkpoint=checkpoint)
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


# ---------------------------------------------------------------------------------------- driver


def run_study(out_dir: str | Path, config: str | StudyConfig = "quick", progress: bool = True, device: str = "auto",
              workers: int | None = None, engine: str | Engine = "local", ray_address: str | None = None) -> dict:
    """Run (or resume) a study; returns ``study.json``'s content (see the module docstring).

    Args:
        out_dir: the study directory (new, or one this study started).
        config: a name in :data:`PRESETS` or a :class:`StudyConfig`.
        workers: trials (and shards) in flight at most (default: the config's on the local engine).
        engine, ray_address: where the units run (:func:`robosuite_peg.engine.make_engine`).
    """
    from robosuite_peg.fusion.checkpoint import resolve_device
    from robosuite_peg.pipeline import SAC_GPU_SHARE, trial_resources

    config = get_study_preset(config) if isinstance(config, str) else config
    resolve_device(device)
    if workers is None and not (engine == "ray" or getattr(engine, "name", None) == "ray"):
        workers = config.workers
    run = Path(out_dir)
    state = _read_state(run, config)
    sha = state["config_sha"]
    kill_after = os.environ.get(KILL_AFTER_ENV)
    kill_after = int(kill_after) if kill_after else None
    run.mkdir(parents=True, exist_ok=True)
    _write_json(run / "study_state.json", state)
    if progress:
        print(f"[study] {format_estimate(config, estimate(config, workers=workers))}", flush=True)

    def stage(key: str, fn) -> None:
        if state["stages"].get(key, {}).get("done"):
            return
        if progress:
            print(f"[study] {key} ...", flush=True)
        t0 = time.perf_counter()
        info = fn()
        state["stages"][key] = {"done": True, "wall_s": round(time.perf_counter() - t0, 1), **({"summary": info} if info else {})}
        _write_json(run / "study_state.json", state)

    with open_engine(engine, workers, ray_address) as eng:
        for cond in config.conditions:
            data = run / cond / "data"
            collect_cfg = replace(config.collect, condition=cond, task_kwargs={})

            def do_collect(data=data, collect_cfg=collect_cfg):
                s = _collect_unit(str(data), collect_cfg, eng, progress)
                return {"samples": s["samples"], "episodes": s["episodes"]}

            stage(f"data/{cond}", do_collect)
            kinds = config.encoder_kinds()
            todo = [k for k in kinds if not state["stages"].get(f"encoder/{cond}/{k}", {}).get("done")]
            tasks = [Task(_encoder_unit, (str(data.resolve()), str((run / cond / f"encoder-{k}").resolve()),
                                          replace(config.fusion, device=device), k, cond),
                          key=f"encoder/{cond}/{k}", resources=trial_resources(eng, device, 1)) for k in todo]
            t0 = time.perf_counter()
            for task, info in eng.run(tasks, desc=f"encoders {cond}", unit="encoder", progress=False):
                state["stages"][task.key] = {"done": True, "wall_s": round(time.perf_counter() - t0, 1), "summary": info}
                _write_json(run / "study_state.json", state)
                t0 = time.perf_counter()
        tasks = []
        for cond, st, seed in config.trials():
            folder = trial_dir(run, cond, st, seed)
            key = trial_key(cond, st, seed)
            if _finished_trial(folder, key, sha) is not None:
                continue
            spec = get_state(st)
            enc = str((run / cond / f"encoder-{spec.encoder}" / "fusion.pt").resolve()) if spec.needs_encoder else None
            probes = [(p, *PROBES[p].settings(cond)) for p in config.probes]
            tasks.append(Task(run_trial, (str(folder.resolve()), key, sha, config.sac_config(cond, st, seed).to_dict(), enc,
                                          config.scenarios, config.eval_episodes, probes, config.probe_episodes,
                                          config.eval_seed, device, config.checkpoint),
                              key=key, resources=trial_resources(eng, device, 1, SAC_GPU_SHARE)))
        if progress and tasks:
            print(f"[study] {len(tasks)} trials to run ({len(config.trials()) - len(tasks)} finished earlier)", flush=True)
        ran = 0
        for task, result in eng.run(tasks, desc="study trials", unit="trial", progress=progress):
            state["trial_runs"].append({"key": task.key, "run_id": result["run_id"], "wall_s": result["wall_s"]["total"]})
            _write_json(run / "study_state.json", state)
            ran += 1
            if progress:
                main = result["scenarios"][config.scenarios[0]]
                print(f"[study] {task.key}: success {100 * main['success_rate']:.0f} % of {main['episodes']} "
                      f"({result['wall_s']['total']:.0f} s)", flush=True)
            if kill_after is not None and ran >= kill_after:
                os._exit(KILL_EXIT_CODE)  # the test hook: as if the process were killed here
    study = aggregate(run, config)
    _write_json(run / "study.json", study)
    write_study_report(run, config, study, state)
    return study


# ---------------------------------------------------------------------------------------- statistics and report


def _load_results(run: Path, config: StudyConfig) -> dict:
    out = {}
    for cond, st, seed in config.trials():
        path = trial_dir(run, cond, st, seed) / "result.json"
        if not path.exists():
            raise ValueError(f"trial {trial_key(cond, st, seed)} has no result.json: resume the study to finish it")
        out[(cond, st, seed)] = json.loads(path.read_text())
    return out


def _inserted_rate(outcomes: dict) -> float | None:
    """Share of the episodes that ended in the hole but not a success (jammed short of the depth, or pressing
    too hard); ``None`` for a trial finished before outcome classes were recorded."""
    counts = outcomes.get("outcome_counts")
    return None if counts is None else counts.get("inserted", 0) / outcomes["episodes"]


def _check_paired(a: dict, b: dict, what: str) -> None:
    if a["episode_seeds"] != b["episode_seeds"]:
        raise ValueError(f"{what}: the episodes are not paired (different episode seeds)")


def aggregate(run: str | Path, config: StudyConfig) -> dict:
    """``study.json``'s content from the trials' results (the layout of DESIGN.md's ``study.json`` block)."""
    run = Path(run)
    results = _load_results(run, config)
    head = config.scenarios[0]
    boot = dict(n_boot=config.n_boot, seed=config.stats_seed)
    conditions, comparisons = {}, {}
    for cond in config.conditions:
        per_state = {}
        for st in config.states:
            rs = {seed: results[(cond, st, seed)] for seed in config.seeds}
            seeds = {str(seed): {k: r["scenarios"][head][k] for k in ("success_rate", "episodes", "success_ci95",
                                                                       "peak_force_n_median")}
                     | {"train_timesteps": r["train"]["timesteps"], "inserted_rate": _inserted_rate(r["scenarios"][head])}
                     for seed, r in rs.items()}
            main = seed_mean_ci({seed: r["scenarios"][head]["outcomes"] for seed, r in rs.items()}, **boot)
            inserted = [v["inserted_rate"] for v in seeds.values()]
            entry = {"seeds": seeds, "success_mean": main["mean"], "success_ci95": main["ci95"],
                     "inserted_mean": None if None in inserted else sum(inserted) / len(inserted),
                     "success_std_over_seeds": main["std_over_seeds"], "scenario": head, "scenarios": {}, "probes": {}}
            for sc in config.scenarios:
                m = seed_mean_ci({seed: r["scenarios"][sc]["outcomes"] for seed, r in rs.items()}, **boot)
                entry["scenarios"][sc] = {"success_mean": m["mean"], "success_ci95": m["ci95"],
                                          "seeds": {str(s): r["scenarios"][sc]["success_rate"] for s, r in rs.items()}}
            for p in config.probes:
                m = seed_mean_ci({seed: r["probes"][p]["outcomes"] for seed, r in rs.items()}, **boot)
                entry["probes"][p] = {"success_mean": m["mean"], "success_ci95": m["ci95"],
                                      "seeds": {str(s): r["probes"][p]["success_rate"] for s, r in rs.items()}}
            per_state[st] = entry
        conditions[cond] = per_state
        ref = config.reference
        comp = {}
        for st in config.states:
            if st == ref:
                continue

            def paired(get, what, st=st, cond=cond, ref=ref):
                a, b = {}, {}
                for seed in config.seeds:
                    ra, rb = get(results[(cond, ref, seed)]), get(results[(cond, st, seed)])
                    _check_paired(ra, rb, f"{what}, seed {seed}")
                    a[seed], b[seed] = ra["outcomes"], rb["outcomes"]
                c = paired_comparison(a, b, **boot)
                return {"diff": c["diff"], "ci95": c["ci95"], "p_value": c["p_value"], "ref_only": c["a_only"],
                        "state_only": c["b_only"], "pairs": c["pairs"]}

            comp[st] = paired(lambda r: r["scenarios"][head], f"{cond}: {ref} vs {st} on {head}")
            comp[st]["reference"] = ref
            comp[st]["probes"] = {p: paired(lambda r, p=p: r["probes"][p], f"{cond}: {ref} vs {st} on probe {p}")
                                  for p in config.probes}
        comparisons[cond] = comp
    from robosuite_peg.rl.report import PAPER_SUCCESS

    return {"format": STUDY_FORMAT, "preset": config.name, "config": config.to_dict(), "conditions": conditions,
            "comparisons": comparisons, "reference": config.reference, "headline_scenario": head,
            "paper": {"success": PAPER_SUCCESS, "note": "fused-state SAC, paper condition, one seed, 50 episodes"},
            "statistics": {"per_seed": "Wilson 95 % interval", "across_seeds": f"mean of the per-seed rates, 95 % "
                           f"two-level bootstrap (seeds, then episodes; {config.n_boot} resamples, seed {config.stats_seed})",
                           "comparison": "reference minus state on the same episodes: paired two-level bootstrap 95 % "
                           "interval, exact McNemar p-value on the discordant pairs pooled over seeds"}}


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _ci(ci) -> str:
    return f"[{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def write_study_report(run: str | Path, config: StudyConfig, study: dict, state: dict) -> Path:
    """``DIR/study.md`` and its figures from ``study.json``'s content."""
    from robosuite_peg.rl.report import policy_label

    run = Path(run)
    head = study["headline_scenario"]
    ref = study["reference"]
    paper = study["paper"]["success"]
    lines = [f"# Ablation study `{config.name}`: what each sense buys", "",
             f"{config.description}. Made by `robosuite-peg study --preset {config.name} --out {run}`.", "",
             f"States: {', '.join(f'`{s}`' for s in config.states)}; training seeds {list(config.seeds)}; conditions "
             f"{', '.join(f'`{c}`' for c in config.conditions)}. Every state trains for the same "
             f"{config.sac.total_steps} SAC steps. Evaluation per seed: {config.eval_episodes} episodes per scenario "
             f"({', '.join(config.scenarios)}; the headline is `{head}`), {config.probe_episodes} per probe"
             + (" (fewer than the paper's 50: this preset's budget)" if config.eval_episodes < 50 else "")
             + f"; the same episode seeds (evaluation seed {config.eval_seed}) for every state and training seed. "
             + ("Each trial's evaluated policy is its final one." if config.checkpoint == "final" else
                f"Each trial's evaluated policy is its best periodic evaluation by success rate ({config.sac.eval_episodes} "
                f"episodes every {config.sac.eval_freq} steps, other episode seeds than the ones reported)."), "",
             "Statistics: per seed, the success rate with its 95 % Wilson interval; across seeds, the mean of the "
             "per-seed rates with a 95 % two-level bootstrap interval (seeds, then episodes); "
             f"`{ref}` minus each other state on the same episodes, with a paired bootstrap 95 % interval and the exact "
             "McNemar p-value on the discordant episode pairs (pooled over seeds).", ""]
    lines += ["## Stages", "", "| stage | wall time |", "|---|---:|"]
    for k, v in state["stages"].items():
        lines.append(f"| {k} | {v['wall_s'] / 60:.1f} min |")
    trial_walls = [r["wall_s"] for r in state["trial_runs"]]
    if trial_walls:
        lines.append(f"| {len(trial_walls)} trials (sum over workers) | {sum(trial_walls) / 60:.1f} min |")
    lines += ["", f"Estimate before the run: {format_estimate(config, estimate(config))}.", ""]
    for cond, per in study["conditions"].items():
        lines += [f"## Condition `{cond}`", "", f"Success on `{head}` (mean over {len(config.seeds)} seeds, 95 % interval):", "",
                  f"| state | success | per seed (Wilson 95 %) | {ref} minus state | p (McNemar) | in the hole, no success |",
                  "|---|---:|---|---:|---:|---:|"]
        if cond == "paper" and head in paper:
            lines.append(f"| paper's fused-state SAC (1 seed, 50 episodes) | {_pct(paper[head])} | - | - | - | - |")
        for st, e in per.items():
            seeds = ", ".join(f"{s}: {_pct(v['success_rate'])} {_ci(v['success_ci95'])}" for s, v in e["seeds"].items())
            c = study["comparisons"][cond].get(st)
            diff = "-" if c is None else f"{100 * c['diff']:+.0f} pp {_ci(c['ci95'])}"
            pv = "-" if c is None else f"{c['p_value']:.3g}"
            stuck = "-" if e.get("inserted_mean") is None else _pct(e["inserted_mean"])
            lines.append(f"| {policy_label(st + '_sac')} (`{st}`) | {_pct(e['success_mean'])} {_ci(e['success_ci95'])} | "
                         f"{seeds} | {diff} | {pv} | {stuck} |")
        lines += ["", "*In the hole, no success*: episodes that ended inserted (more than 1 mm deep) but short of "
                  "the 30 mm or above the 2 N success force, mean over seeds (a jammed or pressing peg: what touch "
                  "has to solve).", "", f"![success {cond}](success_{cond}.png)", ""]
        if len(config.scenarios) > 1:
            lines += ["| state | " + " | ".join(config.scenarios) + " |", "|---|" + "---:|" * len(config.scenarios)]
            for st, e in per.items():
                lines.append(f"| `{st}` | " + " | ".join(f"{_pct(e['scenarios'][s]['success_mean'])} "
                                                         f"{_ci(e['scenarios'][s]['success_ci95'])}" for s in config.scenarios) + " |")
            lines.append("")
        if config.probes:
            lines += [f"Robustness probes (`{cond}`-trained policies, random starts; mean over seeds, 95 % interval; "
                      f"in brackets below: `{ref}` minus state, p):", "",
                      "| probe | " + " | ".join(f"`{s}`" for s in per) + " |", "|---|" + "---:|" * len(per)]
            for p in config.probes:
                cells = []
                for st, e in per.items():
                    pr = e["probes"][p]
                    cell = f"{_pct(pr['success_mean'])} {_ci(pr['success_ci95'])}"
                    c = study["comparisons"][cond].get(st)
                    if c is not None:
                        cp = c["probes"][p]
                        cell += f" ({100 * cp['diff']:+.0f} pp, p {cp['p_value']:.2g})"
                    cells.append(cell)
                lines.append(f"| {p}: {PROBES[p].description} | " + " | ".join(cells) + " |")
            lines.append("")
        plot_study_success(per, run / f"success_{cond}.png", f"{cond}: success on {head} ({len(config.seeds)} seeds)",
                           paper=paper.get(head) if cond == "paper" else None)
    if config.probes:
        plot_robustness_heatmap(study["conditions"], list(config.probes), run / "robustness.png")
        lines += ["## Robustness heat map", "", "![robustness](robustness.png)", ""]
    lines += ["## Files", "", "`study.json` (every number above), `<condition>/trials/<state>/seed-<s>/result.json` "
              "(per-episode outcomes and seeds), `<condition>/encoder-<kind>/metrics.json`.", "",
              "## Configuration", "", "```json", json.dumps(config.to_dict(), indent=2), "```", ""]
    path = run / "study.md"
    path.write_text("\n".join(lines))
    return path


def plot_study_success(per_state: dict, path: Path, title: str, paper: float | None = None) -> None:
    """Bars of the mean success per state with the 95 % interval as error bars, each seed as a dot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    states = list(per_state)
    fig, ax = plt.subplots(figsize=(1.3 * len(states) + 2.5, 3.4))
    for i, st in enumerate(states):
        e = per_state[st]
        m, (lo, hi) = e["success_mean"], e["success_ci95"]
        ax.bar(i, m, color="#4c72b0" if i else "#dd8452", alpha=0.8)
        ax.errorbar(i, m, yerr=[[m - lo], [hi - m]], color="k", capsize=5)
        rates = [v["success_rate"] for v in e["seeds"].values()]
        ax.scatter([i + 0.18] * len(rates), rates, color="k", s=12, zorder=3)
    if paper is not None:
        ax.axhline(paper, color="tab:red", ls="--", lw=1, label=f"paper (fused state): {100 * paper:.0f} %")
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xticks(range(len(states)), states)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_robustness_heatmap(conditions: dict, probes: list[str], path: Path) -> None:
    """One heat map per condition: mean success of each state (rows) under each probe (columns)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    conds = list(conditions)
    width = max(0.9 * len(probes), 3.5) + 1.5  # per condition: room for the state names and the title
    fig, axes = plt.subplots(1, len(conds), figsize=(width * len(conds) + 1, 0.6 * len(next(iter(conditions.values()))) + 2.4),
                             squeeze=False)
    for ax, cond in zip(axes[0], conds, strict=True):
        states = list(conditions[cond])
        grid = np.array([[conditions[cond][s]["probes"][p]["success_mean"] for p in probes] for s in states])
        im = ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
        for (r, c), v in np.ndenumerate(grid):
            ax.text(c, r, f"{100 * v:.0f}", ha="center", va="center", color="w" if v < 0.6 else "k", fontsize=8)
        ax.set_xticks(range(len(probes)), probes, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(states)), states)
        ax.set_title(f"{cond}\nsuccess under each probe (%)", fontsize=10)
    fig.subplots_adjust(wspace=0.4)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
