"""robomimic's own env wrapper (``robomimic.envs.env_robosuite.EnvRobosuite``, robomimic 0.3.0 from the registry)
on the task, built from an export's ``env_args`` as ``run_trained_agent.py`` builds it: the observations it hands a
policy are the export's (test-all tier: it downloads robomimic's source).

robomimic 0.3.0 does not install here as a whole (its env module imports ``mujoco_py``, and it requires
``torchvision``, which has no CPU build for torch 2.13 on this index): the test runs robomimic's unmodified source
with ``mujoco_py`` and ``egl_probe`` stubbed (neither is used on robosuite >= 1.5's path) and without its
training stack, which the env wrapper does not import.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.heavy

ROBOMIMIC = "robomimic==0.3.0"

SCRIPT = r'''
import json, sys, types
import numpy as np
sys.path.insert(0, sys.argv[1])
for name in ("mujoco_py", "egl_probe"):
    stub = types.ModuleType(name)
    stub.get_available_devices = lambda: []
    sys.modules[name] = stub
try:
    import termcolor  # noqa: F401
except ImportError:
    stub = types.ModuleType("termcolor"); stub.colored = lambda text, *a, **k: text; sys.modules["termcolor"] = stub
import h5py
import robosuite_peg  # registers the task, as a robomimic user's script must
import robomimic
import robomimic.utils.obs_utils as ObsUtils
import robomimic.utils.env_utils as EnvUtils

low_dim = ["robot0_peg_pose", "robot0_ft"]
ObsUtils.initialize_obs_modality_mapping_from_dict({"low_dim": low_dim, "rgb": ["workspace_image"]})
with h5py.File(sys.argv[2], "r") as f:
    env_meta = json.loads(f["data"].attrs["env_args"])
    demo = f["data/demo_0"]
    model, states = demo.attrs["model_file"], demo["states"][:]
    data_obs = {k: demo["obs"][k][:] for k in (*low_dim, "workspace_image")}
    actions = demo["actions"][:]
env = EnvUtils.create_env_from_metadata(env_meta=env_meta, render=False, render_offscreen=False, use_image_obs=True)
out = {"robomimic": robomimic.__version__, "keys": None, "pose_err": [], "img_err": [], "img_err_flipped": []}
obs = env.reset_to({"model": model, "states": states[0]})
out["keys"] = sorted(obs)
for t in range(len(actions)):
    if t > 0:
        # robomimic's own state reset at every step: the observation of the dataset's state t.
        obs = env.reset_to({"states": states[t]})
    d = np.abs(obs["robot0_peg_pose"] - data_obs["robot0_peg_pose"][t]); out["pose_err"].append(float(d.max())); out.setdefault("pose_err_pos", []).append(float(d[:3].max()))
    ours = ObsUtils.process_obs(obs=data_obs["workspace_image"][t], obs_key="workspace_image")
    out["img_err"].append(float(np.abs(obs["workspace_image"] - ours).mean()))
    out["img_err_flipped"].append(float(np.abs(obs["workspace_image"] - ours[:, ::-1]).mean()))
# One step of the demo's action: the wrapper steps the task and still passes the low-dim keys.
obs, r, done, info = env.step(actions[0])
out["step_keys"] = sorted(obs)
print("RESULT " + json.dumps(out))
'''


@pytest.fixture(scope="module")
def robomimic_source() -> Path:
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "robosuite_peg" / "robomimic-0.3.0"
    src = cache / "robomimic-0.3.0"
    if not (src / "robomimic" / "envs" / "env_robosuite.py").exists():
        cache.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--no-binary", ":all:", "-d",
                        str(cache), ROBOMIMIC], check=True, timeout=600)
        with tarfile.open(next(cache.glob("robomimic-0.3.0.tar.gz"))) as tar:
            tar.extractall(cache, filter="data")
    return src


def test_robomimic_env_wrapper_sees_the_exported_observations(robomimic_source, small_dataset, tmp_path):
    from robosuite_peg.export import export

    out = tmp_path / "demo.hdf5"
    export(small_dataset, out)
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(robomimic_source), str(out)], capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT "))
    res = json.loads(line[len("RESULT "):])
    print({k: (max(v) if isinstance(v, list) and v and isinstance(v[0], float) else v) for k, v in res.items()})
    assert res["robomimic"] == "0.3.0"
    # The keys a robomimic policy trained on the export reads are all handed to it, at reset and after a step.
    for keys in (res["keys"], res["step_keys"]):
        assert {"robot0_peg_pose", "robot0_ft", "workspace_image", "object"} <= set(keys)
        assert "workspace_depth" not in keys  # robomimic 0.3.0 drops depth (documented limitation)
    # The pose is a function of the state, up to one substep: with lite_physics robosuite samples the observables
    # after mj_step2, whose kinematics are those before the substep's integration, while the stored state (what
    # reset_to restores and forward()s) is after it (measured here: 0.07 mm, 0.5 mrad).
    assert max(res["pose_err_pos"]) < 2e-4 and max(res["pose_err"]) < 2e-3
    # The image: the dataset's upright frame up to the camera noise (redrawn at each render), not its mirror image.
    assert max(res["img_err"]) < 0.03
    assert min(res["img_err_flipped"]) > 2 * max(res["img_err"])
