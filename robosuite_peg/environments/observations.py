"""Observations of :class:`~robosuite_peg.environments.peg_in_hole.PegInHoleMultiShape` beyond robosuite's own.

* the paper's state (modality ``task``): ``peg_pose`` (the nominal tool tip in the base frame and the peg's
  roll/pitch/yaw) and ``ft`` (the F/T estimate, the control period's mean, with sensor noise);
* with ``use_object_obs``, privileged ground truth (modality ``object``): ``hole_pos``, ``hole_yaw``,
  ``peg_to_target``;
* for robomimic's env wrapper (which passes only image, ``object-state`` and ``robot0_*`` keys to a policy):
  ``robot0_peg_pose`` and ``robot0_ft``, the same values as ``peg_pose`` and ``ft`` (the same noise sample; modality
  ``robomimic``), so a robomimic policy trained on an export rolls out on the task's own observations.
* the camera: RGB and metric depth from one lean render per sample (:func:`render_camera`). What it draws
  is the task's choice, made for speed: the robot's collision meshes instead of its visual meshes, no
  shadows, reflections, MSAA or background. Cameras with segmentation use robosuite's own sensors.

Image convention: like every robosuite camera, the camera observables follow ``robosuite.macros.IMAGE_CONVENTION``
(read when the env builds its observables): ``"opengl"`` (robosuite's default) gives images bottom row first
(upside down), ``"opencv"`` gives them upright. Everything in robosuite_peg that *consumes* images works upright:
the Gymnasium env's dict observations (:class:`~robosuite_peg.environments.gym_env.PegInHoleGymEnv`), the
collector's datasets (upright whatever the macro, so datasets of every version read the same), the fusion
network, the exports. :func:`upright_images` turns a robosuite observation dict into that convention; robomimic's
``EnvRobosuite`` flips robosuite's ``"opengl"`` images the same way, so a robomimic rollout sees the dataset's images.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
from robosuite import macros
from robosuite.utils.mjcf_utils import IMAGE_CONVENTION_MAPPING
from robosuite.utils.observables import sensor

from robosuite_peg.environments import transforms

CAMERA_GEOMGROUPS = (1, 0, 1, 0, 0, 0)
"""Geom groups drawn by the workspace camera: collision meshes of the robot (0) and this task's geoms
(2), not the robot's ~160k-triangle visual meshes (1). See :func:`render_camera`."""
# Colour of the robot's collision meshes in camera images (they stand in for the visual meshes).
ROBOT_PROXY_RGBA = (0.55, 0.62, 0.7, 1.0)
IMAGE_CONVENTIONS = tuple(IMAGE_CONVENTION_MAPPING)
"""Values of ``robosuite.macros.IMAGE_CONVENTION``: ``"opengl"`` (bottom row first) or ``"opencv"`` (upright)."""
ROBOMIMIC_ALIASES = {"robot0_peg_pose": "peg_pose", "robot0_ft": "ft"}
"""Observables under the robot's prefix (what robomimic's ``EnvRobosuite.get_observation`` passes on) -> the task's own."""
DEPTH_MAX_RANGE_M = 3.0
"""Depth beyond this (no surface in range: the background) reads this value, like a depth sensor's
maximum range (a Kinect v1 reaches ~4 m)."""


def task_sensors(env) -> list:
    """``(name, sensor)`` of the task's observables: the paper's state, then (``use_object_obs``) the privileged
    ones; the env samples each once per control period."""

    @sensor(modality="task")
    def peg_pose(obs_cache):
        return env.peg_pose()

    @sensor(modality="task")
    def ft(obs_cache):
        # Mean over the control period's substeps (a 10 Hz read-out of the 500 Hz sensor through
        # a box filter): single-substep contact impulses would otherwise alias into the sample.
        return env.noise.apply_ft(env.ft_true, env.rng).astype(np.float32)

    sensors = [("peg_pose", peg_pose), ("ft", ft)]
    if env.use_object_obs:
        # Privileged ground truth, as robosuite's tasks give their objects' poses under ``use_object_obs``.
        @sensor(modality="object")
        def hole_pos(obs_cache):
            return env._to_base(env.hole_entry_pos).astype(np.float32)

        @sensor(modality="object")
        def hole_yaw(obs_cache):
            return np.array([env._hole_pose[2]], dtype=np.float32)

        @sensor(modality="object")
        def peg_to_target(obs_cache):
            rot = env.sim.data.body_xmat[env._base_body].reshape(3, 3)
            return (rot.T @ (env.peg_tip_pos - env.hole_target_pos)).astype(np.float32)

        sensors += [("hole_pos", hole_pos), ("hole_yaw", hole_yaw), ("peg_to_target", peg_to_target)]
    for alias, name in ROBOMIMIC_ALIASES.items():
        sensors.append((alias, _alias_sensor(name)))
    return sensors


def _alias_sensor(name: str, dim: int = 6):
    """A sensor that reads observable ``name``'s current value: robosuite updates observables in order and caches
    each one's corrupted value under its name, and the alias comes after it (the same sample, noise included).

    Without ``name`` in the cache (robosuite's shape check calls every sensor once with an empty cache when the
    observable is made; or ``name`` disabled) it reads zeros: it never draws noise itself, so the env's random
    stream, and with it every episode, is what it is without the alias. Disable an alias with its source."""

    @sensor(modality="robomimic")
    def alias(obs_cache):
        return np.array(obs_cache[name]) if name in obs_cache else np.zeros(dim, dtype=np.float32)

    return alias


def image_convention() -> str:
    """robosuite's current ``macros.IMAGE_CONVENTION``; raises ``ValueError`` for a value robosuite does not know."""
    convention = macros.IMAGE_CONVENTION
    if convention not in IMAGE_CONVENTIONS:
        raise ValueError(f"robosuite.macros.IMAGE_CONVENTION={convention!r}; valid values are {list(IMAGE_CONVENTIONS)}")
    return convention


def to_convention(image: np.ndarray, convention: str) -> np.ndarray:
    """An upright ``(H, W, ...)`` image in ``convention`` (``"opengl"``: rows flipped; ``"opencv"``: as is). The
    flip is its own inverse, so this also turns an image *of* ``convention`` upright."""
    if convention not in IMAGE_CONVENTIONS:
        raise ValueError(f"image convention {convention!r}; valid values are {list(IMAGE_CONVENTIONS)}")
    return np.ascontiguousarray(image[::-1]) if convention == "opengl" else image


def upright_images(obs: dict, convention: str, cameras=("workspace",)) -> dict:
    """``obs`` (a robosuite observation dict of an env whose images follow ``convention``) with the ``{camera}_image``
    and ``{camera}_depth`` entries of ``cameras`` upright (a new dict; the other entries are the same objects)."""
    out = dict(obs)
    for cam in cameras:
        for key in (f"{cam}_image", f"{cam}_depth"):
            if key in out:
                out[key] = to_convention(np.asarray(out[key]), convention)
    return out


def peg_pose(d, base_body: int, nominal_tip_site: int) -> np.ndarray:
    """:meth:`PegInHoleMultiShape.peg_pose` from the sim data ``d``: the nominal tip in the base frame (m) and the
    roll/pitch/yaw (rad) of the tool relative to :data:`~robosuite_peg.environments.transforms.NOMINAL_ROTATION`."""
    base_rot = d.body_xmat[base_body].reshape(3, 3)
    pos = base_rot.T @ (d.site_xpos[nominal_tip_site] - d.body_xpos[base_body])
    rot = d.site_xmat[nominal_tip_site].reshape(3, 3)
    # The rotation from the nominal orientation, expressed in the world (= base) frame: yaw is a turn
    # about world +z, the axis of the ``xyz_yaw`` action and of ``hole_pose``'s yaw.
    rpy = transforms.rpy_from_matrix(rot @ transforms.NOMINAL_ROTATION.T)
    return np.concatenate([pos, rpy]).astype(np.float32)


def configure_offscreen(root: ET.Element, side: int) -> None:
    """Set the model's offscreen rendering (MJCF ``<visual>`` of ``root``) for the task's camera images,
    at most ``side`` pixels on a side."""
    # No MSAA in the offscreen buffer: ~2.5x faster camera at 128x128 (see benchmarks/env_speed.py).
    visual = root.find("visual")
    if visual is None:
        visual = ET.SubElement(root, "visual")
    quality = visual.find("quality")
    if quality is None:
        quality = ET.SubElement(visual, "quality")
    quality.set("offsamples", "0")
    # An offscreen buffer the size of the camera images (robosuite grows it on the first larger
    # render): clearing and reading a 640x480 software-GL buffer every frame evicted the simulation's
    # data from the CPU caches; in-env A/B here: camera cost 3.7-6.6 ms -> 1.1-3.7 ms per step.
    glob = visual.find("global")
    if glob is None:
        glob = ET.SubElement(visual, "global")
    glob.set("offwidth", str(side))
    glob.set("offheight", str(side))


def camera_sensors(env, cam_name: str, cam_w: int, cam_h: int, cam_d: bool, modality: str):
    """The RGB (and with ``cam_d`` depth) sensors of one camera through the env's ``_render_camera``, with the
    env's sensor noise, in robosuite's ``macros.IMAGE_CONVENTION`` (:func:`image_convention`): ``(sensors, names)``
    as robosuite's ``_create_camera_sensors`` returns them."""
    rgb_name, depth_name = f"{cam_name}_image", f"{cam_name}_depth"
    # As robosuite's _create_camera_sensors: the convention is the macro's when the sensors are made. The noise is
    # drawn on the upright image, so both conventions see the same noise (and the same episode) flipped.
    convention = image_convention()

    @sensor(modality=modality)
    def camera_rgb(obs_cache):
        rgb, depth = env._render_camera(cam_name, cam_w, cam_h)
        # As robosuite's: the RGB sensor renders both and leaves the depth for the depth sensor (next in order).
        if cam_d:
            obs_cache[depth_name] = to_convention(env.noise.apply_depth(depth, env.rng)[..., None], convention)
        return to_convention(env.noise.apply_rgb(rgb, env.rng), convention)

    sensors, names = [camera_rgb], [rgb_name]
    if cam_d:

        @sensor(modality=modality)
        def camera_depth(obs_cache):
            return obs_cache.get(depth_name, np.zeros((cam_h, cam_w, 1), dtype=np.float32))

        sensors.append(camera_depth)
        names.append(depth_name)
    return sensors, names


def render_camera(sim, cam_name: str, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Upright RGB (uint8) and metric depth (float32, m) from one render of the fixed camera ``cam_name``.

    Draws the robot's collision meshes (~8k triangles) instead of its visual meshes (~160k),
    with no shadows, reflections or MSAA, and without the background (floor and rear wall are in
    group 1, see ``models/assets/peg_arena.xml``): table, block, hole, peg and arm at ~15x the
    frame rate.
    Depth beyond :data:`DEPTH_MAX_RANGE_M` reads that range.
    """
    ctx = sim._render_context_offscreen
    # robosuite never re-selects its GL context before rendering: with two envs in a process the
    # other env's context may be current, and this one would read back garbage.
    ctx.gl_ctx.make_current()
    # The render options are shared with robosuite's own renders (its viewer, other cameras): set for
    # this render only and restored after it.
    saved_groups = np.array(ctx.vopt.geomgroup)
    saved_sites = np.array(ctx.vopt.sitegroup)
    flags = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX)
    saved_flags = [ctx.scn.flags[f] for f in flags]
    ctx.vopt.geomgroup[:] = CAMERA_GEOMGROUPS
    ctx.vopt.sitegroup[:] = 0
    for f in flags:
        ctx.scn.flags[f] = 0
    try:
        ctx.render(width, height, camera_id=sim.model.camera_name2id(cam_name))
        rgb, depth = ctx.read_pixels(width, height, depth=True)
    finally:
        ctx.vopt.geomgroup[:] = saved_groups
        ctx.vopt.sitegroup[:] = saved_sites
        for f, v in zip(flags, saved_flags, strict=True):
            ctx.scn.flags[f] = v
    m = sim.model._model
    extent = m.stat.extent
    # OpenGL's depth buffer holds a non-linear value in [0, 1] between the near and far clipping planes;
    # this is its inverse, in metres.
    near, far = m.vis.map.znear * extent, m.vis.map.zfar * extent
    depth_m = np.minimum(near / (1.0 - depth * (1.0 - near / far)), DEPTH_MAX_RANGE_M)
    # OpenGL rows run bottom-up: flip to the usual top-down image convention.
    return np.ascontiguousarray(rgb[::-1]), np.ascontiguousarray(depth_m[::-1].astype(np.float32))
