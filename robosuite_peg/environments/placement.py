"""One placement seam: the per-episode hole pose, the peg's start and the in-hand error.

Like robosuite's ``placement_initializer`` (``environments/manipulation/lift.py``), one sampler object
draws everything that places an episode, from a generator it is handed (the env's ``rng``), so
reset, the collector and the evaluator place episodes the same way and the same seed gives the same
episode. ManiSkill splits build-time randomisation from per-episode draws; here everything drawn
per episode is in :class:`PlacementSampler` and nothing it draws needs a model rebuild.

Frames: hole poses are world ``(x, y, yaw)`` (m, m, rad) of the hole axis, the yaw about world z;
starts are world positions of the peg tip (m); in-hand errors are the peg's offset in the sensor
frame (m) and its tilt about the sensor's x and y axes (rad).

Draw order per episode (fixed, so the paper condition's episodes are the same draws as before
the hole could move): the hole pose (only if its range is set), the in-hand error (only if set),
then the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_HOLE_XY_M = 0.05
"""Largest hole-position range, m: the moved block stays on the table and in the camera's view."""
MAX_HOLE_YAW_RAD = math.radians(10.0)
"""Largest hole-yaw range, rad: the yawed block still covers the set-point box with the peg on it."""
MAX_PEG_OFFSET_XY_M = 0.003
"""Largest in-hand lateral offset range, m."""
MAX_PEG_TILT_RAD = math.radians(3.0)
"""Largest in-hand tilt range, rad."""
START_KINDS = ("workspace", "around", "inside", "fixed")
"""Kinds of start :meth:`PlacementSampler.start` draws (see there)."""


def _check_keys(name: str, value: dict, valid: tuple[str, ...]) -> None:
    if not isinstance(value, dict):
        raise ValueError(f"{name}={value!r} must be None or a dict with keys {list(valid)}")
    unknown = set(value) - set(valid)
    if unknown:
        raise ValueError(f"{name} has unknown keys {sorted(unknown)}; valid keys are {list(valid)}")


def _check_radius(name: str, value, upper: float) -> float:
    try:
        r = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} must be a number in [0, {upper:.6g}]") from None
    if not np.isfinite(r) or not 0.0 <= r <= upper:
        raise ValueError(f"{name}={value!r} must lie in [0, {upper:.6g}]")
    return r


def validate_hole_pose_range(value) -> dict[str, float] | None:
    """``None`` or ``{"xy": r_m, "yaw": r_rad}`` (missing keys: 0), each in its valid range."""
    if value is None:
        return None
    _check_keys("hole_pose_range", value, ("xy", "yaw"))
    return {"xy": _check_radius("hole_pose_range['xy']", value.get("xy", 0.0), MAX_HOLE_XY_M),
            "yaw": _check_radius("hole_pose_range['yaw']", value.get("yaw", 0.0), MAX_HOLE_YAW_RAD)}


def validate_peg_offset_range(value) -> dict[str, float] | None:
    """``None`` or ``{"xy": m, "tilt": rad}`` (missing keys: 0), each in its valid range."""
    if value is None:
        return None
    _check_keys("peg_offset_range", value, ("xy", "tilt"))
    return {"xy": _check_radius("peg_offset_range['xy']", value.get("xy", 0.0), MAX_PEG_OFFSET_XY_M),
            "tilt": _check_radius("peg_offset_range['tilt']", value.get("tilt", 0.0), MAX_PEG_TILT_RAD)}


@dataclass(frozen=True)
class InHandError:
    """The peg's pose error in the sensor frame: ``xy`` offset (m) and tilt about x and y (rad)."""

    xy: tuple[float, float] = (0.0, 0.0)
    tilt: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class PlacementSampler:
    """Draws an episode's hole pose, start and in-hand error (see the module docstring).

    Attributes:
        nominal_hole_xy: the hole axis at zero offset, world (x, y), m.
        hole_pose_range: ``None`` (fixed hole) or ``{"xy": r, "yaw": r}``: uniform in [-r, r] per axis.
        start_xy: (lo, hi) of ``|dx|``, ``|dy|`` of the workspace start from the entry, m (random signs).
        start_z: (lo, hi) height of the workspace start above the entry, m.
        peg_offset_range: ``None`` or ``{"xy": r, "tilt": r}``: uniform in [-r, r] per axis.
    """

    nominal_hole_xy: tuple[float, float]
    hole_pose_range: dict | None
    start_xy: tuple[float, float]
    start_z: tuple[float, float]
    peg_offset_range: dict | None = None

    def hole_pose(self, rng: np.random.Generator) -> np.ndarray:
        """World ``(x, y, yaw)`` of the hole; no draw at all when the range is ``None``."""
        x, y = self.nominal_hole_xy
        if self.hole_pose_range is None:
            return np.array([x, y, 0.0])
        r, ry = self.hole_pose_range["xy"], self.hole_pose_range["yaw"]
        dx, dy, yaw = rng.uniform([-r, -r, -ry], [r, r, ry])
        return np.array([x + dx, y + dy, yaw])

    def in_hand(self, rng: np.random.Generator) -> InHandError:
        """The episode's in-hand error; no draw when the range is ``None``."""
        if self.peg_offset_range is None:
            return InHandError()
        r, t = self.peg_offset_range["xy"], self.peg_offset_range["tilt"]
        ox, oy, tx, ty = rng.uniform([-r, -r, -t, -t], [r, r, t, t])
        return InHandError((float(ox), float(oy)), (float(tx), float(ty)))

    def start(
        self,
        rng: np.random.Generator,
        entry: np.ndarray,
        kind: str = "workspace",
        *,
        around_xy_m: float = 0.03,
        around_z_m: tuple[float, float] = (0.005, 0.04),
        inside_radius_m: float = 0.0,
        inside_depth_m: tuple[float, float] = (0.005, 0.04),
        position: np.ndarray | None = None,
    ) -> np.ndarray:
        """A start of the peg tip (world, m) relative to the hole ``entry`` (world, m).

        Kinds: ``"workspace"`` (the task's start volume: ``|dx|, |dy|`` in ``start_xy`` with random
        signs, ``dz`` in ``start_z``; the paper's > 60 mm per axis), ``"around"`` (uniform in
        ``+-around_xy_m`` laterally and ``around_z_m`` above the entry), ``"inside"`` (uniform in a disc
        of ``inside_radius_m`` about the axis, ``inside_depth_m`` below the entry), ``"fixed"``
        (``position``, returned as given).
        """
        entry = np.asarray(entry, dtype=float)
        if kind == "workspace":
            lo, hi = self.start_xy
            dxy = rng.uniform(lo, hi, size=2) * rng.choice([-1.0, 1.0], size=2)
            return entry + np.array([dxy[0], dxy[1], rng.uniform(*self.start_z)])
        if kind == "around":
            a = around_xy_m
            return entry + np.array([rng.uniform(-a, a), rng.uniform(-a, a), rng.uniform(*around_z_m)])
        if kind == "inside":
            r = inside_radius_m * math.sqrt(rng.random())
            theta = rng.uniform(0, 2 * math.pi)
            return entry + np.array([r * math.cos(theta), r * math.sin(theta), -rng.uniform(*inside_depth_m)])
        if kind == "fixed":
            if position is None:
                raise ValueError("start kind 'fixed' needs position=")
            return np.asarray(position, dtype=float).copy()
        raise ValueError(f"start kind {kind!r}; valid kinds are {list(START_KINDS)}")
