"""Contact self-tests at tight fits and the privileged scripted inserter per shape and clearance.

Run: ``python benchmarks/fit_checks.py [--episodes 20 --clearances 2,0.5,0.2,0.1]``. Prints, per clearance
(mm), the press sink (mm per 20 N on the block top), the aligned insertion (depth, 10 Hz / single-substep
peak force) and the blocked one (offset by clearance / 2 + chamfer + 1 mm), then the scripted inserter
under the ``uncertain`` condition (moving hole, in-hand error, 1 mm chamfer) at that clearance: success
rate and median / max per-episode peak force per shape. The same functions are asserted in
``tests/test_uncertainty.py``.
"""

# ruff: noqa: I001  (robosuite_peg is imported first on purpose)
from __future__ import annotations

import argparse

import robosuite_peg  # noqa: F401

import numpy as np
import robosuite

import contact_fit as fit_checks  # benchmarks/contact_fit.py, beside this script
from robosuite_peg.policies import ScriptedInserter

SHAPES = ("circle", "triangle", "square", "hexagon")


def scripted(condition: str, clearance: float, shape: str, episodes: int, seed: int) -> tuple[float, float, float]:
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", condition=condition, peg_shape=shape, clearance=clearance,
                         use_camera_obs=False, has_offscreen_renderer=False, seed=seed)
    policy = ScriptedInserter()
    wins, peaks = 0, []
    for _ in range(episodes):
        obs = env.reset()
        policy.reset()
        peak, info = 0.0, {}
        for _ in range(200):
            obs, _, done, info = env.step(policy(env, obs["ft"]))
            peak = max(peak, info["peak_force_n"])
            if info["is_success"] or done:
                break
        wins += bool(info["is_success"])
        peaks.append(peak)
    env.close()
    return wins / episodes, float(np.median(peaks)), float(np.max(peaks))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=20, help="scripted episodes per shape and clearance")
    parser.add_argument("--clearances", default="2,0.5,0.2,0.1", help="comma-separated clearances, mm")
    parser.add_argument("--chamfer", type=float, default=1.0, help="chamfer of the fit checks, mm")
    parser.add_argument("--condition", default="uncertain", help="condition of the scripted runs")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    chamfer = args.chamfer / 1000.0
    print("clearance | press sink per 20 N | aligned: depth, 10 Hz peak, substep peak | blocked depth")
    clearances = [float(c) / 1000.0 for c in args.clearances.split(",")]
    for clr in clearances:
        env = fit_checks.make_fit_env(clr, chamfer)
        press = fit_checks.press_block_top(env)
        ok = fit_checks.insert_from(env, 0.0)
        blocked = fit_checks.insert_from(env, clr / 2 + chamfer + 0.001)
        env.close()
        print(f"{clr * 1e3:4.1f} mm  | {press.sink_mm_per_20n:.3f} mm ({press.force_n:.1f} N press) | "
              f"{ok.depth_mm:5.1f} mm, {ok.peak_force_10hz_n:5.2f} N, {ok.peak_force_n:6.1f} N | {blocked.depth_mm:5.2f} mm")
    print(f"\nscripted inserter, condition {args.condition!r} at each clearance, {args.episodes} episodes per shape")
    print("clearance | " + " | ".join(f"{s}: success, peak median / max" for s in SHAPES))
    for clr in clearances:
        cells = []
        for shape in SHAPES:
            rate, med, top = scripted(args.condition, clr, shape, args.episodes, args.seed)
            cells.append(f"{100 * rate:3.0f} %, {med:5.1f} / {top:5.1f} N")
        print(f"{clr * 1e3:4.1f} mm  | " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
