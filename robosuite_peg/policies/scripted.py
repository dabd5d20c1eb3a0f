"""Scripted insertion policy on privileged state: the first baseline and the proof that the task is solvable.

It reads ``peg_tip_pos`` and ``hole_target_pos`` (world frame) and the F/T force, and works in
three phases: (1) *approach*: move the tip to ``APPROACH_HEIGHT_M`` above the entry, centred on the
hole axis; (2) *align*: hold height until the lateral error is below ``ALIGN_TOL_M``; (3) *insert*:
descend to ``INSERT_DEPTH_M`` below the entry while servoing x/y. If the tip is stuck on the block
top (axial force above ``JAM_FORCE_N`` while not yet in the hole) it backs up and re-aligns.
"""

from __future__ import annotations

import numpy as np

APPROACH_HEIGHT_M = 0.012
"""Height above the entry at which the peg is centred before descending, m."""
ALIGN_TOL_M = 0.0008
"""Lateral error below which the descent starts, m."""
INSERT_DEPTH_M = 0.036
"""Depth below the entry the tip is driven to, m (success needs > 30 mm)."""
SLOW_ZONE_M = 0.02
"""Below this height above the entry the commanded step is limited to ``SLOW_SPEED`` of full scale, m."""
SLOW_SPEED = 0.3
"""Largest action component in the slow zone."""
JAM_FORCE_N = 6.0
"""Axial force that signals the peg is resting on the block top instead of going in, N."""


class ScriptedInserter:
    """Privileged scripted policy; call it with the robosuite env (or the Gymnasium env's ``unwrapped``).

    Args:
        gain: fraction of the remaining error commanded per step (<= 1).
    """

    def __init__(self, gain: float = 1.0):
        if not 0 < gain <= 1:
            raise ValueError(f"gain={gain} must lie in (0, 1]")
        self.gain = gain
        self.reset()

    def reset(self) -> None:
        """Forget the phase (call at every episode start)."""
        self.phase = "approach"

    def __call__(self, env, ft: np.ndarray | None = None) -> np.ndarray:
        """Action in [-1, 1]^3 for the current state of ``env``."""
        env = getattr(env, "robosuite_env", env)
        tip = env.peg_tip_pos
        entry = env.hole_entry_pos
        scale = env.action_scale_m
        force_z = 0.0 if ft is None else float(ft[2])
        lateral = entry[:2] - tip[:2]
        depth = entry[2] - tip[2]
        if self.phase == "insert" and depth < 0.001 and -force_z > JAM_FORCE_N:
            self.phase = "approach"  # jammed on the top: back up and re-centre
        if self.phase == "approach":
            goal = np.array([entry[0], entry[1], entry[2] + APPROACH_HEIGHT_M])
            if np.linalg.norm(goal - tip) < 0.002:
                self.phase = "align"
        elif self.phase == "align":
            goal = np.array([entry[0], entry[1], entry[2] + APPROACH_HEIGHT_M])
            if np.linalg.norm(lateral) < ALIGN_TOL_M:
                self.phase = "insert"
        if self.phase == "insert":
            goal = np.array([entry[0], entry[1], entry[2] - INSERT_DEPTH_M])
        step = np.clip(self.gain * (goal - tip) / scale, -1.0, 1.0)
        if tip[2] - entry[2] < SLOW_ZONE_M:
            # Near the block: slow down so that touching it does not hammer the F/T sensor.
            step = np.clip(step, -SLOW_SPEED, SLOW_SPEED)
        return step


class RandomPolicy:
    """Uniform random actions in [-1, 1]^3 from a seeded generator (the 'random' baseline)."""

    def __init__(self, seed: int | None = None):
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Nothing to forget."""

    def __call__(self, env, ft: np.ndarray | None = None) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=3)
