"""The simulator's world survives a restart (issue #27): save/restore as plain functions.

``world_to_dict``/``world_from_dict`` round-trip every field the stepping rules read, the file
is written atomically, and a saved world that does not fit (corrupt, foreign, edited) is refused
with a ``WorldError`` instead of giving a half-restored world.
"""

from __future__ import annotations

import json

import pytest

from warehouse_sim.scenario import Scenario, Simulation, load_gridmap
from warehouse_sim.world import (
    World,
    WorldError,
    load_state,
    save_state,
    scenario_fingerprint,
    world_from_dict,
    world_to_dict,
)

SCENARIO = """
name: restart
robot_collisions: false
robots:
  - {id: fork, type: forklift, start: [7, 0],
     plan: [[7, 0], [7, 1], [7, 2], [7, 3], [7, 4]], pick_steps: [1], place_steps: [3]}
  - {id: picker, type: mobile_picker, start: [4, 2]}
pallets:
  - {id: blocker, cell: [7, 1]}
events:
  - step: 6
    drop_pallet: {cell: [10, 5], id: late}
"""


@pytest.fixture(scope="module")
def gridmap():
    return load_gridmap()


def _moved(gridmap, steps: int) -> Simulation:
    sim = Simulation(gridmap, Scenario.from_yaml_text(SCENARIO))
    sim.world.set_plan("picker", [(4, 2), (4, 3), (4, 4)], 3)
    for _ in range(steps):
        sim.step()
    return sim


def test_a_saved_world_is_restored_exactly_and_steps_on_the_same(gridmap, tmp_path):
    sim = _moved(gridmap, 2)                       # the forklift carries the pallet at (7, 2)
    fork = sim.world.robots["fork"]
    assert fork.carrying == "blocker" and fork.cell == (7, 2)
    sim.world.halt("picker")
    path = tmp_path / "state.json"
    save_state(str(path), {"world": world_to_dict(sim.world)})
    restored = world_from_dict(load_state(str(path))["world"], gridmap)
    assert world_to_dict(restored) == world_to_dict(sim.world)
    twin = Simulation(gridmap, Scenario.from_yaml_text(SCENARIO))
    twin.resume(restored)
    for _ in range(5):
        sim.step()
        twin.step()
        assert world_to_dict(twin.world) == world_to_dict(sim.world)
    # the pallet stays where the forklift put it; the halted picker stayed; the event of
    # step 6 was applied once, after the restore
    assert twin.world.pallets["blocker"].cell == (7, 3)
    picker = twin.world.robots["picker"]
    assert picker.cell == (4, 4) and picker.status == "offline"
    assert "late" in twin.world.pallets


def test_injections_already_applied_are_not_applied_again(gridmap):
    sim = _moved(gridmap, 7)
    assert sim.world.pallets["late"].cell == (10, 5)
    twin = Simulation(gridmap, Scenario.from_yaml_text(SCENARIO))
    twin.resume(world_from_dict(world_to_dict(sim.world), gridmap))
    twin.step()                                    # no "pallet late already exists" failure
    assert not [e for e in twin.world.events if e.kind == "drop_failed"]


def test_robots_may_share_a_cell_without_collisions(gridmap):
    world = World(gridmap, robot_collisions=False)
    world.add_robot("a", (7, 0))
    world.set_plan("a", [(7, 0), (7, 1)], 1)
    world.add_robot("b", (7, 2))
    world.set_plan("b", [(7, 2), (7, 1)], 1)
    world.step()
    assert world.robots["a"].cell == world.robots["b"].cell
    assert world_to_dict(world_from_dict(world_to_dict(world), gridmap)) == world_to_dict(world)


@pytest.mark.parametrize("edit", [
    lambda d: d.update(format=99),
    lambda d: d["robots"][0].update(cell=[2, 2]),              # a rack cell
    lambda d: d["robots"][0].update(plan_step=50),
    lambda d: d["robots"][0].update(carrying="ghost"),
    lambda d: d["pallets"][0].update(carrier="nobody"),
    lambda d: d["robots"].append(dict(d["robots"][0])),        # duplicate id
    lambda d: d.pop("robots"),
    lambda d: d.update(step=-1),
    lambda d: d["robots"][0].update(plan="not a list"),
])
def test_a_saved_world_that_does_not_fit_is_refused(gridmap, edit):
    data = world_to_dict(_moved(gridmap, 2).world)
    edit(data)
    with pytest.raises(WorldError):
        world_from_dict(data, gridmap)


def test_the_state_file_is_replaced_atomically_and_corrupt_files_are_reported(tmp_path):
    path = tmp_path / "sub" / "state.json"
    assert load_state(str(path)) is None
    save_state(str(path), {"n": 1})
    save_state(str(path), {"n": 2})
    assert json.loads(path.read_text()) == {"n": 2}
    assert [p.name for p in path.parent.iterdir()] == ["state.json"]   # no temporary left
    path.write_text('{"n": ')
    with pytest.raises(WorldError, match="cannot read"):
        load_state(str(path))
    path.write_text("[1, 2]")
    with pytest.raises(WorldError, match="not a JSON object"):
        load_state(str(path))


def test_the_fingerprint_tells_scenarios_apart():
    assert scenario_fingerprint(SCENARIO) == scenario_fingerprint(SCENARIO)
    assert scenario_fingerprint(SCENARIO) != scenario_fingerprint(SCENARIO + " ")
