"""Minimum-jerk trajectory alone, and the admittance controller's registration and validation."""

import inspect
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import robosuite
from robosuite.controllers import ALL_PART_CONTROLLERS, load_composite_controller_config
from robosuite.controllers.composite.composite_controller import REGISTERED_COMPOSITE_CONTROLLERS_DICT

from robosuite_peg.controllers import CONFIG_PATH, MinJerkTrajectory, load_admittance_config

# The push experiments (``benchmarks/controller_experiments.py``) are not in the installed package.
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))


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


def test_json_and_parameter_table_agree():
    """The packaged JSON sets only robosuite's own keys (the part type, the gripper) and parameters at the
    table's defaults; the controller's keywords and their defaults are the table's."""
    from robosuite_peg.controllers import admittance
    from robosuite_peg.controllers.parameters import _ROBOSUITE_KEYS, DEFAULTS, PARAMETER_TABLE, PARAMETERS

    with open(CONFIG_PATH) as f:
        raw = json.load(f)
    arm = raw["body_parts"]["arms"]["right"]
    assert raw["type"] == "ADMITTANCE" and arm["type"] == admittance.PART_TYPE and "gripper" in arm
    assert set(arm) <= PARAMETERS | _ROBOSUITE_KEYS
    for key in set(arm) & PARAMETERS:
        assert arm[key] == DEFAULTS[key], key
    admittance.validate_config(arm)
    assert admittance.PARAMETERS == PARAMETERS == set(PARAMETER_TABLE)
    signature = inspect.signature(admittance.AdmittanceController).parameters
    assert {k: signature[k].default for k in PARAMETERS} == DEFAULTS
    for param in PARAMETER_TABLE.values():  # every default passes its own check
        if param.check is not None:
            param.check(param.name, param.default, 3)
        assert param.name in admittance.AdmittanceController.__doc__


@pytest.mark.parametrize(
    "override, key",
    [({"kp": -1}, "kp"), ({"admittance_stiffness": 0}, "admittance_stiffness"), ({"admittance_mass": [1, 2]}, "admittance_mass"),
     ({"kpp": 3}, "kpp"), ({"output_max": [0.01, 0.01]}, "output_max"), ({"force_limit": 0}, "force_limit"),
     ({"control_mode": "position_yaw", "output_max": [0.01] * 3}, "output_max"), ({"control_mode": "yaw"}, "control_mode"),
     ({"limit_retreat_direction": "sideways"}, "limit_retreat_direction")],
)
def test_bad_config_names_the_key(override, key):
    with pytest.raises(ValueError, match=key):
        load_admittance_config(robot="UR5e", **override)


@pytest.mark.parametrize(
    "key, value, valid",
    [("contact_speed_limit", -0.01, r"\[0, inf\) m/s"), ("contact_speed_limit", float("nan"), r"\[0, inf\) m/s"),
     ("contact_speed_limit", float("inf"), r"\[0, inf\) m/s"), ("slow_zone_speed", -1, r"\[0, inf\) m/s"),
     ("slow_zone_speed", "fast", r"\[0, inf\) m/s"), ("contact_force_threshold", -1.0, r"\[0.0, inf\] N"),
     ("contact_force_threshold", float("nan"), r"\[0.0, inf\] N"), ("slow_zone_height", -0.001, r"\[0.0, inf\] m"),
     ("force_limit_band", 0.0, r"\(0.0, 1.0\]"), ("force_limit_band", 1.2, r"\(0.0, 1.0\]"),
     ("force_limit_band", float("nan"), r"\(0.0, 1.0\]")],
)
def test_bad_thresholds_and_speed_limits_name_the_value_and_range(key, value, valid):
    with pytest.raises(ValueError, match=rf"{key}=.*{valid}"):
        load_admittance_config(robot="UR5e", **{key: value})


def test_speed_limits_off_values_are_accepted():
    for value in (None, 0, 0.0):
        load_admittance_config(robot="UR5e", contact_speed_limit=value, slow_zone_speed=value)
    load_admittance_config(robot="UR5e", force_limit_band=1.0, contact_force_threshold=0.0, slow_zone_height=0.0)


def test_ramp_segments_join_at_constant_velocity():
    """Consecutive ramps (the speed-limited reference) move at one speed, with no stop between them."""
    traj = MinJerkTrajectory(ndim=1, duration=0.1, n_ticks=50)
    traj.reset(np.zeros(1))
    velocities = []
    for k in range(3):
        traj.set_ramp(np.array([0.003 * (k + 1)]))
        velocities += [traj.next()[1][0] for _ in range(50)]
    np.testing.assert_allclose(velocities, 0.03, rtol=1e-9)
    np.testing.assert_array_equal(traj.pos, [0.003 * 3])  # lands exactly on the goal
    traj.set_goal(np.array([0.010]))  # a min-jerk segment from the moving state brings it to rest
    for _ in range(50):
        pos, vel, _ = traj.next()
    np.testing.assert_allclose([pos[0], vel[0]], [0.010, 0.0], atol=1e-12)


def test_stock_osc_still_works_for_lift():
    env = robosuite.make("Lift", robots="UR5e", has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False)
    env.reset()
    assert env.robots[0].part_controllers["right"].name.startswith("OSC")
    env.step(np.zeros(env.action_dim))
    env.close()


# ---------------------------------------------------------------------------- on the UR5e


@pytest.fixture(scope="module")
def adm_env():
    from controller_experiments import make_push_env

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
    reported by ``peak_n`` and discussed in ``benchmarks/controller_experiments.py``.
    """
    from controller_experiments import block_push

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
    from controller_experiments import block_push, make_push_env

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


@pytest.mark.slow  # two Lift rollouts (~6 s)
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


# ---------------------------------------------------------------------------- contact forces (issue 12)


@pytest.fixture(scope="module")
def push25_env():
    from controller_experiments import PUSH_25N_OVERRIDES, make_push_env

    env = make_push_env("admittance", overrides=PUSH_25N_OVERRIDES)
    yield env
    env.close()


def test_sustained_25n_push_neither_drifts_nor_chatters(push25_env):
    """Straight down on the block top at full action for 30 steps, held at the 25 N force limit:
    the tip moves <= 2 mm sideways and the end-of-step force is within 20 % of the step mean."""
    from controller_experiments import top_push

    res = top_push(push25_env, steps=30)
    assert res.mean_n[-10:].mean() > 20.0, f"it did not push: {res.mean_n[-10:].round(1)} N"
    assert res.mean_n.max() < 1.2 * 25.0
    assert res.drift_mm[-1] <= 2.0, f"drift {res.drift_mm[-1]:.2f} mm"
    assert len(res.steady()) >= 15
    assert res.chatter() <= 0.20, f"end/mean {res.end_over_mean().round(2)}"


def test_default_push_on_block_top_neither_drifts_nor_chatters(adm_env):
    """The same push with the packaged config (the set-point box bounds it near 11 N)."""
    from controller_experiments import top_push

    res = top_push(adm_env, steps=30)
    assert res.mean_n[-10:].mean() > 5.0
    assert res.drift_mm[-1] <= 2.0, f"drift {res.drift_mm[-1]:.2f} mm"
    assert res.chatter() <= 0.20, f"end/mean {res.end_over_mean().round(2)}"


FAST_APPROACH_PEAK_N = 100.0
"""Bound on the per-episode peak single-substep force of a full-speed descent onto the block (issue 12)."""


@pytest.mark.parametrize("limited", [True, False])
def test_fast_approach_is_bounded_by_the_speed_limit(adm_env, limited):
    """A full-action descent onto the block top stays under the peak bound with the speed limits and
    exceeds it without them (same arm, same everything else): the limit is what bounds it."""
    from controller_experiments import fast_descent, make_push_env

    if limited:
        res = fast_descent(adm_env, episodes=1, steps=18)
    else:
        env = make_push_env("admittance", overrides={"contact_speed_limit": None, "slow_zone_speed": None})
        try:
            res = fast_descent(env, episodes=1, steps=18)
        finally:
            env.close()
    assert res.contact_step[0] >= 0, "never reached the block"
    peak = float(res.peak_n.max())
    if limited:
        assert peak <= FAST_APPROACH_PEAK_N, f"peak {peak:.0f} N with the speed limit"
    else:
        assert peak > FAST_APPROACH_PEAK_N, f"peak {peak:.0f} N without the speed limit"


def test_slow_zone_caps_the_reference_speed_near_the_surface(adm_env):
    """Above the zone a full action moves ~10 mm per step; inside it at most the zone speed x 0.1 s."""
    env = adm_env
    env.reset()
    ctrl = env.controller
    top = float(env.hole_entry_pos[2])
    env.place_tip(env.hole_entry_pos + np.array([0.06, 0.0, 0.06]))
    ctrl.set_slow_zone(top, height_m=0.02, speed_m_s=0.02)
    z = [ctrl.goal_pos[2]]
    for _ in range(8):
        env.step(np.array([0.0, 0.0, -1.0]))
        z.append(ctrl.goal_pos[2])
    steps = -np.diff(z)
    assert steps[0] == pytest.approx(0.01)  # 60 mm up: free
    starts_inside = np.array(z[:-1]) < top + 0.02  # the step starts in the zone (a ramp at the cap)
    assert starts_inside.sum() >= 2
    np.testing.assert_allclose(steps[starts_inside], 0.02 * 0.1, rtol=1e-6)
    ctrl.set_slow_zone(None)
    env.step(np.array([0.0, 0.0, -1.0]))
    assert ctrl.goal_pos[2] == pytest.approx(z[-1] - 0.01)
    with pytest.raises(ValueError, match="surface_z"):
        ctrl.set_slow_zone(float("nan"))
    with pytest.raises(ValueError, match="height_m"):
        ctrl.set_slow_zone(top, height_m=-0.01)
    with pytest.raises(ValueError, match="speed_m_s"):
        ctrl.set_slow_zone(top, speed_m_s=-0.01)


def _push_with_force(env, force_n: float, steps: int = 4) -> float:
    """Command full actions down in free space while the controller reads a constant upward force
    ``force_n`` (world z, as the block top would push back); return the set-point's descent in the
    last step, m."""
    env.reset()
    ctrl = env.controller
    env.place_tip(env.hole_entry_pos + np.array([0.06, 0.0, 0.06]))
    ctrl.set_slow_zone(None)
    rot = env.sim.data.site_xmat[ctrl.wrench_estimator.site_id].reshape(3, 3)
    wrench = np.concatenate([rot.T @ np.array([0.0, 0.0, force_n]), np.zeros(3)])
    ctrl.wrench_source = lambda: wrench
    ctrl.filtered_force = np.array([0.0, 0.0, force_n])  # as if it had been pressing for a while
    z = ctrl.goal_pos[2]
    for _ in range(steps):
        z = ctrl.goal_pos[2]
        env.step(np.array([0.0, 0.0, -1.0]))
    return z - ctrl.goal_pos[2]


@pytest.mark.parametrize("band, force_n, share", [(0.8, 10.0, 1.0), (0.8, 18.0, 0.5), (0.8, 21.0, 0.0),
                                                  (1.0, 18.0, 1.0), (1.0, 21.0, 0.0)])
def test_soft_force_limit_band(band, force_n, share):
    """Under a 20 N limit the set-point advances into the contact at the contact speed limit below the
    band, at the band's share inside it (18 N: halfway through [16, 20] N), not at all (it backs off)
    over the limit; a band of 1 is a hard switch at the limit."""
    from controller_experiments import make_push_env

    env = make_push_env("admittance", overrides={"force_limit_band": band})
    try:
        descent = _push_with_force(env, force_n)
        ctrl = env.controller
        assert ctrl.limited == (force_n > band * ctrl.force_limit)
    finally:
        env.close()
    full = ctrl.contact_speed_limit * 0.1
    if share > 0:
        assert descent == pytest.approx(share * full, rel=0.05), f"{descent * 1e3:.2f} mm vs {share * full * 1e3:.2f} mm"
    else:
        assert descent < 0.0, f"no retreat over the limit: {descent * 1e3:.2f} mm"


def test_limit_retreats_along_the_normal_not_the_friction():
    """Over the limit with a tilted force (friction 0.5 x the push across the tool axis), the "normal"
    retreat moves the set-point along the tool axis only; "force" follows the friction sideways."""
    from controller_experiments import make_push_env

    moved = {}
    for direction in ("normal", "force"):
        env = make_push_env("admittance", overrides={"limit_retreat_direction": direction})
        try:
            env.reset()
            ctrl = env.controller
            env.place_tip(env.hole_entry_pos + np.array([0.06, 0.0, 0.06]))
            rot = env.sim.data.site_xmat[ctrl.wrench_estimator.site_id].reshape(3, 3)
            world = np.array([12.0, 0.0, 24.0])  # 26.8 N, over the 20 N limit
            wrench = np.concatenate([rot.T @ world, np.zeros(3)])
            ctrl.wrench_source = lambda wrench=wrench: wrench
            ctrl.filtered_force = world.copy()
            start = ctrl.goal_pos.copy()
            for _ in range(3):
                env.step(np.zeros(3))
            moved[direction] = ctrl.goal_pos - start
        finally:
            env.close()
    # "normal": along the tool axis, which the 12 N sideways pull on the (lateral) admittance tilts by
    # ~1 degree while the arm moves; "force": ~half as much sideways as up.
    assert moved["normal"][2] > 1e-3 and abs(moved["normal"][0]) < 0.05 * moved["normal"][2]
    assert moved["force"][0] > 0.3 * moved["force"][2] > 0


def test_position_yaw_turns_about_z_and_holds_roll_pitch():
    """4-d actions: the yaw increments (0.05 rad at full action by default) turn the peg about the
    world z axis; roll, pitch and the tip position are held."""
    from controller_experiments import make_push_env
    from scipy.spatial.transform import Rotation

    for output_max, step in ((0.01, 0.05), ([0.01, 0.01, 0.01, 0.02], 0.02)):
        out_min = -np.asarray(output_max)
        env = make_push_env("admittance", overrides={"control_mode": "position_yaw", "input_max": [1.0] * 4,
                                                     "input_min": [-1.0] * 4, "output_max": output_max,
                                                     "output_min": out_min.tolist()})
        try:
            assert env.action_dim == 4
            env.reset()
            ctrl = env.controller
            rot0, tip0 = ctrl.ref_ori_mat.copy(), env.peg_tip_pos.copy()
            commanded = [1.0, 1.0, 0.5, -0.5, 1.0, 1.0]
            for a in commanded:
                env.step(np.array([0.0, 0.0, 0.0, a]))
            for _ in range(10):
                env.step(np.zeros(4))
            turn = Rotation.from_matrix(ctrl.ref_ori_mat @ rot0.T).as_rotvec()
            tip_moved = np.linalg.norm(env.peg_tip_pos - tip0)
        finally:
            env.close()
        assert turn[2] == pytest.approx(step * sum(commanded), abs=2e-3)
        assert np.all(np.abs(turn[:2]) < 2e-3), f"roll/pitch moved {turn[:2]} rad"
        assert tip_moved < 1e-3


def test_legacy_overrides_restore_the_old_failure():
    """The old behaviour is reachable: with LEGACY_OVERRIDES and robosuite's armature the block-top push
    bounces (end-of-step force 0 N in contact steps) and walks sideways, as the issue reports."""
    from controller_experiments import make_push_env, top_push

    env = make_push_env("admittance", legacy=True)
    try:
        res = top_push(env, steps=30)
    finally:
        env.close()
    assert res.drift_mm[-1] > 10.0
    assert res.chatter() > 0.5


def _per_lead(measure, leads) -> dict:
    """``{lead: measure(env)}`` on a fresh admittance push env per leash length (``None``: no leash)."""
    from controller_experiments import make_push_env

    out = {}
    for lead in leads:
        env = make_push_env("admittance", reference_lead_m=lead)
        try:
            out[lead] = measure(env)
        finally:
            env.close()
    return out


def _push_then_pull(env, push_steps: int = 40, pull_steps: int = 20) -> tuple[float, float, int | None]:
    """Push down on the block top for ``push_steps``, then command full up: (mean force of the last 10
    push steps N, the reference's lead below the tool mm, pull steps until the tip rose 1 mm)."""
    from controller_experiments import top_push

    res = top_push(env, steps=push_steps)
    ctrl = env.controller
    lead_mm = float((ctrl.ref_pos - ctrl.trajectory.pos)[2]) * 1e3
    z0 = env.peg_tip_pos[2]
    for k in range(pull_steps):
        env.step(np.array([0.0, 0.0, 1.0]))
        if env.peg_tip_pos[2] - z0 > 1e-3:
            return float(res.mean_n[-10:].mean()), lead_mm, k + 1
    return float(res.mean_n[-10:].mean()), lead_mm, None


def test_reference_lead_bounds_the_windup_of_a_blocked_tool():
    """A blocked tool winds the reference up to the set-point box (55 mm below the block top here) and
    needs >= 10 steps of full reverse action to move; with the 20 mm leash the lead stays within the leash
    plus one slow-zone step (3 mm), the push settles near K * lead (200 N/m * 23 mm = 4.6 N) and one step
    of reverse action lifts the tool."""
    results = _per_lead(_push_then_pull, (None, 0.02))
    force, lead_mm, lift = results[None]
    assert lead_mm > 40.0 and (lift is None or lift >= 10), results
    force, lead_mm, lift = results[0.02]
    assert lead_mm <= 20.0 + 3.0 + 0.5, results
    assert 3.0 <= force <= 6.0, results
    assert lift is not None and lift <= 2, results


def _steps_to_slide(env, press_steps: int = 30, slide_steps: int = 30) -> int | None:
    """Press the peg on the block top 5 mm beside the hole axis, then command 2 mm per step towards the axis
    under a light press: the steps until the tip has slid 1 mm (``None``: it never did)."""
    env.reset()
    entry = env.hole_entry_pos.copy()
    env.place_tip(entry + np.array([0.005, 0.0, 0.002]))
    for _ in range(press_steps):
        env.step(np.array([0.0, 0.0, -1.0]))
    x0 = env.peg_tip_pos[0]
    for k in range(slide_steps):
        env.step(np.array([-0.2, 0.0, -0.1]))
        if x0 - env.peg_tip_pos[0] > 1e-3:
            return k + 1
    return None


def test_reference_lead_lets_a_pressed_peg_slide_to_the_hole():
    """The `uncertain` policies' *contact* failure (docs/reliable-learning.md, sixth session): a peg pressed on
    the block top a few mm beside the hole, its reference wound 25-55 mm down, presses at ~10 N, so friction
    holds it against the lateral lead a policy's small corrections build (K * lead, 200 N/m). Without the
    leash >= 15 steps of 2 mm-per-step corrections pass before the tip moves 1 mm; with the 10 mm leash the
    press stays ~3 N and the tip slides within 3 steps."""
    steps = _per_lead(_steps_to_slide, (None, 0.01))
    assert steps[None] is None or steps[None] >= 15, steps
    assert steps[0.01] is not None and steps[0.01] <= 3, steps


def test_reference_lead_changes_nothing_in_free_space():
    """Free motion never lags the reference by the leash: the same states bit for bit with and without it."""
    from controller_experiments import make_push_env

    actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(12, 3))
    states = []
    for lead in (None, 0.02):
        env = make_push_env("admittance", reference_lead_m=lead)
        try:
            env.reset()
            env.place_tip(np.array([-0.06, 0.0, 0.98]))
            for a in actions:
                env.step(a)
            states.append(env.sim.get_state().flatten())
            assert not env.in_contact
        finally:
            env.close()
    np.testing.assert_array_equal(states[0], states[1])


@pytest.mark.parametrize("value", [0.0, -0.01, float("nan"), "far"])
def test_bad_reference_lead_names_the_value_and_range(value):
    with pytest.raises(ValueError, match=r"max_reference_lead=.*\(0.0, inf\]"):
        load_admittance_config(robot="UR5e", max_reference_lead=value)
    with pytest.raises(ValueError, match=r"reference_lead_m=.*\(0, 0.1\] m"):
        robosuite.make("PegInHoleMultiShape", robots="UR5e", reference_lead_m=value, use_camera_obs=False,
                       has_offscreen_renderer=False)
