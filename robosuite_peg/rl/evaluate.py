"""The paper's evaluation protocol (Section 3.2) for any policy: SAC runs and the scripted/random baselines.

Scenarios (200-step episodes, the policy acts deterministically):

* ``fixed``: one start drawn from the seed, repeated every episode (friction and sensor noise still
  vary), on the training shape;
* ``random``: a new random start each episode, training shape;
* ``circle`` / ``triangle`` / ``hexagon`` / ``square``: random starts on that shape (for the
  square-trained policy, ``square`` repeats ``random`` on other episodes; the rest test generalisation
  to unseen shapes).

Episode ``i`` of a scenario is seeded from ``(seed, scenario, i)`` only, so every policy meets the
same starts, frictions and noise: comparisons between policies are paired.

Per scenario (:func:`summarize`): outcome counts, success rate with a 95 % Wilson interval, adjustment
steps of the successful episodes (min / median / max), final insertion depth, cumulative (paper)
reward, peak contact force (largest single-substep force, ``info["peak_force_n"]``) and mean contact
force (the mean over the episode of the 10 Hz F/T force reading, noise-free).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robosuite_peg.environments.peg_in_hole import OUTCOMES
from robosuite_peg.models.shapes import SHAPES

SCENARIOS = ("fixed", "random", "circle", "triangle", "hexagon", "square")
"""Valid evaluation scenarios."""
PAPER_SCENARIOS = ("fixed", "random", "circle", "triangle", "hexagon")
"""The scenarios of the paper's Section 3.2 (and of ``results.json``)."""
BASELINE_POLICIES = ("scripted", "random")
"""Policies that need no training (``--policy scripted|random``)."""
EVAL_HORIZON = 200
"""Steps per evaluation episode at most (paper)."""
_SCENARIO_SEED = {s: k for k, s in enumerate(SCENARIOS)}
EPISODE_SEED_STRIDE = 100_003


def validate_scenarios(scenarios) -> tuple[str, ...]:
    scenarios = tuple(scenarios)
    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad or not scenarios:
        raise ValueError(f"scenario {bad[0] if bad else None!r} is unknown; valid scenarios are {list(SCENARIOS)}")
    return scenarios


def episode_seed(seed: int, scenario: str, i: int) -> int:
    """Seed of episode ``i`` of ``scenario`` (independent of the policy)."""
    return int(seed) * 1_000_000_007 % (2**31 - 1) + _SCENARIO_SEED[scenario] * EPISODE_SEED_STRIDE + i


def scenario_shape(scenario: str, train_shape: str) -> str:
    return scenario if scenario in SHAPES else train_shape


# ---------------------------------------------------------------------------------------- policies


@dataclass(frozen=True)
class PolicySpec:
    """What to evaluate: a SAC run directory, or ``"scripted"`` / ``"random"``."""

    policy: str
    device: str = "auto"
    shape: str | None = None
    """Training shape of a baseline policy (default square); a SAC run's own shape otherwise."""

    def open(self) -> Agent:
        if self.policy in BASELINE_POLICIES:
            return BaselineAgent(self.policy, self.shape or "square")
        return SACAgent(self.policy, self.device)


class Agent:
    """An evaluated policy: ``name``, ``state`` and ``shape`` it was trained on, ``reset()`` and ``act()``."""

    name: str
    state: str
    shape: str
    encoder: str | None = None

    def make_env(self, **env_kwargs):
        from robosuite_peg.rl.states import make_state_env

        return make_state_env(self.state, self.encoder, device=getattr(self, "device", "cpu"), **env_kwargs)

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: np.ndarray, task) -> np.ndarray:
        raise NotImplementedError


class SACAgent(Agent):
    """A trained SAC run (``RUN/policy.zip`` + ``RUN/config.json``), acting deterministically."""

    def __init__(self, run_dir: str | Path, device: str = "auto"):
        from stable_baselines3 import SAC

        from robosuite_peg.fusion.train import resolve_device
        from robosuite_peg.rl.train import check_encoder, read_run_config

        run = Path(run_dir)
        record = read_run_config(run)
        if not (run / "policy.zip").is_file():
            raise ValueError(f"{run} has no policy.zip (training did not finish; resume it with robosuite-peg train-sac --resume)")
        self.config = record["config"]
        self.encoder = check_encoder(record, run)
        self.device = str(resolve_device(device))
        try:
            self.model = SAC.load(run / "policy.zip", device=self.device)
        except Exception as exc:  # noqa: BLE001  (SB3/zipfile/torch raise many types for a bad file)
            raise ValueError(f"{run / 'policy.zip'} is not a loadable SB3 SAC model ({type(exc).__name__}: {exc})") from exc
        self.state, self.shape = self.config.state, self.config.shape
        self.name = f"{self.state}_sac"
        self.run = run

    def act(self, obs, task):
        return self.model.predict(obs, deterministic=True)[0]


class BaselineAgent(Agent):
    """The scripted inserter (privileged tip and hole positions, noisy F/T) or uniform random actions."""

    def __init__(self, name: str, shape: str):
        from robosuite_peg.fusion.preprocess import FORCE_SCALE_N
        from robosuite_peg.policies import RandomPolicy, ScriptedInserter

        if shape not in SHAPES:
            raise ValueError(f"shape={shape!r}; valid shapes are {list(SHAPES)}")
        self.name, self.shape, self.state = name, shape, "pose_ft"
        self._force_scale = FORCE_SCALE_N
        self._scripted = ScriptedInserter() if name == "scripted" else None
        self._random = RandomPolicy
        self._policy = None

    def reset(self, seed: int) -> None:
        self._policy = self._scripted if self._scripted is not None else self._random(seed)
        self._policy.reset()

    def act(self, obs, task):
        # pose_ft state: obs[6:9] is the noisy force reading / FORCE_SCALE_N.
        return self._policy(task, np.asarray(obs[6:9], dtype=float) * self._force_scale)


# ---------------------------------------------------------------------------------------- episodes


def run_scenario(spec: PolicySpec, scenario: str, episodes: int, seed: int, trace_episodes: int = 0,
                 video_episodes: int = 0, video_size: int = 192) -> dict:
    """Run ``episodes`` of ``scenario``; returns ``{"records", "traces", "frames", "wall_s"}``."""
    agent = spec.open()
    shape = scenario_shape(scenario, agent.shape)
    env = agent.make_env(peg_shape=shape, horizon=EVAL_HORIZON, sensor_noise="default")
    task = env.unwrapped.robosuite_env
    model = getattr(agent, "model", None)
    if model is not None and model.observation_space.shape != env.observation_space.shape:
        env.close()
        raise ValueError(f"{agent.run / 'policy.zip'} expects observations of shape {model.observation_space.shape}, "
                         f"but state {agent.state!r} gives {env.observation_space.shape}")
    t0 = time.perf_counter()
    fixed_start = None
    if scenario == "fixed":
        env.reset(seed=episode_seed(seed, scenario, 10**6))
        fixed_start = task.start_pos.copy()
    records, traces, frames = [], [], []
    try:
        for i in range(episodes):
            s = episode_seed(seed, scenario, i)
            options = None if fixed_start is None else {"start_pos": fixed_start}
            obs, _ = env.reset(seed=s, options=options)
            agent.reset(s)
            total, peak, forces = 0.0, 0.0, []
            trace = {"ft": [], "depth_mm": []} if i < trace_episodes else None
            info = {}
            for _ in range(EVAL_HORIZON):
                obs, reward, terminated, truncated, info = env.step(agent.act(obs, task))
                total += reward
                peak = max(peak, info["peak_force_n"])
                # The 10 Hz F/T reading (noise-free, mean over the step's substeps): contact chatters
                # within a step, so the end-of-step sample ``contact_force_n`` is a poor average.
                forces.append(float(np.linalg.norm(task.ft_true[:3])))
                if trace is not None:
                    trace["ft"].append(task.ft_true.round(4).tolist())
                    trace["depth_mm"].append(round(info["insertion_depth_mm"], 3))
                if i < video_episodes:
                    frames.append(task._render_camera(task.camera_names[0], video_size, video_size)[0]
                                  if task.use_camera_obs else _render_front(task, video_size))
                if terminated or truncated:
                    break
            records.append({
                "episode": i, "seed": s, "shape": shape, "start_pos": task.start_pos.round(5).tolist(),
                "outcome": info["outcome"], "success": bool(info["is_success"]), "steps": int(info["step"]),
                "final_depth_mm": round(info["insertion_depth_mm"], 3), "final_distance_mm": round(info["distance_mm"], 3),
                "cumulative_reward": round(total, 3), "peak_force_n": round(peak, 3),
                "mean_force_n": round(float(np.mean(forces)), 4), "sim_error": info.get("sim_error"),
            })
            if trace is not None:
                trace.update(episode=i, outcome=info["outcome"], shape=shape)
                traces.append(trace)
    finally:
        env.close()
    return {"records": records, "traces": traces, "frames": frames, "wall_s": time.perf_counter() - t0}


def _render_front(task, size: int) -> np.ndarray:
    """A frame of the task camera for envs built without camera observations."""
    if task.sim._render_context_offscreen is None:
        from robosuite.utils.binding_utils import MjRenderContextOffscreen

        MjRenderContextOffscreen(task.sim, device_id=-1)
    return task._render_camera("workspace", size, size)[0]


# ---------------------------------------------------------------------------------------- statistics


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion (sensible at 0 % and 100 %, unlike the normal one)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)  # exact at the ends (no 0.9999999)
    return (lo, hi)


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"mean": round(float(v.mean()), 3), "std": round(float(v.std()), 3), "min": round(float(v.min()), 3),
            "max": round(float(v.max()), 3)}


def summarize(records: list[dict]) -> dict:
    """Per-scenario statistics of episode records (the object stored in ``results.json``)."""
    if not records:
        raise ValueError("no episodes to summarize")
    n = len(records)
    counts = {o: sum(r["outcome"] == o for r in records) for o in OUTCOMES}
    succ = [r["steps"] for r in records if r["success"]]
    steps_all = [r["steps"] for r in records]

    def span(x):
        return None if not x else {"min": int(np.min(x)), "median": float(np.median(x)), "max": int(np.max(x))}

    return {
        "episodes": n,
        **counts,
        "success_rate": counts["success"] / n,
        "success_rate_ci95": [round(x, 4) for x in wilson_interval(counts["success"], n)],
        "steps": span(succ),
        "steps_all_episodes": span(steps_all),
        "final_depth_mm": _stats([r["final_depth_mm"] for r in records]),
        "cumulative_reward": _stats([r["cumulative_reward"] for r in records]),
        "peak_force_n": _stats([r["peak_force_n"] for r in records]),
        "mean_force_n": _stats([r["mean_force_n"] for r in records]),
        "sim_errors": sum(r["sim_error"] is not None for r in records),
    }


# ---------------------------------------------------------------------------------------- driver


def evaluate(policy: str, scenarios=SCENARIOS, episodes: int = 50, seed: int = 0, out_dir: str | Path | None = None,
             workers: int = 1, device: str = "auto", shape: str | None = None, video_episodes: int = 3,
             progress: bool = False, name: str | None = None) -> dict:
    """Evaluate ``policy`` (a SAC run dir, ``"scripted"`` or ``"random"``) on ``scenarios``.

    Writes into ``out_dir`` (default ``RUN/eval`` for a SAC run): ``<scenario>/episodes.json`` and
    ``<scenario>/episodes.png`` (Figs. 7, 9-12 style), ``ft_trace.png`` (Fig. 8, first episode of the
    first scenario), ``rollouts.gif`` (the first ``video_episodes`` episodes of the first scenario), and
    ``results.json`` (``{name: {scenario: summary}}``, merged with what is already there).
    Returns ``{scenario: summary}``. Finished scenarios (same policy, episodes and seed) are not re-run.
    """
    scenarios = validate_scenarios(scenarios)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    if workers < 1:
        raise ValueError(f"workers={workers!r} must be >= 1")
    spec = PolicySpec(str(policy), device, shape)
    agent = spec.open()  # validates the policy (and its encoder) before any worker starts
    name = name or agent.name
    if out_dir is None:
        if isinstance(agent, SACAgent):
            out_dir = agent.run / "eval"
        else:
            raise ValueError(f"--policy {policy} needs --out (where to write its results)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    del agent

    results, todo = {}, []
    for sc in scenarios:
        done = out / sc / "episodes.json"
        if done.exists():
            saved = json.loads(done.read_text())
            if saved.get("policy") == name and saved.get("seed") == seed and len(saved.get("records", [])) == episodes:
                results[sc] = summarize(saved["records"])
                continue
        todo.append(sc)
    first = scenarios[0]
    jobs = {sc: (spec, sc, episodes, seed, 1 if sc == first else 0, video_episodes if sc == first else 0) for sc in todo}
    if workers == 1 or len(todo) <= 1:
        outputs = ((sc, run_scenario(*args)) for sc, args in jobs.items())
        _collect_outputs(outputs, out, name, seed, results, progress)
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
            futures = {sc: pool.submit(run_scenario, *args) for sc, args in jobs.items()}
            _collect_outputs(((sc, f.result()) for sc, f in futures.items()), out, name, seed, results, progress)
    ordered = {sc: results[sc] for sc in scenarios}
    merge_results(out / "results.json", {name: ordered})
    return ordered


def _collect_outputs(outputs, out: Path, name: str, seed: int, results: dict, progress: bool) -> None:
    from robosuite_peg.rl.plots import plot_episodes, plot_ft_trace

    for sc, res in outputs:
        folder = out / sc
        folder.mkdir(parents=True, exist_ok=True)
        records = res["records"]
        payload = {"policy": name, "scenario": sc, "seed": seed, "wall_s": round(res["wall_s"], 2), "records": records}
        tmp = folder / "episodes.json.tmp"
        tmp.write_text(json.dumps(payload, indent=1) + "\n")
        tmp.replace(folder / "episodes.json")
        plot_episodes(records, folder / "episodes.png", f"{name} on {sc}")
        if res["traces"]:
            tr = res["traces"][0]
            plot_ft_trace(tr, out / "ft_trace.png", f"{name}, {sc}, episode {tr['episode']} ({tr['outcome']}): F/T sensor")
            (out / "ft_trace.json").write_text(json.dumps(tr) + "\n")
        if res["frames"]:
            import imageio.v2 as imageio

            imageio.mimsave(out / "rollouts.gif", [np.asarray(f) for f in res["frames"]], duration=0.1, loop=0)
        results[sc] = summarize(records)
        if progress:
            r = results[sc]
            lo, hi = r["success_rate_ci95"]
            print(f"  {name} {sc:8s}: success {100 * r['success_rate']:5.1f} % [{100 * lo:.0f}, {100 * hi:.0f}] of {r['episodes']}, "
                  f"steps {r['steps']}, {res['wall_s']:.0f} s", flush=True)


def merge_results(path: Path, new: dict) -> dict:
    """Merge ``{policy: {scenario: summary}}`` into the JSON file at ``path`` (atomic write)."""
    data = json.loads(path.read_text()) if path.exists() else {}
    for name, per in new.items():
        data.setdefault(name, {}).update(per)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
    return data
