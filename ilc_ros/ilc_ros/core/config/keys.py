"""A configuration key's type (:class:`Key`, a section field's metadata) and its check."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from ilc_ros.core.errors import IlcConfigError

__all__ = ["Key", "check_value", "key"]


@dataclass(frozen=True)
class Key:
    """One configuration key.

    Attributes
    ----------
    kind : str
        ``float``, ``int``, ``str``, ``bool``, ``vec`` (n floats, or one broadcast to n)
        or ``names`` (list of str).
    default : object
    doc : str
        Description, with the SI unit in brackets.
    lo, hi : float or None
        Inclusive bounds for numbers (each element for ``vec``).
    choices : tuple of str or None
    positive : bool
        Strictly greater than ``lo`` rather than ``>=``.
    """

    kind: str
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    positive: bool = False


def key(kind: str, default: Any, doc: str, *, lo: float | None = None, hi: float | None = None,
        choices: tuple[str, ...] | None = None, positive: bool = False) -> Any:
    """A section field whose ``metadata["key"]`` is this :class:`Key` (it has no default:
    a section is only built from checked values)."""
    return field(metadata={"key": Key(kind, default, doc, lo, hi, choices, positive)})


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


_FLOAT_TEXT = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)$")


def _check_number(path: str, x: Any, key: Key) -> float:
    # YAML 1.1 reads 1e-4 (no dot) as a string; take it as the number it plainly is.
    if isinstance(x, str) and _FLOAT_TEXT.match(x.strip()):
        x = float(x)
    if not _is_num(x):
        raise IlcConfigError(path, x, f"expected a number ({key.doc})")
    xf = float(x)
    if not math.isfinite(xf):
        raise IlcConfigError(path, x, "must be finite")
    if key.lo is not None and (xf <= key.lo if key.positive else xf < key.lo):
        raise IlcConfigError(path, x, f"must be {'>' if key.positive else '>='} {key.lo}")
    if key.hi is not None and xf > key.hi:
        raise IlcConfigError(path, x, f"must be <= {key.hi}")
    return xf


def check_value(path: str, x: Any, key: Key, n: int) -> Any:
    """``x`` checked against ``key`` (``n`` joints for a ``vec``), as the value stored.

    Raises
    ------
    IlcConfigError
        Naming ``path``, the value and what was expected.
    """
    if key.kind == "float":
        return _check_number(path, x, key)
    if key.kind == "int":
        if not isinstance(x, int) or isinstance(x, bool):
            raise IlcConfigError(path, x, "expected an integer")
        _check_number(path, x, key)
        return int(x)
    if key.kind == "bool":
        if not isinstance(x, bool):
            raise IlcConfigError(path, x, "expected true or false")
        return x
    if key.kind == "str":
        if not isinstance(x, str):
            raise IlcConfigError(path, x, "expected a string")
        if key.choices is not None and x not in key.choices:
            raise IlcConfigError(path, x, f"expected one of {list(key.choices)}")
        return x
    if key.kind == "names":
        if not (isinstance(x, list) and x and all(isinstance(s, str) and s for s in x)):
            raise IlcConfigError(path, x, "expected a non-empty list of names")
        if len(set(x)) != len(x):
            raise IlcConfigError(path, x, "names must be unique")
        return list(x)
    if key.kind in ("vec", "vec3"):
        m = 3 if key.kind == "vec3" else n
        if _is_num(x) and key.kind == "vec":
            x = [x] * m
        if not isinstance(x, list) or len(x) != m:
            got = len(x) if isinstance(x, list) else type(x).__name__
            raise IlcConfigError(path, x, f"expected {m} numbers, got {got}")
        return [_check_number(path, e, key) for e in x]
    raise AssertionError(f"unknown schema kind {key.kind}")  # pragma: no cover
