"""Packaging: one metadata source, ranges for users and a lock for make setup, one cv2, a wheel that installs,
ranges that resolve from the registry to what was tested."""

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]


def _lock() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            req = Requirement(line)
            (spec,) = req.specifier
            assert spec.operator == "==", f"constraints.txt pins exact versions: {line}"
            pins[req.name.lower().replace("_", "-")] = Version(spec.version)
    return pins


def _requirements(extra: str | None = None) -> list[Requirement]:
    items = PROJECT["dependencies"] if extra is None else PROJECT["optional-dependencies"][extra]
    return [Requirement(r) for r in items]


def test_pyproject_is_the_one_metadata_source():
    assert PROJECT["name"] == "robosuite_peg" and Version(PROJECT["version"])
    assert PROJECT["scripts"]["robosuite-peg"] == "robosuite_peg.cli:main"
    assert set(PROJECT["optional-dependencies"]) >= {"dev", "ray"}
    package_data = PYPROJECT["tool"]["setuptools"]["package-data"]["robosuite_peg"]
    assert set(package_data) == {"models/assets/*.xml", "controllers/*.json"}
    # setup.py is the shim the design card asks for: no metadata of its own.
    shim = (ROOT / "setup.py").read_text()
    assert "setup()" in shim and not any(k in shim for k in ("version=", "install_requires", "name=", "packages="))


def test_library_ranges_not_pins_and_the_lock_satisfies_them():
    lock = _lock()
    by_name = {r.name.lower(): r for r in _requirements()}
    # Ranges for library users (an exact pin fights every other package's pins).
    for name, req in by_name.items():
        assert not any(s.operator in ("==", "===") for s in req.specifier), f"{name} is pinned: {req}"
    assert by_name["robosuite"].specifier.contains("1.5.2") and not by_name["robosuite"].specifier.contains("1.6.0")
    assert by_name["mujoco"].specifier.contains("3.3.7") and not any(by_name["mujoco"].specifier.contains(v) for v in ("3.4.0", "3.17.0", "4.0.0"))
    (ray,) = _requirements("ray")
    assert ray.name == "ray" and ray.specifier.contains("2.9.0") and not ray.specifier.contains("3.0.0")
    # make setup's exact versions lie inside every declared range.
    for req in [*_requirements(), *_requirements("dev"), *_requirements("ray"), *_requirements("onnx")]:
        name = req.name.lower().replace("_", "-")
        assert name in lock, f"{name} is not in constraints.txt"
        assert req.specifier.contains(lock[name]), f"constraints.txt {name}=={lock[name]} is outside {req}"
    assert (lock["robosuite"], lock["mujoco"], lock["ray"], lock["torch"]) == \
        (Version("1.5.2"), Version("3.3.7"), Version("2.60.0"), Version("2.13.0"))


# Dependencies that may go without a lower or an upper bound, each with its reason (none at present: every
# range is what benchmarks/resolve_ranges.py resolved and ran, from its oldest to its newest).
UNBOUNDED_ALLOWED: dict[str, str] = {}


def test_every_dependency_has_a_lower_and_an_upper_bound():
    for req in _requirements():
        ops = {s.operator for s in req.specifier}
        lower = bool(ops & {">=", ">", "~=", "=="})
        upper = bool(ops & {"<", "<=", "~=", "=="})
        if not (lower and upper):
            assert req.name in UNBOUNDED_ALLOWED, f"{req} needs both bounds (or an UNBOUNDED_ALLOWED reason)"
    assert set(UNBOUNDED_ALLOWED) <= {r.name for r in _requirements()}, "UNBOUNDED_ALLOWED names an undeclared one"


def test_makefile_installs_the_lock_and_reruns_when_it_changes():
    makefile = (ROOT / "Makefile").read_text()
    assert "$(STAMP): pyproject.toml setup.py constraints.txt" in makefile
    assert '-c constraints.txt -e ".[dev,ray,onnx,lerobot]"' in makefile
    assert 'test-fast:' in makefile and '-m "not slow and not ray"' in makefile
    # torch first (the local CPU build), before the package resolves its ranges.
    assert makefile.index("install -q torch==2.13.0") < makefile.index("-c constraints.txt -e")


def _cv2_owners() -> list[str]:
    owners = []
    for dist in metadata.distributions():
        files = dist.files or []
        if any(str(f).replace("\\", "/") == "cv2/__init__.py" for f in files):
            owners.append(dist.metadata["Name"])
    return sorted(owners)


def test_one_distribution_owns_cv2_and_it_is_robosuites():
    names = {Requirement(r).name.lower() for r in PROJECT["dependencies"]}
    assert "opencv-python-headless" not in names and "opencv-python" in names
    robosuite_needs = {Requirement(r).name.lower() for r in metadata.requires("robosuite") or []}
    assert "opencv-python" in robosuite_needs  # why we list the same one (pyproject.toml comment)
    assert _cv2_owners() == ["opencv-python"]
    assert "opencv-python-headless" not in _lock()


def _site_view(tmp_path: Path) -> Path:
    """A folder of links to the dev venv's installed distributions, robosuite_peg's own entries left out."""
    site = Path(sysconfig.get_paths()["purelib"])
    view = tmp_path / "deps"
    view.mkdir()
    for entry in site.iterdir():
        name = entry.name.lower()
        if name.startswith(("robosuite_peg", "__editable__", "_robosuite_peg")) or name.endswith((".pth", ".egg-link")):
            continue
        (view / entry.name).symlink_to(entry)
    return view


@pytest.mark.slow
@pytest.mark.heavy
def test_wheel_installs_into_a_fresh_venv_against_the_ranges(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(wheels),
                    str(ROOT)], check=True, capture_output=True, timeout=300)
    (wheel,) = wheels.glob("robosuite_peg-*.whl")
    assert wheel.name.startswith(f"robosuite_peg-{PROJECT['version']}-")
    names = zipfile.ZipFile(wheel).namelist()
    assert "robosuite_peg/models/assets/peg_arena.xml" in names and "robosuite_peg/controllers/admittance.json" in names
    assert not any(n.startswith(("tests/", "examples/", "benchmarks/")) for n in names)

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    # The dependencies already installed here are visible to the new venv (no download), robosuite_peg is not.
    (Path(purelib) / "deps.pth").write_text(str(_site_view(tmp_path)) + "\n")
    # No pip config or PIP_* settings (this machine's find-links would offer wheels): only what is installed.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH" and not k.startswith("PIP_")}
    env["PIP_CONFIG_FILE"] = os.devnull
    # --no-index: pip must resolve the wheel's ranges against what is installed, or fail.
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-index",
                           "--no-build-isolation", str(wheel)], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert (Path(purelib) / "robosuite_peg" / "models" / "assets" / "peg_arena.xml").is_file()

    outside = tmp_path / "elsewhere"
    outside.mkdir()
    code = ("import robosuite, robosuite_peg; print(robosuite_peg.__file__); print(robosuite_peg.__version__); "
            "env = robosuite.make('PegInHoleMultiShape', robots='UR5e', use_camera_obs=False, "
            "has_offscreen_renderer=False, seed=0); obs = env.reset(); print(obs['peg_pose'].shape)")
    run = subprocess.run([str(py), "-c", code], cwd=outside, capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    where, version, shape = run.stdout.strip().splitlines()[-3:]
    assert where.startswith(purelib) and version == PROJECT["version"] and shape == "(6,)"
    cli = subprocess.run([str(venv / "bin" / "robosuite-peg"), "--version"], cwd=outside, capture_output=True,
                         text=True, env=env, timeout=300)
    assert cli.returncode == 0 and cli.stdout.strip() == f"robosuite-peg {PROJECT['version']}" and cli.stderr == ""


@pytest.mark.slow
@pytest.mark.heavy
def test_ranges_resolve_from_the_registry_and_build_the_task(tmp_path):
    # Both ends of the ranges, from the registry as a user's installer resolves them (needs the registry;
    # minutes on 2 cores, more with cold download caches): a fresh venv each, the task built and stepped in it.
    out = tmp_path / "records.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "resolve_ranges.py"), "--strategy", "newest",
                           "oldest", "--json", str(out)], capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    records = {r["strategy"]: r for r in json.loads(out.read_text())}
    assert set(records) == {"newest", "oldest"}
    by_name = {r.name.lower(): r for r in _requirements()}
    for name, rec in records.items():
        assert rec["failures"] == [], (name, rec["failures"])
        versions = {k: Version(v) for k, v in rec["versions"].items() if v}
        assert by_name["mujoco"].specifier.contains(versions["mujoco"]) and versions["mujoco"] < Version("3.4"), name
        assert versions["robosuite"].release[:2] == (1, 5), name
        assert versions["torch"].public == "2.13.0", name
        assert rec["smoke"]["basic"] and rec["cli_help"] and rec["pip_check"], name
    # The oldest set is every declared lower bound (resolve_ranges.py fails otherwise; checked here too).
    oldest = records["oldest"]["versions"]
    for req in _requirements():
        lower = [s.version for s in req.specifier if s.operator == ">="]
        name = canonicalize_name(req.name)
        if name != "torch" and lower:
            assert Version(oldest[name]) == Version(lower[0]), (req, oldest[name])
