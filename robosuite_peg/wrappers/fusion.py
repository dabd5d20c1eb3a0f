"""``FusionObservation``: the frozen fusion encoder as a Gymnasium observation wrapper (134-d state)."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import torch

from robosuite_peg.data.dataset import frame_tensors
from robosuite_peg.fusion.preprocess import scale_ft
from robosuite_peg.fusion.train import FrozenEncoder, load_encoder

CAMERA = "workspace"
STATE_DIM = 134
"""128-d fusion code + 6-d scaled F/T (paper: the SAC state)."""


class FusionObservation(gymnasium.ObservationWrapper):
    """Dict observations -> ``Box(134,)`` float32: the frozen 128-d code of (RGB, depth, pose), then F/T.

    The F/T part is ``ft`` scaled by ``robosuite_peg.fusion.preprocess`` constants (force / 10 N,
    torque / 0.5 N m). The images go through ``robosuite_peg.data.frame_tensors`` and
    ``robosuite_peg.fusion.preprocess``, the same code the dataset reader and the training use. The
    encoder runs under ``torch.inference_mode()`` and never trains.

    Example:
        >>> env = FusionObservation(gymnasium.make("robosuite_peg/PegInHole-v0", obs_mode="dict"), "run/fusion.pt")
        >>> obs, info = env.reset(seed=0)   # doctest: +SKIP
        >>> obs.shape                        # doctest: +SKIP
        (134,)
    """

    def __init__(self, env: gymnasium.Env, checkpoint: str | Path | FrozenEncoder, device: str = "auto"):
        super().__init__(env)
        space = env.observation_space
        needed = (f"{CAMERA}_image", f"{CAMERA}_depth", "peg_pose", "ft")
        if not isinstance(space, gymnasium.spaces.Dict) or any(k not in space.spaces for k in needed):
            raise ValueError(f"FusionObservation needs a Dict observation space with {list(needed)} "
                             "(make the env with obs_mode='dict')")
        self.encoder = checkpoint if isinstance(checkpoint, FrozenEncoder) else load_encoder(checkpoint, device=device)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(STATE_DIM,), dtype=np.float32)

    def observation(self, observation: dict) -> np.ndarray:
        frame = frame_tensors(observation[f"{CAMERA}_image"], observation[f"{CAMERA}_depth"],
                              observation["peg_pose"], observation["ft"])
        with torch.inference_mode():
            code = self.encoder({k: v[None] for k, v in frame.items()})[0].cpu()
            ft = scale_ft(frame["ft"])
        return torch.cat([code, ft]).numpy().astype(np.float32)


def make_fusion_env(checkpoint: str | Path, device: str = "auto", **env_kwargs) -> FusionObservation:
    """The 134-d env SAC trains on: ``robosuite_peg/PegInHole-v0`` in dict mode + :class:`FusionObservation`."""
    import robosuite_peg  # noqa: F401  (registers the Gymnasium id)

    env_kwargs = {**env_kwargs, "obs_mode": "dict"}
    return FusionObservation(gymnasium.make("robosuite_peg/PegInHole-v0", **env_kwargs), checkpoint, device=device)
