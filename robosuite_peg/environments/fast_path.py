"""The per-substep fast path of :class:`~robosuite_peg.environments.peg_in_hole.PegInHoleMultiShape`.

Why it exists: a policy step (10 Hz) runs 50 MuJoCo substeps (500 Hz), and on 49 of them robosuite's
stock code does bookkeeping whose result cannot change between policy steps (the action dimension, the
actuators' control ranges, observables that only advance their timers), and in Python it is a large
share of a step's time: with these shortcuts and the controller's (``robosuite_peg.controllers.admittance``)
the task steps 1.31x faster (``benchmarks/env_speed.py``). The shortcuts skip that bookkeeping and nothing
else: the same floats are computed in the same order, so the task steps the same physics *bit for bit* as
the stock code, and falls back to it whenever their assumptions (one stock fixed-base robot, robosuite's
own ``Observable`` class) do not hold.

The reference is ``stock_substep_code`` in ``benchmarks/stock_code.py``, which puts robosuite's and numpy's
stock code back in place; ``tests/test_env.py::test_inner_tick_equals_stock`` and
``test_observable_fast_path_equals_stock_with_modified_observables`` compare the two, and anything changed
here must keep them passing.
"""

from __future__ import annotations

import numpy as np
from robosuite.utils.observables import Observable


def inner_tick_plan(env):
    """What :func:`inner_tick` needs on the substeps between policy steps, or ``None`` (stock path).

    robosuite's ``RobotEnv._pre_action`` + ``FixedBaseRobot.control`` recompute the action dimension
    three times (each a concatenation over the controller's parts), look the actuators' control
    ranges up and update the controllers' origins twice per MuJoCo step; here the ranges are read
    once per policy step. Only one stock fixed-base robot qualifies; anything else keeps robosuite's code.
    """
    from robosuite.robots.fixed_base_robot import FixedBaseRobot

    robot = env.robots[0]
    # A subclassed ``control`` may do more than this shortcut reproduces: keep the stock path for it.
    if len(env.robots) != 1 or type(robot).control is not FixedBaseRobot.control:
        return None
    ctrlrange = env.sim.model.actuator_ctrlrange
    ranges = {part: (idx, ctrlrange[idx, 0], ctrlrange[idx, 1])
              for part, idx in robot._ref_actuators_indexes_dict.items()}
    return robot.composite_controller, robot._enabled_parts, ranges


def inner_tick(env) -> bool:
    """One substep's control between policy steps through the plan of the last policy step (see
    :func:`inner_tick_plan`); ``False`` (nothing done) when there is no plan, so the caller runs robosuite's.

    The same as ``FixedBaseRobot.control(action, policy_step=False)`` for the one arm (its set-point is only
    touched on a policy step), without the per-substep overhead. The stock path's first
    ``composite_controller.update_state()`` is dropped: ``run_controller`` repeats it before anything reads it.
    """
    plan = getattr(env, "_inner_tick", None)
    if plan is None:
        return False
    composite, enabled, ranges = plan
    ctrl = env.sim.data.ctrl
    for part, applied in composite.run_controller(enabled).items():
        idx, low, high = ranges[part]
        ctrl[idx] = np.minimum(np.maximum(applied, low), high)  # np.clip's values, without its dispatch
    return True


def tick_observables(env, force=False):
    """robosuite's ``MujocoEnv._update_observables`` (``Observable.update`` for each observable), with the
    substeps on which an observable neither samples nor restarts its period done inline.

    Each observable samples once per control period (at its last substep); on the other 49 substeps
    ``Observable.update`` only adds the timestep to its timer, and a Python call for each of ~13
    observables per MuJoCo step cost more than the F/T estimate. Here that case is the same addition
    (same float, same attribute) without the call; every other case, and any observable of another
    class, runs robosuite's ``update``. Bit for bit the stock path (``tests/test_env.py``).
    """
    dt, cache = env.model_timestep, env._obs_cache
    for observable in env._observables.values():
        # ``type(...) is Observable``: a subclass may override ``update``, so it always gets the call.
        if type(observable) is Observable and not force:
            if not observable._enabled:
                continue
            t = observable._time_since_last_sample + dt
            # The case in which ``Observable.update`` only stores ``t``: already sampled in this period and
            # the period not over (robosuite's own test, negated as written, so any float behaves the same).
            if observable._sampled and not t >= observable._sampling_timestep:
                observable._time_since_last_sample = t
                continue
        observable.update(timestep=dt, obs_cache=cache, force=force)

