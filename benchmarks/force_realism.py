"""Contact forces a real cell would survive: today's controller and arm against the new ones, in one run.

Run: ``python benchmarks/force_realism.py [--episodes 3 --speed-steps 300 --ablation]`` (about 40 s on
2 cores; ``--ablation`` adds a table with one fix removed, or added to today's, at a time: +1.5 min;
``--scripted N`` the scripted inserter at 0.2 mm clearance: ~+10 s per episode and shape).
"Today" is the controller and arm as they were before the contact-force fixes
(``robosuite_peg.controllers.admittance.LEGACY_OVERRIDES`` and robosuite's joint armature); "new" is
the packaged default. Both run the same experiments (``benchmarks/controller_experiments.py``):

* full-speed descent: action z = -1 from 60-100 mm above the block top, 60 mm beside the hole; the
  per-episode peak single-substep force (``info["peak_force_n"]``) and of the 10 Hz step mean;
* push on the block top: from 2 mm above, action z = -1 for 30 steps. Once with the default config
  (force limit 20 N; the set-point box bounds it near 11 N) and once as the sustained 25 N push
  (force limit 25 N and a stiff tool axis, ``PUSH_25N_OVERRIDES``): lateral drift of the tip, and in
  steady contact (steps 10-30) the end-of-step force over the step mean;
* the controller's cost per env step against robosuite's OSC_POSITION (``controller_speed.py``).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from controller_experiments import (
    PUSH_25N_OVERRIDES,
    fast_descent,
    make_push_env,
    top_push,
)
from controller_speed import make, measure

import robosuite_peg  # noqa: F401

CONFIGS = {"today": True, "new": False}
"""Column name -> ``legacy`` flag of ``make_push_env``."""
ABLATIONS = {
    "new": (False, False, {}),
    "new, robosuite armature": (False, True, {}),
    "new, no speed limits": (False, False, {"contact_speed_limit": None, "slow_zone_speed": None}),
    "new, hard limit switch (band 1)": (False, False, {"force_limit_band": 1.0}),
    "new, retreat along the force": (False, False, {"limit_retreat_direction": "force"}),
    "new, lateral K 5x (1000 N/m)": (False, False, {"admittance_stiffness": [1000.0, 1000.0, 200.0]}),
    "today, armature fix only": (True, False, {}),
    "today, speed limits only": (True, True, {"contact_speed_limit": 0.03, "slow_zone_speed": 0.03}),
    "today, retreat along the normal only": (True, True, {"limit_retreat_direction": "normal"}),
}
"""``--ablation`` rows: name -> (legacy controller, legacy armature, controller overrides)."""


def fmt(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.3g}" if abs(x) < 10 else f"{x:.0f}"


def push25_overrides(overrides: dict) -> dict:
    """``PUSH_25N_OVERRIDES`` on top of ``overrides``, keeping the lateral stiffness ``overrides`` sets."""
    stiffness = np.broadcast_to(np.asarray(overrides.get("admittance_stiffness", 200.0), dtype=float), (3,))
    z_only = np.asarray(PUSH_25N_OVERRIDES["admittance_stiffness"], dtype=float)[2]
    return {**overrides, **PUSH_25N_OVERRIDES, "admittance_stiffness": [*stiffness[:2].tolist(), float(z_only)]}


def measure_config(legacy: bool, legacy_armature: bool, overrides: dict, episodes: int) -> dict:
    """The force figures of one controller/arm configuration (see the module docstring)."""
    env = make_push_env("admittance", legacy=legacy, overrides=overrides, legacy_armature=legacy_armature)
    descent = fast_descent(env, episodes=episodes)
    push = top_push(env)
    env.close()
    env = make_push_env("admittance", legacy=legacy, overrides=push25_overrides(overrides),
                        legacy_armature=legacy_armature)
    push25 = top_push(env)
    env.close()
    steady = push.steady()
    return {
        "mass": descent.mass_z_kg,
        "peak_max": float(descent.peak_n.max()),
        "peak_min": float(descent.peak_n.min()),
        "peak10": float(descent.peak_10hz_n.max()),
        "push_drift": float(push.drift_mm[-1]),
        "push_chatter": 100 * push.chatter(),
        "push_end_min": float(push.end_n[steady].min()) if steady.size else float("nan"),
        "push_mean": float(push.mean_n[-10:].mean()),
        "push_peak": float(push.peak_n.max()),
        "p25_drift": float(push25.drift_mm[-1]),
        "p25_chatter": 100 * push25.chatter(),
        "p25_mean": float(push25.mean_n[-10:].mean()),
        "p25_peak": float(push25.peak_n.max()),
    }


ROWS = [
    ("reflected mass along z at the tool (kg)", "-", "mass"),
    ("full-speed descent: peak substep force, worst episode (N)", "<= 100 (ideally <= 50)", "peak_max"),
    ("full-speed descent: peak substep force, best episode (N)", "<= 100 (ideally <= 50)", "peak_min"),
    ("full-speed descent: peak 10 Hz (step-mean) force (N)", "-", "peak10"),
    ("push, default config: lateral drift over 30 steps (mm)", "<= 2", "push_drift"),
    ("push, default config: worst |end/mean - 1| steady (%)", "<= 20", "push_chatter"),
    ("push, default config: lowest end-of-step force steady (N)", "-", "push_end_min"),
    ("push, default config: mean force, last 10 steps (N)", "-", "push_mean"),
    ("push, default config: peak substep force (N)", "-", "push_peak"),
    ("25 N push: lateral drift over 30 steps (mm)", "<= 2", "p25_drift"),
    ("25 N push: worst |end/mean - 1| steady (%)", "<= 20", "p25_chatter"),
    ("25 N push: mean force, last 10 steps (N)", "~25", "p25_mean"),
    ("25 N push: peak substep force (N)", "-", "p25_peak"),
    ("controller cost per step / OSC's", "<= 1.2", "cost"),
    ("controller cost per env step (ms)", "-", "cost_ms"),
]


def scripted_peaks(legacy: bool, episodes: int, clearance: float = 0.0002) -> dict[str, tuple[int, np.ndarray]]:
    """Per shape: successes and per-episode peak substep forces of the scripted inserter (privileged
    state) at ``clearance``, with the slow zone on the block top as the task names it."""
    from robosuite_peg.policies import ScriptedInserter

    env = make_push_env("admittance", legacy=legacy, peg_shape="random", clearance=clearance)
    out = {}
    try:
        for shape in ("circle", "triangle", "square", "hexagon"):
            env.shape_choices = [shape]
            policy, wins, peaks = ScriptedInserter(), 0, []
            for _ in range(episodes):
                obs = env.reset()
                policy.reset()
                env.controller.set_slow_zone(float(env.hole_entry_pos[2]))
                peak, info = 0.0, {}
                for _ in range(env.horizon):
                    obs, _, done, info = env.step(policy(env, obs["ft"]))
                    peak = max(peak, info["peak_force_n"])
                    if info["is_success"] or done:
                        break
                wins += info.get("outcome") == "success"
                peaks.append(peak)
            out[shape] = (wins, np.array(peaks))
    finally:
        env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=3, help="full-speed descents per config")
    parser.add_argument("--speed-steps", type=int, default=300, help="steps per controller for the cost figure")
    parser.add_argument("--ablation", action="store_true", help="also one fix removed (or added) at a time")
    parser.add_argument("--scripted", type=int, default=0, metavar="N",
                        help="also the scripted inserter at 0.2 mm clearance, N episodes per shape (0: skip)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    cols = {name: measure_config(legacy, legacy, {}, args.episodes) for name, legacy in CONFIGS.items()}
    cost = measure({"today": lambda: make("admittance", legacy=True), "new": lambda: make("admittance"),
                    "osc": lambda: make("osc")}, steps=args.speed_steps)
    for name in CONFIGS:
        cols[name]["cost"] = cost[name][0] / cost["osc"][0]
        cols[name]["cost_ms"] = cost[name][0]
    width = max(len(r[0]) for r in ROWS)
    print(f"{'measure':<{width}}  {'target':<22} {'today':>8} {'new':>8}")
    for label, target, key in ROWS:
        print(f"{label:<{width}}  {target:<22} {fmt(cols['today'][key]):>8} {fmt(cols['new'][key]):>8}")
    print(f"({time.perf_counter() - t0:.0f} s; OSC controller cost {cost['osc'][0]:.2f} ms per env step)")
    if args.scripted > 0:
        print(f"\nscripted inserter, 0.2 mm clearance, {args.scripted} episodes per shape: successes, "
              "per-episode peak substep force median / max (N)")
        for name, legacy in CONFIGS.items():
            res = scripted_peaks(legacy, args.scripted)
            print(f"{name:<6} " + "  ".join(f"{shape} {w}/{args.scripted} {np.median(p):.1f}/{p.max():.1f}"
                                             for shape, (w, p) in res.items()), flush=True)
    if args.ablation:
        keys = [("peak_max", "descent peak N"), ("push_drift", "push drift mm"), ("push_chatter", "push chatter %"),
                ("p25_drift", "25N drift mm"), ("p25_chatter", "25N chatter %"), ("p25_mean", "25N mean N")]
        width = max(len(n) for n in ABLATIONS)
        print()
        print(f"{'configuration':<{width}}  " + " ".join(f"{h:>15}" for _, h in keys))
        for name, (legacy, legacy_armature, overrides) in ABLATIONS.items():
            row = measure_config(legacy, legacy_armature, overrides, args.episodes)
            print(f"{name:<{width}}  " + " ".join(f"{fmt(row[k]):>15}" for k, _ in keys), flush=True)


if __name__ == "__main__":
    main()
