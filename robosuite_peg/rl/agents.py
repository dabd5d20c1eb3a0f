"""The policies an evaluation runs: a trained SAC run or a baseline, behind one small interface.

:class:`PolicySpec` names what to evaluate (picklable: it travels to the engine's workers) and opens it as an
:class:`Agent`: a :class:`SACAgent` (a ``train-sac`` run's final or best model, mean or sampled actions) or a
:class:`BaselineAgent` (the privileged scripted inserter, uniform random actions). Each agent builds its own
state env (:func:`robosuite_peg.rl.states.make_state_env`), and acts on the state and the task.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robosuite_peg.models.shapes import validate_shape

BASELINE_POLICIES = ("scripted", "random")
"""Policies that need no training (``--policy scripted|random``)."""

CHECKPOINTS = {"final": "policy.zip", "best": "best/best_model.zip"}
"""The models of a SAC run an evaluation can load: the final one, or the best periodic evaluation's."""


@dataclass(frozen=True)
class PolicySpec:
    """What to evaluate: a SAC run directory, or ``"scripted"`` / ``"random"``, and under which task condition."""

    policy: str
    device: str = "auto"
    shape: str | None = None
    """Training shape of a baseline policy (default square); a SAC run's own shape otherwise."""
    condition: str = "paper"
    """Task condition of the evaluation episodes."""
    task_kwargs: dict = field(default_factory=dict)
    """Explicit task kwargs of the evaluation episodes (on top of ``condition``)."""
    checkpoint: str = "final"
    """Which model of a SAC run: ``"final"`` (``RUN/policy.zip``) or ``"best"`` (``RUN/best/best_model.zip``, the
    periodic evaluation with the highest success rate, ties broken by reward; needs ``eval_freq`` > 0)."""
    stochastic: bool = False
    """A SAC policy samples its actions (seeded per episode: the same episodes give the same actions) instead
    of acting with the mean action."""
    probe: dict = field(default_factory=dict)
    """A robustness probe's episode settings (the ablation study's): ``sensor_noise`` (an env kwarg beside
    the task kwargs) and ``hole_offset_m`` (``(dx, dy)`` m: every episode's hole at that offset from the
    nominal hole, yaw 0, a held-out pose). Empty: none."""
    search: dict | None = None
    """The touch search wrapped around the policy's actions (:class:`robosuite_peg.policies.TouchSearch`): the
    :class:`~robosuite_peg.policies.SearchConfig` fields to set (``{}``: its defaults); ``None``: none."""

    def make_search(self):
        """A fresh :class:`~robosuite_peg.policies.TouchSearch` of :attr:`search`, or ``None`` when it is off."""
        if self.search is None:
            return None
        from robosuite_peg.policies import SearchConfig, TouchSearch

        return TouchSearch(SearchConfig.from_dict(self.search))

    def open(self) -> Agent:
        if self.policy in BASELINE_POLICIES:
            if self.stochastic or self.checkpoint != "final":
                raise ValueError(f"stochastic actions and checkpoints are for SAC runs; {self.policy!r} has neither")
            return BaselineAgent(self.policy, self.shape or "square")
        return SACAgent(self.policy, self.device, stochastic=self.stochastic, checkpoint=self.checkpoint)


class Agent:
    """An evaluated policy: ``name``, ``state``, ``shape`` and ``condition`` it was trained on, ``reset()`` and ``act()``.

    ``condition`` is ``None`` for the baselines (they are not trained); ``task_kwargs`` its training task kwargs.
    """

    name: str
    state: str
    shape: str
    encoder: str | None = None
    condition: str | None = None
    task_kwargs: dict | None = None
    allow_condition_mismatch: bool = False

    def make_env(self, **env_kwargs):
        from robosuite_peg.rl.states import make_state_env

        # Evaluating under another condition than the training one is a deliberate generalisation probe,
        # so the fused state's encoder may then see a condition it was not trained under.
        probe = self.condition is not None and env_kwargs.get("condition", "paper") != self.condition
        return make_state_env(self.state, self.encoder, device=getattr(self, "device", "cpu"),
                              allow_condition_mismatch=self.allow_condition_mismatch or probe, **env_kwargs)

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: np.ndarray, task) -> np.ndarray:
        raise NotImplementedError


class SACAgent(Agent):
    """A trained SAC run (``RUN/policy.zip`` + ``RUN/config.json``), acting with its mean action, or with
    ``stochastic`` sampling its actions as in training (torch's generator seeded with each episode's seed)."""

    def __init__(self, run_dir: str | Path, device: str = "auto", stochastic: bool = False, checkpoint: str = "final"):
        from stable_baselines3 import SAC

        from robosuite_peg.fusion.checkpoint import resolve_device
        from robosuite_peg.rl.train import check_encoder, read_run_config

        run = Path(run_dir)
        if checkpoint not in CHECKPOINTS:
            raise ValueError(f"checkpoint={checkpoint!r}; valid checkpoints are {list(CHECKPOINTS)}")
        record = read_run_config(run)
        if not (run / "policy.zip").is_file():
            raise ValueError(f"{run} has no policy.zip (training did not finish; resume it with robosuite-peg train-sac --resume)")
        path = run / CHECKPOINTS[checkpoint]
        if not path.is_file():
            raise ValueError(f"{run} has no {CHECKPOINTS[checkpoint]}: the run made no periodic evaluation (eval_freq 0), "
                             "so it has no best model; evaluate checkpoint 'final'")
        self.config = record["config"]
        self.encoder = check_encoder(record, run)
        self.condition, self.task_kwargs = self.config.condition, dict(self.config.task_kwargs)
        self.allow_condition_mismatch = self.config.allow_condition_mismatch
        self.device = str(resolve_device(device))
        try:
            self.model = SAC.load(path, device=self.device)
        except Exception as exc:  # noqa: BLE001  (SB3/zipfile/torch raise many types for a bad file)
            raise ValueError(f"{path} is not a loadable SB3 SAC model ({type(exc).__name__}: {exc})") from exc
        self.state, self.shape = self.config.state, self.config.shape
        self.stochastic = bool(stochastic)
        self.checkpoint = checkpoint
        self.name = f"{self.state}_sac" + variant_suffix(checkpoint, self.stochastic, "_")
        self.run = run

    def reset(self, seed: int) -> None:
        if self.stochastic:
            import torch

            torch.manual_seed(seed)

    def act(self, obs, task):
        return self.model.predict(obs, deterministic=not self.stochastic)[0]


class BaselineAgent(Agent):
    """The scripted inserter (privileged tip and hole positions, noisy F/T) or uniform random actions."""

    def __init__(self, name: str, shape: str):
        from robosuite_peg.fusion.preprocess import FORCE_SCALE_N
        from robosuite_peg.policies import RandomPolicy, ScriptedInserter

        validate_shape(shape)
        self.name, self.shape, self.state = name, shape, "pose_ft"
        self._force_scale = FORCE_SCALE_N
        self._scripted = ScriptedInserter() if name == "scripted" else None
        self._random = RandomPolicy
        self._policy = None
        self._action_dim = None

    def make_env(self, **env_kwargs):
        env = super().make_env(**env_kwargs)
        self._action_dim = int(env.action_space.shape[0])  # 3, or 4 with the yaw increment
        return env

    def reset(self, seed: int) -> None:
        if self._action_dim is None:
            raise RuntimeError("BaselineAgent.make_env must build the env before the first episode")
        self._policy = self._scripted if self._scripted is not None else self._random(seed, dim=self._action_dim)
        self._policy.reset()

    def act(self, obs, task):
        from robosuite_peg.rl.states import force_reading_n

        # The state's noisy force reading (where the registry says it sits), in N.
        return self._policy(task, force_reading_n(self.state, obs))


def variant_suffix(checkpoint: str, stochastic: bool, sep: str, search: bool = False) -> str:
    """What a result name (``sep`` ``_``) and its default folder (``-``) add for the best checkpoint, sampled
    actions and the touch search."""
    return ((f"{sep}best" if checkpoint == "best" else "") + (f"{sep}stochastic" if stochastic else "")
            + (f"{sep}search" if search else ""))
