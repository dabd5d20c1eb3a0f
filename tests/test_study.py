"""The ablation study: a tiny study end to end, killed after 2 trials and resumed; bad input; the estimate."""

import hashlib
import json
import os
import subprocess
import sys
from dataclasses import replace

import pytest

from robosuite_peg.study import (
    KILL_AFTER_ENV,
    KILL_EXIT_CODE,
    PRESETS,
    PROBES,
    estimate,
    format_estimate,
    resolve_study_config,
    run_study,
    trial_dir,
)

TINY = {
    "preset": "smoke",
    "conditions": ["paper"],
    "states": ["fusion", "pose_ft"],
    "seeds": [0, 1],
    "collect": {"samples": 60, "shard_size": 60, "episode_steps": 15},
    "fusion": {"epochs": 1, "batch_size": 16, "max_batches": 2},
    "sac": {"demo_episodes": 1, "total_steps": 120, "learning_starts": 60, "batch_size": 32, "horizon": 40, "eval_freq": 60, "eval_episodes": 1},
    "checkpoint": "best",
    "eval_episodes": 2,
    "probes": ["hole_15mm"],
    "probe_episodes": 1,
    "workers": 1,
    "n_boot": 500,
}


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """Run the tiny study in a subprocess that exits after 2 trials (the kill hook), then resume it here."""
    root = tmp_path_factory.mktemp("study")
    cfg_file = root / "tiny.json"
    cfg_file.write_text(json.dumps(TINY))
    out = root / "run"
    env = {**os.environ, KILL_AFTER_ENV: "2"}
    cmd = [sys.executable, "-m", "robosuite_peg", "study", "--config", str(cfg_file), "--out", str(out), "--device",
           "cpu", "--quiet"]
    killed = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    config = resolve_study_config(None, cfg_file)
    results = sorted(out.glob("*/trials/*/seed-*/result.json"))
    before = {p: _sha(p) for p in results}
    state_before = json.loads((out / "study_state.json").read_text())
    study = run_study(out, config, progress=False, device="cpu")
    return out, config, killed, before, state_before, study


@pytest.mark.slow
def test_killed_study_resumes_without_rerunning_finished_trials(tiny_study):
    out, config, killed, before, state_before, _ = tiny_study
    assert killed.returncode == KILL_EXIT_CODE, killed.stderr[-2000:]
    assert len(before) == 2 and len(state_before["trial_runs"]) == 2  # exactly two trials ran before the "kill"
    state = json.loads((out / "study_state.json").read_text())
    keys = [r["key"] for r in state["trial_runs"]]
    assert sorted(keys) == sorted(f"paper/{s}/seed-{k}" for s in ("fusion", "pose_ft") for k in (0, 1))
    assert len(set(keys)) == 4  # every trial ran exactly once, over both processes
    for path, sha in before.items():
        assert _sha(path) == sha  # the finished trials' results are untouched (same run_id, same content)
    # The dataset and the encoder of the first process were reused, not redone.
    assert state["stages"]["data/paper"] == state_before["stages"]["data/paper"]
    assert state["stages"]["encoder/paper/fusion"] == state_before["stages"]["encoder/paper/fusion"]
    again = run_study(out, config, progress=False, device="cpu")  # all finished: nothing runs
    assert len(json.loads((out / "study_state.json").read_text())["trial_runs"]) == 4
    assert again == json.loads((out / "study.json").read_text())


@pytest.mark.slow
def test_study_json_layout_and_report(tiny_study):
    out, config, _, _, _, study = tiny_study
    saved = json.loads((out / "study.json").read_text())
    assert saved == study and saved["format"] == "robosuite_peg.study" and saved["preset"] == "smoke"
    assert saved["config"]["states"] == ["fusion", "pose_ft"]
    for state in ("fusion", "pose_ft"):
        e = saved["conditions"]["paper"][state]
        assert set(e["seeds"]) == {"0", "1"}
        for s in e["seeds"].values():
            assert s["episodes"] == 2 and 0 <= s["success_rate"] <= 1 and len(s["success_ci95"]) == 2
            assert s["train_timesteps"] == 120  # equal budgets
            assert 0 <= s["inserted_rate"] <= 1 - s["success_rate"]
        assert e["inserted_mean"] == pytest.approx(sum(s["inserted_rate"] for s in e["seeds"].values()) / 2)
        lo, hi = e["success_ci95"]
        assert lo <= e["success_mean"] <= hi
        assert e["success_mean"] == pytest.approx(sum(s["success_rate"] for s in e["seeds"].values()) / 2)
        assert set(e["probes"]) == {"hole_15mm"}
    comp = saved["comparisons"]["paper"]
    assert set(comp) == {"pose_ft"} and comp["pose_ft"]["reference"] == "fusion"
    c = comp["pose_ft"]
    assert c["diff"] == pytest.approx(saved["conditions"]["paper"]["fusion"]["success_mean"]
                                      - saved["conditions"]["paper"]["pose_ft"]["success_mean"])
    assert 0 <= c["p_value"] <= 1 and c["pairs"] == 4 and "hole_15mm" in c["probes"]
    # Paired: every state and seed met the same episode seeds, and the probe moved the hole by 15 mm.
    results = [json.loads((trial_dir(out, "paper", s, k) / "result.json").read_text())
               for s in ("fusion", "pose_ft") for k in (0, 1)]
    assert len({tuple(r["scenarios"]["random"]["episode_seeds"]) for r in results}) == 1
    for r in results:  # the outcome classes of the episodes, counted
        sc = r["scenarios"]["random"]
        assert sum(sc["outcome_counts"].values()) == sc["episodes"] and sc["outcome_counts"]["success"] == sum(sc["outcomes"])
    probe_eps = json.loads((trial_dir(out, "paper", "pose_ft", 0) / "eval" / "probe-hole_15mm" / "random" /
                            "episodes.json").read_text())
    assert probe_eps["probe"] == {"hole_offset_m": [0.015, 0.0]}
    # checkpoint "best": each trial evaluated its best periodic evaluation (best/best.json names it)
    trial = trial_dir(out, "paper", "pose_ft", 0)
    assert json.loads((trial / "sac" / "best" / "best.json").read_text())["timesteps"] in (60, 120)
    main = json.loads((trial / "eval" / "main" / "results.json").read_text())
    assert main["pose_ft_sac"]["random"]["checkpoint"] == "best"
    assert "best periodic evaluation by success rate" in (out / "study.md").read_text()
    assert probe_eps["records"][0]["hole_pose"][0] == pytest.approx(-0.06 + 0.015)
    report = (out / "study.md").read_text()
    assert "# Ablation study `smoke`" in report and "McNemar" in report and "(`pose_ft`)" in report
    assert "in the hole, no success |" in report
    assert "paper's fused-state SAC (1 seed, 50 episodes) | 100 %" in report
    assert (out / "success_paper.png").stat().st_size > 1000 and (out / "robustness.png").stat().st_size > 1000


@pytest.mark.slow
def test_study_refuses_another_study_directory(tiny_study, tmp_path):
    out, config, *_ = tiny_study
    with pytest.raises(ValueError, match="is a study of preset 'smoke', not 'quick'"):
        run_study(out, "quick", progress=False)
    with pytest.raises(ValueError, match="with other settings .*eval_episodes"):
        run_study(out, replace(config, eval_episodes=3), progress=False)
    (tmp_path / "pipe").mkdir()
    (tmp_path / "pipe" / "pipeline.json").write_text("{}")
    with pytest.raises(ValueError, match="is a pipeline run"):
        run_study(tmp_path / "pipe", config, progress=False)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x.txt").write_text("x")
    with pytest.raises(ValueError, match="not empty and holds no study_state.json"):
        run_study(tmp_path / "full", config, progress=False)


@pytest.mark.parametrize("sets, match", [
    (["states=[\"fusion\",\"sonar\"]"], r"state='sonar'; valid states are \['fusion'"),
    (["conditions=[\"windy\"]"], r"condition='windy'; valid conditions are \['paper', 'uncertain', 'tight', 'moving_hole', 'tight_fit', 'randomized'\]"),
    (["probes=[\"earthquake\"]"], r"probe='earthquake'; valid probes are \['hole_5mm'"),
    (["seeds=[0, 0]"], r"seeds=\[0, 0\] repeats a value"),
    (["eval_episodes=0"], r"eval_episodes=0 must be an integer >= 1"),
    (["bogus=1"], r"unknown key 'bogus'; valid keys"),
    (["checkpoint=\"last\""], r"study checkpoint='last'; valid checkpoints are \['final', 'best'\]"),
    (["checkpoint=\"best\"", "sac.eval_freq=0"], r"checkpoint='best' needs periodic evaluations.*eval_freq=0 must be > 0"),
])
def test_study_config_bad_fields_name_the_valid_values(sets, match):
    with pytest.raises(ValueError, match=match):
        resolve_study_config("quick", None, sets)


def test_study_presets_unknown_and_file(tmp_path):
    with pytest.raises(ValueError, match=r"study preset='huge'; valid presets are \['full', 'quick', 'randomized', 'randomized-search', 'reliable-paper', 'reliable-uncertain', 'smoke', 'tight', 'zero-shot'\]"):
        resolve_study_config("huge")
    f = tmp_path / "s.yaml"
    f.write_text("preset: quick\nseeds: [3, 4, 5]\nsac: {total_steps: 8000}\n")
    c = resolve_study_config(None, f, ["eval_episodes=6"])
    assert (c.name, c.seeds, c.sac.total_steps, c.eval_episodes) == ("quick", (3, 4, 5), 8000, 6)
    f.write_text("preset: quick\nsac: {totl_steps: 8000}\n")
    with pytest.raises(ValueError, match="unknown key 'sac.totl_steps'"):
        resolve_study_config(None, f)
    with pytest.raises(ValueError, match="give --preset"):
        resolve_study_config(None)


def test_quick_preset_covers_the_issue_and_its_estimate_adds_up():
    quick, full = PRESETS["quick"], PRESETS["full"]
    assert {"fusion", "pose_ft", "privileged"} <= set(quick.states) and len(quick.seeds) >= 3
    assert {"paper", "uncertain"} <= set(quick.conditions)
    # 10K steps trained no fused policy to any success (measured): the budget stays where the pipeline learned.
    assert quick.sac.total_steps >= 30_000
    est = estimate(quick)
    assert est["total_s"] == est["collect_s"] + est["fusion_s"] + est["trials_s"] > 0
    assert est["trials"] == len(quick.trials()) == 18 and est["trials_s"] >= est["trial_cpu_s"] / est["workers"] - 1
    assert set(full.states) == {"fusion", "fusion_no_ft", "vision_ft", "pose_ft", "privileged"}
    assert full.eval_episodes == 50 and full.sac.total_steps == 100_000 and set(full.probes) == set(PROBES)
    assert full.encoder_kinds() == ("fusion", "vision") and quick.encoder_kinds() == ("fusion",)
    # Every trial of a preset has the same SAC budget whatever its state (equal budgets by construction).
    steps = {quick.sac_config(c, s, k).total_steps for c, s, k in quick.trials()}
    assert steps == {quick.sac.total_steps}


def test_more_workers_than_cores_share_them_in_the_estimate():
    # 3 equal trials: 3 workers on 3 cores take one trial's time, on 2 cores 1.5x that (each runs at 2/3 speed),
    # 2 workers on 2 cores two rounds; the datasets are collected on at most one process per core.
    config = replace(PRESETS["reliable-uncertain"], states=("fusion_hole",))
    wide, shared, two = (estimate(config, workers=w, cores=c) for w, c in ((3, 3), (3, 2), (2, 2)))
    assert wide["trials"] == 3 and wide["cores"] == 3 and shared["cores"] == 2
    assert shared["trials_s"] == pytest.approx(1.5 * wide["trials_s"], abs=1)
    assert two["trials_s"] == pytest.approx(2 * wide["trials_s"], abs=1)
    assert shared["collect_s"] == two["collect_s"] == pytest.approx(1.5 * wide["collect_s"], abs=1)
    assert "3 workers on 2 cores" in format_estimate(config, shared)


def test_a_study_samples_actions_in_its_evaluations_when_asked_and_keeps_old_hashes():
    plain = PRESETS["reliable-uncertain"]
    assert "stochastic" not in plain.to_dict() and plain.stochastic is False  # earlier studies keep their hash
    sampled = replace(plain, stochastic=True)
    assert sampled.to_dict()["stochastic"] is True and sampled.to_dict() != plain.to_dict()
    with pytest.raises(ValueError, match="study stochastic='yes' must be true or false"):
        replace(plain, stochastic="yes")


def test_the_estimate_counts_the_recipes_demonstrations():
    from robosuite_peg.study.estimate import SMOKE_TIMINGS

    config = replace(PRESETS["reliable-uncertain"], states=("fusion_hole",), seeds=(0,))
    plain = estimate(replace(config, sac=replace(config.sac, recipe="paper")))
    demos = estimate(replace(config, sac=replace(config.sac, recipe="demos", demo_episodes=100)))
    per_episode = SMOKE_TIMINGS["eval_steps_per_episode"] * SMOKE_TIMINGS["eval_s_per_step"]["camera"]
    assert demos["trial_cpu_s"] - plain["trial_cpu_s"] == pytest.approx(100 * per_episode, abs=1)


def test_probe_settings_under_each_condition():
    from robosuite_peg.environments.peg_in_hole import REAL_WRIST_FT_NOISE

    kwargs, probe = PROBES["ft_noise_x4"].settings("uncertain")
    assert kwargs == {} and probe["sensor_noise"]["ft"] == pytest.approx([4 * v for v in REAL_WRIST_FT_NOISE])
    kwargs, probe = PROBES["clearance_0.2mm"].settings("paper")
    assert kwargs == {"clearance": 0.0002} and probe == {}
    assert PROBES["hole_10mm_diag"].settings("paper")[1]["hole_offset_m"] == pytest.approx([0.00707, 0.00707])


def test_the_hole_loss_applies_only_to_the_conditions_whose_hole_moves():
    from robosuite_peg.study import encoder_config

    c = resolve_study_config("quick", None, ["fusion.hole_weight=1.0"])
    assert c.fusion.hole_weight == 1.0
    assert encoder_config(c.fusion, "uncertain").hole_weight == 1.0
    assert encoder_config(c.fusion, "moving_hole").hole_weight == 1.0
    for fixed in ("paper", "tight_fit"):  # no moving hole to learn: the paper's network
        assert encoder_config(c.fusion, fixed) == replace(c.fusion, hole_weight=0.0)
    with pytest.raises(ValueError, match="hole_weight=-1.0 must be a finite number >= 0"):
        resolve_study_config("quick", None, ["fusion.hole_weight=-1.0"])
    # The head's target and fit go with the head: a fixed hole's encoder has neither (not a refused config).
    head = resolve_study_config("quick", None, ["fusion.hole_weight=1", 'fusion.hole_target="aim"', 'fusion.hole_fit="ridge"'])
    assert encoder_config(head.fusion, "uncertain") == head.fusion
    assert encoder_config(head.fusion, "paper") == replace(head.fusion, hole_weight=0.0, hole_target="hole", hole_fit="sgd")


def test_the_aim_head_setting_reaches_the_study_and_leaves_old_config_hashes_alone():
    from robosuite_peg.pipeline import get_preset
    from robosuite_peg.study import _config_sha

    plain = resolve_study_config("quick", None, None)
    assert "hole_target" not in plain.to_dict()["fusion"] and "init_from" not in plain.to_dict()["fusion"]
    assert "hole_target" not in get_preset("quick").to_dict()["fusion"]
    aim = resolve_study_config("quick", None, ["fusion.hole_weight=1", 'fusion.hole_target="aim"'])
    assert aim.fusion.hole_target == "aim" and aim.to_dict()["fusion"]["hole_target"] == "aim"
    assert _config_sha(aim) != _config_sha(replace(aim, fusion=replace(aim.fusion, hole_target="hole")))
    with pytest.raises(ValueError, match=r"hole_target='tip'; valid targets are \['hole', 'aim', 'relative'\]"):
        resolve_study_config("quick", None, ['fusion.hole_target="tip"'])


def test_the_hole_estimate_state_needs_the_hole_loss_and_a_moving_hole():
    ok = resolve_study_config("quick", None, ["fusion.hole_weight=1", 'conditions=["uncertain","moving_hole"]',
                                              'states=["fusion_hole","fusion"]'])
    assert ok.states == ("fusion_hole", "fusion")
    with pytest.raises(ValueError, match=r"state 'fusion_hole' needs encoders trained with the auxiliary hole loss, "
                                         r"but fusion.hole_weight is 0"):
        resolve_study_config("quick", None, ['conditions=["uncertain"]', 'states=["fusion_hole"]'])
    with pytest.raises(ValueError, match=r"the hole of condition\(s\) \['paper'\] does not move"):
        resolve_study_config("quick", None, ["fusion.hole_weight=1", 'states=["fusion_hole"]'])


def test_study_task_kwargs_reach_every_trial_and_keep_old_config_hashes():
    from robosuite_peg.study import _config_sha

    plain = resolve_study_config("quick", None, None)
    assert "task_kwargs" not in plain.to_dict()  # the default: a study from before the field hashes as it did
    leash = resolve_study_config("quick", None, ['task_kwargs={"reference_lead_m": 0.01}'])
    assert leash.task_kwargs == {"reference_lead_m": 0.01} and _config_sha(leash) != _config_sha(plain)
    for cond, state, seed in leash.trials():
        assert leash.sac_config(cond, state, seed).task_kwargs == {"reference_lead_m": 0.01}
    assert plain.sac_config("uncertain", "fusion", 0).task_kwargs == {}
    with pytest.raises(ValueError, match=r"task_kwargs=\[1\]: expected a mapping"):
        resolve_study_config("quick", None, ["task_kwargs=[1]"])
    with pytest.raises(ValueError, match="not_a_kwarg"):
        resolve_study_config("quick", None, ['task_kwargs={"not_a_kwarg": 1}'])


def test_a_trial_trains_and_evaluates_under_the_study_task_kwargs(tmp_path, monkeypatch):
    """run_trial hands the study's kwargs to training (in the SAC config) and to every evaluation, probes on top."""
    import importlib

    import robosuite_peg.study.trials as trials

    # The modules (the package ``robosuite_peg.rl`` exports functions of the same names).
    rl_evaluate = importlib.import_module("robosuite_peg.rl.evaluate")
    rl_train = importlib.import_module("robosuite_peg.rl.train")

    config = resolve_study_config("smoke", None, ['task_kwargs={"reference_lead_m": 0.01}'])
    calls = []
    monkeypatch.setattr(rl_train, "train_sac", lambda run, cfg, **kw: calls.append(("train", cfg.task_kwargs)) or {
        "timesteps": 1, "episodes": 1, "train_success_rate_last20": 0.0, "first_success_episode": None})
    monkeypatch.setattr(rl_evaluate, "evaluate", lambda run, **kw: calls.append(("eval", kw["task_kwargs"])))
    monkeypatch.setattr(trials, "_outcomes", lambda folder, scenario: {"steps": [1]})  # where run_trial reads it
    probes = [("clearance_1mm", {"clearance": 0.001}, {})]
    sac = config.sac_config("uncertain", "pose_ft", 0).to_dict()
    (tmp_path / "t").mkdir()  # train_sac makes the trial's folder; the stand-in does not
    trials.run_trial(str(tmp_path / "t"), "k", "sha", sac, None, ("random",), 2, probes, 2, 0, "cpu")
    assert calls == [("train", {"reference_lead_m": 0.01}), ("eval", {"reference_lead_m": 0.01}),
                     ("eval", {"reference_lead_m": 0.01, "clearance": 0.001})]


def test_a_trials_scenario_numbers_are_the_evaluators(tmp_path):
    """``result.json``'s per-scenario numbers come from rl.evaluate.summarize (one summariser): np.median's
    median of the peak forces (the mean of the middle two for an even count), the evaluator's Wilson interval."""
    from robosuite_peg.rl.evaluate import summarize
    from robosuite_peg.study.trials import _outcomes

    def record(seed, outcome, peak):
        success = outcome == "success"
        return {"seed": seed, "outcome": outcome, "success": success, "success_end": success, "success_mean": success,
                "steps": 50 + seed, "peak_force_n": peak, "peak_force_10hz_n": peak, "mean_force_n": 1.0,
                "impulse_ns": 0.5, "final_depth_mm": 30.0 if success else 5.0, "cumulative_reward": 10.0,
                "time_above_n": {"10": 0.0}, "sim_error": None}

    recs = [record(0, "success", 1.0), record(1, "inserted", 2.0), record(2, "success", 3.0), record(3, "failure", 10.0)]
    (tmp_path / "random").mkdir()
    (tmp_path / "random" / "episodes.json").write_text(json.dumps({"records": recs}))
    out = _outcomes(tmp_path, "random")
    summary = summarize(recs)
    assert out["peak_force_n_median"] == summary["peak_force_n"]["median"] == 2.5
    assert out["success_rate"] == 0.5 and out["episodes"] == 4 and out["success_ci95"] == summary["success_rate_ci95"]
    assert out["outcome_counts"] == {"success": 2, "inserted": 1, "contact": 0, "failure": 1}
    assert out["outcomes"] == [1, 0, 1, 0] and out["episode_seeds"] == [0, 1, 2, 3] and out["steps"] == [50, 51, 52, 53]


def test_recipe_paper_keeps_the_config_hash_of_studies_before_recipes_and_demos_changes_it():
    import hashlib

    from robosuite_peg.study import _config_sha, resolve_study_config

    paper = resolve_study_config("smoke", None, ["sac.recipe=paper"])
    before = paper.to_dict()  # what a study written before recipes hashed: no recipe, demo_episodes, n_steps
    assert not {"recipe", "demo_episodes", "n_steps"} & set(before["sac"])
    assert _config_sha(paper) == hashlib.sha256(json.dumps(before, sort_keys=True).encode()).hexdigest()[:16]
    demos = resolve_study_config("smoke", None, [])
    assert demos.sac.recipe == "demos" and demos.to_dict()["sac"]["recipe"] == "demos"
    assert _config_sha(demos) != _config_sha(paper)


def test_pipeline_and_study_take_recipe(capsys):
    from robosuite_peg.cli import main

    assert main(["pipeline", "--preset", "quick", "--recipe", "paper", "--print-config"]) == 0
    assert json.loads(capsys.readouterr().out)["sac"]["recipe"] == "paper"
    assert main(["study", "--preset", "smoke", "--recipe", "demos", "--print-config"]) == 0
    out = capsys.readouterr().out  # the config, then the wall-time estimate
    assert json.loads(out[: out.index("\n}\n") + 2])["sac"]["recipe"] == "demos"


def test_reliable_presets_carry_the_demos_recipe_and_the_hole_state():
    from robosuite_peg.study import get_study_preset

    paper, unc = get_study_preset("reliable-paper"), get_study_preset("reliable-uncertain")
    assert paper.sac.recipe == unc.sac.recipe == "demos" and paper.sac.total_steps == 20_000
    assert unc.sac.total_steps == 40_000 and unc.collect.episode_steps == 10  # many holes for the hole loss
    assert paper.conditions == ("paper",) and paper.seeds == (0, 1, 2, 3, 4) and len(paper.scenarios) == 5
    assert unc.conditions == ("uncertain",) and unc.states == ("fusion_hole", "pose_ft") and unc.fusion.hole_weight == 5.0
    assert {s for _, s, _ in unc.trials()} == {"fusion_hole", "pose_ft"} and len(unc.trials()) == 6
    # The controller's leash reaches every uncertain-family trial (training, demos, evaluation), not the paper's.
    for preset in (unc, get_study_preset("tight"), get_study_preset("randomized")):
        assert all(preset.sac_config(*t).task_kwargs == {"reference_lead_m": 0.01} for t in preset.trials()), preset.name
    assert paper.task_kwargs == {} and paper.sac_config(*paper.trials()[0]).task_kwargs == {}


def test_tight_preset_learns_the_yaw_from_a_cloned_warm_start_and_finishes_by_touch():
    from robosuite_peg.policies import SearchConfig
    from robosuite_peg.study import get_study_preset

    tight = get_study_preset("tight")
    sac = tight.sac_config(*tight.trials()[0])
    assert (sac.recipe, sac.resolved_demo_episodes, sac.resolved_bc_weight, sac.yaw_shaping) == ("demos-bc-warm", 100, 1.0, 0.0)
    assert (sac.resolved_bc_pretrain_steps, sac.resolved_actor_freeze_steps, sac.total_steps) == (5000, 5000, 20_000)
    assert sac.condition == "tight" and tight.search == SearchConfig().to_dict()
    assert {s for _, s, _ in tight.trials()} == {"fusion_hole_yaw", "fusion_hole_yaw_no_ft", "pose_ft", "privileged"}


def test_zero_shot_preset_evaluates_unseen_polygons_with_the_reliable_recipe():
    from robosuite_peg.models.shapes import SHAPES
    from robosuite_peg.rl.evaluate import validate_scenario
    from robosuite_peg.study import get_study_preset

    zs, paper = get_study_preset("zero-shot"), get_study_preset("reliable-paper")
    assert zs.sac == paper.sac and zs.collect == paper.collect and zs.fusion == paper.fusion
    unseen = [s for s in zs.scenarios if s not in ("random", "fixed") and s not in SHAPES]
    assert unseen == ["pentagon", "octagon", "ngon:7"]
    assert all(validate_scenario(s) == s for s in zs.scenarios)
    assert len(zs.trials()) == 3 and zs.eval_episodes == 50
