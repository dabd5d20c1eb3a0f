"""Per-episode domain randomisation of the ``randomized`` condition: camera extrinsics, lighting, dynamics.

What a real cell varies by from day to day, drawn per episode on top of ``uncertain``
(``randomization=`` task kwarg; :data:`DEFAULT_RANDOMIZATION` is the ``randomized`` condition's):

* **camera extrinsics** (``camera_pos_m``, ``camera_rot_rad``): the ``workspace`` camera moved by a
  uniform ``[-p, p]`` m per axis and turned about a random axis by up to ``r`` rad (robosuite's
  :class:`~robosuite.utils.mjmod.CameraModder`); the policy is not told the new extrinsics;
* **lighting** (``light_dir_rad``, ``light_diffuse``, ``light_ambient``): each light's direction turned by up to
  ``light_dir_rad`` and its diffuse and ambient colours moved by a uniform ``[-d, d]`` per channel, clipped
  to ``[0, 1]`` (robosuite's :class:`~robosuite.utils.mjmod.LightingModder`);
* **dynamics** (``joint_damping``, ``controller_gain``): the arm joints' damping times ``1 + u``,
  ``u`` uniform in ``[-joint_damping, joint_damping]`` per joint, and the admittance controller's
  inner-loop stiffness ``kp`` (its damping follows at the same ratio) and admittance stiffness ``K``
  times ``1 + u`` with ``u`` uniform in ``[-controller_gain, controller_gain]`` (one draw each per episode).
  Sliding friction is drawn in every condition (``friction_range``);
* **a fixed bump** (``camera_bias_m``, ``camera_bias_rad``: 3-vectors, world frame): the camera's nominal pose
  moved by ``camera_bias_m`` and turned by the rotation vector ``camera_bias_rad`` before any jitter; for
  evaluating a policy on a camera that was bumped (``{"camera_bias_m": [0, 0.005, 0]}`` alone: a 5 mm shift,
  nothing drawn).

The draws come from a generator jumped ahead of ``env.rng``'s state (``bit_generator.jumped()``), which
does not advance ``env.rng``: an episode of ``randomized`` has the hole, start, in-hand error and sensor noise of
the ``uncertain`` episode of the same seed, so the two conditions (and any spreads) are compared on the
same episodes.

robosuite's ``DomainRandomizationWrapper`` draws from its own generator and re-draws every few steps;
here the modders draw once per episode at reset from a ``RandomState`` seeded from ``env.rng``, so the
same env seed gives the same episodes, and every draw is written into the MuJoCo model (camera, lights,
joint damping; the controller gains in a ``<numeric>`` element), so ``episode_xml`` records the episode and
a model read back from it replays bit for bit. robosuite's ``DynamicsModder`` is not used: its joint
damping perturbation is absolute and it perturbs every joint; a relative spread of the arm's joints is
what a real arm's variation looks like. (robosuite's texture modder refuses this MuJoCo version.)

The nominal values (what each draw perturbs) are taken from the first model the env compiles from its
own MJCF, never from an episode read back, so a model restored from a record does not shift later draws.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np
from robosuite.utils.mjmod import CameraModder, LightingModder

__all__ = ["CAMERA", "DEFAULT_RANDOMIZATION", "GAIN_NUMERIC", "LIGHTS", "LIMITS", "VECTOR_KEYS", "EpisodeRandomizer",
           "validate_randomization"]

CAMERA = "workspace"
"""The camera whose extrinsics are randomised (the policy's camera)."""
LIGHTS = ("key_light", "fill_light")
"""The arena's lights (``models/assets/peg_arena.xml``)."""
GAIN_NUMERIC = "peg_controller_gain_scale"
"""Name of the model's ``<numeric>`` element holding the episode's controller gain factors (``kp``, ``K``)."""
DEFAULT_RANDOMIZATION = {
    "camera_pos_m": 0.004, "camera_rot_rad": math.radians(1.0),
    "light_dir_rad": math.radians(10.0), "light_diffuse": 0.15, "light_ambient": 0.05,
    "joint_damping": 0.3, "controller_gain": 0.15,
}
VECTOR_KEYS = {"camera_bias_m": 0.02, "camera_bias_rad": math.radians(5.0)}
"""The fixed bump's keys (3-vectors, world frame) and the largest norm of each (m, rad)."""
"""The ``randomized`` condition's spreads (units in the module docstring): a camera bumped by a few mm and
about a degree, the light of a different hour, and an arm and controller within what a real cell varies by."""
LIMITS = {
    "camera_pos_m": 0.02, "camera_rot_rad": math.radians(5.0), "light_dir_rad": math.radians(45.0),
    "light_diffuse": 0.5, "light_ambient": 0.3, "joint_damping": 0.9, "controller_gain": 0.5,
}
"""Largest value of each key: the block stays in the camera's view and the controller stable."""


def validate_randomization(value) -> dict[str, float] | None:
    """``None`` (off) or a dict of spreads with keys in :data:`DEFAULT_RANDOMIZATION` (missing keys: 0,
    off), each a number in ``[0, LIMITS[key]]``, and the bump's 3-vectors (:data:`VECTOR_KEYS`, missing: zero)
    of norm at most their limit.

    Raises:
        ValueError: not a dict, an unknown key (the message lists the valid ones) or a value out of range.
    """
    if value is None:
        return None
    valid = [*DEFAULT_RANDOMIZATION, *VECTOR_KEYS]
    if not isinstance(value, dict):
        raise ValueError(f"randomization={value!r} must be None or a dict with keys {valid}")
    unknown = sorted(set(value) - set(valid))
    if unknown:
        raise ValueError(f"randomization has unknown keys {unknown}; valid keys are {valid}")
    out = {}
    for key, upper in VECTOR_KEYS.items():
        v = value.get(key, (0.0, 0.0, 0.0))
        try:
            vec = np.array(v, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise ValueError(f"randomization[{key!r}]={v!r} must be 3 numbers (world frame)") from None
        if not np.all(np.isfinite(vec)) or np.linalg.norm(vec) > upper:
            raise ValueError(f"randomization[{key!r}]={v!r} must be finite with norm <= {upper:.6g}")
        out[key] = [float(x) for x in vec]
    for key, upper in LIMITS.items():
        v = value.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not 0.0 <= v <= upper:
            raise ValueError(f"randomization[{key!r}]={v!r} must be a number in [0, {upper:.6g}]")
        out[key] = float(v)
    return out


@dataclass(frozen=True)
class Nominal:
    """The values each draw perturbs, from the env's own compiled model."""

    dof_damping: np.ndarray
    camera: dict
    lights: dict


class EpisodeRandomizer:
    """Draws and applies one episode's camera, lighting and dynamics spread (see the module docstring).

    Args:
        spread: the validated ``randomization`` dict (:func:`validate_randomization`).
    """

    def __init__(self, spread: dict[str, float]):
        self.spread = dict(spread)
        self._nominal: Nominal | None = None
        self._modders = None
        self._random_state = np.random.RandomState(0)
        self._bound_sim = None
        self.gain_scale = np.ones(2)
        """This episode's ``(kp, K)`` factors of the controller (:meth:`scale_controller`)."""

    def bind(self, env, own_model: bool) -> None:
        """Build the modders on ``env.sim`` (once per sim (re)build: a no-op on the sim it is bound to).
        ``own_model``: the sim was compiled from the env's own MJCF (a random reset's first draw on it, not an
        episode record read back), so its values are the nominal ones."""
        sim, m = env.sim, env.sim.model
        if sim is self._bound_sim:
            return  # the model holds an episode by now, not the nominal values
        self._bound_sim = sim
        cam = CameraModder(sim, random_state=self._random_state, camera_names=[CAMERA], randomize_fovy=False,
                           # robosuite's rotation goes through float32 matrices: with no rotation spread it is
                           # skipped, so a bump alone is exact.
                           randomize_position=True, randomize_rotation=self.spread["camera_rot_rad"] > 0.0,
                           position_perturbation_size=self.spread["camera_pos_m"],
                           rotation_perturbation_size=self.spread["camera_rot_rad"])
        light = LightingModder(sim, random_state=self._random_state, light_names=list(LIGHTS),
                               randomize_position=False, randomize_direction=True, randomize_specular=False,
                               randomize_ambient=True, randomize_diffuse=True, randomize_active=False,
                               direction_perturbation_size=self.spread["light_dir_rad"],
                               ambient_perturbation_size=self.spread["light_ambient"],
                               diffuse_perturbation_size=self.spread["light_diffuse"])
        if own_model or self._nominal is None:
            self._nominal = Nominal(dof_damping=np.array(m.dof_damping[env._arm_dofs]),
                                    camera=_copy(cam._defaults), lights=_copy(light._defaults))
        # The modders perturb their defaults: the nominal values (bumped), whatever model this sim was read from.
        cam._defaults, light._defaults = _copy(self._nominal.camera), _copy(self._nominal.lights)
        self._bump(cam._defaults[CAMERA])
        self._modders = (cam, light)
        self._gain_adr = _numeric_adr(m._model)
        self._light_ids = [m.light_name2id(n) for n in LIGHTS]
        self._camera_id = m.camera_name2id(CAMERA)

    def _bump(self, camera: dict) -> None:
        camera["pos"] = camera["pos"] + np.array(self.spread["camera_bias_m"])
        rotvec = np.array(self.spread["camera_bias_rad"])
        angle = float(np.linalg.norm(rotvec))
        if angle > 0.0:
            q = np.zeros(4)
            mujoco.mju_axisAngle2Quat(q, rotvec / angle, angle)
            out = np.zeros(4)
            mujoco.mju_mulQuat(out, q, np.asarray(camera["quat"], dtype=float))  # about world axes
            camera["quat"] = out

    def draw(self, env) -> None:
        """Draw this episode's spread (from a generator jumped ahead of ``env.rng``, which stays where it is)
        and write it into the model. The first draw on a sim compiled from the env's own MJCF binds to it."""
        self.bind(env, own_model=True)
        bit_generator = env.rng.bit_generator
        if hasattr(bit_generator, "jumped"):
            seed = np.random.Generator(bit_generator.jumped()).integers(2**32)
        else:  # a generator that cannot jump (SFC64) is drawn from
            seed = env.rng.integers(2**32)
        self._random_state.seed(int(seed))
        cam, light = self._modders
        # From the (bumped) nominal pose: the modder only writes what it randomises.
        cam.restore_defaults()
        cam.randomize()
        light.randomize()
        m = env.sim.model
        # Unit quaternion and directions as the compiler would leave them (mju_normalize* is a no-op on its own
        # output), so a model compiled from ``episode_xml`` holds the same bits and renders the same frame.
        cam_quat = m._model.cam_quat[self._camera_id]
        mujoco.mju_normalize4(cam_quat)
        for i in self._light_ids:
            mujoco.mju_normalize3(m._model.light_dir[i])
        # The modder adds its perturbation unclipped; a colour lies in [0, 1] (the nominal ambient is 0).
        m.light_diffuse[self._light_ids] = np.clip(m.light_diffuse[self._light_ids], 0.0, 1.0)
        m.light_ambient[self._light_ids] = np.clip(m.light_ambient[self._light_ids], 0.0, 1.0)
        u = self._random_state.uniform(-1.0, 1.0, size=len(env._arm_dofs)) * self.spread["joint_damping"]
        m.dof_damping[env._arm_dofs] = self._nominal.dof_damping * (1.0 + u)
        g = 1.0 + self._random_state.uniform(-1.0, 1.0, size=2) * self.spread["controller_gain"]
        self.gain_scale = g
        if self._gain_adr is not None:
            m._model.numeric_data[self._gain_adr:self._gain_adr + 2] = g

    def read_back(self, env) -> None:
        """This episode's controller factors as a model read back from a record holds them."""
        self.bind(env, own_model=False)
        if self._gain_adr is not None:
            self.gain_scale = np.array(env.sim.model._model.numeric_data[self._gain_adr:self._gain_adr + 2])

    def write_xml(self, env, root, fmt) -> None:
        """Write this episode's draws (camera, lights, arm damping, controller factors) into the episode's MJCF
        ``root`` (``episode_record.episode_xml``; ``fmt``: its exact number format). The inverse of :meth:`draw`
        for a model compiled from the text, with :meth:`read_back`."""
        named = lambda tag: {e.get("name"): e for e in root.iter(tag) if e.get("name")}  # noqa: E731
        cams, lights, joints, numerics = named("camera"), named("light"), named("joint"), named("numeric")
        m = env.sim.model._model
        e = cams[CAMERA]
        for attr in ("euler", "axisangle", "xyaxes", "zaxis"):
            e.attrib.pop(attr, None)
        e.set("pos", fmt(m.cam_pos[self._camera_id]))
        e.set("quat", fmt(m.cam_quat[self._camera_id]))
        for name, i in zip(LIGHTS, self._light_ids, strict=True):
            for attr, values in (("dir", m.light_dir[i]), ("diffuse", m.light_diffuse[i]), ("ambient", m.light_ambient[i])):
                lights[name].set(attr, fmt(values))
        for dof in env._arm_dofs:
            joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.dof_jntid[dof]))
            joints[joint].set("damping", fmt([m.dof_damping[dof]]))
        numerics[GAIN_NUMERIC].set("data", fmt(self.gain_scale))

    def scale_controller(self, ctrl) -> None:
        """Multiply the freshly loaded controller's inner-loop ``kp`` (``kd`` at the same damping ratio) and
        admittance ``K`` (``D`` at the same ratio) by this episode's factors."""
        if not hasattr(ctrl, "adm_stiffness"):
            return  # a controller passed in through controller_configs (e.g. robosuite's OSC)
        kp_scale, k_scale = (float(v) for v in self.gain_scale)
        ctrl.kp = ctrl.kp * kp_scale
        ctrl.kd = ctrl.kd * math.sqrt(kp_scale)
        ctrl.adm_stiffness = ctrl.adm_stiffness * k_scale
        ctrl.adm_damping = ctrl.adm_damping * math.sqrt(k_scale)

    def episode_values(self, env) -> dict:
        """The episode's drawn values (for ``episode_info``): camera pose, arm joint damping, controller factors."""
        m = env.sim.model
        cam_id = m.camera_name2id(CAMERA)
        return {"camera_pos": np.array(m.cam_pos[cam_id]), "camera_quat": np.array(m.cam_quat[cam_id]),
                "arm_damping": np.array(m.dof_damping[env._arm_dofs]), "controller_gain_scale": self.gain_scale.copy()}


def add_gain_numeric(root) -> None:
    """Add the ``<numeric>`` element holding the controller factors to a model's MJCF root (build time)."""
    custom = root.find("custom")
    if custom is None:
        custom = ET.SubElement(root, "custom")
    ET.SubElement(custom, "numeric", name=GAIN_NUMERIC, size="2", data="1 1")


def _numeric_adr(model) -> int | None:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, GAIN_NUMERIC)
    return None if i < 0 else int(model.numeric_adr[i])


def _copy(defaults: dict) -> dict:
    return {name: {k: np.array(v, copy=True) for k, v in values.items()} for name, values in defaults.items()}
