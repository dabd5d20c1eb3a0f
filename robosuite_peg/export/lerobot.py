"""Export a collected dataset as a LeRobot v3.0 dataset (``robosuite-peg export --format lerobot``).

The layout is LeRobot's ``CODEBASE_VERSION = "v3.0"`` as lerobot 0.4.4 writes and reads it
(``lerobot/datasets/utils.py``, ``lerobot_dataset.py``, ``compute_stats.py``, ``video_utils.py``), written
here with pyarrow and PyAV alone (the ``[lerobot]`` extra)::

    meta/info.json       codebase_version "v3.0", robot_type, total_episodes / frames / tasks, chunks_size,
                         data_files_size_in_mb, video_files_size_in_mb, fps, splits ({"train": "0:T",
                         "test": "T:E"}: the dataset's own episode split, train episodes first), data_path,
                         video_path, features (dtype, shape, names; the video's "info": codec, pix_fmt, ...),
                         and an entry of robosuite_peg's own, "robosuite_peg" (env name and kwargs, source)
    meta/stats.json      per feature: min, max, mean, std, count, q01, q10, q50, q90, q99 (the video's per
                         channel, shape (3, 1, 1), in [0, 1]), aggregated from the episodes' stats with
                         LeRobot's ``aggregate_stats`` formulas
    meta/tasks.parquet   task_index, the task string the (pandas) index, as ``DataFrame.to_parquet`` writes it
    meta/episodes/chunk-000/file-000.parquet
                         one row per episode: episode_index, tasks, length, data/{chunk,file}_index,
                         dataset_{from,to}_index, videos/K/{chunk_index, file_index, from_timestamp,
                         to_timestamp}, stats/F/S, meta/episodes/{chunk,file}_index, and robosuite_peg's
                         source/{episode_id, shape, scenario, hole_pose, split}
    data/chunk-CCC/file-FFF.parquet                             one row per step, a row group per episode
    videos/observation.images.workspace/chunk-CCC/file-FFF.mp4  the rows' camera frames, episodes end to end

Episodes are concatenated into files; a new data file (and with it a new video file) starts before one would
pass ``data_files_size_in_mb`` (uncompressed) or ``video_files_size_in_mb``. A row is step t of an episode:

==============================  =========  ==============  ==============================================
feature                         dtype      shape           meaning
==============================  =========  ==============  ==============================================
``observation.images.workspace``  video    (128, 128, 3)   workspace camera at t, upright
``observation.depth``           float32    (128, 128, 1)   metric depth at t, m (exact)
``observation.state``           float32    (12,)           peg_pose (x, y, z m; roll, pitch, yaw rad), ft (N, N m)
``action``                      float32    (3,) or (4,)    the commanded action in [-1, 1] (what ``env.step`` took)
``next.reward``, ``next.done``  float32, bool  (1,)        reward after the step; true on the episode's last step
``timestamp``                   float32    (1,)            frame_index / fps (fps: the env's control_freq, 10)
``frame_index``, ``episode_index``, ``index``, ``task_index``  int64  (1,)   LeRobot's indices
==============================  =========  ==============  ==============================================

The task of an episode is its peg's shape ("insert the circle peg into the hole"). What the format does not
hold, or holds lossily:

* the observation after an episode's last action (robomimic's last ``next_obs``): a row pairs an observation
  with the action taken on it, so an episode has one frame fewer than in its shard;
* the camera frames: a lossy video (h264, crf 18, yuv420p, a keyframe every 2 frames as LeRobot's default;
  2.7/255 mean absolute error on this task's noisy images, 2.2 of it the 4:2:0 chroma subsampling alone;
  ``pix_fmt="yuv444p"``: 1.9); ``vcodec="libsvtav1"`` is LeRobot's own default (AV1; crf 30: 2.9);
* depth is exact but an array, not a video: LeRobot 0.4.4's videos are 8-bit RGB (``video.is_depth_map``
  is always false). LeRobot types every ``observation.*`` array that is no image as a STATE: a policy that
  takes 1-D states only must leave ``observation.depth`` out of its input features;
* the MuJoCo states and episode models (robomimic's replay), the executed displacement, contact labels,
  target offsets; there is no success flag (the dataset holds none).

:func:`check_lerobot` reads an export back and compares it with its source.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import h5py
import numpy as np

from robosuite_peg.data.dataset import split_episodes
from robosuite_peg.data.schema import SCENARIOS
from robosuite_peg.data.shards import DatasetError, image_convention_of, read_manifest, upright_frames, validate_shard
from robosuite_peg.export.robomimic import env_kwargs_of

CODEBASE_VERSION = "v3.0"
VIDEO_KEY = "observation.images.workspace"
DEPTH_KEY = "observation.depth"
STATE_NAMES = ("peg_x", "peg_y", "peg_z", "peg_roll", "peg_pitch", "peg_yaw",
               "force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")
ACTION_NAMES = ("dx", "dy", "dz", "dyaw")
VCODECS = {"h264": 51, "libsvtav1": 63}
"""Encoders (PyAV names, both in LeRobot's ``VALID_VIDEO_CODECS``) -> their largest crf."""
PIX_FMTS = ("yuv420p", "yuv444p")
CHUNKS_SIZE, DATA_FILES_SIZE_IN_MB, VIDEO_FILES_SIZE_IN_MB = 1000, 100, 200
"""LeRobot's defaults: files per chunk folder; size limits of one data / video file."""
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
VIDEO_TOLERANCE = 3.0
"""Mean absolute error (of 255) of the decoded frames that :func:`check_lerobot` accepts."""
DEPTH_LEAF = f"{DEPTH_KEY}.list.element.list.element.list.element"
"""The Parquet column of the depth values: stored byte-stream-split, not dictionary-encoded (half the size)."""
ARRAY3D = "datasets.features.features.Array3DExtensionType"
"""The Arrow extension type Hugging Face ``datasets`` stores a 3-D array feature as (LeRobot loads with it)."""


def _libs():
    """pyarrow, pyarrow.parquet and av, imported on first use (the ``[lerobot]`` extra)."""
    try:
        import av
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise RuntimeError(f"--format lerobot needs pyarrow and av: pip install 'robosuite_peg[lerobot]' ({exc})") from exc
    return pa, pq, av


def task_of(shape: str) -> str:
    """The LeRobot task string of an episode with a ``shape`` peg."""
    return f"insert the {shape} peg into the hole"


def features_of(action_dim: int, image_shape: tuple = (128, 128, 3)) -> dict:
    """info.json's features (without the video's "info"), in the order of the data files' columns."""
    h, w, _ = image_shape
    scalar = {"shape": [1], "names": None}
    return {
        VIDEO_KEY: {"dtype": "video", "shape": list(image_shape), "names": ["height", "width", "channels"]},
        DEPTH_KEY: {"dtype": "float32", "shape": [h, w, 1], "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": [len(STATE_NAMES)], "names": list(STATE_NAMES)},
        "action": {"dtype": "float32", "shape": [action_dim], "names": list(ACTION_NAMES[:action_dim])},
        "next.reward": {"dtype": "float32", **scalar},
        "next.done": {"dtype": "bool", **scalar},
        "timestamp": {"dtype": "float32", **scalar},
        **{k: {"dtype": "int64", **scalar} for k in ("frame_index", "episode_index", "index", "task_index")},
    }


def _episodes(root: Path, manifest: dict, wanted: list[int]) -> Iterator[dict]:
    """The ``wanted`` episodes, in that order (each shard is read once per run of consecutive ones), as arrays
    of their steps: the frame of each step (not the one after the last step), command, reward and labels."""
    where = {e: name for name, info in manifest["shards"].items() for e in info["episodes"]}
    shapes = manifest["config"]["shapes_all"]
    convention = image_convention_of(manifest)
    i = 0
    while i < len(wanted):
        name = where[wanted[i]]
        run = [wanted[i]]
        while i + len(run) < len(wanted) and where[wanted[i + len(run)]] == name:
            run.append(wanted[i + len(run)])
        i += len(run)
        path = root / name
        validate_shard(path, manifest["shards"][name]["n_samples"])
        with h5py.File(path, "r") as s:
            samples = {k: s["samples"][k][:] for k in ("frame", "command", "reward", "episode", "step", "shape",
                                                        "scenario", "hole_pose")}
            for episode in run:
                rows = np.flatnonzero(samples["episode"] == episode)
                rows = rows[np.argsort(samples["step"][rows], kind="stable")]
                fr = samples["frame"][rows]
                if not (np.array_equal(samples["step"][rows], np.arange(len(rows))) and np.all(np.diff(fr) == 1)):
                    raise DatasetError(f"shard {path}: episode {episode}'s steps are not 0..{len(rows) - 1} on "
                                       "consecutive frames")
                lo, hi = int(fr[0]), int(fr[-1]) + 1
                yield {"id": int(episode), "rgb": upright_frames(s["frames/rgb"][lo:hi], convention),
                       "depth": upright_frames(s["frames/depth"][lo:hi], convention),
                       "state": np.concatenate([s["frames/pose"][lo:hi], s["frames/ft"][lo:hi]], 1).astype(np.float32),
                       "command": samples["command"][rows].astype(np.float32),
                       "reward": samples["reward"][rows].astype(np.float32),
                       "shape": shapes[int(samples["shape"][rows[0]])],
                       "scenario": SCENARIOS[int(samples["scenario"][rows[0]])],
                       "hole_pose": samples["hole_pose"][rows[0]].astype(float).tolist()}


def _nested(pa, arr: np.ndarray):
    """``arr`` (N, H, W, C) as Arrow lists of lists of lists (the storage of ``datasets``' Array3D)."""
    n, h, w, c = arr.shape
    out = pa.array(np.ascontiguousarray(arr).reshape(-1))
    for size, count in ((c, n * h * w), (w, n * h), (h, n)):
        out = pa.ListArray.from_arrays(pa.array(np.arange(0, count * size + 1, size, dtype=np.int32)), out)
    return out


def _hf_feature(ft: dict) -> dict:
    """The Hugging Face ``datasets`` feature of an info.json feature (``get_hf_features_from_features``)."""
    if ft["shape"] == [1]:
        return {"dtype": ft["dtype"], "_type": "Value"}
    if len(ft["shape"]) == 1:
        return {"feature": {"dtype": ft["dtype"], "_type": "Value"}, "length": ft["shape"][0], "_type": "List"}
    return {"shape": ft["shape"], "dtype": ft["dtype"], "_type": f"Array{len(ft['shape'])}D"}


def _data_schema(pa, features: dict):
    """The data files' Arrow schema, with the field and schema metadata ``datasets`` writes."""
    fields = []
    for key, ft in features.items():
        if ft["dtype"] == "video":
            continue
        dtype = pa.bool_() if ft["dtype"] == "bool" else pa.from_numpy_dtype(np.dtype(ft["dtype"]))
        if ft["shape"] == [1]:
            fields.append(pa.field(key, dtype))
        elif len(ft["shape"]) == 1:
            fields.append(pa.field(key, pa.list_(dtype, ft["shape"][0])))
        else:
            meta = {b"ARROW:extension:name": ARRAY3D.encode(),
                    b"ARROW:extension:metadata": json.dumps([ft["shape"], ft["dtype"]]).encode()}
            fields.append(pa.field(key, pa.list_(pa.list_(pa.list_(dtype))), metadata=meta))
    hf = {"info": {"features": {f.name: _hf_feature(features[f.name]) for f in fields}}}
    return pa.schema(fields, metadata={b"huggingface": json.dumps(hf).encode()})


def _data_table(pa, schema, ep: dict, episode_index: int, index0: int, task_index: int, fps: int):
    """One episode's rows."""
    n = len(ep["command"])
    steps = np.arange(n, dtype=np.int64)
    cols = [_nested(pa, ep["depth"]),
            pa.FixedSizeListArray.from_arrays(pa.array(ep["state"].reshape(-1)), ep["state"].shape[1]),
            pa.FixedSizeListArray.from_arrays(pa.array(ep["command"].reshape(-1)), ep["command"].shape[1]),
            pa.array(ep["reward"]), pa.array(steps == n - 1), pa.array((steps / fps).astype(np.float32)),
            pa.array(steps), pa.array(np.full(n, episode_index, dtype=np.int64)), pa.array(index0 + steps),
            pa.array(np.full(n, task_index, dtype=np.int64))]
    return pa.Table.from_arrays(cols, schema=schema)


def _quantile_keys() -> list[str]:
    return [f"q{int(q * 100):02d}" for q in QUANTILES]


def _stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """One feature's stats over an episode as LeRobot's ``compute_episode_stats`` (per last-axis channel, shape
    (1,) for a scalar); the quantiles exact (LeRobot's are histogram estimates)."""
    x = values.reshape(len(values), -1) if values.ndim == 1 else values.reshape(-1, values.shape[-1])
    x = x.astype(np.float64) if x.dtype == bool else x
    q = np.quantile(x, QUANTILES, axis=0)
    return {"min": x.min(0), "max": x.max(0), "mean": x.mean(0, dtype=np.float64), "std": x.std(0, dtype=np.float64),
            "count": np.array([len(values)]), **dict(zip(_quantile_keys(), q, strict=True))}


def _image_stats(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """Per channel stats of uint8 frames (N, H, W, 3), in [0, 1], shape (3, 1, 1); exact, from each channel's
    256-level histogram (LeRobot samples ~100 frames of a longer episode and estimates the quantiles)."""
    counts = np.stack([np.bincount(rgb[..., c].reshape(-1), minlength=256) for c in range(rgb.shape[-1])])
    levels = np.arange(256) / 255.0
    n = counts.sum(1)
    mean = counts @ levels / n
    std = np.sqrt((counts * (levels[None] - mean[:, None]) ** 2).sum(1) / n)
    seen = counts > 0
    out = {"min": levels[seen.argmax(1)], "max": levels[255 - seen[:, ::-1].argmax(1)], "mean": mean, "std": std}
    cum = np.cumsum(counts, 1)
    for key, q in zip(_quantile_keys(), QUANTILES, strict=True):
        pos = q * (n - 1)  # numpy's "linear" quantile of the sorted pixels
        lo = np.array([levels[np.searchsorted(c, k, side="right")] for c, k in zip(cum, np.floor(pos), strict=True)])
        hi = np.array([levels[np.searchsorted(c, k, side="right")] for c, k in zip(cum, np.ceil(pos), strict=True)])
        out[key] = lo + (pos - np.floor(pos)) * (hi - lo)
    return {**{k: v.reshape(-1, 1, 1) for k, v in out.items()}, "count": np.array([len(rgb)])}


def aggregate_stats(stats: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One feature's dataset stats from its episodes' (LeRobot's ``aggregate_feature_stats``: count-weighted
    means, the pooled variance, count-weighted quantiles)."""
    means = np.stack([s["mean"] for s in stats])
    counts = np.stack([s["count"] for s in stats])
    total = counts.sum(0)
    while counts.ndim < means.ndim:
        counts = counts[..., None]
    mean = (means * counts).sum(0) / total
    var = ((np.stack([s["std"] ** 2 for s in stats]) + (means - mean) ** 2) * counts).sum(0) / total
    out = {"min": np.min(np.stack([s["min"] for s in stats]), 0), "max": np.max(np.stack([s["max"] for s in stats]), 0),
           "mean": mean, "std": np.sqrt(var), "count": total}
    return out | {k: (np.stack([s[k] for s in stats]) * counts).sum(0) / total for k in _quantile_keys()}


def _episode_stats(ep: dict, table) -> dict[str, dict]:
    out = {VIDEO_KEY: _image_stats(ep["rgb"])}
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        if name == DEPTH_KEY:
            values = ep["depth"]
        elif col.type.num_fields:  # a fixed-size list
            values = col.flatten().to_numpy(zero_copy_only=False).reshape(len(table), -1)
        else:
            values = col.to_numpy(zero_copy_only=False)
        out[name] = _stats(values)
    return out


class _Video:
    """The MP4 files of the camera: frames appended end to end at pts = frame number / fps."""

    def __init__(self, av, fps: int, vcodec: str, crf: int, pix_fmt: str):
        self.av, self.fps, self.vcodec, self.crf, self.pix_fmt = av, fps, vcodec, crf, pix_fmt
        self.container = self.stream = None
        self.frames = self.bytes = 0

    def open(self, path: Path, height: int, width: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = self.av.open(str(path), "w", options={"movflags": "faststart"})
        options = {"g": "2", "crf": str(self.crf)} | ({"preset": "12"} if self.vcodec == "libsvtav1" else {})
        self.stream = self.container.add_stream(self.vcodec, rate=self.fps, options=options)
        self.stream.pix_fmt, self.stream.height, self.stream.width = self.pix_fmt, height, width
        self.frames = self.bytes = 0

    def _mux(self, packets) -> None:
        for packet in packets:
            self.bytes += packet.size
            self.container.mux(packet)

    def add(self, rgb: np.ndarray) -> float:
        """Append frames; returns the timestamp of the first one in the file."""
        start = self.frames / self.fps
        for image in rgb:
            frame = self.av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts, frame.time_base = self.frames, Fraction(1, self.fps)
            self._mux(self.stream.encode(frame))
            self.frames += 1
        return start

    def close(self) -> None:
        if self.container is not None:
            self._mux(self.stream.encode())
            self.container.close()
            self.container = None


def video_info(av, path: Path) -> dict:
    """A video feature's "info" (LeRobot's ``get_video_info``)."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return {"video.height": s.height, "video.width": s.width, "video.codec": s.codec_context.codec.canonical_name,
                "video.pix_fmt": s.pix_fmt, "video.is_depth_map": False, "video.fps": int(s.base_rate),
                "video.channels": 3, "has_audio": len(c.streams.audio) > 0}


def _write_tasks(pa, pq, tasks: list[str], path: Path) -> None:
    """tasks.parquet as ``pandas.DataFrame({"task_index": ...}, index=tasks).to_parquet`` writes it."""
    index_col = {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
                 "metadata": None}
    meta = {"index_columns": ["__index_level_0__"],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                                "metadata": {"encoding": "UTF-8"}}],
            "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                         "numpy_type": "int64", "metadata": None}, index_col],
            "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    table = pa.table({"task_index": pa.array(np.arange(len(tasks), dtype=np.int64)),
                      "__index_level_0__": pa.array(tasks, pa.string())})
    pq.write_table(table.replace_schema_metadata({b"pandas": json.dumps(meta).encode()}), path)


def _check_args(fps: int, vcodec: str, crf: int, pix_fmt: str) -> None:
    def is_int(v) -> bool:
        return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

    if not is_int(fps) or not 1 <= fps <= 1000:
        raise ValueError(f"fps={fps!r} must be an integer in [1, 1000] (LeRobot's info.json holds an int)")
    if vcodec not in VCODECS:
        raise ValueError(f"vcodec={vcodec!r}; valid encoders are {list(VCODECS)}")
    if not is_int(crf) or not 0 <= crf <= VCODECS[vcodec]:
        raise ValueError(f"crf={crf!r} must be an integer in [0, {VCODECS[vcodec]}] for {vcodec}")
    if pix_fmt not in PIX_FMTS:
        raise ValueError(f"pix_fmt={pix_fmt!r}; valid pixel formats are {list(PIX_FMTS)}")
    if pix_fmt == "yuv444p" and vcodec != "h264":
        raise ValueError(f"pix_fmt='yuv444p' needs vcodec='h264' ({vcodec} is used with 4:2:0 only)")


def is_lerobot_export(path: str | Path) -> bool:
    """Whether ``path`` is a LeRobot dataset directory this module wrote (its info.json has a robosuite_peg entry)."""
    try:
        info = json.loads((Path(path) / "meta" / "info.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(info, dict) and "robosuite_peg" in info and info.get("codebase_version") == CODEBASE_VERSION


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"out={str(out)!r} is a file; --format lerobot writes a directory")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ValueError(f"out={str(out)!r} exists and is not empty; give a new directory (overwrite=True, "
                             "--overwrite, replaces a previous LeRobot export of robosuite_peg)")
        if not is_lerobot_export(out):
            raise ValueError(f"out={str(out)!r} is not a LeRobot export of robosuite_peg (no meta/info.json with a "
                             "'robosuite_peg' entry): refusing to replace it")


def _next_file(chunk: int, file: int) -> tuple[int, int]:
    """LeRobot's ``update_chunk_file_indices``."""
    return (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)


def _episode_row(k: int, task: str, n: int, place: tuple, span: tuple, ep: dict, stats: dict, split: str) -> dict:
    """One row of meta/episodes (LeRobot's column order, then robosuite_peg's source columns)."""
    (chunk, file), (start, from_ts) = place, span
    row = {"episode_index": k, "tasks": [task], "length": n, "data/chunk_index": chunk, "data/file_index": file,
           "dataset_from_index": start, "dataset_to_index": start + n,
           f"videos/{VIDEO_KEY}/chunk_index": chunk, f"videos/{VIDEO_KEY}/file_index": file,
           f"videos/{VIDEO_KEY}/from_timestamp": from_ts, f"videos/{VIDEO_KEY}/to_timestamp": from_ts + n / ep["fps"]}
    for key, ft in stats.items():
        row.update({f"stats/{key}/{name}": value.tolist() for name, value in ft.items()})
    return row | {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0, "source/episode_id": ep["id"],
                  "source/shape": ep["shape"], "source/scenario": ep["scenario"], "source/hole_pose": ep["hole_pose"],
                  "source/split": split}


def _write_episodes(libs, root: Path, manifest: dict, order: list[int], train: set[int], tmp: Path, fps: int,
                    video_args: tuple, bar) -> dict:
    """data/ and videos/ files, episode by episode; returns the episodes' rows and stats, tasks, features."""
    pa, pq, av = libs
    video, writer, place = _Video(av, fps, *video_args), None, (0, -1)
    rows, stats, tasks, features, index, data_bytes = [], [], {}, None, 0, 0
    try:
        for k, ep in enumerate(_episodes(root, manifest, order)):
            if features is None:
                features = features_of(ep["command"].shape[1], tuple(ep["rgb"].shape[1:]))
                schema = _data_schema(pa, features)
            task = task_of(ep["shape"])
            table = _data_table(pa, schema, ep, k, index, tasks.setdefault(task, len(tasks)), fps)
            video_estimate = video.bytes / max(video.frames, 1) * len(table)
            if writer is None or data_bytes + table.nbytes >= DATA_FILES_SIZE_IN_MB * 2**20 \
                    or video.bytes + video_estimate >= VIDEO_FILES_SIZE_IN_MB * 2**20:
                if writer is not None:
                    writer.close()
                video.close()
                place = _next_file(*place)
                keys = {"chunk_index": place[0], "file_index": place[1]}
                (tmp / DATA_PATH.format(**keys)).parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(tmp / DATA_PATH.format(**keys), schema, compression="snappy",
                                          use_dictionary=[f for f in schema.names if f != DEPTH_KEY],
                                          column_encoding={DEPTH_LEAF: "BYTE_STREAM_SPLIT"})
                video.open(tmp / VIDEO_PATH.format(video_key=VIDEO_KEY, **keys), *ep["rgb"].shape[1:3])
                data_bytes = 0
            writer.write_table(table)
            data_bytes += table.nbytes
            from_ts = video.add(ep["rgb"])
            stats.append(_episode_stats(ep, table))
            rows.append(_episode_row(k, task, len(table), place, (index, from_ts), ep | {"fps": fps}, stats[-1],
                                     "train" if ep["id"] in train else "test"))
            index += len(table)
            if bar is not None:
                bar.update(len(table))
    finally:
        if writer is not None:
            writer.close()
        video.close()
    return {"rows": rows, "stats": stats, "tasks": list(tasks), "features": features}


def _write_meta(libs, tmp: Path, written: dict, info: dict) -> None:
    pa, pq, av = libs
    (tmp / EPISODES_PATH).parent.mkdir(parents=True, exist_ok=True)
    columns = {key: [row[key] for row in written["rows"]] for key in written["rows"][0]}
    pq.write_table(pa.Table.from_pydict(columns), tmp / EPISODES_PATH, compression="snappy")
    _write_tasks(pa, pq, written["tasks"], tmp / "meta" / "tasks.parquet")
    stats = {key: {name: value.tolist() for name, value in aggregate_stats([s[key] for s in written["stats"]]).items()}
             for key in written["features"]}
    (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=4))
    features = written["features"]
    features[VIDEO_KEY]["info"] = video_info(av, tmp / VIDEO_PATH.format(video_key=VIDEO_KEY, chunk_index=0,
                                                                         file_index=0))
    (tmp / "meta" / "info.json").write_text(json.dumps(info | {"features": features}, indent=4))


def _install(tmp: Path, out: Path) -> None:
    """Move the finished export ``tmp`` to ``out`` (an empty directory, a previous export, or nothing)."""
    old = out.with_name(f".{out.name}.{os.getpid()}.old")
    if out.is_dir():
        os.replace(out, old)
    os.replace(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


def export_lerobot(data: str | Path, out: str | Path, fps: int = 10, progress: bool = False, vcodec: str = "h264",
                   crf: int = 18, pix_fmt: str = "yuv420p", overwrite: bool = False) -> dict:
    """Write the dataset at ``data`` as a LeRobot v3.0 dataset directory ``out`` (atomically: all of it or
    nothing); returns a summary dict.

    Raises:
        ValueError: a bad argument; an ``out`` that is a file, or a directory that is not empty (with
            ``overwrite``, a previous export of this function is replaced, once the new one is complete).
        DatasetError: an unfinished dataset or a shard that does not validate.
        RuntimeError: pyarrow or av is not installed (the ``[lerobot]`` extra).
    """
    _check_args(fps, vcodec, crf, pix_fmt)
    root, out = Path(data), Path(out)
    manifest = read_manifest(root)
    if not manifest.get("complete", False):
        raise DatasetError(f"dataset {root} is not finished collecting; re-run its 'robosuite-peg collect' command first")
    _check_out(out, overwrite)
    libs = _libs()
    from robosuite_peg._version import __version__

    config = manifest["config"]
    ids = sorted(e for info in manifest["shards"].values() for e in info["episodes"])
    if not ids:
        raise DatasetError(f"dataset {root} holds no episodes")
    train, _ = split_episodes(ids, config["seed"], config["test_fraction"])
    order = [e for e in ids if e in train] + [e for e in ids if e not in train]
    env_kwargs = env_kwargs_of(manifest)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(int(i["n_samples"]) for i in manifest["shards"].values()), unit="frame", desc="export")
    try:
        written = _write_episodes(libs, root, manifest, order, train, tmp, fps, (vcodec, crf, pix_fmt), bar)
        n_train, frames = len(train), sum(r["length"] for r in written["rows"])
        splits = {"train": f"0:{n_train}"} | ({"test": f"{n_train}:{len(ids)}"} if n_train < len(ids) else {})
        info = {"codebase_version": CODEBASE_VERSION, "robot_type": str(env_kwargs.get("robots")),
                "total_episodes": len(ids), "total_frames": frames, "total_tasks": len(written["tasks"]),
                "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
                "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB, "fps": fps, "splits": splits,
                "data_path": DATA_PATH, "video_path": VIDEO_PATH,
                "robosuite_peg": {"version": __version__, "source": str(root.resolve()), "env_name": "PegInHoleMultiShape",
                                  "env_kwargs": env_kwargs, "condition": config.get("condition"),
                                  "video": {"vcodec": vcodec, "crf": crf, "pix_fmt": pix_fmt, "g": 2}}}
        _write_meta(libs, tmp, written, info)
        sizes = {part: sum(f.stat().st_size for f in (tmp / part).rglob("*") if f.is_file())
                 for part in ("data", "videos", "meta")}
        _install(tmp, out)
    finally:
        if bar is not None:
            bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return {"out": str(out), "format": "lerobot", "codebase_version": CODEBASE_VERSION, "episodes": len(ids),
            "frames": frames, "train": n_train, "test": len(ids) - n_train, "tasks": len(written["tasks"]),
            "bytes": sizes}


def _decode(av, path: Path, fps: int) -> np.ndarray:
    """All frames of an MP4 as (N, H, W, 3) uint8, placed by their timestamps."""
    with av.open(str(path)) as c:
        frames = {round(float(f.pts * f.time_base) * fps): f.to_ndarray(format="rgb24") for f in c.decode(video=0)}
    if sorted(frames) != list(range(len(frames))):
        raise DatasetError(f"{path}: the frames' timestamps are not 0, 1/{fps}, 2/{fps}, ...")
    return np.stack([frames[i] for i in range(len(frames))])


def check_lerobot(out: str | Path, data: str | Path | None = None, episodes: int | None = None) -> dict:
    """Read the first ``episodes`` (all: None) episodes of the export ``out`` back and compare them with the
    dataset ``data`` (default: the export's recorded source): every data column exactly, the video frames
    within codec loss. Returns ``{"episodes", "frames", "exact", "mismatches", "video_mean_abs_error",
    "video_max_frame_error"}`` (errors of 255 per pixel; a frame's error is its mean)."""
    pa, pq, av = _libs()
    out = Path(out)
    info = json.loads((out / "meta" / "info.json").read_text())
    root = Path(data) if data is not None else Path(info["robosuite_peg"]["source"])
    fps, rows = info["fps"], pq.read_table(out / EPISODES_PATH).to_pylist()[:episodes]
    tasks = pq.read_table(out / "meta" / "tasks.parquet").column("__index_level_0__").to_pylist()
    cache: dict = {}

    def cached(key, load):
        if key not in cache:
            cache.clear()  # one data file and one video at a time (episodes are in file order)
            cache[key] = load()
        return cache[key]

    mismatches, errors = [], []
    for row, ep in zip(rows, _episodes(root, read_manifest(root), [r["source/episode_id"] for r in rows]), strict=True):
        keys = {"chunk_index": row["data/chunk_index"], "file_index": row["data/file_index"]}
        table = cached(("data", *keys.values()), lambda k=keys: pq.read_table(out / DATA_PATH.format(**k)))
        n, steps = row["length"], np.arange(row["length"])
        first = int(np.searchsorted(table.column("index").to_numpy(), row["dataset_from_index"]))
        part = table.slice(first, n)
        col = {name: part.column(name).combine_chunks() for name in part.column_names}
        got = {name: (a.flatten().to_numpy(zero_copy_only=False).reshape(n, -1) if a.type.num_fields
                      else a.to_numpy(zero_copy_only=False)) for name, a in col.items() if name != DEPTH_KEY}
        depth = col[DEPTH_KEY].flatten().flatten().flatten().to_numpy().reshape(ep["depth"].shape)
        want = {"observation.state": ep["state"], "action": ep["command"], "next.reward": ep["reward"],
                "next.done": steps == n - 1, "timestamp": (steps / fps).astype(np.float32), "frame_index": steps,
                "index": row["dataset_from_index"] + steps, "episode_index": np.full(n, row["episode_index"])}
        for name, value in want.items():
            if not np.array_equal(got[name], value):
                mismatches.append(f"episode {row['episode_index']}: {name}")
        if not np.array_equal(depth, ep["depth"]) or n != len(ep["command"]) \
                or {tasks[int(t)] for t in got["task_index"]} != {task_of(ep["shape"])}:
            mismatches.append(f"episode {row['episode_index']}: depth, length or task")
        vkeys = {"chunk_index": row[f"videos/{VIDEO_KEY}/chunk_index"], "file_index": row[f"videos/{VIDEO_KEY}/file_index"]}
        video = cached(("video", *vkeys.values()),
                       lambda k=vkeys: _decode(av, out / VIDEO_PATH.format(video_key=VIDEO_KEY, **k), fps))
        start = round(row[f"videos/{VIDEO_KEY}/from_timestamp"] * fps)
        decoded = video[start:start + n]
        if len(decoded) != n:
            mismatches.append(f"episode {row['episode_index']}: {len(decoded)} video frames for {n} rows")
            continue
        errors.append(np.abs(decoded.astype(np.int16) - ep["rgb"].astype(np.int16)).mean(axis=(1, 2, 3)))
    errors = np.concatenate(errors) if errors else np.zeros(0)
    return {"episodes": len(rows), "frames": sum(r["length"] for r in rows), "exact": not mismatches,
            "mismatches": mismatches, "video_mean_abs_error": float(errors.mean()) if errors.size else float("nan"),
            "video_max_frame_error": float(errors.max()) if errors.size else float("nan")}
