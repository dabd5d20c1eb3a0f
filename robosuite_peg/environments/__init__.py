"""The task (robosuite env) and its Gymnasium boundary."""

from robosuite_peg.environments.peg_in_hole import PegInHoleMultiShape

__all__ = ["PegInHoleMultiShape"]
