"""robosuite_peg: the visual-tactile peg-in-hole benchmark of Tang et al. (Machines 2025) as a robosuite plugin.

``import robosuite_peg`` registers the ``PegInHoleMultiShape`` task with robosuite, the
``ADMITTANCE`` composite controller, and the Gymnasium ids ``robosuite_peg/PegInHole-v0`` (the paper's
task), ``robosuite_peg/PegInHoleUncertain-v0`` and ``robosuite_peg/PegInHoleTight-v0``.
"""

from robosuite_peg import _gl

GL_BACKEND = _gl.select_backend()

from robosuite_peg import controllers  # noqa: E402  (registers the controller)
from robosuite_peg.environments import PegInHoleMultiShape  # noqa: E402  (registers the task)
from robosuite_peg.environments.gym_env import GYM_ID, GYM_IDS, PegInHoleGymEnv, make_gym_env  # noqa: E402

__version__ = "0.1.0"

__all__ = ["GL_BACKEND", "GYM_ID", "GYM_IDS", "PegInHoleGymEnv", "PegInHoleMultiShape", "controllers", "make_fusion_env", "make_gym_env"]


def __getattr__(name: str):
    # Lazy: the fusion wrapper imports torch, which plain task users do not need to load.
    if name == "make_fusion_env":
        from robosuite_peg.wrappers import make_fusion_env

        return make_fusion_env
    raise AttributeError(f"module 'robosuite_peg' has no attribute {name!r}")
