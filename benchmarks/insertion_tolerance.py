"""How far off can a peg be aimed and still go in? The scripted inserter with a biased aim, with and without the
touch search (issue 29, ``tight``).

Run (docs/harder-worlds.md, tenth session)::

    python benchmarks/insertion_tolerance.py [--condition tight] [--shape square] [--episodes 4] \
        [--yaw-deg 0 0.3 0.6 1 2] [--lateral-mm 0 1] [--out tolerance.json]

The privileged :class:`~robosuite_peg.policies.ScriptedInserter` aims at the hole with its yaw off by ``+-Y`` degrees
(the sign alternates per episode) and its position off by ``L`` mm (a random direction per episode): what a policy
whose estimate is off by that much would do with perfect control. Each cell is run once alone and once wearing
:class:`~robosuite_peg.policies.TouchSearch` (which corrects x / y by feel, not the yaw). The episodes are the same
in both (the env's seed and the biases are drawn in the same order). It prints, per cell, the outcomes, the steps
and the peak force of each episode, and the success count.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np


class _BiasedAim:
    """The task as a policy with a biased estimate sees it: the hole entry moved by ``bias`` (m) and the hole's yaw
    turned by ``yaw`` (rad); everything else is the task's."""

    def __init__(self, task, bias, yaw):
        self._task, self._bias, self._yaw = task, np.array([*bias, 0.0]), float(yaw)

    @property
    def hole_entry_pos(self):
        return self._task.hole_entry_pos + self._bias

    @property
    def hole_pose(self):
        pose = np.array(self._task.hole_pose, dtype=float)
        pose[2] += self._yaw
        return pose

    def __getattr__(self, name):
        return getattr(self._task, name)


def run_cell(task, yaw_deg: float, lateral_mm: float, episodes: int, search: bool, seed: int,
             search_settings: dict | None = None) -> list[dict]:
    """One cell's episodes (``search_settings``: the :class:`~robosuite_peg.policies.SearchConfig` fields the search
    runs with; its defaults where ``None``)."""
    from robosuite_peg.policies import ScriptedInserter, SearchConfig, TouchSearch

    search_config = SearchConfig.from_dict(search_settings or {})
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(episodes):
        angle = rng.uniform(0.0, 2.0 * math.pi)
        bias = lateral_mm / 1000.0 * np.array([math.cos(angle), math.sin(angle)])
        yaw = (1 if k % 2 else -1) * math.radians(yaw_deg)
        task.rng = np.random.default_rng(seed * 1000 + k)  # the episode: hole, start, in-hand error, noise
        obs = task.reset()
        policy, finisher = ScriptedInserter(), TouchSearch(search_config)
        policy.reset()
        finisher.reset()
        view, peak, info, steps = _BiasedAim(task, bias, yaw), 0.0, {}, 0
        for step in range(1, task.horizon + 1):
            steps = step
            action = policy(view, obs["ft"])
            if search:
                action = finisher(action, task)
            obs, _, done, info = task.step(action)
            peak = max(peak, float(info["peak_force_n"]))
            if info["is_success"] or done:
                break
        rows.append({"outcome": info["outcome"], "steps": steps, "peak_force_n": round(peak, 1),
                     "depth_mm": round(float(info["insertion_depth_mm"]), 1)})
    return rows


def _search_settings(pairs: list[str]) -> dict:
    """``["press_m=0.001", ...]`` as SearchConfig fields (JSON values), checked; a clear error for a bad pair."""
    from robosuite_peg.policies import SearchConfig

    settings = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--search-set {pair!r} must be FIELD=VALUE")
        try:
            settings[key] = json.loads(value)
        except json.JSONDecodeError:
            raise SystemExit(f"--search-set {pair!r}: {value!r} is not a JSON number") from None
    try:
        SearchConfig.from_dict(settings)
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"--search-set: {exc}") from None
    return settings


def main(argv=None) -> int:
    import robosuite

    import robosuite_peg  # noqa: F401  (registers the task)

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--condition", default="tight")
    p.add_argument("--shape", default="square")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--yaw-deg", type=float, nargs="+", default=[0.0, 0.3, 0.6, 1.0, 2.0])
    p.add_argument("--lateral-mm", type=float, nargs="+", default=[0.0, 1.0])
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--search-set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a SearchConfig field of the search, e.g. press_m=0.001 (repeatable; default: its defaults)")
    p.add_argument("--out", default=None, help="write the table as JSON here")
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise SystemExit(f"--episodes={args.episodes} must be >= 1")
    settings = _search_settings(args.search_set)
    task = robosuite.make("PegInHoleMultiShape", robots="UR5e", condition=args.condition, peg_shape=args.shape,
                          use_camera_obs=False, has_offscreen_renderer=False, seed=args.seed, reference_lead_m=0.01)
    table = []
    try:
        for yaw_deg in args.yaw_deg:
            for lateral_mm in args.lateral_mm:
                for search in (False, True):
                    rows = run_cell(task, yaw_deg, lateral_mm, args.episodes, search, args.seed, settings)
                    wins = sum(r["outcome"] == "success" for r in rows)
                    table.append({"yaw_deg": yaw_deg, "lateral_mm": lateral_mm, "search": search, "successes": wins,
                                  "episodes": rows})
                    cells = ", ".join(f"{r['outcome']} {r['steps']} ({r['peak_force_n']:.0f} N)" for r in rows)
                    print(f"yaw off {yaw_deg:.1f} deg, aim off {lateral_mm:.1f} mm, search {'on ' if search else 'off'}: "
                          f"{wins}/{len(rows)}  [{cells}]", flush=True)
    finally:
        task.close()
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"condition": args.condition, "shape": args.shape, "search": settings, "table": table}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
