"""World stepping rules, pick/place, plan adoption and scenario loading."""

from __future__ import annotations

import random

import pytest

from warehouse_sim.scenario import Scenario, ScenarioError, Simulation, load_gridmap
from warehouse_sim.world import World, WorldError


@pytest.fixture(scope="module")
def gridmap():
    return load_gridmap()


@pytest.fixture
def world(gridmap):
    return World(gridmap)


def column(x: int, y0: int, y1: int) -> list[tuple[int, int]]:
    step = 1 if y1 >= y0 else -1
    return [(x, y) for y in range(y0, y1 + step, step)]


def test_default_map_shape(gridmap):
    assert (gridmap.width, gridmap.height) == (15, 10)
    assert not gridmap.is_free((2, 2)) and gridmap.is_free((4, 2))


def test_robot_follows_plan_and_goes_idle(world):
    world.add_robot("m", (7, 0))
    assert world.set_plan("m", column(7, 0, 3), 1)
    for expected in [(7, 1), (7, 2), (7, 3)]:
        world.step()
        assert world.robots["m"].cell == expected
    assert world.robots["m"].status == "idle"
    world.step()
    assert world.robots["m"].cell == (7, 3) and world.step_count == 4


def test_plan_must_start_at_current_cell(world):
    world.add_robot("m", (7, 0))
    with pytest.raises(WorldError, match=r"plan\[0\] must be the robot's current cell"):
        world.set_plan("m", column(7, 1, 3), 1)


def test_plan_rejects_jumps_and_racks(world):
    world.add_robot("m", (4, 0))
    with pytest.raises(WorldError, match="jumps"):
        world.set_plan("m", [(4, 0), (4, 2)], 1)
    with pytest.raises(WorldError, match="not a free map cell"):
        world.set_plan("m", [(4, 0), (4, 1), (3, 1), (3, 2)], 1)


def test_same_revision_is_ignored_new_revision_restarts(world):
    world.add_robot("m", (7, 0))
    world.set_plan("m", column(7, 0, 4), 1)
    world.step()
    world.step()
    assert not world.set_plan("m", column(7, 0, 4), 1)       # re-published state
    assert world.robots["m"].plan_step == 2
    assert world.set_plan("m", [(7, 2), (7, 1)], 2)
    world.step()
    assert world.robots["m"].cell == (7, 1) and world.robots["m"].plan_step == 1
    assert world.set_plan("m", [(7, 1), (7, 2)], 1)           # a restarted process


def test_pallet_blocks_robot_until_removed(world):
    world.add_robot("m", (7, 0))
    pallet = world.add_pallet((7, 2), "blocker")
    world.set_plan("m", column(7, 0, 4), 1)
    world.step()
    events = world.step()
    robot = world.robots["m"]
    assert robot.cell == (7, 1) and robot.status == "blocked"
    assert any(e.kind == "blocked" and e.pallet_id == "blocker" for e in events)
    world.step()
    assert robot.cell == (7, 1) and robot.plan_step == 1
    world.remove_pallet(pallet.pallet_id)
    world.step()
    assert robot.cell == (7, 2) and robot.status == "executing"


def test_robot_waits_for_a_standing_robot(world):
    world.add_robot("a", (7, 0))
    world.add_robot("b", (7, 2))
    world.set_plan("a", column(7, 0, 3), 1)
    world.step()
    world.step()
    assert world.robots["a"].cell == (7, 1) and world.robots["a"].status == "waiting"


def test_robots_can_follow_each_other(world):
    world.add_robot("a", (7, 0))
    world.add_robot("b", (7, 1))
    world.set_plan("a", column(7, 0, 3), 1)
    world.set_plan("b", column(7, 1, 4), 1)
    world.step()
    assert world.robots["a"].cell == (7, 1) and world.robots["b"].cell == (7, 2)


def test_swap_and_same_target_conflicts(world):
    world.add_robot("a", (5, 0))
    world.add_robot("b", (6, 0))
    world.set_plan("a", [(5, 0), (6, 0)], 1)
    world.set_plan("b", [(6, 0), (5, 0)], 1)
    world.step()
    assert (world.robots["a"].cell, world.robots["b"].cell) == ((5, 0), (6, 0))
    assert world.robots["a"].status == world.robots["b"].status == "waiting"

    other = World(world.gridmap)
    other.add_robot("a", (5, 1))
    other.add_robot("b", (7, 1))
    other.set_plan("a", [(5, 1), (6, 1)], 1)
    other.set_plan("b", [(7, 1), (6, 1)], 1)
    other.step()
    assert other.robots["a"].cell == (6, 1)            # smaller id first
    assert other.robots["b"].cell == (7, 1) and other.robots["b"].status == "waiting"


def test_halted_robot_stays_put_and_is_offline(world):
    world.add_robot("m", (7, 0))
    world.set_plan("m", column(7, 0, 5), 1)
    world.step()
    assert world.halt("m")
    for _ in range(3):
        world.step()
    robot = world.robots["m"]
    assert robot.cell == (7, 1) and robot.status == "offline"
    assert not world.halt("m")                                # halting twice changes nothing


def test_halted_robot_resumes_the_plan_it_names(world):
    world.add_robot("m", (7, 0))
    world.set_plan("m", column(7, 0, 4), 3)
    world.step()
    world.halt("m")
    world.step()
    assert world.set_plan("m", column(7, 0, 4), 3)            # it was only slow: resume
    robot = world.robots["m"]
    assert robot.plan_step == 1 and robot.status == "executing"
    world.step()
    assert robot.cell == (7, 2)
    assert not world.set_plan("m", column(7, 0, 4), 3)        # and the usual rule again


def test_restarted_robot_is_adopted_with_a_lower_revision(world):
    world.add_robot("f", (5, 0), "forklift")
    world.add_pallet((7, 0), "p")
    world.set_plan("f", [(5, 0), (6, 0), (7, 0), (7, 1)], 9, pick_steps=[2])
    world.step()
    world.halt("f")
    for _ in range(4):
        world.step()
    assert world.pallet_at((7, 0)) is not None                # the dead plan did not pick it
    assert world.set_plan("f", [(6, 0), (5, 0)], 1)           # a new process counts from 1
    world.step()
    assert world.robots["f"].cell == (5, 0) and world.robots["f"].halted is None


def test_halt_keeps_what_the_robot_carries(world):
    world.add_robot("f", (5, 0), "forklift")
    world.add_pallet((6, 0), "p")
    world.set_plan("f", [(5, 0), (6, 0), (6, 1), (7, 1)], 1, pick_steps=[1])
    world.step()
    world.step()
    world.halt("f")
    world.step()
    assert world.robots["f"].carrying == "p" and world.pallets["p"].cell == (6, 1)


def test_forklift_picks_carries_and_places(world):
    world.add_robot("f", (5, 0), "forklift")
    world.add_pallet((7, 0), "p")
    plan = [(5, 0), (6, 0), (7, 0), (7, 1), (8, 1)]
    world.set_plan("f", plan, 1, pick_steps=[2], place_steps=[4])
    events = [e for _ in range(4) for e in world.step()]
    kinds = [e.kind for e in events]
    assert kinds.count("pick") == 1 and kinds.count("place") == 1
    assert world.pallets["p"].cell == (8, 1) and world.pallets["p"].carrier is None
    assert world.robots["f"].carrying is None
    assert world.pallet_at((7, 0)) is None


def test_forklift_without_pick_step_is_blocked(world):
    world.add_robot("f", (5, 0), "forklift")
    world.add_pallet((6, 0))
    world.set_plan("f", [(5, 0), (6, 0)], 1)
    world.step()
    assert world.robots["f"].cell == (5, 0) and world.robots["f"].status == "blocked"


def test_pick_at_index_zero_and_carrying_moves_pallet(world):
    world.add_robot("f", (5, 0), "forklift")
    world.add_pallet((5, 0), "p")
    world.set_plan("f", [(5, 0), (5, 1)], 1, pick_steps=[0])
    world.step()
    assert world.robots["f"].carrying == "p" and world.pallets["p"].cell == (5, 1)
    assert world.pallet_at((5, 0)) is None and world.pallet_at((5, 1)) is None


def test_robot_that_cannot_lift_rejects_pick_steps(world):
    world.add_robot("m", (5, 0), "mobile_picker")
    with pytest.raises(WorldError, match="cannot lift"):
        world.set_plan("m", [(5, 0), (6, 0)], 1, pick_steps=[1])


def test_helper_clears_the_aisle_for_the_requester(world):
    """Experiment-2 in miniature: a forklift moves the pallet, the mobile robot passes."""
    world.add_robot("m", (7, 0))
    world.add_robot("f", (9, 1), "forklift")
    world.add_pallet((7, 2), "blocker")
    world.set_plan("m", column(7, 0, 5), 1)
    world.step()
    world.step()
    assert world.robots["m"].status == "blocked"
    help_plan = [(9, 1), (8, 1), (8, 1), (8, 1), (7, 1)]
    assert not world.set_plan("m", column(7, 0, 5), 1)
    world.set_plan("m", [(7, 1)] + [(6, 1)] * 7 + [(7, 1), (7, 2), (7, 3)], 2)
    world.set_plan("f", help_plan + [(7, 2), (7, 1), (8, 1), (9, 1)], 1,
                   pick_steps=[5], place_steps=[8])
    for _ in range(12):
        world.step()
    assert world.pallets["blocker"].cell == (9, 1)
    assert world.robots["m"].cell == (7, 3)


def test_add_errors_are_readable(world):
    with pytest.raises(WorldError, match="not a free map cell"):
        world.add_robot("r", (2, 2))
    world.add_robot("r", (0, 0))
    with pytest.raises(WorldError, match="already exists"):
        world.add_robot("r", (1, 0))
    with pytest.raises(WorldError, match="r is there"):
        world.add_pallet((0, 0))


SCENARIO = """
name: aisle_2_blocked
map: warehouse_15x10
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0], plan: [[7, 0], [7, 1], [7, 2], [7, 3]]}
  - {id: forklift_1, type: forklift, start: [0, 9]}
pallets:
  - {id: pallet_1, cell: [3, 9]}
events:
  - step: 1
    drop_pallet: {id: blocker, ahead_of: mobile_1, region: "aisle_*_entrance"}
  - step: 5
    remove_pallet: {id: blocker}
"""


def test_scenario_injects_pallet_at_aisle_entrance(gridmap):
    scenario = Scenario.from_yaml_text(SCENARIO)
    sim = Simulation(gridmap, scenario)
    assert sim.world.robots["forklift_1"].can_lift
    assert not sim.world.robots["mobile_1"].can_lift
    sim.step()
    assert sim.world.pallets["blocker"].cell == (7, 2)
    sim.step()
    assert sim.world.robots["mobile_1"].status == "blocked"
    for _ in range(3):
        sim.step()
    assert "blocker" not in sim.world.pallets               # removed before step 5's moves
    assert sim.world.robots["mobile_1"].cell == (7, 2)
    sim.reset()
    assert sim.step_count == 0 and "blocker" not in sim.world.pallets
    assert sim.world.robots["mobile_1"].cell == (7, 0)


def test_robot_node_plan_overrides_scenario_plan(gridmap):
    sim = Simulation(gridmap, Scenario.from_yaml_text(SCENARIO))
    assert sim.world.set_plan("mobile_1", [(7, 0), (6, 0)], 0)


def test_random_conflicts_are_seeded(gridmap):
    text = """
robots:
  - {id: m, start: [7, 0], plan: [[7, 0], [7, 1], [7, 2], [7, 3], [7, 4], [7, 5]]}
random_conflicts: {seed: 11, count: 1, robots: [m], steps: [1, 2], max_ahead: 3}
"""
    def dropped(seed_text: str) -> list[tuple[int, tuple[int, int]]]:
        sim = Simulation(gridmap, Scenario.from_yaml_text(seed_text))
        for _ in range(3):
            sim.step()
        return [(e.step, e.cell) for e in sim.world.events if e.kind == "drop_pallet"]

    first = dropped(text)
    assert len(first) == 1 and first == dropped(text)
    assert first[0][1] in [(7, y) for y in range(1, 6)]
    world = World(gridmap)
    world.add_robot("m", (7, 0))
    world.set_plan("m", [(7, 0), (7, 1), (7, 2)], 1)
    a = world.drop_random_pallet_ahead(random.Random(3))
    assert a is not None and a.cell in [(7, 1), (7, 2)]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("robots: [1, 2", "not valid YAML"),
        ("robot: []", "unknown keys"),
        ("robots: [{id: r}]", "needs at least 'id' and 'start'"),
        ("robots: [{id: r, start: [a, 1]}]", "two integers"),
        ("events: [{step: 1}]", "exactly one of"),
        ("events: [{step: 1, drop_pallet: {id: x}}]", "needs 'cell' or 'ahead_of'"),
    ],
)
def test_bad_scenarios_give_readable_errors(text, match):
    with pytest.raises(ScenarioError, match=match):
        Scenario.from_yaml_text(text)


def test_robot_on_rack_is_refused(gridmap):
    with pytest.raises(WorldError, match="not a free map cell"):
        Simulation(gridmap, Scenario.from_yaml_text("robots: [{id: r, start: [2, 2]}]"))


def test_failed_injection_does_not_stop_the_sim(gridmap):
    text = "robots: [{id: r, start: [0, 0]}]\nevents: [{step: 1, drop_pallet: {ahead_of: r}}]"
    sim = Simulation(gridmap, Scenario.from_yaml_text(text))
    events = sim.step()
    assert any(e.kind == "drop_failed" and "no cells ahead" in e.message for e in events)


def test_failed_load_keeps_the_old_scenario(gridmap):
    sim = Simulation(gridmap, Scenario.from_yaml_text(SCENARIO))
    sim.step()
    with pytest.raises(WorldError):
        sim.load(Scenario.from_yaml_text("robots: [{id: x, start: [2, 2]}]"))
    assert sim.step_count == 1 and sim.scenario.name == "aisle_2_blocked"
    sim.reset()
    assert "mobile_1" in sim.world.robots


def test_shipped_scenario_blocks_the_mobile_robot(gridmap):
    from pathlib import Path

    from warehouse_sim.camera import render_robot_view
    from warehouse_sim.detector import OpenCVDetector

    path = (Path(__file__).resolve().parents[2] / "warehouse_bringup" / "scenarios"
            / "aisle_2_blocked.yaml")
    scenario = Scenario.load(path)
    assert scenario.resolve_map_path().name == "warehouse_15x10.yaml"
    sim = Simulation(load_gridmap(scenario.resolve_map_path()), scenario)
    for _ in range(3):
        sim.step()
    robot = sim.world.robots["mobile_1"]
    assert sim.world.pallets["blocker"].cell == (7, 2) and robot.status == "blocked"
    report = OpenCVDetector().detect(render_robot_view(sim.world, "mobile_1"), robot.cell,
                                     robot.heading(), robot.remaining_path())
    assert report is not None and report.cell == (7, 2)
