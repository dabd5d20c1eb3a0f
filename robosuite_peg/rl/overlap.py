"""Overlapped collection for SB3 SAC: the gradient step runs while the env steps in its subprocess, exactly.

SB3's off-policy loop is strictly serial: act with θ_t, step the env, store transition t, update
θ_t → θ_t+1 (sampling a batch from transitions 0..t), act with θ_t+1, ... The update needs transition
t only if its batch draws index t, which (batch 256, buffer N) happens with probability
``1 - (1 - 1/N)^256`` (23 % at N = 1000, 2.5 % at N = 10 000). :class:`OverlapSAC` draws the update's
batch indices *before* the env step, from a copy of the global NumPy RNG state, with the upper bound the
buffer will have after the step (exactly as SB3 would draw them after it). When the newest slot is not
among them, the update runs while the env steps in a ``SubprocVecEnv`` worker (the env process renders
and encodes; the learner samples and updates); otherwise it waits for the step as SB3 does. Either way
the update sees the same batch, the same RNG streams and the same parameters, so the replay buffer,
the updates and the policy are those of the serial loop, step for step.

Steps where a callback reads the model (a checkpoint, a periodic evaluation) or may stop training are
not overlapped: the callback must see θ_t, as in the serial loop. What differs: the update's
``train/*`` logger values recorded before an episode-end log dump (TensorBoard may show the newest
update's losses one dump earlier); nothing SAC learns from.

Two more speed-ups, both exact (the parameters after N updates equal stock SB3's bit for bit,
``tests/test_rl.py``): :class:`LeanSAC`, the base of :class:`OverlapSAC` and what ``train-sac`` trains with,
skips the critics' weight gradients in the actor loss (SB3 computes and then discards them) and runs Adam's
multi-tensor (``foreach``) step; and :class:`SeededSubprocVecEnv` busy-waits on its pipes while every
process has a core of its own (``spin_s``): on a virtual machine a process that blocks gives its vCPU
back to the host, and the env step that follows ran 1.5-2x slower (``benchmarks/sac_speed.py``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, EvalCallback
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.type_aliases import RolloutReturn, TrainFrequencyUnit
from stable_baselines3.common.utils import should_collect_more_steps
from stable_baselines3.common.vec_env import SubprocVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper
from stable_baselines3.common.vec_env.subproc_vec_env import _worker

SPIN_S = 0.2
"""How long a process busy-waits on its pipe before it blocks (s): longer than an update or an env step,
shorter than a checkpoint save or a periodic evaluation (the env then sleeps instead of spinning)."""


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where that is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def machine_has_room() -> bool:
    """Whether the machine's 1-minute load average leaves this process a core (the spinning processes
    count themselves: two spinning on two CPUs read ~2). ``False`` where the load is unknown."""
    try:
        return os.getloadavg()[0] <= available_cpus() + 0.5
    except (AttributeError, OSError):
        return False


class SpinConnection:
    """A ``multiprocessing`` connection whose ``recv`` polls for up to ``spin_s`` seconds before it blocks.

    Blocking in ``recv`` idles the CPU, and on a virtual machine an idle vCPU is handed back to the host:
    the next step then starts on a cold core. Polling keeps the core, at the price of burning it while
    waiting, so it is only worth it with a core per process. ``adaptive``: poll only while
    :func:`machine_has_room` (checked once a second), so that a process sharing its cores with other jobs
    (the pipeline's parallel SAC runs) blocks instead of taking their time, and spins once they are done.
    """

    def __init__(self, conn, spin_s: float = SPIN_S, adaptive: bool = False):
        self._conn, self.spin_s, self.adaptive = conn, float(spin_s), bool(adaptive)
        self._next_check, self._room = 0.0, True

    def spinning(self) -> bool:
        """Whether the next ``recv`` may poll."""
        if self.spin_s <= 0:
            return False
        if self.adaptive:
            now = time.monotonic()
            if now >= self._next_check:
                self._next_check, self._room = now + 1.0, machine_has_room()
            return self._room
        return True

    def recv(self):
        conn = self._conn
        if not conn.poll(0) and self.spinning():
            end = time.perf_counter() + self.spin_s
            while not conn.poll(0) and time.perf_counter() < end:
                pass
        return conn.recv()

    def __getattr__(self, name):
        return getattr(self._conn, name)


def _spin_worker(remote, parent_remote, env_fn_wrapper, spin_s: float, adaptive: bool) -> None:
    """SB3's ``SubprocVecEnv`` worker, waiting for commands with :class:`SpinConnection`."""
    _worker(SpinConnection(remote, spin_s, adaptive), parent_remote, env_fn_wrapper)


class LeanSAC(SAC):
    """SB3 ``SAC`` with two exact shortcuts in its update (same parameters, bit for bit).

    * The actor loss ``Q(s, pi(s))`` back-propagates through the critics only to the action: SB3 builds
      the graph with the critics' weights as leaves too, so autograd computes their gradients, which the
      next critic update discards (its ``zero_grad`` comes first). Here the critics' forward pass for an
      action that carries a gradient runs with their weights detached.
    * Adam's ``foreach`` implementation (one multi-tensor kernel per step instead of a loop over the
      parameters; PyTorch uses it by default on GPUs only).
    """

    def _setup_model(self) -> None:
        optimizer_kwargs = self.policy_kwargs.setdefault("optimizer_kwargs", {})
        optimizer_kwargs.setdefault("foreach", True)
        super()._setup_model()
        if type(self.critic) is ContinuousCritic:
            self.critic.__class__ = LeanCritic  # same module, same parameters: only ``forward`` differs


class LeanCritic(ContinuousCritic):
    """SB3's ``ContinuousCritic`` whose weights take no gradient when the action carries one (the actor loss)."""

    def forward(self, obs, actions):
        if not (torch.is_grad_enabled() and actions.requires_grad):
            return super().forward(obs, actions)
        params = [p for p in self.parameters() if p.requires_grad]
        for p in params:
            p.requires_grad_(False)
        try:
            return super().forward(obs, actions)
        finally:
            for p in params:
                p.requires_grad_(True)


class SeededSubprocVecEnv(SubprocVecEnv):
    """``SubprocVecEnv`` whose seeded reset also re-seeds this process's global ``np.random``.

    The task's Gymnasium env re-seeds the global ``np.random`` on a seeded reset
    (``PegInHoleGymEnv.reset``); in a ``DummyVecEnv`` that is the learner's process, and SB3's replay
    sampling draws from that generator afterwards. Doing the same here keeps the learner's draws, hence
    the updates, equal to the in-process path's (``DummyVecEnv`` resets env 0 .. n-1 in order, so the
    last seeded env's seed wins).
    """

    def __init__(self, env_fns, start_method: str | None = None, spin_s: float | None = None):
        """``spin_s``: busy-wait on the pipes for up to this long (s) before blocking, in both the workers and
        this process (:class:`SpinConnection`); 0: block (SB3's behaviour). ``None`` (adaptive): where there
        is a CPU for each env process and this one (:func:`available_cpus`), :data:`SPIN_S` while the
        machine's load leaves room (:func:`machine_has_room`); elsewhere 0."""
        adaptive = spin_s is None
        if spin_s is None:
            spin_s = SPIN_S if len(env_fns) + 1 <= available_cpus() else 0.0
        if isinstance(spin_s, bool) or not isinstance(spin_s, (int, float)) or not 0.0 <= spin_s <= 10.0:
            raise ValueError(f"spin_s={spin_s!r} must be a number of seconds in [0, 10]")
        self.spin_s, self.adaptive_spin = float(spin_s), adaptive and spin_s > 0
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        # SB3's SubprocVecEnv.__init__ (2.x), with the spinning worker and connections.
        self.waiting, self.closed = False, False
        ctx = mp.get_context(start_method)
        pipes = [ctx.Pipe() for _ in env_fns]
        self.remotes = [SpinConnection(remote, self.spin_s, self.adaptive_spin) for remote, _ in pipes]
        self.work_remotes = [work for _, work in pipes]
        self.processes = []
        for (remote, work_remote), env_fn in zip(pipes, env_fns, strict=True):
            args = (work_remote, remote, CloudpickleWrapper(env_fn), self.spin_s, self.adaptive_spin)
            process = ctx.Process(target=_spin_worker, args=args, daemon=True)
            process.start()
            self.processes.append(process)
            work_remote.close()
        self.remotes[0].send(("get_spaces", None))
        observation_space, action_space = self.remotes[0].recv()
        VecEnv.__init__(self, len(env_fns), observation_space, action_space)

    def reset(self):
        seeds = [s for s in self._seeds if s is not None]
        obs = super().reset()
        if seeds:
            np.random.seed(int(seeds[-1]))
        return obs


def _reads_model(callback: BaseCallback, steps_after: int) -> bool:
    """Whether ``callback``'s next ``on_step`` (at ``num_timesteps == steps_after``) may read the model
    or stop training (conservatively ``True`` for callbacks this module does not know)."""
    from robosuite_peg.rl.callbacks import EpisodeLog, LatestCheckpoint

    if isinstance(callback, CallbackList):
        return any(_reads_model(c, steps_after) for c in callback.callbacks)
    if isinstance(callback, EpisodeLog) or (isinstance(callback, ConvertCallback) and callback.callback is None):
        return False  # learn(callback=None) wraps "no callback" in a ConvertCallback
    if isinstance(callback, LatestCheckpoint):
        return callback._next is None or steps_after >= callback._next
    if isinstance(callback, EvalCallback):
        return callback.eval_freq > 0 and (callback.n_calls + 1) % callback.eval_freq == 0
    return True


class OverlapSAC(LeanSAC):
    """SB3 ``SAC`` whose update overlaps the last env step of each rollout (see the module docstring).

    Needs a ``SubprocVecEnv`` to overlap anything (with a ``DummyVecEnv`` ``step_async`` does no work
    and the loop is SB3's). ``overlap_stats`` counts the updates run ahead and those that waited.
    """

    _trained_ahead = False

    def _setup_model(self) -> None:
        super()._setup_model()
        self.overlap_stats = {"ahead": 0, "waited": 0}

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "overlap_stats", "_trained_ahead"]

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self._trained_ahead:  # the update of this rollout already ran during its last env step
            self._trained_ahead = False
            return
        super().train(gradient_steps=gradient_steps, batch_size=batch_size)

    def _ahead_upper_bound(self, env, callback: BaseCallback, replay_buffer: ReplayBuffer) -> int | None:
        """The batch upper bound for an update run ahead of this env step, ``None`` if it may not run ahead."""
        steps_after = self.num_timesteps + env.num_envs
        if not isinstance(env, SubprocVecEnv) or type(replay_buffer) is not ReplayBuffer:
            return None
        if replay_buffer.optimize_memory_usage or self.gradient_steps < 1 or steps_after <= self.learning_starts:
            return None
        if _reads_model(callback, steps_after):
            return None
        upper = replay_buffer.buffer_size if replay_buffer.full else replay_buffer.pos + 1
        # The draws SB3's train() will make (ReplayBuffer.sample, then _get_samples' env indices), on a copy.
        state = np.random.get_state()
        try:
            hit = False
            for _ in range(self.gradient_steps):
                hit |= bool(np.any(np.random.randint(0, upper, size=self.batch_size) == replay_buffer.pos))
                np.random.randint(0, high=replay_buffer.n_envs, size=(self.batch_size,))
        finally:
            np.random.set_state(state)
        if hit:
            self.overlap_stats["waited"] += 1
            return None
        return upper

    def _train_ahead(self, env, replay_buffer: ReplayBuffer, upper: int) -> None:
        def sample(batch_size: int, env=None):  # BaseBuffer.sample with the post-step upper bound
            return replay_buffer._get_samples(np.random.randint(0, upper, size=batch_size), env=env)

        self._update_current_progress_remaining(self.num_timesteps + env.num_envs, self._total_timesteps)
        replay_buffer.sample = sample
        try:
            super().train(gradient_steps=self.gradient_steps, batch_size=self.batch_size)
        finally:
            del replay_buffer.sample
        self._trained_ahead = True
        self.overlap_stats["ahead"] += 1

    def collect_rollouts(self, env, callback: BaseCallback, train_freq, replay_buffer: ReplayBuffer, action_noise=None,
                         learning_starts: int = 0, log_interval: int | None = None) -> RolloutReturn:
        """SB3's ``OffPolicyAlgorithm.collect_rollouts`` (2.x), the last step's update run ahead when it may."""
        self.policy.set_training_mode(False)
        num_collected_steps, num_collected_episodes = 0, 0
        if env.num_envs > 1:
            assert train_freq.unit == TrainFrequencyUnit.STEP, "You must use only one env when doing episodic training."
        if self.use_sde:
            self.actor.reset_noise(env.num_envs)
        callback.on_rollout_start()
        continue_training = True
        while should_collect_more_steps(train_freq, num_collected_steps, num_collected_episodes):
            if self.use_sde and self.sde_sample_freq > 0 and num_collected_steps % self.sde_sample_freq == 0:
                self.actor.reset_noise(env.num_envs)
            actions, buffer_actions = self._sample_action(learning_starts, action_noise, env.num_envs)
            last = train_freq.unit == TrainFrequencyUnit.STEP and num_collected_steps + 1 == train_freq.frequency
            upper = self._ahead_upper_bound(env, callback, replay_buffer) if last else None
            if upper is None:
                new_obs, rewards, dones, infos = env.step(actions)
            else:
                env.step_async(actions)
                self._train_ahead(env, replay_buffer, upper)
                new_obs, rewards, dones, infos = env.step_wait()
            self.num_timesteps += env.num_envs
            num_collected_steps += 1
            callback.update_locals(locals())
            if not callback.on_step():
                return RolloutReturn(num_collected_steps * env.num_envs, num_collected_episodes, continue_training=False)
            self._update_info_buffer(infos, dones)
            self._store_transition(replay_buffer, buffer_actions, new_obs, rewards, dones, infos)
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._on_step()
            for idx, done in enumerate(dones):
                if done:
                    num_collected_episodes += 1
                    self._episode_num += 1
                    if action_noise is not None:
                        action_noise.reset(**(dict(indices=[idx]) if env.num_envs > 1 else {}))
                    if log_interval is not None and self._episode_num % log_interval == 0:
                        self.dump_logs()
        callback.on_rollout_end()
        return RolloutReturn(num_collected_steps * env.num_envs, num_collected_episodes, continue_training)
