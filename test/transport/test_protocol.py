"""The typed trial events (core.events), their JSON on the wire and back (transport.protocol)."""

from __future__ import annotations

import json

import pytest
from ilc_ros.core.protocol import events
from ilc_ros.transport import protocol as evt

EVENTS = [
    evt.Prepare(3, start_ns=2 * 10**9, n_samples=10000, period_ns=10**6, feedforward_crc=123,
                homing=True),
    evt.Ready(3, node="pd_controller"),
    evt.Start(3, start_ns=5, n_samples=4, period_ns=10),
    evt.Started(3),
    evt.PlantDone(3, status="done", stats={"on_time": 0.99, "skipped": 2}),
    evt.End(3, status="learned", rmse=[0.1, 0.2], samples=10000),
    evt.End(3, status="homing", settled=False),
    evt.Learned(3, crc=77, missing=1),
    evt.Fault(source="/ilc/effort/feedback", reason="watchdog", silent_ms=51.5, wall_ns=9),
    evt.Recorded(3, path="/tmp/x", counts="{}"),
    evt.Abort(3, reason="tracking", source="pd_controller", homing=False),
    evt.Abort(3, reason="manager's"),
    evt.Shutdown(3),
]


class _Msg:
    def __init__(self, data: str) -> None:
        self.data = data


@pytest.mark.parametrize("ev", EVENTS, ids=lambda e: e.KIND)
def test_round_trip(ev: evt.Event) -> None:
    wire = json.dumps(ev.to_dict())
    assert evt.parse_event(_Msg(wire)) == ev


def test_the_wire_is_the_old_json() -> None:
    assert evt.End(1, status="learning", resend=True).to_dict() == \
        {"event": "end", "trial": 1, "status": "learning", "resend": True}
    assert evt.PlantDone(2, status="done", stats={"jitter_p99_ms": 0.3}).to_dict() == \
        {"event": "plant_done", "trial": 2, "status": "done", "jitter_p99_ms": 0.3}
    assert evt.Shutdown(4).to_dict() == {"event": "shutdown", "trial": 4}


def test_to_msg_is_a_string_message() -> None:
    msg = evt.to_msg(evt.Ready(0, node="n"))
    assert type(msg).__name__ == "String" and evt.parse_event(msg) == evt.Ready(0, node="n")


@pytest.mark.parametrize("ev", EVENTS, ids=lambda e: e.KIND)
def test_the_core_encodes_what_transport_carries(ev: evt.Event) -> None:
    assert events.decode(events.encode(ev)) == ev
    assert evt.to_msg(ev).data == events.encode(ev)
    assert evt.Prepare is events.Prepare  # one vocabulary: transport re-exports the core's


@pytest.mark.parametrize("data", ["", "[1, 2]", "{}", '{"event": "nonsense"}', "not json",
                                  '{"event": "start", "start_ns": "soon"}',
                                  '{"event": "prepare", "n_samples": 2.5}',
                                  '{"event": "ready", "trial": true}'])
def test_what_is_no_event_is_invalid(data: str) -> None:
    assert isinstance(evt.parse_event(_Msg(data)), evt.Invalid)


def test_missing_fields_take_their_defaults_and_unknown_ones_are_ignored() -> None:
    ev = evt.parse_event(_Msg('{"event": "start", "start_ns": 7, "extra": 1}'))
    assert ev == evt.Start(-1, start_ns=7)
    assert evt.Start(0, start_ns=100, n_samples=3, period_ns=10).window == (100, 121)


def test_the_design_doc_lists_the_core_kinds() -> None:
    """The event kinds are defined once (core/protocol/events.py); the doc names them all."""
    import re

    from conftest import ROOT

    text = (ROOT / "docs" / "design.md").read_text()
    listed = text[text.index("The kinds: "):].split(".\n")[0]
    assert set(re.findall(r"`(\w+)`", listed)) == set(events._KINDS)
