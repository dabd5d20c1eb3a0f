"""The paper's reward-based random exploration strategy (Tang et al. 2025, Section 2.2.3, Fig. 2).

Each step:

1. **Action generator**: ``n_candidates`` (50) actions uniform in the action limits.
2. **Evaluator**: the task's reward of each candidate from the current position, *without stepping
   the simulator* (the reward depends on the tip position only, so the candidate's tip is
   ``tip + action * action_scale_m``; :meth:`PegInHoleMultiShape.reward_at`).
3. **Random number** ``u`` in [0, 1): if ``u > threshold`` (0.65) the best-reward candidate is taken,
   otherwise one candidate uniformly. A higher threshold means more random exploration.
4. **Experience pool**: executed (position, action) pairs, discretised to a grid, are remembered for
   the episode; candidates whose pair is already in the pool are dropped before selection, so the
   explorer does not repeat the same move from the same place. If every candidate is in the pool the
   candidates are redrawn (``max_redraws`` times) and then used anyway.

Nothing here touches MuJoCo: the reward is passed in as a function, so the strategy is tested alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class ExplorationConfig:
    """Constants of the strategy; defaults are the paper's where it gives them."""

    n_candidates: int = 50
    """Random candidate actions per step (paper: 50)."""
    threshold: float = 0.65
    """Random number above this takes the best candidate, else a uniform one (paper: 0.65)."""
    action_low: float = -1.0
    """Lower action limit of every axis."""
    action_high: float = 1.0
    """Upper action limit of every axis."""
    pool_position_cell_m: float = 0.002
    """Grid cell of the experience pool's position key, m."""
    pool_action_cell: float = 0.25
    """Grid cell of the experience pool's action key, action units."""
    max_redraws: int = 5
    """Redraws of the candidates when all of them are already in the pool."""

    def __post_init__(self):
        if int(self.n_candidates) != self.n_candidates or self.n_candidates < 1:
            raise ValueError(f"n_candidates={self.n_candidates!r} must be an integer >= 1")
        if not 0.0 <= self.threshold <= 1.0:
            raise ValueError(f"threshold={self.threshold!r} must be in [0, 1]")
        if not (np.isfinite(self.action_low) and np.isfinite(self.action_high) and self.action_low < self.action_high):
            raise ValueError(f"action limits [{self.action_low}, {self.action_high}] must be finite with low < high")
        for name in ("pool_position_cell_m", "pool_action_cell"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)!r} must be > 0")
        if self.max_redraws < 0:
            raise ValueError(f"max_redraws={self.max_redraws!r} must be >= 0")

    def to_dict(self) -> dict:
        return asdict(self)


class ExperiencePool:
    """Executed (position, action) pairs on a grid; ``contains`` is vectorised over candidates."""

    def __init__(self, position_cell_m: float, action_cell: float):
        self.position_cell_m = float(position_cell_m)
        self.action_cell = float(action_cell)
        self._keys: set[tuple[int, ...]] = set()

    def _keys_of(self, position: np.ndarray, actions: np.ndarray) -> list[tuple[int, ...]]:
        p = tuple(np.floor(np.asarray(position, dtype=float) / self.position_cell_m).astype(np.int64).tolist())
        a = np.floor(np.atleast_2d(actions) / self.action_cell).astype(np.int64)
        return [p + tuple(row) for row in a.tolist()]

    def add(self, position: np.ndarray, action: np.ndarray) -> None:
        """Remember that ``action`` was executed from ``position``."""
        self._keys.update(self._keys_of(position, action))

    def contains(self, position: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Boolean mask: which of ``actions`` (n, d) from ``position`` were already executed."""
        return np.array([k in self._keys for k in self._keys_of(position, actions)], dtype=bool)

    def clear(self) -> None:
        self._keys.clear()

    def __len__(self) -> int:
        return len(self._keys)


class RewardExplorer:
    """Picks exploration actions (see the module docstring).

    Args:
        config: the strategy's constants.
        rng: the only source of randomness (candidates and the random number).
        action_dim: action dimension (3 for the task).
    """

    def __init__(self, config: ExplorationConfig, rng: np.random.Generator, action_dim: int = 3):
        self.config = config
        self.rng = rng
        self.action_dim = int(action_dim)
        self.pool = ExperiencePool(config.pool_position_cell_m, config.pool_action_cell)

    def reset(self) -> None:
        """Forget the experience pool (a new episode)."""
        self.pool.clear()

    def candidates(self) -> np.ndarray:
        """(n_candidates, action_dim) uniform random actions within the limits."""
        c = self.config
        return self.rng.uniform(c.action_low, c.action_high, size=(c.n_candidates, self.action_dim))

    def select(self, position: np.ndarray, reward_fn: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, dict]:
        """One action from ``position``; ``reward_fn(candidates (n, d)) -> (n,)`` is the evaluator.

        Returns the action and ``{"mode": "best" | "uniform", "reward": its predicted reward,
        "excluded": candidates dropped by the pool}``. The action is added to the pool.
        """
        cands = self.candidates()
        fresh = ~self.pool.contains(position, cands)
        redraws = 0
        while not fresh.any() and redraws < self.config.max_redraws:
            cands = self.candidates()
            fresh = ~self.pool.contains(position, cands)
            redraws += 1
        excluded = int((~fresh).sum())
        if fresh.any():
            cands = cands[fresh]
        rewards = np.asarray(reward_fn(cands), dtype=float).reshape(-1)
        if rewards.shape != (len(cands),):
            raise ValueError(f"reward_fn returned shape {rewards.shape}, expected ({len(cands)},)")
        u = float(self.rng.random())
        if u > self.config.threshold:
            i, mode = int(np.argmax(rewards)), "best"
        else:
            i, mode = int(self.rng.integers(len(cands))), "uniform"
        action = cands[i]
        self.pool.add(position, action)
        return action, {"mode": mode, "reward": float(rewards[i]), "excluded": excluded, "u": u}
