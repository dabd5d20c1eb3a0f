"""The pipeline on a tiny preset: every stage's files, the report, resume by stage, and bad run directories."""

import hashlib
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
    sac=SACConfig(demo_episodes=1, total_steps=150, learning_starts=100, batch_size=32, eval_freq=0, checkpoint_freq=0, horizon=50),
    eval_episodes=2, reference_eval_episodes=1, scenarios=("random", "triangle"), workers=1,
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("pipeline") / "run"
    first = run_pipeline(run, TINY, progress=False, device="cpu", stop_after="fusion")
    data_id = _identity(run / "data" / "manifest.json")
    second = run_pipeline(run, TINY, progress=False, device="cpu")
    return run, first, second, data_id


def _identity(path):
    """Inode and content hash: the manifest is written atomically (tmp + rename), so a rewrite is a new inode
    even where the clock or the file system's time resolution would give it the same mtime."""
    return path.stat().st_ino, hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow  # runs the tiny pipeline (module fixture, ~60-80 s)
def test_pipeline_stops_after_a_stage_and_resumes_the_rest(tiny_run):
    run, first, second, data_id = tiny_run
    assert list(first["stages"]) == ["collect", "fusion"]
    assert list(second["stages"]) == ["collect", "fusion", "sac", "evaluate", "report"]
    # Finished stages were skipped: same records, dataset untouched.
    assert second["stages"]["collect"] == first["stages"]["collect"]
    assert second["stages"]["fusion"] == first["stages"]["fusion"]
    assert _identity(run / "data" / "manifest.json") == data_id
    assert all(s["done"] for s in second["stages"].values())


@pytest.mark.slow  # runs the tiny pipeline (module fixture, ~60-80 s)
def test_pipeline_results_and_report(tiny_run):
    run = tiny_run[0]
    results = json.loads((run / "results.json").read_text())
    assert list(results) == ["fusion_sac", "privileged_sac", "pose_ft_sac", "scripted", "random"]
    for name, per in results.items():  # the scripted and random references: reference_eval_episodes
        episodes = 1 if name in ("scripted", "random") else 2
        assert list(per) == ["random", "triangle"] and all(r["episodes"] == episodes for r in per.values())
    assert results["scripted"]["random"]["success_rate"] == 1.0
    for state in ("fusion", "privileged", "pose_ft"):
        assert (run / "sac" / state / "policy.zip").exists()
    report = (run / "report.md").read_text()
    assert "| **paper** (fused-state SAC) | 100 % | 84 % |" in report
    assert "scripted inserter" in report and "comparison.png" in report and (run / "comparison.png").exists()
    assert "robosuite-peg train-sac --state fusion --encoder" in report
    assert "2 episodes per scenario (1 for the scripted and random references)" in report
    assert "evaluate --policy random --scenario random triangle --episodes 1 " in report


@pytest.mark.slow  # runs the tiny pipeline (module fixture, ~60-80 s)
def test_pipeline_refuses_another_preset_or_changed_settings(tiny_run, tmp_path):
    run = tiny_run[0]
    with pytest.raises(ValueError, match="is a run of preset 'tiny', not 'quick'"):
        run_pipeline(run, "quick", progress=False)
    with pytest.raises(ValueError, match="the preset changed"):
        run_pipeline(run, replace(TINY, eval_episodes=3), progress=False)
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


@pytest.mark.slow  # runs the tiny pipeline (module fixture, ~60-80 s)
def test_paper_run_records_its_condition(tiny_run):
    run = tiny_run[0]
    state = json.loads((run / "pipeline.json").read_text())
    assert (state["condition"], state["task_kwargs"], state["config"]["condition"]) == ("paper", {}, "paper")
    report = (run / "report.md").read_text()
    assert "condition `paper`" in report and "Hole-position probe: none (the hole does not move" in report
    assert "--condition" not in report  # the default condition needs no flag
    results = json.loads((run / "results.json").read_text())
    assert {r["condition"] for per in results.values() for r in per.values()} == {"paper"}


def test_preset_with_condition_sets_every_stage():
    tight = TINY.with_condition("tight", {"clearance": 0.0005})
    assert (tight.condition, tight.task_kwargs) == ("tight", {"clearance": 0.0005})
    assert (tight.sac.condition, tight.sac.task_kwargs, tight.collect.condition) == ("tight", {"clearance": 0.0005}, "tight")
    assert tight.sac_config("privileged").condition == "tight" and tight.to_dict()["condition"] == "tight"
    with pytest.raises(ValueError, match="collects under condition 'uncertain'.*trains SAC under 'paper'"):
        replace(TINY, collect=replace(TINY.collect, condition="uncertain"))
    with pytest.raises(ValueError, match="condition='windy'"):
        TINY.with_condition("windy")
    with pytest.raises(ValueError, match=r"task kwargs \['seed'\] are unknown"):
        TINY.with_condition("paper", {"seed": 1})


@pytest.mark.slow  # collects under a condition (~4 s)
def test_pipeline_under_a_condition_records_it_and_refuses_another(tmp_path):
    run = tmp_path / "run"
    preset = replace(TINY, collect=replace(TINY.collect, samples=40, shard_size=40, episode_steps=5),
                     fusion=replace(TINY.fusion, max_batches=1))
    state = run_pipeline(run, preset, progress=False, device="cpu", stop_after="fusion", condition="uncertain")
    assert list(state["stages"]) == ["collect", "fusion"] and state["condition"] == "uncertain"
    assert json.loads((run / "data" / "manifest.json").read_text())["config"]["condition"] == "uncertain"
    metrics = json.loads((run / "fusion" / "metrics.json").read_text())
    assert metrics["condition"] == "uncertain" and "hole_xy_r2" in metrics["probe"]
    assert state["stages"]["fusion"]["summary"]["hole_xy_r2"] == metrics["probe"]["hole_xy_r2"]
    assert json.loads((run / "pipeline.json").read_text())["config"]["sac"]["condition"] == "uncertain"
    with pytest.raises(ValueError, match="is a run of condition 'uncertain', not 'paper': re-run with --condition uncertain"):
        run_pipeline(run, preset, progress=False, device="cpu")
    with pytest.raises(ValueError, match=r"is a run with task kwargs \{\}, not \{'clearance': 0.001\}"):
        run_pipeline(run, preset, progress=False, device="cpu", condition="uncertain", task_kwargs={"clearance": 0.001})
    again = run_pipeline(run, preset, progress=False, device="cpu", stop_after="fusion", condition="uncertain")
    assert again["stages"]["fusion"] == state["stages"]["fusion"]  # resumed: the finished stages are skipped


@pytest.mark.parametrize("value", [0, -3, 2.5, True, "10"])
def test_preset_rejects_bad_reference_eval_episodes(value):
    with pytest.raises(ValueError, match=rf"reference_eval_episodes={value!r} must be None or an integer >= 1"):
        replace(TINY, reference_eval_episodes=value)


def test_reference_policies_get_their_own_episode_count():
    assert (TINY.episodes_of("random"), TINY.episodes_of("scripted"), TINY.episodes_of("fusion_sac")) == (1, 1, 2)
    assert replace(TINY, reference_eval_episodes=None).episodes_of("random") == 2
