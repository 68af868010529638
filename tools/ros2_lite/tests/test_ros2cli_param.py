"""`ros2 param` against a live node with declared parameters (fleet_helper.py --params).

The tests run in file order and share one node: get before set, dump/load last.
"""

from __future__ import annotations

import time

import pytest
import yaml

from ros2_lite.session import Session

NODE = '/fake_fleet'
BUILTIN = ['start_type_description_service', 'use_sim_time']  # every rclpy node has them


@pytest.fixture(scope='module')
def fleet(start):
    """fake_fleet with the PARAMS of fleet_helper declared ('mode' and 'capacity' checked)."""
    return start('--params', '--no-publish', helper=True)


def test_list_one_node(ros2, fleet, declared_params) -> None:
    result = ros2('param', 'list', NODE)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == [f'  {n}' for n in sorted([*declared_params, *BUILTIN])]
    typed = ros2('param', 'list', 'fake_fleet', '--param-type', '--filter', 'limits')
    assert typed.stdout == ('  limits.lift_height (type: double)\n'
                            '  limits.payload_kg (type: integer)\n'), typed.stderr


def test_list_all_nodes_waits_for_every_peer(ros2, fleet, start, ros_env) -> None:
    second = start('--no-publish', '--name', 'fake_fleet_2', helper=True)
    result = ros2('param', 'list')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert f'{NODE}:' in lines and f'{NODE}_2:' in lines, (result.stdout, result.stderr)
    assert lines[lines.index(f'{NODE}:') + 1] == '  capacity'
    assert not any(line.startswith('/_ros2cli') for line in lines)
    # The same graph wait from the library: names it is told about end the wait at once,
    # names that never come end it at the deadline.
    with Session(handle_signals=False, domain_id=int(ros_env['ROS_DOMAIN_ID'])) as session:
        began = time.monotonic()
        assert session.wait_for_graph(names=[NODE, f'{NODE}_2', '/set_flag'])
        assert time.monotonic() - began < 4.0
        began = time.monotonic()
        assert not session.wait_for_graph(names=['/no_such_node'], deadline=0.5)
        assert 0.4 < time.monotonic() - began < 2.0
    second.stop()


def test_get_prints_type_and_value(ros2, fleet) -> None:
    result = ros2('param', 'get', NODE, 'zones')
    assert result.returncode == 0, result.stderr
    assert result.stdout == "String values are: ['dock', 'aisle 3']\n"
    missing = ros2('param', 'get', NODE, 'no_such_param')
    assert missing.returncode == 1 and missing.stdout == 'Parameter not set.\n'
    nobody = ros2('param', 'get', '/no_such_node', 'x')
    assert nobody.returncode == 1 and 'Node not found' in nobody.stderr


def test_set_parses_yaml_and_reports_rejections(ros2, fleet) -> None:
    done = ros2('param', 'set', NODE, 'capacity', '5')
    assert (done.returncode, done.stdout) == (0, 'Set parameter successful\n'), done.stderr
    bad = ros2('param', 'set', NODE, 'mode', 'bogus')  # rejected by the node's callback
    assert bad.returncode == 1 and bad.stdout == ''
    assert bad.stderr == 'Setting parameter failed: mode must be one of auto, manual\n'
    list_value = ros2('param', 'set', NODE, 'zones', '[dock, ramp]')  # YAML: a string array
    assert list_value.returncode == 0, list_value.stderr


def test_dump_then_load(ros2, fleet, tmp_path) -> None:
    dump = ros2('param', 'dump', 'fake_fleet')
    assert dump.returncode == 0, dump.stderr
    assert dump.stdout.startswith(f'{NODE}:\n  ros__parameters:\n    capacity: 5\n')
    values = yaml.safe_load(dump.stdout)[NODE]['ros__parameters']
    assert values['limits'] == {'lift_height': 2.5, 'payload_kg': 800}
    assert values['enabled'] is True and values['zones'] == ['dock', 'ramp']
    assert values['robot_name'] == 'robot1' and values['use_sim_time'] is False

    values['capacity'] = 7
    values['limits']['lift_height'] = 3.0
    del values['start_type_description_service']  # read-only: a set would fail
    values['mode'] = 'sideways'  # rejected: the other parameters are still set
    del values['max_speed']  # comes from '/**' (the node's own entry would override it)
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'max_speed': 0.5}},
                                    NODE: {'ros__parameters': values}}))
    load = ros2('param', 'load', NODE, str(path))  # '/**' applies by default (Jazzy)
    assert load.returncode == 1
    assert 'Set parameter capacity successful\n' in load.stdout
    assert 'Set parameter limits.lift_height successful\n' in load.stdout
    assert 'Set parameter max_speed successful\n' in load.stdout
    assert load.stderr == 'Set parameter mode failed: mode must be one of auto, manual\n'
    again = yaml.safe_load(ros2('param', 'dump', NODE).stdout)[NODE]['ros__parameters']
    assert again['capacity'] == 7 and again['limits']['lift_height'] == 3.0
    assert again['max_speed'] == 0.5 and again['mode'] == 'auto'
