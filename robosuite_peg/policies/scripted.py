"""Scripted insertion policy on privileged state: the first baseline and the proof that the task is solvable.

**Privileged**: it reads the true tip position (``peg_tip_pos``, which in-hand error moves), the
episode's true hole pose (``hole_pose``, which only the camera shows a learned policy) and the F/T
force. Phases:

1. *approach*: move the tip to ``APPROACH_HEIGHT_M`` above the entry on the hole axis, turning the
   peg to the hole's yaw (4-D action spaces; modulo the shape's symmetry);
2. *align*: hold height until the lateral error is below ``ALIGN_TOL_M`` (and the yaw error below
   ``YAW_TOL_RAD``);
3. *insert*: descend to ``INSERT_DEPTH_M`` below the entry while servoing x/y, at ``ENTRY_SPEED`` of
   full scale through the entry and ``INSERT_SPEED`` once in;
4. *search* (the force-guided finish for the last millimetre): if the tip sits on the top (axial
   force above ``JAM_FORCE_N`` and not below the entry), it keeps a light press and moves its x/y
   target along an Archimedean spiral about the hole axis (pitch ``SPIRAL_PITCH_M`` per turn) until
   the peg drops in; after ``SEARCH_STEPS`` steps without success it backs up and re-aligns.
"""

from __future__ import annotations

import math

import numpy as np

from robosuite_peg.models import shapes

APPROACH_HEIGHT_M = 0.008
"""Height above the entry at which the peg is centred before descending, m."""
ALIGN_TOL_M = 0.0003
"""Lateral error below which the descent starts, m."""
YAW_TOL_RAD = math.radians(0.2)
"""Yaw error below which the descent starts (4-D action spaces), rad."""
INSERT_DEPTH_M = 0.036
"""Depth below the entry the tip is driven to, m (success needs > 30 mm)."""
SLOW_ZONE_M = 0.02
"""Below this height above the entry the commanded step is limited to ``SLOW_SPEED`` of full scale, m."""
SLOW_SPEED = 0.3
"""Largest action component in the slow zone (above the approach height)."""
ENTRY_SPEED = 0.05
"""Largest descent per step through the entry (0.5 mm at the default scale): touching a chamfer or a
wall slowly keeps the impact force low."""
INSERT_SPEED = 0.15
"""Largest descent per step once the tip is 3 mm into the hole."""
JAM_FORCE_N = 4.0
"""Axial force that signals the peg is resting on the block top instead of going in, N."""
SEARCH_PRESS_M = 0.001
"""Depth below the entry the set-point is held at while searching (a light press), m."""
SPIRAL_PITCH_M = 0.0002
"""Radial growth of the search spiral per turn, m."""
SPIRAL_STEP_RAD = math.radians(40.0)
"""Angle the spiral advances per step."""
SEARCH_STEPS = 60
"""Steps of spiral search before backing up to re-align."""


def yaw_error(shape: str, hole_yaw: float, peg_yaw: float) -> float:
    """Smallest turn (rad) that aligns the peg with the hole, modulo the shape's symmetry (circle: 0)."""
    period = shapes.symmetry_angle(shape)
    if period == 0.0:
        return 0.0
    e = hole_yaw - peg_yaw
    return (e + period / 2.0) % period - period / 2.0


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
        self._search_step = 0

    def __call__(self, env, ft: np.ndarray | None = None) -> np.ndarray:
        """Action in [-1, 1]^3 (or ^4 with a yaw component, matching ``env.action_dim``)."""
        env = getattr(env, "robosuite_env", env)
        tip = env.peg_tip_pos
        entry = env.hole_entry_pos
        scale = env.action_scale_m
        four_d = env.action_dim == 4
        yaw_err = yaw_error(env.peg_shape, float(env.hole_pose[2]), env.peg_yaw) if four_d else 0.0
        force_z = 0.0 if ft is None else float(ft[2])
        lateral = entry[:2] - tip[:2]
        depth = entry[2] - tip[2]
        above = np.array([entry[0], entry[1], entry[2] + APPROACH_HEIGHT_M])
        jammed = depth < 0.001 and -force_z > JAM_FORCE_N
        if self.phase == "insert" and jammed:
            self.phase, self._search_step = "search", 0
        if self.phase == "search" and depth > 0.002:
            self.phase = "insert"  # dropped in
        if self.phase == "search" and self._search_step >= SEARCH_STEPS:
            self.phase = "approach"  # no luck: back up and re-centre
        if self.phase == "approach":
            goal = above
            if np.linalg.norm(goal - tip) < 0.002:
                self.phase = "align"
        elif self.phase == "align":
            goal = above
            if np.linalg.norm(lateral) < ALIGN_TOL_M and abs(yaw_err) < YAW_TOL_RAD:
                self.phase = "insert"
        if self.phase == "insert":
            goal = np.array([entry[0], entry[1], entry[2] - INSERT_DEPTH_M])
        elif self.phase == "search":
            angle = self._search_step * SPIRAL_STEP_RAD
            radius = SPIRAL_PITCH_M * angle / (2.0 * math.pi)
            goal = np.array([entry[0] + radius * math.cos(angle), entry[1] + radius * math.sin(angle),
                             entry[2] - SEARCH_PRESS_M])
            self._search_step += 1
        step = np.clip(self.gain * (goal - tip) / scale, -1.0, 1.0)
        height = tip[2] - entry[2]
        if height < SLOW_ZONE_M:
            # Near the block: slow down so that touching it does not hammer the F/T sensor.
            step = np.clip(step, -SLOW_SPEED, SLOW_SPEED)
        if self.phase in ("insert", "search"):
            step[2] = max(step[2], -(ENTRY_SPEED if depth < 0.003 else INSERT_SPEED))
        if not four_d:
            return step
        return np.append(step, np.clip(yaw_err / env.action_scale_rad, -1.0, 1.0))


class RandomPolicy:
    """Uniform random actions in [-1, 1]^dim from a seeded generator (the 'random' baseline).

    Args:
        seed: generator seed.
        dim: action dimension (3, or 4 with a yaw increment).
    """

    def __init__(self, seed: int | None = None, dim: int = 3):
        self.rng = np.random.default_rng(seed)
        self.dim = dim

    def reset(self) -> None:
        """Nothing to forget."""

    def __call__(self, env, ft: np.ndarray | None = None) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=self.dim)
