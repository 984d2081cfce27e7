#!/usr/bin/env python3
"""Write throughput of TrialBagWriter on a 1 kHz, 4-joint trial's real messages.

    .venv/bin/python scripts/bench_writer.py [SECONDS]

Serializes one simulated trial (9 messages per sample, as the graph records them), then
times only the ``TrialBagWriter.write`` calls and ``close``; prints messages/s, MB/s and the
compression ratio.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import _bench
from _bench import Clocks
from ilc_ros.recording import TrialBagWriter
from ilc_ros.testing import synth  # the synthetic trial of the recording tests


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seconds", nargs="?", type=float, default=5.0, help="trial length [s]")
    seconds = ap.parse_args().seconds
    print(_bench.machine_line())
    tr = synth.make_trial(1, n_samples=round(seconds * 1000))
    msgs = synth.trial_messages(tr)
    raw = sum(len(m[1]) for m in msgs)
    with tempfile.TemporaryDirectory() as d:
        bag = Path(d) / "trial_0001"
        with Clocks() as opened:
            w = TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=1)
        with Clocks() as wrote:
            for topic, data, log_ns, pub_ns in msgs:
                w.write(topic, data, log_ns, pub_ns)
        with Clocks() as closed:
            w.close()
        size = w.mcap_path.stat().st_size
    n = len(msgs)
    write = wrote.wall
    print(f"{seconds:g} s trial: {n} messages, {raw / 1e6:.1f} MB serialized")
    print(f"open {1e3 * opened.wall:.1f} ms, write {write:.3f} s, close "
          f"{1e3 * closed.wall:.1f} ms")
    print(f"throughput {n / write:,.0f} messages/s ({raw / 1e6 / write:.1f} MB/s), "
          f"{n / (write + closed.wall):,.0f} messages/s including close")
    print(f"file {size / 1e6:.2f} MB, compression {raw / size:.1f}x; the graph needs about "
          f"{9 * 1000:,} messages/s at 1 kHz")


if __name__ == "__main__":
    main()
