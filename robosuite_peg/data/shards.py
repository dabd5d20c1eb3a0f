"""Atomic HDF5 shard writer, shard validation, and the JSON manifest (see :mod:`.schema`)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from robosuite_peg.data.schema import FORMAT, FRAME_KEYS, IMAGE_SIZE, MANIFEST, SAMPLE_KEYS, SCHEMA_VERSION, STATE_KEY


class DatasetError(ValueError):
    """A dataset, manifest or shard that cannot be used (the message names the file and the reason)."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, ``os.replace``)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_shard(path: Path, frames: dict[str, np.ndarray], samples: dict[str, np.ndarray], attrs: dict,
                episodes: dict | None = None) -> None:
    """Write one shard atomically: to a temporary file in the same folder, then ``os.replace``.

    A run killed mid-write leaves at most a ``.tmp`` file, never a torn shard under the real name.
    """
    path = Path(path)
    n_frames = len(frames["rgb"])
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["format"] = FORMAT
            f.attrs["n_samples"] = len(samples["frame"])
            f.attrs["n_frames"] = n_frames
            for k, v in attrs.items():
                f.attrs[k] = v
            g = f.create_group("frames")
            for key in FRAME_KEYS:
                arr = np.ascontiguousarray(frames[key])
                image = arr.ndim == 4
                g.create_dataset(key, data=arr, chunks=(1, *arr.shape[1:]) if image else True,
                                 compression="lzf", shuffle=image)
            g.create_dataset(STATE_KEY, data=np.asarray(frames[STATE_KEY], dtype=np.float64), chunks=True,
                             compression="lzf", shuffle=True)
            g = f.create_group("samples")
            for key in SAMPLE_KEYS:
                g.create_dataset(key, data=np.asarray(samples[key]))
            episodes = episodes or {"id": np.zeros(0, dtype=np.int64), "model_xml": []}
            g = f.create_group("episodes")
            g.create_dataset("id", data=np.asarray(episodes["id"], dtype=np.int64))
            xml = g.create_dataset("model_xml", (len(episodes["model_xml"]),), dtype=h5py.vlen_dtype(np.uint8))
            for i, blob in enumerate(episodes["model_xml"]):
                xml[i] = np.frombuffer(blob, dtype=np.uint8)
            f.attrs["complete"] = True  # written last
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def validate_shard(path: Path, expected_samples: int | None = None) -> dict:
    """Open a shard and check its schema; returns ``{"n_samples", "n_frames", "episodes"}``.

    Raises:
        DatasetError: naming the shard, if it is missing, unreadable, truncated, of another schema
            version, or inconsistent with ``expected_samples``.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"shard {path} is missing")
    try:
        with h5py.File(path, "r") as f:
            version = int(f.attrs.get("schema_version", -1))
            if version != SCHEMA_VERSION:
                raise DatasetError(f"shard {path} has schema version {version}; this robosuite_peg reads "
                                   f"version {SCHEMA_VERSION}")
            if not bool(f.attrs.get("complete", False)):
                raise DatasetError(f"shard {path} is incomplete (its writer did not finish)")
            n, n_frames = int(f.attrs["n_samples"]), int(f.attrs["n_frames"])
            for key in (*FRAME_KEYS, STATE_KEY):
                shape = f["frames"][key].shape
                if shape[0] != n_frames:
                    raise DatasetError(f"shard {path}: frames/{key} has {shape[0]} rows, expected {n_frames}")
            if f["frames/rgb"].shape[1:] != (IMAGE_SIZE, IMAGE_SIZE, 3):
                raise DatasetError(f"shard {path}: frames/rgb has shape {f['frames/rgb'].shape}")
            for key in SAMPLE_KEYS:
                if f["samples"][key].shape[0] != n:
                    raise DatasetError(f"shard {path}: samples/{key} has {f['samples'][key].shape[0]} rows, expected {n}")
            frame = f["samples/frame"][:]
            if n and (frame.min() < 0 or frame.max() + 1 >= n_frames):
                raise DatasetError(f"shard {path}: samples/frame points outside its {n_frames} frames")
            episodes = np.unique(f["samples/episode"][:]).tolist()
            stored = sorted(f["episodes/id"][:].tolist())
            if stored != episodes or f["episodes/model_xml"].shape[0] != len(stored):
                raise DatasetError(f"shard {path}: episodes/ lists {stored[:5]}..., its samples hold episodes {episodes[:5]}...")
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise DatasetError(f"shard {path} is unreadable or truncated ({type(exc).__name__}: {exc})") from exc
    if expected_samples is not None and n != expected_samples:
        raise DatasetError(f"shard {path} holds {n} samples, the manifest expects {expected_samples}")
    return {"n_samples": n, "n_frames": n_frames, "episodes": episodes}


def read_manifest(root: Path) -> dict:
    """The manifest of the dataset at ``root``; ``DatasetError`` if missing, unreadable or of another schema."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{root} is not a dataset: {MANIFEST} is missing")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path} is unreadable ({exc})") from exc
    if manifest.get("format") != FORMAT:
        raise DatasetError(f"{path} is not a robosuite_peg dataset manifest (format={manifest.get('format')!r})")
    version = manifest.get("schema_version")
    if version != SCHEMA_VERSION:
        raise DatasetError(f"dataset {root} has schema version {version}; this robosuite_peg reads version "
                           f"{SCHEMA_VERSION} (re-collect it, or use the robosuite_peg release that wrote it)")
    return manifest


def image_convention_of(manifest: dict) -> str:
    """The image convention of a dataset's stored frames (``manifest["image_convention"]``; upright, ``"opencv"``,
    when absent: datasets before the field are upright). ``DatasetError`` for a value robosuite does not know."""
    from robosuite.utils.mjcf_utils import IMAGE_CONVENTION_MAPPING  # robosuite's own list ("opengl", "opencv")

    convention = manifest.get("image_convention", "opencv")
    if convention not in IMAGE_CONVENTION_MAPPING:
        raise DatasetError(f"manifest image_convention={convention!r}; valid values are {list(IMAGE_CONVENTION_MAPPING)}")
    return convention


def upright_frames(frames: np.ndarray, convention: str) -> np.ndarray:
    """A block of stored frames ``(N, H, W, C)`` of ``convention`` upright (rows flipped for ``"opengl"``)."""
    return np.ascontiguousarray(frames[:, ::-1]) if convention == "opengl" else frames


def write_manifest(root: Path, manifest: dict) -> None:
    """Write ``manifest.json`` atomically."""
    atomic_write_bytes(Path(root) / MANIFEST, (json.dumps(manifest, indent=1, sort_keys=True) + "\n").encode())
