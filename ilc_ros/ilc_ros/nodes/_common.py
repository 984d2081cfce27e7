"""What every node shares: QoS, parameters from the config schema, spinning, ``main``.

Parameters are declared from :data:`ilc_ros.core.config.schema.SCHEMA` (name ``section.key``,
type, default and description from the one table) and the values are validated by the
same :func:`~ilc_ros.core.config.schema.validate_config` the offline runner uses.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal, overload

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.timer import Timer
from sensor_msgs.msg import JointState

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.config.schema import SCHEMA, validate_config
from ilc_ros.core.control.safety import StateGuard
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.model.robot import RobotModel
from ilc_ros.host.realtime import MIN_IDLE, NODE_RTTIME_US, IdleGuard, apply_priority, sleep_until
from ilc_ros.nodes import _local
from ilc_ros.transport import topics
from ilc_ros.transport.cdr import JointStateReader
from ilc_ros.transport.messages import raw_joint_state

__all__ = [
    "STATE_QOS", "LATCHED_QOS", "EVENT_QOS", "MODES", "IlcNode", "spin_nodes", "node_main",
    "untaken",
]

MODES = ("lockstep", "realtime", "hardware")

#: A paced loop (the real-time plant) leaves the executor's wait this long [s] before its
#: deadline and sleeps in the kernel to the deadline itself: the executor's timed wait
#: wakes 80 µs late (p50) and up to 0.3 ms (p99) here under SCHED_FIFO, clock_nanosleep
#: 40-50 µs (see spin_nodes).
WAKE_GUARD = 3e-4

#: ``ILC_TRACE_SLOW_MS=20``: log every callback that runs longer than that [ms], with its
#: name. In the composed layout every node shares one thread, so a slow callback of any
#: node delays the arm's command; this says which one (docs/benchmarks.md).
TRACE_SLOW = float(os.environ.get("ILC_TRACE_SLOW_MS", "0") or 0) * 1e-3

#: Samples, efforts, commands, clock: reliable (lockstep loses nothing), volatile, like
#: ros2_control's broadcasters and command subscribers (SystemDefaultsQoS). A reliable
#: KEEP_LAST writer drops what a slow reader has not acknowledged once its history is
#: full, so the depth is what lets the recorder lag: 2000 samples (2 s at 1 kHz; with
#: depth 100 a recorder stalled for a zstd chunk lost samples).
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Reference and feedforward: the last one is kept for late joiners.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Trial events: reliable, deep enough that a burst is not lost.
EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

_PTYPE = {"float": ParameterType.PARAMETER_DOUBLE, "int": ParameterType.PARAMETER_INTEGER,
          "str": ParameterType.PARAMETER_STRING, "bool": ParameterType.PARAMETER_BOOL,
          "vec": ParameterType.PARAMETER_DOUBLE_ARRAY,
          "vec3": ParameterType.PARAMETER_DOUBLE_ARRAY,
          "names": ParameterType.PARAMETER_STRING_ARRAY}


class IlcNode(Node):
    """Base of the ilc_ros nodes: config parameters, mode, and an exit code.

    Parameters
    ----------
    name : str
        Node name.


    Every key of every section is declared as a parameter, so that a node always holds
    the user's values: one that declared only some sections would read schema defaults
    for the rest without a word.
    """

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.exit_code: int | None = None
        self.mode = str(self.declare_parameter(
            "mode", "lockstep", ParameterDescriptor(
                description=f"run mode: one of {MODES}")).value)
        if self.mode not in MODES:
            raise IlcConfigError("mode", self.mode, f"expected one of {list(MODES)}")
        raw: dict[str, Any] = {}
        for sec in SCHEMA:
            raw[sec] = {}
            for key, spec in SCHEMA[sec].items():
                desc = ParameterDescriptor(description=spec.doc, type=_PTYPE[spec.kind])
                try:
                    value = self.declare_parameter(f"{sec}.{key}", spec.default, desc).value
                except InvalidParameterTypeException as exc:
                    given = self._parameter_overrides.get(f"{sec}.{key}")
                    raise IlcConfigError(
                        f"{sec}.{key}", given.value if given is not None else None,
                        f"wrong type: expected {spec.kind} like {spec.default!r} "
                        "(write 1000.0, not 1000, for a float)") from exc
                raw[sec][key] = list(value) if spec.kind in ("vec", "vec3", "names") else value
        if "seed" in raw:
            raw["seed"] = raw["seed"]["value"]
        self.cfg = validate_config(raw)
        self.joints: list[str] = list(self.cfg.robot.joints)
        self.rejected: dict[str, int] = {}
        self._reject_logged: dict[str, float] = {}
        #: this node's CDR reader (its name-block memory is the node's own)
        self.cdr = JointStateReader()

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any,
                         **kwargs: Any) -> Any:
        """rclpy's publisher; on a topic this process serves, one that also posts in process
        (:mod:`ilc_ros.nodes._local`)."""
        pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        bus = _local.BUS
        return _local.ServedPublisher(pub, bus, topic) if bus is not None and bus.carries(topic) \
            else pub

    def create_subscription(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                            qos_profile: Any, *, raw: bool = False, **kwargs: Any) -> Any:
        """rclpy's subscription; a ``raw`` one to a topic this process serves is fed in
        process instead (:mod:`ilc_ros.nodes._local`)."""
        bus = _local.BUS
        callback = self.traced(topic, callback)
        if bus is None or not raw or not bus.carries(topic):
            return super().create_subscription(msg_type, topic, callback, qos_profile,
                                               raw=raw, **kwargs)
        bus.subscribe(topic, callback)
        return _local.LocalSubscription(self, topic)

    def create_timer(self, period: float, callback: Callable[[], None],  # type: ignore[override]
                     *args: Any, **kwargs: Any) -> Timer:
        """rclpy's timer, its callback traced with :data:`TRACE_SLOW`."""
        return super().create_timer(period, self.traced(f"timer {period:g} s", callback),
                                    *args, **kwargs)

    def traced(self, what: str, callback: Callable[..., None]) -> Callable[..., None]:
        """``callback``, logging each call over :data:`TRACE_SLOW` (unchanged if unset)."""
        if TRACE_SLOW <= 0:
            return callback
        name = getattr(callback, "__qualname__", repr(callback))

        def timed(*args: Any) -> None:
            t0 = time.perf_counter()
            try:
                callback(*args)
            finally:
                if (dt := time.perf_counter() - t0) > TRACE_SLOW:
                    self.get_logger().warn(f"slow callback: {name} on {what}: "
                                           f"{1e3 * dt:.1f} ms")
        return timed

    def wake_spin(self) -> None:
        """End the executor's current wait: a callback gave this node a new deadline."""
        _WAKER.wake()

    def reject(self, what: str, exc: Exception) -> None:
        """Count a rejected input and log it, at most once a second per input.

        The throttle is ours: rclpy's ``throttle_duration_sec`` inspects the caller's
        frame on every call (about 0.2 ms, measured), which under a stream of bad
        messages starved the real-time loop.
        """
        self.rejected[what] = n = self.rejected.get(what, 0) + 1
        now = time.monotonic()
        if now - self._reject_logged.get(what, -1e9) >= 1.0:
            self._reject_logged[what] = now
            self.get_logger().warn(f"rejected {what}: {exc} ({n} so far)")

    def steady_timer(self, period: float, callback: Callable[[], None]) -> Timer:
        """A timer of ``period`` [s] on the steady clock: it runs in lockstep's sim time too."""
        return self.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def state_guard(self, model: RobotModel) -> StateGuard:
        """A :class:`~ilc_ros.core.control.safety.StateGuard` for ``model``'s limits."""
        return StateGuard(self.joints, model.lower, model.upper, 10.0 * model.velocity_limit)

    @overload
    def admit_state(self, guard: StateGuard, msg: JointState | bytes,
                    velocity: Literal[True] = True) -> tuple[int, FloatArray, FloatArray] | None:
        ...

    @overload
    def admit_state(self, guard: StateGuard, msg: JointState | bytes, velocity: bool
                    ) -> tuple[int, FloatArray, FloatArray | None] | None:
        ...

    def admit_state(self, guard: StateGuard, msg: JointState | bytes, velocity: bool = True
                    ) -> tuple[int, FloatArray, FloatArray | None] | None:
        """``(stamp [ns], q [rad], v [rad/s])`` of an admissible sample; else count it.

        ``msg`` is a JointState, or its CDR from a ``raw=True`` subscription; ``v`` is
        None only when ``velocity`` is False (see :meth:`StateGuard.take`).
        """
        try:
            sample = self.cdr.parse(msg) if isinstance(msg, bytes) else raw_joint_state(msg)
            ns, q, v = guard.take(sample, velocity=velocity)
        except IlcError as exc:
            self.reject(topics.JOINT_STATES, exc)
            return None
        return ns, q, v

    def next_deadline(self) -> float | None:
        """Wall time (``time.perf_counter``) of this node's next paced action, if any."""
        return None

    def on_deadline(self) -> None:
        """Run the paced action due at :meth:`next_deadline`."""

    def interrupted(self) -> bool:
        """The process was interrupted (Ctrl-C, SIGTERM): True if this node needs to spin on
        a moment before it finishes (it finishes itself then)."""
        return False

    def finish(self, code: int) -> None:
        """Ask the spin loop to stop with exit code ``code``."""
        if self.exit_code is None:
            self.exit_code = code


_WAKER = _local.Waker()


def untaken(data: bytes) -> None:
    """The callback of a tap's subscriptions, which are taken in bulk, never dispatched."""


#: Lockstep: messages delivered in process between two looks at DDS (about 50 samples):
#: a zero-timeout executor dispatch costs 40-100 µs here, most of it a kernel sleep.
BUS_BURST = 400


def spin_nodes(nodes: Sequence[IlcNode], handled: int = 0) -> int:
    """Spin ``nodes`` on one EventsExecutor until every node has finished.

    ``EventsExecutor.spin()`` is broken in this rclpy wheel (it busy-loops and dispatches
    nothing), so this loop calls ``spin_until_future_complete`` on a future that never
    completes, in slices of at most 0.1 s: every event is dispatched inside the C++ loop,
    which blocks in the kernel while there is none. With a paced node (the real-time
    plant) the slice ends :data:`WAKE_GUARD` before its next deadline; the loop then
    sleeps in the kernel until the deadline itself (:func:`~ilc_ros.host.realtime.sleep_until`),
    dispatches what arrived meanwhile, and runs the node's paced action. With a
    :class:`~ilc_ros.nodes._local.LocalBus` (the composed layout) the messages posted in
    process are delivered here, between the executor's waits: in lockstep in bursts of
    :data:`BUS_BURST`, in real time right after the paced action. It never polls
    or busy-waits: under SCHED_FIFO a loop that does not sleep loses 50 ms of every
    second to the kernel's starvation guard, and ``RLIMIT_RTTIME`` kills it after a few
    seconds (:mod:`ilc_ros.host.realtime`). :class:`~ilc_ros.host.realtime.IdleGuard` makes the
    thread block once per period even when it is late. A Ctrl-C or SIGTERM beyond the
    ``handled`` ones so far raises KeyboardInterrupt here, between callbacks.

    Returns
    -------
    int
        The largest exit code of the nodes.
    """
    ex = EventsExecutor()
    for n in nodes:
        ex.add_node(n)
    idle = IdleGuard()
    bus = _local.BUS
    if bus is not None:
        bus.notify = _WAKER.wake
    try:
        while rclpy.ok() and any(n.exit_code is None for n in nodes):
            if _SIGNALS[0] > handled:  # (the signals an earlier spin ended on are not)
                raise KeyboardInterrupt
            if bus is not None and bus.queue:
                # Lockstep's chain runs here sample after sample; in bursts, so that the
                # executor still sees DDS (events, timers, the recorder's taps).
                if bus.drain(BUS_BURST):
                    ex.spin_until_future_complete(Future(), timeout_sec=0.0)
                continue
            deadlines = [(d, n) for n in nodes if (d := n.next_deadline()) is not None]
            if not deadlines:
                # Dispatches every event for 0.1 s inside the C++ loop: no per-callback
                # Python loop overhead (measured ~20 % of a lockstep step); a post to the
                # bus, or a node's new deadline, ends the wait.
                ex.spin_until_future_complete(_WAKER.wait(), timeout_sec=0.1)
                continue
            due, node = min(deadlines, key=lambda x: x[0])
            rem = due - time.perf_counter()
            if rem > WAKE_GUARD:
                ex.spin_until_future_complete(_WAKER.wait(),
                                              timeout_sec=min(rem - WAKE_GUARD, 0.05))
                continue
            sleep_until(due)
            if bus is None:
                # What came in during the last stretch (a command for the sample about to
                # be integrated): dispatched now, without waiting (40-340 µs here). With
                # the bus the commands come through it, delivered already.
                ex.spin_until_future_complete(Future(), timeout_sec=0.0)
            node.on_deadline()
            if bus is not None:
                bus.drain()  # the sample's whole chain, at once: PD, mixer, the command
            idle.check()
    finally:
        for n in nodes:
            ex.remove_node(n)
        ex.shutdown()
    if idle.forced:
        rclpy.logging.get_logger("ilc_ros").info(
            f"real time: {idle.forced} periods ended without the loop blocking; it slept "
            f"{MIN_IDLE * 1e6:.0f} µs after each")
    return max((n.exit_code or 0) for n in nodes)


def realtime_priority() -> str:
    """Apply ``ILC_RT_PRIORITY`` (SCHED_FIFO priority, set by the runner in real time).

    Called before ``rclpy.init`` so the middleware's threads inherit the policy. Returns
    what happened, for the log; a refusal (no CAP_SYS_NICE) leaves normal scheduling.
    ``RLIMIT_RTTIME`` turns a hung real-time node into SIGXCPU, which the runner names;
    a healthy node blocks every period (:func:`spin_nodes`).
    """
    return apply_priority(int(os.environ.get("ILC_RT_PRIORITY", "0") or 0), NODE_RTTIME_US)


def node_main(factory: Callable[[], IlcNode], args: list[str] | None = None) -> int:
    """The Jazzy ``main()`` idiom for one node; returns the process exit code."""
    return nodes_main([factory], args)


def nodes_main(factories: Sequence[Callable[[], IlcNode]], args: list[str] | None = None,
               banner: str = "") -> int:
    """The Jazzy ``main()`` idiom for nodes sharing one process and one executor.

    A bad parameter (:class:`IlcConfigError`) is logged as one line naming it, and the
    process exits with 2.
    """
    sched = realtime_priority()
    # Our own signal handling, not rclpy's: its handler shuts the context down at once, and
    # the effort mixer must still publish the arm's last command while it is destroyed.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    if banner:
        rclpy.logging.get_logger("ilc_ros").info(f"{banner}, {sched}")
    nodes: list[IlcNode] = []
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
        _local.bridge(nodes[0], {topics.JOINT_STATES: JointState}, STATE_QOS)
        code = spin_nodes(nodes)
    except IlcConfigError as exc:
        rclpy.logging.get_logger("ilc_ros").fatal(f"bad parameter {exc}")
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
        # A node that must bring something to rest first (the effort mixer braking the
        # arm) spins on, alone, for the moment that takes; a second Ctrl-C ends it.
        busy = [n for n in nodes if n.interrupted()]
        if busy:
            for n in nodes:
                if n not in busy:
                    n.finish(0)
            with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
                spin_nodes(nodes, handled=_SIGNALS[0])
    finally:
        for node in nodes:
            if node.rejected:
                node.get_logger().warn(f"rejected inputs in all: {node.rejected}")
            node.destroy_node()
        rclpy.try_shutdown()
    return code


#: Ctrl-C and SIGTERM received so far: counted by the handler, acted on by the spin loop.
_SIGNALS = [0]


def _interrupt(signum: int, frame: object) -> None:
    """SIGINT and SIGTERM end the nodes through their ``finally``: counted here and raised
    as KeyboardInterrupt by :func:`spin_nodes` between callbacks, never inside one (raised
    where it struck, it cut the recorder's drain in half and logged a FATAL line)."""
    _SIGNALS[0] += 1
    _WAKER.wake()


def run(factory: Callable[[], IlcNode]) -> None:
    """``sys.exit(node_main(factory))``: what each node file's ``main`` does."""
    sys.exit(node_main(factory))
