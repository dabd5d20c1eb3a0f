"""``export-policy --format onnx``: the encoder, the state's assembly and the SAC actor as one ONNX graph."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from robosuite_peg.rl import SACConfig, train_sac

TINY = dict(recipe="paper", total_steps=60, learning_starts=30, batch_size=16, eval_freq=0, checkpoint_freq=0, horizon=30)


def _recorded_observations(run, steps=12):
    """Raw observation dicts of a short random rollout in the run's own task (what a robot would feed the graph)."""
    from robosuite_peg.environments.gym_env import PegInHoleGymEnv

    cfg = json.loads((run / "config.json").read_text())["config"]
    env = PegInHoleGymEnv(obs_mode="dict", condition=cfg["condition"], peg_shape=cfg["shape"], horizon=50)
    rng = np.random.default_rng(0)
    try:
        obs, _ = env.reset(seed=3)
        frames = [obs]
        for _ in range(steps):
            obs, *_ = env.step(rng.uniform(-1, 1, size=3))
            frames.append(obs)
    finally:
        env.close()
    return frames


def _check_graph_matches_torch(run, path, state_env_obs):
    from robosuite_peg.rl.policy_export import OnnxPolicy, deployed_policy

    policy, meta = deployed_policy(run)
    onnx_policy = OnnxPolicy(path)
    assert onnx_policy.metadata["state"] == meta["state"] and onnx_policy.metadata["format"] == meta["format"]
    assert onnx_policy.metadata["policy_sha256"] == meta["policy_sha256"]
    from stable_baselines3 import SAC

    model = SAC.load(run / "policy.zip", device="cpu")
    worst = 0.0
    for obs in _recorded_observations(run):
        onnx_action = onnx_policy(obs)
        assert onnx_action.shape == (3,) and onnx_action.dtype == np.float32 and np.all(np.abs(onnx_action) <= 1)
        sb3_action = model.predict(state_env_obs(obs), deterministic=True)[0]  # the run's own state + predict
        worst = max(worst, float(np.abs(onnx_action - sb3_action).max()))
    assert worst <= 1e-5
    return policy


def test_pose_ft_policy_exports_without_image_inputs(tmp_path):
    from robosuite_peg.cli import main
    from robosuite_peg.rl.policy_export import OnnxPolicy, check_export
    from robosuite_peg.rl.states import make_state_env

    run = tmp_path / "run"
    train_sac(run, SACConfig(state="pose_ft", seed=0, **TINY))
    assert main(["export-policy", "--policy", str(run), "--out", str(tmp_path / "p.onnx")]) == 0
    assert OnnxPolicy(tmp_path / "p.onnx").inputs == ("peg_pose", "ft")  # the graph reads no image
    wrapper = make_state_env("pose_ft", None, condition="paper")
    try:
        _check_graph_matches_torch(run, tmp_path / "p.onnx",
                                   lambda o: wrapper.observation(np.concatenate([o["peg_pose"], o["ft"]])))
    finally:
        wrapper.close()
    res = check_export(run, tmp_path / "p.onnx", episodes=1, horizon=25)
    assert res["steps"] >= 1 and res["max_abs_diff"] <= 1e-5 and res["same_outcomes"]


def test_privileged_state_is_refused(tmp_path):
    from robosuite_peg.rl.policy_export import export_policy

    run = tmp_path / "run"
    train_sac(run, SACConfig(state="privileged", seed=0, **TINY))
    with pytest.raises(ValueError, match="state 'privileged' cannot be exported.*exportable states"):
        export_policy(run, tmp_path / "p.onnx")
    with pytest.raises(ValueError, match=r"format='tflite'; valid formats are \['onnx'\]"):
        export_policy(run, tmp_path / "p.tflite", fmt="tflite")
    assert not (tmp_path / "p.onnx").exists()


@pytest.mark.slow  # the session's 3-epoch fusion run, a camera env
def test_fused_policy_graph_equals_the_torch_policy_in_the_env_loop(fusion_run, tmp_path):
    from robosuite_peg.rl.policy_export import check_export, example_inputs, export_policy
    from robosuite_peg.rl.states import make_state_env

    run_dir, _ = fusion_run
    run = tmp_path / "run"
    train_sac(run, SACConfig(state="fusion", seed=0, **TINY), encoder=run_dir / "fusion.pt")
    meta = export_policy(run, tmp_path / "p.onnx")
    assert meta["state"] == "fusion" and meta["encoder_sha256"] and meta["action_dim"] == "3"
    env = make_state_env("fusion", str(run_dir / "fusion.pt"), device="cpu", condition="paper")
    try:
        policy = _check_graph_matches_torch(run, tmp_path / "p.onnx", env.observation)
    finally:
        env.close()
    with torch.no_grad():  # the graph is the torch module: the same numbers on its own inputs
        assert policy(*example_inputs()).shape == (1, 3)
    res = check_export(run, tmp_path / "p.onnx", episodes=2, horizon=20)
    assert res["steps"] == 40 and res["max_abs_diff"] <= 1e-5 and res["same_outcomes"]


@pytest.mark.slow  # a tiny SAC run on a camera env (~20 s)
def test_a_relative_hole_heads_state_exports_with_the_tip_added_back(tmp_path):
    """The graph of a ``fusion_hole`` policy whose encoder learned the hole relative to the peg: the state's
    offset is the nominal tip less (the tip + the head's output), as the env's wrapper computes it; a graph that
    served the head's output as a world position would differ by the tip."""
    from robosuite_peg.fusion.checkpoint import save_checkpoint
    from robosuite_peg.fusion.model import FusionModel, HoleHead
    from robosuite_peg.rl.policy_export import check_export, export_policy
    from robosuite_peg.rl.states import make_state_env

    torch.manual_seed(0)
    head = HoleHead([0.01, -0.005], [0.01, 0.01])
    with torch.no_grad():
        head.linear.weight.normal_(0.0, 0.05)  # the estimate moves with the code
    checkpoint = tmp_path / "rel.pt"
    save_checkpoint(checkpoint, FusionModel(), {"pose_mean": [0.0] * 6, "pose_std": [1.0] * 6}, 0.01,
                    {"condition": "moving_hole", "hole_target": "relative",
                     "hole_head": {k: v.clone() for k, v in head.state_dict().items()}})
    run = tmp_path / "run"
    train_sac(run, SACConfig(state="fusion_hole", condition="moving_hole", seed=0, **TINY), encoder=checkpoint)
    export_policy(run, tmp_path / "p.onnx")
    env = make_state_env("fusion_hole", str(checkpoint), device="cpu", condition="moving_hole")
    try:
        _check_graph_matches_torch(run, tmp_path / "p.onnx", env.observation)
    finally:
        env.close()
    res = check_export(run, tmp_path / "p.onnx", episodes=1, horizon=20)
    assert res["steps"] == 20 and res["max_abs_diff"] <= 1e-5 and res["same_outcomes"]
