"""The deterministic visual-tactile fusion network of Tang et al. 2025, Section 2.2 (Fig. 1).

Encoders (one per modality, in a ``ModuleDict`` with the fixed key order ``rgb, depth, pose``):

* RGB and depth: 6 strided 3x3 convolutions (stride 2, no pooling: 128 -> 2 pixels), then a fully
  connected layer to 2 x 128 = 256 features. The paper's "2 x 128" is the (mean, variance) pair of
  its stochastic variant; this model is the deterministic one, so both halves are plain features.
* Pose: a 4-layer MLP to 2 x 128.
* Action: a 2-layer MLP to 32. Its input is the *executed* 3-D translation of the peg tip between the
  two frames (paper Section 2.2.3), whatever the task's action space: under a 4-D action space
  (``action_space="xyz_yaw"``, the ``tight`` condition) the yaw increment is not an input of the
  fusion network (the next pose it predicts still carries the resulting yaw).
* Fusion: a 2-layer MLP from the three 256-d features (768) to the 128-d code.

Decoders, conditioned on ``[code (128) || action features (32)]``:

* next RGB and next depth: a fully connected layer to an 8x8 map, then 4 transposed convolutions
  (8 -> 16 -> 32 -> 64 -> 128); before each, the same-resolution feature map of that modality's
  encoder (4 skip connections) and the action features upsampled to that resolution are
  concatenated. Sigmoid output (both targets are in [0, 1], see :mod:`.preprocess`).
* next pose: a 4-layer MLP (standardised pose units).

Losses (:func:`fusion_losses`): per-pixel endpoint error averaged over pixels for the images (the L2
norm of the per-pixel error vector over channels; for depth the absolute error), MSE for the pose;
the total is their weighted sum (weights 1 by default).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

ARCH_VERSION = 1
"""Bumped whenever the module structure changes; checkpoints record it."""

MODALITIES = ("rgb", "depth", "pose")
CODE_DIM = 128
ACTION_FEATURES = 32
ENCODER_FEATURES = 2 * 128


@dataclass(frozen=True)
class ArchConfig:
    """Sizes of the network (the paper fixes the layer counts and the 2x128 / 32 / 128 widths)."""

    channels: tuple[int, ...] = (8, 16, 32, 32, 64, 64)
    """Output channels of the 6 strided convolutions of each image encoder."""
    image_size: int = 128
    """Input and output image side, pixels (a multiple of 64)."""
    hidden: int = 128
    """Width of the hidden layers of the MLPs."""
    use_pose: bool = True
    """Whether the pose is an input of the encoder (the paper's network: yes). ``False``: the code is fused
    from RGB and depth alone (no pose encoder), while the pose decoder still predicts the next pose, so the
    code must read the peg's pose from the images (the ablation study's ``vision_ft`` state)."""
    use_skips: bool = True
    """Whether the image decoders get the encoder's 4 skip maps (the paper's network: yes). ``False`` feeds
    them zeros of the same shapes: the next images must then be predicted from the 128-d code alone, so the
    code has to carry what the images show (the hole's position), not only what changes between frames."""

    def __post_init__(self):
        if len(self.channels) != 6 or any(c < 1 for c in self.channels):
            raise ValueError(f"channels={self.channels!r} must be 6 positive widths (6 strided convolutions)")
        if self.image_size % 64 or self.image_size < 64:
            raise ValueError(f"image_size={self.image_size!r} must be a multiple of 64")
        if not isinstance(self.use_pose, bool):
            raise ValueError(f"use_pose={self.use_pose!r} must be True or False")
        if not isinstance(self.use_skips, bool):
            raise ValueError(f"use_skips={self.use_skips!r} must be True or False")

    @property
    def modalities(self) -> tuple[str, ...]:
        """The encoder's inputs, in the fixed key order."""
        return MODALITIES if self.use_pose else tuple(m for m in MODALITIES if m != "pose")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d


def _mlp(sizes: list[int], last_activation: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_activation:
            layers.append(nn.LeakyReLU(0.1))
    return nn.Sequential(*layers)


class ConvEncoder(nn.Module):
    """6 strided convolutions + FC -> 256 features; also returns the maps used as skips."""

    def __init__(self, in_channels: int, arch: ArchConfig):
        super().__init__()
        chans = [in_channels, *arch.channels]
        self.convs = nn.ModuleList(
            nn.Sequential(nn.Conv2d(chans[i], chans[i + 1], 3, stride=2, padding=1), nn.LeakyReLU(0.1)) for i in range(6)
        )
        side = arch.image_size // 64
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(chans[-1] * side * side, ENCODER_FEATURES), nn.LeakyReLU(0.1))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        maps = []
        for conv in self.convs:
            x = conv(x)
            maps.append(x)
        # Skips at 1/2, 1/4, 1/8 and 1/16 of the input (64, 32, 16, 8 pixels for 128x128).
        return self.fc(x), maps[:4]


class ConvDecoder(nn.Module):
    """FC to an (1/16)-size map, then 4 transposed convolutions with skips and upsampled action features."""

    def __init__(self, out_channels: int, arch: ArchConfig):
        super().__init__()
        self.use_skips = arch.use_skips
        c = arch.channels
        self.side = arch.image_size // 16
        self.base = c[3]
        self.fc = nn.Sequential(nn.Linear(CODE_DIM + ACTION_FEATURES, c[3] * self.side * self.side), nn.LeakyReLU(0.1))
        # Stage k input: decoder map + encoder skip (same resolution) + action features.
        ins = [c[3] + c[3], c[2] + c[2], c[1] + c[1], c[0] + c[0]]
        outs = [c[2], c[1], c[0], out_channels]
        self.deconvs = nn.ModuleList(
            nn.ConvTranspose2d(i + ACTION_FEATURES, o, 4, stride=2, padding=1) for i, o in zip(ins, outs, strict=True)
        )
        self.act = nn.LeakyReLU(0.1)

    def forward(self, z: torch.Tensor, action_features: torch.Tensor, skips: list[torch.Tensor]) -> torch.Tensor:
        h = self.fc(z).view(z.shape[0], self.base, self.side, self.side)
        for k, (deconv, skip) in enumerate(zip(self.deconvs, reversed(skips), strict=True)):
            a = action_features[:, :, None, None].expand(-1, -1, h.shape[2], h.shape[3])
            h = deconv(torch.cat([h, skip if self.use_skips else torch.zeros_like(skip), a], dim=1))
            if k < len(self.deconvs) - 1:
                h = self.act(h)
        return torch.sigmoid(h)


class FusionEncoder(nn.Module):
    """The three modality encoders and the fusion MLP: (rgb, depth, pose) -> 128-d code."""

    def __init__(self, arch: ArchConfig):
        super().__init__()
        encoders = {"rgb": ConvEncoder(3, arch), "depth": ConvEncoder(1, arch)}
        if arch.use_pose:
            encoders["pose"] = _mlp([6, arch.hidden, arch.hidden, arch.hidden, ENCODER_FEATURES], last_activation=True)
        self.encoders = nn.ModuleDict(encoders)
        self.use_pose = arch.use_pose
        self.fusion = _mlp([len(arch.modalities) * ENCODER_FEATURES, 2 * arch.hidden, CODE_DIM])

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, pose: torch.Tensor, return_skips: bool = False):
        """``pose`` is ignored when the network was built with ``use_pose=False``."""
        f_rgb, s_rgb = self.encoders["rgb"](rgb)
        f_depth, s_depth = self.encoders["depth"](depth)
        features = [f_rgb, f_depth] + ([self.encoders["pose"](pose)] if self.use_pose else [])
        code = self.fusion(torch.cat(features, dim=1))
        return (code, {"rgb": s_rgb, "depth": s_depth}) if return_skips else code


class FusionModel(nn.Module):
    """Encoder + action encoder + next-state decoders (see the module docstring)."""

    def __init__(self, arch: ArchConfig | None = None):
        super().__init__()
        self.arch = arch or ArchConfig()
        self.encoder = FusionEncoder(self.arch)
        self.action_encoder = _mlp([3, ACTION_FEATURES, ACTION_FEATURES], last_activation=True)
        self.decoders = nn.ModuleDict({
            "rgb": ConvDecoder(3, self.arch),
            "depth": ConvDecoder(1, self.arch),
            "pose": _mlp([CODE_DIM + ACTION_FEATURES, self.arch.hidden, self.arch.hidden, self.arch.hidden, 6]),
        })

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """``inputs``: preprocessed ``rgb, depth, pose, action``; returns ``code, next_rgb, next_depth, next_pose``."""
        code, skips = self.encoder(inputs["rgb"], inputs["depth"], inputs["pose"], return_skips=True)
        a = self.action_encoder(inputs["action"])
        z = torch.cat([code, a], dim=1)
        return {
            "code": code,
            "next_rgb": self.decoders["rgb"](z, a, skips["rgb"]),
            "next_depth": self.decoders["depth"](z, a, skips["depth"]),
            "next_pose": self.decoders["pose"](z),
        }


def endpoint_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-pixel endpoint error averaged over pixels (and the batch): mean over (B, H, W) of the L2
    norm over channels of ``pred - target`` (B, C, H, W). For one channel it is the mean absolute error."""
    return torch.linalg.vector_norm(pred - target, dim=1).mean()


LOSS_KEYS = ("total", "rgb", "depth", "pose")
"""The keys of :func:`fusion_losses` (the paper's losses), in the order the history and the plots show them."""
HOLE_LOSS_KEY = "hole"
"""The auxiliary hole loss's key in the losses and the history (only when ``TrainConfig.hole_weight > 0``)."""


def fusion_losses(outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor],
                  weights: dict[str, float] | None = None) -> dict[str, torch.Tensor]:
    """``rgb``, ``depth`` (endpoint errors), ``pose`` (MSE) and their weighted sum ``total``."""
    w = {"rgb": 1.0, "depth": 1.0, "pose": 1.0, **(weights or {})}
    losses = {
        "rgb": endpoint_error(outputs["next_rgb"], targets["next_rgb"]),
        "depth": endpoint_error(outputs["next_depth"], targets["next_depth"]),
        "pose": torch.mean((outputs["next_pose"] - targets["next_pose"]) ** 2),
    }
    losses["total"] = w["rgb"] * losses["rgb"] + w["depth"] * losses["depth"] + w["pose"] * losses["pose"]
    return losses


class HoleHead(nn.Module):
    """The auxiliary hole loss's linear head (``TrainConfig.hole_weight``): 128-d code -> the hole's world
    (x, y), or (x, y, yaw) where the hole turns in the training data, standardised with the training split's
    ``mean`` and ``std`` (m, m[, rad]; buffers, saved with the head: their length says which).

    Trained by :mod:`robosuite_peg.fusion.train`; served (frozen, in ``fusion.pt``'s ``hole_head``) by
    :class:`~robosuite_peg.fusion.checkpoint.FrozenEncoder`, whose hole estimate the ``fusion_hole`` states read."""

    def __init__(self, mean, std):
        super().__init__()
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        if mean.numel() not in (2, 3):
            raise ValueError(f"a HoleHead predicts (x, y) or (x, y, yaw): mean has {mean.numel()} values")
        self.linear = nn.Linear(CODE_DIM, mean.numel())
        self.register_buffer("mean", mean)
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).reshape(-1))

    @property
    def has_yaw(self) -> bool:
        """Whether the head also estimates the hole's yaw."""
        return self.mean.numel() == 3

    def loss(self, code: torch.Tensor, hole_pose: torch.Tensor, yaw_defined: torch.Tensor | None = None) -> torch.Tensor:
        """MSE, in training-split standard deviations, of the predicted hole (x, y[, yaw]) against
        ``hole_pose[:, :2]`` (``[:, :3]`` with yaw). ``yaw_defined`` (B,) bool: the samples whose hole has a yaw
        (not a circle's, which fits at any yaw); the others' yaw error is left out."""
        n = self.mean.numel()
        target = (hole_pose[:, :n].float() - self.mean) / self.std
        err = (self.linear(code) - target) ** 2
        if n == 3 and yaw_defined is not None:
            err = torch.cat([err[:, :2], err[:, 2:] * yaw_defined.float()[:, None]], dim=1)
        return torch.mean(err)

    def predict_m(self, code: torch.Tensor) -> torch.Tensor:
        """The hole's world (x, y) (m), and yaw (rad) as a third column with a yaw head."""
        return self.linear(code) * self.std + self.mean
