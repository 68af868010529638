"""`ros2 param list|get|set|describe|dump|load` over the standard parameter services.

Every rclpy/rclcpp node with parameter services offers `<node>/list_parameters`,
`get_parameters`, `set_parameters` and `describe_parameters` (rcl_interfaces); these verbs
are plain clients of them, so they work on any node, not only on Python ones. Output
follows Jazzy's `ros2 param`; a failed set/load or a parameter that is not set ends with
exit status 1 (the real tool prints the same text but exits 0 for some of these).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParameters,
)
from rclpy.parameter import Parameter, get_parameter_value, parameter_value_to_python

from ros2_lite.errors import CliError
from ros2_lite.graph import full_node_name
from ros2_lite.session import Session, is_hidden
from ros2_lite.topic import add_spin_time

DEFAULT_TIMEOUT = 5.0  # seconds for a parameter service to appear and to answer

# ParameterType -> (label of `param get`, name of `--param-type` / `describe`)
_TYPES = {
    ParameterType.PARAMETER_BOOL: ('Boolean value is:', 'boolean'),
    ParameterType.PARAMETER_INTEGER: ('Integer value is:', 'integer'),
    ParameterType.PARAMETER_DOUBLE: ('Double value is:', 'double'),
    ParameterType.PARAMETER_STRING: ('String value is:', 'string'),
    ParameterType.PARAMETER_BYTE_ARRAY: ('Byte values are:', 'byte array'),
    ParameterType.PARAMETER_BOOL_ARRAY: ('Boolean values are:', 'boolean array'),
    ParameterType.PARAMETER_INTEGER_ARRAY: ('Integer values are:', 'integer array'),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ('Double values are:', 'double array'),
    ParameterType.PARAMETER_STRING_ARRAY: ('String values are:', 'string array'),
}
_VALUE_FIELDS = {
    ParameterType.PARAMETER_BOOL: 'bool_value',
    ParameterType.PARAMETER_INTEGER: 'integer_value',
    ParameterType.PARAMETER_DOUBLE: 'double_value',
    ParameterType.PARAMETER_STRING: 'string_value',
    ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array_value',
    ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array_value',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
    ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value',
}


def type_name(type_id: int) -> str:
    """'integer', 'string array', ... as `--param-type` and `describe` print it."""
    if type_id == ParameterType.PARAMETER_NOT_SET:
        return 'not set'
    return _TYPES.get(type_id, ('', f'unknown type {type_id}'))[1]


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--include-hidden-nodes', action='store_true',
                        help='Consider hidden nodes as well')
    parser.add_argument('--timeout', type=float, default=DEFAULT_TIMEOUT,
                        help='Seconds to wait for the parameter services to appear and '
                             'answer (default: %(default)s)')
    add_spin_time(parser)


def register(subparsers: Any) -> None:
    """Add the `param` command and its verbs."""
    param = subparsers.add_parser('param', help='Various param related sub-commands')
    verbs = param.add_subparsers(title='Commands', metavar='<command>', dest='verb')

    p = verbs.add_parser('list', help='Output a list of available parameters')
    p.add_argument('node_name', nargs='?', help='Name of the ROS node (default: all nodes)')
    p.add_argument('--filter', default=None,
                   help='Only parameters matching this regular expression are shown')
    p.add_argument('--param-prefixes', nargs='+', default=[],
                   help='Only list parameters with the provided prefixes')
    p.add_argument('--param-type', action='store_true',
                   help='Print parameter types with parameter names')
    _add_common(p)
    p.set_defaults(func=cmd_list)

    p = verbs.add_parser('get', help='Get parameter')
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_name', help='Name of the parameter')
    p.add_argument('--hide-type', action='store_true', help='Hide the type information')
    _add_common(p)
    p.set_defaults(func=cmd_get)

    p = verbs.add_parser('set', help='Set parameter')
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_name', help='Name of the parameter')
    p.add_argument('value', help="Value of the parameter, read as YAML ('3', '0.5', 'true', "
                                 "'[a, b]'; anything else is a string)")
    _add_common(p)
    p.set_defaults(func=cmd_set)

    p = verbs.add_parser('describe', help='Show descriptive information about declared '
                                          'parameters')
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_names', nargs='+', help='Names of the parameters')
    _add_common(p)
    p.set_defaults(func=cmd_describe)

    p = verbs.add_parser('dump', help='Show all of the parameters of a node in a YAML file '
                                      'format')
    p.add_argument('node_name', help='Name of the ROS node')
    _add_common(p)
    p.set_defaults(func=cmd_dump)

    p = verbs.add_parser('load', help='Load parameter file for a node')
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_file', help='Parameter file (the format `param dump` prints)')
    # Jazzy applies '/**' sections by default (--no-use-wildcard turns that off);
    # --use-wildcard stays accepted for scripts written against older tools.
    wildcard = p.add_mutually_exclusive_group()
    wildcard.add_argument('--no-use-wildcard', dest='use_wildcard', action='store_false',
                          help="Do not load parameters in the '/**' namespace into the node")
    wildcard.add_argument('--use-wildcard', dest='use_wildcard', action='store_true',
                          help="Load parameters in the '/**' namespace (the default)")
    p.set_defaults(use_wildcard=True)
    _add_common(p)
    p.set_defaults(func=cmd_load)


# ----------------------------------------------------------------------------- services


def _find_node(session: Session, args: argparse.Namespace) -> str:
    """Full name of the node argument once it is on the graph; CliError otherwise."""
    full = full_node_name(args.node_name)
    visible = session.wait_for_graph(args.spin_time, names=[full])
    if not visible or (is_hidden(full) and not args.include_hidden_nodes):
        raise CliError('Node not found')
    return full


def _call(session: Session, node_name: str, srv_type: type, verb: str, request: Any,
          timeout: float) -> Any:
    """One request to `<node_name>/<verb>`; waits for the service and the answer."""
    service = f'{node_name}/{verb}'
    client = session.node.create_client(srv_type, service)
    try:
        if not session.spin_until(client.service_is_ready, timeout):
            _stopped(session)
            raise CliError(f"Could not reach service '{service}' within {timeout:g}s "
                           '(does the node offer parameter services?)')
        future = client.call_async(request)
        if not session.spin_until(future.done, timeout):
            _stopped(session)
            raise CliError(f"No answer from service '{service}' within {timeout:g}s")
        if future.exception() is not None:
            raise CliError(f"Exception while calling service '{service}': "
                           f'{future.exception()}')
        return future.result()
    finally:
        session.node.destroy_client(client)


def _stopped(session: Session) -> None:
    if session.stop_requested:
        raise KeyboardInterrupt


def _list_names(session: Session, node_name: str, timeout: float,
                prefixes: Iterable[str] = ()) -> list[str]:
    request = ListParameters.Request(prefixes=list(prefixes),
                                     depth=ListParameters.Request.DEPTH_RECURSIVE)
    response = _call(session, node_name, ListParameters, 'list_parameters', request, timeout)
    return sorted(response.result.names)


def _get_values(session: Session, node_name: str, names: list[str],
                timeout: float) -> list[ParameterValue]:
    response = _call(session, node_name, GetParameters, 'get_parameters',
                     GetParameters.Request(names=names), timeout)
    return list(response.values)


def _set(session: Session, node_name: str, parameters: list[ParameterMsg],
         timeout: float) -> list[Any]:
    response = _call(session, node_name, SetParameters, 'set_parameters',
                     SetParameters.Request(parameters=parameters), timeout)
    return list(response.results)


def _describe(session: Session, node_name: str, names: list[str], timeout: float) -> list[Any]:
    response = _call(session, node_name, DescribeParameters, 'describe_parameters',
                     DescribeParameters.Request(names=names), timeout)
    return list(response.descriptors)


# ----------------------------------------------------------------------------- verbs


def cmd_list(args: argparse.Namespace) -> int:
    """Parameter names of one node, or of every node under a '/node:' line."""
    try:
        pattern = re.compile(args.filter) if args.filter else None
    except re.error as exc:
        raise CliError(f"invalid --filter regular expression '{args.filter}': {exc}") from None
    with Session() as session:
        if args.node_name:
            nodes = [_find_node(session, args)]
        else:
            session.wait_for_graph(args.spin_time)
            own = session.node.get_fully_qualified_name()
            nodes = sorted({
                f"{ns.rstrip('/')}/{name}"
                for name, ns in session.node.get_node_names_and_namespaces()
            } - {own})
            nodes = [n for n in nodes if args.include_hidden_nodes or not is_hidden(n)]
        for node_name in nodes:
            try:
                names = _list_names(session, node_name, args.timeout, args.param_prefixes)
            except CliError as exc:
                if args.node_name:
                    raise
                print(f"Exception while calling service of node '{node_name}': {exc}",
                      file=sys.stderr)
                continue
            if pattern is not None:
                names = [n for n in names if pattern.match(n)]
            if not args.node_name and names:
                print(f'{node_name}:')
            types: dict[str, str] = {}
            if args.param_type and names:
                types = {d.name: type_name(d.type)
                         for d in _describe(session, node_name, names, args.timeout)}
            for name in names:
                print(f'  {name} (type: {types.get(name, "")})' if args.param_type
                      else f'  {name}')
    return 0


def cmd_get(args: argparse.Namespace) -> int:
    """'<Type> value is: <value>' of one parameter."""
    with Session() as session:
        node_name = _find_node(session, args)
        values = _get_values(session, node_name, [args.parameter_name], args.timeout)
    if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
        print('Parameter not set.')
        return 1
    value = values[0]
    if value.type not in _TYPES:
        raise CliError(f"Unknown parameter type '{value.type}'")
    shown = getattr(value, _VALUE_FIELDS[value.type])
    print(shown if args.hide_type else f'{_TYPES[value.type][0]} {shown}')
    return 0


def cmd_set(args: argparse.Namespace) -> int:
    """Set one parameter; the value is typed by reading it as YAML, like the real tool."""
    parameter = ParameterMsg(name=args.parameter_name,
                             value=get_parameter_value(string_value=args.value))
    with Session() as session:
        node_name = _find_node(session, args)
        results = _set(session, node_name, [parameter], args.timeout)
    if len(results) != 1:
        raise CliError(f'expected one result from set_parameters, got {len(results)}')
    result = results[0]
    if result.successful:
        print('Set parameter successful' + (f': {result.reason}' if result.reason else ''))
        return 0
    print('Setting parameter failed' + (f': {result.reason}' if result.reason else ''),
          file=sys.stderr)
    return 1


def cmd_describe(args: argparse.Namespace) -> int:
    """Type, description and constraints of declared parameters."""
    with Session() as session:
        node_name = _find_node(session, args)
        descriptors = _describe(session, node_name, list(args.parameter_names), args.timeout)
    for descriptor in descriptors:
        print('Parameter name:', descriptor.name)
        print('  Type:', type_name(descriptor.type))
        if descriptor.description:
            print('  Description:', descriptor.description)
        print('  Constraints:')
        if descriptor.read_only:
            print('    Read only: true')
        if descriptor.dynamic_typing:
            print('    Dynamic typing: true')
        if descriptor.additional_constraints:
            print('    Additional constraints:', descriptor.additional_constraints)
        for constraint in [*descriptor.integer_range, *descriptor.floating_point_range]:
            print('    Min value:', constraint.from_value)
            print('    Max value:', constraint.to_value)
            if constraint.step:
                print('    Step:', constraint.step)
    return 0


def nest_parameters(values: dict[str, Any]) -> dict[str, Any]:
    """{'a.b': 1} -> {'a': {'b': 1}}: the nesting of parameter files."""
    tree: dict[str, Any] = {}
    for name in sorted(values):
        *parents, leaf = name.split('.')
        where = tree
        for part in parents:
            child = where.setdefault(part, {})
            if not isinstance(child, dict):  # both 'a' and 'a.b' exist: keep 'a.b' flat
                where, leaf = tree, name
                break
            where = child
        where[leaf] = values[name]
    return tree


def dump_text(node_name: str, values: dict[str, Any]) -> str:
    """The YAML `param dump` prints: '/<node>:' / 'ros__parameters:' / sorted values."""
    return yaml.dump({node_name: {'ros__parameters': nest_parameters(values)}},
                     default_flow_style=False)


def cmd_dump(args: argparse.Namespace) -> int:
    """All parameters of a node in the parameter-file format (load reads it back)."""
    with Session() as session:
        node_name = _find_node(session, args)
        names = _list_names(session, node_name, args.timeout)
        values = _get_values(session, node_name, names, args.timeout) if names else []
    print(dump_text(node_name, {n: parameter_value_to_python(v)
                                for n, v in zip(names, values, strict=True)}))
    return 0


def flatten_parameters(tree: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    """{'a': {'b': 1}} -> {'a.b': 1}: parameter names from a parameter file's nesting."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten_parameters(value, f'{name}.'))
        else:
            flat[name] = value
    return flat


def parameters_from_file(path: str, node_name: str,
                         use_wildcard: bool = True) -> list[ParameterMsg]:
    """Parameter messages for node_name from a parameter file ('/node' or 'node' key;
    '/**' too with use_wildcard (Jazzy's default), overridden by the node's own entries)."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except OSError as exc:
        raise CliError(f"cannot read parameter file '{path}': {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise CliError(f"parameter file '{path}' is not valid YAML: "
                       f"{' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise CliError(f"parameter file '{path}' must map node names to 'ros__parameters'")
    keys = [k for k in (('/**', '**') if use_wildcard else ()) if k in data]
    keys += [k for k in (node_name, node_name.lstrip('/')) if k in data]
    if not keys:
        raise CliError(f'Param file does not contain parameters for {node_name}, only for '
                       f"nodes: {', '.join(map(str, data))}")
    values: dict[str, Any] = {}
    for key in keys:
        entry = data[key]
        if not isinstance(entry, dict) or not isinstance(entry.get('ros__parameters'), dict):
            raise CliError(f"YAML file is not a valid ROS parameter file for node '{key}' "
                           "(expected '<node>: {ros__parameters: {...}}')")
        values.update(flatten_parameters(entry['ros__parameters']))
    messages = []
    for name, value in values.items():
        try:
            messages.append(Parameter(name, value=value).to_parameter_msg())
        except (TypeError, ValueError) as exc:
            raise CliError(f"parameter '{name}' in '{path}': {exc}") from None
    return messages


def cmd_load(args: argparse.Namespace) -> int:
    """Set every parameter of a parameter file on the node, one result line each."""
    # A bad file fails before any discovery wait.
    parameters = parameters_from_file(args.parameter_file, full_node_name(args.node_name),
                                      args.use_wildcard)
    with Session() as session:
        node_name = _find_node(session, args)
        results = _set(session, node_name, parameters, args.timeout)
    failed = 0
    for parameter, result in zip(parameters, results, strict=False):
        reason = f': {result.reason}' if result.reason else ''
        if result.successful:
            print(f'Set parameter {parameter.name} successful{reason}')
        else:
            failed += 1
            print(f'Set parameter {parameter.name} failed{reason}', file=sys.stderr)
    return 1 if failed or len(results) != len(parameters) else 0
