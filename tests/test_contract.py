"""robosuite's environment contract, as robosuite's own test loops check every registered task.

Mirrors (our code, the same calls) ``tests/test_environments/test_all_environments.py`` (standard
kwargs, Panda and Sawyer, ``robot0_proprio-state`` and ``agentview_image``), ``test_env_determinism.py``
(two envs with one seed: same XML and state), ``test_env_seed_reproducibility.py`` (an unseeded env
follows the global ``np.random`` seed) and ``test_action_playback.py`` (actions replayed from
(XML, sim state) reproduce every state bit for bit), plus a replay in a *fresh* env, which is what a
recorded dataset needs.
"""

import mujoco
import numpy as np
import pytest
import robosuite

import robosuite_peg  # noqa: F401  (registers the task)

STANDARD = dict(has_renderer=False, has_offscreen_renderer=True, ignore_done=True, use_camera_obs=True,
                camera_heights=84, camera_widths=84, camera_names="agentview", use_object_obs=False,
                reward_shaping=True)


@pytest.mark.parametrize("robot", ["Panda", "Sawyer", "UR5e"])
def test_standard_kwargs_and_robots(robot):
    env = robosuite.make("PegInHoleMultiShape", robots=robot, seed=0, **STANDARD)
    try:
        obs = env.reset()
        low, high = env.action_spec
        assert low.shape == high.shape == (3,)
        rng = np.random.default_rng(0)
        for _ in range(5):
            assert obs["robot0_proprio-state"].ndim == 1 and obs["robot0_proprio-state"].size > 0
            assert obs["agentview_image"].shape == (84, 84, 3) and obs["agentview_image"].dtype == np.uint8
            assert "object-state" not in obs  # use_object_obs=False: no privileged object features
            assert obs["peg_pose"].shape == obs["ft"].shape == (6,)
            obs, reward, done, info = env.step(rng.uniform(low, high))
            assert np.isfinite(reward) and "sim_error" not in info
        assert float(np.std(obs["agentview_image"])) > 5.0  # a real picture, not a blank frame
    finally:
        env.close()


def test_object_obs_are_privileged_ground_truth():
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", condition="uncertain", use_camera_obs=False,
                         has_offscreen_renderer=False, seed=2)
    obs = env.reset()
    base = env.robots[0].robot_model.root_body
    d = env.sim.data
    rot = d.get_body_xmat(base)
    np.testing.assert_allclose(obs["hole_pos"], rot.T @ (env.hole_entry_pos - d.get_body_xpos(base)), atol=1e-6)
    np.testing.assert_allclose(obs["peg_to_target"], rot.T @ (env.peg_tip_pos - env.hole_target_pos), atol=1e-6)
    assert np.size(obs["hole_yaw"]) == 1 and float(obs["hole_yaw"]) == pytest.approx(env.hole_pose[2], abs=1e-7)
    assert obs["object-state"].shape == (7,)
    # The paper's state does not change with it.
    assert obs["task-state"].shape == (12,)
    env.close()


def test_sparse_reward_without_shaping():
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", reward_shaping=False, use_camera_obs=False,
                         has_offscreen_renderer=False, sensor_noise=None, seed=0)
    env.reset()
    _, reward, _, info = env.step(np.zeros(3))
    assert reward == 0.0 and not info["is_success"]
    # Start 35 mm deep in the hole, on its axis: a zero action holds it there, a success (depth > 30 mm, < 2 N).
    env.set_next_start(offset=[0.0, 0.0, -0.035])
    env.reset()
    _, reward, _, info = env.step(np.zeros(3))
    assert info["is_success"] and reward == 1.0
    dense = robosuite.make("PegInHoleMultiShape", robots="UR5e", use_camera_obs=False, has_offscreen_renderer=False,
                           sensor_noise=None, seed=0)
    dense.set_next_start(offset=[0.0, 0.0, -0.035])
    dense.reset()
    assert dense.step(np.zeros(3))[1] > 50.0  # the paper's dense reward near the target
    env.close()
    dense.close()


def test_two_envs_one_seed_are_identical():
    kw = dict(robots="UR5e", seed=123, peg_shape="random", condition="uncertain", **STANDARD)
    env1, env2 = robosuite.make("PegInHoleMultiShape", **kw), robosuite.make("PegInHoleMultiShape", **kw)
    obs1, obs2 = env1.reset(), env2.reset()
    assert env1.sim.model.get_xml() == env2.sim.model.get_xml()
    np.testing.assert_array_equal(env1.sim.get_state().flatten(), env2.sim.get_state().flatten())
    rng = np.random.default_rng(1)
    for _ in range(5):
        a = rng.uniform(-1, 1, 3)
        obs1, obs2 = env1.step(a)[0], env2.step(a)[0]
    for key in ("agentview_image", "peg_pose", "ft", "robot0_proprio-state"):
        np.testing.assert_array_equal(obs1[key], obs2[key])
    env1.close()
    env2.close()


def test_unseeded_env_follows_the_global_numpy_seed():
    kw = dict(robots="UR5e", use_camera_obs=False, has_offscreen_renderer=False, peg_shape="random", condition="uncertain")
    xmls = []
    for global_seed in (42, 42, 43):
        np.random.seed(global_seed)
        env = robosuite.make("PegInHoleMultiShape", **kw)
        env.reset()
        xmls.append(env.sim.model.get_xml())
        env.close()
    assert xmls[0] == xmls[1]
    assert xmls[0] != xmls[2]


def _actions(n, dim, seed=0):
    # Towards the block and back and forth over it: contact on the top, the chamfer or the walls.
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (n, dim))
    a[: n // 2, 2] = -1.0
    return a


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["paper", "uncertain", "tight"])
def test_action_playback_from_xml_and_state(condition):
    """robosuite's ``test_action_playback.py`` procedure: record on the XML-loaded env, replay, compare."""
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", condition=condition, peg_shape="random",
                         use_camera_obs=False, has_offscreen_renderer=False, ignore_done=True, seed=5)
    env.reset()
    env.set_next_start(offset=[0.004, -0.003, 0.02])  # close to the hole: the actions reach contact
    env.reset()
    task_xml = env.sim.model.get_xml()
    task_init_state = np.array(env.sim.get_state().flatten())
    env.reset_from_xml_string(task_xml)
    env.sim.reset()
    env.sim.set_state_from_flattened(task_init_state)
    env.sim.forward()
    actions = _actions(60, env.action_dim)
    states, touched = [task_init_state], False
    for a in actions:
        _, _, _, info = env.step(a)
        touched |= info["outcome"] != "failure"
        states.append(np.array(env.sim.get_state().flatten()))
    assert touched  # the replay covers contact, where exactness is hard
    env.reset()
    env.reset_from_xml_string(task_xml)
    env.sim.reset()
    env.sim.set_state_from_flattened(task_init_state)
    env.sim.forward()
    for i, a in enumerate(actions):
        env.step(a)
        np.testing.assert_array_equal(env.sim.get_state().flatten(), states[i + 1], err_msg=f"step {i}")
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["paper", "tight", "randomized"])
def test_recorded_episode_replays_in_a_fresh_env(condition):
    """A plain episode (reset, then steps) recorded as (XML, states, actions) replays exactly in another
    env (another seed): the shape, hole pose, friction, in-hand pose and set-point all come back."""
    kw = dict(robots="UR5e", condition=condition, peg_shape="random", use_camera_obs=False,
              has_offscreen_renderer=False, ignore_done=True)
    env = robosuite.make("PegInHoleMultiShape", seed=11, **kw)
    env.set_next_start(offset=[-0.003, 0.004, 0.015])
    env.reset()
    xml, states = env.sim.model.get_xml(), [env.sim.get_state().flatten()]
    episode = dict(env.episode_info)
    actions = _actions(50, env.action_dim, seed=1)
    for a in actions:
        env.step(a)
        states.append(env.sim.get_state().flatten())
    # The episode model is exactly the runtime model (the compiler's derived constants included; the
    # contact flags of the parked pegs are switched at reset, not compiled in).
    rebuilt = mujoco.MjModel.from_xml_string(xml)
    for field in ("body_pos", "body_quat", "geom_friction", "geom_group", "dof_invweight0", "body_invweight0",
                  "actuator_acc0", "geom_pos", "geom_size", "body_mass", "cam_pos", "cam_quat", "light_dir",
                  "light_diffuse", "light_ambient", "dof_damping", "numeric_data"):
        np.testing.assert_array_equal(getattr(rebuilt, field), getattr(env.sim.model._model, field), err_msg=field)
    other = robosuite.make("PegInHoleMultiShape", seed=99, **kw)
    other.reset()
    other.reset_from_xml_string(xml)
    other.sim.reset()
    other.sim.set_state_from_flattened(states[0])
    other.sim.forward()
    assert other.peg_shape == episode["peg_shape"] and other.episode_info["friction"] == episode["friction"]
    np.testing.assert_array_equal(other.sim.model.geom_contype, env.sim.model.geom_contype)
    np.testing.assert_array_equal(other.hole_pose, episode["hole_pose"])
    np.testing.assert_allclose(other.in_hand_error.tilt, episode["peg_tilt"], atol=1e-12)
    for i, a in enumerate(actions):
        other.step(a)
        np.testing.assert_array_equal(other.sim.get_state().flatten(), states[i + 1], err_msg=f"step {i}")
    env.close()
    other.close()


def test_outside_set_state_holds_the_new_pose():
    """Without the re-sync, the controller's old set-point would yank the arm back after ``set_state``."""
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", use_camera_obs=False, has_offscreen_renderer=False,
                         sensor_noise=None, seed=0)
    env.reset()
    for _ in range(10):
        env.step(np.array([1.0, 0.0, 0.0]))
    moved = env.sim.get_state().flatten()
    tip_moved = env.peg_tip_pos
    env.reset()
    env.sim.set_state_from_flattened(moved)
    env.sim.forward()
    for _ in range(5):
        env.step(np.zeros(3))
    assert np.linalg.norm(env.peg_tip_pos - tip_moved) < 0.002


@pytest.mark.slow
def test_robosuite_data_collection_wrapper_round_trip(tmp_path):
    """robosuite's own recorder (``DataCollectionWrapper``: model.xml + state_*.npz) and a playback of its files."""
    import glob

    from robosuite.wrappers import DataCollectionWrapper

    kw = dict(robots="UR5e", condition="uncertain", peg_shape="random", use_camera_obs=False,
              has_offscreen_renderer=False, ignore_done=True)
    env = DataCollectionWrapper(robosuite.make("PegInHoleMultiShape", seed=21, **kw), str(tmp_path))
    env.reset()
    for a in _actions(30, 3, seed=2):
        env.step(a)
    env.close()
    (episode,) = glob.glob(str(tmp_path / "ep_*"))
    xml = open(f"{episode}/model.xml").read()
    records = [np.load(p, allow_pickle=True) for p in sorted(glob.glob(f"{episode}/state_*.npz"))]
    states = np.concatenate([r["states"] for r in records])
    actions = [info["actions"] for r in records for info in r["action_infos"]]
    assert len(actions) == 30 and len(states) == 31
    play = robosuite.make("PegInHoleMultiShape", seed=3, **kw)
    play.reset()
    play.reset_from_xml_string(play.edit_model_xml(xml))
    play.sim.reset()
    play.sim.set_state_from_flattened(states[0])
    play.sim.forward()
    for i, a in enumerate(actions):
        play.step(a)
        np.testing.assert_array_equal(play.sim.get_state().flatten(), states[i + 1], err_msg=f"step {i}")
    play.close()


def test_robosuite_cameras_beside_workspace():
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", camera_names=["workspace", "frontview"],
                         camera_heights=64, camera_widths=64, seed=0)
    obs = env.reset()
    for cam in ("workspace", "frontview"):
        assert obs[f"{cam}_image"].shape == (64, 64, 3) and obs[f"{cam}_depth"].shape == (64, 64, 1)
        assert float(np.std(obs[f"{cam}_image"])) > 5.0
    assert np.abs(obs["workspace_image"].astype(int) - obs["frontview_image"]).mean() > 5.0
    env.close()


@pytest.mark.slow
def test_episode_model_does_not_depend_on_the_envs_history():
    """The same episode (seeded) gives the same XML in a fresh env and in one that ran other episodes first."""
    kw = dict(robots="UR5e", condition="uncertain", peg_shape="random", use_camera_obs=False,
              has_offscreen_renderer=False)
    used = robosuite.make("PegInHoleMultiShape", seed=1, **kw)
    for _ in range(6):
        used.reset()
    fresh = robosuite.make("PegInHoleMultiShape", seed=1, **kw)
    for env in (used, fresh):
        env.rng = np.random.default_rng(77)
        np.random.seed(77)
    assert used.reset() is not None and fresh.reset() is not None
    assert used.episode_xml() == fresh.episode_xml()
    used.close()
    fresh.close()
