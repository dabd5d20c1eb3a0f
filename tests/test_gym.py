"""The Gymnasium boundary: spaces, check_env, terminated/truncated, seeding, obs modes."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import robosuite_peg
from robosuite_peg.policies import ScriptedInserter

# Expected warnings (explicit allow-list):
ALLOWED = (
    # Gymnasium's checker: pose / force / depth Boxes are unbounded by design (physical quantities).
    "infinity",
    # SB3: the Dict space carries uint8 images *and* a float depth map (not an image space for SB3).
    "image",
)


def _check(checker, env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        checker(env)
    bad = [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED)]
    assert not bad, bad


@pytest.mark.parametrize("obs_mode", ["flat", "dict"])
def test_check_env_passes(obs_mode):
    # Through gymnasium.make so the env has a spec (the render check needs it); check the env itself.
    env = gymnasium.make(robosuite_peg.GYM_ID, obs_mode=obs_mode, seed=0, render_mode="rgb_array").unwrapped
    _check(gym_check_env, env)
    _check(sb3_check_env, env)
    env.close()


@pytest.mark.slow  # check_env per condition (~3 s each; the paper condition's check_env stays fast)
@pytest.mark.parametrize("condition", ["uncertain", "tight"])
def test_condition_gym_ids_pass_check_env(condition):
    env = gymnasium.make(robosuite_peg.GYM_IDS[condition], seed=0, render_mode="rgb_array").unwrapped
    assert env.robosuite_env.condition == condition
    assert env.action_space.shape == ((4,) if condition == "tight" else (3,))
    _check(gym_check_env, env)
    _check(sb3_check_env, env)
    env.close()


def test_gymnasium_make_and_spaces():
    env = gymnasium.make(robosuite_peg.GYM_ID, peg_shape="square")
    obs, info = env.reset(seed=0)
    assert env.observation_space.dtype == np.float32 and obs.dtype == np.float32 and obs.shape == (12,)
    assert env.action_space.dtype == np.float32
    assert env.unwrapped.peg_shape == "square" and env.unwrapped.action_scale_m == pytest.approx(0.01)
    assert env.unwrapped.hole_target_pos.shape == (3,) and env.unwrapped.peg_tip_pos.shape == (3,)
    assert env.unwrapped.robosuite_env.__class__.__name__ == "PegInHoleMultiShape"
    assert env.metadata["render_modes"] == ["rgb_array"]
    env.close()


def test_dict_mode_keys():
    env = robosuite_peg.make_gym_env(obs_mode="dict", seed=0)
    obs, _ = env.reset(seed=1)
    assert set(obs) == {"peg_pose", "ft", "workspace_image", "workspace_depth"}
    assert obs["workspace_image"].dtype == np.uint8 and obs["workspace_depth"].dtype == np.float32
    assert env.observation_space.contains(obs)
    env.close()


def test_terminated_on_success_truncated_at_horizon():
    env = robosuite_peg.make_gym_env(seed=0, horizon=200)
    env.reset(seed=3)
    policy = ScriptedInserter()
    obs, terminated, truncated = None, False, False
    for _ in range(200):
        obs, r, terminated, truncated, info = env.step(policy(env.unwrapped, obs[6:] if obs is not None else None))
        if terminated or truncated:
            break
    assert terminated and not truncated and info["is_success"]
    env.close()
    env = robosuite_peg.make_gym_env(seed=0, horizon=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(3))[2:4] for _ in range(5)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])
    env.close()


def test_same_seed_same_episode_different_seed_differs():
    env = robosuite_peg.make_gym_env(peg_shape="random", seed=0)

    def rollout(seed):
        obs, info = env.reset(seed=seed)
        out = [obs]
        for _ in range(4):
            out.append(env.step(np.array([0.2, 0.1, -0.3], dtype=np.float32))[0])
        return info["peg_shape"], np.concatenate(out)

    a, b, c = rollout(7), rollout(7), rollout(8)
    assert a[0] == b[0]
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    env.close()


def test_bad_obs_mode():
    with pytest.raises(ValueError, match="obs_mode"):
        robosuite_peg.make_gym_env(obs_mode="pixels")


def test_render_grows_the_small_offscreen_buffer_and_camera_still_works():
    """The offscreen buffer starts at the camera size (128); a 256 render must grow it, and the
    128x128 camera frames afterwards must still be real pictures."""
    env = gymnasium.make(robosuite_peg.GYM_ID, obs_mode="dict", seed=0, render_mode="rgb_array").unwrapped
    try:
        obs, _ = env.reset(seed=0)
        before = obs["workspace_image"].astype(int)
        assert env.env.sim.model._model.vis.global_.offwidth == 128
        frame = env.render()
        assert frame.shape == (256, 256, 3) and frame.std() > 10
        obs, *_ = env.step(np.zeros(3, dtype=np.float32))
        after = obs["workspace_image"].astype(int)
        assert after.shape == (128, 128, 3) and after.std() > 10
        assert np.abs(after - before).mean() < 10  # same scene, not garbage from the resized context
    finally:
        env.close()
