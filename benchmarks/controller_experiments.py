"""Controller experiments on the PegInHoleMultiShape task: pushing the peg onto the rigid block top.

Shared by ``examples/admittance_demo.py`` (plots), ``tests/test_controller.py`` (assertions) and
``benchmarks/controller_speed.py``, so the figures in the README and the tested numbers come from one
piece of code. Not part of the installed package (it was ``robosuite_peg.controllers.experiments``):
benchmarks import it as ``controller_experiments`` (their folder is first on ``sys.path``), the tests and
the example put ``benchmarks/`` on ``sys.path`` first.

The push: the peg tip starts at rest ``approach_m`` above the block top, 60 mm beside the hole; the
commanded tip position then descends at ``speed_m_per_step`` per policy step to ``depth_m`` *below*
the top (into the rigid block) and is held there for ``hold_s``. Stock OSC gets the same
command as an absolute goal (``input_type="absolute"``, world frame): robosuite's default delta mode
re-bases its goal on the current position at every step, and pushing a delta of ``depth_m`` each step
is the same steady command.

Forces are reported two ways:

* ``ft_z``: the task's ``ft`` observation (z, N), the mean over each 0.1 s control period: the sensor
  at the policy's bandwidth, what the policy and the paper's Fig. 8 see;
* ``peak_n``: the largest per-simulation-step force magnitude in each control period. At contact onset
  a rigid MuJoCo contact stops the arm's reflected inertia (tens of kg at the tip, joint armature
  included) within one or two 2 ms steps, so this shows an impact spike of ``m_eff * v / dt`` that no
  controller running at the simulation rate can prevent; it scales with the approach speed.

Contact-force realism (``benchmarks/force_realism.py``, ``tests/test_controller.py``):

* :func:`fast_descent`: full-action descents (action z = -1) from above onto the block top beside the
  hole; the per-episode peak single-substep force (the impact).
* :func:`top_push`: the tip starts 2 mm above the block top and the policy pushes straight down at
  full action for 30 steps; lateral drift of the tip and the end-of-step force against the step's
  mean (chatter).
* :func:`reflected_mass`: the operational-space inertia at the tool, what an impact has to stop.

``legacy=True`` in :func:`make_push_env` builds the controller and arm as they were before the
contact-force fixes (:data:`~robosuite_peg.controllers.admittance.LEGACY_OVERRIDES` and robosuite's
joint armature), so one run can measure both.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from robosuite_peg.models import physics

CONTROLLERS = ("admittance", "osc")
"""Controllers :func:`block_push` compares: this package's admittance controller, robosuite's OSC_POSITION."""


@dataclass
class PushResult:
    """Time series of one block push, one entry per control step.

    Attributes:
        controller: ``"admittance"`` or ``"osc"``.
        time_s: time since the push started, s.
        ft_z: z force of the ``ft`` observation (sensor frame, +z along the peg, so pressing reads < 0), N.
        peak_n: largest per-substep force magnitude in the control period, N.
        command_z_mm: commanded tip height relative to the block top, mm.
        tip_z_mm: tip height relative to the block top, mm.
        stiffness: the admittance stiffness K (N/m) for ``"admittance"``, else ``nan``.
        force_limit: the admittance force limit (N) for ``"admittance"``, else ``nan``.
    """

    controller: str
    time_s: np.ndarray
    ft_z: np.ndarray
    peak_n: np.ndarray
    command_z_mm: np.ndarray
    tip_z_mm: np.ndarray
    stiffness: float
    force_limit: float

    def steady_force(self, last_s: float = 0.5) -> float:
        """Mean contact force magnitude (N) over the last ``last_s`` seconds."""
        dt = self.time_s[1] - self.time_s[0]
        n = max(1, int(round(last_s / dt)))
        return float(-np.mean(self.ft_z[-n:]))


PUSH_25N_OVERRIDES = {"force_limit": 25.0, "admittance_stiffness": [200.0, 200.0, 2000.0]}
"""Controller overrides of the sustained 25 N push: a stiff tool axis (``K_z d`` = 25 N at 12.5 mm) so
that the force limit, set to 25 N, is what holds the push. With the default ``K_z`` = 200 N/m a push
reaches only ~10-12 N before the set-point meets the floor of the task's set-point box (5 mm below the
hole's bottom), which bounds a policy's steady push on the block top by itself."""


def make_push_env(controller: str, seed: int = 0, legacy: bool = False, overrides: dict | None = None,
                  legacy_armature: bool | None = None, **env_kwargs):
    """A camera-free, noise-free square-peg task with the given controller (see :data:`CONTROLLERS`).

    Args:
        controller: ``"admittance"`` or ``"osc"``.
        seed: env seed.
        legacy: admittance only: the controller and the arm's joint armature as they were before the
            contact-force fixes (:data:`~robosuite_peg.controllers.admittance.LEGACY_OVERRIDES`,
            robosuite's armature instead of :data:`~robosuite_peg.models.physics.ARM_ARMATURE_KG_M2`).
        overrides: admittance config overrides (on top of ``legacy``'s); ignored when ``env_kwargs``
            holds ``controller_configs``.
        legacy_armature: robosuite's joint armature (``True``) or the task's (``False``) whatever the
            controller; default: as ``legacy``.
        **env_kwargs: passed to ``robosuite.make``.
    """
    import robosuite
    from robosuite.controllers import load_composite_controller_config

    from robosuite_peg.controllers import load_admittance_config
    from robosuite_peg.controllers.admittance import LEGACY_OVERRIDES

    if controller not in CONTROLLERS:
        raise ValueError(f"controller={controller!r}; valid controllers are {list(CONTROLLERS)}")
    kwargs = dict(use_camera_obs=False, has_offscreen_renderer=False, sensor_noise=None, friction_range=None,
                  peg_shape="square", seed=seed)
    kwargs.update(env_kwargs)
    if controller == "osc":
        config = load_composite_controller_config(controller="BASIC", robot="UR5e")
        config["body_parts"]["right"].update(type="OSC_POSITION", input_type="absolute", input_ref_frame="world")
        kwargs["controller_configs"] = config
    elif "controller_configs" not in kwargs and (legacy or overrides):
        kwargs["controller_configs"] = load_admittance_config(**{**(LEGACY_OVERRIDES if legacy else {}),
                                                                 **(overrides or {})})
    with legacy_arm(legacy if legacy_armature is None else legacy_armature):
        return robosuite.make("PegInHoleMultiShape", robots="UR5e", **kwargs)


@contextlib.contextmanager
def legacy_arm(enabled: bool = True) -> Iterator[None]:
    """While active, envs are built with robosuite's joint armature (``enabled``) or with
    :data:`~robosuite_peg.models.physics.ARM_ARMATURE_KG_M2`'s default (not ``enabled``); the constant
    is read by ``configure_arm`` at build time and restored on exit."""
    armature = physics.ARM_ARMATURE_KG_M2
    try:
        physics.ARM_ARMATURE_KG_M2 = None if enabled else armature
        yield
    finally:
        physics.ARM_ARMATURE_KG_M2 = armature


def _block_top(env) -> tuple[float, np.ndarray]:
    """Height of the block top and a point on it 60 mm beside the hole (world, m); names the slow zone."""
    top = float(env.hole_entry_pos[2])
    if hasattr(env.controller, "set_slow_zone"):
        env.controller.set_slow_zone(top)  # what the task does at reset (idempotent)
    return top, env.hole_entry_pos[:2] + np.array([0.06, 0.0])


def reflected_mass(env) -> np.ndarray:
    """(3, 3) operational-space inertia of the arm at the controller's reference site now, kg
    (``Lambda = (J M^-1 J^T)^-1`` of the translational rows, orientation coupled in): the mass a
    contact at the tool has to stop."""
    from robosuite.utils.control_utils import opspace_matrices

    ctrl = env.controller
    ctrl.update(force=True)
    _, lambda_pos, _, _ = opspace_matrices(ctrl.mass_matrix, ctrl.J_full, ctrl.J_pos, ctrl.J_ori)
    return np.array(lambda_pos)


@dataclass
class DescentResult:
    """Full-action descents onto the block top (:func:`fast_descent`).

    Attributes:
        peak_n: per episode, the largest single-substep force magnitude, N.
        peak_10hz_n: per episode, the largest step-mean force (the 10 Hz reading), N.
        contact_step: per episode, the first step with a substep force over 1 N (-1: none).
        mass_z_kg: reflected mass along z at the start pose, kg.
    """

    peak_n: np.ndarray
    peak_10hz_n: np.ndarray
    contact_step: np.ndarray
    mass_z_kg: float


def fast_descent(env, episodes: int = 3, steps: int = 25, heights_m=(0.06, 0.08, 0.10), seed: int = 0) -> DescentResult:
    """Come down on the block top at full action (z = -1) from ``heights_m`` above it (the task's start
    heights), 60 mm beside the hole, ``steps`` steps per episode (cycled over the heights).

    Args:
        env: made by :func:`make_push_env` (any controller config).
        episodes: number of descents (> 0).
        steps: steps per descent (> 0); enough to reach the block and push on it.
        heights_m: start heights of the tip above the block top, m (> 0).
        seed: seeds the small lateral start jitter (+-5 mm).
    """
    if episodes < 1 or steps < 1 or not all(np.isfinite(h) and h > 0 for h in heights_m):
        raise ValueError(f"episodes={episodes}, steps={steps} must be >= 1 and heights_m={heights_m} > 0")
    rng = np.random.default_rng(seed)
    peaks, peaks_10, first, mass = [], [], [], float("nan")
    for k in range(episodes):
        env.reset()
        top, xy = _block_top(env)
        xy = xy + rng.uniform(-0.005, 0.005, 2)
        env.place_tip(np.array([xy[0], xy[1], top + heights_m[k % len(heights_m)]]))
        if k == 0:
            mass = float(reflected_mass(env)[2, 2])
        rows = []
        for _ in range(steps):
            info = env.step(np.concatenate([[0.0, 0.0, -1.0], np.zeros(env.action_dim - 3)]))[3]
            rows.append((info["peak_force_n"], info["mean_force_n"]))
        rows = np.array(rows)
        touched = np.flatnonzero(rows[:, 0] > 1.0)
        peaks.append(rows[:, 0].max())
        peaks_10.append(rows[:, 1].max())
        first.append(int(touched[0]) if touched.size else -1)
    return DescentResult(np.array(peaks), np.array(peaks_10), np.array(first), mass)


@dataclass
class TopPushResult:
    """A straight-down push on the block top (:func:`top_push`), one entry per step.

    Attributes:
        end_n: force magnitude at the end of each step (``info["contact_force_n"]``), N.
        mean_n: magnitude of each step's mean force (``info["mean_force_n"]``), N.
        peak_n: largest single-substep force in each step, N.
        drift_mm: lateral (x, y) distance of the tip from its start after each step, mm.
    """

    end_n: np.ndarray
    mean_n: np.ndarray
    peak_n: np.ndarray
    drift_mm: np.ndarray

    def steady(self, settle_steps: int = 10, min_force_n: float = 2.0) -> np.ndarray:
        """Indices of the steady-contact steps: after ``settle_steps``, with a step mean > ``min_force_n``."""
        idx = np.arange(len(self.mean_n))
        return idx[(idx >= settle_steps) & (self.mean_n > min_force_n)]

    def end_over_mean(self, settle_steps: int = 10) -> np.ndarray:
        """End-of-step force over the step's mean force in the steady steps (1: no chatter)."""
        idx = self.steady(settle_steps)
        return self.end_n[idx] / self.mean_n[idx]

    def chatter(self, settle_steps: int = 10) -> float:
        """Worst ``|end / mean - 1|`` over the steady steps (``inf`` if there is no steady contact)."""
        ratio = self.end_over_mean(settle_steps)
        return float(np.max(np.abs(ratio - 1.0))) if ratio.size else float("inf")


def top_push(env, steps: int = 30, approach_m: float = 0.002) -> TopPushResult:
    """Push straight down (action z = -1) on the block top, 60 mm beside the hole, for ``steps`` steps,
    starting ``approach_m`` above it at rest (the user's "push on the block top for 30 steps").

    Args:
        env: made by :func:`make_push_env` (any admittance config: the force limit sets the push).
        steps: number of steps (> 0).
        approach_m: start height of the tip above the block top, m (>= 0).
    """
    if steps < 1 or not np.isfinite(approach_m) or approach_m < 0:
        raise ValueError(f"steps={steps} must be >= 1 and approach_m={approach_m!r} >= 0")
    env.reset()
    top, xy = _block_top(env)
    env.place_tip(np.array([xy[0], xy[1], top + approach_m]))
    start = env.peg_tip_pos[:2].copy()
    action = np.concatenate([[0.0, 0.0, -1.0], np.zeros(env.action_dim - 3)])
    rows = []
    for _ in range(steps):
        info = env.step(action)[3]
        rows.append((info["contact_force_n"], info["mean_force_n"], info["peak_force_n"],
                     1e3 * float(np.linalg.norm(env.peg_tip_pos[:2] - start))))
    data = np.array(rows)
    return TopPushResult(end_n=data[:, 0], mean_n=data[:, 1], peak_n=data[:, 2], drift_mm=data[:, 3])


def block_push(
    controller: str = "admittance",
    depth_m: float = 0.010,
    hold_s: float = 2.0,
    approach_m: float = 0.002,
    speed_m_per_step: float = 0.002,
    seed: int = 0,
    env=None,
) -> PushResult:
    """Push the peg ``depth_m`` into the block top and hold it there (see the module docstring).

    Args:
        controller: ``"admittance"`` or ``"osc"``.
        depth_m: final commanded depth below the block top, m (> 0).
        hold_s: time the final command is held, s (> 0).
        approach_m: start height of the tip above the block top, m (>= 0).
        speed_m_per_step: descent of the command per control step, m (> 0).
        seed: env seed.
        env: reuse this env (made by :func:`make_push_env` with the same controller) instead of a new one.
    """
    for name, value, low in (("depth_m", depth_m, 0.0), ("hold_s", hold_s, 0.0), ("speed_m_per_step", speed_m_per_step, 0.0)):
        if not np.isfinite(value) or value <= low:
            raise ValueError(f"{name}={value!r} must be > {low}")
    if not np.isfinite(approach_m) or approach_m < 0:
        raise ValueError(f"approach_m={approach_m!r} must be >= 0")
    own_env = env is None
    env = make_push_env(controller, seed) if own_env else env
    try:
        env.reset()
        top, xy = _block_top(env)  # on the block top, beside the hole
        env.place_tip(np.array([xy[0], xy[1], top + approach_m]))
        ctrl = env.controller
        descent_steps = int(np.ceil((approach_m + depth_m) / speed_m_per_step))
        n_steps = descent_steps + int(round(hold_s * env.control_freq))
        command = top + approach_m
        rows = []
        for _ in range(n_steps):
            command = max(top - depth_m, command - speed_m_per_step)
            if controller == "osc":
                # Absolute goal for the controller's reference site, offset so that the *tip* goes there.
                action = np.array([xy[0], xy[1], command]) + (ctrl.ref_pos - env.peg_tip_pos)
            else:
                goal = np.array([xy[0], xy[1], command])
                action = np.clip((goal - ctrl.goal_pos) / env.action_scale_m, -1.0, 1.0)
            obs, _, _, info = env.step(action)
            rows.append((obs["ft"][2], info["peak_force_n"], (command - top) * 1e3, (env.peg_tip_pos[2] - top) * 1e3))
        data = np.array(rows, dtype=float)
        is_adm = hasattr(ctrl, "adm_stiffness")
        return PushResult(
            controller=controller,
            time_s=np.arange(1, n_steps + 1) / env.control_freq,
            ft_z=data[:, 0],
            peak_n=data[:, 1],
            command_z_mm=data[:, 2],
            tip_z_mm=data[:, 3],
            stiffness=float(ctrl.adm_stiffness[2]) if is_adm else float("nan"),
            force_limit=float(ctrl.force_limit) if is_adm else float("nan"),
        )
    finally:
        if own_env:
            env.close()
