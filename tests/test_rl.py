"""SAC training, the evaluation protocol and its statistics, the pipeline, and their command line.

Learning runs here are tiny (a few hundred SAC steps): they check the files, fields and resume logic,
not the success rate (that is the pipeline's job, reported in the README).
"""

import json
import shutil
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

from robosuite_peg.rl import SCENARIOS, SACConfig, evaluate, summarize, train_sac, wilson_interval
from robosuite_peg.rl.evaluate import episode_seed
from robosuite_peg.rl.train import TrainingReward, read_episodes

TINY = dict(total_steps=240, learning_starts=100, batch_size=32, eval_freq=200, eval_episodes=1, checkpoint_freq=120,
            horizon=60)
RESULT_FIELDS = ("episodes", "success", "inserted", "contact", "failure", "success_rate", "steps", "final_depth_mm",
                 "cumulative_reward", "peak_force_n")


# ---------------------------------------------------------------------------------------- cheap units


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 50)
    assert lo == 0.0 and hi == pytest.approx(0.0714, abs=1e-3)
    lo, hi = wilson_interval(50, 50)
    assert hi == 1.0 and lo == pytest.approx(0.9286, abs=1e-3)
    lo, hi = wilson_interval(25, 50)
    assert (lo, hi) == (pytest.approx(0.3664, abs=1e-3), pytest.approx(0.6336, abs=1e-3))


def test_summarize_counts_and_steps_of_successes():
    recs = [dict(outcome=o, success=o == "success", steps=s, final_depth_mm=d, cumulative_reward=-10.0 * s,
                 peak_force_n=1.0, mean_force_n=0.1, sim_error=None)
            for o, s, d in [("success", 40, 31), ("success", 60, 33), ("contact", 200, 0), ("inserted", 200, 12)]]
    r = summarize(recs)
    assert (r["episodes"], r["success"], r["inserted"], r["contact"], r["failure"]) == (4, 2, 1, 1, 0)
    assert r["success_rate"] == 0.5 and r["steps"] == {"min": 40, "median": 50.0, "max": 60}
    assert r["steps_all_episodes"]["max"] == 200 and r["final_depth_mm"]["max"] == 33
    with pytest.raises(ValueError, match="no episodes"):
        summarize([])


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


def test_lateral_shaping_is_potential_based():
    """gamma * phi(s') - phi(s), phi = -w * lateral mm, phi = 0 at termination: the shaping terms telescope."""
    gamma, w = 0.9, 2.0
    env = TrainingReward(_FakeTask(), scale=1.0, bonus=0.0, lateral_weight=w, gamma=gamma)
    env.reset()
    shaping = []
    for _ in range(3):
        _, r, _, _, info = env.step(np.zeros(3))
        shaping.append(r - info["paper_reward"])
    phi = [-w * 30.0, -w * 20.0, -w * 10.0, 0.0]  # lateral 30 -> 20 -> 10 mm, then terminated
    assert shaping == pytest.approx([gamma * phi[k + 1] - phi[k] for k in range(3)])
    # Discounted sum = gamma^T phi(s_T) - phi(s_0): independent of the path, so the optimal policy is unchanged.
    assert sum(gamma**k * x for k, x in enumerate(shaping)) == pytest.approx(-phi[0])


# ---------------------------------------------------------------------------------------- evaluation


def test_scripted_policy_scores_high_and_random_policy_scores_zero(tmp_path):
    scripted = evaluate("scripted", scenarios=("random", "triangle"), episodes=10, seed=3, out_dir=tmp_path / "s",
                        video_episodes=0)
    assert scripted["random"]["success_rate"] >= 0.95 and scripted["triangle"]["success_rate"] >= 0.95
    assert 10 <= scripted["random"]["steps"]["median"] <= 120
    rnd = evaluate("random", scenarios=("random",), episodes=6, seed=3, out_dir=tmp_path / "r", video_episodes=0)
    assert rnd["random"]["success_rate"] == 0.0
    assert rnd["random"]["steps_all_episodes"]["min"] == 200  # never terminates early


def test_evaluation_files_fields_and_scenario_semantics(tmp_path):
    out = tmp_path / "eval"
    res = evaluate("scripted", scenarios=SCENARIOS, episodes=2, seed=1, out_dir=out, video_episodes=1)
    data = json.loads((out / "results.json").read_text())
    assert list(data) == ["scripted"] and list(data["scripted"]) == list(SCENARIOS)
    for sc in SCENARIOS:
        assert all(k in data["scripted"][sc] for k in RESULT_FIELDS), sc
        assert (out / sc / "episodes.png").stat().st_size > 0
    assert (out / "ft_trace.png").exists() and (out / "rollouts.gif").stat().st_size > 1000
    eps = {sc: json.loads((out / sc / "episodes.json").read_text())["records"] for sc in SCENARIOS}
    assert eps["fixed"][0]["start_pos"] == eps["fixed"][1]["start_pos"]  # one start, repeated
    assert eps["random"][0]["start_pos"] != eps["random"][1]["start_pos"]
    assert {r["shape"] for r in eps["triangle"]} == {"triangle"} and {r["shape"] for r in eps["random"]} == {"square"}
    assert res["fixed"]["episodes"] == 2
    # Paired episodes: the random policy meets the same starts as the scripted one.
    rnd = evaluate("random", scenarios=("random",), episodes=1, seed=1, out_dir=tmp_path / "r", video_episodes=0)
    rec = json.loads((tmp_path / "r" / "random" / "episodes.json").read_text())["records"][0]
    assert rec["start_pos"] == eps["random"][0]["start_pos"] and rec["seed"] == episode_seed(1, "random", 0)
    assert rnd["random"]["episodes"] == 1


def test_finished_scenarios_are_not_rerun(tmp_path):
    evaluate("scripted", scenarios=("random",), episodes=2, seed=0, out_dir=tmp_path, video_episodes=0)
    path = tmp_path / "random" / "episodes.json"
    before = path.stat().st_mtime_ns
    evaluate("scripted", scenarios=("random",), episodes=2, seed=0, out_dir=tmp_path, video_episodes=0)
    assert path.stat().st_mtime_ns == before
    evaluate("scripted", scenarios=("random",), episodes=3, seed=0, out_dir=tmp_path, video_episodes=0)
    assert len(json.loads(path.read_text())["records"]) == 3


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


def test_sac_run_writes_its_files(privileged_run):
    run, metrics = privileged_run
    for name in ("policy.zip", "config.json", "metrics.json", "train_episodes.csv", "checkpoints/model.zip",
                 "checkpoints/replay_buffer.pkl", "checkpoints/state.json", "eval/evaluations.npz", "best/best_model.zip"):
        assert (run / name).exists(), name
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    assert metrics["timesteps"] == 240 and metrics["gradient_updates"] == 140
    episodes = read_episodes(run / "train_episodes.csv")
    assert len(episodes) == metrics["episodes"] == 4  # 240 steps of 60-step episodes
    assert all(e["steps"] <= 60 and e["outcome"] in ("failure", "contact", "inserted", "success") for e in episodes)
    assert (run / "training_curves.png").exists()
    record = json.loads((run / "config.json").read_text())
    assert record["config"]["state"] == "privileged" and record["encoder"] is None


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


def test_trained_policy_evaluates_with_the_protocol(privileged_run, tmp_path):
    run, _ = privileged_run
    res = evaluate(run, scenarios=("fixed", "hexagon"), episodes=1, seed=0, out_dir=tmp_path, video_episodes=0)
    data = json.loads((tmp_path / "results.json").read_text())
    assert list(data) == ["privileged_sac"] and data["privileged_sac"]["hexagon"]["episodes"] == 1
    assert res["fixed"]["success"] + res["fixed"]["inserted"] + res["fixed"]["contact"] + res["fixed"]["failure"] == 1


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


def test_sac_with_subprocess_envs(tmp_path):
    metrics = train_sac(tmp_path / "run", SACConfig(state="pose_ft", n_envs=2, seed=1,
                                                    **{**TINY, "total_steps": 200, "eval_freq": 0, "checkpoint_freq": 0}))
    assert metrics["timesteps"] == 200 and metrics["episodes"] == 2  # 100 steps per env: one 60-step episode each
    assert {e["env"] for e in read_episodes(tmp_path / "run" / "train_episodes.csv")} == {0.0, 1.0}


# ---------------------------------------------------------------------------------------- command line


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "robosuite_peg", *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def test_cli_bad_input_gives_clear_errors(tmp_path):
    r = _cli("evaluate", "--policy", str(tmp_path / "nope"), "--episodes", "1")
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = _cli("evaluate", "--policy", "scripted", "--scenario", "upside-down")
    assert r.returncode == 2 and "invalid choice: 'upside-down'" in r.stderr
    r = _cli("train-sac", "--out", str(tmp_path / "x"), "--steps", "10")
    assert r.returncode == 2 and "needs --encoder" in r.stderr
    r = _cli("pipeline", "--preset", "huge", "--out", str(tmp_path / "p"))
    assert r.returncode == 2 and "invalid choice: 'huge'" in r.stderr


def test_cli_evaluate_prints_the_table(tmp_path):
    r = _cli("evaluate", "--policy", "scripted", "--scenario", "hexagon", "--episodes", "2", "--out", str(tmp_path),
             "--video-episodes", "0", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "hexagon" in r.stdout and "100.0%" in r.stdout
    assert json.loads((tmp_path / "results.json").read_text())["scripted"]["hexagon"]["success"] == 2
