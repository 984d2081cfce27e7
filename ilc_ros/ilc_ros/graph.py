"""Start, watch and stop the node graph for the graph modes of ``run_experiment.py``.

The runner writes one ROS parameter file from the resolved configuration, starts each
node as its own process (``ros2 run ilc_ros <exe>`` where a ``ros2`` command exists,
else the installed entry point) or all of them in one (``--processes composed``), keeps
them on a private ROS graph, prints a line per finished trial and stops every process
it started on completion, Ctrl-C or any node's crash.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import yaml

from ilc_ros.core.config import SCHEMA
from ilc_ros.core.errors import IlcError
from ilc_ros.live.progress import TrialLine, live_params, progress_wanted, wants_live_node

__all__ = [
    "run_graph", "write_params", "private_domain", "cleanup_shm", "finalize_bags", "GraphError",
]

NODES = ["id_controller_node", "pd_controller_node", "ilc_controller_node",
         "effort_mixer_node", "sim_plant_node", "iteration_manager_node"]
LOCK_DIR = Path("/tmp/ilc_ros_domains")


class GraphError(IlcError):
    """A node process failed."""


def write_params(cfg: dict[str, Any], path: Path, mode: str, out_dir: Path,
                 wait_recorder: bool, resume: bool = False) -> None:
    """Write ``cfg`` as a ``/**: ros__parameters`` file every node reads.

    Floats are written as floats even when integral: a parameter's YAML type must match
    its declared type (``1000`` fails against a declared ``1000.0``).
    """
    params: dict[str, Any] = {"mode": mode, "manager.out_dir": str(out_dir.resolve()),
                              "manager.wait_recorder": wait_recorder, "manager.resume": resume}
    base = Path(cfg["config_dir"])
    for sec, keys in SCHEMA.items():
        for key, spec in keys.items():
            value = cfg[sec][key] if sec != "seed" else cfg["seed"]["value"]
            if spec.kind == "float":
                value = float(value)
            elif spec.kind in ("vec", "vec3"):
                value = [float(x) for x in value]
            elif sec == "robot" and key == "urdf" and not value.startswith("package://"):
                value = str((base / value).resolve())
            elif sec == "trajectory" and key == "file" and value:
                value = str((base / value).resolve())
            params[f"{sec}.{key}"] = value
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))


def _domain_busy(d: int) -> bool:
    """Whether a Fast DDS participant on this machine uses domain ``d``.

    Every participant of domain d opens shared-memory ports 7400 + 250 d + (0..249)
    (RTPS port mapping); a live one has a ``fastrtps_port<port>`` file in /dev/shm.
    """
    base = 7400 + 250 * d
    shm = Path("/dev/shm")
    if not shm.is_dir():
        return False
    for f in shm.glob("fastrtps_port*"):
        digits = f.name[len("fastrtps_port"):].split("_")[0]
        if digits.isdigit() and base <= int(digits) < base + 250:
            return True
    return False


@contextmanager
def private_domain(requested: int | None) -> Iterator[int]:
    """A ROS_DOMAIN_ID no other ilc_ros run on this machine holds, locked for the run."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    candidates = [requested] if requested is not None else random.sample(range(1, 101), 100)
    for d in candidates:
        fh = open(LOCK_DIR / f"{d}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            if requested is not None:
                # The user named this domain (a real robot's, or one a test shares with a
                # stand-in arm): their choice stands, but say that it is shared.
                print(f"warning: ROS_DOMAIN_ID {d} is also in use by another ilc_ros run "
                      "on this machine", file=sys.stderr)
            else:
                fh.close()
                continue
        if requested is None and _domain_busy(d):
            fh.close()
            continue
        try:
            yield d
        finally:
            fh.close()
        return
    raise GraphError("no free ROS_DOMAIN_ID in 1..100")


def cleanup_shm(since: float) -> int:
    """Remove Fast DDS files in /dev/shm made after ``since`` that no live process maps.

    Fast DDS removes its files on a clean exit but not when a process is killed.
    Returns how many were removed.
    """
    shm = Path("/dev/shm")
    if not shm.is_dir():
        return 0
    used: set[str] = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            used.update(line.split()[-1] for line in (proc / "maps").read_text().splitlines()
                        if "/dev/shm/" in line)
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("/dev/shm/"):
                    used.add(target)
        except OSError:
            continue
    removed = 0
    for f in shm.iterdir():
        if "fastrtps" not in f.name and "fastdds" not in f.name:
            continue
        try:
            if f.stat().st_mtime >= since - 1 and str(f) not in used:
                f.unlink()
                removed += 1
        except OSError:
            continue
    return removed


def _exe(name: str) -> list[str]:
    ros2 = shutil.which("ros2")
    if ros2:
        return [ros2, "run", "ilc_ros", name]
    local = Path(sys.executable).parent / name
    if local.exists():
        return [str(local)]
    found = shutil.which(name)
    if found:
        return [found]
    raise GraphError(f"executable {name} not found: is ilc_ros installed (scripts/setup.sh)?")


def _die_with_parent() -> None:
    """In the child: get SIGTERM if the runner dies, so a killed runner orphans nothing."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class _Proc:
    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log: Path) -> None:
        self.name = name
        self.log = log
        self.fh: IO[bytes] = open(log, "wb")
        self.p = subprocess.Popen(cmd, env=env, stdout=self.fh, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, start_new_session=True,
                                  preexec_fn=_die_with_parent)

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + ln for ln in lines[-n:])

    def signal(self, sig: int) -> None:
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                pass


def _stop_all(procs: list[_Proc], grace: float) -> None:
    deadline = time.monotonic() + grace
    for sig in (None, signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if sig is not None:
            for pr in procs:
                pr.signal(sig)
        while time.monotonic() < deadline and any(pr.p.poll() is None for pr in procs):
            time.sleep(0.05)
        deadline = time.monotonic() + 3.0
        if all(pr.p.poll() is not None for pr in procs):
            break
    for pr in procs:
        pr.p.wait()
        pr.fh.close()


def _env(domain: int, discovery: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery.upper()
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def _print_progress(out: Path, shown: int, quiet: bool) -> int:
    try:
        doc = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return shown
    from ilc_ros.cli import progress_line

    trials = doc.get("trials", [])
    n = doc.get("iterations", len(trials) - 1)
    for t in trials[shown:]:
        if not quiet:
            extra = ""
            if "on_time_fraction" in t:
                extra = (f"  on-time {100 * t['on_time_fraction']:.2f} %  jitter p99 "
                         f"{t['jitter_p99_ms']:.3f} ms")
            print(progress_line(t["index"], n, t["rmse"], t.get("wall_s", 0.0), t["status"])
                  + extra, flush=True)
    return len(trials)


def run_graph(cfg: dict[str, Any], out: Path, args: argparse.Namespace) -> int:
    """Run the experiment on the node graph; returns the runner's exit code."""
    mode = args.mode
    record = not getattr(args, "no_record", True) and _recorder_available()
    out = out.resolve()
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    params = out / "params.yaml"
    resume = bool(getattr(args, "resume", None))
    if resume:
        _set_aside_unfinished_bags(out)
    write_params(cfg, params, mode, out, wait_recorder=record, resume=resume)
    started = time.time()
    # No node sets use_sim_time: the controllers take time from the sample stamps and the
    # recorder from the /clock messages it records; a /clock subscription per node cost
    # 20 % of the composed lockstep rate (measured). See README.
    ros_args = ["--ros-args", "--params-file", str(params)]
    with private_domain(args.domain_id) as domain:
        env = _env(domain, args.discovery_range)
        if mode == "realtime" and getattr(args, "rt_priority", 0) > 0:
            env["ILC_RT_PRIORITY"] = str(args.rt_priority)
        print(f"graph: ROS_DOMAIN_ID={domain}, discovery {args.discovery_range}, "
              f"{args.processes} processes, logs in {logs}", flush=True)
        procs: list[_Proc] = []
        names = [n for n in NODES if not (mode == "hardware" and n == "sim_plant_node")]
        try:
            if record and args.processes != "composed":
                procs.append(_Proc("bag_recorder_node", [*_exe("bag_recorder_node"),
                                                         *ros_args], env,
                                   logs / "bag_recorder_node.log"))
            live = wants_live_node(args)
            if live and args.processes != "composed":
                procs.append(_Proc("live_view_node", [*_exe("live_view_node"), *ros_args,
                                                      *live_params(args)], env,
                                   logs / "live_view_node.log"))
            if args.processes == "composed":
                cmd = [sys.executable, "-m", "ilc_ros.composed",
                       *(["--hardware"] if mode == "hardware" else []),
                       *(["--record"] if record else []), *(["--live"] if live else []),
                       *ros_args, *(live_params(args) if live else [])]
                procs.append(_Proc("composed", cmd, env, logs / "composed.log"))
            else:
                for n in names:
                    procs.append(_Proc(n, [*_exe(n), *ros_args], env, logs / f"{n}.log"))
            line = TrialLine(out) if progress_wanted(args) else None
            return _watch(procs, out, args.quiet, line)
        except KeyboardInterrupt:
            print("interrupted: stopping every node", file=sys.stderr)
            _stop_all(procs, 2.0)
            return 130
        finally:
            _stop_all(procs, 5.0)
            cleanup_shm(started)
            if record:
                finalize_bags(out)


def finalize_bags(out: Path) -> dict[str, str]:
    """After the graph stopped: recover interrupted bags and list every bag's state.

    A bag whose recorder was killed has no metadata.yaml and an unterminated MCAP file;
    it is rewritten from its complete chunks and marked INCOMPLETE. The state of every
    bag goes to ``summary.json`` as ``bags: {trial_XXXX: complete|incomplete|...}``.
    """
    from ilc_ros.recording import bag_status, recover_bag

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
    from ilc_ros.summary import atomic_write_bytes

    atomic_write_bytes(path, json.dumps(doc, indent=2).encode() + b"\n")
    return states


def _set_aside_unfinished_bags(out: Path) -> None:
    """Resume: the bags of trials that will run again are renamed, not overwritten."""
    from ilc_ros.summary import resume_point

    k, _ = resume_point(out)
    for bag in sorted((out / "bags").glob("trial_*")):
        if bag.name[6:].isdigit() and int(bag.name[6:]) >= k:
            n = 1
            while (aside := bag.with_name(f"{bag.name}.interrupted-{n}")).exists():
                n += 1
            bag.rename(aside)
            print(f"resume: {bag.name} set aside as {aside.name}", file=sys.stderr)


def _recorder_available() -> bool:
    try:
        import ilc_ros.nodes.bag_recorder_node  # noqa: F401
    except ImportError:
        return False
    return True


def _finished(out: Path) -> bool:
    try:
        return bool(json.loads((out / "summary.json").read_text()).get("finished"))
    except (OSError, ValueError):
        return False


#: How long the manager may take to abort the trial after another node died [s].
MANAGER_GRACE = 5.0


def _watch(procs: list[_Proc], out: Path, quiet: bool, line: TrialLine | None = None) -> int:
    manager = procs[-1]
    shown = 0
    while True:
        if line is not None:
            line.clear()  # then redrawn below the trial lines printed now
        shown = _print_progress(out, shown, quiet)
        if line is not None and all(pr.p.poll() is None for pr in procs):
            line.show()
        # The manager first: when it fails, the others' exits are its consequence.
        for pr in [manager, *(p for p in procs if p is not manager)]:
            rc = pr.p.poll()
            if rc is None or (pr is not manager and rc == 0 and _finished(out)):
                continue
            if line is not None:
                line.clear()
            if pr is manager and rc == 0:
                _stop_all([p for p in procs if p is not manager], 5.0)
                _print_progress(out, shown, quiet)
                return 0
            what = f"exited with code {rc}" if rc >= 0 else \
                f"was killed by signal {-rc} ({signal.Signals(-rc).name})"
            if rc == -signal.SIGXCPU:
                what += ": it ran under SCHED_FIFO for seconds without blocking"
            if rc == 0:
                what = "exited before the experiment finished"
            print(f"node {pr.name} {what}; last log lines ({pr.log}):\n{pr.tail()}",
                  file=sys.stderr, flush=True)
            if pr is not manager:
                # The manager aborts the running trial and writes it down (the mixer's
                # watchdog tells it): let it, then stop the rest.
                end = time.monotonic() + MANAGER_GRACE
                while manager.p.poll() is None and time.monotonic() < end:
                    time.sleep(0.05)
            _stop_all(procs, 2.0)
            _print_progress(out, shown, quiet)
            return 1
        time.sleep(0.1)
