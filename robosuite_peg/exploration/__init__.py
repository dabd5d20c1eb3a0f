"""Reward-based random exploration (paper Section 2.2.3) and the parallel, resumable dataset collector.

``robosuite_peg.exploration.load_dataset`` is :func:`robosuite_peg.data.load_dataset` (the reader
lives in the lower ``data`` layer, next to the schema it reads).
"""

from robosuite_peg.data import DatasetError, load_dataset
from robosuite_peg.exploration.collector import CollectConfig, collect, collect_shard, make_collection_env, summarize
from robosuite_peg.exploration.strategy import ExperiencePool, ExplorationConfig, RewardExplorer

__all__ = [
    "CollectConfig", "DatasetError", "ExperiencePool", "ExplorationConfig", "RewardExplorer", "collect",
    "collect_shard", "load_dataset", "make_collection_env", "summarize",
]
