"""The simulator halts a robot whose node died, over DDS with real processes.

A robot process publishes its state with a plan; the simulator executes it. The process is
SIGKILLed: once its state publisher has left the graph for ``robot_timeout`` seconds the
simulator halts the robot where it stands (``offline``), so further steps do not move it. A new
process of the same robot, counting plan revisions from 1 again, is adopted and moves it.
"""

from __future__ import annotations

import signal
import sys
import textwrap

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from help_msgs.msg import WorldState
from warehouse_testing import ProcessGroup, TestNode, predicate, publishers, services, wait_for

pytestmark = pytest.mark.multiprocess

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SCENARIO = """
name: liveness
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0]}
"""
#: A stand-in robot node: publishes /mobile_1/state (plan argv[1]..argv[2] down column 7,
#: revision argv[3]) every 0.2 s until it is killed or interrupted.
ROBOT = textwrap.dedent("""
    import sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from help_msgs.msg import GridCell, RobotState

    y0, y1, revision = (int(a) for a in sys.argv[1:4])
    rclpy.init()
    node = rclpy.create_node("robot_node", namespace="mobile_1")
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(RobotState, "/mobile_1/state", qos)
    msg = RobotState(robot_id="mobile_1", robot_type="mobile_picker",
                     capabilities="can navigate; cannot lift pallets",
                     cell=GridCell(x=7, y=y0), status="executing", plan_revision=revision,
                     plan=[GridCell(x=7, y=y) for y in range(y0, y1 + 1)])
    node.create_timer(0.2, lambda: pub.publish(msg))
    print("[INFO] robot up", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
""")


def robot_in(state: WorldState, robot_id: str):
    return next((r for r in state.robots if r.robot_id == robot_id), None)


def test_killed_robot_is_halted_and_a_restarted_one_is_adopted(ros_env, ros_domain, tmp_path):
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(SCENARIO)
    script = tmp_path / "robot.py"
    script.write_text(ROBOT)
    group = ProcessGroup(tmp_path / "logs", ros_env)
    tn = TestNode(ros_domain, "liveness_test")
    try:
        sim = group.start("sim", [sys.executable, "-m", "warehouse_sim.sim_node", "--ros-args",
                                  "-p", f"scenario_file:={scenario}", "-p", "autostart:=false",
                                  "-p", "robot_timeout:=1.0"])
        worlds: list[WorldState] = []
        tn.node.create_subscription(WorldState, "/world/state", worlds.append, LATCHED)
        step = tn.node.create_client(Trigger, "/warehouse_sim/step")
        wait_for(tn, services("/warehouse_sim/step"), timeout=60, processes=[sim])

        def world(what: str, fn):
            return predicate(what, lambda: bool(worlds) and fn(worlds[-1]),
                             seen=lambda: f"last: {worlds[-1] if worlds else None}")

        def do_step() -> int:
            future = step.call_async(Trigger.Request())
            wait_for(tn, predicate("a step answer", future.done), timeout=30,
                     processes=[sim])
            return int(future.result().message.split()[-1])

        first = group.start("robot", [sys.executable, str(script), "0", "6", "5"])
        wait_for(tn, world("revision 5 adopted",
                           lambda w: robot_in(w, "mobile_1").plan_revision == 5),
                 timeout=60, processes=[sim, first])
        for _ in range(2):
            n = do_step()
        wait_for(tn, world(f"step {n}", lambda w: w.step == n), timeout=30, processes=[sim])
        robot = robot_in(worlds[-1], "mobile_1")
        assert (robot.cell.x, robot.cell.y) == (7, 2) and robot.status == "executing"

        first.expect_exit(-signal.SIGKILL)
        first.signal(signal.SIGKILL)
        wait_for(tn, world("mobile_1 offline",
                           lambda w: robot_in(w, "mobile_1").status == "offline"),
                 timeout=60, processes=[sim])
        for _ in range(3):
            n = do_step()
        wait_for(tn, world(f"step {n}", lambda w: w.step == n), timeout=30, processes=[sim])
        robot = robot_in(worlds[-1], "mobile_1")
        assert (robot.cell.x, robot.cell.y) == (7, 2), "a dead robot's plan ran on"
        assert robot.status == "offline"

        # a new process: revision 1 again, planned from where the robot stands
        second = group.start("robot_again", [sys.executable, str(script), "2", "4", "1"])
        wait_for(tn, publishers("/mobile_1/state"), timeout=60, processes=[sim, second])
        wait_for(tn, world("revision 1 adopted",
                           lambda w: robot_in(w, "mobile_1").plan_revision == 1),
                 timeout=60, processes=[sim, second])
        for _ in range(2):
            n = do_step()
        wait_for(tn, world(f"step {n}", lambda w: w.step == n), timeout=30, processes=[sim])
        robot = robot_in(worlds[-1], "mobile_1")
        assert (robot.cell.x, robot.cell.y) == (7, 4) and robot.status == "idle"
    finally:
        tn.close()
        group.stop()
    group.assert_healthy()
    tn.check()
