"""What the fused state knows about the hole: the error of the encoder's hole estimate along real approaches.

Run (issue 28's diagnosis of the ``uncertain`` plateau, docs/reliable-learning.md)::

    python benchmarks/hole_estimate_error.py --encoder RUN/fusion/fusion.pt [--condition uncertain] [--episodes 10]

The privileged scripted inserter drives the robot (so every height from the start to the hole bottom is seen) in
the ``fusion_hole`` state env; at each step the estimate the policy sees (the robot's nominal tip reading minus the
3 appended values) is compared with the episode's true hole, and the nominal tip with the true one (the in-hand
error, unreported to the robot). Prints the RMS radial error of the hole estimate per tip-height band, the RMS of
its per-episode mean (what averaging the estimate over an episode would leave: a per-episode *bias* does not
average out), the in-hand error's RMS, and the fraction of steps whose estimate lies inside the capture radius
(half the radial play plus the chamfer: the peg finds the hole without a search only there); then the same for
the offset the state hands the policy (nominal tip minus estimate) against the true one (true tip minus hole):
the hole estimate's error and the in-hand error together, what an aim head (``train-fusion --hole-target aim``)
learns to cancel.
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import json
import time

import numpy as np

from robosuite_peg.policies import ScriptedInserter
from robosuite_peg.rl.demos import _force_reading
from robosuite_peg.rl.states import make_state_env

BANDS_M = ((-1.0, 0.0), (0.0, 0.005), (0.005, 0.02), (0.02, 0.05), (0.05, 1.0))
"""Tip height above the hole entry, m: in the hole, at the entry, the last 20 mm, the approach, far."""


def measure(encoder: str, condition: str, episodes: int, seed: int) -> dict:
    env = make_state_env("fusion_hole", encoder=encoder, device="cpu", condition=condition)
    wrapper = env
    while not hasattr(wrapper, "hole_offset_scale"):
        wrapper = wrapper.env
    task = env.unwrapped.robosuite_env
    rows = []
    t0 = time.perf_counter()
    try:
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed + ep)
            policy = ScriptedInserter()
            true_hole = task.hole_target_pos[:2].copy()
            for _ in range(task.horizon):
                offset = obs[-3:] * wrapper.hole_offset_scale
                nominal = task.base_to_world(np.asarray(task._observables["peg_pose"].obs, dtype=float)[:3])
                hole_est = nominal[:2] - offset[:2]
                rows.append((ep, task.peg_tip_pos[2] - task.hole_entry_pos[2], *(hole_est - true_hole),
                             *(nominal[:2] - task.peg_tip_pos[:2])))
                obs, _, terminated, truncated, _ = env.step(policy(task, _force_reading(task)).astype(np.float32))
                if terminated or truncated:
                    break
        capture = task.clearance / 2.0 + task.chamfer_m
    finally:
        env.close()
    r = np.array(rows)
    height, err, in_hand = r[:, 1], np.hypot(r[:, 2], r[:, 3]), np.hypot(r[:, 4], r[:, 5])
    # The error of the offset the state hands the policy (nominal tip - estimate) from the true one (true tip - hole).
    offset_err = np.hypot(r[:, 4] - r[:, 2], r[:, 5] - r[:, 3])

    def rms(x):
        return float(np.sqrt(np.mean(np.square(x)))) * 1e3

    bands = []
    for lo, hi in BANDS_M:
        m = (height >= lo) & (height < hi)
        if m.any():
            bands.append({"height_mm": [lo * 1e3, hi * 1e3], "steps": int(m.sum()), "rms_mm": round(rms(err[m]), 3),
                          "offset_rms_mm": round(rms(offset_err[m]), 3)})
    means = [np.hypot(*r[r[:, 0] == ep][:, 2:4].mean(axis=0)) for ep in np.unique(r[:, 0])]
    return {"condition": condition, "episodes": episodes, "steps": len(r), "rms_mm": round(rms(err), 3),
            "episode_mean_rms_mm": round(rms(means), 3), "in_hand_rms_mm": round(rms(in_hand), 3),
            "capture_mm": round(capture * 1e3, 3), "inside_capture": round(float(np.mean(err < capture)), 3),
            "offset_rms_mm": round(rms(offset_err), 3),
            "offset_inside_capture": round(float(np.mean(offset_err < capture)), 3),
            "bands": bands, "wall_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--encoder", required=True, help="fusion.pt with a hole head (train-fusion --hole-weight 1)")
    p.add_argument("--condition", default="uncertain")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=5000)
    args = p.parse_args()
    if args.episodes < 1:
        p.error(f"--episodes={args.episodes} must be >= 1")
    res = measure(args.encoder, args.condition, args.episodes, args.seed)
    for b in res["bands"]:
        print(f"tip {b['height_mm'][0]:>7.0f} to {b['height_mm'][1]:>5.0f} mm above the entry: {b['steps']:4d} steps, "
              f"hole estimate RMS {b['rms_mm']:.2f} mm, the state's offset RMS {b['offset_rms_mm']:.2f} mm")
    print(f"all steps: RMS {res['rms_mm']:.2f} mm; per-episode mean RMS {res['episode_mean_rms_mm']:.2f} mm "
          f"(ratio {res['episode_mean_rms_mm'] / res['rms_mm']:.2f}: 1 = a pure per-episode bias); in-hand error RMS "
          f"{res['in_hand_rms_mm']:.2f} mm; estimate inside the {res['capture_mm']:.2f} mm capture radius on "
          f"{100 * res['inside_capture']:.0f} % of steps; the state's tip offset (nominal tip - estimate) from the true "
          f"one (true tip - hole): RMS {res['offset_rms_mm']:.2f} mm, inside the capture radius on "
          f"{100 * res['offset_inside_capture']:.0f} % of steps ({res['wall_s']:.0f} s)")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
