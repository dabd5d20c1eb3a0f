"""Per-episode force metrics and the per-scenario summary of evaluation records (``results.json``'s fields).

One summariser for the evaluator, the pipeline's report and the study (:func:`summarize`); the evaluator records
each episode with :func:`episode_force_metrics` of its steps' ``info``.
"""

from __future__ import annotations

import numpy as np

from robosuite_peg.environments.peg_in_hole import OUTCOMES
from robosuite_peg.rl.stats import wilson_interval

RECORD_FORCE_FIELDS = ("peak_force_n", "peak_force_10hz_n", "mean_force_n", "time_above_n", "impulse_ns",
                       "success_end", "success_mean")
"""Per-episode force fields of an evaluation record (older records without them are re-run)."""


def episode_force_metrics(infos: list[dict]) -> dict:
    """Force metrics of one episode from its steps' ``info`` dicts (a recorded trace).

    Returns:
        ``peak_force_n``: the largest single-substep force (max of ``info["peak_force_n"]``), N;
        ``peak_force_10hz_n``: the largest 10 Hz reading (max of ``info["mean_force_n"]``, the step's mean), N;
        ``mean_force_n``: the mean over the steps of the 10 Hz reading, N (contact chatters within a step,
        so the end-of-step sample ``contact_force_n`` is a poor average);
        ``time_above_n``: ``{level: s}``, time with the force above each level (sum of ``info["time_above_n"]``);
        ``impulse_ns``: contact impulse, the integral of the force magnitude (sum of ``info["impulse_ns"]``), N s;
        ``success_end`` / ``success_mean``: whether the success test held at some step with the
        end-of-step force / with the step's mean force.
    """
    if not infos:
        raise ValueError("an episode needs at least one step to measure its forces")
    levels = sorted({k for info in infos for k in info["time_above_n"]}, key=float)
    return {
        "peak_force_n": round(max(float(info["peak_force_n"]) for info in infos), 3),
        "peak_force_10hz_n": round(max(float(info["mean_force_n"]) for info in infos), 3),
        "mean_force_n": round(float(np.mean([info["mean_force_n"] for info in infos])), 4),
        "time_above_n": {k: round(sum(float(info["time_above_n"].get(k, 0.0)) for info in infos), 4) for k in levels},
        "impulse_ns": round(sum(float(info["impulse_ns"]) for info in infos), 4),
        "success_end": any(bool(info["success_end"]) for info in infos),
        "success_mean": any(bool(info["success_mean"]) for info in infos),
    }


# ---------------------------------------------------------------------------------------- statistics


def _stats(values) -> dict:
    """Mean, std, min, max, median and 95th percentile (linear interpolation, numpy's default)."""
    v = np.asarray(values, dtype=float)
    return {"mean": round(float(v.mean()), 3), "std": round(float(v.std()), 3), "min": round(float(v.min()), 3),
            "max": round(float(v.max()), 3), "median": round(float(np.median(v)), 3),
            "p95": round(float(np.percentile(v, 95)), 3)}


def summarize(records: list[dict]) -> dict:
    """Per-scenario statistics of episode records (the object stored in ``results.json``).

    Force fields (see :func:`episode_force_metrics` for the per-episode values): ``peak_force_n``,
    ``peak_force_10hz_n``, ``mean_force_n`` and ``impulse_ns`` as statistics (mean, std, min, max,
    median, p95) over the episodes; ``time_above_n`` ``{level: mean s per episode}`` and
    ``time_above_n_stats`` ``{level: statistics}``; ``success_rate_end`` / ``success_rate_mean``, the
    fraction of episodes that succeeded under each force rule.
    """
    if not records:
        raise ValueError("no episodes to summarize")
    n = len(records)
    counts = {o: sum(r["outcome"] == o for r in records) for o in OUTCOMES}
    succ = [r["steps"] for r in records if r["success"]]
    steps_all = [r["steps"] for r in records]
    levels = sorted({k for r in records for k in r["time_above_n"]}, key=float)
    above = {k: _stats([r["time_above_n"].get(k, 0.0) for r in records]) for k in levels}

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
        "peak_force_10hz_n": _stats([r["peak_force_10hz_n"] for r in records]),
        "mean_force_n": _stats([r["mean_force_n"] for r in records]),
        "time_above_n": {k: round(float(np.mean([r["time_above_n"].get(k, 0.0) for r in records])), 4) for k in levels},
        "time_above_n_stats": above,
        "impulse_ns": _stats([r["impulse_ns"] for r in records]),
        "success_rate_end": sum(bool(r["success_end"]) for r in records) / n,
        "success_rate_mean": sum(bool(r["success_mean"]) for r in records) / n,
        "sim_errors": sum(r["sim_error"] is not None for r in records),
    }
