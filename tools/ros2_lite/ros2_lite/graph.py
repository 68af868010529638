"""`ros2 node list|info`, `ros2 service list|call`: thin rclpy wiring."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

from ros2_lite.convert import message_from_values, parse_yaml_values
from ros2_lite.errors import CliError
from ros2_lite.session import GRAPH_QUIET, Session, expand_name, is_hidden
from ros2_lite.topic import add_spin_time
from ros2_lite.typenames import load_interface


def register(subparsers: Any) -> None:
    """Add the `node` and `service` commands."""
    node = subparsers.add_parser('node', help='Various node related sub-commands')
    verbs = node.add_subparsers(title='Commands', metavar='<command>', dest='verb')
    p = verbs.add_parser('list', help='Output a list of available nodes')
    p.add_argument('-a', '--all', action='store_true', help='Display all nodes even hidden ones')
    p.add_argument('-c', '--count-nodes', action='store_true', help='Only display the count')
    add_spin_time(p)
    p.set_defaults(func=cmd_node_list)

    p = verbs.add_parser('info', help='Output information about a node')
    p.add_argument('node_name', help='Node name to request information')
    p.add_argument('--include-hidden', action='store_true',
                   help='Display hidden topics, services, and actions as well')
    add_spin_time(p)
    p.set_defaults(func=cmd_node_info)

    service = subparsers.add_parser('service', help='Various service related sub-commands')
    verbs = service.add_subparsers(title='Commands', metavar='<command>', dest='verb')
    p = verbs.add_parser('list', help='Output a list of available services')
    p.add_argument('-t', '--show-types', action='store_true', help='Additionally show the type')
    p.add_argument('-c', '--count-services', action='store_true', help='Only display the count')
    p.add_argument('--include-hidden-services', action='store_true')
    add_spin_time(p)
    p.set_defaults(func=cmd_service_list)

    p = verbs.add_parser('call', help='Call a service')
    p.add_argument('service_name', help="Name of the ROS service to call (e.g. '/add_two_ints')")
    p.add_argument('service_type', help="Type of the ROS service (e.g. 'std_srvs/srv/Empty')")
    p.add_argument('values', nargs='?', default='{}',
                   help="Values to fill the request with in YAML format (e.g. '{data: true}')")
    p.add_argument('-r', '--rate', type=float, default=None,
                   help='Repeat the call at a specific rate in Hz')
    p.set_defaults(func=cmd_service_call)


def _node_names(session: Session) -> list[str]:
    names = []
    for name, namespace in session.node.get_node_names_and_namespaces():
        names.append(f"{namespace.rstrip('/')}/{name}")
    return sorted(set(names))


def cmd_node_list(args: argparse.Namespace) -> int:
    """Fully qualified names of the nodes on the graph."""
    with Session() as session:
        session.wait_for_graph(args.spin_time)
        names = [n for n in _node_names(session) if args.all or not is_hidden(n)]
    if args.count_nodes:
        print(len(names))
    else:
        for name in names:
            print(name)
    return 0


def split_node_name(name: str) -> tuple[str, str]:
    """('/ns/sub', 'node') of a node name given with or without the leading '/'."""
    full = name.strip()
    if not full or full == '/':
        raise CliError('empty node name')
    full = full if full.startswith('/') else f'/{full}'
    namespace, _, base = full.rpartition('/')
    return namespace or '/', base


def full_node_name(name: str) -> str:
    """'/ns/node' form of a node name, the key the graph and parameter files use."""
    namespace, base = split_node_name(name)
    return f"{namespace.rstrip('/')}/{base}"


def _print_names_and_types(entries: list[tuple[str, list[str]]]) -> None:
    # An empty section is one empty line, as in the real tool.
    print('\n'.join(f"    {name}: {', '.join(types)}" for name, types in entries))


def cmd_node_info(args: argparse.Namespace) -> int:
    """Endpoints of one node, in the real tool's sections."""
    from rclpy.action import (
        get_action_client_names_and_types_by_node,
        get_action_server_names_and_types_by_node,
    )

    full = full_node_name(args.node_name)
    namespace, base = split_node_name(full)
    with Session() as session:
        # The node's name arrives before its endpoints: wait for both.
        session.wait_for_graph(args.spin_time, names=[full], settle=GRAPH_QUIET)
        count = _node_names_with_duplicates(session).count(full)
        if not count:
            raise CliError(f"Unable to find node '{args.node_name}'")
        if count > 1:
            print(f'There are {count} nodes in the graph with the exact name "{full}". '
                  'You are seeing information about only one of them.', file=sys.stderr)
        node = session.node

        def section(title: str, query: Callable[[], list[tuple[str, list[str]]]]) -> None:
            entries = sorted((name, list(types)) for name, types in query()
                             if args.include_hidden or not is_hidden(name))
            print(f'  {title}:')
            _print_names_and_types(entries)

        print(full)
        section('Subscribers',
                lambda: node.get_subscriber_names_and_types_by_node(base, namespace))
        section('Publishers',
                lambda: node.get_publisher_names_and_types_by_node(base, namespace))
        section('Service Servers',
                lambda: node.get_service_names_and_types_by_node(base, namespace))
        section('Service Clients',
                lambda: node.get_client_names_and_types_by_node(base, namespace))
        section('Action Servers',
                lambda: get_action_server_names_and_types_by_node(node, base, namespace))
        section('Action Clients',
                lambda: get_action_client_names_and_types_by_node(node, base, namespace))
    return 0


def _node_names_with_duplicates(session: Session) -> list[str]:
    return [f"{namespace.rstrip('/')}/{name}"
            for name, namespace in session.node.get_node_names_and_namespaces()]


def cmd_service_list(args: argparse.Namespace) -> int:
    """Service names (and types) after waiting for discovery."""
    with Session() as session:
        session.wait_for_graph(args.spin_time)
        services = sorted(session.node.get_service_names_and_types())
    services = [(n, t) for n, t in services
                if args.include_hidden_services or not is_hidden(n)]
    if args.count_services:
        print(len(services))
        return 0
    for name, types in services:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def cmd_service_call(args: argparse.Namespace) -> int:
    """Call once (or at --rate until Ctrl-C) and print request and response."""
    name = expand_name(args.service_name)
    srv_class = load_interface(args.service_type, 'srv')
    values = parse_yaml_values(args.values)
    message_from_values(srv_class.Request, values)
    if args.rate is not None and not args.rate > 0:
        raise CliError('--rate must be > 0')
    with Session() as session:
        client = session.node.create_client(srv_class, name)
        while not session.spin_until(client.service_is_ready, 1.0):
            if session.stop_requested:
                return 0
            print('waiting for service to become available...', flush=True)
        while not session.stop_requested:
            started = time.monotonic()
            request = message_from_values(srv_class.Request, values)
            print(f'requester: making request: {request!r}\n', flush=True)
            future = client.call_async(request)
            if not session.spin_until(future.done):
                return 0
            exc = future.exception()
            if exc is not None:
                raise CliError(f'service call failed: {exc}')
            print(f'response:\n{future.result()!r}\n', flush=True)
            if args.rate is None:
                break
            session.spin_for(max(0.0, 1.0 / args.rate - (time.monotonic() - started)))
    return 0
