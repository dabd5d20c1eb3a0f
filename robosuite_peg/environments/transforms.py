"""Rotations and quaternions of :class:`~robosuite_peg.environments.peg_in_hole.PegInHoleMultiShape`.

Quaternions are MuJoCo's ``(w, x, y, z)``. The episode's model edits (hole yaw, in-hand tilt) go through
:func:`exact_unit_quat`, and their read-backs (:mod:`~robosuite_peg.environments.episode_record`) are the
inverses written here beside them.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["NOMINAL_ROTATION", "exact_unit_quat", "rpy_from_matrix", "tilt_from_quat", "tilt_quat", "yaw_from_quat", "yaw_matrix",
           "yaw_quat"]

NOMINAL_ROTATION = np.diag([1.0, -1.0, -1.0])
"""Nominal peg orientation in the world: tool z (towards the tip) points down, tool x along world x."""


def exact_unit_quat(q) -> np.ndarray:
    """``q`` normalised so that MuJoCo's compiler (which divides a body ``quat`` by its norm) keeps it bit
    for bit: written to XML at full precision, the model compiled from it holds the same numbers."""
    q = np.array(q, dtype=float)
    # One division can leave the norm an ulp off 1.0: divide again until it reads exactly 1.0 (most
    # quaternions need 0 or 1 rounds; about 1 in 100 alternates between two roundings, hence the cap).
    for _ in range(16):
        a, b, c, d = (float(x) for x in q)
        norm = math.sqrt(a * a + b * b + c * c + d * d)
        if norm == 1.0:
            break
        q = np.array([a / norm, b / norm, c / norm, d / norm])
    return q


def rpy_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) with ``rot = Rz(yaw) Ry(pitch) Rx(roll)`` (scipy's extrinsic ``"xyz"``).

    Closed form: scipy's ``Rotation.from_matrix(...).as_euler`` costs ~1 ms a call here.
    """
    pitch = -np.arcsin(np.clip(rot[2, 0], -1.0, 1.0))
    return np.array([np.arctan2(rot[2, 1], rot[2, 2]), pitch, np.arctan2(rot[1, 0], rot[0, 0])])


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about world z by ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quat(yaw: float) -> np.ndarray:
    """The exact unit quaternion of a turn by ``yaw`` (rad) about z (the hole block's model pose)."""
    half = 0.5 * yaw
    return exact_unit_quat([math.cos(half), 0.0, 0.0, math.sin(half)])


def yaw_from_quat(q) -> float:
    """The inverse of :func:`yaw_quat` (rad)."""
    return 2.0 * math.atan2(q[3], q[0])


def tilt_quat(tilt) -> np.ndarray:
    """The exact unit quaternion of a tilt about x by ``tilt[0]``, then about y by ``tilt[1]`` (rad)."""
    hx, hy = 0.5 * tilt[0], 0.5 * tilt[1]
    qx = np.array([math.cos(hx), math.sin(hx), 0.0, 0.0])
    qy = np.array([math.cos(hy), 0.0, math.sin(hy), 0.0])
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, qy, qx)
    return exact_unit_quat(quat)


def tilt_from_quat(q) -> tuple[float, float]:
    """The inverse of :func:`tilt_quat`: ``(about x, about y)`` (rad)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, q)
    rot = rot.reshape(3, 3)
    return float(math.atan2(-rot[1, 2], rot[1, 1])), float(math.atan2(-rot[2, 0], rot[0, 0]))

