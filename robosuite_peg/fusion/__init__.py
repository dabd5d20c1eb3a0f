"""Visual-tactile fusion network (paper Section 2.2): preprocessing, model, losses, training, frozen encoder.

Serving (:mod:`.checkpoint`: checkpoints, the frozen encoder) never imports the trainer (:mod:`.train`):
``TrainConfig`` and ``train_fusion`` are imported from it on first use only.
"""

from robosuite_peg.fusion.checkpoint import (
    FrozenEncoder,
    check_condition,
    checkpoint_condition,
    load_encoder,
    read_checkpoint,
)
from robosuite_peg.fusion.model import ArchConfig, FusionEncoder, FusionModel, endpoint_error, fusion_losses
from robosuite_peg.fusion.preprocess import PREPROCESS_VERSION, preprocess, scale_ft

_TRAINER_NAMES = ("TrainConfig", "refit_hole_head", "train_fusion")


def __getattr__(name: str):
    if name in _TRAINER_NAMES:  # the trainer, imported when asked for (serving code does not load it)
        from robosuite_peg.fusion import train

        return getattr(train, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "PREPROCESS_VERSION", "ArchConfig", "FrozenEncoder", "FusionEncoder", "FusionModel", "TrainConfig",
    "check_condition", "checkpoint_condition", "endpoint_error", "fusion_losses", "load_encoder", "preprocess",
    "read_checkpoint", "refit_hole_head", "scale_ft", "train_fusion",
]
