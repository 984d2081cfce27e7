"""The MCAP file of one bag: an unbuffered file, chunked zstd writing, the counts
``metadata.yaml`` needs, and a footer-less close (the state a crash leaves)."""

from __future__ import annotations

import fcntl
import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any, cast

from mcap.records import Attachment
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2.metadata import dump_qos_v9

from ilc_ros import __version__
from ilc_ros.recording.layout import (
    ROS2_METADATA,
    BagError,
    BagWriteError,
    TopicSpec,
    dump_yaml,
    metadata_doc,
    os_error_text,
)

__all__ = ["BagFile"]


class _RawFile:
    """Unbuffered file for :class:`mcap.writer.Writer`: every record batch is one write."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        n = len(view)
        done = 0
        while done < n:
            done += os.write(self.fd, view[done:])
        self.pos += n
        return n

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        """Nothing is buffered here."""


class BagFile:
    """The MCAP file of a bag, with the counts metadata.yaml needs.

    Parameters
    ----------
    mcap_path : Path
        Created exclusively; must not exist.
    specs : list of TopicSpec
    metadata : list of (name, dict)
        MCAP metadata records written first.
    attachments : list of Attachment
        MCAP attachments written first.
    chunk_size : int
        Uncompressed bytes per chunk.
    chunk_seconds : float
        Wall-time bound of an open chunk [s]; ``<= 0`` disables it.
    """

    def __init__(self, mcap_path: Path, specs: list[TopicSpec],
                 metadata: list[tuple[str, dict[str, str]]], attachments: list[Attachment],
                 chunk_size: int, chunk_seconds: float) -> None:
        self.path = mcap_path
        self.file_name = mcap_path.name  # the name metadata.yaml records
        self.specs = specs
        self.chunk_seconds = float(chunk_seconds)
        try:
            fd = os.open(mcap_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError as exc:
            raise BagError(f"cannot create {mcap_path}: {exc}") from exc
        except OSError as exc:  # (a full disk refuses the file's entry too)
            raise BagWriteError(f"{os_error_text(exc)} creating {mcap_path}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            self.out = _RawFile(fd)
            self.mcap = McapWriter(cast(IO[Any], self.out), chunk_size=int(chunk_size),
                                   compression=CompressionType.ZSTD)
            self.mcap.start(profile="ros2", library=f"ilc_ros-{__version__} mcap-python")
            for name, data in metadata:
                self.mcap.add_metadata(name, data)
            for a in attachments:
                self.mcap.add_attachment(a.create_time, a.log_time, a.name, a.media_type,
                                         a.data)
            schema_ids: dict[str, int] = {}
            self.channel_ids: dict[str, int] = {}
            for s in specs:
                if s.msgtype not in schema_ids:
                    schema_ids[s.msgtype] = self.mcap.register_schema(
                        s.msgtype, s.encoding, s.definition.encode())
                self.channel_ids[s.name] = self.mcap.register_channel(
                    s.name, "cdr", schema_ids[s.msgtype],
                    {"offered_qos_profiles": dump_yaml(dump_qos_v9(s.qos)).strip(),
                     "topic_type_hash": s.type_hash})
        except BaseException:
            os.close(fd)
            raise
        self.counts = dict.fromkeys(self.channel_ids, 0)
        self.t_min = 2**63 - 1
        self.t_max = 0
        self.chunk_pos = self.out.pos
        self.chunk_t0 = time.monotonic()
        self.closed = False

    def write(self, topic: str, data: bytes | memoryview, log_time_ns: int,
              publish_time_ns: int) -> None:
        cid = self.channel_ids.get(topic)
        if cid is None:
            raise BagError(f"topic {topic!r} was not declared for {self.path.name}")
        if self.closed:
            raise BagError(f"{self.path.name} is closed")
        seq = self.counts[topic]
        self.mcap.add_message(cid, log_time_ns, data, publish_time_ns, seq)  # type: ignore[arg-type]
        self.counts[topic] = seq + 1
        if log_time_ns < self.t_min:
            self.t_min = log_time_ns
        if log_time_ns > self.t_max:
            self.t_max = log_time_ns
        if self.chunk_seconds > 0:
            if self.out.pos != self.chunk_pos:  # the writer just wrote a full chunk
                self.chunk_pos = self.out.pos
                self.chunk_t0 = time.monotonic()
            elif time.monotonic() - self.chunk_t0 > self.chunk_seconds:
                self.flush()

    def flush(self) -> None:
        self.mcap.flush()  # writes the open chunk, if it holds messages
        self.chunk_pos = self.out.pos
        self.chunk_t0 = time.monotonic()

    def metadata_doc(self, custom: Mapping[str, str]) -> dict[str, Any]:
        return metadata_doc(self.file_name, self.specs, self.counts, self.t_min, self.t_max,
                             custom)

    def finish(self, custom: Mapping[str, str],
               end_metadata: Iterable[tuple[str, dict[str, str]]] = ()) -> dict[str, Any]:
        """Write the open chunk, the end records and the summary; fsync; close.

        Returns
        -------
        dict
            The ``metadata.yaml`` document.
        """
        doc = self.metadata_doc(custom)
        self.mcap.flush()
        for name, data in end_metadata:
            self.mcap.add_metadata(name, data)
        self.mcap.add_metadata(ROS2_METADATA, {
            "serialized_metadata": dump_yaml(doc["rosbag2_bagfile_information"])})
        self.mcap.finish()
        self.closed = True
        os.fsync(self.out.fd)
        os.close(self.out.fd)
        return doc

    def close_unfinished(self) -> None:
        """Close the file descriptor without a footer (the state a crash leaves)."""
        if not self.closed:
            self.closed = True
            os.close(self.out.fd)
