"""What ``import robosuite_peg`` does before the package's names exist, kept out of its face.

Run once, first, by ``robosuite_peg/__init__.py`` (every ``robosuite_peg.*`` import runs that file first, so
no module of the package needs to import the root for these side effects):

1. the headless OpenGL backend is chosen before MuJoCo or robosuite is imported (:mod:`robosuite_peg._gl`;
   the choice is :data:`GL_BACKEND`, ``robosuite_peg.GL_BACKEND``);
2. the package's logger gets a ``NullHandler`` (a library logs to no handler of its own; the application,
   or ``robosuite-peg --log-level``, decides);
3. robosuite is imported with its five import-time notices held back (:mod:`robosuite_peg.logging_utils`
   says why and how to see them: ``ROBOSUITE_PEG_ROBOSUITE_NOTICES=1``).

The registrations (the ``ADMITTANCE`` controller, the ``PegInHoleMultiShape`` task, the Gymnasium ids) are
the imports of ``robosuite_peg.controllers`` and ``robosuite_peg.environments`` that the root makes.
"""

from __future__ import annotations

import logging

from robosuite_peg import _gl
from robosuite_peg.logging_utils import hold_robosuite_notices

GL_BACKEND: str | None = _gl.select_backend()
"""The ``MUJOCO_GL`` backend in use (``"egl"``, ``"osmesa"``, ...), or ``None`` when none works here."""

logging.getLogger("robosuite_peg").addHandler(logging.NullHandler())

with hold_robosuite_notices():
    import robosuite  # noqa: E402, F401
