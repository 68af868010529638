"""Help site, canonical help task, pick/place steps and the meaning check (no ROS)."""

from __future__ import annotations

import pytest

from help_agent import planning
from stl_planner import parser
from stl_planner.gridmap import GridMap, default_map_path


@pytest.fixture(scope="module")
def grid() -> GridMap:
    return GridMap.load(default_map_path())


def test_task_spec_conjoins_tasks():
    assert planning.task_spec([]) == ""
    assert planning.task_spec(["F(dock_west)"]) == "F(dock_west)"
    assert planning.task_spec(["F(a)", " ", "G(b)"]) == "(F(a)) & (G(b))"


def test_check_tasks_reports_bad_formulas(grid):
    assert planning.check_tasks(["F(dock_west)", "pnp(shelf_a, dock_east)"], grid.regions) == ""
    assert "unknown region 'nowhere'" in planning.check_tasks(["F(nowhere)"], grid.regions)
    assert "task 0" in planning.check_tasks(["F((dock_west"], grid.regions)


def test_drop_site_leaves_the_one_cell_aisle(grid):
    # (7,3)/(7,5) are aisle cells, (7,2)/(7,6) named regions, (7,1) and (7,7)/(7,8) sit at the
    # mouths of aisle 2: the nearest open cell is (6,1) in the cross aisle (ties by (y, x))
    assert planning.choose_drop_site(grid, (7, 4)) == (6, 1)
    # a cell on someone's path is not used
    assert planning.choose_drop_site(grid, (7, 4), avoid=[(6, 1)]) == (8, 1)


def test_drop_site_is_reached_around_the_requester(grid):
    # the requester waits at (7,3) in front of the pallet: the helper must leave downwards
    assert planning.choose_drop_site(grid, (7, 4), blocked=[(7, 3)]) == (6, 8)


def test_drop_site_never_cuts_the_helper_off_from_the_pallet(grid):
    """The requester at (7,1) closes aisle 2 from above; the helper comes from below.

    pnp forbids entering the place region before the pick, so a drop site on the helper's only
    way in would make the help task infeasible.
    """
    from stl_planner import planner

    site = planning.help_site(grid, (7, 4), requester_cell=(7, 1), helper_cell=(0, 8),
                              known_paths=[[(7, 1), (7, 2), (7, 3), (7, 4), (7, 5), (7, 6)]])
    result = planner.plan(grid, (0, 8), "F(staging_west)", help_spec=site.canonical_stl,
                          horizon=40, extra_regions=planning.site_regions(site))
    assert result.status == "optimal", (site, result.message)
    assert (7, 1) not in result.path[:result.path.index((7, 4)) + 1]
    assert planning.validate_help_path(result.path, site, grid) == ""


def test_help_site_builds_a_parsable_canonical_task(grid):
    site = planning.help_site(grid, (7, 4))
    assert site.canonical_stl == f"pnp(help_site, drop_site) & {planning.KEEP_OFF_DROP}"
    assert (site.help_cell, site.drop_cell, site.requester_cell) == ((7, 4), (6, 1), None)
    with_requester = planning.help_site(grid, (7, 4), requester_cell=(7, 3),
                                        known_paths=[[(7, 8), (8, 8)]])
    assert with_requester.canonical_stl == (
        f"pnp(help_site, drop_site) & (~requester_site U drop_site) & {planning.KEEP_OFF_DROP}")
    assert with_requester.drop_cell == (6, 8)          # (7,8) is on a known path
    regions = planning.site_regions(with_requester)
    assert regions == {"help_site": [(7, 4)], "drop_site": [(6, 8)],
                       "requester_site": [(7, 3)]}
    parser.parse(with_requester.canonical_stl, regions=list(regions))
    with pytest.raises(ValueError, match="not a free cell"):
        planning.help_site(grid, (2, 2))


def test_carry_steps_follow_pick_and_place(grid):
    site = planning.help_site(grid, (7, 4))
    path = [(7, 7), (7, 6), (7, 5), (7, 4), (7, 3), (7, 2), (7, 1), (6, 1)]
    regions = {**grid.regions, **planning.site_regions(site)}
    assert planning.carry_steps(path, site.canonical_stl, regions) == ([3], [7])
    assert planning.help_done_step(path, site) == 7
    # the joint plan: help first, then the robot's own pick-and-place shelf_e -> dock_east
    joint = "(pnp(help_site, drop_site)) & (pnp(shelf_e, dock_east))"
    full = [(7, 5), (7, 4), (7, 3), (7, 2), (7, 1), (6, 1), (7, 1), (8, 1), (9, 1), (10, 1),
            (10, 2), (10, 3), (10, 4), (10, 5), (10, 6), (10, 7), (10, 8), (11, 8), (12, 8),
            (13, 8), (14, 8), (14, 9)]
    assert planning.carry_steps(full, joint, regions) == ([1, 12], [5, 21])
    assert planning.carry_steps(path, "", regions) == ([], [])


def test_validate_help_path_checks_the_meaning(grid):
    site = planning.help_site(grid, (7, 4))
    good = [(7, 6), (7, 5), (7, 4), (7, 3), (7, 2), (7, 1), (6, 1)]
    assert planning.validate_help_path(good, site, grid) == ""
    assert "never reaches" in planning.validate_help_path([(7, 7), (7, 8)], site, grid)
    stays = [(7, 6), (7, 5), (7, 4), (7, 5)]
    assert "does not satisfy" in planning.validate_help_path(stays, site, grid)
