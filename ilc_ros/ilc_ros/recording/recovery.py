"""A bag's state after a run, and the recovery of a bag whose writer was killed or stopped.

Two ways to make an interrupted bag readable: :func:`recover_bag` copies every complete
record into a new file (it also gets past a damaged record) and :func:`seal_bag` cuts the
file after its last complete record and ends it there, in place: the one that works on the
full disk that stopped the writer.
"""

from __future__ import annotations

import fcntl
import json
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.data_stream import RecordBuilder
from mcap.records import (
    Attachment,
    Channel,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC
from rosbags.rosbag2.metadata import parse_qos

from ilc_ros import __version__
from ilc_ros.recording.bagfile import BagFile
from ilc_ros.recording.definitions import topic_spec
from ilc_ros.recording.layout import (
    BAG_METADATA,
    DEFAULT_CHUNK_SIZE,
    INCOMPLETE_MARKER,
    METADATA_FILE,
    RECOVERY_METADATA,
    ROS2_METADATA,
    BagError,
    BagStatus,
    TopicSpec,
    dump_yaml,
    mcap_file,
    metadata_doc,
    os_error_text,
    write_marker,
)
from ilc_ros.recording.summary import atomic_write_bytes

__all__ = ["bag_status", "bag_is_complete", "recover_bag", "seal_bag", "scan", "has_footer",
           "Scan"]


_FOOTER_TAIL = 8 + 1 + 8 + 20  # magic + footer record


def has_footer(f: Path) -> bool:
    try:
        with f.open("rb") as fh:
            head = fh.read(8)
            fh.seek(0, os.SEEK_END)
            if fh.tell() < 8 + _FOOTER_TAIL:
                return False
            fh.seek(-_FOOTER_TAIL, os.SEEK_END)
            tail = fh.read(_FOOTER_TAIL)
    except OSError:
        return False
    magic = b"\x89MCAP0\r\n"
    return head == magic and tail[-8:] == magic and tail[0] == 0x02


def _locked(f: Path) -> bool:
    """True when a live writer holds the file's lock."""
    try:
        fd = os.open(f, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def bag_status(path: Path) -> BagStatus:
    """Classify a bag directory.

    Returns
    -------
    str
        ``complete``: metadata.yaml, a finished MCAP file, no marker.
        ``incomplete``: readable but partial (recovered after a crash, or aborted);
        ``path/INCOMPLETE`` says why.
        ``writing``: a live writer holds the MCAP file.
        ``interrupted``: the writer died (no metadata.yaml or no footer); see
        :func:`recover_bag`.
        ``missing``: no bag there.
    """
    bag = Path(path)
    if not bag.is_dir():
        return "missing"
    try:
        f = mcap_file(bag)
    except BagError:
        return "missing" if not (bag / METADATA_FILE).exists() else "interrupted"
    if not f.is_file():
        return "interrupted" if (bag / METADATA_FILE).exists() else "missing"
    if _locked(f):
        return "writing"
    if not (bag / METADATA_FILE).is_file() or not has_footer(f):
        return "interrupted"
    return "incomplete" if (bag / INCOMPLETE_MARKER).exists() else "complete"


def bag_is_complete(path: Path) -> bool:
    """True when the bag was closed normally (``bag_status(path) == "complete"``)."""
    return bag_status(path) == "complete"


@dataclass
class Scan:
    header: Header | None
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: list[Metadata]
    attachments: list[Attachment]
    footer: bool
    error: str | None


def scan(f: Path) -> Scan:
    """Read an MCAP file front to back (no index), stopping at the first damaged record."""
    s = Scan(None, {}, {}, [], [], [], False, None)
    with f.open("rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        it = iter(reader.records)
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except Exception as exc:  # EndOfFile, CRC mismatch, zstandard.ZstdError, ...
                s.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                break
            if isinstance(rec, Header):
                s.header = rec
            elif isinstance(rec, Schema):
                s.schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                s.channels.setdefault(rec.id, rec)
            elif isinstance(rec, Message):
                s.messages.append(rec)
            elif isinstance(rec, Metadata):
                s.metadata.append(rec)
            elif isinstance(rec, Attachment):
                s.attachments.append(rec)
            elif isinstance(rec, Footer):
                s.footer = True
    return s


def _specs_from_scan(s: Scan) -> list[TopicSpec]:
    specs: list[TopicSpec] = []
    for ch in sorted(s.channels.values(), key=lambda c: c.id):
        schema = s.schemas.get(ch.schema_id)
        if schema is None:
            raise BagError(f"channel {ch.topic} has no schema in the file")
        qos_text = ch.metadata.get("offered_qos_profiles", "")
        specs.append(TopicSpec(ch.topic, schema.name, schema.data.decode(), schema.encoding,
                                ch.metadata.get("topic_type_hash", ""), parse_qos(qos_text)))
    if specs:
        return specs
    # No complete chunk: the topic table written at the start of the file still names them.
    for m in s.metadata:
        if m.name == BAG_METADATA:
            topics = json.loads(m.metadata.get("topics", "{}"))
            latched = set(json.loads(m.metadata.get("latched", "[]")))
            return [topic_spec(t, ty, t in latched) for t, ty in topics.items()]
    return []


@dataclass
class _Contents:
    """What a scanned file holds, as metadata.yaml counts it."""

    specs: list[TopicSpec]
    by_id: dict[int, str]  #: channel id -> topic
    counts: dict[str, int]
    t_min: int
    t_max: int
    custom: dict[str, str]

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def marker(self, kind: str, reason: str) -> dict[str, object]:
        """The ``INCOMPLETE`` marker's content; the reason goes to ``custom`` too."""
        self.custom["ilc_ros.incomplete"] = reason
        return {"kind": kind, "reason": reason, "messages": self.messages,
                "last_log_time_ns": self.t_max if self.messages else None,
                "recovered_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _contents(s: Scan) -> _Contents | None:
    """The topics, counts and time range of a scan; None when it holds no trial bag."""
    if s.header is None or s.header.profile != "ros2":
        return None
    try:
        specs = _specs_from_scan(s)
    except (BagError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not specs:
        return None
    names = {sp.name for sp in specs}
    by_id = {ch.id: ch.topic for ch in s.channels.values() if ch.topic in names}
    counts = dict.fromkeys(names, 0)
    t_min, t_max = 2**63 - 1, 0
    for msg in s.messages:
        topic = by_id.get(msg.channel_id)
        if topic is not None:
            counts[topic] += 1
            t_min = min(t_min, msg.log_time)
            t_max = max(t_max, msg.log_time)
    custom = {"ilc_ros.version": __version__}
    for rec in s.metadata:
        if rec.name == BAG_METADATA and rec.metadata.get("trial", "null") != "null":
            custom["ilc_ros.trial"] = rec.metadata["trial"]
    return _Contents(specs, by_id, counts, t_min, t_max, custom)


def _end_records() -> bytes:
    """A data-end record, a footer with no summary section, the closing magic."""
    b = RecordBuilder()
    DataEnd(data_section_crc=0).write(b)  # 0: no CRC computed
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    return bytes(b.end()) + MCAP0_MAGIC


def _records_end(fh: BinaryIO) -> int:
    """Offset just past the last whole top-level record (opcode, uint64 length, body)."""
    size = fh.seek(0, os.SEEK_END)
    pos = len(MCAP0_MAGIC)
    while pos + 9 <= size:
        fh.seek(pos)
        _, length = struct.unpack("<BQ", fh.read(9))
        if pos + 9 + length > size:
            break
        pos += 9 + length
    return pos


def seal_bag(path: Path, reason: str) -> bool:
    """Make a bag whose writer stopped readable in place, up to its last complete record.

    For a write the disk refused: the MCAP file is cut after its last whole record and
    ended with a data-end record and a footer without a summary (rosbags and mcap then
    read it front to back); ``metadata.yaml`` is written from what the file holds and the
    ``INCOMPLETE`` marker says why. Nothing is copied, unlike :func:`recover_bag`, so it
    needs only a few kB. A finished file (the writer stopped at ``metadata.yaml``) is kept
    as it is.

    Parameters
    ----------
    path : Path
        The bag directory.
    reason : str
        Why the recording stopped; stored in the marker and ``custom_data``.

    Returns
    -------
    bool
        True when the bag is readable afterwards; False when the file holds no trial bag
        (no ``ros2`` header, or no topics).

    Raises
    ------
    BagError
        No MCAP file, a live writer holds it, a damaged record inside it (use
        :func:`recover_bag`), or the seal's own writes fail.
    """
    bag = Path(path)
    f = mcap_file(bag)
    if _locked(f):
        raise BagError(f"{bag} is being written by a live process")
    try:
        finished = has_footer(f)
        if not finished:
            _cut_torn_tail(f)  # no reader can use a record cut short, this one included
        s = scan(f)
        if not finished and s.error not in (None, "EndOfFile"):  # inside, not at the end
            raise BagError(f"{f}: a damaged record ({s.error}); recover_bag stops before it")
        c = _contents(s)
        if c is None:
            return False
        write_marker(bag, c.marker("stopped", reason))  # first: marked all along
        if not finished:
            _append(f, _end_records())
        doc = metadata_doc(f.name, c.specs, c.counts, c.t_min, c.t_max, c.custom)
        atomic_write_bytes(bag / METADATA_FILE, dump_yaml(doc).encode())
    except OSError as exc:
        raise BagError(f"cannot seal {bag}: {os_error_text(exc)}") from exc
    return True


def _cut_torn_tail(f: Path) -> None:
    with f.open("r+b") as fh:
        fh.truncate(_records_end(fh))


def _append(f: Path, data: bytes) -> None:
    with f.open("ab") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def recover_bag(path: Path, *, keep_original: bool = False) -> bool:
    """Make an interrupted bag readable up to its last complete chunk.

    A bag whose writer was killed has an MCAP file without summary and footer and no
    ``metadata.yaml``. This reads the file front to back, stops at the first incomplete
    or damaged record, writes a proper MCAP file with every message read (and the
    configuration records), writes ``metadata.yaml`` and the ``INCOMPLETE`` marker
    (JSON: reason, messages recovered, last log time). A file that is finished but lacks
    only ``metadata.yaml`` (killed during close) gets its metadata.yaml and no marker.
    When the copy does not fit on the disk (the full disk that stopped the writer), a
    file cut at its end is sealed in place instead (:func:`seal_bag`).

    Parameters
    ----------
    path : Path
        The bag directory.
    keep_original : bool
        Keep the damaged file as ``<name>.mcap.interrupted`` instead of deleting it.

    Returns
    -------
    bool
        True when the bag is readable afterwards (also when it needed nothing), False
        when nothing could be recovered (no MCAP header, or no topics).

    Raises
    ------
    BagError
        A live writer holds the bag, there is no bag at ``path``, or the file system
        refused the recovery's writes.
    """
    bag = Path(path)
    status = bag_status(bag)
    if status in ("complete", "incomplete"):
        return True
    if status == "writing":
        raise BagError(f"{bag} is being written by a live process")
    if status == "missing":
        raise BagError(f"no bag at {bag}")
    f = mcap_file(bag)
    if not f.is_file():
        return False
    s = scan(f)
    c = _contents(s)
    if c is None:
        return False
    if s.footer:
        # Finished file, only metadata.yaml was not written: the data are complete.
        doc = metadata_doc(f.name, c.specs, c.counts, c.t_min, c.t_max, c.custom)
        atomic_write_bytes(bag / METADATA_FILE, dump_yaml(doc).encode())
        return True
    cut = "after the last complete record" if s.error in (None, "EndOfFile") \
        else f"at a damaged record ({s.error})"
    reason = f"writer interrupted; data read up to the file's end {cut}"
    info = c.marker("recovered", reason)
    tmp = f.with_name(f".{f.name}.recovering")
    try:
        _rewrite(f, tmp, s, c, info)
    except OSError as exc:
        if not keep_original:  # no room for a copy: end the file where it is cut
            return seal_bag(bag, reason)
        raise BagError(f"cannot recover {bag}: {os_error_text(exc)} writing {tmp}") from exc
    # Order: marker, data file, metadata.yaml; a crash in between leaves a bag that a
    # second call finishes (the new file has a footer) and that is marked all along.
    write_marker(bag, info)
    if keep_original:
        os.replace(f, f.with_name(f.name + ".interrupted"))
    os.replace(tmp, f)
    doc = metadata_doc(f.name, c.specs, c.counts, c.t_min, c.t_max, c.custom)
    atomic_write_bytes(bag / METADATA_FILE, dump_yaml(doc).encode())
    return True


def _rewrite(f: Path, tmp: Path, s: Scan, c: _Contents, info: dict[str, object]) -> None:
    """Write every message of the scan ``s`` of ``f`` to a new, finished file ``tmp``."""
    tmp.unlink(missing_ok=True)
    keep = [(rec.name, dict(rec.metadata)) for rec in s.metadata
            if rec.name not in (ROS2_METADATA, RECOVERY_METADATA)]
    try:
        out = BagFile(tmp, c.specs, keep, s.attachments, DEFAULT_CHUNK_SIZE, 0.0)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    out.file_name = f.name
    try:
        for msg in s.messages:
            topic = c.by_id.get(msg.channel_id)
            if topic is not None:
                out.write(topic, msg.data, msg.log_time, msg.publish_time)
        out.finish(c.custom, [(RECOVERY_METADATA, {k: json.dumps(v) if not isinstance(
            v, str) else v for k, v in info.items()})])
    except BaseException:
        out.close_unfinished()
        tmp.unlink(missing_ok=True)
        raise
