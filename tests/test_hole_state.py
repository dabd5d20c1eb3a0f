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
