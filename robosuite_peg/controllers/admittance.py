"""Admittance arm part controller with a minimum-jerk trajectory generator (paper Section 2.3.3).

Per policy step the controller receives a displacement of the set-point (the action, scaled by
``output_max``), in the robot base frame. Per inner tick (one MuJoCo step):

1. **Trajectory generator** (:class:`~robosuite_peg.controllers.trajectory.MinJerkTrajectory`):
   the reference ``x_d`` moves from where it is to the new set-point along a quintic minimum-jerk
   segment that lands on it, at rest, exactly at the end of the policy step.
2. **Admittance law**, per axis: ``M xc'' + D xc' + K xc = F_ext`` where ``F_ext`` is the
   gravity/inertia-compensated force the environment exerts on the tool (world frame), after a
   dead-band of ``force_deadband`` N. ``xc`` is a compliant offset added to the reference, so in
   contact the tool yields until ``K xc`` balances the contact force: pressing ``delta`` into a rigid
   surface settles at ``F ~ K delta`` (less the small share taken by the finite inner-loop stiffness).
   Above ``force_limit`` N (on the low-passed force) the reference stops pushing: the trajectory's
   advance into the contact is cancelled tick by tick, the set-point backs off along the force at a
   rate proportional to the excess (``limit_retreat_speed``), and new increments into the contact are
   dropped, so even a stiff ``K`` settles at the limit.
3. **Inner loop**: operational-space control (Khatib 1987) of the reference site towards
   ``x_d + xc`` with feed-forward acceleration, with the orientation held at the goal orientation,
   gravity compensation and a nullspace posture term. Operational space (rather than joint space)
   because the admittance offset and the contact force live in Cartesian space, and because the
   inertia-decoupled loop tracks a 10 mm step within 1 mm at the end of the 0.1 s policy step.

The action selector (``control_mode``) picks position control (3-d action, the paper's case) or
pose control (6-d action: position and a rotation-vector increment of the held orientation).
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
from robosuite.controllers.parts.controller import Controller
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices
from scipy.spatial.transform import Rotation

from robosuite_peg.controllers.trajectory import MinJerkTrajectory
from robosuite_peg.sensors import WrenchEstimator, _cross

PART_TYPE = "ADMITTANCE_POSITION"
"""Part-controller type name, as used in the ``"type"`` field of an arm's JSON config."""

CONTROL_MODES = ("position", "pose")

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
    "max_tracking_error", "force_cutoff_hz", "limit_retreat_speed", "position_limits", "control_mode", "ft_site", "ft_force_sensor", "ft_torque_sensor", "use_admittance",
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


def orientation_error(desired: np.ndarray, current: np.ndarray) -> np.ndarray:
    """robosuite's ``control_utils.orientation_error`` (same formula) without np.cross's overhead."""
    return 0.5 * (
        _cross(current[:, 0], desired[:, 0]) + _cross(current[:, 1], desired[:, 1]) + _cross(current[:, 2], desired[:, 2])
    )


def validate_config(config: dict) -> None:
    """Raise ``ValueError`` naming the key for unknown keys, non-positive gains or bad dimensions."""
    unknown = set(config) - PARAMETERS - _ROBOSUITE_KEYS
    if unknown:
        raise ValueError(f"unknown admittance controller key(s) {sorted(unknown)}; valid keys are {sorted(PARAMETERS)}")
    mode = config.get("control_mode", "position")
    if mode not in CONTROL_MODES:
        raise ValueError(f"control_mode={mode!r}; valid modes are {list(CONTROL_MODES)}")
    dim = 3 if mode == "position" else 6
    for key in ("kp", "damping_ratio", "kp_ori", "admittance_mass", "admittance_stiffness",
                "admittance_damping_ratio", "force_limit", "max_tracking_error", "force_cutoff_hz",
                "limit_retreat_speed"):
        if key in config:
            scalar = key in ("force_limit", "max_tracking_error", "force_cutoff_hz", "limit_retreat_speed")
            _positive_vector(key, config[key], 1 if scalar else 3)
    for key in ("force_deadband", "nullspace_kp"):
        if key in config:
            _positive_vector(key, config[key], 1, allow_zero=True)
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
        output_max, output_min: set-point increment at full action, m (pose mode: then rad), default 0.01.
        kp: inner-loop position stiffness per axis, 1/s^2 (operational-space, so N/m per kg of
            end-effector inertia), default 400.
        damping_ratio: inner-loop damping ratio per axis, default 1 (critical).
        kp_ori: inner-loop orientation stiffness per axis, default 300.
        nullspace_kp: posture stiffness of the nullspace term, 1/s^2, default 10.
        admittance_mass: ``M`` per axis, kg, default 2.
        admittance_stiffness: ``K`` per axis, N/m, default 200 (10 mm into a wall ~ 2 N, the paper's
            ~1 N contact scale).
        admittance_damping_ratio: ``D = 2 zeta sqrt(M K)``, default 4 (overdamped: no lift-off chatter on rigid contact).
        force_deadband: forces below this magnitude (N) are ignored by the admittance law, default 0.3.
        force_limit: above this contact force (N) the reference stops pushing and backs off, default 20.
        limit_retreat_speed: how fast the set-point backs off along the force while the force is over
            the limit, m/s per 100 % of excess (default 0.05): a stiff admittance (``K d`` above the
            limit) settles at the limit instead of above it.
        max_tracking_error: the inner loop's position error is clipped to this norm, m (default
            0.01), which bounds the force it can push with.
        force_cutoff_hz: cut-off of the first-order low-pass on the force the admittance law uses, Hz
            (default 10).
        position_limits: optional [[lo xyz], [hi xyz]] box (world frame, m) for the set-point.
        control_mode: ``"position"`` (3-d action) or ``"pose"`` (6-d action).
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
        limit_retreat_speed=0.05,
        max_tracking_error=0.01,
        force_cutoff_hz=10.0,
        position_limits=None,
        control_mode="position",
        ft_site=None,
        ft_force_sensor=None,
        ft_torque_sensor=None,
        use_admittance=True,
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
        self.control_dim = 3 if control_mode == "position" else 6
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
        self.limit_retreat_speed = float(limit_retreat_speed)
        self.use_admittance = bool(use_admittance)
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
        self.limited = False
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

    def set_goal(self, action: np.ndarray) -> None:
        """Move the set-point by the scaled ``action`` (base frame) and start a minimum-jerk segment."""
        self.update()
        delta = self.scale_action(np.asarray(action, dtype=float))
        rot = self._base_rotation()
        dpos = rot @ delta[:3]
        if self.control_mode == "pose":
            drot = Rotation.from_rotvec(rot @ delta[3:6]).as_matrix()
            self.goal_ori = drot @ self.goal_ori
        if self.limited:
            # Over the force limit: drop the part of the increment that pushes into the contact.
            n = self.last_force_world / max(np.linalg.norm(self.last_force_world), 1e-9)
            dpos = dpos - min(0.0, float(dpos @ n)) * n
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
            idx = np.asarray(self.qvel_index)
            contiguous = idx.size > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size))
            sel = slice(int(idx[0]), int(idx[0]) + idx.size) if contiguous else idx
            cache = (d, self.sim.model.site_name2id(self.ref_name), np.zeros((3, nv)), np.zeros((3, nv)),
                     np.zeros((nv, nv)), sel, np.asarray(self.qpos_index))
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
        self.joint_pos = d.qpos[qpos_idx]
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
        magnitude = float(np.linalg.norm(force))
        was_limited, self.limited = self.limited, magnitude > self.force_limit
        if self.limited and not was_limited:
            # Crossing the limit: pull the set-point back to the reference along the contact normal.
            n = force / magnitude
            excess = float((self.goal_pos - self.trajectory.pos) @ n)
            if excess < 0:
                self.goal_pos = self.goal_pos - excess * n
                self.trajectory.set_goal(self.goal_pos)
        x_prev = self.trajectory.pos
        x_d, v_d, a_d = self.trajectory.next()
        if self.limited:
            # Over the limit the reference stops pushing: cancel this tick's advance into the contact
            # and back off along the force, faster the larger the excess (a stiff K would otherwise
            # hold K d above the limit).
            n = force / magnitude
            advance = float((x_d - x_prev) @ n)
            excess = (magnitude - self.force_limit) / self.force_limit
            shift = (max(0.0, -advance) + min(excess, 2.0) * self.limit_retreat_speed * dt) * n
            # Inside the set-point box: a retreat that left it would be clipped back (towards the
            # contact, possibly) by the next set_goal.
            shift = self._clip_to_limits(self.goal_pos + shift) - self.goal_pos
            self.goal_pos = self.goal_pos + shift
            self.trajectory.shift(shift)
            x_d = x_d + shift
            # No feed-forward into the contact either (velocity and acceleration).
            v_d = v_d - min(0.0, float(v_d @ n)) * n
            a_d = a_d - min(0.0, float(a_d @ n)) * n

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
        norm = float(np.linalg.norm(err))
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
    def reference_pos(self) -> np.ndarray:
        """Current compliant reference ``x_d + xc`` (world frame, m)."""
        return self.trajectory.pos + self.offset_pos

    @property
    def name(self) -> str:
        return PART_TYPE
