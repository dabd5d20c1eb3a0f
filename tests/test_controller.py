"""Minimum-jerk trajectory alone, and the admittance controller's registration and validation."""

import numpy as np
import pytest
import robosuite
from robosuite.controllers import ALL_PART_CONTROLLERS, load_composite_controller_config
from robosuite.controllers.composite.composite_controller import REGISTERED_COMPOSITE_CONTROLLERS_DICT

from robosuite_peg.controllers import CONFIG_PATH, MinJerkTrajectory, load_admittance_config


@pytest.mark.parametrize("n_ticks", [1, 7, 50, 333])
def test_min_jerk_boundaries_monotone_and_exact(n_ticks):
    traj = MinJerkTrajectory(ndim=3, duration=0.1, n_ticks=n_ticks)
    traj.reset(np.zeros(3))
    goal = np.array([0.01, -0.02, 0.005])
    traj.set_goal(goal)
    p0, v0, a0 = traj.sample(0.0)
    p1, v1, a1 = traj.sample(0.1)
    np.testing.assert_allclose(v0, 0, atol=1e-12)
    np.testing.assert_allclose(a0, 0, atol=1e-12)
    np.testing.assert_allclose(v1, 0, atol=1e-9)
    np.testing.assert_allclose(a1, 0, atol=1e-7)
    np.testing.assert_allclose(p1, goal, atol=1e-12)
    positions = np.array([traj.next()[0] for _ in range(n_ticks)])
    np.testing.assert_array_equal(positions[-1], goal)  # exactly at the end of the policy step
    progress = positions @ goal / (goal @ goal)
    assert np.all(np.diff(np.concatenate([[0.0], progress])) >= -1e-12)  # monotone


def test_min_jerk_continuous_when_goal_changes_mid_segment():
    traj = MinJerkTrajectory(ndim=1, duration=0.1, n_ticks=50)
    traj.reset(np.zeros(1))
    traj.set_goal(np.array([0.01]))
    for _ in range(20):
        traj.next()
    pos, vel, acc = traj.pos.copy(), traj.vel.copy(), traj.acc.copy()
    traj.set_goal(np.array([-0.01]))
    p, v, a = traj.sample(0.0)
    np.testing.assert_allclose([p[0], v[0], a[0]], [pos[0], vel[0], acc[0]], atol=1e-12)


def test_trajectory_bad_args():
    with pytest.raises(ValueError, match="duration"):
        MinJerkTrajectory(3, 0.0, 10)
    with pytest.raises(ValueError, match="n_ticks"):
        MinJerkTrajectory(3, 0.1, 0)


def test_registration_through_robosuite():
    assert "ADMITTANCE" in REGISTERED_COMPOSITE_CONTROLLERS_DICT
    assert "ADMITTANCE_POSITION" in ALL_PART_CONTROLLERS
    config = load_composite_controller_config(controller=CONFIG_PATH)
    assert config["type"] == "ADMITTANCE" and config["body_parts"]["right"]["type"] == "ADMITTANCE_POSITION"
    assert load_admittance_config(robot="UR5e", admittance_stiffness=300)["body_parts"]["right"]["admittance_stiffness"] == 300


@pytest.mark.parametrize(
    "override, key",
    [({"kp": -1}, "kp"), ({"admittance_stiffness": 0}, "admittance_stiffness"), ({"admittance_mass": [1, 2]}, "admittance_mass"),
     ({"kpp": 3}, "kpp"), ({"output_max": [0.01, 0.01]}, "output_max"), ({"force_limit": 0}, "force_limit")],
)
def test_bad_config_names_the_key(override, key):
    with pytest.raises(ValueError, match=key):
        load_admittance_config(robot="UR5e", **override)


def test_stock_osc_still_works_for_lift():
    env = robosuite.make("Lift", robots="UR5e", has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False)
    env.reset()
    assert env.robots[0].part_controllers["right"].name.startswith("OSC")
    env.step(np.zeros(env.action_dim))
    env.close()


# ---------------------------------------------------------------------------- on the UR5e


@pytest.fixture(scope="module")
def adm_env():
    from robosuite_peg.controllers.experiments import make_push_env

    env = make_push_env("admittance")
    yield env
    env.close()


WORKSPACE_POSES = [(-0.06, 0.0, 0.95), (0.04, 0.10, 0.90), (-0.12, -0.10, 1.00), (0.02, -0.10, 0.88), (-0.10, 0.10, 0.93)]
# (all inside the set-point box: |x - hole_x|, |y| <= SETPOINT_LATERAL_LIMIT_M = 0.11 m after the step)


@pytest.mark.parametrize("start", WORKSPACE_POSES)
def test_free_space_tracking_at_several_poses(adm_env, start):
    """A commanded displacement is reached within 1 mm and the orientation held within 1 degree."""
    env = adm_env
    env.reset()
    env.place_tip(np.array(start))
    p0 = env.peg_tip_pos.copy()
    action = np.array([0.8, -0.6, 0.7])
    env.step(action)
    for _ in range(10):
        obs, *_ = env.step(np.zeros(3))
    err = env.peg_tip_pos - p0 - action * env.action_scale_m
    assert np.linalg.norm(err) < 1e-3, f"tracking error {err * 1e3} mm at start {start}"
    tilt_deg = np.degrees(np.abs(obs["peg_pose"][3:]))
    assert np.all(tilt_deg < 1.0), f"orientation error {tilt_deg} deg at start {start}"


def test_trajectory_shift_moves_the_rest_of_the_segment():
    traj = MinJerkTrajectory(ndim=3, duration=0.1, n_ticks=10)
    traj.reset(np.zeros(3))
    traj.set_goal(np.array([0.01, 0.0, 0.0]))
    for _ in range(4):
        traj.next()
    traj.shift(np.array([0.0, 0.0, 0.002]))
    for _ in range(6):
        pos, vel, acc = traj.next()
    np.testing.assert_allclose(pos, [0.01, 0.0, 0.002], atol=1e-12)
    np.testing.assert_allclose(traj.goal, [0.01, 0.0, 0.002])


def test_contact_force_settles_near_k_times_push_and_osc_pushes_harder(adm_env):
    """10 mm into the rigid block top for 2 s.

    Tolerance: the steady force is ``K * 10 mm`` within 25 %. Two documented effects shift it: the
    0.3 N dead-band adds up to 0.3 N (the admittance yields only to the force above it), and the
    finite inner-loop stiffness takes a small share of the 10 mm (lowering it). Forces are the ``ft``
    observation (mean over each control period); per-substep impact spikes at contact onset are
    reported by ``peak_n`` and discussed in ``robosuite_peg.controllers.experiments``.
    """
    from robosuite_peg.controllers.experiments import block_push

    adm = block_push("admittance", depth_m=0.010, hold_s=2.0, env=adm_env)
    expected = adm.stiffness * 0.010
    steady = adm.steady_force()
    assert abs(steady - expected) <= 0.25 * expected, f"steady {steady:.2f} N vs K*d = {expected:.2f} N"
    assert np.max(-adm.ft_z) <= 1.2 * adm.force_limit
    assert abs(adm.tip_z_mm[-1]) < 0.5  # it really is on the surface, not hovering
    osc = block_push("osc", depth_m=0.010, hold_s=2.0)
    assert osc.steady_force() > 2.0 * steady, f"OSC {osc.steady_force():.2f} N vs admittance {steady:.2f} N"


def test_force_limit_holds_with_a_stiff_admittance():
    """K * d = 150 N, far over the 20 N limit: the force stays within the limit + 20 %."""
    from robosuite_peg.controllers.experiments import block_push, make_push_env

    env = make_push_env("admittance", controller_configs=load_admittance_config(admittance_stiffness=5000,
                                                                                 max_tracking_error=0.1))
    try:
        res = block_push("admittance", depth_m=0.030, hold_s=1.5, env=env)
    finally:
        env.close()
    assert res.stiffness * 0.030 > 5 * res.force_limit
    assert np.max(-res.ft_z) <= 1.2 * res.force_limit, f"max {np.max(-res.ft_z):.1f} N, limit {res.force_limit} N"
    assert np.max(-res.ft_z) > 0.5 * res.force_limit  # it did push


def test_fast_state_update_matches_robosuite(adm_env):
    """The controller's cached-id ``update`` gives exactly robosuite's ``Controller.update`` state."""
    from robosuite.controllers.parts.controller import Controller

    env = adm_env
    env.reset()
    for _ in range(3):
        env.step(np.array([0.5, -0.3, 0.2]))
    ctrl = env.controller
    keys = ["ref_pos", "ref_ori_mat", "ref_pos_vel", "ref_ori_vel", "J_pos", "J_ori", "J_full", "joint_pos",
            "joint_vel", "mass_matrix"]
    ctrl.update(force=True)
    mine = {k: np.array(getattr(ctrl, k)) for k in keys}
    Controller.update(ctrl, force=True)
    for k in keys:
        np.testing.assert_array_equal(mine[k], getattr(ctrl, k), err_msg=k)


LIFT_SCRIPT = """
import sys, numpy as np
if sys.argv[1] == "with":
    import robosuite_peg  # noqa: F401
import robosuite
env = robosuite.make("Lift", robots="UR5e", has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False, seed=3)
np.random.seed(3)
env.reset()
rng = np.random.default_rng(3)
states = []
for _ in range(15):
    env.step(rng.uniform(-1, 1, env.action_dim))
    states.append(np.concatenate([env.sim.data.qpos, env.sim.data.qvel]))
np.save(sys.argv[2], np.array(states))
"""


def test_stock_lift_unchanged_by_import(tmp_path):
    """Same seed, same Lift states, with and without ``import robosuite_peg`` (fresh interpreters)."""
    import subprocess
    import sys

    script = tmp_path / "lift.py"
    script.write_text(LIFT_SCRIPT)
    out = {}
    for mode in ("without", "with"):
        path = tmp_path / f"{mode}.npy"
        subprocess.run([sys.executable, str(script), mode, str(path)], check=True, capture_output=True)
        out[mode] = np.load(path)
    assert out["with"].shape == (15, out["with"].shape[1]) and np.ptp(out["with"][:, :6]) > 0  # the arm moved
    np.testing.assert_array_equal(out["with"], out["without"])
