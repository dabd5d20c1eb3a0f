"""The hole head's labels: the hole's world pose, the aim point or the hole relative to the peg, and the head
standardised on them.

:func:`aim_labels` (``TrainConfig.hole_target="aim"``) needs the robot base's world x, y (:func:`robot_base_xy`);
:func:`relative_labels` (``"relative"``) needs only the tip's offset from the hole; :func:`head_labels` picks one by
name; :func:`hole_head_for` builds the :class:`~robosuite_peg.fusion.model.HoleHead` for a training split (with yaw
where the hole turns). :mod:`robosuite_peg.fusion.train` uses and re-exports them.
"""

from __future__ import annotations

import numpy as np
import torch

from robosuite_peg.fusion.model import HoleHead
from robosuite_peg.fusion.probes import HOLE_STATIC_STD_M, HOLE_STATIC_YAW_STD_RAD, yaw_defined


def robot_base_xy(tag: dict) -> np.ndarray:
    """(2,) world x, y of the robot's base (its mounting, fixed for a task) in the dataset's ``tag`` condition."""
    import robosuite

    env = robosuite.make("PegInHoleMultiShape", condition=tag["condition"], **tag["task_kwargs"],
                         has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False)
    try:
        env.reset()
        return np.asarray(env.base_to_world(np.zeros(3))[:2], dtype=np.float64)
    finally:
        env.close()


def nominal_tip_xy(pose, base_xy):
    """(N, 2) the robot's nominal tip in the world (x, y), from its base-frame reading ``pose`` (N, >= 2) and the
    base's world ``base_xy`` (:func:`robot_base_xy`; the mounting is not turned). Numpy arrays or tensors."""
    return pose[:, :2] + base_xy


def aim_labels(hole_pose, pose, target_offset, base_xy):
    """The aim point, per sample: ``hole_pose`` with its (x, y) replaced by the nominal tip's world (x, y) (``pose``,
    the base-frame reading, + ``base_xy``) less the true tip's offset from the hole target (``target_offset``):
    the hole less the in-hand offset. Works on numpy arrays and on tensors; ``base_xy=None`` returns ``hole_pose``."""
    if base_xy is None:
        return hole_pose
    out = hole_pose.clone() if isinstance(hole_pose, torch.Tensor) else np.array(hole_pose, dtype=float).reshape(-1, 3)
    out[:, :2] = nominal_tip_xy(pose, base_xy) - target_offset[:, :2]
    return out


def relative_labels(hole_pose, target_offset):
    """The hole relative to the peg, per sample (``TrainConfig.hole_target="relative"``): ``hole_pose`` with its
    (x, y) replaced by the hole target less the *true* tip, ``-target_offset`` (world frame, m). The camera sees
    both in one picture, so a camera that moved shifts the two alike and leaves their difference; the served
    estimate, the nominal tip plus this difference, is the :func:`aim_labels` aim point. Works on numpy arrays and on
    tensors."""
    out = hole_pose.clone() if isinstance(hole_pose, torch.Tensor) else np.array(hole_pose, dtype=float).reshape(-1, 3)
    out[:, :2] = -target_offset[:, :2]
    return out


def head_labels(hole_target: str, hole_pose, pose, target_offset, base_xy=None):
    """What a head of ``hole_target`` learns, per sample: the hole (``"hole"``), the :func:`aim_labels` (``"aim"``,
    with ``base_xy``) or the :func:`relative_labels` (``"relative"``)."""
    if hole_target == "relative":
        return relative_labels(hole_pose, target_offset)
    if hole_target == "aim":
        return aim_labels(hole_pose, pose, target_offset, base_xy)
    return hole_pose


def hole_head_for(labels: dict, data_dir, base_xy=None, hole_target: str | None = None) -> HoleHead:
    """A :class:`HoleHead` standardised on what a head of ``hole_target`` learns (:func:`head_labels`; ``base_xy``
    for ``"aim"``; ``None``: ``"aim"`` with a ``base_xy``, else ``"hole"``) in a training split's ``labels()``. A
    ``"relative"`` head's (x, y) is scaled by the *hole's* spread, not its own (the peg's start distance, several
    times larger): the loss then weighs a millimetre as a ``"hole"`` head's does, and ``hole_weight`` keeps its
    meaning.

    Raises:
        ValueError: the hole does not move in the training split (the ``paper`` condition): nothing to learn.
    """
    hole_target = hole_target or ("aim" if base_xy is not None else "hole")
    pose = labels["hole_pose"] if hole_target == "hole" else head_labels(hole_target, labels["hole_pose"],
                                                                         labels["pose"], labels["target_offset"], base_xy)
    pose = np.asarray(pose, dtype=float).reshape(-1, 3)
    hole = np.asarray(labels["hole_pose"], dtype=float).reshape(-1, 3)[:, :2] if hole_target == "relative" else pose[:, :2]
    std = hole.std(0) if len(hole) else np.zeros(2)
    if np.any(std < HOLE_STATIC_STD_M):
        raise ValueError(f"hole_weight > 0 needs a dataset whose hole moves, but in {data_dir}'s training split the "
                         f"hole's x, y std is {(1000 * std).round(4).tolist()} mm; collect one under a condition "
                         "with a moving hole (e.g. --condition moving_hole) or use --hole-weight 0")
    turning = pose[yaw_defined(labels["shape"])] if "shape" in labels else pose
    yaw_std = float(turning[:, 2].std()) if len(turning) else 0.0
    if yaw_std >= HOLE_STATIC_YAW_STD_RAD:
        # The hole turns too (``tight``): the head estimates its yaw beside its position.
        return HoleHead(pose.mean(0), np.append(std, yaw_std))
    return HoleHead(pose[:, :2].mean(0), std)
