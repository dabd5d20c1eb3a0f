"""Steps/s of PegInHoleMultiShape (no camera, RGB-D camera), stock Lift-UR5e, raw mj_step, shape-switch reset.

Run: ``python benchmarks/env_speed.py [--steps 200]``. All figures come from one run; ratios are
what to compare across machines (they are shared and noisy).
"""

# ruff: noqa: I001  (robosuite_peg is imported first on purpose)
from __future__ import annotations

import argparse
import time

import robosuite_peg  # noqa: F401  (first: it picks the GL backend and llvmpipe threading)

import mujoco
import numpy as np
import robosuite


def steps_per_s(env, steps: int) -> float:
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, size=(steps, env.action_dim))
    t = time.perf_counter()
    for a in actions:
        _, _, done, _ = env.step(a)
        if done:
            env.reset()
    return steps / (time.perf_counter() - t)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the median of each is reported")
    args = parser.parse_args()
    common = dict(robots="UR5e", control_freq=10, horizon=10_000)
    task = robosuite.make("PegInHoleMultiShape", use_camera_obs=False, has_offscreen_renderer=False, **common)
    task_cam = robosuite.make("PegInHoleMultiShape", use_camera_obs=True, **common)
    lift = robosuite.make("Lift", use_camera_obs=False, has_offscreen_renderer=False, **common)
    # Interleaved rounds, median of each: the machine is shared and its speed drifts within a run.
    rates = {"task": [], "cam": [], "lift": []}
    for _ in range(args.rounds):
        rates["task"].append(steps_per_s(task, args.steps))
        rates["cam"].append(steps_per_s(task_cam, args.steps // 2))
        rates["lift"].append(steps_per_s(lift, args.steps))
    r_task, r_cam, r_lift = (float(np.median(rates[k])) for k in ("task", "cam", "lift"))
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
    print(f"ratio camera / no camera : {r_cam / r_task:6.2f}  (target >= 0.75)")
    print(f"reset switching shape   : {reset_ms:6.1f} ms median (target <= 20 ms)")


if __name__ == "__main__":
    main()
