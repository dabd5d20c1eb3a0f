"""Per-step cost of the ADMITTANCE controller vs robosuite's OSC_POSITION on the same task, in one run.

Run: ``python benchmarks/controller_speed.py [--steps 600 --chunk 20]``. Prints, per controller, the
time spent inside the arm part controller (``set_goal`` + ``run_controller``, i.e. what the
controller itself costs per 0.1 s policy step of 50 simulation steps) and whole env steps/s, then
the ratios (target: admittance <= 1.2x OSC's controller cost). The two envs take turns every
``--chunk`` steps, because the machine is shared and its speed drifts.
"""

# ruff: noqa: I001  (robosuite_peg is imported first on purpose)
from __future__ import annotations

import argparse
import time

import robosuite_peg  # noqa: F401  (first: it picks the GL backend and holds robosuite's import notices)

import numpy as np
import robosuite
from _timing import Stopwatch
from controller_experiments import legacy_arm
from robosuite.controllers import load_composite_controller_config

from robosuite_peg.controllers import load_admittance_config
from robosuite_peg.controllers.admittance import LEGACY_OVERRIDES


def make(controller: str, legacy: bool = False):
    """The task with ``controller`` (``"admittance"`` or ``"osc"``); ``legacy``: the admittance controller
    and arm as before the contact-force fixes (``controller_experiments.make_push_env``)."""
    kwargs = dict(robots="UR5e", use_camera_obs=False, has_offscreen_renderer=False, sensor_noise=None,
                  peg_shape="square", seed=0, horizon=10_000)
    if controller == "osc":
        config = load_composite_controller_config(controller="BASIC", robot="UR5e")
        # Stock gains, delta input; the step size matched to the task action (10 mm at full action).
        config["body_parts"]["right"].update(type="OSC_POSITION", output_max=0.01, output_min=-0.01)
        kwargs["controller_configs"] = config
    elif legacy:
        kwargs["controller_configs"] = load_admittance_config(**LEGACY_OVERRIDES)
    with legacy_arm(legacy):
        return robosuite.make("PegInHoleMultiShape", **kwargs)


class Timed(Stopwatch):
    """Times a part controller's set_goal/run_controller."""

    def attach(self, ctrl) -> None:
        for name in ("set_goal", "run_controller"):
            setattr(ctrl, name, self.wrap(getattr(ctrl, name)))


class Runner:
    """One env stepping seeded random set-point increments, with its controller timed."""

    def __init__(self, env):
        self.env, self.timer = env, Timed()
        self.rng = np.random.default_rng(0)
        self.wall = 0.0
        self.steps = 0
        env.reset()  # robosuite builds new part controllers at reset: attach the timer after it
        self.timer.attach(env.robots[0].part_controllers["right"])

    def run(self, steps: int) -> None:
        actions = self.rng.uniform(-0.5, 0.5, size=(steps, 3))
        t = time.perf_counter()
        for a in actions:
            self.env.step(a)
        self.wall += time.perf_counter() - t
        self.steps += steps


def measure(controllers: dict, steps: int = 600, chunk: int = 20) -> dict:
    """Controller cost (ms per env step) and env steps/s per name in ``controllers`` (name -> env
    factory), the envs taking turns every ``chunk`` steps."""
    runners = {name: Runner(factory()) for name, factory in controllers.items()}
    # Short alternating chunks: the shared machine's speed drifts over seconds, and this way the
    # drift hits both controllers alike instead of deciding the ratio.
    for _ in range(max(1, steps // chunk)):
        for r in runners.values():
            r.run(chunk)
    out = {name: (1e3 * r.timer.total / r.steps, r.steps / r.wall) for name, r in runners.items()}
    for r in runners.values():
        r.env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=600, help="steps per controller in total")
    parser.add_argument("--chunk", type=int, default=20, help="the two envs take turns every this many steps")
    parser.add_argument("--rounds", type=int, default=None, help=argparse.SUPPRESS)  # accepted for old commands
    args = parser.parse_args()
    med = measure({c: (lambda c=c: make(c)) for c in ("admittance", "osc")}, args.steps, args.chunk)
    for c, (ms, sps) in med.items():
        print(f"{c:<11}: controller {ms:6.2f} ms per env step ({ms * 20:5.1f} us per sim step), env {sps:6.1f} steps/s")
    ratio = med["admittance"][0] / med["osc"][0]
    print(f"ratio controller cost admittance / OSC : {ratio:5.2f}  (target <= 1.2)")
    print(f"ratio env steps/s admittance / OSC     : {med['admittance'][1] / med['osc'][1]:5.2f}")


if __name__ == "__main__":
    main()
