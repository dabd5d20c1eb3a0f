"""Fused-state SAC training speed: where a step's time goes, old (serial) path vs new (overlapped) path, one run.

Run: ``python benchmarks/sac_speed.py [--steps 600] [--state fusion] [--spin adaptive|on|off]``. Both paths train SB3 SAC with
the project's settings (batch 256, 1 gradient step per env step, one torch thread per process) on the
same env (``fusion``: an untrained encoder of the real architecture, camera on) after 200 random steps
(not timed) and with the replay buffer filled to ``--buffer`` transitions (copies of those random ones:
the update costs the same, and how often an update needs the newest transition, ``1 - (1 - 1/N)^256``,
is that of a run ``N`` steps in; the quick preset's SAC run averages N ~ 20 000), taking turns in chunks of ``--steps / 3`` so that the machine's drift cancels:

* **old**: SB3's ``SAC`` on a ``DummyVecEnv``: env, render, encoder, replay sampling and update in series,
  the env stepping with robosuite's stock per-substep code
  (``stock_substep_code`` of ``benchmarks/stock_code.py``, the same physics bit for bit): what
  ``train-sac`` ran before the throughput work;
* **lean**: :class:`robosuite_peg.rl.overlap.LeanSAC` (``train-sac``'s default), still serial: the same
  updates bit for bit, without the critics' weight gradients in the actor loss, with foreach Adam, and the
  env's per-substep shortcuts;
* **new**: :class:`robosuite_peg.rl.overlap.OverlapSAC` (``train-sac --overlap``) on a one-env
  ``SeededSubprocVecEnv``: the env (physics, render, encoder) runs in its own process while the learner
  samples and updates, both busy-waiting on the pipe (one core each); the same transitions and updates
  (``tests/test_rl.py``).

Per component it prints milliseconds per env step: the env's work (measured inside the env's process:
physics and controller, render, encoder, episode resets), the learner's (replay sampling, gradient step,
logging, the rest: acting, storing, IPC) and, for the new path, how long the learner waited for the env and
how long the env process waited for the learner, and the share of CPU time the host stole while each path
ran (``/proc/stat``). ``--spin on|off`` forces the new path's pipes to busy-wait or block. The last
lines are the training-speed ratio new / old as measured, and as the components predict it on two idle
cores (the env side beside the learner side), which a shared machine cannot show.
"""

from __future__ import annotations

# ruff: noqa: I001  (robosuite_peg first: it picks the GL backend)
import robosuite_peg  # noqa: F401

import argparse
import contextlib
import tempfile
import time
from pathlib import Path

import gymnasium
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from robosuite_peg.fusion import FusionModel
from robosuite_peg.fusion.model import ArchConfig
from robosuite_peg.fusion.preprocess import pose_stats
from robosuite_peg.fusion.train import save_checkpoint
from robosuite_peg.rl import SACConfig
from robosuite_peg.rl.overlap import SPIN_S, LeanSAC, OverlapSAC, SeededSubprocVecEnv
from robosuite_peg.rl.train import build_env

from _timing import Stopwatch
from stock_code import stock_substep_code

WARMUP = 200
PATHS = ("old", "lean", "new")
ALGOS = {"old": SAC, "lean": LeanSAC, "new": OverlapSAC}
SPIN = {"adaptive": None, "on": SPIN_S, "off": 0.0}


class TimedEnv(gymnasium.Wrapper):
    """Times ``step`` and, inside it, the camera render and the fusion encoder (read back with ``get_attr``)."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        self.watches = {k: Stopwatch() for k in ("step", "render", "encoder", "reset")}
        task = env.unwrapped.robosuite_env
        if hasattr(task, "_render_camera"):
            task._render_camera = self.watches["render"].wrap(task._render_camera)
        layer = env
        while isinstance(layer, gymnasium.Wrapper):
            if type(layer).__name__ == "FusionObservation":
                layer.observation = self.watches["encoder"].wrap(layer.observation)
            layer = layer.env
        self.inside_reset = {"render": 0.0, "encoder": 0.0}
        self.step = self.watches["step"].wrap(self.step)
        self._reset = self.watches["reset"].wrap(self.reset)
        self.reset = self._timed_reset

    def _timed_reset(self, **kwargs):
        # A reset renders and encodes too: its share is counted in "reset", not in "render"/"encoder".
        before = [self.watches[k].total for k in ("render", "encoder")]
        try:
            return self._reset(**kwargs)
        finally:
            for k, t in zip(("render", "encoder"), before, strict=True):
                w = self.watches[k]
                self.inside_reset[k] += w.total - t

    def timings(self) -> dict:
        """Seconds in ``step`` and ``reset`` (whole calls) and in rendering and encoding during steps."""
        out = {k: w.total for k, w in self.watches.items()}
        for k, t in self.inside_reset.items():
            out[k] -= t
        return out

    def reset_timings(self) -> None:
        for w in self.watches.values():
            w.reset()
        self.inside_reset = {"render": 0.0, "encoder": 0.0}


def timed_env(config: SACConfig, encoder: str | None) -> gymnasium.Env:
    return TimedEnv(Monitor(build_env(config, encoder, training=True)))


def learner_watches(model) -> dict:
    sw = {k: Stopwatch() for k in ("sample", "train", "logging", "wait")}
    buf = model.replay_buffer
    buf._get_samples = sw["sample"].wrap(buf._get_samples)
    model.dump_logs = sw["logging"].wrap(model.dump_logs)
    model._update_info_buffer = sw["logging"].wrap(model._update_info_buffer)
    model.env.step_wait = sw["wait"].wrap(model.env.step_wait)
    return sw


_TRAIN_WATCHES: dict[int, Stopwatch] = {}
_sac_train = SAC.train


def _timed_train(self, *args, **kwargs):
    """``SAC.train`` timed per model (``OverlapSAC`` calls it through ``super()``, so patch the class)."""
    return _TRAIN_WATCHES[id(self)].wrap(_sac_train)(self, *args, **kwargs)


def substep_code(path: str):
    """The old path's env runs robosuite's stock per-substep code (in this process: "new" steps in its own)."""
    return stock_substep_code() if path == "old" else contextlib.nullcontext()


def cpu_ticks() -> np.ndarray:
    """The machine's (busy + idle, stolen) CPU ticks so far (``/proc/stat``; zeros where it does not exist).

    Steal is the time the host ran something else while this VM's vCPUs had work: the share this
    benchmark cannot control, printed per path."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return np.zeros(2)
    return np.array([sum(fields), fields[7]], dtype=float)


def prefill(buf, n: int) -> None:
    """Fill ``buf`` up to ``n`` transitions with copies of those it holds (timings only)."""
    have = buf.pos
    if n <= have:
        return
    src = np.arange(have, n) % have
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        arr = getattr(buf, name)
        arr[have:n] = arr[src]
    buf.pos = n


def report(args, rows: dict, done: dict, wall: dict, cpu: dict, stats: dict) -> None:
    """Print the per-component table (``rows``: ms per env step per path), the host's CPU steal, the speeds
    and the two-idle-cores model."""
    print(f"SAC training speed, state {args.state}, one torch thread per process, {done['old']} timed steps per path "
          f"(after {WARMUP} random, buffer {args.buffer}), ms per env step")
    print(f"  {'component':28s} {'old':>10s} {'lean':>10s} {'new (overlap)':>14s} {'lean/old':>9s} {'new/old':>8s}")
    fmt = lambda v, w: "–".rjust(w) if v is None else f"{v:{w}.2f}"  # noqa: E731
    for key in rows["old"]:
        o, le, n = rows["old"][key], rows["lean"][key], rows["new"][key]
        ratios = [f"{x / o:{w}.2f}" if (o and x is not None) else " " * w for x, w in ((le, 9), (n, 8))]
        print(f"  {key:28s} {fmt(o, 10)} {fmt(le, 10)} {fmt(n, 14)} {ratios[0]} {ratios[1]}")
    steal = {p: 100.0 * cpu[p][1] / cpu[p][0] if cpu[p][0] else float("nan") for p in PATHS}
    print(f"  CPU time stolen by the host while each path ran: old {steal['old']:.0f} %, lean {steal['lean']:.0f} %, "
          f"new {steal['new']:.0f} %")
    rate = {p: done[p] / wall[p] for p in PATHS}
    print(f"  env steps/s: old {rate['old']:.1f}, lean {rate['lean']:.1f}, new {rate['new']:.1f}; "
          f"lean / old {rate['lean'] / rate['old']:.2f}, new / old {rate['new'] / rate['old']:.2f} "
          f"(updates run during the env step: {stats['ahead']}, waited for it: {stats['waited']})")
    # What the overlap buys where the two processes get a core each (this machine is shared, so the
    # measured "new" pays for the other load): the serial path's components, env side beside learner side.
    o = rows["lean"]
    env_side = o["env (physics, controller)"] + o["render"] + o["encoder (batch 1)"] + o["episode resets"]
    learner_side = o["replay sampling"] + o["gradient step"] + o["logging"]
    model_ms = max(env_side, learner_side) + rows["new"]["rest (act, store, IPC)"]
    print(f"  model, 2 idle cores: max(env side {env_side:.1f}, learner side {learner_side:.1f}) + rest "
          f"{rows['new']['rest (act, store, IPC)']:.1f} = {model_ms:.1f} ms/step, "
          f"new / old {rows['old']['wall'] / model_ms:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600, help="timed env steps per path")
    parser.add_argument("--buffer", type=int, default=10_000, help="replay buffer fill when timing starts")
    parser.add_argument("--state", default="fusion", choices=("fusion", "privileged", "pose_ft"))
    parser.add_argument("--spin", default="adaptive", choices=tuple(SPIN),
                        help="the new path's pipes: busy-wait while the load leaves room (train-sac's default), always, never")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    SAC.train = _timed_train
    chunk = max(args.steps // 3, 1)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = None
        if args.state == "fusion":
            ckpt = str(Path(tmp) / "fusion.pt")
            save_checkpoint(ckpt, FusionModel(ArchConfig()), pose_stats(torch.randn(16, 6)), 0.01)
        cfg = SACConfig(state=args.state, total_steps=10**6, learning_starts=WARMUP, seed=0, device="cpu")
        models, watches, wall, done = {}, {}, dict.fromkeys(PATHS, 0.0), dict.fromkeys(PATHS, 0)
        cpu = {p: np.zeros(2) for p in PATHS}
        for path in PATHS:
            factory = lambda: timed_env(cfg, ckpt)  # noqa: E731
            env = (DummyVecEnv([factory]) if path != "new"
                   else SeededSubprocVecEnv([factory], start_method="forkserver", spin_s=SPIN[args.spin]))
            algo = ALGOS[path]
            model = algo("MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=max(args.buffer, WARMUP) + 4 * args.steps, learning_starts=WARMUP,
                         batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=1, gradient_steps=1,
                         policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=0, device="cpu", verbose=0)
            _TRAIN_WATCHES[id(model)] = Stopwatch()
            with substep_code(path):
                model.learn(WARMUP + 1, reset_num_timesteps=True)  # random warm-up (+1 update), not timed
            prefill(model.replay_buffer, args.buffer)
            models[path], watches[path] = model, learner_watches(model)
            _TRAIN_WATCHES[id(model)].reset()
            env.env_method("reset_timings")
        while min(done.values()) < args.steps:
            for path in PATHS:
                with substep_code(path):
                    t, cpu0 = time.perf_counter(), cpu_ticks()
                    models[path].learn(chunk, reset_num_timesteps=False)
                    wall[path] += time.perf_counter() - t
                    cpu[path] += cpu_ticks() - cpu0
                done[path] += chunk
        rows = {}
        for path in PATHS:
            n, sw, m = done[path], watches[path], models[path]
            env_t = m.env.env_method("timings")[0]
            train = _TRAIN_WATCHES[id(m)].total - sw["sample"].total
            learner = {"replay sampling": sw["sample"].total, "gradient step": train, "logging": sw["logging"].total}
            wait = sw["wait"].total
            rows[path] = {
                "env (physics, controller)": env_t["step"] - env_t["render"] - env_t["encoder"],
                "render": env_t["render"], "encoder (batch 1)": env_t["encoder"],
                "episode resets": env_t["reset"], **learner,
                "learner waits for env": wait if path == "new" else None,
                "env process idle": wall[path] - env_t["step"] - env_t["reset"] if path == "new" else None,
                "rest (act, store, IPC)": wall[path] - sum(learner.values())
                                          - (wait if path == "new" else env_t["step"] + env_t["reset"]),
                "wall": wall[path],
            }
            rows[path] = {k: (None if v is None else 1000.0 * v / n) for k, v in rows[path].items()}
        report(args, rows, done, wall, cpu, models["new"].overlap_stats)
        for m in models.values():
            m.env.close()


if __name__ == "__main__":
    main()
