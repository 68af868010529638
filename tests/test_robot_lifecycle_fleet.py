"""Robot lifecycle over DDS: reset and shutdown during a committed help, parameter validation.

A planner, a mobile picker and two forklifts run as separate processes (no simulator, so a
commitment stays open until the test ends it; ``commit_margin`` is long so it never times out
meanwhile). Every step is observed on the public interface only: protocol topics, RobotState and
the robots' event streams. Expected behaviour is the one documented in
help_agent/docs/protocol.md (commitment lifecycle) and help_common/constants.py.
"""

from __future__ import annotations

import sys
import time

import pytest

from help_common.constants import AckResult, Decision, RobotStatus
from help_common.names import ROBOT_NODE_NAME
from warehouse_bringup import fleet as fleet_launch
from warehouse_experiments.harness.fleet_client import FleetClient
from warehouse_testing import ProcessGroup, nodes, services, wait_for

pytestmark = pytest.mark.multiprocess

PICKER = "mobile_1"
HELPERS = ("forklift_1", "forklift_2")
ROBOTS = (PICKER, *HELPERS)
FLEET = {
    "planner": {"enabled": True},
    "simulator": {"enabled": False},
    "defaults": {"bidding_window": 5.0, "horizon": 40, "commit_margin": 600.0},
    "robots": [
        {"id": PICKER, "robot_type": "mobile_picker", "start_cell": [7, 0],
         "capabilities": "can navigate; cannot lift pallets", "tasks": ["F(shelf_d)"]},
        {"id": "forklift_1", "start_cell": [1, 1], "tasks": ["F(dock_west)"]},
        {"id": "forklift_2", "start_cell": [13, 1], "tasks": ["F(dock_east)"]},
    ],
}
SITE = (7, 2)


@pytest.fixture(scope="module")
def fleet(ros_env, ros_domain, tmp_path_factory):
    """The fleet's processes and a FleetClient; health (exit codes, tracebacks) at the end."""
    env = dict(ros_env, HELP_AUTH_MODE="off")      # this module tests the lifecycle, not auth
    spec = fleet_launch.fleet_from_dict(FLEET, "lifecycle-test")
    group = ProcessGroup(tmp_path_factory.mktemp("lifecycle_logs"), env)
    client = None
    try:
        for process in fleet_launch.processes(spec, python=sys.executable):
            group.start(process.name, process.argv)
        client = FleetClient(ROBOTS, domain_id=ros_domain, node_name="lifecycle_test")
        wait_for(client.node, nodes(*(f"/{r}/{ROBOT_NODE_NAME}" for r in ROBOTS)),
                 services("/planner/plan_path"), timeout=120, processes=list(group),
                 check=client.check)
        client.wait_for_robots(timeout=120)
        yield client, group
    finally:
        if client is not None:
            client.close()
        group.stop()
    group.assert_healthy()


def _committed_session(client: FleetClient, group: ProcessGroup, tag: str,
                       helpers: tuple[str, ...] = HELPERS) -> tuple[str, str]:
    """Reset the live robots, raise a conflict at the picker, wait for a COMMITTED helper."""
    since = time.monotonic()
    live = [PICKER, *helpers]
    client.reset(live, timeout=60)
    client.wait_ready(live, since=since, timeout=120)
    client.clear()
    client.raise_conflict(PICKER, f"lifecycle-{tag}", SITE)
    request = client.request_of(PICKER, timeout=60)
    ack = client.committed(request.request_id, timeout=120)
    assert ack.helper_id in helpers
    _alive(group)
    return request.request_id, ack.helper_id


def _alive(group: ProcessGroup) -> None:
    dead = [f"{p.name}: {p.poll()}\n{p.log_tail()}" for p in group
            if p.poll() is not None and not p.may_exit]
    assert not dead, dead


def _ack(client: FleetClient, request_id: str, helper: str, result: AckResult,
         timeout: float = 60.0):
    return client.wait_for(lambda: next((a for a in client.acks_of(request_id, int(result))
                                         if a.helper_id == helper), None),
                           timeout, f"a {result.name} ack from {helper} for {request_id}")


def _decision(client: FleetClient, request_id: str, helper: str, decision: Decision,
              timeout: float = 60.0):
    return client.wait_for(lambda: next((c for c in client.confs(request_id, helper)
                                         if c.decision == int(decision)), None),
                           timeout, f"a {decision.name} to {helper} for {request_id}")


def test_reset_of_a_committed_helper_fails_its_help_and_is_closed(fleet):
    client, group = fleet
    request_id, helper = _committed_session(client, group, "reset-helper")
    client.reset([helper], timeout=60)
    failed = _ack(client, request_id, helper, AckResult.FAILED)
    assert failed.requester_id == PICKER
    _decision(client, request_id, helper, Decision.CLOSE)
    # the requester re-auctions the failed help (protocol.md: commitment lifecycle)
    client.wait_for(lambda: client.robot_events(PICKER, "reauction"), 60,
                    "a reauction event of the picker")


def test_reset_of_the_requester_cancels_its_award(fleet):
    client, group = fleet
    request_id, helper = _committed_session(client, group, "reset-requester")
    client.reset([PICKER], timeout=60)
    _decision(client, request_id, helper, Decision.CANCEL)
    _ack(client, request_id, helper, AckResult.RELEASED)
    # the helper is free again: its state no longer shows the help
    client.wait_for(lambda: client.states[helper].current_request_id != request_id
                    and not client.states[helper].busy, 60, f"{helper} released")


def test_parameter_validation_over_set_parameters(fleet):
    client, _group = fleet
    robot = "forklift_1"
    refused = {
        "strategy": ("cheapest", "strategy 'cheapest' is not one of"),
        "start_cell": ([2, 2], "is not a free cell"),
        "bidding_window": (0.0, "bidding_window must be > 0"),
        "tasks": (["F(nowhere)"], "nowhere"),
        "llm_backend": ("gpt", "llm_backend 'gpt' is not one of"),
        # read-only after start (declared read-only, or refused by the node)
        "robot_id": ("someone_else", "read-only parameter: robot_id|robot_id is read-only"),
        "planner_service": ("/elsewhere/plan_path",
                            "read-only parameter: planner_service|planner_service is read-only"),
        "state_period": (0.5, "read-only parameter: state_period|state_period is read-only"),
    }
    for name, (value, reason) in refused.items():
        with pytest.raises(ValueError, match=reason.replace("(", r"\(")):
            client.set_params(robot, **{name: value})
    with pytest.raises(ValueError, match="must be"):
        client.set_params(robot, start_cell=[1])
    # the refusals left the robot as it was; a valid change is applied and reported
    since = time.monotonic()
    client.set_params(robot, strategy="closest")
    client.wait_for(lambda: any(e["_received"] >= since and "strategy" in e.get("changed", [])
                                for e in client.robot_events(robot, "parameters")),
                    30, "the parameters event")
    client.set_params(robot, strategy="optimal")


def test_shutdown_of_a_committed_helper_then_of_the_requester(fleet):
    client, group = fleet
    request_id, helper = _committed_session(client, group, "shutdown")
    other = next(h for h in HELPERS if h != helper)

    # the committed helper stops: FAILED to the requester, its last state says offline
    group[helper].stop()
    assert group[helper].returncode == 0, group[helper].log_tail()
    _ack(client, request_id, helper, AckResult.FAILED)
    client.wait_for(lambda: client.states[helper].status == RobotStatus.OFFLINE, 30,
                    f"{helper} offline")

    # the requester re-auctions to the other forklift, then stops: CANCEL to that helper
    client.wait_for(lambda: any(a.helper_id == other and a.result == AckResult.COMMITTED
                                for a in client.acks_of(request_id)), 120,
                    f"{other} committed after the re-auction")
    group[PICKER].stop()
    assert group[PICKER].returncode == 0, group[PICKER].log_tail()
    _decision(client, request_id, other, Decision.CANCEL)
    client.wait_for(lambda: client.states[PICKER].status == RobotStatus.OFFLINE, 30,
                    f"{PICKER} offline")
    client.wait_for(lambda: not client.states[other].busy, 60, f"{other} released")
    _alive(group)
