#!/usr/bin/env python3
"""Write docs/configuration.md from the one schema (``ilc_ros.core.config.schema.SCHEMA``).

Usage: .venv/bin/python scripts/gen_config_doc.py [--check]

``--check`` writes nothing and exits 1 when the file is not current.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
COMMAND = ".venv/bin/python scripts/gen_config_doc.py"

_INTRO = """\
# Configuration

<!-- Generated from ilc_ros/ilc_ros/core/config/schema.py SCHEMA by {command}; do not edit. -->

One YAML file describes one experiment (`config/paper.yaml` is the reference). Every key
below can be set in it, under its section, or on the command line with
`--set section.key=value`; the nodes read the same keys as ROS parameters named
`section.key` from the `params.yaml` the runner writes. Unknown keys, wrong types and
values out of bounds are rejected at start-up with a one-line error naming the key.

A `vec` takes one number per controlled joint (`robot.joints`) or one number for all;
`vec3` takes three. `seed` is written at the top level (`seed: 0`). Besides the
sections, a file may give `name` (used in the run directory's name) and `description`.
"""


def _num(x: Any) -> str:
    if isinstance(x, float):
        if math.isclose(x, math.pi, rel_tol=0, abs_tol=1e-15):
            return "π"
        return f"{x:.6g}"
    return str(x)


def _value(x: Any) -> str:
    if isinstance(x, list):
        if x and all(v == x[0] for v in x) and not isinstance(x[0], str):
            return f"{_num(x[0])} (each)"
        return "[" + ", ".join(_num(v) if not isinstance(v, str) else v for v in x) + "]"
    if isinstance(x, str):
        return f"`{x}`" if x else '`""`'
    return _num(x)


def _bounds(key: Any) -> str:
    if key.choices:
        return " \\| ".join(f"`{c}`" for c in key.choices)
    lo = "" if key.lo is None else (f"> {_num(key.lo)}" if key.positive else f"≥ {_num(key.lo)}")
    hi = "" if key.hi is None else f"≤ {_num(key.hi)}"
    return ", ".join(b for b in (lo, hi) if b)


def render() -> str:
    """The document's text."""
    from ilc_ros.core.config.schema import SCHEMA

    out = [_INTRO.format(command=COMMAND)]
    for sec, keys in SCHEMA.items():
        out.append(f"\n## `{sec}`\n\n| key | type | default | allowed | meaning |\n"
                   "|---|---|---|---|---|\n")
        for name, key in keys.items():
            doc = key.doc.replace("|", "\\|")
            out.append(f"| `{sec}.{name}` | {key.kind} | {_value(key.default)} | "
                       f"{_bounds(key)} | {doc} |\n")
    return "".join(out)


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) docs/configuration.md."""
    args = sys.argv[1:] if argv is None else argv
    text = render()
    if "--check" in args:
        current = DOC.read_text() if DOC.exists() else ""
        if current != text:
            print(f"{DOC} is not current; regenerate it with: {COMMAND}", file=sys.stderr)
            return 1
        return 0
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text(text)
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
