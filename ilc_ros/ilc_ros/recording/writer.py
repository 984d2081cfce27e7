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

Crash behaviour (docs/design.md, "Recording"). Messages are buffered in memory per chunk and each
finished chunk (at most ``chunk_size`` bytes uncompressed or ``chunk_seconds`` of wall time)
goes to the file with one unbuffered ``write``. A SIGKILL loses the open chunk only; the
file then has no footer and the directory no ``metadata.yaml``. :func:`recover_bag`
rewrites such a file from its complete chunks and marks the bag with an ``INCOMPLETE``
file. ``metadata.yaml`` is written last, through a rename, so its presence means the MCAP
file was finished. A live writer holds an exclusive ``flock`` on its MCAP file, which tells
an interrupted bag from one still being written.

A write the file system refuses (a full disk, a quota, an I/O error) raises
:class:`BagWriteError` and ends the writer: the file is closed as a crash leaves it, and
:meth:`TrialBagWriter.abort` then seals it in place (:func:`seal_bag`: readable up to its
last complete chunk, marked ``INCOMPLETE``), since a full disk has no room for the copy
:func:`recover_bag` writes.

No ROS import: serialized CDR bytes come in unchanged. The parts live beside it:
:mod:`~ilc_ros.recording.layout` (names, ``metadata.yaml``), :mod:`~ilc_ros.recording.definitions`
(message definitions, hashes, QoS), :mod:`~ilc_ros.recording.bagfile` (the MCAP file) and
:mod:`~ilc_ros.recording.recovery` (status and recovery).
"""

from __future__ import annotations

import json
import time
from collections.abc import Collection, Mapping
from pathlib import Path
from types import TracebackType
from typing import Literal

from mcap.records import Attachment

from ilc_ros import __version__
from ilc_ros.recording.bagfile import BagFile
from ilc_ros.recording.definitions import topic_spec
from ilc_ros.recording.layout import (
    BAG_METADATA,
    CONFIG_ATTACHMENT,
    CONFIG_METADATA,
    DEFAULT_CHUNK_SECONDS,
    DEFAULT_CHUNK_SIZE,
    METADATA_FILE,
    RECOVERY_METADATA,
    BagError,
    BagWriteError,
    dump_yaml,
    mcap_file_name,
    os_error_text,
    write_marker,
)
from ilc_ros.recording.recovery import seal_bag
from ilc_ros.recording.summary import atomic_write_bytes

__all__ = ["TrialBagWriter"]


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
        Bad arguments, or the directory or file cannot be created
        (:class:`BagWriteError` when the file system refuses it).

    Notes
    -----
    Use it as a context manager: a clean exit calls :meth:`close`; an exception calls
    :meth:`abort`, which finishes the file but marks the bag ``INCOMPLETE``. Not thread-safe.
    After a :class:`BagWriteError` from any method the writer is closed; :meth:`abort`
    then seals what reached the file.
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
        specs = [topic_spec(t, ty, t in latched) for t, ty in topics.items()]
        self.trial = trial
        now = time.time_ns()
        bag_info = {
            "trial": json.dumps(trial),
            "topics": json.dumps(dict(topics)),
            "latched": json.dumps(sorted(latched)),
            "created_ns": str(now),
            "writer": f"ilc_ros {__version__}",
        }
        self._custom = {"ilc_ros.version": __version__}
        if trial is not None:
            self._custom["ilc_ros.trial"] = str(trial)
        mcap = mcap_file_name(self.path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._file = BagFile(
                mcap, specs,
                [(BAG_METADATA, bag_info), (CONFIG_METADATA, {CONFIG_ATTACHMENT: config_yaml})],
                [Attachment(now, now, CONFIG_ATTACHMENT, "application/yaml",
                            config_yaml.encode())],
                chunk_size, chunk_seconds)
        except (OSError, BagWriteError) as exc:
            # A header cut short holds nothing to recover: no half bag is left for the
            # runner to find interrupted.
            _remove_empty(self.path, mcap)
            if isinstance(exc, BagWriteError):
                raise
            raise BagWriteError(f"{os_error_text(exc)} creating {self.path}") from exc
        self._done = False
        self._refused: BagWriteError | None = None  #: the write the file system refused
        self._sealed = False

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

        Raises
        ------
        BagWriteError
            The file system refused the write (the writer is closed then).
        """
        try:
            self._file.write(topic, data, log_time_ns, publish_time_ns)
        except OSError as exc:
            raise self._refuse(exc, "writing") from exc

    def flush(self) -> None:
        """Write the open chunk now (e.g. from a timer while no messages arrive)."""
        if not self._done:
            try:
                self._file.flush()
            except OSError as exc:
                raise self._refuse(exc, "writing") from exc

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
        try:
            self._file.mcap.add_attachment(now, now if log_time_ns is None else log_time_ns,
                                           name, media_type, bytes(data))
        except OSError as exc:
            raise self._refuse(exc, "writing") from exc

    def close(self) -> Path:
        """Finish the MCAP file and write ``metadata.yaml``; idempotent.

        Returns
        -------
        Path
            The bag directory.

        Raises
        ------
        BagWriteError
            The file system refused this or an earlier write: the bag is not complete
            (:meth:`abort` seals it).
        """
        if not self._done:
            self._finish(None)
        if self._refused is not None:
            raise BagWriteError(str(self._refused))
        return self.path

    def abort(self, reason: str) -> Path:
        """Finish the file with what was written, and mark the bag ``INCOMPLETE``.

        After a write the file system refused, the file is sealed in place instead
        (:func:`~ilc_ros.recording.recovery.seal_bag`): up to its last complete chunk.

        Parameters
        ----------
        reason : str
            Why the trial's recording is partial; stored in the marker and the bag.

        Raises
        ------
        BagError
            Not even the seal could be written; the bag is left interrupted.
        """
        if not self._done:
            try:
                self._finish(reason)
            except BagWriteError:
                pass  # sealed below
        if self._refused is not None and not self._sealed:
            self._sealed = True
            seal_bag(self.path, reason)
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
            if reason is not None:
                write_marker(self.path, {"kind": "aborted", "reason": reason,
                                          "messages": sum(self._file.counts.values())})
            atomic_write_bytes(self.path / METADATA_FILE, dump_yaml(doc).encode())
        except OSError as exc:
            raise self._refuse(exc, "finishing") from exc
        except BaseException:
            self._file.close_unfinished()
            raise

    def _refuse(self, exc: OSError, doing: str) -> BagWriteError:
        """End the writer after a refused write: the file closed as a crash leaves it (the
        MCAP writer's state no longer matches the file), the refusal kept for the seal."""
        self._done = True
        self._file.close_unfinished()
        self._refused = BagWriteError(f"{os_error_text(exc)} {doing} {self.path}")
        return self._refused

    def __enter__(self) -> TrialBagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        if exc_type is None:
            self.close()
        else:
            self.abort(f"{exc_type.__name__}: {exc}")
        return False


def _remove_empty(bag: Path, mcap: Path) -> None:
    """Remove a bag that never got past its MCAP header (what can be removed)."""
    try:
        mcap.unlink(missing_ok=True)
        bag.rmdir()
    except OSError:
        pass
