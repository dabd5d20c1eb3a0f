"""The task's arena: floor, table, one hole block per shape and the fixed ``workspace`` camera.

All four hole blocks are built into one model. The active block sits at the hole pose; the others
are parked below the floor (static bodies, so moving them is a write to ``model.body_pos``), which
is what makes a shape switch at reset cost microseconds instead of a ~150 ms model rebuild.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from robosuite.models.arenas import Arena
from robosuite.utils.mjcf_utils import array_to_string

from robosuite_peg.models import shapes

ASSET_DIR = Path(__file__).parent / "assets"
TABLE_TOP_Z = 0.8
"""Height of the table top above the floor, m."""
HOLE_XY = (-0.06, 0.0)
"""Hole axis (x, y) in the world frame, m; the robot base stands at x = -0.56."""
BLOCK_HALF_WIDTH_M = 0.15
"""Half-width of the square hole block, m: the controller's set-point box (0.11 m, beyond the 100 mm
largest start offset) plus the peg's 23 mm radius and a margin, so the peg always rests on the block
and can get below the entry only through the hole."""
HIDDEN_Z = -1.0
"""Height at which inactive hole blocks are parked (below the floor, out of sight and contact), m."""
CAMERA_FOVY_DEG = 43.0
"""Vertical field of view of the workspace camera (the Kinect's 43 deg; a 640x480 frame cropped to
480x480 keeps the vertical FOV, so rendering a square image at this fovy is equivalent)."""
CAMERA_POS = (0.42, 0.0, 1.22)
"""Workspace camera position, world frame, m (in front of and above the block, like the paper's Kinect)."""


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo ``xyaxes`` of a camera at ``pos`` looking at ``target`` with world z up."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.concatenate([right, up])


class PegInHoleArena(Arena):
    """Table arena with one hole block per shape (see the module docstring).

    Args:
        peg_size, clearance, hole_depth: hole geometry (m), see :mod:`robosuite_peg.models.shapes`.
        block_friction: sliding friction of the block's walls and top.
    """

    def __init__(self, peg_size: float, clearance: float, hole_depth: float, block_friction: float = 0.6,
                 chamfer: float = 0.0, shape_names: tuple[str, ...] = shapes.SHAPES):
        super().__init__(str(ASSET_DIR / "peg_arena.xml"))
        self.hole_depth = hole_depth
        self.shape_names = tuple(shape_names)
        self.entry_pos = np.array([HOLE_XY[0], HOLE_XY[1], TABLE_TOP_Z + hole_depth])
        """Nominal hole entry centre (world, m); an episode's hole pose moves the active block from here."""
        self.block_bodies = {}
        for shape in self.shape_names:
            tag = shape.replace(":", "")
            body = ET.SubElement(
                self.worldbody,
                "body",
                name=block_body_name(shape),
                pos=array_to_string(self._parked_pos(shape)),
            )
            # An explicit inertial frame at the body origin: without it MuJoCo derives a static body's
            # inertial frame from where the body sits at compile time, so a block moved at reset and the
            # same block compiled there (``env.episode_xml()``) would order contacts differently.
            ET.SubElement(body, "inertial", pos="0 0 0", mass="1", diaginertia="0.001 0.001 0.001")
            boxes = shapes.hole_wall_boxes(shape, peg_size, clearance, hole_depth, BLOCK_HALF_WIDTH_M, chamfer=chamfer)
            for i, box in enumerate(boxes):
                ET.SubElement(
                    body,
                    "geom",
                    name=f"hole_{tag}_wall{i}",
                    type="box",
                    pos=array_to_string(box.center),
                    size=array_to_string(box.half_size),
                    quat=array_to_string(box.quat),
                    material="block_mat",
                    group="2",
                    friction=f"{block_friction} 0.005 0.0001",
                    condim="3",
                )
            self.block_bodies[shape] = body
        target = self.entry_pos + np.array([0.0, 0.0, 0.03])
        ET.SubElement(
            self.worldbody,
            "camera",
            name="workspace",
            mode="fixed",
            pos=array_to_string(CAMERA_POS),
            xyaxes=array_to_string(look_at_xyaxes(np.array(CAMERA_POS), target)),
            fovy=str(CAMERA_FOVY_DEG),
        )

    def _parked_pos(self, shape: str) -> np.ndarray:
        index = self.shape_names.index(shape)
        return np.array([2.0 + 0.5 * (index % 8), 2.0 + 0.5 * (index // 8), HIDDEN_Z])

    def block_pos(self, shape: str, active: bool) -> np.ndarray:
        """World position of the block body of ``shape`` at the nominal hole pose, or parked."""
        return self.entry_pos.copy() if active else self._parked_pos(shape)


def block_body_name(shape: str) -> str:
    """Name of the hole block body of ``shape``."""
    return "hole_block_" + shape.replace(":", "")
