"""Layer 4: SAC training on a policy state, the paper's evaluation protocol, baselines, plots and report."""

from robosuite_peg.rl.config import SACConfig
from robosuite_peg.rl.evaluate import (
           BASELINE_POLICIES,
           PAPER_SCENARIOS,
           SCENARIOS,
           evaluate,
           summarize,
           wilson_interval,
)
from robosuite_peg.rl.states import STATES, StateSpec, get_state, make_state_env, register_state
from robosuite_peg.rl.train import read_run_config, train_sac

__all__ = ["BASELINE_POLICIES", "PAPER_SCENARIOS", "SCENARIOS", "STATES", "SACConfig", "StateSpec", "evaluate", "get_state",
           "make_state_env", "read_run_config", "register_state", "summarize", "train_sac", "wilson_interval"]
