"""Gymnasium wrappers (layer 3): the frozen fusion encoder as an observation wrapper."""

from robosuite_peg.wrappers.fusion import STATE_DIM, FusionObservation, make_fusion_env

__all__ = ["STATE_DIM", "FusionObservation", "make_fusion_env"]
