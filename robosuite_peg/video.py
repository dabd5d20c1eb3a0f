"""Rollout videos: MP4 through OpenCV (``cv2``, which robosuite already requires), GIF through imageio.

MP4 files use the MPEG-4 Part 2 codec (fourcc ``mp4v``): the FFmpeg inside the ``opencv-python``
wheel has no H.264 encoder. VLC, ffmpeg, OpenCV and most players read it; some browsers do not, so
the evaluation also writes a GIF for ``report.md`` to show inline.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

VIDEO_SUFFIXES = (".mp4", ".gif")
MP4_FOURCC = "mp4v"


def _as_frames(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    if len(frames) == 0:
        raise ValueError("no frames to write")
    out = []
    for i, frame in enumerate(frames):
        a = np.asarray(frame)
        if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise ValueError(f"frame {i} has shape {a.shape} and dtype {a.dtype}; expected (H, W, 3) uint8 RGB")
        if a.shape != np.asarray(frames[0]).shape:
            raise ValueError(f"frame {i} has shape {a.shape}, frame 0 {np.asarray(frames[0]).shape}: all must match")
        out.append(a)
    return out


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: float = 10.0) -> Path:
    """Write RGB frames ``(H, W, 3) uint8`` as ``.mp4`` or ``.gif`` (by the suffix); returns the path.

    Args:
        path: output file, ``.mp4`` (OpenCV, ``mp4v``) or ``.gif`` (imageio, looping).
        frames: the frames, all of one shape, RGB (not OpenCV's BGR).
        fps: frames per second (the policy's 10 Hz by default).

    Raises:
        ValueError: no frames, frames of the wrong shape or dtype, or an unknown suffix.
        RuntimeError: OpenCV could not open an MP4 writer.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video {path}: suffix {suffix!r}; valid suffixes are {', '.join(VIDEO_SUFFIXES)}")
    if not fps > 0:
        raise ValueError(f"fps={fps} must be > 0")
    images = _as_frames(frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Atomic (a reader never sees half a file), and per process (two writers of one path do not collide).
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp{path.suffix}")
    if suffix == ".gif":
        import imageio.v2 as imageio

        imageio.mimsave(tmp, images, duration=1.0 / fps, loop=0)
    else:
        import cv2

        h, w = images[0].shape[:2]
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*MP4_FOURCC), float(fps), (w, h))
        if not writer.isOpened():
            raise RuntimeError(f"OpenCV could not open an MP4 writer ({MP4_FOURCC}) for {path}")
        try:
            for image in images:
                writer.write(np.ascontiguousarray(image[..., ::-1]))  # RGB -> BGR
        finally:
            writer.release()
    tmp.replace(path)
    return path


def read_mp4(path: str | Path) -> list[np.ndarray]:
    """The RGB frames of an MP4 file (for tests and notebooks)."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    frames = []
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(frame[..., ::-1].copy())
    finally:
        capture.release()
    return frames
