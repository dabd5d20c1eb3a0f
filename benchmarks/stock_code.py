"""The task on robosuite's and numpy's stock per-substep code: the reference of the fast path.

Shared by ``benchmarks/env_speed.py``, ``benchmarks/sac_speed.py`` (their "stock" / "old" path) and the
bit-exact tests in ``tests/test_env.py``; not part of the installed package (a run never needs it).
Import it as the benchmarks import ``_timing``: from a script in ``benchmarks/`` (its folder is on
``sys.path``), or with ``benchmarks/`` put on ``sys.path``.
"""

from __future__ import annotations

import contextlib

import numpy as np


@contextlib.contextmanager
def stock_substep_code():
    """Run robosuite's and numpy's stock per-substep code in place of the task's shortcuts, inside the block.

    The shortcuts (:mod:`robosuite_peg.environments.fast_path` behind ``PegInHoleMultiShape._pre_action``
    between policy steps and ``_tick_observables``, the controller's sliced gravity compensation,
    ``minimum/maximum`` torque clip, float orientation error and ``sqrt(v.dot(v))`` norms) step the same
    physics bit for bit (``tests/test_env.py::test_inner_tick_equals_stock``); the task steps 1.31x faster
    with them (``benchmarks/env_speed.py``). This is the reference for that test and the old path of
    ``benchmarks/sac_speed.py``. It patches classes and modules, so it applies to every env of the process
    while the block runs.
    """
    from robosuite.controllers.parts.controller import Controller
    from robosuite.environments.base import MujocoEnv
    from robosuite.environments.robot_env import RobotEnv
    from robosuite.utils import control_utils

    from robosuite_peg.controllers import admittance, admittance_law
    from robosuite_peg.environments import peg_in_hole

    def numpy_norm(v):
        return float(np.linalg.norm(v))

    task = peg_in_hole.PegInHoleMultiShape
    patches = [
        (task, "_pre_action", RobotEnv._pre_action),
        (task, "_tick_observables", MujocoEnv._update_observables),
        (admittance.AdmittanceController, "torque_compensation", Controller.torque_compensation),
        (admittance.AdmittanceController, "clip_torques", Controller.clip_torques),
        (admittance, "orientation_error", control_utils.orientation_error),
        (admittance, "_norm", numpy_norm),
        (admittance_law, "_norm", numpy_norm),  # the per-tick law math (speed cap, force limit, admittance)
        # The task's per-substep F/T bookkeeping (``PegInHoleMultiShape._update_observables``) reads ``_norm``.
        (peg_in_hole, "_norm", numpy_norm),
    ]
    saved = [(owner, name, owner.__dict__[name]) for owner, name, _ in patches]
    try:
        for owner, name, value in patches:
            setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)
