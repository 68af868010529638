"""`ros2 topic list|echo|info|hz|pub`: thin rclpy wiring around convert/hz/session."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import qos_profile_sensor_data

from ros2_lite.convert import (
    DEFAULT_TRUNCATE_LENGTH,
    get_field,
    is_message,
    message_from_values,
    message_to_csv,
    message_to_yaml,
    parse_yaml_values,
    value_to_text,
)
from ros2_lite.errors import CliError
from ros2_lite.hz import HzWindow
from ros2_lite.session import (
    DEFAULT_SPIN_TIME,
    EMPTY_GRAPH_PATIENCE,
    GRAPH_QUIET,
    Session,
    adapt_to_publishers,
    add_qos_arguments,
    expand_name,
    is_hidden,
    qos_from_args,
    topic_types,
)
from ros2_lite.typenames import load_interface

UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # what rmw reports before a peer's node info arrived


def add_spin_time(parser: argparse.ArgumentParser) -> None:
    """--spin-time: how long graph queries wait for discovery (no daemon here)."""
    parser.add_argument('--spin-time', type=float, default=DEFAULT_SPIN_TIME,
                        help=f'minimum seconds to wait for discovery of listings and '
                             f'node/topic info (default: {DEFAULT_SPIN_TIME}); then on until '
                             f'the nodes and their endpoints have not changed for '
                             f'{GRAPH_QUIET:g} s, up to {EMPTY_GRAPH_PATIENCE:g} s while no '
                             f'other node is seen')


def register(subparsers: Any) -> None:
    """Add the `topic` command and its verbs."""
    topic = subparsers.add_parser('topic', help='Various topic related sub-commands')
    verbs = topic.add_subparsers(title='Commands', metavar='<command>', dest='verb')

    p = verbs.add_parser('list', help='Output a list of available topics')
    p.add_argument('-t', '--show-types', action='store_true', help='Additionally show the type')
    p.add_argument('-c', '--count-topics', action='store_true', help='Only display the count')
    p.add_argument('--include-hidden-topics', action='store_true')
    add_spin_time(p)
    p.set_defaults(func=cmd_list)

    p = verbs.add_parser('echo', help='Output messages from a topic')
    p.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument('message_type', nargs='?', help="Type of the ROS message (e.g. "
                   "'std_msgs/msg/String'); default: the type on the graph")
    add_qos_arguments(p, 'sensor_data')
    p.add_argument('--csv', action='store_true',
                   help='Output all recursive fields separated by commas (e.g. for plotting)')
    p.add_argument('--once', action='store_true', help='Print the first message and exit')
    p.add_argument('--field', help="Echo a selected field of a message, e.g. 'header.stamp'")
    p.add_argument('-l', '--truncate-length', type=int, default=DEFAULT_TRUNCATE_LENGTH,
                   help='length to truncate arrays and strings to (default: %(default)s)')
    p.add_argument('-f', '--full-length', action='store_true',
                   help='output all elements of arrays and strings')
    p.add_argument('--no-arr', action='store_true', help="Don't print array fields of messages")
    p.add_argument('--no-str', action='store_true',
                   help="Don't print string fields of messages")
    p.add_argument('--raw', action='store_true', help='Echo the raw binary representation')
    p.add_argument('--filter', dest='filter_expr', default=None,
                   help='Python expression to filter messages that are printed. Expression '
                        'can use Python builtins as well as m (the message, or the --field '
                        "value), e.g. 'm.attempt > 2'")
    p.add_argument('--timeout', type=float, default=None, metavar='N',
                   help='Stop waiting for messages after N seconds (exit status 0, like the '
                        'real tool)')
    add_spin_time(p)
    p.set_defaults(func=cmd_echo)

    p = verbs.add_parser('info', help='Print information about a topic')
    p.add_argument('topic_name')
    p.add_argument('-v', '--verbose', action='store_true',
                   help='also print node name, type hash, GID and QoS of every endpoint')
    add_spin_time(p)
    p.set_defaults(func=cmd_info)

    p = verbs.add_parser('type', help='Print a topic\'s type')
    p.add_argument('topic_name', help="Name of the ROS topic to get type (e.g. '/chatter')")
    add_spin_time(p)
    p.set_defaults(func=cmd_type)

    p = verbs.add_parser('hz', help='Print the average receiving rate to screen')
    p.add_argument('topic_name')
    p.add_argument('-w', '--window', type=int, default=10000,
                   help='window size, in # of messages, for calculating rate')
    add_spin_time(p)
    p.set_defaults(func=cmd_hz)

    p = verbs.add_parser('pub', help='Publish a message to a topic')
    p.add_argument('topic_name', help="Name of the ROS topic to publish to (e.g. '/chatter')")
    p.add_argument('message_type', help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    p.add_argument('values', nargs='?', default='{}',
                   help="Values to fill the message with in YAML format (e.g. 'data: Hello'); "
                        "'now' for a time stamp, 'auto' for a header")
    p.add_argument('-r', '--rate', type=float, default=1.0,
                   help='Publishing rate in Hz (default: 1)')
    p.add_argument('-p', '--print', dest='print_nth', type=int, default=1,
                   help='Only print every N-th published message (0: none)')
    once = p.add_mutually_exclusive_group()
    once.add_argument('-1', '--once', action='store_true', help='Publish one message and exit')
    once.add_argument('-t', '--times', type=int, default=0,
                      help='Publish this number of times and then exit')
    p.add_argument('-w', '--wait-matching-subscriptions', type=int, default=None,
                   help='Wait for this many matching subscriptions before publishing '
                        '(default: 1 with --once/--times, else 0)')
    p.add_argument('--max-wait-time-secs', type=float, default=None,
                   help='Give up waiting for subscriptions after this long (default: forever)')
    p.add_argument('--keep-alive', type=float, default=0.1,
                   help='Keep the publisher alive N seconds after the last message')
    add_qos_arguments(p, 'default')
    p.set_defaults(func=cmd_pub)


# ----------------------------------------------------------------------------- verbs


def cmd_list(args: argparse.Namespace) -> int:
    """Print topic names (and types) after waiting for discovery."""
    with Session() as session:
        session.wait_for_graph(args.spin_time)
        topics = sorted(session.node.get_topic_names_and_types())
    topics = [(n, t) for n, t in topics if args.include_hidden_topics or not is_hidden(n)]
    if args.count_topics:
        print(len(topics))
    for name, types in topics if not args.count_topics else []:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _warn(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _resolve_type(session: Session, topic: str, given: str | None, spin_time: float,
                  timeout: float | None) -> type | None:
    """Message class: the given one, else the single type on the graph (waits for it)."""
    # Without a daemon a fresh process may need a peer's next announcement to see it.
    patience = max(spin_time, EMPTY_GRAPH_PATIENCE)
    if timeout is not None:
        patience = min(patience, timeout)
    if given:  # still look for publishers first: their QoS decides the subscription's
        msg_class = load_interface(given)
        session.spin_until(lambda: bool(session.node.get_publishers_info_by_topic(topic)),
                           patience)
        return msg_class
    if not session.spin_until(lambda: bool(topic_types(session.node, topic)), patience):
        if session.stop_requested:
            return None
        _warn(f'WARNING: topic [{topic}] does not appear to be published yet')
        remaining = None if timeout is None else max(0.0, timeout - patience)
        if not session.spin_until(lambda: bool(topic_types(session.node, topic)), remaining):
            if session.stop_requested:
                return None
            raise CliError(f"timed out: topic '{topic}' did not appear")
    types = topic_types(session.node, topic)
    if len(types) > 1:
        raise CliError(f"topic '{topic}' has several types ({', '.join(types)}); "
                       'pass the type to use')
    return load_interface(types[0])


def _subscription_qos(session: Session, topic: str, args: argparse.Namespace) -> Any:
    profile, explicit = qos_from_args(args)
    if explicit:
        return profile
    return adapt_to_publishers(session.node, topic, profile, warn=_warn)


def compile_filter(expr: str | None) -> Callable[[Any], bool] | None:
    """--filter: a Python expression over m, compiled once so a typo fails before any wait."""
    if not expr:
        return None
    try:
        code = compile(expr, '<--filter>', 'eval')
    except SyntaxError as exc:
        raise CliError(f"invalid --filter expression '{expr}': {exc.msg}") from None

    def accept(m: Any) -> bool:
        try:
            return bool(eval(code, {}, {'m': m}))  # noqa: S307 - the user's own expression
        except Exception as exc:  # noqa: BLE001 - any error of the user's expression
            raise CliError(f"--filter expression '{expr}' failed: "
                           f'{type(exc).__name__}: {exc}') from None

    return accept


def format_echo(value: Any, args: argparse.Namespace, truncate: int | None) -> str:
    """One echoed message (or --field value) as the real tool prints it, '---' included."""
    if args.raw:
        return f'{value!r}\n---\n'
    if args.csv and is_message(value):
        return message_to_csv(value, truncate, no_arr=args.no_arr, no_str=args.no_str) + '\n'
    if is_message(value):
        return message_to_yaml(value, truncate, no_arr=args.no_arr,
                               no_str=args.no_str) + '---\n'
    return value_to_text(value, truncate) + '---\n'


def cmd_echo(args: argparse.Namespace) -> int:
    """Print each message as YAML followed by '---' (or as one CSV line with --csv)."""
    topic = expand_name(args.topic_name)
    truncate = None if args.full_length else args.truncate_length
    if args.timeout is not None and not args.timeout > 0:
        raise CliError('--timeout must be > 0')
    if args.raw and args.field:
        raise CliError('--raw and --field cannot be combined')
    accept = compile_filter(args.filter_expr)
    received = 0
    with Session() as session:
        msg_class = _resolve_type(session, topic, args.message_type, args.spin_time,
                                  args.timeout)
        if msg_class is None:
            return 0
        qos = _subscription_qos(session, topic, args)

        def on_message(msg: Any) -> None:
            nonlocal received
            if args.once and received:
                return
            value = get_field(msg, args.field) if args.field else msg
            if accept is not None and not accept(value):
                return
            received += 1
            sys.stdout.write(format_echo(value, args, truncate))
            sys.stdout.flush()
            if args.once:
                session.stop_requested = True

        if args.field:  # validate the path before waiting for traffic
            get_field(msg_class(), args.field)
        session.node.create_subscription(msg_class, topic, on_message, qos, raw=args.raw)
        # Like the real tool, running into --timeout is a normal end (exit status 0).
        session.spin_until(lambda: args.once and received > 0, args.timeout)
    return 0


def cmd_type(args: argparse.Namespace) -> int:
    """Print the type(s) of a topic, one a line."""
    topic = expand_name(args.topic_name)
    with Session() as session:
        session.wait_for_graph(args.spin_time, names=[topic])
        types = topic_types(session.node, topic)
    if not types:
        raise CliError(f"Unknown topic '{topic}'")
    for name in types:
        print(name)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """Type and endpoint counts (and with -v each endpoint's QoS) of a topic."""
    topic = expand_name(args.topic_name)
    with Session() as session:
        node = session.node
        # Wait for the topic, then for its endpoints (several peers) to stop changing.
        session.wait_for_graph(args.spin_time, names=[topic], settle=GRAPH_QUIET)
        if args.verbose:  # node names arrive a little after the endpoints
            session.spin_until(lambda: not any(
                i.node_name == UNKNOWN_NODE for i in node.get_publishers_info_by_topic(topic)
            ), 1.0)
        types = topic_types(node, topic)
        if not types:
            raise CliError(f"Unknown topic '{topic}'")
        end = '\n\n' if args.verbose else '\n'
        print(f'Type: {types[0] if len(types) == 1 else types}', end=end)
        print(f'Publisher count: {node.count_publishers(topic)}', end=end)
        if args.verbose:
            for info in node.get_publishers_info_by_topic(topic):
                print(info, end=end)
        print(f'Subscription count: {node.count_subscribers(topic)}', end=end)
        if args.verbose:
            for info in node.get_subscriptions_info_by_topic(topic):
                print(info, end=end)
    return 0


def cmd_hz(args: argparse.Namespace) -> int:
    """Print the receive rate once a second until Ctrl-C."""
    topic = expand_name(args.topic_name)
    if args.window < 2:
        raise CliError('--window must be >= 2')
    window = HzWindow(args.window)
    with Session() as session:
        msg_class = _resolve_type(session, topic, None, args.spin_time, None)
        if msg_class is None:
            return 0
        session.node.create_subscription(
            msg_class, topic, lambda _data: window.add(time.monotonic()),
            qos_profile_sensor_data, raw=True)
        next_report = time.monotonic() + 1.0
        while not session.stop_requested:
            session.spin_once(next_report - time.monotonic())
            if time.monotonic() >= next_report:
                next_report += 1.0
                report = window.report()
                if report:
                    print(report, flush=True)
    return 0


def cmd_pub(args: argparse.Namespace) -> int:
    """Publish a message built from YAML once, N times or at a rate until Ctrl-C."""
    topic = expand_name(args.topic_name)
    msg_class = load_interface(args.message_type)
    values = parse_yaml_values(args.values)
    message_from_values(msg_class, values)  # fail on bad fields before touching the graph
    if not args.rate > 0:
        raise CliError('--rate must be > 0')
    times = 1 if args.once else args.times
    if times < 0:
        raise CliError('--times must be >= 0')
    wait_for = args.wait_matching_subscriptions
    if wait_for is None:
        wait_for = 1 if times else 0
    profile, _ = qos_from_args(args)
    with Session() as session:
        publisher = session.node.create_publisher(msg_class, topic, profile)
        print('publisher: beginning loop', flush=True)
        if wait_for > 0 and not session.spin_until(
            lambda: publisher.get_subscription_count() >= wait_for, args.max_wait_time_secs
        ):
            if session.stop_requested:
                return 0
            raise CliError(f'timed out waiting for {wait_for} matching subscription(s) '
                           f"on '{topic}'")
        period = 1.0 / args.rate
        count = 0
        next_time = time.monotonic()
        while not session.stop_requested:
            msg = message_from_values(msg_class, values)
            publisher.publish(msg)
            count += 1
            if args.print_nth and count % args.print_nth == 0:
                print(f'publishing #{count}: {msg!r}\n', flush=True)
            if times and count >= times:
                break
            next_time += period
            session.spin_for(max(0.0, next_time - time.monotonic()))
        publisher.wait_for_all_acked(Duration(seconds=max(args.keep_alive, 1.0)))
        session.spin_for(args.keep_alive)
    return 0
