"""The state registry drives every consumer; serving code does not import the trainer; the pose-free encoder."""

import json
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
import torch

from robosuite_peg.rl.states import (
    ENCODER_KINDS,
    STATES,
    StateSpec,
    force_reading_n,
    get_state,
    make_state_env,
    register_state,
    unregister_state,
)

TEST_STATE = "tip_ft_test"


class TipForce(gymnasium.ObservationWrapper):
    """9-d: the tip position (robot base frame) / 0.1 m, then the scaled noisy F/T."""

    def __init__(self, env):
        super().__init__(env)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(9,), dtype=np.float32)

    def observation(self, obs):
        from robosuite_peg.fusion.preprocess import FORCE_SCALE_N, TORQUE_SCALE_NM

        return np.concatenate([obs[:3] / 0.1, obs[6:9] / FORCE_SCALE_N, obs[9:12] / TORQUE_SCALE_NM]).astype(np.float32)


def _build_tip_ft(env_kwargs, encoder=None, allow_condition_mismatch=False):
    from robosuite_peg.environments.gym_env import PegInHoleGymEnv

    return TipForce(PegInHoleGymEnv(obs_mode="flat", keys=["peg_pose", "ft"], **env_kwargs))


@pytest.fixture()
def test_state():
    spec = register_state(StateSpec(TEST_STATE, 9, _build_tip_ft, ft_index=3, label="SAC, test state (tip + F/T)"))
    yield spec
    unregister_state(TEST_STATE)


def test_registry_lists_the_states_and_their_needs():
    assert tuple(STATES)[:6] == ("fusion", "fusion_no_ft", "vision_ft", "privileged", "pose_ft", "fusion_hole")
    assert {s: (get_state(s).dim, get_state(s).needs_camera, get_state(s).encoder) for s in STATES} == {
        "fusion": (134, True, "fusion"), "fusion_no_ft": (128, True, "fusion"), "vision_ft": (134, True, "vision"),
        "privileged": (12, False, None), "pose_ft": (12, False, None), "fusion_hole": (137, True, "fusion"),
        "fusion_hole_yaw": (138, True, "fusion"), "fusion_hole_no_ft": (131, True, "fusion"),
        "fusion_hole_yaw_no_ft": (132, True, "fusion")}
    assert ENCODER_KINDS == {"fusion": {"use_pose": True}, "vision": {"use_pose": False}}
    with pytest.raises(ValueError, match=r"state='nope'; valid states are \['fusion', 'fusion_no_ft'"):
        get_state("nope")
    with pytest.raises(ValueError, match="already registered"):
        register_state(get_state("fusion"))
    with pytest.raises(ValueError, match="encoder='sonar'"):
        StateSpec("x", 3, _build_tip_ft, encoder="sonar")
    obs = np.zeros(12, np.float32)
    obs[6:9] = [0.1, -0.2, -1.0]
    assert force_reading_n("pose_ft", obs) == pytest.approx(np.array([0.1, -0.2, -1.0]) * 10.0)
    with pytest.raises(ValueError, match="no noisy force reading"):
        force_reading_n("privileged", obs)


@pytest.mark.slow  # trains and evaluates a SAC run (~20 s)
def test_a_registered_state_trains_evaluates_and_reaches_the_cli(test_state, tmp_path):
    from robosuite_peg.cli import build_parser
    from robosuite_peg.rl import SACConfig, evaluate, train_sac
    from robosuite_peg.rl.report import policy_label

    assert TEST_STATE in STATES and get_state(TEST_STATE) is test_state
    args = build_parser().parse_args(["train-sac", "--state", TEST_STATE, "--out", str(tmp_path / "x")])
    assert args.state == TEST_STATE
    env = make_state_env(TEST_STATE, condition="paper", peg_shape="square")
    try:
        assert env.observation_space.shape == (9,) and env.reset(seed=0)[0].shape == (9,)
    finally:
        env.close()
    cfg = SACConfig(recipe="paper", state=TEST_STATE, total_steps=150, learning_starts=100, batch_size=32, eval_freq=0,
                    checkpoint_freq=0, horizon=40)
    metrics = train_sac(tmp_path / "run", cfg)
    assert metrics["state"] == TEST_STATE and metrics["timesteps"] == 150
    res = evaluate(tmp_path / "run", scenarios=("random",), episodes=1, seed=0, out_dir=tmp_path / "eval",
                   video_episodes=0, workers=1)
    assert res["random"]["episodes"] == 1
    assert json.loads((tmp_path / "eval" / "results.json").read_text()).keys() == {f"{TEST_STATE}_sac"}
    assert policy_label(f"{TEST_STATE}_sac") == "SAC, test state (tip + F/T)"
    with pytest.raises(ValueError, match="does not use an encoder"):
        train_sac(tmp_path / "run2", cfg, encoder=tmp_path / "fusion.pt")


def test_serving_code_does_not_import_the_trainer():
    code = ("import sys, robosuite_peg.wrappers.fusion, robosuite_peg.rl.states, robosuite_peg.fusion.checkpoint\n"
            "from robosuite_peg.fusion import FrozenEncoder, load_encoder\n"
            "print('robosuite_peg.fusion.train' in sys.modules)\n"
            "from robosuite_peg.fusion.train import FrozenEncoder as F2, load_encoder as L2, TrainConfig\n"
            "from robosuite_peg.fusion import train_fusion\n"
            "print(F2 is FrozenEncoder, L2 is load_encoder, train_fusion.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "False"  # serving imports loaded no trainer
    assert out[1] == "True True robosuite_peg.fusion.train"  # the old names still work, re-exported


def test_pose_free_encoder_ignores_the_pose_and_is_checked_by_kind(tmp_path):
    from robosuite_peg.fusion.checkpoint import FrozenEncoder, load_encoder, save_checkpoint
    from robosuite_peg.fusion.model import ArchConfig, FusionModel

    torch.manual_seed(0)
    model = FusionModel(ArchConfig(use_pose=False))
    assert "pose" not in model.encoder.encoders and "pose" in model.decoders  # the pose decoder stays
    assert ArchConfig().use_pose and "pose" in FusionModel().encoder.encoders  # the paper's network by default
    rgb, depth = torch.rand(2, 3, 128, 128), torch.rand(2, 1, 128, 128)
    a = model.encoder(rgb, depth, torch.zeros(2, 6))
    b = model.encoder(rgb, depth, torch.randn(2, 6))
    assert a.shape == (2, 128) and torch.equal(a, b)
    path = tmp_path / "fusion.pt"
    save_checkpoint(path, model, {"pose_mean": [0.0] * 6, "pose_std": [1.0] * 6}, 0.01, {"condition": "paper"})
    enc = load_encoder(path, device="cpu")
    assert isinstance(enc, FrozenEncoder) and enc.use_pose is False
    with pytest.raises(ValueError, match="state 'fusion' needs a 'fusion' encoder \\(use_pose=True\\)"):
        make_state_env("fusion", enc, condition="paper")
    with pytest.raises(ValueError, match="needs a 'vision' encoder"):
        make_state_env("vision_ft", load_encoder_with_pose(tmp_path), condition="paper")
    from robosuite_peg.rl import SACConfig, train_sac

    with pytest.raises(ValueError, match="state 'fusion' needs a 'fusion' encoder.*use_pose=False"):
        train_sac(tmp_path / "run", SACConfig(state="fusion", total_steps=10, learning_starts=0, batch_size=1,
                                              eval_freq=0, checkpoint_freq=0), encoder=path)


def load_encoder_with_pose(tmp_path):
    from robosuite_peg.fusion.checkpoint import load_encoder, save_checkpoint
    from robosuite_peg.fusion.model import FusionModel

    path = tmp_path / "with_pose.pt"
    save_checkpoint(path, FusionModel(), {"pose_mean": [0.0] * 6, "pose_std": [1.0] * 6}, 0.01, {"condition": "paper"})
    return load_encoder(path, device="cpu")


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s session fixture)
def test_fusion_states_build_from_one_encoder(fusion_run):
    run, _ = fusion_run
    for state, dim in (("fusion", 134), ("fusion_no_ft", 128)):
        env = make_state_env(state, run / "fusion.pt", device="cpu", condition="paper", peg_shape="square")
        try:
            obs, _ = env.reset(seed=0)
            assert env.observation_space.shape == (dim,) and obs.shape == (dim,) and np.all(np.isfinite(obs))
        finally:
            env.close()
    with pytest.raises(ValueError, match="state='fusion_no_ft' needs a 'fusion' encoder checkpoint"):
        make_state_env("fusion_no_ft", None)
