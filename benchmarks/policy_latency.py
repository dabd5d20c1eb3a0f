"""Latency of an exported policy (ONNX, onnxruntime, CPU) against the same policy in torch, batch 1.

Run: ``python benchmarks/policy_latency.py --policy RUN [--n 500] [--threads 1]``. Exports ``RUN`` (a train-sac
run; any weights: the latency does not depend on them) to a temporary ONNX file and times, on the same recorded
raw observations of the task (RGB, depth, pose reading, F/T): the ONNX graph through onnxruntime, and the torch
path the evaluator takes (the state env's wrapper code on the dict observation, then SB3's ``predict``). Prints
p50 / p99 / max in ms for each, their ratio, and the share of the 100 ms control period (10 Hz) the ONNX p99 takes.
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from robosuite_peg.rl.evaluate import SACAgent
from robosuite_peg.rl.policy_export import OnnxPolicy, _as_dict, export_policy

CONTROL_PERIOD_MS = 100.0


def _percentiles(times_s: list[float]) -> dict:
    ms = np.asarray(times_s) * 1000.0
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--policy", type=Path, required=True)
    p.add_argument("--n", type=int, default=500, help="timed calls per path")
    p.add_argument("--threads", type=int, default=1, help="onnxruntime and torch threads")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    agent = SACAgent(args.policy, device="cpu")
    env = agent.make_env(peg_shape=agent.shape, condition=agent.condition, **agent.task_kwargs)
    raw = env.env
    rng = np.random.default_rng(0)
    frames = [raw.reset(seed=0)[0]]
    for _ in range(49):
        frames.append(raw.step(rng.uniform(-1, 1, size=raw.action_space.shape))[0])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "policy.onnx"
        export_policy(args.policy, path)
        onnx_policy = OnnxPolicy(path, threads=args.threads)
        timings = {"onnx": [], "torch": []}
        for i in range(args.n + 20):  # 20 warm-up calls each
            obs = frames[i % len(frames)]
            t = time.perf_counter()
            onnx_policy(_as_dict(obs))
            t_onnx = time.perf_counter() - t
            t = time.perf_counter()
            agent.model.predict(env.observation(obs), deterministic=True)
            t_torch = time.perf_counter() - t
            if i >= 20:
                timings["onnx"].append(t_onnx)
                timings["torch"].append(t_torch)
    env.close()
    stats = {k: _percentiles(v) for k, v in timings.items()}
    print(f"policy {args.policy} (state {agent.state}), batch 1, {args.n} calls, {args.threads} thread(s)")
    for k, s in stats.items():
        print(f"  {k:5s}: p50 {s['p50']:.2f} ms  p99 {s['p99']:.2f} ms  max {s['max']:.2f} ms")
    print(f"  onnx / torch p50: {stats['onnx']['p50'] / stats['torch']['p50']:.2f}; onnx p99 is "
          f"{100 * stats['onnx']['p99'] / CONTROL_PERIOD_MS:.1f} % of the {CONTROL_PERIOD_MS:.0f} ms control period")


if __name__ == "__main__":
    main()
