"""Steps/s of PegInHoleMultiShape (no camera, RGB-D camera, each condition, robosuite's stock per-substep
code), stock Lift-UR5e, raw mj_step, shape-switch reset.

Run: ``python benchmarks/env_speed.py [--steps 600 --chunk 20]``. All figures come from one run; the
three envs take turns every ``--chunk`` steps so that the shared machine's drifting speed cancels in
the ratios, which are what to compare across machines.
"""

# ruff: noqa: I001  (robosuite_peg is imported first on purpose)
from __future__ import annotations

import argparse
import contextlib
import time

import robosuite_peg  # noqa: F401  (first: it picks the GL backend and llvmpipe threading)

import mujoco
import numpy as np
import robosuite

from stock_code import stock_substep_code


class Stepper:
    """Steps one env with its own seeded random set-point increments and accumulates the wall time
    (``context``: entered around each chunk, e.g. :func:`stock_substep_code`)."""

    def __init__(self, env, context=contextlib.nullcontext):
        self.env = env
        self.context = context
        self.rng = np.random.default_rng(0)
        self.seconds = 0.0
        self.steps = 0
        env.reset()

    def run(self, steps: int) -> None:
        actions = self.rng.uniform(-0.3, 0.3, size=(steps, self.env.action_dim))
        with self.context():
            t = time.perf_counter()
            for a in actions:
                _, _, done, _ = self.env.step(a)
                if done:
                    self.env.reset()
            self.seconds += time.perf_counter() - t
        self.steps += steps

    @property
    def rate(self) -> float:
        return self.steps / self.seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=600, help="steps per env in total")
    parser.add_argument("--chunk", type=int, default=20, help="the envs take turns every this many steps")
    parser.add_argument("--rounds", type=int, default=None, help=argparse.SUPPRESS)  # accepted for old commands
    args = parser.parse_args()
    # Same seed for the task with and without camera: the same starts and actions, the same physics.
    common = dict(robots="UR5e", control_freq=10, horizon=10_000, seed=0)
    task = robosuite.make("PegInHoleMultiShape", use_camera_obs=False, has_offscreen_renderer=False, **common)
    task_cam = robosuite.make("PegInHoleMultiShape", use_camera_obs=True, **common)
    lift = robosuite.make("Lift", use_camera_obs=False, has_offscreen_renderer=False, **common)
    # The envs take turns in short chunks, so a drift of this shared machine's speed (which is large
    # over seconds) hits all three alike and cancels in the ratios.
    # The same task stepping robosuite's stock per-substep code (the same physics bit for bit, same seed):
    # what the task's inner-tick shortcuts buy.
    task_stock = robosuite.make("PegInHoleMultiShape", use_camera_obs=False, has_offscreen_renderer=False, **common)
    steppers = {"task": Stepper(task), "cam": Stepper(task_cam), "lift": Stepper(lift),
                "stock": Stepper(task_stock, stock_substep_code)}
    # The other conditions (moving hole, tight chamfered fits, in-hand error; tight: 4-D action), no camera.
    for condition in ("uncertain", "tight"):
        env = robosuite.make("PegInHoleMultiShape", condition=condition, use_camera_obs=False,
                             has_offscreen_renderer=False, **common)
        steppers[condition] = Stepper(env)
    for _ in range(max(1, args.steps // args.chunk)):
        for s in steppers.values():
            s.run(args.chunk)
    r_task, r_cam, r_lift = (steppers[k].rate for k in ("task", "cam", "lift"))
    m, d = task.sim.model._model, task.sim.data._data
    n = 5000
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    r_mj = n / (time.perf_counter() - t)
    # A reset that switches the peg shape every time (no model rebuild).
    shapes = ["circle", "triangle", "square", "hexagon"]
    times = []
    for i in range(40):
        task.shape_choices = [shapes[i % 4]]
        t = time.perf_counter()
        task.reset()
        times.append(time.perf_counter() - t)
    reset_ms = 1000 * float(np.median(times))
    print(f"task, no camera          : {r_task:8.1f} steps/s")
    print(f"task, 128x128 RGB-D      : {r_cam:8.1f} steps/s")
    print(f"Lift UR5e (stock), same Hz: {r_lift:8.1f} steps/s")
    print(f"raw mj_step of task model: {r_mj:8.0f} steps/s (= {r_mj / 50:.0f} env steps/s at 50 substeps)")
    print(f"ratio task / Lift        : {r_task / r_lift:6.2f}  (target >= 1.0)")
    print(f"ratio task / task with robosuite's stock substep code: {r_task / steppers['stock'].rate:6.2f}")
    print(f"ratio camera / no camera : {r_cam / r_task:6.2f}  (target >= 0.75)")
    print(f"reset switching shape   : {reset_ms:6.1f} ms median (target <= 20 ms)")
    for condition in ("uncertain", "tight"):
        rate = steppers[condition].rate
        print(f"condition {condition:9s}, no camera: {rate:8.1f} steps/s, ratio to paper {rate / r_task:5.2f}")


if __name__ == "__main__":
    main()
