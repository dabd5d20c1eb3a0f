"""Examples and benchmarks run as a newcomer runs them (subprocess, from outside the repository), tiny budgets.

Each takes 10-60 s on 2 cores (an env build or two, a few dozen steps): all are ``slow``. They check the
script's exit status, that it printed its figures, and the files or values it promises.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(script: str, *args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOSUITE_PEG_")}
    proc = subprocess.run([sys.executable, str(ROOT / script), *args], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=timeout)
    assert proc.returncode == 0, f"{script} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc


def _number(pattern: str, text: str) -> float:
    match = re.search(pattern, text)
    assert match, f"{pattern!r} not in:\n{text}"
    return float(match.group(1))


def test_scripted_demo_solves_every_shape(tmp_path):
    out = tmp_path / "demo"
    _run("examples/scripted_demo.py", "--episodes", "1", "--out", str(out), cwd=tmp_path)
    episodes = json.loads((out / "episodes.json").read_text())
    assert [e["shape"] for e in episodes] == ["circle", "triangle", "square", "hexagon"]
    assert all(e["outcome"] == "success" and e["depth_mm"] > 30 for e in episodes), episodes
    for name in ("summary.txt", "episode_strip.png", "sample_rgb.png", "sample_depth.png"):
        assert (out / name).stat().st_size > 0, name


def test_admittance_demo_pushes_softer_than_osc(tmp_path):
    out = tmp_path / "adm"
    _run("examples/admittance_demo.py", "--hold-s", "0.5", "--out", str(out), cwd=tmp_path)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["admittance"]["steady_force_n"] < summary["osc"]["steady_force_n"]
    assert (out / "admittance_vs_osc.png").stat().st_size > 0


@pytest.mark.heavy
def test_env_speed_benchmark(tmp_path):
    proc = _run("benchmarks/env_speed.py", "--steps", "40", "--chunk", "20", cwd=tmp_path)
    assert _number(r"ratio camera / no camera :\s+([\d.]+)", proc.stdout) > 0
    assert _number(r"reset switching shape\s+:\s+([\d.]+) ms", proc.stdout) > 0
    assert _number(r"stock substep code:\s+([\d.]+)", proc.stdout) > 0


@pytest.mark.heavy
def test_controller_speed_benchmark(tmp_path):
    proc = _run("benchmarks/controller_speed.py", "--steps", "40", "--chunk", "20", cwd=tmp_path)
    assert _number(r"ratio controller cost admittance / OSC :\s+([\d.]+)", proc.stdout) > 0


@pytest.mark.heavy
def test_collect_speed_benchmark(tmp_path):
    proc = _run("benchmarks/collect_speed.py", "--samples", "40", cwd=tmp_path)
    assert _number(r"collector, 1 worker\s+:\s+([\d.]+) samples/s", proc.stdout) > 0
    assert _number(r"scaling 1 -> 2 workers, steady state\s+:\s+([\d.]+)x", proc.stdout) > 0


@pytest.mark.heavy
def test_fusion_speed_benchmark(tmp_path):
    proc = _run("benchmarks/fusion_speed.py", "--steps", "5", "--rounds", "1", cwd=tmp_path)
    assert _number(r"encoder latency, batch 1\s+:\s+([\d.]+) ms", proc.stdout) > 0
    assert _number(r"training, batch 32\s+:\s+([\d.]+) samples/s", proc.stdout) > 0


@pytest.mark.heavy
def test_sac_speed_benchmark(tmp_path):
    proc = _run("benchmarks/sac_speed.py", "--steps", "20", "--buffer", "300", "--state", "privileged", cwd=tmp_path)
    assert _number(r"env steps/s: old ([\d.]+)", proc.stdout) > 0


@pytest.mark.heavy
def test_fit_checks_benchmark(tmp_path):
    proc = _run("benchmarks/fit_checks.py", "--episodes", "1", "--clearances", "2", cwd=tmp_path)
    # The scripted inserter at 2 mm clearance: one episode per shape, all four succeed.
    row = next(line for line in proc.stdout.splitlines() if line.startswith(" 2.0 mm") and "%" in line)
    assert row.count("100 %") == 4, row


@pytest.mark.heavy
def test_contact_spikes_benchmark(tmp_path):
    proc = _run("benchmarks/contact_spikes.py", "--episodes", "1", "--shapes", "circle,square", cwd=tmp_path)
    ratios = re.findall(r"circle max / square max: impact ([\d.]+)x", proc.stdout)
    assert len(ratios) == 2 and float(ratios[1]) < 1.5, proc.stdout  # native CCD first, then libccd (the model's)


@pytest.mark.heavy
def test_force_realism_benchmark(tmp_path):
    proc = _run("benchmarks/force_realism.py", "--episodes", "1", "--speed-steps", "20", cwd=tmp_path)
    assert _number(r"controller cost per step / OSC's\s+<= 1.2\s+[\d.]+\s+([\d.]+)", proc.stdout) > 0


@pytest.mark.heavy
@pytest.mark.ray  # starts an embedded Ray (twice)
def test_engine_speed_benchmark(tmp_path):
    # 1 500 s: Ray's workers run niced, so on a loaded machine they starve (2026-12-17, three SAC runs on the
    # 2 cores: 697 s for this call, 61 s of it CPU; 600 s timed out in a fresh-clone run of the suite).
    proc = _run("benchmarks/engine_speed.py", "--samples", "16", "--noop-tasks", "20", cwd=tmp_path, timeout=1500)
    assert _number(r"ray / local, 1 worker\s+: whole call\s+([\d.]+)", proc.stdout) > 0
    assert _number(r"per-task overhead, no-op unit, 2 workers: local pool\s+([\d.]+) ms", proc.stdout) > 0
