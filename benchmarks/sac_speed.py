"""SAC training speed per policy state on this machine, from one run.

Run: ``python benchmarks/sac_speed.py [--steps 1500]``. For each state (``privileged``, ``pose_ft``,
``fusion`` with an untrained encoder of the real architecture) it trains SB3 SAC for ``--steps`` steps
after 200 random ones, one torch thread, and prints steps/s, the share of time in ``env.step``, and the
ratio of the fused state's training speed to the privileged state's: what the camera and encoder cost
a training run. The states take turns in chunks of ``--steps / 3`` so that the machine's drift cancels.
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import tempfile
import time
from pathlib import Path

import torch
from stable_baselines3 import SAC

from robosuite_peg.fusion import FusionModel
from robosuite_peg.fusion.model import ArchConfig
from robosuite_peg.fusion.preprocess import pose_stats
from robosuite_peg.fusion.train import save_checkpoint
from robosuite_peg.rl import SACConfig
from robosuite_peg.rl.train import make_vec_env

from _timing import Stopwatch

STATES = ("privileged", "pose_ft", "fusion")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    chunk = max(args.steps // 3, 1)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "fusion.pt"
        save_checkpoint(ckpt, FusionModel(ArchConfig()), pose_stats(torch.randn(16, 6)), 0.01)
        models, watches, wall = {}, {}, dict.fromkeys(STATES, 0.0)
        for state in STATES:
            cfg = SACConfig(state=state, total_steps=10**6, learning_starts=200, seed=0)
            env = make_vec_env(cfg, str(ckpt) if state == "fusion" else None)
            sw = Stopwatch()
            env.step_wait = sw.wrap(env.step_wait)
            models[state] = SAC("MlpPolicy", env, learning_starts=200, batch_size=256, gamma=0.98, seed=0, device="cpu")
            models[state].learn(200, reset_num_timesteps=True)  # random warm-up, not timed
            watches[state] = sw
            sw.reset()
        done = dict.fromkeys(STATES, 0)
        while min(done.values()) < args.steps:
            for state in STATES:
                t = time.perf_counter()
                models[state].learn(chunk, reset_num_timesteps=False)
                wall[state] += time.perf_counter() - t
                done[state] += chunk
        print(f"SAC speed, one torch thread, {done['fusion']} timed steps per state (after 200 random steps)")
        rate = {}
        for state in STATES:
            rate[state] = done[state] / wall[state]
            share = watches[state].total / wall[state]
            print(f"  {state:10s}: {rate[state]:6.1f} steps/s (1 gradient step each), env.step {100 * share:4.1f} % of the time")
        print(f"  fused / privileged training speed: {rate['fusion'] / rate['privileged']:.2f}")
        for m in models.values():
            m.env.close()


if __name__ == "__main__":
    main()
