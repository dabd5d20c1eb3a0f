"""robosuite_peg.rl.stats on synthetic outcomes with known answers (pure numpy, no simulator)."""

import math

import numpy as np
import pytest

from robosuite_peg.rl.stats import mcnemar_exact, paired_comparison, seed_mean_ci, wilson_interval


def test_wilson_interval_against_known_values():
    # Reference values (Wilson 1927; e.g. statsmodels proportion_confint(method="wilson")).
    assert wilson_interval(25, 50) == (pytest.approx(0.36645, abs=1e-4), pytest.approx(0.63355, abs=1e-4))
    assert wilson_interval(8, 10) == (pytest.approx(0.49016, abs=1e-4), pytest.approx(0.94332, abs=1e-4))
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(0.72247, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="0 <= successes <= n"):
        wilson_interval(3, 2)


def test_mcnemar_exact_on_known_tables():
    # b = 0, c = 6: p = 2 * 0.5^6 = 0.03125; b = 2, c = 8: 2 * (1 + 10 + 45) / 1024.
    assert mcnemar_exact(0, 6) == pytest.approx(0.03125)
    assert mcnemar_exact(2, 8) == pytest.approx(2 * 56 / 1024)
    assert mcnemar_exact(8, 2) == mcnemar_exact(2, 8)  # symmetric
    assert mcnemar_exact(5, 5) == 1.0 and mcnemar_exact(0, 0) == 1.0
    # A larger table: b = 10, c = 25 (two-sided exact binomial p = 0.0167).
    expected = 2 * sum(math.comb(35, i) for i in range(11)) / 2**35
    assert mcnemar_exact(10, 25) == pytest.approx(expected) and 0.016 < expected < 0.018


def test_seed_mean_ci_is_the_mean_of_seed_rates_and_seeded():
    out = seed_mean_ci({0: [1, 1, 1, 0], 1: [1, 0, 0, 0], 2: [1, 1, 0, 0]}, n_boot=2000, seed=3)
    assert out["mean"] == pytest.approx(0.5) and out["seeds"] == 3 and out["episodes"] == 12
    lo, hi = out["ci95"]
    assert 0.0 <= lo < 0.5 < hi <= 1.0
    assert seed_mean_ci({0: [1, 1, 1, 0], 1: [1, 0, 0, 0]}, seed=1) == seed_mean_ci({0: [1, 1, 1, 0], 1: [1, 0, 0, 0]}, seed=1)
    # All successes: a degenerate interval at 1.
    assert seed_mean_ci([[1] * 5, [1] * 5])["ci95"] == [1.0, 1.0]
    with pytest.raises(ValueError, match="0/1"):
        seed_mean_ci([[0.5, 1]])
    with pytest.raises(ValueError, match="no seeds"):
        seed_mean_ci({})


def test_bootstrap_interval_covers_the_true_mean():
    """Seeds whose true rates are drawn around 0.6: the 95 % interval covers 0.6 in >= 88 % of 100 studies."""
    rng = np.random.default_rng(0)
    covered = 0
    for trial in range(100):
        rates = np.clip(rng.normal(0.6, 0.1, size=5), 0, 1)
        outcomes = [rng.random(30) < p for p in rates]
        lo, hi = seed_mean_ci(outcomes, n_boot=1000, seed=trial)["ci95"]
        covered += lo <= 0.6 <= hi
    assert covered >= 88


def test_paired_comparison_on_known_pairs():
    a = {0: [1, 1, 1, 1, 0], 1: [1, 1, 1, 0, 0]}
    b = {0: [1, 0, 0, 1, 0], 1: [0, 1, 0, 0, 0]}
    c = paired_comparison(a, b, n_boot=2000, seed=0)
    assert c["diff"] == pytest.approx(0.7 - 0.3)
    assert (c["a_only"], c["b_only"], c["pairs"]) == (4, 0, 10)
    assert c["p_value"] == pytest.approx(2 * 0.5**4)
    lo, hi = c["ci95"]
    assert 0.0 <= lo <= 0.4 <= hi <= 0.8  # only A-only discordant pairs: the difference is never negative
    same = paired_comparison(a, a, n_boot=500)
    assert same["diff"] == 0.0 and same["ci95"] == [0.0, 0.0] and same["p_value"] == 1.0
    with pytest.raises(ValueError, match="same seeds"):
        paired_comparison({0: [1]}, {1: [1]})
    with pytest.raises(ValueError, match="same number"):
        paired_comparison([[1, 0]], [[1]])


def test_paired_bootstrap_covers_a_known_difference():
    """A succeeds with 0.8, B with 0.5, on shared episodes: the paired interval covers 0.3 in >= 88 % of runs."""
    rng = np.random.default_rng(1)
    covered = 0
    for trial in range(100):
        u = [rng.random(40) for _ in range(3)]  # shared episode difficulty: A and B are correlated
        a = [x < 0.8 for x in u]
        b = [x < 0.5 for x in u]
        lo, hi = paired_comparison(a, b, n_boot=1000, seed=trial)["ci95"]
        covered += lo <= 0.3 <= hi
    assert covered >= 88
