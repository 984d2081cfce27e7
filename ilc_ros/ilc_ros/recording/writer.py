"""Trial bags: rosbag2 directories (Jazzy, metadata version 9) holding one MCAP file.

A trial bag is a directory ``trial_XXXX/`` with ``metadata.yaml`` and ``trial_XXXX_0.mcap``,
laid out as ``ros2 bag record -s mcap`` on Jazzy writes it:

- MCAP ``ros2`` profile; one ``ros2msg`` schema per message type holding the full ``.msg``
  text with its dependencies (rosbag2's ``LocalMessageDefinitionSource`` format); channels
  with ``cdr`` encoding and the ``offered_qos_profiles`` and ``topic_type_hash`` user data;
  zstd-compressed chunks with message indexes; a summary section; a ``rosbag2`` metadata
  record holding the serialized bag metadata.
- ``metadata.yaml`` version 9 with per-topic message counts, ``type_description_hash``
  (RIHS01) and the offered QoS profiles (reliable; transient-local for latched topics,
  volatile otherwise).

ilc_ros adds, at the start of the file (so it survives a crash):

- metadata record :data:`CONFIG_METADATA` (``{"config.yaml": <resolved config YAML>}``) and
  the same text as attachment :data:`CONFIG_ATTACHMENT` (``application/yaml``);
- metadata record :data:`BAG_METADATA` with the trial index and the topic table.

Crash behaviour (ARCHITECTURE §6). Messages are buffered in memory per chunk and each
finished chunk (at most ``chunk_size`` bytes uncompressed or ``chunk_seconds`` of wall time)
goes to the file with one unbuffered ``write``. A SIGKILL loses the open chunk only; the
file then has no footer and the directory no ``metadata.yaml``. :func:`recover_bag`
rewrites such a file from its complete chunks and marks the bag with an ``INCOMPLETE``
file. ``metadata.yaml`` is written last, through a rename, so its presence means the MCAP
file was finished. A live writer holds an exclusive ``flock`` on its MCAP file, which tells
an interrupted bag from one still being written.

No ROS import: serialized CDR bytes come in unchanged.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import sys
import time
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Literal, cast

import yaml
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_typestore

from ilc_ros import __version__
from ilc_ros.core.errors import IlcError
from ilc_ros.summary import atomic_write_bytes

__all__ = [
    "BagError",
    "TrialBagWriter",
    "BagStatus",
    "bag_status",
    "bag_is_complete",
    "recover_bag",
    "mcap_file",
    "message_definition",
    "type_description_hash",
    "CONFIG_METADATA",
    "CONFIG_ATTACHMENT",
    "BAG_METADATA",
    "RECOVERY_METADATA",
    "INCOMPLETE_MARKER",
    "METADATA_FILE",
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_CHUNK_SECONDS",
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

_ROS2_METADATA = "rosbag2"
_ROS_DISTRO = "jazzy"
_STORAGE_ID = "mcap"
_INFINITE = QosTime(9223372036, 854775807)  # rmw's "infinite" duration, as Jazzy writes it
_TYPE_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$")
# rosbag2_cpp's MSG_FIELD_TYPE_REGEX (local_message_definition_source.cpp)
_MSG_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_DELIMITER = "=" * 80 + "\n"

BagStatus = Literal["complete", "incomplete", "interrupted", "writing", "missing"]


class BagError(IlcError, RuntimeError):
    """A bag cannot be written, is not a trial bag, or is damaged or inconsistent."""


# -- message definitions, hashes, QoS --------------------------------------------------------
@cache
def _typestore() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    seen: list[Path] = []
    for p in prefixes:
        d = Path(p) / "share"
        if d.is_dir() and d not in seen:
            seen.append(d)
    return seen


def _msg_file(pkg: str, name: str) -> Path | None:
    for share in _share_dirs():
        f = share / pkg / "msg" / f"{name}.msg"
        if f.is_file():
            return f
    return None


def _split_type(msgtype: str) -> tuple[str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:
        return parts[0], parts[1]
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    raise BagError(f"message type {msgtype!r} is not 'pkg/msg/Type'")


def _local_definition(msgtype: str) -> str | None:
    """rosbag2's full ``.msg`` text of ``msgtype``, or None when a file is not installed."""
    seen: set[str] = set()

    def text_of(type_name: str, depth: int) -> str | None:
        if depth <= 0:
            raise BagError(f"message definition of {msgtype} recurses too deeply")
        pkg, name = _split_type(type_name)
        f = _msg_file(pkg, name)
        if f is None:
            return None
        text = f.read_text(encoding="utf-8")
        deps = set()
        for m in _MSG_FIELD_TYPE_RE.finditer(text):
            t = m.group(1)
            if t in _PRIMITIVES:
                continue
            deps.add(t if "/" in t else f"{pkg}/{t}")
        out = text
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                sub = text_of(dep, depth - 1)
                if sub is None:
                    return None
                out += "\n" + _DELIMITER + f"MSG: {dep}\n" + sub
        return out

    return text_of(msgtype, 50)


@cache
def message_definition(msgtype: str) -> str:
    """Full ``ros2msg`` definition of ``msgtype`` as rosbag2 Jazzy stores it in a schema.

    The ``.msg`` files of the installed interface packages (``AMENT_PREFIX_PATH`` and this
    interpreter's prefix) are concatenated with their dependencies, as rosbag2's
    ``LocalMessageDefinitionSource`` does; when they are not installed, the definition is
    generated from rosbags' Jazzy type store (same fields, no comments).

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Type``.

    Returns
    -------
    str
    """
    if not _TYPE_RE.match(msgtype):
        raise BagError(f"message type {msgtype!r} is not 'pkg/msg/Type'")
    text = _local_definition(msgtype)
    if text is not None:
        return text
    try:
        generated, _ = _typestore().generate_msgdef(msgtype, ros_version=2)
    except Exception as exc:  # rosbags raises its own TypesysError
        raise BagError(f"no message definition for {msgtype}: {exc}") from exc
    return str(generated)


@cache
def type_description_hash(msgtype: str) -> str:
    """The RIHS01 type hash of ``msgtype`` (``""`` if unknown), as ``ros2 bag`` records it."""
    try:
        return str(_typestore().hash_rihs01(msgtype))
    except Exception:
        return ""


def _offered_qos(latched: bool) -> list[Qos]:
    """The offered QoS as rosbag2 Jazzy records a discovered publisher's profile."""
    return [Qos(
        QosHistory.UNKNOWN, 0, QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False,
    )]


def _dump_yaml(doc: Any) -> str:
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, allow_unicode=True)


# -- the MCAP file ---------------------------------------------------------------------------
@dataclass(frozen=True)
class _TopicSpec:
    """One topic of a bag: what becomes its schema, channel and metadata.yaml entry."""

    name: str
    msgtype: str
    definition: str
    encoding: str
    type_hash: str
    qos: list[Qos]


def _spec(topic: str, msgtype: str, latched: bool) -> _TopicSpec:
    return _TopicSpec(topic, msgtype, message_definition(msgtype), "ros2msg",
                      type_description_hash(msgtype), _offered_qos(latched))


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


class _BagFile:
    """The MCAP file of a bag, with the counts metadata.yaml needs.

    Parameters
    ----------
    mcap_path : Path
        Created exclusively; must not exist.
    specs : list of _TopicSpec
    metadata : list of (name, dict)
        MCAP metadata records written first.
    attachments : list of Attachment
        MCAP attachments written first.
    chunk_size : int
        Uncompressed bytes per chunk.
    chunk_seconds : float
        Wall-time bound of an open chunk [s]; ``<= 0`` disables it.
    """

    def __init__(self, mcap_path: Path, specs: list[_TopicSpec],
                 metadata: list[tuple[str, dict[str, str]]], attachments: list[Attachment],
                 chunk_size: int, chunk_seconds: float) -> None:
        self.path = mcap_path
        self.file_name = mcap_path.name  # the name metadata.yaml records
        self.specs = specs
        self.chunk_seconds = float(chunk_seconds)
        try:
            fd = os.open(mcap_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as exc:
            raise BagError(f"cannot create {mcap_path}: {exc}") from exc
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
                    {"offered_qos_profiles": _dump_yaml(dump_qos_v9(s.qos)).strip(),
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
        return _metadata_doc(self.file_name, self.specs, self.counts, self.t_min, self.t_max,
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
        self.mcap.add_metadata(_ROS2_METADATA, {
            "serialized_metadata": _dump_yaml(doc["rosbag2_bagfile_information"])})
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


def _metadata_doc(file_name: str, specs: list[_TopicSpec], counts: Mapping[str, int],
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


def _write_marker(bag: Path, info: Mapping[str, Any]) -> None:
    atomic_write_bytes(bag / INCOMPLETE_MARKER, json.dumps(dict(info), indent=2).encode() + b"\n")


# -- the public writer -------------------------------------------------------------------------
class TrialBagWriter:
    """Write one trial's rosbag2 directory (``metadata.yaml`` + one zstd-chunked MCAP file).

    Parameters
    ----------
    path : Path
        The bag directory to create (e.g. ``RUN_DIR/bags/trial_0003``). It must not exist
        or be empty. The MCAP file is ``path/<name>_0.mcap``, as ``ros2 bag record`` names it.
    topics : Mapping[str, str]
        topic -> ROS type name (``sensor_msgs/msg/JointState``), in channel order.
    config_yaml : str
        The resolved experiment configuration, stored as MCAP metadata
        (:data:`CONFIG_METADATA`) and attachment (:data:`CONFIG_ATTACHMENT`).
    latched : Collection[str]
        Topics offered transient-local (the others volatile); all reliable.
    trial : int or None
        Trial index, stored in ``custom_data`` and :data:`BAG_METADATA`.
    chunk_size : int
        Uncompressed bytes per MCAP chunk (default :data:`DEFAULT_CHUNK_SIZE`).
    chunk_seconds : float
        A chunk is written at the latest this many wall-clock seconds after the previous
        one, on the next :meth:`write` (default :data:`DEFAULT_CHUNK_SECONDS`; 0 disables).

    Raises
    ------
    BagError
        Bad arguments, or the directory or file cannot be created.

    Notes
    -----
    Use it as a context manager: a clean exit calls :meth:`close`; an exception calls
    :meth:`abort`, which finishes the file but marks the bag ``INCOMPLETE``. Not thread-safe.
    """

    def __init__(self, path: Path, topics: Mapping[str, str], config_yaml: str,
                 latched: Collection[str] = (), trial: int | None = None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 chunk_seconds: float = DEFAULT_CHUNK_SECONDS) -> None:
        self.path = Path(path)
        if not topics:
            raise BagError("a bag needs at least one topic")
        unknown = set(latched) - set(topics)
        if unknown:
            raise BagError(f"latched topics {sorted(unknown)} are not among the bag's topics")
        for topic in topics:
            if not topic.startswith("/"):
                raise BagError(f"topic {topic!r} is not absolute")
        if not isinstance(config_yaml, str):
            raise BagError("config_yaml must be the configuration's YAML text")
        if chunk_size < 1024:
            raise BagError(f"chunk_size {chunk_size} B is too small (>= 1024)")
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"{self.path} exists already, not overwriting")
        specs = [_spec(t, ty, t in latched) for t, ty in topics.items()]
        self.trial = trial
        now = time.time_ns()
        bag_info = {
            "trial": json.dumps(trial),
            "topics": json.dumps(dict(topics)),
            "latched": json.dumps(sorted(latched)),
            "created_ns": str(now),
            "writer": f"ilc_ros {__version__}",
        }
        self.path.mkdir(parents=True, exist_ok=True)
        self._custom = {"ilc_ros.version": __version__}
        if trial is not None:
            self._custom["ilc_ros.trial"] = str(trial)
        self._file = _BagFile(
            mcap_file_name(self.path), specs,
            [(BAG_METADATA, bag_info), (CONFIG_METADATA, {CONFIG_ATTACHMENT: config_yaml})],
            [Attachment(now, now, CONFIG_ATTACHMENT, "application/yaml", config_yaml.encode())],
            chunk_size, chunk_seconds)
        self._done = False

    @property
    def mcap_path(self) -> Path:
        """The MCAP file being written."""
        return self._file.path

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        return dict(self._file.counts)

    @property
    def closed(self) -> bool:
        """True after :meth:`close` or :meth:`abort`."""
        return self._done

    def write(self, topic: str, data: bytes | memoryview, log_time_ns: int,
              publish_time_ns: int) -> None:
        """Append one serialized message, unchanged.

        Parameters
        ----------
        topic : str
            A topic declared at construction.
        data : bytes
            The CDR-serialized message as received (``raw=True`` subscription).
        log_time_ns : int
            Receive time [ns].
        publish_time_ns : int
            The message's header stamp [ns] (the receive time for unstamped types).
        """
        self._file.write(topic, data, log_time_ns, publish_time_ns)

    def flush(self) -> None:
        """Write the open chunk now (e.g. from a timer while no messages arrive)."""
        if not self._done:
            self._file.flush()

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream",
               log_time_ns: int | None = None) -> None:
        """Add an MCAP attachment (e.g. the stored ILC memory as ``.npy``), written now.

        Parameters
        ----------
        name : str
            File name, e.g. ``memory.npy``.
        data : bytes
        media_type : str
        log_time_ns : int or None
            Defaults to the wall clock [ns].
        """
        if self._done:
            raise BagError(f"{self.path} is closed")
        now = time.time_ns()
        self._file.mcap.add_attachment(now, now if log_time_ns is None else log_time_ns, name,
                                       media_type, bytes(data))

    def close(self) -> Path:
        """Finish the MCAP file and write ``metadata.yaml``; idempotent.

        Returns
        -------
        Path
            The bag directory.
        """
        if not self._done:
            self._finish(None)
        return self.path

    def abort(self, reason: str) -> Path:
        """Finish the file with what was written, and mark the bag ``INCOMPLETE``.

        Parameters
        ----------
        reason : str
            Why the trial's recording is partial; stored in the marker and the bag.
        """
        if not self._done:
            self._finish(reason)
        return self.path

    def _finish(self, reason: str | None) -> None:
        self._done = True
        custom = dict(self._custom)
        end: list[tuple[str, dict[str, str]]] = []
        if reason is not None:
            custom["ilc_ros.incomplete"] = reason
            end.append((RECOVERY_METADATA, {"reason": reason, "kind": "aborted"}))
        try:
            doc = self._file.finish(custom, end)
        except BaseException:
            self._file.close_unfinished()
            raise
        if reason is not None:
            _write_marker(self.path, {"kind": "aborted", "reason": reason,
                                      "messages": sum(self._file.counts.values())})
        atomic_write_bytes(self.path / METADATA_FILE, _dump_yaml(doc).encode())

    def __enter__(self) -> TrialBagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        if exc_type is None:
            self.close()
        else:
            self.abort(f"{exc_type.__name__}: {exc}")
        return False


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


# -- status and recovery -------------------------------------------------------------------
_FOOTER_TAIL = 8 + 1 + 8 + 20  # magic + footer record


def _has_footer(f: Path) -> bool:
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
    if not (bag / METADATA_FILE).is_file() or not _has_footer(f):
        return "interrupted"
    return "incomplete" if (bag / INCOMPLETE_MARKER).exists() else "complete"


def bag_is_complete(path: Path) -> bool:
    """True when the bag was closed normally (``bag_status(path) == "complete"``)."""
    return bag_status(path) == "complete"


@dataclass
class _Scan:
    header: Header | None
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: list[Metadata]
    attachments: list[Attachment]
    footer: bool
    error: str | None


def _scan(f: Path) -> _Scan:
    """Read an MCAP file front to back (no index), stopping at the first damaged record."""
    s = _Scan(None, {}, {}, [], [], [], False, None)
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


def _specs_from_scan(s: _Scan) -> list[_TopicSpec]:
    specs: list[_TopicSpec] = []
    for ch in sorted(s.channels.values(), key=lambda c: c.id):
        schema = s.schemas.get(ch.schema_id)
        if schema is None:
            raise BagError(f"channel {ch.topic} has no schema in the file")
        qos_text = ch.metadata.get("offered_qos_profiles", "")
        specs.append(_TopicSpec(ch.topic, schema.name, schema.data.decode(), schema.encoding,
                                ch.metadata.get("topic_type_hash", ""), parse_qos(qos_text)))
    if specs:
        return specs
    # No complete chunk: the topic table written at the start of the file still names them.
    for m in s.metadata:
        if m.name == BAG_METADATA:
            topics = json.loads(m.metadata.get("topics", "{}"))
            latched = set(json.loads(m.metadata.get("latched", "[]")))
            return [_spec(t, ty, t in latched) for t, ty in topics.items()]
    return []


def recover_bag(path: Path, *, keep_original: bool = False) -> bool:
    """Make an interrupted bag readable up to its last complete chunk.

    A bag whose writer was killed has an MCAP file without summary and footer and no
    ``metadata.yaml``. This reads the file front to back, stops at the first incomplete
    or damaged record, writes a proper MCAP file with every message read (and the
    configuration records), writes ``metadata.yaml`` and the ``INCOMPLETE`` marker
    (JSON: reason, messages recovered, last log time). A file that is finished but lacks
    only ``metadata.yaml`` (killed during close) gets its metadata.yaml and no marker.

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
        A live writer holds the bag, or there is no bag at ``path``.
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
    s = _scan(f)
    if s.header is None or s.header.profile != "ros2":
        return False
    try:
        specs = _specs_from_scan(s)
    except (BagError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    if not specs:
        return False
    names = {sp.name for sp in specs}
    by_id = {ch.id: ch.topic for ch in s.channels.values()}
    counts = dict.fromkeys(names, 0)
    t_min, t_max = 2**63 - 1, 0
    for msg in s.messages:
        topic = by_id.get(msg.channel_id)
        if topic in counts:
            counts[topic] += 1
            t_min = min(t_min, msg.log_time)
            t_max = max(t_max, msg.log_time)
    trial: str | None = None
    for rec in s.metadata:
        if rec.name == BAG_METADATA and rec.metadata.get("trial", "null") != "null":
            trial = rec.metadata["trial"]
    custom = {"ilc_ros.version": __version__}
    if trial is not None:
        custom["ilc_ros.trial"] = trial
    if s.footer:
        # Finished file, only metadata.yaml was not written: the data are complete.
        doc = _metadata_doc(f.name, specs, counts, t_min, t_max, custom)
        atomic_write_bytes(bag / METADATA_FILE, _dump_yaml(doc).encode())
        return True
    cut = "after the last complete record" if s.error in (None, "EndOfFile") \
        else f"at a damaged record ({s.error})"
    reason = f"writer interrupted; data read up to the file's end {cut}"
    n_msgs = sum(counts.values())
    custom["ilc_ros.incomplete"] = reason
    info = {"kind": "recovered", "reason": reason, "messages": n_msgs,
            "last_log_time_ns": t_max if n_msgs else None,
            "recovered_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    tmp = f.with_name(f".{f.name}.recovering")
    tmp.unlink(missing_ok=True)
    keep = [(rec.name, dict(rec.metadata)) for rec in s.metadata
            if rec.name not in (_ROS2_METADATA, RECOVERY_METADATA)]
    out = _BagFile(tmp, specs, keep, s.attachments, DEFAULT_CHUNK_SIZE, 0.0)
    out.file_name = f.name
    try:
        for msg in s.messages:
            topic = by_id.get(msg.channel_id)
            if topic is not None and topic in names:
                out.write(topic, msg.data, msg.log_time, msg.publish_time)
        doc = out.finish(custom, [(RECOVERY_METADATA, {k: json.dumps(v) if not isinstance(
            v, str) else v for k, v in info.items()})])
    except BaseException:
        out.close_unfinished()
        tmp.unlink(missing_ok=True)
        raise
    # Order: marker, data file, metadata.yaml; a crash in between leaves a bag that a
    # second call finishes (the new file has a footer) and that is marked all along.
    _write_marker(bag, info)
    if keep_original:
        os.replace(f, f.with_name(f.name + ".interrupted"))
    os.replace(tmp, f)
    atomic_write_bytes(bag / METADATA_FILE, _dump_yaml(doc).encode())
    return True
