"""Visual-tactile fusion network (paper Section 2.2): preprocessing, model, losses, training, frozen encoder."""

from robosuite_peg.fusion.model import ArchConfig, FusionEncoder, FusionModel, endpoint_error, fusion_losses
from robosuite_peg.fusion.preprocess import PREPROCESS_VERSION, preprocess, scale_ft
from robosuite_peg.fusion.train import (
    FrozenEncoder,
    TrainConfig,
    check_condition,
    checkpoint_condition,
    load_encoder,
    read_checkpoint,
    train_fusion,
)

__all__ = [
    "PREPROCESS_VERSION", "ArchConfig", "FrozenEncoder", "FusionEncoder", "FusionModel", "TrainConfig",
    "check_condition", "checkpoint_condition", "endpoint_error", "fusion_losses", "load_encoder", "preprocess",
    "read_checkpoint", "scale_ft", "train_fusion",
]
