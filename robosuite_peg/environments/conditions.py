"""Task conditions and task kwargs of :class:`~robosuite_peg.environments.peg_in_hole.PegInHoleMultiShape`.

A *condition* (``condition=``, :data:`CONDITIONS`) names a set of task kwargs (hole pose range, fit, in-hand
error, sensor noise, action space); explicit kwargs override it (:func:`resolve_condition`, the
:data:`FROM_CONDITION` sentinel). Everything about a task's kwargs is checked here before anything is built:
:func:`validate_task_kwargs` for a run's ``task_kwargs`` (CLI ``--task-kwargs``, ``config.json``) and
:func:`env_settings` for the env's constructor, with the same messages.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from robosuite_peg.environments import placement
from robosuite_peg.environments import randomization as domain_randomization
from robosuite_peg.models import shapes
from robosuite_peg.sensors import SensorNoise

__all__ = [
    "ACTION_SCALE_M", "ACTION_SCALE_RAD", "ACTION_SPACES", "CONDITIONS", "DEFAULT_FRICTION_RANGE", "DEFAULT_OFFSET_RANGE",
    "FROM_CONDITION", "NOMINAL_FRICTION", "REAL_WRIST_FT_NOISE", "TASK_KWARGS", "EnvSettings", "env_settings",
    "resolve_condition", "validate_condition", "validate_task_kwargs",
]

ACTION_SCALE_M = 0.01
"""Default set-point increment at full action, m."""
DEFAULT_OFFSET_RANGE = {"xy": (0.060, 0.100), "z": (0.060, 0.100)}
"""Default start offset of the tip from the hole entry, m (paper: > 60 mm on each axis)."""
DEFAULT_FRICTION_RANGE = (0.3, 0.9)
"""Default range of the randomised sliding friction."""
NOMINAL_FRICTION = 0.6
"""Sliding friction when friction randomisation is off."""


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
                  sensor_noise="default", action_space="xyz", randomization=None),
    "uncertain": dict(hole_pose_range={"xy": 0.02, "yaw": 0.0}, clearance=0.0005, chamfer_m=0.001,
                      peg_offset_range={"xy": 0.001, "tilt": 0.0},
                      sensor_noise={"ft": REAL_WRIST_FT_NOISE}, action_space="xyz", randomization=None),
    "tight": dict(hole_pose_range={"xy": 0.02, "yaw": math.radians(5.0)}, clearance=0.0002, chamfer_m=0.001,
                  peg_offset_range={"xy": 0.001, "tilt": math.radians(0.2)},
                  sensor_noise={"ft": REAL_WRIST_FT_NOISE}, action_space="xyz_yaw", randomization=None),
    "moving_hole": dict(hole_pose_range={"xy": 0.02, "yaw": 0.0}, clearance=shapes.CLEARANCE_M, chamfer_m=0.0,
                        peg_offset_range=None, sensor_noise="default", action_space="xyz", randomization=None),
    "tight_fit": dict(hole_pose_range=None, clearance=0.0005, chamfer_m=0.001, peg_offset_range={"xy": 0.001, "tilt": 0.0},
                      sensor_noise={"ft": REAL_WRIST_FT_NOISE}, action_space="xyz", randomization=None),
}
CONDITIONS["randomized"] = dict(CONDITIONS["uncertain"], randomization=dict(domain_randomization.DEFAULT_RANDOMIZATION))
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
* ``randomized``: ``uncertain`` plus per-episode camera extrinsics jitter (+-4 mm per axis, up to 1 deg), lighting
  (light directions up to 10 deg, diffuse +-0.15, ambient +0.05) and dynamics spread (arm joint damping +-30 %,
  controller stiffness +-15 %): what sim-to-real work randomises first
  (:data:`~robosuite_peg.environments.randomization.DEFAULT_RANDOMIZATION`; ``randomization=None`` turns it off).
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
               "reference_lead_m", "randomization")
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
    _validate_action_space(settings["action_space"])
    domain_randomization.validate_randomization(settings["randomization"])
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


def _validate_action_space(name) -> None:
    if name not in ACTION_SPACES:
        raise ValueError(f"action_space={name!r}; valid action spaces are {list(ACTION_SPACES)}")


@dataclass(frozen=True)
class EnvSettings:
    """The env's validated task settings (:func:`env_settings`), in the units and types the env keeps."""

    robot: str
    action_space: str
    action_scale_rad: float
    hole_pose_range: dict | None
    peg_offset_range: dict | None
    chamfer_m: float
    shape_choices: list
    model_shapes: tuple
    offset_range_xy: tuple[float, float]
    offset_range_z: tuple[float, float]
    friction_range: tuple[float, float] | None
    reference_lead_m: float | None
    randomization: dict | None
    peg_size: float
    clearance: float
    peg_length: float
    hole_depth: float
    noise: SensorNoise
    reward_weight: float
    reward_scale: float | None
    action_scale_m: float


def env_settings(condition, *, robots, peg_shape, peg_size, clearance, peg_length, hole_depth, chamfer_m,
                 hole_pose_range, peg_offset_range, action_space, action_scale_rad, initial_offset_range, sensor_noise,
                 friction_range, reward_weight, reward_scale, action_scale_m, reference_lead_m,
                 randomization=FROM_CONDITION) -> EnvSettings:
    """The env constructor's task kwargs resolved against ``condition`` and checked, in a fixed order (the
    first bad value raises ``ValueError`` naming it); the arguments are the constructor's."""
    settings = resolve_condition(condition, clearance=clearance, chamfer_m=chamfer_m, hole_pose_range=hole_pose_range,
                                 peg_offset_range=peg_offset_range, sensor_noise=sensor_noise, action_space=action_space,
                                 randomization=randomization)
    clearance, chamfer_m, sensor_noise = settings["clearance"], settings["chamfer_m"], settings["sensor_noise"]
    _validate_action_space(settings["action_space"])
    if not np.isfinite(action_scale_rad) or not 0.0 < action_scale_rad <= math.radians(10.0):
        raise ValueError(f"action_scale_rad={action_scale_rad!r} must lie in (0, {math.radians(10.0):.4f}] rad")
    hole_pose_range = placement.validate_hole_pose_range(settings["hole_pose_range"])
    peg_offset_range = placement.validate_peg_offset_range(settings["peg_offset_range"])
    spread = domain_randomization.validate_randomization(settings["randomization"])
    try:
        chamfer_m = float(chamfer_m)
    except (TypeError, ValueError):
        raise ValueError(f"chamfer_m={chamfer_m!r} must be a number in [0, {shapes.MAX_CHAMFER_M}] m") from None
    if isinstance(robots, (list, tuple)):
        if len(robots) != 1:
            raise ValueError(f"robots={robots!r}: this task takes exactly one single-arm robot")
        robots = robots[0]
    choices, model_shapes = _shape_choices(peg_shape)
    for shape in model_shapes:
        shapes.validate_dimensions(shape, peg_size, clearance, peg_length, hole_depth, chamfer_m)
    offset_xy, offset_z = _offset_ranges(initial_offset_range)
    friction_range = None if friction_range is None else _validate_range("friction_range", friction_range, 0.05, 2.0)
    if not np.isfinite(reward_weight) or reward_weight <= 0:
        raise ValueError(f"reward_weight={reward_weight!r} must be finite and > 0")
    if reward_scale is not None and (not np.isfinite(reward_scale) or reward_scale <= 0):
        raise ValueError(f"reward_scale={reward_scale!r} must be None or finite and > 0")
    if not np.isfinite(action_scale_m) or not 0.0 < action_scale_m <= 0.02:
        raise ValueError(f"action_scale_m={action_scale_m!r} must lie in (0, 0.02] m")
    if reference_lead_m is not None and (isinstance(reference_lead_m, bool) or not isinstance(reference_lead_m, (int, float))
                                         or not np.isfinite(reference_lead_m) or not 0.0 < reference_lead_m <= 0.1):
        raise ValueError(f"reference_lead_m={reference_lead_m!r} must be None (off) or a number in (0, 0.1] m")
    return EnvSettings(
        robot=robots, action_space=settings["action_space"], action_scale_rad=float(action_scale_rad),
        hole_pose_range=hole_pose_range, peg_offset_range=peg_offset_range, chamfer_m=chamfer_m, shape_choices=choices,
        model_shapes=model_shapes, offset_range_xy=offset_xy, offset_range_z=offset_z, friction_range=friction_range,
        reference_lead_m=None if reference_lead_m is None else float(reference_lead_m), randomization=spread,
        peg_size=float(peg_size),
        clearance=float(clearance), peg_length=float(peg_length), hole_depth=float(hole_depth),
        noise=SensorNoise.from_spec(sensor_noise), reward_weight=float(reward_weight), reward_scale=reward_scale,
        action_scale_m=float(action_scale_m),
    )


def _shape_choices(peg_shape) -> tuple[list, tuple]:
    """The episode shapes ``peg_shape`` asks for, and the shapes the model holds: the four paper shapes (the
    shape one-hot's order) and any other shape asked for."""
    if isinstance(peg_shape, str) and peg_shape == "random":
        choices = list(shapes.SHAPES)
    elif isinstance(peg_shape, str):
        choices = [shapes.validate_shape(peg_shape)]
    else:
        choices = [shapes.validate_shape(s) for s in peg_shape]
        if not choices:
            raise ValueError(f"peg_shape={peg_shape!r}: the list of shapes is empty; valid shapes are {list(shapes.SHAPES)}")
    return choices, tuple(shapes.SHAPES) + tuple(dict.fromkeys(c for c in choices if c not in shapes.SHAPES))


def _offset_ranges(initial_offset_range) -> tuple[tuple[float, float], tuple[float, float]]:
    """The start offset's ``xy`` and ``z`` ranges (m) of ``initial_offset_range`` (``None``: the defaults)."""
    offsets = dict(DEFAULT_OFFSET_RANGE if initial_offset_range is None else initial_offset_range)
    unknown = set(offsets) - {"xy", "z"}
    if unknown:
        raise ValueError(f"initial_offset_range has unknown keys {sorted(unknown)}; valid keys are ['xy', 'z']")
    # xy up to the set-point box's half-width (geometry.SETPOINT_LATERAL_LIMIT_M), z up to its top.
    xy = _validate_range("initial_offset_range['xy']", offsets.get("xy", DEFAULT_OFFSET_RANGE["xy"]), 0.0, 0.11)
    z = _validate_range("initial_offset_range['z']", offsets.get("z", DEFAULT_OFFSET_RANGE["z"]), 0.0, 0.25)
    if z[0] <= 0.0:
        raise ValueError(f"initial_offset_range['z']={offsets['z']!r}: the start must be above the entry (low > 0)")
    return xy, z

