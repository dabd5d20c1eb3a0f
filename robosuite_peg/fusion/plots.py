"""The fusion run's figures: the loss curves (``loss_curves.png``, the paper's Fig. 5 analogue) and the predicted
next frames of a few test samples (``predictions.png``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from robosuite_peg.fusion.checkpoint import build_model, read_checkpoint
from robosuite_peg.fusion.model import HOLE_LOSS_KEY, LOSS_KEYS
from robosuite_peg.fusion.preprocess import preprocess


def plot_curves(history: list[dict], path: Path) -> None:
    """Train and test curves of each loss in ``history`` (log scale), one panel per loss."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in (*LOSS_KEYS, HOLE_LOSS_KEY) if k in history[0]["train"]]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.5 * len(keys), 3.2))
    epochs = [h["epoch"] for h in history]
    for ax, k in zip(axes, keys, strict=True):
        ax.plot(epochs, [h["train"][k] for h in history], label="train")
        ax.plot(epochs, [h["test"][k] for h in history], label="test")
        ax.set_title(k)
        ax.set_xlabel("epoch")
        ax.set_yscale("log")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


@torch.no_grad()
def plot_predictions(checkpoint: Path, dataset, path: Path, device, n: int = 4) -> None:
    """Rows of current / true next / predicted next RGB and depth for ``n`` test samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ckpt = read_checkpoint(checkpoint)
    model = build_model(ckpt).to(device).eval()
    idx = np.linspace(0, len(dataset) - 1, n).astype(int)
    batch = {k: torch.stack([dataset[int(i)][k] for i in idx]).to(device)
             for k in ("rgb", "depth", "pose", "action", "next_rgb", "next_depth", "next_pose")}
    x = preprocess(batch, ckpt["stats"], ckpt["action_scale_m"])
    out = model(x)
    cols = [("rgb", x["rgb"], "current RGB"), ("rgb", x["next_rgb"], "true next RGB"),
            ("rgb", out["next_rgb"], "predicted next RGB"), ("depth", x["depth"], "current depth"),
            ("depth", x["next_depth"], "true next depth"), ("depth", out["next_depth"], "predicted next depth")]
    fig, axes = plt.subplots(n, len(cols), figsize=(2 * len(cols), 2 * n))
    for r in range(n):
        for c, (kind, t, title) in enumerate(cols):
            ax = axes[r, c]
            img = t[r].cpu().numpy()
            if kind == "rgb":
                ax.imshow(np.clip(img.transpose(1, 2, 0), 0, 1))
            else:
                ax.imshow(img[0], cmap="viridis", vmin=0, vmax=1)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
