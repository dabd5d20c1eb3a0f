"""The study's driver: :func:`run_study`, its state file (``study_state.json``) and the kill hook of the tests."""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import replace
from pathlib import Path

from robosuite_peg.engine import Engine, Task, engine_is_distributed, open_engine
from robosuite_peg.rl.states import get_state
from robosuite_peg.study.config import PROBES, StudyConfig, get_study_preset
from robosuite_peg.study.estimate import estimate, format_estimate
from robosuite_peg.study.report import aggregate, write_study_report
from robosuite_peg.study.trials import (
    _collect_unit,
    _encoder_unit,
    _finished_trial,
    _write_json,
    run_trial,
    trial_dir,
    trial_key,
)

STATE_FORMAT = "robosuite_peg.study_state"
KILL_AFTER_ENV = "ROBOSUITE_PEG_STUDY_EXIT_AFTER"
"""Environment variable of the test hook: exit after this many trials have finished in this process."""
KILL_EXIT_CODE = 75


def _config_sha(config: StudyConfig) -> str:
    return hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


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

    config = get_study_preset(config) if isinstance(config, str) else config
    resolve_device(device)
    if workers is None and not engine_is_distributed(engine):  # a cluster engine sizes itself to the cluster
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

    with open_engine(engine, workers, ray_address) as eng:
        _datasets_and_encoders(run, config, state, eng, device, progress)
        tasks = _trial_tasks(run, config, sha, eng, device)
        if progress and tasks:
            print(f"[study] {len(tasks)} trials to run ({len(config.trials()) - len(tasks)} finished earlier)", flush=True)
        _run_trials(run, config, state, eng, tasks, progress, kill_after)
    study = aggregate(run, config)
    _write_json(run / "study.json", study)
    write_study_report(run, config, study, state)
    return study


def _datasets_and_encoders(run: Path, config: StudyConfig, state: dict, eng: Engine, device: str, progress: bool) -> None:
    """Each condition's dataset, then its encoders (units of ``eng``); each one recorded in the state file when done."""
    from robosuite_peg.pipeline import trial_resources

    def stage(key: str, fn) -> None:
        if state["stages"].get(key, {}).get("done"):
            return
        if progress:
            print(f"[study] {key} ...", flush=True)
        t0 = time.perf_counter()
        info = fn()
        state["stages"][key] = {"done": True, "wall_s": round(time.perf_counter() - t0, 1), **({"summary": info} if info else {})}
        _write_json(run / "study_state.json", state)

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


def _trial_tasks(run: Path, config: StudyConfig, sha: str, eng: Engine, device: str) -> list[Task]:
    """The trials not finished yet, as units of ``eng``."""
    from robosuite_peg.pipeline import SAC_GPU_SHARE, trial_resources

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
                                      config.eval_seed, device, config.checkpoint, config.search, config.stochastic),
                          key=key, resources=trial_resources(eng, device, 1, SAC_GPU_SHARE)))
    return tasks


def _run_trials(run: Path, config: StudyConfig, state: dict, eng: Engine, tasks: list[Task], progress: bool,
                kill_after: int | None) -> None:
    """Run ``tasks``, one line per finished trial in the state file; the test hook exits after ``kill_after``."""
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
