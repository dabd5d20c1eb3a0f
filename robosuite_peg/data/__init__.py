"""Dataset schema, atomic shard writer and the torch reader (layer 1: no MuJoCo)."""

from robosuite_peg.data.dataset import MultimodalDataset, frame_tensors, load_dataset, split_episodes
from robosuite_peg.data.schema import SCENARIOS, SCHEMA_VERSION, shard_name
from robosuite_peg.data.shards import DatasetError, read_manifest, validate_shard, write_manifest, write_shard

__all__ = [
    "SCENARIOS", "SCHEMA_VERSION", "DatasetError", "MultimodalDataset", "frame_tensors", "load_dataset", "read_manifest",
    "shard_name", "split_episodes", "validate_shard", "write_manifest", "write_shard",
]
