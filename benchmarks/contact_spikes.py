"""Single-substep contact spikes per shape and collider (issue 32): MuJoCo's native CCD against libccd.

Run: ``python benchmarks/contact_spikes.py [--episodes 10 --shapes circle,square,hexagon]``. For each collider
(``nativeccd`` on, MuJoCo's default since 3.2, and off, the task's model: ``robosuite_peg.models.physics.NATIVECCD``)
and each shape, the motions a learned policy makes near the hole, ``--episodes`` each (the same seeded motions
for every shape and collider):

* ``impact``: full speed down onto the hole axis from the start (0.8 mm of lateral jitter);
* ``chatter``: 4 mm over the entry, then bang-bang lateral actions while pushing down;
* ``slide``: pressed on the block top 18-25 mm off the axis, then dragged to the axis at full speed;
* ``drag``: ``tests/test_contacts.py``'s press, drag, lift and insert (``benchmarks/contact_fit.py``).

Prints per motion the per-episode single-substep peak (median / max), the 10 Hz peak (max), the episodes above
100 N, the circle's max over the square's, and the wall time per env step of each collider (a ratio, one run).
"""

# ruff: noqa: I001  (robosuite_peg is imported first on purpose)
from __future__ import annotations

import argparse
import time

import robosuite_peg  # noqa: F401

import numpy as np
import robosuite

import contact_fit
from robosuite_peg.models import physics

MOTIONS = ("impact", "chatter", "slide", "drag")


def _goto(env, xyz, max_a=1.0):
    return env.step(np.clip((np.asarray(xyz) - env.controller.goal_pos) / env.action_scale_m, -max_a, max_a))


def motion(env, name: str, rng: np.random.Generator) -> list[dict]:
    """One episode of ``name`` (after ``env.reset()``); returns the steps' ``info``."""
    entry, infos = env.hole_entry_pos, []
    if name == "impact":
        off = rng.uniform(-0.0008, 0.0008, 2)
        for _ in range(40):
            xy = np.clip((entry[:2] + off - env.controller.goal_pos[:2]) / env.action_scale_m, -1, 1)
            infos.append(env.step(np.array([*xy, -1.0]))[3])
    elif name == "chatter":
        infos += [_goto(env, [entry[0], entry[1], entry[2] + 0.004], 0.3)[3] for _ in range(10)]
        for _ in range(60):
            a = [rng.choice([-1, 1]) * rng.uniform(0.2, 1), rng.choice([-1, 1]) * rng.uniform(0.2, 1), rng.uniform(-1, 0.2)]
            infos.append(env.step(np.array(a))[3])
    elif name == "slide":
        ang, r = rng.uniform(0, 2 * np.pi), rng.uniform(0.018, 0.025)
        p = entry[:2] + r * np.array([np.cos(ang), np.sin(ang)])
        infos += [_goto(env, [p[0], p[1], entry[2] + 0.003], 0.5)[3] for _ in range(12)]
        infos += [_goto(env, [p[0], p[1], entry[2] - 0.01], 0.5)[3] for _ in range(8)]
        infos += [_goto(env, [entry[0], entry[1], entry[2] - 0.02], 1.0)[3] for _ in range(30)]
    else:
        raise ValueError(f"motion={name!r}; valid motions are {list(MOTIONS)}")
    return infos


def run(shape: str, native: bool, episodes: int) -> dict:
    physics.NATIVECCD = native
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", peg_shape=shape, condition="paper", use_camera_obs=False,
                         has_offscreen_renderer=False, sensor_noise=None, seed=0)
    out, steps, t0 = {}, 0, time.perf_counter()
    try:
        for name in MOTIONS:
            rng = np.random.default_rng(1)
            peaks, p10 = [], []
            for k in range(episodes):
                if name == "drag":
                    r = contact_fit.press_drag_insert(env, 0.0008 * (k % 2), angle_rad=0.7 + 1.3 * k)
                    peaks.append(r.peak_force_n)
                    p10.append(r.peak_force_10hz_n)
                    steps += 57
                    continue
                env.reset()
                infos = motion(env, name, rng)
                steps += len(infos)
                peaks.append(max(i["peak_force_n"] for i in infos))
                p10.append(max(i["mean_force_n"] for i in infos))
            out[name] = {"median": float(np.median(peaks)), "max": float(np.max(peaks)), "max_10hz": float(np.max(p10)),
                         "above_100": int(sum(p > 100 for p in peaks))}
    finally:
        env.close()
    out["ms_per_step"] = 1e3 * (time.perf_counter() - t0) / steps
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--shapes", default="circle,square,triangle,hexagon")
    args = p.parse_args()
    shapes = args.shapes.split(",")
    results = {(s, native): run(s, native, args.episodes) for native in (True, False) for s in shapes}
    print(f"per-episode single-substep peak force, N ({args.episodes} episodes per motion; median / max, 10 Hz max, "
          "episodes > 100 N)")
    for native in (True, False):
        print(f"\ncollider: {'native CCD (MuJoCo default)' if native else 'libccd (the task model)'}")
        print("shape     | " + " | ".join(f"{m:^26s}" for m in MOTIONS) + " | ms/step")
        for s in shapes:
            r = results[(s, native)]
            cells = [f"{r[m]['median']:6.1f} / {r[m]['max']:7.1f}, {r[m]['max_10hz']:5.1f}, {r[m]['above_100']:2d}" for m in MOTIONS]
            print(f"{s:9s} | " + " | ".join(cells) + f" | {r['ms_per_step']:.1f}")
        if "circle" in shapes and "square" in shapes:
            ratio = [results[("circle", native)][m]["max"] / results[("square", native)][m]["max"] for m in MOTIONS]
            print("circle max / square max: " + ", ".join(f"{m} {x:.2f}x" for m, x in zip(MOTIONS, ratio, strict=True)))
    for s in shapes:
        print(f"{s}: libccd / native CCD time per step {results[(s, False)]['ms_per_step'] / results[(s, True)]['ms_per_step']:.2f}x")


if __name__ == "__main__":
    main()
