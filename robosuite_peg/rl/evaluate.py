"""The paper's evaluation protocol (Section 3.2) for any policy: SAC runs and the scripted/random baselines.

Scenarios (200-step episodes, the policy acts deterministically):

* ``fixed``: one start drawn from the seed, repeated every episode (friction and sensor noise still
  vary), on the training shape;
* ``random``: a new random start each episode, training shape;
* a peg shape the task accepts (:func:`robosuite_peg.models.shapes.validate_shape`: ``circle``,
  ``triangle``, ``hexagon``, ``square``, ...): random starts on that shape (for the square-trained
  policy, ``square`` repeats ``random`` on other episodes; the rest test generalisation to unseen shapes).

Episode ``i`` of a scenario is seeded from ``(seed, scenario, i)`` only, so every policy meets the
same starts, hole poses, frictions and noise: comparisons between policies are paired.

Task condition: a SAC run is evaluated under its own training condition and task kwargs by default;
``condition=`` (CLI ``--condition``) evaluates it under another one, a generalisation probe, which is
allowed (a fused-state policy then uses its encoder outside the encoder's condition on purpose). The
baselines default to ``paper``. Every summary records ``condition``, ``task_kwargs`` and the policy's
``train_condition``. Under a moving hole, ``fixed`` repeats the first episode's hole pose as well as
its start. The action space is the env's: 4-D under ``action_space="xyz_yaw"`` (``tight``); a policy
whose action space differs from the evaluated condition's is a clear error.

The success test reads the force by ``success_force``: ``"end"`` (default, the paper's: the end-of-step
sample) or ``"mean"`` (the step's mean, the 10 Hz reading); the chosen rule drives ``success`` and the
episode's termination, and every episode also records whether the test held at some step under each
rule (``success_end``, ``success_mean``; the rule that does not end the episode is judged on the steps
it ran).

Per scenario (:func:`summarize`): outcome counts, success rate with a 95 % Wilson interval, adjustment
steps of the successful episodes (min / median / max), final insertion depth, cumulative (paper)
reward, and the force metrics of :func:`episode_force_metrics` (statistics with median and 95th
percentile): peak single-substep force, peak 10 Hz reading, time above 10 / 20 / 50 N, contact
impulse, mean contact force, and the success rate under each force rule.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
import zlib
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robosuite_peg.environments.peg_in_hole import SUCCESS_FORCE_RULES
from robosuite_peg.models.shapes import validate_shape
from robosuite_peg.rl.agents import (  # noqa: F401  (this module's names before the split)
    BASELINE_POLICIES,
    CHECKPOINTS,
    Agent,
    BaselineAgent,
    PolicySpec,
    SACAgent,
    variant_suffix,
)
from robosuite_peg.rl.metrics import RECORD_FORCE_FIELDS, _stats, episode_force_metrics, record_fields, summarize  # noqa: F401  (this module's names before the split)
from robosuite_peg.rl.stats import wilson_interval  # noqa: F401  (one implementation; re-exported here)

if TYPE_CHECKING:
    from robosuite_peg.engine import Engine

log = logging.getLogger(__name__)

SCENARIOS = ("fixed", "random", "circle", "triangle", "hexagon", "square")
"""The default evaluation scenarios (any shape the task accepts is a scenario too, see :func:`validate_scenario`)."""
START_SCENARIOS = ("fixed", "random")
"""Scenarios on the policy's training shape; every other scenario names a peg shape."""
PAPER_SCENARIOS = ("fixed", "random", "circle", "triangle", "hexagon")
"""The scenarios of the paper's Section 3.2 (and of ``results.json``)."""
EVAL_HORIZON = 200
"""Steps per evaluation episode at most (paper)."""
DEFAULT_SUCCESS_FORCE = "end"
"""The force the success test reads by default: the end-of-step sample (the paper's)."""
FORCE_LIMIT_N = 50.0
"""The reference force line of the plots and report: a UR controller's minimum tool-force limit, N."""
_SCENARIO_SEED = {s: k for k, s in enumerate(SCENARIOS)}
EPISODE_SEED_STRIDE = 100_003
_EXTRA_SCENARIO_SLOTS = 1_000
"""Seed slots of scenarios beyond :data:`SCENARIOS` (a stable hash of the name picks one)."""


def validate_scenario(scenario: str) -> str:
    """Return ``scenario`` if it is ``fixed``, ``random`` or a peg shape the task accepts, else raise ``ValueError``."""
    if scenario in START_SCENARIOS:
        return scenario
    try:
        validate_shape(scenario)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"scenario {scenario!r} is unknown; valid scenarios are {list(START_SCENARIOS)} or a peg "
                         f"shape the task accepts ({exc})") from None
    return scenario


def validate_scenarios(scenarios) -> tuple[str, ...]:
    scenarios = (scenarios,) if isinstance(scenarios, str) else tuple(scenarios)
    if not scenarios:
        raise ValueError(f"no scenario given; valid scenarios are {list(START_SCENARIOS)} or a peg shape the task "
                         f"accepts (default {list(SCENARIOS)})")
    for s in scenarios:
        validate_scenario(s)
    if len(set(scenarios)) != len(scenarios):
        raise ValueError(f"scenarios {list(scenarios)} repeat a scenario")
    return scenarios


def validate_success_force(rule: str) -> str:
    if rule not in SUCCESS_FORCE_RULES:
        raise ValueError(f"success_force={rule!r}; valid rules are {list(SUCCESS_FORCE_RULES)}")
    return rule


def _scenario_slot(scenario: str) -> int:
    if scenario in _SCENARIO_SEED:
        return _SCENARIO_SEED[scenario]
    return len(SCENARIOS) + zlib.crc32(scenario.encode()) % _EXTRA_SCENARIO_SLOTS  # stable across processes


def episode_seed(seed: int, scenario: str, i: int) -> int:
    """Seed of episode ``i`` of ``scenario`` (independent of the policy)."""
    return int(seed) * 1_000_000_007 % (2**31 - 1) + _scenario_slot(scenario) * EPISODE_SEED_STRIDE + i


def scenario_shape(scenario: str, train_shape: str) -> str:
    """The peg shape of ``scenario`` for a policy trained on ``train_shape``."""
    return train_shape if scenario in START_SCENARIOS else validate_shape(validate_scenario(scenario))


# ---------------------------------------------------------------------------------------- episodes


def run_scenario(spec: PolicySpec, scenario: str, episodes: int, seed: int, trace_episodes: int = 0,
                 video_episodes: int = 0, video_size: int = 192, success_force: str = DEFAULT_SUCCESS_FORCE,
                 first: int = 0) -> dict:
    """Run episodes ``first .. first + episodes - 1`` of ``scenario``; returns ``{"records", "traces", "frames", "wall_s"}``.

    Episode ``i`` depends on ``(seed, scenario, i)`` only, so a scenario split into chunks (:func:`evaluate`
    spreads them over the engine's workers) gives the same records as one run. ``trace_episodes`` and
    ``video_episodes`` count from episode 0 of the scenario.
    """
    from robosuite_peg.engine import report_progress

    agent = spec.open()
    shape = scenario_shape(scenario, agent.shape)
    # Sensor noise: the condition's (the task default), whatever the policy was trained with.
    extra = {k: v for k, v in spec.probe.items() if k == "sensor_noise"}
    env = agent.make_env(peg_shape=shape, horizon=EVAL_HORIZON, condition=spec.condition, **spec.task_kwargs, **extra,
                         success_force=success_force)
    task = env.unwrapped.robosuite_env
    _check_spaces(agent, env, spec, task)
    search = spec.make_search()
    t0 = time.perf_counter()
    fixed = None
    if scenario == "fixed":
        env.reset(seed=episode_seed(seed, scenario, 10**6))
        fixed = {"start_pos": task.start_pos.copy()}
        if task.hole_pose_range is not None:  # a moving hole: repeat the hole pose too (the start follows it)
            fixed["hole_pose"] = task.hole_pose
    records, traces, frames = [], [], []
    try:
        for i in range(first, first + episodes):
            s = episode_seed(seed, scenario, i)
            options = None if fixed is None else dict(fixed)
            if spec.probe.get("hole_offset_m") is not None:
                from robosuite_peg.models.arenas import HOLE_XY

                dx, dy = spec.probe["hole_offset_m"]
                options = {**(options or {}), "hole_pose": [HOLE_XY[0] + dx, HOLE_XY[1] + dy, 0.0]}
            obs, _ = env.reset(seed=s, options=options)
            agent.reset(s)
            if search is not None:
                search.reset()
            total, infos = 0.0, []
            trace = {"ft": [], "depth_mm": [], "peak_force_n": []} if i < trace_episodes else None
            info = {}
            for _ in range(EVAL_HORIZON):
                action = agent.act(obs, task)
                if search is not None:
                    action = search(action, task)
                obs, reward, terminated, truncated, info = env.step(action)
                total += reward
                infos.append(info)
                if trace is not None:
                    trace["ft"].append(task.ft_true.round(4).tolist())
                    trace["depth_mm"].append(round(info["insertion_depth_mm"], 3))
                    trace["peak_force_n"].append(round(info["peak_force_n"], 3))
                if i < video_episodes:
                    frames.append(task._render_camera(task.camera_names[0], video_size, video_size)[0]
                                  if task.use_camera_obs else _render_front(task, video_size))
                if terminated or truncated:
                    break
            records.append({
                "episode": i, "seed": s, "shape": shape, "start_pos": task.start_pos.round(5).tolist(),
                "hole_pose": task.hole_pose.round(6).tolist(),
                "outcome": info["outcome"], "success": bool(info["is_success"]), "steps": int(info["step"]),
                "final_depth_mm": round(info["insertion_depth_mm"], 3), "final_distance_mm": round(info["distance_mm"], 3),
                "cumulative_reward": round(total, 3), **episode_force_metrics(infos), "sim_error": info.get("sim_error"),
                **({} if search is None else {"searched": search.searches > 0, "search_probes": search.probes}),
            })
            if trace is not None:
                trace.update(episode=i, outcome=info["outcome"], shape=shape)
                traces.append(trace)
            report_progress(1)
    finally:
        env.close()
    return {"records": records, "traces": traces, "frames": frames, "wall_s": time.perf_counter() - t0}


def _check_spaces(agent: Agent, env, spec: PolicySpec, task) -> None:
    """A SAC model whose observation or action space is not the env's is a clear error (the env is closed)."""
    model = getattr(agent, "model", None)
    if model is not None and model.observation_space.shape != env.observation_space.shape:
        env.close()
        raise ValueError(f"{agent.run / 'policy.zip'} expects observations of shape {model.observation_space.shape}, "
                         f"but state {agent.state!r} gives {env.observation_space.shape}")
    if model is not None and model.action_space.shape != env.action_space.shape:
        env.close()
        raise ValueError(f"{agent.run / 'policy.zip'} acts in {model.action_space.shape[0]}-D (trained under condition "
                         f"{agent.condition!r}), but condition {spec.condition!r} with task kwargs {spec.task_kwargs} "
                         f"has {env.action_space.shape[0]}-D actions (action_space {task.action_space_name!r}); set "
                         "the action space with --task-kwargs '{\"action_space\": ...}'")


def _render_front(task, size: int) -> np.ndarray:
    """A frame of the task camera for envs built without camera observations."""
    if task.sim._render_context_offscreen is None:
        from robosuite.utils.binding_utils import MjRenderContextOffscreen

        MjRenderContextOffscreen(task.sim, device_id=-1)
    return task._render_camera("workspace", size, size)[0]


# ---------------------------------------------------------------------------------------- driver


def resolve_task(agent: Agent, condition: str | None = None, task_kwargs: dict | None = None) -> tuple[str, dict]:
    """``(condition, task_kwargs)`` to evaluate ``agent`` under.

    ``condition=None``: the policy's training condition (baselines: ``paper``). ``task_kwargs=None``: the
    policy's training task kwargs when evaluated under its training condition, none otherwise.
    """
    from robosuite_peg.rl.config import validate_condition, validate_task_kwargs

    cond = validate_condition(condition if condition is not None else (agent.condition or "paper"))
    if task_kwargs is None:
        task_kwargs = dict(agent.task_kwargs or {}) if cond == agent.condition else {}
    return cond, validate_task_kwargs(task_kwargs, cond)


EVAL_CHUNK_MIN = 5
"""Fewest episodes in one unit of work when a scenario is split over workers (building the env and
loading the policy costs about one episode)."""
EVAL_CHUNKS_PER_WORKER = 3
"""Units per worker the episodes are split into when spread over workers (balances unequal episodes)."""


def episode_chunks(episodes: int, scenarios: int, workers: int | None, chunk: int | None = None) -> list[tuple[int, int]]:
    """How one scenario's ``episodes`` are split into units: ``[(first, count), ...]``.

    ``chunk`` given: units of that many episodes. Otherwise one unit when there is one worker, else
    about :data:`EVAL_CHUNKS_PER_WORKER` units per worker over all ``scenarios``, of at least
    :data:`EVAL_CHUNK_MIN` episodes. The split does not change the records (episodes are seeded alone).
    """
    if chunk is None:
        if workers == 1:
            chunk = episodes
        else:
            units = EVAL_CHUNKS_PER_WORKER * (workers or 4)
            chunk = max(EVAL_CHUNK_MIN, math.ceil(episodes * scenarios / units))
    if isinstance(chunk, bool) or int(chunk) != chunk or chunk < 1:
        raise ValueError(f"chunk_episodes={chunk!r} must be an integer >= 1")
    return [(a, min(chunk, episodes - a)) for a in range(0, episodes, int(chunk))]


def evaluate(policy: str, scenarios=SCENARIOS, episodes: int = 50, seed: int = 0, out_dir: str | Path | None = None,
             workers: int | None = None, device: str = "auto", shape: str | None = None, video_episodes: int = 3,
             progress: bool = False, name: str | None = None, success_force: str = DEFAULT_SUCCESS_FORCE,
             condition: str | None = None, task_kwargs: dict | None = None, engine: str | Engine = "local",
             ray_address: str | None = None, chunk_episodes: int | None = None, probe: dict | None = None,
             stochastic: bool = False, checkpoint: str = "final", search: dict | bool | None = None) -> dict:
    """Evaluate ``policy`` (a SAC run dir, ``"scripted"`` or ``"random"``) on ``scenarios``.

    Args:
        scenarios: ``fixed``, ``random`` or peg shapes the task accepts (see the module docstring).
        success_force: the force the success test reads, ``"end"`` (the paper's) or ``"mean"``; it
            decides ``success`` and termination and is recorded in every summary (``success_force``).
        condition, task_kwargs: the task condition of the episodes (see :func:`resolve_task`; default:
            the policy's own). Another condition than the training one is a generalisation probe.
        workers: episode chunks in flight at most (default 1 for the local engine, the cluster's CPUs for Ray).
        engine, ray_address: where the chunks run (:func:`robosuite_peg.engine.make_engine`); the records
            are the same on any engine, with any workers and any ``chunk_episodes``.
        chunk_episodes: episodes per unit of work (default: :func:`episode_chunks`).
        probe: a robustness probe's settings (:attr:`PolicySpec.probe`), recorded in each summary as ``probe``.
        stochastic: a SAC policy samples its actions (:attr:`PolicySpec.stochastic`; its results are named
            ``<state>_sac_stochastic`` and record ``"actions": "stochastic"``); default: the mean action.
        checkpoint: ``"final"`` (default) or ``"best"`` (:attr:`PolicySpec.checkpoint`; results named
            ``<state>_sac_best``, recording ``"checkpoint": "best"``).
        search: the touch search around the policy's actions (:attr:`PolicySpec.search`, :func:`resolve_search`);
            results named ``<name>_search``, recording ``"search"``, each episode ``searched`` and ``search_probes``.
        progress: a progress bar over all the episodes, and a line per finished scenario.

    Writes into ``out_dir`` (default for a SAC run: :func:`default_eval_dir`, ``RUN/eval``, ``RUN/eval-<condition>``
    under another condition than its training one, ``RUN/eval-best`` / ``RUN/eval-stochastic`` for the best
    checkpoint / sampled actions; a folder whose scenario already holds another policy's episodes is refused):
    ``<scenario>/episodes.json`` and
    ``<scenario>/episodes.png`` (Figs. 7, 9-12 style), ``ft_trace.png`` (Fig. 8, first episode of the
    first scenario), ``rollouts.mp4`` and ``rollouts.gif`` (the first ``video_episodes`` episodes of the first scenario),
    ``peak_forces.png`` (per-episode peak force per scenario against the 50 N line), and
    ``results.json`` (``{name: {scenario: summary}}``, merged with what is already there).
    Returns ``{scenario: summary}``; each summary also holds ``condition``, ``task_kwargs`` and
    ``train_condition`` (the policy's; ``None`` for the baselines). Finished scenarios (same policy,
    episodes, seed, success rule, condition and task kwargs) are not re-run.
    """
    scenarios = validate_scenarios(scenarios)
    validate_success_force(success_force)
    _validate_counts(episodes, workers, chunk_episodes)
    search = resolve_search(search)
    spec = PolicySpec(str(policy), device, shape, checkpoint=checkpoint, stochastic=bool(stochastic), search=search)
    agent = spec.open()  # validates the policy (and its encoder) before any worker starts
    cond, kwargs = resolve_task(agent, condition, task_kwargs)
    # Absolute: a Ray worker's working directory is not the driver's.
    spec = replace(spec, condition=cond, task_kwargs=kwargs, probe=dict(probe or {}),
                   policy=str(agent.run.resolve()) if isinstance(agent, SACAgent) else spec.policy)
    task = {"condition": cond, "task_kwargs": kwargs, "train_condition": agent.condition,
            **({"probe": json.loads(json.dumps(probe))} if probe else {}), **({"actions": "stochastic"} if stochastic else {}),
            **({"checkpoint": checkpoint} if checkpoint != "final" else {}), **({"search": search} if search else {})}
    name = name or agent.name + variant_suffix("final", False, "_", search is not None)
    if out_dir is None:
        if isinstance(agent, SACAgent):
            out_dir = agent.run / default_eval_dir(cond, agent.condition, checkpoint, stochastic, search is not None)
        else:
            raise ValueError(f"--policy {policy} needs --out (where to write its results)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    del agent

    records = _saved_records(out, scenarios, name, seed, episodes, success_force, task)
    todo = [sc for sc in scenarios if sc not in records]
    first = scenarios[0]
    from robosuite_peg.engine import open_engine

    with open_engine(engine, workers, ray_address) as eng:
        tasks = _episode_tasks(spec, todo, first, episodes, seed, video_episodes, success_force, eng.workers,
                               chunk_episodes)
        outputs = _scenarios_as_they_finish(eng.run(tasks, desc=f"evaluate {name}", unit="episode", progress=progress),
                                            {sc: sum(1 for t in tasks if t.key[0] == sc) for sc in todo})
        _collect_outputs(outputs, out, name, seed, success_force, records, progress, task)
    ordered = {sc: {**summarize(records[sc]), "success_force": success_force, **task} for sc in scenarios}
    from robosuite_peg.rl.plots import plot_peak_forces

    plot_peak_forces({name: {sc: [r["peak_force_n"] for r in records[sc]] for sc in scenarios}}, out / "peak_forces.png",
                     f"{name}: per-episode peak contact force", limit_n=FORCE_LIMIT_N)
    merge_results(out / "results.json", {name: ordered})
    return ordered


def _validate_counts(episodes, workers, chunk_episodes) -> None:
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers={workers!r} must be an integer >= 1")
    if chunk_episodes is not None:
        episode_chunks(1, 1, 1, chunk_episodes)  # validated before any worker starts


def _saved_records(out: Path, scenarios, name: str, seed: int, episodes: int, success_force: str, task: dict) -> dict:
    """``{scenario: records}`` of the scenarios already finished in ``out`` with these settings (not re-run)."""
    records = {}
    for sc in scenarios:
        path = out / sc / "episodes.json"
        saved = _read_episodes(path)
        if saved.get("policy", name) != name:  # one policy's records per folder: refuse to overwrite another's
            raise ValueError(f"{path} holds the episodes of {saved['policy']!r}; evaluating {name!r} there "
                             f"would overwrite them: give it another --out (out_dir)")
        done = _finished(saved, name, seed, episodes, success_force, task)
        if done is not None:
            records[sc] = done
    return records


def _episode_tasks(spec: PolicySpec, todo: list[str], first: str, episodes: int, seed: int, video_episodes: int,
                   success_force: str, workers: int | None, chunk: int | None) -> list:
    """The units of work: a chunk of episodes of a scenario each, keyed ``(scenario, first episode)``."""
    from robosuite_peg.engine import Task

    tasks = []
    for sc in todo:
        for a, n in episode_chunks(episodes, len(todo), workers, chunk):
            # The F/T trace and the video come from the first episodes of the first scenario.
            args = (spec, sc, n, seed, 1 if sc == first else 0, video_episodes if sc == first else 0, 192, success_force, a)
            tasks.append(Task(run_scenario, args, key=(sc, a), units=n))
    return tasks


def _scenarios_as_they_finish(results, chunks: dict[str, int]):
    """Yields ``(scenario, output)`` as the last chunk of each scenario finishes, its chunks joined in episode order."""
    parts: dict[str, list] = {sc: [] for sc in chunks}
    for task, res in results:
        sc = task.key[0]
        parts[sc].append((task.key[1], res))
        if len(parts[sc]) == chunks[sc]:
            ordered = [r for _, r in sorted(parts.pop(sc), key=lambda p: p[0])]
            yield sc, {"records": [x for r in ordered for x in r["records"]],
                       "traces": [x for r in ordered for x in r["traces"]],
                       "frames": [x for r in ordered for x in r["frames"]],
                       "wall_s": sum(r["wall_s"] for r in ordered)}


def default_eval_dir(condition: str, train_condition: str, checkpoint: str = "final", stochastic: bool = False,
                     search: bool = False) -> str:
    """The folder of a SAC run that an evaluation writes into without ``out_dir``: ``eval``, then
    ``-<condition>`` under another condition than the training one, ``-best`` for the best checkpoint,
    ``-stochastic`` for sampled actions and ``-search`` with the touch search (each result name in a folder of
    its own, so none overwrites another's episodes)."""
    return ("eval" + ("" if condition == train_condition else f"-{condition}")
            + variant_suffix(checkpoint, stochastic, "-", search))


def resolve_search(search: dict | bool | None) -> dict | None:
    """The touch search's full settings (every :class:`~robosuite_peg.policies.SearchConfig` field) from
    ``True`` / a dict of fields to set, or ``None`` for ``None`` / ``False``; bad settings are a clear error."""
    if search is None or search is False:
        return None
    from robosuite_peg.policies import SearchConfig

    return SearchConfig.from_dict({} if search is True else search).to_dict()


def _read_episodes(path: Path) -> dict:
    """A scenario's ``episodes.json`` (``{}`` where there is none)."""
    return json.loads(path.read_text()) if path.exists() else {}


def _finished(saved: dict, name: str, seed: int, episodes: int, success_force: str, task: dict) -> list[dict] | None:
    """The records of a finished scenario run with these settings (``None``: run it), from its ``episodes.json``."""
    if not saved:
        return None
    records = saved.get("records", [])
    same = (saved.get("policy") == name and saved.get("seed") == seed and len(records) == episodes
            and saved.get("success_force", DEFAULT_SUCCESS_FORCE) == success_force
            # Records written before conditions existed are of the paper condition, without task kwargs.
            and saved.get("condition", "paper") == task["condition"] and saved.get("task_kwargs", {}) == task["task_kwargs"]
            and saved.get("probe") == task.get("probe"))
    if not same or not all(k in r for r in records for k in record_fields()):
        return None  # other settings, or written before the force metrics existed
    return records


def _collect_outputs(outputs, out: Path, name: str, seed: int, success_force: str, records: dict, progress: bool,
                     task: dict) -> None:
    from robosuite_peg.rl.plots import plot_episodes, plot_ft_trace

    for sc, res in outputs:
        folder = out / sc
        folder.mkdir(parents=True, exist_ok=True)
        records[sc] = res["records"]
        payload = {"policy": name, "scenario": sc, "seed": seed, "success_force": success_force, **task,
                   "wall_s": round(res["wall_s"], 2), "records": res["records"]}
        tmp = folder / f"episodes.json.{os.getpid()}.tmp"  # per process: two evaluations may share a folder
        tmp.write_text(json.dumps(payload, indent=1) + "\n")
        tmp.replace(folder / "episodes.json")
        plot_episodes(res["records"], folder / "episodes.png", f"{name} on {sc}")
        if res["traces"]:
            tr = res["traces"][0]
            plot_ft_trace(tr, out / "ft_trace.png", f"{name}, {sc}, episode {tr['episode']} ({tr['outcome']}): F/T sensor")
            (out / "ft_trace.json").write_text(json.dumps(tr) + "\n")
        if res["frames"]:
            from robosuite_peg.video import write_video

            # MP4 for players, GIF for report.md to show inline; both at the policy's 10 Hz.
            write_video(out / "rollouts.mp4", res["frames"], fps=10)
            write_video(out / "rollouts.gif", res["frames"], fps=10)
        if progress:
            r = summarize(res["records"])
            lo, hi = r["success_rate_ci95"]
            print(f"  {name} {sc:8s} ({task['condition']}): success {100 * r['success_rate']:5.1f} % [{100 * lo:.0f}, {100 * hi:.0f}] of {r['episodes']}, "
                  f"steps {r['steps']}, peak force median {r['peak_force_n']['median']:.0f} N / p95 "
                  f"{r['peak_force_n']['p95']:.0f} N, {res['wall_s']:.0f} s", flush=True)


def merge_results(path: Path, new: dict) -> dict:
    """Merge ``{policy: {scenario: summary}}`` into the JSON file at ``path`` (atomic write)."""
    data = json.loads(path.read_text()) if path.exists() else {}
    for name, per in new.items():
        data.setdefault(name, {}).update(per)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
    return data
