"""Export a collected dataset to robomimic's HDF5 layout (``robosuite-peg export --format robomimic``).

robomimic's layout (``robomimic/scripts/conversion``, ``robomimic/utils/env_utils.py``)::

    data                attrs: total (samples), env_args (JSON {"env_name", "type": 1, "env_kwargs", "env_version"})
    data/demo_K         attrs: num_samples, model_file (MJCF), plus robosuite_peg's episode_id, shape,
                        scenario, hole_pose
      states            (N, 1 + nq + nv)  float64  MuJoCo state before each action
      actions           (N, action_dim)   float32  the commanded actions (what ``env.step`` took)
      rewards, dones    (N,)                       task reward after the step; 1 on the demo's last step
      obs/KEY           (N, ...)                   workspace_image, workspace_depth, robot0_peg_pose, robot0_ft at t
                                                   (peg_pose, ft: HDF5 soft links to the robot0_ names)
      next_obs/KEY      (N, ...)                   the same at t + 1
    mask/train, mask/valid                         demo names of the dataset's episode split

One demo is one collected episode. ``reset_from_xml_string(model_file)``, ``set_state_from_flattened(
states[0])`` and the actions replay ``states`` bit for bit (:func:`replay_demo` checks it; robomimic's
``EnvRobosuite.reset_to`` does those same calls). robomimic creates the env from ``env_args`` with
``robosuite.make``: ``import robosuite_peg`` first, so that the task is registered.

Rolling a robomimic policy out on the task (``robomimic/scripts/run_trained_agent.py``): robomimic's
``EnvRobosuite.get_observation`` (0.3.0) hands a policy only the RGB image keys (flipped upside down from
robosuite's ``"opengl"`` convention), ``object`` (``object-state``) and the keys under the robot's prefix. So the
low-dimensional observations are exported under the names the task also observes them by for robomimic,
``robot0_peg_pose`` and ``robot0_ft`` (the same values as ``peg_pose`` and ``ft``,
:data:`~robosuite_peg.environments.observations.ROBOMIMIC_ALIASES`); the images are stored upright, which is what
robomimic makes of the task's ``"opengl"`` images. robomimic 0.3.0 forces ``camera_depths=False`` and drops depth
keys: a policy that rolls out in robomimic cannot use ``workspace_depth`` (it is exported for training only).
"""

from __future__ import annotations

import json
import os
import zlib
from pathlib import Path

import h5py
import numpy as np

from robosuite_peg.data.dataset import split_episodes
from robosuite_peg.data.schema import SCENARIOS, STATE_KEY
from robosuite_peg.data.shards import DatasetError, image_convention_of, read_manifest, upright_frames, validate_shard

FORMATS = ("robomimic",)
CAMERA = "workspace"
OBS_KEYS = {f"{CAMERA}_image": "rgb", f"{CAMERA}_depth": "depth", "robot0_peg_pose": "pose", "robot0_ft": "ft"}
"""robomimic observation key -> the dataset's frame key (the env's observation names robomimic's env wrapper passes on)."""
LEGACY_KEYS = {"peg_pose": "robot0_peg_pose", "ft": "robot0_ft"}
"""Keys of exports before the ``robot0_`` names -> the key they link to (HDF5 soft links: no second copy)."""


def env_kwargs_of(manifest: dict) -> dict:
    """The ``robosuite.make`` kwargs (beside the env name) of the env that collected the dataset."""
    from robosuite_peg.exploration.collector import collection_env_kwargs, config_from_dict

    return collection_env_kwargs(config_from_dict(manifest["config"]))


def _write_demo(demo: h5py.Group, episode: int, rows: np.ndarray, samples: dict, frames: dict, model_xml: bytes,
                shapes: list[str], convention: str = "opencv") -> None:
    """One collected episode (its sample ``rows``, in step order) as ``demo``: attrs, states, actions, obs, next_obs."""
    fr = samples["frame"][rows]
    demo.attrs["num_samples"] = len(rows)
    demo.attrs["model_file"] = zlib.decompress(bytes(model_xml)).decode()
    demo.attrs["episode_id"] = episode
    demo.attrs["shape"] = shapes[int(samples["shape"][rows[0]])]
    demo.attrs["scenario"] = SCENARIOS[int(samples["scenario"][rows[0]])]
    demo.attrs["hole_pose"] = samples["hole_pose"][rows[0]].astype(float)
    # Frames of one episode are consecutive: read its block once.
    lo, hi = int(fr[0]), int(fr[-1]) + 2
    block = {key: frames[key][lo:hi] for key in frames}
    for key in ("rgb", "depth"):  # exported upright, whatever the dataset stores
        block[key] = upright_frames(block[key], convention)
    idx = fr - lo
    demo.create_dataset("states", data=block[STATE_KEY][idx])
    demo.create_dataset("actions", data=samples["command"][rows].astype(np.float32))
    demo.create_dataset("rewards", data=samples["reward"][rows].astype(np.float32))
    dones = np.zeros(len(rows), dtype=np.int64)
    dones[-1] = 1
    demo.create_dataset("dones", data=dones)
    for obs_group, offset in (("obs", 0), ("next_obs", 1)):
        g = demo.create_group(obs_group)
        for key, src in OBS_KEYS.items():
            arr = block[src][idx + offset]
            g.create_dataset(key, data=arr, compression="gzip" if arr.ndim == 4 else None)
        for key, target in LEGACY_KEYS.items():
            g[key] = h5py.SoftLink(f"{g.name}/{target}")


def export(data: str | Path, out: str | Path, fmt: str = "robomimic", progress: bool = False) -> dict:
    """Write the dataset at ``data`` as ``fmt`` to ``out`` (atomically); returns a summary dict.

    Raises:
        ValueError: an unknown format.
        DatasetError: an unfinished dataset, a shard that does not validate, or a dataset of an older
            schema without MuJoCo states.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format={fmt!r}; valid formats are {list(FORMATS)}")
    root, out = Path(data), Path(out)
    manifest = read_manifest(root)
    if not manifest.get("complete", False):
        raise DatasetError(f"dataset {root} is not finished collecting; re-run its 'robosuite-peg collect' command first")
    import robosuite

    config = manifest["config"]
    shards = manifest["shards"]
    all_episodes = [e for info in shards.values() for e in info["episodes"]]
    train, _ = split_episodes(all_episodes, config["seed"], config["test_fraction"])
    convention = image_convention_of(manifest)
    env_args = {"env_name": "PegInHoleMultiShape", "type": 1, "env_kwargs": env_kwargs_of(manifest),
                "env_version": robosuite.__version__}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    names = {"train": [], "valid": []}
    total = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(int(i["n_samples"]) for i in shards.values()), unit="sample", desc="export")
    try:
        with h5py.File(tmp, "w") as f:
            group = f.create_group("data")
            k = 0
            for name in sorted(shards):
                path = root / name
                validate_shard(path, shards[name]["n_samples"])
                with h5py.File(path, "r") as s:
                    frames = {key: s["frames"][key] for key in (*OBS_KEYS.values(), STATE_KEY)}
                    samples = {key: s["samples"][key][:] for key in ("frame", "command", "reward", "episode", "step",
                                                                     "shape", "scenario", "hole_pose")}
                    xml_of = dict(zip(s["episodes/id"][:].tolist(), s["episodes/model_xml"][:], strict=True))
                    shapes = config["shapes_all"]
                    for episode in sorted(np.unique(samples["episode"]).tolist()):
                        rows = np.flatnonzero(samples["episode"] == episode)
                        rows = rows[np.argsort(samples["step"][rows], kind="stable")]
                        _write_demo(group.create_group(f"demo_{k}"), int(episode), rows, samples, frames,
                                    xml_of[episode], shapes, convention)
                        (names["train"] if episode in train else names["valid"]).append(f"demo_{k}")
                        total += len(rows)
                        k += 1
                        if bar is not None:
                            bar.update(len(rows))
            group.attrs["total"] = total
            group.attrs["env_args"] = json.dumps(env_args)
            mask = f.create_group("mask")
            for split, demos in names.items():
                mask.create_dataset(split, data=np.array(demos, dtype="S"))
        os.replace(tmp, out)
    finally:
        if bar is not None:
            bar.close()
        if tmp.exists():
            tmp.unlink()
    return {"out": str(out), "format": fmt, "demos": k, "samples": total, "train": len(names["train"]),
            "valid": len(names["valid"])}


def replay_demo(env, demo: h5py.Group) -> dict:
    """Replay one exported demo in ``env`` (a ``PegInHoleMultiShape``) as robomimic's ``reset_to`` does and
    compare every state; returns ``{"steps", "exact", "max_abs_error", "first_mismatch"}``."""
    states, actions = demo["states"][:], demo["actions"][:]
    env.reset()
    env.reset_from_xml_string(env.edit_model_xml(demo.attrs["model_file"]))
    env.sim.reset()
    env.sim.set_state_from_flattened(states[0])
    env.sim.forward()
    worst, first = 0.0, None
    for i in range(len(actions) - 1):
        env.step(actions[i])
        got = env.sim.get_state().flatten()
        err = float(np.max(np.abs(got - states[i + 1])))
        if first is None and not np.array_equal(got, states[i + 1]):
            first = i
        worst = max(worst, err)
    return {"steps": len(actions) - 1, "exact": first is None, "max_abs_error": worst, "first_mismatch": first}


def verify(path: str | Path, demos: int = 3) -> list[dict]:
    """Replay the first ``demos`` demos of an exported file in an env made from its ``env_args``."""
    import robosuite


    with h5py.File(path, "r") as f:
        meta = json.loads(f["data"].attrs["env_args"])
        kwargs = dict(meta["env_kwargs"], use_camera_obs=False, has_offscreen_renderer=False, ignore_done=True)
        env = robosuite.make(meta["env_name"], **kwargs)
        try:
            names = sorted(f["data"].keys(), key=lambda n: int(n.split("_")[1]))[:demos]
            return [dict(replay_demo(env, f["data"][n]), demo=n) for n in names]
        finally:
            env.close()
