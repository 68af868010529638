"""A robot does not take a planner's word for a plan (issue #27 point 5), over DDS.

Two robot processes whose ``planner_service`` is a server the test runs (auth off: nothing but
the robots' own checks stands between them and it). It answers every call ``optimal``: the
picker's own tasks with a 1-cell plan, the forklift's help task with tau 0/0 and a path that
leaves the map. The picker must not adopt its plan, the forklift must decline the help request
with "planner answer failed the plan check: ...", and both must say so in a
``plan_check_failed`` event. (Signed planner answers are the other half: a second server cannot
sign as the planner. This test is about a planner answer that is authentic but wrong, or a
fleet in auth mode off.)
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")

from help_common.convert import cells_to_msgs  # noqa: E402
from help_msgs.msg import HelpOffer  # noqa: E402
from help_msgs.srv import PlanPath  # noqa: E402
from warehouse_experiments.harness.fleet_client import FleetClient  # noqa: E402

SERVICE = "/impostor/plan_path"
PREFIX = "planner answer failed the plan check: "
ROBOTS = {
    "imp_picker": ["-p", "robot_type:=mobile_picker", "-p",
                   "capabilities:=can navigate; cannot lift pallets", "-p", "start_cell:=[7,3]",
                   "-p", 'tasks:=["F(dock_west)"]', "-p", "bidding_window:=30.0"],
    "imp_forklift": ["-p", "start_cell:=[7,9]"],
}


def impostor(request: PlanPath.Request, response: PlanPath.Response) -> PlanPath.Response:
    """Every answer 'optimal': a 1-cell own plan; a help plan off the 15x10 map, tau 0/0."""
    start = (request.start.x, request.start.y)
    response.status = "optimal"
    path = [start, (start[0] + 1, start[1]), (15, start[1])] if request.help_spec else [start]
    response.path = cells_to_msgs(path)
    response.makespan = len(path) - 1
    response.orig_path = cells_to_msgs([start])
    response.tau_help = response.tau_new = response.orig_makespan = 0
    return response


@pytest.fixture(scope="module")
def client(tmp_path_factory, ros_domain):
    tmp = tmp_path_factory.mktemp("impostor")
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", HELP_AUTH_MODE="off")
    c = FleetClient(ROBOTS, domain_id=ros_domain, node_name="impostor_test")
    c.node.create_service(PlanPath, SERVICE, impostor)
    procs = {}
    try:
        for robot, args in ROBOTS.items():
            procs[robot] = subprocess.Popen(
                [sys.executable, "-m", "help_agent.robot_node", "--ros-args", "-r",
                 f"__ns:=/{robot}", "-p", f"planner_service:={SERVICE}", *args], env=env,
                stdout=(tmp / f"{robot}.log").open("w"), stderr=subprocess.STDOUT)
        c.wait_for_robots(timeout=60)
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


def test_a_one_cell_own_plan_is_not_adopted(client):
    # the picker planned its own tasks at start (before the client may have heard): reset it
    # and wait for the failed check of the new own-plan call
    client.reset(["imp_picker"], timeout=60)
    failed = client.wait_for(lambda: [e for e in client.robot_events(
        "imp_picker", "plan_check_failed") if e.get("what") == "own tasks"], 60,
        "the picker's failed plan check")[0]
    assert failed["reason"].startswith(PREFIX)
    assert "does not satisfy the own tasks" in failed["reason"]
    ready = client.wait_for(lambda: [e for e in client.robot_events("imp_picker", "ready")
                                     if e.get("why") == "reset"], 30, "the picker ready")
    assert ready[-1]["planned"] is False
    state = client.states["imp_picker"]
    assert len(state.plan) == 1 and state.status == "idle"


def test_an_off_map_help_plan_is_declined_not_offered(client):
    sent = [-1.0]

    def request():                   # the conflict topic is volatile: re-send until asked
        got = next((m for _, m in client.requests if m.requester_id == "imp_picker"), None)
        if got is None and time.monotonic() - sent[0] >= 1.0:
            sent[0] = time.monotonic()
            client.raise_conflict("imp_picker", "imp-1", (7, 4))
        return got

    rid = client.wait_for(request, 60, "the picker's help request").request_id
    answer = client.wait_for(lambda: client.answers(rid).get("imp_forklift"), 60,
                             "the forklift's answer")
    assert not answer.can_help and answer.plan_status == HelpOffer.PLAN_ERROR
    assert answer.decline_reason.startswith(PREFIX)
    assert "not a free cell" in answer.decline_reason and len(answer.plan) == 0
    failed = client.robot_events("imp_forklift", "plan_check_failed")
    assert failed and failed[0]["what"] == "offer"
    assert not client.confs(rid)
