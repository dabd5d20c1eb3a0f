"""The touch search (robosuite_peg.policies.search): its grid, its settings, and a biased policy it rescues."""

import json
import math

import numpy as np
import pytest
from conftest import benchmark_module, make_env

from robosuite_peg.models.arenas import HOLE_XY
from robosuite_peg.policies import ScriptedInserter, SearchConfig, TouchSearch
from robosuite_peg.policies.search import grid_points
from robosuite_peg.rl.evaluate import resolve_search
from robosuite_peg.study.config import resolve_study_config

# ------------------------------------------------------------------------------------------ grid and settings


def test_the_grid_is_nearest_first_and_leaves_no_hole_between_its_points():
    pitch, radius = 0.0015, 0.008
    pts = grid_points(pitch, radius)
    r = np.linalg.norm(pts, axis=1)
    assert np.all(np.diff(r) >= -1e-12)  # nearest first
    assert r.max() <= radius + 1e-12 and r.min() == pytest.approx(pitch)  # the origin is left out
    assert len({tuple(p) for p in np.round(pts, 9)}) == len(pts)
    # Any hole within radius - pitch of the start has a grid point (or the start) within pitch / 2 on each axis.
    rng = np.random.default_rng(0)
    holes = rng.uniform(-1, 1, size=(2000, 2)) * (radius - pitch)
    holes = holes[np.linalg.norm(holes, axis=1) <= radius - pitch]
    with_start = np.vstack([np.zeros(2), pts])
    per_axis = np.abs(holes[:, None, :] - with_start[None]).max(axis=2).min(axis=1)
    assert per_axis.max() <= pitch / 2 + 1e-12
    np.testing.assert_array_equal(grid_points(pitch, radius), pts)  # a fixed order


@pytest.mark.parametrize("field, value, match", [
    ("pitch_m", 0.0, "pitch_m=0.0 must be a finite number > 0"),
    ("radius_m", math.nan, "radius_m=nan must be a finite number > 0"),
    ("insert_speed", 1.5, r"insert_speed=1.5 must lie in \(0, 1\]"),
    ("stall_steps", 2.5, "stall_steps=2.5 must be an integer"),
    ("drop_m", 0.003, "drop_m=0.003 must be below press_m=0.002"),
    ("pitch_m", 0.01, "pitch_m=0.01 must not exceed radius_m=0.008"),
])
def test_bad_search_settings_are_refused_with_the_value_and_the_range(field, value, match):
    with pytest.raises(ValueError, match=match):
        SearchConfig(**{field: value})


def test_search_settings_round_trip_and_unknown_ones_are_named():
    cfg = SearchConfig.from_dict({"pitch_m": 0.001})
    assert cfg.pitch_m == 0.001 and SearchConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=r"unknown search setting\(s\) \['pich_m'\]; valid: .*pitch_m"):
        SearchConfig.from_dict({"pich_m": 0.001})
    assert resolve_search(None) is None and resolve_search(False) is None
    assert resolve_search(True) == SearchConfig().to_dict()
    assert resolve_search({"radius_m": 0.006})["radius_m"] == 0.006


def test_a_study_takes_the_search_and_keeps_old_hashes_without_it():
    plain = resolve_study_config("randomized", None, [])
    assert plain.search is None and "search" not in plain.to_dict()
    on = resolve_study_config("randomized", None, ["search.radius_m=0.006"])
    full = {**SearchConfig().to_dict(), "radius_m": 0.006}
    assert on.search == full and on.to_dict()["search"] == full  # every field: the hash pins the settings
    preset = resolve_study_config("randomized-search", None, [])
    assert preset.search == SearchConfig().to_dict() and preset.fusion.hole_target == "relative"
    assert preset.conditions == ("randomized",) and preset.probes == ("camera_5mm_1deg",)
    with pytest.raises(ValueError, match="unknown search setting"):
        resolve_study_config("randomized", None, ['search={"radius": 1}'])


# ------------------------------------------------------------------------------------------ in the task


class _RealCellView:
    """The env with what a real cell cannot read taken away: the search must not need it."""

    HIDDEN = ("peg_tip_pos", "hole_pose", "hole_entry_pos", "hole_target_pos", "ft_true", "in_contact", "in_hand_error")

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        if name in self.HIDDEN:
            raise AssertionError(f"the touch search read the privileged {name!r}")
        return getattr(self._env, name)


@pytest.fixture
def fixed_hole_env():
    env = make_env(condition="uncertain", peg_shape="square", seed=5)
    yield env
    env.close()


def _episode(env, bias, search, yaw_off=0.0, hole_yaw=0.0, policy=None):
    """The scripted inserter (or ``policy``) aiming ``bias`` (m) and ``yaw_off`` (rad) off the hole (the benchmark's
    biased view), optionally wearing ``search`` on a view of the env without the privileged reads. Returns the last
    info, the peak force and the search phases seen."""
    biased_aim = benchmark_module("insertion_tolerance")._BiasedAim
    env.set_next_hole_pose([HOLE_XY[0] + 0.003, HOLE_XY[1] - 0.002, hole_yaw])
    env.set_next_start(offset=[0.06, 0.06, 0.06])
    obs = env.reset()
    policy = ScriptedInserter() if policy is None else policy
    policy.reset()
    if search is not None:
        search.reset()
    view, cell, info, peak, phases = biased_aim(env, bias, yaw_off), _RealCellView(env), {}, 0.0, set()
    for _ in range(200):
        action = policy(view, obs["ft"])
        if search is not None:
            action = search(action, cell)
            phases.add(search.phase)
        obs, _, done, info = env.step(action)
        peak = max(peak, info["peak_force_n"])
        if info["is_success"] or done:
            break
    return info, peak, phases


class _StopsShort:
    """A policy that takes the tip to ``height`` m above the hole's entry, on its axis, and holds it there."""

    def __init__(self, height: float):
        self.height = height

    def reset(self):
        pass

    def __call__(self, env, ft):
        goal = env.hole_entry_pos + np.array([0.0, 0.0, self.height])
        return np.clip((goal - env.peg_tip_pos) / env.action_scale_m, -1.0, 1.0)


@pytest.mark.parametrize("bias, pecks", [((0.0, 0.0), False), ((0.003, 0.0), True)])
def test_a_policy_that_stops_short_above_the_hole_is_taken_down_and_in(fixed_hole_env, bias, pecks):
    """A policy that stops 12 mm above the hole (on its axis, or 3 mm off) never touches; the search's guarded
    descent takes it down after ``hover_steps`` still steps (one search), straight in, or onto the block top,
    where the stall trigger starts the pecks that find the hole."""
    info, _, _ = _episode(fixed_hole_env, bias, None, policy=_StopsShort(0.012))
    assert not info["is_success"] and info["outcome"] == "failure" and info["insertion_depth_mm"] < -5
    search = TouchSearch()
    info, peak, phases = _episode(fixed_hole_env, bias, search, policy=_StopsShort(0.012))
    assert info["is_success"] and "descend" in phases and search.searches == 1, (info["outcome"], phases)
    assert ("probe" in phases) == pecks and peak < 40.0
    if not pecks:
        search = TouchSearch(SearchConfig(hover_steps=1000))  # longer than the episode: never
        info, _, phases = _episode(fixed_hole_env, bias, search, policy=_StopsShort(0.012))
        assert not info["is_success"] and "descend" not in phases


@pytest.mark.slow  # two 200-step episodes without a camera (~8 s)
@pytest.mark.parametrize("bias", [(0.003, 0.002), (-0.0035, 0.0)])
def test_the_search_puts_in_a_peg_aimed_millimetres_off(fixed_hole_env, bias):
    """A policy whose hole estimate is 3.5-3.6 mm off presses beside the hole for the whole episode; the search,
    reading only the robot's own tip and the noisy F/T force, finds the hole and puts the peg in."""
    info, _, _ = _episode(fixed_hole_env, bias, None)
    assert not info["is_success"] and info["outcome"] == "contact", info["outcome"]
    search = TouchSearch()
    info, peak, _ = _episode(fixed_hole_env, bias, search)
    assert info["is_success"], (info["outcome"], info["insertion_depth_mm"], search.phase, search.probes)
    assert search.searches == 1 and search.phase == "insert"
    assert 1 <= search.probes <= len(grid_points(SearchConfig().pitch_m, SearchConfig().radius_m)) + 8
    assert peak < 50.0


@pytest.mark.slow  # two 200-step tight episodes without a camera (~8 s)
@pytest.mark.parametrize("yaw_deg", [0.6, -0.6])
def test_the_search_turns_a_peg_wedged_a_little_off_yaw_into_a_tight_hole(yaw_deg):
    """Under ``tight`` (0.2 mm, 4-D action) a square aimed on the axis but 0.6 deg off the hole's yaw enters the
    chamfer and wedges there; the search's yaw sweep (reading only the tip and the noisy F/T) turns it in."""
    env = make_env(condition="tight", peg_shape="square", seed=5, reference_lead_m=0.01)
    try:
        info, _, _ = _episode(env, (0.0, 0.0), None, math.radians(yaw_deg), math.radians(2.0))
        assert not info["is_success"] and info["outcome"] == "inserted", info["outcome"]  # wedged on the entry
        info, peak, phases = _episode(env, (0.0, 0.0), TouchSearch(), math.radians(yaw_deg), math.radians(2.0))
        assert info["is_success"] and "turn" in phases, info["outcome"]
        assert peak < 50.0
    finally:
        env.close()


def test_the_search_passes_the_policys_action_through_until_the_tip_stalls(fixed_hole_env):
    env = fixed_hole_env
    env.reset()
    search = TouchSearch()
    for _ in range(5):  # in free space: no force, so no stall
        action = np.array([0.1, -0.2, -0.05])
        out = search(action, _RealCellView(env))
        np.testing.assert_array_equal(out, action)
        env.step(out)
    assert search.phase == "policy" and search.searches == 0


@pytest.mark.slow  # two scripted episodes through evaluate (~6 s)
def test_evaluate_wears_the_search_and_records_it(tmp_path):
    from robosuite_peg.rl import evaluate

    out = tmp_path / "eval"
    results = evaluate("scripted", scenarios=("random",), episodes=2, seed=3, out_dir=out, video_episodes=0,
                       condition="uncertain", search={"radius_m": 0.006})
    summary = results["random"]
    assert summary["search"] == {**SearchConfig().to_dict(), "radius_m": 0.006}
    saved = json.loads((out / "random" / "episodes.json").read_text())
    assert saved["policy"] == "scripted_search"
    for rec in saved["records"]:
        assert isinstance(rec["searched"], bool) and rec["search_probes"] >= 0
    # The same episodes without the search are another result, in its own name.
    plain = evaluate("scripted", scenarios=("random",), episodes=2, seed=3, out_dir=tmp_path / "plain", video_episodes=0,
                     condition="uncertain")
    assert "search" not in plain["random"]
    with pytest.raises(ValueError, match="unknown search setting"):
        evaluate("scripted", scenarios=("random",), episodes=1, out_dir=tmp_path / "bad", search={"radius": 1})


def test_the_cli_refuses_a_search_that_is_not_a_json_object():
    from robosuite_peg.cli.common import json_object_arg

    assert json_object_arg("--search", None, "x") is None and json_object_arg("--search", "{}", "x") == {}
    with pytest.raises(ValueError, match="--search '{radius_m: 1}' is not valid JSON"):
        json_object_arg("--search", "{radius_m: 1}", "SearchConfig fields")
    with pytest.raises(ValueError, match="--search '\\[1\\]' must be a JSON object of SearchConfig fields"):
        json_object_arg("--search", "[1]", "SearchConfig fields")


def test_the_search_gain_benchmark_pairs_the_episodes_and_refuses_other_ones(tmp_path):
    gain = benchmark_module("search_gain")

    def write(name, outcomes, seeds=None):
        recs = [{"seed": s, "success": bool(o), "outcome": "success" if o else "contact", "searched": True}
                for s, o in zip(seeds or range(len(outcomes)), outcomes, strict=True)]
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps({"records": recs}))
        return str(path)

    pairs = [("s0", write("p0", [0, 0, 1, 1]), write("q0", [1, 1, 1, 1])),
             ("s1", write("p1", [0, 1, 1, 1]), write("q1", [1, 1, 1, 0]))]
    out = gain.compare(pairs)
    assert out["pairs"]["s0"]["plain"]["success_rate"] == 0.5 and out["pairs"]["s0"]["search"]["success_rate"] == 1.0
    assert out["search_minus_plain"]["diff"] == pytest.approx((1.0 + 0.75) / 2 - (0.5 + 0.75) / 2)
    assert out["search_minus_plain"]["a_only"] == 3 and out["search_minus_plain"]["b_only"] == 1
    assert out["pairs"]["s1"]["search"]["failures"] == {"contact": 1}
    with pytest.raises(ValueError, match="hold different episodes"):
        gain.compare([("s0", write("p2", [0, 1]), write("q2", [0, 1], seeds=[5, 6]))])


def test_the_extending_docs_loop_runs_on_a_gymnasium_state_env():
    """docs/extending.md's snippet: the search takes the Gymnasium env itself (it finds the task inside)."""
    from robosuite_peg.rl.states import make_state_env

    env = make_state_env("pose_ft", condition="uncertain", peg_shape="square", horizon=30)
    search = TouchSearch(SearchConfig(radius_m=0.006))
    obs, _ = env.reset(seed=0)
    search.reset()
    steps = 0
    for _ in range(30):
        action = search(np.array([0.0, 0.0, -1.0]), env)  # straight down: onto the block, then the search
        assert action.shape == (3,) and np.all(np.abs(action) <= 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    env.close()
    assert steps == 30 and search.searches == 1 and search.phase in ("probe", "insert")


@pytest.mark.slow  # two tight episodes without a camera (~8 s)
def test_the_tolerance_benchmark_aims_off_by_what_it_says():
    """``benchmarks/insertion_tolerance.py``: aimed on the axis and at the hole's yaw the script goes in; 0.6 deg off
    it wedges on the entry (alone), the table the docs quote."""
    tolerance = benchmark_module("insertion_tolerance")
    env = make_env(condition="tight", peg_shape="square", seed=3, reference_lead_m=0.01)
    try:
        assert [r["outcome"] for r in tolerance.run_cell(env, 0.0, 0.0, 1, search=False, seed=3)] == ["success"]
        assert [r["outcome"] for r in tolerance.run_cell(env, 0.6, 0.0, 1, search=False, seed=3)] == ["inserted"]
    finally:
        env.close()
    with pytest.raises(SystemExit, match="--episodes=0 must be >= 1"):
        tolerance.main(["--episodes", "0"])
    with pytest.raises(SystemExit, match=r"press_m=-0.001 must be a finite number > 0"):
        tolerance.main(["--search-set", "press_m=-0.001"])
    with pytest.raises(SystemExit, match=r"unknown search setting\(s\) \['press'\]"):
        tolerance.main(["--search-set", "press=0.001"])
