"""The arm of :class:`~robosuite_peg.environments.peg_in_hole.PegInHoleMultiShape`: its default controller, the
controller's per-episode settings, placing the peg tip by inverse kinematics, and holding a pose.

The task drives the arm through robosuite's composite controller with the admittance controller of
:mod:`robosuite_peg.controllers` on the arm. At reset the tip is *placed* (joints set by IK, no motion),
the arm is held static there and the controller starts from that pose; the same hold runs when the sim
state was set from outside (robosuite's playback), so a replay from a recorded state runs as the recording did.
"""

from __future__ import annotations

import mujoco
import numpy as np
from robosuite.utils.control_utils import orientation_error

from robosuite_peg.environments import geometry, transforms


def controller_config(robot: str, action_space: str, action_scale_m: float, action_scale_rad: float) -> dict:
    """The env's default controller: the packaged admittance controller with its output scaled to the task's
    action, so that a full action moves the set-point by ``action_scale_m`` (and in ``"xyz_yaw"`` turns it
    by ``action_scale_rad``)."""
    from robosuite_peg.controllers import load_admittance_config

    if action_space == "xyz":
        return load_admittance_config(robot=robot, output_max=action_scale_m, output_min=-action_scale_m)
    scale = [action_scale_m] * 3 + [action_scale_rad]
    return load_admittance_config(
        robot=robot, control_mode="position_yaw", input_max=[1.0] * 4, input_min=[-1.0] * 4,
        output_max=scale, output_min=[-v for v in scale],
    )


def configure_controller(env) -> None:
    """Give the episode's hole to the controller (the ``hasattr`` checks: a controller passed in through
    ``controller_configs``, e.g. robosuite's OSC, has none of these)."""
    ctrl = env.controller
    if hasattr(ctrl, "set_position_limits"):
        # Keep the set-point over the block and above the hole's bottom (geometry.setpoint_limits); the
        # box follows the hole. The wrench source is the task's noise-free F/T estimate, updated every
        # substep (``_update_observables``): the controller yields to contact at the simulation rate.
        ctrl.set_position_limits(*geometry.setpoint_limits(env.hole_entry_pos, env.hole_depth))
        ctrl.wrench_source = lambda: env._wrench
    if hasattr(ctrl, "set_slow_zone"):
        # The block top is the highest surface the peg can reach (a cell knows its fixture's height,
        # not where the hole is): the controller caps the approach speed near it and inside the hole.
        ctrl.set_slow_zone(env.hole_entry_pos[2])
    if env.reference_lead_m is not None and hasattr(ctrl, "set_reference_lead"):
        # Anti-windup leash (the controller's ``max_reference_lead``): a blocked peg cannot wind the
        # reference up beyond it. None leaves the controller's own setting (off by default).
        ctrl.set_reference_lead(env.reference_lead_m)
    if env.randomizer is not None:
        # The ``randomized`` condition's controller spread (robosuite reloads the controller at every reset).
        env.randomizer.scale_controller(ctrl)


def place_tip(env, target: np.ndarray, max_iter: int, tol: float, yaw: float) -> float:
    """:meth:`PegInHoleMultiShape.place_tip`: the true tip to ``target`` (world, m) by :func:`tip_ik`, the arm
    static there and the controller holding it; returns the remaining tip error (m)."""
    goal_rot = transforms.yaw_matrix(yaw) @ transforms.NOMINAL_ROTATION
    m, d = env.sim.model._model, env.sim.data._data
    # Solved on a scratch copy, so the sim's own data sees only the result (no intermediate poses).
    qpos, err = tip_ik(m, d.qpos, target, goal_rot, env._tip_site, env._nominal_tip_site, env._arm_dofs, env._arm_qpos,
                       max_iter, tol)
    d.qpos[env._arm_qpos] = qpos[env._arm_qpos]
    d.qvel[:] = 0.0
    hold_current_pose(env)
    return err


def tip_ik(model, qpos: np.ndarray, target: np.ndarray, goal_rot: np.ndarray, tip_site: int, tool_site: int,
           dofs: np.ndarray, joints: np.ndarray, max_iter: int, tol: float) -> tuple[np.ndarray, float]:
    """Damped least-squares IK on a scratch copy of ``qpos``: the true tip (``tip_site``) to ``target``
    (world, m) and the tool frame (``tool_site``, the nominal tip) to ``goal_rot``, moving only ``joints``
    (qpos indices; ``dofs`` their velocity indices). Returns the solved qpos and the remaining tip error (m)."""
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = qpos
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    err = np.inf
    for _ in range(max_iter):
        mujoco.mj_kinematics(model, scratch)
        mujoco.mj_comPos(model, scratch)
        # The true tip goes to the target; the *tool* (nominal frame) gets the nominal orientation,
        # so an in-hand tilt stays a tilt of the peg.
        pos_err = target - scratch.site_xpos[tip_site]
        rot_err = orientation_error(goal_rot, scratch.site_xmat[tool_site].reshape(3, 3))
        e = np.concatenate([pos_err, rot_err])
        err = float(np.linalg.norm(pos_err))
        if err < tol and np.linalg.norm(rot_err) < 1e-5:
            break
        mujoco.mj_jacSite(model, scratch, jacp, jacr, tip_site)
        J = np.vstack([jacp, jacr])[:, dofs]
        # Damped (1e-6): the step stays finite if the 6x6 system is near-singular.
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e)
        scratch.qpos[joints] += dq
    return scratch.qpos, err


def hold_current_pose(env) -> None:
    """Start the controller and the F/T state from the sim's current state, holding that pose: what a
    reset does after placing the tip, and what the first step after an outside ``set_state`` does (so a
    replay of recorded actions from a recorded state runs as the recording did)."""
    m, d = env.sim.model._model, env.sim.data._data
    # The constraint solver's warm start is history: cleared, a reset and a replay from a recorded state
    # start the solver alike.
    d.qacc_warmstart[:] = 0.0
    mujoco.mj_forward(m, d)
    # Holding torques: the arm starts static, so the first F/T reading is not free fall.
    d.ctrl[env._arm_actuators] = d.qfrc_bias[env._arm_dofs]
    mujoco.mj_forward(m, d)
    env.robots[0].composite_controller.update_state()
    env.controller.update_initial_joints(d.qpos[env._arm_qpos])
    env.controller.reset_goal()
    # The F/T state follows the teleport (the next ``ft`` observation reads the new pose's wrench).
    env._wrench = env.wrench_estimator.wrench()
    if env._episode:
        env._episode["wrench_sum"] = np.zeros(6)
        env._episode["n_sub"] = 0
