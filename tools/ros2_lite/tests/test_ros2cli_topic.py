"""`ros2 topic/node/service` against live stand-in nodes (fleet_helper.py) over DDS."""

from __future__ import annotations

import re
import signal
import time

import pytest


@pytest.fixture(scope='module')
def fleet(start):
    """Publishes /help/requests (10 Hz), /chatter, latched /robot1/state; serves SetBool."""
    return start(helper=True)


def test_topic_list_shows_names_and_types(ros2, fleet) -> None:
    result = ros2('topic', 'list', '-t')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert '/help/requests [help_msgs/msg/HelpRequest]' in lines
    assert '/chatter [std_msgs/msg/String]' in lines
    assert '/robot1/state [help_msgs/msg/RobotState]' in lines
    assert lines == sorted(lines)
    plain = ros2('topic', 'list')
    assert '/help/requests' in plain.stdout.splitlines()


def test_echo_once_prints_a_help_request_as_yaml(ros2, fleet, parse_echo,
                                                 expected_request) -> None:
    result = ros2('topic', 'echo', '/help/requests', '--once')
    assert result.returncode == 0, result.stderr
    assert result.stdout.endswith('\n---\n')
    assert 'conflict_cell:\n  x: ' in result.stdout
    assert 'required_capabilities:\n- lift pallets\n- navigate\n' in result.stdout
    docs = parse_echo(result.stdout)
    assert len(docs) == 1
    msg = docs[0]
    assert msg['header']['frame_id'] == 'map' and msg['header']['stamp']['sec'] > 0
    want = expected_request(msg['attempt'])
    assert {k: msg[k] for k in want} == want


def test_echo_gets_latched_state_by_adapting_qos(ros2, fleet, parse_echo) -> None:
    # The state was published once at start-up, transient local: a volatile
    # subscription would never see it.
    result = ros2('topic', 'echo', '/robot1/state', '--once', '--timeout', '15')
    assert result.returncode == 0, result.stderr
    state = parse_echo(result.stdout)[0]
    assert state['robot_id'] == 'robot1' and state['cell'] == {'x': 2, 'y': 5}
    assert state['plan'] == [{'x': 2, 'y': 5}, {'x': 3, 'y': 5}]
    assert state['task_specs'] == ['F[0,20] at(dock)']


def test_echo_with_type_qos_and_field(ros2, fleet) -> None:
    result = ros2('topic', 'echo', '/chatter', 'std_msgs/String', '--once',
                  '--qos-reliability', 'best_effort', '--field', 'data')
    assert result.returncode == 0, result.stderr
    assert re.fullmatch(r'hello \d+\n---\n', result.stdout), result.stdout


def test_topic_info_verbose(ros2, fleet) -> None:
    result = ros2('topic', 'info', '/help/requests', '-v')
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert out.startswith('Type: help_msgs/msg/HelpRequest\n\nPublisher count: 1\n\n')
    assert 'Node name: fake_fleet' in out and 'Reliability: RELIABLE' in out
    assert re.search(r'Topic type hash: RIHS01_[0-9a-f]{64}', out)
    assert 'Subscription count: 0' in out
    unknown = ros2('topic', 'info', '/no/such/topic', '--spin-time', '0.5')
    assert unknown.returncode == 1 and "Unknown topic '/no/such/topic'" in unknown.stderr


def test_topic_hz_measures_the_rate(start, fleet) -> None:
    hz = start('topic', 'hz', '/chatter')
    assert hz.wait_for(lambda lines: sum('average rate' in x for x in lines) >= 2, 30), (
        hz.stdout + hz.stderr)
    assert hz.stop(signal.SIGINT) == 0
    rates = [float(x.split(':')[1]) for x in hz.lines if x.startswith('average rate:')]
    assert 6.0 < rates[-1] < 14.0, rates  # published at 10 Hz on a busy machine
    assert re.search(r'\tmin: [\d.]+s max: [\d.]+s std dev: [\d.]+s window: \d+', hz.stdout)
    assert 'Traceback' not in hz.stderr


def test_pub_once_delivers_a_conflict(ros2, fleet) -> None:
    result = ros2('topic', 'pub', '--once', '/robot1/conflicts', 'help_msgs/msg/Conflict',
                  '{header: auto, conflict_id: c-42, robot_id: robot1, cell: {x: 3, y: 4}, '
                  'confidence: 0.75, duration: 5}')
    assert result.returncode == 0, result.stderr
    assert 'publishing #1: help_msgs.msg.Conflict(' in result.stdout
    assert fleet.wait_for(lambda lines: any('c-42' in x for x in lines), 10)
    got = next(r for r in fleet.records() if r.get('conflict_id') == 'c-42')
    assert got['cell'] == [3, 4] and got['duration'] == 5 and got['robot_id'] == 'robot1'
    assert got['confidence'] == pytest.approx(0.75)
    assert abs(got['stamp_sec'] - time.time()) < 60  # 'auto' stamped the header


def test_pub_times_at_a_rate(ros2, fleet) -> None:
    result = ros2('topic', 'pub', '-r', '10', '-t', '3', '/robot1/conflicts',
                  'help_msgs/Conflict', '{conflict_id: burst}')
    assert result.returncode == 0, result.stderr
    # the publisher has exited after its three messages: nothing more can arrive
    assert result.stdout.count('publishing #') == 3, result.stdout
    assert fleet.wait_for(lambda lines: sum('"burst"' in x for x in lines) >= 3, 10)
    assert sum(r.get('conflict_id') == 'burst' for r in fleet.records()) == 3


def test_node_and_service_lists(ros2, fleet) -> None:
    nodes = ros2('node', 'list')
    assert nodes.returncode == 0 and '/fake_fleet' in nodes.stdout.splitlines()
    assert not any(n.startswith('/_ros2cli') for n in nodes.stdout.splitlines())
    services = ros2('service', 'list', '-t')
    lines = services.stdout.splitlines()
    assert '/set_flag [std_srvs/srv/SetBool]' in lines
    assert '/trigger [std_srvs/srv/Trigger]' in lines


def test_service_calls(ros2, fleet) -> None:
    result = ros2('service', 'call', '/set_flag', 'std_srvs/srv/SetBool', '{data: true}')
    assert result.returncode == 0, result.stderr
    assert 'requester: making request: std_srvs.srv.SetBool_Request(data=True)' in result.stdout
    assert "SetBool_Response(success=True, message='flag set to True')" in result.stdout
    trigger = ros2('service', 'call', '/trigger', 'std_srvs/Trigger')
    assert "Trigger_Response(success=True, message='triggered')" in trigger.stdout


def test_ctrl_c_while_waiting_exits_cleanly(start, fleet) -> None:
    echo = start('topic', 'echo', '/not/published/yet')
    assert echo.wait_for(lambda _lines: 'does not appear' in echo.stderr, 20), echo.stderr
    assert echo.stop(signal.SIGINT) == 0
    assert 'Traceback' not in echo.stderr


def test_node_info_lists_endpoints_by_section(ros2, fleet) -> None:
    result = ros2('node', 'info', 'fake_fleet')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == '/fake_fleet'
    sections = ['  Subscribers:', '  Publishers:', '  Service Servers:', '  Service Clients:',
                '  Action Servers:', '  Action Clients:']
    where = [lines.index(s) for s in sections]
    assert where == sorted(where)
    subscribers = lines[where[0] + 1:where[1]]
    publishers = lines[where[1] + 1:where[2]]
    servers = lines[where[2] + 1:where[3]]
    assert '    /robot1/conflicts: help_msgs/msg/Conflict' in subscribers
    assert '    /help/requests: help_msgs/msg/HelpRequest' in publishers
    assert '    /chatter: std_msgs/msg/String' in publishers
    assert '    /set_flag: std_srvs/srv/SetBool' in servers
    assert '    /fake_fleet/get_parameters: rcl_interfaces/srv/GetParameters' in servers
    assert lines[where[3] + 1] == ''  # an empty section is one empty line, as in Jazzy


def test_topic_type(ros2, fleet) -> None:
    result = ros2('topic', 'type', '/robot1/state')
    assert (result.returncode, result.stdout) == (0, 'help_msgs/msg/RobotState\n')


def test_echo_csv_filter_no_arr_no_str(ros2, fleet) -> None:
    csv = ros2('topic', 'echo', '/help/requests', '--once', '--csv')
    assert csv.returncode == 0, csv.stderr
    line = csv.stdout.rstrip('\n')
    assert '\n' not in line and '---' not in csv.stdout
    sec, nanosec, frame_id = line.split(',')[:3]  # the header comes first, flattened
    assert int(sec) > 0 and 0 <= int(nanosec) < 10**9 and frame_id == 'map'
    assert ',req-' in line and ',lift pallets,navigate,' in line
    # The filter sees what is printed: here the --field value.
    cell = ros2('topic', 'echo', '/help/requests', '--once', '--csv', '--field',
                'conflict_cell', '--filter', 'm.x % 2 == 1')
    assert cell.returncode == 0, cell.stderr
    x, y = (int(v) for v in cell.stdout.split(','))
    assert x % 2 == 1 and 0 <= y < 10
    short = ros2('topic', 'echo', '/help/requests', '--once', '--no-arr', '--no-str',
                 '--filter', 'm.attempt % 3 == 1')
    assert short.returncode == 0, short.stderr
    assert "required_capabilities: '<sequence type: string, length: 2>'" in short.stdout
    assert "request_id: '<string length: <" in short.stdout
    assert 'conflict_cell:\n  x: ' in short.stdout and short.stdout.endswith('---\n')
    attempt = int(re.search(r'^attempt: (\d+)$', short.stdout, re.M).group(1))
    assert attempt % 3 == 1


def test_echo_timeout_ends_normally(ros2, fleet) -> None:
    began = time.monotonic()
    result = ros2('topic', 'echo', '/chatter', '--timeout', '1', '--filter', 'False')
    assert (result.returncode, result.stdout) == (0, ''), result.stderr
    assert time.monotonic() - began < 10
