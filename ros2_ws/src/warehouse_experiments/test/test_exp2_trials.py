"""Experiment 2 end to end through the real nodes: three seeded trials.

Starts the planner, the simulator, the picker's conflict detector and seven robot nodes as
separate processes, runs three trials, and checks them against independent planner calls,
the selection rule and the simulator's ground truth. Each trial's bag is checked too.
"""

from __future__ import annotations

import os

import pytest

from help_agent.protocol import Offer, select_offer
from ros2_lite import bag
from stl_planner.formula import conjoin_texts
from stl_planner.gridmap import GridMap, default_map_path
from stl_planner.planner import plan
from warehouse_experiments.exp2 import core as exp2
from warehouse_experiments.exp2.trial_runner import Experiment, write_summary

SEEDS = (11, 12, 13)


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp2")
    grid = GridMap.load(default_map_path())
    experiment = Experiment(out, domain_id=150 + os.getpid() % 50, horizon=80)
    try:
        records = [experiment.run_trial(exp2.generate_trial(grid, seed, horizon=80),
                                        exp2.STRATEGIES) for seed in SEEDS]
    finally:
        experiment.close()
    return out, grid, records


def test_every_trial_is_cleared_in_simulation(trials):
    _, _, records = trials
    for record in records:
        assert record["awarded"], record["trial"]
        assert record["cleared"], record
        assert tuple(record["pallet_cell"]) != tuple(record["spec"]["help_site"])
        goal = record["spec"]["requester"]["regions"]["picker_1_goal"][0]
        assert record["requester_cell"] == list(goal)


def test_offers_equal_independent_planner_calls(trials):
    _, grid, records = trials
    checked = 0
    for record in records:
        helpers = {h["robot_id"]: h for h in record["spec"]["helpers"]}
        for offer in record["offers"]:
            if not offer["can_help"]:
                assert offer["decline_reason"]
                continue
            helper = helpers[offer["helper"]]
            regions = {**helper["regions"], **offer["help_regions"]}
            result = plan(grid.with_regions(regions), tuple(offer["helper_cell"]),
                          conjoin_texts(helper["tasks"]) or "true", help_spec=offer["help_stl"],
                          horizon=record["spec"]["horizon"])
            assert result.status == "optimal", result.message
            assert (result.tau_help, result.tau_new) == (offer["tau_help"], offer["tau_new"])
            assert result.makespan == offer["new_makespan"]
            checked += 1
    # every trial had a feasible offer, so every trial was checked above at least once
    assert all(any(o["can_help"] for o in r["offers"]) for r in records), records
    assert checked > 0


def test_optimal_awards_the_argmin_and_the_rest_are_judged_on_the_same_offers(trials):
    _, grid, records = trials
    for record in records:
        offers = [Offer(o["helper"], o["can_help"], o["tau_help"], o["tau_new"],
                        tuple(o["helper_cell"]), arrival=o["arrival"]) for o in record["offers"]]
        best = min((o for o in offers if o.can_help), key=lambda o: (o.cost, o.helper_id))
        assert record["awarded"] == best.helper_id
        assert record["strategies"]["optimal"]["added_time"] == best.cost
        closest = select_offer(offers, "closest", tuple(record["spec"]["help_site"]),
                               distance=grid.distance)
        assert record["strategies"]["closest"]["helper_id"] == closest.helper_id
        for strategy in ("closest", "first"):
            assert record["strategies"][strategy]["added_time"] >= best.cost


def test_each_trial_is_recorded_as_a_bag(trials):
    out, _, records = trials
    for record in records:
        info = bag.read_info(out / "bags" / record["trial"])
        counts = info.counts()
        assert counts.get("/help/requests", 0) >= 1
        assert counts.get("/picker_1/help/offers", 0) == len(record["offers"])
        assert counts.get("/world/state", 0) >= record["execution_steps"], (
            record["trial"], counts.get("/world/state", 0), record["execution_steps"])
        assert counts.get("/picker_1/help/acks", 0) >= 1


def test_summary_and_figures(trials):
    out, grid, records = trials
    summary = write_summary(out, records, grid)
    assert summary.trials == len(SEEDS) and summary.cleared == len(SEEDS)
    assert summary.mean_added_time["optimal"] <= summary.mean_added_time["closest"]
    assert summary.mean_added_time["optimal"] <= summary.mean_added_time["first"]
    for name in ("summary.md", "fig3_added_time.png", "fig2_paths.png"):
        assert (out / name).stat().st_size > 0


def test_realised_tau_of_the_awarded_help_agrees_with_the_core_execution(trials):
    """The ROS execution and the simulator core realise the same times for the same offer."""
    from warehouse_experiments.exp2 import execute

    _, grid, records = trials
    for record in records:
        ros = record["realised"]
        assert ros is not None and ros["helper"] == record["awarded"]
        offer = next(o for o in record["offers"] if o["helper"] == record["awarded"])
        core = execute.execute_offer(grid, record["spec"], offer)
        # the pallet is set down exactly when offered, in both executions
        assert ros["tau_help_world"] == offer["tau_help"] == core.tau_help_world
        assert ros["tau_help_monitor"] == offer["tau_help"]
        assert ros["matches"] == core.matches, (record["trial"], core.problems)
        if core.matches:
            assert ros["tau_new_realised"] == offer["tau_new"]
        # the picker drives on as soon as the pallet is off x_c
        assert ros["requester_wait"] == core.passable
