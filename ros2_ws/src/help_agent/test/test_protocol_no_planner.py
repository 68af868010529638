"""Robots without a planner: clear declines, a clear failure report, a retry, bad parameters.

Two robot processes and no planner node: the forklift cannot price an offer and must decline
with the reason instead of staying silent; the requester must report that no feasible offer
came, retry once (attempt 1) and give up.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

from warehouse_experiments.harness.fleet_client import FleetClient  # noqa: E402

ROBOTS = {
    "np_picker": ["-p", "robot_type:=mobile_picker", "-p",
                  "capabilities:=can navigate; cannot lift pallets", "-p", "start_cell:=[7,3]",
                  "-p", "max_attempts:=2", "-p", "retry_delay:=0.5", "-p", "bidding_window:=8.0"],
    "np_forklift": ["-p", "start_cell:=[0,9]", "-p", "planner_service:=/no_planner/plan_path"],
}


def _wait_for_peers(client, robots) -> None:
    """Until each robot sees the other (a reset reports the view; changes come as events)."""
    client.reset(list(robots), timeout=60)

    def settled() -> bool:
        for robot in robots:
            seen = [e for e in client.robot_events(robot) if e.get("event") in ("reset", "peers")]
            view = seen[-1].get("peers", seen[-1].get("live")) if seen else None
            if view is None or set(view) != set(robots) - {robot}:
                return False
        return True

    client.wait_for(settled, 60, "each robot to see the other")


@pytest.fixture(scope="module")
def client(tmp_path_factory, ros_domain):
    tmp = tmp_path_factory.mktemp("no_planner")
    domain = ros_domain
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    procs = {}
    for robot, args in ROBOTS.items():
        procs[robot] = subprocess.Popen(
            [sys.executable, "-m", "help_agent.robot_node", "--ros-args", "-r",
             f"__ns:=/{robot}", *args], env=env, stdout=(tmp / f"{robot}.log").open("w"),
            stderr=subprocess.STDOUT)
    c = FleetClient(ROBOTS, domain_id=domain, node_name="no_planner_test")
    try:
        c.wait_for_robots(timeout=60)
        _wait_for_peers(c, ROBOTS)
        yield c
        assert not [e for e in c.events if e.get("event") == "callback_error"]
    finally:
        c.close()
        for proc in procs.values():
            proc.send_signal(2)
        for robot, proc in procs.items():
            try:
                assert proc.wait(timeout=10) == 0, (tmp / f"{robot}.log").read_text()
            except subprocess.TimeoutExpired:
                proc.kill()
                raise
            assert "Traceback" not in (tmp / f"{robot}.log").read_text()


def test_dead_planner_means_a_decline_with_reason_and_a_reported_retry(client):
    client.raise_conflict("np_picker", "np-1", (7, 4))
    request = client.request_of("np_picker")
    decline = client.wait_for(lambda: client.answers(request.request_id).get("np_forklift"),
                              10, "the forklift's answer")
    assert not decline.can_help and "planner service" in decline.decline_reason
    reports = client.wait_for(lambda: client.robot_events("np_picker", "no_feasible_offer")
                              if len(client.robot_events("np_picker", "no_feasible_offer")) >= 2
                              else None, 20, "two failed rounds")
    assert "np_forklift: planner service /no_planner/plan_path is not available" in \
        reports[0]["text"]
    assert [r["will_retry"] for r in reports] == [True, False]
    attempts = [m.attempt for _, m in client.requests if m.request_id == request.request_id]
    assert attempts == [0, 1]                        # same request id, next attempt
    assert client.states["np_picker"].status == "blocked"


def test_bad_parameters_are_refused_with_a_reason(client):
    with pytest.raises(ValueError, match="not a free cell"):
        client.set_params("np_forklift", start_cell=[2, 2])          # a rack
    with pytest.raises(ValueError, match="unknown region 'nowhere'"):
        client.set_params("np_forklift", tasks=["F(nowhere)"])
    with pytest.raises(ValueError, match="strategy"):
        client.set_params("np_forklift", strategy="cheapest")
    with pytest.raises(ValueError, match="read-only"):
        client.set_params("np_forklift", robot_id="other")
    with pytest.raises(ValueError, match="start_cell must be"):
        client.set_params("np_forklift", start_cell=[1, 2, 3])
    before = client.states["np_forklift"].plan_revision
    client.set_params("np_forklift", start_cell=[1, 9])               # a valid change resets
    client.wait_for(lambda: client.states["np_forklift"].plan_revision > before and
                    (client.states["np_forklift"].cell.x, client.states["np_forklift"].cell.y)
                    == (1, 9), 10, "the reset to the new start cell")


@pytest.fixture
def node_context():
    """An in-process rclpy context on a private domain (the node under test has no peers)."""
    import rclpy

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from warehouse_testing.domains import allocate

    lease = allocate()                 # a domain of its own: the node under test has no peers
    created = []

    def make(*params: str, test_faults: bool = False):
        from help_agent.robot_node import RobotNode

        args = ["robot_node", "--ros-args", "-r", "__ns:=/np_unit", *params]
        rclpy.init(args=args, domain_id=lease.domain_id)
        created.append(True)
        return RobotNode(test_faults=test_faults)

    try:
        yield make
    finally:
        if created:
            rclpy.try_shutdown()
        lease.release()


def test_malformed_messages_are_dropped_and_a_callback_failure_is_reported(node_context):
    from help_msgs.msg import HelpConfirmation, HelpOffer, HelpRequest

    node = node_context("-p", "planner_service:=/no_planner/plan_path")
    seen: list[tuple[str, dict]] = []
    original = node._event

    def record(kind, **data):
        seen.append((kind, data))
        original(kind, **data)

    node._event = record
    try:
        node._on_request(HelpRequest(request_id="r-1", requester_id="x/y"))
        node._on_confirmation(HelpConfirmation(request_id="r-1", requester_id="mobile_1",
                                               helper_id="np_unit"))          # decision 0
        node._on_offer(HelpOffer(request_id="r-1", helper_id="f1", can_help=True, tau_help=-3))
        assert node.drops.total == 3 and node.guard_failures == 0
        dropped = [d for k, d in seen if k == "dropped"]
        assert [d["reason"].split()[0] for d in dropped] == ["requester_id", "decision",
                                                             "tau_help"]

        def broken(_msg):
            raise RuntimeError("boom")

        assert node._guarded("test/topic", broken)(None) is None
        assert node.guard_failures == 1
        errors = [d for k, d in seen if k == "callback_error"]
        assert errors and errors[0]["callback"] == "test/topic" and "boom" in errors[0]["error"]
    finally:
        node.destroy_node()


def test_fault_parameters_need_the_test_flag(node_context):
    with pytest.raises(SystemExit, match="test fault parameters"):
        node_context("-p", "test_offer_delay:=1.0")


def test_event_log_and_fault_parameters_are_read_only(node_context, tmp_path):
    node = node_context("-p", f"event_log:={tmp_path / 'events.jsonl'}",
                        "-p", "test_drop_confirmations:=1", test_faults=True)
    try:
        from rclpy.parameter import Parameter

        for name, value in (("event_log", str(tmp_path / "other")),
                            ("test_drop_confirmations", 0)):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and "read-only" in result.reason
        assert (tmp_path / "events.jsonl").read_text().count('"event": "started"') == 1
    finally:
        node.destroy_node()
