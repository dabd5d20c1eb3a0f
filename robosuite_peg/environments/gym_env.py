"""Gymnasium boundary of the task, built on robosuite's ``GymWrapper`` and fixing its semantics.

robosuite 1.5.2's ``GymWrapper`` fails Gymnasium's and SB3's ``check_env``: ``metadata`` is None,
observations are float64 against float32 spaces, the horizon end is reported as ``terminated`` (never
``truncated``), and ``reset(seed=...)`` seeds only the global ``np.random``. This module fixes each of
those once:

* spaces are float32 (images uint8), observations are cast to them;
* ``terminated`` is True on success (or a simulation error), ``truncated`` at the horizon;
* ``reset(seed=s)`` re-seeds the task's generator (start, shape, friction, noise) *and* the global
  ``np.random`` robosuite still uses, so the same seed gives the same episode;
* ``obs_mode="flat"`` (default): a Box of ``keys`` (default ``peg_pose`` and ``ft``, 12-d);
  ``obs_mode="dict"``: a Dict of ``peg_pose``, ``ft``, ``{camera}_image`` and ``{camera}_depth``, the images
  upright whatever robosuite's ``macros.IMAGE_CONVENTION`` (the robosuite env itself follows the macro).

Example:
    >>> import gymnasium, robosuite_peg
    >>> env = gymnasium.make("robosuite_peg/PegInHole-v0", peg_shape="square")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((12,), dtype('float32'))
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from robosuite.wrappers import GymWrapper, Wrapper

from robosuite_peg.environments.observations import upright_images
from robosuite_peg.environments.peg_in_hole import PegInHoleMultiShape

GYM_ID = "robosuite_peg/PegInHole-v0"
"""Gymnasium id of the task (the paper condition)."""
GYM_IDS = {"paper": GYM_ID, "uncertain": "robosuite_peg/PegInHoleUncertain-v0", "tight": "robosuite_peg/PegInHoleTight-v0",
           "moving_hole": "robosuite_peg/PegInHoleMovingHole-v0", "tight_fit": "robosuite_peg/PegInHoleTightFit-v0",
           "randomized": "robosuite_peg/PegInHoleRandomized-v0"}
"""Gymnasium id of each named condition (explicit kwargs still override the condition's values)."""
RESET_OPTIONS = ("start_pos", "start_offset", "hole_pose")
OBS_MODES = ("flat", "dict")
DEFAULT_FLAT_KEYS = ("peg_pose", "ft")
OBJECT_KEYS = ("hole_pos", "hole_yaw", "peg_to_target", "object-state")
"""The task's privileged observation keys (``use_object_obs``)."""
RENDER_SIZE = 256


class PegInHoleGymEnv(GymWrapper):
    """Gymnasium env of :class:`PegInHoleMultiShape` (see the module docstring).

    Args:
        obs_mode: ``"flat"`` or ``"dict"``.
        keys: observation keys (flat mode: concatenated in this order; dict mode: the Dict's keys).
        render_mode: ``None`` or ``"rgb_array"`` (a 256x256 frame of ``render_camera``).
        **env_kwargs: passed to :class:`PegInHoleMultiShape` (``robots`` defaults to ``"UR5e"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, obs_mode: str = "flat", keys=None, render_mode: str | None = None, **env_kwargs):
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode={obs_mode!r}; valid modes are {list(OBS_MODES)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; valid modes are [None, 'rgb_array']")
        self.render_mode = render_mode
        self.obs_mode = obs_mode
        if obs_mode == "flat":
            env_kwargs.setdefault("use_camera_obs", False)
        env_kwargs.setdefault("has_offscreen_renderer", env_kwargs.get("use_camera_obs", True) or render_mode is not None)
        # The privileged object observables cost a little every step; build them only if a key asks for one.
        env_kwargs.setdefault("use_object_obs", bool(set(keys or ()) & set(OBJECT_KEYS)))
        env = PegInHoleMultiShape(**env_kwargs)
        if keys is None:
            keys = list(DEFAULT_FLAT_KEYS)
            if obs_mode == "dict" and env.use_camera_obs:
                for cam, has_depth in zip(env.camera_names, env.camera_depths, strict=True):
                    keys.append(f"{cam}_image")
                    if has_depth:
                        keys.append(f"{cam}_depth")
        # GymWrapper.__init__ would build float64 Boxes (a cast warning each) and reset once more;
        # set up what it sets up ourselves, then build the spaces correctly below.
        Wrapper.__init__(self, env=env)
        self.name = "".join(type(r.robot_model).__name__ for r in env.robots) + "_" + type(env).__name__
        self.keys = list(keys)
        self.flatten_obs = obs_mode == "flat"
        self.env.spec = None
        self.reward_range = (-np.inf, np.inf)
        obs = self.env.reset()
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise ValueError(f"observation keys {missing} are not produced by the env; available: {sorted(obs)}")
        if self.flatten_obs:
            dim = self._flatten_obs(obs).size
            self.observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        else:
            self.observation_space = spaces.Dict({k: self._box_for(obs[k]) for k in self.keys})
        low, high = self.env.action_spec
        self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    @staticmethod
    def _box_for(sample: np.ndarray) -> spaces.Box:
        if sample.dtype == np.uint8:
            return spaces.Box(0, 255, shape=sample.shape, dtype=np.uint8)
        if sample.ndim == 3:  # depth, m
            return spaces.Box(0.0, np.inf, shape=sample.shape, dtype=np.float32)
        return spaces.Box(-np.inf, np.inf, shape=sample.shape, dtype=np.float32)

    @property
    def compute_reward(self):
        # GymWrapper's dummy compute_reward makes SB3's checker treat the env as a GoalEnv (and
        # fail it); this is not a goal-conditioned env, so the attribute is hidden.
        raise AttributeError("PegInHoleGymEnv is not goal-conditioned; use env.unwrapped.robosuite_env.reward_at")

    @property
    def robosuite_env(self) -> PegInHoleMultiShape:
        """The wrapped robosuite env."""
        return self.env

    @property
    def unwrapped(self):
        return self

    def _convert(self, ob_dict):
        if self.flatten_obs:
            return self._flatten_obs(ob_dict).astype(np.float32)
        # Images upright whatever robosuite's IMAGE_CONVENTION (the fusion network's and the datasets' convention).
        ob_dict = upright_images(ob_dict, self.env.image_convention, self.env.camera_names)
        out = {}
        for k in self.keys:
            v = np.asarray(ob_dict[k])
            out[k] = v if v.dtype == np.uint8 else v.astype(np.float32)
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Reset; with ``seed`` the task's generator and the global ``np.random`` are re-seeded.

        Options (each for this one episode): ``"start_pos"`` (world xyz of the tip, m) or
        ``"start_offset"`` (the tip's offset from the episode's hole entry, m), see
        :meth:`PegInHoleMultiShape.set_next_start`; ``"hole_pose"`` (world ``(x, y, yaw)``, see
        :meth:`PegInHoleMultiShape.set_next_hole_pose`).
        """
        gymnasium.Env.reset(self, seed=seed)
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"reset options {sorted(unknown)} are unknown; valid options are {list(RESET_OPTIONS)}")
        if "start_pos" in options and "start_offset" in options:
            raise ValueError("reset options 'start_pos' and 'start_offset' exclude each other")
        if "hole_pose" in options:
            self.env.set_next_hole_pose(options["hole_pose"])
        if "start_pos" in options:
            self.env.set_next_start(options["start_pos"])
        if "start_offset" in options:
            self.env.set_next_start(offset=options["start_offset"])
        if seed is not None:
            if not isinstance(seed, (int, np.integer)):
                raise TypeError(f"seed={seed!r} must be an int")
            np.random.seed(int(seed))
            self.env.rng = np.random.default_rng(int(seed))
        ob_dict = self.env.reset()
        return self._convert(ob_dict), {"peg_shape": self.env.peg_shape, "start_pos": self.env.start_pos.copy(),
                                        "condition": self.env.condition}

    def step(self, action):
        """Step; ``terminated`` on success or simulation error, ``truncated`` at the horizon."""
        ob_dict, reward, done, info = self.env.step(np.asarray(action, dtype=np.float64))
        terminated = bool(info.get("is_success", False) or "sim_error" in info)
        truncated = bool(done and not terminated)
        return self._convert(ob_dict), float(reward), terminated, truncated, info

    def render(self):
        """A ``render_camera`` frame (uint8, upright) when ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        cam = (self.env.render_camera or ["frontview"])[0]
        self.env.sim._render_context_offscreen.gl_ctx.make_current()
        return self.env.sim.render(camera_name=cam, width=RENDER_SIZE, height=RENDER_SIZE)[::-1].copy()

    def close(self):
        self.env.close()


def make_gym_env(**kwargs) -> PegInHoleGymEnv:
    """``PegInHoleGymEnv(**kwargs)`` without Gymnasium's registry wrappers."""
    return PegInHoleGymEnv(**kwargs)


for _condition, _gym_id in GYM_IDS.items():
    if _gym_id not in gymnasium.registry:
        gymnasium.register(id=_gym_id, entry_point="robosuite_peg.environments.gym_env:PegInHoleGymEnv",
                           kwargs={"condition": _condition})
