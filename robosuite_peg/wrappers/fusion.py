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


class FusionObservation(gymnasium.ObservationWrapper):
    """Dict observations -> ``Box(134,)`` float32: the frozen 128-d code of (RGB, depth, pose), then F/T.

    The F/T part is ``ft`` scaled by ``robosuite_peg.fusion.preprocess`` constants (force / 10 N,
    torque / 0.5 N m). The images go through ``robosuite_peg.data.frame_tensors`` and
    ``robosuite_peg.fusion.preprocess``, the same code the dataset reader and the training use. The
    encoder runs under ``torch.inference_mode()`` and never trains.

    ``with_ft=False`` gives the 128-d code alone (the ablation study's ``fusion_no_ft`` state).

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
                 allow_condition_mismatch: bool = False, with_ft: bool = True):
        super().__init__(env)
        self.with_ft = bool(with_ft)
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
        dim = STATE_DIM if self.with_ft else CODE_DIM
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)

    def observation(self, observation: dict) -> np.ndarray:
        frame = frame_tensors(observation[f"{CAMERA}_image"], observation[f"{CAMERA}_depth"],
                              observation["peg_pose"], observation["ft"])
        with torch.inference_mode():
            code = self.encoder({k: v[None] for k, v in frame.items()})[0].cpu()
            if not self.with_ft:
                return code.numpy().astype(np.float32)
            ft = scale_ft(frame["ft"])
        return torch.cat([code, ft]).numpy().astype(np.float32)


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
    import robosuite_peg  # noqa: F401  (registers the Gymnasium ids)
    from robosuite_peg.environments.gym_env import GYM_IDS

    encoder = checkpoint if isinstance(checkpoint, FrozenEncoder) else load_encoder(checkpoint, device=device)
    condition = env_kwargs.pop("condition", encoder.condition)
    if condition not in GYM_IDS:
        raise ValueError(f"condition={condition!r}; valid conditions are {list(GYM_IDS)}")
    check_condition(encoder.condition, condition, allow_condition_mismatch,
                    "the fusion encoder" if encoder is checkpoint else f"the fusion encoder {checkpoint}")
    env = gymnasium.make(GYM_IDS[condition], **{**env_kwargs, "obs_mode": "dict"})
    return FusionObservation(env, encoder, allow_condition_mismatch=allow_condition_mismatch)
