"""sim_node and detector_node as real processes over DDS (own ROS_DOMAIN_ID per test run).

A robot state with a plan into a pallet goes in; the simulator moves the robot until the pallet
blocks it, renders its camera, and the detector publishes one Conflict with the pallet's cell.
The trial runner's controls (~/step, ~/reset, scenario_yaml at run time) are exercised too.
"""

from __future__ import annotations

import sys
import time

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from help_msgs.msg import Conflict, GridCell, RobotState, WorldState
from warehouse_testing import (
    ProcessGroup,
    TestNode,
    assert_never,
    matched,
    predicate,
    publishers,
    services,
    subscribers,
    wait_for,
)

pytestmark = pytest.mark.multiprocess

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SCENARIO = """
name: integration
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0]}
pallets:
  - {id: blocker, cell: [7, 3]}
"""
OTHER_SCENARIO = """
name: second
robots:
  - {id: mobile_1, start: [4, 0]}
  - {id: forklift_1, type: forklift, start: [0, 0]}
"""


@pytest.fixture(scope="module")
def ros_env_nodes(ros_env, ros_domain, tmp_path_factory):
    scenario = tmp_path_factory.mktemp("scn") / "scenario.yaml"
    scenario.write_text(SCENARIO)
    group = ProcessGroup(tmp_path_factory.mktemp("logs"), ros_env)

    def start(name: str, module: str, *ros_args: str):
        return group.start(name, [sys.executable, "-m", module, "--ros-args", *ros_args])

    start("sim", "warehouse_sim.sim_node", "-p", f"scenario_file:={scenario}",
          "-p", "autostart:=false", "-p", "step_period:=0.1")
    start("detector", "warehouse_sim.detector_node", "-r", "__ns:=/mobile_1")
    node = TestNode(ros_domain, "integration_test")
    try:
        yield node, group
    finally:
        node.close()
        group.stop()
    group.assert_healthy()
    node.check()


def call(node: TestNode, group: ProcessGroup, client, request, timeout: float = 60.0):
    wait_for(node, services(client.srv_name), timeout=timeout, processes=list(group))
    assert client.wait_for_service(timeout_sec=timeout), f"no service {client.srv_name}"
    future = client.call_async(request)
    wait_for(node, predicate(f"an answer of {client.srv_name}", future.done), timeout=timeout,
             processes=list(group))
    return future.result()


def robot_in(state: WorldState, robot_id: str) -> RobotState | None:
    return next((r for r in state.robots if r.robot_id == robot_id), None)


def test_blocked_robot_gets_one_conflict_with_the_pallet_cell(ros_env_nodes):
    tn, group = ros_env_nodes
    node = tn.node
    procs = list(group)
    worlds: list[WorldState] = []
    conflicts: list[Conflict] = []
    node.create_subscription(WorldState, "/world/state", worlds.append, LATCHED)
    node.create_subscription(Conflict, "/mobile_1/conflicts", conflicts.append, 10)
    state_pub = node.create_publisher(RobotState, "/mobile_1/state", LATCHED)
    step = node.create_client(Trigger, "/warehouse_sim/step")
    reset = node.create_client(Trigger, "/warehouse_sim/reset")
    set_params = node.create_client(SetParameters, "/warehouse_sim/set_parameters")

    def world_has(robot: str):
        return predicate(f"/world/state with {robot}",
                         lambda: worlds and robot_in(worlds[-1], robot) is not None,
                         seen=lambda: f"{len(worlds)} world states")

    def world(what: str, fn):
        return predicate(what, lambda: bool(worlds) and fn(worlds[-1]),
                         seen=lambda: f"last: {worlds[-1] if worlds else None}")

    wait_for(tn, world_has("mobile_1"), timeout=60, processes=procs)
    assert worlds[-1].pallet_ids == ["blocker"]
    # the detector is up and listening, and the simulator listens to the robot's state,
    # before the robot moves
    wait_for(tn, publishers("/mobile_1/conflicts"), subscribers("/mobile_1/camera/image_raw"),
             matched(state_pub), timeout=60, processes=procs)

    plan = RobotState(robot_id="mobile_1", robot_type="mobile_picker",
                      capabilities="can navigate; cannot lift pallets",
                      cell=GridCell(x=7, y=0), status="executing", plan_revision=1,
                      plan=[GridCell(x=7, y=y) for y in range(0, 7)])
    state_pub.publish(plan)
    wait_for(tn, world("plan revision 1 adopted",
                       lambda w: robot_in(w, "mobile_1").plan_revision == 1),
             timeout=60, processes=procs)

    for expected in range(1, 5):
        assert call(tn, group, step, Trigger.Request()).message == f"step {expected}"
    blocked_at = time.monotonic()
    wait_for(tn, world("step 4", lambda w: w.step == 4), timeout=60, processes=procs)
    robot = robot_in(worlds[-1], "mobile_1")
    assert (robot.cell.x, robot.cell.y) == (7, 2) and robot.status == "blocked"

    wait_for(tn, predicate("a conflict", lambda: conflicts), timeout=60, processes=procs)
    took = time.monotonic() - blocked_at
    conflict = conflicts[0]
    assert (conflict.cell.x, conflict.cell.y) == (7, 3)
    assert conflict.object_type == "pallet" and conflict.detector == "opencv"
    assert conflict.conflict_id == "mobile_1-conflict-1" and conflict.robot_id == "mobile_1"
    assert conflict.blocked_fraction == pytest.approx(1.0) and conflict.duration == 0
    assert "(7, 3)" in conflict.description

    # the same blockage is not reported as a new conflict: two more frames, and then at least
    # as long as the first report took (twice, for slack) without another conflict id (the
    # detector may re-report the persisting one under its id, see republish_every)
    for _ in range(2):
        call(tn, group, step, Trigger.Request())
    wait_for(tn, world("step 6", lambda w: w.step == 6), timeout=60, processes=procs)
    assert_never(tn, predicate("a conflict with another id",
                               lambda: {c.conflict_id for c in conflicts}
                               != {"mobile_1-conflict-1"}),
                 duration=max(2 * took, 2.0))

    # run-time scenario loading through the parameter, then a refused bad scenario
    good = SetParameters.Request(parameters=[Parameter(
        name="scenario_yaml",
        value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=OTHER_SCENARIO))])
    assert call(tn, group, set_params, good).results[0].successful
    wait_for(tn, world_has("forklift_1"), timeout=60, processes=procs)
    robot = robot_in(worlds[-1], "mobile_1")
    assert worlds[-1].step == 0 and (robot.cell.x, robot.cell.y) == (4, 0)
    assert list(worlds[-1].pallet_ids) == []
    bad = SetParameters.Request(parameters=[Parameter(
        name="scenario_yaml",
        value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                             string_value="robots: [{id: x, start: [2, 2]}]"))])
    result = call(tn, group, set_params, bad).results[0]
    assert not result.successful and "not a free map cell" in result.reason

    assert call(tn, group, step, Trigger.Request()).message == "step 1"
    wait_for(tn, world("step 1", lambda w: w.step == 1), timeout=60, processes=procs)
    assert call(tn, group, reset, Trigger.Request()).success
    wait_for(tn, world("step 0 after the reset", lambda w: w.step == 0), timeout=60,
             processes=procs)


def test_nodes_stop_cleanly_on_sigint(ros_env_nodes):
    _, group = ros_env_nodes
    for proc in group:
        assert proc.poll() is None, f"{proc.name} died early:\n{proc.log_tail()}"
        assert proc.stop() == 0, proc.log_tail()
        assert not proc.problems(), proc.problems()
