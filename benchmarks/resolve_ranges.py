"""pyproject.toml's dependency ranges resolved from the package registry the way a user's installer does, and
the task built in each result: per strategy a fresh venv, the resolved versions, the install's wall time and
a smoke run.

Strategies:

* ``newest``: ``pip install robosuite_peg-*.whl`` against the registry, plain resolution (what ``pip
  install .`` picks: the newest each range admits);
* ``oldest``: ``uv pip install --resolution lowest-direct -r pyproject.toml`` (uv from pip, into the work
  folder), then the wheel with ``--no-deps``: the lowest version each declared range admits, with wheels for
  this Python (``--only-binary`` for every declared dependency; the ones below them resolve as usual).
  Each declared dependency must then be at its lower bound: one that resolved above it (e.g. no wheel of
  the bound for this Python) fails the run, since the range admits a version that was not tested.

torch is pinned to 2.13.0 in both (a constraint; the build from ``--find-links``, the CPU one here: any other
version pulls a multi-GB CUDA build). The installers run without this machine's pip settings (no
``PIP_*``, ``PIP_CONFIG_FILE=/dev/null``, ``UV_NO_CONFIG=1``), as a user's would, except the CA bundle
(``PIP_CERT``) and ``--find-links``.

The smoke run, outside the source tree: ``robosuite.make("PegInHoleMultiShape", ...)`` without camera, reset,
20 random steps; every ``robosuite_peg`` module imported (but those needing the ray/onnx extras); a few
SAC updates on the Gymnasium id (stable-baselines3, torch, gymnasium); a TensorBoard scalar, an HDF5 file,
an MP4 round trip; with ``MUJOCO_GL=egl`` a camera env that renders its first frame (skipped where no
EGL display initialises); ``robosuite-peg --help``; ``pip check``.

Run: ``python benchmarks/resolve_ranges.py [--strategy newest oldest] [--json FILE] [--keep]``. Exit status 1
when a strategy fails. The install times include the downloads (pip's and uv's caches make a rerun faster).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
TORCH = "2.13.0"
KEY_PACKAGES = ("robosuite", "mujoco", "numpy", "gymnasium", "stable-baselines3", "torch", "scipy", "h5py",
                "opencv-python")
# Also printed: robosuite's numba (built against numpy) and a second owner of cv2, which must not appear.
OTHER_PACKAGES = ("numba", "opencv-python-headless")
STRATEGIES = ("newest", "oldest")

SMOKE = r'''
import json, pkgutil, sys, tempfile, time
from importlib import import_module
from pathlib import Path

import numpy as np
import robosuite
import robosuite_peg

OPTIONAL = {"ray", "onnx", "onnxruntime", "ml_dtypes"}  # the [ray] and [onnx] extras, not installed here


def basic():
    out = {}
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", has_renderer=False, has_offscreen_renderer=False,
                         use_camera_obs=False, seed=0)
    obs = env.reset()
    low, high = env.action_spec
    rng = np.random.default_rng(0)
    obs, reward, done, info = env.step(rng.uniform(low, high))  # the first one also compiles robosuite's numba code
    t = time.perf_counter()
    for _ in range(19):
        obs, reward, done, info = env.step(rng.uniform(low, high))
    out["steps_per_s"] = 19 / (time.perf_counter() - t)
    assert obs["peg_pose"].shape == (6,) and np.isfinite(obs["peg_pose"]).all() and np.isfinite(reward)
    env.close()
    skipped = []
    for mod in pkgutil.walk_packages(robosuite_peg.__path__, "robosuite_peg."):
        if mod.name.endswith(".__main__"):  # runs the command line
            continue
        try:
            import_module(mod.name)
        except ModuleNotFoundError as e:
            if e.name.split(".")[0] not in OPTIONAL:
                raise
            skipped.append(mod.name)
    out["modules_skipped"] = skipped
    import gymnasium
    import stable_baselines3
    genv = gymnasium.make(robosuite_peg.GYM_ID, horizon=20, seed=0)
    model = stable_baselines3.SAC("MlpPolicy", genv, learning_starts=10, batch_size=8, buffer_size=100, seed=0,
                                  device="cpu")
    model.learn(30)
    genv.close()
    with tempfile.TemporaryDirectory() as tmp:
        from torch.utils.tensorboard import SummaryWriter
        writer = SummaryWriter(tmp)
        writer.add_scalar("smoke", 1.0, 0)
        writer.close()
        assert any(Path(tmp).glob("events.out.tfevents.*"))
        import h5py
        with h5py.File(Path(tmp) / "x.h5", "w") as f:
            f.create_dataset("a", data=np.arange(6.0).reshape(2, 3), compression="gzip")
        with h5py.File(Path(tmp) / "x.h5", "r") as f:
            assert f["a"][1, 2] == 5.0
        from robosuite_peg.video import read_mp4, write_video
        frames = [np.full((32, 32, 3), 40 * i, np.uint8) for i in range(4)]
        assert len(read_mp4(write_video(Path(tmp) / "x.mp4", frames))) == 4
    return out


def camera():
    from robosuite_peg import _gl
    if not _gl._egl_works():
        return {"camera": "skipped (no EGL display here)"}
    assert robosuite_peg.GL_BACKEND == "egl", robosuite_peg.GL_BACKEND
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", use_camera_obs=True, has_offscreen_renderer=True,
                         seed=0)
    obs = env.reset()
    image, depth = obs["workspace_image"], obs["workspace_depth"]
    assert image.shape == (128, 128, 3) and image.std() > 0 and np.isfinite(depth).all(), (image.shape, image.std())
    env.close()
    return {"camera": f"rendered {image.shape[0]}x{image.shape[1]} RGB-D (MUJOCO_GL=egl)"}


print("SMOKE " + json.dumps({"basic": basic, "camera": camera}[sys.argv[1]]()))
'''


def declared() -> list[Requirement]:
    """pyproject.toml's [project] dependencies."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [Requirement(r) for r in project["dependencies"]]


def lower_bound(req: Requirement) -> Version | None:
    bounds = [Version(s.version) for s in req.specifier if s.operator in (">=", "~=", "==")]
    return max(bounds) if bounds else None


def at_bound(version: str, bound: Version) -> bool:
    """``version`` is the declared lower bound itself (a bound must name the release that was tested:
    ``opencv-python>=4.8`` resolves to 4.8.0.74, so the bound reads 4.8.0.74)."""
    return Version(version) == bound


def clean_env(cert: str | None) -> dict[str, str]:
    """The environment of a user's installer: none of this machine's pip or uv settings but the CA bundle."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PIP_", "UV_")) and k not in ("PYTHONPATH", "VIRTUAL_ENV", "MUJOCO_GL",
                                                                "PYOPENGL_PLATFORM")}
    env.update(PIP_CONFIG_FILE=os.devnull, PIP_DISABLE_PIP_VERSION_CHECK="1", UV_NO_CONFIG="1")
    if cert:
        env["PIP_CERT"] = cert
        env.setdefault("SSL_CERT_FILE", cert)
    return env


def torch_pin(find_links: list[str]) -> str:
    """``torch==2.13.0`` exactly as a --find-links folder holds it (its local label, e.g. +cpu), so that no
    resolver can prefer the registry's CUDA build of the same version."""
    for folder in find_links:
        for wheel in sorted(Path(folder).glob(f"torch-{TORCH}*-cp{sys.version_info[0]}{sys.version_info[1]}-*.whl")):
            return f"torch=={wheel.name.split('-')[1]}"
    return f"torch=={TORCH}"


def run(cmd: list, env: dict, timeout: float, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def tail(text: str, lines: int = 25) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


def build_wheel(work: Path) -> Path:
    out = work / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out),
                    str(ROOT)], check=True, capture_output=True, timeout=600)
    (wheel,) = out.glob("robosuite_peg-*.whl")
    return wheel


def uv_binary(work: Path, env: dict, timeout: float) -> Path:
    """uv, installed from the registry with pip into a venv of the work folder."""
    found = shutil.which("uv")
    if found:
        return Path(found)
    tool = work / "uv-tool"
    subprocess.run([sys.executable, "-m", "venv", str(tool)], check=True, timeout=300)
    proc = run([tool / "bin" / "python", "-m", "pip", "install", "-q", "uv"], env, timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"uv is not installable from the registry:\n{tail(proc.stderr)}")
    return tool / "bin" / "uv"


def installed(py: Path, names: list[str], env: dict) -> dict[str, str | None]:
    code = ("import json, sys, importlib.metadata as m\n"
            "def v(n):\n    try:\n        return m.version(n)\n"
            "    except m.PackageNotFoundError:\n        return None\n"
            "print(json.dumps({n: v(n) for n in sys.argv[1:]}))")
    proc = run([py, "-c", code, *names], env, 120)
    return json.loads(proc.stdout)


def strategy(name: str, work: Path, wheel: Path, args, env: dict) -> dict:
    """Fresh venv, install, versions, smoke run: the record (``failures``, empty when it passed, and the figures)."""
    rec = {"strategy": name, "failures": []}
    venv = work / f"venv-{name}"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    # A user's pip is a recent one (the venv's bundled one is what this Python shipped with); not timed.
    proc = run([py, "-m", "pip", "install", "-q", "--upgrade", "pip"], env, args.timeout)
    if proc.returncode != 0:
        rec["failures"].append(f"pip upgrade failed:\n{tail(proc.stderr)}")
        return rec
    pin = torch_pin(args.find_links)
    constraints = work / "torch-constraint.txt"
    constraints.write_text(pin + "\n")
    links = [a for folder in args.find_links for a in ("--find-links", folder)]
    reqs = declared()
    t = time.perf_counter()
    if name == "newest":
        cmds = [[py, "-m", "pip", "install", "-c", constraints, *links, wheel]]
    else:
        uv = uv_binary(work, env, args.timeout)
        no_build = [a for r in reqs if canonicalize_name(r.name) != "torch" for a in ("--only-binary", r.name)]
        cmds = [[uv, "pip", "install", "--python", py, "--resolution", "lowest-direct", "-r", ROOT / "pyproject.toml",
                 "-c", constraints, *links, *no_build],
                [uv, "pip", "install", "--python", py, "--no-deps", wheel]]
    for cmd in cmds:
        proc = run(cmd, env, args.timeout)
        if proc.returncode != 0:
            shown = " ".join(map(str, cmd[:4]))
            rec["failures"].append(f"install failed: {shown} ...\n{tail(proc.stderr or proc.stdout)}")
            rec["install_s"] = time.perf_counter() - t
            return rec
    rec["install_s"] = time.perf_counter() - t
    rec["torch_pin"] = pin
    names = list(dict.fromkeys([*KEY_PACKAGES, *(canonicalize_name(r.name) for r in reqs), *OTHER_PACKAGES]))
    rec["versions"] = versions = installed(py, names, env)
    for r in reqs:
        got = versions.get(canonicalize_name(r.name))
        if got is None or not r.specifier.contains(got, prereleases=True):
            rec["failures"].append(f"{r.name}=={got} is outside the declared {r}")
        elif name == "oldest" and canonicalize_name(r.name) != "torch":
            bound = lower_bound(r)
            if bound is not None and not at_bound(got, bound):
                rec["failures"].append(f"{r.name} resolved to {got}, not the declared lower bound {bound} (no such "
                                       "release, or no wheel of it for this Python): the bound names no tested version")
    if versions.get("opencv-python-headless"):
        rec["failures"].append(f"opencv-python-headless=={versions['opencv-python-headless']} is a second owner of cv2")
    check = run([py, "-m", "pip", "check"], env, 300)
    rec["pip_check"] = check.returncode == 0
    if check.returncode != 0:
        rec["failures"].append(f"pip check:\n{tail(check.stdout)}")

    outside = work / f"smoke-{name}"
    outside.mkdir()
    script = outside / "smoke.py"
    script.write_text(SMOKE)
    rec["smoke"] = {}
    t = time.perf_counter()
    for mode, extra in (("basic", {}), ("camera", {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"})):
        try:
            proc = run([py, script, mode], {**env, **extra}, args.timeout, cwd=outside)
        except subprocess.TimeoutExpired:
            rec["failures"].append(f"smoke {mode}: timed out after {args.timeout:.0f} s")
            continue
        line = [s for s in proc.stdout.splitlines() if s.startswith("SMOKE ")]
        if proc.returncode != 0 or not line:
            rec["failures"].append(f"smoke {mode} failed:\n{tail(proc.stderr or proc.stdout)}")
        else:
            rec["smoke"][mode] = json.loads(line[-1][len("SMOKE "):])
    proc = run([venv / "bin" / "robosuite-peg", "--help"], env, 300, cwd=outside)
    rec["cli_help"] = proc.returncode == 0 and proc.stdout.startswith("usage: robosuite-peg")
    if not rec["cli_help"]:
        rec["failures"].append(f"robosuite-peg --help:\n{tail(proc.stderr or proc.stdout)}")
    rec["smoke_s"] = time.perf_counter() - t
    return rec


def report(rec: dict) -> None:
    ok = not rec["failures"]
    print(f"== {rec['strategy']}: {'PASS' if ok else 'FAIL'}")
    if "install_s" in rec:
        print(f"install (resolve, download, install): {rec['install_s']:7.1f} s wall")
    versions = rec.get("versions", {})
    if versions:
        print("resolved: " + ", ".join(f"{n}=={versions[n]}" for n in KEY_PACKAGES))
        rest = [n for n in versions if n not in KEY_PACKAGES]
        print("          " + ", ".join(f"{n}=={versions[n]}" for n in rest if versions[n]))
    smoke = rec.get("smoke", {})
    if "basic" in smoke:
        skipped = smoke["basic"]["modules_skipped"]
        rate = smoke["basic"]["steps_per_s"]
        print(f"smoke    : task reset + 20 random steps ({rate:.0f} steps/s after the first), every module imported "
              f"({len(skipped)} needing an extra skipped), SAC updates, TensorBoard, HDF5, MP4: pass")
    if "camera" in smoke:
        print(f"camera   : {smoke['camera']['camera']}")
    if "cli_help" in rec:
        print(f"cli      : robosuite-peg --help {'pass' if rec['cli_help'] else 'FAIL'}; "
              f"pip check {'pass' if rec['pip_check'] else 'FAIL'}; smoke {rec['smoke_s']:.1f} s wall")
    for failure in rec["failures"]:
        print("FAILURE  : " + failure)
    sys.stdout.flush()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--strategy", nargs="+", choices=STRATEGIES, default=list(STRATEGIES))
    links = os.environ.get("PIP_FIND_LINKS", "").split() or ["/opt/wheels"]
    parser.add_argument("--find-links", nargs="*", default=links,
                        help="where the torch 2.13.0 build comes from (default: $PIP_FIND_LINKS, else /opt/wheels)")
    parser.add_argument("--work", type=Path, default=None, help="work folder (default: a new temporary one)")
    parser.add_argument("--keep", action="store_true", help="keep the work folder (the venvs)")
    parser.add_argument("--json", type=Path, default=None, help="also write the records to this file")
    parser.add_argument("--timeout", type=float, default=1800, help="seconds per install or smoke command")
    args = parser.parse_args()
    args.find_links = [f for f in args.find_links if f and Path(f).is_dir()]
    work = args.work or Path(tempfile.mkdtemp(prefix="resolve_ranges-"))
    work.mkdir(parents=True, exist_ok=True)
    env = clean_env(os.environ.get("PIP_CERT"))
    print(f"declared : {', '.join(str(r) for r in declared())}")
    print(f"python   : {sys.version.split()[0]}; work folder {work}; torch from {args.find_links or 'the registry'}")
    records = []
    try:
        wheel = build_wheel(work)
        for name in args.strategy:
            try:
                rec = strategy(name, work, wheel, args, env)
            except (subprocess.SubprocessError, RuntimeError, OSError) as e:
                rec = {"strategy": name, "failures": [f"{type(e).__name__}: {e}"]}
            records.append(rec)
            report(rec)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(records, indent=1))
    print("summary  : " + "; ".join(f"{r['strategy']} {'PASS' if not r['failures'] else 'FAIL'}"
                                     f"{' (install %.0f s)' % r['install_s'] if 'install_s' in r else ''}"
                                     for r in records))
    return 0 if records and all(not r["failures"] for r in records) else 1


if __name__ == "__main__":
    sys.exit(main())
