"""rosbag2-compatible MCAP trial bags: writing, crash recovery and reading (no ROS needed).

Modules: ``writer`` (:class:`TrialBagWriter`), ``bagfile`` (its MCAP file), ``layout``
(names, ``metadata.yaml``, :class:`BagError`), ``definitions`` (message definitions, type
hashes, QoS), ``recovery`` (a bag's state, recovery after a crash), ``reader`` (a bag back
into a ``record``, through ``bag``, the open bag on the trial's grid), ``catalog`` (a run's
bags, their metadata), ``offload`` (the writer in a child process), ``reserve`` (the disk
it holds back for a run's end) and ``trials`` (the recorder's policy: which trial's bag is
open, when it closes, and what a failed one stops).

- :class:`TrialBagWriter` writes one trial's bag from serialized CDR bytes.
- :func:`bag_status`, :func:`bag_is_complete`, :func:`recover_bag` deal with crashes;
  :func:`seal_bag` ends, in place, a bag whose writer the disk refused.
- :func:`read_trial_bag` turns a bag into numpy arrays on the trial's time grid;
  :func:`rmse_from_bag` recomputes the runner's per-joint RMSE from a bag alone.
"""

from ilc_ros.recording.definitions import message_definition, type_description_hash
from ilc_ros.recording.layout import (
    BAG_METADATA,
    CONFIG_ATTACHMENT,
    CONFIG_METADATA,
    DEFAULT_CHUNK_SECONDS,
    DEFAULT_CHUNK_SIZE,
    INCOMPLETE_MARKER,
    METADATA_FILE,
    RECOVERY_METADATA,
    BagError,
    BagStatus,
    mcap_file,
)
from ilc_ros.recording.reader import (
    TrialRecord,
    list_trial_bags,
    read_config_yaml,
    read_trial_bag,
    rmse_from_bag,
    trial_index_of,
)
from ilc_ros.recording.recovery import bag_is_complete, bag_status, recover_bag, seal_bag
from ilc_ros.recording.writer import TrialBagWriter

__all__ = [
    "TrialBagWriter", "BagError", "BagStatus", "bag_status", "bag_is_complete", "recover_bag",
    "seal_bag",
    "mcap_file", "message_definition", "type_description_hash",
    "TrialRecord", "read_trial_bag", "rmse_from_bag", "list_trial_bags", "read_config_yaml",
    "trial_index_of",
    "CONFIG_METADATA", "CONFIG_ATTACHMENT", "BAG_METADATA", "RECOVERY_METADATA",
    "INCOMPLETE_MARKER", "METADATA_FILE", "DEFAULT_CHUNK_SIZE", "DEFAULT_CHUNK_SECONDS",
]
