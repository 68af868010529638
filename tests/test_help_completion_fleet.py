"""The whole help exchange through the real nodes, up to the COMPLETED ack over DDS.

Planner, simulator (running on its own clock), the picker's OpenCV conflict detector, a mobile
picker and a forklift, each its own process. The picker drives into the pallet in aisle 2, the
detector reports it, the forklift is awarded the help, the simulator executes it, and the
forklift reports COMPLETED; the picker answers CLOSE. The simulator's /world/state is the
independent judge that the pallet really left its cell.
"""

from __future__ import annotations

import sys

import pytest

from help_common import names
from help_common.constants import AckResult, Decision
from help_common.qos import WORLD_QOS
from help_msgs.msg import WorldState
from warehouse_bringup import fleet as fleet_launch
from warehouse_experiments.harness.fleet_client import FleetClient
from warehouse_testing import ProcessGroup, nodes, services, wait_for

pytestmark = pytest.mark.multiprocess

PALLET = (7, 4)
FLEET = {
    "planner": {"enabled": True},
    "simulator": {"enabled": True, "parameters": {"step_period": 0.15,
                                                                "autostart": False},
                  "scenario": {"name": "completion", "pallets": [
                      {"id": "blocker", "cell": list(PALLET)}]}},
    "per_robot_nodes": [],
    "defaults": {"bidding_window": 5.0, "horizon": 40},
    "robots": [
        {"id": "mobile_1", "robot_type": "mobile_picker", "start_cell": [7, 0],
         "capabilities": "can navigate; cannot lift pallets", "tasks": ["F(shelf_d)"]},
        # idle (no own tasks): a helper that moves while it re-plans on ACCEPT is a separate
        # case (its halted plan can start from a cell it has already left; see the report of
        # issue #16)
        {"id": "forklift_1", "start_cell": [5, 0], "tasks": []},
    ],
}
ROBOTS = ("mobile_1", "forklift_1")


def test_help_is_executed_and_completed_over_dds(ros_env, ros_domain, tmp_path):
    spec = fleet_launch.fleet_from_dict(FLEET, "completion-test")
    specs = fleet_launch.processes(spec, python=sys.executable, scenario_dir=str(tmp_path))
    detector = [sys.executable, "-m", "warehouse_sim.detector_node", "--ros-args",
                "-r", "__ns:=/mobile_1", "-r", f"__node:={names.DETECTOR_NODE_NAME}",
                "-p", "backend:=opencv"]
    group = ProcessGroup(tmp_path / "logs", dict(ros_env, HELP_AUTH_MODE="off"))
    client = None
    try:
        # the simulator runs on its own: start the observer and the detector before the robots
        client = FleetClient(ROBOTS, domain_id=ros_domain, node_name="completion_test")
        worlds: list[WorldState] = []
        client.node.create_subscription(WorldState, names.WORLD_STATE, worlds.append, WORLD_QOS)
        group.start("mobile_1/detector", detector)
        for process in specs:
            group.start(process.name, process.argv)
        procs = list(group)
        wait_for(client.node, nodes(*(f"/{r}/{names.ROBOT_NODE_NAME}" for r in ROBOTS)),
                 services(names.PLANNER_SERVICE), timeout=120, processes=procs,
                 check=client.check)
        client.start_simulation("mobile_1")

        request = client.request_of("mobile_1", timeout=180)
        assert (request.conflict_cell.x, request.conflict_cell.y) == PALLET
        committed = client.committed(request.request_id, timeout=120)
        assert committed.helper_id == "forklift_1"
        completed = client.wait_for(
            lambda: next(iter(client.acks_of(request.request_id, int(AckResult.COMPLETED))),
                         None), 180, "the COMPLETED ack")
        assert completed.helper_id == "forklift_1" and completed.requester_id == "mobile_1"
        client.wait_for(lambda: any(c.decision == int(Decision.CLOSE)
                                    for c in client.confs(request.request_id, "forklift_1")),
                        60, "the picker's CLOSE")
        # ground truth: the pallet is no longer in the aisle cell
        client.wait_for(lambda: worlds and all(
            (c.x, c.y) != PALLET for c in worlds[-1].pallets), 60,
            "the pallet moved in /world/state")
        # the event travels on another topic than the ack: it may arrive after the CLOSE
        client.wait_for(lambda: client.robot_events("forklift_1", "help_completed"), 60,
                        "forklift_1's help_completed event")
    finally:
        if client is not None:
            client.close()
        group.stop()
    group.assert_healthy()
