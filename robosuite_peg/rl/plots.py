"""Figures in the style of the paper's Section 3: training curves (Fig. 6), per-episode evaluation
results (Figs. 7, 9-12), a force/torque trace (Fig. 8), a success-rate comparison of policies, and the
per-episode peak contact force of policies and scenarios against a force limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

OUTCOME_COLORS = {"success": "tab:green", "inserted": "tab:olive", "contact": "tab:orange", "failure": "tab:red"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _moving_average(x: np.ndarray, window: int) -> np.ndarray:
    if len(x) < window or window < 2:
        return x
    kernel = np.ones(window) / window
    head = np.array([x[: i + 1].mean() for i in range(window - 1)])
    return np.concatenate([head, np.convolve(x, kernel, mode="valid")])


def plot_training_curves(episodes: list[dict], path: str | Path, title: str = "SAC training") -> None:
    """Fig. 6: cumulative (paper) reward, steps and final insertion depth per training episode."""
    plt = _plt()
    n = np.array([e["episode"] for e in episodes])
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for ax, key, label in zip(axes, ("paper_reward", "steps", "final_depth_mm"),
                              ("cumulative reward", "steps", "final insertion depth (mm)"), strict=True):
        y = np.array([e[key] for e in episodes], dtype=float)
        ax.plot(n, y, color="0.7", lw=0.8, label="episode")
        ax.plot(n, _moving_average(y, 20), color="tab:blue", lw=1.6, label="moving average (20)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[2].axhline(30.0, color="tab:green", ls="--", lw=1, label="success depth (30 mm)")
    success = np.array([e["success"] for e in episodes], dtype=bool)
    if success.any():
        axes[1].scatter(n[success], np.array([e["steps"] for e in episodes])[success], s=6, color="tab:green",
                        label="success", zorder=3)
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].legend(loc="upper right", fontsize=8)
    axes[2].legend(loc="lower right", fontsize=8)
    axes[2].set_xlabel("training episode")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_episodes(episodes: list[dict], path: str | Path, title: str) -> None:
    """Figs. 7, 9-12: cumulative reward, steps and final depth of each evaluation episode, coloured by outcome."""
    plt = _plt()
    idx = np.arange(1, len(episodes) + 1)
    colors = [OUTCOME_COLORS[e["outcome"]] for e in episodes]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, key, label in zip(axes, ("cumulative_reward", "steps", "final_depth_mm"),
                              ("cumulative reward", "steps", "final insertion depth (mm)"), strict=True):
        ax.bar(idx, [e[key] for e in episodes], color=colors, width=0.8)
        ax.set_xlabel("episode")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axes[2].axhline(30.0, color="k", ls="--", lw=1)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in OUTCOME_COLORS.values()]
    axes[0].legend(handles, list(OUTCOME_COLORS), fontsize=7, loc="lower left")
    rate = np.mean([e["outcome"] == "success" for e in episodes])
    fig.suptitle(f"{title}: success {100 * rate:.0f} % of {len(episodes)}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_ft_trace(trace: dict, path: str | Path, title: str) -> None:
    """Fig. 8: the F/T sensor reading (forces and torques) and the insertion depth over one episode."""
    plt = _plt()
    ft = np.asarray(trace["ft"])
    t = np.arange(len(ft))
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for k, name in enumerate(("Fx", "Fy", "Fz")):
        axes[0].plot(t, ft[:, k], label=name)
    if trace.get("peak_force_n"):  # the step's largest substep force: what the 10 Hz reading averages away
        axes[0].plot(t, trace["peak_force_n"], color="0.5", ls=":", lw=1, label="|F| peak in step")
    for k, name in enumerate(("Tx", "Ty", "Tz")):
        axes[1].plot(t, ft[:, 3 + k], label=name)
    axes[2].plot(t, trace["depth_mm"], color="k", label="insertion depth")
    axes[2].axhline(30.0, color="tab:green", ls="--", lw=1, label="success depth")
    axes[0].set_ylabel("force (N)")
    axes[1].set_ylabel("torque (N m)")
    axes[2].set_ylabel("depth (mm)")
    axes[2].set_xlabel("step (10 Hz)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_comparison(results: dict, path: str | Path, scenarios: tuple[str, ...]) -> None:
    """Success rate (with 95 % intervals) of every policy on every scenario."""
    plt = _plt()
    policies = list(results)
    width = 0.8 / max(len(policies), 1)
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(scenarios)), 3.6))
    x = np.arange(len(scenarios))
    for k, name in enumerate(policies):
        rates, lo, hi = [], [], []
        for s in scenarios:
            r = results[name].get(s)
            rates.append(100 * r["success_rate"] if r else np.nan)
            lo.append(100 * (r["success_rate"] - r["success_rate_ci95"][0]) if r else 0)
            hi.append(100 * (r["success_rate_ci95"][1] - r["success_rate"]) if r else 0)
        ax.bar(x + (k - (len(policies) - 1) / 2) * width, rates, width, yerr=[lo, hi], capsize=2, label=name)
    ax.set_xticks(x, scenarios)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, ncol=min(len(policies), 5), loc="upper center", bbox_to_anchor=(0.5, -0.12))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_peak_forces(peaks: dict[str, dict[str, list[float]]], path: str | Path, title: str = "peak contact force",
                     limit_n: float = 50.0) -> None:
    """Box and strip plot of the per-episode peak force (largest single-substep force), N.

    Args:
        peaks: ``{policy: {scenario: [peak force of each episode, N]}}``.
        limit_n: a reference force drawn as a line (default 50 N, a UR controller's minimum tool-force limit).
    """
    plt = _plt()
    policies = list(peaks)
    scenarios = list(dict.fromkeys(sc for per in peaks.values() for sc in per))
    width = 0.8 / max(len(policies), 1)
    fig, ax = plt.subplots(figsize=(max(6, 1.4 * len(scenarios) * max(1, len(policies) / 3)), 3.8))
    rng = np.random.default_rng(0)  # jitter of the strip points only
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, name in enumerate(policies):
        color = colors[k % len(colors)]
        for j, sc in enumerate(scenarios):
            v = np.asarray(peaks[name].get(sc, []), dtype=float)
            if not v.size:
                continue
            x = j + (k - (len(policies) - 1) / 2) * width
            ax.boxplot(v, positions=[x], widths=width * 0.8, showfliers=False, patch_artist=True,
                       boxprops={"facecolor": color, "alpha": 0.25, "edgecolor": color},
                       medianprops={"color": color}, whiskerprops={"color": color}, capprops={"color": color})
            ax.scatter(x + rng.uniform(-0.25, 0.25, v.size) * width, v, s=7, color=color, alpha=0.8, zorder=3,
                       label=name if j == 0 else None)
    ax.axhline(limit_n, color="tab:red", ls="--", lw=1, label=f"{limit_n:g} N")
    ax.set_yscale("symlog", linthresh=1.0)  # spikes span 1-1000 N; symlog keeps 0 N (no contact) on the axis
    ax.set_ylim(bottom=0.0)
    ax.set_xticks(np.arange(len(scenarios)), scenarios)
    ax.set_xlim(-0.6, len(scenarios) - 0.4)
    ax.set_ylabel("peak force per episode (N)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, ncol=min(len(policies) + 1, 6), loc="upper center", bbox_to_anchor=(0.5, -0.12))
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
