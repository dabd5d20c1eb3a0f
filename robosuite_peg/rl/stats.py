"""Statistics of success rates that a reviewer accepts (pure numpy; no simulator, no torch).

* :func:`wilson_interval`: the 95 % Wilson score interval of one seed's success rate (sensible at 0 and 1).
* :func:`seed_mean_ci`: across training seeds, the mean of the per-seed success rates and a 95 % interval
  from a two-level (hierarchical) bootstrap: resample the seeds, then the episodes within each resampled
  seed, so both the seed-to-seed spread and the finite episodes count (Agarwal et al., "Deep RL at the
  edge of the statistical precipice", NeurIPS 2021, argue for interval estimates over seeds).
* :func:`paired_comparison`: policy A minus policy B on the *same* episodes (same episode seeds, same
  training-seed index): the difference of success rates, a paired two-level bootstrap interval, and the
  exact McNemar test on the discordant pairs pooled over seeds (:func:`mcnemar_exact`).

Every bootstrap takes a ``seed``: the same inputs give the same interval.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

Z95 = 1.959963984540054
"""Standard normal quantile of a two-sided 95 % interval."""
N_BOOTSTRAP = 10_000
"""Bootstrap resamples (the intervals' Monte Carlo error is ~0.005 at this count)."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion ``successes / n`` (``(0, 1)`` for ``n = 0``)."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"wilson_interval needs 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)  # exact at the ends (no 0.9999999)
    return (lo, hi)


def _as_groups(outcomes) -> list[np.ndarray]:
    """Per-seed 0/1 outcome arrays from a ``{seed: outcomes}`` mapping or a sequence of sequences."""
    groups = list(outcomes.values()) if isinstance(outcomes, Mapping) else list(outcomes)
    if not groups:
        raise ValueError("no seeds: give the outcomes of at least one seed")
    out = []
    for g in groups:
        a = np.asarray(g, dtype=float).ravel()
        if a.size == 0:
            raise ValueError("a seed without episodes: every seed needs at least one outcome")
        if not np.all((a == 0) | (a == 1)):
            raise ValueError(f"outcomes must be 0/1 (or booleans), got {sorted(set(a.tolist()))[:5]}")
        out.append(a)
    return out


def _two_level_means(groups: list[np.ndarray], n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """``n_boot`` resampled means of per-seed means: the seeds with replacement, then each drawn seed's episodes
    with replacement (independently per draw; the mean of ``n`` resampled 0/1 outcomes is Binomial(n, p) / n)."""
    k = len(groups)
    sizes = np.array([g.size for g in groups])
    rates = np.array([g.mean() for g in groups])
    seed_idx = rng.integers(0, k, size=(n_boot, k))
    # Resampling n 0/1 outcomes with replacement and averaging is exactly Binomial(n, p) / n.
    draws = rng.binomial(sizes[seed_idx], rates[seed_idx]) / sizes[seed_idx]
    return draws.mean(axis=1)


def seed_mean_ci(outcomes, n_boot: int = N_BOOTSTRAP, seed: int = 0, level: float = 0.95) -> dict:
    """Mean success over seeds and its bootstrap interval.

    Args:
        outcomes: per training seed, the 0/1 outcomes of its evaluation episodes (``{seed: [...]}`` or a list).
        n_boot, seed: bootstrap resamples and the seed of their generator.
        level: coverage of the interval (percentile bootstrap).

    Returns:
        ``{"mean": mean of the per-seed rates, "ci95": [lo, hi], "seeds": k, "episodes": total, "std_over_seeds"}``.
    """
    groups = _as_groups(outcomes)
    rates = np.array([g.mean() for g in groups])
    means = _two_level_means(groups, n_boot, np.random.default_rng(seed))
    alpha = (1 - level) / 2
    lo, hi = np.quantile(means, [alpha, 1 - alpha])
    return {"mean": float(rates.mean()), "ci95": [float(lo), float(hi)], "seeds": len(groups),
            "episodes": int(sum(g.size for g in groups)), "std_over_seeds": float(rates.std(ddof=1)) if len(groups) > 1 else 0.0}


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value of ``b`` pairs where only A succeeded and ``c`` where only B did.

    Under the null (A and B equally good on each episode) the ``b + c`` discordant pairs split as
    Binomial(b + c, 1/2); the p-value is twice the smaller tail, at most 1 (1 when there is no discordant pair).
    """
    if b < 0 or c < 0:
        raise ValueError(f"mcnemar_exact needs counts >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return float(min(1.0, 2 * tail))


def paired_comparison(a, b, n_boot: int = N_BOOTSTRAP, seed: int = 0, level: float = 0.95) -> dict:
    """Policy A minus policy B on paired episodes.

    Args:
        a, b: per seed, 0/1 outcomes of the same episodes in the same order (``{seed: [...]}`` with the same
            seeds, or lists of equal shapes): episode ``i`` of seed ``s`` of A and of B met the same start,
            hole, friction and noise.

    Returns:
        ``{"diff": mean(A) - mean(B) (means of per-seed rates), "ci95": [lo, hi] (paired two-level bootstrap:
        seeds, then episode indices, resampled together for A and B), "p_value": exact McNemar on the
        discordant pairs pooled over seeds, "a_only": b, "b_only": c, "pairs": n}``.
    """
    if isinstance(a, Mapping) != isinstance(b, Mapping):
        raise ValueError("paired_comparison needs both outcome sets as mappings or both as sequences")
    if isinstance(a, Mapping):
        if set(a) != set(b):
            raise ValueError(f"paired outcomes need the same seeds, got {sorted(a)} and {sorted(b)}")
        keys = sorted(a)
        a, b = [a[k] for k in keys], [b[k] for k in keys]
    ga, gb = _as_groups(a), _as_groups(b)
    if len(ga) != len(gb) or any(x.size != y.size for x, y in zip(ga, gb, strict=True)):
        raise ValueError("paired outcomes need the same number of seeds and of episodes per seed")
    diff = float(np.mean([x.mean() for x in ga]) - np.mean([y.mean() for y in gb]))
    rng = np.random.default_rng(seed)
    k = len(ga)
    seed_idx = rng.integers(0, k, size=(n_boot, k))
    per_slot = np.empty((n_boot, k))
    for j, (x, y) in enumerate(zip(ga, gb, strict=True)):
        # Resampling seed j's n paired episodes: the counts of (A only, B only, same) are multinomial.
        n = x.size
        probs = [((x == 1) & (y == 0)).mean(), ((x == 0) & (y == 1)).mean()]
        probs.append(max(0.0, 1.0 - probs[0] - probs[1]))
        mask = seed_idx == j
        counts = rng.multinomial(n, probs, size=int(mask.sum()))
        per_slot[mask] = (counts[:, 0] - counts[:, 1]) / n
    boots = per_slot.mean(axis=1)
    alpha = (1 - level) / 2
    lo, hi = np.quantile(boots, [alpha, 1 - alpha])
    a_only = int(sum(((x == 1) & (y == 0)).sum() for x, y in zip(ga, gb, strict=True)))
    b_only = int(sum(((x == 0) & (y == 1)).sum() for x, y in zip(ga, gb, strict=True)))
    return {"diff": diff, "ci95": [float(lo), float(hi)], "p_value": mcnemar_exact(a_only, b_only),
            "a_only": a_only, "b_only": b_only, "pairs": int(sum(x.size for x in ga))}
