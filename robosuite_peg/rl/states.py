"""The states a policy can act on: the paper's fused state and the two simpler baselines' states.

* ``"fusion"``: the paper's 134-d state, the frozen fusion code of (RGB, depth, pose) plus the scaled
  noisy F/T (:class:`robosuite_peg.wrappers.FusionObservation`); needs the camera and a ``fusion.pt``.
* ``"privileged"``: 12-d ground truth a real robot does not have: the tip's offset from the hole target
  (world frame, / :data:`POS_SCALE_M`; the true tip and the episode's hole, so in-hand error and hole
  motion are in it), the peg's roll/pitch/yaw error (rad; the yaw relative to the episode's hole yaw)
  and the *noise-free* F/T (scaled as the fusion wrapper scales it). No camera, no noise.
* ``"pose_ft"``: 12-d what the robot's own sensors give without the fusion code: the ``peg_pose``
  observation (tip position, robot base frame, centred on :data:`WORKSPACE_CENTER_BASE_M` and
  / :data:`POS_SCALE_M`; roll/pitch/yaw in rad) and the *noisy* ``ft`` reading (scaled). No camera.

Under the ``paper`` condition the hole is fixed in the world, so ``privileged`` and ``pose_ft`` carry
the same geometric information; they differ in the frame (hole-relative vs. robot base) and in the F/T
noise. Under ``uncertain`` and ``tight`` the hole moves per episode and only ``privileged`` (and the
camera, through ``fusion``) knows where it is.
:func:`make_state_env` builds the Gymnasium env for a state; every env takes the task's kwargs
(``condition`` included). The states are observations only: the action space is the task's
(3-D, or 4-D ``[dx, dy, dz, dyaw]`` under ``action_space="xyz_yaw"``).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np

from robosuite_peg.fusion.preprocess import FORCE_SCALE_N, TORQUE_SCALE_NM

STATES = ("fusion", "privileged", "pose_ft")
"""Valid policy states."""
POS_SCALE_M = 0.1
"""Positions in the low-dimensional states are divided by this (the start offsets are 60-100 mm)."""
WORKSPACE_CENTER_BASE_M = (0.5, 0.0, 0.0)
"""Centre subtracted from the ``pose_ft`` tip position (robot base frame, m): a round point in the
middle of the default start volume, 62 mm above the hole entry (the policy learns where the hole is)."""
LOWDIM_DIM = 12


def validate_state(state: str) -> str:
    if state not in STATES:
        raise ValueError(f"state={state!r}; valid states are {list(STATES)}")
    return state


def _scaled_ft(ft: np.ndarray) -> np.ndarray:
    ft = np.asarray(ft, dtype=np.float64)
    return np.concatenate([ft[:3] / FORCE_SCALE_N, ft[3:6] / TORQUE_SCALE_NM])


class PrivilegedObservation(gymnasium.ObservationWrapper):
    """Flat task env -> 12-d privileged state (see the module docstring)."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(LOWDIM_DIM,), dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        task = self.env.unwrapped.robosuite_env
        rel = (task.peg_tip_pos - task.hole_target_pos) / POS_SCALE_M
        rpy = task.peg_pose()[3:6].astype(np.float64)
        # peg_pose's yaw and the hole's are both about world +z: the peg's yaw relative to the hole.
        rpy[2] -= task.hole_pose[2]
        return np.concatenate([rel, rpy, _scaled_ft(task.ft_true)]).astype(np.float32)


class PoseFTObservation(gymnasium.ObservationWrapper):
    """Flat task env (``peg_pose`` then ``ft``) -> 12-d scaled sensor state (see the module docstring)."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        if env.observation_space.shape != (LOWDIM_DIM,):
            raise ValueError(f"PoseFTObservation needs the flat env of keys ('peg_pose', 'ft'), got {env.observation_space}")
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(LOWDIM_DIM,), dtype=np.float32)
        self._center = np.asarray(WORKSPACE_CENTER_BASE_M)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        pos = (observation[:3] - self._center) / POS_SCALE_M
        return np.concatenate([pos, observation[3:6], _scaled_ft(observation[6:12])]).astype(np.float32)


def make_state_env(state: str, encoder: str | Path | None = None, device: str = "auto",
                   allow_condition_mismatch: bool = False, **env_kwargs) -> gymnasium.Env:
    """The Gymnasium env a policy on ``state`` acts in.

    Args:
        state: one of :data:`STATES`.
        encoder: ``fusion.pt`` (or a loaded ``FrozenEncoder``); required for ``"fusion"`` only.
        device: device of the fusion encoder.
        allow_condition_mismatch: ``"fusion"``: accept an encoder trained under another condition than the env's.
        **env_kwargs: task kwargs (``condition``, ``peg_shape``, ``reward_scale``, ``sensor_noise``, ``render_mode`` ...).
    """
    import robosuite_peg  # noqa: F401  (registers the Gymnasium id)
    from robosuite_peg.environments.gym_env import PegInHoleGymEnv

    validate_state(state)
    if state == "fusion":
        if encoder is None:
            raise ValueError("state='fusion' needs an encoder checkpoint (fusion.pt from robosuite-peg train-fusion)")
        from robosuite_peg.fusion.train import FrozenEncoder, check_condition, load_encoder
        from robosuite_peg.wrappers import FusionObservation

        # Check the condition before the (slow) env is built; the wrapper checks it again on the env itself.
        frozen = encoder if isinstance(encoder, FrozenEncoder) else load_encoder(encoder, device=device)
        check_condition(frozen.condition, env_kwargs.get("condition", "paper"), allow_condition_mismatch,
                        "the fusion encoder" if frozen is encoder else f"the fusion encoder {encoder}")
        return FusionObservation(PegInHoleGymEnv(obs_mode="dict", **env_kwargs), frozen,
                                 allow_condition_mismatch=allow_condition_mismatch)
    env = PegInHoleGymEnv(obs_mode="flat", keys=["peg_pose", "ft"], **env_kwargs)
    return PrivilegedObservation(env) if state == "privileged" else PoseFTObservation(env)
