"""PegInHoleMultiShape: the peg-in-hole task of Tang, Yuan & Li (Machines 2025, 13(7), 605).

Task description:
    A UR5e carries a peg on a 6-axis F/T sensor at its flange (no gripper), its posture fixed and
    aligned with a hole in a block on the table. The policy moves the peg tip's set-point by
    ``[dx, dy, dz] * action_scale_m`` (robot base frame) per 10 Hz step; the admittance controller
    (:mod:`robosuite_peg.controllers`) smooths the set-point with a minimum-jerk trajectory and
    yields to contact forces. The peg must be inserted more than 30 mm into the 50 mm deep hole.
    Four cross-sections share one envelope: circle, triangle, square, hexagon (``peg_size`` is the
    circumscribed diameter; the hole is the peg offset outward by ``clearance / 2``).

Conditions (``condition=``, :data:`CONDITIONS`; explicit kwargs override a condition's values):
    ``"paper"`` (default): the paper's task below, the hole fixed, a 2 mm square-edged fit.
    ``"uncertain"``: hole x, y +-20 mm per episode, 0.5 mm clearance with a 1 mm chamfer, in-hand
    offset +-1 mm, F/T noise 0.5 N / 0.02 N m. ``"tight"``: ``uncertain`` plus hole yaw +-5 deg with the
    4-D action, 0.2 mm clearance, in-hand tilt +-0.2 deg. ``"moving_hole"`` and ``"tight_fit"``: the two
    halves of ``uncertain`` alone (the moving hole; the fit, in-hand offset and F/T noise).

Randomizations (all drawn from ``env.rng`` at reset; hole pose, in-hand error and start through the
one placement seam :class:`~robosuite_peg.environments.placement.PlacementSampler`):
    * hole pose (``hole_pose_range={"xy": r_m, "yaw": r_rad}``, default ``None``: fixed): uniform in
      ``[-r, r]`` per axis; the block, target, start volume and set-point box follow it, the camera
      stays; only the camera observation shows it (``env.hole_pose`` is privileged);
    * in-hand error (``peg_offset_range={"xy": m, "tilt": rad}``, default ``None``): the peg sits off
      the sensor axis by uniform ``[-xy, xy]`` per axis and tilted by ``[-tilt, tilt]`` about x and y;
      ``peg_pose`` keeps reporting the nominal tool tip, ``env.peg_tip_pos`` is the true tip;
    * start: the peg tip starts at ``hole entry + (dx, dy, dz)`` with ``|dx|, |dy|`` uniform in
      ``initial_offset_range["xy"]`` (default [0.060, 0.100] m) with random signs and ``dz`` uniform
      in ``initial_offset_range["z"]`` (default [0.060, 0.100] m above the entry), placed exactly by
      inverse kinematics with the nominal orientation;
    * shape: fixed, or drawn per episode from a list / ``"random"`` (all four);
    * friction: sliding friction of the peg and the block walls, uniform in ``friction_range``
      (default [0.3, 0.9]) per episode; ``None`` keeps 0.6;
    * sensor noise (``sensor_noise``): additive Gaussian RGB (default sigma 2 of 255), depth (1 mm)
      and F/T (0.05 N, 0.002 N m); ``None`` turns all noise off.

Geometry (build time): ``clearance`` (default 2 mm, down to 0.1 mm), a 45-degree entry chamfer
``chamfer_m`` (default 0), the four paper shapes plus any regular n-gon (``"pentagon"``,
``"octagon"``, ``"ngon:N"``). Contact settings that hold at these fits: ``models/physics.py``.

Success conditions:
    ``insertion_depth_mm > 30`` (peg tip more than 30 mm below the hole entry, inside the hole's
    footprint) and the noise-free, compensated contact force ``< 2 N`` (paper Section 3.1 (4)):
    with ``success_force="end"`` (default, the paper's) the end-of-step force, with ``"mean"`` the
    step's mean force (``info`` reports both as ``success_end`` / ``success_mean``).
    The set-point stays within ``SETPOINT_LATERAL_LIMIT_M`` of the hole axis, over the block, so the
    tip gets below the entry only through the hole. ``info["outcome"]`` is the best outcome so far: failure < contact (touched block or table) < inserted (tip > 1 mm below
    the entry and inside the hole's footprint) < success.

Reward (paper Section 3.1): ``r = -v d + h`` if ``h < 0`` else ``-v d + 2 h`` with ``d`` the tip's
distance to the target point 30 mm below the entry (mm), ``h`` the insertion depth (mm, 0 at the
entry, 30 at the target) and ``v = reward_weight`` (default 1, any value > 0). From the default
start volume the reward is about -260 .. -140 per step; at the target it is +60; the best possible
(tip at the bottom of the peg's travel) is about +76 for the defaults. ``reward_scale`` multiplies it.
``reward_shaping=False`` (robosuite's sparse convention) gives 1 on a success step, 0 otherwise (times
``reward_scale`` if set); the default ``True`` is the paper's dense reward above.

Observations: ``peg_pose`` and ``ft`` (modality ``task``, the paper's state), the camera's
``{camera}_image`` / ``{camera}_depth``, robosuite's ``robot0_*`` proprioception, and with
``use_object_obs=True`` (robosuite's default) the privileged ``object`` modality as in robosuite's
tasks: ``hole_pos`` (hole entry, base frame, m), ``hole_yaw`` (rad) and ``peg_to_target`` (true tip
minus the target, base frame, m).

Record and replay: the episode's randomisation lives in the model (active shape, hole pose, friction,
in-hand error), and :meth:`PegInHoleMultiShape.episode_xml` (also served as ``env.sim.model.get_xml()``)
writes it at full precision, so ``(model XML, sim state, actions)`` is a complete record:
``reset_from_xml_string(xml)`` reads the episode back from the model, and the first step after the
sim state was set from outside re-initialises the controller to hold that pose, exactly as a reset
does (robosuite's action-playback loop replays bit-exactly).
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import xml.etree.ElementTree as ET
from collections import OrderedDict
from dataclasses import dataclass

import mujoco
import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.binding_utils import MjSim
from robosuite.utils.control_utils import orientation_error
from robosuite.utils.observables import Observable, sensor

from robosuite_peg.environments import placement
from robosuite_peg.models import shapes
from robosuite_peg.models.arenas import HOLE_XY, PegInHoleArena, block_body_name
from robosuite_peg.models.objects import FT_HOUSING_LENGTH_M, HIDDEN_GROUP, build_tool
from robosuite_peg.models.physics import configure_arm, configure_contacts
from robosuite_peg.sensors import SensorNoise, WrenchEstimator, _norm

TARGET_DEPTH_M = 0.030
"""Depth of the target point below the hole entry, m (the paper's ``+30`` in ``h``)."""
SUCCESS_DEPTH_MM = 30.0
"""Success needs the tip deeper than this below the entry, mm."""
SUCCESS_FORCE_N = 2.0
"""Success needs the contact force below this, N."""
INSERTED_DEPTH_MM = 1.0
"""'inserted' needs the tip deeper than this below the entry (and inside the hole footprint), mm."""
ACTION_SCALE_M = 0.01
"""Default set-point increment at full action, m."""
DEFAULT_OFFSET_RANGE = {"xy": (0.060, 0.100), "z": (0.060, 0.100)}
"""Default start offset of the tip from the hole entry, m (paper: > 60 mm on each axis)."""
DEFAULT_FRICTION_RANGE = (0.3, 0.9)
"""Default range of the randomised sliding friction."""
NOMINAL_FRICTION = 0.6
"""Sliding friction when friction randomisation is off."""
SETPOINT_LATERAL_LIMIT_M = 0.11
"""The controller's set-point stays within this of the hole axis in x and y, m: beyond the largest start
offset (0.10 m) and over the block (``BLOCK_HALF_WIDTH_M`` = 0.15 m, so the 23 mm-radius peg always rests on it)."""
OUTCOMES = ("failure", "contact", "inserted", "success")
"""Outcome classes, worst to best."""
NOMINAL_ROTATION = np.diag([1.0, -1.0, -1.0])
"""Nominal peg orientation in the world: tool z (towards the tip) points down, tool x along world x."""
CAMERA_GEOMGROUPS = (1, 0, 1, 0, 0, 0)
"""Geom groups drawn by the workspace camera: collision meshes of the robot (0) and this task's geoms
(2), not the robot's ~160k-triangle visual meshes (1). See :meth:`PegInHoleMultiShape._render_camera`."""
# Colour of the robot's collision meshes in camera images (they stand in for the visual meshes).
ROBOT_PROXY_RGBA = (0.55, 0.62, 0.7, 1.0)
FORCE_THRESHOLDS_N = np.array([10.0, 20.0, 50.0])
"""Force levels whose time-above is reported per step in ``info["time_above_n"]``, N."""
SUCCESS_FORCE_RULES = ("end", "mean")
"""Which force the success test reads: the end-of-step sample (the paper's) or the step's mean."""
DEPTH_MAX_RANGE_M = 3.0
"""Depth beyond this (no surface in range: the background) reads this value, like a depth sensor's
maximum range (a Kinect v1 reaches ~4 m)."""


@dataclass(frozen=True)
class InsertionGeometry:
    """Where the peg is relative to the hole, and the contact force (see
    :meth:`PegInHoleMultiShape.insertion_geometry`).

    Attributes:
        depth_mm: tip below the hole entry, mm (negative above).
        inside: whether the tip lies inside the hole's footprint (hole frame).
        lateral_error_mm: tip's horizontal distance from the hole axis, mm.
        distance_mm: tip to the target point 30 mm below the entry, mm (the reward's ``d``).
        force_end_n: noise-free compensated force magnitude at the end of the step, N.
        force_mean_n: magnitude of the step's mean compensated force (the noise-free ``ft`` reading), N.
    """

    depth_mm: float
    inside: bool
    lateral_error_mm: float
    distance_mm: float
    force_end_n: float
    force_mean_n: float


class _FromCondition:
    """Sentinel default of the kwargs a ``condition`` sets (an explicit value, ``None`` included, wins)."""

    def __repr__(self) -> str:
        return "<from condition>"


FROM_CONDITION = _FromCondition()
ACTION_SPACES = ("xyz", "xyz_yaw")
"""``"xyz"``: the paper's 3-D set-point increment; ``"xyz_yaw"``: plus a yaw increment (4-D)."""
ACTION_SCALE_RAD = math.radians(3.0)
"""Default yaw increment at full action in ``"xyz_yaw"``, rad."""
REAL_WRIST_FT_NOISE = (0.5, 0.02)
"""F/T noise std of a real wrist sensor in contact tasks (N, N m): ~10x the paper condition's."""
CONDITIONS: dict[str, dict] = {
    "paper": dict(hole_pose_range=None, clearance=shapes.CLEARANCE_M, chamfer_m=0.0, peg_offset_range=None,
                  sensor_noise="default", action_space="xyz"),
    "uncertain": dict(hole_pose_range={"xy": 0.02, "yaw": 0.0}, clearance=0.0005, chamfer_m=0.001,
                      peg_offset_range={"xy": 0.001, "tilt": 0.0},
                      sensor_noise={"ft": REAL_WRIST_FT_NOISE}, action_space="xyz"),
    "tight": dict(hole_pose_range={"xy": 0.02, "yaw": math.radians(5.0)}, clearance=0.0002, chamfer_m=0.001,
                  peg_offset_range={"xy": 0.001, "tilt": math.radians(0.2)},
                  sensor_noise={"ft": REAL_WRIST_FT_NOISE}, action_space="xyz_yaw"),
    "moving_hole": dict(hole_pose_range={"xy": 0.02, "yaw": 0.0}, clearance=shapes.CLEARANCE_M, chamfer_m=0.0,
                        peg_offset_range=None, sensor_noise="default", action_space="xyz"),
    "tight_fit": dict(hole_pose_range=None, clearance=0.0005, chamfer_m=0.001, peg_offset_range={"xy": 0.001, "tilt": 0.0},
                      sensor_noise={"ft": REAL_WRIST_FT_NOISE}, action_space="xyz"),
}
"""Named task conditions (``condition=``): the values of the kwargs each sets. Explicit kwargs override them.

* ``paper``: the paper's task: fixed hole, 2 mm square-edged fit, peg on the sensor axis, 3-D action.
* ``uncertain``: the hole moves +-20 mm in x and y per episode (only the camera sees it), 0.5 mm
  clearance with a 1 mm 45-degree entry chamfer, the peg sits up to +-1 mm off the sensor axis
  (unreported), F/T noise of a real wrist sensor.
* ``tight``: ``uncertain`` plus hole yaw +-5 deg with the 4-D action (non-circular pegs must turn),
  0.2 mm clearance and an in-hand tilt of +-0.2 deg. (Not the +-1 deg first proposed: a peg tilted
  by theta jams in a hole of clearance c once it is ``c / sin(theta)`` deep, 11 mm for 1 deg at
  0.2 mm, so the 30 mm success depth is geometrically out of reach without wrist compliance; at
  0.2 deg it is 57 mm.)
* ``moving_hole``: ``uncertain``'s hole pose alone (+-20 mm in x and y), the paper's fit, sensors and peg:
  what the eyes buy, with nothing for touch to do beyond the paper's task.
* ``tight_fit``: ``uncertain``'s fit, in-hand offset and F/T noise alone, the hole fixed where the paper
  has it: what touch buys, with nothing for the eyes to find.
"""


def resolve_condition(condition: str, **explicit) -> dict:
    """The task kwargs of ``condition`` with every explicitly given kwarg (not ``FROM_CONDITION``) on top."""
    if condition not in CONDITIONS:
        raise ValueError(f"condition={condition!r}; valid conditions are {list(CONDITIONS)}")
    values = dict(CONDITIONS[condition])
    values.update({k: v for k, v in explicit.items() if v is not FROM_CONDITION})
    return values


TASK_KWARGS = ("clearance", "chamfer_m", "hole_pose_range", "peg_offset_range", "action_space", "action_scale_rad",
               "peg_size", "peg_length", "hole_depth", "initial_offset_range", "friction_range", "reward_weight",
               "reference_lead_m")
"""Task kwargs a run may set explicitly on top of its condition (``task_kwargs``, CLI ``--task-kwargs``).

The others are each stage's own: ``peg_shape`` (the run's shape, the scenarios), ``sensor_noise`` (the
stage's noise switch), ``horizon``, ``seed``, ``action_scale_m`` (the fusion network's action units),
``reward_scale``, ``success_force`` (an evaluation option), the camera and the robot."""


def validate_condition(condition: str) -> str:
    """Return ``condition`` if the task defines it (a key of :data:`CONDITIONS`), else raise ``ValueError``."""
    if not isinstance(condition, str) or condition not in CONDITIONS:
        raise ValueError(f"condition={condition!r}; valid conditions are {list(CONDITIONS)}")
    return condition


def validate_task_kwargs(task_kwargs, condition: str = "paper") -> dict:
    """Check explicit task kwargs (names in :data:`TASK_KWARGS`, JSON values) before any env is built.

    The values the condition seam owns are checked here with the task's own validators (hole pose and
    in-hand ranges, action space, the peg/hole dimensions of every paper shape); the rest are checked
    by the task when the env is built.

    Returns:
        A plain-dict copy of ``task_kwargs``.

    Raises:
        ValueError: not a dict, an unknown name (the message lists the valid ones), a value that is not
            JSON (runs save it in ``config.json``), or a value out of its range (the task's message).
    """
    if not isinstance(task_kwargs, dict):
        raise ValueError(f"task_kwargs={task_kwargs!r} must be a dict of task kwargs (JSON object)")
    unknown = sorted(set(task_kwargs) - set(TASK_KWARGS))
    if unknown:
        raise ValueError(f"task kwargs {unknown} are unknown or set by the command itself; valid task kwargs are "
                         f"{list(TASK_KWARGS)}")
    try:
        kwargs = json.loads(json.dumps(task_kwargs))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"task_kwargs={task_kwargs!r} must hold JSON values ({exc})") from None
    settings = resolve_condition(validate_condition(condition), **kwargs)
    placement.validate_hole_pose_range(settings["hole_pose_range"])
    placement.validate_peg_offset_range(settings["peg_offset_range"])
    if settings["action_space"] not in ACTION_SPACES:
        raise ValueError(f"action_space={settings['action_space']!r}; valid action spaces are {list(ACTION_SPACES)}")
    dims = {k: kwargs.get(k, default) for k, default in (("peg_size", shapes.PEG_SIZE_M), ("peg_length", shapes.PEG_LENGTH_M),
                                                         ("hole_depth", shapes.HOLE_DEPTH_M))}
    for k, v in (*dims.items(), ("clearance", settings["clearance"]), ("chamfer_m", settings["chamfer_m"])):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{k}={v!r} must be a number (m)")
    for shape in shapes.SHAPES:
        shapes.validate_dimensions(shape, dims["peg_size"], settings["clearance"], dims["peg_length"], dims["hole_depth"],
                                   settings["chamfer_m"])
    return kwargs


def _validate_range(name: str, value, lower: float, upper: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} must be a (low, high) pair") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or not lower <= lo <= hi <= upper:
        raise ValueError(f"{name}={value!r} must satisfy {lower} <= low <= high <= {upper}")
    return lo, hi


def exact_unit_quat(q) -> np.ndarray:
    """``q`` normalised so that MuJoCo's compiler (which divides a body ``quat`` by its norm) keeps it bit
    for bit: written to XML at full precision, the model compiled from it holds the same numbers."""
    q = np.array(q, dtype=float)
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


class PegInHoleMultiShape(ManipulationEnv):
    """Peg-in-hole with four peg shapes, F/T sensing and an RGB-D camera (see the module docstring).

    Args:
        robots: a single-arm robot name (default ``"UR5e"``, the paper's arm).
        peg_shape: ``"circle" | "triangle" | "square" | "hexagon"``, a list of them, or ``"random"``.
        peg_size: circumscribed diameter of every peg cross-section, m (default 0.030).
        clearance: total peg/hole clearance, m, in (0, peg width) (default 0.002).
        peg_length: m (default 0.046). hole_depth: m (default 0.050).
        initial_offset_range: ``{"xy": (lo, hi), "z": (lo, hi)}`` start offset of the tip from the
            entry, m; ``xy`` lo >= 0 and hi <= 0.11 (the block's top), ``z`` lo > 0 and hi <= 0.25.
        sensor_noise: ``None``, ``"default"`` or ``{"rgb": sigma, "depth": sigma_m, "ft": (sigma_N, sigma_Nm)}``.
        friction_range: (low, high) sliding friction, in [0.05, 2], or ``None`` for a fixed 0.6.
        reward_weight: ``v`` in the reward, > 0 (default 1).
        reward_scale: optional factor on the reward (default ``None``: the paper's units).
        action_scale_m: set-point increment at full action, m, in (0, 0.02] (default 0.01).
        reference_lead_m: the admittance controller's anti-windup leash (``max_reference_lead``), m, in
            (0, 0.1], or ``None`` (default: the controller's setting, off in the packaged config).
        controller_configs: default: the packaged admittance controller
            (:func:`robosuite_peg.controllers.load_admittance_config`).
        hard_reset: default ``False``: all shapes live in one model, so a reset needs no rebuild.
        use_object_obs: add the privileged ``object`` observables (``hole_pos``, ``hole_yaw``,
            ``peg_to_target``; default ``True`` as in robosuite's tasks; the paper's state never reads them).
        reward_shaping: ``True`` (default): the paper's dense reward; ``False``: sparse, 1 on success.
        Other arguments: as robosuite's ``ManipulationEnv``; cameras default to ``"workspace"``,
        128x128, depth on; ``control_freq`` 10; ``horizon`` 200.
    """

    def __init__(
        self,
        robots="UR5e",
        env_configuration="default",
        controller_configs=None,
        base_types="default",
        initialization_noise=None,
        peg_shape="square",
        condition="paper",
        peg_size=shapes.PEG_SIZE_M,
        clearance=FROM_CONDITION,
        peg_length=shapes.PEG_LENGTH_M,
        hole_depth=shapes.HOLE_DEPTH_M,
        chamfer_m=FROM_CONDITION,
        hole_pose_range=FROM_CONDITION,
        peg_offset_range=FROM_CONDITION,
        action_space=FROM_CONDITION,
        action_scale_rad=ACTION_SCALE_RAD,
        initial_offset_range=None,
        sensor_noise=FROM_CONDITION,
        friction_range=DEFAULT_FRICTION_RANGE,
        reward_weight=1.0,
        reward_scale=None,
        action_scale_m=ACTION_SCALE_M,
        reference_lead_m=None,
        success_force="end",
        use_object_obs=True,
        reward_shaping=True,
        use_camera_obs=True,
        has_renderer=False,
        has_offscreen_renderer=True,
        render_camera="frontview",
        render_collision_mesh=False,
        render_visual_mesh=True,
        render_gpu_device_id=-1,
        control_freq=10,
        lite_physics=True,
        horizon=200,
        ignore_done=False,
        hard_reset=False,
        camera_names="workspace",
        camera_heights=128,
        camera_widths=128,
        camera_depths=True,
        camera_segmentations=None,
        renderer="mjviewer",
        renderer_config=None,
        seed=None,
    ):
        # ---- task settings (validated before anything is built) ----
        settings = resolve_condition(condition, clearance=clearance, chamfer_m=chamfer_m, hole_pose_range=hole_pose_range,
                                     peg_offset_range=peg_offset_range, sensor_noise=sensor_noise, action_space=action_space)
        self.condition = condition
        clearance, chamfer_m, sensor_noise = settings["clearance"], settings["chamfer_m"], settings["sensor_noise"]
        if settings["action_space"] not in ACTION_SPACES:
            raise ValueError(f"action_space={settings['action_space']!r}; valid action spaces are {list(ACTION_SPACES)}")
        self.action_space_name = settings["action_space"]
        if not np.isfinite(action_scale_rad) or not 0.0 < action_scale_rad <= math.radians(10.0):
            raise ValueError(f"action_scale_rad={action_scale_rad!r} must lie in (0, {math.radians(10.0):.4f}] rad")
        self._action_scale_rad = float(action_scale_rad)
        self.hole_pose_range = placement.validate_hole_pose_range(settings["hole_pose_range"])
        self.peg_offset_range = placement.validate_peg_offset_range(settings["peg_offset_range"])
        try:
            self.chamfer_m = float(chamfer_m)
        except (TypeError, ValueError):
            raise ValueError(f"chamfer_m={chamfer_m!r} must be a number in [0, {shapes.MAX_CHAMFER_M}] m") from None
        if isinstance(robots, (list, tuple)):
            if len(robots) != 1:
                raise ValueError(f"robots={robots!r}: this task takes exactly one single-arm robot")
            robots = robots[0]
        if isinstance(peg_shape, str) and peg_shape == "random":
            choices = list(shapes.SHAPES)
        elif isinstance(peg_shape, str):
            choices = [shapes.validate_shape(peg_shape)]
        else:
            choices = [shapes.validate_shape(s) for s in peg_shape]
            if not choices:
                raise ValueError(f"peg_shape={peg_shape!r}: the list of shapes is empty; valid shapes are {list(shapes.SHAPES)}")
        # The model holds the four paper shapes (the shape one-hot's order) and any other shape asked for.
        self.model_shapes = tuple(shapes.SHAPES) + tuple(dict.fromkeys(c for c in choices if c not in shapes.SHAPES))
        for shape in self.model_shapes:
            shapes.validate_dimensions(shape, peg_size, clearance, peg_length, hole_depth, self.chamfer_m)
        offsets = dict(DEFAULT_OFFSET_RANGE if initial_offset_range is None else initial_offset_range)
        unknown = set(offsets) - {"xy", "z"}
        if unknown:
            raise ValueError(f"initial_offset_range has unknown keys {sorted(unknown)}; valid keys are ['xy', 'z']")
        self.offset_range_xy = _validate_range("initial_offset_range['xy']", offsets.get("xy", DEFAULT_OFFSET_RANGE["xy"]), 0.0, 0.11)
        self.offset_range_z = _validate_range("initial_offset_range['z']", offsets.get("z", DEFAULT_OFFSET_RANGE["z"]), 0.0, 0.25)
        if self.offset_range_z[0] <= 0.0:
            raise ValueError(f"initial_offset_range['z']={offsets['z']!r}: the start must be above the entry (low > 0)")
        self.friction_range = None if friction_range is None else _validate_range("friction_range", friction_range, 0.05, 2.0)
        if not np.isfinite(reward_weight) or reward_weight <= 0:
            raise ValueError(f"reward_weight={reward_weight!r} must be finite and > 0")
        if reward_scale is not None and (not np.isfinite(reward_scale) or reward_scale <= 0):
            raise ValueError(f"reward_scale={reward_scale!r} must be None or finite and > 0")
        if not np.isfinite(action_scale_m) or not 0.0 < action_scale_m <= 0.02:
            raise ValueError(f"action_scale_m={action_scale_m!r} must lie in (0, 0.02] m")
        if reference_lead_m is not None and (isinstance(reference_lead_m, bool) or not isinstance(reference_lead_m, (int, float))
                                             or not np.isfinite(reference_lead_m) or not 0.0 < reference_lead_m <= 0.1):
            raise ValueError(f"reference_lead_m={reference_lead_m!r} must be None (off) or a number in (0, 0.1] m")
        self.reference_lead_m = None if reference_lead_m is None else float(reference_lead_m)
        self.shape_choices = choices
        self.peg_size = float(peg_size)
        self.clearance = float(clearance)
        self.peg_length = float(peg_length)
        self.hole_depth = float(hole_depth)
        self.noise = SensorNoise.from_spec(sensor_noise)
        self.reward_weight = float(reward_weight)
        self.reward_scale = reward_scale
        self._action_scale_m = float(action_scale_m)
        self._peg_shape = choices[0]
        if controller_configs is None:
            from robosuite_peg.controllers import load_admittance_config

            if self.action_space_name == "xyz":
                controller_configs = load_admittance_config(
                    robot=robots, output_max=self._action_scale_m, output_min=-self._action_scale_m
                )
            else:
                scale = [self._action_scale_m] * 3 + [self._action_scale_rad]
                controller_configs = load_admittance_config(
                    robot=robots, control_mode="position_yaw", input_max=[1.0] * 4, input_min=[-1.0] * 4,
                    output_max=scale, output_min=[-v for v in scale],
                )
        self.placement = placement.PlacementSampler(
            nominal_hole_xy=HOLE_XY, hole_pose_range=self.hole_pose_range, start_xy=self.offset_range_xy,
            start_z=self.offset_range_z, peg_offset_range=self.peg_offset_range,
        )
        self._hole_pose = np.array([HOLE_XY[0], HOLE_XY[1], 0.0])
        self._hole_pose_override = None
        self._in_hand = placement.InHandError()
        self._episode = {}
        self._wrench = np.zeros(6)
        self._start_override = None
        if success_force not in SUCCESS_FORCE_RULES:
            raise ValueError(f"success_force={success_force!r}; valid rules are {list(SUCCESS_FORCE_RULES)}")
        self.success_force = success_force
        self.use_object_obs = bool(use_object_obs)
        self.reward_shaping = bool(reward_shaping)
        self._sim_xml = None
        self._xml_tree = None
        self._last_state = None
        if seed is None:
            # As robosuite's later releases do (its issue #835): an unseeded env follows the global
            # ``np.random`` seed, so ``np.random.seed(k)`` makes construction and episodes reproducible.
            seed = int(np.random.randint(2**31 - 1))
        super().__init__(
            robots=robots,
            env_configuration=env_configuration,
            controller_configs=controller_configs,
            base_types=base_types,
            gripper_types=None,
            initialization_noise=initialization_noise,
            use_camera_obs=use_camera_obs,
            has_renderer=has_renderer,
            has_offscreen_renderer=has_offscreen_renderer,
            render_camera=render_camera,
            render_collision_mesh=render_collision_mesh,
            render_visual_mesh=render_visual_mesh,
            render_gpu_device_id=render_gpu_device_id,
            control_freq=control_freq,
            lite_physics=lite_physics,
            horizon=horizon,
            ignore_done=ignore_done,
            hard_reset=hard_reset,
            camera_names=camera_names,
            camera_heights=camera_heights,
            camera_widths=camera_widths,
            camera_depths=camera_depths,
            camera_segmentations=camera_segmentations,
            renderer=renderer,
            renderer_config=renderer_config,
            seed=seed,
        )

    # ------------------------------------------------------------------ public properties
    @property
    def peg_shape(self) -> str:
        """Shape of the peg in the current episode."""
        return self._peg_shape

    @property
    def action_scale_m(self) -> float:
        """Set-point increment at full action, m."""
        return self._action_scale_m

    @property
    def peg_tip_pos(self) -> np.ndarray:
        """Peg tip centre, world frame, m."""
        return np.array(self.sim.data.site_xpos[self._tip_site])

    @property
    def action_scale_rad(self) -> float:
        """Yaw increment at full action in the ``"xyz_yaw"`` action space, rad."""
        return self._action_scale_rad

    @property
    def hole_pose(self) -> np.ndarray:
        """This episode's hole pose: world ``(x, y, yaw)`` of the hole axis (m, m, rad). Privileged:
        no observation but the camera's shows it."""
        return self._hole_pose.copy()

    @property
    def peg_yaw(self) -> float:
        """Yaw of the peg's cross-section about world z, rad (0: aligned with an unturned hole); compare
        with ``hole_pose[2]`` modulo the shape's symmetry."""
        rot = self.sim.data.site_xmat[self._nominal_tip_site].reshape(3, 3)
        return float(math.atan2(rot[1, 0], rot[0, 0]))

    @property
    def in_hand_error(self) -> placement.InHandError:
        """This episode's in-hand error of the peg (unreported by ``peg_pose``; privileged)."""
        return self._in_hand

    @property
    def hole_entry_pos(self) -> np.ndarray:
        """Centre of the hole entry (block top), world frame, m (follows the episode's hole pose)."""
        return np.array([self._hole_pose[0], self._hole_pose[1], self.arena.entry_pos[2]])

    @property
    def hole_target_pos(self) -> np.ndarray:
        """Target point inside the hole, 30 mm below the entry, world frame, m."""
        return self.hole_entry_pos - np.array([0.0, 0.0, TARGET_DEPTH_M])

    @property
    def controller(self):
        """The arm's part controller."""
        return self.robots[0].part_controllers["right"]

    # ------------------------------------------------------------------ model
    def _load_model(self):
        super()._load_model()
        robot = self.robots[0]
        robot.robot_model.set_base_xpos(robot.robot_model.base_xpos_offset["table"](0.8))
        self.tool_names = build_tool(
            robot.robot_model,
            robot.gripper["right"].naming_prefix,
            self.peg_size,
            self.peg_length,
            friction=NOMINAL_FRICTION,
            shape_names=self.model_shapes,
        )
        self.arena = PegInHoleArena(self.peg_size, self.clearance, self.hole_depth, block_friction=NOMINAL_FRICTION,
                                    chamfer=self.chamfer_m, shape_names=self.model_shapes)
        self.arena.set_origin([0, 0, 0])
        configure_arm(robot.robot_model)
        self.model = ManipulationTask(mujoco_arena=self.arena, mujoco_robots=[r.robot_model for r in self.robots])
        configure_contacts(self.model.root)
        # No MSAA in the offscreen buffer: ~2.5x faster camera at 128x128 (see benchmarks/env_speed.py).
        visual = self.model.root.find("visual")
        if visual is None:
            visual = ET.SubElement(self.model.root, "visual")
        quality = visual.find("quality")
        if quality is None:
            quality = ET.SubElement(visual, "quality")
        quality.set("offsamples", "0")
        # An offscreen buffer the size of the camera images (robosuite grows it on the first larger
        # render): clearing and reading a 640x480 software-GL buffer every frame evicted the simulation's
        # data from the CPU caches; in-env A/B here: camera cost 3.7-6.6 ms -> 1.1-3.7 ms per step.
        glob = visual.find("global")
        if glob is None:
            glob = ET.SubElement(visual, "global")
        side = str(max(1, *self.camera_widths, *self.camera_heights))
        glob.set("offwidth", side)
        glob.set("offheight", side)

    def _initialize_sim(self, xml_string=None):
        # robosuite's own, keeping the exact text the sim is compiled from: :meth:`episode_xml` writes the
        # episode's model edits into it at full precision (MuJoCo's writer, ``mj_saveLastXML``, prints 6
        # significant digits and reads the process's last-loaded model, wrong with two envs in a process).
        xml = xml_string if xml_string else self.model.get_xml()
        for processor in self._xml_processors:
            xml = processor(xml)
        self._sim_xml, self._xml_tree = xml, None
        self.sim = MjSim.from_xml_string(xml)
        self.sim.forward()
        self.initialize_time(self.control_freq)
        # robosuite's data collection and playback read ``env.sim.model.get_xml()``: serve the exact record there.
        self.sim.model.get_xml = self.episode_xml

    def episode_xml(self) -> str:
        """The model of the current episode as MJCF: the compiled-from text with this episode's active
        shape, hole pose, friction and in-hand pose written at full precision, so that
        ``reset_from_xml_string(env.episode_xml())`` rebuilds the same model bit for bit."""
        if self._xml_tree is None:
            root = ET.fromstring(self._sim_xml)
            self._xml_tree = (root, {e.get("name"): e for e in root.iter("body") if e.get("name")},
                              {e.get("name"): e for e in root.iter("geom") if e.get("name")})
        root, bodies, geoms = self._xml_tree
        m = self.sim.model._model
        fmt = lambda v: " ".join(repr(float(x)) for x in v)  # noqa: E731  (repr: shortest exact round trip)
        for b in [*self._block_bodies.values(), self._peg_body]:
            e = bodies[mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)]
            for attr in ("euler", "axisangle", "xyaxes", "zaxis"):
                e.attrib.pop(attr, None)
            e.set("pos", fmt(m.body_pos[b]))
            e.set("quat", fmt(m.body_quat[b]))
        for g in {*self._peg_geoms.values(), *(g for gs in self._block_geoms.values() for g in gs)}:
            e = geoms.get(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g))
            if e is None:
                continue
            e.set("friction", fmt(m.geom_friction[g]))
            # The active shape goes by the geom groups (robosuite's playback renders them too); the contact
            # flags stay as compiled (the compiler builds its collision trees from them, which orders the
            # contacts) and are switched at reset, as in the recording.
            e.set("group", str(int(m.geom_group[g])))
        return ET.tostring(root, encoding="unicode")

    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model
        self._tip_site = m.site_name2id(self.tool_names["tip_site"])
        self._nominal_tip_site = m.site_name2id(self.tool_names["nominal_tip_site"])
        self._peg_body = m.body_name2id(self.tool_names["peg_body"])
        # The peg's designed seat (model poses are edited per episode by the in-hand error, and this runs at every reset).
        self._peg_body_pos0 = np.array([0.0, 0.0, FT_HOUSING_LENGTH_M])
        self._peg_geoms = {s: m.geom_name2id(self.tool_names[s]) for s in self.model_shapes}
        self._housing_geom = m.geom_name2id(self.tool_names["housing_geom"])
        self._block_bodies = {s: m.body_name2id(block_body_name(s)) for s in self.model_shapes}
        self._block_geoms = {
            s: [g for g in range(m.ngeom) if m.geom_bodyid[g] == self._block_bodies[s]] for s in self.model_shapes
        }
        self._table_geom = m.geom_name2id("table_collision")
        self._base_body = m.body_name2id(self.robots[0].robot_model.root_body)
        prefix = self.robots[0].gripper["right"].naming_prefix
        self.wrench_estimator = WrenchEstimator(
            m._model, self.sim.data._data, f"{prefix}ft_frame", f"{prefix}force_ee", f"{prefix}torque_ee"
        )
        self._arm_dofs = np.array(self.robots[0]._ref_joint_vel_indexes)
        self._arm_qpos = np.array(self.robots[0]._ref_joint_pos_indexes)
        self._arm_actuators = np.array(self.robots[0]._ref_arm_joint_actuator_indexes)
        # The robot's collision meshes stand in for its visual meshes in camera images.
        robot_geoms = [m.geom_name2id(n) for n in self.robots[0].robot_model.contact_geoms]
        m.geom_rgba[robot_geoms] = ROBOT_PROXY_RGBA

    def _inner_tick_plan(self):
        """What :meth:`_pre_action` needs on the substeps between policy steps, or ``None`` (stock path).

        robosuite's ``RobotEnv._pre_action`` + ``FixedBaseRobot.control`` recompute the action dimension
        three times (each a concatenation over the controller's parts), look the actuators' control
        ranges up and update the controllers' origins twice per MuJoCo step; here the ranges are read
        once per policy step. Only one stock fixed-base robot qualifies; anything else keeps robosuite's code.
        """
        from robosuite.robots.fixed_base_robot import FixedBaseRobot

        robot = self.robots[0]
        if len(self.robots) != 1 or type(robot).control is not FixedBaseRobot.control:
            return None
        ctrlrange = self.sim.model.actuator_ctrlrange
        ranges = {part: (idx, ctrlrange[idx, 0], ctrlrange[idx, 1])
                  for part, idx in robot._ref_actuators_indexes_dict.items()}
        return robot.composite_controller, robot._enabled_parts, ranges

    def _pre_action(self, action, policy_step=False):
        # Between policy steps: the same as FixedBaseRobot.control(action, policy_step=False) for the one
        # arm (its set-point is only touched on a policy step), without the per-substep overhead. The
        # first ``update_state`` of the stock path is repeated by ``run_controller`` before anything reads
        # it, so it is dropped. Bit for bit the stock path: tests/test_env.py::test_inner_tick_equals_stock.
        # The plan is made on each policy step: robosuite rebuilds the composite controller at every reset.
        if policy_step:
            super()._pre_action(action, policy_step)
            self._inner_tick = self._inner_tick_plan()
            return
        plan = getattr(self, "_inner_tick", None)
        if plan is None:
            return super()._pre_action(action, policy_step)
        composite, enabled, ranges = plan
        ctrl = self.sim.data.ctrl
        for part, applied in composite.run_controller(enabled).items():
            idx, low, high = ranges[part]
            ctrl[idx] = np.minimum(np.maximum(applied, low), high)  # np.clip's values

    # ------------------------------------------------------------------ observables
    def _setup_observables(self):
        observables = super()._setup_observables()

        @sensor(modality="task")
        def peg_pose(obs_cache):
            return self.peg_pose()

        @sensor(modality="task")
        def ft(obs_cache):
            # Mean over the control period's substeps (a 10 Hz read-out of the 500 Hz sensor through
            # a box filter): single-substep contact impulses would otherwise alias into the sample.
            return self.noise.apply_ft(self.ft_true, self.rng).astype(np.float32)

        sensors = [("peg_pose", peg_pose), ("ft", ft)]
        if self.use_object_obs:
            # Privileged ground truth, as robosuite's tasks give their objects' poses under ``use_object_obs``.
            @sensor(modality="object")
            def hole_pos(obs_cache):
                return self._to_base(self.hole_entry_pos).astype(np.float32)

            @sensor(modality="object")
            def hole_yaw(obs_cache):
                return np.array([self._hole_pose[2]], dtype=np.float32)

            @sensor(modality="object")
            def peg_to_target(obs_cache):
                rot = self.sim.data.body_xmat[self._base_body].reshape(3, 3)
                return (rot.T @ (self.peg_tip_pos - self.hole_target_pos)).astype(np.float32)

            sensors += [("hole_pos", hole_pos), ("hole_yaw", hole_yaw), ("peg_to_target", peg_to_target)]
        for name, fn in sensors:
            observables[name] = Observable(name=name, sensor=fn, sampling_rate=self.control_freq)
        return observables

    def _to_base(self, pos_world: np.ndarray) -> np.ndarray:
        d = self.sim.data
        rot = d.body_xmat[self._base_body].reshape(3, 3)
        return rot.T @ (np.asarray(pos_world) - d.body_xpos[self._base_body])

    def base_to_world(self, pos_base) -> np.ndarray:
        """A position in the robot base frame (e.g. ``peg_pose[:3]``) in the world frame, m (the robot's
        mounting, known to any cell: the inverse of the base-frame reading of ``peg_pose``)."""
        d = self.sim.data
        rot = d.body_xmat[self._base_body].reshape(3, 3)
        return rot @ np.asarray(pos_base, dtype=float) + d.body_xpos[self._base_body]

    def _create_camera_sensors(self, cam_name, cam_w, cam_h, cam_d, cam_segs, modality="image"):
        if cam_segs is not None:
            return super()._create_camera_sensors(cam_name, cam_w, cam_h, cam_d, cam_segs, modality)
        rgb_name, depth_name = f"{cam_name}_image", f"{cam_name}_depth"

        @sensor(modality=modality)
        def camera_rgb(obs_cache):
            rgb, depth = self._render_camera(cam_name, cam_w, cam_h)
            if cam_d:
                obs_cache[depth_name] = self.noise.apply_depth(depth, self.rng)[..., None]
            return self.noise.apply_rgb(rgb, self.rng)

        sensors, names = [camera_rgb], [rgb_name]
        if cam_d:

            @sensor(modality=modality)
            def camera_depth(obs_cache):
                return obs_cache.get(depth_name, np.zeros((cam_h, cam_w, 1), dtype=np.float32))

            sensors.append(camera_depth)
            names.append(depth_name)
        return sensors, names

    def _render_camera(self, cam_name: str, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Upright RGB (uint8) and metric depth (float32, m) from one render of a fixed camera.

        Draws the robot's collision meshes (~8k triangles) instead of its visual meshes (~160k),
        with no shadows, reflections or MSAA, and without the background (floor and rear wall are in
        group 1, see ``models/assets/peg_arena.xml``): table, block, hole, peg and arm at ~15x the
        frame rate.
        Depth beyond :data:`DEPTH_MAX_RANGE_M` reads that range.
        """
        ctx = self.sim._render_context_offscreen
        # robosuite never re-selects its GL context before rendering: with two envs in a process the
        # other env's context may be current, and this one would read back garbage.
        ctx.gl_ctx.make_current()
        saved_groups = np.array(ctx.vopt.geomgroup)
        saved_sites = np.array(ctx.vopt.sitegroup)
        flags = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX)
        saved_flags = [ctx.scn.flags[f] for f in flags]
        ctx.vopt.geomgroup[:] = CAMERA_GEOMGROUPS
        ctx.vopt.sitegroup[:] = 0
        for f in flags:
            ctx.scn.flags[f] = 0
        try:
            ctx.render(width, height, camera_id=self.sim.model.camera_name2id(cam_name))
            rgb, depth = ctx.read_pixels(width, height, depth=True)
        finally:
            ctx.vopt.geomgroup[:] = saved_groups
            ctx.vopt.sitegroup[:] = saved_sites
            for f, v in zip(flags, saved_flags, strict=True):
                ctx.scn.flags[f] = v
        m = self.sim.model._model
        extent = m.stat.extent
        near, far = m.vis.map.znear * extent, m.vis.map.zfar * extent
        depth_m = np.minimum(near / (1.0 - depth * (1.0 - near / far)), DEPTH_MAX_RANGE_M)
        # OpenGL rows run bottom-up: flip to the usual top-down image convention.
        return np.ascontiguousarray(rgb[::-1]), np.ascontiguousarray(depth_m[::-1].astype(np.float32))

    def peg_pose(self) -> np.ndarray:
        """(6,) float32: tip position in the robot base frame (m) and roll/pitch/yaw (rad) of the peg
        relative to the nominal insertion orientation, about the world (base) x, y, z axes (aligned
        peg = 0, no +-pi wrap; a ``+dyaw`` action turns it to positive yaw).

        It reads the *nominal* tool tip (where the tip is if the peg sits as designed in the gripper):
        in-hand error (``peg_offset_range``) moves the true tip (:attr:`peg_tip_pos`), not this.
        """
        d = self.sim.data
        base_rot = d.body_xmat[self._base_body].reshape(3, 3)
        pos = base_rot.T @ (d.site_xpos[self._nominal_tip_site] - d.body_xpos[self._base_body])
        rot = d.site_xmat[self._nominal_tip_site].reshape(3, 3)
        # The rotation from the nominal orientation, expressed in the world (= base) frame: yaw is a turn
        # about world +z, the axis of the ``xyz_yaw`` action and of ``hole_pose``'s yaw.
        rpy = rpy_from_matrix(rot @ NOMINAL_ROTATION.T)
        return np.concatenate([pos, rpy]).astype(np.float32)

    # ------------------------------------------------------------------ reset
    def _apply_shape(self, shape: str, move: bool = True) -> None:
        """Activate one peg and its hole; park and hide the others (no model rebuild). With ``move=False``
        (a model read back from XML) the blocks stay where the model has them."""
        m = self.sim.model
        for s in self.model_shapes:
            active = s == shape
            if move:
                m.body_pos[self._block_bodies[s]] = self.arena.block_pos(s, active)
            g = self._peg_geoms[s]
            m.geom_contype[g] = m.geom_conaffinity[g] = 1 if active else 0
            m.geom_group[g] = 2 if active else HIDDEN_GROUP
            # Parked blocks are out of sight under the floor, but drawing them still costs a third of
            # the camera's render time: hide them too.
            m.geom_group[self._block_geoms[s]] = 2 if active else HIDDEN_GROUP
        self._peg_shape = shape
        if move:
            self._apply_hole_pose(self._hole_pose)
        # Per-geom masks of the active peg (+ housing) and block (+ table): the per-substep contact
        # test is two array lookups.
        self._tool_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._tool_geom_mask[[self._peg_geoms[shape], self._housing_geom]] = True
        self._env_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._env_geom_mask[[*self._block_geoms[shape], self._table_geom]] = True

    def _apply_friction(self) -> None:
        mu = NOMINAL_FRICTION if self.friction_range is None else float(self.rng.uniform(*self.friction_range))
        m = self.sim.model
        # Every shape back to nominal first: a parked shape keeps no friction from an earlier episode, so the
        # episode's model (``episode_xml``) does not depend on the env's history.
        parked = [g for s in self.model_shapes for g in (self._peg_geoms[s], *self._block_geoms[s])]
        m.geom_friction[parked, 0] = NOMINAL_FRICTION
        geoms = [self._peg_geoms[self._peg_shape], *self._block_geoms[self._peg_shape]]
        m.geom_friction[geoms, 0] = mu
        self._episode_friction = mu

    def sample_start(self) -> np.ndarray:
        """A start position of the tip (world frame, m) drawn from ``initial_offset_range`` around this
        episode's hole (:meth:`placement.PlacementSampler.start`, kind ``"workspace"``)."""
        return self.placement.start(self.rng, self.hole_entry_pos, "workspace")

    def set_next_start(self, start_pos=None, offset=None) -> None:
        """Make the next reset start the tip at ``start_pos`` (world frame, m), or at ``offset`` from that
        episode's hole entry (m), instead of a random draw. ``None`` for both clears it.

        Used by the evaluation's *fixed start* scenario (paper Section 3.2): with a moving hole an
        ``offset`` keeps the start fixed relative to the hole. The start must be finite and above the
        hole entry by ``(0, 0.25]`` m, within ``SETPOINT_LATERAL_LIMIT_M`` (0.11 m) laterally (checked
        against the nominal hole here, and against the episode's hole at reset), or *inside* the hole:
        at most ``clearance / 2`` off its axis and ``[0, hole_depth - 2 mm]`` below the entry (the peg
        then starts turned to the hole's yaw). The collector's ``around`` / ``inside`` starts use this.
        """
        if start_pos is not None and offset is not None:
            raise ValueError("set_next_start takes start_pos or offset, not both")
        if start_pos is None and offset is None:
            self._start_override = None
            return
        value = start_pos if offset is None else offset
        start = np.asarray(value, dtype=float)
        name = "start_pos" if offset is None else "start_offset"
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError(f"{name}={np.asarray(value).tolist()} must be 3 finite numbers (m)")
        rel = start - self.arena.entry_pos if offset is None else start
        self._check_start_offset(name, start, rel)
        self._start_override = ("world" if offset is None else "offset", start)

    def _start_is_inside(self, rel: np.ndarray) -> bool:
        return bool(math.hypot(rel[0], rel[1]) <= self.clearance / 2 + 1e-12 and -(self.hole_depth - 0.002) <= rel[2] <= 0.0)

    def _check_start_offset(self, name: str, start: np.ndarray, rel: np.ndarray) -> None:
        above = np.all(np.abs(rel[:2]) <= SETPOINT_LATERAL_LIMIT_M) and 0.0 < rel[2] <= 0.25
        if not (above or self._start_is_inside(rel)):
            raise ValueError(f"{name}={start.tolist()} is {rel.round(4).tolist()} m from the hole entry; valid: "
                             f"|dx|, |dy| <= {SETPOINT_LATERAL_LIMIT_M} m and 0 < dz <= 0.25 m, or inside the hole "
                             f"(<= {self.clearance / 2:.5f} m off its axis, 0 to {self.hole_depth - 0.002:.3f} m deep)")

    def set_next_hole_pose(self, pose) -> None:
        """Make the next reset put the hole at ``pose`` = world ``(x, y, yaw)`` (m, m, rad) instead of a draw
        from ``hole_pose_range`` (for held-out offsets in evaluation). ``None`` clears it.

        Valid: within ``placement.MAX_HOLE_XY_M`` of the nominal hole axis per axis and
        ``|yaw| <= placement.MAX_HOLE_YAW_RAD``, whatever ``hole_pose_range`` is.
        """
        if pose is None:
            self._hole_pose_override = None
            return
        p = np.asarray(pose, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"hole_pose={np.asarray(pose).tolist()} must be 3 finite numbers (x m, y m, yaw rad)")
        off = p[:2] - np.asarray(HOLE_XY)
        if np.any(np.abs(off) > placement.MAX_HOLE_XY_M + 1e-12) or abs(p[2]) > placement.MAX_HOLE_YAW_RAD + 1e-12:
            raise ValueError(f"hole_pose={p.tolist()} is {off.round(4).tolist()} m, {p[2]:.4f} rad from the nominal hole; "
                             f"valid: |dx|, |dy| <= {placement.MAX_HOLE_XY_M} m and |yaw| <= {placement.MAX_HOLE_YAW_RAD:.4f} rad")
        self._hole_pose_override = p

    def _apply_hole_pose(self, pose: np.ndarray) -> None:
        """Move the active block to ``pose`` (world x, y, yaw): a write to the static body's model pose."""
        self._hole_pose = np.asarray(pose, dtype=float).copy()
        m = self.sim.model
        body = self._block_bodies[self._peg_shape]
        m.body_pos[body] = self.hole_entry_pos
        half = 0.5 * self._hole_pose[2]
        m.body_quat[body] = exact_unit_quat([math.cos(half), 0.0, 0.0, math.sin(half)])

    def _apply_in_hand(self, error: placement.InHandError) -> None:
        """Offset and tilt the peg in the sensor frame (model pose of the peg body), unreported by ``peg_pose``."""
        self._in_hand = error
        m = self.sim.model
        m.body_pos[self._peg_body] = self._peg_body_pos0 + np.array([error.xy[0], error.xy[1], 0.0])
        # Tilt about the sensor's x then y axis, pivoting at the peg's base.
        hx, hy = 0.5 * error.tilt[0], 0.5 * error.tilt[1]
        qx = np.array([math.cos(hx), math.sin(hx), 0.0, 0.0])
        qy = np.array([math.cos(hy), 0.0, math.sin(hy), 0.0])
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, qy, qx)
        m.body_quat[self._peg_body] = exact_unit_quat(quat)

    def _read_episode_from_model(self) -> None:
        """The episode's shape, hole pose, friction and in-hand error as the model holds them (a model
        rebuilt from :meth:`episode_xml` by ``reset_from_xml_string``): the inverse of the ``_apply_*`` writes."""
        m = self.sim.model
        active = [s for s in self.model_shapes if m.geom_group[self._peg_geoms[s]] != HIDDEN_GROUP]
        if len(active) != 1:
            raise ValueError(f"the model has {len(active)} active pegs ({active}); an episode model has exactly one")
        shape = active[0]
        body = self._block_bodies[shape]
        q = m.body_quat[body]
        self._hole_pose = np.array([m.body_pos[body][0], m.body_pos[body][1], 2.0 * math.atan2(q[3], q[0])])
        self._apply_shape(shape, move=False)
        self._episode_friction = float(m.geom_friction[self._peg_geoms[shape], 0])
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.body_quat[self._peg_body])
        rot = rot.reshape(3, 3)
        xy = m.body_pos[self._peg_body][:2] - self._peg_body_pos0[:2]
        self._in_hand = placement.InHandError(
            xy=(float(xy[0]), float(xy[1])),
            tilt=(float(math.atan2(-rot[1, 2], rot[1, 1])), float(math.atan2(-rot[2, 0], rot[0, 0]))),
        )
        self.wrench_estimator.refresh()

    @property
    def ft_true(self) -> np.ndarray:
        """(6,) noise-free, gravity-compensated wrench averaged over the last control step (N, N m):
        what the ``ft`` observation reads before sensor noise (privileged state of the baselines)."""
        n = self._episode.get("n_sub", 0)
        return (self._episode["wrench_sum"] / n if n else self._wrench).copy()

    def place_tip(self, target: np.ndarray, max_iter: int = 200, tol: float = 1e-6, yaw: float = 0.0) -> float:
        """Put the (true) peg tip at ``target`` (world, m), the tool in the nominal orientation, by inverse kinematics.

        Sets the arm's joints (velocities zero), applies holding torques so the arm starts static,
        resets the controller to hold this pose, and returns the remaining position error (m).
        ``yaw`` (rad, about world z) turns the tool from the nominal orientation (a start inside a yawed hole).
        """
        c, s = math.cos(yaw), math.sin(yaw)
        goal_rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ NOMINAL_ROTATION
        m, d = self.sim.model._model, self.sim.data._data
        scratch = mujoco.MjData(m)
        scratch.qpos[:] = d.qpos
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        err = np.inf
        for _ in range(max_iter):
            mujoco.mj_kinematics(m, scratch)
            mujoco.mj_comPos(m, scratch)
            # The true tip goes to the target; the *tool* (nominal frame) gets the nominal orientation,
            # so an in-hand tilt stays a tilt of the peg.
            pos_err = target - scratch.site_xpos[self._tip_site]
            rot_err = orientation_error(goal_rot, scratch.site_xmat[self._nominal_tip_site].reshape(3, 3))
            e = np.concatenate([pos_err, rot_err])
            err = float(np.linalg.norm(pos_err))
            if err < tol and np.linalg.norm(rot_err) < 1e-5:
                break
            mujoco.mj_jacSite(m, scratch, jacp, jacr, self._tip_site)
            J = np.vstack([jacp, jacr])[:, self._arm_dofs]
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
            scratch.qpos[self._arm_qpos] += dq
        d.qpos[self._arm_qpos] = scratch.qpos[self._arm_qpos]
        d.qvel[:] = 0.0
        self._hold_current_pose()
        return err

    def _hold_current_pose(self) -> None:
        """Start the controller and the F/T state from the sim's current state, holding that pose: what a
        reset does after placing the tip, and what the first step after an outside ``set_state`` does (so a
        replay of recorded actions from a recorded state runs as the recording did)."""
        m, d = self.sim.model._model, self.sim.data._data
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(m, d)
        # Holding torques: the arm starts static, so the first F/T reading is not free fall.
        d.ctrl[self._arm_actuators] = d.qfrc_bias[self._arm_dofs]
        mujoco.mj_forward(m, d)
        self.robots[0].composite_controller.update_state()
        self.controller.update_initial_joints(d.qpos[self._arm_qpos])
        self.controller.reset_goal()
        # The F/T state follows the teleport (the next ``ft`` observation reads the new pose's wrench).
        self._wrench = self.wrench_estimator.wrench()
        if self._episode:
            self._episode["wrench_sum"] = np.zeros(6)
            self._episode["n_sub"] = 0

    def _state_snapshot(self) -> np.ndarray:
        d = self.sim.data._data
        return np.concatenate([[d.time], d.qpos, d.qvel])

    def _reset_internal(self):
        super()._reset_internal()
        if self.deterministic_reset:
            # ``reset_from_xml_string``: the episode is the one written in the model (see ``episode_xml``).
            self._read_episode_from_model()
        else:
            self._draw_episode()
        if self._start_override is not None:
            (kind, value), self._start_override = self._start_override, None
            self.start_pos = value.copy() if kind == "world" else self.hole_entry_pos + value
            self._check_start_offset("start", self.start_pos, self.start_pos - self.hole_entry_pos)
        else:
            self.start_pos = self.sample_start()
        inside = self._start_is_inside(self.start_pos - self.hole_entry_pos)
        self.place_tip(self.start_pos, yaw=float(self._hole_pose[2]) if inside else 0.0)
        ctrl = self.controller
        if hasattr(ctrl, "set_position_limits"):
            # Keep the set-point over the block (so the tip can only get below the entry through the
            # hole: the paper's reward counts any tip below the entry as inserted) and above the hole's
            # bottom; the box follows the hole.
            entry = self.hole_entry_pos
            margin = np.array([SETPOINT_LATERAL_LIMIT_M, SETPOINT_LATERAL_LIMIT_M, 0.0])
            ctrl.set_position_limits(
                entry - margin - np.array([0, 0, self.hole_depth + 0.005]), entry + margin + np.array([0, 0, 0.25])
            )
            ctrl.wrench_source = lambda: self._wrench
        if hasattr(ctrl, "set_slow_zone"):
            # The block top is the highest surface the peg can reach (a cell knows its fixture's height,
            # not where the hole is): the controller caps the approach speed near it and inside the hole.
            ctrl.set_slow_zone(self.hole_entry_pos[2])
        if self.reference_lead_m is not None and hasattr(ctrl, "set_reference_lead"):
            # Anti-windup leash (the controller's ``max_reference_lead``): a blocked peg cannot wind the
            # reference up beyond it. None leaves the controller's own setting (off by default).
            ctrl.set_reference_lead(self.reference_lead_m)
        self._wrench = self.wrench_estimator.wrench()
        self._episode = {"outcome": 0, "step": 0, "touched": False, "peak": 0.0, "sim_error": None,
                         "wrench_sum": np.zeros(6), "n_sub": 0, "force_sum": 0.0,
                         "above": np.zeros(len(FORCE_THRESHOLDS_N), dtype=int)}
        self._warnings = self._warning_count()
        self._last_state = self._state_snapshot()

    def _draw_episode(self) -> None:
        """Draw and apply this episode's shape, friction, hole pose and in-hand error (model writes)."""
        shape = self.shape_choices[int(self.rng.integers(len(self.shape_choices)))]
        self._apply_shape(shape)
        self._apply_friction()
        # The placement seam, in its fixed draw order: hole pose, in-hand error, start.
        # Drawn even when overridden, so an override does not shift the episode's later draws.
        drawn = self.placement.hole_pose(self.rng)
        if self._hole_pose_override is not None:
            drawn, self._hole_pose_override = self._hole_pose_override, None
        self._apply_hole_pose(drawn)
        if self.peg_offset_range is not None:
            self._apply_in_hand(self.placement.in_hand(self.rng))
            # The tool's mass distribution moved: re-lump the F/T estimator's rigid body.
            self.wrench_estimator.refresh()
            self._update_model_constants()

    def _update_model_constants(self) -> None:
        """Recompute the compiler's qpos0-derived constants (``dof_invweight0``, ``actuator_acc0``, ...: the
        contact solver reads them) after a model pose edit, as compiling the episode's XML would."""
        m = self.sim.model._model
        scratch = getattr(self, "_const_data", None)
        if scratch is None or scratch[0] is not m:
            scratch = self._const_data = (m, mujoco.MjData(m))
        mujoco.mj_setConst(m, scratch[1])

    # ------------------------------------------------------------------ step
    def _update_observables(self, force=False):
        # Called after every MuJoCo step (and at reset): keep the F/T estimate and contact bookkeeping
        # at the simulation rate, shared with the controller through ``wrench_source``.
        self._wrench = self.wrench_estimator.wrench()
        self._episode["wrench_sum"] = self._episode.get("wrench_sum", 0.0) + self._wrench
        self._episode["n_sub"] = self._episode.get("n_sub", 0) + 1
        magnitude = _norm(self._wrench[:3])
        self._episode["peak"] = max(self._episode.get("peak", 0.0), magnitude)
        self._episode["force_sum"] = self._episode.get("force_sum", 0.0) + magnitude
        above = self._episode.get("above")
        if above is not None:
            above += magnitude > FORCE_THRESHOLDS_N
        if not self._episode.get("touched", True) and self._tool_in_contact():
            self._episode["touched"] = True
        self._tick_observables(force)

    def _tick_observables(self, force=False):
        """robosuite's ``MujocoEnv._update_observables`` (``Observable.update`` for each observable), with the
        substeps on which an observable neither samples nor restarts its period done inline.

        Each observable samples once per control period (at its last substep); on the other 49 substeps
        ``Observable.update`` only adds the timestep to its timer, and a Python call for each of ~13
        observables per MuJoCo step cost more than the F/T estimate. Here that case is the same addition
        (same float, same attribute) without the call; every other case, and any observable of another
        class, runs robosuite's ``update``. Bit for bit the stock path (``tests/test_env.py``).
        """
        dt, cache = self.model_timestep, self._obs_cache
        for observable in self._observables.values():
            if type(observable) is Observable and not force:
                if not observable._enabled:
                    continue
                t = observable._time_since_last_sample + dt
                if observable._sampled and not t >= observable._sampling_timestep:
                    observable._time_since_last_sample = t
                    continue
            observable.update(timestep=dt, obs_cache=cache, force=force)

    @property
    def in_contact(self) -> bool:
        """Whether the peg (or its sensor housing) touches the hole block or the table now."""
        return self._tool_in_contact()

    def _tool_in_contact(self) -> bool:
        d = self.sim.data._data
        if d.ncon == 0:
            return False
        g1, g2 = d.contact.geom1, d.contact.geom2
        tool, env = self._tool_geom_mask, self._env_geom_mask
        return bool(np.any((tool[g1] & env[g2]) | (tool[g2] & env[g1])))

    def _warning_count(self) -> int:
        return int(self.sim.data._data.warning.number.sum())

    def step(self, action):
        """Step with a set-point increment ``action`` in [-1, 1]^3 (clipped); NaN/inf raises ``ValueError``."""
        action = np.asarray(action, dtype=float)
        if action.shape != (self.action_dim,):
            raise ValueError(f"action has shape {action.shape}, expected ({self.action_dim},)")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action={action.tolist()} contains NaN or inf; the simulation was not stepped")
        action = np.clip(action, -1.0, 1.0)
        if self._last_state is not None and not np.array_equal(self._state_snapshot(), self._last_state):
            # The sim state was set from outside (``env.sim.set_state_from_flattened``, robosuite's playback):
            # hold the new pose as a reset would, so the controller's set-point does not pull the arm back.
            self._hold_current_pose()
            self._warnings = self._warning_count()
        self._episode["peak"] = 0.0
        self._episode["touched"] = False
        self._episode["wrench_sum"] = np.zeros(6)
        self._episode["n_sub"] = 0
        self._episode["force_sum"] = 0.0
        self._episode["above"] = np.zeros(len(FORCE_THRESHOLDS_N), dtype=int)
        obs, reward, done, info = super().step(action)
        self._last_state = self._state_snapshot()
        return obs, reward, done, info

    def _post_action(self, action):
        reward, done, info = super()._post_action(action)
        ep = self._episode
        ep["step"] += 1
        error = self._check_sim_error()
        geo = self.insertion_geometry()
        success = self._success_rules(geo)
        if error is not None:
            ep["sim_error"] = error
            now = 0
            done = self.done = True
            reward = 0.0
        elif success[self.success_force]:
            now = 3
        elif geo.depth_mm > INSERTED_DEPTH_MM and geo.inside:
            now = 2
        elif ep["touched"]:
            now = 1
        else:
            now = 0
        ep["outcome"] = 0 if error is not None else max(ep["outcome"], now)
        info.update(
            outcome=OUTCOMES[ep["outcome"]],
            is_success=now == 3,
            insertion_depth_mm=geo.depth_mm,
            distance_mm=geo.distance_mm,
            lateral_error_mm=geo.lateral_error_mm,
            contact_force_n=geo.force_end_n,
            mean_force_n=geo.force_mean_n,
            peak_force_n=float(ep["peak"]),
            impulse_ns=float(ep.get("force_sum", 0.0)) * self.model_timestep,
            time_above_n={f"{t:g}": float(c) * self.model_timestep
                          for t, c in zip(FORCE_THRESHOLDS_N, ep.get("above", np.zeros(3)), strict=True)},
            success_end=success["end"],
            success_mean=success["mean"],
            step=ep["step"],
            peg_shape=self._peg_shape,
        )
        if error is not None:
            info["sim_error"] = error
        return reward, done, info

    def _check_sim_error(self) -> str | None:
        d = self.sim.data
        count = self._warning_count()
        new, self._warnings = count > self._warnings, count
        if new or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            names = [mujoco.mjtWarning(i).name for i, w in enumerate(d.warning) if w.number > 0]
            return f"MuJoCo instability (warnings: {names or 'non-finite state'}) at step {self._episode['step']}"
        return None

    # ------------------------------------------------------------------ reward and success
    def depth_and_distance_mm(self, tip_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Insertion depth below the entry and distance to the target (mm) of tip position(s) ``(..., 3)``
        (world, m): the reward's ``h`` and ``d``, and ``info``'s depth and distance (vectorised, so the
        collector scores its 50 candidates in one call)."""
        tip_pos = np.asarray(tip_pos, dtype=float)
        depth = (self.hole_entry_pos[2] - tip_pos[..., 2]) * 1000.0
        return depth, np.linalg.norm(tip_pos - self.hole_target_pos, axis=-1) * 1000.0

    def reward_at(self, tip_pos: np.ndarray) -> float:
        """The paper's reward for a tip at ``tip_pos`` (world frame, m), without stepping anything."""
        h, d = self.depth_and_distance_mm(tip_pos)
        r = -self.reward_weight * d + np.where(h < 0, h, 2.0 * h)
        if self.reward_scale is not None:
            r = r * self.reward_scale
        return r if np.ndim(r) else float(r)

    def reward(self, action=None) -> float:
        """Reward of the current state (see the module docstring): the paper's dense reward, or with
        ``reward_shaping=False`` 1 on success and 0 otherwise (either times ``reward_scale`` if set)."""
        if self._episode.get("sim_error"):
            return 0.0
        if not self.reward_shaping:
            r = 1.0 if self._check_success() else 0.0
            return r * self.reward_scale if self.reward_scale is not None else r
        return self.reward_at(self.peg_tip_pos)

    def insertion_geometry(self, tip_pos: np.ndarray | None = None) -> InsertionGeometry:
        """The one place the insertion geometry is computed (reward terms, ``info`` and success read it).

        Args:
            tip_pos: true tip position (world frame, m); default the current one.
        """
        tip = self.peg_tip_pos if tip_pos is None else np.asarray(tip_pos, dtype=float)
        entry = self.hole_entry_pos
        rel = tip - entry
        # Into the hole frame (the hole may be yawed): the footprint test is in the block's own axes.
        c, s = math.cos(self._hole_pose[2]), math.sin(self._hole_pose[2])
        local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
        n = self._episode.get("n_sub", 0)
        mean = self._episode["wrench_sum"][:3] / n if n else self._wrench[:3]
        depth, distance = self.depth_and_distance_mm(tip)
        return InsertionGeometry(
            depth_mm=float(depth),
            inside=shapes.point_in_hole(self._peg_shape, self.peg_size, self.clearance, local),
            lateral_error_mm=float(math.hypot(rel[0], rel[1]) * 1000.0),
            distance_mm=float(distance),
            force_end_n=float(np.linalg.norm(self._wrench[:3])),
            force_mean_n=float(np.linalg.norm(mean)),
        )

    @staticmethod
    def _success_rules(geo: InsertionGeometry) -> dict[str, bool]:
        deep = geo.depth_mm > SUCCESS_DEPTH_MM and geo.inside
        return {"end": bool(deep and geo.force_end_n < SUCCESS_FORCE_N),
                "mean": bool(deep and geo.force_mean_n < SUCCESS_FORCE_N)}

    def _check_success(self) -> bool:
        """Depth > 30 mm inside the footprint and the force (``success_force`` rule) < 2 N."""
        return self._success_rules(self.insertion_geometry())[self.success_force]

    @property
    def episode_info(self) -> OrderedDict:
        """Randomised quantities of the current episode."""
        return OrderedDict(peg_shape=self._peg_shape, start_pos=self.start_pos.copy(), friction=self._episode_friction,
                           hole_pose=self.hole_pose, peg_offset_xy=self._in_hand.xy, peg_tilt=self._in_hand.tilt)


@contextlib.contextmanager
def stock_substep_code():
    """Run robosuite's and numpy's stock per-substep code in place of the task's shortcuts, inside the block.

    The shortcuts (:meth:`PegInHoleMultiShape._pre_action` between policy steps, the controller's sliced
    gravity compensation, ``minimum/maximum`` torque clip, float orientation error and ``sqrt(v.dot(v))``
    norms) step the same physics bit for bit (``tests/test_env.py::test_inner_tick_equals_stock``); the task
    steps 1.31x faster with them (``benchmarks/env_speed.py``). This is the reference for that test and the
    old path of ``benchmarks/sac_speed.py``. It patches classes and modules, so it applies to every env of the
    process while the block runs.
    """
    from robosuite.controllers.parts.controller import Controller
    from robosuite.environments.base import MujocoEnv
    from robosuite.environments.robot_env import RobotEnv
    from robosuite.utils import control_utils

    from robosuite_peg.controllers import admittance

    def numpy_norm(v):
        return float(np.linalg.norm(v))

    patches = [
        (PegInHoleMultiShape, "_pre_action", RobotEnv._pre_action),
        (PegInHoleMultiShape, "_tick_observables", MujocoEnv._update_observables),
        (admittance.AdmittanceController, "torque_compensation", Controller.torque_compensation),
        (admittance.AdmittanceController, "clip_torques", Controller.clip_torques),
        (admittance, "orientation_error", control_utils.orientation_error),
        (admittance, "_norm", numpy_norm),
        (sys.modules[__name__], "_norm", numpy_norm),
    ]
    saved = [(owner, name, owner.__dict__[name]) for owner, name, _ in patches]
    try:
        for owner, name, value in patches:
            setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)
