"""Layer 5: what each sense buys, a multi-seed ablation study with robustness probes (beside :mod:`.pipeline`).

``run_study(out_dir, config)`` (CLI ``robosuite-peg study --preset quick|full --out DIR``) runs, per task
condition of :attr:`StudyConfig.conditions`:

1. a dataset (``DIR/<cond>/data``, the pipeline's collector under that condition);
2. one fusion encoder per encoder kind the states need (``DIR/<cond>/encoder-<kind>/fusion.pt``): ``fusion``
   (the paper's network, pose input) and ``vision`` (trained without the pose input, for ``vision_ft``);
3. one *trial* per state x seed (``DIR/<cond>/trials/<state>/seed-<s>/``): SAC with the same step budget for
   every state (``sac/``), then the paper's protocol (:attr:`StudyConfig.scenarios`, ``eval/main``) and the
   robustness probes (:data:`PROBES`, ``eval/probe-<name>``), all on the same episode seeds for every state
   and seed, so comparisons are paired; the trial's ``result.json`` is written atomically, last;
4. ``DIR/study.json`` (the layout of DESIGN.md), ``DIR/study.md``, ``success_<cond>.png`` (success per
   state with 95 % intervals, seeds as dots, the paper's number beside) and ``robustness.png`` (state x probe).

Resume: ``DIR/study_state.json`` records the config, each finished dataset and encoder, and one line per
trial run (``trial_runs``). Re-running the same command skips everything finished; a trial directory with
a complete ``result.json`` is never run again; an interrupted trial continues from its SAC checkpoint.
A directory of another study (other preset or settings), of a pipeline, or a non-empty one is refused.

Statistics (:mod:`robosuite_peg.rl.stats`): per seed the Wilson interval; across seeds the mean and a
seeded two-level bootstrap interval; the reference state (``fusion``) against each other state, paired
on the same episodes: the difference with a paired bootstrap interval and the exact McNemar p-value.

Test hook: with ``ROBOSUITE_PEG_STUDY_EXIT_AFTER=N`` in the environment the driver process exits
(``os._exit`` with :data:`KILL_EXIT_CODE`) right after the N-th trial that it ran finishes, as a kill would.

Modules: :mod:`.config` (the probes, :class:`StudyConfig`, the presets), :mod:`.estimate` (the wall-time
estimate), :mod:`.trials` (the units of work and the trial folders), :mod:`.run` (:func:`run_study`, the
state file), :mod:`.report` (``study.json``'s statistics, ``study.md`` and the figures).
"""

from __future__ import annotations

from robosuite_peg.study.config import (
    PRESETS,
    PROBES,
    REFERENCE_STATE,
    Probe,
    StudyConfig,
    encoder_config,
    get_study_preset,
    register_probe,
    resolve_study_config,
    validate_probe,
)
from robosuite_peg.study.estimate import (
    MEASURED_SMOKE_TIMINGS,
    SMOKE_TIMINGS,
    estimate,
    format_estimate,
    measure_timings,
)
from robosuite_peg.study.report import (
    STUDY_FORMAT,
    aggregate,
    plot_robustness_heatmap,
    plot_study_success,
    write_study_report,
)
from robosuite_peg.study.run import KILL_AFTER_ENV, KILL_EXIT_CODE, STATE_FORMAT, _config_sha, _read_state, run_study
from robosuite_peg.study.trials import (
    TRIAL_FORMAT,
    _finished_trial,
    _outcomes,
    _write_json,
    run_trial,
    trial_dir,
    trial_key,
)

__all__ = [
    "KILL_AFTER_ENV", "KILL_EXIT_CODE", "MEASURED_SMOKE_TIMINGS", "PRESETS", "PROBES", "REFERENCE_STATE", "SMOKE_TIMINGS",
    "STATE_FORMAT", "STUDY_FORMAT", "TRIAL_FORMAT", "Probe", "StudyConfig", "aggregate", "encoder_config", "estimate",
    "format_estimate", "get_study_preset", "measure_timings", "plot_robustness_heatmap", "plot_study_success",
    "register_probe", "resolve_study_config", "run_study", "run_trial", "trial_dir", "trial_key", "validate_probe",
    "write_study_report",
    # private names the tests use
    "_config_sha", "_finished_trial", "_outcomes", "_read_state", "_write_json",
]
