#!/usr/bin/env python3
"""Benchmark of the node graph: lockstep real-time factors and real-time timing figures.

Prints, from one run on this machine:

* the offline real-time factor (simulated s per wall s) of the same configuration;
* the lockstep real-time factor of the full graph, ``composed`` and ``separate``,
  with and without recording (when the recorder is installed);
* real-time mode: the share of samples whose command arrived within one period (1 ms)
  of the state that caused it, and the p99 period jitter, for both layouts;
* the size of one trial's bag;
* what this machine allows a real-time loop at all: a bare 1 kHz loop that does nothing,
  for one trial's length (``--baseline``), with the same skip rule and jitter figure as
  the plant, for each ``--rt-priorities`` value; under SCHED_FIFO both sleeping as the
  plant does and polling (the control that shows the kernel's starvation guard). The
  bare loops and the graph run under the same load (``--hogs``, ``--fuzz``). A stall
  pattern at a fixed period is named as such;
* for the separate layout, its control: a bare three-process chain (plant -> pd -> mixer
  -> plant) with no work in it (``scripts/bench_hops.py``), the same middleware and waits.

The real-time figures count every sample of a trial: a sample the plant skipped (its
tick came more than a period late, after a stall) is a sample without its command in
time. The jitter is that of the periods between the samples published.

Usage: ``.venv/bin/python scripts/bench_graph.py [--duration 20] [--iterations 1]
[--realtime-iterations 3] [--skip-realtime] [--skip-separate] [--repeat 3]
[--rt-priorities 20,0] [--rt-no-record] [--hogs 2] [--fuzz 1000] [--live]``; ``--repeat 0``
skips the lockstep part; ``--live``: only the cost of the Foxglove view
(``scripts/bench_live.py``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _bench
from _bench import ROOT

#: The bare loop's work per tick [s] in the control beside the graph: about what the
#: composed graph's thread computes per sample here (the tick and the sample's chain).
BARE_WORK = 4e-4


#: The real-time floors, per layout (issue #10: default flags, recording on).
FLOORS = {
    "composed": {"on_time": 0.995, "jitter_p99_ms": 0.3, "stall_ms": 20.0, "rmse_dev": 0.15},
    "separate": {"on_time": 0.99, "jitter_p99_ms": 1e9, "stall_ms": 1e9, "rmse_dev": 0.15},
}


def longest(fig: dict) -> str:
    """``, longest 150`` (samples skipped at once) from a timing report's ``longest_stalls``."""
    stalls = fig.get("longest_stalls") or []
    return f", longest {stalls[0][1]}" if stalls else ""


def run(mode: str, out: Path, config: Path, duration: float, iterations: int,
        layout: str = "composed", record: bool = False, extra: list[str] | None = None) -> dict:
    """One runner invocation; returns its summary.json (exits on failure)."""
    args = ["--mode", mode, "--config", str(config), "--duration", str(duration),
            "--iterations", str(iterations), "--processes", layout, "--quiet", "--no-report"]
    if not record:
        args.append("--no-record")
    return _bench.run_runner([*args, *(extra or [])], out, cwd=ROOT)


def rtf(doc: dict, duration: float) -> float:
    """Simulated seconds per wall second over the trials (excludes start-up)."""
    walls = [t["wall_s"] for t in doc["trials"]]
    return duration * len(walls) / sum(walls)


def bag_size(run_dir: Path) -> float:
    """Mean size of a trial's bag directory [MB]."""
    bags = sorted((run_dir / "bags").glob("trial_*"))
    if not bags:
        return float("nan")
    return sum(sum(f.stat().st_size for f in b.iterdir()) for b in bags) / len(bags) / 1e6


def recorder_installed() -> bool:
    """Whether the recording node exists in this installation."""
    return (Path(sys.executable).parent / "bag_recorder_node").exists()


def baseline(duration: float, priority: int = 20, wait: str = "sleep",
             work: float = 0.0) -> dict:
    """A bare 1 kHz loop for ``duration`` [s] in this process: what the machine allows.

    ``wait="sleep"`` sleeps in the kernel to each tick as the plant's spin loop does
    (:func:`~ilc_ros.host.realtime.sleep_until`, then :class:`~ilc_ros.host.realtime.IdleGuard`);
    ``wait="poll"`` never sleeps (the control that shows the kernel's starvation guard:
    under SCHED_FIFO it loses about 50 ms a second while a normal task waits). A tick
    more than a period late skips the ticks it missed, and
    :class:`~ilc_ros.core.sim.timing.TickStats` scores it as it scores the plant, every tick
    counting as answered at once. ``priority`` 0 is normal scheduling. ``work`` [s]:
    computing after each tick, as the composed graph's one thread does (its tick and the
    sample's chain: about 0.4 ms here), so that the loop is as exposed as the graph to
    whatever takes a busy CPU away (a host's steal time).
    """
    from ilc_ros.core.sim.timing import TickStats
    from ilc_ros.host.realtime import IdleGuard, apply_priority, sleep_until

    sched = apply_priority(priority, 2 * round(duration * 1e6) + 10_000_000)
    period_ns, n = 1_000_000, round(duration * 1e3)
    period, stats, idle = period_ns * 1e-9, TickStats(period_ns, n), IdleGuard()
    due, i = time.perf_counter() + period, -1
    while i < n - 1:
        if wait == "sleep":
            sleep_until(due)
        else:
            while time.perf_counter() < due:
                pass
        now = time.perf_counter()
        if i >= 0:
            stats.tick(i * period_ns)
        missed = stats.catch_up(now - due, i)
        i += missed + 1
        stats.published(i * period_ns, now)
        if work > 0:
            end, x = now + work, 0.0
            while time.perf_counter() < end:
                x += 1.0  # arithmetic, like the chain's Python: no syscall, no sleep
        stats.answer(i * period_ns, time.perf_counter())
        due += (missed + 1) * period
        if wait == "sleep":
            idle.check()
    stats.tick(i * period_ns)
    return dict(stats.report(), sched=sched.split(",")[0],
                wait=wait if work <= 0 else f"{wait}+{work * 1e3:g}ms")


def wakeup(periods: int = 3000, priority: int = 20) -> list[str]:
    """How late each way of waiting wakes for a 1 kHz deadline, in this process.

    ``clock_nanosleep`` to the deadline (:func:`~ilc_ros.host.realtime.sleep_until`); the
    EventsExecutor's own timed wait; the spin loop's way (the executor's wait to
    :data:`~ilc_ros.nodes._common.WAKE_GUARD` before, then ``clock_nanosleep``); and the
    cost of one empty zero-timeout dispatch. ``priority`` 0 is normal scheduling.
    """
    import numpy as np
    import rclpy
    from ilc_ros.host.realtime import apply_priority, sleep_until
    from ilc_ros.nodes._common import WAKE_GUARD
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    sched = apply_priority(priority, 60_000_000).split(",")[0]
    rclpy.init()
    node = rclpy.create_node("bench_wakeup")
    ex = EventsExecutor()
    ex.add_node(node)

    def executor_wait(due: float) -> None:
        ex.spin_until_future_complete(Future(), timeout_sec=max(due - time.perf_counter(), 0))

    def spin_loop_wait(due: float) -> None:
        if (rem := due - time.perf_counter()) > WAKE_GUARD:
            ex.spin_until_future_complete(Future(), timeout_sec=rem - WAKE_GUARD)
        sleep_until(due)

    lines = []
    for name, wait in (("clock_nanosleep", sleep_until), ("executor timed wait", executor_wait),
                       ("executor, then clock_nanosleep", spin_loop_wait)):
        late = np.empty(periods)
        due = time.perf_counter() + 1e-3
        for k in range(periods):
            wait(due)
            late[k] = time.perf_counter() - due
            due += 1e-3
        us = late * 1e6
        p50, p99 = _bench.percentiles(us)
        lines.append(f"wake-up, {sched}, {name:<31}: late p50 {p50:6.1f} "
                     f"p99 {p99:6.1f} max {us.max():7.1f} us")
    cost = np.empty(periods)
    for k in range(periods):
        t0 = time.perf_counter()
        ex.spin_until_future_complete(Future(), timeout_sec=0.0)
        cost[k] = time.perf_counter() - t0
    p50, p99 = _bench.percentiles(cost * 1e6)
    lines.append(f"empty zero-timeout dispatch, {sched}: p50 {p50:.1f} p99 {p99:.1f} us")
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return lines


def pattern(fig: dict) -> str:
    """``; PERIODIC stalls every 1.00 s`` when a timing report names a stall period."""
    p = fig.get("stall_period_s")
    return (f"; PERIODIC stalls every {p:.2f} s (a kernel's throttling pattern, not noise)"
            if p else "")


def timing(fig: dict) -> str:
    """One line of a timing report's figures."""
    return (f"on time {100 * fig['on_time_fraction']:6.2f} %  jitter p99 "
            f"{fig['jitter_p99_ms']:.3f} ms (max {fig['jitter_max_ms']:.2f})  skipped "
            f"{fig['skipped_samples']} in {fig['stalls']} stalls{longest(fig)}{pattern(fig)}")


def longest_ms(fig: dict) -> float:
    """The longest stall of a timing report [ms] (1 kHz: one skipped sample is 1 ms)."""
    stalls = fig.get("longest_stalls") or []
    return float(stalls[0][1]) if stalls else 0.0


def main() -> int:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "paper.yaml")
    ap.add_argument("--duration", type=float, default=20.0, help="trial length [s]")
    ap.add_argument("--iterations", type=int, default=1, help="lockstep: trials 0..N")
    ap.add_argument("--realtime-iterations", type=int, default=3)
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--skip-separate", action="store_true")
    ap.add_argument("--repeat", type=int, default=3,
                    help="lockstep runs per layout and recording setting (medians printed)")
    ap.add_argument("--live", action="store_true",
                    help="only the cost of --live (scripts/bench_live.py): no view, no "
                         "client, one client, per layout; real time with one client")
    ap.add_argument("--baseline", action="store_true",
                    help="only the bare 1 kHz loop, one trial long (JSON on stdout)")
    ap.add_argument("--wakeup", action="store_true",
                    help="only the wake-up latencies of the ways to wait (3,000 periods)")
    ap.add_argument("--wait", choices=("sleep", "poll"), default="sleep",
                    help="--baseline: how the bare loop waits for its tick")
    ap.add_argument("--work", type=float, default=0.0,
                    help="--baseline: computing after each tick [s] (0: none)")
    ap.add_argument("--rt-priority", type=int, default=20,
                    help="--baseline: SCHED_FIFO priority (0: normal scheduling)")
    ap.add_argument("--rt-priorities", default="20,0",
                    help="real time: the --rt-priority values to compare, comma-separated")
    ap.add_argument("--rt-no-record", action="store_true",
                    help="real time without recording (default: recording on)")
    ap.add_argument("--hogs", type=int, default=0,
                    help="real time: CPU-bound normal processes beside the run (one per core: 2)")
    ap.add_argument("--fuzz", type=float, default=0.0,
                    help="real time: malformed messages/s on each of /joint_states and "
                         "/effort_controller/commands")
    a = ap.parse_args()
    if a.baseline:
        print(json.dumps(baseline(a.duration, a.rt_priority, a.wait, a.work)))
        return 0
    if a.wakeup:
        print("\n".join(wakeup(priority=a.rt_priority)))
        return 0
    d = a.duration
    tmp = Path(tempfile.mkdtemp(prefix="ilc_bench_"))
    print(f"bench_graph: {a.config.name}, {d:g} s trials, results under {tmp}", flush=True)
    print(_bench.machine_line(), flush=True)

    if a.live:
        from bench_live import live_part

        live_part(run, rtf, FLOORS["composed"], tmp, a.config, d, a.iterations, a.repeat,
                  ["composed"] + ([] if a.skip_separate else ["separate"]), not a.skip_realtime)
        return 0
    off = run("offline", tmp / "offline", a.config, d, a.iterations)
    print(f"offline                       RTF {rtf(off, d):6.2f}", flush=True)
    layouts = ["composed"] + ([] if a.skip_separate else ["separate"])
    records = [False] + ([True] if recorder_installed() else [])
    lock: dict[tuple[str, bool], list[float]] = {}
    for layout in layouts:
        # With and without recording in turn, --repeat times: this machine's speed drifts
        # by 10-20 % over minutes, more than the cost being measured.
        for rep in range(a.repeat):
            for rec in records:
                out = tmp / f"lockstep-{layout}-{'rec' if rec else 'norec'}-{rep}"
                doc = run("lockstep", out, a.config, d, a.iterations, layout, rec)
                got = lock.setdefault((layout, rec), [])
                got.append(rtf(doc, d))
                size = f"  bag {bag_size(out):.1f} MB/trial" if rec else ""
                print(f"lockstep {layout:<9} {'recording' if rec else 'no record':<10} "
                      f"RTF {got[-1]:6.2f}  ({got[-1] / rtf(off, d):.2f} of offline){size}",
                      flush=True)
    for layout in layouts:
        if (layout, True) in lock:
            with_rec = statistics.median(lock[(layout, True)])
            without = statistics.median(lock[(layout, False)])
            print(f"lockstep {layout:<9} median of {a.repeat}: RTF {without:.2f} without "
                  f"recording, {with_rec:.2f} with; recording costs "
                  f"{100 * (1 - with_rec / without):.1f} % of the lockstep RTF", flush=True)
    if not a.skip_realtime:
        realtime_part(a, tmp, layouts)
    return 0


def realtime_part(a: argparse.Namespace, tmp: Path, layouts: list[str]) -> None:
    """Bare loops and the graph in real time, under the same load, for each priority."""
    from ilc_ros.host.realtime import MachineLimits

    d = a.duration
    limits = MachineLimits.read()
    print(f"machine: {limits.guard()}; RLIMIT_RTTIME "
          f"{limits.rttime_us if limits.rttime_us is not None else 'unlimited'}; SCHED_FIFO "
          f"{'permitted' if limits.fifo_permitted else 'refused: ' + limits.fifo_error}; "
          f"{limits.cpus} CPUs; load: {a.hogs} CPU hogs, {a.fuzz:g} malformed msgs/s per "
          "topic", flush=True)
    lock_doc = run("lockstep", tmp / "rt-reference", a.config, d, a.realtime_iterations)
    ref = [t["rmse"] for t in lock_doc["trials"]]
    prios = [int(x) for x in a.rt_priorities.split(",") if x.strip()]
    with _bench.private_graph() as graph, _bench.Load(a.hogs, a.fuzz, graph.env):
        domain = graph.domain
        bare: dict[tuple[int, str], dict] = {}
        for prio in prios:
            for wait, work in ([("sleep", 0.0), ("poll", 0.0), ("sleep", BARE_WORK)]
                               if prio > 0 else [("sleep", 0.0), ("sleep", BARE_WORK)]):
                # in a child: its scheduling must not leak into this process
                res = subprocess.run(
                    [sys.executable, __file__, "--baseline", "--duration", str(d),
                     "--rt-priority", str(prio), "--wait", wait, "--work", str(work)],
                    capture_output=True, text=True, check=True)
                b = bare[(prio, wait if not work else "work")] = json.loads(res.stdout)
                print(f"bare 1 kHz loop {b['sched']:<17} {b['wait']:<5} {d:g} s: "
                      f"{timing(b)}", flush=True)
        if "separate" in layouts:  # the separate layout's own control
            for prio in prios:
                res = subprocess.run(
                    [sys.executable, str(ROOT / "scripts" / "bench_hops.py"), "--duration",
                     str(d), "--rt-priority", str(prio)], capture_output=True, text=True,
                    check=True, env=graph.env)
                h = json.loads(res.stdout.strip().splitlines()[-1])
                print(f"bare 3-process chain (plant -> pd -> mixer -> plant, no work) "
                      f"rt-priority {prio:<2} {d:g} s: on time {100 * h['on_time']:6.2f} %  "
                      f"latency p50 {h['latency_p50_ms']:.3f} p99 {h['latency_p99_ms']:.3f}"
                      " ms", flush=True)
        for prio in prios:
            for layout in layouts:
                realtime_layout(a, tmp, layout, prio, domain, ref,
                                bare[(prio, "sleep")])


def realtime_layout(a: argparse.Namespace, tmp: Path, layout: str, prio: int, domain: int,
                    ref: list, bare: dict) -> None:
    """One real-time run of ``layout`` under SCHED_FIFO ``prio``; prints every trial."""
    d = a.duration
    floor = FLOORS[layout]
    out = tmp / f"realtime-{layout}-p{prio}"
    doc = run("realtime", out, a.config, d, a.realtime_iterations, layout,
              not a.rt_no_record, ["--rt-priority", str(prio), "--domain-id", str(domain)])
    learned = 0  # updates so far: an aborted trial repeats the memory it played
    met = 0
    name = f"realtime {layout:<9} rt-priority {prio:<2}"
    for t in doc["trials"]:
        figures = (f"{name} trial {t['index']}: {timing(t)}  latency p50 "
                   f"{t['latency_p50_ms']:.3f} p99 {t['latency_p99_ms']:.3f} ms")
        if t["status"] == "aborted":
            print(f"{figures}  ABORTED after {t.get('samples')} samples: "
                  f"{t.get('abort_reason')}", flush=True)
            continue
        dev = max(abs(x - y) / y for x, y in zip(t["rmse"], ref[learned], strict=True))
        learned += 1
        # A stall over 20 ms counts against the graph unless the bare loop had one too.
        stall_ok = longest_ms(t) <= floor["stall_ms"] or longest_ms(bare) > floor["stall_ms"]
        met += (t["on_time_fraction"] >= floor["on_time"]
                and t["jitter_p99_ms"] <= floor["jitter_p99_ms"]
                and dev <= floor["rmse_dev"] and stall_ok)
        print(f"{figures}  RMSE vs lockstep trial {learned - 1} max {100 * dev:.1f} %",
              flush=True)
    print(f"{name} {met} of {len(doc['trials'])} trials meet every floor (on time >= "
          f"{100 * floor['on_time']:g} %, jitter p99 <= {floor['jitter_p99_ms']:g} ms, no "
          f"stall over {floor['stall_ms']:g} ms the bare loop did not have, RMSE within "
          f"{100 * floor['rmse_dev']:g} % of lockstep)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
