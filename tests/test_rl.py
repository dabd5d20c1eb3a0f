"""SAC training, the evaluation protocol and its statistics, the pipeline, and their command line.

Learning runs here are tiny (a few hundred SAC steps): they check the files, fields and resume logic,
not the success rate (that is the pipeline's job, reported in the README).
"""

import hashlib
import importlib
import json
import math
import shutil
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

from robosuite_peg.rl import SCENARIOS, SACConfig, evaluate, summarize, train_sac, wilson_interval
from robosuite_peg.rl.evaluate import episode_force_metrics, episode_seed, scenario_shape, validate_scenario
from robosuite_peg.rl.metrics import METRICS, EpisodeMetric, record_fields, register_metric, unregister_metric
from robosuite_peg.rl.report import force_table, metrics_table
from robosuite_peg.rl.train import TrainingReward, force_penalty, read_episodes, read_run_config

evaluate_module = importlib.import_module("robosuite_peg.rl.evaluate")  # the package's ``evaluate`` is the function

TINY = dict(recipe="paper", total_steps=240, learning_starts=100, batch_size=32, eval_freq=200, eval_episodes=1, checkpoint_freq=120,
            horizon=60)
RESULT_FIELDS = ("episodes", "success", "inserted", "contact", "failure", "success_rate", "steps", "final_depth_mm",
                 "cumulative_reward", "peak_force_n", "peak_force_10hz_n", "time_above_n", "impulse_ns",
                 "success_rate_end", "success_rate_mean", "success_force")
STAT_FIELDS = ("mean", "std", "min", "max", "median", "p95")


# ---------------------------------------------------------------------------------------- cheap units


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 50)
    assert lo == 0.0 and hi == pytest.approx(0.0714, abs=1e-3)
    lo, hi = wilson_interval(50, 50)
    assert hi == 1.0 and lo == pytest.approx(0.9286, abs=1e-3)
    lo, hi = wilson_interval(25, 50)
    assert (lo, hi) == (pytest.approx(0.3664, abs=1e-3), pytest.approx(0.6336, abs=1e-3))


def _record(outcome="contact", steps=200, depth=0.0, peak=1.0, peak_10hz=0.5, above=(0.0, 0.0, 0.0), impulse=0.1,
            success_end=None, success_mean=False):
    success_end = outcome == "success" if success_end is None else success_end
    return dict(outcome=outcome, success=outcome == "success", steps=steps, final_depth_mm=depth,
                cumulative_reward=-10.0 * steps, peak_force_n=peak, peak_force_10hz_n=peak_10hz, mean_force_n=0.1,
                time_above_n=dict(zip(("10", "20", "50"), above, strict=True)), impulse_ns=impulse,
                success_end=success_end, success_mean=success_mean, sim_error=None)


def test_summarize_counts_and_steps_of_successes():
    recs = [_record(o, s, d) for o, s, d in [("success", 40, 31), ("success", 60, 33), ("contact", 200, 0), ("inserted", 200, 12)]]
    r = summarize(recs)
    assert (r["episodes"], r["success"], r["inserted"], r["contact"], r["failure"]) == (4, 2, 1, 1, 0)
    assert r["success_rate"] == 0.5 and r["steps"] == {"min": 40, "median": 50.0, "max": 60}
    assert r["steps_all_episodes"]["max"] == 200 and r["final_depth_mm"]["max"] == 33
    with pytest.raises(ValueError, match="no episodes"):
        summarize([])


def _info(peak, mean, above, impulse, end=False, mean_ok=False):
    return {"peak_force_n": peak, "mean_force_n": mean, "contact_force_n": 0.0, "impulse_ns": impulse,
            "time_above_n": dict(zip(("10", "20", "50"), above, strict=True)), "success_end": end, "success_mean": mean_ok}


def test_episode_force_metrics_on_a_recorded_trace():
    """A 4-step trace: a 120 N spike in step 2 (its 10 Hz mean only 30 N), a steady 15 N push, then success."""
    trace = [
        _info(0.0, 0.0, (0.0, 0.0, 0.0), 0.0),
        _info(120.0, 30.0, (0.010, 0.008, 0.004), 3.0),
        _info(16.0, 15.0, (0.100, 0.0, 0.0), 1.5),
        _info(1.5, 1.2, (0.0, 0.0, 0.0), 0.12, end=False, mean_ok=True),
    ]
    m = episode_force_metrics(trace)
    assert m["peak_force_n"] == 120.0 and m["peak_force_10hz_n"] == 30.0
    assert m["mean_force_n"] == pytest.approx((0 + 30 + 15 + 1.2) / 4, abs=1e-4)
    assert m["time_above_n"] == {"10": pytest.approx(0.110), "20": pytest.approx(0.008), "50": pytest.approx(0.004)}
    assert list(m["time_above_n"]) == ["10", "20", "50"]  # ordered by level, not as strings
    assert m["impulse_ns"] == pytest.approx(4.62)
    # The end-of-step force read > 2 N at every step; the step mean read 1.2 N in the last one.
    assert (m["success_end"], m["success_mean"]) == (False, True)
    assert episode_force_metrics(trace[:3] + [_info(1.0, 1.0, (0, 0, 0), 0.1, end=True, mean_ok=True)])["success_end"]
    with pytest.raises(ValueError, match="at least one step"):
        episode_force_metrics([])


def test_summarize_force_statistics():
    # Peaks 0, 10, ..., 100 N over 11 episodes: median 50, p95 95 (linear interpolation), mean 50.
    recs = [_record(peak=10.0 * k, peak_10hz=2.0 * k, above=(0.1 * k, 0.01 * k, 0.002 * (k == 10)), impulse=float(k),
                    outcome="success" if k < 4 else "contact", success_mean=k < 6) for k in range(11)]
    r = summarize(recs)
    assert {f: r["peak_force_n"][f] for f in STAT_FIELDS} == pytest.approx(
        {"mean": 50.0, "std": 31.623, "min": 0.0, "max": 100.0, "median": 50.0, "p95": 95.0}, abs=1e-3)
    assert (r["peak_force_10hz_n"]["median"], r["peak_force_10hz_n"]["p95"]) == (10.0, 19.0)
    assert r["time_above_n"] == {"10": pytest.approx(0.5), "20": pytest.approx(0.05), "50": pytest.approx(0.002 / 11, abs=1e-4)}
    assert r["time_above_n_stats"]["10"]["p95"] == pytest.approx(0.95) and r["impulse_ns"]["max"] == 10.0
    assert r["success_rate_end"] == pytest.approx(4 / 11) and r["success_rate_mean"] == pytest.approx(6 / 11)
    assert r["success_rate"] == pytest.approx(4 / 11)


def test_force_table_of_the_report():
    per = summarize([_record(peak=p, peak_10hz=p / 4, above=(0.2, 0.1, 0.05 * (p > 50)), success_mean=True)
                     for p in (10.0, 30.0, 90.0)])
    lines = force_table({"fusion_sac": {"random": per}, "old": {"random": {"success_rate": 1.0}}}, ["random", "fixed"])
    assert len(lines) == 3  # header, rule, one row: the summary without force metrics is skipped
    assert lines[2] == ("| SAC, fused state (paper's method) | random | 30.0 | 84.0 | 21.0 | 0.017 | 0 % | 100 % |")
    assert force_table({"old": {"random": {"success_rate": 1.0}}}, ["random"]) == []


def test_a_registered_metric_is_recorded_summarised_and_reported(request):
    """docs/extending.md's example: one register_metric call; the evaluator's per-episode metrics, the summary
    and the report's "Other metrics" table take it."""
    assert "steps_in_contact" not in METRICS and metrics_table({"x": {"random": {}}}, ["random"]) == []
    register_metric(EpisodeMetric("steps_in_contact", lambda infos: sum(i["peak_force_n"] > 0 for i in infos),
                                  label="steps in contact"))
    request.addfinalizer(lambda: unregister_metric("steps_in_contact"))
    with pytest.raises(ValueError, match="already registered"):
        register_metric(EpisodeMetric("steps_in_contact", len))
    assert record_fields()[-1] == "steps_in_contact"
    trace = [_info(0.0, 0.0, (0, 0, 0), 0.0), _info(12.0, 5.0, (0.01, 0, 0), 0.5), _info(3.0, 2.0, (0, 0, 0), 0.1)]
    assert episode_force_metrics(trace)["steps_in_contact"] == 2
    recs = [dict(_record(), steps_in_contact=k) for k in (1, 2, 6)]
    r = summarize(recs)
    assert r["steps_in_contact"]["median"] == 2.0 and r["steps_in_contact"]["max"] == 6.0
    assert r["peak_force_n"]["median"] == 1.0  # the built-ins unchanged
    lines = metrics_table({"fusion_sac": {"random": r}, "old": {"random": summarize([_record()] * 2)}}, ["random"])
    assert lines[0] == "| policy | scenario | steps in contact, median |"
    assert lines[2:] == ["| SAC, fused state (paper's method) | random | 2 |"]


def test_force_penalty_is_a_relu_above_the_threshold():
    assert force_penalty(15.0, 20.0, 0.01) == 0.0 and force_penalty(20.0, 20.0, 0.01) == 0.0
    assert force_penalty(70.0, 20.0, 0.01) == pytest.approx(0.5)
    assert force_penalty(500.0, 20.0, 0.0) == 0.0  # weight 0: off
    assert force_penalty(25.0, 0.0, 2.0) == pytest.approx(50.0)


class _ForceTask(gymnasium.Env):
    observation_space = gymnasium.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gymnasium.spaces.Box(-1, 1, (3,), np.float32)
    PEAKS = (5.0, 20.0, 120.0, 35.0)

    def reset(self, seed=None, options=None):
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        info = {"is_success": False, "lateral_error_mm": 0.0, "peak_force_n": self.PEAKS[self.t - 1]}
        return np.zeros(2, np.float32), -10.0, False, self.t == len(self.PEAKS), info


def test_training_reward_subtracts_the_force_penalty_after_scaling():
    env = TrainingReward(_ForceTask(), scale=0.01, bonus=0.0, force_weight=0.02, force_threshold_n=20.0)
    env.reset()
    rewards, penalties = [], []
    for _ in range(4):
        _, r, _, _, info = env.step(np.zeros(3))
        rewards.append(r)
        penalties.append(info["force_penalty"])
        assert info["paper_reward"] == -10.0  # the paper's reward is kept, unpenalised
    assert penalties == pytest.approx([0.0, 0.0, 2.0, 0.3])
    assert rewards == pytest.approx([-0.1, -0.1, -2.1, -0.4])
    off = TrainingReward(_ForceTask(), scale=0.01, bonus=0.0)  # default: no penalty
    off.reset()
    assert [off.step(np.zeros(3))[1] for _ in range(4)] == pytest.approx([-0.1] * 4)


@pytest.mark.parametrize("name", ["force_penalty_weight", "force_penalty_threshold_n"])
@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf"), True])
def test_sac_config_rejects_bad_force_penalty(name, value):
    with pytest.raises(ValueError, match=rf"{name}=.* must be a finite number >= 0 \(valid range \[0, inf\)\)"):
        SACConfig(**{name: value})


def test_sac_config_force_penalty_defaults_and_round_trip():
    assert SACConfig().force_penalty_weight == 0.0 and SACConfig().force_penalty_threshold_n == 20.0  # off by default
    c = SACConfig(force_penalty_weight=0.02, force_penalty_threshold_n=30.0)
    d = json.loads(json.dumps(c.to_dict()))
    assert (d["force_penalty_weight"], d["force_penalty_threshold_n"]) == (0.02, 30.0)
    assert SACConfig.from_dict(d) == c
    old = {k: v for k, v in SACConfig().to_dict().items() if not k.startswith("force_penalty")}
    assert SACConfig.from_dict(old).force_penalty_weight == 0.0  # runs saved before the penalty load unchanged


def test_scenarios_are_fixed_random_or_any_shape_the_task_accepts(monkeypatch):
    assert validate_scenario("fixed") == "fixed" and validate_scenario("hexagon") == "hexagon"
    assert scenario_shape("random", "square") == "square" and scenario_shape("triangle", "square") == "triangle"
    with pytest.raises(ValueError, match=r"scenario 'blob' is unknown; valid scenarios are \['fixed', 'random'\] "
                                         r"or a peg shape the task accepts \(.*'circle'"):
        validate_scenario("blob")
    # Scenario validation goes through the task's own shape validation: a shape it accepts is a scenario.
    real = evaluate_module.validate_shape
    monkeypatch.setattr(evaluate_module, "validate_shape",
                        lambda s: s if s in ("pentagon", "ngon:7") else real(s))
    assert validate_scenario("pentagon") == "pentagon" and scenario_shape("ngon:7", "square") == "ngon:7"
    seeds = {sc: episode_seed(3, sc, 0) for sc in (*SCENARIOS, "pentagon", "ngon:7")}
    assert len(set(seeds.values())) == len(seeds)  # every scenario its own episodes
    assert seeds["pentagon"] == episode_seed(3, "pentagon", 0) and seeds["circle"] == episode_seed(3, "circle", 0)
    assert max(seeds.values()) < 2**32  # a valid numpy seed


@pytest.mark.parametrize("kwargs, match", [
    (dict(state="vision"), "state='vision'"),
    (dict(shape="star"), "shape='star'"),
    (dict(total_steps=0), "total_steps=0"),
    (dict(gamma=1.0), "gamma=1.0"),
    (dict(device="tpu"), "device='tpu'"),
    (dict(buffer_size=10), "buffer_size=10"),
    (dict(net_arch=()), "net_arch"),
])
def test_sac_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SACConfig(**kwargs)


def test_sac_config_round_trip_and_default_bonus():
    c = SACConfig(state="pose_ft", net_arch=(64, 64))
    assert SACConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    # The bonus clearly beats hovering at the best per-step reward forever: 2 * scale * 80 / (1 - gamma).
    assert c.resolved_success_bonus == pytest.approx(2 * 0.01 * 80 / 0.02)
    with pytest.raises(ValueError, match="unknown keys"):
        SACConfig.from_dict({"stat": "fusion"})


class _FakeTask(gymnasium.Env):
    observation_space = gymnasium.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gymnasium.spaces.Box(-1, 1, (3,), np.float32)

    def __init__(self):
        self.t = 0

    def reset(self, seed=None, options=None):
        self.t = 0
        return np.zeros(2, np.float32), {"lateral_error_mm": 30.0}

    def step(self, action):
        self.t += 1
        info = {"is_success": self.t == 3, "lateral_error_mm": 30.0 - 10.0 * self.t}
        return np.zeros(2, np.float32), -100.0 * self.t, self.t == 3, False, info


def test_training_reward_scales_and_adds_the_bonus_on_success_only():
    env = TrainingReward(_FakeTask(), scale=0.01, bonus=40.0)
    env.reset()
    rewards, papers = [], []
    for _ in range(3):
        _, r, term, _, info = env.step(np.zeros(3))
        rewards.append(r)
        papers.append(info["paper_reward"])
    assert papers == [-100.0, -200.0, -300.0]
    assert rewards == pytest.approx([-1.0, -2.0, -3.0 + 40.0]) and term


def _shaping_terms(env, steps: int, action_dim: int) -> list[float]:
    """The shaping part (training reward minus the paper's, at scale 1 and no bonus) of each of ``steps`` steps."""
    env.reset()
    terms = []
    for _ in range(steps):
        _, r, _, _, info = env.step(np.zeros(action_dim))
        terms.append(r - info["paper_reward"])
    return terms


def test_lateral_shaping_is_potential_based():
    """gamma * phi(s') - phi(s), phi = -w * lateral mm, phi = 0 at termination: the shaping terms telescope."""
    gamma, w = 0.9, 2.0
    shaping = _shaping_terms(TrainingReward(_FakeTask(), scale=1.0, bonus=0.0, lateral_weight=w, gamma=gamma), 3, 3)
    phi = [-w * 30.0, -w * 20.0, -w * 10.0, 0.0]  # lateral 30 -> 20 -> 10 mm, then terminated
    assert shaping == pytest.approx([gamma * phi[k + 1] - phi[k] for k in range(3)])
    # Discounted sum = gamma^T phi(s_T) - phi(s_0): independent of the path, so the optimal policy is unchanged.
    assert sum(gamma**k * x for k, x in enumerate(shaping)) == pytest.approx(-phi[0])


class _TurningTask(_FakeTask):
    """A fake task whose yaw error shrinks 4 -> 2 -> 1 -> 0 degrees while the lateral error stays at 30 mm."""

    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        return obs, {**info, "yaw_error_deg": -4.0}

    def step(self, action):
        obs, reward, term, trunc, info = super().step(action)
        return obs, reward, term, trunc, {**info, "lateral_error_mm": 30.0, "yaw_error_deg": [2.0, 1.0, 0.0][self.t - 1]}


def test_yaw_shaping_is_potential_based_on_the_yaw_error_alone():
    gamma, w = 0.9, 5.0
    shaping = _shaping_terms(TrainingReward(_TurningTask(), scale=1.0, bonus=0.0, gamma=gamma, yaw_weight=w), 3, 4)
    phi = [-w * 4.0, -w * 2.0, -w * 1.0, 0.0]  # |yaw error| in degrees (the sign does not matter); 0 once terminated
    assert shaping == pytest.approx([gamma * phi[k + 1] - phi[k] for k in range(3)])
    both = TrainingReward(_TurningTask(), scale=1.0, bonus=0.0, lateral_weight=2.0, gamma=gamma, yaw_weight=w)
    assert _shaping_terms(both, 1, 4)[0] == pytest.approx(gamma * (-60.0 - 10.0) - (-60.0 - 20.0))


@pytest.mark.parametrize("bad", [-1.0, float("nan"), True])
def test_yaw_shaping_refuses_bad_weights(bad):
    with pytest.raises(ValueError, match=r"yaw_shaping=.*valid range \[0, inf\)"):
        SACConfig(yaw_shaping=bad)


def test_yaw_shaping_reads_the_task_turn_modulo_the_symmetry():
    """Without ``yaw_error_deg`` in ``info`` the term reads the task: the square's turn modulo 90 degrees."""
    from types import SimpleNamespace

    task = SimpleNamespace(peg_shape="square", hole_pose=np.array([0.0, 0.0, math.radians(88.0)]), peg_yaw=math.radians(-1.0))
    inner = _FakeTask()
    inner.robosuite_env = task
    env = TrainingReward(inner, scale=1.0, bonus=0.0, yaw_weight=1.0)
    assert env._yaw_deg({}) == pytest.approx(1.0)  # 89 degrees apart is 1 degree short of the next side
    task.peg_shape = "circle"
    assert env._yaw_deg({}) == 0.0


# ---------------------------------------------------------------------------------------- evaluation


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_scripted_policy_scores_high_and_random_policy_scores_zero(tmp_path):
    scripted = evaluate("scripted", scenarios=("random", "triangle"), episodes=10, seed=3, out_dir=tmp_path / "s",
                        video_episodes=0)
    assert scripted["random"]["success_rate"] >= 0.95 and scripted["triangle"]["success_rate"] >= 0.95
    assert 10 <= scripted["random"]["steps"]["median"] <= 120
    rnd = evaluate("random", scenarios=("random",), episodes=6, seed=3, out_dir=tmp_path / "r", video_episodes=0)
    assert rnd["random"]["success_rate"] == 0.0
    assert rnd["random"]["steps_all_episodes"]["min"] == 200  # never terminates early


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_evaluation_files_fields_and_scenario_semantics(tmp_path):
    out = tmp_path / "eval"
    res = evaluate("scripted", scenarios=SCENARIOS, episodes=2, seed=1, out_dir=out, video_episodes=1)
    data = json.loads((out / "results.json").read_text())
    assert list(data) == ["scripted"] and list(data["scripted"]) == list(SCENARIOS)
    for sc in SCENARIOS:
        r = data["scripted"][sc]
        assert all(k in r for k in RESULT_FIELDS), sc
        assert all(k in r[f] for f in ("peak_force_n", "peak_force_10hz_n", "impulse_ns") for k in STAT_FIELDS)
        assert list(r["time_above_n"]) == ["10", "20", "50"] and r["success_force"] == "end"
        assert r["success_rate"] == r["success_rate_end"]  # the end rule drives success
        assert (out / sc / "episodes.png").stat().st_size > 0
    assert (out / "peak_forces.png").stat().st_size > 0
    assert (out / "ft_trace.png").exists() and (out / "rollouts.gif").stat().st_size > 1000
    eps = {sc: json.loads((out / sc / "episodes.json").read_text())["records"] for sc in SCENARIOS}
    from robosuite_peg.video import read_mp4

    mp4 = read_mp4(out / "rollouts.mp4")  # video_episodes=1: one frame per step of the first scenario's episode 0
    assert len(mp4) == eps[SCENARIOS[0]][0]["steps"] > 1 and mp4[0].ndim == 3 and mp4[0].std() > 5
    assert eps["fixed"][0]["start_pos"] == eps["fixed"][1]["start_pos"]  # one start, repeated
    assert eps["random"][0]["start_pos"] != eps["random"][1]["start_pos"]
    assert {r["shape"] for r in eps["triangle"]} == {"triangle"} and {r["shape"] for r in eps["random"]} == {"square"}
    for rec in (r for recs in eps.values() for r in recs):
        # |mean of F| <= max |F|; time above 50 N <= time above 10 N; time above a level <= the episode's length.
        assert rec["peak_force_n"] >= rec["peak_force_10hz_n"] >= 0.0 and rec["impulse_ns"] >= 0.0
        assert rec["time_above_n"]["50"] <= rec["time_above_n"]["20"] <= rec["time_above_n"]["10"] <= 0.1 * rec["steps"] + 1e-9
        assert rec["success"] == rec["success_end"]
    assert res["fixed"]["episodes"] == 2
    # Paired episodes: the random policy meets the same starts as the scripted one.
    rnd = evaluate("random", scenarios=("random",), episodes=1, seed=1, out_dir=tmp_path / "r", video_episodes=0)
    rec = json.loads((tmp_path / "r" / "random" / "episodes.json").read_text())["records"][0]
    assert rec["start_pos"] == eps["random"][0]["start_pos"] and rec["seed"] == episode_seed(1, "random", 0)
    assert rnd["random"]["episodes"] == 1


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_finished_scenarios_are_not_rerun(tmp_path):
    evaluate("scripted", scenarios=("random",), episodes=2, seed=0, out_dir=tmp_path, video_episodes=0)
    path = tmp_path / "random" / "episodes.json"

    def identity(p):  # episodes.json is written atomically (tmp + rename): a rewrite is a new inode, whatever the clock
        return p.stat().st_ino, hashlib.sha256(p.read_bytes()).hexdigest()

    before = identity(path)
    evaluate("scripted", scenarios=("random",), episodes=2, seed=0, out_dir=tmp_path, video_episodes=0)
    assert identity(path) == before
    evaluate("scripted", scenarios=("random",), episodes=3, seed=0, out_dir=tmp_path, video_episodes=0)
    assert len(json.loads(path.read_text())["records"]) == 3


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_success_force_rule_is_an_evaluation_option(tmp_path):
    res = evaluate("scripted", scenarios=("random",), episodes=2, seed=2, out_dir=tmp_path, video_episodes=0,
                   success_force="mean")
    r = res["random"]
    assert r["success_force"] == "mean" and r["success_rate"] == r["success_rate_mean"]
    saved = json.loads((tmp_path / "random" / "episodes.json").read_text())
    assert saved["success_force"] == "mean" and all(rec["success"] == rec["success_mean"] for rec in saved["records"])
    # Another rule is another evaluation: the finished scenario is re-run, not reused.
    res = evaluate("scripted", scenarios=("random",), episodes=2, seed=2, out_dir=tmp_path, video_episodes=0)
    assert res["random"]["success_force"] == "end"
    assert json.loads((tmp_path / "results.json").read_text())["scripted"]["random"]["success_force"] == "end"
    with pytest.raises(ValueError, match=r"success_force='max'; valid rules are \['end', 'mean'\]"):
        evaluate("scripted", scenarios=("random",), episodes=1, out_dir=tmp_path, success_force="max")


@pytest.mark.parametrize("kwargs, match", [
    (dict(policy="scripted", scenarios=("sideways",)), "scenario 'sideways' is unknown"),
    (dict(policy="scripted", episodes=0), "episodes=0"),
    (dict(policy="scripted"), "needs --out"),
    (dict(policy="/nonexistent/run"), "does not exist"),
])
def test_evaluate_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        evaluate(**{"scenarios": ("random",), "episodes": 1, **kwargs})


# ---------------------------------------------------------------------------------------- SAC


@pytest.fixture(scope="module")
def privileged_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("sac") / "privileged"
    metrics = train_sac(run, SACConfig(state="privileged", seed=0, **TINY))
    return run, metrics


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_sac_run_writes_its_files(privileged_run):
    run, metrics = privileged_run
    for name in ("policy.zip", "config.json", "metrics.json", "train_episodes.csv", "checkpoints/model.zip",
                 "checkpoints/replay_buffer.pkl", "checkpoints/state.json", "eval/evaluations.npz", "best/best_model.zip",
                 "best/best.json"):
        assert (run / name).exists(), name
    best = json.loads((run / "best" / "best.json").read_text())
    assert set(best) == {"timesteps", "success_rate", "mean_reward"} and best["timesteps"] == 200  # eval_freq 200
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    assert metrics["timesteps"] == 240 and metrics["gradient_updates"] == 140
    episodes = read_episodes(run / "train_episodes.csv")
    assert len(episodes) == metrics["episodes"] == 4  # 240 steps of 60-step episodes
    assert all(e["steps"] <= 60 and e["outcome"] in ("failure", "contact", "inserted", "success") for e in episodes)
    assert (run / "training_curves.png").exists()
    record = json.loads((run / "config.json").read_text())
    assert record["config"]["state"] == "privileged" and record["encoder"] is None
    assert record["config"]["force_penalty_weight"] == 0.0 and all(e["force_penalty"] == 0.0 for e in episodes)


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_sac_resume_continues_from_the_checkpoint_with_its_replay_buffer(privileged_run, tmp_path):
    src, _ = privileged_run
    run = tmp_path / "run"
    shutil.copytree(src, run)
    metrics = train_sac(run, SACConfig(state="privileged", seed=0, **{**TINY, "total_steps": 360}), resume=True)
    assert metrics["timesteps"] == 360 and metrics["resumed_from_step"] == 240
    # 140 updates before, 120 after: training resumed (learning_starts is not paid again).
    assert metrics["gradient_updates"] == 260
    episodes = read_episodes(run / "train_episodes.csv")
    assert [e["episode"] for e in episodes] == list(range(1, 7))
    assert episodes[-1]["timesteps"] == 360


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_sac_refuses_bad_runs(privileged_run, tmp_path):
    run, _ = privileged_run
    with pytest.raises(ValueError, match="already holds a SAC run"):
        train_sac(run, SACConfig(state="privileged", **TINY))
    with pytest.raises(ValueError, match="gamma=0.98 \\(asked 0.9\\)"):
        train_sac(run, SACConfig(state="privileged", **{**TINY, "gamma": 0.9}), resume=True)
    with pytest.raises(ValueError, match="needs --encoder"):
        train_sac(tmp_path / "f", SACConfig(state="fusion", **TINY))
    with pytest.raises(ValueError, match="does not exist"):
        train_sac(tmp_path / "f", SACConfig(state="fusion", **TINY), encoder=tmp_path / "missing.pt")
    (tmp_path / "not.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a loadable checkpoint"):
        train_sac(tmp_path / "f", SACConfig(state="fusion", **TINY), encoder=tmp_path / "not.pt")


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_corrupt_or_incomplete_policy_runs_are_refused(privileged_run, tmp_path):
    src, _ = privileged_run
    run = tmp_path / "run"
    shutil.copytree(src, run)
    (run / "policy.zip").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="not a loadable SB3 SAC model"):
        evaluate(run, scenarios=("random",), episodes=1)
    (run / "policy.zip").unlink()
    with pytest.raises(ValueError, match="has no policy.zip"):
        evaluate(run, scenarios=("random",), episodes=1)
    (run / "config.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="is not a robosuite_peg SAC run"):
        evaluate(run, scenarios=("random",), episodes=1)


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_trained_policy_evaluates_with_the_protocol(privileged_run, tmp_path):
    run, _ = privileged_run
    res = evaluate(run, scenarios=("fixed", "hexagon"), episodes=1, seed=0, out_dir=tmp_path, video_episodes=0)
    data = json.loads((tmp_path / "results.json").read_text())
    assert list(data) == ["privileged_sac"] and data["privileged_sac"]["hexagon"]["episodes"] == 1
    for sc in ("fixed", "hexagon"):
        (rec,) = json.loads((tmp_path / sc / "episodes.json").read_text())["records"]
        counts = {k: res[sc][k] for k in ("success", "inserted", "contact", "failure")}
        assert counts == {k: int(k == rec["outcome"]) for k in counts}, (sc, rec["outcome"])  # counted in its class
        assert res[sc]["success_rate"] == float(rec["outcome"] == "success") and rec["shape"] == \
            ("square" if sc == "fixed" else "hexagon")


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_stochastic_evaluation_is_seeded_per_episode(privileged_run, tmp_path):
    """Sampled actions: the same episodes give the same records (seeded by the episode's seed), unlike the
    mean action's; named apart in results.json; refused for the baselines."""
    run, _ = privileged_run
    kwargs = dict(scenarios=("random",), episodes=2, seed=3, video_episodes=0)

    def records(out):
        rows = json.loads((out / "random" / "episodes.json").read_text())["records"]
        return [(r["seed"], r["cumulative_reward"], r["final_distance_mm"]) for r in rows]

    evaluate(run, out_dir=tmp_path / "s1", stochastic=True, **kwargs)
    evaluate(run, out_dir=tmp_path / "s2", stochastic=True, **kwargs)
    evaluate(run, out_dir=tmp_path / "mean", **kwargs)
    sampled, mean = records(tmp_path / "s1"), records(tmp_path / "mean")
    assert records(tmp_path / "s2") == sampled  # seeded per episode
    assert [r[0] for r in sampled] == [r[0] for r in mean] and sampled != mean  # same episodes, other actions
    # The mean action's records would overwrite the sampled ones' in that folder: refused, nothing lost.
    with pytest.raises(ValueError, match=r"random/episodes.json holds the episodes of 'privileged_sac_stochastic'"):
        evaluate(run, out_dir=tmp_path / "s1", **kwargs)
    assert records(tmp_path / "s1") == sampled
    # Without out_dir each result name has a folder of its own in the run (a copy here: the fixture is shared).
    copy = tmp_path / "run"
    shutil.copytree(run, copy, ignore=shutil.ignore_patterns("eval*", "tb"))
    evaluate(copy, stochastic=True, **kwargs)
    evaluate(copy, **kwargs)
    assert records(copy / "eval-stochastic") == sampled and records(copy / "eval") == mean
    data = {**json.loads((copy / "eval" / "results.json").read_text()),
            **json.loads((copy / "eval-stochastic" / "results.json").read_text())}
    assert sorted(data) == ["privileged_sac", "privileged_sac_stochastic"]
    assert data["privileged_sac_stochastic"]["random"]["actions"] == "stochastic"
    assert "actions" not in data["privileged_sac"]["random"]
    with pytest.raises(ValueError, match="stochastic actions and checkpoints are for SAC runs"):
        evaluate("scripted", out_dir=tmp_path / "c", stochastic=True, **kwargs)


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_best_checkpoint_evaluates_under_its_own_name(privileged_run, tmp_path):
    run, _ = privileged_run
    kwargs = dict(scenarios=("fixed",), episodes=1, seed=0, video_episodes=0)
    res = evaluate(run, out_dir=tmp_path / "e", checkpoint="best", **kwargs)
    data = json.loads((tmp_path / "e" / "results.json").read_text())
    assert list(data) == ["privileged_sac_best"] and res["fixed"]["checkpoint"] == "best"
    from robosuite_peg.rl.evaluate import default_eval_dir

    assert [default_eval_dir("paper", "paper", c, st) for c, st in (("final", False), ("best", False), ("best", True))] \
        == ["eval", "eval-best", "eval-best-stochastic"]
    assert default_eval_dir("uncertain", "paper") == "eval-uncertain"
    bare = tmp_path / "bare"
    shutil.copytree(run, bare, ignore=shutil.ignore_patterns("best", "checkpoints", "tb"))
    with pytest.raises(ValueError, match="has no best/best_model.zip.*eval_freq 0"):
        evaluate(bare, out_dir=tmp_path / "f", checkpoint="best", **kwargs)
    with pytest.raises(ValueError, match=r"checkpoint='last'; valid checkpoints are \['final', 'best'\]"):
        evaluate(run, out_dir=tmp_path / "g", checkpoint="last", **kwargs)
    with pytest.raises(ValueError, match="stochastic actions and checkpoints are for SAC runs"):
        evaluate("random", out_dir=tmp_path / "h", checkpoint="best", **kwargs)


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_fusion_sac_smoke_and_encoder_checks(fusion_run, tmp_path):
    fusion_dir, _ = fusion_run
    encoder = tmp_path / "fusion.pt"
    shutil.copy(fusion_dir / "fusion.pt", encoder)
    run = tmp_path / "sac"
    metrics = train_sac(run, SACConfig(state="fusion", seed=0, **{**TINY, "total_steps": 150, "eval_freq": 0}),
                        encoder=encoder)
    assert metrics["timesteps"] == 150 and (run / "policy.zip").exists()
    from stable_baselines3 import SAC

    assert SAC.load(run / "policy.zip").observation_space.shape == (134,)
    res = evaluate(run, scenarios=("circle",), episodes=1, seed=0, video_episodes=1)
    assert res["circle"]["episodes"] == 1 and (run / "eval" / "rollouts.gif").exists()
    # The policy is bound to its encoder: a changed or missing file is a clear error, not a silent mismatch.
    encoder.write_bytes(encoder.read_bytes() + b"\0")
    with pytest.raises(ValueError, match="changed after"):
        evaluate(run, scenarios=("circle",), episodes=1)
    encoder.unlink()
    with pytest.raises(ValueError, match="no longer exists"):
        evaluate(run, scenarios=("circle",), episodes=1)


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_sac_with_subprocess_envs_and_the_force_penalty(tmp_path):
    config = SACConfig(state="pose_ft", n_envs=2, seed=1, force_penalty_weight=0.05, force_penalty_threshold_n=5.0,
                       **{**TINY, "total_steps": 200, "eval_freq": 0, "checkpoint_freq": 0})
    metrics = train_sac(tmp_path / "run", config)
    assert metrics["timesteps"] == 200 and metrics["episodes"] == 2  # 100 steps per env: one 60-step episode each
    episodes = read_episodes(tmp_path / "run" / "train_episodes.csv")
    assert {e["env"] for e in episodes} == {0.0, 1.0}
    assert read_run_config(tmp_path / "run")["config"] == config  # the penalty's settings are saved with the run
    # The logged episode sum is consistent with the logged peak: zero if the peak stayed under the threshold.
    for e in episodes:
        assert e["force_penalty"] >= 0.0 and (e["force_penalty"] == 0.0) == (e["peak_force_n"] <= 5.0)


# ---------------------------------------------------------------------------------------- command line


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "robosuite_peg", *args], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.mark.slow  # CLI runs in subprocesses (10-20 s)
def test_cli_bad_input_gives_clear_errors(tmp_path):
    r = _cli("evaluate", "--policy", str(tmp_path / "nope"), "--episodes", "1")
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = _cli("evaluate", "--policy", "scripted", "--scenario", "upside-down")
    assert r.returncode == 2 and "scenario 'upside-down' is unknown; valid scenarios are ['fixed', 'random']" in r.stderr
    r = _cli("evaluate", "--policy", "scripted", "--success-force", "max")
    assert r.returncode == 2 and "invalid choice: 'max'" in r.stderr
    r = _cli("train-sac", "--state", "pose_ft", "--out", str(tmp_path / "y"), "--force-penalty-weight", "-1")
    assert r.returncode == 2 and "force_penalty_weight=-1.0 must be a finite number >= 0" in r.stderr
    r = _cli("train-sac", "--out", str(tmp_path / "x"), "--steps", "10")
    assert r.returncode == 2 and "needs --encoder" in r.stderr
    r = _cli("pipeline", "--preset", "huge", "--out", str(tmp_path / "p"))
    assert r.returncode == 2 and "invalid choice: 'huge'" in r.stderr


@pytest.mark.slow  # CLI runs in subprocesses (10-20 s)
def test_cli_evaluate_prints_the_table(tmp_path):
    r = _cli("evaluate", "--policy", "scripted", "--scenario", "hexagon", "--episodes", "2", "--out", str(tmp_path),
             "--video-episodes", "0", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "hexagon" in r.stdout and "100.0%" in r.stdout and "peak N med/p95" in r.stdout
    saved = json.loads((tmp_path / "results.json").read_text())["scripted"]["hexagon"]
    assert saved["success"] == 2 and saved["success_force"] == "end"


def test_cli_defaults_come_from_the_config():
    from robosuite_peg.cli import build_parser

    args = build_parser().parse_args(["train-sac", "--out", "x"])
    c = SACConfig()
    assert (args.force_penalty_weight, args.force_penalty_threshold) == (c.force_penalty_weight, c.force_penalty_threshold_n)
    assert (args.state, args.seed, args.device, args.n_envs, args.shape) == (c.state, c.seed, c.device, c.n_envs, c.shape)
    assert (args.overlap, args.train_freq, args.gradient_steps) == (c.overlap, c.train_freq, c.gradient_steps)
    assert build_parser().parse_args(["evaluate", "--policy", "scripted"]).success_force == "end"


# ---------------------------------------------------------------------------------------- task conditions


def test_sac_config_round_trips_the_condition():
    c = SACConfig(state="pose_ft", condition="uncertain", task_kwargs={"clearance": 0.001, "hole_pose_range": {"xy": 0.01}})
    d = json.loads(json.dumps(c.to_dict()))
    assert (d["condition"], d["task_kwargs"]) == ("uncertain", {"clearance": 0.001, "hole_pose_range": {"xy": 0.01}})
    assert SACConfig.from_dict(d) == c and hash(SACConfig.from_dict(d)) == hash(c)
    assert c.task_env_kwargs() == {"condition": "uncertain", "clearance": 0.001, "hole_pose_range": {"xy": 0.01}}
    assert SACConfig(sensor_noise=None).task_env_kwargs() == {"condition": "paper", "sensor_noise": None}
    old = {k: v for k, v in SACConfig().to_dict().items() if k not in ("condition", "task_kwargs", "allow_condition_mismatch")}
    assert SACConfig.from_dict(old).condition == "paper"  # runs saved before conditions existed are paper runs


@pytest.mark.parametrize("kwargs, match", [
    (dict(condition="windy"), r"condition='windy'; valid conditions are \['paper', 'uncertain', 'tight', 'moving_hole', 'tight_fit', 'randomized'\]"),
    (dict(task_kwargs={"clearence": 0.001}), r"task kwargs \['clearence'\] are unknown.*valid task kwargs are \['clearance'"),
    (dict(task_kwargs={"peg_shape": "circle"}), r"\['peg_shape'\] are unknown or set by the command itself"),
    (dict(task_kwargs={"clearance": 0.05}), r"clearance=0.05 m must lie in the open interval"),
    (dict(task_kwargs={"action_space": "xyzw"}), r"action_space='xyzw'; valid action spaces"),
    (dict(task_kwargs={"hole_pose_range": {"x": 0.01}}), r"hole_pose_range has unknown keys \['x'\]"),
    (dict(task_kwargs=[("clearance", 0.001)]), r"must be a dict"),
])
def test_sac_config_rejects_bad_conditions_and_task_kwargs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SACConfig(**kwargs)


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_baselines_evaluate_under_the_tight_condition_with_4d_actions(tmp_path):
    res = evaluate("scripted", scenarios=("fixed", "random"), episodes=2, seed=5, out_dir=tmp_path / "s", video_episodes=0,
                   condition="tight")
    for sc in ("fixed", "random"):
        assert (res[sc]["condition"], res[sc]["task_kwargs"], res[sc]["train_condition"]) == ("tight", {}, None)
    assert res["random"]["success"] >= 1  # the privileged inserter turns the peg to the hole's yaw and gets in
    saved = json.loads((tmp_path / "s" / "results.json").read_text())["scripted"]["random"]
    assert saved["condition"] == "tight"
    eps = {sc: json.loads((tmp_path / "s" / sc / "episodes.json").read_text()) for sc in ("fixed", "random")}
    assert eps["random"]["condition"] == "tight"
    holes = [r["hole_pose"] for r in eps["random"]["records"]]
    assert holes[0] != holes[1] and all(abs(h[2]) <= np.radians(5) + 1e-9 for h in holes)  # the hole moves and turns
    fixed = eps["fixed"]["records"]
    assert fixed[0]["hole_pose"] == fixed[1]["hole_pose"] and fixed[0]["start_pos"] == fixed[1]["start_pos"]
    rnd = evaluate("random", scenarios=("random",), episodes=1, seed=5, out_dir=tmp_path / "r", video_episodes=0,
                   condition="tight", task_kwargs={"clearance": 0.0005})
    assert rnd["random"]["episodes"] == 1 and rnd["random"]["task_kwargs"] == {"clearance": 0.0005}
    rec = json.loads((tmp_path / "r" / "random" / "episodes.json").read_text())["records"][0]
    assert rec["hole_pose"] == holes[0]  # paired: the same episode seeds give the same holes
    # Another condition is another evaluation: the finished paper-less scenario is re-run, not reused.
    again = evaluate("scripted", scenarios=("random",), episodes=2, seed=5, out_dir=tmp_path / "s", video_episodes=0)
    assert again["random"]["condition"] == "paper"
    with pytest.raises(ValueError, match="condition='windy'"):
        evaluate("scripted", scenarios=("random",), episodes=1, out_dir=tmp_path, condition="windy")


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_sac_trains_and_evaluates_with_the_4d_action_of_tight(tmp_path):
    from stable_baselines3 import SAC

    config = SACConfig(state="privileged", seed=0, condition="tight",
                       **{**TINY, "total_steps": 130, "eval_freq": 0, "checkpoint_freq": 0, "horizon": 40})
    metrics = train_sac(tmp_path / "run", config)
    assert metrics["condition"] == "tight" and metrics["timesteps"] == 130
    assert SAC.load(tmp_path / "run" / "policy.zip").action_space.shape == (4,)
    record = read_run_config(tmp_path / "run")
    assert record["config"].condition == "tight" and json.loads((tmp_path / "run" / "config.json").read_text())["config"]["condition"] == "tight"
    res = evaluate(tmp_path / "run", scenarios=("random",), episodes=1, seed=0, video_episodes=0)
    assert (res["random"]["condition"], res["random"]["train_condition"]) == ("tight", "tight")
    assert (tmp_path / "run" / "eval" / "results.json").exists()
    # A generalisation probe under another condition is allowed, written beside, not over, the own evaluation;
    # a 4-D policy in the 3-D paper task is a clear error, unless the probe keeps the 4-D action.
    with pytest.raises(ValueError, match=r"acts in 4-D \(trained under condition 'tight'\), but condition 'paper'"):
        evaluate(tmp_path / "run", scenarios=("random",), episodes=1, seed=0, video_episodes=0, condition="paper")
    probe = evaluate(tmp_path / "run", scenarios=("random",), episodes=1, seed=0, video_episodes=0, condition="uncertain",
                     task_kwargs={"action_space": "xyz_yaw"})
    assert (probe["random"]["condition"], probe["random"]["train_condition"]) == ("uncertain", "tight")
    assert json.loads((tmp_path / "run" / "eval-uncertain" / "results.json").read_text())["privileged_sac"]["random"][
        "condition"] == "uncertain"


def test_privileged_state_yaw_is_relative_to_the_hole():
    from robosuite_peg.rl import make_state_env

    env = make_state_env("privileged", condition="tight", horizon=10)
    try:
        obs, _ = env.reset(seed=3)
        task = env.unwrapped.robosuite_env
        assert abs(task.hole_pose[2]) > 1e-3  # a turned hole
        assert obs[5] == pytest.approx(-task.hole_pose[2], abs=1e-4)  # unturned peg: yaw relative to the hole = -hole yaw
        for _ in range(6):  # servo the relative yaw to zero with the 4th action component
            turn = np.clip(-obs[5] / task.action_scale_rad, -1, 1)
            obs, *_ = env.step(np.array([0, 0, 0, turn], np.float32))
        assert abs(obs[5]) < 0.1 * abs(task.hole_pose[2])
        assert task.peg_yaw == pytest.approx(task.hole_pose[2], abs=0.1 * abs(task.hole_pose[2]))
    finally:
        env.close()


@pytest.mark.slow  # CLI runs in subprocesses (10-20 s)
def test_cli_condition_and_task_kwargs_errors(tmp_path):
    r = _cli("evaluate", "--policy", "scripted", "--condition", "windy", "--out", str(tmp_path))
    assert r.returncode == 2 and "invalid choice: 'windy'" in r.stderr
    r = _cli("evaluate", "--policy", "scripted", "--task-kwargs", "{clearance: 1}", "--out", str(tmp_path))
    assert r.returncode == 2 and r.stderr.strip().endswith("is not valid JSON (Expecting property name enclosed in "
                                                           "double quotes: line 1 column 2 (char 1))")
    ours = [line for line in r.stderr.splitlines() if not line.startswith("[robosuite")]  # robosuite's import warnings
    assert len(ours) == 1 and "Traceback" not in r.stderr
    r = _cli("train-sac", "--state", "pose_ft", "--out", str(tmp_path / "x"), "--task-kwargs", '{"horizon": 5}')
    assert r.returncode == 2 and "task kwargs ['horizon'] are unknown or set by the command itself" in r.stderr
    assert not (tmp_path / "x").exists()
    r = _cli("pipeline", "--preset", "quick", "--out", str(tmp_path / "p"), "--task-kwargs", '{"chamfer_m": 1}')
    assert r.returncode == 2 and "chamfer_m=1 must lie in [0, 0.005] m" in r.stderr


def test_cli_condition_defaults_come_from_the_configs():
    from robosuite_peg.cli import build_parser
    from robosuite_peg.exploration import CollectConfig

    parser = build_parser()
    args = parser.parse_args(["train-sac", "--out", "x", "--condition", "tight", "--task-kwargs", '{"clearance": 0.001}',
                              "--allow-condition-mismatch"])
    assert (args.condition, args.task_kwargs, args.allow_condition_mismatch) == ("tight", '{"clearance": 0.001}', True)
    assert parser.parse_args(["train-sac", "--out", "x"]).condition == SACConfig().condition
    collect_args = parser.parse_args(["collect", "--out", "x", "--samples", "3"])
    c = CollectConfig(samples=3)
    assert (collect_args.condition, collect_args.shard_size, collect_args.episode_steps) == (c.condition, c.shard_size,
                                                                                             c.episode_steps)
    assert collect_args.threshold == c.exploration.threshold and collect_args.candidates == c.exploration.n_candidates
    # evaluate / train-fusion / pipeline: None = the policy's / the dataset's / the preset's condition.
    assert parser.parse_args(["evaluate", "--policy", "scripted"]).condition is None
    assert parser.parse_args(["train-fusion", "--data", "d", "--out", "o"]).condition is None
    assert parser.parse_args(["pipeline", "--preset", "quick", "--out", "o"]).condition is None


# ---------------------------------------------------------------------------------------- overlapped collection (speed)


def _replay(run):
    import pickle

    with open(run / "checkpoints" / "replay_buffer.pkl", "rb") as f:
        return pickle.load(f)


def _assert_same_learning(run_a, run_b, n):
    """Same replay buffer (``n`` transitions written, its capacity ``TINY["total_steps"]``: a longer run wraps
    around), same final networks, same episode log."""
    import torch
    from stable_baselines3 import SAC

    a, b = _replay(run_a), _replay(run_b)
    assert (a.pos, a.full) == (b.pos, b.full) == (n % a.buffer_size, True)
    for name in ("observations", "actions", "rewards", "next_observations", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert np.abs(a.observations).sum(axis=-1).all()  # every slot holds a transition
    pa, pb = SAC.load(run_a / "policy.zip").policy.state_dict(), SAC.load(run_b / "policy.zip").policy.state_dict()
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    assert (run_a / "train_episodes.csv").read_text() == (run_b / "train_episodes.csv").read_text()


@pytest.mark.slow  # three tiny SAC runs (~10 s each)
def test_periodic_evaluations_do_not_change_what_training_learns(tmp_path):
    """The same seed with evaluations (mean or sampled actions) and without: the same transitions, networks and
    episode log. (SB3's replay buffer samples from the global ``np.random``, which the evaluation env's resets
    draw from: without the callback's isolation the runs parted at the first evaluation.)"""
    runs = {}
    for name, extra in (("none", {"eval_freq": 0}), ("mean", {"eval_freq": 120}),
                        ("sampled", {"eval_freq": 120, "eval_deterministic": False})):
        runs[name] = tmp_path / name
        train_sac(runs[name], SACConfig(state="privileged", seed=0, **{**TINY, **extra}))
    for name in ("mean", "sampled"):
        assert np.load(runs[name] / "eval" / "evaluations.npz")["timesteps"].tolist() == [120, 240]
        _assert_same_learning(runs["none"], runs[name], TINY["total_steps"])


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_overlapped_collection_replays_the_serial_path_exactly(privileged_run, tmp_path):
    """The env in a subprocess with each update run during the env step: the serial run's transitions and updates."""
    serial, serial_metrics = privileged_run
    run = tmp_path / "overlap"
    metrics = train_sac(run, SACConfig(state="privileged", seed=0, overlap=True, **TINY))
    assert metrics["gradient_updates"] == serial_metrics["gradient_updates"] == 140
    # Most updates ran during the env step; some drew the newest transition and waited (tiny buffer); the
    # eval and checkpoint steps (callbacks that read the model) were not overlapped.
    ahead, waited = metrics["overlap_updates"]["ahead"], metrics["overlap_updates"]["waited"]
    assert ahead > 50 and waited > 0 and ahead + waited < 140
    _assert_same_learning(serial, run, 240)
    assert read_run_config(run)["config"].overlap is True and "overlap_updates" not in serial_metrics


@pytest.mark.slow  # uses the trained privileged SAC run (module fixture, ~9 s)
def test_overlapped_resume_continues_exactly(privileged_run, tmp_path):
    """A serial run resumed with overlap on learns exactly what it learns resumed serially (overlap is resumable)."""
    src, _ = privileged_run
    runs = {}
    for overlap in (False, True):
        runs[overlap] = tmp_path / f"overlap_{overlap}"
        shutil.copytree(src, runs[overlap])
        metrics = train_sac(runs[overlap], SACConfig(state="privileged", seed=0, overlap=overlap, **{**TINY, "total_steps": 360}),
                            resume=True)
        assert metrics["timesteps"] == 360 and metrics["gradient_updates"] == 260 and metrics["resumed_from_step"] == 240
    _assert_same_learning(runs[False], runs[True], 360)


@pytest.mark.parametrize("kwargs, match", [
    ({"n_envs": 0}, r"n_envs=0 must be an integer >= 1"),
    ({"n_envs": 2.0}, r"n_envs=2.0 must be an integer >= 1"),
    ({"n_envs": True}, r"n_envs=True must be an integer >= 1"),
    ({"n_envs": 33}, r"n_envs=33 must lie in \[1, 32\]"),
    ({"overlap": "yes"}, r"overlap='yes' must be True or False"),
])
def test_sac_config_rejects_bad_n_envs_and_overlap(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SACConfig(state="privileged", **kwargs)


@pytest.mark.parametrize("value", ["no", 0, None])
def test_sac_config_rejects_a_non_bool_eval_deterministic(value):
    with pytest.raises(ValueError, match=rf"eval_deterministic={value!r} must be True or False"):
        SACConfig(eval_deterministic=value)


@pytest.mark.parametrize("stochastic", [False, True])
def test_periodic_evaluation_acts_as_eval_deterministic_says(tmp_path, monkeypatch, stochastic):
    """``eval_deterministic=False`` (``--eval-stochastic``) reaches SB3's evaluation: the policy is asked for sampled
    actions, and the run's config and CLI say so; old configs without the key load as the default (mean actions)."""
    import stable_baselines3.common.callbacks as sb3_callbacks

    from robosuite_peg.cli import build_parser

    asked, real = [], sb3_callbacks.evaluate_policy

    def recording_evaluate(model, env, **kwargs):
        asked.append(kwargs["deterministic"])
        return real(model, env, **kwargs)

    monkeypatch.setattr(sb3_callbacks, "evaluate_policy", recording_evaluate)
    config = SACConfig(state="privileged", seed=0, eval_deterministic=not stochastic,
                       **{**TINY, "total_steps": 200, "checkpoint_freq": 0})
    train_sac(tmp_path / "run", config)
    assert asked == [not stochastic]
    assert read_run_config(tmp_path / "run")["config"].eval_deterministic is (not stochastic)
    args = build_parser().parse_args(["train-sac", "--out", "x"] + (["--eval-stochastic"] if stochastic else []))
    assert args.eval_stochastic is stochastic and SACConfig().eval_deterministic is True
    old = {k: v for k, v in config.to_dict().items() if k != "eval_deterministic"}
    assert SACConfig.from_dict(old).eval_deterministic is True


@pytest.mark.slow  # CLI runs in subprocesses (10-20 s)
def test_cli_bad_n_envs_and_overlap_give_clear_errors(tmp_path):
    r = _cli("train-sac", "--state", "pose_ft", "--out", str(tmp_path / "a"), "--n-envs", "0")
    assert r.returncode == 2 and "--n-envs" in r.stderr and "0" in r.stderr
    r = _cli("train-sac", "--state", "pose_ft", "--out", str(tmp_path / "b"), "--n-envs", "64")
    assert r.returncode == 2 and "n_envs=64 must lie in [1, 32]" in r.stderr
    r = _cli("train-sac", "--state", "pose_ft", "--out", str(tmp_path / "c"), "--overlap=maybe")
    assert r.returncode == 2 and "--overlap" in r.stderr
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.mark.slow  # full evaluations or SAC runs (5-55 s)
def test_overlapped_collection_keeps_the_per_env_sequences_of_parallel_envs(tmp_path):
    """Two envs in subprocesses, serial vs overlapped updates: the same per-env transitions and networks."""
    runs = {}
    for overlap in (False, True):
        runs[overlap] = tmp_path / f"overlap_{overlap}"
        config = SACConfig(state="pose_ft", n_envs=2, seed=3, overlap=overlap,
                           **{**TINY, "total_steps": 160, "learning_starts": 60, "eval_freq": 0, "checkpoint_freq": 160})
        metrics = train_sac(runs[overlap], config)
        assert metrics["timesteps"] == 160 and metrics["gradient_updates"] == 50  # 80 vec steps, 30 of them random
    assert metrics["overlap_updates"]["ahead"] > 0
    a, b = _replay(runs[False]), _replay(runs[True])
    assert a.observations.shape[1] == 2  # (step, env, ...): one sequence per env
    for name in ("observations", "actions", "rewards", "dones"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# ---------------------------------------------------------------------------------------- lean updates, spinning pipes (speed)


class _NoiseEnv(gymnasium.Env):
    """A 134-d env of seeded noise (the fused state's size): SAC updates without a simulator."""

    observation_space = gymnasium.spaces.Box(-1, 1, (134,), np.float32)
    action_space = gymnasium.spaces.Box(-1, 1, (3,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self.np_random.standard_normal(134).astype(np.float32), {}

    def step(self, action):
        obs = self.np_random.standard_normal(134).astype(np.float32)
        return obs, float(action @ obs[:3]), bool(self.np_random.random() < 0.02), False, {}


def test_lean_sac_updates_equal_stock_sb3_bit_for_bit():
    """LeanSAC (critics detached in the actor loss, foreach Adam) learns exactly what SB3's SAC learns."""
    import torch
    from stable_baselines3 import SAC

    from robosuite_peg.rl.overlap import LeanSAC

    models = {}
    for algo in (SAC, LeanSAC):
        torch.manual_seed(0)
        model = algo("MlpPolicy", _NoiseEnv(), batch_size=64, learning_starts=50, buffer_size=1000, seed=0, device="cpu",
                     policy_kwargs={"net_arch": [64, 64]})
        model.learn(300)
        models[algo] = model
    stock, lean = models[SAC], models[LeanSAC]
    assert lean.actor.optimizer.defaults["foreach"] is True and stock._n_updates == lean._n_updates == 250
    a, b = stock.policy.state_dict(), lean.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert torch.equal(stock.log_ent_coef, lean.log_ent_coef)
    # The critics still learn (their weights are detached only inside the actor loss).
    assert lean.critic.qf0[0].weight.requires_grad
    # A copy of the policy is a copy (the critic's forward reads its own weights).
    import copy

    twin = copy.deepcopy(lean.policy)
    with torch.no_grad():
        twin.critic.qf0[0].weight.add_(1.0)
    obs, act = torch.ones(4, 134), torch.ones(4, 3, requires_grad=True)
    assert not torch.equal(twin.critic(obs, act)[0], lean.critic(obs, act)[0])


def _noise_env():
    return _NoiseEnv()


def test_spinning_subprocess_env_gives_the_blocking_ones_transitions():
    from robosuite_peg.rl.overlap import SeededSubprocVecEnv

    out = {}
    for spin in (0.0, 0.05):
        env = SeededSubprocVecEnv([_noise_env, _noise_env], start_method="spawn", spin_s=spin)
        try:
            assert env.spin_s == spin
            env.seed(5)
            obs = [env.reset()]
            for t in range(20):
                obs.append(env.step(np.full((2, 3), 0.1 * (t % 5), np.float32))[0])
        finally:
            env.close()
        out[spin] = np.stack(obs)
    np.testing.assert_array_equal(out[0.0], out[0.05])


def test_adaptive_spinning_follows_the_machine_load(monkeypatch):
    from robosuite_peg.rl import overlap

    class Pipe:
        def poll(self, timeout):
            return False

    conn = overlap.SpinConnection(Pipe(), spin_s=0.01, adaptive=True)
    monkeypatch.setattr(overlap, "available_cpus", lambda: 2)
    monkeypatch.setattr(overlap.os, "getloadavg", lambda: (2.3, 2.0, 2.0))
    assert overlap.machine_has_room() and conn.spinning()
    monkeypatch.setattr(overlap.os, "getloadavg", lambda: (3.1, 2.0, 2.0))  # a third job on two CPUs
    assert not overlap.machine_has_room()
    assert conn.spinning()  # checked once a second
    conn._next_check = 0.0
    assert not conn.spinning()
    assert not overlap.SpinConnection(Pipe(), spin_s=0.0).spinning()
    assert overlap.SpinConnection(Pipe(), spin_s=0.01).spinning()  # fixed spinning ignores the load


@pytest.mark.parametrize("spin", [-1.0, 11.0, "fast", True])
def test_subprocess_env_rejects_a_bad_spin_time(spin):
    from robosuite_peg.rl.overlap import SeededSubprocVecEnv

    with pytest.raises(ValueError, match=r"spin_s=.* must be a number of seconds in \[0, 10\]"):
        SeededSubprocVecEnv([_noise_env], spin_s=spin)


def test_best_model_is_chosen_by_success_rate_then_reward(tmp_path, monkeypatch):
    """SB3 keeps the highest mean reward, which prefers a peg jammed in the hole (it earns every step) over a
    success; the run's callback keeps the highest success rate, ties broken by reward, and resumes from
    best.json."""
    import stable_baselines3.common.callbacks as sb3_callbacks
    from stable_baselines3 import SAC as StockSAC
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv

    from robosuite_peg.rl.train import SuccessEvalCallback

    gym_env = DummyVecEnv([lambda: gymnasium.make("Pendulum-v1")])
    model = StockSAC("MlpPolicy", gym_env, policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")
    model.set_logger(configure(None, []))
    saved = []
    monkeypatch.setattr(model, "save", lambda path: saved.append(model.num_timesteps))
    # (mean reward, successes of 5 episodes) per evaluation
    evaluations = iter([(100.0, 0), (50.0, 2), (200.0, 2), (4500.0, 1), (-400.0, 2)])

    def fake_evaluate(model, env, n_eval_episodes, callback, **kwargs):
        reward, successes = next(evaluations)
        for i in range(n_eval_episodes):
            callback({"info": {"is_success": i < successes}, "done": True}, {})
        return [reward] * n_eval_episodes, [1] * n_eval_episodes

    monkeypatch.setattr(sb3_callbacks, "evaluate_policy", fake_evaluate)

    def run(n_evals: int) -> SuccessEvalCallback:
        cb = SuccessEvalCallback(gym_env, best_model_save_path=tmp_path / "best", n_eval_episodes=5, eval_freq=1,
                                 verbose=0)
        cb.init_callback(model)
        for _ in range(n_evals):
            model.num_timesteps += 100
            cb.on_step()
        return cb

    cb = run(4)
    assert cb.best_key == (0.4, 200.0)
    assert json.loads((tmp_path / "best" / "best.json").read_text()) == {"timesteps": 300, "success_rate": 0.4,
                                                                        "mean_reward": 200.0}
    assert saved == [100, 200, 300]  # not the 4500-reward evaluation at 1 success of 5
    cb = run(1)  # resumed: 0.4 at -400 does not beat 0.4 at 200 from best.json
    assert cb.best_key == (0.4, 200.0) and saved == [100, 200, 300]


def test_success_eval_callback_does_not_warn_about_the_overlapped_training_env():
    """With ``--overlap`` training steps a SubprocVecEnv and the periodic evaluation a DummyVecEnv on purpose:
    SB3's ``EvalCallback`` warns about the mismatch, the run's callback does not."""
    import warnings

    from stable_baselines3 import SAC as StockSAC
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from robosuite_peg.rl.train import SuccessEvalCallback

    class OtherVecEnv(DummyVecEnv):
        pass

    model = StockSAC("MlpPolicy", DummyVecEnv([lambda: gymnasium.make("Pendulum-v1")]), policy_kwargs={"net_arch": [8]},
                     seed=0, device="cpu")
    for cls, expect in ((EvalCallback, 1), (SuccessEvalCallback, 0)):
        cb = cls(OtherVecEnv([lambda: gymnasium.make("Pendulum-v1")]), eval_freq=10, n_eval_episodes=1, verbose=0)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            cb.init_callback(model)
        assert sum("not of the same type" in str(w.message) for w in caught) == expect, cls.__name__


# ---------------------------------------------------------------------------------------- recipes and demonstrations


def test_recipes_resolve_and_validate():
    from robosuite_peg.cli import build_parser
    from robosuite_peg.rl.config import RECIPES

    assert SACConfig().recipe == "demos" and SACConfig().resolved_demo_episodes == RECIPES["demos"]["demo_episodes"] > 0
    paper = SACConfig(recipe="paper", total_steps=1000)
    assert paper.resolved_demo_episodes == 0 and paper.resolved_buffer_size == 1000  # the paper's learner, as before
    demos = SACConfig(demo_episodes=3, total_steps=1000, horizon=50)
    assert demos.resolved_buffer_size == 1000 + 3 * 50  # online steps never evict a demonstration
    with pytest.raises(ValueError, match=r"recipe='fast'.*\['demos', 'demos-bc', 'demos-bc-anchor', 'demos-bc-warm', 'paper'\]"):
        SACConfig(recipe="fast")
    bc = SACConfig(recipe="demos-bc")  # tight's: more demonstrations, and the actor held to them where Q prefers them
    assert (bc.resolved_demo_episodes, bc.resolved_n_steps, bc.resolved_bc_weight) == (50, 5, 1.0)
    assert SACConfig(recipe="demos-bc", bc_weight=0.5).resolved_bc_weight == 0.5  # an explicit field wins
    warm = SACConfig(recipe="demos-bc-warm")  # and a cloned warm start, then the actor held while the critics learn
    assert (warm.resolved_demo_episodes, warm.resolved_bc_weight, warm.resolved_bc_pretrain_steps,
            warm.resolved_actor_freeze_steps) == (100, 1.0, 5000, 5000)
    assert (bc.resolved_bc_pretrain_steps, bc.resolved_actor_freeze_steps) == (0, 0)  # the earlier recipes as they were
    anchor = SACConfig(recipe="demos-bc-anchor")  # the warm start, then the clone held on by an unfiltered term
    assert (anchor.resolved_bc_weight, anchor.resolved_bc_q_filter, anchor.resolved_bc_pretrain_steps,
            anchor.resolved_actor_freeze_steps) == (20.0, False, 5000, 5000) and warm.resolved_bc_q_filter
    for name in ("bc_pretrain_steps", "actor_freeze_steps"):
        with pytest.raises(ValueError, match=rf"{name}=-1 .*\[0, 200000\]"):
            SACConfig(**{name: -1})
    with pytest.raises(ValueError, match="bc_pretrain_steps=10 needs demonstrations"):
        SACConfig(recipe="paper", bc_pretrain_steps=10)
    assert (warm.resolved_temperature_init, warm.resolved_target_entropy) == (1.0, "auto")  # SB3's, as measured
    cool = SACConfig(recipe="demos-bc-warm", temperature_init=0.01, target_entropy="clone")
    assert (cool.resolved_temperature_init, cool.resolved_target_entropy) == (0.01, "clone")
    assert SACConfig(target_entropy=-2).resolved_target_entropy == -2.0
    for bad, match in ((dict(temperature_init=0.0), r"temperature_init=0.0 must be None or a number in \(0, 100\]"),
                       (dict(temperature_init=True), "temperature_init=True"),
                       (dict(target_entropy="low"), r"target_entropy='low' must be None, one of \['auto', 'clone'\]"),
                       (dict(target_entropy=float("nan")), "target_entropy=nan"),
                       (dict(target_entropy="clone"), "target_entropy='clone' needs a cloned actor")):
        with pytest.raises(ValueError, match=match):
            SACConfig(**bad)
    # Left at None they stay out of the saved config: runs and study hashes from before them are unchanged.
    assert "temperature_init" not in SACConfig().to_dict() and cool.to_dict()["target_entropy"] == "clone"
    assert SACConfig.from_dict(cool.to_dict()) == cool
    with pytest.raises(ValueError, match=r"demo_episodes=-1 .*\[0, 1000\]"):
        SACConfig(demo_episodes=-1)
    with pytest.raises(ValueError, match="needs n_envs=1"):
        SACConfig(n_envs=2)
    assert SACConfig(n_envs=2, recipe="paper").n_envs == 2
    # A run written before recipes existed trained the paper's way.
    old = {k: v for k, v in SACConfig().to_dict().items() if k not in ("recipe", "demo_episodes")}
    assert SACConfig.from_dict(old).recipe == "paper"
    args = build_parser().parse_args(["train-sac", "--out", "x", "--recipe", "paper", "--demo-episodes", "4"])
    assert (args.recipe, args.demo_episodes) == ("paper", 4)
    args = build_parser().parse_args(["train-sac", "--out", "x", "--temperature-init", "0.01", "--target-entropy", "clone"])
    assert (args.temperature_init, args.target_entropy) == (0.01, "clone")
    assert build_parser().parse_args(["train-sac", "--out", "x", "--target-entropy", "-2.5"]).target_entropy == -2.5
    assert build_parser().parse_args(["train-sac", "--out", "x"]).recipe == SACConfig().recipe


def test_demonstrations_are_the_training_envs_own_transitions():
    from robosuite_peg.rl.demos import DEMO_SEED_OFFSET, collect_demonstrations
    from robosuite_peg.rl.train import build_env

    config = SACConfig(state="privileged", seed=5, horizon=120, demo_episodes=2)
    demos = collect_demonstrations(config, None, 2)
    n = demos["steps"]
    assert demos["episodes"] == 2 and demos["successes"] == 2  # the scripted inserter solves the paper task
    assert demos["obs"].shape == (n, 12) and demos["actions"].shape == (n, 3) and demos["rewards"].shape == (n,)
    assert demos["dones"].sum() == 2 and demos["dones"][-1] and not demos["timeouts"].any()
    assert np.all(np.abs(demos["actions"]) <= 1.0)
    np.testing.assert_array_equal(demos["obs"][1:][~demos["dones"][:-1]], demos["next_obs"][:-1][~demos["dones"][:-1]])
    # The same steps replayed in a fresh training env give the same observations and training rewards.
    env = build_env(config, None, training=True)
    try:
        obs, _ = env.reset(seed=5 + DEMO_SEED_OFFSET)
        np.testing.assert_array_equal(obs, demos["obs"][0])
        first = int(np.argmax(demos["dones"])) + 1
        for i in range(first):
            obs, reward, terminated, truncated, info = env.step(demos["actions"][i])
            np.testing.assert_array_equal(obs, demos["next_obs"][i])
            assert reward == pytest.approx(float(demos["rewards"][i]), rel=1e-6)
        assert terminated and info["is_success"]
        assert demos["rewards"][first - 1] > config.resolved_success_bonus  # the success step carries the bonus
    finally:
        env.close()


def test_train_sac_seeds_the_replay_buffer_with_demonstrations(tmp_path):
    from dataclasses import replace

    from stable_baselines3 import SAC

    run = tmp_path / "run"
    config = SACConfig(state="privileged", seed=0, demo_episodes=2, **{**TINY, "recipe": "demos", "eval_freq": 0, "horizon": 120})
    metrics = train_sac(run, config)
    record = json.loads((run / "demos.json").read_text())
    assert record["episodes"] == 2 and record["successes"] == 2 and record == metrics["demonstrations"]
    assert metrics["recipe"] == "demos" and json.loads((run / "config.json").read_text())["config"]["recipe"] == "demos"
    model = SAC.load(run / "checkpoints" / "model.zip")
    model.load_replay_buffer(run / "checkpoints" / "replay_buffer.pkl")
    buf = model.replay_buffer
    assert buf.size() == record["transitions"] + config.total_steps  # demonstrations first, then every online step
    assert buf.rewards[: record["transitions"]].max() > config.resolved_success_bonus  # the successes are in it
    plain = train_sac(tmp_path / "plain", replace(config, recipe="paper", demo_episodes=None))
    assert plain.get("demonstrations") is None and not (tmp_path / "plain" / "demos.json").exists()


def test_warm_start_clones_the_script_then_holds_the_actor_while_the_critics_learn(tmp_path):
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import configure

    from robosuite_peg.rl.demos import ActorFreeze

    # 100 random steps and no update: the run's policy is the cloned actor.
    config = SACConfig(state="privileged", seed=0, demo_episodes=1, **{**TINY, "recipe": "demos", "eval_freq": 0, "horizon": 120,
                                                                        "total_steps": 100, "bc_pretrain_steps": 150},
                       temperature_init=0.05, target_entropy="clone")
    train_sac(tmp_path / "run", config)
    record = json.loads((tmp_path / "run" / "demos.json").read_text())
    assert record["pretrain"]["steps"] == 150 and record["pretrain"]["loss_last"] < record["pretrain"]["loss_first"]
    model = SAC.load(tmp_path / "run" / "checkpoints" / "model.zip", device="cpu")
    # The temperature starts where asked, and its target is the clone's own entropy, saved with the model (resume).
    assert float(model.log_ent_coef.detach().exp()) == pytest.approx(0.05)
    assert model.target_entropy == record["pretrain"]["target_entropy"] != -3.0 and math.isfinite(model.target_entropy)
    model.load_replay_buffer(tmp_path / "run" / "checkpoints" / "replay_buffer.pkl")
    model.set_logger(configure(None, []))  # SB3's train() logs; learn() would set one
    actor = lambda: [p.detach().clone() for p in model.actor.parameters()]  # noqa: E731
    critic = lambda: [p.detach().clone() for p in model.critic.parameters()]  # noqa: E731
    same = lambda a, b: all(bool((x == y).all()) for x, y in zip(a, b, strict=True))  # noqa: E731
    ActorFreeze(model, 5).install()
    cloned, critic0 = actor(), critic()
    model.train(gradient_steps=5, batch_size=32)  # held: the critics learn, the actor does not
    assert same(actor(), cloned) and not same(critic(), critic0)
    model.train(gradient_steps=5, batch_size=32)  # freed
    assert not same(actor(), cloned)


def test_behaviour_cloning_term_pulls_the_actor_towards_preferred_demonstrations(tmp_path):
    import torch
    from stable_baselines3 import SAC

    from robosuite_peg.rl.demos import BehaviourCloningTerm

    run = tmp_path / "run"
    config = SACConfig(state="privileged", seed=0, demo_episodes=1, **{**TINY, "recipe": "demos", "eval_freq": 0, "horizon": 120,
                                                                        "total_steps": 120, "learning_starts": 110})
    train_sac(run, config)
    n_demo = json.loads((run / "demos.json").read_text())["transitions"]
    model = SAC.load(run / "checkpoints" / "model.zip", device="cpu")
    model.load_replay_buffer(run / "checkpoints" / "replay_buffer.pkl")
    obs = torch.as_tensor(model.replay_buffer.observations[:n_demo, 0])
    demo = torch.as_tensor(model.replay_buffer.actions[:n_demo, 0])

    def bc_error():
        with torch.no_grad():
            return float(((model.actor(obs, deterministic=True) - demo) ** 2).sum(1).mean())

    term = BehaviourCloningTerm(model, n_demo, weight=1.0, batch_size=32, seed=0)
    before = bc_error()
    term.install()
    state = model.actor.optimizer.state_dict()  # the wrapped optimizer's, for SB3's save and load
    assert "param_groups" in state
    rates = []
    for _ in range(30):  # the hook alone, as the actor optimizer's step runs it, with SB3's actor loss left out
        model.actor.optimizer.zero_grad()
        model.actor.optimizer.step()
        rates.append(term.last_filter_rate)
    assert term.calls == model._n_updates + 30 and all(0.0 <= r <= 1.0 for r in rates)
    assert max(rates) > 0  # the untrained critic prefers some demonstrated actions ...
    assert bc_error() < before  # ... and the actor moved towards them
    # Unfiltered, every demonstration counts, even one the critic rates below the actor's own action.
    model.actor.optimizer = model.actor.optimizer._optimizer
    unfiltered = BehaviourCloningTerm(model, n_demo, weight=1.0, batch_size=32, seed=0, q_filter=False)
    unfiltered.install()
    model.actor.optimizer.zero_grad()
    model.actor.optimizer.step()
    assert unfiltered.last_filter_rate == 1.0 and min(rates) < 1.0
    assert SACConfig(recipe="demos-bc").resolved_bc_q_filter and not SACConfig(recipe="demos-bc", bc_q_filter=False).resolved_bc_q_filter
    with pytest.raises(ValueError, match="bc_q_filter=1 must be None, True or False"):
        SACConfig(bc_q_filter=1)
    with pytest.raises(ValueError, match="needs demonstrations"):
        SACConfig(recipe="paper", bc_weight=1.0)
    with pytest.raises(ValueError, match=r"bc_weight=-1.0 .*\[0, inf\)"):
        SACConfig(bc_weight=-1.0)
