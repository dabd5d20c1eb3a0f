"""The command line's own surface: --version, logging and robosuite's notices, --config/--set, defaults."""

import dataclasses
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

import robosuite_peg
from robosuite_peg import logging_utils, overrides
from robosuite_peg.cli import build_parser
from robosuite_peg.cli import main as cli_main
from robosuite_peg.pipeline import PRESETS

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "robosuite_peg"]


def _run(args, tmp_path, env=None):
    """The CLI in a fresh process, from outside the repository (what a user's terminal sees)."""
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOSUITE_PEG_")}
    full_env.update(env or {})
    return subprocess.run([*CLI, *args], cwd=tmp_path, capture_output=True, text=True, env=full_env, timeout=300)


def _pyproject_version() -> str:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


# ---------------------------------------------------------------------------- version


def test_version_has_one_source(tmp_path, capsys):
    version = _pyproject_version()
    assert robosuite_peg.__version__ == version
    with pytest.raises(SystemExit) as exc:
        cli_main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"robosuite-peg {version}"


def test_version_subprocess_prints_no_robosuite_warning(tmp_path):
    proc = _run(["--version"], tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == f"robosuite-peg {_pyproject_version()}"
    assert "robosuite WARNING" not in proc.stderr and "robosuite INFO" not in proc.stderr, proc.stderr
    assert proc.stderr.strip() == ""


@pytest.mark.slow  # two collections in fresh processes with a worker each (~10-25 s)
def test_tiny_collect_prints_no_robosuite_line_but_verbose_shows_the_notices(tmp_path):
    args = ["collect", "--out", "ds", "--samples", "4", "--shard-size", "4", "--episode-steps", "4", "--quiet"]
    proc = _run(args, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "[robosuite" not in proc.stderr, proc.stderr  # neither WARNING nor INFO, in the driver or its worker
    assert "dataset ds" in proc.stdout and "4 samples" in proc.stdout
    proc = _run(["--verbose", *args[:2], "ds2", *args[3:]], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("[robosuite WARNING]") == len(logging_utils.IMPORT_NOTICES)
    assert "No private macro file found" in proc.stderr and "robosuite_models" in proc.stderr


def test_import_notices_are_held_and_can_be_shown(tmp_path):
    code = ("import robosuite_peg, robosuite_peg.logging_utils as lu; "
            "print(len(lu.held_robosuite_notices())); lu.replay_robosuite_notices()")
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOSUITE_PEG_")}
    held = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert held.stdout.strip() == "5" and held.stderr.count("[robosuite WARNING]") == 5  # shown only when replayed
    env[logging_utils.SHOW_NOTICES_ENV] = "1"
    shown = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert shown.stdout.strip() == "0" and shown.stderr.count("[robosuite WARNING]") == 5  # never held


def test_other_robosuite_warnings_still_pass():
    logger = logging.getLogger(logging_utils.ROBOSUITE_LOGGER)
    assert not [f for f in logger.filters if isinstance(f, logging_utils._NoticeFilter)]  # no filter left behind
    record = logger.makeRecord(logger.name, logging.WARNING, __file__, 1, "No private macro file found!", (), None)
    assert logging_utils._NoticeFilter().filter(record) is False
    other = logger.makeRecord(logger.name, logging.WARNING, __file__, 1, "Something real broke", (), None)
    assert logging_utils._NoticeFilter().filter(other) is True


# ---------------------------------------------------------------------------- logging


def test_log_level_before_or_after_the_subcommand():
    parser = build_parser()
    assert parser.parse_args(["--log-level", "debug", "collect", "--out", "x", "--samples", "1"]).log_level == "DEBUG"
    args = parser.parse_args(["collect", "--out", "x", "--samples", "1", "--log-level", "ERROR"])
    assert args.log_level == "ERROR" and args.verbose is False
    assert parser.parse_args(["collect", "--out", "x", "--samples", "1", "--verbose"]).verbose is True
    assert parser.parse_args(["collect", "--out", "x", "--samples", "1"]).log_level == "INFO"
    with pytest.raises(SystemExit):
        parser.parse_args(["--log-level", "LOUD", "collect", "--out", "x", "--samples", "1"])


def test_configure_sets_the_package_logger(capsys):
    logger = logging_utils.configure("WARNING")
    try:
        assert logger.level == logging.WARNING
        logging.getLogger("robosuite_peg.some_module").warning("seen %d", 1)
        logging.getLogger("robosuite_peg.some_module").info("not seen")
        err = capsys.readouterr().err
        assert "WARNING robosuite_peg.some_module: seen 1" in err and "not seen" not in err
        assert len([h for h in logger.handlers if isinstance(h, logging_utils._TqdmHandler)]) == 1
        logging_utils.configure("INFO")  # idempotent: still one handler
        assert len([h for h in logger.handlers if isinstance(h, logging_utils._TqdmHandler)]) == 1
        with pytest.raises(ValueError, match="valid levels"):
            logging_utils.configure("LOUD")
    finally:
        for h in [h for h in logger.handlers if isinstance(h, logging_utils._TqdmHandler)]:
            logger.removeHandler(h)
        logger.setLevel(logging.NOTSET)
        os.environ.pop(logging_utils.ROBOSUITE_LEVEL_ENV, None)
        logging.getLogger(logging_utils.ROBOSUITE_LOGGER).setLevel(logging.INFO)


def test_cli_main_in_process_leaves_logging_as_it_was(capsys):
    logger = logging.getLogger("robosuite_peg")
    before = (list(logger.handlers), logger.level, os.environ.get(logging_utils.ROBOSUITE_LEVEL_ENV),
              logging.getLogger(logging_utils.ROBOSUITE_LOGGER).level)
    assert cli_main(["--log-level", "DEBUG", "pipeline", "--preset", "quick", "--print-config"]) == 0
    capsys.readouterr()
    after = (list(logger.handlers), logger.level, os.environ.get(logging_utils.ROBOSUITE_LEVEL_ENV),
             logging.getLogger(logging_utils.ROBOSUITE_LOGGER).level)
    assert after == before


# ---------------------------------------------------------------------------- defaults from the dataclasses


def _defaults_match(args, cls, mapping):
    for flag, field in mapping.items():
        f = next(f for f in dataclasses.fields(cls) if f.name == field)
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        value = getattr(args, flag)
        assert (list(value) if isinstance(default, tuple) else value) == (list(default) if isinstance(default, tuple)
                                                                          else default), flag


def test_collect_and_train_fusion_defaults_are_the_configs():
    from robosuite_peg.exploration import CollectConfig, ExplorationConfig
    from robosuite_peg.fusion import TrainConfig

    args = build_parser().parse_args(["collect", "--out", "x", "--samples", "1"])
    _defaults_match(args, CollectConfig, {"seed": "seed", "shapes": "shapes", "shard_size": "shard_size",
                                          "episode_steps": "episode_steps", "scenario_mix": "scenario_mix",
                                          "condition": "condition"})
    _defaults_match(args, ExplorationConfig, {"candidates": "n_candidates", "threshold": "threshold"})
    args = build_parser().parse_args(["train-fusion", "--data", "d", "--out", "o"])
    _defaults_match(args, TrainConfig, {f: f for f in ("epochs", "batch_size", "lr", "patience", "device", "seed",
                                                       "num_workers", "rgb_weight", "depth_weight", "pose_weight")})


# ---------------------------------------------------------------------------- --config / --set


def _print_config(capsys, *args) -> dict:
    assert cli_main(["pipeline", *args, "--print-config"]) == 0
    return json.loads(capsys.readouterr().out)


def test_set_overrides_dotted_keys_of_the_preset(capsys):
    cfg = _print_config(capsys, "--preset", "quick", "--set", "collect.samples=600", "--set", "sac.learning_rate=1e-4",
                        "--set", "collect.exploration.threshold=0.5", "--set", "sac_steps.privileged=1000",
                        "--set", "collect.scenario_mix=[0.6, 0.3, 0.1]", "--set", "sac.net_arch=[64, 64]",
                        "--set", "sac.success_bonus=null", "--set", "sac.overlap=true")
    base = json.loads(json.dumps(PRESETS["quick"].to_dict()))
    assert cfg["collect"]["samples"] == 600 and cfg["sac"]["learning_rate"] == 1e-4
    assert cfg["collect"]["exploration"]["threshold"] == 0.5
    assert cfg["sac_steps"] == {**base["sac_steps"], "privileged": 1000}
    assert cfg["collect"]["scenario_mix"] == [0.6, 0.3, 0.1] and cfg["sac"]["net_arch"] == [64, 64]
    assert cfg["sac"]["overlap"] is True and cfg["sac"]["success_bonus"] is None
    untouched = {k: v for k, v in cfg.items() if k not in ("collect", "sac", "sac_steps")}
    assert untouched == {k: v for k, v in base.items() if k not in ("collect", "sac", "sac_steps")}


def test_config_file_json_and_yaml_then_set_on_top(tmp_path, capsys):
    yaml_file = tmp_path / "small.yaml"
    yaml_file.write_text("preset: quick\ncollect: {samples: 600}\nsac:\n  total_steps: 5000\n  eval_freq: 0\n"
                         "eval_episodes: 10\ncondition: uncertain\n")
    cfg = _print_config(capsys, "--config", str(yaml_file), "--set", "sac.total_steps=7000")
    assert (cfg["name"], cfg["collect"]["samples"], cfg["sac"]["total_steps"], cfg["sac"]["eval_freq"]) == \
        ("quick", 600, 7000, 0)
    assert cfg["eval_episodes"] == 10 and cfg["condition"] == "uncertain" and cfg["sac"]["condition"] == "uncertain"
    json_file = tmp_path / "small.json"
    json_file.write_text(json.dumps({"collect.samples": 700, "fusion": {"epochs": 2}, "task_kwargs": {"clearance": 0.001}}))
    cfg = _print_config(capsys, "--preset", "paper", "--config", str(json_file))
    assert (cfg["name"], cfg["collect"]["samples"], cfg["fusion"]["epochs"]) == ("paper", 700, 2)
    assert cfg["collect"]["task_kwargs"] == {"clearance": 0.001} == cfg["sac"]["task_kwargs"]
    # --condition on the command line wins over the file's.
    assert _print_config(capsys, "--config", str(yaml_file), "--condition", "tight")["condition"] == "tight"


@pytest.mark.parametrize("extra, match", [
    (["--set", "sac.learnin_rate=1"], "unknown key 'sac.learnin_rate'; valid keys of sac: sac.recipe, sac.demo_episodes, sac.n_steps, sac.bc_weight, sac.bc_q_filter, sac.bc_pretrain_steps, sac.actor_freeze_steps, sac.temperature_init, sac.target_entropy, sac.state"),
    (["--set", "colect.samples=5"], "unknown key 'colect.samples'; valid keys: name, description, collect.samples"),
    (["--set", "collect.samples=abc"], "collect.samples='abc': expected an integer"),
    (["--set", "collect.samples=1.5"], "collect.samples=1.5: expected an integer"),
    (["--set", "collect.samples=-3"], "collect: samples=-3 must be"),
    (["--set", "collect.exploration.threshold=2"], "collect.exploration: threshold=2.0 must be in [0, 1]"),
    (["--set", "collect=3"], "'collect' is a section; set its keys (collect.samples"),
    (["--set", "eval_episodes.x=1"], "'eval_episodes' is int, it has no key 'x'"),
    (["--set", "sac.overlap=yes please"], "sac.overlap='yes please': expected true or false"),
    (["--set", "collect.scenario_mix=[1, 0]"], "expected 3 values"),
    (["--set", "samples"], "expected KEY=VALUE"),
    (["--set", "sac_steps.privilegd=5"], "sac_steps['privilegd']: not a state this preset trains; valid states: fusion"),
    (["--set", "sac_steps.pose_ft=0"], "sac_steps['pose_ft']=0 must be an integer >= 1"),
])
def test_bad_overrides_are_one_clear_line(capsys, extra, match):
    assert cli_main(["pipeline", "--preset", "quick", *extra, "--print-config"]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1, err


def test_bad_config_files(tmp_path, capsys):
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    (tmp_path / "nopreset.yaml").write_text("collect: {samples: 5}\n")
    for name, match in [("bad.json", "is not valid JSON"), ("list.yaml", "must hold a mapping"),
                        ("missing.yaml", "cannot read it"), ("nopreset.yaml", "give --preset")]:
        assert cli_main(["pipeline", "--config", str(tmp_path / name), "--print-config"]) == 2
        assert match in capsys.readouterr().err, name


def test_resolved_preset_is_what_the_pipeline_runs(monkeypatch, tmp_path, capsys):
    import robosuite_peg.pipeline as pipeline

    seen = {}

    def fake_run(out, preset, **kwargs):
        seen["preset"], seen["kwargs"] = preset, kwargs
        return {"wall_s": 0.0}

    monkeypatch.setattr(pipeline, "run_pipeline", fake_run)
    assert cli_main(["pipeline", "--preset", "quick", "--out", str(tmp_path / "r"), "--set", "eval_episodes=3",
                     "--set", "condition=uncertain", "--workers", "1"]) == 0
    assert seen["preset"].eval_episodes == 3 and seen["preset"].condition == "uncertain"
    assert seen["preset"].sac.condition == "uncertain" and seen["kwargs"]["workers"] == 1
    assert "pipeline " in capsys.readouterr().out


def test_resolve_layers_preset_file_and_set_and_takes_the_aside_keys_out(tmp_path):
    """One layering for the pipeline and the study: --preset (else the file's), the file, --set on top."""
    from robosuite_peg.pipeline import PRESETS, get_preset

    f = tmp_path / "c.yaml"
    f.write_text("preset: quick\neval_episodes: 7\ncondition: uncertain\ntask_kwargs: {clearance: 0.001}\n")
    preset, aside = overrides.resolve(get_preset, None, f, ["task_kwargs.friction_range=[0.4, 0.5]", "eval_episodes=8"],
                                      presets=PRESETS, aside=("condition", "task_kwargs"))
    assert (preset.name, preset.eval_episodes) == ("quick", 8)  # --set over the file
    assert aside == {"condition": "uncertain", "task_kwargs": {"clearance": 0.001, "friction_range": [0.4, 0.5]}}
    f.write_text("preset: quick\neval_episodes: 7\n")
    preset, aside = overrides.resolve(get_preset, "paper", f, None, aside=("condition",))
    assert (preset.name, preset.eval_episodes, aside) == ("paper", 7, {})  # --preset over the file's preset
    with pytest.raises(ValueError, match=r"give --preset \(paper, quick\), or a --config file that names one"):
        overrides.resolve(get_preset, None, None, None, presets=PRESETS)


def test_apply_overrides_is_generic_and_leaves_the_original():
    base = PRESETS["quick"]
    new = overrides.apply_overrides(base, {"sac": {"seed": 3}, "workers": 1})
    assert (new.sac.seed, new.workers, base.sac.seed, base.workers) == (3, 1, 0, 2)
    assert overrides.apply_overrides(base, {}) is base
    assert "collect.exploration.n_candidates" in overrides.valid_keys(base)
    # A dotted path into a dict field keeps its other entries and nests (a file's mapping flattens to it).
    from robosuite_peg.rl.config import SACConfig

    sac = overrides.apply_overrides(SACConfig(task_kwargs={"clearance": 0.001}),
                                    overrides.flatten({"task_kwargs": {"hole_pose_range": {"xy": 0.01}}}))
    assert sac.task_kwargs == {"clearance": 0.001, "hole_pose_range": {"xy": 0.01}}
    assert overrides.set_path({"a": {"b": 1}}, "a.c.d", 2) == {"a": {"b": 1, "c": {"d": 2}}}
    assert overrides.parse_set(["a=1e-4", "b=true", "c=hello", "d=[1, 2]", "e=null"]) == \
        {"a": 1e-4, "b": True, "c": "hello", "d": [1, 2], "e": None}
