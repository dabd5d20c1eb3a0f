"""The pipeline on a tiny preset: every stage's files, the report, resume by stage, and bad run directories."""

import json
from dataclasses import replace

import pytest

from robosuite_peg.exploration import CollectConfig
from robosuite_peg.fusion import TrainConfig
from robosuite_peg.pipeline import PRESETS, Preset, run_pipeline
from robosuite_peg.rl import SACConfig

TINY = Preset(
    name="tiny", description="test preset",
    collect=CollectConfig(samples=40, seed=0, shard_size=20, episode_steps=20),
    fusion=TrainConfig(epochs=1, batch_size=16, max_batches=2),
    sac=SACConfig(total_steps=150, learning_starts=100, batch_size=32, eval_freq=0, checkpoint_freq=0, horizon=50),
    eval_episodes=1, scenarios=("random", "triangle"), workers=1,
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("pipeline") / "run"
    first = run_pipeline(run, TINY, progress=False, device="cpu", stop_after="fusion")
    data_mtime = (run / "data" / "manifest.json").stat().st_mtime_ns
    second = run_pipeline(run, TINY, progress=False, device="cpu")
    return run, first, second, data_mtime


def test_pipeline_stops_after_a_stage_and_resumes_the_rest(tiny_run):
    run, first, second, data_mtime = tiny_run
    assert list(first["stages"]) == ["collect", "fusion"]
    assert list(second["stages"]) == ["collect", "fusion", "sac", "evaluate", "report"]
    # Finished stages were skipped: same records, dataset untouched.
    assert second["stages"]["collect"] == first["stages"]["collect"]
    assert second["stages"]["fusion"] == first["stages"]["fusion"]
    assert (run / "data" / "manifest.json").stat().st_mtime_ns == data_mtime
    assert all(s["done"] for s in second["stages"].values())


def test_pipeline_results_and_report(tiny_run):
    run = tiny_run[0]
    results = json.loads((run / "results.json").read_text())
    assert list(results) == ["fusion_sac", "privileged_sac", "pose_ft_sac", "scripted", "random"]
    for per in results.values():
        assert list(per) == ["random", "triangle"] and all(r["episodes"] == 1 for r in per.values())
    assert results["scripted"]["random"]["success_rate"] == 1.0
    for state in ("fusion", "privileged", "pose_ft"):
        assert (run / "sac" / state / "policy.zip").exists()
    report = (run / "report.md").read_text()
    assert "| **paper** (fused-state SAC) | 100 % | 84 % |" in report
    assert "scripted inserter" in report and "comparison.png" in report and (run / "comparison.png").exists()
    assert "robosuite-peg train-sac --state fusion --encoder" in report


def test_pipeline_refuses_another_preset_or_changed_settings(tiny_run, tmp_path):
    run = tiny_run[0]
    with pytest.raises(ValueError, match="is a run of preset 'tiny', not 'quick'"):
        run_pipeline(run, "quick", progress=False)
    with pytest.raises(ValueError, match="the preset changed"):
        run_pipeline(run, replace(TINY, eval_episodes=2), progress=False)
    (tmp_path / "other.txt").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        run_pipeline(tmp_path, TINY, progress=False)
    with pytest.raises(ValueError, match="valid presets"):
        run_pipeline(tmp_path / "new", "huge", progress=False)


def test_presets_are_consistent():
    quick, paper = PRESETS["quick"], PRESETS["paper"]
    assert paper.collect.samples == 110_000 and quick.eval_episodes == paper.eval_episodes == 50
    assert quick.sac.shape == paper.sac.shape == "square" and quick.sac.state == "fusion"
    for preset in (quick, paper):
        assert json.loads(json.dumps(preset.to_dict()))["name"] == preset.name
