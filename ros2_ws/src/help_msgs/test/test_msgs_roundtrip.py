"""Every help_msgs interface crosses a process boundary over DDS with all fields intact."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy

from warehouse_testing import (
    ProcessGroup,
    TestNode,
    matched,
    predicate,
    republishing,
    wait_for,
)

PEER = Path(__file__).with_name("roundtrip_peer.py")
_spec = importlib.util.spec_from_file_location("roundtrip_peer", PEER)
peer = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(peer)


@pytest.fixture(scope="module")
def peer_process(ros_env, tmp_path_factory):
    """The echo peer in its own process; its exit status and log are checked at the end."""
    group = ProcessGroup(tmp_path_factory.mktemp("roundtrip"), ros_env)
    process = group.start("roundtrip_peer", [sys.executable, str(PEER)])
    wait_for(None, predicate("the peer printed ready", lambda: "ready" in process.log_text(),
                             seen=process.log_tail), timeout=60, processes=[process])
    yield process
    group.stop()
    group.assert_healthy()


@pytest.fixture
def node(peer_process, ros_domain):
    with TestNode(ros_domain, "roundtrip_test") as test_node:
        yield test_node
        test_node.check()


pytestmark = pytest.mark.multiprocess


def test_filler_sets_every_field_to_a_non_default_value():
    for name in peer.MESSAGE_TYPES:
        cls = peer.message_class(f"help_msgs/{name}")
        filled = peer.fill(cls(), 3)
        for field in cls.get_fields_and_field_types():
            assert getattr(filled, field) != getattr(cls(), field), f"{name}.{field}"


@pytest.mark.parametrize("name", peer.MESSAGE_TYPES)
def test_message_round_trip(node, name):
    cls = peer.message_class(f"help_msgs/{name}")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    received = []
    subscription = node.node.create_subscription(cls, f"/roundtrip/out/{name}",
                                                 received.append, qos)
    publisher = node.node.create_publisher(cls, f"/roundtrip/in/{name}", qos)
    sent = peer.fill(cls(), 5)
    wait_for(node, matched(publisher), matched(subscription), timeout=60)
    # sent again each second until echoed: our side being matched does not prove that the
    # peer's reader and echo writer have matched us too (a volatile copy before that is lost)
    wait_for(node, republishing(predicate(f"the echo of {name}", lambda: bool(received)),
                                [(publisher, sent)]), timeout=60)
    assert all(echo == sent for echo in received)


def test_plan_path_service_round_trip(node):
    from help_msgs.srv import PlanPath

    client = node.node.create_client(PlanPath, "/roundtrip/plan_path")
    assert client.wait_for_service(timeout_sec=60.0)
    future = client.call_async(peer.fill(PlanPath.Request(), 7))
    wait_for(node, predicate("the PlanPath answer", future.done), timeout=60)
    response = future.result()
    expected = peer.fill(PlanPath.Response(), 8)
    expected.status = "optimal"  # the peer's verdict that the request arrived intact
    assert response == expected
