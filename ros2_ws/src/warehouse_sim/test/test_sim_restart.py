"""A killed simulator comes back with its world (issue #27), over DDS with real processes.

The simulator runs a scenario in which a forklift carries the pallet off its cell. After four
steps it is SIGKILLed; a new simulator process with the same parameters (as the launcher's
supervisor restarts it) continues from the saved world: the moved pallet stays moved, the
robot keeps its cell, the step count goes on. Today's simulator started the scenario again,
and the moved pallet reappeared on its old cell.
"""

from __future__ import annotations

import signal
import sys

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from help_msgs.msg import WorldState
from warehouse_testing import ProcessGroup, TestNode, predicate, services, wait_for

pytestmark = pytest.mark.multiprocess

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SCENARIO = """
name: restart
robots:
  - {id: fork, type: forklift, start: [7, 0],
     plan: [[7, 0], [7, 1], [7, 2], [7, 3], [7, 4], [7, 5]], pick_steps: [1], place_steps: [3]}
pallets:
  - {id: blocker, cell: [7, 1]}
"""


def _pallet(world: WorldState, pallet_id: str) -> tuple[int, int] | None:
    if pallet_id not in world.pallet_ids:
        return None
    cell = world.pallets[list(world.pallet_ids).index(pallet_id)]
    return (cell.x, cell.y)


def _robot(world: WorldState, robot_id: str) -> tuple[int, int] | None:
    robot = next((r for r in world.robots if r.robot_id == robot_id), None)
    return None if robot is None else (robot.cell.x, robot.cell.y)


def test_a_restarted_simulator_continues_from_its_saved_world(ros_env, ros_domain, tmp_path):
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(SCENARIO)
    state = tmp_path / "state" / "sim_state.json"
    argv = [sys.executable, "-m", "warehouse_sim.sim_node", "--ros-args",
            "-p", f"scenario_file:={scenario}", "-p", "autostart:=false",
            "-p", "publish_camera:=false", "-p", f"state_file:={state}"]
    group = ProcessGroup(tmp_path / "logs", ros_env)
    tn = TestNode(ros_domain, "sim_restart_test")
    try:
        worlds: list[WorldState] = []
        tn.node.create_subscription(WorldState, "/world/state", worlds.append, LATCHED)
        step = tn.node.create_client(Trigger, "/warehouse_sim/step")

        def world(what: str, fn):
            return predicate(what, lambda: bool(worlds) and fn(worlds[-1]),
                             seen=lambda: f"last: {worlds[-1] if worlds else None}")

        def ready():
            return predicate("the step service matched", step.service_is_ready)

        def do_step(sim) -> int:
            future = step.call_async(Trigger.Request())
            wait_for(tn, predicate("a step answer", future.done), timeout=30, processes=[sim])
            return int(future.result().message.split()[-1])

        sim = group.start("sim", argv)
        wait_for(tn, services("/warehouse_sim/step"), ready(), world("the first world",
                                                                    lambda w: w.step == 0),
                 timeout=60, processes=[sim])
        for _ in range(4):
            n = do_step(sim)
        wait_for(tn, world("step 4", lambda w: w.step == n == 4), timeout=30, processes=[sim])
        assert _pallet(worlds[-1], "blocker") == (7, 3)        # carried off (7, 1), set down
        assert _robot(worlds[-1], "fork") == (7, 4)
        wait_for(tn, predicate("the saved world of step 4", lambda: state.is_file()
                               and '"step":4' in state.read_text()), timeout=30,
                 processes=[sim])

        sim.expect_exit(-signal.SIGKILL)
        sim.signal(signal.SIGKILL)
        wait_for(tn, predicate("the simulator gone", lambda: sim.poll() is not None),
                 timeout=30)
        worlds.clear()
        again = group.start("sim_again", argv)
        wait_for(tn, services("/warehouse_sim/step"), ready(), timeout=60, processes=[again])
        wait_for(tn, world("the restored world", lambda w: w.step == 4), timeout=60,
                 processes=[again])
        assert _pallet(worlds[-1], "blocker") == (7, 3), "the moved pallet reappeared"
        assert _robot(worlds[-1], "fork") == (7, 4)
        n = do_step(again)                                      # and it goes on from there
        wait_for(tn, world("step 5", lambda w: w.step == n == 5), timeout=30,
                 processes=[again])
        assert _robot(worlds[-1], "fork") == (7, 5)
        assert _pallet(worlds[-1], "blocker") == (7, 3)
    finally:
        tn.close()
        group.stop()
    group.assert_healthy()
    tn.check()
