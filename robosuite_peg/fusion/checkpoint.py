"""Serving side of the fusion network: checkpoint files and the frozen encoder (what the RL stage loads).

Code that *serves* a trained fusion network (the observation wrapper, the policy states, the evaluator)
imports this module only, never :mod:`robosuite_peg.fusion.train` (the trainer imports it; see DESIGN.md
"Seams": serving vs training). The old names stay importable from ``robosuite_peg.fusion.train``.

Checkpoints hold only tensors and plain Python values, so they load with ``torch.load(path,
weights_only=True)``. A checkpoint written before the ``condition`` field existed counts as ``"paper"``;
one written before ``use_pose`` existed counts as ``use_pose=True`` (the paper's network).
"""

from __future__ import annotations

from pathlib import Path

import torch

from robosuite_peg.fusion.model import ARCH_VERSION, ArchConfig, FusionEncoder, FusionModel, HoleHead
from robosuite_peg.fusion.preprocess import PREPROCESS_VERSION, preprocess

CHECKPOINT_FORMAT = "robosuite_peg.fusion"
LEGACY_CONDITION = "paper"
"""Condition of checkpoints (and datasets) written before the ``condition`` field existed."""


def resolve_device(device: str) -> torch.device:
    """``auto`` -> CUDA when available, else CPU; ``cuda`` without a GPU is an error."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device='cuda' but torch sees no CUDA device; use --device cpu or auto")
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device={device!r}; valid devices are ['auto', 'cpu', 'cuda']")
    return torch.device(device)


# ---------------------------------------------------------------------------------------- checkpoints


def save_checkpoint(path: Path, model: FusionModel, stats: dict, action_scale_m: float, extra: dict | None = None) -> None:
    payload = {
        "format": CHECKPOINT_FORMAT,
        "arch_version": ARCH_VERSION,
        "preprocess_version": PREPROCESS_VERSION,
        "arch": model.arch.to_dict(),
        "stats": stats,
        "action_scale_m": float(action_scale_m),
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        **(extra or {}),
    }
    tmp = Path(path).with_suffix(".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def read_checkpoint(path: str | Path) -> dict:
    """Load a fusion checkpoint (``weights_only=True``) and check its format and versions.

    Raises:
        ValueError: the file is missing, not a fusion checkpoint, or was written for another
            architecture or preprocessing version (the message says which).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"fusion checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001  (torch raises several types for a bad file)
        raise ValueError(f"{path} is not a loadable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a robosuite_peg fusion checkpoint")
    for key, want in (("arch_version", ARCH_VERSION), ("preprocess_version", PREPROCESS_VERSION)):
        if ckpt.get(key) != want:
            raise ValueError(f"{path} has {key}={ckpt.get(key)}; this robosuite_peg needs {key}={want} "
                             "(retrain the fusion network)")
    return ckpt


def build_model(ckpt: dict) -> FusionModel:
    arch = ArchConfig(**{**ckpt["arch"], "channels": tuple(ckpt["arch"]["channels"])})
    model = FusionModel(arch)
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint weights do not match the architecture {ckpt['arch']}: {exc}") from exc
    return model


def checkpoint_condition(ckpt: dict) -> tuple[str, dict]:
    """``(condition, task_kwargs)`` of the dataset a checkpoint was trained on (older checkpoints: paper, ``{}``)."""
    return str(ckpt.get("condition", LEGACY_CONDITION)), dict(ckpt.get("task_kwargs") or {})


def check_condition(encoder_condition: str, env_condition: str, allow_mismatch: bool = False,
                    source: str = "the fusion encoder") -> None:
    """Refuse an encoder trained under one task condition in an env of another, unless ``allow_mismatch``.

    Raises:
        ValueError: the conditions differ and ``allow_mismatch`` is off; the message names both and the override.
    """
    if encoder_condition != env_condition and not allow_mismatch:
        raise ValueError(f"{source} was trained on a dataset of condition {encoder_condition!r} but is used under "
                         f"condition {env_condition!r}; use condition {encoder_condition!r}, train an encoder under "
                         f"{env_condition!r}, or pass allow_condition_mismatch=True (CLI --allow-condition-mismatch)")


class FrozenEncoder(torch.nn.Module):
    """The trained :class:`FusionEncoder` in ``eval()`` with gradients off, plus its preprocessing stats.

    ``condition`` and ``task_kwargs`` name the task condition of the dataset it was trained on. ``hole_head``:
    the auxiliary hole loss's :class:`~robosuite_peg.fusion.model.HoleHead` trained with it (``train-fusion
    --hole-weight``; frozen too), or ``None``: :meth:`hole_xy` reads the hole's position from a code.
    ``hole_relative``: the head learned the hole relative to the peg (``--hole-target relative``), so its estimate
    is the nominal tip (``tip_xy``) plus the head's output.
    """

    def __init__(self, encoder: FusionEncoder, stats: dict, action_scale_m: float, condition: str = LEGACY_CONDITION,
                 task_kwargs: dict | None = None, hole_head: HoleHead | None = None, hole_relative: bool = False):
        super().__init__()
        if hole_relative and hole_head is None:
            raise ValueError("hole_relative=True describes a hole head, but hole_head is None")
        self.hole_relative = bool(hole_relative)
        self.hole_head = None if hole_head is None else hole_head.eval()
        if hole_head is not None:
            for p in hole_head.parameters():
                p.requires_grad_(False)
        self.condition = condition
        self.task_kwargs = dict(task_kwargs or {})
        self.encoder = encoder.eval()
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        # Buffers, not lists: built once and moved by .to() with the weights (preprocess would otherwise
        # rebuild them on every call, the wrapper's hot path).
        for k, v in stats.items():
            self.register_buffer(k, torch.as_tensor(v, dtype=torch.float32))
        self._stat_keys = tuple(stats)
        self.action_scale_m = action_scale_m
        self.use_pose = bool(getattr(encoder, "use_pose", True))
        """Whether the pose is an input of the code (``False``: an encoder of RGB and depth alone)."""
        self.eval()

    def train(self, mode: bool = True):  # stays in eval mode
        return super().train(False)

    @property
    def device(self) -> torch.device:
        return getattr(self, self._stat_keys[0]).device  # the buffers move with the weights

    @property
    def stats(self) -> dict[str, torch.Tensor]:
        """The preprocessing statistics (pose mean and std) as tensors on the encoder's device."""
        return {k: getattr(self, k) for k in self._stat_keys}

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Reader-format ``rgb, depth, pose`` (batched) -> (B, 128) code."""
        x = preprocess({k: batch[k].to(self.device) for k in ("rgb", "depth", "pose")}, self.stats)
        return self.encoder(x["rgb"], x["depth"], x["pose"])

    @property
    def has_hole_head(self) -> bool:
        """Whether the encoder was trained with the auxiliary hole loss (and so can estimate the hole)."""
        return self.hole_head is not None

    def hole_xy(self, code: torch.Tensor, tip_xy: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 128) code -> (B, 2) the hole's world (x, y) estimate, m (the trained hole head); :meth:`hole_pose`."""
        return self.hole_pose(code, tip_xy)[..., :2]

    @property
    def has_hole_yaw(self) -> bool:
        """Whether the hole head also estimates the hole's yaw (trained on data where the hole turns)."""
        return self.hole_head is not None and self.hole_head.has_yaw

    def hole_pose(self, code: torch.Tensor, tip_xy: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 128) code -> (B, 3) the hole's world (x, y, yaw) estimate (m, m, rad); yaw 0 from a head without
        one (trained where the hole does not turn). ``tip_xy`` (B, 2): the nominal tip's world (x, y), which a
        :attr:`hole_relative` head's estimate is relative to (required there, ignored by the others).

        Raises:
            ValueError: the encoder has no hole head (trained with ``--hole-weight 0``), or a relative head was
                given no ``tip_xy``.
        """
        self.require_hole_head()
        out = self.hole_head.predict_m(code)
        if self.hole_relative:
            if tip_xy is None:
                raise ValueError("this fusion encoder's hole head learned the hole relative to the peg "
                                 "(--hole-target relative): give tip_xy, the nominal tip's world (x, y)")
            tip = torch.as_tensor(tip_xy).to(dtype=out.dtype, device=out.device)  # (B, 2), or broadcast to it
            out = torch.cat([out[..., :2] + tip, out[..., 2:]], dim=-1)
        return out if out.shape[-1] == 3 else torch.cat([out, torch.zeros_like(out[..., :1])], dim=-1)

    def require_hole_head(self, source: str = "this fusion encoder", needed_by: str = "the hole estimate") -> None:
        """Raise ``ValueError`` (naming ``source``, what needs it and the fix) if there is no hole head."""
        if self.hole_head is None:
            raise ValueError(f"{needed_by} needs a fusion encoder trained with the auxiliary hole loss, but {source} has "
                             "no hole head (robosuite-peg train-fusion --hole-weight 0); train one with --hole-weight 1 "
                             "on a dataset whose hole moves (e.g. --condition uncertain)")


def load_encoder(checkpoint: str | Path, device: str = "auto") -> FrozenEncoder:
    """The frozen encoder of a ``fusion.pt`` (``eval()``, ``requires_grad=False``) on ``device``."""
    ckpt = read_checkpoint(checkpoint)
    model = build_model(ckpt)
    condition, task_kwargs = checkpoint_condition(ckpt)
    head = None
    if ckpt.get("hole_head") is not None:
        n = int(torch.as_tensor(ckpt["hole_head"].get("mean", torch.zeros(2))).numel())
        if n not in (2, 3):
            raise ValueError(f"{checkpoint}: its hole_head predicts {n} values; a HoleHead predicts (x, y) or (x, y, yaw)")
        head = HoleHead([0.0] * n, [1.0] * n)  # the buffers are overwritten by the saved mean and std
        try:
            head.load_state_dict(ckpt["hole_head"])
        except RuntimeError as exc:
            raise ValueError(f"{checkpoint}: its hole_head does not match a HoleHead: {exc}") from exc
    relative = head is not None and ckpt.get("hole_target", "hole") == "relative"
    return FrozenEncoder(model.encoder, ckpt["stats"], ckpt["action_scale_m"], condition, task_kwargs, head,
                         relative).to(resolve_device(device))
