"""The on-disk layout of a trial bag: its names, its ``metadata.yaml``, its error.

A trial bag is a directory ``trial_XXXX/`` with ``metadata.yaml`` (rosbag2 Jazzy, version
9) and one MCAP file ``trial_XXXX_0.mcap``; see :mod:`ilc_ros.recording.writer`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9

from ilc_ros.core.errors import IlcError
from ilc_ros.recording.summary import atomic_write_bytes

__all__ = [
    "BagError", "BagWriteError", "BagStatus", "TopicSpec", "mcap_file", "mcap_file_name",
    "metadata_doc", "dump_yaml", "write_marker", "os_error_text",
    "CONFIG_METADATA", "CONFIG_ATTACHMENT", "BAG_METADATA", "RECOVERY_METADATA",
    "INCOMPLETE_MARKER", "METADATA_FILE", "DEFAULT_CHUNK_SIZE", "DEFAULT_CHUNK_SECONDS",
    "ROS2_METADATA",
]

#: MCAP metadata record holding ``{"config.yaml": <text>}``
CONFIG_METADATA = "ilc_ros/config"
#: MCAP attachment holding the same configuration text
CONFIG_ATTACHMENT = "config.yaml"
#: MCAP metadata record with the trial index and the topic table (JSON values)
BAG_METADATA = "ilc_ros/bag"
#: MCAP metadata record added by :func:`recover_bag` or :meth:`TrialBagWriter.abort`
RECOVERY_METADATA = "ilc_ros/incomplete"
#: file in the bag directory that marks a partial bag (JSON: reason, counts)
INCOMPLETE_MARKER = "INCOMPLETE"
METADATA_FILE = "metadata.yaml"
#: uncompressed bytes per MCAP chunk: about 0.1-0.2 s of a 1 kHz, 10-topic trial
DEFAULT_CHUNK_SIZE = 256 * 1024
#: wall-time bound of an open chunk [s]: what a crash can lose at most
DEFAULT_CHUNK_SECONDS = 0.5
#: MCAP metadata record rosbag2 reads the serialized bag metadata from
ROS2_METADATA = "rosbag2"
_ROS_DISTRO = "jazzy"
_STORAGE_ID = "mcap"

BagStatus = Literal["complete", "incomplete", "interrupted", "writing", "missing"]


class BagError(IlcError, RuntimeError):
    """A bag cannot be written, is not a trial bag, or is damaged or inconsistent."""


class BagWriteError(BagError):
    """The file system refused a bag's write (no space left, quota, I/O error).

    Its message is one line naming the cause, what was being done and the bag, e.g.
    ``no space left on device writing /run/bags/trial_0003``.
    """


def os_error_text(exc: OSError) -> str:
    """``exc`` as the lower-case phrase a log line can carry (``no space left on device``)."""
    text = os.strerror(exc.errno) if exc.errno else str(exc)
    return text[:1].lower() + text[1:]


@dataclass(frozen=True)
class TopicSpec:
    """One topic of a bag: what becomes its schema, channel and metadata.yaml entry."""

    name: str
    msgtype: str
    definition: str
    encoding: str
    type_hash: str
    qos: list[Qos]



def dump_yaml(doc: Any) -> str:
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, allow_unicode=True)


def metadata_doc(file_name: str, specs: list[TopicSpec], counts: Mapping[str, int],
                  t_min: int, t_max: int, custom: Mapping[str, str]) -> dict[str, Any]:
    """``metadata.yaml`` version 9, key order as rosbag2 Jazzy's yaml-cpp encoder."""
    total = sum(counts.values())
    start = t_min if total else 0
    duration = max(0, t_max - t_min) if total else 0
    return {"rosbag2_bagfile_information": {
        "version": 9,
        "storage_identifier": _STORAGE_ID,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {
                "name": s.name,
                "type": s.msgtype,
                "serialization_format": "cdr",
                "offered_qos_profiles": dump_qos_v9(s.qos),
                "type_description_hash": s.type_hash,
            }, "message_count": counts[s.name]}
            for s in specs
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": total}],
        "custom_data": dict(custom),
        "ros_distro": _ROS_DISTRO,
    }}


def write_marker(bag: Path, info: Mapping[str, Any]) -> None:
    atomic_write_bytes(bag / INCOMPLETE_MARKER, json.dumps(dict(info), indent=2).encode() + b"\n")


def mcap_file_name(bag: Path) -> Path:
    """The MCAP file a new bag directory gets: ``bag/<name>_0.mcap``."""
    return bag / f"{bag.name}_0.mcap"


def mcap_file(bag: Path) -> Path:
    """The bag's MCAP file: the one ``metadata.yaml`` names, else the only ``*.mcap``.

    Raises
    ------
    BagError
        No MCAP file, or several and no metadata.yaml to choose.
    """
    bag = Path(bag)
    meta = bag / METADATA_FILE
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            rel = info["relative_file_paths"]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f"{meta}: not rosbag2 metadata ({exc})") from exc
        if len(rel) != 1:
            raise BagError(f"{bag}: a trial bag has one storage file, metadata names {rel}")
        return bag / Path(rel[0]).name
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(f"{bag}: expected one .mcap file, found {[f.name for f in files]}")
    return files[0]
