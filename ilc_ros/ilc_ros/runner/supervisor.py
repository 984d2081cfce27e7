"""Start, watch and stop the node processes of one graph run.

Each node runs as its own process (``ros2 run ilc_ros <exe>`` where a ``ros2`` command
exists, else the installed entry point) or all of them in one (``--processes
composed``), on a private ROS graph. The supervisor prints a line per finished trial and
stops every process it started, once, on completion, Ctrl-C or any node's crash.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from ilc_ros.core.config import Config
from ilc_ros.host.realtime import NODE_RTTIME_US, MachineLimits
from ilc_ros.live.progress import live_params, wants_live_node, with_trial_line
from ilc_ros.runner import registry
from ilc_ros.runner.bags import finalize_bags, set_aside_unfinished_bags, summary_finished
from ilc_ros.runner.domain import GraphError, cleanup_shm, graph_env, private_domain
from ilc_ros.runner.options import Options
from ilc_ros.runner.params import write_params
from ilc_ros.runner.progress import TrialPrinter

__all__ = ["run_graph", "Supervisor", "NodeProcess", "executable", "COMPOSED",
           "MANAGER_GRACE"]

#: The process name of the one-process layout (it holds the manager).
COMPOSED = "composed"
#: How long the manager may take to abort the trial after another node died [s].
MANAGER_GRACE = 5.0


def executable(name: str) -> list[str]:
    """The command that starts the installed node executable ``name``."""
    ros2 = shutil.which("ros2")
    if ros2:
        return [ros2, "run", registry.PACKAGE, name]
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


class NodeProcess:
    """One started process, its log file and its name."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log: Path) -> None:
        self.name = name
        self.log = log
        self.fh: IO[bytes] = open(log, "wb")
        self.p = subprocess.Popen(cmd, env=env, stdout=self.fh, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, start_new_session=True,
                                  preexec_fn=_die_with_parent)

    def tail(self, n: int = 15) -> str:
        """The last ``n`` lines of its log, indented."""
        try:
            lines = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + ln for ln in lines[-n:])

    def signal(self, sig: int) -> None:
        """Send ``sig`` to its process group if it still runs."""
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                pass


class Supervisor:
    """The processes of one run, by name; :meth:`stop` ends them all, once."""

    def __init__(self, env: dict[str, str], logs: Path, rt_priority: int = 0) -> None:
        self.env = env
        self.rt_priority = rt_priority
        self.logs = logs
        self.procs: dict[str, NodeProcess] = {}
        self.manager_name = registry.MANAGER
        self._stopped = False

    def start(self, name: str, cmd: list[str]) -> NodeProcess:
        """Start ``cmd`` as the process ``name`` (log ``logs/<name>.log``)."""
        if name in self.procs:
            raise GraphError(f"process {name} started twice")
        env = self.env
        if self.rt_priority > 0 and (name == COMPOSED or registry.node(name).realtime):
            env = {**env, "ILC_RT_PRIORITY": str(self.rt_priority)}
        pr = NodeProcess(name, cmd, env, self.logs / f"{name}.log")
        self.procs[name] = pr
        return pr

    def start_separate(self, mode: str, record: bool, ros_args: list[str],
                       live: list[str] | None = None) -> None:
        """One process per node of ``mode``, in the registry's start order (``live``:
        the live view's parameters, None: no live view)."""
        self.manager_name = registry.manager(mode)
        for spec in registry.separate_nodes(mode, record, live is not None):
            extra = (live or []) if spec.live_only else []
            self.start(spec.executable, [*executable(spec.executable), *ros_args, *extra])

    def start_composed(self, mode: str, record: bool, ros_args: list[str],
                       live: list[str] | None = None) -> None:
        """Every node of ``mode`` in one process, which then counts as the manager."""
        cmd = [sys.executable, "-m", "ilc_ros.runner.composed",
               *(["--hardware"] if mode == "hardware" else []),
               *(["--trajectory"] if mode == registry.TRAJECTORY else []),
               *(["--record"] if record else []), *(["--live"] if live is not None else []),
               *ros_args, *(live or [])]
        self.start(COMPOSED, cmd)
        self.manager_name = COMPOSED

    def stop(self, grace: float) -> None:
        """Stop every process: wait ``grace`` s, then SIGINT, SIGTERM, SIGKILL, 3 s apart.

        Only the first call acts: a Ctrl-C during a run and the run's own clean-up end up
        here both.
        """
        if self._stopped:
            return
        self._stopped = True
        procs = list(self.procs.values())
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

    def watch(self, printer: Callable[[], None], finished: Callable[[], bool]) -> int:
        """Wait until the manager exits or a node fails; 0 on success, 1 on a failure.

        ``finished()`` tells whether summary.json says the experiment finished (a node
        that exits 0 after that is no failure).
        """
        manager = self.procs[self.manager_name]
        while True:
            printer()
            # The manager first: when it fails, the others' exits are its consequence.
            for pr in [manager, *(p for p in self.procs.values() if p is not manager)]:
                rc = pr.p.poll()
                if rc is None or (pr is not manager and rc == 0 and finished()):
                    continue
                if pr is manager and rc == 0:
                    printer()
                    return 0
                self._report(pr, rc)
                if pr is not manager:
                    # The manager aborts the running trial and writes it down (the mixer's
                    # watchdog tells it): let it, then stop the rest.
                    end = time.monotonic() + MANAGER_GRACE
                    while manager.p.poll() is None and time.monotonic() < end:
                        time.sleep(0.05)
                self.stop(2.0)
                printer()
                return 1
            time.sleep(0.1)

    @staticmethod
    def _report(pr: NodeProcess, rc: int) -> None:
        what = f"exited with code {rc}" if rc >= 0 else \
            f"was killed by signal {-rc} ({signal.Signals(-rc).name})"
        if rc == -signal.SIGXCPU:
            what += ": it ran under SCHED_FIFO for seconds without blocking"
        if rc == 0:
            what = "exited before the experiment finished"
        print(f"node {pr.name} {what}; last log lines ({pr.log}):\n{pr.tail()}",
              file=sys.stderr, flush=True)


def _standby(cfg: Config, out: Path, env: dict[str, str]) -> subprocess.Popen[str]:
    """Hardware: :mod:`ilc_ros.runner.safe_stop`, standing by beside the graph."""
    cfg_file = out / "logs" / "safe_stop_config.json"
    cfg_file.write_text(json.dumps(cfg.to_dict()))
    proc = subprocess.Popen([sys.executable, "-m", "ilc_ros.runner.safe_stop", str(cfg_file)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert proc.stdout is not None
    proc.stdout.readline()  # "standing by" (or its end): ready before the graph starts
    return proc


def _final_command(standby: subprocess.Popen[str], logs: Path) -> None:
    """Hardware: when no log says the mixer sent the arm's last command (it was killed),
    have the standby send one at once; else let it go. Its word goes to stderr."""
    from ilc_ros.runner.safe_stop import FINAL_LINE

    sent = any(FINAL_LINE in log.read_text(errors="replace") for log in logs.glob("*.log"))
    standby.send_signal(signal.SIGTERM if sent else signal.SIGUSR1)
    try:
        said, _ = standby.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        standby.kill()
        said, _ = standby.communicate()
    for line in said.splitlines():
        if line.startswith("safe stop:") and "standing by" not in line:
            print(line, file=sys.stderr, flush=True)


def _recorder_available() -> bool:
    try:
        import ilc_ros.nodes.bag_recorder_node  # noqa: F401
    except ImportError:
        return False
    return True


def run_graph(cfg: Config, out: Path, opts: Options) -> int:
    """Run the experiment on the node graph; returns the runner's exit code.

    ``opts.mode`` is one of the graph modes (the caller has settled it).
    """
    mode = opts.mode or "lockstep"
    record = opts.record and _recorder_available()
    out = out.resolve()
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    params = out / "params.yaml"
    resume = opts.resume is not None
    if resume:
        set_aside_unfinished_bags(out)
    write_params(cfg, params, mode, out, wait_recorder=record, resume=resume)
    started = time.time()
    # No node sets use_sim_time: the controllers take time from the sample stamps and the
    # recorder from the /clock messages it records; a /clock subscription per node cost
    # 20 % of the composed lockstep rate (docs/design.md).
    ros_args = ["--ros-args", "--params-file", str(params)]
    with private_domain(opts.domain_id) as domain:
        env = graph_env(domain, opts.discovery_range)
        # Hardware gets real time's treatment: SCHED_FIFO where permitted, locked memory.
        rt_priority = opts.rt_priority if mode in ("realtime", "hardware") else 0
        if rt_priority > 0:
            limits = MachineLimits.read(opts.rt_priority)
            print(limits.describe(opts.rt_priority, NODE_RTTIME_US), flush=True)
            for warning in limits.warnings(opts.rt_priority):
                print(f"warning: {warning}", file=sys.stderr, flush=True)
        print(f"graph: ROS_DOMAIN_ID={domain}, discovery {opts.discovery_range}, "
              f"{opts.processes} processes, logs in {logs}", flush=True)
        sup = Supervisor(env, logs, rt_priority)
        grace = 5.0
        standby = _standby(cfg, out, env) if mode == "hardware" and \
            cfg.hardware.interface == "effort" else None
        try:
            # hardware.interface trajectory: the trajectory node (and recorder) instead of
            # the effort graph (docs/design.md)
            nodes = registry.node_mode(mode, cfg.hardware.interface)
            live = live_params(opts) if wants_live_node(opts) else None
            if opts.processes == "composed":
                sup.start_composed(nodes, record, ros_args, live)
            else:
                sup.start_separate(nodes, record, ros_args, live)
            printer = with_trial_line(TrialPrinter(out, opts.quiet), out, opts)
            return sup.watch(printer, lambda: summary_finished(out))
        except KeyboardInterrupt:
            print("interrupted: stopping every node", file=sys.stderr)
            grace = 2.0
            return 130
        finally:
            sup.stop(grace)
            if standby is not None:
                _final_command(standby, logs)
            cleanup_shm(started)
            if record:
                finalize_bags(out)
