"""Experiment 2's plain core: trial generation, strategy evaluation, summary and plots."""

from __future__ import annotations

import pytest

from help_agent.protocol import Offer
from stl_planner.gridmap import GridMap, default_map_path
from warehouse_experiments.exp2 import core as exp2
from warehouse_sim.world import World


@pytest.fixture(scope="module")
def grid() -> GridMap:
    return GridMap.load(default_map_path())


def test_trials_are_reproducible_and_well_formed(grid):
    first, again, other = (exp2.generate_trial(grid, s) for s in (7, 7, 8))
    assert first.to_dict() == again.to_dict()
    assert first.to_dict() != other.to_dict()
    assert len(first.helpers) == 6
    starts = [h.start for h in first.helpers]
    assert len(set(starts)) == 6 and all(grid.is_free(c) for c in starts)
    assert first.help_site in exp2.aisle_cells(grid)
    assert first.requester.start not in starts
    for helper in first.helpers:
        assert len(helper.tasks) == 2
        assert helper.spec == f"({helper.tasks[0]}) & ({helper.tasks[1]})"
        cells = [c for cells in helper.regions.values() for c in cells]
        assert all(grid.is_free(c) for c in cells) and first.help_site not in cells


def test_aisles_are_the_one_cell_wide_corridors(grid):
    aisles = exp2.aisle_cells(grid)
    assert (4, 2) in aisles and (7, 5) in aisles and (10, 7) in aisles
    assert (0, 0) not in aisles and (4, 8) not in aisles


def _offers() -> list[Offer]:
    return [
        Offer("forklift_1", True, tau_help=9, tau_new=4, helper_cell=(4, 0), arrival=2),
        Offer("forklift_2", True, tau_help=5, tau_new=5, helper_cell=(0, 9), arrival=0),
        Offer("forklift_3", True, tau_help=6, tau_new=2, helper_cell=(14, 9), arrival=1),
        Offer("forklift_4", False, helper_cell=(4, 1), arrival=3),
    ]


def test_strategies_judge_the_same_offers(grid):
    outcomes = exp2.evaluate_strategies(_offers(), (4, 2), grid)
    assert outcomes["optimal"].helper_id == "forklift_3"
    assert outcomes["optimal"].added_time == 8
    # forklift_4 is nearest but declined; forklift_1 is next (2 steps)
    assert outcomes["closest"].helper_id == "forklift_1"
    assert outcomes["closest"].added_time == 13
    assert outcomes["first"].helper_id == "forklift_2"
    assert not outcomes["first"].coincides_with_optimal
    assert outcomes["optimal"].coincides_with_optimal


def test_no_feasible_offer_means_no_choice(grid):
    outcomes = exp2.evaluate_strategies([Offer("forklift_1", False)], (4, 2), grid)
    assert all(o.helper_id is None and o.added_time is None for o in outcomes.values())


def _record(optimal: float, closest: float, first: float, cleared: bool = True) -> dict:
    return {"seed": 0, "cleared": cleared, "strategies": {
        "optimal": {"added_time": optimal, "coincides_with_optimal": True},
        "closest": {"added_time": closest, "coincides_with_optimal": closest == optimal},
        "first": {"added_time": first, "coincides_with_optimal": first == optimal},
    }}


def test_summary_reports_the_papers_figures():
    summary = exp2.summarize([_record(10, 10, 20), _record(10, 20, 20, cleared=False)])
    assert summary.mean_added_time == {"optimal": 10, "closest": 15, "first": 20}
    assert summary.gain_over["closest"] == pytest.approx(1 / 3)
    assert summary.gain_over["first"] == pytest.approx(0.5)
    assert summary.coincidence == {"closest": 0.5, "first": 0.0}
    assert summary.cleared == 1
    table = summary.table_markdown()
    assert "| closest | 15.00 |" in table and "(26%)" in table and "(25%)" in table


def test_plots_are_written(tmp_path, grid):
    records = [_record(10, 12, 20), _record(8, 8, 9)]
    exp2.plot_added_time(records, tmp_path / "fig3.png")
    exp2.plot_paths(grid, [(0, 0), (1, 0), (2, 0)], [(0, 0), (0, 1), (1, 1)],
                    tmp_path / "fig2.png", help_site=(4, 2), drop_site=(5, 1),
                    regions={"forklift_1_pick_1": [(2, 0)]})
    for name in ("fig3.png", "fig2.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000


def test_robots_pass_through_each_other_without_collisions(grid):
    for collisions, expected in ((True, (1, 0)), (False, (2, 0))):
        world = World(grid, robot_collisions=collisions)
        world.add_robot("a", (1, 0), "forklift")
        world.add_robot("b", (2, 0), "forklift")
        world.set_plan("a", [(1, 0), (2, 0)], 1)
        world.set_plan("b", [(2, 0), (1, 0)], 1)
        world.step()
        assert world.robots["a"].cell == expected
