"""robosuite_peg: the visual-tactile peg-in-hole benchmark of Tang et al. (Machines 2025) as a robosuite plugin.

``import robosuite_peg`` registers the ``PegInHoleMultiShape`` task with robosuite, the
``ADMITTANCE`` composite controller, and the Gymnasium ids ``robosuite_peg/PegInHole-v0`` (the paper's
task), ``robosuite_peg/PegInHoleUncertain-v0``, ``robosuite_peg/PegInHoleTight-v0``, ``robosuite_peg/PegInHoleMovingHole-v0``
and ``robosuite_peg/PegInHoleTightFit-v0``.
"""

import logging

from robosuite_peg import _gl
from robosuite_peg._version import __version__  # pyproject.toml's [project] version
from robosuite_peg.logging_utils import hold_robosuite_notices

GL_BACKEND = _gl.select_backend()

# A library logs to no handler of its own; the application (or robosuite-peg's --log-level) decides.
logging.getLogger(__name__).addHandler(logging.NullHandler())

# robosuite's five import-time notices (macro file, robosuite_models, mink) are held back; see
# robosuite_peg.logging_utils for why and how to see them (ROBOSUITE_PEG_ROBOSUITE_NOTICES=1).
with hold_robosuite_notices():
    from robosuite_peg import controllers  # noqa: E402  (registers the controller; imports robosuite)
from robosuite_peg.environments import PegInHoleMultiShape  # noqa: E402  (registers the task)
from robosuite_peg.environments.gym_env import GYM_ID, GYM_IDS, PegInHoleGymEnv, make_gym_env  # noqa: E402

__all__ = ["GL_BACKEND", "GYM_ID", "GYM_IDS", "PegInHoleGymEnv", "PegInHoleMultiShape", "__version__", "controllers",
           "make_fusion_env", "make_gym_env"]


def __getattr__(name: str):
    # Lazy: the fusion wrapper imports torch, which plain task users do not need to load.
    if name == "make_fusion_env":
        from robosuite_peg.wrappers import make_fusion_env

        return make_fusion_env
    raise AttributeError(f"module 'robosuite_peg' has no attribute {name!r}")
