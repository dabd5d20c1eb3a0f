"""Per-step cost of the ADMITTANCE controller vs robosuite's OSC_POSITION on the same task, in one run.

Run: ``python benchmarks/controller_speed.py [--steps 200 --rounds 3]``. Prints, per controller, the
time spent inside the arm part controller (``set_goal`` + ``run_controller``, i.e. what the
controller itself costs per 0.1 s policy step of 50 simulation steps) and whole env steps/s, then
the ratios (target: admittance <= 1.2x OSC's controller cost). Rounds are interleaved and the median
reported, because the machine is shared and its speed drifts.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import robosuite
from _timing import Stopwatch
from robosuite.controllers import load_composite_controller_config

import robosuite_peg  # noqa: F401


def make(controller: str):
    kwargs = dict(robots="UR5e", use_camera_obs=False, has_offscreen_renderer=False, sensor_noise=None,
                  peg_shape="square", seed=0, horizon=10_000)
    if controller == "osc":
        config = load_composite_controller_config(controller="BASIC", robot="UR5e")
        # Stock gains, delta input; the step size matched to the task action (10 mm at full action).
        config["body_parts"]["right"].update(type="OSC_POSITION", output_max=0.01, output_min=-0.01)
        kwargs["controller_configs"] = config
    return robosuite.make("PegInHoleMultiShape", **kwargs)


class Timed(Stopwatch):
    """Times a part controller's set_goal/run_controller."""

    def attach(self, ctrl) -> None:
        for name in ("set_goal", "run_controller"):
            setattr(ctrl, name, self.wrap(getattr(ctrl, name)))


def measure(env, timer: Timed, steps: int, seed: int) -> tuple[float, float]:
    """(controller ms per env step, env steps/s) over ``steps`` random set-point increments."""
    env.reset()  # robosuite builds new part controllers at reset: attach the timer after it
    timer.attach(env.robots[0].part_controllers["right"])
    actions = np.random.default_rng(seed).uniform(-0.5, 0.5, size=(steps, 3))
    timer.total = 0.0
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    wall = time.perf_counter() - t
    return 1e3 * timer.total / steps, steps / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    envs = {c: make(c) for c in ("admittance", "osc")}
    timers = {c: Timed() for c in envs}
    ctrl_ms = {c: [] for c in envs}
    rate = {c: [] for c in envs}
    for r in range(args.rounds):
        for c, env in envs.items():
            ms, sps = measure(env, timers[c], args.steps, seed=r)
            ctrl_ms[c].append(ms)
            rate[c].append(sps)
    med = {c: (float(np.median(ctrl_ms[c])), float(np.median(rate[c]))) for c in envs}
    for c, (ms, sps) in med.items():
        print(f"{c:<11}: controller {ms:6.2f} ms per env step ({ms * 20:5.1f} us per sim step), env {sps:6.1f} steps/s")
    ratio = med["admittance"][0] / med["osc"][0]
    print(f"ratio controller cost admittance / OSC : {ratio:5.2f}  (target <= 1.2)")
    print(f"ratio env steps/s admittance / OSC     : {med['admittance'][1] / med['osc'][1]:5.2f}")


if __name__ == "__main__":
    main()
