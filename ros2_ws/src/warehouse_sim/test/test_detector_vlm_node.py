"""The detector node with the VLM backend, started for real next to the simulator.

The model is the tiny random Idefics3 of test_detector_vlm (its answers are noise), so this
checks the node, not the model: it loads a transformers checkpoint from ``model_dir``, takes the
simulator's camera frames, passes them through the model, and stops cleanly. A sitecustomize
on the child's PYTHONPATH prints one line per frame the backend saw, so the test can wait for
that instead of sleeping.
"""

from __future__ import annotations

import importlib.util
import sys
import textwrap
from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from help_msgs.msg import GridCell, RobotState, WorldState
from warehouse_testing import (
    ProcessGroup,
    TestNode,
    matched,
    predicate,
    services,
    subscribers,
    wait_for,
)

pytestmark = pytest.mark.multiprocess

_spec = importlib.util.spec_from_file_location(
    "test_detector_vlm_shared", Path(__file__).with_name("test_detector_vlm.py"))
shared = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(shared)

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SCENARIO = """
name: vlm
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0]}
pallets:
  - {id: blocker, cell: [7, 3]}
"""
PROBE = textwrap.dedent("""
    # test instrumentation: report every frame the VLM backend is asked about
    import warehouse_sim.vlm_detector as _vlm

    _detect = _vlm.VlmDetector.detect

    def _probe(self, image, *args, **kwargs):
        report = _detect(self, image, *args, **kwargs)
        print(f"VLM_FRAME shape={tuple(image.shape)} report={report is not None}", flush=True)
        return report

    _vlm.VlmDetector.detect = _probe
""")


def test_vlm_detector_node_processes_camera_frames(ros_env, ros_domain, tmp_path):
    shared.require_vlm_stack()
    model_dir = tmp_path / "tiny-idefics3"
    shared._tiny_idefics3(model_dir)
    probe_dir = tmp_path / "probe"
    probe_dir.mkdir()
    (probe_dir / "sitecustomize.py").write_text(PROBE)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(SCENARIO)
    detector_env = dict(ros_env, PYTHONPATH=f"{probe_dir}:{ros_env.get('PYTHONPATH', '')}")

    group = ProcessGroup(tmp_path / "logs", ros_env)
    with TestNode(ros_domain, "vlm_node_test") as node:
        try:
            sim = group.start("sim", [sys.executable, "-m", "warehouse_sim.sim_node",
                                      "--ros-args", "-p", f"scenario_file:={scenario}",
                                      "-p", "autostart:=false"])
            detector = group.start(
                "detector", [sys.executable, "-m", "warehouse_sim.detector_node", "--ros-args",
                             "-r", "__ns:=/mobile_1", "-p", "backend:=vlm",
                             "-p", f"model_dir:={model_dir}", "-p", "vlm_max_new_tokens:=4"],
                env=detector_env)
            procs = [sim, detector]
            worlds: list[WorldState] = []
            node.node.create_subscription(WorldState, "/world/state", worlds.append, LATCHED)
            state_pub = node.node.create_publisher(RobotState, "/mobile_1/state", LATCHED)
            step = node.node.create_client(Trigger, "/warehouse_sim/step")
            wait_for(node, services("/warehouse_sim/step"),
                     subscribers("/mobile_1/camera/image_raw"), matched(state_pub),
                     predicate("the detector loaded the VLM",
                               lambda: "backend vlm:tiny-idefics3" in detector.log_text(),
                               seen=detector.log_tail),
                     timeout=120, processes=procs)
            state_pub.publish(RobotState(
                robot_id="mobile_1", robot_type="mobile_picker", cell=GridCell(x=7, y=0),
                status="executing", plan_revision=1,
                plan=[GridCell(x=7, y=y) for y in range(0, 7)]))
            wait_for(node, predicate("the plan reached the simulator", lambda: worlds and any(
                r.plan_revision == 1 for r in worlds[-1].robots)), timeout=60, processes=procs)
            assert step.wait_for_service(timeout_sec=60)
            future = step.call_async(Trigger.Request())
            wait_for(node, predicate("a step", future.done), timeout=60, processes=procs)
            wait_for(node, predicate("the VLM saw a camera frame",
                                     lambda: "VLM_FRAME" in detector.log_text(),
                                     seen=detector.log_tail),
                     timeout=120, processes=procs)
        finally:
            group.stop()
    assert "VLM_FRAME shape=(" in detector.log_text()
    assert "frame skipped" not in detector.log_text(), detector.log_tail()
    group.assert_healthy()
