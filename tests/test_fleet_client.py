"""FleetClient surfaces its callback failures instead of turning them into timeouts, and its
readiness check names what is not wired yet.

The test's writers are matched on the test's side only, so each message is sent again until the
client shows it arrived (republishing): a first copy may reach a reader that has not matched yet.
"""

from __future__ import annotations

import time

import pytest
from std_msgs.msg import String

from help_common import names
from help_common.qos import EVENTS_QOS, STATE_QOS
from help_msgs.msg import RobotState
from warehouse_experiments.harness.fleet_client import FleetClient, FleetClientError
from warehouse_testing import predicate, republishing, wait_for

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
    failed = predicate("the client recorded a callback error", lambda: client.errors)
    wait_for(ros_node, republishing(failed, [(pub, RobotState(robot_id="r1"))]), timeout=60)
    start = time.monotonic()
    with pytest.raises(FleetClientError, match="KeyError: 'bug handling r1'"):
        client.wait_for(lambda: client.states, timeout=60, what="r1's state")
    assert time.monotonic() - start < 30, "the error must not wait for the deadline"
    with pytest.raises(FleetClientError):        # and stays raised
        client.wait_for(lambda: True, timeout=1, what="anything")


def test_an_event_that_is_not_json_is_an_error(client, ros_node):
    pub = ros_node.node.create_publisher(String, names.robot_topic("r1", names.EVENTS),
                                         EVENTS_QOS)
    failed = predicate("the client recorded a callback error", lambda: client.errors)
    wait_for(ros_node, republishing(failed, [(pub, String(data="{not json"))]), timeout=60)
    with pytest.raises(FleetClientError, match="not JSON"):
        client.wait_for(lambda: client.events, timeout=60, what="an event")


def test_a_healthy_client_records_and_closes_cleanly(client, ros_node):
    pub = ros_node.node.create_publisher(String, names.robot_topic("r1", names.EVENTS),
                                         EVENTS_QOS)
    recorded = predicate("the client recorded the event", lambda: client.events)
    ready = String(data='{"robot": "r1", "event": "ready"}')
    wait_for(ros_node, republishing(recorded, [(pub, ready)]), timeout=60)
    client.wait_ready(["r1"], since=0.0, timeout=60)
    client.check()


def test_unwired_names_each_missing_endpoint_until_it_appears(client, ros_node):
    gaps = client.unwired()
    assert f"r1 not subscribed to {names.HELP_REQUESTS}" in gaps
    for topic in (names.OFFERS, names.ACKS, names.CONFIRMATIONS, names.EVENTS):
        assert f"no writer on {names.robot_topic('r1', topic)}" in gaps
    assert f"no reader of {names.robot_topic('r1', names.CONFLICTS)}" in gaps
    with pytest.raises(TimeoutError, match="still missing: .*no writer on /r1/"):
        client.wait_for_wiring(timeout=0.3)

    events = names.robot_topic("r1", names.EVENTS)
    ros_node.node.create_publisher(String, events, EVENTS_QOS)
    wait_for(ros_node, predicate(f"the client sees the writer on {events}",
                                 lambda: f"no writer on {events}" not in client.unwired(),
                                 lambda: "; ".join(client.unwired())), timeout=30)
    assert f"no writer on {names.robot_topic('r1', names.OFFERS)}" in client.unwired()
