"""Controller experiments on the PegInHoleMultiShape task: pushing the peg onto the rigid block top.

Shared by ``examples/admittance_demo.py`` (plots), ``tests/test_controller.py`` (assertions) and
``benchmarks/controller_speed.py``, so the figures in the README and the tested numbers come from one
piece of code.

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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def make_push_env(controller: str, seed: int = 0, **env_kwargs):
    """A camera-free, noise-free square-peg task with the given controller (see :data:`CONTROLLERS`)."""
    import robosuite
    from robosuite.controllers import load_composite_controller_config

    if controller not in CONTROLLERS:
        raise ValueError(f"controller={controller!r}; valid controllers are {list(CONTROLLERS)}")
    kwargs = dict(use_camera_obs=False, has_offscreen_renderer=False, sensor_noise=None, friction_range=None,
                  peg_shape="square", seed=seed)
    kwargs.update(env_kwargs)
    if controller == "osc":
        config = load_composite_controller_config(controller="BASIC", robot="UR5e")
        config["body_parts"]["right"].update(type="OSC_POSITION", input_type="absolute", input_ref_frame="world")
        kwargs["controller_configs"] = config
    return robosuite.make("PegInHoleMultiShape", robots="UR5e", **kwargs)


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
        top = float(env.hole_entry_pos[2])
        xy = env.hole_entry_pos[:2] + np.array([0.06, 0.0])  # on the block top, beside the hole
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
