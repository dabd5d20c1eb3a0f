"""Main job on a small default: the scripted inserter on all four shapes, a summary table and a PNG strip.

Run: ``python examples/scripted_demo.py --episodes 3 --out outputs/demo``
"""

# ruff: noqa: I001  (robosuite_peg is imported first on purpose)
from __future__ import annotations

import argparse
import json
from pathlib import Path

import robosuite_peg  # noqa: F401  (first: registers the task, picks the GL backend, holds robosuite's import notices)

import imageio.v2 as imageio
import numpy as np
import robosuite

from robosuite_peg.environments.observations import upright_images
from robosuite_peg.policies import ScriptedInserter

SHAPES = ("circle", "triangle", "square", "hexagon")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=3, help="episodes per shape (>= 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    policy = ScriptedInserter()
    rows = []
    for i, shape in enumerate(SHAPES):
        env = robosuite.make("PegInHoleMultiShape", robots="UR5e", peg_shape=shape, seed=args.seed + i)
        for ep in range(args.episodes):
            obs = env.reset()
            policy.reset()
            # The images upright whatever robosuite's IMAGE_CONVENTION ("opengl", its default, is upside down).
            up = upright_images(obs, env.image_convention)
            frames = [up["workspace_image"]]
            first_depth = up["workspace_depth"][..., 0]
            total = 0.0
            for _ in range(env.horizon):
                obs, reward, done, info = env.step(policy(env, obs["ft"]))
                total += reward
                frames.append(upright_images(obs, env.image_convention)["workspace_image"])
                if info["is_success"] or done:
                    break
            rows.append(
                dict(shape=shape, episode=ep, outcome=info["outcome"], steps=info["step"],
                     depth_mm=round(info["insertion_depth_mm"], 1), peak_force_n=round(info["peak_force_n"], 1),
                     cumulative_reward=round(total, 1))
            )
            if shape == "square" and ep == 0:
                idx = np.linspace(0, len(frames) - 1, 8).astype(int)
                imageio.imwrite(args.out / "episode_strip.png", np.concatenate([frames[j] for j in idx], axis=1))
                imageio.imwrite(args.out / "sample_rgb.png", frames[0])
                depth = first_depth
                # Colour-mapped over the surfaces in range (the background reads the 3 m max range).
                near, far = float(depth.min()), float(np.percentile(depth[depth < depth.max()], 99.5))
                scaled = np.clip((depth - near) / max(far - near, 1e-6), 0, 1)
                import matplotlib

                rgba = matplotlib.colormaps["viridis"](scaled)
                rgba[depth >= depth.max()] = (0, 0, 0, 1)
                imageio.imwrite(args.out / "sample_depth.png", (255 * rgba[..., :3]).astype(np.uint8))
        env.close()
    header = f"{'shape':9s} {'success':>8s} {'steps (median)':>15s} {'depth mm':>9s} {'peak N':>7s}"
    lines = [header]
    for shape in SHAPES:
        r = [x for x in rows if x["shape"] == shape]
        wins = sum(x["outcome"] == "success" for x in r)
        lines.append(
            f"{shape:9s} {wins:>3d}/{len(r):<4d} {np.median([x['steps'] for x in r]):>15.0f} "
            f"{np.mean([x['depth_mm'] for x in r]):>9.1f} {np.max([x['peak_force_n'] for x in r]):>7.1f}"
        )
    table = "\n".join(lines)
    print(table)
    (args.out / "summary.txt").write_text(table + "\n")
    (args.out / "episodes.json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}/summary.txt, episodes.json, episode_strip.png, sample_rgb.png, sample_depth.png")


if __name__ == "__main__":
    main()
