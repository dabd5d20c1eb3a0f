"""The episode of :class:`~robosuite_peg.environments.peg_in_hole.PegInHoleMultiShape` as its model holds it.

An episode's randomisation (active shape, friction, hole pose, in-hand error) is drawn at reset and
*written into the MuJoCo model* (no rebuild): :func:`draw_episode` and the ``apply_*`` writes. Because the
model holds it, :func:`episode_xml` can write it out as MJCF at full precision and
:func:`read_episode_from_model` can read it back from a model rebuilt from that text
(``reset_from_xml_string``), which makes ``(model XML, sim state, actions)`` a complete, bit-exact record.
Every write has its inverse in the read-back; a new randomisation needs both.

The functions take the env and use its model ids (``_peg_geoms``, ``_block_bodies``, ... from
``_setup_references``) and its episode state (``_peg_shape``, ``_hole_pose``, ``_in_hand``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from robosuite_peg.environments import placement, transforms
from robosuite_peg.environments.conditions import NOMINAL_FRICTION
from robosuite_peg.environments.randomization import EpisodeRandomizer, add_gain_numeric
from robosuite_peg.models.objects import HIDDEN_GROUP


def randomizer(spread: dict | None) -> EpisodeRandomizer | None:
    """The episode randomizer of a ``randomization`` spread (the ``randomized`` condition), ``None`` when off."""
    return None if spread is None else EpisodeRandomizer(spread)


def add_randomization_numeric(env) -> None:
    """Build time: with a randomizer, the model's ``<numeric>`` that records the episode's controller factors."""
    if env.randomizer is not None:
        add_gain_numeric(env.model.root)


def draw_episode(env) -> None:
    """Draw and apply this episode's shape, friction, hole pose and in-hand error (model writes)."""
    shape = env.shape_choices[int(env.rng.integers(len(env.shape_choices)))]
    apply_shape(env, shape)
    apply_friction(env)
    # The placement seam, in its fixed draw order: hole pose, in-hand error, start.
    # Drawn even when overridden, so an override does not shift the episode's later draws.
    drawn = env.placement.hole_pose(env.rng)
    if env._hole_pose_override is not None:
        drawn, env._hole_pose_override = env._hole_pose_override, None
    apply_hole_pose(env, drawn)
    if env.peg_offset_range is not None:
        apply_in_hand(env, env.placement.in_hand(env.rng))
        # The tool's mass distribution moved: re-lump the F/T estimator's rigid body.
        env.wrench_estimator.refresh()
        update_model_constants(env)
    if env.randomizer is not None:
        # Last, and from a generator jumped ahead of env.rng: the other draws are uncertain's.
        env.randomizer.draw(env)


def apply_shape(env, shape: str, move: bool = True) -> None:
    """Activate one peg and its hole; park and hide the others (no model rebuild). With ``move=False``
    (a model read back from XML) the blocks stay where the model has them."""
    m = env.sim.model
    for s in env.model_shapes:
        active = s == shape
        if move:
            m.body_pos[env._block_bodies[s]] = env.arena.block_pos(s, active)
        g = env._peg_geoms[s]
        m.geom_contype[g] = m.geom_conaffinity[g] = 1 if active else 0
        m.geom_group[g] = 2 if active else HIDDEN_GROUP
        # Parked blocks are out of sight under the floor, but drawing them still costs a third of
        # the camera's render time: hide them too.
        m.geom_group[env._block_geoms[s]] = 2 if active else HIDDEN_GROUP
    env._peg_shape = shape
    if move:
        apply_hole_pose(env, env._hole_pose)
    # Per-geom masks of the active peg (+ housing) and block (+ table): the per-substep contact
    # test is two array lookups.
    env._tool_geom_mask = np.zeros(m.ngeom, dtype=bool)
    env._tool_geom_mask[[env._peg_geoms[shape], env._housing_geom]] = True
    env._env_geom_mask = np.zeros(m.ngeom, dtype=bool)
    env._env_geom_mask[[*env._block_geoms[shape], env._table_geom]] = True


def apply_friction(env) -> None:
    """Draw the episode's sliding friction (``friction_range``; none drawn when it is ``None``) and write it
    to the active peg and block."""
    mu = NOMINAL_FRICTION if env.friction_range is None else float(env.rng.uniform(*env.friction_range))
    m = env.sim.model
    # Every shape back to nominal first: a parked shape keeps no friction from an earlier episode, so the
    # episode's model (``episode_xml``) does not depend on the env's history.
    parked = [g for s in env.model_shapes for g in (env._peg_geoms[s], *env._block_geoms[s])]
    m.geom_friction[parked, 0] = NOMINAL_FRICTION
    geoms = [env._peg_geoms[env._peg_shape], *env._block_geoms[env._peg_shape]]
    m.geom_friction[geoms, 0] = mu
    env._episode_friction = mu


def apply_hole_pose(env, pose: np.ndarray) -> None:
    """Move the active block to ``pose`` (world x, y, yaw): a write to the static body's model pose."""
    env._hole_pose = np.asarray(pose, dtype=float).copy()
    m = env.sim.model
    body = env._block_bodies[env._peg_shape]
    m.body_pos[body] = env.hole_entry_pos
    m.body_quat[body] = transforms.yaw_quat(env._hole_pose[2])


def apply_in_hand(env, error: placement.InHandError) -> None:
    """Offset and tilt the peg in the sensor frame (model pose of the peg body), unreported by ``peg_pose``."""
    env._in_hand = error
    m = env.sim.model
    m.body_pos[env._peg_body] = env._peg_body_pos0 + np.array([error.xy[0], error.xy[1], 0.0])
    # Tilt about the sensor's x then y axis, pivoting at the peg's base.
    m.body_quat[env._peg_body] = transforms.tilt_quat(error.tilt)


def update_model_constants(env) -> None:
    """Recompute the compiler's qpos0-derived constants (``dof_invweight0``, ``actuator_acc0``, ...: the
    contact solver reads them) after a model pose edit, as compiling the episode's XML would."""
    m = env.sim.model._model
    # The scratch MjData is kept per compiled model (robosuite recompiles on a hard reset and on
    # ``reset_from_xml_string``), so an episode does not allocate one.
    scratch = getattr(env, "_const_data", None)
    if scratch is None or scratch[0] is not m:
        scratch = env._const_data = (m, mujoco.MjData(m))
    mujoco.mj_setConst(m, scratch[1])


def episode_xml(env) -> str:
    """The model of the current episode as MJCF: the compiled-from text with this episode's active
    shape, hole pose, friction and in-hand pose written at full precision, so that
    ``reset_from_xml_string(env.episode_xml())`` rebuilds the same model bit for bit."""
    if env._xml_tree is None:
        # Parsed once per compiled model (``_initialize_sim`` clears it); only the edited attributes
        # are rewritten on each call.
        root = ET.fromstring(env._sim_xml)
        env._xml_tree = (root, {e.get("name"): e for e in root.iter("body") if e.get("name")},
                         {e.get("name"): e for e in root.iter("geom") if e.get("name")})
    root, bodies, geoms = env._xml_tree
    m = env.sim.model._model
    fmt = lambda v: " ".join(repr(float(x)) for x in v)  # noqa: E731  (repr: shortest exact round trip)
    for b in [*env._block_bodies.values(), env._peg_body]:
        e = bodies[mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)]
        # One orientation attribute per body: the compiled quaternion replaces whatever the text had.
        for attr in ("euler", "axisangle", "xyaxes", "zaxis"):
            e.attrib.pop(attr, None)
        e.set("pos", fmt(m.body_pos[b]))
        e.set("quat", fmt(m.body_quat[b]))
    for g in {*env._peg_geoms.values(), *(g for gs in env._block_geoms.values() for g in gs)}:
        e = geoms.get(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g))
        if e is None:
            continue
        e.set("friction", fmt(m.geom_friction[g]))
        # The active shape goes by the geom groups (robosuite's playback renders them too); the contact
        # flags stay as compiled (the compiler builds its collision trees from them, which orders the
        # contacts) and are switched at reset, as in the recording.
        e.set("group", str(int(m.geom_group[g])))
    if env.randomizer is not None:
        env.randomizer.write_xml(env, root, fmt)
    return ET.tostring(root, encoding="unicode")


def read_episode_from_model(env) -> None:
    """The episode's shape, hole pose, friction and in-hand error as the model holds them (a model
    rebuilt from :func:`episode_xml` by ``reset_from_xml_string``): the inverse of the ``apply_*`` writes."""
    m = env.sim.model
    active = [s for s in env.model_shapes if m.geom_group[env._peg_geoms[s]] != HIDDEN_GROUP]
    if len(active) != 1:
        raise ValueError(f"the model has {len(active)} active pegs ({active}); an episode model has exactly one")
    shape = active[0]
    body = env._block_bodies[shape]
    q = m.body_quat[body]
    env._hole_pose = np.array([m.body_pos[body][0], m.body_pos[body][1], transforms.yaw_from_quat(q)])
    apply_shape(env, shape, move=False)
    env._episode_friction = float(m.geom_friction[env._peg_geoms[shape], 0])
    xy = m.body_pos[env._peg_body][:2] - env._peg_body_pos0[:2]
    env._in_hand = placement.InHandError(
        xy=(float(xy[0]), float(xy[1])),
        tilt=transforms.tilt_from_quat(m.body_quat[env._peg_body]),
    )
    if env.randomizer is not None:
        # Camera, lights and damping act from the model as read; the controller factors are read back.
        env.randomizer.read_back(env)
    env.wrench_estimator.refresh()
