"""Dataset exports (``robosuite-peg export``): a collected dataset in another library's layout.

A layer above the collector (an export records the collecting env's ``robosuite.make`` kwargs and replays
demos in robosuite), below the learners. One module per format:

* :mod:`robosuite_peg.export.robomimic`: robomimic's HDF5 layout (``--format robomimic``).
"""

from robosuite_peg.export.robomimic import FORMATS, OBS_KEYS, export, replay_demo, verify

__all__ = ["FORMATS", "OBS_KEYS", "export", "replay_demo", "verify"]
