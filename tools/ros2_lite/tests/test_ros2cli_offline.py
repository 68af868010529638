"""Plain cores (conversion, interface text, rates, bag files) and the CLI's error paths.

Nothing here needs a second ROS process: the plain modules are called directly, the
error paths through real `ros2` subprocesses.
"""

from __future__ import annotations

import json
import re
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from help_msgs.msg import Conflict, GridCell, HelpAck, HelpOffer, HelpRequest
from ros2_lite import bag
from ros2_lite.convert import (
    fill_message,
    get_field,
    message_from_values,
    message_to_csv,
    message_to_dict,
    message_to_yaml,
    parse_yaml_values,
)
from ros2_lite.errors import CliError
from ros2_lite.hz import HzWindow
from ros2_lite.interface import show_text
from ros2_lite.param import flatten_parameters, nest_parameters
from ros2_lite.typenames import load_interface, normalize_type_name

# ----------------------------------------------------------------------------- convert


def _offer() -> HelpOffer:
    offer = HelpOffer(request_id='r1', helper_id='forklift_1', can_help=True,
                      capabilities_used=['lift pallets'], tau_help=7, tau_new=3,
                      solve_seconds=0.25, plan_status=HelpOffer.PLAN_OPTIMAL)
    offer.header.frame_id = 'map'
    offer.helper_cell = GridCell(x=1, y=2)
    offer.plan = [GridCell(x=1, y=2), GridCell(x=2, y=2)]
    return offer


def test_message_yaml_nests_messages_and_lists_and_omits_constants() -> None:
    text = message_to_yaml(_offer())
    assert text.startswith('header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: map\n')
    assert 'capabilities_used:\n- lift pallets\n' in text
    assert 'helper_cell:\n  x: 1\n  y: 2\n' in text
    assert 'plan:\n- x: 1\n  y: 2\n- x: 2\n  y: 2\n' in text
    assert 'PLAN_OPTIMAL' not in text and 'plan_status: 1\n' in text
    data = yaml.safe_load(text)
    assert list(data) == list(HelpOffer.get_fields_and_field_types())
    assert data['solve_seconds'] == 0.25 and data['can_help'] is True


def test_numpy_and_array_fields_become_plain_lists() -> None:
    info = CameraInfo(d=[0.1, -0.2], k=list(range(9)))
    data = message_to_dict(info)
    assert data['d'] == [0.1, -0.2] and data['k'] == [float(i) for i in range(9)]
    assert type(data['k'][0]) is float
    image = Image(height=1, width=3, data=[1, 2, 255])
    data = message_to_dict(image)
    assert data['data'] == [1, 2, 255]
    yaml.safe_load(message_to_yaml(image))  # only plain YAML types are emitted


def test_truncation_of_long_strings_and_arrays() -> None:
    image = Image(data=list(range(200)))
    data = message_to_dict(image, truncate_length=128)
    assert len(data['data']) == 129 and data['data'][-1] == '...'
    assert message_to_dict(image)['data'] == list(range(200))
    msg = HelpAck(reason='x' * 300)
    assert message_to_dict(msg, 10)['reason'] == 'x' * 10 + '...'


def test_no_arr_and_no_str_put_placeholders_like_the_real_tool() -> None:
    data = message_to_dict(_offer(), no_arr=True, no_str=True)
    assert data['capabilities_used'] == '<sequence type: string, length: 1>'
    assert data['plan'] == '<sequence type: help_msgs/msg/GridCell, length: 2>'
    assert data['request_id'] == '<string length: <2>>'
    assert data['header']['frame_id'] == '<string length: <3>>'
    assert data['helper_cell'] == {'x': 1, 'y': 2} and data['tau_help'] == 7
    info = message_to_dict(CameraInfo(), no_arr=True)
    assert info['k'] == '<array type: double[9]>' and info['distortion_model'] == ''
    only_str = message_to_dict(_offer(), no_str=True)
    assert only_str['capabilities_used'] == ['<string length: <12>>']


def test_csv_flattens_fields_in_order() -> None:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool

    state = JointState(name=['lift', 'turn'], position=[1.0, 2.5])
    state.header.frame_id = 'base'
    assert message_to_csv(state) == '0,0,base,lift,turn,1.0,2.5,,'
    assert message_to_csv(Bool(data=True)) == 'True'
    assert message_to_csv(GridCell(x=-1, y=4)) == '-1,4'
    assert message_to_csv(Image(data=list(range(5))), truncate_length=3).endswith(
        ',0,1,2,...')
    short = message_to_csv(state, no_arr=True, no_str=True)
    assert short == ('0,0,<string length: <4>>,<sequence type: string, length: 2>,'
                     '<sequence type: double, length: 2>,<sequence type: double, length: 0>,'
                     '<sequence type: double, length: 0>')


def test_parameter_names_nest_and_flatten() -> None:
    flat = {'a': 1, 'limits.lift': 2.5, 'limits.deep.x': 'y', 'zones': ['d']}
    tree = nest_parameters(flat)
    assert tree == {'a': 1, 'limits': {'deep': {'x': 'y'}, 'lift': 2.5}, 'zones': ['d']}
    assert flatten_parameters(tree) == flat
    assert nest_parameters({'a': 1, 'a.b': 2}) == {'a': 1, 'a.b': 2}  # no clash lost


def test_fill_message_sets_nested_fields_and_lists() -> None:
    values = parse_yaml_values(
        "{request_id: r9, conflict_cell: {x: 3, y: 4}, required_capabilities: [lift], "
        "bidding_window: 2, attempt: 1}")
    msg = message_from_values(HelpRequest, values)
    assert msg.conflict_cell.x == 3 and msg.conflict_cell.y == 4
    assert list(msg.required_capabilities) == ['lift']
    assert msg.bidding_window == 2.0 and msg.attempt == 1
    offer = message_from_values(HelpOffer, {'plan': [{'x': 1, 'y': 1}, {'x': 1, 'y': 2}]})
    assert [(c.x, c.y) for c in offer.plan] == [(1, 1), (1, 2)]
    info = message_from_values(CameraInfo, {'k': [1] * 9, 'd': [0, 1]})
    assert isinstance(info.k, np.ndarray) and info.k[0] == 1.0 and list(info.d) == [0.0, 1.0]


def test_now_and_auto_stamp_with_the_clock() -> None:
    msg = message_from_values(Conflict, {'header': 'auto'}, now_ns=lambda: 12 * 10**9 + 5)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 5)
    header = message_from_values(Header, {'stamp': 'now'}, now_ns=lambda: 3 * 10**9)
    assert header.stamp.sec == 3


@pytest.mark.parametrize(('values', 'fragment'), [
    ({'nope': 1}, "no field 'nope'"),
    ({'cell': {'z': 1}}, "no field 'cell.z'"),
    ({'duration': -1}, "'duration'"),
    ({'duration': 'five'}, "'duration'"),
    ({'confidence': 'high'}, "'confidence'"),
    ({'cell': 5}, "'cell'"),
    ({'header': {'stamp': {'sec': 1.5}}}, "'header.stamp.sec'"),
])
def test_bad_field_values_name_the_field(values: dict, fragment: str) -> None:
    with pytest.raises(CliError, match=fragment.replace('.', r'\.')):
        fill_message(Conflict(), values)


def test_fixed_array_length_is_checked() -> None:
    with pytest.raises(CliError, match='exactly 9'):
        message_from_values(CameraInfo, {'k': [1, 2]})


@pytest.mark.parametrize('text', ['{a: [1', '[1, 2]', 'just words'])
def test_bad_yaml_is_a_cli_error(text: str) -> None:
    with pytest.raises(CliError):
        parse_yaml_values(text)


def test_get_field_follows_paths() -> None:
    assert get_field(_offer(), 'helper_cell.y') == 2
    with pytest.raises(CliError, match="no field 'z'"):
        get_field(_offer(), 'helper_cell.z')


def test_type_names_accept_both_spellings() -> None:
    assert normalize_type_name('help_msgs/HelpOffer') == 'help_msgs/msg/HelpOffer'
    assert load_interface('help_msgs/msg/HelpOffer') is HelpOffer
    assert load_interface('std_srvs/SetBool', 'srv').__name__ == 'SetBool'
    for bad in ('help_msgs', 'a/b/c/d', 'help_msgs/msg/Nope', 'nopkg_xyz/msg/X'):
        with pytest.raises(CliError):
            load_interface(bad)


# ----------------------------------------------------------------------------- interface


def test_interface_show_prints_definition_with_comments_and_nested_fields() -> None:
    text = show_text('help_msgs/msg/HelpOffer')
    lines = text.splitlines()
    assert lines[0].startswith("# A robot's answer to a help request")
    assert 'uint8 PLAN_OPTIMAL=1' in lines
    assert any(line.startswith('uint8 PLAN_NONE=0') and '# no plan' in line for line in lines)
    assert 'std_msgs/Header header' in lines
    assert '\tbuiltin_interfaces/Time stamp' in lines and '\t\tuint32 nanosec' in lines
    plan = lines.index(next(x for x in lines if x.startswith('help_msgs/GridCell[] plan')))
    assert lines[plan + 1:plan + 3] == ['\tint32 x', '\tint32 y']
    assert show_text('help_msgs/HelpOffer') == text


def test_interface_show_without_comments_and_services() -> None:
    text = show_text('help_msgs/msg/HelpOffer', show_comments=False)
    assert '#' not in text and '\n\n' not in text and 'int32 tau_help\n' in text
    srv = show_text('std_srvs/srv/SetBool').splitlines()
    assert '---' in srv and srv[0].startswith('bool data')
    plan = show_text('help_msgs/srv/PlanPath', show_comments=False).splitlines()
    regions = plan.index('help_msgs/Region[] extra_regions')
    assert plan[regions + 2] == '\thelp_msgs/GridCell[] cells'
    with pytest.raises(CliError):
        show_text('help_msgs/msg/DoesNotExist')


# ----------------------------------------------------------------------------- hz


def test_hz_window_reports_rate_and_spread() -> None:
    window = HzWindow(100)
    assert window.report() is None
    for i in range(11):
        window.add(i * 0.1)
    report = window.report()
    assert report is not None
    assert report.startswith('average rate: 10.000\n\tmin: 0.100s max: 0.100s std dev: 0.00000s')
    assert report.endswith('window: 11')
    assert window.report() is None  # nothing new


# ----------------------------------------------------------------------------- bag files


def _write_requests(path: Path, storage: str, count: int = 5) -> tuple[int, list[HelpRequest]]:
    start = 1_700_000_000 * 10**9
    sent = []
    with bag.BagRecorder(path, storage=storage) as recorder:
        recorder.add_topic('/help/requests', 'help_msgs/msg/HelpRequest')
        recorder.add_topic('/robot1/conflicts', 'help_msgs/Conflict')
        for i in range(count):
            msg = HelpRequest(request_id=f'r{i}', attempt=i, required_capabilities=['lift'],
                              bidding_window=1.5)
            msg.conflict_cell = GridCell(x=i, y=2 * i)
            recorder.write('/help/requests', serialize_message(msg), start + i * 10**8)
            sent.append(msg)
        recorder.write('/robot1/conflicts', serialize_message(Conflict(conflict_id='c')),
                       start + 5 * 10**7)
        assert recorder.message_count() == count + 1
    return start, sent


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_round_trip(tmp_path: Path, storage: str) -> None:
    path = tmp_path / 'trial'
    start, sent = _write_requests(path, storage)
    info = bag.read_info(path)
    assert info.storage == storage and info.message_count == 6 and info.version == 9
    assert info.counts() == {'/help/requests': 5, '/robot1/conflicts': 1}
    assert info.start_ns == start and info.duration_ns == 4 * 10**8
    got = [(t, s, bag.deserialize(d, ty)) for t, ty, s, d in bag.iter_messages(path)]
    assert [s for _, s, _ in got] == sorted(s for _, s, _ in got)
    requests = [m for t, _, m in got if t == '/help/requests']
    for msg, back in zip(sent, requests, strict=True):
        assert (back.request_id, back.attempt, back.conflict_cell.x, back.conflict_cell.y) == (
            msg.request_id, msg.attempt, msg.conflict_cell.x, msg.conflict_cell.y)
        assert list(back.required_capabilities) == ['lift'] and back.bidding_window == 1.5


def test_bag_metadata_carries_real_type_hashes(tmp_path: Path) -> None:
    from ament_index_python.packages import get_package_share_directory

    path = tmp_path / 'trial'
    _write_requests(path, 'mcap')
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert isinstance(meta['custom_data'], dict)  # null would break Jazzy's reader
    share = Path(get_package_share_directory('help_msgs'))
    generated = json.loads((share / 'msg' / 'HelpRequest.json').read_text())
    expected = next(h['hash_string'] for h in generated['type_hashes']
                    if h['type_name'] == 'help_msgs/msg/HelpRequest')
    topic = next(t['topic_metadata'] for t in meta['topics_with_message_count']
                 if t['topic_metadata']['name'] == '/help/requests')
    assert topic['type_description_hash'] == expected
    assert topic['type'] == 'help_msgs/msg/HelpRequest'


def test_bag_info_text(tmp_path: Path) -> None:
    path = tmp_path / 'trial'
    _write_requests(path, 'mcap')
    text = bag.format_info(bag.read_info(path))
    assert 'Storage id:        mcap\n' in text and 'Messages:          6\n' in text
    assert 'Duration:          0.400000000s\n' in text
    assert ('Topic information: Topic: /help/requests | Type: help_msgs/msg/HelpRequest | '
            'Count: 5 | Serialization Format: cdr\n') in text
    assert '                   Topic: /robot1/conflicts | Type: help_msgs/msg/Conflict' in text


def test_bag_info_prints_nanoseconds(tmp_path: Path) -> None:
    """Jazzy's bag info shows all nine fraction digits of durations and time points."""
    path = tmp_path / 'ns'
    start = 1_700_000_000 * 10**9 + 123_456_789
    with bag.BagRecorder(path) as recorder:
        recorder.add_topic('/a', 'help_msgs/msg/Conflict')
        recorder.write('/a', serialize_message(Conflict()), start)
        recorder.write('/a', serialize_message(Conflict()), start + 1_000_000_007)
    text = bag.format_info(bag.read_info(path))
    assert 'Duration:          1.000000007s\n' in text
    assert re.search(r'Start: +\w{3} [ \d]\d 2023 \d\d:\d\d:\d\d\.123456789 '
                     r'\(1700000000\.123456789\)\n', text), text
    assert '.123456796 (1700000001.123456796)\n' in text  # End


def test_play_topic_selection_and_remap_rules() -> None:
    from ros2_lite.bag_ros import parse_remaps, select_topics

    names = ['/a/requests', '/a/conflicts', '/b/requests', '/clock']
    assert select_topics(names) == names
    assert select_topics(names, topics=['a/requests'], regex='^/b/') == [
        '/a/requests', '/b/requests']
    assert select_topics(names, exclude_topics=['/clock'], exclude_regex='conflicts') == [
        '/a/requests', '/b/requests']
    assert parse_remaps(['a/requests:=/help/requests', '/x:=y']) == {
        '/a/requests': '/help/requests', '/x': '/y'}
    for bad in ('no_rule', ':=/x', 'node:/a:=/b'):
        with pytest.raises(CliError):
            parse_remaps([bad])


def test_bag_recorder_errors(tmp_path: Path) -> None:
    with pytest.raises(CliError, match='already exists'):
        bag.BagRecorder(tmp_path)
    with pytest.raises(CliError, match='unknown storage'):
        bag.BagRecorder(tmp_path / 'x', storage='rosbag1')
    with bag.BagRecorder(tmp_path / 'y') as recorder:
        with pytest.raises(CliError):
            recorder.add_topic('/a', 'nopkg_xyz/msg/Nope')
        with pytest.raises(CliError, match='not added'):
            recorder.write('/b', b'', 0)
    with pytest.raises(CliError, match='does not exist'):
        bag.read_info(tmp_path / 'missing')
    (tmp_path / 'half').mkdir()
    with pytest.raises(CliError, match='no metadata.yaml'):
        bag.read_info(tmp_path / 'half')


# ----------------------------------------------------------------------------- CLI errors


def test_console_script_is_registered() -> None:
    scripts = {ep.name: ep.value for ep in entry_points(group='console_scripts')}
    assert scripts.get('ros2') == 'ros2_lite.cli:main'


def test_help_lists_the_commands(ros2) -> None:
    result = ros2('--help')
    assert result.returncode == 0
    for command in ('topic', 'node', 'service', 'interface', 'bag'):
        assert command in result.stdout
    verb_help = ros2('bag', 'record', '-h')
    assert verb_help.returncode == 0 and '--storage' in verb_help.stdout
    bare = ros2('topic')
    assert bare.returncode == 0 and 'echo' in bare.stdout


@pytest.mark.parametrize('args', [
    ('launch', 'x'),
    ('topic', 'frobnicate'),
    ('topic', 'pub', '/x', 'help_msgs/msg/NoSuchType', '{}'),
    ('topic', 'pub', '/x', 'help_msgs/msg/Conflict', '{cell: [1'),
    ('topic', 'pub', '/x', 'help_msgs/msg/Conflict', '{no_field: 1}'),
    ('topic', 'echo', '/x', 'nopkg_xyz/msg/Foo'),
    ('service', 'call', '/x', 'std_srvs/srv/Nope'),
    ('interface', 'show', 'help_msgs/msg/Nope'),
    ('bag', 'info', '/nonexistent/bag'),
    ('bag', 'play', '/nonexistent/bag'),
    ('topic', 'echo', '--qos-reliability', 'sometimes', '/x'),
    ('topic', 'echo', '/x', '--filter', 'm.data =='),
    ('param', 'load', '/x', '/nonexistent/params.yaml'),
])
def test_bad_input_gives_one_line_error(ros2, args: tuple[str, ...]) -> None:
    result = ros2(*args, timeout=20)
    assert result.returncode != 0
    assert 'Traceback' not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'error' in lines[0], result.stderr


def test_interface_show_cli(ros2) -> None:
    result = ros2('interface', 'show', 'help_msgs/msg/HelpOffer')
    assert result.returncode == 0
    assert 'int32 tau_help' in result.stdout and 'uint8 PLAN_TIMEOUT=3' in result.stdout
    piped = ros2('interface', 'show', '-', '--no-comments', stdin='help_msgs/GridCell\n')
    assert piped.returncode == 0 and piped.stdout == 'int32 x\nint32 y\n'


def test_interface_list_and_package_cli(ros2) -> None:
    listing = ros2('interface', 'list')
    assert listing.returncode == 0, listing.stderr
    lines = listing.stdout.splitlines()
    assert lines[0] == 'Messages:' and 'Services:' in lines and 'Actions:' in lines
    services = lines.index('Services:')
    assert '    help_msgs/msg/HelpOffer' in lines[:services]
    assert '    std_srvs/srv/SetBool' in lines[services:]
    only = ros2('interface', 'list', '--only-srvs').stdout.splitlines()
    assert only[0] == 'Services:' and 'Messages:' not in only
    package = ros2('interface', 'package', 'help_msgs')
    assert package.returncode == 0
    names = package.stdout.splitlines()
    assert 'help_msgs/msg/HelpRequest' in names and 'help_msgs/srv/PlanPath' in names
    assert names == sorted(names) and len(names) == len(set(names))
    unknown = ros2('interface', 'package', 'no_such_pkg')
    assert unknown.returncode == 1 and "Unknown package 'no_such_pkg'" in unknown.stderr


def test_bag_info_cli(ros2, tmp_path: Path) -> None:
    _write_requests(tmp_path / 'trial', 'sqlite3')
    result = ros2('bag', 'info', str(tmp_path / 'trial'))
    assert result.returncode == 0
    assert 'Storage id:        sqlite3' in result.stdout and 'Count: 5' in result.stdout
    names = ros2('bag', 'info', '-t', str(tmp_path / 'trial'))
    assert names.returncode == 0 and names.stdout == '/help/requests\n/robot1/conflicts\n'
    exists = ros2('bag', 'record', '-o', str(tmp_path / 'trial'), '/x')
    assert exists.returncode == 1 and 'already exists' in exists.stderr


def test_a_real_ros2_on_path_takes_precedence(tmp_path: Path, ros_env: dict) -> None:
    import os
    import subprocess
    import sys

    script = Path(sys.executable).parent / 'ros2'
    assert script.is_file()
    fake = tmp_path / 'bin' / 'ros2'
    fake.parent.mkdir()
    fake.write_text('#!/bin/sh\n# stands in for a ros2cli install\necho "REAL $@"\n')
    fake.chmod(0o755)
    env = dict(ros_env, PATH=f"{script.parent}{os.pathsep}{fake.parent}{os.pathsep}"
               f"{ros_env['PATH']}")
    result = subprocess.run([str(script), 'topic', 'list'], env=env, capture_output=True,
                            text=True, timeout=20)
    assert result.stdout.strip() == 'REAL topic list'
    env['ROS2_LITE_FORCE'] = '1'
    kept = subprocess.run([str(script), '--help'], env=env, capture_output=True, text=True,
                          timeout=20)
    assert 'ros2_lite' in kept.stdout
