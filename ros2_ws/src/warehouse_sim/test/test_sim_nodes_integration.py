"""sim_node and detector_node as real processes over DDS (own ROS_DOMAIN_ID per test run).

A robot state with a plan into a pallet goes in; the simulator moves the robot until the pallet
blocks it, renders its camera, and the detector publishes one Conflict with the pallet's cell.
The trial runner's controls (~/step, ~/reset, scenario_yaml at run time) are exercised too.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from help_msgs.msg import Conflict, GridCell, RobotState, WorldState  # noqa: E402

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
def ros_env(tmp_path_factory):
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 80)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    scenario = tmp_path_factory.mktemp("scn") / "scenario.yaml"
    scenario.write_text(SCENARIO)
    logs = tmp_path_factory.mktemp("logs")
    procs = []

    def start(name: str, module: str, *ros_args: str) -> subprocess.Popen:
        out = open(logs / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen([sys.executable, "-m", module, "--ros-args", *ros_args],
                                env=env, stdout=out, stderr=subprocess.STDOUT)
        procs.append((name, proc, out))
        return proc

    start("sim", "warehouse_sim.sim_node", "-p", f"scenario_file:={scenario}",
          "-p", "autostart:=false", "-p", "step_period:=0.1")
    start("detector", "warehouse_sim.detector_node", "-r", "__ns:=/mobile_1")
    rclpy.init()
    node = rclpy.create_node("integration_test")
    yield node, procs, logs
    node.destroy_node()
    rclpy.shutdown()
    for _, proc, _ in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for _, proc, out in procs:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        out.close()


def spin_until(node, predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if predicate():
            return True
    return False


def call(node, client, request, timeout: float = 10.0):
    assert client.wait_for_service(timeout_sec=timeout), f"no service {client.srv_name}"
    future = client.call_async(request)
    assert spin_until(node, future.done, timeout), f"{client.srv_name} did not answer"
    return future.result()


def robot_in(state: WorldState, robot_id: str) -> RobotState | None:
    return next((r for r in state.robots if r.robot_id == robot_id), None)


def test_blocked_robot_gets_one_conflict_with_the_pallet_cell(ros_env):
    node, procs, logs = ros_env
    worlds: list[WorldState] = []
    conflicts: list[Conflict] = []
    node.create_subscription(WorldState, "/world/state", worlds.append, LATCHED)
    node.create_subscription(Conflict, "/mobile_1/conflicts", conflicts.append, 10)
    state_pub = node.create_publisher(RobotState, "/mobile_1/state", LATCHED)
    step = node.create_client(Trigger, "/warehouse_sim/step")
    reset = node.create_client(Trigger, "/warehouse_sim/reset")
    set_params = node.create_client(SetParameters, "/warehouse_sim/set_parameters")

    assert spin_until(node, lambda: worlds and robot_in(worlds[-1], "mobile_1"), 30), \
        (logs / "sim.log").read_text()
    assert worlds[-1].pallet_ids == ["blocker"]
    # wait until the detector is up and listening before the robot moves
    assert spin_until(node, lambda: node.count_publishers("/mobile_1/conflicts") > 0
                      and node.count_subscribers("/mobile_1/camera/image_raw") > 0, 30), \
        (logs / "detector.log").read_text()

    plan = RobotState(robot_id="mobile_1", robot_type="mobile_picker",
                      capabilities="can navigate; cannot lift pallets",
                      cell=GridCell(x=7, y=0), status="executing", plan_revision=1,
                      plan=[GridCell(x=7, y=y) for y in range(0, 7)])
    state_pub.publish(plan)
    assert spin_until(node, lambda: robot_in(worlds[-1], "mobile_1").plan_revision == 1, 10)

    for expected in range(1, 5):
        assert call(node, step, Trigger.Request()).message == f"step {expected}"
    assert spin_until(node, lambda: worlds[-1].step == 4, 10)
    robot = robot_in(worlds[-1], "mobile_1")
    assert (robot.cell.x, robot.cell.y) == (7, 2) and robot.status == "blocked"

    assert spin_until(node, lambda: conflicts, 10), (logs / "detector.log").read_text()
    conflict = conflicts[0]
    assert (conflict.cell.x, conflict.cell.y) == (7, 3)
    assert conflict.object_type == "pallet" and conflict.detector == "opencv"
    assert conflict.conflict_id == "mobile_1-conflict-1" and conflict.robot_id == "mobile_1"
    assert conflict.blocked_fraction == pytest.approx(1.0) and conflict.duration == 0
    assert "(7, 3)" in conflict.description

    for _ in range(2):                      # the same blockage is not reported again
        call(node, step, Trigger.Request())
    spin_until(node, lambda: len(conflicts) > 1, 1.0)
    assert len(conflicts) == 1

    # run-time scenario loading through the parameter, then a refused bad scenario
    good = SetParameters.Request(parameters=[Parameter(
        name="scenario_yaml",
        value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=OTHER_SCENARIO))])
    assert call(node, set_params, good).results[0].successful
    assert spin_until(node, lambda: robot_in(worlds[-1], "forklift_1") is not None, 10)
    robot = robot_in(worlds[-1], "mobile_1")
    assert worlds[-1].step == 0 and (robot.cell.x, robot.cell.y) == (4, 0)
    assert list(worlds[-1].pallet_ids) == []
    bad = SetParameters.Request(parameters=[Parameter(
        name="scenario_yaml",
        value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                             string_value="robots: [{id: x, start: [2, 2]}]"))])
    result = call(node, set_params, bad).results[0]
    assert not result.successful and "not a free map cell" in result.reason

    assert call(node, step, Trigger.Request()).message == "step 1"
    assert spin_until(node, lambda: worlds[-1].step == 1, 10)
    assert call(node, reset, Trigger.Request()).success
    assert spin_until(node, lambda: worlds[-1].step == 0, 10)


def test_nodes_stop_cleanly_on_sigint(ros_env):
    _, procs, logs = ros_env
    for name, proc, out in procs:
        assert proc.poll() is None, f"{name} died early:\n{(logs / f'{name}.log').read_text()}"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
        out.flush()
        text = (logs / f"{name}.log").read_text()
        assert "Traceback" not in text, text
