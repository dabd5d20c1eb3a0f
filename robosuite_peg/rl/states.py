"""The states a policy can act on, in one registry (like SB3's ``policy_aliases``).

Every consumer (the CLI's ``--state`` choices, :class:`~robosuite_peg.rl.config.SACConfig`, training,
evaluation, the pipeline, the study and the reports) reads a state's needs from its :class:`StateSpec`
(:func:`get_state`): its dimension, whether it needs the camera and a fusion encoder (and which kind:
:data:`ENCODER_KINDS`), where its noisy force reading sits, its label and its builder. A new state is one
:func:`register_state` call; :data:`STATES` lists the registered names (a live view).

* ``"fusion"``: the paper's 134-d state, the frozen fusion code of (RGB, depth, pose) plus the scaled
  noisy F/T (:class:`robosuite_peg.wrappers.FusionObservation`); needs the camera and a ``fusion.pt``.
* ``"fusion_no_ft"``: the 128-d fusion code alone (same encoder; the F/T reading is not appended).
* ``"vision_ft"``: 134-d, the code of a fusion network trained *without* the pose input
  (``ArchConfig(use_pose=False)``, encoder kind ``"vision"``) plus the scaled noisy F/T: the peg's pose
  must come from the images.
* ``"fusion_hole"``: 137-d, the paper's state plus the hole-relative tip *estimate* a robot has: its own
  tip reading (``peg_pose``, nominal: the in-hand error stays unreported) minus the hole the encoder's
  hole head reads from the code (``train-fusion --hole-weight``; ~1 mm under ``uncertain``), / :data:`POS_SCALE_M`,
  the privileged state's offset as the camera and the robot can estimate it. The fused code carries the tip
  only to ~8 mm (its tip-offset probe), too coarse for a 0.5 mm fit; this hands SAC the subtraction.
  Needs an encoder with a hole head, so a condition whose hole moves.
* ``"fusion_hole_yaw"``: 138-d, ``fusion_hole`` plus the head's estimate of the hole's yaw minus the peg's yaw
  reading (rad): for ``tight``, where the hole turns and the 4-D action turns the peg. Needs a head with yaw
  (an encoder trained on data where the hole turns).
* ``"fusion_hole_no_ft"`` (131-d), ``"fusion_hole_yaw_no_ft"`` (132-d): the two hole states without the F/T
  reading (what touch buys, with the camera's estimate kept).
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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import numpy as np

from robosuite_peg.fusion.preprocess import FORCE_SCALE_N, TORQUE_SCALE_NM
from robosuite_peg.registry import Registry

POS_SCALE_M = 0.1
"""Positions in the low-dimensional states are divided by this (the start offsets are 60-100 mm)."""
WORKSPACE_CENTER_BASE_M = (0.5, 0.0, 0.0)
"""Centre subtracted from the ``pose_ft`` tip position (robot base frame, m): a round point in the
middle of the default start volume, 62 mm above the hole entry (the policy learns where the hole is)."""
LOWDIM_DIM = 12
ENCODER_KINDS = {"fusion": {"use_pose": True}, "vision": {"use_pose": False}}
"""Kinds of fusion encoder a state can need: ``fusion`` (the paper's network, pose input) and ``vision``
(trained without the pose input); the values are the :class:`~robosuite_peg.fusion.ArchConfig` fields."""


@dataclass(frozen=True)
class StateSpec:
    """What a policy state is and needs (one entry of the registry).

    ``builder(env_kwargs, encoder)`` returns the Gymnasium env of the state: ``env_kwargs`` are the task
    kwargs (``condition`` included), ``encoder`` the loaded :class:`~robosuite_peg.fusion.FrozenEncoder`
    (``None`` for a state without one). The builder makes the task env itself (``PegInHoleGymEnv``, dict
    observations when it needs the camera).
    """

    name: str
    dim: int
    """Dimension of the observation vector."""
    builder: Callable[..., gymnasium.Env]
    needs_camera: bool = False
    """Whether the env renders the camera (the slow part of a step)."""
    encoder: str | None = None
    """The kind of fusion encoder it needs (a key of :data:`ENCODER_KINDS`), ``None``: none."""
    ft_index: int | None = None
    """Index of the scaled noisy force reading (3 values, / ``FORCE_SCALE_N``) in the observation, for
    policies that read the force from the state (the scripted baseline); ``None``: not in it."""
    label: str = ""
    """One line for reports."""
    needs_hole_head: bool = False
    """Whether its encoder must carry the auxiliary hole head (``train-fusion --hole-weight > 0``)."""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"state name {self.name!r} must be an identifier (it names files and report rows)")
        if isinstance(self.dim, bool) or not isinstance(self.dim, int) or self.dim < 1:
            raise ValueError(f"state {self.name!r}: dim={self.dim!r} must be an integer >= 1")
        if not callable(self.builder):
            raise ValueError(f"state {self.name!r}: builder must be callable")
        if self.encoder is not None and self.encoder not in ENCODER_KINDS:
            raise ValueError(f"state {self.name!r}: encoder={self.encoder!r}; valid kinds are {list(ENCODER_KINDS)} or None")
        if self.needs_hole_head and self.encoder is None:
            raise ValueError(f"state {self.name!r}: needs_hole_head=True needs an encoder kind")

    @property
    def needs_encoder(self) -> bool:
        return self.encoder is not None


_REGISTRY: Registry = Registry("state", item_type=StateSpec)


class _Names(Sequence):
    """The registered state names, in registration order (a live view of the registry)."""

    def __getitem__(self, i):
        return tuple(_REGISTRY)[i]

    def __len__(self) -> int:
        return len(_REGISTRY)

    def __contains__(self, name) -> bool:
        return name in _REGISTRY

    def __repr__(self) -> str:
        return repr(tuple(_REGISTRY))

    def __eq__(self, other) -> bool:
        return tuple(self) == tuple(other) if isinstance(other, (tuple, list, _Names)) else NotImplemented

    __hash__ = None


STATES: Sequence[str] = _Names()
"""Valid policy states: the registered names (``tuple(STATES)`` for a snapshot)."""


def register_state(spec: StateSpec, overwrite: bool = False) -> StateSpec:
    """Add a state to the registry (every consumer then accepts it); ``overwrite`` replaces one of the same name."""
    return _REGISTRY.register(getattr(spec, "name", None), spec, overwrite)


def unregister_state(name: str) -> None:
    """Remove a registered state (tests that register one clean up with this)."""
    del _REGISTRY[validate_state(name)]


def validate_state(state: str) -> str:
    _REGISTRY.get_checked(state)
    return state


def get_state(state: str) -> StateSpec:
    """The :class:`StateSpec` of a registered state (``ValueError`` naming the valid ones otherwise)."""
    return _REGISTRY[validate_state(state)]


def encoder_kind_of(encoder) -> str:
    """The :data:`ENCODER_KINDS` key of a loaded encoder (by its ``use_pose``)."""
    use_pose = bool(getattr(encoder, "use_pose", True))
    return next(k for k, v in ENCODER_KINDS.items() if v["use_pose"] == use_pose)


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


def _task_env(obs_mode: str, env_kwargs: dict, **extra) -> gymnasium.Env:
    from robosuite_peg.environments.gym_env import PegInHoleGymEnv

    return PegInHoleGymEnv(obs_mode=obs_mode, **extra, **env_kwargs)


def _fusion_builder(with_ft: bool, hole_offset: bool = False, hole_yaw: bool = False):
    def build(env_kwargs: dict, encoder=None, allow_condition_mismatch: bool = False) -> gymnasium.Env:
        from robosuite_peg.wrappers import FusionObservation

        return FusionObservation(_task_env("dict", env_kwargs), encoder, allow_condition_mismatch=allow_condition_mismatch,
                                 with_ft=with_ft, hole_offset_scale=POS_SCALE_M if hole_offset else None,
                                 hole_yaw=hole_yaw)
    return build


def _lowdim_builder(wrapper):
    def build(env_kwargs: dict, encoder=None, allow_condition_mismatch: bool = False) -> gymnasium.Env:
        return wrapper(_task_env("flat", env_kwargs, keys=["peg_pose", "ft"]))
    return build


register_state(StateSpec("fusion", 134, _fusion_builder(True), needs_camera=True, encoder="fusion", ft_index=128,
                         label="SAC, fused state (paper's method)"))
register_state(StateSpec("fusion_no_ft", 128, _fusion_builder(False), needs_camera=True, encoder="fusion",
                         label="SAC, fusion code alone (no F/T appended)"))
register_state(StateSpec("vision_ft", 134, _fusion_builder(True), needs_camera=True, encoder="vision", ft_index=128,
                         label="SAC, vision-only fusion code (no pose input) + noisy F/T"))
register_state(StateSpec("privileged", LOWDIM_DIM, _lowdim_builder(PrivilegedObservation), ft_index=None,
                         label="SAC, privileged state (true hole-relative pose + noise-free F/T)"))
register_state(StateSpec("pose_ft", LOWDIM_DIM, _lowdim_builder(PoseFTObservation), ft_index=6,
                         label="SAC, pose + noisy F/T (no vision, no fusion)"))
register_state(StateSpec("fusion_hole", 137, _fusion_builder(True, hole_offset=True), needs_camera=True, encoder="fusion",
                         ft_index=128, needs_hole_head=True,
                         label="SAC, fused state + the encoder's hole estimate relative to the robot's tip reading"))
register_state(StateSpec("fusion_hole_yaw", 138, _fusion_builder(True, hole_offset=True, hole_yaw=True), needs_camera=True,
                         encoder="fusion", ft_index=128, needs_hole_head=True,
                         label="SAC, fused state + the encoder's hole position and yaw relative to the robot's readings"))
# The touch ablation of the two hole states: the same observation without the F/T reading.
register_state(StateSpec("fusion_hole_no_ft", 131, _fusion_builder(False, hole_offset=True), needs_camera=True,
                         encoder="fusion", needs_hole_head=True, label="SAC, fusion_hole without the F/T reading"))
register_state(StateSpec("fusion_hole_yaw_no_ft", 132, _fusion_builder(False, hole_offset=True, hole_yaw=True),
                         needs_camera=True, encoder="fusion", needs_hole_head=True,
                         label="SAC, fusion_hole_yaw without the F/T reading"))


def make_state_env(state: str, encoder: str | Path | None = None, device: str = "auto",
                   allow_condition_mismatch: bool = False, **env_kwargs) -> gymnasium.Env:
    """The Gymnasium env a policy on ``state`` acts in (built by the state's registered builder).

    Args:
        state: one of :data:`STATES`.
        encoder: ``fusion.pt`` (or a loaded ``FrozenEncoder``) of the state's encoder kind; required for
            the states that need one (``fusion``, ``fusion_no_ft``, ``vision_ft``), refused for the others.
        device: device of the fusion encoder.
        allow_condition_mismatch: accept an encoder trained under another condition than the env's.
        **env_kwargs: task kwargs (``condition``, ``peg_shape``, ``reward_scale``, ``sensor_noise``, ``render_mode`` ...).
    """
    spec = get_state(state)
    frozen = None
    if spec.needs_encoder:
        if encoder is None:
            raise ValueError(f"state={state!r} needs a {spec.encoder!r} encoder checkpoint (fusion.pt from "
                             "robosuite-peg train-fusion)")
        from robosuite_peg.fusion.checkpoint import FrozenEncoder, check_condition, load_encoder

        # Check the condition before the (slow) env is built; the wrapper checks it again on the env itself.
        frozen = encoder if isinstance(encoder, FrozenEncoder) else load_encoder(encoder, device=device)
        source = "the fusion encoder" if frozen is encoder else f"the fusion encoder {encoder}"
        check_encoder_kind(spec, frozen, source)
        if spec.needs_hole_head:
            frozen.require_hole_head(source, f"state {state!r}")
        check_condition(frozen.condition, env_kwargs.get("condition", "paper"), allow_condition_mismatch, source)
    return spec.builder(env_kwargs, frozen, allow_condition_mismatch=allow_condition_mismatch)


def check_encoder_kind(spec: StateSpec, encoder, source: str = "the fusion encoder") -> None:
    """Refuse an encoder of another kind than the state needs (a pose-input network for ``vision_ft``, ...)."""
    kind = encoder_kind_of(encoder)
    if kind != spec.encoder:
        want = ENCODER_KINDS[spec.encoder]["use_pose"]
        raise ValueError(f"state {spec.name!r} needs a {spec.encoder!r} encoder (use_pose={want}), but {source} is a "
                         f"{kind!r} encoder (use_pose={not want}); train one with ArchConfig(use_pose={want})")


def force_reading_n(state: str, obs: np.ndarray) -> np.ndarray:
    """The noisy 3-D force reading (N) in an observation of ``state`` (for the scripted baseline)."""
    spec = get_state(state)
    if spec.ft_index is None:
        raise ValueError(f"state {state!r} has no noisy force reading in its observation")
    return np.asarray(obs[spec.ft_index:spec.ft_index + 3], dtype=float) * FORCE_SCALE_N
