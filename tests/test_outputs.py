"""What long jobs show and write: the SAC progress bar, rollout videos (MP4 and GIF)."""

import io

import numpy as np
import pytest

from robosuite_peg.video import read_mp4, write_video


def _frames(n=12, h=48, w=64):
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    # A bright square that moves: frames differ, and the codec has something to keep.
    out = []
    for i in range(n):
        f = base // 4
        f[8:24, 4 * i: 4 * i + 16] = (250, 40, 40)
        out.append(f)
    return out


def test_mp4_round_trip_keeps_count_size_and_colour(tmp_path):
    frames = _frames()
    path = write_video(tmp_path / "sub" / "r.mp4", frames, fps=10)
    assert path.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    back = read_mp4(path)
    assert len(back) == len(frames) and back[0].shape == frames[0].shape
    # Lossy, but the red square stays red (RGB order kept, not OpenCV's BGR).
    patch = back[5][10:22, 22:34].reshape(-1, 3).mean(0)
    assert patch[0] > 180 and patch[2] < 100, patch
    assert not list(tmp_path.glob("sub/*.tmp*"))


def test_gif_and_bad_inputs(tmp_path):
    import imageio.v2 as imageio

    frames = _frames(n=5)
    gif = write_video(tmp_path / "r.gif", frames, fps=5)
    assert len(imageio.mimread(gif)) == 5
    with pytest.raises(ValueError, match="valid suffixes are .mp4, .gif"):
        write_video(tmp_path / "r.avi", frames)
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "r.mp4", [])
    with pytest.raises(ValueError, match=r"expected \(H, W, 3\) uint8"):
        write_video(tmp_path / "r.mp4", [np.zeros((8, 8), np.uint8)])
    with pytest.raises(ValueError, match="all must match"):
        write_video(tmp_path / "r.mp4", [np.zeros((8, 8, 3), np.uint8), np.zeros((8, 10, 3), np.uint8)])
    with pytest.raises(ValueError, match="fps"):
        write_video(tmp_path / "r.mp4", frames, fps=0)


@pytest.mark.slow  # a tiny SAC run (~10-20 s)
def test_sac_progress_bar_counts_steps_with_eta(tmp_path, monkeypatch):
    from robosuite_peg.rl import SACConfig, train_sac
    from robosuite_peg.rl import train as train_module

    stream = io.StringIO()
    original = train_module.TqdmProgress

    class Captured(original):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs, file=stream)

    monkeypatch.setattr(train_module, "TqdmProgress", Captured)
    config = SACConfig(recipe="paper", state="privileged", seed=0, total_steps=80, learning_starts=40, batch_size=16, eval_freq=0,
                       checkpoint_freq=0, horizon=30, save_replay_buffer=False)
    metrics = train_sac(tmp_path / "run", config, progress=True)
    text = stream.getvalue()
    assert metrics["timesteps"] == 80
    assert "sac[privileged]" in text and "80/80" in text and ("step/s" in text or "s/step" in text)
    assert "<" in text  # tqdm's "elapsed<remaining" (the ETA)
    assert "episodes, success (last 20)" in text  # 80 steps of 30-step episodes: two finished
