"""Message definitions, type hashes and offered QoS, as rosbag2 Jazzy records them."""

from __future__ import annotations

import os
import re
import sys
from functools import cache
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_typestore

from ilc_ros.recording.layout import BagError, TopicSpec

__all__ = ["message_definition", "type_description_hash", "offered_qos", "topic_spec"]

_INFINITE = QosTime(9223372036, 854775807)  # rmw's "infinite" duration, as Jazzy writes it
_TYPE_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$")
# rosbag2_cpp's MSG_FIELD_TYPE_REGEX (local_message_definition_source.cpp)
_MSG_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_DELIMITER = "=" * 80 + "\n"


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


def offered_qos(latched: bool) -> list[Qos]:
    """The offered QoS as rosbag2 Jazzy records a discovered publisher's profile."""
    return [Qos(
        QosHistory.UNKNOWN, 0, QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False,
    )]



def topic_spec(topic: str, msgtype: str, latched: bool) -> TopicSpec:
    return TopicSpec(topic, msgtype, message_definition(msgtype), "ros2msg",
                      type_description_hash(msgtype), offered_qos(latched))
