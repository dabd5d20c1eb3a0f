"""The ``fusion_hole`` state: the fused state plus the encoder's hole estimate relative to the robot's tip reading."""

import numpy as np
import pytest
import torch

from robosuite_peg.fusion.checkpoint import load_encoder, save_checkpoint
from robosuite_peg.fusion.model import FusionModel, HoleHead
from robosuite_peg.rl.states import POS_SCALE_M, get_state, make_state_env

HOLE = [-0.048, -0.009, 0.0]  # a hole pose inside moving_hole's +-20 mm (nominal hole: x = -0.06, y = 0)
STATS = {"pose_mean": [0.0] * 6, "pose_std": [1.0] * 6}


def _checkpoint(path, head_mean=None, head_bias=(0.0, 0.0), std=(0.01, 0.01)):
    """An untrained fusion network (seeded) under ``moving_hole``; with ``head_mean``, a hole head whose
    estimate is ``head_mean + head_bias * std`` whatever the code (zero weights)."""
    torch.manual_seed(0)
    extra = {"condition": "moving_hole"}
    if head_mean is not None:
        head = HoleHead(head_mean, std)
        with torch.no_grad():
            head.linear.weight.zero_()
            head.linear.bias.copy_(torch.tensor(head_bias))
        extra["hole_head"] = {k: v.clone() for k, v in head.state_dict().items()}
    save_checkpoint(path, FusionModel(), STATS, 0.01, extra)
    return path


def test_the_registry_entry():
    spec = get_state("fusion_hole")
    assert (spec.dim, spec.needs_camera, spec.encoder, spec.ft_index, spec.needs_hole_head) == (137, True, "fusion", 128, True)
    assert not get_state("fusion").needs_hole_head


def test_load_encoder_keeps_the_hole_head_and_refuses_without_one(tmp_path):
    enc = load_encoder(_checkpoint(tmp_path / "h.pt", HOLE[:2], head_bias=(1.0, -2.0)), device="cpu")
    assert enc.has_hole_head and not any(p.requires_grad for p in enc.hole_head.parameters())
    est = enc.hole_xy(torch.zeros(4, 128))
    assert est.shape == (4, 2)
    assert torch.allclose(est, torch.tensor([HOLE[0] + 0.01, HOLE[1] - 0.02]).expand(4, 2), atol=1e-7)
    plain = load_encoder(_checkpoint(tmp_path / "p.pt"), device="cpu")
    assert not plain.has_hole_head
    with pytest.raises(ValueError, match="the hole estimate needs .* this fusion encoder has no hole head.*--hole-weight 0"):
        plain.hole_xy(torch.zeros(1, 128))
    with pytest.raises(ValueError, match=r"state 'fusion_hole' needs a fusion encoder trained with the auxiliary hole "
                                         r"loss, but the fusion encoder .*p\.pt has no hole head"):
        make_state_env("fusion_hole", tmp_path / "p.pt", device="cpu", condition="moving_hole")


@pytest.mark.slow  # two camera envs (~6 s)
def test_the_estimate_is_the_tip_reading_minus_the_heads_hole(tmp_path):
    """With a head that reads the true hole, the appended offset is the privileged state's (moving_hole has no
    in-hand error, so the nominal tip is the true one); a head 10 mm off in x shifts it by exactly that; the first
    134 values are the paper's fused state."""
    exact = make_state_env("fusion_hole", _checkpoint(tmp_path / "e.pt", HOLE[:2]), device="cpu", condition="moving_hole")
    off = make_state_env("fusion_hole", _checkpoint(tmp_path / "o.pt", HOLE[:2], head_bias=(1.0, 0.0)), device="cpu",
                         condition="moving_hole")
    fused = make_state_env("fusion", tmp_path / "e.pt", device="cpu", condition="moving_hole")
    try:
        options = {"hole_pose": HOLE}
        obs = [e.reset(seed=3, options=options)[0] for e in (exact, off, fused)]
        task = exact.unwrapped.robosuite_env
        for step in range(3):
            assert obs[0].shape == (137,) and exact.observation_space.shape == (137,)
            truth = (task.peg_tip_pos - task.hole_target_pos) / POS_SCALE_M
            np.testing.assert_allclose(obs[0][134:], truth, atol=1e-5)
            np.testing.assert_allclose(obs[1][134:], truth - [0.01 / POS_SCALE_M, 0.0, 0.0], atol=1e-5)
            np.testing.assert_array_equal(obs[0][:134], obs[2])
            pos_base = task._to_base(task.peg_tip_pos)
            np.testing.assert_allclose(task.base_to_world(pos_base), task.peg_tip_pos, atol=1e-12)
            action = np.array([0.4, -0.3, -0.5]) * (step + 1) / 3
            obs = [e.step(action)[0] for e in (exact, off, fused)]
    finally:
        for e in (exact, off, fused):
            e.close()


def _relative_checkpoint(path, rel_xy):
    """An untrained network under ``moving_hole`` whose hole head learned the hole relative to the peg
    (``hole_target="relative"``) and reads ``rel_xy`` (hole less tip, m) whatever the code."""
    torch.manual_seed(0)
    head = HoleHead(rel_xy, (0.01, 0.01))
    with torch.no_grad():
        head.linear.weight.zero_()
        head.linear.bias.zero_()
    save_checkpoint(path, FusionModel(), STATS, 0.01, {"condition": "moving_hole", "hole_target": "relative",
                                                       "hole_head": {k: v.clone() for k, v in head.state_dict().items()}})
    return path


def test_a_relative_head_answers_from_the_tip_it_is_given(tmp_path):
    enc = load_encoder(_relative_checkpoint(tmp_path / "r.pt", [0.012, -0.004]), device="cpu")
    assert enc.hole_relative and not load_encoder(_checkpoint(tmp_path / "h.pt", HOLE[:2]), device="cpu").hole_relative
    tip = torch.tensor([[-0.05, 0.01], [0.1, -0.2]])
    est = enc.hole_pose(torch.zeros(2, 128), tip)
    assert torch.allclose(est[:, :2], tip + torch.tensor([0.012, -0.004]), atol=1e-7) and torch.all(est[:, 2] == 0)
    assert torch.allclose(enc.hole_xy(torch.zeros(2, 128), tip), est[:, :2])
    with pytest.raises(ValueError, match="learned the hole relative to the peg .*give tip_xy"):
        enc.hole_xy(torch.zeros(1, 128))
    # A world head ignores the tip.
    world = load_encoder(_checkpoint(tmp_path / "w.pt", HOLE[:2]), device="cpu")
    assert torch.equal(world.hole_xy(torch.zeros(2, 128), tip), world.hole_xy(torch.zeros(2, 128)))


@pytest.mark.slow  # a camera env (~3 s)
def test_the_state_of_a_relative_head_is_minus_its_output_wherever_the_tip_is(tmp_path):
    """The state's offset is the nominal tip less (the nominal tip + the head's hole-less-tip): minus the head's
    output at every step, however far the peg moves."""
    env = make_state_env("fusion_hole", _relative_checkpoint(tmp_path / "r.pt", [0.012, -0.004]), device="cpu",
                         condition="moving_hole")
    try:
        obs, _ = env.reset(seed=3, options={"hole_pose": HOLE})
        tips = []
        for _ in range(3):
            assert obs.shape == (137,)
            np.testing.assert_allclose(obs[134:136], np.array([-0.012, 0.004]) / POS_SCALE_M, atol=1e-5)
            tips.append(env.unwrapped.robosuite_env.peg_tip_pos.copy())
            obs = env.step(np.array([0.8, -0.6, -0.5]))[0]
        assert np.linalg.norm(tips[-1] - tips[0]) > 0.005  # the tip moved, the offset did not
    finally:
        env.close()


# ------------------------------------------------------------------------------------------ the hole's yaw
TIGHT_HOLE = [-0.052, 0.006, 0.05]  # inside tight's +-20 mm and +-5 deg


def _yaw_checkpoint(path, head_pose, std=(0.01, 0.01, 0.03)):
    """An untrained network under ``tight`` whose hole head reads ``head_pose`` (x, y, yaw) whatever the code."""
    torch.manual_seed(0)
    head = HoleHead(head_pose, std)
    with torch.no_grad():
        head.linear.weight.zero_()
        head.linear.bias.zero_()
    save_checkpoint(path, FusionModel(), STATS, 0.01,
                    {"condition": "tight", "hole_head": {k: v.clone() for k, v in head.state_dict().items()}})
    return path


def test_a_yaw_head_is_trained_where_the_hole_turns_and_served_by_the_encoder(tmp_path):
    from robosuite_peg.fusion.train import hole_head_for

    rng = np.random.default_rng(0)
    moving = np.c_[rng.uniform(-0.08, -0.04, 50), rng.uniform(-0.02, 0.02, 50), np.zeros(50)]
    turning = moving + np.c_[np.zeros((50, 2)), rng.uniform(-0.087, 0.087, 50)]
    assert not hole_head_for({"hole_pose": moving}, "d").has_yaw
    head = hole_head_for({"hole_pose": turning}, "d")
    assert head.has_yaw and head.linear.out_features == 3
    np.testing.assert_allclose(head.std.numpy(), turning.std(0), rtol=1e-5)
    enc = load_encoder(_yaw_checkpoint(tmp_path / "y.pt", TIGHT_HOLE), device="cpu")
    assert enc.has_hole_yaw
    pose = enc.hole_pose(torch.zeros(2, 128))
    assert pose.shape == (2, 3) and torch.allclose(pose, torch.tensor(TIGHT_HOLE).expand(2, 3), atol=1e-7)
    assert enc.hole_xy(torch.zeros(2, 128)).shape == (2, 2)
    flat = load_encoder(_checkpoint(tmp_path / "h.pt", HOLE[:2]), device="cpu")
    assert not flat.has_hole_yaw and flat.hole_pose(torch.zeros(1, 128))[0, 2] == 0.0
    with pytest.raises(ValueError, match="hole-relative yaw estimate needs a hole head that estimates yaw.*--condition tight"):
        make_state_env("fusion_hole_yaw", tmp_path / "h.pt", device="cpu", condition="moving_hole")
    with pytest.raises(ValueError, match="predicts \\(x, y\\) or \\(x, y, yaw\\): mean has 4 values"):
        HoleHead([0.0] * 4, [1.0] * 4)


def test_the_yaw_probe_and_the_heads_yaw_error():
    """``metrics.json``'s yaw figures: a ridge probe of the yaw from the code and the head's own error, in degrees;
    ``None`` where the hole does not turn."""
    from robosuite_peg.fusion.train import _head_probe, yaw_probe

    rng = np.random.default_rng(1)
    codes = rng.normal(size=(400, 128))
    pose = np.c_[0.01 * codes[:, 0] - 0.06, 0.01 * codes[:, 1], 0.03 * codes[:, 2]]
    out = yaw_probe(codes[:300], pose[:300], codes[300:], pose[300:])
    assert out["hole_yaw_rmse_deg"] < 0.05 and out["hole_yaw_std_deg"] == pytest.approx(np.degrees(pose[300:, 2].std()))
    still = pose.copy()
    still[:, 2] = 0.0
    assert yaw_probe(codes[:300], still[:300], codes[300:], still[300:])["hole_yaw_rmse_deg"] is None
    head = HoleHead(pose.mean(0), pose.std(0))
    with torch.no_grad():
        head.linear.weight.zero_()
        head.linear.bias.zero_()  # predicts the mean: its yaw error is the yaw's spread about it
    err = _head_probe({k: v for k, v in head.state_dict().items()}, codes, pose)
    yaw_rms = np.degrees(np.sqrt(((pose[:, 2] - pose[:, 2].mean()) ** 2).mean()))
    assert err["hole_head_yaw_rmse_deg"] == pytest.approx(yaw_rms, rel=1e-4)
    flat = HoleHead(pose.mean(0)[:2], pose.std(0)[:2])
    assert _head_probe({k: v for k, v in flat.state_dict().items()}, codes, pose)["hole_head_yaw_rmse_deg"] is None


@pytest.mark.slow  # a camera env under tight (~4 s)
def test_the_yaw_estimate_is_the_heads_yaw_minus_the_pegs(tmp_path):
    env = make_state_env("fusion_hole_yaw", _yaw_checkpoint(tmp_path / "y.pt", TIGHT_HOLE), device="cpu", condition="tight")
    try:
        obs, _ = env.reset(seed=2, options={"hole_pose": TIGHT_HOLE})
        task = env.unwrapped.robosuite_env
        assert obs.shape == (138,) == env.observation_space.shape
        for _ in range(3):
            truth = (task.peg_tip_pos - task.hole_target_pos) / POS_SCALE_M
            np.testing.assert_allclose(obs[134:137], truth, atol=0.0013 / POS_SCALE_M)  # the in-hand error: 1 mm + the tilt
            assert obs[137] == pytest.approx(TIGHT_HOLE[2] - task.peg_pose()[5], abs=1e-6)
            obs = env.step(np.array([0.2, -0.2, -0.3, 1.0]))[0]
        assert task.peg_pose()[5] > 0.02  # the peg turned towards the hole's yaw, and the estimate follows it
    finally:
        env.close()


def test_the_report_names_the_yaw_probe():
    from robosuite_peg.rl.report import hole_probe_text

    base = {"hole_xy_r2": 0.9, "hole_xy_rmse_mm": 1.2, "hole_xy_std_mm": [11.0, 12.0]}
    assert "yaw" not in hole_probe_text({**base, "hole_yaw_rmse_deg": None})
    text = hole_probe_text({**base, "hole_yaw_rmse_deg": 0.8, "hole_yaw_std_deg": 2.9, "hole_head_yaw_rmse_deg": 0.6})
    assert text.endswith("Its yaw: RMSE 0.80 deg (std 2.90 deg), the hole head's 0.60 deg.")


def test_a_circles_yaw_is_left_out_of_the_loss_and_the_probes():
    """A circle's hole fits at any yaw: its yaw is no label, in the head's loss, its std and the yaw figures."""
    from robosuite_peg.fusion.train import _head_probe, hole_head_for, yaw_defined, yaw_probe

    shape = np.array([0, 1, 2, 3] * 100)  # circle, triangle, square, hexagon
    assert yaw_defined(shape).tolist()[:4] == [False, True, True, True]
    assert yaw_defined(torch.as_tensor(shape[:4])).tolist() == [False, True, True, True]
    rng = np.random.default_rng(2)
    codes = rng.normal(size=(400, 128))
    pose = np.c_[0.01 * codes[:, 0] - 0.06, 0.01 * codes[:, 1], 0.03 * codes[:, 2]]
    pose[shape == 0, 2] = rng.uniform(-1.0, 1.0, (shape == 0).sum())  # the circle's yaw: anything
    head = hole_head_for({"hole_pose": pose, "shape": shape}, "d")
    assert head.std[2].item() == pytest.approx(pose[shape != 0, 2].std(), rel=1e-5)
    with torch.no_grad():
        head.linear.weight.zero_()
        head.linear.bias.zero_()
    code, target = torch.zeros(400, 128), torch.as_tensor(pose, dtype=torch.float32)
    masked = head.loss(code, target, torch.as_tensor(shape != 0))
    noncircle = head.loss(code[shape != 0], target[shape != 0])
    sq = ((target - head.mean) / head.std) ** 2
    circle = torch.as_tensor(shape == 0)
    # every x and y error, the yaw error of the holes that have one (the circles' counts as 0)
    assert masked.item() == pytest.approx((sq[:, :2].sum() + sq[~circle, 2].sum()).item() / (400 * 3), rel=1e-5)
    assert noncircle.item() == pytest.approx(sq[~circle].mean().item(), rel=1e-5)
    out = yaw_probe(codes[:300], pose[:300], codes[300:], pose[300:], train_shape=shape[:300], test_shape=shape[300:])
    assert out["hole_yaw_rmse_deg"] < 0.05  # the circles' random yaw would be ~30 deg
    err = _head_probe({k: v for k, v in head.state_dict().items()}, codes, pose, shape)
    assert err["hole_head_yaw_rmse_deg"] == pytest.approx(
        np.degrees(np.sqrt(((pose[shape != 0, 2] - head.mean[2].item()) ** 2).mean())), rel=1e-4)
