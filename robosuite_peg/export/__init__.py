"""Dataset exports (``robosuite-peg export``): a collected dataset in another library's layout.

A layer above the collector (an export records the collecting env's ``robosuite.make`` kwargs and replays
demos in robosuite), below the learners. One module per format:

* :mod:`robosuite_peg.export.robomimic`: robomimic's HDF5 layout (``--format robomimic``).
* :mod:`robosuite_peg.export.lerobot`: a LeRobot v3.0 dataset directory (``--format lerobot``; pyarrow and
  PyAV, the ``[lerobot]`` extra).
"""

from __future__ import annotations

from pathlib import Path

from robosuite_peg.export import robomimic as _robomimic
from robosuite_peg.export.lerobot import check_lerobot, export_lerobot
from robosuite_peg.export.robomimic import OBS_KEYS, replay_demo, verify

FORMATS = ("robomimic", "lerobot")


def export(data: str | Path, out: str | Path, fmt: str = "robomimic", progress: bool = False, **options) -> dict:
    """Write the dataset at ``data`` as ``fmt`` to ``out`` (robomimic: an HDF5 file; lerobot: a new directory;
    ``options`` go to :func:`export_lerobot`); returns a summary dict.

    Raises:
        ValueError: an unknown format, or options for another format than lerobot (and what the format's
            own function raises).
    """
    if fmt not in FORMATS:
        raise ValueError(f"format={fmt!r}; valid formats are {list(FORMATS)}")
    if fmt == "lerobot":
        return export_lerobot(data, out, progress=progress, **options)
    if options:
        raise ValueError(f"options {sorted(options)} apply to format='lerobot' only, not format={fmt!r}")
    return _robomimic.export(data, out, fmt=fmt, progress=progress)


__all__ = ["FORMATS", "OBS_KEYS", "check_lerobot", "export", "export_lerobot", "replay_demo", "verify"]
