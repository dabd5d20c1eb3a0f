"""Minimum-jerk trajectory generator (paper Section 2.3.3: smooths the 10 Hz policy output for the
fast inner loop).

A segment goes from the current reference state (position, velocity, acceleration) to a goal that
is reached at rest (zero velocity and acceleration) exactly at the end of the policy step. The
quintic that does this minimises the integrated squared jerk (Flash & Hogan 1985); from rest it is
``x(s) = x0 + (xg - x0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / T``.

A *ramp* segment (:meth:`MinJerkTrajectory.set_ramp`) goes to the goal at constant velocity instead and
keeps that velocity at its end, so consecutive ramps join into one steady motion: what the controller
uses under a speed limit, where min-jerk's stop at every policy step would make a pushing tool's
force saw-tooth at 10 Hz.
"""

from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=16)
def _quintic_inverse(T: float) -> np.ndarray:
    A = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
    return np.linalg.inv(A)


class MinJerkTrajectory:
    """Quintic minimum-jerk segments in ``ndim`` independent axes.

    Args:
        ndim: number of axes.
        duration: length of one segment (one policy step), s; must be > 0.
        n_ticks: number of inner-loop ticks per segment (sim steps per policy step), >= 1. Tick ``k``
            (1-based) samples the segment at ``t = k * duration / n_ticks``, so the last tick lands
            exactly on the goal.

    Example:
        >>> traj = MinJerkTrajectory(ndim=3, duration=0.1, n_ticks=50)
        >>> traj.reset(np.zeros(3))
        >>> traj.set_goal(np.array([0.01, 0.0, 0.0]))
        >>> for _ in range(50):
        ...     pos, vel, acc = traj.next()
        >>> bool(np.allclose(pos, [0.01, 0, 0]))
        True
    """

    def __init__(self, ndim: int, duration: float, n_ticks: int):
        if ndim < 1:
            raise ValueError(f"ndim={ndim} must be >= 1")
        if not np.isfinite(duration) or duration <= 0:
            raise ValueError(f"duration={duration} s must be > 0")
        if int(n_ticks) != n_ticks or n_ticks < 1:
            raise ValueError(f"n_ticks={n_ticks} must be an integer >= 1")
        self.ndim = ndim
        self.duration = float(duration)
        self.n_ticks = int(n_ticks)
        self.dt = self.duration / self.n_ticks
        self._coef = np.zeros((6, ndim))
        self._tick = self.n_ticks
        self.pos = np.zeros(ndim)
        self.vel = np.zeros(ndim)
        self.acc = np.zeros(ndim)
        self.goal = np.zeros(ndim)
        self._end_vel = np.zeros(ndim)

    def reset(self, pos: np.ndarray) -> None:
        """Hold still at ``pos``."""
        self.pos = np.array(pos, dtype=float)
        self.vel = np.zeros(self.ndim)
        self.acc = np.zeros(self.ndim)
        self.goal = self.pos.copy()
        self._coef[:] = 0.0
        self._coef[0] = self.pos
        self._tick = self.n_ticks
        self._end_vel = np.zeros(self.ndim)

    def set_goal(self, goal: np.ndarray) -> None:
        """Start a new segment from the current state to ``goal`` (reached at rest after ``duration``)."""
        goal = np.array(goal, dtype=float)
        if goal.shape != (self.ndim,):
            raise ValueError(f"goal has shape {goal.shape}, expected ({self.ndim},)")
        self.goal = goal
        self._coef = self.quintic(self.pos, self.vel, self.acc, goal, self.duration)
        self._start_segment(np.zeros(self.ndim))

    def set_ramp(self, goal: np.ndarray) -> None:
        """Start a constant-velocity segment from the current position to ``goal``, reached after
        ``duration`` while still moving at that velocity (the next ramp carries on from it)."""
        goal = np.array(goal, dtype=float)
        if goal.shape != (self.ndim,):
            raise ValueError(f"goal has shape {goal.shape}, expected ({self.ndim},)")
        self.goal = goal
        vel = (goal - self.pos) / self.duration
        self._coef = np.zeros((6, self.ndim))
        self._coef[0], self._coef[1] = self.pos, vel
        self._start_segment(vel)

    def _start_segment(self, end_vel: np.ndarray) -> None:
        self._tick = 0
        self._end_vel = end_vel
        # The whole segment, tick by tick, in one vectorised evaluation: next() runs at the simulation
        # rate and only indexes these rows.
        t = (np.arange(1, self.n_ticks + 1) * self.dt)[:, None]
        self._table = self._evaluate(self._coef, t)

    def shift(self, delta: np.ndarray) -> None:
        """Translate the whole segment (current state, goal and the rest of the table) by ``delta``."""
        delta = np.asarray(delta, dtype=float)
        self.pos = self.pos + delta
        self.goal = self.goal + delta
        self._coef = self._coef.copy()
        self._coef[0] = self._coef[0] + delta
        if self._tick < self.n_ticks:
            self._table = (self._table[0] + delta, self._table[1], self._table[2])

    @staticmethod
    def quintic(x0: np.ndarray, v0: np.ndarray, a0: np.ndarray, xg: np.ndarray, duration: float) -> np.ndarray:
        """(6, ndim) polynomial coefficients c0..c5 from (x0, v0, a0) to (xg, 0, 0) in ``duration``."""
        T = duration
        d = xg - x0 - v0 * T - 0.5 * a0 * T**2
        # The 3x3 system for c3, c4, c5 (end velocity and acceleration zero) depends on T only: its
        # inverse is cached (a LAPACK solve per policy step cost up to 0.7 ms next to rendering).
        rhs = np.stack([d, -v0 - a0 * T, -a0])
        c345 = _quintic_inverse(float(T)) @ rhs
        return np.concatenate([np.stack([x0, v0, 0.5 * a0]), c345], axis=0)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration of the current segment at time ``t`` in [0, duration]."""
        t = float(np.clip(t, 0.0, self.duration))
        return self._evaluate(self._coef, t)

    @staticmethod
    def _evaluate(c: np.ndarray, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pos = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))))
        vel = c[1] + t * (2 * c[2] + t * (3 * c[3] + t * (4 * c[4] + t * 5 * c[5])))
        acc = 2 * c[2] + t * (6 * c[3] + t * (12 * c[4] + t * 20 * c[5]))
        return pos, vel, acc

    def next(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one tick and return (position, velocity, acceleration); holds the goal after the end."""
        if self._tick >= self.n_ticks:
            self.pos, self.vel, self.acc = self.goal.copy(), np.zeros(self.ndim), np.zeros(self.ndim)
        else:
            self._tick += 1
            k = self._tick - 1
            # Row views: the table is never written in place (``shift`` builds a new one), and a row is
            # used for this tick only, so no copy is needed here; the caller gets copies below.
            self.pos, self.vel, self.acc = self._table[0][k], self._table[1][k], self._table[2][k]
            if self._tick == self.n_ticks:  # land exactly, free of round-off
                self.pos, self.vel, self.acc = self.goal.copy(), self._end_vel.copy(), np.zeros(self.ndim)
        return self.pos.copy(), self.vel.copy(), self.acc.copy()
