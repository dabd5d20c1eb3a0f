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
   dropped, not queued. Why: the impact force grows with the approach speed (about 870 N per m/s here:
   a full-action descent, 0.19 m/s at the min-jerk peak, peaked at 200-600 N) and no controller at
   the simulation rate can brake after the touch (:func:`~.admittance_law.speed_cap_excess`).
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
   about it (measured in :func:`~.admittance_law.limit_hold`, ``benchmarks/force_realism.py
   --ablation``). The contact normal is the tool axis or the direction across it, whichever carries
   the larger share of the force (the other share is taken for friction;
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

The per-tick math, with why each term is there, is in :mod:`~robosuite_peg.controllers.admittance_law`;
every parameter's default, unit and valid range in :mod:`~robosuite_peg.controllers.parameters`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np
from robosuite.controllers.parts.controller import Controller
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices
from scipy.spatial.transform import Rotation

from robosuite_peg.controllers import admittance_law as law
from robosuite_peg.controllers.admittance_law import orientation_error
from robosuite_peg.controllers.parameters import (
    CONTROL_DIMS,
    CONTROL_MODES,
    LEGACY_OVERRIDES,
    PARAMETER_TABLE,
    PARAMETERS,
    RETREAT_DIRECTIONS,
    YAW_OUTPUT_MAX_RAD,
    _bounded,
    _optional_speed,
    _positive_vector,
    args_doc,
    init_signature,
    resolve,
    validate_config,
)
from robosuite_peg.controllers.trajectory import MinJerkTrajectory
from robosuite_peg.sensors import WrenchEstimator, _norm

__all__ = [
    "CONTROL_DIMS",
    "CONTROL_MODES",
    "LEGACY_OVERRIDES",
    "PARAMETERS",
    "PARAMETER_TABLE",
    "PART_TYPE",
    "RETREAT_DIRECTIONS",
    "YAW_OUTPUT_MAX_RAD",
    "AdmittanceController",
    "orientation_error",
    "validate_config",
]  # the table's names are re-exported from parameters.py, orientation_error from admittance_law.py

PART_TYPE = "ADMITTANCE_POSITION"
"""Part-controller type name, as used in the ``"type"`` field of an arm's JSON config."""


def _as_slice(index):
    """A contiguous index list as a ``slice`` (a view, no fancy-indexing copy), else the index array."""
    idx = np.asarray(index)
    if idx.size > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class AdmittanceController(Controller):
    """Admittance control with minimum-jerk set-point smoothing (see the module docstring).

    Every configuration key, its default, unit and valid range is in
    :data:`~robosuite_peg.controllers.parameters.PARAMETER_TABLE` (listed below); a key the config leaves
    out takes the table's default.

    Args:
        sim, ref_name, joint_indexes, actuator_range, policy_freq, lite_physics, part_name, naming_prefix:
            filled in by robosuite's ``Robot``.
{ARGS}
    """

    def __init__(self, sim, ref_name, joint_indexes, actuator_range, policy_freq=10, lite_physics=True, **config):
        p = resolve(config)
        super().__init__(
            sim,
            ref_name=ref_name,
            joint_indexes=joint_indexes,
            actuator_range=actuator_range,
            lite_physics=lite_physics,
            part_name=config.get("part_name", None),
            naming_prefix=config.get("naming_prefix", None),
        )
        self._init_action_space(p)
        self._init_gains(p)
        self._init_contact_handling(p)
        self.position_limits = None if p["position_limits"] is None else np.array(p["position_limits"], dtype=float)
        self.control_freq = policy_freq
        n_ticks = max(1, int(round((1.0 / policy_freq) / self.model_timestep)))
        self.trajectory = MinJerkTrajectory(3, n_ticks * self.model_timestep, n_ticks)
        self._init_sensor(p, ref_name)
        self._init_state()
        self.reset_goal()

    def _init_action_space(self, p: dict) -> None:
        """The action selector (``control_mode``) and the action's scaling to set-point increments."""
        self.control_mode = p["control_mode"]
        self.control_dim = CONTROL_DIMS[self.control_mode]
        output_max, output_min = p["output_max"], p["output_min"]
        if self.control_mode == "position_yaw":
            if np.size(output_max) == 1:
                output_max = [float(np.reshape(output_max, -1)[0])] * 3 + [YAW_OUTPUT_MAX_RAD]
            if np.size(output_min) == 1:
                output_min = [float(np.reshape(output_min, -1)[0])] * 3 + [-YAW_OUTPUT_MAX_RAD]
        self.input_max = self.nums2array(p["input_max"], self.control_dim)
        self.input_min = self.nums2array(p["input_min"], self.control_dim)
        self.output_max = self.nums2array(output_max, self.control_dim)
        self.output_min = self.nums2array(output_min, self.control_dim)

    def _init_gains(self, p: dict) -> None:
        """Inner-loop gains and the admittance law's ``M``, ``D``, ``K``."""
        self.kp = _positive_vector("kp", p["kp"], 3)
        self.kd = 2.0 * np.sqrt(self.kp) * _positive_vector("damping_ratio", p["damping_ratio"], 3)
        self.kp_ori = _positive_vector("kp_ori", p["kp_ori"], 3)
        self.kd_ori = 2.0 * np.sqrt(self.kp_ori)
        self.nullspace_kp = float(p["nullspace_kp"])
        self.adm_mass = _positive_vector("admittance_mass", p["admittance_mass"], 3)
        self.adm_stiffness = _positive_vector("admittance_stiffness", p["admittance_stiffness"], 3)
        self.adm_damping = (
            2.0 * _positive_vector("admittance_damping_ratio", p["admittance_damping_ratio"], 3)
            * np.sqrt(self.adm_mass * self.adm_stiffness)
        )
        self.force_deadband = float(p["force_deadband"])
        self.max_tracking_error = float(p["max_tracking_error"])
        self.force_cutoff_hz = float(p["force_cutoff_hz"])
        self.use_admittance = bool(p["use_admittance"])

    def _init_contact_handling(self, p: dict) -> None:
        """The soft force limit, the speed limits and the anti-windup leash."""
        self.force_limit = float(p["force_limit"])
        self.force_limit_band = float(p["force_limit_band"])
        self.limit_retreat_direction = p["limit_retreat_direction"]
        self.limit_retreat_speed = float(p["limit_retreat_speed"])
        self.contact_speed_limit = _optional_speed("contact_speed_limit", p["contact_speed_limit"])
        self.contact_force_threshold = float(p["contact_force_threshold"])
        self.slow_zone_height = float(p["slow_zone_height"])
        self.slow_zone_speed = _optional_speed("slow_zone_speed", p["slow_zone_speed"])
        self.slow_zone_top = None
        """World height (m) below which the slow zone's speed cap applies, or ``None`` (see :meth:`set_slow_zone`)."""
        self._slow_zone_cap = 0.0
        lead = p["max_reference_lead"]
        self.max_reference_lead = None if lead is None else float(lead)
        """Anti-windup leash (m) or ``None`` (see :meth:`set_reference_lead`)."""

    def _init_sensor(self, p: dict, ref_name: str) -> None:
        """The F/T sensor's wrench estimator (robosuite's gripper sensors next to ``ref_name`` by default)."""
        prefix = ref_name[: -len("grip_site")] if ref_name.endswith("grip_site") else ""
        self.wrench_estimator = WrenchEstimator(
            self.sim.model._model,
            self.sim.data._data,
            p["ft_site"] or f"{prefix}ft_frame",
            p["ft_force_sensor"] or f"{prefix}force_ee",
            p["ft_torque_sensor"] or f"{prefix}torque_ee",
        )
        self.wrench_source: Callable[[], np.ndarray] | None = None
        """Optional callable returning the compensated wrench (sensor frame); lets an env share its estimate."""

    def _init_state(self) -> None:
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
            dpos = law.without_push(dpos, self.limit_normal, self.limit_hold)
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
        """Unit contact normal (world, from the contact into the tool) estimated from ``force`` (world, N):
        ``"normal"``: the tool axis (the F/T sensor's z) or the direction across it, whichever carries the
        larger share of the force (the other is taken for friction); ``"force"``: the force's direction,
        friction included (:func:`~robosuite_peg.controllers.admittance_law.contact_normal`)."""
        if self.limit_retreat_direction == "force":
            return law.contact_normal(force, None)
        return law.contact_normal(force, self.sim.data.site_xmat[self.wrench_estimator.site_id].reshape(3, 3)[:, 2])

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
        """Torques for one inner tick (one MuJoCo step), in the steps of the module docstring:

        1. low-pass the measured contact force (:meth:`_filtered_force`);
        2. update the soft force limit from it (:meth:`_update_force_limit`);
        3. advance the minimum-jerk reference ``x_d`` one tick, under the speed caps (:meth:`_next_reference`);
        4. stop the reference pushing into the contact where the limit applies (:meth:`_apply_force_limit`);
        5. integrate the admittance law and add its compliant offset ``xc`` (:meth:`_admittance_offset`);
        6. operational-space torques towards ``x_d + xc`` (:meth:`_inner_loop_torques`).
        """
        self.update()
        dt = self.model_timestep
        force, magnitude = self._filtered_force(dt)
        hold, normal = self._update_force_limit(force, magnitude)
        x_prev, x_d, v_d, a_d = self._next_reference(magnitude, dt)
        if self.limited:
            x_d, v_d, a_d = self._apply_force_limit(x_prev, x_d, v_d, a_d, magnitude, hold, normal, dt)
        acc_c = self._admittance_offset(force, magnitude, dt)
        # The reference the inner loop tracks: the trajectory's x_d bent by the compliant offset xc (position,
        # velocity and acceleration alike, so the offset's motion is fed forward too).
        x_r = x_d + self.offset_pos
        v_r = v_d + self.offset_vel
        a_r = a_d + acc_c
        self.torques = self.clip_torques(self._inner_loop_torques(x_r, v_r, a_r))
        # Always run the superclass call for its cleanups at the end (robosuite's OSC does the same).
        super().run_controller()
        return self.torques

    def _filtered_force(self, dt: float) -> tuple[np.ndarray, float]:
        """Step 1: the low-passed contact force (world, N, the array :attr:`filtered_force` itself) and its
        magnitude; :attr:`last_force_world` keeps a copy."""
        force = self.external_force_world()
        # First-order low-pass of the measured force: contact onsets in a rigid simulation are 2 ms
        # impulses of hundreds of N that would otherwise kick the reference (and trip the limit).
        alpha = law.lowpass_gain(dt, self.force_cutoff_hz)
        self.filtered_force += alpha * (force - self.filtered_force)
        force = self.filtered_force
        self.last_force_world = force.copy()
        return force, _norm(force)

    def _update_force_limit(self, force: np.ndarray, magnitude: float) -> tuple[float, np.ndarray | None]:
        """Step 2: the soft limit's state from the low-passed force: :attr:`limited`, :attr:`limit_hold` (the
        share of the advance into the contact to cancel) and :attr:`limit_normal`; returns ``(hold, normal)``
        (``normal`` ``None`` unless limited). Crossing the limit pulls the set-point back to the reference."""
        # Soft limit: across the band [force_limit_band, 1] x force_limit the advance into the contact is
        # scaled from full down to none (``hold`` 0 -> 1), so the force comes to rest at the limit instead of
        # switching about it (law.limit_hold).
        self.limited, hold = law.limit_hold(magnitude, self.force_limit, self.force_limit_band)
        self.limit_hold = hold
        crossing = magnitude > self.force_limit and not self._over_limit
        self._over_limit = magnitude > self.force_limit
        n = None
        if self.limited:
            n = self.limit_normal = self.contact_normal(force)
        if crossing:
            # Crossing the limit: pull the set-point back to the reference along the contact normal, so
            # the rest of the segment does not carry on into the contact (what the set-point was ahead of
            # the reference is dropped; what was behind it, i.e. away from the contact, is kept).
            excess = float((self.goal_pos - self.trajectory.pos) @ n)
            if excess < 0:
                self.goal_pos = self.goal_pos - excess * n
                self.trajectory.set_goal(self.goal_pos)
        return hold, n

    def _next_reference(self, magnitude: float, dt: float):
        """Step 3: the reference's previous position and this tick's position, velocity and acceleration
        ``(x_prev, x_d, v_d, a_d)`` of the minimum-jerk segment (paper Section 2.3.3's trajectory generator:
        it bridges the 10 Hz policy and the 500 Hz inner loop), cut to the speed cap where one applies
        (:attr:`speed_capped`)."""
        x_prev = self.trajectory.pos
        x_d, v_d, a_d = self.trajectory.next()
        cap = self._speed_cap(magnitude, x_prev)
        self.speed_capped = False
        if cap < math.inf:
            # Speed limit: cut this tick's advance to cap * dt and drop the rest of it from the segment
            # (and the set-point), so nothing queues up behind the limit. A rigid contact stops the arm
            # within a tick or two, so the impact force grows with the speed at the touch.
            excess = law.speed_cap_excess(x_prev, x_d, cap, dt)
            if excess is not None:
                self.goal_pos = self.goal_pos - excess
                self.trajectory.shift(-excess)
                x_d = x_d - excess
                v_d = law.cap_speed(v_d, cap)
                # No acceleration feed-forward: the cut reference moves at (nearly) constant speed.
                a_d = np.zeros(3)
                self.speed_capped = True
        return x_prev, x_d, v_d, a_d

    def _apply_force_limit(self, x_prev, x_d, v_d, a_d, magnitude: float, hold: float, n: np.ndarray, dt: float):
        """Step 4 (while :attr:`limited`): ``(x_d, v_d, a_d)`` with the advance into the contact cancelled
        (the share ``hold`` of it) and, over the limit, a retreat along the contact normal ``n``."""
        # Over the limit the reference stops pushing: cancel this tick's advance into the contact
        # and back off along the normal, faster the larger the excess (a stiff K would otherwise
        # hold K d above the limit). Inside the band (below the limit) only the share ``hold`` of
        # the advance is cancelled.
        shift = law.limit_shift(x_d - x_prev, n, magnitude, self.force_limit, hold, self.limit_retreat_speed, dt)
        # Inside the set-point box: a retreat that left it would be clipped back (towards the
        # contact, possibly) by the next set_goal.
        shift = self._clip_to_limits(self.goal_pos + shift) - self.goal_pos
        self.goal_pos = self.goal_pos + shift
        self.trajectory.shift(shift)
        x_d = x_d + shift
        # No feed-forward into the contact either (velocity and acceleration): the inner loop would push
        # through the limit on it.
        v_d = law.without_push(v_d, n, hold)
        a_d = law.without_push(a_d, n, hold)
        return x_d, v_d, a_d

    def _admittance_offset(self, force: np.ndarray, magnitude: float, dt: float) -> np.ndarray:
        """Step 5: one tick of the admittance law ``M xc'' + D xc' + K xc = F_ext`` (paper Section 2.3.3:
        the admittance controller that makes the motion compliant to the contact force), after the
        dead-band; updates :attr:`offset_pos` and :attr:`offset_vel` and returns ``xc''`` (zero and no
        offset with ``use_admittance`` off: pure position control)."""
        if not self.use_admittance:
            return np.zeros(3)
        # The dead-band keeps the offset from yielding to the small free-space residuals of the force
        # compensation; above it the tool yields to the contact force until K xc balances it (F ~ K d).
        f = law.deadband(force, magnitude, self.force_deadband)
        return law.admittance_step(f, self.offset_pos, self.offset_vel, self.adm_mass, self.adm_damping,
                                   self.adm_stiffness, dt)

    def _inner_loop_torques(self, x_r: np.ndarray, v_r: np.ndarray, a_r: np.ndarray) -> np.ndarray:
        """Step 6: operational-space control (Khatib 1987) of the reference site towards ``x_r`` with
        feed-forward ``v_r``, ``a_r``, the orientation held at :attr:`goal_ori`, gravity compensation and
        a nullspace posture term; unclipped joint torques."""
        # Bounding the tracking error bounds the force the inner loop can push with (about
        # lambda * kp * max_tracking_error), so a jammed peg cannot wind the arm up.
        err = law.clip_norm(x_r - self.ref_pos, self.max_tracking_error)
        # Desired acceleration of the tool: feed-forward a_r (the min-jerk reference and the compliant
        # offset) plus a PD on the position error (critically damped by default, kd = 2 zeta sqrt(kp)).
        acc_pos = a_r + self.kp * err + self.kd * (v_r - self.ref_pos_vel)
        # The orientation is held (paper Section 2.3.3: the peg's posture is kept consistent with the
        # hole's): PD on the orientation error, critically damped, no feed-forward.
        ori_err = orientation_error(self.goal_ori, self.ref_ori_mat)
        acc_ori = self.kp_ori * ori_err - self.kd_ori * self.ref_ori_vel
        # Lambda = (J M^-1 J^T)^-1 per block: accelerations become forces through the arm's own reflected
        # inertia, so the gains mean the same at every pose and the position and orientation loops are
        # decoupled (robosuite's OSC does the same).
        _, lambda_pos, lambda_ori, nullspace = opspace_matrices(self.mass_matrix, self.J_full, self.J_pos, self.J_ori)
        wrench = np.concatenate([lambda_pos @ acc_pos, lambda_ori @ acc_ori])
        # Gamma = J^T F + gravity and Coriolis compensation (qfrc_bias), so the gains act on the error alone.
        torques = self.J_full.T @ wrench + self.torque_compensation
        # Nullspace posture term: a PD towards the initial joints in the arm's redundant directions, which
        # leaves the tool's wrench unchanged (robosuite's nullspace_torques).
        torques += nullspace_torques(
            self.mass_matrix, nullspace, self.initial_joint, self.joint_pos, self.joint_vel, self.nullspace_kp
        )
        return torques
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


# What the keywords are: the table's, with its defaults (``**config`` is filled from the table).
AdmittanceController.__init__.__signature__ = init_signature(AdmittanceController.__init__)
if AdmittanceController.__doc__ is not None:  # None under python -OO
    AdmittanceController.__doc__ = AdmittanceController.__doc__.replace("{ARGS}", args_doc())
