"""The plan and offer checks (issue #27 point 5): plain functions on real planner answers and on
the lies a red team told (1-cell plans, tau 0/0, off-map plans, a picker that offers to lift)."""

from __future__ import annotations

import dataclasses

import pytest

from help_agent import plan_check, planning
from help_agent.plan_check import check_offer, check_plan
from help_common.types import Offer
from stl_planner import planner
from stl_planner.gridmap import GridMap, default_map_path

GRID = GridMap.load(default_map_path())
X_C = (7, 4)
REQUESTER = (7, 3)
FORKLIFT = (7, 9)
SITE = planning.help_site(GRID, X_C, requester_cell=REQUESTER, helper_cell=FORKLIFT)
REGIONS = planning.site_regions(SITE)
HELP = SITE.canonical_stl


@dataclasses.dataclass
class Answer:
    """A PlanPath answer as the robot sees it (robot_agent.PlanOutcome's fields)."""

    path: list
    makespan: int
    orig_path: list = dataclasses.field(default_factory=list)
    orig_makespan: int = 0
    tau_help: int = 0
    tau_new: int = 0


def solve(start, spec, help_spec: str = "") -> Answer:
    r = planner.plan(GRID, start, spec, help_spec=help_spec or None,
                     extra_regions=REGIONS if help_spec else None, horizon=60)
    assert r.status == "optimal", r.message
    return Answer(list(r.path), r.makespan, list(r.orig_path or []), r.orig_makespan or 0,
                  r.tau_help or 0, r.tau_new or 0)


@pytest.fixture(scope="module")
def own() -> Answer:
    return solve((7, 3), "F(dock_west)")


@pytest.fixture(scope="module")
def helped() -> Answer:
    return solve((12, 1), "F(dock_west)", HELP)


def check_help(answer: Answer, start=(12, 1), spec="F(dock_west)") -> str:
    return check_plan(answer, GRID, start, spec, HELP, REGIONS)


# ------------------------------------------------------------------ planner answers


def test_genuine_answers_pass(own, helped):
    assert check_plan(own, GRID, (7, 3), "F(dock_west)") == ""
    assert check_help(helped) == ""
    no_tasks = solve(FORKLIFT, "true", HELP)
    assert check_plan(no_tasks, GRID, FORKLIFT, "true", HELP, REGIONS) == ""
    assert check_plan(Answer([(7, 3)], 0), GRID, (7, 3), "") == ""     # no tasks: stay


def test_a_one_cell_plan_does_not_satisfy_the_own_tasks():
    problem = check_plan(Answer([(7, 3)], 0), GRID, (7, 3), "F(dock_west)")
    assert "does not satisfy the own tasks" in problem


def test_a_one_cell_help_plan_with_tau_zero_is_refused():
    lie = Answer([FORKLIFT], 0, [FORKLIFT], 0, 0, 0)
    assert "does not satisfy the help task" in check_plan(lie, GRID, FORKLIFT, "true", HELP,
                                                           REGIONS)


def test_the_plan_must_start_at_the_robots_cell(own):
    assert "starts at [7, 3], not at [7, 2]" in check_plan(own, GRID, (7, 2), "F(dock_west)")


def test_every_step_moves_to_an_adjacent_free_cell_on_the_map(own):
    jump = dataclasses.replace(own, path=[own.path[0]] + own.path[2:], makespan=own.makespan - 1)
    assert "jumps" in check_plan(jump, GRID, (7, 3), "F(dock_west)")
    rack = (3, 3)
    assert not GRID.is_free(rack)
    through = Answer([(2, 3), rack, (4, 3)], 2)
    assert "not a free cell" in check_plan(through, GRID, (2, 3), "true")
    off_map = Answer([(14, 0), (15, 0)], 1)
    assert "not a free cell" in check_plan(off_map, GRID, (14, 0), "true")


def test_the_makespan_must_be_the_paths_length_and_the_monitors(own):
    assert "path has" in check_plan(dataclasses.replace(own, makespan=own.makespan + 1), GRID,
                                    (7, 3), "F(dock_west)")
    parked = dataclasses.replace(own, path=own.path + [own.path[-1]],
                                 makespan=own.makespan + 1)
    assert f"monitor finds {own.makespan}" in check_plan(parked, GRID, (7, 3), "F(dock_west)")


@pytest.mark.parametrize("field, value, words", [
    ("tau_help", 0, "tau_help 0 but the monitor finds"),
    ("tau_new", 0, "tau_new 0 but makespan - orig_makespan"),
    ("orig_makespan", 1, "orig_makespan 1 but orig_path has"),
    ("orig_path", [], "no original plan"),
])
def test_the_taus_are_recomputed_from_the_paths(helped, field, value, words):
    assert getattr(helped, field) != value
    assert words in check_help(dataclasses.replace(helped, **{field: value}))


def test_an_inflated_orig_plan_cannot_shrink_tau_new(helped):
    # a longer original plan (parking at the end) would make tau_new look smaller
    longer = helped.orig_path + [helped.orig_path[-1]] * 3
    lie = dataclasses.replace(helped, orig_path=longer, orig_makespan=len(longer) - 1,
                              tau_new=helped.makespan - (len(longer) - 1))
    assert "orig_makespan" in check_help(lie) and "monitor finds" in check_help(lie)


def test_overlong_or_garbage_answers_are_refused_without_raising():
    long = Answer([(0, 0)] * (plan_check.MAX_PLAN_STEPS + 2), plan_check.MAX_PLAN_STEPS + 1)
    assert "steps (at most" in check_plan(long, GRID, (0, 0), "true")
    assert "could not be checked" in check_plan(Answer([("a", None)], 0), GRID, (0, 0), "true")
    assert check_plan(Answer([], 0), GRID, (0, 0), "true") == "the path is empty"
    assert "could not be checked" in check_plan(Answer([(0, 0)], 0), GRID, (0, 0), "F(nowhere)")


def test_the_step_bound_is_the_planners_horizon_limit():
    assert plan_check.MAX_PLAN_STEPS == planner.MAX_HORIZON


# ------------------------------------------------------------------ offers


def honest_offer(answer: Answer, cell=(12, 1), **changes) -> Offer:
    offer = Offer("forklift_2", True, answer.tau_help, answer.tau_new, cell,
                  GRID.distance(cell, X_C), "r1", plan=tuple(answer.path))
    return dataclasses.replace(offer, **changes)


LIFTS = "can navigate; can lift pallets"
CANNOT_LIFT = "can navigate; cannot lift pallets"


def test_an_honest_offer_passes(helped):
    assert check_offer(honest_offer(helped), GRID, X_C, seen_cells=[(12, 1)],
                       capabilities=LIFTS, required=["lift"]) == ""
    # nothing known of the sender: only what the map and the offer itself say is checked
    assert check_offer(honest_offer(helped), GRID, X_C) == ""


def test_the_red_team_picker_offering_tau_zero_is_refused():
    lie = Offer("mobile_2", True, 0, 0, (3, 9), 0, "r1")
    problem = check_offer(lie, GRID, X_C, seen_cells=[(3, 9)], capabilities=CANNOT_LIFT,
                          required=["lift"])
    assert "own state says it cannot lift pallets" in problem
    # even with lifting granted, tau 0 is less than the way to the pallet
    problem = check_offer(lie, GRID, X_C, seen_cells=[(3, 9)], capabilities=LIFTS,
                          required=["lift"])
    assert "tau_help 0 is less than" in problem


def test_an_ability_the_sender_does_not_state_is_one_it_lacks(helped):
    assert "cannot lift pallets" in check_offer(honest_offer(helped), GRID, X_C,
                                                capabilities="can navigate", required=["lift"])
    assert check_offer(honest_offer(helped), GRID, X_C, capabilities="can navigate",
                       required=[]) == ""


def test_the_helper_cell_must_be_where_the_world_showed_it(helped):
    offer = honest_offer(helped)
    assert check_offer(offer, GRID, X_C, seen_cells=[(12, 0), (13, 1)]) == ""   # one step off
    far = check_offer(offer, GRID, X_C, seen_cells=[(0, 9)])
    assert "not where the world showed forklift_2" in far and "last at [0, 9]" in far


def test_a_claimed_cell_next_to_the_pallet_does_not_hide_a_far_robot():
    near = (7, 5)                              # below x_c: would win "closest" and "optimal"
    lie = Offer("forklift_2", True, 1, 0, near, 1, "r1")
    assert "not where the world showed" in check_offer(lie, GRID, X_C, seen_cells=[(12, 1)])


def test_distance_to_conflict_cannot_be_understated(helped):
    problem = check_offer(honest_offer(helped, distance_to_conflict=0), GRID, X_C)
    assert "distance_to_conflict 0" in problem


def test_the_offered_plan_starts_at_the_helper_cell_and_reaches_the_pallet(helped):
    moved = honest_offer(helped, plan=tuple(helped.path[1:]))
    assert "the offered plan: path starts at" in check_offer(moved, GRID, X_C)
    idle = honest_offer(helped, plan=((12, 1),) * (helped.tau_help + 1))
    assert "does not reach the conflict cell" in check_offer(idle, GRID, X_C)
    short = honest_offer(helped, plan=tuple(helped.path[:3]))
    assert "exceed the offered plan" in check_offer(short, GRID, X_C)
    off_map = honest_offer(helped, plan=((12, 1), (12, -1)))
    assert "not a free cell" in check_offer(off_map, GRID, X_C)


def test_declines_and_garbage_are_not_exceptions():
    assert check_offer(Offer("x", False, 0, 0, (99, 99)), GRID, X_C) == ""
    assert "no helper_cell" in check_offer(Offer("x", True, 3, 0, None), GRID, X_C)
    assert "not a free cell" in check_offer(Offer("x", True, 3, 0, (99, 99)), GRID, X_C)
    assert "could not be checked" in check_offer(Offer("x", True, "?", 0, (12, 1)), GRID, X_C)
