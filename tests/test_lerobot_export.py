"""LeRobot v3.0 export: layout, info.json, parquet columns and rows, values equal to the dataset's, the video
within codec loss; and (heavy) the export loaded by LeRobot's own ``LeRobotDataset`` in a venv of its own.

LeRobot needs numpy 2 and torch, so it cannot live in the main venv (robosuite 1.5.2's numba takes numpy 1.26):
the heavy test builds ``~/.cache/robosuite_peg/lerobot-venv`` once (``ROBOSUITE_PEG_LEROBOT_VENV`` moves it)
with torch 2.13.0 first (the local CPU build; a constraint keeps pip from resolving another torch), then
lerobot 0.4.4 with ``--no-deps`` and the part of its dependencies that ``lerobot.datasets`` imports
(:data:`LOADER_DEPS`). lerobot 0.4.4 declares torch<2.11 and torchvision<0.26, and the registry's torchvision
for torch 2.13 (0.28) is a CUDA build whose ops do not load on the CPU torch (``import torchvision`` fails);
torchcodec (LeRobot's default decoder) is CUDA-linked too and needs system FFmpeg. So the load script puts a
stand-in ``torchvision`` in ``sys.modules`` before importing lerobot: ``transforms.ToTensor`` (imported by
``lerobot.datasets.utils``, used for image features only) and ``io.VideoReader`` over PyAV, what LeRobot's
``video_backend="pyav"`` path (``decode_video_frames_torchvision``) calls: seek to the key frame before a
timestamp, then frames with their pts. Everything else is LeRobot's own code: metadata, parquet loading with
its ``datasets`` features, the episode index, timestamps to video frames, tolerance checks, delta_timestamps.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import cv2
import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from robosuite_peg.data.schema import SCENARIOS
from robosuite_peg.data.shards import DatasetError
from robosuite_peg.export import export
from robosuite_peg.export import lerobot as lr

VIDEO = lr.VIDEO_KEY


@pytest.fixture(scope="module")
def exported(small_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot") / "ds"
    start = time.perf_counter()
    summary = export(small_dataset, out, fmt="lerobot")
    summary["seconds"] = time.perf_counter() - start
    return out, summary


@pytest.fixture(scope="module")
def rolled(small_dataset, tmp_path_factory):
    """An export whose episodes spread over several data and video files in several chunk folders."""
    out = tmp_path_factory.mktemp("lerobot_rolled") / "ds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(lr, "DATA_FILES_SIZE_IN_MB", 2)
        mp.setattr(lr, "CHUNKS_SIZE", 2)
        export(small_dataset, out, fmt="lerobot")
    return out


def _source(root: Path) -> dict[int, dict]:
    """Every episode of the dataset at ``root``, read straight from its shards (not through the exporter)."""
    manifest = json.loads((root / "manifest.json").read_text())
    episodes = {}
    for name in sorted(manifest["shards"]):
        with h5py.File(root / name, "r") as f:
            s = {k: f["samples"][k][:] for k in ("frame", "command", "reward", "episode", "step", "shape", "scenario")}
            for e in np.unique(s["episode"]).tolist():
                rows = np.flatnonzero(s["episode"] == e)
                rows = rows[np.argsort(s["step"][rows])]
                fr = s["frame"][rows]
                episodes[e] = {"command": s["command"][rows], "reward": s["reward"][rows],
                               "state": np.concatenate([f["frames/pose"][:][fr], f["frames/ft"][:][fr]], 1),
                               "depth": f["frames/depth"][:][fr], "rgb": f["frames/rgb"][:][fr],
                               "shape": manifest["config"]["shapes_all"][int(s["shape"][rows[0]])],
                               "scenario": SCENARIOS[int(s["scenario"][rows[0]])]}
    return episodes


def _episode_rows(out: Path) -> list[dict]:
    return pq.read_table(out / lr.EPISODES_PATH).to_pylist()


def test_layout_and_info(exported, small_dataset):
    out, summary = exported
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
                "data/chunk-000/file-000.parquet", f"videos/{VIDEO}/chunk-000/file-000.mp4"):
        assert (out / rel).is_file(), rel
    info = json.loads((out / "meta/info.json").read_text())
    source = _source(small_dataset)
    frames = sum(len(e["command"]) for e in source.values())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["robot_type"] == "UR5e"
    assert (info["total_episodes"], info["total_frames"]) == (len(source), frames) == (summary["episodes"], summary["frames"])
    assert frames == 120 and info["total_tasks"] == len({e["shape"] for e in source.values()})
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    assert info["splits"] == {"train": f"0:{summary['train']}", "test": f"{summary['train']}:{len(source)}"}
    ft = info["features"]
    assert list(ft) == [VIDEO, "observation.depth", "observation.state", "action", "next.reward", "next.done",
                        "timestamp", "frame_index", "episode_index", "index", "task_index"]
    assert ft[VIDEO]["dtype"] == "video" and ft[VIDEO]["shape"] == [128, 128, 3]
    assert ft[VIDEO]["names"] == ["height", "width", "channels"]
    assert {k: ft[VIDEO]["info"][k] for k in ("video.codec", "video.pix_fmt", "video.fps", "video.is_depth_map")} == \
        {"video.codec": "h264", "video.pix_fmt": "yuv420p", "video.fps": 10, "video.is_depth_map": False}
    assert ft["observation.depth"] == {"dtype": "float32", "shape": [128, 128, 1], "names": ["height", "width", "channels"]}
    assert ft["observation.state"]["shape"] == [12] and ft["observation.state"]["names"][:3] == ["peg_x", "peg_y", "peg_z"]
    assert ft["action"] == {"dtype": "float32", "shape": [3], "names": ["dx", "dy", "dz"]}
    assert ft["next.done"]["dtype"] == "bool" and all(ft[k]["shape"] == [1] for k in list(ft)[4:])
    assert info["robosuite_peg"]["env_name"] == "PegInHoleMultiShape"
    assert info["robosuite_peg"]["env_kwargs"]["robots"] == "UR5e"
    print(f"\nexport of {frames} frames: {summary['seconds']:.2f} s; bytes {summary['bytes']}")


def test_parquet_columns_and_rows(exported):
    out, summary = exported
    info = json.loads((out / "meta/info.json").read_text())
    data = pq.read_table(out / "data/chunk-000/file-000.parquet")
    assert data.column_names == [k for k, v in info["features"].items() if v["dtype"] != "video"]
    assert data.num_rows == info["total_frames"]
    assert pq.ParquetFile(out / "data/chunk-000/file-000.parquet").metadata.num_row_groups == info["total_episodes"]
    assert str(data.schema.field("observation.state").type) == "fixed_size_list<element: float>[12]"
    assert data.schema.field("observation.depth").metadata[b"ARROW:extension:name"] == lr.ARRAY3D.encode()
    assert json.loads(data.schema.metadata[b"huggingface"])["info"]["features"]["observation.depth"]["_type"] == "Array3D"
    np.testing.assert_array_equal(data.column("index").to_numpy(), np.arange(data.num_rows))
    rows = _episode_rows(out)
    assert [r["episode_index"] for r in rows] == list(range(info["total_episodes"]))
    required = {"episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                "dataset_to_index", "meta/episodes/chunk_index", "meta/episodes/file_index",
                *(f"videos/{VIDEO}/{k}" for k in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")),
                *(f"stats/{f}/{s}" for f in info["features"] for s in ("min", "max", "mean", "std", "count", "q50"))}
    assert required <= set(rows[0])
    start = 0
    for r in rows:
        assert (r["dataset_from_index"], r["dataset_to_index"]) == (start, start + r["length"])
        assert r[f"videos/{VIDEO}/from_timestamp"] == pytest.approx(start / 10)
        assert r[f"videos/{VIDEO}/to_timestamp"] == pytest.approx((start + r["length"]) / 10)
        start += r["length"]
    tasks = pq.read_table(out / "meta/tasks.parquet")
    assert tasks.column_names == ["task_index", "__index_level_0__"]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["__index_level_0__"]
    assert sorted(tasks.column("__index_level_0__").to_pylist()) == sorted({r["tasks"][0] for r in rows})


def test_values_equal_the_datasets_exactly(exported, small_dataset):
    out, _ = exported
    source = _source(small_dataset)
    data = pq.read_table(out / "data/chunk-000/file-000.parquet")
    tasks = pq.read_table(out / "meta/tasks.parquet").column("__index_level_0__").to_pylist()
    state = data.column("observation.state").combine_chunks().flatten().to_numpy().reshape(-1, 12)
    action = data.column("action").combine_chunks().flatten().to_numpy().reshape(-1, 3)
    depth = data.column("observation.depth").combine_chunks().flatten().flatten().flatten().to_numpy()
    depth = depth.reshape(-1, 128, 128, 1)
    train = [r["source/episode_id"] for r in _episode_rows(out) if r["source/split"] == "train"]
    for r in _episode_rows(out):
        ep, sl = source[r["source/episode_id"]], slice(r["dataset_from_index"], r["dataset_to_index"])
        np.testing.assert_array_equal(action[sl], ep["command"])
        np.testing.assert_array_equal(state[sl], ep["state"])
        np.testing.assert_array_equal(depth[sl], ep["depth"])
        np.testing.assert_array_equal(data.column("next.reward").to_numpy()[sl], ep["reward"])
        done = data.column("next.done").to_numpy(zero_copy_only=False)[sl]
        assert done[-1] and not done[:-1].any()
        np.testing.assert_array_equal(data.column("timestamp").to_numpy()[sl],
                                      (np.arange(r["length"]) / 10).astype(np.float32))
        assert {tasks[t] for t in data.column("task_index").to_numpy()[sl]} == {lr.task_of(ep["shape"])}
        assert r["tasks"] == [lr.task_of(ep["shape"])] and r["source/scenario"] == ep["scenario"]
    # Train episodes first: the split of the dataset's own reader.
    from robosuite_peg.data import load_dataset

    assert set(train) == set(np.unique(load_dataset(small_dataset, split="train").labels()["episode"]).tolist())
    checked = lr.check_lerobot(out, small_dataset)
    assert checked["exact"] and checked["frames"] == 120, checked["mismatches"]


def test_stats(exported, small_dataset):
    out, _ = exported
    stats = json.loads((out / "meta/stats.json").read_text())
    info = json.loads((out / "meta/info.json").read_text())
    assert list(stats) == list(info["features"])
    assert set(stats[VIDEO]) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    assert np.array(stats[VIDEO]["mean"]).shape == (3, 1, 1) and stats[VIDEO]["count"] == [120]
    source = _source(small_dataset).values()
    state = np.concatenate([e["state"] for e in source])
    rgb = np.concatenate([e["rgb"] for e in source])
    np.testing.assert_allclose(stats["observation.state"]["mean"], state.mean(0, dtype=np.float64), rtol=1e-9)
    np.testing.assert_allclose(stats["observation.state"]["std"], state.std(0, dtype=np.float64), rtol=1e-6)
    np.testing.assert_allclose(np.array(stats[VIDEO]["mean"]).ravel(), rgb.mean((0, 1, 2)) / 255, rtol=1e-9)
    np.testing.assert_allclose(np.array(stats[VIDEO]["std"]).ravel(), rgb.std((0, 1, 2)) / 255, rtol=1e-9)
    assert np.array(stats["observation.depth"]["min"]).shape == (1,)
    assert stats["observation.depth"]["min"][0] == pytest.approx(min(e["depth"].min() for e in source))


def test_video_decodes_with_opencv_within_codec_loss(exported, small_dataset):
    out, _ = exported
    cap = cv2.VideoCapture(str(out / f"videos/{VIDEO}/chunk-000/file-000.mp4"))
    decoded = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        decoded.append(frame[..., ::-1])
    cap.release()
    source = _source(small_dataset)
    rows = _episode_rows(out)
    assert len(decoded) == sum(r["length"] for r in rows) == 120
    errors = []
    for r in rows:
        start = round(r[f"videos/{VIDEO}/from_timestamp"] * 10)
        got = np.stack(decoded[start:start + r["length"]]).astype(np.int16)
        errors.append(np.abs(got - source[r["source/episode_id"]]["rgb"].astype(np.int16)).mean((1, 2, 3)))
    errors = np.concatenate(errors)
    size = (out / f"videos/{VIDEO}/chunk-000/file-000.mp4").stat().st_size
    print(f"\nh264 crf 18 yuv420p, {size} bytes for {len(decoded)} frames: mean abs error {errors.mean():.3f}/255, "
          f"worst frame {errors.max():.3f}/255 (cv2)")
    assert errors.mean() < lr.VIDEO_TOLERANCE and errors.max() < 4.0


def test_files_roll_over_into_new_files_and_chunks(rolled, small_dataset):
    info = json.loads((rolled / "meta/info.json").read_text())
    assert (info["data_files_size_in_mb"], info["chunks_size"]) == (2, 2)
    rows = _episode_rows(rolled)
    places = [(r["data/chunk_index"], r["data/file_index"]) for r in rows]
    assert places == sorted(places) and len(set(places)) >= 4 and max(places)[0] >= 1
    assert all(f <= 1 for _, f in places)
    for place in sorted(set(places)):
        mine = [r for r in rows if (r["data/chunk_index"], r["data/file_index"]) == place]
        keys = {"chunk_index": place[0], "file_index": place[1]}
        data = pq.read_table(rolled / lr.DATA_PATH.format(**keys))
        assert data.num_rows == sum(r["length"] for r in mine)
        assert data.column("index").to_pylist() == list(range(mine[0]["dataset_from_index"], mine[-1]["dataset_to_index"]))
        assert (rolled / lr.VIDEO_PATH.format(video_key=VIDEO, **keys)).is_file()
        assert mine[0][f"videos/{VIDEO}/from_timestamp"] == 0.0
        assert all((r[f"videos/{VIDEO}/chunk_index"], r[f"videos/{VIDEO}/file_index"]) == place for r in mine)
    checked = lr.check_lerobot(rolled, small_dataset)
    assert checked["exact"] and checked["frames"] == 120 and checked["video_mean_abs_error"] < lr.VIDEO_TOLERANCE


@pytest.mark.slow
def test_tight_condition_exports_4d_actions(tmp_path):
    from robosuite_peg.exploration import CollectConfig, collect

    root = tmp_path / "tight"
    collect(root, CollectConfig(samples=30, seed=4, shard_size=30, episode_steps=15, condition="tight"),
            workers=1, progress=False)
    export(root, tmp_path / "ds", fmt="lerobot")
    info = json.loads((tmp_path / "ds/meta/info.json").read_text())
    assert info["features"]["action"] == {"dtype": "float32", "shape": [4], "names": ["dx", "dy", "dz", "dyaw"]}
    assert info["robosuite_peg"]["condition"] == "tight"
    assert lr.check_lerobot(tmp_path / "ds", root)["exact"]


@pytest.mark.parametrize("video", [dict(vcodec="libsvtav1", crf=30), dict(pix_fmt="yuv444p")], ids=["av1", "yuv444p"])
def test_other_video_settings(small_dataset, tmp_path, video):
    export(small_dataset, tmp_path / "ds", fmt="lerobot", **video)
    info = json.loads((tmp_path / "ds/meta/info.json").read_text())["features"][VIDEO]["info"]
    assert (info["video.codec"], info["video.pix_fmt"]) == \
        ({"libsvtav1": "av1"}.get(video.get("vcodec"), "h264"), video.get("pix_fmt", "yuv420p"))
    checked = lr.check_lerobot(tmp_path / "ds", small_dataset)
    print(f"\n{video}: mean abs error {checked['video_mean_abs_error']:.3f}/255, worst frame "
          f"{checked['video_max_frame_error']:.3f}/255 (PyAV)")
    assert checked["exact"] and checked["video_mean_abs_error"] < lr.VIDEO_TOLERANCE


def test_bad_input_and_no_data_loss(small_dataset, exported, tmp_path):
    out, _ = exported
    for kwargs, match in ((dict(fmt="lerobot2"), "format='lerobot2'.*valid formats are"),
                          (dict(fmt="lerobot", fps=0), r"fps=0 must be an integer in \[1, 1000\]"),
                          (dict(fmt="lerobot", fps=2.5), r"fps=2.5 must be an integer"),
                          (dict(fmt="lerobot", vcodec="vp9"), r"vcodec='vp9'; valid encoders are \['h264', 'libsvtav1'\]"),
                          (dict(fmt="lerobot", crf=52), r"crf=52 must be an integer in \[0, 51\] for h264"),
                          (dict(fmt="lerobot", pix_fmt="rgb24"), r"pix_fmt='rgb24'; valid pixel formats are"),
                          (dict(fmt="lerobot", vcodec="libsvtav1", pix_fmt="yuv444p"), "yuv444p' needs vcodec='h264'"),
                          (dict(fmt="robomimic", fps=20), "apply to format='lerobot' only")):
        with pytest.raises(ValueError, match=match):
            export(small_dataset, tmp_path / "new", **kwargs)
    with pytest.raises(DatasetError, match="not a dataset"):
        export(tmp_path, tmp_path / "new", fmt="lerobot")
    # A non-empty directory is never written into; overwrite replaces only a previous export.
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "notes.txt").write_text("mine")
    for overwrite, match in ((False, "exists and is not empty"), (True, "is not a LeRobot export of robosuite_peg")):
        with pytest.raises(ValueError, match=match):
            export(small_dataset, keep, fmt="lerobot", overwrite=overwrite)
    assert (keep / "notes.txt").read_text() == "mine"
    with pytest.raises(ValueError, match="is a file"):
        export(small_dataset, keep / "notes.txt", fmt="lerobot")
    with pytest.raises(ValueError, match="exists and is not empty"):
        export(small_dataset, out, fmt="lerobot")
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["keep"]
    again = tmp_path / "again"
    export(small_dataset, again, fmt="lerobot", crf=30)
    summary = export(small_dataset, again, fmt="lerobot", overwrite=True)
    assert summary["frames"] == 120 and lr.is_lerobot_export(again)
    assert json.loads((again / "meta/info.json").read_text())["robosuite_peg"]["video"]["crf"] == 18
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again", "keep"]  # no temporary or old copy left


def test_cli(small_dataset, tmp_path, capsys):
    from robosuite_peg.cli import main

    out = tmp_path / "cli"
    assert main(["export", "--data", str(small_dataset), "--format", "lerobot", "--out", str(out), "--verify", "2",
                 "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "(lerobot v3.0): 7 episodes, 120 frames" in printed and "data columns exact" in printed
    assert main(["export", "--data", str(small_dataset), "--format", "lerobot", "--out", str(out), "--quiet"]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert main(["export", "--data", str(small_dataset), "--out", str(tmp_path / "x.hdf5"), "--crf", "20"]) == 2
    assert "--crf: options of --format lerobot" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", "--data", str(small_dataset), "--format", "lerobot2", "--out", str(out)])
    assert "invalid choice: 'lerobot2' (choose from 'robomimic', 'lerobot')" in capsys.readouterr().err


# --- LeRobot's own loader, in a venv of its own ------------------------------------------------------------

LEROBOT = "lerobot==0.4.4"
LOADER_DEPS = ("datasets==4.8.5", "huggingface-hub==0.35.3", "accelerate==1.16.0", "av==15.1.0", "pandas==3.1.2",
               "pyarrow==26.0.1", "numpy==2.4.6", "pillow==13.0.0", "packaging==25.0")
"""What ``lerobot.datasets.lerobot_dataset`` imports, at versions inside lerobot 0.4.4's declared ranges."""
TORCH = "torch==2.13.0"
VENV = Path(os.environ.get("ROBOSUITE_PEG_LEROBOT_VENV", Path.home() / ".cache" / "robosuite_peg" / "lerobot-venv"))

LOAD_SCRIPT = r'''
import importlib.machinery, json, sys, time, types
start = time.perf_counter()
import datasets  # before the stand-in: datasets' config probes for torchvision
import av, numpy as np, torch


def install_torchvision_stand_in():
    """``torchvision`` as lerobot.datasets uses it: transforms.ToTensor and io.VideoReader (PyAV)."""
    tv, tvt, tvio = (types.ModuleType(n) for n in ("torchvision", "torchvision.transforms", "torchvision.io"))

    class ToTensor:
        def __call__(self, pic):
            a = np.asarray(pic)
            t = torch.from_numpy((a[:, :, None] if a.ndim == 2 else a).copy()).permute(2, 0, 1)
            return t.float().div(255) if t.dtype == torch.uint8 else t

    class VideoReader:  # torchvision.io.VideoReader(path, "video") with the pyav backend
        def __init__(self, path, stream="video"):
            self.container = av.open(str(path))
            self.stream = self.container.streams.video[0]
            self.frames = None

        def seek(self, ts, keyframes_only=False):
            self.container.seek(int(ts / self.stream.time_base), stream=self.stream, backward=True,
                                any_frame=not keyframes_only)
            self.frames = self.container.decode(self.stream)
            return self

        def __iter__(self):
            for f in self.frames if self.frames is not None else self.container.decode(self.stream):
                yield {"data": torch.from_numpy(f.to_ndarray(format="rgb24")).permute(2, 0, 1),
                       "pts": float(f.pts * f.time_base)}

    tvt.ToTensor, tvio.VideoReader, tv.transforms, tv.io = ToTensor, VideoReader, tvt, tvio
    tv.set_video_backend = lambda backend: None
    for m in (tv, tvt, tvio):
        m.__spec__ = importlib.machinery.ModuleSpec(m.__name__, None)
        sys.modules[m.__name__] = m


install_torchvision_stand_in()
import lerobot, pyarrow.parquet as pq
from lerobot.datasets.compute_stats import aggregate_stats
from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset
from lerobot.datasets.utils import get_hf_features_from_features, unflatten_dict

root, expected, result = sys.argv[1:4]
want = np.load(expected)
video = "observation.images.workspace"
imported = time.perf_counter()
ds = LeRobotDataset("robosuite_peg/export-test", root=root, video_backend="pyav")
loaded = time.perf_counter()
res = {"lerobot": lerobot.__version__, "codebase_version": CODEBASE_VERSION, "len": len(ds),
       "num_episodes": ds.num_episodes, "fps": ds.fps, "features": list(ds.features), "video_keys": ds.meta.video_keys,
       "tasks": list(ds.meta.tasks.index), "exact": {}, "frame_errors": []}
exact = dict.fromkeys(("action", "observation.state", "observation.depth", "next.reward", "next.done", "index",
                       "task"), True)
for i in range(len(ds)):
    item = ds[i]
    exact["action"] &= torch.equal(item["action"], torch.from_numpy(want["action"][i]))
    exact["observation.state"] &= torch.equal(item["observation.state"], torch.from_numpy(want["state"][i]))
    exact["observation.depth"] &= torch.equal(item["observation.depth"], torch.from_numpy(want["depth"][i]))
    exact["next.reward"] &= item["next.reward"].item() == float(want["reward"][i])
    exact["next.done"] &= bool(item["next.done"]) == bool(want["done"][i])
    exact["index"] &= int(item["index"]) == i
    exact["task"] &= item["task"] == str(want["task"][i])
    frame = (item[video] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    res["frame_errors"].append(float(np.abs(frame.astype(np.int16) - want["rgb"][i].astype(np.int16)).mean()))
res["exact"] = exact
res["item_shapes"] = {k: list(v.shape) for k, v in item.items() if hasattr(v, "shape")}
res["seconds"] = {"import": imported - start, "load": loaded - imported, "items": time.perf_counter() - loaded}
# delta_timestamps: two actions ahead, the frame before (padded at an episode's start).
dt = LeRobotDataset("robosuite_peg/export-test", root=root, video_backend="pyav",
                    delta_timestamps={"action": [0.0, 0.1], video: [-0.1, 0.0]})
first, second = dt[0], dt[1]
res["delta"] = {"action_shape": list(second["action"].shape), "video_shape": list(second[video].shape),
                "actions_equal": torch.equal(second["action"], torch.from_numpy(want["action"][1:3])),
                "first_video_is_pad": first[video + "_is_pad"].tolist()}
one = LeRobotDataset("robosuite_peg/export-test", root=root, episodes=[1], video_backend="pyav")
res["episode_1"] = {"len": len(one), "first_index": int(one[0]["index"])}
# The data files' own schema is the one LeRobot asks datasets for; LeRobot's aggregation of our episodes' stats.
data_file = sorted(ds.root.glob("data/*/*.parquet"))[0]
res["hf_features_match"] = datasets.Dataset.from_parquet(str(data_file)).features == \
    get_hf_features_from_features(ds.meta.features)
table = pq.read_table(ds.root / "meta/episodes/chunk-000/file-000.parquet")
episode_stats = [unflatten_dict({k[len("stats/"):]: np.array(v) for k, v in row.items() if k.startswith("stats/")})
                 for row in table.to_pylist()]
ours = aggregate_stats(episode_stats)
res["stats_match"] = all(np.allclose(ours[f][s], ds.meta.stats[f][s]) for f in ours for s in ours[f])
json.dump(res, open(result, "w"))
'''


def _run(cmd: list, what: str, timeout: int = 900) -> None:
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        pytest.fail(f"{what} failed (exit {proc.returncode}): {' '.join(map(str, cmd))}\n{proc.stdout[-3000:]}\n"
                    f"{proc.stderr[-3000:]}")


@pytest.fixture(scope="session")
def lerobot_python() -> Path:
    """The python of the LeRobot venv, built once per spec and reused (the spec file is written last, so an
    interrupted build is redone); a failed install fails the test."""
    spec = {"python": sys.version.split()[0], "torch": TORCH, "lerobot": LEROBOT, "deps": list(LOADER_DEPS)}
    python, stamp = VENV / "bin" / "python", VENV / ".robosuite_peg-spec.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == spec and python.is_file():
        return python
    shutil.rmtree(VENV, ignore_errors=True)
    VENV.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    _run([sys.executable, "-m", "venv", VENV], "creating the LeRobot venv")
    pip = [python, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    (VENV / "torch-pin.txt").write_text(TORCH + "\n")
    _run([*pip, TORCH], "pip install " + TORCH)
    _run([*pip, "--no-deps", LEROBOT], "pip install --no-deps " + LEROBOT)
    _run([*pip, "-c", VENV / "torch-pin.txt", *LOADER_DEPS], "pip install of lerobot's dataset dependencies")
    stamp.write_text(json.dumps(spec))
    print(f"\nbuilt {VENV} in {time.perf_counter() - start:.0f} s")
    return python


@pytest.mark.heavy
@pytest.mark.parametrize("layout", ["one file", "rolled over"])
def test_lerobots_own_loader_reads_the_export(lerobot_python, layout, request, small_dataset, tmp_path):
    out = request.getfixturevalue("exported")[0] if layout == "one file" else request.getfixturevalue("rolled")
    source = _source(small_dataset)
    rows = _episode_rows(out)
    eps = [source[r["source/episode_id"]] for r in rows]
    done = np.concatenate([np.arange(len(e["command"])) == len(e["command"]) - 1 for e in eps])
    np.savez(tmp_path / "want.npz", action=np.concatenate([e["command"] for e in eps]),
             state=np.concatenate([e["state"] for e in eps]), depth=np.concatenate([e["depth"] for e in eps]),
             reward=np.concatenate([e["reward"] for e in eps]), rgb=np.concatenate([e["rgb"] for e in eps]), done=done,
             task=np.array([lr.task_of(e["shape"]) for e in eps for _ in e["command"]]))
    (tmp_path / "load.py").write_text(LOAD_SCRIPT)
    env = dict(os.environ, HF_HOME=str(tmp_path / "hf"), HF_HUB_OFFLINE="1", PYTHONNOUSERSITE="1")
    start = time.perf_counter()
    proc = subprocess.run([str(lerobot_python), str(tmp_path / "load.py"), str(out), str(tmp_path / "want.npz"),
                           str(tmp_path / "result.json")], capture_output=True, text=True, timeout=600, env=env)
    wall = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads((tmp_path / "result.json").read_text())
    errors = np.array(res.pop("frame_errors"))
    print(f"\n{layout}: LeRobot {res['lerobot']} ({res['codebase_version']}) loaded {res['len']} frames of {res['num_episodes']} "
          f"episodes in {wall:.1f} s (import {res['seconds']['import']:.1f} s, LeRobotDataset() "
          f"{res['seconds']['load']:.1f} s, all items {res['seconds']['items']:.1f} s); decoded frames: mean abs error "
          f"{errors.mean():.3f}/255, worst {errors.max():.3f}/255\n{json.dumps(res)}")
    assert res["codebase_version"] == "v3.0" and res["len"] == 120 and res["num_episodes"] == len(rows)
    assert res["fps"] == 10 and res["video_keys"] == [VIDEO]
    assert res["features"] == list(json.loads((out / "meta/info.json").read_text())["features"])
    assert res["exact"] == dict.fromkeys(res["exact"], True), res["exact"]
    assert errors.mean() < lr.VIDEO_TOLERANCE and errors.max() < 4.0
    assert res["item_shapes"][VIDEO] == [3, 128, 128] and res["item_shapes"]["observation.depth"] == [128, 128, 1]
    assert res["delta"] == {"action_shape": [2, 3], "video_shape": [2, 3, 128, 128], "actions_equal": True,
                            "first_video_is_pad": [True, False]}
    assert res["episode_1"] == {"len": rows[1]["length"], "first_index": rows[1]["dataset_from_index"]}
    assert res["hf_features_match"] and res["stats_match"]
