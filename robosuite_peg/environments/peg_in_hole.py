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
    4-D action, 0.2 mm clearance, in-hand tilt +-0.2 deg. ``"moving_hole"`` and ``"tight_fit"``: ``uncertain``'s
    halves (the moving hole; the fit, in-hand offset, F/T noise). ``"randomized"``: ``uncertain`` plus, per episode,
    camera +-4 mm / <= 1 deg, light directions <= 10 deg and colour +-0.15, arm damping +-30 %, controller stiffness
    +-15 % (``randomization=``, :mod:`~robosuite_peg.environments.randomization`; the policy is not told).

Randomizations (all drawn from ``env.rng`` at reset; hole pose, in-hand error and start through the
one placement seam :class:`~robosuite_peg.environments.placement.PlacementSampler`):
    * hole pose (``hole_pose_range={"xy": r_m, "yaw": r_rad}``, default ``None``: fixed): uniform in
      ``[-r, r]`` per axis; the block, target, start volume and set-point box follow it, the camera
      stays; only the camera observation shows it (``env.hole_pose`` is privileged);
    * in-hand error (``peg_offset_range={"xy": m, "tilt": rad}``, default ``None``): the peg sits off
      the sensor axis by uniform ``[-xy, xy]`` per axis and tilted by ``[-tilt, tilt]`` about x and y;
      ``peg_pose`` keeps reporting the nominal tool tip, ``env.peg_tip_pos`` is the true tip;
    * start: the tip at ``hole entry + (dx, dy, dz)``, ``|dx|, |dy|`` uniform in ``initial_offset_range["xy"]``
      (default [0.060, 0.100] m, random signs), ``dz`` in ``initial_offset_range["z"]`` (default [0.060, 0.100] m
      above the entry), placed exactly by inverse kinematics with the nominal orientation;
    * shape: fixed, or drawn per episode from a list / ``"random"`` (all four);
    * friction: of the peg and the block walls, uniform in ``friction_range`` (default [0.3, 0.9]); ``None``: 0.6;
    * sensor noise (``sensor_noise``): additive Gaussian RGB (default sigma 2 of 255), depth (1 mm)
      and F/T (0.05 N, 0.002 N m); ``None`` turns all noise off.

Geometry (build time): ``clearance`` (default 2 mm, down to 0.1 mm), a 45-degree entry chamfer ``chamfer_m``
(default 0), the paper's shapes plus any regular n-gon (``"pentagon"``, ``"octagon"``, ``"ngon:N"``); contact
settings that hold at these fits: ``models/physics.py``.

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

import math
from collections import OrderedDict

import mujoco
import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.binding_utils import MjSim
from robosuite.utils.observables import Observable

from robosuite_peg.environments import (
    arm,
    conditions,
    episode_record,
    fast_path,
    geometry,
    observations,
    placement,
)
from robosuite_peg.environments.conditions import *  # noqa: F403  (re-exports, see below)
from robosuite_peg.environments.geometry import *  # noqa: F403
from robosuite_peg.environments.observations import CAMERA_GEOMGROUPS, DEPTH_MAX_RANGE_M, ROBOT_PROXY_RGBA  # noqa: F401
from robosuite_peg.environments.transforms import *  # noqa: F403
from robosuite_peg.models import shapes
from robosuite_peg.models.arenas import HOLE_XY, PegInHoleArena, block_body_name
from robosuite_peg.models.objects import FT_HOUSING_LENGTH_M, build_tool
from robosuite_peg.models.physics import configure_arm, configure_contacts
from robosuite_peg.sensors import WrenchEstimator, _norm

# Star imports and camera constants: re-exports of names defined here before the split. The parts: conditions,
# geometry (reward, success), episode_record (the episode in the model: drawn, written, read back; randomization),
# arm (controller, tip placement), observations (sensors, camera), fast_path (per-substep shortcuts), transforms.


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
        self, robots="UR5e", env_configuration="default", controller_configs=None, base_types="default",
        initialization_noise=None,
        # the task's kwargs (checked by conditions.env_settings; FROM_CONDITION: the condition's value)
        peg_shape="square", condition="paper", peg_size=shapes.PEG_SIZE_M, clearance=conditions.FROM_CONDITION,
        peg_length=shapes.PEG_LENGTH_M, hole_depth=shapes.HOLE_DEPTH_M, chamfer_m=conditions.FROM_CONDITION,
        hole_pose_range=conditions.FROM_CONDITION, peg_offset_range=conditions.FROM_CONDITION,
        action_space=conditions.FROM_CONDITION, action_scale_rad=conditions.ACTION_SCALE_RAD, initial_offset_range=None,
        sensor_noise=conditions.FROM_CONDITION, friction_range=conditions.DEFAULT_FRICTION_RANGE, reward_weight=1.0,
        reward_scale=None, action_scale_m=conditions.ACTION_SCALE_M, reference_lead_m=None,
        randomization=conditions.FROM_CONDITION, success_force="end",
        use_object_obs=True, reward_shaping=True,
        # robosuite's own
        use_camera_obs=True, has_renderer=False, has_offscreen_renderer=True, render_camera="frontview",
        render_collision_mesh=False, render_visual_mesh=True, render_gpu_device_id=-1, control_freq=10,
        lite_physics=True, horizon=200, ignore_done=False, hard_reset=False, camera_names="workspace",
        camera_heights=128, camera_widths=128, camera_depths=True, camera_segmentations=None, renderer="mjviewer",
        renderer_config=None, seed=None,
    ):
        # ---- task settings (validated before anything is built) ----
        s = conditions.env_settings(
            condition, robots=robots, peg_shape=peg_shape, peg_size=peg_size, clearance=clearance, peg_length=peg_length,
            hole_depth=hole_depth, chamfer_m=chamfer_m, hole_pose_range=hole_pose_range, peg_offset_range=peg_offset_range,
            action_space=action_space, action_scale_rad=action_scale_rad, initial_offset_range=initial_offset_range,
            sensor_noise=sensor_noise, friction_range=friction_range, reward_weight=reward_weight, reward_scale=reward_scale,
            action_scale_m=action_scale_m, reference_lead_m=reference_lead_m, randomization=randomization,
        )
        self.condition, self.action_space_name, self._action_scale_rad = condition, s.action_space, s.action_scale_rad
        self.hole_pose_range, self.peg_offset_range, self.chamfer_m = s.hole_pose_range, s.peg_offset_range, s.chamfer_m
        self.shape_choices, self.model_shapes, self._peg_shape = s.shape_choices, s.model_shapes, s.shape_choices[0]
        self.offset_range_xy, self.offset_range_z = s.offset_range_xy, s.offset_range_z
        self.friction_range, self.reference_lead_m = s.friction_range, s.reference_lead_m
        self.peg_size, self.clearance, self.peg_length, self.hole_depth = s.peg_size, s.clearance, s.peg_length, s.hole_depth
        self.noise, self.reward_weight, self.reward_scale = s.noise, s.reward_weight, s.reward_scale
        self._action_scale_m = s.action_scale_m
        self.randomizer = episode_record.randomizer(s.randomization)  # the ``randomized`` condition's spread, or None
        if controller_configs is None:
            controller_configs = arm.controller_config(s.robot, s.action_space, s.action_scale_m, s.action_scale_rad)
        self.placement = placement.PlacementSampler(
            nominal_hole_xy=HOLE_XY, hole_pose_range=self.hole_pose_range, start_xy=self.offset_range_xy,
            start_z=self.offset_range_z, peg_offset_range=self.peg_offset_range,
        )
        # ---- episode state (drawn at each reset: _reset_internal, episode_record) ----
        self._hole_pose = np.array([HOLE_XY[0], HOLE_XY[1], 0.0])
        self._hole_pose_override = None
        self._in_hand = placement.InHandError()
        self._episode = {}
        self._wrench = np.zeros(6)
        self._start_override = None
        if success_force not in geometry.SUCCESS_FORCE_RULES:
            raise ValueError(f"success_force={success_force!r}; valid rules are {list(geometry.SUCCESS_FORCE_RULES)}")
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
            robots=s.robot, env_configuration=env_configuration, controller_configs=controller_configs,
            base_types=base_types, gripper_types=None, initialization_noise=initialization_noise,
            use_camera_obs=use_camera_obs, has_renderer=has_renderer, has_offscreen_renderer=has_offscreen_renderer,
            render_camera=render_camera, render_collision_mesh=render_collision_mesh,
            render_visual_mesh=render_visual_mesh, render_gpu_device_id=render_gpu_device_id,
            control_freq=control_freq, lite_physics=lite_physics, horizon=horizon, ignore_done=ignore_done,
            hard_reset=hard_reset, camera_names=camera_names, camera_heights=camera_heights,
            camera_widths=camera_widths, camera_depths=camera_depths, camera_segmentations=camera_segmentations,
            renderer=renderer, renderer_config=renderer_config, seed=seed,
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
        return geometry.target_pos(self.hole_entry_pos)

    @property
    def controller(self):
        """The arm's part controller."""
        return self.robots[0].part_controllers["right"]

    # ------------------------------------------------------------------ model
    def _load_model(self):
        super()._load_model()
        robot = self.robots[0]
        robot.robot_model.set_base_xpos(robot.robot_model.base_xpos_offset["table"](0.8))
        self.tool_names = build_tool(robot.robot_model, robot.gripper["right"].naming_prefix, self.peg_size, self.peg_length,
                                     friction=conditions.NOMINAL_FRICTION, shape_names=self.model_shapes)
        self.arena = PegInHoleArena(self.peg_size, self.clearance, self.hole_depth, block_friction=conditions.NOMINAL_FRICTION,
                                    chamfer=self.chamfer_m, shape_names=self.model_shapes)
        self.arena.set_origin([0, 0, 0])
        configure_arm(robot.robot_model)
        self.model = ManipulationTask(mujoco_arena=self.arena, mujoco_robots=[r.robot_model for r in self.robots])
        configure_contacts(self.model.root)
        # The camera's offscreen buffer: no MSAA, the size of the camera images (observations.configure_offscreen).
        observations.configure_offscreen(self.model.root, max(1, *self.camera_widths, *self.camera_heights))
        episode_record.add_randomization_numeric(self)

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
        ``reset_from_xml_string(env.episode_xml())`` rebuilds the same model bit for bit
        (:func:`~robosuite_peg.environments.episode_record.episode_xml`)."""
        return episode_record.episode_xml(self)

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
        m.geom_rgba[robot_geoms] = observations.ROBOT_PROXY_RGBA

    def _pre_action(self, action, policy_step=False):
        # The fast path (environments/fast_path.py): robosuite's control on a policy step, where the set-point
        # moves; between policy steps the controller alone, through a plan of what does not change until the
        # next policy step. The plan is made on each policy step: robosuite rebuilds the composite controller
        # at every reset. Bit for bit the stock path: tests/test_env.py::test_inner_tick_equals_stock.
        if policy_step:
            super()._pre_action(action, policy_step)
            self._inner_tick = fast_path.inner_tick_plan(self)
        elif not fast_path.inner_tick(self):
            super()._pre_action(action, policy_step)

    # ------------------------------------------------------------------ observables
    def _setup_observables(self):
        # The camera sensors (made by super()) follow robosuite's macro as it is now, as robosuite's own do.
        self.image_convention = observations.image_convention()
        """``robosuite.macros.IMAGE_CONVENTION`` of this env's camera observables (``"opengl"``: upside down,
        robosuite's default; ``"opencv"``: upright); :func:`~robosuite_peg.environments.observations.upright_images`."""
        observables = super()._setup_observables()
        for name, fn in observations.task_sensors(self):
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
        # The task's lean render (observations.camera_sensors); robosuite's own sensors where segmentation is asked for.
        if cam_segs is not None:
            return super()._create_camera_sensors(cam_name, cam_w, cam_h, cam_d, cam_segs, modality)
        return observations.camera_sensors(self, cam_name, cam_w, cam_h, cam_d, modality)

    def _render_camera(self, cam_name: str, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Upright RGB (uint8) and metric depth (float32, m) from one render of a fixed camera
        (:func:`~robosuite_peg.environments.observations.render_camera`: collision meshes, no background)."""
        return observations.render_camera(self.sim, cam_name, width, height)

    def peg_pose(self) -> np.ndarray:
        """(6,) float32: tip position in the robot base frame (m) and roll/pitch/yaw (rad) of the peg
        relative to the nominal insertion orientation, about the world (base) x, y, z axes (aligned
        peg = 0, no +-pi wrap; a ``+dyaw`` action turns it to positive yaw).

        It reads the *nominal* tool tip (where the tip is if the peg sits as designed in the gripper):
        in-hand error (``peg_offset_range``) moves the true tip (:attr:`peg_tip_pos`), not this.
        """
        return observations.peg_pose(self.sim.data, self._base_body, self._nominal_tip_site)

    # ------------------------------------------------------------------ reset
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
        geometry.check_start_offset(name, start, rel, self.clearance, self.hole_depth)
        self._start_override = ("world" if offset is None else "offset", start)

    def set_next_hole_pose(self, pose) -> None:
        """Make the next reset put the hole at ``pose`` = world ``(x, y, yaw)`` (m, m, rad) instead of a draw
        from ``hole_pose_range`` (for held-out offsets in evaluation). ``None`` clears it.

        Valid: within ``placement.MAX_HOLE_XY_M`` of the nominal hole axis per axis and
        ``|yaw| <= placement.MAX_HOLE_YAW_RAD``, whatever ``hole_pose_range`` is.
        """
        if pose is None:
            self._hole_pose_override = None
            return
        self._hole_pose_override = geometry.check_hole_pose(pose)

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
        return arm.place_tip(self, target, max_iter, tol, yaw)

    def _state_snapshot(self) -> np.ndarray:
        d = self.sim.data._data
        return np.concatenate([[d.time], d.qpos, d.qvel])

    def _reset_internal(self):
        super()._reset_internal()
        if self.deterministic_reset:
            # ``reset_from_xml_string``: the episode is the one written in the model (see ``episode_xml``).
            episode_record.read_episode_from_model(self)
        else:
            episode_record.draw_episode(self)
        if self._start_override is not None:
            (kind, value), self._start_override = self._start_override, None
            self.start_pos = value.copy() if kind == "world" else self.hole_entry_pos + value
            geometry.check_start_offset("start", self.start_pos, self.start_pos - self.hole_entry_pos, self.clearance,
                                        self.hole_depth)
        else:
            self.start_pos = self.sample_start()
        # A start inside the hole turns the peg to the hole's yaw: a yawed non-circular peg would not fit there.
        inside = geometry.start_is_inside(self.start_pos - self.hole_entry_pos, self.clearance, self.hole_depth)
        self.place_tip(self.start_pos, yaw=float(self._hole_pose[2]) if inside else 0.0)
        arm.configure_controller(self)
        self._wrench = self.wrench_estimator.wrench()
        self._episode = {"outcome": 0, "step": 0, "sim_error": None, **geometry.step_record()}
        self._warnings = self._warning_count()
        self._last_state = self._state_snapshot()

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
            above += magnitude > geometry.FORCE_THRESHOLDS_N
        if not self._episode.get("touched", True) and self._tool_in_contact():
            self._episode["touched"] = True
        self._tick_observables(force)

    # The observables' per-substep tick (robosuite's ``_update_observables`` loop) through the fast path: a
    # class attribute rather than a method that calls it, one Python call fewer per substep.
    _tick_observables = fast_path.tick_observables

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
            arm.hold_current_pose(self)
            self._warnings = self._warning_count()
        self._episode.update(geometry.step_record())
        obs, reward, done, info = super().step(action)
        self._last_state = self._state_snapshot()
        return obs, reward, done, info

    def _post_action(self, action):
        reward, done, info = super()._post_action(action)
        ep = self._episode
        ep["step"] += 1
        error = self._check_sim_error()
        geo = self.insertion_geometry()
        success = geometry.success_rules(geo)
        # This step's outcome; an unstable simulation is a failure whatever the geometry says (its state is
        # not physics), ends the episode and earns nothing.
        now = 0 if error is not None else geometry.outcome_level(success[self.success_force], geo, ep["touched"])
        if error is not None:
            ep["sim_error"] = error
            done = self.done = True
            reward = 0.0
        # ``info["outcome"]`` is the best so far (an episode that touched, then inserted, reports inserted).
        ep["outcome"] = 0 if error is not None else max(ep["outcome"], now)
        info.update(geometry.step_info(geo, success, ep, now, self.model_timestep), step=ep["step"],
                    peg_shape=self._peg_shape)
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
        return geometry.depth_and_distance_mm(tip_pos, self.hole_entry_pos, self.hole_target_pos)

    def reward_at(self, tip_pos: np.ndarray) -> float:
        """The paper's reward for a tip at ``tip_pos`` (world frame, m), without stepping anything."""
        return geometry.reward_at(tip_pos, self.hole_entry_pos, self.hole_target_pos, self.reward_weight,
                                  self.reward_scale)

    def reward(self, action=None) -> float:
        """Reward of the current state (see the module docstring): the paper's dense reward, or with
        ``reward_shaping=False`` 1 on success and 0 otherwise (either times ``reward_scale`` if set)."""
        if self._episode.get("sim_error"):
            return 0.0
        if not self.reward_shaping:
            r = 1.0 if self._check_success() else 0.0
            return r * self.reward_scale if self.reward_scale is not None else r
        return self.reward_at(self.peg_tip_pos)

    def insertion_geometry(self, tip_pos: np.ndarray | None = None) -> geometry.InsertionGeometry:
        """The one place the insertion geometry is computed (reward terms, ``info`` and success read it;
        :func:`~robosuite_peg.environments.geometry.insertion_geometry`).

        Args:
            tip_pos: true tip position (world frame, m); default the current one.
        """
        tip = self.peg_tip_pos if tip_pos is None else np.asarray(tip_pos, dtype=float)
        n = self._episode.get("n_sub", 0)
        # The step's mean force over its substeps (none yet: the current force).
        mean = self._episode["wrench_sum"][:3] / n if n else self._wrench[:3]
        return geometry.insertion_geometry(tip, self.hole_entry_pos, self.hole_target_pos, self._hole_pose[2],
                                           self._peg_shape, self.peg_size, self.clearance, self._wrench[:3], mean)

    def _check_success(self) -> bool:
        """Depth > 30 mm inside the footprint and the force (``success_force`` rule) < 2 N."""
        return geometry.success_rules(self.insertion_geometry())[self.success_force]

    @property
    def episode_info(self) -> OrderedDict:
        """Randomised quantities of the current episode."""
        return OrderedDict(peg_shape=self._peg_shape, start_pos=self.start_pos.copy(), friction=self._episode_friction,
                           hole_pose=self.hole_pose, peg_offset_xy=self._in_hand.xy, peg_tilt=self._in_hand.tilt,
                           **({} if self.randomizer is None else self.randomizer.episode_values(self)))
