"""robosuite_peg: the visual-tactile peg-in-hole benchmark of Tang et al. (Machines 2025) as a robosuite plugin.

``import robosuite_peg`` registers the ``PegInHoleMultiShape`` task with robosuite, the
``ADMITTANCE`` composite controller, and the Gymnasium ids ``robosuite_peg/PegInHole-v0`` (the paper's
task), ``robosuite_peg/PegInHoleUncertain-v0``, ``robosuite_peg/PegInHoleTight-v0``, ``robosuite_peg/PegInHoleMovingHole-v0``,
``robosuite_peg/PegInHoleTightFit-v0`` and ``robosuite_peg/PegInHoleRandomized-v0``.

This file is the package's face: it only names what a user imports. The set-up that has to come first (GL
backend, logging, robosuite's import notices) is :mod:`robosuite_peg._setup`.
"""

# ruff: noqa: I001  (the set-up first: it picks the GL backend before MuJoCo loads)
from robosuite_peg._setup import GL_BACKEND  # first: picks the GL backend before MuJoCo loads
from robosuite_peg._version import __version__  # pyproject.toml's [project] version
from robosuite_peg import controllers  # registers the ADMITTANCE controller
from robosuite_peg.environments import PegInHoleMultiShape  # registers the task
from robosuite_peg.environments.gym_env import GYM_ID, GYM_IDS, PegInHoleGymEnv, make_gym_env  # registers the ids

__all__ = ["GL_BACKEND", "GYM_ID", "GYM_IDS", "PegInHoleGymEnv", "PegInHoleMultiShape", "__version__", "controllers",
           "make_fusion_env", "make_gym_env"]


def __getattr__(name: str):
    # Lazy: the fusion wrapper imports torch, which plain task users do not need to load.
    if name == "make_fusion_env":
        from robosuite_peg.wrappers import make_fusion_env

        return make_fusion_env
    raise AttributeError(f"module 'robosuite_peg' has no attribute {name!r}")
