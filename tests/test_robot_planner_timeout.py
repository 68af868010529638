"""A robot whose planner is missing or never answers: it declines instead of hanging.

Both cases are deterministic: either no planner process runs at all, or the real planner node
runs with a solve that provably never finishes (a sitecustomize on its PYTHONPATH makes every
solve in its workers sleep for an hour), so the robot's ``planner_timeout`` must fire.
"""

from __future__ import annotations

import sys
import textwrap
import time

import pytest

from help_common import names
from help_common.constants import PlanStatus
from warehouse_experiments.harness.fleet_client import FleetClient
from warehouse_testing import nodes, services, wait_for

pytestmark = pytest.mark.multiprocess

ROBOTS = ("mobile_1", "forklift_1")
HANG = textwrap.dedent("""
    import time

    import stl_planner.solver_pool as _pool

    def _never(request):
        time.sleep(3600)

    _pool.solve_request = _never
""")


def _robot(robot_id: str, *params: str) -> list[str]:
    args = [sys.executable, "-m", "help_agent.robot_node", "--ros-args",
            "-r", f"__ns:=/{robot_id}", "-r", f"__node:={names.ROBOT_NODE_NAME}",
            "-p", "planner_timeout:=2.0", "-p", "bidding_window:=20.0"]
    for p in params:
        args += ["-p", p]
    return args


def _start_robots(group) -> None:
    group.env = dict(group.env, HELP_AUTH_MODE="off")    # unsigned test conflicts are fine here
    group.start("mobile_1", _robot("mobile_1", "robot_type:=mobile_picker", "start_cell:=[7, 0]",
                                   "capabilities:=can navigate; cannot lift pallets"))
    group.start("forklift_1", _robot("forklift_1", "start_cell:=[1, 1]",
                                     "tasks:=['F(dock_west)']"))


def _decline_of_forklift(client: FleetClient, tag: str):
    client.raise_conflict("mobile_1", f"planner-timeout-{tag}", (7, 2))
    request = client.request_of("mobile_1", timeout=60)
    offer = client.wait_for(lambda: client.answers(request.request_id).get("forklift_1"), 60,
                            "the forklift's answer")
    return request, offer


def test_no_planner_running_gives_a_timeout_decline(process_group, ros_env, ros_domain):
    _start_robots(process_group)
    client = FleetClient(ROBOTS, domain_id=ros_domain, node_name="no_planner_test")
    try:
        wait_for(client.node, nodes(*(f"/{r}/{names.ROBOT_NODE_NAME}" for r in ROBOTS)),
                 timeout=120, processes=list(process_group), check=client.check)
        client.wait_for_robots(timeout=120)
        # own tasks wait for a planner indefinitely, and say so
        since = time.monotonic()
        client.reset(["forklift_1"], timeout=60)
        client.wait_for(lambda: [e for e in client.robot_events("forklift_1",
                                                                  "waiting_for_planner")
                                 if e["_received"] >= since], 60, "waiting_for_planner")
        # an offer waits at most min(5 s, planner_timeout) for the planner, then declines
        request, offer = _decline_of_forklift(client, "none")
        assert not offer.can_help
        assert offer.plan_status == int(PlanStatus.TIMEOUT)
        assert "is not available" in offer.decline_reason, offer.decline_reason
        client.wait_for(lambda: client.robot_events("mobile_1", "no_feasible_offer"), 60,
                        "the picker's no_feasible_offer")
        assert not client.acks_of(request.request_id)
    finally:
        client.close()


def test_a_planner_that_never_answers_times_out_on_the_robot(process_group, ros_env, ros_domain,
                                                             tmp_path):
    inject = tmp_path / "inject"
    inject.mkdir()
    (inject / "sitecustomize.py").write_text(HANG)
    planner_env = dict(ros_env, PYTHONPATH=f"{inject}:{ros_env.get('PYTHONPATH', '')}")
    process_group.start("planner", [sys.executable, "-m", "stl_planner.planner_node",
                                    "--ros-args", "-r", f"__ns:=/{names.PLANNER_NAMESPACE}"],
                        env=dict(planner_env, HELP_AUTH_MODE="off"))
    _start_robots(process_group)
    client = FleetClient(ROBOTS, domain_id=ros_domain, node_name="hung_planner_test")
    try:
        wait_for(client.node, nodes(*(f"/{r}/{names.ROBOT_NODE_NAME}" for r in ROBOTS)),
                 services(names.PLANNER_SERVICE), timeout=120, processes=list(process_group),
                 check=client.check)
        client.wait_for_robots(timeout=120)
        request, offer = _decline_of_forklift(client, "hung")
        assert not offer.can_help
        assert offer.plan_status == int(PlanStatus.TIMEOUT)
        assert "did not answer within 2.0 s" in offer.decline_reason, offer.decline_reason
        assert not client.acks_of(request.request_id)
    finally:
        client.close()
