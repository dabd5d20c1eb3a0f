"""Network input preprocessing: one function for training and serving (no train/serve skew).

Choices where the paper (Section 2.2) is silent, kept fixed by :data:`PREPROCESS_VERSION`:

* **RGB**: float in [0, 1] (the reader's and the wrapper's common format, ``data.frame_tensors``),
  used as is; the decoder predicts it through a sigmoid.
* **Depth**: metric metres mapped linearly from [:data:`DEPTH_MIN_M`, :data:`DEPTH_MAX_M`] (the
  camera sees the table at ~0.45 m and the floor up to ~1.6 m) to [0, 1] and clipped; the decoder
  predicts the normalised depth through a sigmoid. Depth losses are therefore in units of 1.4 m.
* **Pose**: the ``peg_pose`` observation (tip position in the robot base frame, m, and roll/pitch/yaw
  relative to the nominal insertion orientation, rad: no angle wrap), standardised per component
  with the training split's mean and std (saved in the checkpoint as ``stats``). The next pose is
  predicted in the same standardised units, so the pose MSE is unit-free.
* **Action**: the executed displacement (m) divided by the task's ``action_scale_m``, i.e. in
  action units (about [-1, 1]).
* **F/T** (not an encoder input; appended to the 128-d code by the wrapper): force / :data:`FORCE_SCALE_N`
  and torque / :data:`TORQUE_SCALE_NM`, so the 20 N force limit reads 2.
"""

from __future__ import annotations

import torch

PREPROCESS_VERSION = 1
"""Bumped whenever any of the mappings below changes; checkpoints record it."""

DEPTH_MIN_M = 0.2
DEPTH_MAX_M = 1.6
FORCE_SCALE_N = 10.0
TORQUE_SCALE_NM = 0.5
POSE_STD_FLOOR = 1e-3
"""Lower bound of the pose std used for standardising (a component that never varies stays finite)."""


def pose_stats(poses: torch.Tensor) -> dict[str, list[float]]:
    """Mean and std (floored) of (N, 6) poses: the ``stats`` saved with a checkpoint."""
    poses = poses.double()
    return {"pose_mean": poses.mean(0).tolist(), "pose_std": poses.std(0).clamp_min(POSE_STD_FLOOR).tolist()}


def normalize_depth(depth_m: torch.Tensor) -> torch.Tensor:
    """Metric depth -> [0, 1] (see the module docstring)."""
    return ((depth_m - DEPTH_MIN_M) / (DEPTH_MAX_M - DEPTH_MIN_M)).clamp(0.0, 1.0)


def normalize_pose(pose: torch.Tensor, stats: dict) -> torch.Tensor:
    mean = torch.as_tensor(stats["pose_mean"], dtype=pose.dtype, device=pose.device)
    std = torch.as_tensor(stats["pose_std"], dtype=pose.dtype, device=pose.device)
    return (pose - mean) / std


def scale_ft(ft: torch.Tensor) -> torch.Tensor:
    """F/T in N and N m -> the wrapper's scaled units."""
    scale = torch.tensor([FORCE_SCALE_N] * 3 + [TORQUE_SCALE_NM] * 3, dtype=ft.dtype, device=ft.device)
    return ft / scale


def preprocess(batch: dict[str, torch.Tensor], stats: dict, action_scale_m: float | None = None) -> dict[str, torch.Tensor]:
    """Network inputs (and targets) from reader-format tensors (batched).

    ``batch`` holds ``rgb`` (B, 3, H, W) in [0, 1], ``depth`` (B, 1, H, W) m, ``pose`` (B, 6) and
    optionally ``action`` (B, 3) m and the ``next_*`` keys. Returns the same keys normalised.
    """
    out = {}
    for prefix in ("", "next_"):
        if f"{prefix}rgb" in batch:
            out[f"{prefix}rgb"] = batch[f"{prefix}rgb"].float()
        if f"{prefix}depth" in batch:
            out[f"{prefix}depth"] = normalize_depth(batch[f"{prefix}depth"].float())
        if f"{prefix}pose" in batch:
            out[f"{prefix}pose"] = normalize_pose(batch[f"{prefix}pose"].float(), stats)
    if "action" in batch:
        if action_scale_m is None:
            raise ValueError("preprocess needs action_scale_m to scale the action")
        out["action"] = batch["action"].float() / float(action_scale_m)
    return out
