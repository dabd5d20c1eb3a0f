"""Reader: a lazily opened ``torch.utils.data.Dataset`` over the shards of one split.

Nothing is loaded up front except the small per-sample index arrays; images are read chunk by chunk
when a sample is asked for, and each process (DataLoader workers included) opens its own HDF5 handles.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from robosuite_peg.data.schema import SCENARIOS, shard_name
from robosuite_peg.data.shards import DatasetError, image_convention_of, read_manifest, upright_frames, validate_shard

SPLITS = ("train", "test", "all")
MAX_OPEN_SHARDS = 64
"""HDF5 files a process keeps open at once (oldest closed first)."""


def split_episodes(episodes: list[int], seed: int, test_fraction: float) -> tuple[set[int], set[int]]:
    """Deterministic split by episode: a seeded permutation of the sorted ids, ``test_fraction`` to test.

    With two or more episodes, both splits get at least one.
    """
    ids = np.array(sorted(set(int(e) for e in episodes)), dtype=np.int64)
    if ids.size == 0:
        return set(), set()
    perm = np.random.default_rng([int(seed), 0x5EED]).permutation(ids.size)
    n_test = int(round(test_fraction * ids.size))
    if ids.size >= 2:
        n_test = min(max(n_test, 1), ids.size - 1)
    test = set(ids[perm[:n_test]].tolist())
    return set(ids.tolist()) - test, test


class MultimodalDataset(Dataset):
    """Samples of one split as dicts of tensors (see :func:`load_dataset`)."""

    def __init__(self, root: Path, split: str = "train", strict: bool = False):
        if split not in SPLITS:
            raise ValueError(f"split={split!r}; valid splits are {list(SPLITS)}")
        self.root = Path(root)
        self.split = split
        self.manifest = read_manifest(self.root)
        if not self.manifest.get("complete", False):
            # The split is over the finished dataset's episodes: reading a partial one would give a
            # different split (test episodes that later land in train).
            raise DatasetError(f"dataset {self.root} is not finished collecting; re-run the same "
                               "'robosuite-peg collect' command to complete it")
        self.image_convention = image_convention_of(self.manifest)
        """The stored frames' convention (:data:`~robosuite_peg.data.schema.IMAGE_CONVENTION`); items are upright."""
        config = self.manifest["config"]
        self.shapes = tuple(config["shapes_all"])
        self.action_scale_m = float(config["env"]["action_scale_m"])
        shards = self.manifest.get("shards", {})
        all_episodes = [e for info in shards.values() for e in info["episodes"]]
        train, test = split_episodes(all_episodes, config["seed"], config["test_fraction"])
        wanted = {"train": train, "test": test, "all": train | test}[split]
        self.skipped_shards: dict[str, str] = {}
        files, rows = [], []
        for name in sorted(shards):
            path = self.root / name
            try:
                validate_shard(path, shards[name]["n_samples"])
            except DatasetError as exc:
                if strict:
                    raise
                warnings.warn(f"skipping shard: {exc}", stacklevel=2)
                self.skipped_shards[name] = str(exc)
                continue
            with h5py.File(path, "r") as f:
                episode = f["samples/episode"][:]
            keep = np.flatnonzero(np.isin(episode, np.fromiter(wanted, dtype=np.int64, count=len(wanted))))
            files.append(path)
            rows.append(np.stack([np.full(keep.size, len(files) - 1), keep], axis=1))
        self.files = files
        self.index = np.concatenate(rows) if rows else np.zeros((0, 2), dtype=np.int64)
        self._handles: dict[int, h5py.File] = {}
        self._small: dict[int, dict[str, np.ndarray]] = {}
        self._image_datasets: dict[int, tuple] = {}
        self._pid = None

    def __getstate__(self) -> dict:
        # h5py handles cannot be pickled (spawn / forkserver DataLoader workers): each process reopens.
        state = dict(self.__dict__)
        state.update(_handles={}, _small={}, _image_datasets={}, _pid=None)
        return state

    def close(self) -> None:
        """Close the HDF5 handles this process opened."""
        for f in self._handles.values():
            f.close()
        self._handles, self._small, self._image_datasets = {}, {}, {}

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def _file(self, i: int) -> h5py.File:
        if self._pid != os.getpid():  # a forked DataLoader worker must not reuse the parent's handles
            self._handles, self._small, self._image_datasets, self._pid = {}, {}, {}, os.getpid()
        if i not in self._handles:
            if len(self._handles) >= MAX_OPEN_SHARDS:  # stay far from the open-file limit
                oldest = next(iter(self._handles))
                self._handles.pop(oldest).close()
                self._small.pop(oldest, None)
                self._image_datasets.pop(oldest, None)
            self._handles[i] = h5py.File(self.files[i], "r")
        return self._handles[i]

    def _sample_arrays(self, i: int) -> dict[str, np.ndarray]:
        """The shard's per-sample arrays and its pose/F-T frames (a few bytes per sample), read once:
        an h5py read per field per item would cost more than the images."""
        if i not in self._small or self._pid != os.getpid():
            f = self._file(i)
            small = {k: f["samples"][k][:] for k in f["samples"]}
            small["_pose"] = f["frames/pose"][:]
            small["_ft"] = f["frames/ft"][:]
            self._small[i] = small
            self._image_datasets[i] = (f["frames/rgb"], f["frames/depth"])
        return self._small[i]

    def __getitem__(self, idx: int) -> dict[str, torch.Tensor]:
        if not -len(self) <= idx < len(self):
            raise IndexError(f"index {idx} out of range for {len(self)} samples")
        shard, row = (int(v) for v in self.index[idx])
        try:
            s = self._sample_arrays(shard)
            rgb_ds, depth_ds = self._image_datasets[shard]
            t = int(s["frame"][row])
            rgb = upright_frames(rgb_ds[t : t + 2], self.image_convention)
            depth = upright_frames(depth_ds[t : t + 2], self.image_convention)
            pose = s["_pose"][t : t + 2]
            ft = s["_ft"][t : t + 2]
            now = frame_tensors(rgb[0], depth[0], pose[0], ft[0])
            nxt = frame_tensors(rgb[1], depth[1], pose[1], ft[1])
            out = {
                **now,
                "action": torch.from_numpy(np.asarray(s["action"][row], dtype=np.float32)),
                **{f"next_{k}": v for k, v in nxt.items()},
                "reward": torch.tensor(float(s["reward"][row])),
                "episode": torch.tensor(int(s["episode"][row])),
                "step": torch.tensor(int(s["step"][row])),
                "shape": torch.tensor(int(s["shape"][row])),
                "scenario": torch.tensor(int(s["scenario"][row])),
                "contact": torch.tensor(bool(s["contact"][row])),
                "target_offset": torch.from_numpy(np.asarray(s["target_offset"][row], dtype=np.float32)),
                "hole_pose": torch.from_numpy(np.asarray(s["hole_pose"][row], dtype=np.float32)),
            }
        except (OSError, KeyError, ValueError) as exc:
            raise DatasetError(f"shard {self.files[shard]} failed to read sample {row} ({exc})") from exc
        return out

    def labels(self) -> dict[str, np.ndarray]:
        """Per-sample arrays of this split without images: ``reward, episode, step, shape, scenario,
        contact, target_offset, hole_pose, action, command`` and ``pose`` (the current frame's pose)."""
        keys = ("reward", "episode", "step", "shape", "scenario", "contact", "target_offset", "hole_pose", "action",
                "command")
        out = {k: [] for k in (*keys, "pose")}
        for i in range(len(self.files)):
            rows = self.index[self.index[:, 0] == i, 1]
            s = self._sample_arrays(i)
            for k in keys:
                out[k].append(s[k][rows])
            out["pose"].append(s["_pose"][s["frame"][rows]])
        return {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}

    def __repr__(self) -> str:
        return (f"MultimodalDataset({str(self.root)!r}, split={self.split!r}, samples={len(self)}, "
                f"shards={len(self.files)}, skipped={len(self.skipped_shards)}, scenarios={SCENARIOS})")


def _image(rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float().div_(255.0)


def _depth(depth: np.ndarray) -> torch.Tensor:
    """(H, W, 1) float32 metres -> (1, H, W) float32 metres."""
    return torch.from_numpy(np.ascontiguousarray(np.asarray(depth, dtype=np.float32).transpose(2, 0, 1)))


def frame_tensors(rgb: np.ndarray, depth: np.ndarray, pose: np.ndarray, ft: np.ndarray) -> dict[str, torch.Tensor]:
    """One observation frame (as the env and the shards hold it) as the tensors the reader returns.

    ``rgb`` (H, W, 3) uint8, ``depth`` (H, W, 1) m, ``pose`` (6,), ``ft`` (6,) -> ``rgb`` (3, H, W) float
    in [0, 1], ``depth`` (1, H, W) m, ``pose`` and ``ft`` float32. The reader and the fusion wrapper
    both go through this function, so training and serving see identical tensors.
    """
    return {"rgb": _image(rgb), "depth": _depth(depth), "pose": torch.from_numpy(np.asarray(pose, dtype=np.float32)),
            "ft": torch.from_numpy(np.asarray(ft, dtype=np.float32))}


def load_dataset(path: str | Path, split: str = "train", strict: bool = False) -> MultimodalDataset:
    """The ``split`` (``"train"``, ``"test"`` or ``"all"``) of the dataset collected at ``path``.

    Each item is a dict of tensors: ``rgb`` / ``next_rgb`` (3, 128, 128) float32 in [0, 1], ``depth`` /
    ``next_depth`` (1, 128, 128) float32 metres, ``pose`` / ``next_pose`` (6,), ``ft`` / ``next_ft`` (6,),
    ``action`` (3,) executed displacement in metres, and the labels ``reward, episode, step, shape,
    scenario, contact, target_offset, hole_pose``. The split is by episode (80/20 by default), deterministic
    from the collection seed.

    A shard that is unreadable, truncated or inconsistent is skipped with a warning naming it (listed
    in ``dataset.skipped_shards``); with ``strict=True`` it raises :class:`DatasetError` instead.

    Raises:
        DatasetError: ``path`` is not a dataset, or was written with another schema version.
    """
    return MultimodalDataset(Path(path), split=split, strict=strict)


__all__ = ["DatasetError", "MultimodalDataset", "frame_tensors", "load_dataset", "shard_name", "split_episodes"]
