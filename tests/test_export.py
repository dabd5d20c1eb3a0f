"""robomimic export: layout, split masks, and a bit-exact replay of every demo from (model_file, states[0])."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from robosuite_peg.data.shards import DatasetError
from robosuite_peg.export import robomimic as ex


@pytest.fixture(scope="module")
def exported(small_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("robomimic") / "demo.hdf5"
    summary = ex.export(small_dataset, out)
    return out, summary


def test_layout_is_robomimics(exported, small_dataset):
    from robosuite_peg.data import load_dataset

    out, summary = exported
    full = load_dataset(small_dataset, split="all")
    with h5py.File(out, "r") as f:
        data = f["data"]
        meta = json.loads(data.attrs["env_args"])
        assert meta["env_name"] == "PegInHoleMultiShape" and meta["type"] == 1
        assert meta["env_kwargs"]["robots"] == "UR5e" and meta["env_kwargs"]["camera_names"] == "workspace"
        demos = sorted(data.keys(), key=lambda n: int(n.split("_")[1]))
        assert len(demos) == summary["demos"] and int(data.attrs["total"]) == summary["samples"] == len(full)
        assert sum(int(data[d].attrs["num_samples"]) for d in demos) == len(full)
        masks = {k: [n.decode() for n in f["mask"][k][:]] for k in ("train", "valid")}
        assert sorted(masks["train"] + masks["valid"], key=lambda n: int(n.split("_")[1])) == demos
        assert masks["train"] and masks["valid"]
        demo = data[demos[0]]
        n = int(demo.attrs["num_samples"])
        assert demo["states"].shape[0] == demo["actions"].shape[0] == demo["rewards"].shape[0] == n
        assert demo["actions"].shape[1] == 3 and demo["dones"][-1] == 1 and demo["dones"][:-1].sum() == 0
        assert demo["obs/workspace_image"].shape == (n, 128, 128, 3) and demo["obs/workspace_image"].dtype == np.uint8
        assert demo["obs/workspace_depth"].shape == (n, 128, 128, 1)
        # next_obs of step t is obs of step t + 1.
        np.testing.assert_array_equal(demo["next_obs/peg_pose"][:-1], demo["obs/peg_pose"][1:])
        np.testing.assert_array_equal(demo["next_obs/workspace_image"][:-1], demo["obs/workspace_image"][1:])
        assert "<mujoco" in demo.attrs["model_file"]
        # The train/valid masks are the dataset's own episode split.
        train_ids = {int(data[d].attrs["episode_id"]) for d in masks["train"]}
        assert train_ids == set(np.unique(load_dataset(small_dataset, split="train").labels()["episode"]).tolist())


def test_every_demo_replays_bit_exactly(exported):
    out, summary = exported
    results = ex.verify(out, demos=summary["demos"])
    assert len(results) == summary["demos"] >= 4
    assert all(r["steps"] >= 1 for r in results)
    assert [r["first_mismatch"] for r in results] == [None] * len(results)
    assert max(r["max_abs_error"] for r in results) == 0.0


def test_replay_notices_a_wrong_action(exported):
    """The check can fail: a perturbed action diverges from the recorded states."""
    import robosuite

    out, _ = exported
    with h5py.File(out, "r") as f:
        meta = json.loads(f["data"].attrs["env_args"])
        env = robosuite.make(meta["env_name"], **dict(meta["env_kwargs"], use_camera_obs=False,
                                                       has_offscreen_renderer=False, ignore_done=True))
        demo = f["data/demo_0"]

        class Perturbed:
            def __init__(self, g):
                self.g, self.attrs = g, g.attrs

            def __getitem__(self, key):
                if key == "actions":
                    a = self.g["actions"][:].copy()
                    a[0] += 0.05
                    return a
                return self.g[key]

        result = ex.replay_demo(env, Perturbed(demo))
        env.close()
    assert not result["exact"] and result["first_mismatch"] == 0


@pytest.mark.slow
def test_tight_condition_with_yaw_actions_replays(tmp_path):
    from robosuite_peg.exploration import CollectConfig, collect

    root = tmp_path / "tight"
    collect(root, CollectConfig(samples=30, seed=4, shard_size=30, episode_steps=15, condition="tight"),
            workers=1, progress=False)
    out = tmp_path / "tight.hdf5"
    summary = ex.export(root, out)
    with h5py.File(out, "r") as f:
        assert f["data/demo_0/actions"].shape[1] == 4
    results = ex.verify(out, demos=summary["demos"])
    assert all(r["exact"] for r in results), results


def test_bad_input(small_dataset, tmp_path):
    with pytest.raises(ValueError, match="format='lerobot2'.*valid formats are"):
        ex.export(small_dataset, tmp_path / "x.hdf5", fmt="lerobot2")
    with pytest.raises(DatasetError, match="not a dataset"):
        ex.export(tmp_path, tmp_path / "x.hdf5")
    assert not (tmp_path / "x.hdf5").exists()


@pytest.mark.slow
def test_cli_export_with_verify(small_dataset, tmp_path):
    out = tmp_path / "cli.hdf5"
    proc = subprocess.run([sys.executable, "-m", "robosuite_peg", "export", "--data", str(small_dataset), "--out", str(out),
                           "--verify", "2", "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "2/2 demos bit-exact" in proc.stdout
    assert out.is_file()
