"""Contract tests of PegInHoleMultiShape, parametrized over the four shapes."""


import mujoco
import numpy as np
import pytest
import robosuite
from conftest import SHAPES, benchmark_module, make_env, push_down, run_scripted

from robosuite_peg.environments.observations import upright_images
from robosuite_peg.environments.peg_in_hole import CAMERA_GEOMGROUPS
from robosuite_peg.policies import RandomPolicy, ScriptedInserter


def stock_substep_code():
    """The fast path's reference, ``benchmarks/stock_code.py`` (benchmarks are not in the installed package)."""
    return benchmark_module("stock_code").stock_substep_code()


@pytest.fixture(scope="module")
def camera_env():
    env = make_env(use_camera_obs=True, peg_shape="random", seed=3)
    yield env
    env.close()


def test_registered_with_robosuite():
    assert "PegInHoleMultiShape" in robosuite.ALL_ENVIRONMENTS


def test_observation_contract(camera_env):
    obs = camera_env.reset()
    expected = {
        "peg_pose": ((6,), np.float32),
        "ft": ((6,), np.float32),
        "workspace_image": ((128, 128, 3), np.uint8),
        "workspace_depth": ((128, 128, 1), np.float32),
    }
    for key, (shape, dtype) in expected.items():
        assert obs[key].shape == shape and obs[key].dtype == dtype, key
        assert np.all(np.isfinite(obs[key])), key
    assert "robot0_joint_pos" in obs
    # Depth is metric: the block top is ~0.4-0.8 m from the camera, nothing is beyond the far plane.
    # robosuite's default IMAGE_CONVENTION ("opengl") is upside down, like every robosuite camera's.
    assert camera_env.image_convention == "opengl"
    depth = upright_images(obs, camera_env.image_convention)["workspace_depth"][..., 0]
    assert 0.2 < np.median(depth) < 3.0
    # Upright image: the table (bottom rows) is nearer than the background (top rows).
    assert depth[-10:].mean() < depth[:10].mean()
    # The background reads the 3 m maximum range (plus the 1 mm noise), never the far clip plane.
    assert depth.max() < 3.01 and (depth > 2.99).mean() > 0.05
    # The background is in group 1: skipped by the workspace camera, shown by MuJoCo's/robosuite's
    # default renderers (geom groups 0-2 visible).
    m = camera_env.sim.model
    for name in ("floor", "wall_rear"):
        group = m.geom_group[m.geom_name2id(name)]
        assert not CAMERA_GEOMGROUPS[group] and mujoco.MjvOption().geomgroup[group]
    # Over the hole, the peg's orange is visible in the picture.
    policy = ScriptedInserter()
    for _ in range(12):
        obs, *_ = camera_env.step(policy(camera_env, obs["ft"]))
    rgb = obs["workspace_image"].astype(int)
    orange = (rgb[..., 0] - rgb[..., 2] > 100) & (rgb[..., 0] - rgb[..., 1] > 40)
    assert orange.sum() > 5


def test_observations_do_not_share_memory(camera_env):
    a = camera_env.reset()
    b, *_ = camera_env.step(np.zeros(3))
    assert not np.shares_memory(a["workspace_image"], b["workspace_image"])
    assert not np.shares_memory(a["peg_pose"], b["peg_pose"])


@pytest.mark.parametrize("shape", SHAPES)
def test_model_steps_without_warnings(lowdim_env, shape):
    lowdim_env.shape_choices = [shape]
    lowdim_env.reset()
    assert lowdim_env.peg_shape == shape
    for _ in range(5):
        _, _, _, info = lowdim_env.step(np.array([0.5, -0.5, -0.5]))
    assert "sim_error" not in info
    assert sum(w.number for w in lowdim_env.sim.data.warning) == 0


def test_start_offset_holds_over_many_resets(lowdim_env):
    lowdim_env.shape_choices = list(SHAPES)
    seen = set()
    for _ in range(40):
        lowdim_env.reset()
        off = lowdim_env.peg_tip_pos - lowdim_env.hole_entry_pos
        assert np.all(np.abs(off[:2]) > 0.060 - 1e-4) and np.all(np.abs(off[:2]) < 0.100 + 1e-4), off
        assert 0.060 - 1e-4 < off[2] < 0.100 + 1e-4, off
        seen.add((np.sign(off[0]), np.sign(off[1]), lowdim_env.peg_shape))
        # aligned posture: no orientation error at the start
        assert np.max(np.abs(lowdim_env.peg_pose()[3:])) < 1e-3
    assert len(seen) > 8  # signs and shapes are actually randomised


def test_free_space_ft_is_zero(lowdim_env):
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs = lowdim_env.reset()
        assert np.linalg.norm(obs["ft"][:3]) < 0.3  # also the first observation after reset
        for _ in range(10):
            obs, _, _, info = lowdim_env.step(rng.uniform(-1, 1, 3) * np.array([1, 1, 0.2]))
            assert info["contact_force_n"] < 0.3 and info["peak_force_n"] < 0.3
            assert np.linalg.norm(obs["ft"][:3]) < 0.3


def test_pressing_block_top_force_grows_with_push(lowdim_env):
    lowdim_env.shape_choices = ["square"]
    forces = []
    for push in (0.004, 0.012):
        lowdim_env.reset()
        xy = lowdim_env.hole_entry_pos[:2] + np.array([0.06, 0.06])
        push_down(lowdim_env, xy, push, steps=40)
        fz = []
        for _ in range(10):
            obs, _, _, info = lowdim_env.step(np.zeros(3))
            fz.append(-float(obs["ft"][2]))
        forces.append(np.mean(fz))
        assert info["outcome"] == "contact"
    # Pressing down reads a negative axial force that grows with the push (admittance: ~K * push).
    assert forces[0] > 0.3 and forces[1] > forces[0] + 0.8, forces
    assert forces[1] == pytest.approx(200 * 0.012, rel=0.3)


@pytest.mark.slow  # a full scripted episode per shape (~20 s each)
@pytest.mark.parametrize("shape", SHAPES)
def test_scripted_policy_solves_each_shape(lowdim_env, shape):
    lowdim_env.shape_choices = [shape]
    policy = ScriptedInserter()
    wins = sum(run_scripted(lowdim_env, policy)["outcome"] == "success" for _ in range(20))
    assert wins >= 19


@pytest.mark.slow  # many random episodes (~4 s)
def test_random_policy_rarely_succeeds(lowdim_env):
    lowdim_env.shape_choices = ["square"]
    policy = RandomPolicy(seed=0)
    wins = sum(run_scripted(lowdim_env, policy, max_steps=100)["outcome"] == "success" for _ in range(3))
    assert wins == 0


def test_walls_are_real_at_small_clearance():
    env = make_env(peg_shape="square", clearance=0.0005, sensor_noise=None, friction_range=None)
    env.reset()
    xy = env.hole_entry_pos[:2] + np.array([0.005, 0.0])  # 5 mm off-centre, 0.25 mm radial play
    _, info = push_down(env, xy, 0.005, steps=40)
    assert info["insertion_depth_mm"] < 1.0
    assert info["outcome"] == "contact"
    env.close()


def test_reward_values_on_constructed_cases(lowdim_env):
    target, entry = lowdim_env.hole_target_pos, lowdim_env.hole_entry_pos
    assert lowdim_env.reward_at(target) == pytest.approx(60.0)  # d = 0, h = 30 -> 2h
    assert lowdim_env.reward_at(entry) == pytest.approx(-30.0)  # d = 30, h = 0 -> -v d + 2*0
    above = entry + np.array([0, 0, 0.01])
    assert lowdim_env.reward_at(above) == pytest.approx(-40.0 - 10.0)  # d = 40, h = -10
    side = target + np.array([0.02, 0, 0])
    assert lowdim_env.reward_at(side) == pytest.approx(-20.0 + 60.0)


def test_outcome_classes(lowdim_env):
    lowdim_env.shape_choices = ["square"]
    info = run_scripted(lowdim_env, ScriptedInserter())
    assert info["outcome"] == "success" and info["is_success"] and info["insertion_depth_mm"] > 30
    lowdim_env.reset()
    for _ in range(3):
        _, _, _, info = lowdim_env.step(np.zeros(3))
    assert info["outcome"] == "failure" and not info["is_success"]
    for key in ("distance_mm", "contact_force_n", "peak_force_n", "step", "insertion_depth_mm"):
        assert key in info


def test_shape_switch_without_hard_reset_and_with(lowdim_env):
    lowdim_env.shape_choices = list(SHAPES)
    shapes_seen = {lowdim_env.reset() and lowdim_env.peg_shape for _ in range(16)}
    assert len(shapes_seen) >= 3
    env = make_env(peg_shape=["circle", "hexagon"], hard_reset=True, seed=5)
    seen = set()
    for _ in range(6):
        env.reset()
        seen.add(env.peg_shape)
        m = env.sim.model
        active = m.geom_contype[env._peg_geoms[env.peg_shape]]
        assert active == 1 and all(m.geom_contype[g] == 0 for s, g in env._peg_geoms.items() if s != env.peg_shape)
    assert seen == {"circle", "hexagon"}
    env.close()


def test_same_seed_same_episode():
    runs = []
    for _ in range(2):
        env = make_env(peg_shape="random", seed=11)
        obs = env.reset()
        traj = [obs["peg_pose"].copy(), obs["ft"].copy()]
        for _ in range(5):
            obs, r, _, _ = env.step(np.array([0.3, -0.2, -0.5]))
            traj += [obs["peg_pose"].copy(), obs["ft"].copy(), np.array([r])]
        runs.append((env.peg_shape, np.concatenate(traj)))
        env.close()
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def _contact_rollout(condition: str) -> np.ndarray:
    """qpos, qvel, ctrl, reward and the F/T read-out of 70 steps: free motion, pushes on the block, an episode
    end (horizon 40) and the reset after it."""
    env = make_env(peg_shape="square", seed=5, horizon=40, condition=condition)
    rng = np.random.default_rng(2)
    env.reset()
    rows = []
    for _ in range(70):
        a = rng.uniform(-1.0, 1.0, 3)
        a[2] = -abs(a[2])  # downwards: the peg reaches the block within the episode
        obs, r, done, info = env.step(a)
        d = env.sim.data
        rows.append(np.concatenate([d.qpos, d.qvel, d.ctrl, [r, info["peak_force_n"]], obs["ft"], obs["peg_pose"]]))
        if done:
            env.reset()
    env.close()
    return np.array(rows)


@pytest.mark.parametrize("condition", ["paper", "uncertain"])
def test_inner_tick_equals_stock(condition):
    """The env's and the controller's per-substep shortcuts (inner-tick ``_pre_action``, slice-read gravity
    compensation, ``minimum/maximum`` clip, float orientation error, ``sqrt(v.dot(v))`` norms) step the same
    physics, bit for bit, as robosuite's and numpy's stock code, through contacts and a reset."""
    from robosuite.environments.robot_env import RobotEnv
    from robosuite.utils import control_utils

    from robosuite_peg.controllers import admittance
    from robosuite_peg.environments import peg_in_hole

    fast = _contact_rollout(condition)
    with stock_substep_code():
        assert peg_in_hole.PegInHoleMultiShape._pre_action is RobotEnv._pre_action
        assert admittance.orientation_error is control_utils.orientation_error
        stock = _contact_rollout(condition)
    assert peg_in_hole.PegInHoleMultiShape._pre_action is not RobotEnv._pre_action  # restored
    assert fast.shape == stock.shape and np.abs(fast[:, -12:-6]).max() > 1.0  # contacts happened (F/T > 1 N)
    np.testing.assert_array_equal(fast, stock)


def _modified_observables_rollout() -> list:
    """Observations of 12 steps with observables off robosuite's defaults: a 50 Hz F/T, a pose sampled
    20 ms late (seeded random delays), a disabled joint-velocity observable."""
    env = make_env(peg_shape="square", seed=3, horizon=100)
    env.modify_observable("ft", "sampling_rate", 50)
    rng = np.random.default_rng(7)
    env.modify_observable("peg_pose", "delayer", lambda: float(rng.uniform(0.0, 0.03)))
    env.modify_observable("robot0_joint_vel", "enabled", False)
    env.reset()
    out = []
    for a in np.random.default_rng(1).uniform(-1.0, 1.0, (12, 3)):
        obs, *_ = env.step(a)
        out.append({k: np.array(v) for k, v in obs.items()})
    env.close()
    return out


def test_observable_fast_path_equals_stock_with_modified_observables():
    """The inline substep path of ``_tick_observables`` samples exactly when robosuite's ``Observable.update``
    would, for other sampling rates, delays and disabled observables too."""
    fast = _modified_observables_rollout()
    with stock_substep_code():
        stock = _modified_observables_rollout()
    assert "robot0_joint_vel" not in fast[0] and len(fast) == len(stock) == 12
    assert not np.array_equal(fast[3]["ft"], fast[4]["ft"])  # the F/T moved while the pose was delayed
    for f, s in zip(fast, stock, strict=True):
        assert f.keys() == s.keys()
        for k in f:
            np.testing.assert_array_equal(f[k], s[k], err_msg=k)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"peg_shape": "star"}, "unknown peg shape"),
        ({"clearance": 0.0}, "clearance"),
        ({"clearance": 0.03}, "clearance"),
        ({"hole_depth": -0.01}, "hole_depth"),
        ({"initial_offset_range": {"xy": (0.1, 0.05)}}, "initial_offset_range"),
        ({"initial_offset_range": {"z": (-0.01, 0.05)}}, "initial_offset_range"),
        ({"initial_offset_range": {"q": (0, 1)}}, "unknown keys"),
        ({"reward_weight": 0}, "reward_weight"),
        ({"action_scale_m": 0.5}, "action_scale_m"),
        ({"sensor_noise": {"rgb": -1}}, "sensor_noise"),
        ({"friction_range": (2, 1)}, "friction_range"),
    ],
)
def test_bad_kwargs_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env(**kwargs)


def test_nan_action_raises_and_leaves_state(lowdim_env):
    lowdim_env.reset()
    lowdim_env.step(np.zeros(3))
    qpos, t, step = lowdim_env.sim.data.qpos.copy(), lowdim_env.sim.data.time, lowdim_env.timestep
    for bad in (np.array([np.nan, 0, 0]), np.array([0, np.inf, 0])):
        with pytest.raises(ValueError, match="NaN or inf"):
            lowdim_env.step(bad)
    with pytest.raises(ValueError, match="shape"):
        lowdim_env.step(np.zeros(4))
    np.testing.assert_array_equal(lowdim_env.sim.data.qpos, qpos)
    assert lowdim_env.sim.data.time == t and lowdim_env.timestep == step


def test_out_of_range_action_is_clipped(lowdim_env):
    lowdim_env.shape_choices = ["square"]
    moves = []
    for a in (np.array([1.0, 0, 0]), np.array([50.0, 0, 0])):
        lowdim_env.reset()
        p0 = lowdim_env.peg_tip_pos.copy()
        lowdim_env.step(a)
        for _ in range(5):
            lowdim_env.step(np.zeros(3))
        moves.append(lowdim_env.peg_tip_pos - p0)
    np.testing.assert_allclose(moves[0], moves[1], atol=3e-4)
    assert abs(moves[0][0] - lowdim_env.action_scale_m) < 0.001


def test_free_space_set_point_is_reached(lowdim_env):
    lowdim_env.shape_choices = ["square"]
    for a in ([0.5, -0.7, 0.2], [-1, 1, -0.5]):
        lowdim_env.reset()
        p0 = lowdim_env.peg_tip_pos.copy()
        lowdim_env.step(np.array(a))
        for _ in range(10):
            lowdim_env.step(np.zeros(3))
        err = lowdim_env.peg_tip_pos - p0 - np.array(a) * lowdim_env.action_scale_m
        assert np.linalg.norm(err) < 0.001


def test_sim_error_ends_episode_as_failure(lowdim_env):
    lowdim_env.reset()
    lowdim_env.sim.data.qvel[:] = 1e12  # an exploding state
    _, reward, done, info = lowdim_env.step(np.zeros(3))
    assert info["outcome"] == "failure" and "sim_error" in info and done
    assert np.isfinite(reward)
