#!/usr/bin/env python3
"""Write throughput of TrialBagWriter on a 1 kHz, 4-joint trial's real messages.

    .venv/bin/python scripts/bench_writer.py [SECONDS]

Serializes one simulated trial (9 messages per sample, as the graph records them), then
times only the ``TrialBagWriter.write`` calls and ``close``; prints messages/s, MB/s and the
compression ratio.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

# The synthetic trial of the recording tests.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test" / "recording"))

import synth
from ilc_ros.recording import TrialBagWriter


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    tr = synth.make_trial(1, n_samples=round(seconds * 1000))
    msgs = synth.trial_messages(tr)
    raw = sum(len(m[1]) for m in msgs)
    with tempfile.TemporaryDirectory() as d:
        bag = Path(d) / "trial_0001"
        t0 = time.perf_counter()
        w = TrialBagWriter(bag, synth.TOPICS, synth.CONFIG_YAML, synth.LATCHED, trial=1)
        t1 = time.perf_counter()
        for topic, data, log_ns, pub_ns in msgs:
            w.write(topic, data, log_ns, pub_ns)
        t2 = time.perf_counter()
        w.close()
        t3 = time.perf_counter()
        size = w.mcap_path.stat().st_size
    n = len(msgs)
    print(f"{seconds:g} s trial: {n} messages, {raw / 1e6:.1f} MB serialized")
    print(f"open {1e3 * (t1 - t0):.1f} ms, write {t2 - t1:.3f} s, close {1e3 * (t3 - t2):.1f} ms")
    print(f"throughput {n / (t2 - t1):,.0f} messages/s ({raw / 1e6 / (t2 - t1):.1f} MB/s), "
          f"{n / (t3 - t1):,.0f} messages/s including close")
    print(f"file {size / 1e6:.2f} MB, compression {raw / size:.1f}x; the graph needs about "
          f"{9 * 1000:,} messages/s at 1 kHz")


if __name__ == "__main__":
    main()
