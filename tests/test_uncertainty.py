"""Uncertainty that needs eyes and touch: named conditions, a moving hole, in-hand error, tight
chamfered fits, n-gon shapes, the placement seam and the privileged scripted inserter under them."""

import math

import gymnasium
import numpy as np
import pytest
from conftest import SHAPES, benchmark_module, make_env

from robosuite_peg.environments import placement
from robosuite_peg.environments.gym_env import GYM_IDS
from robosuite_peg.environments.peg_in_hole import CONDITIONS
from robosuite_peg.models import shapes
from robosuite_peg.models.arenas import HOLE_XY
from robosuite_peg.policies import ScriptedInserter

fit_checks = benchmark_module("contact_fit")  # benchmarks/contact_fit.py: the contact self-tests


def run_episode(env, policy, max_steps=200):
    obs = env.reset()
    policy.reset()
    peak, info = 0.0, {}
    for _ in range(max_steps):
        obs, _, done, info = env.step(policy(env, obs["ft"]))
        peak = max(peak, info["peak_force_n"])
        if info["is_success"] or done:
            break
    return info, peak


@pytest.fixture(scope="module")
def uncertain_env():
    env = make_env(condition="uncertain", peg_shape="random")
    yield env
    env.close()


# ------------------------------------------------------------------------------------------ conditions


@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_each_condition_builds_and_steps(condition):
    env = make_env(condition=condition)
    obs = env.reset()
    assert env.condition == condition
    action = np.zeros(env.action_dim)
    action[2] = -0.5
    for _ in range(3):
        obs, reward, done, info = env.step(action)
    assert np.all(np.isfinite(obs["peg_pose"])) and np.isfinite(reward)
    assert env.action_dim == (4 if CONDITIONS[condition]["action_space"] == "xyz_yaw" else 3)
    env.close()


def test_paper_condition_keeps_todays_task():
    """Pinned from the code before conditions existed (same seed: same shapes, starts, frictions)."""
    env = make_env(peg_shape="random", seed=0)
    assert env.clearance == 0.002 and env.chamfer_m == 0.0 and env.hole_pose_range is None
    assert env.peg_offset_range is None and env.action_dim == 3
    assert env.offset_range_xy == (0.06, 0.10) and env.offset_range_z == (0.06, 0.10)
    pinned = [
        ("hexagon", [0.015347102170475344, 0.09988839743156844, 0.9374216793792278], 0.6692310668887523),
        ("triangle", [-0.1335164490202853, -0.07566476002112645, 0.9190863037413353], 0.6565800181198181),
        ("hexagon", [0.016182073592861126, -0.06794052178037022, 0.9332132954394741], 0.3312127806386458),
    ]
    for shape, start, friction in pinned:
        env.reset()
        assert env.peg_shape == shape
        np.testing.assert_allclose(env.start_pos, start, atol=1e-12)
        assert env.episode_info["friction"] == pytest.approx(friction, abs=1e-12)
        np.testing.assert_allclose(env.hole_pose, [HOLE_XY[0], HOLE_XY[1], 0.0])
        np.testing.assert_allclose(env.peg_tip_pos, env.start_pos, atol=1e-5)
    env.close()


def test_moving_hole_and_tight_fit_split_uncertain():
    """The two single-uncertainty conditions are ``uncertain``'s halves: each takes its own share of
    ``uncertain``'s values and the paper's for the rest, so a study can tell what the eyes and the touch buy."""
    eyes = ("hole_pose_range",)
    touch = ("clearance", "chamfer_m", "peg_offset_range", "sensor_noise")
    paper, unc = CONDITIONS["paper"], CONDITIONS["uncertain"]
    for name, own in (("moving_hole", eyes), ("tight_fit", touch)):
        cond = CONDITIONS[name]
        assert set(cond) == set(unc)
        assert {k: cond[k] for k in own} == {k: unc[k] for k in own}, name
        assert {k: cond[k] for k in cond if k not in own} == {k: paper[k] for k in cond if k not in own}, name
    moving = make_env(condition="moving_hole", seed=4)
    holes = []
    for _ in range(3):
        moving.reset()
        holes.append(moving.hole_pose[:2].copy())
    assert moving.clearance == 0.002 and np.ptp(np.array(holes), axis=0).max() > 1e-3  # the hole moves
    moving.close()
    fit = make_env(condition="tight_fit", seed=4)
    fit.reset()
    assert fit.clearance == 0.0005 and fit.chamfer_m == 0.001
    np.testing.assert_allclose(fit.hole_pose, [HOLE_XY[0], HOLE_XY[1], 0.0])  # the hole stays
    fit.close()
    assert set(GYM_IDS) == set(CONDITIONS)


def test_explicit_kwargs_override_the_condition():
    env = make_env(condition="uncertain", clearance=0.001, hole_pose_range=None)
    assert env.clearance == 0.001 and env.hole_pose_range is None
    assert env.chamfer_m == CONDITIONS["uncertain"]["chamfer_m"]
    env.close()


# ------------------------------------------------------------------------------------------ hole pose


def test_hole_pose_is_uniform_over_its_range(uncertain_env):
    r = CONDITIONS["uncertain"]["hole_pose_range"]["xy"]
    poses = []
    for _ in range(200):
        uncertain_env.reset()
        poses.append(uncertain_env.hole_pose)
        # The block, the target and the set-point box follow the hole.
        block = uncertain_env._block_bodies[uncertain_env.peg_shape]
        np.testing.assert_allclose(uncertain_env.sim.data.xpos[block][:2], uncertain_env.hole_pose[:2], atol=1e-12)
        rel = uncertain_env.start_pos - uncertain_env.hole_entry_pos
        assert np.all(np.abs(rel[:2]) >= 0.06 - 1e-9) and np.all(np.abs(rel[:2]) <= 0.10 + 1e-9)
        lo, hi = uncertain_env.controller.position_limits
        np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, uncertain_env.hole_pose[:2], atol=1e-12)
    off = np.array(poses)[:, :2] - np.asarray(HOLE_XY)
    assert np.all(np.abs(off) <= r) and np.abs(off).max() > 0.9 * r
    # Uniform on [-r, r]: mean 0 (+-4 standard errors), variance r^2 / 3 (+-25 %), each quarter ~ 1/4.
    assert np.all(np.abs(off.mean(axis=0)) < 4 * r / math.sqrt(3 * len(off)))
    np.testing.assert_allclose(off.var(axis=0), r**2 / 3, rtol=0.25)
    quarters = np.histogram(off[:, 0], bins=4, range=(-r, r))[0]
    assert quarters.min() > 30


def test_only_the_camera_sees_the_hole_pose():
    # use_object_obs=False: no privileged ground truth (hole_pos, ...), which shows the hole by design.
    env = make_env(condition="uncertain", use_camera_obs=True, use_object_obs=False, seed=3)
    start = env.arena.entry_pos + np.array([0.07, -0.08, 0.07])
    obs = []
    for dx in (-0.015, 0.015):
        env.rng = np.random.default_rng(7)
        np.random.seed(7)
        env.set_next_hole_pose([HOLE_XY[0] + dx, HOLE_XY[1], 0.0])
        env.set_next_start(start)
        obs.append(env.reset())
    a, b = obs
    lowdim = [k for k in a if not k.startswith("workspace_")]
    for k in lowdim:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert np.abs(a["workspace_image"].astype(int) - b["workspace_image"]).mean() > 0.5
    env.close()


def test_same_seed_same_hole_pose_and_episode():
    runs = []
    for _ in range(2):
        env = make_env(condition="uncertain", peg_shape="random", seed=11)
        rows = []
        for _ in range(3):
            obs = env.reset()
            for _ in range(5):
                obs, _, _, _ = env.step([0.3, -0.2, -0.5])
            rows.append((env.hole_pose, env.in_hand_error.xy, obs["peg_pose"], obs["ft"]))
        runs.append(rows)
        env.close()
    for ra, rb in zip(*runs, strict=True):
        for a, b in zip(ra, rb, strict=True):
            np.testing.assert_array_equal(a, b)


def test_hole_pose_reset_option_and_property():
    genv = gymnasium.make(GYM_IDS["uncertain"]).unwrapped
    pose = [HOLE_XY[0] + 0.01, HOLE_XY[1] - 0.02, 0.0]
    genv.reset(seed=0, options={"hole_pose": pose, "start_offset": [0.07, 0.07, 0.08]})
    task = genv.robosuite_env
    np.testing.assert_allclose(task.hole_pose, pose)
    np.testing.assert_allclose(task.start_pos - task.hole_entry_pos, [0.07, 0.07, 0.08], atol=1e-12)
    np.testing.assert_allclose(task.hole_target_pos, task.hole_entry_pos - [0, 0, 0.03])
    genv.reset(seed=1)
    assert not np.allclose(task.hole_pose, pose)  # one episode only
    genv.close()


# ------------------------------------------------------------------------------------------ in-hand error


def test_in_hand_error_moves_the_true_tip_not_peg_pose():
    env = make_env(peg_offset_range={"xy": 0.002, "tilt": math.radians(1.0)}, seed=5)
    seen = []
    for _ in range(5):
        obs = env.reset()
        err = env.in_hand_error
        seen.append(err.xy)
        assert max(map(abs, err.xy)) <= 0.002 and max(map(abs, err.tilt)) <= math.radians(1.0)
        # The start places the true tip; the nominal tip (what peg_pose reads) is off by the in-hand error.
        np.testing.assert_allclose(env.peg_tip_pos, env.start_pos, atol=1e-5)
        nominal = env.sim.data.site_xpos[env._nominal_tip_site]
        lateral = np.linalg.norm((env.peg_tip_pos - nominal)[:2])
        expected = np.hypot(*err.xy)
        assert lateral == pytest.approx(expected, abs=env.peg_length * math.radians(1.5) + 1e-5)
        # The tool is in the nominal orientation: peg_pose reads no tilt even though the peg is tilted.
        np.testing.assert_allclose(obs["peg_pose"][3:5], 0.0, atol=1e-4)
        # Free space F/T still reads ~0 with the moved mass.
        assert np.linalg.norm(env.ft_true[:3]) < 0.05
    assert len(set(seen)) == 5
    env.close()


# ------------------------------------------------------------------------------------------ tight fits


@pytest.mark.parametrize("clearance", [0.0005, 0.0001])
def test_contact_self_tests_at_tight_fits(clearance):
    env = fit_checks.make_fit_env(clearance, 0.001)
    press = fit_checks.press_block_top(env)
    assert press.force_n > 15.0
    assert press.sink_mm_per_20n <= 0.1
    aligned = fit_checks.insert_from(env, 0.0)
    assert aligned.depth_mm > 30.0 and aligned.peak_force_10hz_n < 5.0
    blocked = fit_checks.insert_from(env, clearance / 2 + 0.001 + 0.001)
    assert blocked.depth_mm < 1.0
    env.close()


def test_chamfer_catches_an_offset_the_square_edge_does_not():
    offset = 0.0008  # beyond the 0.25 mm radial play, inside a 1 mm chamfer
    square_edged = fit_checks.make_fit_env(0.0005, 0.0)
    chamfered = fit_checks.make_fit_env(0.0005, 0.001)
    assert fit_checks.insert_from(square_edged, offset).depth_mm < 1.0
    assert fit_checks.insert_from(chamfered, offset).depth_mm > 30.0
    square_edged.close()
    chamfered.close()


# ------------------------------------------------------------------------------------------ shapes


@pytest.mark.slow  # builds the n-gon model and runs scripted episodes (~4 s)
def test_ngon_shapes_build_and_the_scripted_inserter_solves_them():
    env = make_env(peg_shape=["pentagon", "ngon:7", "octagon"], sensor_noise=None, seed=2)
    assert set(env.model_shapes) >= {"pentagon", "ngon:7", "octagon", *SHAPES}
    policy = ScriptedInserter()
    seen = set()
    for _ in range(4):
        info, _ = run_episode(env, policy)
        seen.add(env.peg_shape)
        assert info["is_success"], (env.peg_shape, info)
    assert len(seen) >= 2
    env.close()


def test_ngon_names_are_canonical():
    assert shapes.validate_shape("ngon:4") == "square"
    assert shapes.validate_shape("ngon:5") == "pentagon"
    assert shapes.validate_shape("ngon:9") == "ngon:9"
    with pytest.raises(ValueError, match="ngon:N"):
        shapes.validate_shape("ngon:40")
    with pytest.raises(ValueError, match="unknown peg shape"):
        shapes.validate_shape("star")


# ------------------------------------------------------------------------------------------ scripted


@pytest.mark.slow
@pytest.mark.parametrize("shape", SHAPES)
def test_scripted_inserter_under_uncertainty(shape):
    env = make_env(condition="uncertain", peg_shape=shape, seed=21)
    policy = ScriptedInserter()
    results = [run_episode(env, policy) for _ in range(10)]
    assert sum(info["is_success"] for info, _ in results) >= 10 * 0.95
    assert np.median([peak for _, peak in results]) <= 30.0
    env.close()


@pytest.mark.slow  # a scripted episode into a yawed hole (~3 s)
def test_scripted_inserter_turns_to_a_yawed_hole():
    env = make_env(condition="tight", peg_shape="square", seed=4)
    policy = ScriptedInserter()
    for yaw in (math.radians(4.5), -math.radians(3.0)):
        env.set_next_hole_pose([HOLE_XY[0], HOLE_XY[1], yaw])
        info, peak = run_episode(env, policy)
        assert info["is_success"], info
        assert abs(env.peg_yaw - yaw) < math.radians(0.5)
        # peg_pose's yaw is about world +z too (the action's and the hole pose's axis).
        assert abs(float(env.peg_pose()[5]) - yaw) < math.radians(0.5)
    env.close()


# ------------------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"condition": "easy"}, "valid conditions"),
        ({"hole_pose_range": {"xy": 0.2}}, r"hole_pose_range\['xy'\]"),
        ({"hole_pose_range": {"xy": 0.01, "z": 0.01}}, "unknown keys"),
        ({"hole_pose_range": {"yaw": -0.1}}, r"hole_pose_range\['yaw'\]"),
        ({"hole_pose_range": 0.01}, "must be None or a dict"),
        ({"peg_offset_range": {"xy": 0.01}}, r"peg_offset_range\['xy'\]"),
        ({"peg_offset_range": {"tilt": float("nan")}}, r"peg_offset_range\['tilt'\]"),
        ({"chamfer_m": 0.01}, "chamfer_m"),
        ({"chamfer_m": -0.001}, "chamfer_m"),
        ({"action_space": "xyzrpy"}, "valid action spaces"),
        ({"action_scale_rad": 0.0}, "action_scale_rad"),
        ({"peg_shape": "ngon:2"}, "ngon:N"),
    ],
)
def test_bad_uncertainty_kwargs_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env(**kwargs)


def test_bad_reset_options_and_action_dims(lowdim_env):
    with pytest.raises(ValueError, match="hole_pose"):
        lowdim_env.set_next_hole_pose([HOLE_XY[0] + 0.2, 0.0, 0.0])
    with pytest.raises(ValueError, match="hole_pose"):
        lowdim_env.set_next_hole_pose([0.0, 0.0])
    with pytest.raises(ValueError, match="start_offset"):
        lowdim_env.set_next_start(offset=[0.005, 0.0, -0.01])  # below the top, not in the hole
    lowdim_env.reset()
    qpos = np.array(lowdim_env.sim.data.qpos)
    with pytest.raises(ValueError, match=r"expected \(3,\)"):
        lowdim_env.step([0.0, 0.0, 0.0, 0.1])
    np.testing.assert_array_equal(lowdim_env.sim.data.qpos, qpos)
    genv = gymnasium.make(GYM_IDS["paper"]).unwrapped
    with pytest.raises(ValueError, match="valid options"):
        genv.reset(options={"hole": [0, 0, 0]})
    genv.close()
    tight = make_env(condition="tight")
    tight.reset()
    with pytest.raises(ValueError, match=r"expected \(4,\)"):
        tight.step([0.0, 0.0, 0.0])
    tight.close()


def test_placement_sampler_draw_order_and_kinds():
    sampler = placement.PlacementSampler(HOLE_XY, {"xy": 0.01, "yaw": 0.05}, (0.06, 0.1), (0.06, 0.1), {"xy": 0.001, "tilt": 0.0})
    a, b = np.random.default_rng(0), np.random.default_rng(0)
    assert np.array_equal(sampler.hole_pose(a), sampler.hole_pose(b))
    entry = np.array([HOLE_XY[0], HOLE_XY[1], 0.85])
    inside = sampler.start(a, entry, "inside", inside_radius_m=0.0002)
    assert np.hypot(*(inside - entry)[:2]) <= 0.0002 and inside[2] < entry[2]
    around = sampler.start(a, entry, "around", around_xy_m=0.02)
    assert np.all(np.abs((around - entry)[:2]) <= 0.02) and around[2] > entry[2]
    with pytest.raises(ValueError, match="valid kinds"):
        sampler.start(a, entry, "nowhere")
    fixed = placement.PlacementSampler(HOLE_XY, None, (0.06, 0.1), (0.06, 0.1))
    state = np.random.default_rng(1)
    before = state.bit_generator.state
    np.testing.assert_array_equal(fixed.hole_pose(state), [HOLE_XY[0], HOLE_XY[1], 0.0])
    assert fixed.in_hand(state) == placement.InHandError()
    assert state.bit_generator.state == before  # no draw: the paper condition's episodes are unchanged
