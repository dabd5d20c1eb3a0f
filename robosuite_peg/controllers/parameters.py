"""The admittance controller's parameters: one typed table of names, defaults, units and valid ranges.

:data:`PARAMETER_TABLE` is the single source of the defaults: :class:`~robosuite_peg.controllers.admittance.
AdmittanceController` fills every key its config leaves out from it, :func:`validate_config` checks every key
against it, and the controller's docstring lists it. The packaged ``admittance.json`` holds only what
robosuite's composite-controller loader needs (the part ``type`` and the ``gripper``); any parameter it
does set must equal the table's default (``tests/test_controller.py`` checks that).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

CONTROL_DIMS = {"position": 3, "position_yaw": 4, "pose": 6}
"""Action dimension of each ``control_mode``."""
CONTROL_MODES = tuple(CONTROL_DIMS)
YAW_OUTPUT_MAX_RAD = 0.05
"""Yaw increment at full action in ``"position_yaw"`` mode when ``output_max`` is one number (that
number then applies to the three position axes), rad."""
RETREAT_DIRECTIONS = ("normal", "force")
"""``limit_retreat_direction`` values: ``"normal"`` (tool axis or across it, friction left out) or
``"force"`` (along the measured force, friction included: the behaviour before the fix)."""
LEGACY_OVERRIDES = {
    "contact_speed_limit": None,
    "slow_zone_speed": None,
    "force_limit_band": 1.0,
    "limit_retreat_direction": "force",
}
"""Config values that turn every contact-force fix off: the controller as it was before them (for
``benchmarks/force_realism.py`` and the tests that show what each fix bounds)."""

# Keys robosuite's Robot injects into every arm part config (robots/robot.py::_load_arm_controllers)
# plus the config's own bookkeeping keys; anything else that is not a parameter below is a typo.
_ROBOSUITE_KEYS = {
    "type", "robot_name", "sim", "ref_name", "part_name", "naming_prefix", "eef_rot_offset", "ndim",
    "policy_freq", "lite_physics", "joint_indexes", "actuator_range", "load_urdf", "gripper",
    "interpolation", "ramp_ratio",
}


# ---------------------------------------------------------------------------- value checks
def _positive_vector(name: str, value, dim: int, allow_zero: bool = False) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1) if np.ndim(value) else np.full(dim, float(value))
    if arr.shape != (dim,):
        raise ValueError(f"{name} has {arr.size} values, expected 1 or {dim}")
    if not np.all(np.isfinite(arr)) or (np.any(arr < 0) if allow_zero else np.any(arr <= 0)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}={value!r} must be finite and {bound}")
    return arr


def _optional_speed(name: str, value) -> float:
    """A speed limit (m/s): ``None`` or 0 means off (returned as 0); negative or non-finite raises."""
    if value is None:
        return 0.0
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} must be None or a number in [0, inf) m/s (0 or None: off)") from None
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name}={value!r} must be None or a finite number in [0, inf) m/s (0 or None: off)")
    return v


def _bounded(name: str, value, low: float, high: float, unit: str, low_open: bool = False) -> float:
    """A finite scalar in [low, high] (or (low, high] with ``low_open``); raises naming the range."""
    lo = "(" if low_open else "["
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} must be a number in {lo}{low}, {high}] {unit}") from None
    if not math.isfinite(v) or v > high or v < low or (low_open and v == low):
        raise ValueError(f"{name}={value!r} must be a finite number in {lo}{low}, {high}] {unit}")
    return v


Check = Callable[[str, Any, int], None]
"""``check(name, value, action_dim)`` raises ``ValueError`` naming ``name`` and the valid range."""


def _positive(dim: int, allow_zero: bool = False) -> Check:
    """1 or ``dim`` finite values, all > 0 (>= 0 with ``allow_zero``)."""
    return lambda name, value, _: _positive_vector(name, value, dim, allow_zero=allow_zero)


def _speed(name: str, value, _) -> None:
    _optional_speed(name, value)


def _interval(low: float, high: float, unit: str, low_open: bool = False, optional: bool = False) -> Check:
    """A finite number in [low, high] (or (low, high]); ``optional``: ``None`` is accepted too."""

    def check(name: str, value, _) -> None:
        if not (optional and value is None):
            _bounded(name, value, low, high, unit, low_open=low_open)

    return check


def _one_of(choices: tuple[str, ...]) -> Check:
    def check(name: str, value, _) -> None:
        if value not in choices:
            raise ValueError(f"{name}={value!r}; valid values are {list(choices)}")

    return check


def _action_range(positive: bool = False) -> Check:
    """1 or action-dim finite values (``positive``: and all > 0, the largest step)."""

    def check(name: str, value, dim: int) -> None:
        arr = np.array(value, dtype=float).reshape(-1)
        if arr.size not in (1, dim) or not np.all(np.isfinite(arr)):
            mode = next(m for m, d in CONTROL_DIMS.items() if d == dim)
            raise ValueError(f"{name}={value!r} must be 1 or {dim} finite values for control_mode={mode!r}")
        if positive and np.any(np.array(value, dtype=float) <= 0):
            raise ValueError(f"{name}={value!r} must be > 0 (the largest step, m / rad)")

    return check


def _box(name: str, value, _) -> None:
    if value is not None:
        lim = np.array(value, dtype=float)
        if lim.shape != (2, 3) or np.any(lim[0] >= lim[1]):
            raise ValueError(f"{name}={value!r} must be [[xmin,ymin,zmin],[xmax,ymax,zmax]]")


# ---------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class Parameter:
    """One configuration key of the admittance controller.

    Attributes:
        name: the config key (and ``AdmittanceController`` keyword).
        default: the value used when the config leaves the key out.
        unit: physical unit ("" for dimensionless).
        valid: the valid values, in words (what an error message names).
        doc: what the parameter does.
        check: raises ``ValueError`` for an invalid value (``None``: any value is taken as is).
    """

    name: str
    default: Any
    unit: str
    valid: str
    doc: str
    check: Check | None = None


PARAMETER_TABLE: dict[str, Parameter] = {p.name: p for p in (
    # -- action selector and action scaling (paper Section 2.3.3: the policy outputs dx, dy, dz at 10 Hz).
    # control_mode has no check of its own: validate_config checks it first, as it sets the action dimension.
    Parameter("control_mode", "position", "", f"one of {list(CONTROL_MODES)}",
              '``"position"`` (3-d action, the paper\'s case), ``"position_yaw"`` (4-d) or ``"pose"`` (6-d).'),
    Parameter("input_max", 1.0, "", "1 or action-dim finite values", "action range, upper end.",
              _action_range()),
    Parameter("input_min", -1.0, "", "1 or action-dim finite values", "action range, lower end.",
              _action_range()),
    Parameter("output_max", 0.01, "m (rotations: rad)", "1 or action-dim finite values, > 0",
              "set-point increment at full action. In ``\"position_yaw\"`` mode a single number applies to "
              "x, y, z and the yaw step is ``YAW_OUTPUT_MAX_RAD``; four numbers set all four.",
              _action_range(positive=True)),
    Parameter("output_min", -0.01, "m (rotations: rad)", "1 or action-dim finite values",
              "set-point increment at full negative action.", _action_range()),
    # -- inner loop (operational-space control of the reference site)
    Parameter("kp", 400.0, "1/s^2", "> 0, 1 or 3 values",
              "inner-loop position stiffness per axis (operational-space, so N/m per kg of end-effector "
              "inertia).", _positive(3)),
    Parameter("damping_ratio", 1.0, "", "> 0, 1 or 3 values", "inner-loop damping ratio per axis (1: critical).",
              _positive(3)),
    Parameter("kp_ori", 300.0, "1/s^2", "> 0, 1 or 3 values", "inner-loop orientation stiffness per axis.",
              _positive(3)),
    Parameter("nullspace_kp", 10.0, "1/s^2", ">= 0", "posture stiffness of the nullspace term.",
              _positive(1, allow_zero=True)),
    Parameter("max_tracking_error", 0.01, "m", "> 0",
              "the inner loop's position error is clipped to this norm, which bounds the force it can push "
              "with.", _positive(1)),
    # -- admittance law M xc'' + D xc' + K xc = F_ext (paper Section 2.3.3)
    Parameter("admittance_mass", 2.0, "kg", "> 0, 1 or 3 values", "``M`` per axis.", _positive(3)),
    Parameter("admittance_stiffness", 200.0, "N/m", "> 0, 1 or 3 values",
              "``K`` per world axis (x, y, z), or one number for all three (10 mm into a wall ~ 2 N, the "
              "paper's ~1 N contact scale, Section 3.2.2). Kept isotropic: a laterally 5x stiffer ``K`` "
              "changed the drift of a 25 N push by < 0.01 mm once the bounce and the retreat along the "
              "friction were fixed (``benchmarks/force_realism.py``), and the lateral compliance is what "
              "lets a peg follow a chamfer or a wall.", _positive(3)),
    Parameter("admittance_damping_ratio", 4.0, "", "> 0, 1 or 3 values",
              "``D = 2 zeta sqrt(M K)`` (overdamped: no lift-off chatter on rigid contact).", _positive(3)),
    Parameter("force_deadband", 0.3, "N", ">= 0", "forces below this magnitude are ignored by the admittance law.",
              _positive(1, allow_zero=True)),
    Parameter("force_cutoff_hz", 10.0, "Hz", "> 0",
              "cut-off of the first-order low-pass on the force the admittance law uses.", _positive(1)),
    Parameter("use_admittance", True, "", "True or False",
              "False: pure minimum-jerk position control (for comparison)."),
    # -- soft force limit
    Parameter("force_limit", 20.0, "N", "> 0",
              "above this contact force the reference stops pushing and backs off.", _positive(1)),
    Parameter("force_limit_band", 0.8, "", "(0, 1]",
              "lower edge of the soft limit's band as a fraction of ``force_limit``: from there up to the "
              "limit the advance into the contact is scaled down to nothing; 1 is a hard switch at the limit "
              "(the behaviour before the band).",
              _interval(0.0, 1.0, "(a fraction of force_limit; 1: a hard switch at the limit)", low_open=True)),
    Parameter("limit_retreat_direction", "normal", "", f"one of {list(RETREAT_DIRECTIONS)}",
              '``"normal"`` (along the tool axis, or across it when the force across it is the larger share, '
              'i.e. a wall contact) or ``"force"`` (along the measured force, friction included).',
              _one_of(RETREAT_DIRECTIONS)),
    Parameter("limit_retreat_speed", 0.05, "m/s per 100 % of excess", "> 0",
              "how fast the set-point backs off along the contact normal while the force is over the limit: "
              "a stiff admittance (``K d`` above the limit) settles at the limit instead of above it.",
              _positive(1)),
    # -- speed limits near and in contact
    Parameter("contact_speed_limit", 0.03, "m/s", ">= 0 or None (0 or None: off)",
              "the reference's speed cap while the low-passed force exceeds ``contact_force_threshold``.",
              _speed),
    Parameter("contact_force_threshold", 1.0, "N", ">= 0",
              "force above which the tool counts as in contact for ``contact_speed_limit``.",
              _interval(0.0, math.inf, "N")),
    Parameter("slow_zone_height", 0.02, "m", ">= 0",
              "height of the slow zone above the surface given to ``set_slow_zone``.",
              _interval(0.0, math.inf, "m")),
    Parameter("slow_zone_speed", 0.03, "m/s", ">= 0 or None (0 or None: off, whatever set_slow_zone is told)",
              "the reference's speed cap inside the slow zone.", _speed),
    # -- set-point bounds
    Parameter("position_limits", None, "m", "[[lo xyz], [hi xyz]] with lo < hi, or None",
              "box (world frame) for the set-point.", _box),
    Parameter("max_reference_lead", None, "m", "> 0 or None (off, the paper's controller)",
              "anti-windup leash: at each policy step, before the action is added, the reference (the "
              "trajectory's position) is pulled back to at most this far ahead of the tool. Without it a "
              "blocked tool (a peg pressed into a hole's wall) lets the reference run on at the slow zone's "
              "3 mm per step up to the set-point box (0.11 m): the F/T reading saturates at ~10 N long "
              "before, so the policy cannot see the wind-up, and undoing it takes as many steps as it took "
              "to build. With it the lead, hence the pushing force (~``K * (lead + one step)``), stays "
              "bounded and visible. See ``set_reference_lead``.",
              _interval(0.0, math.inf, "m (None: off)", low_open=True, optional=True)),
    # -- the F/T sensor (None: robosuite's gripper ``ft_frame`` / ``force_ee`` / ``torque_ee`` next to ref_name)
    Parameter("ft_site", None, "", "a site name or None", "the F/T sensor's site."),
    Parameter("ft_force_sensor", None, "", "a sensor name or None", "the F/T sensor's force sensor."),
    Parameter("ft_torque_sensor", None, "", "a sensor name or None", "the F/T sensor's torque sensor."),
)}
"""Every configuration key of the admittance controller, in the order the docs list them."""

PARAMETERS = frozenset(PARAMETER_TABLE)
"""The controller's own configuration keys (see :data:`PARAMETER_TABLE`)."""
DEFAULTS = {name: p.default for name, p in PARAMETER_TABLE.items()}
"""Each key's default value."""


def validate_config(config: dict) -> None:
    """Raise ``ValueError`` naming the key (and the valid range) for unknown keys, non-positive gains,
    negative or non-finite thresholds and speed limits, or bad dimensions."""
    unknown = set(config) - PARAMETERS - _ROBOSUITE_KEYS
    if unknown:
        raise ValueError(f"unknown admittance controller key(s) {sorted(unknown)}; valid keys are {sorted(PARAMETERS)}")
    mode = config.get("control_mode", "position")
    if mode not in CONTROL_MODES:
        raise ValueError(f"control_mode={mode!r}; valid modes are {list(CONTROL_MODES)}")
    dim = CONTROL_DIMS[mode]
    for name, param in PARAMETER_TABLE.items():
        if param.check is not None and name in config:
            param.check(name, config[name], dim)


def resolve(config: dict) -> dict:
    """``config``'s parameters with every key it leaves out filled from the table, validated (robosuite's
    own keys, :data:`_ROBOSUITE_KEYS`, are accepted and left out of the result)."""
    values = {**DEFAULTS, **config}
    validate_config(values)
    return {name: values[name] for name in PARAMETER_TABLE}


def init_signature(init: Callable) -> inspect.Signature:
    """``init``'s signature (``(self, ..., **config)``) with ``**config`` spelled out as the table's keywords
    and defaults, for ``help()`` and IDEs."""
    params = list(inspect.signature(init).parameters.values())
    table = [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=p.default)
             for name, p in PARAMETER_TABLE.items()]
    return inspect.Signature(params[:-1] + table + [inspect.Parameter("kwargs", inspect.Parameter.VAR_KEYWORD)])


def args_doc(indent: str = "        ") -> str:
    """The table as the ``Args:`` entries of a Google-style docstring."""
    lines = []
    for p in PARAMETER_TABLE.values():
        unit = f"{p.unit}; " if p.unit else ""
        lines.append(f"{indent}{p.name}: {p.doc} ({unit}valid: {p.valid}; default ``{p.default!r}``)")
    return "\n".join(lines)
