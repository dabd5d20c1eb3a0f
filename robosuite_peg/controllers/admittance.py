"""Admittance arm part controller with a minimum-jerk trajectory generator (paper Section 2.3.3).

Per policy step the controller receives a displacement of the set-point (the action, scaled by
``output_max``), in the robot base frame. Per inner tick (one MuJoCo step):

1. **Trajectory generator** (:class:`~robosuite_peg.controllers.trajectory.MinJerkTrajectory`):
   the reference ``x_d`` moves from where it is to the new set-point along a quintic minimum-jerk
   segment that lands on it, at rest, exactly at the end of the policy step.
2. **Speed limit** (what a real cell's controller has near and in contact): the reference's speed is
   capped at ``contact_speed_limit`` while the low-passed contact force exceeds
   ``contact_force_threshold``, and at ``slow_zone_speed`` inside the *slow zone* (lower than
   ``slow_zone_height`` above a fixture surface the environment names with :meth:`set_slow_zone`).
   A step that starts under a cap moves the set-point at most one step's travel at the cap, at
   constant speed (a ramp segment: full actions join into one steady motion, where min-jerk's stop
   at every step made a pushing tool's force saw-tooth and the tool lift off at 10 Hz); a min-jerk
   segment that enters the zone or touches mid-step is cut tick by tick. What a cap holds back is
   dropped, not queued. Why: a rigid contact stops the arm's reflected inertia within a couple of
   2 ms ticks, so the impact force grows with the approach speed (about 870 N per m/s with this
   model's contacts and arm: a full-action descent, 0.19 m/s at the min-jerk peak, peaked at
   200-600 N); no controller running at the simulation rate can brake after the touch, so the
   speed has to be low before it.
3. **Admittance law**, per world axis: ``M xc'' + D xc' + K xc = F_ext`` where ``F_ext`` is the
   gravity/inertia-compensated force the environment exerts on the tool (world frame), after a
   dead-band of ``force_deadband`` N. ``xc`` is a compliant offset added to the reference, so in
   contact the tool yields until ``K xc`` balances the contact force: pressing ``delta`` into a rigid
   surface settles at ``F ~ K delta`` (less the small share taken by the finite inner-loop stiffness).
4. **Soft force limit**: at ``force_limit`` N (on the low-passed force) the reference stops pushing:
   the trajectory's advance into the contact is cancelled tick by tick, the set-point backs off along
   the contact normal at a rate proportional to the excess (``limit_retreat_speed``), and new
   increments into the contact are dropped, so even a stiff ``K`` settles at the limit. Below the
   limit, across the band from ``force_limit_band * force_limit`` up, the advance into the contact is
   scaled down linearly to nothing, so the force comes to rest at the limit instead of switching
   about it. In a 25 N push held by the limit (``benchmarks/force_realism.py --ablation``) a hard
   switch left the end-of-step force up to 29 % off the step mean, the band 0.4 %; a switch with
   hysteresis (enter at the limit, leave at 0.8 of it), tried first, still cycled about once per
   policy step (14 %). The contact normal is the tool axis or the direction across
   it, whichever carries the larger share of the force (the other share is taken for friction;
   ``limit_retreat_direction="normal"``), so the retreat does not follow the friction sideways.
5. **Inner loop**: operational-space control (Khatib 1987) of the reference site towards
   ``x_d + xc`` with feed-forward acceleration, with the orientation held at the goal orientation,
   gravity compensation and a nullspace posture term. Operational space (rather than joint space)
   because the admittance offset and the contact force live in Cartesian space, and because the
   inertia-decoupled loop tracks a 10 mm step within 1 mm at the end of the 0.1 s policy step.

The action selector (``control_mode``) picks position control (3-d action, the paper's case),
position and yaw (4-d: the 4th component turns the held orientation about the world z axis, roll and
pitch held) or pose control (6-d: position and a rotation-vector increment of the held orientation).

Every new behaviour can be switched back off through its config value (speed limits ``0``/``None``,
``force_limit_band=1``, ``limit_retreat_direction="force"``):
:data:`LEGACY_OVERRIDES` reproduces the controller as it was before them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np
from robosuite.controllers.parts.controller import Controller
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices
from scipy.spatial.transform import Rotation

from robosuite_peg.controllers.trajectory import MinJerkTrajectory
from robosuite_peg.sensors import WrenchEstimator, _norm

PART_TYPE = "ADMITTANCE_POSITION"
"""Part-controller type name, as used in the ``"type"`` field of an arm's JSON config."""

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
PARAMETERS = {
    "input_max", "input_min", "output_max", "output_min", "kp", "damping_ratio", "kp_ori", "nullspace_kp",
    "admittance_mass", "admittance_stiffness", "admittance_damping_ratio", "force_deadband", "force_limit",
    "force_limit_band", "limit_retreat_direction", "max_tracking_error", "force_cutoff_hz",
    "limit_retreat_speed", "contact_speed_limit", "contact_force_threshold", "slow_zone_height",
    "slow_zone_speed", "position_limits", "control_mode", "ft_site", "ft_force_sensor", "ft_torque_sensor",
    "use_admittance", "max_reference_lead",
}
"""The controller's own configuration keys (see :class:`AdmittanceController`)."""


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


def _as_slice(index):
    """A contiguous index list as a ``slice`` (a view, no fancy-indexing copy), else the index array."""
    idx = np.asarray(index)
    if idx.size > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def orientation_error(desired: np.ndarray, current: np.ndarray) -> np.ndarray:
    """robosuite's ``control_utils.orientation_error``, ``0.5 (c1 x d1 + c2 x d2 + c3 x d3)`` over the columns, in
    Python floats (the same operations in the same order as numpy's, so the same bits; a tenth of the cost of
    nine small-array operations, at the simulation rate)."""
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = current.tolist()
    (d00, d01, d02), (d10, d11, d12), (d20, d21, d22) = desired.tolist()
    # Column j of a matrix m is (m0j, m1j, m2j); x of the cross product of columns a, b is a1 b2 - a2 b1.
    ex = ((c10 * d20 - c20 * d10) + (c11 * d21 - c21 * d11)) + (c12 * d22 - c22 * d12)
    ey = ((c20 * d00 - c00 * d20) + (c21 * d01 - c01 * d21)) + (c22 * d02 - c02 * d22)
    ez = ((c00 * d10 - c10 * d00) + (c01 * d11 - c11 * d01)) + (c02 * d12 - c12 * d02)
    return np.array([0.5 * ex, 0.5 * ey, 0.5 * ez])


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
    for key in ("kp", "damping_ratio", "kp_ori", "admittance_mass", "admittance_stiffness",
                "admittance_damping_ratio", "force_limit", "max_tracking_error", "force_cutoff_hz",
                "limit_retreat_speed"):
        if key in config:
            scalar = key in ("force_limit", "max_tracking_error", "force_cutoff_hz", "limit_retreat_speed")
            _positive_vector(key, config[key], 1 if scalar else 3)
    for key in ("force_deadband", "nullspace_kp"):
        if key in config:
            _positive_vector(key, config[key], 1, allow_zero=True)
    for key in ("contact_speed_limit", "slow_zone_speed"):
        if key in config:
            _optional_speed(key, config[key])
    if config.get("max_reference_lead") is not None:
        _bounded("max_reference_lead", config["max_reference_lead"], 0.0, math.inf, "m (None: off)", low_open=True)
    if "contact_force_threshold" in config:
        _bounded("contact_force_threshold", config["contact_force_threshold"], 0.0, math.inf, "N")
    if "slow_zone_height" in config:
        _bounded("slow_zone_height", config["slow_zone_height"], 0.0, math.inf, "m")
    if "force_limit_band" in config:
        _bounded("force_limit_band", config["force_limit_band"], 0.0, 1.0,
                 "(a fraction of force_limit; 1: a hard switch at the limit)", low_open=True)
    direction = config.get("limit_retreat_direction", "normal")
    if direction not in RETREAT_DIRECTIONS:
        raise ValueError(f"limit_retreat_direction={direction!r}; valid values are {list(RETREAT_DIRECTIONS)}")
    for key in ("input_max", "input_min", "output_max", "output_min"):
        if key in config:
            arr = np.array(config[key], dtype=float).reshape(-1)
            if arr.size not in (1, dim) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{key}={config[key]!r} must be 1 or {dim} finite values for control_mode={mode!r}")
    if "output_max" in config and np.any(np.array(config["output_max"], dtype=float) <= 0):
        raise ValueError(f"output_max={config['output_max']!r} must be > 0 (the largest step, m / rad)")
    if config.get("position_limits") is not None:
        lim = np.array(config["position_limits"], dtype=float)
        if lim.shape != (2, 3) or np.any(lim[0] >= lim[1]):
            raise ValueError(f"position_limits={config['position_limits']!r} must be [[xmin,ymin,zmin],[xmax,ymax,zmax]]")


class AdmittanceController(Controller):
    """Admittance control with minimum-jerk set-point smoothing (see the module docstring).

    Args:
        sim, ref_name, joint_indexes, actuator_range, policy_freq, lite_physics, part_name, naming_prefix:
            filled in by robosuite's ``Robot``.
        input_max, input_min: action range (default +-1).
        output_max, output_min: set-point increment at full action, m (rotations: rad), default 0.01.
            In ``"position_yaw"`` mode a single number applies to x, y, z and the yaw step is
            :data:`YAW_OUTPUT_MAX_RAD`; four numbers set all four.
        kp: inner-loop position stiffness per axis, 1/s^2 (operational-space, so N/m per kg of
            end-effector inertia), default 400.
        damping_ratio: inner-loop damping ratio per axis, default 1 (critical).
        kp_ori: inner-loop orientation stiffness per axis, default 300.
        nullspace_kp: posture stiffness of the nullspace term, 1/s^2, default 10.
        admittance_mass: ``M`` per axis, kg, default 2.
        admittance_stiffness: ``K`` per world axis (x, y, z), N/m, or one number for all three, default
            200 (10 mm into a wall ~ 2 N, the paper's ~1 N contact scale). Kept isotropic: a laterally
            5x stiffer ``K`` changed the drift of a 25 N push by < 0.01 mm once the bounce and the
            retreat along the friction were fixed (``benchmarks/force_realism.py``), and the lateral
            compliance is what lets a peg follow a chamfer or a wall.
        admittance_damping_ratio: ``D = 2 zeta sqrt(M K)``, default 4 (overdamped: no lift-off chatter on rigid contact).
        force_deadband: forces below this magnitude (N) are ignored by the admittance law, default 0.3.
        force_limit: above this contact force (N) the reference stops pushing and backs off, default 20.
        force_limit_band: lower edge of the soft limit's band as a fraction of ``force_limit``, in
            (0, 1] (default 0.8): from there up to the limit the advance into the contact is scaled
            down to nothing; 1 is a hard switch at the limit (the behaviour before the band).
        limit_retreat_direction: ``"normal"`` (default: along the tool axis, or across it when the
            force across it is the larger share, i.e. a wall contact) or ``"force"`` (along the measured
            force, friction included).
        limit_retreat_speed: how fast the set-point backs off along the contact normal while the force is
            over the limit, m/s per 100 % of excess (default 0.05): a stiff admittance (``K d`` above the
            limit) settles at the limit instead of above it.
        contact_speed_limit: the reference's speed cap while the low-passed force exceeds
            ``contact_force_threshold``, m/s, >= 0 (default 0.03; 0 or ``None``: off).
        contact_force_threshold: force above which the tool counts as in contact for
            ``contact_speed_limit``, N, >= 0 (default 1).
        slow_zone_height: height of the slow zone above the surface given to :meth:`set_slow_zone`, m,
            >= 0 (default 0.02).
        slow_zone_speed: the reference's speed cap inside the slow zone, m/s, >= 0 (default 0.03; 0 or
            ``None``: off, whatever :meth:`set_slow_zone` is told).
        max_tracking_error: the inner loop's position error is clipped to this norm, m (default
            0.01), which bounds the force it can push with.
        force_cutoff_hz: cut-off of the first-order low-pass on the force the admittance law uses, Hz
            (default 10).
        position_limits: optional [[lo xyz], [hi xyz]] box (world frame, m) for the set-point.
        control_mode: ``"position"`` (3-d action), ``"position_yaw"`` (4-d) or ``"pose"`` (6-d).
        max_reference_lead: anti-windup leash, m, > 0, or ``None`` (default: off, the paper's
            controller): at each policy step, before the action is added, the reference (the
            trajectory's position) is pulled back to at most this far ahead of the tool. Without it a
            blocked tool (a peg pressed into a hole's wall) lets the reference run on at the slow zone's
            3 mm per step up to the set-point box (0.11 m): the F/T reading saturates at ~10 N long
            before, so the policy cannot see the wind-up, and undoing it takes as many steps as it took
            to build. With it the lead, hence the pushing force (~``K * (lead + one step)``), stays
            bounded and visible. See :meth:`set_reference_lead`.
        ft_site, ft_force_sensor, ft_torque_sensor: the F/T sensor; default robosuite's gripper
            ``ft_frame`` / ``force_ee`` / ``torque_ee`` next to ``ref_name``.
        use_admittance: set False for pure minimum-jerk position control (for comparison).
    """

    def __init__(
        self,
        sim,
        ref_name,
        joint_indexes,
        actuator_range,
        input_max=1.0,
        input_min=-1.0,
        output_max=0.01,
        output_min=-0.01,
        kp=400.0,
        damping_ratio=1.0,
        kp_ori=300.0,
        nullspace_kp=10.0,
        admittance_mass=2.0,
        admittance_stiffness=200.0,
        admittance_damping_ratio=4.0,
        force_deadband=0.3,
        force_limit=20.0,
        force_limit_band=0.8,
        limit_retreat_direction="normal",
        limit_retreat_speed=0.05,
        contact_speed_limit=0.03,
        contact_force_threshold=1.0,
        slow_zone_height=0.02,
        slow_zone_speed=0.03,
        max_tracking_error=0.01,
        force_cutoff_hz=10.0,
        position_limits=None,
        control_mode="position",
        ft_site=None,
        ft_force_sensor=None,
        ft_torque_sensor=None,
        use_admittance=True,
        max_reference_lead=None,
        policy_freq=10,
        lite_physics=True,
        **kwargs,
    ):
        validate_config({**kwargs, **{k: v for k, v in locals().items() if k in PARAMETERS}})
        super().__init__(
            sim,
            ref_name=ref_name,
            joint_indexes=joint_indexes,
            actuator_range=actuator_range,
            lite_physics=lite_physics,
            part_name=kwargs.get("part_name", None),
            naming_prefix=kwargs.get("naming_prefix", None),
        )
        self.control_mode = control_mode
        self.control_dim = CONTROL_DIMS[control_mode]
        if control_mode == "position_yaw":
            if np.size(output_max) == 1:
                output_max = [float(np.reshape(output_max, -1)[0])] * 3 + [YAW_OUTPUT_MAX_RAD]
            if np.size(output_min) == 1:
                output_min = [float(np.reshape(output_min, -1)[0])] * 3 + [-YAW_OUTPUT_MAX_RAD]
        self.input_max = self.nums2array(input_max, self.control_dim)
        self.input_min = self.nums2array(input_min, self.control_dim)
        self.output_max = self.nums2array(output_max, self.control_dim)
        self.output_min = self.nums2array(output_min, self.control_dim)
        self.kp = _positive_vector("kp", kp, 3)
        self.kd = 2.0 * np.sqrt(self.kp) * _positive_vector("damping_ratio", damping_ratio, 3)
        self.kp_ori = _positive_vector("kp_ori", kp_ori, 3)
        self.kd_ori = 2.0 * np.sqrt(self.kp_ori)
        self.nullspace_kp = float(nullspace_kp)
        self.adm_mass = _positive_vector("admittance_mass", admittance_mass, 3)
        self.adm_stiffness = _positive_vector("admittance_stiffness", admittance_stiffness, 3)
        self.adm_damping = (
            2.0 * _positive_vector("admittance_damping_ratio", admittance_damping_ratio, 3)
            * np.sqrt(self.adm_mass * self.adm_stiffness)
        )
        self.force_deadband = float(force_deadband)
        self.max_tracking_error = float(max_tracking_error)
        self.force_cutoff_hz = float(force_cutoff_hz)
        self.force_limit = float(force_limit)
        self.force_limit_band = float(force_limit_band)
        self.limit_retreat_direction = limit_retreat_direction
        self.limit_retreat_speed = float(limit_retreat_speed)
        self.contact_speed_limit = _optional_speed("contact_speed_limit", contact_speed_limit)
        self.contact_force_threshold = float(contact_force_threshold)
        self.slow_zone_height = float(slow_zone_height)
        self.slow_zone_speed = _optional_speed("slow_zone_speed", slow_zone_speed)
        self.slow_zone_top = None
        """World height (m) below which the slow zone's speed cap applies, or ``None`` (see :meth:`set_slow_zone`)."""
        self._slow_zone_cap = 0.0
        self.use_admittance = bool(use_admittance)
        self.max_reference_lead = None if max_reference_lead is None else float(max_reference_lead)
        """Anti-windup leash (m) or ``None`` (see :meth:`set_reference_lead`)."""
        self.position_limits = None if position_limits is None else np.array(position_limits, dtype=float)
        self.control_freq = policy_freq
        n_ticks = max(1, int(round((1.0 / policy_freq) / self.model_timestep)))
        self.trajectory = MinJerkTrajectory(3, n_ticks * self.model_timestep, n_ticks)

        prefix = ref_name[: -len("grip_site")] if ref_name.endswith("grip_site") else ""
        self.wrench_estimator = WrenchEstimator(
            sim.model._model,
            sim.data._data,
            ft_site or f"{prefix}ft_frame",
            ft_force_sensor or f"{prefix}force_ee",
            ft_torque_sensor or f"{prefix}torque_ee",
        )
        self.wrench_source: Callable[[], np.ndarray] | None = None
        """Optional callable returning the compensated wrench (sensor frame); lets an env share its estimate."""

        self.goal_pos = None
        self.goal_ori = None
        self.offset_pos = np.zeros(3)
        self.offset_vel = np.zeros(3)
        self.last_force_world = np.zeros(3)
        self.limit_normal = np.zeros(3)
        """Unit contact normal (world, pointing from the contact into the tool) while :attr:`limited`."""
        self.limited = False
        """Whether the low-passed force is inside the soft limit's band or over the limit."""
        self.limit_hold = 0.0
        """Share (0-1) of the advance into the contact that the soft limit cancels this tick."""
        self._over_limit = False
        self.speed_capped = False
        """Whether the last tick's reference advance was cut by a speed limit."""
        self.reset_goal()

    # ------------------------------------------------------------------ goals
    def _base_rotation(self) -> np.ndarray:
        return np.eye(3) if self.origin_ori is None else np.asarray(self.origin_ori)

    def _clip_to_limits(self, pos: np.ndarray) -> np.ndarray:
        if self.position_limits is None:
            return pos
        return np.clip(pos, self.position_limits[0], self.position_limits[1])

    def set_position_limits(self, low: np.ndarray | None, high: np.ndarray | None = None) -> None:
        """Box (world frame, m) the set-point is clipped to; ``None`` removes it."""
        self.position_limits = None if low is None else np.array([low, high], dtype=float)

    def set_slow_zone(self, surface_z: float | None, height_m: float | None = None,
                      speed_m_s: float | None = None) -> None:
        """Slow the reference down near a fixture surface the tool may touch (an approach zone).

        While the reference site (``ref_name``; in this task the nominal peg tip), or the reference's
        set-point trajectory, is lower than ``surface_z + height_m`` (world frame), its speed is capped
        at ``speed_m_s``; that includes everything below the surface (e.g. inside a hole in it). Call it
        after every reset (e.g. where ``set_position_limits`` is called): robosuite's ``Robot.reset``
        builds new part controllers, which start without a zone.

        Args:
            surface_z: world height of the highest surface the tool can reach, m; ``None`` removes the zone.
            height_m: zone height above the surface, m, >= 0 (default: ``slow_zone_height``).
            speed_m_s: cap inside the zone, m/s, >= 0 (default: ``slow_zone_speed``; 0 or ``None``
                config: no cap).

        Raises:
            ValueError: non-finite ``surface_z``, or a negative or non-finite height or speed.
        """
        if surface_z is None:
            self.slow_zone_top = None
            return
        try:
            z = float(surface_z)
        except (TypeError, ValueError):
            z = math.nan
        if not math.isfinite(z):
            raise ValueError(f"surface_z={surface_z!r} must be a finite world height, m (or None: no zone)")
        height = self.slow_zone_height if height_m is None else _bounded("height_m", height_m, 0.0, math.inf, "m")
        speed = self.slow_zone_speed if speed_m_s is None else _optional_speed("speed_m_s", speed_m_s)
        self.slow_zone_top = z + height
        self._slow_zone_cap = speed

    def set_reference_lead(self, lead_m: float | None) -> None:
        """Set the anti-windup leash (``max_reference_lead``, m > 0; ``None`` turns it off). Call it after
        every reset: robosuite's ``Robot.reset`` builds new part controllers, which start from the config."""
        if lead_m is not None:
            lead_m = _bounded("lead_m", lead_m, 0.0, math.inf, "m (None: off)", low_open=True)
        self.max_reference_lead = lead_m

    def set_goal(self, action: np.ndarray) -> None:
        """Move the set-point by the scaled ``action`` (base frame) and start a minimum-jerk segment (a
        constant-speed ramp when a speed limit applies)."""
        self.update()
        if self.max_reference_lead is not None:
            # Anti-windup: a reference further ahead of the tool than the leash is pulled back to it
            # (the set-point with it) before the increment is added.
            lead = self.trajectory.pos - self.ref_pos
            length = _norm(lead)
            if length > self.max_reference_lead:
                shift = lead * (self.max_reference_lead / length - 1.0)
                self.goal_pos = self.goal_pos + shift
                self.trajectory.shift(shift)
        delta = self.scale_action(np.asarray(action, dtype=float))
        rot = self._base_rotation()
        dpos = rot @ delta[:3]
        if self.control_mode == "pose":
            drot = Rotation.from_rotvec(rot @ delta[3:6]).as_matrix()
            self.goal_ori = drot @ self.goal_ori
        elif self.control_mode == "position_yaw":
            # A turn about the base's z axis (world z for a level base), applied on the world side of
            # the held orientation: roll and pitch stay as they are.
            drot = Rotation.from_rotvec(rot @ np.array([0.0, 0.0, delta[3]])).as_matrix()
            self.goal_ori = drot @ self.goal_ori
        if self.limited:
            # Over the force limit: drop the part of the increment that pushes into the contact.
            n = self.limit_normal
            dpos = dpos - self.limit_hold * min(0.0, float(dpos @ n)) * n
        cap = self._speed_cap(_norm(self.filtered_force), self.trajectory.pos)
        if cap < math.inf:
            # Under a speed limit: at most one step's travel at the cap, at constant speed, so that
            # full actions give one steady motion instead of a stop at every policy step.
            start = self.trajectory.pos
            self.goal_pos = self._clip_to_limits(self.goal_pos + dpos)
            lead = self.goal_pos - start
            reach = cap * self.trajectory.duration
            length = _norm(lead)
            if length > reach:
                self.goal_pos = start + lead * (reach / length)
            self.trajectory.set_ramp(self.goal_pos)
        else:
            self.goal_pos = self._clip_to_limits(self.goal_pos + dpos)
            self.trajectory.set_goal(self.goal_pos)

    def set_orientation_goal(self, rot: np.ndarray) -> None:
        """Hold this orientation (3x3, world frame) from now on."""
        self.goal_ori = np.array(rot, dtype=float)

    def reset_goal(self) -> None:
        """Hold the current pose: set-point, reference and admittance state at rest where the tool is."""
        self.update(force=True)
        self.goal_pos = np.array(self.ref_pos)
        self.goal_ori = np.array(self.ref_ori_mat)
        self.trajectory.reset(self.goal_pos)
        self.offset_pos[:] = 0.0
        self.offset_vel[:] = 0.0
        self.last_force_world[:] = 0.0
        self.filtered_force = np.zeros(3)
        self.limited = False
        self.limit_hold = 0.0
        self._over_limit = False
        self.speed_capped = False

    def update_initial_joints(self, initial_joints):
        super().update_initial_joints(initial_joints)
        self.reset_goal()

    # ------------------------------------------------------------------ state
    def update(self, force: bool = False) -> None:
        """Same state as robosuite's ``Controller.update`` (pose, velocity, Jacobians, joint state, mass
        matrix), computed with one ``mj_jacSite`` and cached ids and buffers.

        The stock version looks every site up by name and computes the site Jacobian three times; it
        runs at the simulation rate and was the largest single cost of a step. Only the single
        reference site case is specialised; anything else uses the stock code.
        """
        if not (self.new_update or force):
            return
        if not isinstance(self.ref_name, str):
            return super().update(force)
        if not (self.lite_physics and not force):
            self.sim.forward()
        m, d = self.sim.model._model, self.sim.data._data
        cache = getattr(self, "_update_cache", None)
        if cache is None or cache[0] is not d:
            nv = m.nv
            sel, qpos_sel = _as_slice(self.qvel_index), _as_slice(self.qpos_index)
            cache = (d, self.sim.model.site_name2id(self.ref_name), np.zeros((3, nv)), np.zeros((3, nv)),
                     np.zeros((nv, nv)), sel, qpos_sel)
            self._update_cache = cache
        _, sid, jacp, jacr, full_m, sel, qpos_idx = cache
        mujoco.mj_jacSite(m, d, jacp, jacr, sid)
        self.ref_pos[:] = d.site_xpos[sid]
        self.ref_ori_mat[:, :] = d.site_xmat[sid].reshape(3, 3)
        self.ref_pos_vel[:] = jacp @ d.qvel
        self.ref_ori_vel[:] = jacr @ d.qvel
        self.J_pos[:, :] = jacp[:, sel]
        self.J_ori[:, :] = jacr[:, sel]
        self.J_full[:3] = self.J_pos
        self.J_full[3:] = self.J_ori
        self.joint_pos = d.qpos[qpos_idx].copy() if isinstance(qpos_idx, slice) else d.qpos[qpos_idx]
        self.joint_vel = np.array(d.qvel[sel])
        mujoco.mj_fullM(m, full_m, d.qM)
        self.mass_matrix = full_m[sel, sel].copy() if isinstance(sel, slice) else full_m[np.ix_(sel, sel)]
        self.new_update = False

    # ------------------------------------------------------------------ control
    def external_force_world(self) -> np.ndarray:
        """Compensated force (N) the environment exerts on the tool, world frame."""
        wrench = self.wrench_source() if self.wrench_source is not None else self.wrench_estimator.wrench()
        rot = self.sim.data.site_xmat[self.wrench_estimator.site_id].reshape(3, 3)
        return rot @ wrench[:3]

    def contact_normal(self, force: np.ndarray) -> np.ndarray:
        """Unit contact normal (world, from the contact into the tool) estimated from ``force`` (world, N).

        ``"normal"``: the force is split into its share along the tool axis (the F/T sensor's z) and
        across it; the larger share is the normal (a face contact pushes along the axis, a wall across
        it), the smaller one is taken for friction, which Coulomb bounds below the normal force for a
        friction coefficient below 1. ``"force"``: the measured force's direction, friction included.
        """
        magnitude = _norm(force)
        if magnitude <= 0.0:
            return np.zeros(3)
        if self.limit_retreat_direction == "force":
            return force / magnitude
        axis = self.sim.data.site_xmat[self.wrench_estimator.site_id].reshape(3, 3)[:, 2]
        axial = float(force @ axis)
        across = force - axial * axis
        across_norm = _norm(across)
        if abs(axial) >= across_norm:
            return math.copysign(1.0, axial) * axis
        return across / across_norm

    def _speed_cap(self, magnitude: float, x_prev: np.ndarray) -> float:
        """The reference's speed cap this tick, m/s (``inf``: none applies)."""
        cap = math.inf
        if self.contact_speed_limit > 0.0 and magnitude > self.contact_force_threshold:
            cap = self.contact_speed_limit
        if (self.slow_zone_top is not None and self._slow_zone_cap > 0.0
                and min(float(x_prev[2]), float(self.ref_pos[2])) < self.slow_zone_top):
            cap = min(cap, self._slow_zone_cap)
        return cap

    def run_controller(self) -> np.ndarray:
        """Torques for one inner tick (see the module docstring)."""
        self.update()
        dt = self.model_timestep
        force = self.external_force_world()
        # First-order low-pass of the measured force: contact onsets in a rigid simulation are 2 ms
        # impulses of hundreds of N that would otherwise kick the reference (and trip the limit).
        alpha = dt / (dt + 1.0 / (2.0 * np.pi * self.force_cutoff_hz))
        self.filtered_force += alpha * (force - self.filtered_force)
        force = self.filtered_force
        self.last_force_world = force.copy()
        magnitude = _norm(force)
        # Soft limit: across the band [force_limit_band, 1] x force_limit the advance into the contact is
        # scaled from full down to none (``hold`` 0 -> 1); a hard switch at the limit (band 1) toggled
        # every 2 ms tick, and a switch with hysteresis still cycled once per policy step.
        band_lo = self.force_limit * self.force_limit_band
        self.limited = magnitude > band_lo
        if magnitude >= self.force_limit:
            hold = 1.0
        elif self.limited:
            hold = (magnitude - band_lo) / (self.force_limit - band_lo)
        else:
            hold = 0.0
        self.limit_hold = hold
        crossing = magnitude > self.force_limit and not self._over_limit
        self._over_limit = magnitude > self.force_limit
        if self.limited:
            n = self.limit_normal = self.contact_normal(force)
        if crossing:
            # Crossing the limit: pull the set-point back to the reference along the contact normal.
            excess = float((self.goal_pos - self.trajectory.pos) @ n)
            if excess < 0:
                self.goal_pos = self.goal_pos - excess * n
                self.trajectory.set_goal(self.goal_pos)
        x_prev = self.trajectory.pos
        x_d, v_d, a_d = self.trajectory.next()
        cap = self._speed_cap(magnitude, x_prev)
        self.speed_capped = False
        if cap < math.inf:
            # Speed limit: cut this tick's advance to cap * dt and drop the rest of it from the segment
            # (and the set-point), so nothing queues up behind the limit.
            advance = x_d - x_prev
            length = _norm(advance)
            if length > cap * dt:
                excess = advance * (1.0 - cap * dt / length)
                self.goal_pos = self.goal_pos - excess
                self.trajectory.shift(-excess)
                x_d = x_d - excess
                speed = _norm(v_d)
                if speed > cap:
                    v_d = v_d * (cap / speed)
                a_d = np.zeros(3)
                self.speed_capped = True
        if self.limited:
            # Over the limit the reference stops pushing: cancel this tick's advance into the contact
            # and back off along the normal, faster the larger the excess (a stiff K would otherwise
            # hold K d above the limit). Inside the band (below the limit) only the share ``hold`` of
            # the advance is cancelled.
            advance = float((x_d - x_prev) @ n)
            excess = max(0.0, magnitude - self.force_limit) / self.force_limit
            shift = (hold * max(0.0, -advance) + min(excess, 2.0) * self.limit_retreat_speed * dt) * n
            # Inside the set-point box: a retreat that left it would be clipped back (towards the
            # contact, possibly) by the next set_goal.
            shift = self._clip_to_limits(self.goal_pos + shift) - self.goal_pos
            self.goal_pos = self.goal_pos + shift
            self.trajectory.shift(shift)
            x_d = x_d + shift
            # No feed-forward into the contact either (velocity and acceleration).
            v_d = v_d - hold * min(0.0, float(v_d @ n)) * n
            a_d = a_d - hold * min(0.0, float(a_d @ n)) * n

        if self.use_admittance:
            f = force * max(0.0, 1.0 - self.force_deadband / magnitude) if magnitude > 0 else force
            acc_c = (f - self.adm_damping * self.offset_vel - self.adm_stiffness * self.offset_pos) / self.adm_mass
            self.offset_vel += acc_c * dt
            self.offset_pos += self.offset_vel * dt
        else:
            acc_c = np.zeros(3)
        x_r = x_d + self.offset_pos
        v_r = v_d + self.offset_vel
        a_r = a_d + acc_c

        # Bounding the tracking error bounds the force the inner loop can push with (about
        # lambda * kp * max_tracking_error), so a jammed peg cannot wind the arm up.
        err = x_r - self.ref_pos
        norm = _norm(err)
        if norm > self.max_tracking_error:
            err *= self.max_tracking_error / norm
        acc_pos = a_r + self.kp * err + self.kd * (v_r - self.ref_pos_vel)
        ori_err = orientation_error(self.goal_ori, self.ref_ori_mat)
        acc_ori = self.kp_ori * ori_err - self.kd_ori * self.ref_ori_vel

        _, lambda_pos, lambda_ori, nullspace = opspace_matrices(self.mass_matrix, self.J_full, self.J_pos, self.J_ori)
        wrench = np.concatenate([lambda_pos @ acc_pos, lambda_ori @ acc_ori])
        torques = self.J_full.T @ wrench + self.torque_compensation
        torques += nullspace_torques(
            self.mass_matrix, nullspace, self.initial_joint, self.joint_pos, self.joint_vel, self.nullspace_kp
        )
        self.torques = self.clip_torques(torques)
        super().run_controller()
        return self.torques

    @property
    def torque_compensation(self) -> np.ndarray:
        """Gravity and Coriolis compensation (robosuite's ``qfrc_bias[qvel_index]``), read through the
        cached joint slice of :meth:`update`."""
        cache = getattr(self, "_update_cache", None)
        if cache is None or cache[0] is not self.sim.data._data:
            return super().torque_compensation
        return cache[0].qfrc_bias[cache[5]]

    def clip_torques(self, torques: np.ndarray) -> np.ndarray:
        """robosuite's ``np.clip`` to the actuator limits, as ``minimum(maximum(.))`` (the same values, NaN
        included; np.clip's dispatch costs a few microseconds a tick)."""
        return np.minimum(np.maximum(torques, self.actuator_min), self.actuator_max)

    @property
    def name(self) -> str:
        return PART_TYPE
