"""warehouse_viz.scene and .terminal without DDS: grid, markers, help board, text frame."""

from __future__ import annotations

import pytest
from visualization_msgs.msg import Marker

from help_common.constants import Decision
from help_common.validation import Bounds, check_world_state
from help_msgs.msg import GridCell, HelpConfirmation, HelpRequest, RobotState, WorldState
from stl_planner.gridmap import GridMap
from warehouse_viz import scene
from warehouse_viz.terminal import render_frame

MAP = GridMap(["....", ".#..", "...."], name="tiny")   # 4 x 3, one rack at (1, 1)


def cells(*xy: tuple[int, int]) -> list[GridCell]:
    return [GridCell(x=x, y=y) for x, y in xy]


def robot(rid: str, cell: tuple[int, int], status: str, plan=(), plan_step: int = 0,
          request: str = "") -> RobotState:
    return RobotState(robot_id=rid, robot_type="forklift", cell=GridCell(x=cell[0], y=cell[1]),
                      status=status, plan=cells(*plan), plan_step=plan_step,
                      current_request_id=request)


def world(*robots: RobotState, pallets=(("p1", (3, 2)),), step: int = 5) -> WorldState:
    return WorldState(step=step, map_name="tiny", robots=list(robots),
                      pallet_ids=[p for p, _ in pallets], pallets=cells(*[c for _, c in pallets]))


def by_key(array) -> dict[tuple[str, int], Marker]:
    return {(m.ns, m.id): m for m in array.markers}


def test_occupancy_grid_has_walls_at_100_and_rows_flipped_to_y_up():
    grid = scene.occupancy_grid(MAP)
    assert grid.header.frame_id == "map" and grid.info.resolution == 1.0
    assert (grid.info.width, grid.info.height) == (4, 3)
    assert list(grid.data).count(100) == 1 and list(grid.data).count(0) == 11
    # map row 1 (y from the top) is grid row 3 - 1 - 1 = 1; column 1
    assert grid.data[1 * 4 + 1] == 100
    shipped = GridMap.load(__import__("stl_planner.gridmap").gridmap.default_map_path())
    big = scene.occupancy_grid(shipped)
    assert list(big.data).count(100) == sum(row.count("#") for row in shipped.rows)


def test_world_view_keeps_only_the_plan_still_ahead():
    msg = world(robot("fork_a", (0, 0), "executing", [(0, 0), (0, 1), (0, 2), (1, 2)],
                      plan_step=1))
    assert check_world_state(msg, Bounds(4, 3)) == ""
    view = scene.world_view(msg)
    assert view.robots[0].plan_left == ((0, 2), (1, 2))
    assert view.pallets == (("p1", (3, 2)),)


def test_markers_per_robot_coloured_by_status_with_labels_plans_and_pallets():
    msg = world(robot("fork_a", (0, 0), "executing", [(0, 0), (1, 0), (2, 0)]),
                robot("pick_b", (2, 1), "blocked"),
                robot("fork_c", (0, 2), "helping", request="pick_b-1-0"),
                robot("fork_d", (3, 0), "idle"))
    builder = scene.MarkerBuilder()
    array = builder.build(scene.world_view(msg), MAP.height)
    count = scene.counts(array.markers)
    assert count[("robots", Marker.ADD)] == 4 and count[("labels", Marker.ADD)] == 4
    assert count[("plans", Marker.ADD)] == 1 and count[("pallets", Marker.ADD)] == 1
    assert not any(m.action == Marker.DELETE for m in array.markers)
    assert len({(m.ns, m.id) for m in array.markers}) == len(array.markers)   # ids unique
    for rid, status in (("fork_a", "executing"), ("pick_b", "blocked"), ("fork_c", "helping"),
                        ("fork_d", "idle")):
        label = next(m for m in array.markers if m.ns == "labels" and m.text.startswith(rid))
        body = next(m for m in array.markers if m.ns == "robots" and m.id == label.id)
        assert (body.color.r, body.color.g, body.color.b) == pytest.approx(
            scene.STATUS_RGB[status], abs=1e-6)
        assert body.type == Marker.CYLINDER and label.type == Marker.TEXT_VIEW_FACING
    blocked = next(m for m in array.markers if m.ns == "labels" and "pick_b" in m.text)
    assert blocked.text == "pick_b blocked"
    # (2, 1) on a 3-row map is drawn at x = 2.5, y = 3 - 1 - 1 + 0.5 = 1.5
    body = next(m for m in array.markers if m.ns == "robots" and m.id == blocked.id)
    assert (body.pose.position.x, body.pose.position.y) == (2.5, 1.5)
    line = next(m for m in array.markers if m.ns == "plans")
    assert line.type == Marker.LINE_STRIP
    assert [(p.x, p.y) for p in line.points] == [(0.5, 2.5), (1.5, 2.5), (2.5, 2.5)]
    pallet = next(m for m in array.markers if m.ns == "pallets")
    assert (pallet.pose.position.x, pallet.pose.position.y) == (3.5, 0.5)
    assert all(m.header.frame_id == "map" for m in array.markers)


def test_ids_are_stable_and_a_vanished_robot_gets_a_delete():
    builder = scene.MarkerBuilder()
    first = by_key(builder.build(scene.world_view(world(
        robot("a", (0, 0), "executing", [(0, 0), (1, 0)]), robot("b", (3, 0), "idle"))), 3))
    second = builder.build(scene.world_view(world(robot("b", (3, 1), "idle"), pallets=())), 3)
    adds = [m for m in second.markers if m.action == Marker.ADD]
    deletes = {(m.ns, m.id) for m in second.markers if m.action == Marker.DELETE}
    b_id = next(k for k, m in first.items() if m.ns == "labels" and m.text == "b idle")[1]
    assert {(m.ns, m.id) for m in adds} == {("robots", b_id), ("labels", b_id)}
    a_id = next(k for k, m in first.items() if m.ns == "labels" and m.text == "a executing")[1]
    assert deletes == {("robots", a_id), ("labels", a_id), ("plans", a_id), ("pallets", 0)}
    third = builder.build(scene.world_view(world(robot("b", (3, 1), "idle"), pallets=())), 3)
    assert all(m.action == Marker.ADD for m in third.markers)   # a DELETE is sent once


def request(rid: str = "pick_b-1-0", requester: str = "pick_b", cell=(2, 0)) -> HelpRequest:
    return HelpRequest(request_id=rid, requester_id=requester,
                       conflict_cell=GridCell(x=cell[0], y=cell[1]))


def confirmation(decision: int, helper: str = "fork_c", rid: str = "pick_b-1-0",
                 requester: str = "pick_b") -> HelpConfirmation:
    return HelpConfirmation(request_id=rid, requester_id=requester, helper_id=helper,
                            decision=decision)


def test_an_accept_draws_an_arrow_from_the_helper_to_the_conflict_cell_until_close():
    board = scene.HelpBoard()
    builder = scene.MarkerBuilder()
    view = scene.world_view(world(robot("pick_b", (2, 1), "blocked"),
                                  robot("fork_c", (0, 2), "helping")))
    board.on_request(request(), now=0.0)
    array = builder.build(view, 3, board)
    assert scene.counts(array.markers).get(("help_requests", Marker.ADD)) == 1
    assert ("help_awards", Marker.ADD) not in scene.counts(array.markers)
    board.on_confirmation(confirmation(Decision.REJECT, helper="fork_x"), now=1.0)
    board.on_confirmation(confirmation(Decision.ACCEPT, requester="someone_else"), now=1.0)
    assert board.open()[0].helper_id == ""     # an award by another requester is not drawn
    board.on_confirmation(confirmation(Decision.ACCEPT), now=1.0)
    arrow = next(m for m in builder.build(view, 3, board).markers if m.ns == "help_awards")
    assert arrow.type == Marker.ARROW and arrow.action == Marker.ADD
    assert [(p.x, p.y) for p in arrow.points] == [(0.5, 0.5), (2.5, 2.5)]
    board.on_confirmation(confirmation(Decision.CLOSE), now=2.0)
    closed = builder.build(view, 3, board).markers
    assert {m.ns for m in closed if m.action == Marker.DELETE} == {"help_requests",
                                                                    "help_awards"}


def test_the_board_is_bounded_and_forgets_old_requests():
    board = scene.HelpBoard(max_requests=3, ttl=10.0)
    for i in range(5):
        board.on_request(request(rid=f"r-{i}"), now=float(i))
    assert [r.request_id for r in board.open()] == ["r-2", "r-3", "r-4"]
    board.expire(now=13.5)
    assert [r.request_id for r in board.open()] == ["r-4"]


def test_terminal_frame_shows_the_grid_robots_pallets_plans_and_who_is_blocked():
    view = scene.world_view(world(
        robot("fork_a", (0, 0), "executing", [(0, 0), (0, 1), (0, 2)]),
        robot("pick_b", (2, 1), "blocked"),
        robot("fork_c", (3, 1), "helping", request="pick_b-1-0")))
    text = render_frame(view, MAP)
    lines = text.splitlines()
    assert lines[0] == "step 5  map tiny  robots 3  pallets 1"
    assert lines[2] == " 0 1e . . ."
    assert lines[3] == " 1  *##3b2h"      # tags in id order: fork_a, fork_c, pick_b
    assert lines[4] == " 2  * . .[]"
    assert " 3 pick_b         blocked   ( 2,  1)" in text
    assert "fork_c" in lines[-1] and lines[-1].startswith("blocked: pick_b   helping: fork_c")
    assert "\x1b[" not in text
    coloured = render_frame(view, MAP, colour=True)
    assert "\x1b[1;31m3b\x1b[0m" in coloured and "\x1b[1;32m2h\x1b[0m" in coloured
