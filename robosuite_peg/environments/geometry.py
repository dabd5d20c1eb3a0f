"""Reward, success and insertion geometry of the task
(:class:`~robosuite_peg.environments.peg_in_hole.PegInHoleMultiShape`), as pure functions.

Everything here takes the positions (world frame, m) and forces (N) it needs and returns numbers; the
task's methods (``insertion_geometry``, ``reward_at``, ``depth_and_distance_mm``, ``_check_success``) are
thin calls that hand in the episode's hole, peg and F/T state. One definition serves the reward, the
step's ``info``, the success test and the collector's vectorised scoring, so they cannot disagree.

Frames: ``entry`` is the centre of the hole entry (block top), ``target`` the point
:data:`TARGET_DEPTH_M` below it on the hole axis; depths are positive below the entry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robosuite_peg.environments import placement
from robosuite_peg.models import shapes
from robosuite_peg.models.arenas import HOLE_XY

__all__ = [
    "FORCE_THRESHOLDS_N", "INSERTED_DEPTH_MM", "OUTCOMES", "SETPOINT_LATERAL_LIMIT_M", "SUCCESS_DEPTH_MM",
    "SUCCESS_FORCE_N", "SUCCESS_FORCE_RULES", "TARGET_DEPTH_M", "InsertionGeometry", "check_hole_pose",
    "check_start_offset", "depth_and_distance_mm", "insertion_geometry", "outcome_level", "reward_at",
    "setpoint_limits", "start_is_inside", "step_info", "step_record", "success_rules", "target_pos",
]

TARGET_DEPTH_M = 0.030
"""Depth of the target point below the hole entry, m (the paper's ``+30`` in ``h``)."""
SUCCESS_DEPTH_MM = 30.0
"""Success needs the tip deeper than this below the entry, mm."""
SUCCESS_FORCE_N = 2.0
"""Success needs the contact force below this, N."""
INSERTED_DEPTH_MM = 1.0
"""'inserted' needs the tip deeper than this below the entry (and inside the hole footprint), mm."""
SETPOINT_LATERAL_LIMIT_M = 0.11
"""The controller's set-point stays within this of the hole axis in x and y, m: beyond the largest start
offset (0.10 m) and over the block (``BLOCK_HALF_WIDTH_M`` = 0.15 m, so the 23 mm-radius peg always rests on it)."""
OUTCOMES = ("failure", "contact", "inserted", "success")
"""Outcome classes, worst to best."""
FORCE_THRESHOLDS_N = np.array([10.0, 20.0, 50.0])
"""Force levels whose time-above is reported per step in ``info["time_above_n"]``, N."""
SUCCESS_FORCE_RULES = ("end", "mean")
"""Which force the success test reads: the end-of-step sample (the paper's) or the step's mean."""


@dataclass(frozen=True)
class InsertionGeometry:
    """Where the peg is relative to the hole, and the contact force (see
    :meth:`PegInHoleMultiShape.insertion_geometry`).

    Attributes:
        depth_mm: tip below the hole entry, mm (negative above).
        inside: whether the tip lies inside the hole's footprint (hole frame).
        lateral_error_mm: tip's horizontal distance from the hole axis, mm.
        distance_mm: tip to the target point 30 mm below the entry, mm (the reward's ``d``).
        force_end_n: noise-free compensated force magnitude at the end of the step, N.
        force_mean_n: magnitude of the step's mean compensated force (the noise-free ``ft`` reading), N.
    """

    depth_mm: float
    inside: bool
    lateral_error_mm: float
    distance_mm: float
    force_end_n: float
    force_mean_n: float


def target_pos(entry: np.ndarray) -> np.ndarray:
    """The target point, :data:`TARGET_DEPTH_M` below the hole entry ``entry`` (world, m)."""
    return entry - np.array([0.0, 0.0, TARGET_DEPTH_M])


def depth_and_distance_mm(tip_pos, entry: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth below the entry and distance to the target (mm) of tip position(s) ``(..., 3)`` (world, m)."""
    tip_pos = np.asarray(tip_pos, dtype=float)
    # Depth is measured along world z, not along the hole axis: the hole is never tilted (its pose is
    # x, y, yaw), so the two agree.
    depth = (entry[2] - tip_pos[..., 2]) * 1000.0
    return depth, np.linalg.norm(tip_pos - target, axis=-1) * 1000.0


def reward_at(tip_pos, entry: np.ndarray, target: np.ndarray, weight: float, scale: float | None):
    """The paper's dense reward ``-v d + h`` (``h < 0``) or ``-v d + 2 h`` for tip position(s) ``tip_pos``
    (world, m), ``v = weight``, times ``scale`` unless ``None``; a float for one position, else an array."""
    h, d = depth_and_distance_mm(tip_pos, entry, target)
    # The paper's two branches (Section 3.1): depth counts once above the entry (h < 0, a penalty) and
    # twice below it.
    r = -weight * d + np.where(h < 0, h, 2.0 * h)
    if scale is not None:
        r = r * scale
    return r if np.ndim(r) else float(r)


def insertion_geometry(tip: np.ndarray, entry: np.ndarray, target: np.ndarray, hole_yaw: float, shape: str,
                       peg_size: float, clearance: float, force_end: np.ndarray,
                       force_mean: np.ndarray) -> InsertionGeometry:
    """The insertion geometry of a true tip at ``tip`` (world, m) in a hole of ``shape`` turned by
    ``hole_yaw`` (rad) at ``entry``, with the compensated forces ``force_end`` (end of step) and
    ``force_mean`` (the step's mean), (3,) N each."""
    rel = tip - entry
    # Into the hole frame (the hole may be yawed): the footprint test is in the block's own axes.
    c, s = math.cos(hole_yaw), math.sin(hole_yaw)
    local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
    depth, distance = depth_and_distance_mm(tip, entry, target)
    return InsertionGeometry(
        depth_mm=float(depth),
        # Depth alone is not insertion: a tip can be below the entry plane without being in the hole (in
        # the entry chamfer, or pressed a fraction of a millimetre into the block top), so "inserted" and
        # success also need the tip centre inside the hole's cross-section.
        inside=shapes.point_in_hole(shape, peg_size, clearance, local),
        lateral_error_mm=float(math.hypot(rel[0], rel[1]) * 1000.0),
        distance_mm=float(distance),
        force_end_n=float(np.linalg.norm(force_end)),
        force_mean_n=float(np.linalg.norm(force_mean)),
    )


def success_rules(geo: InsertionGeometry) -> dict[str, bool]:
    """Success under each rule of :data:`SUCCESS_FORCE_RULES`: deeper than :data:`SUCCESS_DEPTH_MM` inside the
    footprint, and the end-of-step (``"end"``) or the step's mean (``"mean"``) force below :data:`SUCCESS_FORCE_N`
    (the peg rests in the hole, not jammed against a wall)."""
    deep = geo.depth_mm > SUCCESS_DEPTH_MM and geo.inside
    return {"end": bool(deep and geo.force_end_n < SUCCESS_FORCE_N),
            "mean": bool(deep and geo.force_mean_n < SUCCESS_FORCE_N)}


def outcome_level(success: bool, geo: InsertionGeometry, touched: bool) -> int:
    """This step's outcome as an index into :data:`OUTCOMES`: success, else inserted (deeper than
    :data:`INSERTED_DEPTH_MM` inside the footprint), else contact (``touched`` the block or table), else failure."""
    if success:
        return 3
    if geo.depth_mm > INSERTED_DEPTH_MM and geo.inside:
        return 2
    return 1 if touched else 0




def step_record() -> dict:
    """A step's force statistics before its first substep (the env's episode record holds them; its
    ``_update_observables`` accumulates them per substep, :func:`step_info` reports them)."""
    return {"peak": 0.0, "touched": False, "wrench_sum": np.zeros(6), "n_sub": 0, "force_sum": 0.0,
            "above": np.zeros(len(FORCE_THRESHOLDS_N), dtype=int)}

def step_info(geo: InsertionGeometry, success: dict[str, bool], episode: dict, now: int, dt: float) -> dict:
    """The step's ``info`` entries on the outcome, the insertion and the forces (README, "info").

    Args:
        geo: the step's insertion geometry; success: :func:`success_rules` of it.
        episode: the env's episode record (``outcome`` so far, and the step's force statistics over its
            substeps: ``peak`` N, ``force_sum`` N summed per substep, ``above`` substep counts per
            :data:`FORCE_THRESHOLDS_N`).
        now: this step's :func:`outcome_level`; dt: the substep (MuJoCo timestep), s.
    """
    return dict(
        outcome=OUTCOMES[episode["outcome"]],
        is_success=now == 3,
        insertion_depth_mm=geo.depth_mm,
        distance_mm=geo.distance_mm,
        lateral_error_mm=geo.lateral_error_mm,
        contact_force_n=geo.force_end_n,
        mean_force_n=geo.force_mean_n,
        peak_force_n=float(episode["peak"]),
        # Impulse and time above each level: substep sums times the substep (rectangle rule).
        impulse_ns=float(episode.get("force_sum", 0.0)) * dt,
        time_above_n={f"{t:g}": float(c) * dt
                      for t, c in zip(FORCE_THRESHOLDS_N, episode.get("above", np.zeros(3)), strict=True)},
        success_end=success["end"],
        success_mean=success["mean"],
    )


def setpoint_limits(entry: np.ndarray, hole_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """The controller's set-point box (low, high corners, world, m) around the hole at ``entry``.

    Laterally within :data:`SETPOINT_LATERAL_LIMIT_M` of the axis, so the set-point stays over the block
    and the tip can get below the entry only through the hole (the paper's reward counts any tip below
    the entry as inserted); vertically from 5 mm below the hole's bottom to 0.25 m above the entry (the
    highest start).
    """
    margin = np.array([SETPOINT_LATERAL_LIMIT_M, SETPOINT_LATERAL_LIMIT_M, 0.0])
    return entry - margin - np.array([0, 0, hole_depth + 0.005]), entry + margin + np.array([0, 0, 0.25])


def start_is_inside(rel: np.ndarray, clearance: float, hole_depth: float) -> bool:
    """Whether a start ``rel`` from the hole entry (m) lies inside the hole: at most ``clearance / 2`` off
    its axis (where any peg shape fits) and 0 to ``hole_depth - 2 mm`` below the entry."""
    return bool(math.hypot(rel[0], rel[1]) <= clearance / 2 + 1e-12 and -(hole_depth - 0.002) <= rel[2] <= 0.0)


def check_start_offset(name: str, start: np.ndarray, rel: np.ndarray, clearance: float, hole_depth: float) -> None:
    """Raise ``ValueError`` unless a start ``rel`` from the hole entry is above it within the set-point box
    or inside the hole (:func:`start_is_inside`); ``name`` and ``start`` go into the message."""
    above = np.all(np.abs(rel[:2]) <= SETPOINT_LATERAL_LIMIT_M) and 0.0 < rel[2] <= 0.25
    if not (above or start_is_inside(rel, clearance, hole_depth)):
        raise ValueError(f"{name}={start.tolist()} is {rel.round(4).tolist()} m from the hole entry; valid: "
                         f"|dx|, |dy| <= {SETPOINT_LATERAL_LIMIT_M} m and 0 < dz <= 0.25 m, or inside the hole "
                         f"(<= {clearance / 2:.5f} m off its axis, 0 to {hole_depth - 0.002:.3f} m deep)")


def check_hole_pose(pose) -> np.ndarray:
    """``pose`` = world ``(x, y, yaw)`` (m, m, rad) as an array if the hole may be put there (within
    ``placement.MAX_HOLE_XY_M`` of the nominal hole axis per axis, ``|yaw| <= placement.MAX_HOLE_YAW_RAD``),
    else ``ValueError``."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"hole_pose={np.asarray(pose).tolist()} must be 3 finite numbers (x m, y m, yaw rad)")
    off = p[:2] - np.asarray(HOLE_XY)
    if np.any(np.abs(off) > placement.MAX_HOLE_XY_M + 1e-12) or abs(p[2]) > placement.MAX_HOLE_YAW_RAD + 1e-12:
        raise ValueError(f"hole_pose={p.tolist()} is {off.round(4).tolist()} m, {p[2]:.4f} rad from the nominal hole; "
                         f"valid: |dx|, |dy| <= {placement.MAX_HOLE_XY_M} m and |yaw| <= {placement.MAX_HOLE_YAW_RAD:.4f} rad")
    return p
