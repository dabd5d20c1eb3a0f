"""The study's output: ``study.json``'s statistics (:func:`aggregate`), ``study.md`` and its figures."""

from __future__ import annotations

import json
from pathlib import Path

from robosuite_peg.rl.stats import paired_comparison, seed_mean_ci
from robosuite_peg.study.config import PROBES, StudyConfig
from robosuite_peg.study.estimate import estimate, format_estimate
from robosuite_peg.study.trials import trial_dir, trial_key

STUDY_FORMAT = "robosuite_peg.study"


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
