"""Fusion network: module shapes and losses on tensors (no MuJoCo), a small real fit, checkpoints,
train/serve preprocessing identity, and the FusionObservation wrapper under SB3 SAC."""

import json

import gymnasium
import h5py
import numpy as np
import pytest
import torch

from robosuite_peg.data import frame_tensors, load_dataset, shard_name
from robosuite_peg.fusion import ArchConfig, FusionModel, endpoint_error, fusion_losses, load_encoder, preprocess
from robosuite_peg.fusion.model import ConvDecoder, ConvEncoder
from robosuite_peg.fusion.preprocess import normalize_depth, pose_stats, scale_ft
from robosuite_peg.fusion.train import read_checkpoint

B = 3


def random_inputs(b=B):
    g = torch.Generator().manual_seed(0)
    return {"rgb": torch.rand(b, 3, 128, 128, generator=g), "depth": torch.rand(b, 1, 128, 128, generator=g),
            "pose": torch.randn(b, 6, generator=g), "action": torch.randn(b, 3, generator=g)}


def test_every_module_shapes():
    arch = ArchConfig()
    enc = ConvEncoder(3, arch)
    feat, skips = enc(torch.rand(B, 3, 128, 128))
    assert feat.shape == (B, 256)
    c = arch.channels
    assert [tuple(s.shape) for s in skips] == [(B, c[0], 64, 64), (B, c[1], 32, 32), (B, c[2], 16, 16), (B, c[3], 8, 8)]
    dec = ConvDecoder(1, arch)
    out = dec(torch.randn(B, 160), torch.randn(B, 32), skips=[torch.randn(B, *s.shape[1:]) for s in skips])
    assert out.shape == (B, 1, 128, 128) and 0 < out.min() and out.max() < 1
    model = FusionModel(arch)
    assert list(model.encoder.encoders.keys()) == ["rgb", "depth", "pose"]  # fixed key order
    assert model.encoder.encoders["pose"](torch.randn(B, 6)).shape == (B, 256)
    assert model.action_encoder(torch.randn(B, 3)).shape == (B, 32)
    outputs = model(random_inputs())
    assert outputs["code"].shape == (B, 128)
    assert outputs["next_rgb"].shape == (B, 3, 128, 128) and outputs["next_depth"].shape == (B, 1, 128, 128)
    assert outputs["next_pose"].shape == (B, 6)
    # Counting layers as the paper does: 6 strided convolutions, 4 transposed ones per image decoder.
    assert sum(isinstance(m, torch.nn.Conv2d) for m in model.encoder.encoders["rgb"].modules()) == 6
    assert sum(isinstance(m, torch.nn.ConvTranspose2d) for m in model.decoders["depth"].modules()) == 4
    assert sum(isinstance(m, torch.nn.Linear) for m in model.decoders["pose"].modules()) == 4


def test_losses_on_hand_computed_cases():
    pred = torch.zeros(1, 3, 2, 2)
    target = torch.zeros(1, 3, 2, 2)
    target[0, :, 0, 0] = torch.tensor([3.0, 4.0, 0.0])  # one pixel off by a (3, 4, 0) vector: EPE 5
    assert float(endpoint_error(pred, target)) == pytest.approx(5.0 / 4)
    d_pred, d_target = torch.zeros(1, 1, 2, 2), torch.tensor([[[[0.5, -0.5], [0.0, 1.0]]]])
    assert float(endpoint_error(d_pred, d_target)) == pytest.approx(2.0 / 4)
    outputs = {"next_rgb": pred, "next_depth": d_pred, "next_pose": torch.zeros(1, 6)}
    targets = {"next_rgb": target, "next_depth": d_target, "next_pose": torch.tensor([[1.0, 0, 0, 0, 0, 2.0]])}
    losses = fusion_losses(outputs, targets, {"rgb": 2.0, "pose": 0.5})
    assert float(losses["pose"]) == pytest.approx(5.0 / 6)
    assert float(losses["total"]) == pytest.approx(2.0 * 1.25 + 1.0 * 0.5 + 0.5 * 5.0 / 6)


def test_preprocess_mappings():
    stats = pose_stats(torch.tensor([[0.0] * 6, [2.0] * 6]))
    out = preprocess({"rgb": torch.ones(1, 3, 4, 4), "depth": torch.tensor([0.2, 0.9, 1.6, 5.0]).view(1, 1, 2, 2),
                      "pose": torch.ones(1, 6), "action": torch.tensor([[0.01, -0.005, 0.0]])}, stats, action_scale_m=0.01)
    np.testing.assert_allclose(out["depth"].flatten().numpy(), [0.0, 0.5, 1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(out["pose"].numpy(), 0.0, atol=1e-6)
    np.testing.assert_allclose(out["action"].numpy(), [[1.0, -0.5, 0.0]], atol=1e-6)
    np.testing.assert_allclose(scale_ft(torch.tensor([10.0, 0, -20, 0.5, 0, 0])).numpy(), [1, 0, -2, 1, 0, 0])
    assert torch.equal(normalize_depth(torch.tensor([0.0])), torch.tensor([0.0]))


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_small_fit_lowers_the_test_loss(fusion_run, small_dataset):
    run, metrics = fusion_run
    history = metrics["history"]
    assert history[0]["epoch"] == 0  # the untrained network
    assert metrics["test"]["total"] < 0.8 * history[0]["test"]["total"], [h["test"]["total"] for h in history]
    for name in ("fusion.pt", "last.pt", "config.json", "metrics.json", "loss_curves.png", "predictions.png"):
        assert (run / name).stat().st_size > 0, name
    on_disk = json.loads((run / "metrics.json").read_text())
    assert set(on_disk["test"]) == {"total", "rgb", "depth", "pose"}
    probe = on_disk["probe"]
    # The probe's figures are the test split's (3 epochs on 96 samples: the R^2 itself means little here, so
    # check that it, its RMSE and the split's own spread agree, rather than a range any number passes).
    test = load_dataset(small_dataset, split="test").labels()
    y = np.asarray(test["target_offset"], dtype=float)
    ss_tot_axes = ((y - y.mean(0)) ** 2).sum(0)
    rmse_m = probe["target_offset_rmse_mm"] / 1000
    assert probe["target_offset_r2"] == pytest.approx(1 - rmse_m**2 * len(y) / ss_tot_axes.sum(), rel=1e-3, abs=1e-4)
    pooled = 1 - sum((1 - r) * t for r, t in zip(probe["target_offset_r2_xyz"], ss_tot_axes, strict=True)) / ss_tot_axes.sum()
    assert probe["target_offset_r2"] == pytest.approx(pooled, rel=1e-3, abs=1e-4)
    contact = np.asarray(test["contact"], dtype=bool)
    assert probe["contact_fraction_test"] == pytest.approx(contact.mean())
    assert probe["contact_majority_accuracy"] in (pytest.approx(contact.mean()), pytest.approx(1 - contact.mean()))
    assert any((run / "tb").iterdir())


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_checkpoint_round_trip_and_mismatch(fusion_run, tmp_path):
    run, _ = fusion_run
    ckpt = torch.load(run / "fusion.pt", weights_only=True)  # plain tensors and values only
    encoder = load_encoder(run / "fusion.pt", device="cpu")
    assert not encoder.training and not any(p.requires_grad for p in encoder.parameters())
    encoder.train()
    assert not encoder.encoder.training  # stays frozen
    model = FusionModel(ArchConfig(**{**ckpt["arch"], "channels": tuple(ckpt["arch"]["channels"])}))
    model.load_state_dict(ckpt["model"])
    x = random_inputs(2)
    batch = {"rgb": x["rgb"], "depth": torch.rand(2, 1, 128, 128) + 0.3, "pose": torch.randn(2, 6) * 0.05}
    p = preprocess(batch, ckpt["stats"])
    with torch.no_grad():
        assert torch.allclose(encoder(batch), model.encoder(p["rgb"], p["depth"], p["pose"]))
    for key, value, match in (("arch_version", 99, "arch_version=99"), ("preprocess_version", 0, "preprocess_version=0"),
                              ("format", "other", "not a robosuite_peg fusion checkpoint")):
        bad = dict(ckpt, **{key: value})
        torch.save(bad, tmp_path / "bad.pt")
        with pytest.raises(ValueError, match=match):
            read_checkpoint(tmp_path / "bad.pt")
    wrong = dict(ckpt, arch={**ckpt["arch"], "hidden": 64})
    torch.save(wrong, tmp_path / "wrong.pt")
    with pytest.raises(ValueError, match="do not match the architecture"):
        load_encoder(tmp_path / "wrong.pt")
    with pytest.raises(ValueError, match="does not exist"):
        load_encoder(tmp_path / "missing.pt")


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_train_and_serve_see_identical_inputs(small_dataset, fusion_run):
    """The reader's tensors and the wrapper's (from the raw frame as the env gives it) are identical."""
    from robosuite_peg.wrappers import FusionObservation

    run, _ = fusion_run
    ds = load_dataset(small_dataset, split="all")
    item = ds[5]
    shard, row = (int(v) for v in ds.index[5])
    with h5py.File(ds.files[shard]) as f:
        t = int(f["samples/frame"][row])
        raw = {k: f[f"frames/{k}"][t] for k in ("rgb", "depth", "pose", "ft")}
    served = frame_tensors(raw["rgb"], raw["depth"], raw["pose"], raw["ft"])
    for k in ("rgb", "depth", "pose", "ft"):
        assert torch.equal(served[k], item[k]), k
    encoder = load_encoder(run / "fusion.pt", device="cpu")
    obs = {"workspace_image": raw["rgb"], "workspace_depth": raw["depth"], "peg_pose": raw["pose"], "ft": raw["ft"]}

    class Fake(gymnasium.Env):
        observation_space = gymnasium.spaces.Dict({k: gymnasium.spaces.Box(-np.inf, np.inf, shape=np.shape(v))
                                                   for k, v in obs.items()})
        action_space = gymnasium.spaces.Box(-1, 1, (3,))

    state = FusionObservation(Fake(), encoder).observation(obs)
    with torch.no_grad():
        code = encoder({k: item[k][None] for k in ("rgb", "depth", "pose")})[0].numpy()
    np.testing.assert_array_equal(state[:128], code)
    np.testing.assert_allclose(state[128:], scale_ft(item["ft"]).numpy())


@pytest.fixture(scope="module")
def fusion_env(fusion_run):
    import robosuite_peg

    run, _ = fusion_run
    env = robosuite_peg.make_fusion_env(run / "fusion.pt", device="cpu", horizon=30)
    yield env
    env.close()


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_wrapper_space_dtype_determinism(fusion_env, fusion_run):
    import robosuite_peg

    env = fusion_env
    assert env.observation_space == gymnasium.spaces.Box(-np.inf, np.inf, (134,), np.float32)
    obs, _ = env.reset(seed=4)
    assert obs.shape == (134,) and obs.dtype == np.float32 and np.all(np.isfinite(obs))
    assert env.observation_space.contains(obs)
    step_obs, *_ = env.step(np.array([0.2, -0.1, -0.3], dtype=np.float32))
    again, _ = env.reset(seed=4)
    np.testing.assert_array_equal(obs, again)
    other = robosuite_peg.make_fusion_env(fusion_run[0] / "fusion.pt", device="cpu", horizon=30)
    try:
        np.testing.assert_array_equal(other.reset(seed=4)[0], obs)
    finally:
        other.close()
    assert not np.array_equal(step_obs, obs)


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_wrapper_rejects_flat_observations(fusion_run):
    from robosuite_peg.wrappers import FusionObservation

    class Flat(gymnasium.Env):
        observation_space = gymnasium.spaces.Box(-1, 1, (12,))
        action_space = gymnasium.spaces.Box(-1, 1, (3,))

    with pytest.raises(ValueError, match="obs_mode='dict'"):
        FusionObservation(Flat(), fusion_run[0] / "fusion.pt", device="cpu")


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_encoder_frozen_under_stepping_and_sac_updates(fusion_env):
    from stable_baselines3 import SAC

    env = fusion_env
    before = {k: v.clone() for k, v in env.encoder.state_dict().items()}
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    model = SAC("MlpPolicy", env, learning_starts=8, batch_size=8, train_freq=1, gradient_steps=2, seed=0,
                policy_kwargs={"net_arch": [32, 32]}, device="cpu")
    actor_before = [p.clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=20)
    assert any(not torch.equal(a, b) for a, b in zip(actor_before, model.actor.parameters(), strict=True))  # SAC trained
    for k, v in env.encoder.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert not any(p.requires_grad for p in env.encoder.parameters())


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_shard_frames_match_what_the_reader_returns(small_dataset):
    ds = load_dataset(small_dataset, split="all")
    with h5py.File(small_dataset / shard_name(0)) as f:
        rgb0 = f["frames/rgb"][int(f["samples/frame"][0])]
    assert torch.equal(ds[0]["rgb"], torch.from_numpy(rgb0.transpose(2, 0, 1).copy()).float() / 255)


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_resume_continues_like_an_uninterrupted_run(small_dataset, fusion_run, tmp_path):
    from robosuite_peg.fusion import TrainConfig, train_fusion

    run, metrics = fusion_run  # epochs=3, batch 16, seed 0
    train_fusion(small_dataset, tmp_path / "r", TrainConfig(epochs=2, batch_size=16, seed=0), progress=False)
    before = torch.get_num_threads()
    # Resumed with another thread count (a runtime knob: allowed), which holds for the call only.
    resumed = train_fusion(small_dataset, tmp_path / "r", TrainConfig(epochs=3, batch_size=16, seed=0, torch_threads=1),
                           resume=True, progress=False)
    assert torch.get_num_threads() == before
    assert [h["epoch"] for h in resumed["history"]] == [0, 1, 2, 3]
    for a, b in zip(resumed["history"], metrics["history"], strict=True):
        assert a["test"]["total"] == pytest.approx(b["test"]["total"], rel=1e-4)
    assert read_checkpoint(tmp_path / "r" / "fusion.pt")["epoch"] == resumed["best_epoch"]
    with pytest.raises(ValueError, match="other settings"):
        train_fusion(small_dataset, tmp_path / "r", TrainConfig(epochs=4, batch_size=8, seed=0), resume=True,
                     progress=False)


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_train_fusion_cli_bad_input(small_dataset, tmp_path, capsys):
    from robosuite_peg.cli import main

    assert main(["train-fusion", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert "not a dataset" in capsys.readouterr().err
    assert main(["train-fusion", "--data", str(small_dataset), "--out", str(tmp_path / "r"), "--lr", "-1", "--quiet"]) == 2
    assert "lr=-1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train-fusion", "--data", str(small_dataset), "--out", str(tmp_path / "r"), "--device", "tpu"])
    with pytest.raises(SystemExit):
        main(["train-fusion", "--data", str(small_dataset), "--out", str(tmp_path / "r"), "--torch-threads", "0"])


@pytest.mark.parametrize("threads", [0, -1, 1.5, True, "2"])
def test_torch_threads_is_validated_and_left_out_of_the_config_hash(threads):
    from robosuite_peg.fusion import TrainConfig

    with pytest.raises(ValueError, match=f"torch_threads={threads!r} must be None or an integer >= 1"):
        TrainConfig(torch_threads=threads)
    assert TrainConfig(torch_threads=1).to_dict() == TrainConfig().to_dict()


# ---------------------------------------------------------------------------------------- task conditions


def test_hole_probe_on_synthetic_codes():
    from robosuite_peg.fusion.train import hole_probe

    rng = np.random.default_rng(0)
    hole = np.c_[rng.uniform(-0.02, 0.02, (200, 2)), np.zeros(200)]
    codes = np.c_[hole[:, :2] @ rng.normal(size=(2, 8)), rng.normal(size=(200, 4))] + 1e-4 * rng.normal(size=(200, 12))
    p = hole_probe(codes[:150], hole[:150], codes[150:], hole[150:], alpha=1e-3)
    assert p["hole_xy_r2"] > 0.99 and p["hole_xy_rmse_mm"] < 1.0 and p["hole_xy_note"] is None
    assert len(p["hole_xy_r2_xy"]) == 2 and 9 < p["hole_xy_std_mm"][0] < 14  # uniform +-20 mm: std 11.5 mm
    noise = hole_probe(rng.normal(size=(150, 12)), hole[:150], rng.normal(size=(50, 12)), hole[150:])
    assert noise["hole_xy_r2"] < 0.2  # codes that know nothing of the hole
    fixed = np.tile([0.55, 0.0, 0.0], (200, 1))  # the paper condition: the hole never moves
    p = hole_probe(codes[:150], fixed[:150], codes[150:], fixed[150:])
    assert p["hole_xy_r2"] is None and p["hole_xy_rmse_mm"] is None and "does not move" in p["hole_xy_note"]


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_paper_run_records_its_condition_and_no_hole_probe(fusion_run):
    run, metrics = fusion_run
    assert metrics["condition"] == "paper" and metrics["probe"]["hole_xy_r2"] is None
    assert "does not move" in json.loads((run / "metrics.json").read_text())["probe"]["hole_xy_note"]
    assert read_checkpoint(run / "fusion.pt")["condition"] == "paper"
    assert json.loads((run / "config.json").read_text())["condition"] == "paper"


@pytest.fixture(scope="module")
def uncertain_run(tmp_path_factory):
    """A tiny fusion run on a dataset collected under ``uncertain`` (the hole moves +-20 mm per episode)."""
    from robosuite_peg.exploration import CollectConfig, collect
    from robosuite_peg.fusion import TrainConfig, train_fusion

    root = tmp_path_factory.mktemp("uncertain")
    collect(root / "ds", CollectConfig(samples=96, seed=2, shard_size=48, episode_steps=6, condition="uncertain",
                                       task_kwargs={"clearance": 0.001}), workers=1, progress=False)
    metrics = train_fusion(root / "ds", root / "run", TrainConfig(epochs=1, batch_size=16, max_batches=2, seed=0),
                           progress=False)
    return root / "ds", root / "run", metrics


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_uncertain_run_writes_the_hole_probe_and_its_condition(uncertain_run):
    data, run, metrics = uncertain_run
    probe = json.loads((run / "metrics.json").read_text())["probe"]
    assert np.isfinite(probe["hole_xy_r2"]) and probe["hole_xy_rmse_mm"] > 0 and probe["hole_xy_note"] is None
    assert min(probe["hole_xy_std_mm"]) > 1.0  # the hole moved between the test episodes
    ckpt = read_checkpoint(run / "fusion.pt")
    assert (ckpt["condition"], ckpt["task_kwargs"]) == ("uncertain", {"clearance": 0.001})
    config = json.loads((run / "config.json").read_text())
    assert (config["condition"], config["task_kwargs"]) == ("uncertain", {"clearance": 0.001})
    encoder = load_encoder(run / "fusion.pt", device="cpu")
    assert encoder.condition == "uncertain" and encoder.task_kwargs == {"clearance": 0.001}
    from robosuite_peg.fusion import TrainConfig, train_fusion

    with pytest.raises(ValueError, match="collected under condition 'uncertain', not 'tight'"):
        train_fusion(data, run.parent / "other", TrainConfig(epochs=1), condition="tight", progress=False)


def test_hole_head_standardises_its_target_and_inverts_it():
    from robosuite_peg.fusion.train import HoleHead, TrainConfig

    head = HoleHead([0.55, -0.01], [0.011, 0.012])
    code = torch.randn(5, 128, generator=torch.Generator().manual_seed(0))
    hole = torch.cat([head.predict_m(code), torch.zeros(5, 1)], dim=1).detach()  # (x, y, yaw)
    with torch.no_grad():
        assert float(head.loss(code, hole)) == pytest.approx(0.0, abs=1e-10)
        shifted = hole + torch.tensor([0.011, 0.0, 0.0])  # one training-split std off in x: MSE 1 / 2
        assert float(head.loss(code, shifted)) == pytest.approx(0.5, rel=1e-5)
    for bad in (-1.0, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="hole_weight=.*finite number >= 0"):
            TrainConfig(hole_weight=bad)


@pytest.mark.slow  # a tiny fusion run with the auxiliary hole loss (~10 s)
def test_hole_loss_trains_a_head_resumes_exactly_and_keeps_the_plain_init(uncertain_run, tmp_path):
    from robosuite_peg.fusion import TrainConfig, train_fusion

    data, _, _ = uncertain_run

    def config(epochs, hole_weight=1.0):
        return TrainConfig(epochs=epochs, batch_size=16, max_batches=3, seed=0, hole_weight=hole_weight)

    full = train_fusion(data, tmp_path / "full", config(2), progress=False)
    for h in full["history"]:
        for split in ("train", "test"):
            t = h[split]
            assert t["total"] == pytest.approx(t["rgb"] + t["depth"] + t["pose"] + t["hole"], rel=1e-5)
    assert full["probe"]["hole_head_rmse_mm"] > 0 and full["probe"]["hole_xy_r2"] is not None
    ckpt = read_checkpoint(tmp_path / "full" / "fusion.pt")
    hole = torch.as_tensor(np.stack([np.asarray(s["hole_pose"]) for s in _samples(data, "train")]))[:, :2].double()
    assert torch.allclose(ckpt["hole_head"]["mean"].double(), hole.mean(0), atol=1e-6)  # the training split's
    # Without the loss, the same seed gives the same network at epoch 0 (the head is built after it).
    plain = train_fusion(data, tmp_path / "plain", config(1, 0.0), progress=False)
    assert "hole" not in plain["history"][0]["test"] and "hole_head_rmse_mm" not in plain["probe"]
    for k in ("rgb", "depth", "pose"):
        assert plain["history"][0]["test"][k] == pytest.approx(full["history"][0]["test"][k], rel=1e-6)
    # Resume continues like the uninterrupted run, head included; another hole weight is refused.
    train_fusion(data, tmp_path / "r", config(1), progress=False)
    # The hole loss trains the encoder too: after the same batches its weights differ from the plain run's.
    hole_enc, plain_enc = (read_checkpoint(tmp_path / r / "last.pt")["model"] for r in ("r", "plain"))
    conv = "encoder.encoders.rgb.convs.0.0.weight"
    assert not torch.equal(hole_enc[conv], plain_enc[conv])
    assert "hole_head" in read_checkpoint(tmp_path / "r" / "last.pt")
    resumed = train_fusion(data, tmp_path / "r", config(2), resume=True, progress=False)
    for a, b in zip(resumed["history"], full["history"], strict=True):
        assert a["test"]["hole"] == pytest.approx(b["test"]["hole"], rel=1e-4)
    assert resumed["probe"]["hole_head_rmse_mm"] == pytest.approx(full["probe"]["hole_head_rmse_mm"], rel=1e-3)
    with pytest.raises(ValueError, match="other settings"):
        train_fusion(data, tmp_path / "r", config(3, 0.5), resume=True, progress=False)


def test_the_aim_point_is_the_hole_less_the_in_hand_offset():
    from robosuite_peg.fusion.train import TrainConfig, aim_labels

    hole = np.array([[0.01, -0.02, 0.05]])
    base_xy = np.array([-0.56, 0.0])
    in_hand = np.array([0.0007, -0.0004])
    nominal_world = np.array([0.03, 0.01])
    true_tip = nominal_world + in_hand
    pose = np.array([[*(nominal_world - base_xy), 0.3, 0.0, 0.0, 0.1]])  # the base-frame reading
    offset = np.array([[*(true_tip - hole[0, :2]), 0.04]])  # true tip minus the hole target
    aim = aim_labels(hole, pose, offset, base_xy)
    np.testing.assert_allclose(aim[0, :2], hole[0, :2] - in_hand, atol=1e-12)
    assert aim[0, 2] == hole[0, 2]  # the yaw is the hole's: the in-hand error does not turn the peg
    # The state the wrapper builds from it, nominal tip minus estimate, is the true tip's offset.
    np.testing.assert_allclose(nominal_world - aim[0, :2], offset[0, :2], atol=1e-12)
    as_tensor = aim_labels(torch.as_tensor(hole), torch.as_tensor(pose), torch.as_tensor(offset), torch.as_tensor(base_xy))
    np.testing.assert_allclose(as_tensor.numpy(), aim)
    assert aim_labels(hole, pose, offset, None) is hole
    with pytest.raises(ValueError, match=r"hole_target='tip'; valid targets are \['hole', 'aim', 'relative'\]"):
        TrainConfig(hole_target="tip")
    with pytest.raises(ValueError, match=r"hole_target='aim' needs the hole head: set hole_weight > 0"):
        TrainConfig(hole_target="aim")
    with pytest.raises(ValueError, match="init_from='/nope/fusion.pt' is not a file"):
        TrainConfig(init_from="/nope/fusion.pt")


def test_the_relative_target_is_the_hole_less_the_true_tip_and_scaled_by_the_holes_spread():
    from robosuite_peg.fusion.train import aim_labels, head_labels, hole_head_for, relative_labels

    rng = np.random.default_rng(0)
    hole = np.c_[rng.uniform(-0.08, -0.04, 50), rng.uniform(-0.02, 0.02, 50), np.zeros(50)]
    offset = np.c_[rng.uniform(-0.1, 0.1, (50, 2)), rng.uniform(0.0, 0.1, 50)]  # true tip - hole target
    pose, base_xy = np.c_[rng.normal(size=(50, 2)) * 0.05, np.zeros((50, 4))], np.array([-0.5, 0.1])
    rel = relative_labels(hole, offset)
    np.testing.assert_array_equal(rel[:, :2], -offset[:, :2])
    assert np.array_equal(rel[:, 2], hole[:, 2]) and rel is not hole
    # The nominal tip plus the relative label is the aim point: what the served estimate stands for.
    np.testing.assert_allclose(pose[:, :2] + base_xy + rel[:, :2], aim_labels(hole, pose, offset, base_xy)[:, :2],
                               atol=1e-12)
    np.testing.assert_array_equal(head_labels("relative", hole, pose, offset), rel)
    assert head_labels("hole", hole, pose, offset) is hole
    head = hole_head_for({"hole_pose": hole, "pose": pose, "target_offset": offset}, "d", hole_target="relative")
    np.testing.assert_allclose(head.mean.numpy(), rel[:, :2].mean(0), atol=1e-6)
    np.testing.assert_allclose(head.std.numpy(), hole[:, :2].std(0), rtol=1e-5)  # the hole's spread, not the offset's
    with pytest.raises(ValueError, match="needs a dataset whose hole moves"):
        still = np.tile(hole[:1], (50, 1))
        hole_head_for({"hole_pose": still, "pose": pose, "target_offset": offset}, "d", hole_target="relative")


@pytest.mark.slow  # a tiny fusion run with the relative hole head (~10 s)
def test_a_relative_head_is_trained_recorded_probed_and_refitted(uncertain_run, tmp_path):
    from robosuite_peg.fusion import TrainConfig, train_fusion
    from robosuite_peg.fusion.train import codes_and_labels, refit_hole_head, robot_base_xy

    data, _, _ = uncertain_run
    run = train_fusion(data, tmp_path / "rel", TrainConfig(epochs=1, batch_size=16, max_batches=3, seed=0,
                                                           hole_weight=1.0, hole_target="relative"), progress=False)
    assert read_checkpoint(tmp_path / "rel" / "fusion.pt")["hole_target"] == "relative"
    assert run["probe"]["hole_target"] == "relative"
    encoder = load_encoder(tmp_path / "rel" / "fusion.pt", device="cpu")
    assert encoder.hole_relative
    # The probe's aim error is the head's own error against the hole less the true tip.
    codes, labels = codes_and_labels(encoder, load_dataset(data, "test"))
    out = encoder.hole_head.predict_m(torch.as_tensor(codes)).double().numpy()
    own = 1000 * np.sqrt(((out + labels["target_offset"][:, :2]) ** 2).sum(1).mean())
    assert run["probe"]["aim_rmse_mm"] == pytest.approx(own, rel=1e-4)
    tip = labels["pose"][:, :2] + robot_base_xy({"condition": "uncertain", "task_kwargs": {"clearance": 0.001}})
    hole_err = 1000 * np.sqrt(((out + tip - labels["hole_pose"][:, :2]) ** 2).sum(1).mean())
    assert run["probe"]["hole_head_rmse_mm"] == pytest.approx(hole_err, rel=1e-4)
    refit = refit_hole_head(tmp_path / "rel" / "fusion.pt", data, tmp_path / "ridge.pt")
    assert read_checkpoint(tmp_path / "ridge.pt")["hole_target"] == "relative"
    assert refit["train_hole_head_rmse_mm"] <= refit["train_hole_head_sgd_rmse_mm"] + 1e-6  # least squares on train
    with pytest.raises(ValueError, match="learned the hole relative to the peg"):
        refit_hole_head(tmp_path / "rel" / "fusion.pt", data, tmp_path / "aim.pt", hole_target="aim")


@pytest.mark.slow  # two tiny fusion runs with the hole loss (~15 s)
def test_an_aim_head_warm_started_from_a_hole_run(uncertain_run, tmp_path):
    from robosuite_peg.fusion import TrainConfig, train_fusion
    from robosuite_peg.fusion.train import aim_labels, robot_base_xy

    data, _, _ = uncertain_run
    hole_run = train_fusion(data, tmp_path / "hole", TrainConfig(epochs=1, batch_size=16, max_batches=3, seed=0,
                                                                 hole_weight=1.0), progress=False)
    # Every head is probed against both: the aim point is the hole less the in-hand error, so the two differ.
    assert hole_run["probe"]["aim_rmse_mm"] != pytest.approx(hole_run["probe"]["hole_head_rmse_mm"], rel=1e-6)
    source = tmp_path / "hole" / "fusion.pt"
    config = TrainConfig(epochs=1, batch_size=16, max_batches=3, seed=0, hole_weight=1.0, hole_target="aim",
                         init_from=str(source))
    aim_run = train_fusion(data, tmp_path / "aim", config, progress=False)
    # Epoch 0 is the source network: its image losses, unchanged by the other head target.
    for k in ("rgb", "depth", "pose"):
        assert aim_run["history"][0]["test"][k] == pytest.approx(hole_run["test"][k], rel=1e-5)
    labels = load_dataset(data, "train").labels()
    aim = aim_labels(labels["hole_pose"], labels["pose"], labels["target_offset"], robot_base_xy(
        {"condition": "uncertain", "task_kwargs": {}}))
    head = read_checkpoint(tmp_path / "aim" / "fusion.pt")["hole_head"]
    np.testing.assert_allclose(head["mean"].numpy(), aim[:, :2].mean(0), atol=1e-6)  # standardised on the aim
    saved = json.loads((tmp_path / "aim" / "config.json").read_text())["train"]
    assert saved["hole_target"] == "aim" and saved["init_from"] == str(source)


def test_the_ridge_head_is_the_least_squares_head_of_the_code():
    from robosuite_peg.fusion.probes import ridge_fit, ridge_head_state, ridge_predict
    from robosuite_peg.fusion.train import HoleHead, TrainConfig

    rng = np.random.default_rng(0)
    codes = rng.normal(size=(600, 128)) * rng.uniform(0.1, 3.0, size=128) + rng.normal(size=128)
    truth = rng.normal(size=(128, 3)) * 1e-3
    targets = codes @ truth + np.array([0.55, -0.01, 0.02]) + rng.normal(size=(600, 3)) * 1e-4
    flat = np.arange(600) % 4 == 0  # say these are circles: their yaw is any, garbage here
    targets[flat, 2] = rng.uniform(-3, 3, size=flat.sum())
    head = HoleHead(targets.mean(0), targets.std(0))  # an untrained head (random linear layer)
    state = ridge_head_state({k: v.clone() for k, v in head.state_dict().items()}, codes, targets, ~flat, alpha=1.0)
    head.load_state_dict(state)
    with torch.no_grad():
        pred = head.predict_m(torch.as_tensor(codes, dtype=torch.float32)).double().numpy()
    # The head computes the ridge regression (x, y on every sample, yaw on the samples that have one) ...
    np.testing.assert_allclose(pred[:, :2], ridge_predict(ridge_fit(codes, targets[:, :2], 1.0), codes), atol=2e-6)
    keep = ~flat
    np.testing.assert_allclose(pred[keep, 2], ridge_predict(ridge_fit(codes[keep], targets[keep, 2:], 1.0),
                                                            codes[keep])[:, 0], atol=2e-5)
    # ... which recovers the linear map the targets came from, to the noise, the circles' yaw left out.
    assert np.sqrt(np.mean((pred[:, :2] - targets[:, :2]) ** 2)) < 2e-4
    assert np.sqrt(np.mean((pred[keep, 2] - targets[keep, 2]) ** 2)) < 2e-4
    assert torch.equal(state["mean"], head.mean) and state["linear.weight"].dtype == torch.float32
    with pytest.raises(ValueError, match=r"hole_fit='lasso'; valid fits are \['sgd', 'ridge'\]"):
        TrainConfig(hole_weight=1.0, hole_fit="lasso")
    with pytest.raises(ValueError, match=r"hole_fit='ridge' needs the hole head: set hole_weight > 0"):
        TrainConfig(hole_fit="ridge")
    assert "hole_fit" not in TrainConfig().to_dict() and TrainConfig(hole_weight=1.0, hole_fit="ridge").to_dict()["hole_fit"] == "ridge"


@pytest.mark.slow  # a tiny fusion run with the hole loss, its head refitted (~10 s)
def test_a_ridge_refitted_head_is_served_and_an_old_encoder_can_be_refitted(uncertain_run, tmp_path):
    from robosuite_peg.fusion import TrainConfig, load_encoder, refit_hole_head, train_fusion
    from robosuite_peg.fusion.train import codes_and_labels

    data, _, _ = uncertain_run
    common = dict(epochs=1, batch_size=16, max_batches=3, seed=0, hole_weight=1.0)
    sgd = train_fusion(data, tmp_path / "sgd", TrainConfig(**common), progress=False)
    ridge = train_fusion(data, tmp_path / "ridge", TrainConfig(**common, hole_fit="ridge"), progress=False)
    # Same seed, same network: the joint head's error is the sgd run's; the served head is the refitted one.
    assert ridge["probe"]["hole_head_sgd_rmse_mm"] == pytest.approx(sgd["probe"]["hole_head_rmse_mm"], rel=1e-5)
    assert ridge["probe"]["hole_head_rmse_mm"] != pytest.approx(sgd["probe"]["hole_head_rmse_mm"], rel=1e-3)
    assert ridge["probe"]["hole_fit"] == "ridge" and "hole_fit" not in sgd["probe"]
    # On the training split the least-squares head beats the joint one (it is the minimum, up to the penalty).
    train_set = load_dataset(data, "train")
    errs = {}
    for name in ("sgd", "ridge"):
        encoder = load_encoder(tmp_path / name / "fusion.pt", device="cpu")
        x, y = codes_and_labels(encoder, train_set)
        est = encoder.hole_head.predict_m(torch.as_tensor(x)).detach().double().numpy()[:, :2]
        errs[name] = 1000 * float(np.sqrt(((est - y["hole_pose"][:, :2]) ** 2).sum(1).mean()))  # mm
    assert errs["ridge"] < errs["sgd"]
    # An encoder already trained, refitted into a new file: the same head as hole_fit="ridge", the source kept.
    before = (tmp_path / "sgd" / "fusion.pt").read_bytes()
    out = refit_hole_head(tmp_path / "sgd" / "fusion.pt", data, tmp_path / "refit.pt")
    assert (tmp_path / "sgd" / "fusion.pt").read_bytes() == before
    assert out["hole_head_rmse_mm"] == pytest.approx(ridge["probe"]["hole_head_rmse_mm"], rel=1e-4)
    assert out["train_hole_head_rmse_mm"] == pytest.approx(errs["ridge"], rel=1e-4)
    assert out["hole_head_sgd_rmse_mm"] == pytest.approx(sgd["probe"]["hole_head_rmse_mm"], rel=1e-5)
    refit, served = (read_checkpoint(p)["hole_head"] for p in (tmp_path / "refit.pt", tmp_path / "ridge" / "fusion.pt"))
    torch.testing.assert_close(refit["linear.weight"], served["linear.weight"], atol=1e-5, rtol=1e-4)
    with pytest.raises(ValueError, match="is the source checkpoint; give a new path"):
        refit_hole_head(tmp_path / "sgd" / "fusion.pt", data, tmp_path / "sgd" / "fusion.pt")
    # A run from before the field existed (no hole_fit in last.pt) resumes as the sgd fit it was.
    last = torch.load(tmp_path / "sgd" / "last.pt", weights_only=True)
    del last["resolved"]["train"]["hole_fit"]
    torch.save(last, tmp_path / "sgd" / "last.pt")
    more = train_fusion(data, tmp_path / "sgd", TrainConfig(**{**common, "epochs": 2}), resume=True, progress=False)
    assert [h["epoch"] for h in more["history"]] == [0, 1, 2]
    with pytest.raises(ValueError, match="needs a fusion encoder trained with the auxiliary hole loss"):
        refit_hole_head(uncertain_run[1] / "fusion.pt", data, tmp_path / "nohead.pt")


def _samples(data, split):
    from robosuite_peg.data import load_dataset

    ds = load_dataset(data, split)
    return [{"hole_pose": v} for v in ds.labels()["hole_pose"]]


@pytest.mark.slow  # uses the paper dataset fixture (~6 s)
def test_hole_loss_needs_a_dataset_whose_hole_moves(small_dataset, tmp_path, capsys):
    from robosuite_peg.cli import main
    from robosuite_peg.fusion import TrainConfig, train_fusion

    with pytest.raises(ValueError, match=r"hole's x, y std is \[0\.0, 0\.0\] mm.*--hole-weight 0"):
        train_fusion(small_dataset, tmp_path / "r", TrainConfig(epochs=1, hole_weight=1.0), progress=False)
    assert not (tmp_path / "r" / "last.pt").exists()
    assert main(["train-fusion", "--data", str(small_dataset), "--out", str(tmp_path / "r2"), "--hole-weight", "-2",
                 "--quiet"]) == 2
    assert "hole_weight=-2.0" in capsys.readouterr().err


class _TaskEnv(gymnasium.Env):
    """A dict-observation env that tells its task condition as the real one does (``unwrapped.robosuite_env``)."""

    observation_space = gymnasium.spaces.Dict({
        "workspace_image": gymnasium.spaces.Box(0, 255, (128, 128, 3), np.uint8),
        "workspace_depth": gymnasium.spaces.Box(0, np.inf, (128, 128, 1), np.float32),
        "peg_pose": gymnasium.spaces.Box(-np.inf, np.inf, (6,), np.float32),
        "ft": gymnasium.spaces.Box(-np.inf, np.inf, (6,), np.float32)})
    action_space = gymnasium.spaces.Box(-1, 1, (3,), np.float32)

    def __init__(self, condition):
        self.robosuite_env = type("Task", (), {"condition": condition})()


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_encoder_of_another_condition_is_refused_unless_overridden(uncertain_run, fusion_run, tmp_path):
    import robosuite_peg
    from robosuite_peg.rl import make_state_env
    from robosuite_peg.wrappers import FusionObservation

    _, run, _ = uncertain_run
    match = r"trained on a dataset of condition 'uncertain' but is used under condition 'paper'.*allow_condition_mismatch"
    with pytest.raises(ValueError, match=match):
        FusionObservation(_TaskEnv("paper"), run / "fusion.pt", device="cpu")
    wrapped = FusionObservation(_TaskEnv("paper"), run / "fusion.pt", device="cpu", allow_condition_mismatch=True)
    assert wrapped.observation_space.shape == (134,)
    assert FusionObservation(_TaskEnv("uncertain"), run / "fusion.pt", device="cpu").encoder.condition == "uncertain"
    with pytest.raises(ValueError, match=match):  # refused before the env is built
        robosuite_peg.make_fusion_env(run / "fusion.pt", device="cpu", condition="paper")
    with pytest.raises(ValueError, match=match):
        make_state_env("fusion", run / "fusion.pt", device="cpu", condition="paper")
    with pytest.raises(ValueError, match="'paper' but is used under condition 'tight'"):
        make_state_env("fusion", fusion_run[0] / "fusion.pt", device="cpu", condition="tight")
    # A checkpoint written before the condition field existed counts as the paper condition.
    legacy = {k: v for k, v in torch.load(run / "fusion.pt", weights_only=True).items()
              if k not in ("condition", "task_kwargs")}
    torch.save(legacy, tmp_path / "legacy.pt")
    assert load_encoder(tmp_path / "legacy.pt", device="cpu").condition == "paper"
    FusionObservation(_TaskEnv("paper"), tmp_path / "legacy.pt", device="cpu")
    with pytest.raises(ValueError, match="condition 'paper' but is used under condition 'uncertain'"):
        FusionObservation(_TaskEnv("uncertain"), tmp_path / "legacy.pt", device="cpu")


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_make_fusion_env_defaults_to_the_encoders_condition(uncertain_run):
    import robosuite_peg

    _, run, _ = uncertain_run
    env = robosuite_peg.make_fusion_env(run / "fusion.pt", device="cpu", horizon=5)
    try:
        task = env.unwrapped.robosuite_env
        assert task.condition == "uncertain" and task.hole_pose_range["xy"] == pytest.approx(0.02)
        obs, _ = env.reset(seed=1)
        assert obs.shape == (134,) and np.all(np.isfinite(obs))
    finally:
        env.close()


@pytest.mark.slow  # uses the trained fusion run (dataset + 3 epochs, ~25 s fixture)
def test_train_sac_refuses_an_encoder_of_another_condition(uncertain_run, tmp_path, capsys):
    from robosuite_peg.cli import main
    from robosuite_peg.rl import SACConfig, train_sac

    _, run, _ = uncertain_run
    with pytest.raises(ValueError, match="condition 'uncertain' but is used under condition 'paper'"):
        train_sac(tmp_path / "sac", SACConfig(state="fusion", total_steps=10), encoder=run / "fusion.pt")
    assert not (tmp_path / "sac").exists()  # refused before anything was written
    args = ["train-sac", "--encoder", str(run / "fusion.pt"), "--out", str(tmp_path / "cli"), "--steps", "10", "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "condition 'uncertain'" in err and "condition 'paper'" in err and "--allow-condition-mismatch" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "cli").exists()


@pytest.mark.parametrize("use_skips", [True, False])
def test_decoder_without_skips_predicts_from_the_code_alone(use_skips):
    torch.manual_seed(0)
    arch = ArchConfig(use_skips=use_skips)
    enc, dec = ConvEncoder(3, arch), ConvDecoder(3, arch)
    x = torch.rand(2, 3, 128, 128)
    _, skips = enc(x)
    z, a = torch.rand(2, 128 + 32), torch.rand(2, 32)  # z: the code with the action features (as FusionModel passes it)
    out = dec(z, a, skips)
    other = dec(z, a, [torch.rand_like(s) for s in skips])
    assert out.shape == (2, 3, 128, 128)
    # With skips the decoder reads the encoder's maps; without, only the 128-d code (and the action).
    assert torch.equal(out, other) is (not use_skips)
    with pytest.raises(ValueError, match="use_skips=1"):
        ArchConfig(use_skips=1)
