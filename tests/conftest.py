"""Shared fixtures: environments are expensive to build (~2 s), so tests reuse them per module."""

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest
import robosuite

import robosuite_peg  # noqa: F401  (registers the task)

SHAPES = ("circle", "triangle", "square", "hexagon")
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def benchmark_module(name: str):
    """A helper module of ``benchmarks/`` (not in the installed package), e.g. ``contact_fit``."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    return importlib.import_module(name)


def make_env(**kwargs):
    kwargs.setdefault("use_camera_obs", False)
    kwargs.setdefault("has_offscreen_renderer", kwargs["use_camera_obs"])
    kwargs.setdefault("seed", 0)
    return robosuite.make("PegInHoleMultiShape", robots="UR5e", **kwargs)


@pytest.fixture(scope="session")
def lowdim_env():
    """A camera-free, noise-free env, all shapes available (tests call ``_apply_shape``/``reset``)."""
    env = make_env(peg_shape="random", sensor_noise=None)
    yield env
    env.close()


def run_scripted(env, policy, max_steps=200):
    obs = env.reset()
    policy.reset()
    info = {}
    for _ in range(max_steps):
        obs, _, done, info = env.step(policy(env, obs["ft"]))
        if info["is_success"] or done:
            break
    return info


def push_down(env, target_xy, depth_below_entry, steps=30):
    """Move the tip over ``target_xy`` (world) and drive the set-point ``depth_below_entry`` below the entry."""
    entry = env.hole_entry_pos
    info = {}
    for k in range(steps):
        goal = np.array([target_xy[0], target_xy[1], entry[2] + 0.01 if k < steps // 2 else entry[2] - depth_below_entry])
        # Steer the controller's set-point (not the tip) so the push depth is exact.
        obs, _, _, info = env.step(np.clip((goal - env.controller.goal_pos) / env.action_scale_m, -0.3, 0.3))
    return obs, info


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """A real 120-sample dataset (1 worker, ~6 s), shared by the fusion and wrapper tests."""
    from robosuite_peg.exploration import CollectConfig, collect

    root = tmp_path_factory.mktemp("fusion_data") / "ds"
    collect(root, CollectConfig(samples=120, seed=1, shard_size=40, episode_steps=20), workers=1, progress=False)
    return root


@pytest.fixture(scope="session")
def fusion_run(small_dataset, tmp_path_factory):
    """A fusion network trained for 3 short epochs on ``small_dataset``: (run dir, metrics)."""
    from robosuite_peg.fusion import TrainConfig, train_fusion

    run = tmp_path_factory.mktemp("fusion_run") / "run"
    metrics = train_fusion(small_dataset, run, TrainConfig(epochs=3, batch_size=16, seed=0), progress=False)
    return run, metrics
