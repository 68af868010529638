"""Forged robot states cannot grow the simulator's world (issue #27), over DDS, ``auth: off``.

The test publishes the states of 20 robots nobody runs (on their own ``/<name>/state`` topics,
so discovery finds them) and a malformed state of the scenario's robot: the simulator admits
at most ``MAX_EXTRA_ROBOTS`` extra robots, keeps the scenario's robot as it was and stays up.
"""

from __future__ import annotations

import sys

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from help_msgs.msg import GridCell, RobotState, WorldState
from warehouse_sim.robot_intake import MAX_EXTRA_ROBOTS
from warehouse_sim.scenario import load_gridmap
from warehouse_testing import TestNode, assert_never, predicate, services, wait_for

pytestmark = pytest.mark.multiprocess

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SCENARIO = """
name: ghosts
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0]}
"""
GHOSTS = 20


def test_ghost_robots_are_bounded_and_bad_states_dropped(process_group, ros_domain, tmp_path):
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(SCENARIO)
    sim = process_group.start("sim", [sys.executable, "-m", "warehouse_sim.sim_node",
                                      "--ros-args", "-p", f"scenario_file:={scenario}",
                                      "-p", "autostart:=false"])
    tn = TestNode(ros_domain, "ghost_test")
    try:
        worlds: list[WorldState] = []
        tn.node.create_subscription(WorldState, "/world/state", worlds.append, LATCHED)
        wait_for(tn, services("/warehouse_sim/step"), timeout=60, processes=[sim])
        cells = [c for c in load_gridmap(None).free_cells() if c != (7, 0)][:GHOSTS]
        pubs = []
        for i, (x, y) in enumerate(cells):
            pub = tn.node.create_publisher(RobotState, f"/ghost_{i}/state", LATCHED)
            pub.publish(RobotState(robot_id=f"ghost_{i}", robot_type="forklift",
                                   cell=GridCell(x=x, y=y), plan=[GridCell(x=x, y=y)],
                                   plan_revision=1))
            pubs.append(pub)
        bad = tn.node.create_publisher(RobotState, "/mobile_1/state", LATCHED)
        bad.publish(RobotState(robot_id="mobile_1", status="dancing", cell=GridCell(x=7, y=0),
                               plan=[GridCell(x=7, y=0), GridCell(x=7, y=1)], plan_revision=9))

        def robots() -> set[str]:
            return {r.robot_id for r in worlds[-1].robots} if worlds else set()

        took = wait_for(tn, predicate(f"{MAX_EXTRA_ROBOTS} ghosts in the world",
                                      lambda: len(robots()) == 1 + MAX_EXTRA_ROBOTS,
                                      seen=lambda: sorted(robots())),
                        timeout=60, processes=[sim])
        assert_never(tn, predicate("more ghosts", lambda: len(robots()) > 1 + MAX_EXTRA_ROBOTS),
                     duration=max(took, 3.0))
        mobile_1 = next(r for r in worlds[-1].robots if r.robot_id == "mobile_1")
        assert mobile_1.plan_revision != 9, "a malformed state was adopted"
        assert sim.poll() is None
        assert "dropped" in sim.log_text()
    finally:
        tn.close()
