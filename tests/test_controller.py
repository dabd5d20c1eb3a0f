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
