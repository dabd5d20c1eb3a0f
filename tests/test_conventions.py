"""robosuite's conventions: camera images follow ``macros.IMAGE_CONVENTION`` like every robosuite camera (our
consumers work upright either way), and the low-dimensional observations reach a policy through robomimic's env
wrapper under the robot's prefix."""

from __future__ import annotations

import contextlib
import json

import h5py
import numpy as np
import pytest
import robosuite
from robosuite import macros

import robosuite_peg  # noqa: F401  (registers the task)
from robosuite_peg.environments.observations import ROBOMIMIC_ALIASES, to_convention, upright_images
from robosuite_peg.policies import ScriptedInserter


@contextlib.contextmanager
def image_convention(value: str):
    saved = macros.IMAGE_CONVENTION
    macros.IMAGE_CONVENTION = value
    try:
        yield
    finally:
        macros.IMAGE_CONVENTION = saved


def _camera_obs(convention: str, steps: int = 6) -> tuple[list[dict], str]:
    """The task's observation dicts over a scripted start (seeded), with the camera built under ``convention``."""
    with image_convention(convention):
        env = robosuite.make("PegInHoleMultiShape", robots="UR5e", seed=3)
    try:
        obs = [env.reset()]
        policy = ScriptedInserter()
        for _ in range(steps):
            obs.append(env.step(policy(env, obs[-1]["ft"]))[0])
        return obs, env.image_convention
    finally:
        env.close()


def test_images_follow_robosuites_image_convention():
    gl, gl_name = _camera_obs("opengl")
    cv, cv_name = _camera_obs("opencv")
    assert (gl_name, cv_name) == ("opengl", "opencv")
    for a, b in zip(gl, cv, strict=True):
        # The same episode and the same noise, the rows flipped: robosuite's "opengl" is bottom row first.
        np.testing.assert_array_equal(a["workspace_image"], b["workspace_image"][::-1])
        np.testing.assert_array_equal(a["workspace_depth"], b["workspace_depth"][::-1])
        np.testing.assert_array_equal(a["peg_pose"], b["peg_pose"])
        # upright_images brings both to the same upright picture.
        up_a, up_b = upright_images(a, "opengl"), upright_images(b, "opencv")
        np.testing.assert_array_equal(up_a["workspace_image"], up_b["workspace_image"])
    # Upright: the table (bottom rows) is nearer the camera than the background (top rows).
    depth = cv[0]["workspace_depth"][..., 0]
    assert depth[-10:].mean() < depth[:10].mean()
    assert gl[0]["workspace_depth"][..., 0][:10].mean() < gl[0]["workspace_depth"][..., 0][-10:].mean()


def test_gym_env_images_are_upright_whatever_the_macro():
    import gymnasium

    frames = {}
    for convention in ("opengl", "opencv"):
        with image_convention(convention):
            env = gymnasium.make("robosuite_peg/PegInHole-v0", obs_mode="dict")
        try:
            frames[convention] = env.reset(seed=5)[0]
        finally:
            env.close()
    np.testing.assert_array_equal(frames["opengl"]["workspace_image"], frames["opencv"]["workspace_image"])
    np.testing.assert_array_equal(frames["opengl"]["workspace_depth"], frames["opencv"]["workspace_depth"])
    depth = frames["opengl"]["workspace_depth"][..., 0]
    assert depth[-10:].mean() < depth[:10].mean()


def test_collected_frames_are_upright_whatever_the_macro(tmp_path):
    from robosuite_peg.exploration import CollectConfig, collect

    stored = {}
    for convention in ("opengl", "opencv"):
        root = tmp_path / convention
        with image_convention(convention):
            collect(root, CollectConfig(samples=20, seed=4, shard_size=20, episode_steps=10), workers=1, progress=False)
        with h5py.File(next(root.glob("shard_*.h5")), "r") as f:
            stored[convention] = (f["frames/rgb"][:], f["frames/depth"][:])
    np.testing.assert_array_equal(stored["opengl"][0], stored["opencv"][0])
    np.testing.assert_array_equal(stored["opengl"][1], stored["opencv"][1])
    depth = stored["opengl"][1][0, ..., 0]
    assert depth[-10:].mean() < depth[:10].mean()


def test_to_convention_refuses_an_unknown_convention():
    with pytest.raises(ValueError, match="'vulkan'.*opengl.*opencv"):
        to_convention(np.zeros((2, 2, 3), np.uint8), "vulkan")
    with image_convention("vulkan"), pytest.raises(ValueError, match="IMAGE_CONVENTION='vulkan'"):
        robosuite.make("PegInHoleMultiShape", robots="UR5e")


def robomimic_observation(env, di: dict) -> dict:
    """What robomimic 0.3.0's ``EnvRobosuite.get_observation`` hands a policy (robomimic/envs/env_robosuite.py,
    robosuite v1 branch): RGB image keys flipped (``di[k][::-1]``), ``object`` from ``object-state``, and every key
    under a robot's ``naming_prefix`` but the proprio-state. (robomimic itself imports ``mujoco_py`` in that module,
    which does not install here: this is its key rule, quoted.)"""
    ret = {k: di[k][::-1] for k in di if k.endswith("_image")}
    ret["object"] = np.array(di["object-state"])
    for robot in env.robots:
        pf = robot.robot_model.naming_prefix
        for k in di:
            if k.startswith(pf) and k not in ret and not k.endswith("proprio-state"):
                ret[k] = np.array(di[k])
    return ret


def test_low_dim_observations_reach_a_robomimic_policy():
    obs, _ = _camera_obs("opengl", steps=8)
    with image_convention("opengl"):
        env = robosuite.make("PegInHoleMultiShape", robots="UR5e", seed=3)
    try:
        for di in obs:
            for alias, name in ROBOMIMIC_ALIASES.items():
                # The same sample, F/T noise included (the alias reads the observable's corrupted value).
                np.testing.assert_array_equal(di[alias], di[name])
        assert np.abs(obs[-1]["ft"]).max() > 0  # noisy, so the equality above is not of zeros
        seen = robomimic_observation(env, obs[-1])
        assert {"robot0_peg_pose", "robot0_ft", "workspace_image", "object"} <= set(seen)
        # robomimic's flip of the task's "opengl" image is the upright image the datasets hold.
        np.testing.assert_array_equal(seen["workspace_image"], upright_images(obs[-1], "opengl")["workspace_image"])
        # The aliases have their own modality: robot0_proprio-state (robosuite's GymWrapper default keys) is unchanged.
        assert env.observation_modalities >= {"robomimic"}
        assert "robot0_proprio-state" in obs[0] and "robomimic-state" in obs[0]
    finally:
        env.close()


def test_robomimic_export_names_and_legacy_links(small_dataset, tmp_path):
    from robosuite_peg.export import export

    out = tmp_path / "demo.hdf5"
    export(small_dataset, out)
    with h5py.File(out, "r") as f:
        demo = f["data/demo_0"]
        for group in ("obs", "next_obs"):
            g = demo[group]
            assert {"robot0_peg_pose", "robot0_ft", "workspace_image", "workspace_depth"} <= set(g.keys())
            # The old names read the same data through soft links (stored once).
            assert isinstance(g.get("peg_pose", getlink=True), h5py.SoftLink)
            np.testing.assert_array_equal(g["peg_pose"][:], g["robot0_peg_pose"][:])
            np.testing.assert_array_equal(g["ft"][:], g["robot0_ft"][:])
        meta = json.loads(f["data"].attrs["env_args"])
    # The env robomimic builds from env_args (with its forced kwargs) observes the names the export stored.
    kwargs = dict(meta["env_kwargs"], has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
                  ignore_done=True, use_object_obs=True, camera_depths=False)
    env = robosuite.make(meta["env_name"], **kwargs)
    try:
        seen = robomimic_observation(env, env.reset())
        assert {"robot0_peg_pose", "robot0_ft"} <= set(seen)
    finally:
        env.close()


def test_a_dataset_records_its_convention_and_readers_turn_opengl_frames_upright(tmp_path):
    import shutil

    import torch

    from robosuite_peg.data import load_dataset
    from robosuite_peg.data.shards import DatasetError, read_manifest, write_manifest
    from robosuite_peg.exploration import CollectConfig, collect
    from robosuite_peg.export import export

    root = tmp_path / "upright"
    collect(root, CollectConfig(samples=20, seed=6, shard_size=20, episode_steps=10), workers=1, progress=False)
    assert read_manifest(root)["image_convention"] == "opencv"
    # The same dataset stored the other way up, as a dataset in robosuite's "opengl" convention would be.
    flipped = tmp_path / "opengl"
    shutil.copytree(root, flipped)
    manifest = read_manifest(flipped)
    manifest["image_convention"] = "opengl"
    write_manifest(flipped, manifest)
    for shard in flipped.glob("shard_*.h5"):
        with h5py.File(shard, "r+") as f:
            for key in ("rgb", "depth"):
                f[f"frames/{key}"][...] = f[f"frames/{key}"][:][:, ::-1]
    a, b = load_dataset(root, split="all"), load_dataset(flipped, split="all")
    assert len(a) == len(b) > 0
    for i in range(len(a)):
        for key, value in a[i].items():
            assert torch.equal(value, b[i][key]), key
    export(root, tmp_path / "a.hdf5")
    export(flipped, tmp_path / "b.hdf5")
    with h5py.File(tmp_path / "a.hdf5", "r") as fa, h5py.File(tmp_path / "b.hdf5", "r") as fb:
        for key in ("workspace_image", "workspace_depth"):
            np.testing.assert_array_equal(fa[f"data/demo_0/obs/{key}"][:], fb[f"data/demo_0/obs/{key}"][:])
    # A dataset without the field (every one before it) reads upright; a value robosuite does not know is refused.
    del manifest["image_convention"]
    write_manifest(root, {**read_manifest(root), "image_convention": "vulkan"})
    with pytest.raises(DatasetError, match="image_convention='vulkan'.*opengl.*opencv"):
        load_dataset(root, split="all")
    legacy = read_manifest(root)
    del legacy["image_convention"]
    write_manifest(root, legacy)
    assert load_dataset(root, split="all").image_convention == "opencv"


def test_the_cli_offers_exactly_the_export_formats():
    # The CLI keeps its own literal so that building the parser does not import the exporters (torch, h5py).
    from robosuite_peg.cli.export import EXPORT_FORMATS
    from robosuite_peg.export import FORMATS

    assert EXPORT_FORMATS == FORMATS
