"""The rclpy side every verb shares: one context + node, a stop flag, spin helpers, QoS.

Signals: rclpy's own handlers are turned off and SIGINT/SIGTERM only set a flag that the
spin loops check every 100 ms, so a verb is never interrupted half way through writing
a bag or printing a message; a second signal raises KeyboardInterrupt to force the exit.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSPresetProfiles,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions

from ros2_lite.errors import CliError

PROGRAM = 'ros2'  # argv[0] handed to rcl
SPIN_STEP = 0.1  # seconds; bounds the reaction time to Ctrl-C
# Minimum discovery wait of listings and `node info` (real tool: --spin-time). Without a
# daemon every query starts from an empty graph and peers (then their node names, then their
# endpoints) arrive one by one, slowly on a loaded machine.
DEFAULT_SPIN_TIME = 1.5
# Fast DDS sometimes needs up to one participant re-announcement (every 3 s) to see a peer,
# later on a loaded machine (a `node list -c` beside four other listings under CPU load once
# saw no peer in 3 s), so an empty graph is given until this long before it is believed.
EMPTY_GRAPH_PATIENCE = 5.0
# A listing is taken once the set of (nodes, each node's endpoints) has not changed for this
# long after the minimum spin time, so it is not cut off after the first peers. A starved
# peer answers our discovery late: with 1 s, a listing beside four others under full CPU
# load once missed a whole process of three nodes.
GRAPH_QUIET = 2.0
# A name asked for that is still missing after the other peers' graph stayed unchanged this
# long is taken as absent (longer than GRAPH_QUIET: a miss costs an error, not a short list).
MISSING_QUIET = 2.5
# Extra time a changing graph may take beyond max(spin time, EMPTY_GRAPH_PATIENCE): every
# wait ends by then, stable or not.
GRAPH_EXTRA = 5.0

GraphSignature = tuple[tuple[Any, ...], ...]


class Session:
    """A private rclpy context, one node and an executor for the lifetime of one verb.

    The context is private so a script that already runs rclpy can use the library
    functions too. handle_signals=True (the CLI) routes SIGINT/SIGTERM to stop_requested;
    library callers keep their own signal handling and get KeyboardInterrupt as usual.
    """

    def __init__(self, node_name: str | None = None, hidden: bool = True,
                 enable_rosout: bool = False, handle_signals: bool = True,
                 domain_id: int | None = None) -> None:
        self.stop_requested = False
        self._signals = 0
        self.context = Context()
        # Explicit args: rcl would otherwise read sys.argv and take any 'a:=b' of the
        # command line (a `bag play --remap` rule, a YAML value) as a global remap rule.
        args = [PROGRAM]
        if handle_signals:
            rclpy.init(args=args, context=self.context, domain_id=domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, self._on_signal)
        else:
            self.context.init(args, domain_id=domain_id)
        name = node_name or f'_ros2cli_{os.getpid()}'
        overrides = [] if not hidden else [
            Parameter('start_type_description_service', value=False)]
        self.node: Node = rclpy.create_node(
            name, context=self.context, enable_rosout=enable_rosout,
            start_parameter_services=not hidden, parameter_overrides=overrides,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_signal(self, _signum: int, _frame: object) -> None:
        self._signals += 1
        self.stop_requested = True
        if self._signals > 1:
            raise KeyboardInterrupt

    def spin_once(self, timeout: float = SPIN_STEP) -> None:
        """Run ready callbacks, waiting at most timeout seconds."""
        self.executor.spin_once(timeout_sec=max(0.0, min(timeout, SPIN_STEP)))

    def spin_for(self, seconds: float) -> None:
        """Spin (for discovery or callbacks) until seconds pass or a stop is requested."""
        end = time.monotonic() + seconds
        while not self.stop_requested:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.spin_once(left)

    def spin_until(self, done: Callable[[], bool], timeout: float | None = None) -> bool:
        """Spin until done() is true (True), timeout passes or a stop is requested (False)."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self.stop_requested:
            if done():
                return True
            if end is not None and time.monotonic() >= end:
                return False
            self.spin_once(SPIN_STEP if end is None else end - time.monotonic())
        return done()

    def graph_signature(self) -> GraphSignature:
        """Everything a listing shows as one value: nodes, topics and services with types,
        and per node its publishers, subscribers, servers and clients.

        The per-node part matters: a peer's node name arrives before its endpoints, and a
        listing or `node info` taken in between is incomplete although names look stable.
        """
        node = self.node
        own = (node.get_name(), node.get_namespace())
        nodes = tuple(sorted(node.get_node_names_and_namespaces()))
        per_node = tuple((name, namespace, self._node_endpoints(name, namespace))
                         for name, namespace in nodes if (name, namespace) != own)
        return (
            nodes,
            tuple(sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types())),
            tuple(sorted((n, tuple(t)) for n, t in node.get_service_names_and_types())),
            per_node,
        )

    def _node_endpoints(self, name: str, namespace: str) -> tuple[Any, ...]:
        """Sorted endpoint names of one node; a node that vanished in between has none."""
        node = self.node
        result = []
        for query in (node.get_publisher_names_and_types_by_node,
                      node.get_subscriber_names_and_types_by_node,
                      node.get_service_names_and_types_by_node,
                      node.get_client_names_and_types_by_node):
            try:
                result.append(tuple(sorted(n for n, _ in query(name, namespace))))
            except Exception:  # noqa: BLE001 - NodeNameNonExistentError: left the graph
                result.append(('<gone>',))
        return tuple(result)

    def visible_names(self) -> set[str]:
        """Fully qualified node, topic and service names currently on the graph."""
        node = self.node
        names = {f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()}
        names.update(n for n, _ in node.get_topic_names_and_types())
        names.update(n for n, _ in node.get_service_names_and_types())
        return names

    def wait_for_graph(self, spin_time: float = DEFAULT_SPIN_TIME,
                       names: Iterable[str] = (), settle: float = 0.0,
                       deadline: float | None = None) -> bool:
        """Discovery wait of graph queries (no daemon keeps a warm graph for us).

        names given (nodes, topics or services, fully qualified): return as soon as all of
        them are visible and, with settle > 0, at least spin_time passed and the graph
        (every node's endpoints included) then stayed unchanged for settle seconds (a
        node's endpoints arrive after its name). Names are given up on once
        other nodes are visible and the graph stayed unchanged for MISSING_QUIET seconds
        (at least spin_time in all), or after deadline (default max(spin_time,
        EMPTY_GRAPH_PATIENCE)) seconds.
        No names: spin at least spin_time, then until other nodes are visible and the graph
        stayed unchanged for GRAPH_QUIET seconds; an empty graph is believed after
        EMPTY_GRAPH_PATIENCE. A graph that keeps changing gets GRAPH_EXTRA seconds more
        than the deadline. Returns whether the names (without names: other nodes) are seen.
        """
        wanted = set(names)
        start = time.monotonic()
        base = deadline if deadline is not None else max(spin_time, EMPTY_GRAPH_PATIENCE)
        hard_limit = start + base + GRAPH_EXTRA
        own = (self.node.get_name(), self.node.get_namespace())
        last: GraphSignature | None = None
        changed = start
        while not self.stop_requested:
            now = time.monotonic()
            signature = self.graph_signature()
            if signature != last:
                last, changed = signature, now
            quiet_for = now - changed
            if wanted:
                present = wanted <= self.visible_names()
                if present and quiet_for >= settle and (
                        settle <= 0 or now - start >= spin_time):
                    return True
                peers = any(n != own for n in signature[0])
                if not present and (now - start >= base or (
                        peers and quiet_for >= MISSING_QUIET and now - start >= spin_time)):
                    return False
            else:
                peers = any(n != own for n in signature[0])
                if now - start >= spin_time and (
                        (peers and quiet_for >= GRAPH_QUIET)
                        or (not peers and now - start >= base)):
                    return peers
            if now >= hard_limit:
                break
            self.spin_once(min(SPIN_STEP, hard_limit - now))
        if wanted:
            return wanted <= self.visible_names()
        return any(n != own for n in self.node.get_node_names_and_namespaces())

    def close(self) -> None:
        """Destroy the node and shut the context down (safe to call twice)."""
        try:
            self.executor.shutdown(timeout_sec=0.5)
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def expand_name(name: str) -> str:
    """Fully qualified name as it appears on the graph (relative names live under '/')."""
    name = name.strip()
    if not name:
        raise CliError('empty topic or service name')
    return name if name.startswith('/') else f'/{name}'


def is_hidden(name: str) -> bool:
    """Hidden names (a token starting with '_') are left out of lists, as in the real tool."""
    return any(token.startswith('_') for token in name.split('/') if token)


def topic_types(node: Node, topic: str) -> list[str]:
    """Types currently advertised for topic on the graph."""
    for name, types in node.get_topic_names_and_types():
        if name == topic:
            return list(types)
    return []


# ----------------------------------------------------------------------------- QoS

RELIABILITY_CHOICES = ('system_default', 'reliable', 'best_effort', 'best_available')
DURABILITY_CHOICES = ('system_default', 'transient_local', 'volatile', 'best_available')
HISTORY_CHOICES = ('system_default', 'keep_last', 'keep_all')
PROFILE_CHOICES = ('default', 'system_default', 'sensor_data', 'services_default',
                   'parameters', 'parameter_events', 'action_status_default', 'best_available')


def add_qos_arguments(parser: Any, default_profile: str) -> None:
    """--qos-profile/-depth/-history/-reliability/-durability like the real tool."""
    parser.add_argument('--qos-profile', choices=PROFILE_CHOICES, default=None,
                        help=f'QoS preset profile (default: {default_profile})')
    parser.add_argument('--qos-depth', type=int, default=None, help='queue size')
    parser.add_argument('--qos-history', choices=HISTORY_CHOICES, default=None)
    parser.add_argument('--qos-reliability', choices=RELIABILITY_CHOICES, default=None)
    parser.add_argument('--qos-durability', choices=DURABILITY_CHOICES, default=None)
    parser.set_defaults(qos_default_profile=default_profile)


def _preset(name: str) -> QoSProfile:
    base = QoSPresetProfiles.get_from_short_key(name)
    return QoSProfile(
        history=base.history, depth=base.depth, reliability=base.reliability,
        durability=base.durability,
    )


def qos_from_args(args: Any) -> tuple[QoSProfile, bool]:
    """Profile from the --qos-* options and whether the user set any policy explicitly."""
    profile = _preset(args.qos_profile or args.qos_default_profile)
    explicit = False
    if args.qos_depth is not None:
        if args.qos_depth < 0:
            raise CliError('--qos-depth must be >= 0')
        profile.depth = args.qos_depth
        explicit = True
    if args.qos_history is not None:
        profile.history = HistoryPolicy[args.qos_history.upper()]
        explicit = True
    if args.qos_reliability is not None:
        profile.reliability = ReliabilityPolicy[args.qos_reliability.upper()]
        explicit = True
    if args.qos_durability is not None:
        profile.durability = DurabilityPolicy[args.qos_durability.upper()]
        explicit = True
    return profile, explicit or args.qos_profile is not None


def adapt_to_publishers(node: Node, topic: str, profile: QoSProfile,
                        warn: Callable[[str], None] | None = None) -> QoSProfile:
    """Ask for what every publisher offers, like `ros2 topic echo` without QoS options.

    Reliable only if all publishers are reliable, transient-local only if all are
    (so late joiners still get latched messages); otherwise the weaker policy that
    matches everyone.
    """
    offers = [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
    if not offers:
        return profile
    reliable = sum(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = sum(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    if reliable == len(offers):
        profile.reliability = ReliabilityPolicy.RELIABLE
    else:
        if reliable and warn:
            warn('Some, but not all, publishers are offering RELIABLE reliability. '
                 'Falling back to BEST_EFFORT as it will connect to all publishers.')
        profile.reliability = ReliabilityPolicy.BEST_EFFORT
    if latched == len(offers):
        profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    else:
        if latched and warn:
            warn('Some, but not all, publishers are offering TRANSIENT_LOCAL durability. '
                 'Falling back to VOLATILE as it will connect to all publishers.')
        profile.durability = DurabilityPolicy.VOLATILE
    return profile
