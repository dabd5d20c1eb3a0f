"""``FusionObservation``: the frozen fusion encoder as a Gymnasium observation wrapper (134-d state)."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import torch

from robosuite_peg.data.dataset import frame_tensors
from robosuite_peg.fusion.checkpoint import FrozenEncoder, check_condition, load_encoder
from robosuite_peg.fusion.preprocess import scale_ft

CAMERA = "workspace"
STATE_DIM = 134
"""128-d fusion code + 6-d scaled F/T (paper: the SAC state)."""
CODE_DIM = 128
"""The fusion code alone (``with_ft=False``)."""
HOLE_OFFSET_DIM = 3
"""The hole-relative tip estimate appended with ``hole_offset_scale`` (the ``fusion_hole`` state)."""
HOLE_YAW_DIM = 1
"""The hole-relative yaw estimate appended with ``hole_yaw=True`` (the ``fusion_hole_yaw`` state)."""


class FusionObservation(gymnasium.ObservationWrapper):
    """Dict observations -> ``Box(134,)`` float32: the frozen 128-d code of (RGB, depth, pose), then F/T.

    The F/T part is ``ft`` scaled by ``robosuite_peg.fusion.preprocess`` constants (force / 10 N,
    torque / 0.5 N m). The images go through ``robosuite_peg.data.frame_tensors`` and
    ``robosuite_peg.fusion.preprocess``, the same code the dataset reader and the training use. The
    encoder runs under ``torch.inference_mode()`` and never trains.

    ``with_ft=False`` gives the 128-d code alone (the ablation study's ``fusion_no_ft`` state).

    ``hole_offset_scale`` (m; ``None``: off) appends 3 values (the ``fusion_hole`` state, 137-d): the robot's
    nominal tip (``peg_pose``, through the robot's known mounting) minus the hole target the encoder's hole head
    reads from the code (x, y; the target's height is the block's, which never moves), divided by the scale. It
    is the privileged state's tip offset as a robot can estimate it: from the camera (the head, ~1 mm) and the
    robot's own pose reading (the in-hand error, unreported, stays in it). Needs an encoder trained with the hole
    loss (``train-fusion --hole-weight``) and the task env.

    ``hole_yaw=True`` (with ``hole_offset_scale``) appends one more value (the ``fusion_hole_yaw`` state, 138-d):
    the hole's yaw as the head estimates it minus the peg's yaw reading (``peg_pose[5]``; both about world +z),
    rad: how far the peg has to turn. Needs a head trained where the hole turns (``tight``).

    The encoder must have been trained under the env's task condition (``env.unwrapped.robosuite_env.condition``):
    another condition is a ``ValueError`` naming both, unless ``allow_condition_mismatch=True``. An env
    that does not tell its condition (a test double) is not checked.

    Example:
        >>> env = FusionObservation(gymnasium.make("robosuite_peg/PegInHole-v0", obs_mode="dict"), "run/fusion.pt")
        >>> obs, info = env.reset(seed=0)   # doctest: +SKIP
        >>> obs.shape                        # doctest: +SKIP
        (134,)
    """

    def __init__(self, env: gymnasium.Env, checkpoint: str | Path | FrozenEncoder, device: str = "auto",
                 allow_condition_mismatch: bool = False, with_ft: bool = True, hole_offset_scale: float | None = None,
                 hole_yaw: bool = False):
        super().__init__(env)
        self.hole_yaw = bool(hole_yaw)
        if self.hole_yaw and hole_offset_scale is None:
            raise ValueError("hole_yaw=True appends to the hole-relative tip estimate: give hole_offset_scale too")
        self.with_ft = bool(with_ft)
        if hole_offset_scale is not None and not (isinstance(hole_offset_scale, (int, float))
                                                  and not isinstance(hole_offset_scale, bool)
                                                  and np.isfinite(hole_offset_scale) and hole_offset_scale > 0):
            raise ValueError(f"hole_offset_scale={hole_offset_scale!r} must be None (off) or a finite number > 0 (m)")
        self.hole_offset_scale = None if hole_offset_scale is None else float(hole_offset_scale)
        space = env.observation_space
        needed = (f"{CAMERA}_image", f"{CAMERA}_depth", "peg_pose", "ft")
        if not isinstance(space, gymnasium.spaces.Dict) or any(k not in space.spaces for k in needed):
            raise ValueError(f"FusionObservation needs a Dict observation space with {list(needed)} "
                             "(make the env with obs_mode='dict')")
        self.encoder = checkpoint if isinstance(checkpoint, FrozenEncoder) else load_encoder(checkpoint, device=device)
        env_condition = env_task_condition(env)
        if env_condition is not None:
            source = f"the fusion encoder {checkpoint}" if not isinstance(checkpoint, FrozenEncoder) else "the fusion encoder"
            check_condition(self.encoder.condition, env_condition, allow_condition_mismatch, source)
        if self.hole_offset_scale is not None:
            self.encoder.require_hole_head(f"the fusion encoder {checkpoint}", "the hole-relative tip estimate")
            if getattr(env.unwrapped, "robosuite_env", None) is None:
                raise ValueError("the hole-relative tip estimate needs the task env (PegInHoleGymEnv) to place the "
                                 "robot's tip reading in the world")
        if self.hole_yaw and not self.encoder.has_hole_yaw:
            source = "the fusion encoder" if isinstance(checkpoint, FrozenEncoder) else f"the fusion encoder {checkpoint}"
            raise ValueError(f"the hole-relative yaw estimate needs a hole head that estimates yaw, but {source} "
                             f"was trained where the hole does not turn; train one on a dataset of a condition "
                             "whose hole turns (e.g. robosuite-peg collect --condition tight)")
        dim = ((STATE_DIM if self.with_ft else CODE_DIM) + (HOLE_OFFSET_DIM if self.hole_offset_scale is not None else 0)
               + (HOLE_YAW_DIM if self.hole_yaw else 0))
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)

    def observation(self, observation: dict) -> np.ndarray:
        frame = frame_tensors(observation[f"{CAMERA}_image"], observation[f"{CAMERA}_depth"],
                              observation["peg_pose"], observation["ft"])
        with torch.inference_mode():
            codes = self.encoder({k: v[None] for k, v in frame.items()})
            parts = [codes[0].cpu().numpy()]
            if self.with_ft:
                parts.append(scale_ft(frame["ft"]).numpy())
            if self.hole_offset_scale is not None:
                tip = self._nominal_tip(observation["peg_pose"])
                hole = self.encoder.hole_pose(codes, torch.as_tensor(tip[None, :2])).cpu().numpy()[0]
                parts.append(self._offset(tip, hole[:2]))
                if self.hole_yaw:
                    parts.append(np.array([hole[2] - float(observation["peg_pose"][5])]))
        return np.concatenate(parts).astype(np.float32)

    def hole_offset(self, peg_pose: np.ndarray, hole_xy: np.ndarray) -> np.ndarray:
        """(3,) the nominal tip (``peg_pose``, base frame) minus the estimated hole target (world x, y of
        ``hole_xy``; the target's fixed height), / ``hole_offset_scale``."""
        return self._offset(self._nominal_tip(peg_pose), hole_xy)

    def _nominal_tip(self, peg_pose: np.ndarray) -> np.ndarray:
        """(3,) the robot's tip reading ``peg_pose`` (base frame) in the world."""
        return self.env.unwrapped.robosuite_env.base_to_world(np.asarray(peg_pose, dtype=float)[:3])

    def _offset(self, tip: np.ndarray, hole_xy: np.ndarray) -> np.ndarray:
        # Only the target's height is read from the task: the block moves in x, y and yaw, never in z.
        target = np.array([hole_xy[0], hole_xy[1], self.env.unwrapped.robosuite_env.hole_target_pos[2]])
        return (tip - target) / self.hole_offset_scale


def env_task_condition(env: gymnasium.Env) -> str | None:
    """The task condition of a (wrapped) task env, ``None`` if the env does not tell it."""
    task = getattr(env.unwrapped, "robosuite_env", None)
    condition = getattr(task, "condition", None)
    return condition if isinstance(condition, str) else None


def make_fusion_env(checkpoint: str | Path | FrozenEncoder, device: str = "auto", allow_condition_mismatch: bool = False,
                    **env_kwargs) -> FusionObservation:
    """The 134-d env SAC trains on: the condition's Gymnasium id in dict mode + :class:`FusionObservation`.

    Args:
        checkpoint: ``fusion.pt`` (or a loaded :class:`FrozenEncoder`).
        allow_condition_mismatch: accept an encoder trained under another condition than ``condition``.
        **env_kwargs: task kwargs; ``condition`` defaults to the encoder's (its dataset's) condition.
    """
    from robosuite_peg.environments.gym_env import GYM_IDS

    encoder = checkpoint if isinstance(checkpoint, FrozenEncoder) else load_encoder(checkpoint, device=device)
    condition = env_kwargs.pop("condition", encoder.condition)
    if condition not in GYM_IDS:
        raise ValueError(f"condition={condition!r}; valid conditions are {list(GYM_IDS)}")
    check_condition(encoder.condition, condition, allow_condition_mismatch,
                    "the fusion encoder" if encoder is checkpoint else f"the fusion encoder {checkpoint}")
    env = gymnasium.make(GYM_IDS[condition], **{**env_kwargs, "obs_mode": "dict"})
    return FusionObservation(env, encoder, allow_condition_mismatch=allow_condition_mismatch)
