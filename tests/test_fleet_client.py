"""FleetClient surfaces its callback failures instead of turning them into timeouts."""

from __future__ import annotations

import time

import pytest
from std_msgs.msg import String

from help_common import names
from help_common.qos import EVENTS_QOS, STATE_QOS
from help_msgs.msg import RobotState
from warehouse_experiments.harness.fleet_client import FleetClient, FleetClientError
from warehouse_testing import matched, wait_for

pytestmark = pytest.mark.multiprocess


@pytest.fixture
def client(ros_domain):
    fleet = FleetClient(["r1"], domain_id=ros_domain, node_name="fleet_client_test")
    yield fleet
    fleet.close()


def test_a_failing_callback_fails_the_next_wait_at_once(client, ros_node):
    def broken(robot: str, msg: RobotState) -> None:
        raise KeyError(f"bug handling {robot}")

    client._state = broken                      # the state callback now has a bug
    pub = ros_node.node.create_publisher(RobotState, names.robot_topic("r1", names.STATE),
                                         STATE_QOS)
    wait_for(ros_node, matched(pub), timeout=30)
    pub.publish(RobotState(robot_id="r1"))
    start = time.monotonic()
    with pytest.raises(FleetClientError, match="KeyError: 'bug handling r1'"):
        client.wait_for(lambda: client.states, timeout=60, what="r1's state")
    assert time.monotonic() - start < 30, "the error must not wait for the deadline"
    with pytest.raises(FleetClientError):        # and stays raised
        client.wait_for(lambda: True, timeout=1, what="anything")


def test_an_event_that_is_not_json_is_an_error(client, ros_node):
    pub = ros_node.node.create_publisher(String, names.robot_topic("r1", names.EVENTS),
                                         EVENTS_QOS)
    wait_for(ros_node, matched(pub), timeout=30)
    pub.publish(String(data="{not json"))
    with pytest.raises(FleetClientError, match="not JSON"):
        client.wait_for(lambda: client.events, timeout=60, what="an event")


def test_a_healthy_client_records_and_closes_cleanly(client, ros_node):
    pub = ros_node.node.create_publisher(String, names.robot_topic("r1", names.EVENTS),
                                         EVENTS_QOS)
    wait_for(ros_node, matched(pub), timeout=30)
    pub.publish(String(data='{"robot": "r1", "event": "ready"}'))
    client.wait_ready(["r1"], since=0.0, timeout=60)
    client.check()
