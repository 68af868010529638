"""The `ros2` command against the project's real nodes (issue: ros2 CLI without a full install).

A planner, a mobile picker and a forklift run as separate processes. From the command line we
publish a conflict to the picker (`ros2 topic pub`), see its help request (`ros2 topic echo`),
record the exchange (`ros2 bag record`), count it (`ros2 bag info`) and play it back
(`ros2 bag play`) to a fresh `ros2 topic echo`.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from help_common import names
from help_common.qos import PROTOCOL_QOS
from help_msgs.msg import HelpAck, HelpOffer
from warehouse_bringup import fleet as fleet_launch
from warehouse_testing import (
    ProcessGroup,
    TestNode,
    nodes,
    predicate,
    publishers,
    services,
    subscribers,
    wait_for,
)

pytestmark = pytest.mark.multiprocess

ROS2 = [sys.executable, "-m", "ros2_lite"]
CONFLICT = ("{conflict_id: cli-1, robot_id: picker_1, description: 'A pallet blocks the aisle',"
            " object_type: pallet, cell: {x: 7, y: 2}, confidence: 1.0, detector: cli}")
ROBOTS = ("picker_1", "forklift_1")


@pytest.fixture(scope="module")
def env(ros_env):
    return ros_env


@pytest.fixture(scope="module")
def observer(ros_domain):
    with TestNode(ros_domain, "cli_test_observer") as node:
        yield node


@pytest.fixture(scope="module")
def live_fleet(env, observer, tmp_path_factory):
    spec = fleet_launch.fleet_from_dict({
        "planner": {"enabled": True},
        "simulator": {"enabled": False},
        "defaults": {"bidding_window": 3.0, "horizon": 40},
        "robots": [
            {"id": "picker_1", "robot_type": "mobile_picker", "start_cell": [7, 0],
             "capabilities": "can navigate; cannot lift pallets", "tasks": ["F(shelf_d)"]},
            {"id": "forklift_1", "start_cell": [1, 1], "tasks": ["F(dock_west)"]},
        ],
    }, "cli-test")
    group = ProcessGroup(tmp_path_factory.mktemp("fleet_logs"), env)
    try:
        for process in fleet_launch.processes(spec, python=sys.executable):
            group.start(process.name, process.argv)
        # up = every node in the graph, the planner serving, both robots on the broadcast and
        # the forklift's publisher into the picker's offer inbox created
        wait_for(observer, nodes(*(f"/{r}/{names.ROBOT_NODE_NAME}" for r in ROBOTS)),
                 services(names.PLANNER_SERVICE), subscribers(names.HELP_REQUESTS, 2),
                 publishers(names.robot_topic("picker_1", names.OFFERS), 1),
                 timeout=90, processes=list(group))
        yield group
    finally:
        group.stop()
    group.assert_healthy()


def _ros2(env, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*ROS2, *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def _background(env, *args: str) -> subprocess.Popen:
    return subprocess.Popen([*ROS2, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_conflict_from_the_cli_becomes_a_recorded_help_request(live_fleet, env, observer,
                                                                tmp_path):
    offers: list[HelpOffer] = []
    acks: list[HelpAck] = []
    observer.node.create_subscription(HelpOffer, names.robot_topic("picker_1", names.OFFERS),
                                      offers.append, PROTOCOL_QOS)
    observer.node.create_subscription(HelpAck, names.robot_topic("picker_1", names.ACKS),
                                      acks.append, PROTOCOL_QOS)
    echo = _background(env, "topic", "echo", "/help/requests", "help_msgs/msg/HelpRequest",
                       "--once")
    bag_dir = tmp_path / "exchange"
    record = _background(env, "bag", "record", "-o", str(bag_dir), "/help/requests",
                         "/picker_1/help/offers", "/picker_1/conflicts")
    try:
        # echo + recorder + both robots on the requests; recorder + picker + us on the offers
        wait_for(observer, subscribers(names.HELP_REQUESTS, 4),
                 subscribers(names.robot_topic("picker_1", names.OFFERS), 3),
                 timeout=60, processes=list(live_fleet) + [echo, record])
        # the recorder subscribes to the conflicts once it sees this publisher: wait for both
        # the picker and the recorder before the one publish
        pub = _ros2(env, "topic", "pub", "-w", "2", "--once", "/picker_1/conflicts",
                    "help_msgs/msg/Conflict", CONFLICT)
        assert pub.returncode == 0, pub.stderr
        out, err = echo.communicate(timeout=60)
        assert echo.returncode == 0, err
        assert "requester_id: picker_1" in out
        assert "conflict_cell:\n  x: 7\n  y: 2" in out
        assert "- lift pallets" in out
        # the forklift's offer, then its COMMITTED ack: the ack comes after the picker had the
        # offer, and the recorder was matched on the offer inbox before it was sent
        wait_for(observer, predicate("an offer and a COMMITTED ack to picker_1",
                                     lambda: offers and any(a.result == HelpAck.COMMITTED
                                                            for a in acks),
                                     seen=lambda: f"{len(offers)} offers, {len(acks)} acks"),
                 timeout=90, processes=list(live_fleet))
    finally:
        record.send_signal(signal.SIGINT)
        _, record_err = record.communicate(timeout=30)
    assert record.returncode == 0, record_err
    info = _ros2(env, "bag", "info", str(bag_dir))
    assert info.returncode == 0, info.stderr
    counts = {line.split("Topic: ")[1].split(" |")[0]: int(line.split("Count: ")[1].split()[0])
              for line in info.stdout.splitlines() if "Topic: " in line}
    assert counts["/help/requests"] >= 1
    assert counts.get("/picker_1/conflicts", 0) == 1
    assert counts["/picker_1/help/offers"] >= 1

    # play the recorded conflict back: a fresh echo sees it again, fields intact
    replay_echo = _background(env, "topic", "echo", "/picker_1/conflicts",
                              "help_msgs/msg/Conflict", "--once")
    wait_for(observer, subscribers("/picker_1/conflicts", 2),        # the picker and the echo
             timeout=60, processes=[replay_echo])
    # the player is a new participant: it starts once it matched both readers itself
    play = _ros2(env, "bag", "play", str(bag_dir), "--topics", "/picker_1/conflicts",
                 "--wait-for-subscribers", "60", "--min-subscribers", "2", timeout=90)
    assert play.returncode == 0, play.stderr
    out, err = replay_echo.communicate(timeout=60)
    assert "conflict_id: cli-1" in out and "detector: cli" in out
    shutil.rmtree(bag_dir, ignore_errors=True)


def test_interface_show_and_unknown_type(live_fleet, env):
    shown = _ros2(env, "interface", "show", "help_msgs/msg/HelpOffer")
    assert shown.returncode == 0
    assert "int32 tau_help" in shown.stdout and "uint8 PLAN_OPTIMAL=1" in shown.stdout
    bad = _ros2(env, "topic", "echo", "/help/requests", "help_msgs/msg/NoSuchType", "--once")
    assert bad.returncode != 0
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_node_and_service_lists_show_the_fleet(live_fleet, env):
    """A fresh CLI process discovers the graph on its own: poll it until it lists the fleet
    (a single run may legitimately see a partial graph right after start-up)."""
    last = {}

    def listed(args: tuple[str, ...], wanted: str) -> bool:
        last[args] = _ros2(env, *args).stdout
        return wanted in last[args]

    wait_for(None,
             predicate("service list shows the planner",
                       lambda: listed(("service", "list"), "/planner/plan_path"),
                       seen=lambda: last.get(("service", "list"), "")),
             predicate("topic list -t shows the requests",
                       lambda: listed(("topic", "list", "-t"),
                                      "/help/requests [help_msgs/msg/HelpRequest]"),
                       seen=lambda: last.get(("topic", "list", "-t"), "")),
             timeout=90, processes=list(live_fleet))


if __name__ == "__main__":
    sys.exit(pytest.main([str(Path(__file__))]))
