"""Layer 5: one command from nothing to a report, resumable stage by stage.

``run_pipeline(run_dir, preset)`` runs, into ``run_dir``:

1. ``collect``  -> ``data/``: the multimodal dataset (reward-based random exploration);
2. ``fusion``   -> ``fusion/``: the fusion network, frozen as ``fusion/fusion.pt``;
3. ``sac``      -> ``sac/<state>/``: SAC on the fused state and on each baseline state, in parallel processes;
4. ``evaluate`` -> ``eval/<policy>/``: every policy (the SAC runs, the scripted and the random policy) on
   every scenario of the paper's protocol; ``results.json`` holds them all;
5. ``report``   -> ``report.md``: tables beside the paper's numbers, the figures, the configs and commands.

``pipeline.json`` records the preset, the task condition and each finished stage (with its wall time).
Re-running the same command skips finished stages and resumes an interrupted one from what it saved
(dataset shards, the fusion network's ``last.pt``, SAC checkpoints with their replay buffers, finished
scenarios). A run directory belongs to one preset and one condition: another is refused.

Every stage runs under the preset's task condition (``run_pipeline(..., condition="uncertain")``, CLI
``--condition``, with explicit ``task_kwargs`` on top): the dataset, the encoder (which must match it),
the SAC runs and the evaluation of every policy, baselines included.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from robosuite_peg.engine import Engine, Resources, Task, engine_is_distributed, open_engine
from robosuite_peg.exploration import CollectConfig
from robosuite_peg.fusion import TrainConfig
from robosuite_peg.rl.config import SACConfig, validate_task_kwargs
from robosuite_peg.rl.evaluate import SCENARIOS
from robosuite_peg.rl.states import get_state

PIPELINE_FORMAT = "robosuite_peg.pipeline"
STAGES = ("collect", "fusion", "sac", "evaluate", "report")
BASELINE_STATES = ("privileged", "pose_ft")
"""SAC baselines trained beside the fused state, by the same code."""
REFERENCE_POLICIES = ("scripted", "random")
"""The policies every pipeline run evaluates beside its SAC runs."""
SAC_GPU_SHARE = 0.5
"""GPU share a SAC trial asks for on a Ray cluster with GPUs (its networks are small; two share a GPU)."""

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Preset:
    """Every setting of a pipeline run (saved in ``pipeline.json``; a run directory belongs to one preset)."""

    name: str
    description: str
    collect: CollectConfig
    fusion: TrainConfig
    sac: SACConfig
    baselines: tuple[str, ...] = BASELINE_STATES
    """SAC baseline states (the scripted and random policies are always evaluated)."""
    eval_episodes: int = 50
    """Episodes per scenario (paper: 50)."""
    reference_eval_episodes: int | None = None
    """Episodes per scenario of the two reference policies, scripted and random (``None``: ``eval_episodes``).
    They learn nothing, and the random one runs every episode to the 200-step limit: at 50 episodes it was
    the evaluation's largest share."""
    eval_seed: int = 0
    scenarios: tuple[str, ...] = SCENARIOS
    workers: int = 2
    """Processes for collection, the parallel SAC runs and evaluation."""
    sac_steps: dict = field(default_factory=dict)
    """Per-state step budgets overriding ``sac.total_steps`` (e.g. the cheap baselines)."""

    def __post_init__(self):
        if (self.collect.condition, self.collect.task_kwargs) != (self.sac.condition, self.sac.task_kwargs):
            raise ValueError(f"preset {self.name!r} collects under condition {self.collect.condition!r} "
                             f"{self.collect.task_kwargs} but trains SAC under {self.sac.condition!r} {self.sac.task_kwargs}; "
                             "use Preset.with_condition to set both")
        ref = self.reference_eval_episodes
        if ref is not None and (isinstance(ref, bool) or not isinstance(ref, int) or ref < 1):
            raise ValueError(f"reference_eval_episodes={ref!r} must be None or an integer >= 1")
        # A misspelt state here would silently train with the default budget (e.g. from --set sac_steps.X=N).
        states = (self.sac.state, *self.baselines)
        for state, steps in self.sac_steps.items():
            if state not in states:
                raise ValueError(f"sac_steps[{state!r}]: not a state this preset trains; valid states: {', '.join(states)}")
            if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
                raise ValueError(f"sac_steps[{state!r}]={steps!r} must be an integer >= 1")

    def episodes_of(self, policy: str) -> int:
        """Evaluation episodes per scenario of ``policy`` (a name in ``results.json``)."""
        if policy in REFERENCE_POLICIES and self.reference_eval_episodes is not None:
            return self.reference_eval_episodes
        return self.eval_episodes

    @property
    def condition(self) -> str:
        """The task condition of every stage (the dataset's, the SAC runs', the evaluation's)."""
        return self.collect.condition

    @property
    def task_kwargs(self) -> dict:
        """Explicit task kwargs of every stage, on top of :attr:`condition`."""
        return dict(self.collect.task_kwargs)

    def with_task(self, condition: str | None = None, task_kwargs: dict | None = None) -> Preset:
        """This preset under ``condition`` (``None``: its own) with ``task_kwargs`` (``None``: its own under its
        own condition, none under another); both ``None``: the preset as it is."""
        if condition is None and task_kwargs is None:
            return self
        cond = self.condition if condition is None else condition
        kwargs = task_kwargs if task_kwargs is not None else (self.task_kwargs if cond == self.condition else {})
        return self.with_condition(cond, kwargs)

    def with_condition(self, condition: str, task_kwargs: dict | None = None) -> Preset:
        """This preset with every stage under ``condition`` (and ``task_kwargs``, default none)."""
        kwargs = validate_task_kwargs({} if task_kwargs is None else task_kwargs, condition)
        return replace(self, collect=replace(self.collect, condition=condition, task_kwargs=kwargs),
                       sac=replace(self.sac, condition=condition, task_kwargs=dict(kwargs)))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sac"], d["fusion"] = self.sac.to_dict(), self.fusion.to_dict()
        d["condition"] = self.condition
        return d

    def sac_config(self, state: str) -> SACConfig:
        return replace(self.sac, state=state, total_steps=int(self.sac_steps.get(state, self.sac.total_steps)))


PRESETS = {
    "quick": Preset(
        name="quick",
        description="the README's main job: about an hour on a 2-core CPU",
        collect=CollectConfig(samples=3000, seed=0, shard_size=500),
        fusion=TrainConfig(epochs=10, batch_size=32, seed=0),
        # Serial SAC runs (no overlap): two runs already hold the two cores, and overlapped runs sharing
        # them took 1.2x longer (README, "Training throughput").
        # 20K steps with the `demos` recipe (README "Reliable learning", docs/reliable-learning.md): with these
        # settings the benchmark's seeds reached 100 % training success by ~10K steps and 100 % on every scenario
        # at 20K; the paper recipe had 40K here and still failed on some seeds (seed 0: 24-30 %).
        sac=SACConfig(state="fusion", total_steps=20_000, seed=0, eval_freq=5_000, eval_episodes=5,
                      checkpoint_freq=5_000),
        # The 12-d baselines learn faster and share the second core: 20K steps each.
        sac_steps={"privileged": 20_000, "pose_ft": 20_000},
        reference_eval_episodes=10,
    ),
    "paper": Preset(
        name="paper",
        description="full scale (110K samples, paper-length SAC training) for a bigger machine or a GPU",
        collect=CollectConfig(samples=110_000, seed=0, shard_size=1000),
        fusion=TrainConfig(epochs=30, batch_size=64, seed=0, patience=5),
        sac=SACConfig(state="fusion", total_steps=100_000, seed=0, eval_freq=10_000, eval_episodes=10,
                      checkpoint_freq=10_000),
        workers=4,
    ),
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise ValueError(f"preset={name!r}; valid presets are {sorted(PRESETS)}")
    return PRESETS[name]


# ---------------------------------------------------------------------------------------- state file


def _read_state(run: Path, preset: Preset) -> dict:
    path = run / "pipeline.json"
    if not path.exists():
        if run.exists() and any(run.iterdir()):
            raise ValueError(f"{run} is not empty and holds no pipeline.json: choose a new --out for the pipeline")
        return {"format": PIPELINE_FORMAT, "preset": preset.name, "condition": preset.condition,
                "task_kwargs": preset.task_kwargs, "config": preset.to_dict(), "stages": {}}
    try:
        state = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc})") from exc
    if state.get("format") != PIPELINE_FORMAT:
        raise ValueError(f"{run} is not a robosuite_peg pipeline run ({path})")
    if state.get("preset") != preset.name:
        raise ValueError(f"{run} is a run of preset {state.get('preset')!r}, not {preset.name!r}: "
                         f"re-run with --preset {state.get('preset')} to resume it, or choose another --out")
    # Runs made before conditions existed are of the paper condition, without task kwargs.
    made = (state.get("condition", "paper"), state.get("task_kwargs", {}))
    if made[0] != preset.condition:
        raise ValueError(f"{run} is a run of condition {made[0]!r}, not {preset.condition!r}: re-run with "
                         f"--condition {made[0]} to resume it, or choose another --out")
    if made[1] != json.loads(json.dumps(preset.task_kwargs)):
        raise ValueError(f"{run} is a run with task kwargs {made[1]}, not {preset.task_kwargs}: re-run with "
                         f"--task-kwargs '{json.dumps(made[1])}' to resume it, or choose another --out")
    if state.get("config") != json.loads(json.dumps(preset.to_dict())):
        raise ValueError(f"{run} was made with other {preset.name!r} settings than this robosuite_peg's "
                         "(the preset changed); choose another --out")
    return state


def _write_state(run: Path, state: dict) -> None:
    tmp = run / "pipeline.json.tmp"
    tmp.write_text(json.dumps(state, indent=2) + "\n")
    tmp.replace(run / "pipeline.json")


# ---------------------------------------------------------------------------------------- stages


def _train_one(run_dir: str, config: SACConfig, encoder: str | None, progress: bool) -> dict:
    """One SAC trial (a unit of the engine): resumes from the run's checkpoint when there is one."""
    from robosuite_peg.rl.train import train_sac

    return train_sac(run_dir, config, encoder=encoder, resume=True, progress=progress)


def _train_fusion_trial(data: str, out: str, config, resume: bool, progress: bool, condition: str,
                        task_kwargs: dict) -> dict:
    """The fusion training (a unit of the engine)."""
    from robosuite_peg.fusion import train_fusion

    return train_fusion(data, out, config, resume=resume, progress=progress, condition=condition, task_kwargs=task_kwargs)


def trial_resources(engine: Engine, device: str, cpus: int = 1, gpu_share: float = 1.0) -> Resources:
    """What a training trial asks the engine for: ``cpus`` (at most the cluster's) and a GPU share when
    ``device`` is ``cuda``, or ``auto`` on a cluster that has GPUs (Ray hides the GPUs from a task that
    asked for none, so ``auto`` then trains on the CPU)."""
    total = engine.cluster_resources()
    gpus = gpu_share if device == "cuda" or (device == "auto" and total.get("GPU", 0) > 0) else 0.0
    return Resources(cpus=float(max(1, min(cpus, int(total.get("CPU", 1)) or 1))), gpus=gpus)


def _sac_done(run: Path, config: SACConfig) -> bool:
    metrics = run / "metrics.json"
    return (run / "policy.zip").exists() and metrics.exists() and json.loads(metrics.read_text()).get("timesteps", 0) >= config.total_steps


def stage_sac(run: Path, preset: Preset, device: str, engine: Engine, progress: bool) -> dict:
    """The SAC runs (fused state and baselines) as trials of ``engine``, in parallel where it has workers."""
    encoder = str(run.resolve() / "fusion" / "fusion.pt")
    tasks = []
    for state in ("fusion", *preset.baselines):
        cfg = replace(preset.sac_config(state), device=device)
        out = run / "sac" / state
        if not _sac_done(out, cfg):
            enc = encoder if get_state(state).needs_encoder else None  # the pipeline trains the paper's encoder only
            tasks.append(Task(_train_one, (str(out.resolve()), cfg, enc, progress),
                              key=f"sac/{state}", resources=trial_resources(engine, device, cfg.n_envs, SAC_GPU_SHARE)))
    for _ in engine.run(tasks, desc="sac trials", unit="trial", progress=False):
        pass
    return {state: json.loads((run / "sac" / state / "metrics.json").read_text()) for state in ("fusion", *preset.baselines)}


def policies(run: Path, preset: Preset) -> dict[str, str]:
    """``{name in results.json: policy for evaluate}`` of a pipeline run."""
    out = {f"{state}_sac": str(run / "sac" / state) for state in ("fusion", *preset.baselines)}
    out.update({name: name for name in REFERENCE_POLICIES})
    return out


def stage_evaluate(run: Path, preset: Preset, device: str, engine: Engine, progress: bool) -> dict:
    from robosuite_peg.rl.evaluate import evaluate, merge_results

    results = {}
    for name, policy in policies(run, preset).items():
        episodes = preset.episodes_of(name)
        results[name] = evaluate(policy, scenarios=preset.scenarios, episodes=episodes, seed=preset.eval_seed,
                                 out_dir=run / "eval" / name, device=device, shape=preset.sac.shape, engine=engine,
                                 progress=progress, name=name, condition=preset.condition, task_kwargs=preset.task_kwargs)
        merge_results(run / "results.json", {name: results[name]})
    from robosuite_peg.rl.plots import plot_comparison

    plot_comparison(results, run / "comparison.png", preset.scenarios)
    return results


def run_pipeline(run_dir: str | Path, preset: str | Preset = "quick", progress: bool = True, device: str = "auto",
                 workers: int | None = None, stop_after: str | None = None, condition: str | None = None,
                 task_kwargs: dict | None = None, engine: str | Engine = "local", ray_address: str | None = None) -> dict:
    """Run (or resume) the pipeline; returns ``pipeline.json``'s content.

    Args:
        run_dir: the run directory (new, or one this preset and condition started).
        preset: a name in :data:`PRESETS` or a :class:`Preset` (tests use tiny ones).
        condition: task condition of every stage (``None``: the preset's, ``paper`` for the named presets).
        task_kwargs: explicit task kwargs on top of the condition (``None``: the preset's when the
            condition is the preset's, none otherwise).
        device: torch device of the fusion training and SAC (``auto``, ``cpu``, ``cuda``).
        workers: units in flight at most: shards, episode chunks, trials (default: the preset's on the local
            engine, the cluster's CPUs on Ray).
        stop_after: stop after this stage (for tests and staged runs).
        engine, ray_address: where the stages' units run (:func:`robosuite_peg.engine.make_engine`): ``local``
            processes or Ray (``ray_address`` or ``$RAY_ADDRESS``; neither: an embedded Ray). The dataset and
            the evaluation records do not depend on it. On a Ray cluster the run directory must be on storage
            every node sees at the same path (the trials and the evaluation read and write it).
    """
    from robosuite_peg.fusion.checkpoint import resolve_device

    preset = get_preset(preset) if isinstance(preset, str) else preset
    preset = preset.with_task(condition, task_kwargs)
    resolve_device(device)
    if stop_after is not None and stop_after not in STAGES:
        raise ValueError(f"stop_after={stop_after!r}; valid stages are {list(STAGES)}")
    if workers is None and not engine_is_distributed(engine):  # a cluster engine sizes itself to the cluster
        workers = preset.workers
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise ValueError(f"workers={workers} must be >= 1")
    run = Path(run_dir)
    state = _read_state(run, preset)
    with open_engine(engine, workers, ray_address) as eng:
        log.info("pipeline %s on the %s", run, eng.describe())
        run.mkdir(parents=True, exist_ok=True)
        _write_state(run, state)
        return _run_stages(run, preset, state, device, eng, progress, stop_after)


def _run_stages(run: Path, preset: Preset, state: dict, device: str, engine: Engine, progress: bool,
                stop_after: str | None) -> dict:
    t_start = time.perf_counter()
    for stage in STAGES:
        if state["stages"].get(stage, {}).get("done"):
            if progress:
                print(f"[pipeline] {stage}: done earlier ({state['stages'][stage]['wall_s']:.0f} s), skipped", flush=True)
        else:
            if progress:
                print(f"[pipeline] {stage} ...", flush=True)
            t0 = time.perf_counter()
            try:
                info = _run_stage(stage, run, preset, state, device, engine, progress)
            except BaseException:
                # Keep the time spent so far: the stage resumes from what it saved, and its wall time adds up.
                entry = state["stages"].setdefault(stage, {"done": False, "wall_s": 0.0})
                entry["wall_s"] = round(entry["wall_s"] + time.perf_counter() - t0, 1)
                _write_state(run, state)
                raise
            # Wall time accumulates over interrupted attempts of the stage.
            wall = state["stages"].get(stage, {}).get("wall_s", 0.0) + time.perf_counter() - t0
            state["stages"][stage] = {"done": True, "wall_s": round(wall, 1), **({"summary": info} if info else {})}
            _write_state(run, state)
        if stage == stop_after:
            break
    state["wall_s"] = round(sum(s["wall_s"] for s in state["stages"].values()), 1)
    state["wall_s_this_call"] = round(time.perf_counter() - t_start, 1)
    _write_state(run, state)
    return state


def _run_stage(stage: str, run: Path, preset: Preset, state: dict, device: str, engine: Engine, progress: bool) -> dict:
    from robosuite_peg.exploration import collect

    info = {}
    if stage == "collect":
        summary = collect(run / "data", preset.collect, engine=engine, progress=progress)
        info = {"samples": summary["samples"], "episodes": summary["episodes"]}
    elif stage == "fusion":
        cfg = replace(preset.fusion, device=device)
        resume = (run / "fusion" / "last.pt").exists()
        # One trial: in this process on the local engine, on a (GPU) worker under Ray.
        trial = Task(_train_fusion_trial, (str((run / "data").resolve()), str((run / "fusion").resolve()), cfg, resume,
                                           progress, preset.condition, preset.task_kwargs),
                     key="fusion", resources=trial_resources(engine, device, max(1, cfg.num_workers)))
        ((_, metrics),) = list(engine.run([trial], desc="fusion trial", unit="trial", progress=False))
        info = {"test": metrics["test"], "best_epoch": metrics["best_epoch"], "hole_xy_r2": metrics["probe"]["hole_xy_r2"]}
    elif stage == "sac":
        metrics = stage_sac(run, preset, device, engine, progress)
        info = {s: {k: m[k] for k in ("timesteps", "wall_s", "train_success_rate_last20")} for s, m in metrics.items()}
    elif stage == "evaluate":
        results = stage_evaluate(run, preset, device, engine, progress)
        info = {name: {sc: r["success_rate"] for sc, r in per.items()} for name, per in results.items()}
    elif stage == "report":
        from robosuite_peg.rl.report import write_report

        write_report(run, preset, state)
    return info
