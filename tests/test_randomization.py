"""The ``randomized`` condition: camera extrinsics jitter, lighting and dynamics spread per episode, drawn
without moving ``env.rng`` (paired with ``uncertain``), recorded in the episode's model and replayed bit for bit."""

import math

import gymnasium
import numpy as np
import pytest
from conftest import make_env

from robosuite_peg.environments import randomization
from robosuite_peg.environments.gym_env import GYM_IDS
from robosuite_peg.environments.peg_in_hole import CONDITIONS


def _camera(env):
    m = env.sim.model
    i = m.camera_name2id(randomization.CAMERA)
    return np.array(m.cam_pos[i]), np.array(m.cam_quat[i])


def _angle(q1, q2) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


def test_randomized_is_uncertain_plus_the_spread():
    rand, unc = CONDITIONS["randomized"], CONDITIONS["uncertain"]
    assert {k: v for k, v in rand.items() if k != "randomization"} == {k: v for k, v in unc.items() if k != "randomization"}
    assert unc["randomization"] is None and rand["randomization"] == randomization.DEFAULT_RANDOMIZATION
    assert GYM_IDS["randomized"] == "robosuite_peg/PegInHoleRandomized-v0"
    env = gymnasium.make(GYM_IDS["randomized"]).unwrapped
    assert env.robosuite_env.randomizer.spread["camera_pos_m"] == randomization.DEFAULT_RANDOMIZATION["camera_pos_m"]
    env.close()


def test_spread_within_its_ranges_and_paired_with_uncertain():
    """Every draw lies in its range, changes per episode, reaches the controller, and leaves the episode's
    other draws (hole, start, in-hand error) those of ``uncertain`` with the same seed."""
    rand, unc = make_env(condition="randomized", seed=5), make_env(condition="uncertain", seed=5)
    nominal_pos, nominal_quat = _camera(unc)
    nominal_damping = np.array(unc.sim.model.dof_damping[unc._arm_dofs])
    s = randomization.DEFAULT_RANDOMIZATION
    cams, gains = [], []
    for _ in range(12):
        rand.reset()
        unc.reset()
        np.testing.assert_array_equal(rand.hole_pose, unc.hole_pose)
        np.testing.assert_array_equal(rand.start_pos, unc.start_pos)
        assert rand.in_hand_error == unc.in_hand_error
        pos, quat = _camera(rand)
        assert np.abs(pos - nominal_pos).max() <= s["camera_pos_m"] + 1e-12
        assert _angle(quat, nominal_quat) <= s["camera_rot_rad"] + 1e-9
        ratio = rand.sim.model.dof_damping[rand._arm_dofs] / nominal_damping
        assert np.all(np.abs(ratio - 1.0) <= s["joint_damping"] + 1e-12)
        g = rand.episode_info["controller_gain_scale"]
        assert np.all(np.abs(g - 1.0) <= s["controller_gain"] + 1e-12)
        np.testing.assert_allclose(rand.controller.kp, unc.controller.kp * g[0])
        np.testing.assert_allclose(rand.controller.adm_stiffness, unc.controller.adm_stiffness * g[1])
        np.testing.assert_allclose(rand.controller.adm_damping, unc.controller.adm_damping * math.sqrt(g[1]))
        cams.append(pos)
        gains.append(g)
        np.testing.assert_array_equal(_camera(unc)[0], nominal_pos)  # uncertain's camera stays
    assert np.ptp(np.array(cams), axis=0).min() > 1e-3 and np.ptp(np.array(gains), axis=0).min() > 0.02
    for env in (rand, unc):
        env.close()


def test_same_seed_same_spread():
    a, b = make_env(condition="randomized", seed=8), make_env(condition="randomized", seed=8)
    for _ in range(2):
        a.reset()
        b.reset()
        for k, v in a.episode_info.items():
            np.testing.assert_array_equal(np.asarray(v), np.asarray(b.episode_info[k]), err_msg=k)
    a.close()
    b.close()


def test_episode_record_replays_the_spread_bit_for_bit():
    """(episode XML, state, actions) replays a randomized episode exactly, camera images included: the camera,
    lights and damping are in the model text, the controller factors in its ``<numeric>``."""
    kw = dict(condition="randomized", sensor_noise=None, use_camera_obs=True, camera_heights=32, camera_widths=32)
    env = make_env(seed=2, **kw)
    env.reset()
    xml, state = env.episode_xml(), env.sim.get_state().flatten()
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 3))
    recorded = [env.step(a)[0] for a in actions]
    other = make_env(seed=11, **kw)
    other.reset()
    other.reset_from_xml_string(xml)
    other.sim.set_state_from_flattened(state)
    other.sim.forward()
    np.testing.assert_array_equal(other.episode_info["controller_gain_scale"], env.episode_info["controller_gain_scale"])
    np.testing.assert_array_equal(_camera(other)[0], _camera(env)[0])
    for a, obs in zip(actions, recorded, strict=True):
        replayed = other.step(a)[0]
        for key in ("peg_pose", "ft", "workspace_image", "workspace_depth"):
            np.testing.assert_array_equal(replayed[key], obs[key], err_msg=key)
    # The next random episode of the read-back env perturbs the nominal camera, not the recorded one.
    other.deterministic_reset = False
    other.reset()
    nominal = make_env(seed=0, condition="uncertain")
    assert np.abs(_camera(other)[0] - _camera(nominal)[0]).max() <= randomization.DEFAULT_RANDOMIZATION["camera_pos_m"] + 1e-12
    for e in (env, other, nominal):
        e.close()


def test_a_fixed_bump_moves_the_camera_by_exactly_it():
    nominal = make_env(condition="uncertain", seed=1)
    pos0, quat0 = _camera(nominal)
    shifted = make_env(condition="uncertain", seed=1, randomization={"camera_bias_m": [0.0, 0.005, 0.0]})
    turned = make_env(condition="uncertain", seed=1, randomization={"camera_bias_rad": [0.0, math.radians(1.0), 0.0]})
    for _ in range(2):
        shifted.reset()
        turned.reset()
        np.testing.assert_allclose(_camera(shifted)[0], pos0 + [0.0, 0.005, 0.0], atol=1e-12)
        np.testing.assert_allclose(_camera(shifted)[1], quat0, atol=1e-12)
        assert _angle(_camera(turned)[1], quat0) == pytest.approx(math.radians(1.0), abs=1e-9)
        np.testing.assert_allclose(shifted.episode_info["controller_gain_scale"], [1.0, 1.0])
    for e in (nominal, shifted, turned):
        e.close()


@pytest.mark.parametrize(
    "value, match",
    [
        ({"camera_pos_m": 0.5}, r"randomization\['camera_pos_m'\]=0.5 must be a number in \[0, 0.02\]"),
        ({"camera_rot_rad": -0.1}, r"camera_rot_rad"),
        ({"controller_gain": "big"}, r"controller_gain"),
        ({"camera_jitter": 0.01}, r"unknown keys \['camera_jitter'\]; valid keys are"),
        ({"camera_bias_m": [0.0, 0.05, 0.0]}, r"camera_bias_m.*norm <= 0.02"),
        ({"camera_bias_m": [0.0, 0.05]}, r"camera_bias_m.*3 numbers"),
        (0.01, "must be None or a dict"),
    ],
)
def test_bad_randomization_raises(value, match):
    with pytest.raises(ValueError, match=match):
        make_env(condition="uncertain", randomization=value)


def test_camera_probes_and_the_harder_world_presets():
    """The bumped-camera probes add the bump to the condition's own spread; the presets name the states
    and conditions of issue 29's tables."""
    from robosuite_peg.study.config import PRESETS, PROBES

    kwargs, probe = PROBES["camera_5mm_1deg"].settings("randomized")
    assert probe == {} and kwargs["randomization"] == {**randomization.DEFAULT_RANDOMIZATION, "camera_bias_m": [0.0, 0.005, 0.0],
                                                       "camera_bias_rad": [0.0, 0.0, math.radians(1.0)]}
    kwargs, _ = PROBES["camera_5mm"].settings("uncertain")
    assert kwargs["randomization"] == {"camera_bias_m": [0.0, 0.005, 0.0], "camera_bias_rad": [0.0, 0.0, 0.0]}
    env = make_env(condition="uncertain", seed=3, **kwargs)
    plain = make_env(condition="uncertain", seed=3)
    env.reset()
    plain.reset()
    np.testing.assert_allclose(_camera(env)[0], _camera(plain)[0] + [0.0, 0.005, 0.0], atol=1e-12)
    np.testing.assert_array_equal(env.sim.model.light_diffuse, plain.sim.model.light_diffuse)  # nothing else moves
    np.testing.assert_array_equal(env.start_pos, plain.start_pos)
    assert PROBES["randomized"].settings("uncertain")[0] == {"randomization": randomization.DEFAULT_RANDOMIZATION}
    tight, rand = PRESETS["tight"], PRESETS["randomized"]
    assert tight.conditions == ("tight",) and tight.states == ("fusion_hole_yaw", "fusion_hole_yaw_no_ft", "pose_ft", "privileged")
    assert rand.conditions == ("uncertain", "randomized") and "camera_5mm_1deg" in rand.probes
    for e in (env, plain):
        e.close()
