"""Fusion network speed on this machine, from one run.

Run: ``python benchmarks/fusion_speed.py [--batch-size 32]``. Prints:

* encoder latency at batch 1 (what ``FusionObservation`` adds to every env step), ms;
* training samples/s (forward + backward + Adam step of the whole model) at ``--batch-size``;
* the wrapper's overhead per env step as a ratio of the env's own step time with the camera
  (target <= 0.25): the time spent in the wrapper's ``observation`` during the wrapped loops over
  the median raw step; and end to end, the same env instance stepping the same actions without and
  with the wrapper (raw, wrapped, wrapped, raw per round), whose spread on a shared 2-core machine is
  as large as the effect.
An untrained network of the real architecture is used: speed does not depend on the weights.
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import tempfile
import time
from pathlib import Path

import gymnasium
import numpy as np
import torch

from robosuite_peg.fusion import FusionModel, fusion_losses, load_encoder
from robosuite_peg.fusion.preprocess import pose_stats
from robosuite_peg.fusion.train import save_checkpoint
from robosuite_peg.wrappers import FusionObservation
from _timing import Stopwatch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--steps", type=int, default=50, help="env steps per loop (4 loops a round)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads for the wrapper measurement (1, as the RL process runs: on 2 cores a "
                             "second OpenMP thread spins after each call and slows the simulation down)")
    args = parser.parse_args()
    torch.manual_seed(0)
    model = FusionModel()
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "fusion.pt"
        save_checkpoint(ckpt, model, pose_stats(torch.randn(16, 6)), 0.01)
        encoder = load_encoder(ckpt, device="cpu")
    g = torch.Generator().manual_seed(0)
    one = {"rgb": torch.rand(1, 3, 128, 128, generator=g), "depth": torch.rand(1, 1, 128, 128, generator=g) + 0.4,
           "pose": torch.randn(1, 6, generator=g) * 0.05}
    with torch.inference_mode():
        for _ in range(5):
            encoder(one)
        t = time.perf_counter()
        for _ in range(100):
            encoder(one)
        latency_ms = (time.perf_counter() - t) * 10

    b = args.batch_size
    x = {"rgb": torch.rand(b, 3, 128, 128), "depth": torch.rand(b, 1, 128, 128), "pose": torch.randn(b, 6),
         "action": torch.randn(b, 3)}
    targets = {"next_rgb": torch.rand(b, 3, 128, 128), "next_depth": torch.rand(b, 1, 128, 128), "next_pose": torch.randn(b, 6)}
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()

    def train_step():
        loss = fusion_losses(model(x), targets)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    train_step()
    t = time.perf_counter()
    n_iter = 6
    for _ in range(n_iter):
        train_step()
    train_sps = n_iter * b / (time.perf_counter() - t)
    train_threads = torch.get_num_threads()

    torch.set_num_threads(args.threads)
    # One env instance for both (the wrapper sits on the very env the raw loop steps), so the
    # difference is the wrapper alone, not two envs' different physics or GL contexts.
    raw = gymnasium.make("robosuite_peg/PegInHole-v0", obs_mode="dict", horizon=10_000)
    wrapped = FusionObservation(raw, encoder)
    own = Stopwatch()
    wrapped.observation = own.wrap(wrapped.observation)
    ratios, raw_ms, wrapped_ms = [], [], []
    for r in range(args.rounds):
        actions = np.random.default_rng(r).uniform(-0.5, 0.5, size=(args.steps, 3)).astype(np.float32)
        per = {"raw": [], "wrapped": []}
        # raw, wrapped, wrapped, raw: a drift of the machine's speed within the round cancels out.
        for name, env in (("raw", raw), ("wrapped", wrapped), ("wrapped", wrapped), ("raw", raw)):
            env.reset(seed=r)
            t = time.perf_counter()
            for a in actions:
                env.step(a)
            per[name].append((time.perf_counter() - t) / args.steps)
        t_raw, t_wrapped = float(np.mean(per["raw"])), float(np.mean(per["wrapped"]))
        raw_ms.append(1e3 * t_raw)
        wrapped_ms.append(1e3 * t_wrapped)
        ratios.append((t_wrapped - t_raw) / t_raw)
    print(f"encoder latency, batch 1          : {latency_ms:6.2f} ms")
    print(f"training, batch {b:<3d}               : {train_sps:6.1f} samples/s (torch threads: {train_threads})")
    print(f"env step with camera (dict env)   : {np.median(raw_ms):6.2f} ms")
    print(f"env step + FusionObservation      : {np.median(wrapped_ms):6.2f} ms")
    own_ms = 1e3 * own.total / own.calls
    print(f"wrapper's own time per step       : {own_ms:6.2f} ms = {own_ms / np.median(raw_ms):.2f} of an env step "
          f"(target <= 0.25; torch threads: {torch.get_num_threads()})")
    print(f"end-to-end (wrapped - raw) / raw  : {np.median(ratios):6.2f} median of {args.rounds} rounds "
          f"(range {min(ratios):.2f}..{max(ratios):.2f}: the machine's noise is of the same size)")


if __name__ == "__main__":
    main()
