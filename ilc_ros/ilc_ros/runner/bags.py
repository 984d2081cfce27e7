"""The run directory's bags around a graph run: set aside before a resume, recovered and
listed in ``summary.json`` after the graph stopped."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ilc_ros.core.errors import IlcError

__all__ = ["finalize_bags", "set_aside_unfinished_bags", "summary_finished"]


def finalize_bags(out: Path) -> dict[str, str]:
    """After the graph stopped: recover interrupted bags and list every bag's state.

    A bag whose recorder was killed has no metadata.yaml and an unterminated MCAP file;
    it is rewritten from its complete chunks and marked INCOMPLETE. The state of every
    bag goes to ``summary.json`` as ``bags: {trial_XXXX: complete|incomplete|...}``.
    """
    from ilc_ros.recording import bag_status, recover_bag
    from ilc_ros.recording.summary import atomic_write_bytes

    states: dict[str, str] = {}
    for bag in sorted((out / "bags").glob("trial_*")):
        state = bag_status(bag)
        if state == "interrupted":
            try:
                recover_bag(bag)
            except IlcError as exc:
                print(f"bag {bag.name}: cannot recover: {exc}", file=sys.stderr)
            state = bag_status(bag)
            print(f"bag {bag.name}: recorder stopped mid-trial; {state}", file=sys.stderr)
        states[bag.name] = state
    path = out / "summary.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return states
    doc["bags"] = states
    atomic_write_bytes(path, json.dumps(doc, indent=2).encode() + b"\n")
    return states


def set_aside_unfinished_bags(out: Path) -> None:
    """Resume: the bags of trials that will run again are renamed, not overwritten."""
    from ilc_ros.recording.summary import resume_point

    k, _ = resume_point(out)
    for bag in sorted((out / "bags").glob("trial_*")):
        if bag.name[6:].isdigit() and int(bag.name[6:]) >= k:
            n = 1
            while (aside := bag.with_name(f"{bag.name}.interrupted-{n}")).exists():
                n += 1
            bag.rename(aside)
            print(f"resume: {bag.name} set aside as {aside.name}", file=sys.stderr)


def summary_finished(out: Path) -> bool:
    """Whether ``out/summary.json`` says the experiment finished."""
    try:
        return bool(json.loads((out / "summary.json").read_text()).get("finished"))
    except (OSError, ValueError):
        return False
