"""Self-tests of the contact model at tight fits, shared by ``tests/test_uncertainty.py`` and
``benchmarks/fit_checks.py`` so the tested and the reported figures come from one piece of code (a
benchmark helper, not in the installed package: the tests import it from ``benchmarks/``).

* :func:`press_block_top`: the square peg pressed flat on the block top beside the hole; how far it
  sinks into the "rigid" block per newton (MuJoCo contacts are soft: the fit must be larger than this);
* :func:`insert_from`: the peg lowered slowly from ``offset`` beside the hole axis, 4 mm above the
  entry, to 35 mm below it: the depth it reaches and the forces on the way. Aligned within the
  clearance it must go in with small forces; offset by more than ``clearance / 2 + chamfer`` it must not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PRESS_STIFFNESS_N_M = 2000.0
"""Admittance stiffness used to press (a 20 mm deep set-point then presses ~20-25 N)."""


def make_fit_env(clearance: float, chamfer_m: float, peg_shape: str = "square", **kwargs):
    """A camera-free, noise-free env with a fixed hole and fixed friction at the given fit."""
    import robosuite


    kwargs = dict(use_camera_obs=False, has_offscreen_renderer=False, sensor_noise=None, friction_range=None,
                  seed=0, **kwargs)
    return robosuite.make("PegInHoleMultiShape", robots="UR5e", peg_shape=peg_shape, clearance=clearance,
                          chamfer_m=chamfer_m, **kwargs)


@dataclass(frozen=True)
class PressResult:
    """Steady state of :func:`press_block_top` (mean of the last 10 steps)."""

    force_n: float
    """Mean contact force (the 10 Hz reading), N."""
    sink_mm: float
    """How far the peg's flat tip face is below the block top, mm."""

    @property
    def sink_mm_per_20n(self) -> float:
        """Sink scaled to a 20 N press (the contact is linear over this range), mm."""
        return self.sink_mm * 20.0 / max(self.force_n, 1e-9)


def press_block_top(env, set_point_depth_m: float = 0.02, steps: int = 30) -> PressResult:
    """Press the peg on the block top, 60 mm beside the hole, with a stiff admittance (see the module docstring)."""
    env.reset()
    top = env.hole_entry_pos[2]
    xy = env.hole_entry_pos[:2] + np.array([0.06, 0.0])
    env.place_tip(np.array([xy[0], xy[1], top + 0.001]))
    ctrl = env.controller
    ctrl.adm_stiffness[:] = PRESS_STIFFNESS_N_M
    ctrl.adm_damping = 2.0 * 4.0 * np.sqrt(ctrl.adm_mass * ctrl.adm_stiffness)
    ctrl.force_limit = 200.0
    goal = np.array([xy[0], xy[1], top - set_point_depth_m])
    rows = []
    for _ in range(steps):
        _, _, _, info = env.step(np.clip((goal - ctrl.goal_pos) / env.action_scale_m, -0.2, 0.2))
        rows.append((info["mean_force_n"], (top - env.peg_tip_pos[2]) * 1e3))
    force, sink = np.mean(rows[-10:], axis=0)
    return PressResult(float(force), float(sink))


@dataclass(frozen=True)
class InsertResult:
    """Outcome of :func:`insert_from`."""

    depth_mm: float
    """Final insertion depth of the tip, mm."""
    peak_force_n: float
    """Largest single-substep force, N."""
    peak_force_10hz_n: float
    """Largest 10 Hz force reading (step mean), N."""


def insert_from(env, offset_m: float, steps: int = 40, speed: float = 0.2) -> InsertResult:
    """Lower the peg from ``offset_m`` beside the hole axis (in +x) at ``speed`` of full scale per step."""
    env.reset()
    entry = env.hole_entry_pos
    env.place_tip(entry + np.array([offset_m, 0.0, 0.004]))
    ctrl = env.controller
    goal = entry + np.array([offset_m, 0.0, -0.035])
    peak = peak_10hz = 0.0
    info = {}
    for _ in range(steps):
        action = np.clip((goal - ctrl.goal_pos) / env.action_scale_m, -speed, speed)
        _, _, _, info = env.step(np.append(action, np.zeros(env.action_dim - 3)))
        peak, peak_10hz = max(peak, info["peak_force_n"]), max(peak_10hz, info["mean_force_n"])
    return InsertResult(float(info["insertion_depth_mm"]), float(peak), float(peak_10hz))


def press_drag_insert(env, offset_m: float = 0.0, angle_rad: float = 0.0, start_m: float = 0.02,
                      drag_speed: float = 1.0, press_m: float = 0.01) -> InsertResult:
    """Press the peg on the block top ``start_m`` from the hole axis (towards ``angle_rad``), drag it at
    ``drag_speed`` of full scale across the top to ``offset_m`` beside the axis while pressing (the set-point
    ``press_m`` below the top), lift it 2 mm over the entry there (the compliant controller leaves the dragged
    tip a few mm short, held by friction), then insert (the set-point 20 mm below the entry): what a learned
    policy does (issue 32's single-substep contact spikes showed in these motions, not in a slow aligned descent)."""
    env.reset()
    entry = env.hole_entry_pos
    direction = np.array([np.cos(angle_rad), np.sin(angle_rad)])
    start = entry[:2] + start_m * direction
    env.place_tip(np.array([start[0], start[1], entry[2] + 0.003]))
    ctrl = env.controller
    target = entry[:2] + offset_m * direction
    phases = ((start, entry[2] - press_m, 0.15, 12), (target, entry[2] - press_m, drag_speed, 12),
              (target, entry[2] + 0.002, 0.3, 10), (target, entry[2] - 0.02, 0.3, 25))
    peak = peak_10hz = 0.0
    info = {}
    for xy, z, speed, steps in phases:
        goal = np.array([xy[0], xy[1], z])
        for _ in range(steps):
            action = np.clip((goal - ctrl.goal_pos) / env.action_scale_m, -speed, speed)
            _, _, _, info = env.step(np.append(action, np.zeros(env.action_dim - 3)))
            peak, peak_10hz = max(peak, info["peak_force_n"]), max(peak_10hz, info["mean_force_n"])
    return InsertResult(float(info["insertion_depth_mm"]), float(peak), float(peak_10hz))
