"""Exploration strategy (no MuJoCo), the collector (real, small), resume after a kill, the reader."""

import shutil
import signal
import subprocess
import sys
import warnings

import h5py
import numpy as np
import pytest

from robosuite_peg.cli import main as cli_main
from robosuite_peg.data import DatasetError, load_dataset, read_manifest, shard_name, split_episodes, write_manifest
from robosuite_peg.exploration import CollectConfig, ExperiencePool, ExplorationConfig, RewardExplorer, collect

TARGET = np.array([0.3, -0.2, 0.5])


def fake_reward(cands):
    """Higher the closer the candidate is to TARGET."""
    return -np.linalg.norm(cands - TARGET, axis=1)


# ---------------------------------------------------------------------------- strategy alone


@pytest.mark.parametrize("threshold, expect_best", [(0.0, 1.0), (1.0, 0.0), (0.65, 0.35)])
def test_threshold_picks_best_above_and_uniform_below(threshold, expect_best):
    explorer = RewardExplorer(ExplorationConfig(threshold=threshold), np.random.default_rng(0))
    modes, best_hits = [], 0
    for i in range(1500):
        explorer.reset()
        rng_state = explorer.rng.bit_generator.state
        cands = explorer.candidates()
        explorer.rng.bit_generator.state = rng_state  # select() draws the same candidates
        action, info = explorer.select(np.array([i * 1.0, 0, 0]), fake_reward)
        modes.append(info["mode"])
        best_hits += bool(np.array_equal(action, cands[np.argmax(fake_reward(cands))]))
    frac_best = np.mean([m == "best" for m in modes])
    assert abs(frac_best - expect_best) < 0.04
    # "best" really is the arg-max of the evaluator; "uniform" hits it only ~1/50 of the time.
    assert abs(best_hits / 1500 - (expect_best + (1 - expect_best) / 50)) < 0.04


def test_candidates_stay_within_the_limits():
    cfg = ExplorationConfig(n_candidates=500, action_low=-0.3, action_high=0.6)
    cands = RewardExplorer(cfg, np.random.default_rng(1)).candidates()
    assert cands.shape == (500, 3)
    assert cands.min() >= -0.3 and cands.max() <= 0.6
    assert cands.min() < -0.25 and cands.max() > 0.55  # spread over the whole range


def test_pool_prevents_repeating_a_move_from_the_same_place():
    # One action cell per axis half: 8 distinct moves from a position; the pool must use all 8 first.
    cfg = ExplorationConfig(n_candidates=50, threshold=0.0, pool_action_cell=1.0)
    explorer = RewardExplorer(cfg, np.random.default_rng(2))
    pos = np.array([0.1, 0.2, 0.3])
    keys = [tuple(np.floor(explorer.select(pos, fake_reward)[0]).astype(int)) for _ in range(8)]
    assert len(set(keys)) == 8  # greedy (threshold 0) would otherwise repeat the best cell 8 times
    pool = ExperiencePool(0.002, 0.25)
    pool.add(pos, np.array([0.1, 0.1, 0.1]))
    assert pool.contains(pos, np.array([[0.12, 0.2, 0.05], [0.3, 0.1, 0.1]])).tolist() == [True, False]
    assert not pool.contains(pos + 0.01, np.array([[0.1, 0.1, 0.1]]))[0]


@pytest.mark.parametrize("kwargs, match", [({"n_candidates": 0}, "n_candidates"), ({"threshold": 1.5}, "threshold"),
                                           ({"action_low": 1.0}, "action limits"), ({"pool_action_cell": 0}, "pool_action_cell")])
def test_bad_exploration_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ExplorationConfig(**kwargs)


@pytest.mark.parametrize("kwargs, match", [({"samples": 0}, "samples"), ({"shapes": ("oval",)}, "oval"),
                                           ({"scenario_mix": (0, 0, 0)}, "scenario_mix"), ({"episode_steps": 500}, "episode_steps")])
def test_bad_collect_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CollectConfig(**{"samples": 10, **kwargs})


# ---------------------------------------------------------------------------- a real collection

SMALL = dict(samples=160, seed=5, shard_size=40, episode_steps=20)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "ds"
    summary = collect(root, CollectConfig(**SMALL), workers=2, progress=False)
    return root, summary


@pytest.mark.slow  # uses the 160-sample collection (module fixture, ~12 s)
def test_collection_schema_shapes_dtypes_ranges(dataset):
    root, summary = dataset
    assert summary["samples"] == 160 and summary["shards"] == 4
    assert sum(summary["scenario_counts"].values()) == 160 and sum(summary["shape_counts"].values()) == 160
    ds = load_dataset(root, split="all")
    assert len(ds) == 160
    item = ds[0]
    for key in ("rgb", "next_rgb"):
        assert item[key].shape == (3, 128, 128) and item[key].dtype.is_floating_point
    for key in ("depth", "next_depth"):
        assert item[key].shape == (1, 128, 128)
    for key in ("pose", "next_pose", "ft", "next_ft"):
        assert item[key].shape == (6,)
    assert item["action"].shape == (3,)
    with h5py.File(root / shard_name(0)) as f:
        assert f["frames/rgb"].dtype == np.uint8 and f["frames/depth"].dtype == np.float32
        assert f["frames/rgb"].compression == "lzf"
        rgb, depth = f["frames/rgb"][:], f["frames/depth"][:]
        s = {k: f["samples"][k][:] for k in f["samples"]}
    assert rgb.std() > 10  # real pictures, not blank
    assert 0.2 < depth.min() and depth.max() < 5.0  # metric metres from a camera ~0.4 m above the table
    assert np.all(np.abs(s["command"]) <= 1.0)
    # The executed displacement is at most a 10 mm set-point step (plus a little tracking overshoot).
    assert np.all(np.linalg.norm(s["action"], axis=1) < 0.02) and np.abs(s["action"]).max() > 0.003
    assert np.all(np.isfinite(s["reward"])) and np.all(np.isfinite(s["target_offset"]))
    labels = ds.labels()
    assert set(np.unique(labels["scenario"])) <= {0, 1, 2} and len(np.unique(labels["episode"])) >= 4


@pytest.mark.slow  # uses the 160-sample collection (module fixture, ~12 s)
def test_frames_pair_up_with_next_state(dataset):
    root, _ = dataset
    ds = load_dataset(root, split="all")
    labels = ds.labels()
    # The first sample whose successor in the file is the next step of the same episode (episodes of 20 steps:
    # the first pair already is one; the test fails, rather than skips, if none were).
    i = next(i for i in range(len(ds) - 1) if labels["episode"][i] == labels["episode"][i + 1]
             and labels["step"][i + 1] == labels["step"][i] + 1)
    a, b = ds[i], ds[i + 1]
    assert np.array_equal(a["next_rgb"].numpy(), b["rgb"].numpy())
    assert np.array_equal(a["next_depth"].numpy(), b["depth"].numpy())
    assert np.array_equal(a["next_pose"].numpy(), b["pose"].numpy())
    np.testing.assert_allclose(a["action"].numpy(), (a["next_pose"] - a["pose"]).numpy()[:3], atol=1e-6)


@pytest.mark.slow  # uses the 160-sample collection (module fixture, ~12 s)
def test_same_dataset_with_one_worker(dataset, tmp_path):
    root, _ = dataset
    collect(tmp_path / "one", CollectConfig(**SMALL), workers=1, progress=False)
    for i in range(4):
        with h5py.File(root / shard_name(i)) as a, h5py.File(tmp_path / "one" / shard_name(i)) as b:
            for group in ("frames", "samples"):
                for key in a[group]:
                    assert np.array_equal(a[group][key][:], b[group][key][:]), f"{group}/{key} of shard {i}"


@pytest.mark.slow  # uses the 160-sample collection (module fixture, ~12 s)
def test_split_by_episode_reproducible(dataset):
    root, _ = dataset
    train, test = load_dataset(root, "train"), load_dataset(root, "test")
    e_train, e_test = set(train.labels()["episode"].tolist()), set(test.labels()["episode"].tolist())
    assert e_train and e_test and not e_train & e_test
    assert len(train) + len(test) == 160
    assert set(load_dataset(root, "test").labels()["episode"].tolist()) == e_test  # reproducible
    episodes = sorted(e_train | e_test)
    tr, te = split_episodes(episodes, seed=SMALL["seed"], test_fraction=0.2)
    assert te == e_test and len(te) == round(0.2 * len(episodes))
    assert len(episodes) >= 4  # enough episodes that another seed can draw another test split
    assert split_episodes(episodes, seed=SMALL["seed"] + 1, test_fraction=0.2)[1] != te


@pytest.mark.slow  # uses the 160-sample collection (module fixture, ~12 s)
def test_corrupted_shard_is_reported_and_the_rest_loads(dataset, tmp_path):
    root, _ = dataset
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    bad = copy / shard_name(2)
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 3])  # truncated
    with pytest.warns(UserWarning, match=shard_name(2)):
        ds = load_dataset(copy, split="all")
    assert len(ds) == 120 and shard_name(2) in ds.skipped_shards
    ds[len(ds) - 1]  # the others read fine
    with pytest.raises(DatasetError, match=shard_name(2)):
        load_dataset(copy, split="all", strict=True)
    # Resuming the collection redoes exactly the bad shard.
    summary = collect(copy, CollectConfig(**SMALL), workers=1, progress=False)
    assert summary["collected_now"] == 40 and summary["samples"] == 160
    assert any(shard_name(2) in line for line in summary["redone_shards"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(load_dataset(copy, split="all")) == 160


@pytest.mark.slow  # uses the 160-sample collection (module fixture, ~12 s)
def test_schema_version_and_foreign_settings_are_refused(dataset, tmp_path):
    root, _ = dataset
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    with pytest.raises(ValueError, match="seed"):
        collect(copy, CollectConfig(**{**SMALL, "seed": 6}), workers=1, progress=False)
    manifest = read_manifest(copy)
    manifest["schema_version"] = 99
    write_manifest(copy, manifest)
    with pytest.raises(DatasetError, match="schema version 99"):
        load_dataset(copy)
    with pytest.raises(DatasetError, match="not a dataset"):
        load_dataset(tmp_path)


def test_cli_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli_main(["collect", "--out", str(tmp_path / "x"), "--samples", "0"])
    assert "--samples" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("not a dir")
    assert cli_main(["collect", "--out", str(afile), "--samples", "5", "--quiet"]) == 2
    assert "is a file" in capsys.readouterr().err
    assert afile.read_text() == "not a dir"  # untouched


KILL_AFTER_FIRST_SHARD = """
import os, signal, sys
import robosuite_peg.exploration.collector as collector
from robosuite_peg.cli import main

write = collector.write_manifest

def write_then_die(root, manifest):
    write(root, manifest)
    if manifest["shards"] and not manifest.get("complete"):
        os.kill(os.getpid(), signal.SIGKILL)

collector.write_manifest = write_then_die
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow  # two collections, one killed (~11 s)
def test_kill_and_resume_gives_exactly_n_unique_samples(tmp_path):
    out = tmp_path / "killed"
    args = ["collect", "--out", str(out), "--samples", "90", "--shard-size", "30", "--episode-steps", "20",
            "--seed", "9", "--quiet"]
    # Deterministic, not a race against the clock: the process SIGKILLs itself right after the manifest first
    # lists a finished shard (one worker: shards are made in order, so shard 2 cannot exist yet).
    proc = subprocess.run([sys.executable, "-c", KILL_AFTER_FIRST_SHARD, *args], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert (out / shard_name(0)).exists() and not (out / shard_name(2)).exists()
    assert list(read_manifest(out)["shards"]) == [shard_name(0)] and not read_manifest(out).get("complete")
    with pytest.raises(DatasetError, match="not finished"):
        load_dataset(out)  # a partial dataset would give another split than the finished one
    assert cli_main(args) == 0
    ds = load_dataset(out, split="all")
    labels = ds.labels()
    pairs = set(zip(labels["episode"].tolist(), labels["step"].tolist(), strict=True))
    assert len(ds) == 90 and len(pairs) == 90
    reference = tmp_path / "reference"
    collect(reference, CollectConfig(samples=90, seed=9, shard_size=30, episode_steps=20), progress=False)
    for i in range(3):
        with h5py.File(out / shard_name(i)) as a, h5py.File(reference / shard_name(i)) as b:
            assert np.array_equal(a["frames/rgb"][:], b["frames/rgb"][:])
            assert np.array_equal(a["samples/action"][:], b["samples/action"][:])


@pytest.mark.slow  # three process pools spawned (~10 s)
def test_dead_worker_raises_instead_of_hanging(tmp_path, monkeypatch):
    from robosuite_peg.engine import MAX_RETRIES, LocalEngine

    monkeypatch.setenv("MUJOCO_GL", "bogus")  # inherited by the spawned workers: they die before running a shard
    engine = LocalEngine(workers=2)
    with pytest.raises(RuntimeError, match=f"collector worker died .*{MAX_RETRIES + 1} attempts"):
        collect(tmp_path / "d", CollectConfig(samples=20, shard_size=10, episode_steps=5), engine=engine, progress=False)
    # Deterministic, not a wall-clock bound: the pool was rebuilt exactly MAX_RETRIES times, then the run gave up.
    assert engine.pool_starts == MAX_RETRIES + 1
    assert not list((tmp_path / "d").glob("shard_*")) and not read_manifest(tmp_path / "d")["complete"]


@pytest.mark.slow  # uses the 160-sample collection (module fixture, ~12 s)
def test_dataset_pickles_after_reading(dataset):
    import pickle

    root, _ = dataset
    ds = load_dataset(root, split="train")
    first = ds[0]
    clone = pickle.loads(pickle.dumps(ds))  # spawn/forkserver DataLoader workers do this
    assert bool((clone[0]["rgb"] == first["rgb"]).all())


def test_cli_collect_records_the_condition_and_task_kwargs(tmp_path, capsys):
    out = tmp_path / "ds"
    args = ["collect", "--out", str(out), "--samples", "24", "--shard-size", "24", "--episode-steps", "4", "--seed", "3",
            "--condition", "uncertain", "--task-kwargs", '{"clearance": 0.001, "peg_offset_range": {"xy": 0.002}}', "--quiet"]
    assert cli_main(args) == 0
    assert "condition uncertain" in capsys.readouterr().out
    config = read_manifest(out)["config"]
    assert config["condition"] == "uncertain"
    assert config["task_kwargs"] == {"clearance": 0.001, "peg_offset_range": {"xy": 0.002}}
    holes = load_dataset(out, split="all").labels()["hole_pose"]
    assert np.unique(holes[:, 0]).size > 1 and np.abs(holes[:, :2] - holes[:, :2].mean(0)).max() <= 0.04  # it moved
    default = cli_main(["collect", "--out", str(tmp_path / "paper"), "--samples", "4", "--shard-size", "4",
                        "--episode-steps", "4", "--quiet"])
    assert default == 0 and read_manifest(tmp_path / "paper")["config"]["condition"] == "paper"  # the config's default


@pytest.mark.parametrize("extra, match", [
    (["--task-kwargs", "{not json"], "is not valid JSON"),
    (["--task-kwargs", '{"clearence": 0.001}'], "task kwargs ['clearence'] are unknown"),
    (["--task-kwargs", '{"sensor_noise": null}'], "task kwargs ['sensor_noise'] are unknown or set by the command itself"),
    (["--condition", "tight", "--task-kwargs", '{"hole_pose_range": {"yaw": 1.0}}'], "hole_pose_range['yaw']=1.0 must lie"),
])
def test_cli_collect_bad_task_kwargs(tmp_path, capsys, extra, match):
    assert cli_main(["collect", "--out", str(tmp_path / "x"), "--samples", "4", "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_cli_collect_bad_condition(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["collect", "--out", str(tmp_path / "x"), "--samples", "4", "--condition", "windy"])
    assert exc.value.code == 2 and "invalid choice: 'windy'" in capsys.readouterr().err


def test_collect_config_checks_task_kwargs_before_any_worker_starts():
    from robosuite_peg.exploration import CollectConfig

    with pytest.raises(ValueError, match="clearence"):
        CollectConfig(samples=10, task_kwargs={"clearence": 0.001})
    with pytest.raises(ValueError, match="chamfer_m"):
        CollectConfig(samples=10, condition="uncertain", task_kwargs={"chamfer_m": 0.5})
    assert CollectConfig(samples=10, condition="uncertain", task_kwargs={"clearance": 0.001}).to_dict()["condition"] == "uncertain"
