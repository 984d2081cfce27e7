"""What a sweep varies: ``--param`` specifications, and the points of a grid or a random search.

A ``--param`` is ``section.key=v1,v2,...`` (values in YAML, so a vector key takes lists:
``controller.kp=[8,8,8,4],[4,4,4,2]``) or ``section.key=lo:hi:n`` (``n`` values from
``lo`` to ``hi``, ``lo:hi:n:log`` spaced geometrically). A number given to a vector key
sets every joint. Every point becomes a list of ``section.key=value`` overrides that the
configuration loader (:func:`ilc_ros.core.config.schema.load_config`) parses and checks against
the one schema, exactly as the runner's ``--set``.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from ilc_ros.core.config.schema import SCHEMA
from ilc_ros.core.errors import IlcConfigError

__all__ = ["Param", "parse_param", "grid_points", "random_points", "point_overrides",
           "value_text", "NOT_SWEPT"]

# Keys the sweep itself owns: the trial count fixes the columns of results.csv, and the
# seeds are a sweep axis of their own (--seeds).
NOT_SWEPT = {"trial.iterations": "--iterations", "seed": "--seeds", "seed.value": "--seeds"}
_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_RANGE = re.compile(rf"^\s*({_NUM})\s*:\s*({_NUM})\s*(?::\s*(\d+)\s*)?(?::\s*(log)\s*)?$")
_NUMERIC = ("float", "int", "vec")


@dataclass(frozen=True)
class Param:
    """One swept key.

    Attributes
    ----------
    key : str
        ``section.key``.
    values : tuple or None
        The listed values (a grid's axis; a random or Optuna search picks among them).
    lo, hi : float or None
        A range: a grid takes ``n`` values in it, a random or Optuna search samples it.
    n : int or None
        Grid values of a range.
    log : bool
        Geometric spacing (grid) or log-uniform sampling (searches).
    kind : str
        The schema kind of the key (``float``, ``int``, ``vec``, ``str``, ...).
    """

    key: str
    values: tuple[Any, ...] | None = None
    lo: float | None = None
    hi: float | None = None
    n: int | None = None
    log: bool = False
    kind: str = "float"

    @property
    def is_range(self) -> bool:
        """True for ``lo:hi[:n]``."""
        return self.values is None

    def grid(self) -> list[Any]:
        """The values a grid takes along this key."""
        if self.values is not None:
            return list(self.values)
        assert self.lo is not None and self.hi is not None
        if self.n is None:
            raise IlcConfigError(self.key, f"{self.lo}:{self.hi}",
                                 "a grid needs lo:hi:n (n values from lo to hi)")
        if self.log:
            xs = np.geomspace(self.lo, self.hi, self.n)
        else:
            xs = np.linspace(self.lo, self.hi, self.n)
        return _dedupe([self._cast(float(x)) for x in xs])

    def sample(self, rng: np.random.Generator) -> Any:
        """One value drawn uniformly (log-uniformly with ``log``) from this key's space."""
        if self.values is not None:
            return self.values[int(rng.integers(len(self.values)))]
        assert self.lo is not None and self.hi is not None
        if self.log:
            x = math.exp(rng.uniform(math.log(self.lo), math.log(self.hi)))
        else:
            x = rng.uniform(self.lo, self.hi)
        return self.sample_cast(x)

    def sample_cast(self, x: float) -> Any:
        """A sampled value as a point holds it: 6 significant digits (legible rows; far
        finer than any gain matters), rounded for an integer key."""
        return round(x) if self.kind == "int" else float(f"{x:.6g}")

    def _cast(self, x: float) -> Any:
        if self.kind == "int":
            return round(x)
        # 12 significant digits: linspace's 0.30000000000000004 is written as 0.3.
        return float(f"{x:.12g}")


def _dedupe(xs: list[Any]) -> list[Any]:
    seen: list[Any] = []
    for x in xs:
        if x not in seen:
            seen.append(x)
    return seen


def value_text(value: Any) -> str:
    """A value as the text of an override: YAML flow syntax that is JSON too.

    Floats always carry a dot before their exponent (``1.0e-05``): YAML 1.1, which the
    loader speaks, reads ``1e-05`` as a string.
    """
    if isinstance(value, float):
        text = repr(value)
        mantissa, e, exp = text.partition("e")
        return f"{mantissa}.0e{exp}" if e and "." not in mantissa else text
    if isinstance(value, list | tuple):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    return json.dumps(value)


def _numbers(value: Any) -> Any:
    """YAML 1.1's string ``1e-5`` taken as the number it plainly is (as the loader does)."""
    if isinstance(value, list):
        return [_numbers(v) for v in value]
    if isinstance(value, str) and re.fullmatch(_NUM, value.strip()):
        return float(value)
    return value


def point_overrides(point: dict[str, Any]) -> list[str]:
    """The ``section.key=value`` overrides that make ``point`` from the base configuration."""
    return [f"{key}={value_text(value)}" for key, value in point.items()]


def _schema_kind(key: str, spec: str) -> str:
    sec, _, name = key.partition(".")
    if key in NOT_SWEPT or sec in NOT_SWEPT:
        flag = NOT_SWEPT.get(key, NOT_SWEPT.get(sec, ""))
        raise IlcConfigError(key, spec, f"not a sweep parameter; use {flag}")
    if sec not in SCHEMA:
        raise IlcConfigError(key, spec, f"unknown section; expected {sorted(SCHEMA)}")
    if name not in SCHEMA[sec]:
        raise IlcConfigError(key, spec, f"unknown key; {sec} has {sorted(SCHEMA[sec])}")
    return SCHEMA[sec][name].kind


def parse_param(spec: str) -> Param:
    """Parse one ``--param`` (see the module docstring).

    Raises
    ------
    IlcConfigError
        Naming the key: malformed, unknown, not sweepable, an empty list of values, a
        range on a non-numeric key, or ``lo`` > ``hi``. Whether each value is allowed
        for its key (bounds, vector length) is checked when the points are resolved.
    """
    key, sep, text = spec.partition("=")
    key = key.strip()
    if not sep or not key or (len(key.split(".")) != 2 and key != "seed"):
        raise IlcConfigError("--param", spec, "expected section.key=v1,v2,... or "
                             "section.key=lo:hi:n")
    kind = _schema_kind(key, text)
    m = _RANGE.match(text)
    if m:
        if kind not in _NUMERIC:
            raise IlcConfigError(key, text, f"a range needs a numeric key; this one is {kind}")
        lo, hi = float(m.group(1)), float(m.group(2))
        n = None if m.group(3) is None else int(m.group(3))
        if n == 0:
            raise IlcConfigError(key, text, "empty grid: n must be >= 1")
        if lo > hi:
            raise IlcConfigError(key, text, f"lo {lo:g} > hi {hi:g}")
        if m.group(4) and lo <= 0:
            raise IlcConfigError(key, text, "a log range needs lo > 0")
        return Param(key, None, lo, hi, n, bool(m.group(4)), kind)
    try:
        values = yaml.safe_load(f"[{text}]")
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise IlcConfigError(key, text, f"not a YAML list of values: {detail}") from exc
    if not values or any(v is None for v in values):
        raise IlcConfigError(key, text, "empty grid: no value (or an empty one) listed")
    return Param(key, tuple(_dedupe([_numbers(v) for v in values])), kind=kind)


def check_unique(params: list[Param]) -> None:
    """Each key is swept once."""
    seen: set[str] = set()
    for p in params:
        if p.key in seen:
            raise IlcConfigError(p.key, "--param", "given twice; list its values once")
        seen.add(p.key)


def grid_points(params: list[Param]) -> list[dict[str, Any]]:
    """Every combination of the keys' grid values (the last key varies fastest)."""
    check_unique(params)
    axes = [p.grid() for p in params]
    return [dict(zip([p.key for p in params], combo, strict=True))
            for combo in itertools.product(*axes)]


def random_points(params: list[Param], n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` points drawn from the keys' spaces, the same ones for the same ``seed``."""
    check_unique(params)
    rng = np.random.default_rng(seed)
    return [{p.key: p.sample(rng) for p in params} for _ in range(n)]


def corner_points(params: list[Param]) -> list[dict[str, Any]]:
    """Points that put each key at each end of its space (each listed value, lo, hi).

    Checked before a search starts, so a bad bound is reported before any task runs.
    """
    base = {p.key: (p.values[0] if p.values is not None else p._cast(p.lo or 0.0))
            for p in params}
    out = [dict(base)]
    for p in params:
        ends = list(p.values) if p.values is not None else [p._cast(p.lo or 0.0),
                                                             p._cast(p.hi or 0.0)]
        for v in ends:
            out.append({**base, p.key: v})
    return out
