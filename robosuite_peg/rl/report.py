"""``RUN/report.md`` of a pipeline run: our numbers beside the paper's, the figures, configs and commands."""

from __future__ import annotations

import json
import platform
from pathlib import Path

from robosuite_peg.rl.evaluate import FORCE_LIMIT_N, PAPER_SCENARIOS

PAPER_SUCCESS = {"fixed": 1.00, "random": 1.00, "circle": 1.00, "triangle": 0.84, "hexagon": 0.98}
"""Success rates of the paper's fused-state SAC policy (Section 3.2, 50 episodes each)."""
PAPER_STEPS = {"fixed": "~50-150", "random": "~40-150"}
PAPER_FUSION_LOSSES = {"total": 1.5e-3, "rgb": 8.7e-4, "depth": 6.3e-4, "pose": 1.05e-5}
POLICY_LABELS = {
    "scripted": "scripted inserter (privileged)",
    "random": "random actions",
}
"""Labels of the untrained baselines; a SAC policy ``<state>_sac`` takes its state's registry label (:func:`policy_label`)."""


def policy_label(name: str) -> str:
    """The report label of a policy name in ``results.json`` (``<state>_sac``, ``scripted``, ``random``)."""
    from robosuite_peg.rl.states import STATES, get_state

    if name in POLICY_LABELS:
        return POLICY_LABELS[name]
    if name.endswith("_sac") and name[:-4] in STATES:
        return get_state(name[:-4]).label or name
    return name


def _pct(r: dict | None) -> str:
    if not r:
        return "-"
    lo, hi = r["success_rate_ci95"]
    return f"{100 * r['success_rate']:.0f} % [{100 * lo:.0f}-{100 * hi:.0f}]"


def _steps(r: dict) -> str:
    s = r.get("steps")
    return "-" if not s else f"{s['min']} / {s['median']:.0f} / {s['max']}"


def _rel(run: Path, path: Path) -> str:
    return str(path.relative_to(run))


def _level_key(r: dict, level: float) -> str | None:
    """The ``time_above_n`` key of ``level`` N in a summary (keys are the env's levels, e.g. ``"50"``)."""
    return next((k for k in r.get("time_above_n", {}) if float(k) == level), None)


def force_table(results: dict, scenarios: list[str], limit_n: float = FORCE_LIMIT_N) -> list[str]:
    """Markdown rows of the force metrics per policy x scenario (summaries without them are skipped)."""
    lines = ["| policy | scenario | peak force N, median | peak force N, p95 | 10 Hz peak N, p95 | "
             f"time > {limit_n:g} N, s per episode | success (end force) | success (mean force) |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for name, per in results.items():
        for s in scenarios:
            r = per.get(s)
            if not r or "peak_force_10hz_n" not in r:
                continue
            key = _level_key(r, limit_n)
            above = "-" if key is None else f"{r['time_above_n'][key]:.3f}"
            lines.append(f"| {policy_label(name)} | {s} | {r['peak_force_n']['median']:.1f} | "
                         f"{r['peak_force_n']['p95']:.1f} | {r['peak_force_10hz_n']['p95']:.1f} | {above} | "
                         f"{100 * r['success_rate_end']:.0f} % | {100 * r['success_rate_mean']:.0f} % |")
    return lines if len(lines) > 2 else []


def metrics_table(results: dict, scenarios: list[str]) -> list[str]:
    """Markdown rows of the registered metrics with a ``label`` (:func:`robosuite_peg.rl.metrics.register_metric`):
    the median of each per policy x scenario (summaries without them are skipped); no rows, no table."""
    from robosuite_peg.rl.metrics import METRICS

    shown = [m for m in METRICS.values() if m.label is not None]
    if not shown:
        return []
    lines = ["| policy | scenario | " + " | ".join(f"{m.label}, median" for m in shown) + " |",
             "|---|---|" + "---:|" * len(shown)]
    for name, per in results.items():
        for s in scenarios:
            r = per.get(s)
            if r and all(isinstance(r.get(m.name), dict) and "median" in r[m.name] for m in shown):
                lines.append(f"| {policy_label(name)} | {s} | " + " | ".join(f"{r[m.name]['median']:.3g}" for m in shown) + " |")
    return lines if len(lines) > 2 else []


def _episode_peaks(run: Path, results: dict, scenarios: list[str]) -> dict:
    """``{policy: {scenario: [peak force per episode]}}`` from the evaluation records under ``run/eval``."""
    peaks = {}
    for name in results:
        for s in scenarios:
            path = run / "eval" / name / s / "episodes.json"
            if path.exists():
                recs = json.loads(path.read_text()).get("records", [])
                peaks.setdefault(name, {})[s] = [r["peak_force_n"] for r in recs if "peak_force_n" in r]
    return peaks


def hole_probe_text(probe: dict) -> str | None:
    """One sentence on the hole-position probe of a fusion run's ``metrics.json`` (``None``: not in it)."""
    if "hole_xy_r2" not in probe:
        return None
    if probe["hole_xy_r2"] is None:
        return f"Hole-position probe: none ({probe.get('hole_xy_note') or 'the hole does not move'})."
    text = (f"Hole-position probe (the hole's x, y from the frozen code): R^2 {probe['hole_xy_r2']:.3f} "
            f"(RMSE {probe['hole_xy_rmse_mm']:.1f} mm; the hole's std on the test split "
            f"{' / '.join(f'{v:.1f}' for v in probe['hole_xy_std_mm'])} mm in x / y).")
    if probe.get("hole_yaw_rmse_deg") is not None:
        text += (f" Its yaw: RMSE {probe['hole_yaw_rmse_deg']:.2f} deg (std {probe['hole_yaw_std_deg']:.2f} deg)"
                 + (f", the hole head's {probe['hole_head_yaw_rmse_deg']:.2f} deg"
                    if probe.get("hole_head_yaw_rmse_deg") is not None else "") + ".")
    return text


def _task_flags(preset) -> str:
    """The CLI flags of the preset's condition and task kwargs (empty for the default paper condition)."""
    flags = "" if preset.condition == "paper" else f" --condition {preset.condition}"
    if preset.task_kwargs:
        flags += f" --task-kwargs '{json.dumps(preset.task_kwargs)}'"
    return flags


def _header(run: Path, preset, state: dict) -> list[str]:
    """The title, how the run was made, the machine and the stages' wall times."""
    import torch

    flags = _task_flags(preset)
    lines = [f"# robosuite_peg pipeline report: preset `{preset.name}`, condition `{preset.condition}`", ""]
    lines += [f"{preset.description}. Made by `robosuite-peg pipeline --preset {preset.name}{flags} --out {run}`; "
              "every number below was measured in this run.", ""]
    lines += [f"Task condition of every stage (dataset, encoder, SAC, evaluation): `{preset.condition}`"
              + (f", task kwargs `{json.dumps(preset.task_kwargs)}`" if preset.task_kwargs else "") + ".", ""]
    lines += [f"Machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
              f"Python {platform.python_version()}, torch {torch.__version__}.", ""]

    lines += ["## Stages", "", "| stage | wall time | notes |", "|---|---:|---|"]
    total = 0.0
    for stage, entry in state["stages"].items():
        total += entry["wall_s"]
        note = ""
        if stage == "collect" and "summary" in entry:
            note = f"{entry['summary']['samples']} samples, {entry['summary']['episodes']} episodes"
        if stage == "sac" and "summary" in entry:
            note = ", ".join(f"{s}: {m['timesteps']} steps in {m['wall_s'] / 60:.1f} min" for s, m in entry["summary"].items())
        lines.append(f"| {stage} | {entry['wall_s'] / 60:.1f} min | {note} |")
    lines += [f"| **total** (before this report) | **{total / 60:.1f} min** | |", ""]
    return lines


def _success_section(results: dict, preset, scenarios: list[str]) -> list[str]:
    """Success per policy x scenario beside the paper's, then each policy's outcome table."""
    lines = ["## Success rate per scenario (95 % Wilson interval)", "",
              f"{preset.eval_episodes} episodes per scenario"
              + (f" ({preset.reference_eval_episodes} for the scripted and random references)"
                 if preset.episodes_of("random") != preset.eval_episodes else "")
              + f", 200-step limit, seed {preset.eval_seed}; every policy "
              "meets the same starts, frictions and sensor noise. `fixed`: one start repeated; `random`: random starts; "
              "shape columns: the square-trained policy on that shape with random starts.", ""]
    lines += ["| policy | " + " | ".join(scenarios) + " |", "|---|" + "---:|" * len(scenarios)]
    paper_label = "**paper** (fused-state SAC)" if preset.condition == "paper" else "**paper** (fused-state SAC, paper condition)"
    lines.append(f"| {paper_label} | " + " | ".join(
        f"{100 * PAPER_SUCCESS[s]:.0f} %" if s in PAPER_SUCCESS else "-" for s in scenarios) + " |")
    for name, per in results.items():
        lines.append(f"| {policy_label(name)} | " + " | ".join(_pct(per.get(s)) for s in scenarios) + " |")
    lines += ["", "![success rates](comparison.png)", ""]

    for name, per in results.items():
        lines += [f"### {policy_label(name)} (`{name}`)", "",
                  "| scenario | success | inserted | contact | failure | steps of successes min / median / max | "
                  "final depth mm (mean) | cumulative reward (mean) | peak force N (mean / max) | mean force N |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for s in scenarios:
            r = per.get(s)
            if not r:
                continue
            lines.append(f"| {s} | {r['success']} | {r['inserted']} | {r['contact']} | {r['failure']} | {_steps(r)} | "
                         f"{r['final_depth_mm']['mean']:.1f} | {r['cumulative_reward']['mean']:.0f} | "
                         f"{r['peak_force_n']['mean']:.1f} / {r['peak_force_n']['max']:.1f} | {r['mean_force_n']['mean']:.2f} |")
        lines.append("")

    return lines


def _forces_section(run: Path, results: dict, scenarios: list[str]) -> list[str]:
    """The contact-force table, the registered metrics' table and the peak-force plot."""
    lines = []
    table = force_table(results, scenarios)
    if table:
        rules = sorted({r.get("success_force", "end") for per in results.values() for r in per.values()})
        lines += ["## Contact forces", "",
                  "Per episode: the peak of the single-substep (2 ms) force and of the 10 Hz F/T reading (the step's mean), "
                  f"and the time the force spent above {FORCE_LIMIT_N:g} N (a UR controller's minimum tool-force limit); "
                  "the table gives their median / 95th percentile / mean over the episodes. The success test (depth > 30 mm "
                  "inside the footprint, force < 2 N) reads the end-of-step force (`end`, the paper's) or the step's mean "
                  "force (`mean`); an episode counts under a rule if the test held at some step. Success and termination "
                  f"in this run follow `{'`, `'.join(rules)}`.", ""]
        lines += table + [""]
        peaks = _episode_peaks(run, results, scenarios)
        if peaks:
            from robosuite_peg.rl.plots import plot_peak_forces

            plot_peak_forces(peaks, run / "force_peaks.png", "per-episode peak contact force", limit_n=FORCE_LIMIT_N)
            lines += ["![peak forces](force_peaks.png)", ""]
    other = metrics_table(results, scenarios)
    if other:
        lines += ["## Other metrics", "", "Registered with `robosuite_peg.rl.metrics.register_metric` (docs/extending.md).", ""]
        lines += other + [""]

    return lines


def _figures_section(run: Path, scenarios: list[str]) -> list[str]:
    """The fused-state policy's episode figures, F/T trace and rollout video."""
    lines = []
    name = "fusion_sac"
    ev = run / "eval" / name
    if ev.exists():
        lines += ["## Figures of the fused-state policy", ""]
        for s in scenarios:
            if (ev / s / "episodes.png").exists():
                fig = {"fixed": "Fig. 7", "random": "Fig. 9", "circle": "Fig. 10", "triangle": "Fig. 11", "hexagon": "Fig. 12"}.get(s, "")
                lines += [f"{s} {f'(paper {fig})' if fig else ''}: ![{s}]({_rel(run, ev / s / 'episodes.png')})", ""]
        if (ev / "ft_trace.png").exists():
            lines += [f"Force/torque of one episode (paper Fig. 8): ![F/T]({_rel(run, ev / 'ft_trace.png')})", ""]
        if (ev / "rollouts.gif").exists():
            lines += [f"Camera view of evaluation episodes: ![rollouts]({_rel(run, ev / 'rollouts.gif')})", ""]
            if (ev / "rollouts.mp4").exists():
                lines += [f"The same as MP4: [rollouts.mp4]({_rel(run, ev / 'rollouts.mp4')})", ""]

    return lines


def _training_section(run: Path) -> list[str]:
    """One row per SAC run (recipe, first success, periodic evaluations) and its curves."""
    lines = ["## Training (paper Fig. 6)", "", "| state | recipe | steps | episodes | first success (episode) | "
              "training success, last 20 episodes | periodic evaluations (success, %) | wall time | updates/s |",
              "|---|---|---:|---:|---:|---:|---|---:|---:|"]
    for sac in sorted((run / "sac").glob("*/metrics.json")):
        m = json.loads(sac.read_text())
        rate = m["train_success_rate_last20"]
        curve = m.get("periodic_eval", {})
        points = ", ".join(f"{t // 1000}K: {100 * v:.0f}" for t, v in zip(curve.get("timesteps", []),
                                                                         curve.get("success_rate", []), strict=False))
        lines.append(f"| {m['state']} | {m.get('recipe', 'paper')} | {m['timesteps']} | {m['episodes']} | "
                     f"{m['first_success_episode'] or '-'} | {'-' if rate is None else f'{100 * rate:.0f} %'} | "
                     f"{points or '-'} | {m['wall_s'] / 60:.1f} min | {m['gradient_updates'] / max(m['wall_s'], 1e-9):.0f} |")
    lines.append("")
    for sac in sorted((run / "sac").glob("*/training_curves.png")):
        lines += [f"![{sac.parent.name}]({_rel(run, sac)})", ""]
    lines += ["The paper's policy first succeeded at training episode ~50 and converged after ~220 episodes.", ""]

    return lines


def _fusion_section(run: Path) -> list[str]:
    """The fusion network's test losses beside the paper's Table 1, and its probes."""
    lines = []
    fm = run / "fusion" / "metrics.json"
    if fm.exists():
        m = json.loads(fm.read_text())
        t, p = m["test"], m.get("probe", {})
        lines += ["## Fusion network (paper Table 1)", "",
                  "| loss (test split) | ours | paper |", "|---|---:|---:|"]
        for k in ("total", "rgb", "depth", "pose"):
            lines.append(f"| {k} | {t[k]:.3g} | {PAPER_FUSION_LOSSES[k]:.3g} |")
        lines += ["", "The losses are not directly comparable: ours are endpoint errors of depth normalised to "
                  "[0, 1] over 0.2-1.6 m, RGB in [0, 1], and a standardised-pose MSE; the paper does not state its units.", ""]
        if p:
            lines += [f"Linear probe of the frozen 128-d code (test split): tip-to-target offset R^2 {p['target_offset_r2']:.3f} "
                      f"(RMSE {p['target_offset_rmse_mm']:.1f} mm), contact accuracy {p['contact_accuracy']:.3f} "
                      f"(majority class {p['contact_majority_accuracy']:.3f}).", ""]
            hole = hole_probe_text(p)
            if hole:
                lines += [hole, ""]
        lines += [f"![fusion losses]({_rel(run, run / 'fusion' / 'loss_curves.png')})", ""]

    return lines


def _commands_section(run: Path, preset, results: dict, scenarios: list[str]) -> list[str]:
    """The configuration and the command of each stage."""
    lines = []
    flags = _task_flags(preset)
    lines += ["## Configuration", "", "```json", json.dumps(preset.to_dict(), indent=2), "```", ""]
    from robosuite_peg.rl.states import get_state

    lines += ["## Commands", "", "Each stage can be re-run by hand (the pipeline calls the same code):", "", "```sh",
              f"robosuite-peg collect --out {run}/data --samples {preset.collect.samples} --workers {preset.workers} "
              f"--seed {preset.collect.seed}{flags}",
              f"robosuite-peg train-fusion --data {run}/data --out {run}/fusion --epochs {preset.fusion.epochs} "
              f"--batch-size {preset.fusion.batch_size}"]
    for s in ("fusion", *preset.baselines):
        cfg = preset.sac_config(s)
        enc = f" --encoder {run}/fusion/fusion.pt" if get_state(s).needs_encoder else ""
        lines.append(f"robosuite-peg train-sac --state {s}{enc} --out {run}/sac/{s} --steps {cfg.total_steps} "
                     f"--shape {cfg.shape} --seed {cfg.seed}{flags}")
    for name in results:
        pol = f"{run}/sac/{name[:-4]}" if name.endswith("_sac") else name
        lines.append(f"robosuite-peg evaluate --policy {pol} --scenario {' '.join(scenarios)} "
                     f"--episodes {preset.episodes_of(name)} --seed {preset.eval_seed} --out {run}/eval/{name}{flags}")
    lines += ["```", ""]
    missing = [s for s in PAPER_SCENARIOS if s not in scenarios]
    if missing:
        lines += [f"Not evaluated in this preset: {', '.join(missing)}.", ""]
    return lines


def write_report(run: str | Path, preset, state: dict) -> Path:
    """Write ``run/report.md`` from ``results.json``, the stage records and the run's configs."""
    run = Path(run)
    results = json.loads((run / "results.json").read_text())
    scenarios = list(preset.scenarios)
    lines = (_header(run, preset, state) + _success_section(results, preset, scenarios)
             + _forces_section(run, results, scenarios) + _figures_section(run, scenarios) + _training_section(run)
             + _fusion_section(run) + _commands_section(run, preset, results, scenarios))
    path = run / "report.md"
    path.write_text("\n".join(lines))
    return path
