"""A committed helper that goes away is replaced, and the other forklift clears the pallet.

Planner, simulator (on its own clock), the picker's OpenCV detector, a mobile picker and two
forklifts, each its own process. forklift_1 (the better offer) commits; the test stops it right
after its COMMITTED ack (SIGINT: it gives up the help with FAILED and halts). The picker
re-auctions the request (attempt 1, forklift_1 excluded), forklift_2 commits, the simulator
executes its plan and /world/state shows the pallet gone from the aisle.

(A SIGKILLed helper is re-auctioned the same way, see test_protocol_fleet.py, but the simulator
keeps executing the last plan a killed robot published, so there it would clear the pallet
itself; that needs liveness in the simulator.)
"""

from __future__ import annotations

import signal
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
    # 0.6 s steps: forklift_1's help takes ~8 s of simulated motion, so the test stops it after
    # COMMITTED and before it could finish even on a loaded machine (at 0.15 s it was 2 s)
    "simulator": {"enabled": True, "parameters": {"step_period": 0.6,
                                                                "autostart": False},
                  "scenario": {"name": "reauction", "pallets": [
                      {"id": "blocker", "cell": list(PALLET)}]}},
    "per_robot_nodes": [],
    "defaults": {"bidding_window": 8.0, "horizon": 40},
    "robots": [
        {"id": "mobile_1", "robot_type": "mobile_picker", "start_cell": [7, 0],
         "capabilities": "can navigate; cannot lift pallets", "tasks": ["F(shelf_d)"]},
        # both idle below the racks; forklift_1 is nearer to the aisle, so it wins first
        {"id": "forklift_1", "start_cell": [3, 9], "tasks": []},
        {"id": "forklift_2", "start_cell": [13, 9], "tasks": []},
    ],
}
ROBOTS = ("mobile_1", "forklift_1", "forklift_2")


def test_helper_that_leaves_after_commit_is_replaced_and_the_pallet_cleared(
        ros_env, ros_domain, tmp_path):
    spec = fleet_launch.fleet_from_dict(FLEET, "reauction-test")
    specs = fleet_launch.processes(spec, python=sys.executable, scenario_dir=str(tmp_path))
    detector = [sys.executable, "-m", "warehouse_sim.detector_node", "--ros-args",
                "-r", "__ns:=/mobile_1", "-r", f"__node:={names.DETECTOR_NODE_NAME}",
                "-p", "backend:=opencv"]
    group = ProcessGroup(tmp_path / "logs", dict(ros_env, HELP_AUTH_MODE="off"))
    client = None
    try:
        client = FleetClient(ROBOTS, domain_id=ros_domain, node_name="reauction_test")
        worlds: list[WorldState] = []
        client.node.create_subscription(WorldState, names.WORLD_STATE, worlds.append, WORLD_QOS)
        group.start("mobile_1/detector", detector)
        for process in specs:
            group.start(process.name, process.argv)
        wait_for(client.node, nodes(*(f"/{r}/{names.ROBOT_NODE_NAME}" for r in ROBOTS)),
                 services(names.PLANNER_SERVICE), timeout=120, processes=list(group),
                 check=client.check)
        client.start_simulation("mobile_1")

        request = client.request_of("mobile_1", timeout=180)
        rid = request.request_id
        first = client.committed(rid, timeout=120)
        assert first.helper_id == "forklift_1"
        leaving = next(p for p in group if p.name.startswith("forklift_1")
                       and "detector" not in p.name)
        leaving.expect_exit(0)
        leaving.signal(signal.SIGINT)
        failed = client.wait_for(lambda: next(iter(client.acks_of(rid, int(AckResult.FAILED))),
                                              None), 30, "forklift_1's FAILED ack")
        assert failed.helper_id == "forklift_1" and "shut down" in failed.reason
        client.wait_for(lambda: any(c.decision == int(Decision.CLOSE)
                                    for c in client.confs(rid, "forklift_1")), 30,
                        "the picker's CLOSE of the FAILED")
        reauction = client.wait_for(lambda: client.robot_events("mobile_1", "reauction"), 30,
                                    "the re-auction")[0]
        assert reauction["attempt"] == 1 and "forklift_1" in reauction["excluded"]
        second = client.wait_for(lambda: next((a for a in client.acks_of(
            rid, int(AckResult.COMMITTED)) if a.helper_id == "forklift_2"), None), 120,
            "forklift_2's COMMITTED")
        assert second.sequence >= 0
        completed = client.wait_for(lambda: next(iter(client.acks_of(
            rid, int(AckResult.COMPLETED))), None), 240, "the COMPLETED ack")
        assert completed.helper_id == "forklift_2"
        client.wait_for(lambda: worlds and all((c.x, c.y) != PALLET for c in worlds[-1].pallets),
                        60, "the pallet moved in /world/state")
        halted = next(r for r in worlds[-1].robots if r.robot_id == "forklift_1")
        assert len(halted.plan) == 1                     # its last plan was a halt
        assert not [e for e in client.events if e.get("event") == "callback_error"]
        client.wait_for(lambda: leaving.poll() is not None, 30, "forklift_1 to exit")
        assert leaving.returncode == 0
    finally:
        if client is not None:
            client.close()
        group.stop()
    group.assert_healthy()
