"""Multimodal dataset schema (version 3): what a shard holds and what a sample is.

A dataset is a directory with ``manifest.json`` and HDF5 shards ``shard_NNNNN.h5``. Consecutive
samples of an episode share frames (the next state of step ``t`` is the state of step ``t + 1``), so a
shard stores each camera/pose/F-T frame once and each sample points at its frame ``t``; frame
``t + 1`` is its next state. That halves the size of the images on disk compared with storing
``(o_t, o_t+1)`` pairs; the reader returns full samples.

Per shard (``n`` samples, ``F`` frames; images chunked one frame per chunk, LZF-compressed):

=====================  ==================  ========  ==========================================
dataset                shape               dtype     meaning
=====================  ==================  ========  ==========================================
``frames/rgb``         (F, 128, 128, 3)    uint8     workspace camera, upright
``frames/depth``       (F, 128, 128, 1)    float32   metric depth, m
``frames/pose``        (F, 6)              float32   ``peg_pose`` observation (base frame, m / rad)
``frames/ft``          (F, 6)              float32   ``ft`` observation (N, N m)
``samples/frame``      (n,)                int64     index of frame ``t`` (frame ``t + 1`` is next)
``samples/action``     (n, 3)              float32   executed displacement ``pose[t+1] - pose[t]``, m
``samples/command``    (n, action_dim)     float32   commanded action in [-1, 1] (4-D under ``xyz_yaw``)
``samples/reward``     (n,)                float32   task reward after the step
``samples/episode``    (n,)                int64     global episode id
``samples/step``       (n,)                int32     step index in the episode
``samples/shape``      (n,)                uint8     index into ``SHAPES``
``samples/scenario``   (n,)                uint8     index into ``SCENARIOS``
``samples/contact``    (n,)                bool      peg touching block or table at ``t``
``samples/target_offset`` (n, 3)           float32   tip minus hole target at ``t``, world, m
``samples/hole_pose``  (n, 3)              float32   the episode's hole pose, world (x m, y m, yaw rad)
``frames/sim_state``   (F, 1 + nq + nv)    float64   MuJoCo state at the frame (``env.sim.get_state().flatten()``)
``episodes/id``        (E,)                int64     global episode id of each episode in the shard
``episodes/model_xml`` (E,)                vlen u8   zlib-compressed UTF-8 MJCF of the episode (``env.episode_xml()``)
=====================  ==================  ========  ==========================================

Version 3 added the MuJoCo states and the episode models: ``(model_xml, sim_state of the episode's
first frame, samples/command)`` replays the episode bit for bit (:mod:`robosuite_peg.export.robomimic`
writes robomimic's layout from them). Version 2 added ``samples/hole_pose`` (the hole moves per episode under the ``uncertain`` and ``tight``
conditions; the manifest's ``config.condition`` names the condition).

The executed displacement (not the command) is the action, as in the paper (Section 2.2.3: "the
execution action information is obtained by calculating the pose changes of the robot before and
after the movement").
"""

from __future__ import annotations

SCHEMA_VERSION = 3
"""Bumped whenever a stored array changes meaning, shape or dtype."""

FORMAT = "robosuite_peg.multimodal"
MANIFEST = "manifest.json"
SCENARIOS = ("workspace", "around", "inside")
"""Exploration scenarios (paper Section 2.2.3): anywhere in the workspace, around the hole, inside it."""

IMAGE_SIZE = 128
IMAGE_CONVENTION = "opencv"
"""The convention of the frames a dataset stores: upright (robosuite's ``"opencv"``), whatever robosuite's
``macros.IMAGE_CONVENTION`` was when it was collected. Manifests record it as ``image_convention``; a manifest
without it (every dataset before 2026-12-22) holds upright frames too. Readers
(:func:`robosuite_peg.data.shards.image_convention_of`) flip the rows of a dataset that records ``"opengl"``."""
FRAME_KEYS = ("rgb", "depth", "pose", "ft")
SAMPLE_KEYS = ("frame", "action", "command", "reward", "episode", "step", "shape", "scenario", "contact",
               "target_offset", "hole_pose")
STATE_KEY = "sim_state"
"""Frame dataset of the MuJoCo states (not returned by the torch reader)."""
EPISODE_KEYS = ("id", "model_xml")
SAMPLE_TENSOR_KEYS = ("rgb", "depth", "pose", "ft", "action", "next_rgb", "next_depth", "next_pose", "next_ft")
"""Keys of every sample the reader returns (plus the labels ``reward, episode, step, shape, scenario,
contact, target_offset, hole_pose``)."""

EPISODE_STRIDE = 100_000
"""Global episode id = shard index * EPISODE_STRIDE + episode number within the shard."""


def shard_name(index: int) -> str:
    """File name of shard ``index``."""
    return f"shard_{index:05d}.h5"
