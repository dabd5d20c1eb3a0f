"""Touch search: a pecking finish for a policy that lands beside the hole (any policy: a SAC run, a baseline, yours).

A camera-based hole estimate has an error of a few millimetres under a moved camera (``randomized``), and the
capture radius of the ``uncertain`` fit is 1.25 mm (0.25 mm of clearance + the 1 mm chamfer): a policy that aims
at its estimate ends *on the block top*, pressing down beside the hole, until the episode runs out. A real cell's
answer is the industrial search: feel for the hole around where the peg landed until it drops in.

:class:`TouchSearch` wraps any policy's action with that search and reads only what a real cell has: the robot's
nominal tip (forward kinematics, ``peg_pose``) and the noisy F/T force reading; never the hole's pose, the true
tip or the contact state. Phases:

1. *policy*: the wrapped policy acts. The search watches for a *stall*: a mean axial force above ``press_force_n``
   while the tip has not gone down by more than ``stall_m`` (nor moved sideways by ``settle_m``) over the last
   ``stall_steps`` steps. It first pushes down where the tip stalled (phase 3): a tip caught on the chamfer goes in;
   one that does not go down ``drop_m`` rests on the flat top, and the probing starts;
2. *probe*: it pecks the 8 points ``pitch_m / 3`` apart round the stall point, then those of a square grid
   (``pitch_m`` apart) about it, nearest first, out to ``radius_m``: move over the next point ``lift_m`` above the stall height, press ``press_m`` below it and
   hold the press a step, and see whether the tip went down (three steps a point); after the last point it
   starts again. A peck, not a slide: sliding a pressed peg across the block needs a set-point far ahead of the tip
   to beat friction through the admittance, and the tip then does not follow the path;
3. *insert*: once a press takes the tip ``drop_m`` below the stall height (it found the hole), it descends at
   ``insert_speed`` of full scale (``deep_speed`` below ``jam_depth_m``) to the end of the episode, its set-point holding x/y where the tip went in (the
   admittance lets the chamfer and the walls centre the peg), wiggling it on a ``wiggle_m`` circle near the entry,
   and leading it down by ``press_m``. A
   tip that stops within ``jam_depth_m`` of the stall height sits on the chamfer off the axis (the corner of a
   polygonal peg jams there): it pecks again about that point (the 8 fine points, then outwards);
4. *turn* (a yaw action, ``tight``, only): before those pecks, a peg that stopped on the entry may be turned a few
   tenths of a degree off the hole (a square at 0.2 mm clearance goes in only within ~0.3-0.6 deg, and wedges on
   the chamfer beyond): it turns the peg ``+-yaw_step_rad``, ``+-2 yaw_step_rad``, ... out to ``yaw_sweep`` steps and
   back, under the insert's press, ``press_steps`` steps each; a drop of ``drop_m`` goes on inserting at that yaw.
   Otherwise the yaw is held while the search acts (the policy's yaw action is replaced by 0).
5. *descend*: a policy that holds its tip still in free air for ``hover_steps`` steps (it stopped short, above
   the block) is taken straight down until it touches; the stall trigger of phase 1 then starts there.

It never reads the state kind of the wrapped policy, so it serves a SAC run, a baseline or a user's policy alike
(:attr:`robosuite_peg.rl.agents.PolicySpec.search`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["SearchConfig", "TouchSearch", "grid_points"]


@dataclass(frozen=True)
class SearchConfig:
    """Settings of :class:`TouchSearch` (lengths in m; defaults sized to the ``uncertain`` fit's 1.25 mm capture)."""

    press_force_n: float = 1.5
    """Mean axial force (compression) over the stall window above which a stalled tip counts as resting on a
    surface, N (a policy pressing beside the hole reads 2.4-3 N)."""
    stall_steps: int = 3
    """Steps over which the tip must have settled (``stall_m``, ``settle_m``) to trigger the search."""
    stall_m: float = 0.0003
    """Descent over ``stall_steps`` below which the tip counts as stalled, m."""
    settle_m: float = 0.001
    """Lateral travel over ``stall_steps`` below which the tip counts as settled (the policy has arrived where it
    aims, not sliding across the block on its way), m."""
    pitch_m: float = 0.0015
    """Spacing of the probe grid, m: below 2x the capture half-width, so a hole between points is not missed."""
    radius_m: float = 0.008
    """Largest distance of a probe point from the stall point, m."""
    lift_m: float = 0.001
    """Height above the stall height the tip moves between points at, m (clear of the block: no friction)."""
    press_steps: int = 2
    """Steps a peck presses for (the last one holds the press; the next step sees whether the tip went down)."""
    press_m: float = 0.002
    """Depth below the stall height a peck presses to, m."""
    drop_m: float = 0.00025
    """Descent below the stall height that says the peg went into the hole (the chamfer starts it), m."""
    insert_speed: float = 0.15
    """Largest descent per step once in the hole, within ``jam_depth_m`` of the stall height, as a fraction of the
    full-scale action."""
    deep_speed: float = 0.4
    """Largest descent per step deeper than that (the walls guide the peg), as a fraction of the full-scale action."""
    wiggle_m: float = 0.0004
    """Radius of the circle the set-point wiggles on (a quarter turn a step) while the tip is within ``jam_depth_m``
    of the stall height in the insert phase: it walks a peg caught on the chamfer over the way in, m."""
    jam_depth_m: float = 0.003
    """A tip that stops going down less than this below the stall height is jammed on the entry (a corner on the
    chamfer): the search pecks again about it on a grid a third as fine, m."""
    yaw_step_rad: float = 0.005
    """With a yaw action (4-D, ``tight``): the step of the yaw sweep, rad. A polygonal peg turned by a few tenths of
    a degree enters the chamfer and wedges there (a square at 0.2 mm clearance goes in within ~0.3-0.6 deg); where
    the tip stops on the entry, the search first turns it to ``+-1, 2, ... yaw_sweep`` steps from its yaw, holding
    each ``press_steps`` steps under the press, and pecks only if none goes down."""
    yaw_sweep: int = 5
    """Steps of the yaw sweep to each side (the sweep's reach is ``yaw_sweep * yaw_step_rad``)."""
    hover_steps: int = 10
    """Steps a policy may hold its tip still in free air (settled as for a stall, and no press) before the search
    takes it straight down at ``insert_speed`` until it touches (then the stall trigger takes over as usual): a
    cloned policy stopped 9-14 mm above the hole, within 2 mm of its axis, and never touched (eleventh session).
    Larger than the horizon: never."""

    @classmethod
    def from_dict(cls, values: dict) -> SearchConfig:
        """A config from ``{field: value}`` (JSON, a study's settings); an unknown field is a clear error."""
        if not isinstance(values, dict):
            raise ValueError(f"search settings {values!r} must be a dict of SearchConfig fields")
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"unknown search setting(s) {unknown}; valid: {sorted(cls.__dataclass_fields__)}")
        return cls(**values)

    def to_dict(self) -> dict:
        return asdict(self)

    def __post_init__(self):
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"SearchConfig.{name}={value!r} must be a finite number > 0")
        for name in ("stall_steps", "press_steps", "yaw_sweep", "hover_steps"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"SearchConfig.{name}={getattr(self, name)!r} must be an integer >= 1")
        for name in ("insert_speed", "deep_speed"):
            if getattr(self, name) > 1.0:
                raise ValueError(f"SearchConfig.{name}={getattr(self, name)} must lie in (0, 1] of full scale")
        if self.pitch_m > self.radius_m:
            raise ValueError(f"SearchConfig.pitch_m={self.pitch_m} must not exceed radius_m={self.radius_m}")
        if self.drop_m >= self.press_m:
            raise ValueError(f"SearchConfig.drop_m={self.drop_m} must be below press_m={self.press_m}: a press that "
                             "cannot reach the drop depth never finds the hole")


def grid_points(pitch_m: float, radius_m: float) -> np.ndarray:
    """(N, 2) the square grid of spacing ``pitch_m`` within ``radius_m`` of the origin, nearest first (ties by
    angle, so the order is fixed), the origin itself left out (the policy already pressed there)."""
    n = int(radius_m // pitch_m)
    ij = np.array([(i, j) for i in range(-n, n + 1) for j in range(-n, n + 1) if (i, j) != (0, 0)], dtype=float)
    pts = ij * pitch_m
    r = np.linalg.norm(pts, axis=1)
    keep = r <= radius_m + 1e-12
    pts, r = pts[keep], r[keep]
    order = np.lexsort((np.arctan2(pts[:, 1], pts[:, 0]), np.round(r, 9)))
    return pts[order]


class TouchSearch:
    """Wrap a policy's actions with the touch search (see the module docstring).

    Call :meth:`reset` at every episode start and :meth:`__call__` with the policy's action and the task (the
    robosuite env, or a Gymnasium env whose ``unwrapped.robosuite_env`` is one) every step; it returns the
    action to send. ``phase`` is ``"policy"``, ``"descend"``, ``"probe"``, ``"insert"`` or ``"turn"``; ``searches`` counts the searches
    started this episode (one, or none; a guarded descent is one), ``probes`` the points pecked and ``regrips`` the pecks started again
    after a jam at the entry.
    """

    def __init__(self, config: SearchConfig | None = None):
        self.config = cfg = SearchConfig() if config is None else config
        # Round the stall point a pitch wide on a grid a third as fine first (a policy stalls on the chamfer's corner
        # too, within a millimetre of the axis, where the coarse grid's first ring is already too far), then the
        # coarse grid.
        self._points = np.vstack([grid_points(cfg.pitch_m / 3.0, cfg.pitch_m / 2.0), grid_points(cfg.pitch_m, cfg.radius_m)])
        self.reset()

    def reset(self) -> None:
        """Forget the episode: back to the policy's phase."""
        self.phase = "policy"
        self.searches = self.probes = self.regrips = 0
        self._tips: list[np.ndarray] = []
        self._forces: list[float] = []
        self._index, self._beat = 0, 0
        self._centre = np.zeros(2)
        self._stall_z = self._floor = self._press_z = 0.0
        self._offset = np.zeros(3)
        self._hold = np.zeros(2)
        self._first_try = False
        self._turns: list[float] = []
        self._after_turns: tuple | None = None
        self._hover = 0

    @staticmethod
    def _readings(task) -> tuple[np.ndarray, float]:
        tip = np.asarray(task.base_to_world(task.peg_pose()[:3]), dtype=float)
        force_z = float(np.asarray(task._observables["ft"].obs, dtype=float)[2])  # the noisy reading (as rl.demos)
        return tip, force_z

    def _stalled(self, tip: np.ndarray) -> bool:
        old = self._tips[0]
        return (len(self._tips) > self.config.stall_steps and old[2] - tip[2] < self.config.stall_m
                and float(np.linalg.norm(tip[:2] - old[:2])) < self.config.settle_m)

    def _probe(self, centre: np.ndarray, base_z: float) -> None:
        """Peck the grid about ``centre`` (x, y), pressing below the contact height ``base_z``; a drop ends it."""
        self.phase, self._index, self._beat = "probe", 0, 0
        self._centre = np.array(centre[:2], dtype=float)
        self._floor, self._press_z = base_z - self.config.drop_m, base_z - self.config.press_m

    def __call__(self, action, task) -> np.ndarray:
        cfg = self.config
        task = getattr(getattr(task, "unwrapped", task), "robosuite_env", task)
        action = np.asarray(action, dtype=float).copy()
        tip, force_z = self._readings(task)
        self._tips = (self._tips + [tip])[-(cfg.stall_steps + 1):]
        self._forces = (self._forces + [-force_z])[-(cfg.stall_steps + 1):]
        if self.phase in ("policy", "descend"):
            # The mean press over the stall window: one reading above the threshold is sensor noise or the arm's
            # own inertia as often as a contact.
            pressed = float(np.mean(self._forces)) > cfg.press_force_n
            if not (self._stalled(tip) and pressed):
                return self._guarded_descent(action, tip, pressed)
            self.searches += self.phase == "policy"  # a descent was already counted
            self._stall_z = float(tip[2])
            # The nominal tip's offset from the controlled point (the arm's end-effector site): the search moves
            # the set-point, not the tip, so a press does not wind up while the tip rests on the block.
            self._offset = tip - np.asarray(task.controller.ref_pos, dtype=float)
            # First push down where it stalled: a tip caught on the chamfer goes in (the coarse grid would take it
            # away from the hole); one on the flat top does not go down, and the pecking starts.
            self.phase, self._tips, self._hold, self._beat, self._first_try = "insert", [tip], tip[:2].copy(), 0, True
        elif self.phase == "probe" and tip[2] < self._floor:
            self.phase, self._tips, self._hold, self._beat = "insert", [tip], tip[:2].copy(), 0
            self._after_turns = None  # a new way in: a jam there gets its own yaw sweep
        elif self.phase == "insert" and self._stalled(tip) and tip[2] > self._stall_z - cfg.jam_depth_m:
            # On the flat top (the first push did not go down), or jammed on the entry (a corner on the chamfer):
            # peck about here, the fine points first, then outwards.
            flat = self._first_try and tip[2] > self._stall_z - cfg.drop_m
            self.regrips += not flat
            self._first_try = False
            # The contact height: the stall's on the flat top (the tip may have lifted since), the jam's on the entry.
            probe = (self._hold if flat else tip, self._stall_z if flat else float(tip[2]))
            if action.size > 3 and self._after_turns is None:
                self._sweep(probe, float(tip[2]))  # turned a little off: try the yaw first
            else:
                self._probe(*probe)
        elif self.phase == "turn" and (tip[2] < self._floor or not self._turns):
            if tip[2] < self._floor:  # it went down: in, at this yaw
                self.phase, self._tips, self._beat = "insert", [tip], 0
            else:
                self._probe(*self._after_turns)
        setpoint = np.asarray(task.controller.goal_pos, dtype=float) + self._offset
        if self.phase == "probe":
            point = self._centre + self._points[self._index % len(self._points)]
            beat = self._beat % (1 + cfg.press_steps)
            if beat == 0:  # over the next point, clear of the block
                goal = np.array([*point, self._stall_z + cfg.lift_m])
            else:  # press, then hold the press a step: the next call sees whether the tip went down
                goal = np.array([*point, self._press_z])
                if beat == cfg.press_steps:
                    self._index += 1
                    self.probes += 1
            self._beat += 1
            step = np.clip((goal - setpoint) / task.action_scale_m, -1.0, 1.0)
        else:  # insert (and turn): the set-point holds x/y where the tip went in (the admittance lets the chamfer and the walls
            # centre the peg; a set-point that chased the tip would run away with it) and leads it down by press_m at
            # most near the entry, at insert_speed (a bounded push: no wind-up against a jam), faster once in
            near_entry = tip[2] > self._stall_z - cfg.jam_depth_m
            goal = np.array([self._hold[0], self._hold[1], tip[2] - cfg.press_m * (1 if near_entry else 3)])
            if near_entry:
                self._beat += 1
                goal[:2] += cfg.wiggle_m * np.array([math.cos(self._beat * math.pi / 2), math.sin(self._beat * math.pi / 2)])
            step = np.clip((goal - setpoint) / task.action_scale_m, -1.0, 1.0)
            # Bounded steps: they unwind the set-point a policy left ahead of the tip gently (a jump would fling
            # the tip off the chamfer).
            step[:2] = np.clip(step[:2], -cfg.insert_speed / 3.0, cfg.insert_speed / 3.0)
            # Down at insert_speed at most; a set-point the policy left deeper than press_m is held, not pulled up
            # (pulling it up unloads the contact and the arm springs off the block).
            step[2] = min(max(step[2], -(cfg.insert_speed if near_entry else cfg.deep_speed)), 0.0)
        action[:3] = step
        if action.size > 3:
            action[3] = self._yaw_action(task)
        return action

    def _guarded_descent(self, action: np.ndarray, tip: np.ndarray, pressed: bool) -> np.ndarray:
        """The policy's action, or, once its tip has hovered still in free air for ``hover_steps`` steps, straight
        down at ``insert_speed`` (x / y and the yaw held) until the stall trigger sees it rest on something."""
        if self.phase == "policy":
            self._hover = self._hover + 1 if (self._stalled(tip) and not pressed) else 0
            if self._hover < self.config.hover_steps:
                return action
            self.phase, self.searches = "descend", self.searches + 1
        action[:] = 0.0
        action[2] = -self.config.insert_speed
        return action

    def _sweep(self, probe: tuple, jam_z: float) -> None:
        """Turn the wedged peg about its yaw (``+s, -s, +2s, -2s, ...`` then back), each held ``press_steps``
        steps under the insert's press; the pecks about ``probe`` follow if the tip never goes ``drop_m`` down."""
        cfg = self.config
        offsets = [sign * k * cfg.yaw_step_rad for k in range(1, cfg.yaw_sweep + 1) for sign in (1, -1)] + [0.0]
        self.phase, self._after_turns, self._floor = "turn", probe, jam_z - cfg.drop_m
        targets = [o for o in offsets for _ in range(cfg.press_steps)]
        self._turns = list(np.diff([0.0, *targets]))  # the turn of each step: to the next offset, then hold it

    def _yaw_action(self, task) -> float:
        """The yaw action: the sweep's next turn while turning; held (0) while the search pecks or inserts."""
        if self.phase != "turn" or not self._turns:
            return 0.0
        return float(np.clip(self._turns.pop(0) / task.action_scale_rad, -1.0, 1.0))
