"""How much of a fusion encoder's hole error the camera's per-episode jitter explains (``randomized``, issue 29).

Run (docs/harder-worlds.md, seventh session)::

    python benchmarks/hole_error_vs_camera.py --encoder RUN/randomized/encoder-fusion/fusion.pt \
        --data RUN/randomized/data [--split test] [--out hole_error_vs_camera.json]

For every sample of the dataset's ``split``, the encoder's hole head estimate is compared with the true hole
(x, y); a head that learned the hole relative to the peg (``--hole-target relative``) serves the aim point (the
nominal tip plus its output) and is compared with that (the hole less the in-hand offset). The episode's ``workspace`` camera pose is read back from the episode's recorded MJCF (the
``randomized`` condition writes every draw into the model). Its jitter is taken against the median pose over
the dataset's episodes. The script fits the error (mm) linearly on the jitter (dx, dy, dz in mm, rotation
vector in degrees, plus a bias) and prints: the RMS radial error; the share of the error variance that the
jitter explains; the error with that part removed; the fraction of estimates inside the 1.25 mm capture radius
(2 mm clearance), before and after; and the coefficients (mm of error per mm or degree of jitter).
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import json
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import h5py
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from robosuite_peg.data.dataset import load_dataset
from robosuite_peg.fusion.checkpoint import load_encoder
from robosuite_peg.fusion.train import aim_labels, dataset_condition, nominal_tip_xy, robot_base_xy

CAPTURE_RADIUS_MM = 1.25
"""Half the radial play at the default 2 mm clearance, plus no chamfer: inside it the peg drops in without a search."""

def camera_poses(data: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """``{episode id: (pos m, quat wxyz)}`` of the workspace camera, from each episode's recorded model."""
    out = {}
    for path in sorted(data.glob("shard_*.h5")):
        with h5py.File(path, "r") as f:
            for eid, blob in zip(f["episodes/id"][:], f["episodes/model_xml"][:], strict=True):
                cam = ET.fromstring(zlib.decompress(bytes(blob))).find(".//camera[@name='workspace']")
                if cam is None or "pos" not in cam.attrib or "quat" not in cam.attrib:
                    raise ValueError(f"{path}: episode {int(eid)} has no workspace camera with a pos and a quat")
                out[int(eid)] = (np.array(cam.get("pos").split(), float), np.array(cam.get("quat").split(), float))
    return out


def measure(encoder: str, data: Path, split: str) -> dict:
    torch.set_num_threads(1)
    enc = load_encoder(encoder, device="cpu")
    enc.require_hole_head(encoder)
    cams = camera_poses(data)
    dataset = load_dataset(data, split)
    condition, task_kwargs = dataset_condition(dataset)
    base_xy = robot_base_xy({"condition": condition, "task_kwargs": task_kwargs}) if enc.hole_relative else None
    loader = torch.utils.data.DataLoader(dataset, batch_size=64, shuffle=False)
    err, episodes = [], []
    with torch.no_grad():
        for b in loader:
            tip = None if base_xy is None else nominal_tip_xy(b["pose"].double().numpy(), base_xy)
            est = enc.hole_xy(enc({k: b[k] for k in ("rgb", "depth", "pose")}), tip).double().numpy()
            truth = b["hole_pose"].double().numpy()
            if base_xy is not None:
                truth = aim_labels(truth, b["pose"].double().numpy(), b["target_offset"].double().numpy(), base_xy)
            err.append(est - truth[:, :2])
            episodes.append(b["episode"].numpy())
    err, episodes = np.concatenate(err) * 1000.0, np.concatenate(episodes)
    pos = np.array([cams[int(e)][0] for e in episodes])
    quat = np.array([cams[int(e)][1] for e in episodes])
    pos0 = np.median(np.array([v[0] for v in cams.values()]), axis=0)
    rot0 = Rotation.from_quat(np.median(np.array([v[1] for v in cams.values()]), axis=0)[[1, 2, 3, 0]])  # wxyz -> xyzw
    dpos = (pos - pos0) * 1000.0
    drot = np.degrees((Rotation.from_quat(quat[:, [1, 2, 3, 0]]) * rot0.inv()).as_rotvec())
    x = np.c_[dpos, drot, np.ones(len(err))]
    coef, *_ = np.linalg.lstsq(x, err, rcond=None)
    resid = err - x @ coef
    radial, radial_resid = np.linalg.norm(err, axis=1), np.linalg.norm(resid, axis=1)
    return {
        "compared_with": "aim point" if base_xy is not None else "hole",
        "samples": int(len(err)), "episodes": int(len(set(episodes.tolist()))),
        "rmse_mm": float(np.sqrt((radial ** 2).mean())), "rmse_mm_per_axis": np.sqrt((err ** 2).mean(0)).tolist(),
        "share_of_error_variance_explained_by_camera_jitter":
            float(1.0 - (resid ** 2).sum() / ((err - err.mean(0)) ** 2).sum()),
        "rmse_after_removing_linear_camera_part_mm": float(np.sqrt((radial_resid ** 2).mean())),
        f"share_within_{CAPTURE_RADIUS_MM}mm": float((radial < CAPTURE_RADIUS_MM).mean()),
        f"share_within_{CAPTURE_RADIUS_MM}mm_after_removing_camera_part": float((radial_resid < CAPTURE_RADIUS_MM).mean()),
        "camera_jitter_std_mm": dpos.std(0).tolist(), "camera_jitter_std_deg": drot.std(0).tolist(),
        "error_mm_per_mm_and_deg": {"rows": ["dx", "dy", "dz", "rx", "ry", "rz", "bias"], "cols": ["err_x", "err_y"],
                                    "coef": coef.round(3).tolist()},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--encoder", required=True, help="fusion.pt with a hole head (train-fusion --hole-weight W)")
    p.add_argument("--data", type=Path, required=True, help="the dataset the encoder was trained on (a randomized one)")
    p.add_argument("--split", default="test", choices=("train", "test", "all"))
    p.add_argument("--out", type=Path, default=None, help="also write the figures to this JSON file")
    args = p.parse_args()
    result = {"encoder": str(args.encoder), "data": str(args.data), "split": args.split,
              **measure(args.encoder, args.data, args.split)}
    print(json.dumps(result, indent=1))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
