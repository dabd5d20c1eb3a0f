"""Per-episode force metrics and the per-scenario summary of evaluation records (``results.json``'s fields).

One summariser for the evaluator, the pipeline's report and the study (:func:`summarize`); the evaluator records
each episode with :func:`episode_force_metrics` of its steps' ``info``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robosuite_peg.environments.peg_in_hole import OUTCOMES
from robosuite_peg.registry import Registry
from robosuite_peg.rl.stats import wilson_interval


def _stats(values) -> dict:
    """Mean, std, min, max, median and 95th percentile (linear interpolation, numpy's default)."""
    v = np.asarray(values, dtype=float)
    return {"mean": round(float(v.mean()), 3), "std": round(float(v.std()), 3), "min": round(float(v.min()), 3),
            "max": round(float(v.max()), 3), "median": round(float(np.median(v)), 3),
            "p95": round(float(np.percentile(v, 95)), 3)}


@dataclass(frozen=True)
class EpisodeMetric:
    """One per-episode metric: measured from an episode's steps' ``info`` dicts, summarised over a scenario.

    Attributes:
        name: the episode record's field (``episodes.json``).
        measure: ``measure(infos) -> value`` (JSON-serialisable), ``infos`` the episode's steps' ``info``.
        summarize: ``summarize(values) -> {field: value}``, the fields it adds to the scenario summary
            (``results.json``); default ``{name: statistics}`` (mean, std, min, max, median, p95).
        label: a column of the report's "Other metrics" table (``"{label}: median"`` of the statistics); ``None``
            for the built-in force metrics, which the report's force table shows.
    """

    name: str
    measure: Callable[[list[dict]], object]
    summarize: Callable[[list], dict] | None = None
    label: str | None = None

    def summary(self, values: list) -> dict:
        return {self.name: _stats(values)} if self.summarize is None else self.summarize(values)


METRICS: Registry = Registry("metric", item_type=EpisodeMetric)
"""The per-episode metrics by record field, in the order they are recorded and summarised."""


def register_metric(metric: EpisodeMetric, overwrite: bool = False) -> EpisodeMetric:
    """Add a metric: the evaluator records it per episode, :func:`summarize` adds its fields, the report shows a
    labelled one (docs/extending.md). ``overwrite`` replaces one of the same name (else ``ValueError``)."""
    return METRICS.register(getattr(metric, "name", None), metric, overwrite)


def unregister_metric(name: str) -> None:
    """Remove a registered metric (tests that register one clean up with this)."""
    METRICS.unregister(name)


def record_fields() -> tuple[str, ...]:
    """The metric fields every evaluation record has (older records without one are re-run)."""
    return tuple(METRICS)


def _time_above(infos: list[dict]) -> dict:
    levels = sorted({k for info in infos for k in info["time_above_n"]}, key=float)
    return {k: round(sum(float(info["time_above_n"].get(k, 0.0)) for info in infos), 4) for k in levels}


def _time_above_summary(values: list[dict]) -> dict:
    levels = sorted({k for v in values for k in v}, key=float)
    return {"time_above_n": {k: round(float(np.mean([v.get(k, 0.0) for v in values])), 4) for k in levels},
            "time_above_n_stats": {k: _stats([v.get(k, 0.0) for v in values]) for k in levels}}


def _rate(field: str):
    return lambda values: {field: sum(bool(v) for v in values) / len(values)}


for _metric in (
    # The largest single-substep force, N.
    EpisodeMetric("peak_force_n", lambda infos: round(max(float(i["peak_force_n"]) for i in infos), 3)),
    # The largest 10 Hz reading (the step's mean force), N.
    EpisodeMetric("peak_force_10hz_n", lambda infos: round(max(float(i["mean_force_n"]) for i in infos), 3)),
    # The mean over the steps of the 10 Hz reading, N (contact chatters within a step, so the end-of-step
    # sample ``contact_force_n`` is a poor average).
    EpisodeMetric("mean_force_n", lambda infos: round(float(np.mean([i["mean_force_n"] for i in infos])), 4)),
    # {level: s} with the force above each level.
    EpisodeMetric("time_above_n", _time_above, _time_above_summary),
    # The contact impulse, the integral of the force magnitude, N s.
    EpisodeMetric("impulse_ns", lambda infos: round(sum(float(i["impulse_ns"]) for i in infos), 4)),
    # Whether the success test held at some step with the end-of-step force / with the step's mean force.
    EpisodeMetric("success_end", lambda infos: any(bool(i["success_end"]) for i in infos), _rate("success_rate_end")),
    EpisodeMetric("success_mean", lambda infos: any(bool(i["success_mean"]) for i in infos), _rate("success_rate_mean")),
):
    register_metric(_metric)

RECORD_FORCE_FIELDS = record_fields()
"""The built-in metric fields (:func:`record_fields` also has the registered ones)."""


def episode_force_metrics(infos: list[dict]) -> dict:
    """Every registered metric of one episode from its steps' ``info`` dicts (a recorded trace).

    The built-in ones: ``peak_force_n``, the largest single-substep force (max of ``info["peak_force_n"]``), N;
    ``peak_force_10hz_n``, the largest 10 Hz reading (max of ``info["mean_force_n"]``), N; ``mean_force_n``,
    the mean of the 10 Hz reading, N; ``time_above_n``, ``{level: s}`` (sum of ``info["time_above_n"]``);
    ``impulse_ns``, N s (sum of ``info["impulse_ns"]``); ``success_end`` / ``success_mean``, whether the
    success test held at some step with the end-of-step force / with the step's mean force.
    """
    if not infos:
        raise ValueError("an episode needs at least one step to measure its forces")
    return {name: metric.measure(infos) for name, metric in METRICS.items()}


# ---------------------------------------------------------------------------------------- statistics


def summarize(records: list[dict]) -> dict:
    """Per-scenario statistics of episode records (the object stored in ``results.json``).

    Force fields (see :func:`episode_force_metrics` for the per-episode values): ``peak_force_n``,
    ``peak_force_10hz_n``, ``mean_force_n`` and ``impulse_ns`` as statistics (mean, std, min, max,
    median, p95) over the episodes; ``time_above_n`` ``{level: mean s per episode}`` and
    ``time_above_n_stats`` ``{level: statistics}``; ``success_rate_end`` / ``success_rate_mean``, the
    fraction of episodes that succeeded under each force rule; then the fields of every metric registered
    with :func:`register_metric`.
    """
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
        **{field: value for name, metric in METRICS.items() if all(name in r for r in records)  # older records: skipped
           for field, value in metric.summary([r[name] for r in records]).items()},
        "sim_errors": sum(r["sim_error"] is not None for r in records),
    }
