"""viz_node and watch_fleet against a real simulator over DDS (own ROS_DOMAIN_ID per run).

The simulator runs a small scenario (a forklift with a plan, a picker, a pallet); the test
receives /map and /fleet/markers from a real viz_node, sends a help request and an ACCEPT on
the helper's confirmations topic and sees the award arrow; a malformed request is dropped with
a log line and the node lives on. ``scripts/watch_fleet --once`` prints a frame of the world.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from nav_msgs.msg import OccupancyGrid
from visualization_msgs.msg import Marker, MarkerArray

from help_common.constants import Decision
from help_common.qos import PROTOCOL_QOS
from help_msgs.msg import GridCell, HelpConfirmation, HelpRequest
from warehouse_testing import ProcessGroup, TestNode, matched, predicate, wait_for
from warehouse_viz.viz_node import MAP_QOS, MARKERS_QOS

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[4]
SCENARIO = """
name: viz
robots:
  - {id: forklift_1, type: forklift, start: [0, 0], plan: [[0, 0], [1, 0], [2, 0], [3, 0]]}
  - {id: picker_1, type: mobile_picker, start: [7, 1]}
pallets:
  - {id: blocker, cell: [7, 3]}
"""


@pytest.fixture(scope="module")
def fleet(ros_env, ros_domain, tmp_path_factory):
    scenario = tmp_path_factory.mktemp("scn") / "scenario.yaml"
    scenario.write_text(SCENARIO)
    group = ProcessGroup(tmp_path_factory.mktemp("logs"), ros_env)
    group.start("sim", [sys.executable, "-m", "warehouse_sim.sim_node", "--ros-args",
                        "-p", f"scenario_file:={scenario}", "-p", "autostart:=false",
                        "-p", "publish_camera:=false"])
    group.start("viz", [sys.executable, "-m", "warehouse_viz.viz_node", "--ros-args",
                        "-p", "rate:=5.0"])
    node = TestNode(ros_domain, "viz_test")
    try:
        yield node, group, ros_env
    finally:
        node.close()
        group.stop()
    group.assert_healthy()
    node.check()


def latest(arrays: list[MarkerArray]) -> dict[tuple[str, int], Marker]:
    """The markers RViz would show now (ADDs minus DELETEs, in order)."""
    shown: dict[tuple[str, int], Marker] = {}
    for array in arrays:
        for m in array.markers:
            if m.action == Marker.DELETE:
                shown.pop((m.ns, m.id), None)
            else:
                shown[(m.ns, m.id)] = m
    return shown


def test_map_and_markers_show_the_simulated_fleet_and_the_award(fleet):
    tn, group, _env = fleet
    procs = list(group)
    grids: list[OccupancyGrid] = []
    arrays: list[MarkerArray] = []
    tn.node.create_subscription(OccupancyGrid, "/map", grids.append, MAP_QOS)
    tn.node.create_subscription(MarkerArray, "/fleet/markers", arrays.append, MARKERS_QOS)
    wait_for(tn, predicate("a /map", lambda: grids), timeout=60, processes=procs)
    grid = grids[-1]
    assert (grid.info.width, grid.info.height, grid.info.resolution) == (15, 10, 1.0)
    assert grid.header.frame_id == "map"
    assert list(grid.data).count(100) == 48          # the shipped map's four racks
    # map row 2 (from the top) column 2 is a rack: grid row 10 - 1 - 2 = 7
    assert grid.data[7 * 15 + 2] == 100 and grid.data[0] == 0

    def labels() -> dict[str, Marker]:
        return {m.text.split(" ")[0]: m for m in latest(arrays).values() if m.ns == "labels"}

    wait_for(tn, predicate("labels of both robots", lambda: set(labels()) == {
        "forklift_1", "picker_1"}, seen=lambda: f"{len(arrays)} arrays, {sorted(labels())}"),
        timeout=60, processes=procs)
    shown = latest(arrays)
    pallet = next(m for m in shown.values() if m.ns == "pallets")
    assert (pallet.pose.position.x, pallet.pose.position.y) == (7.5, 10 - 1 - 3 + 0.5)
    plan = next(m for m in shown.values() if m.ns == "plans")
    assert plan.type == Marker.LINE_STRIP and plan.id == labels()["forklift_1"].id
    assert [(p.x, p.y) for p in plan.points][-1] == (3.5, 9.5)
    picker = shown[("robots", labels()["picker_1"].id)]
    assert (picker.pose.position.x, picker.pose.position.y) == (7.5, 8.5)

    requests = tn.node.create_publisher(HelpRequest, "/help/requests", PROTOCOL_QOS)
    accepts = tn.node.create_publisher(HelpConfirmation, "/forklift_1/help/confirmations",
                                       PROTOCOL_QOS)
    wait_for(tn, matched(requests), matched(accepts), timeout=60, processes=procs)
    requests.publish(HelpRequest(request_id="bad id!", requester_id="picker_1"))
    requests.publish(HelpRequest(request_id="picker_1-1-0", requester_id="picker_1",
                                 conflict_cell=GridCell(x=7, y=3)))
    wait_for(tn, predicate("the request's marker", lambda: any(
        m.ns == "help_requests" for m in latest(arrays).values())), timeout=60, processes=procs)
    accept = HelpConfirmation(request_id="picker_1-1-0", requester_id="picker_1",
                              helper_id="forklift_1", decision=Decision.ACCEPT)

    def arrow() -> Marker | None:
        return next((m for m in latest(arrays).values() if m.ns == "help_awards"), None)

    accepts.publish(accept)
    wait_for(tn, predicate("the award arrow", lambda: arrow() is not None), timeout=60,
             processes=procs)
    head = arrow().points[1]
    assert (head.x, head.y) == (7.5, 6.5) and arrow().type == Marker.ARROW
    close = HelpConfirmation(request_id="picker_1-1-0", requester_id="picker_1",
                             helper_id="forklift_1", decision=Decision.CLOSE)
    accepts.publish(close)
    wait_for(tn, predicate("the arrow deleted after CLOSE", lambda: arrow() is None),
             timeout=60, processes=procs)
    wait_for(tn, predicate("a drop line for the bad request",
                           lambda: "dropped 1 message(s) on /help/requests" in
                           group["viz"].log_text()), timeout=30, processes=procs)


def test_watch_fleet_once_prints_a_frame_of_the_world(fleet):
    _tn, _group, env = fleet
    done = subprocess.run([str(ROOT / "scripts" / "watch_fleet"), "--once", "--timeout", "60"],
                          env=env, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("step 0  map warehouse_15x10  robots 2  pallets 1")
    assert lines[2].startswith(" 0 1") and "[]" in lines[5]      # forklift at (0, 0)
    assert "\x1b[" not in done.stdout                            # not a terminal: no colours
    assert any(line.startswith(" 2 picker_1") for line in lines)
