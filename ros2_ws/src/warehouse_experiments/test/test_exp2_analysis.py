"""Experiment 2's selection rules, statistics, execution check, sensitivity pricing, summary."""

from __future__ import annotations

import json
import math

import pytest

from help_agent import planning
from stl_planner.gridmap import GridMap, default_map_path
from stl_planner.planner import plan
from warehouse_experiments.exp2 import core as exp2
from warehouse_experiments.exp2 import execute, pricing, stats, strategies, summarize
from warehouse_experiments.exp2.trial_runner import _recorded, write_atomic


@pytest.fixture(scope="module")
def grid() -> GridMap:
    return GridMap.load(default_map_path())


def _answer(helper, cell, tau_help=0, tau_new=0, *, can_help=True, solve=0.1, arrival=0):
    return {"helper": helper, "can_help": can_help, "tau_help": tau_help, "tau_new": tau_new,
            "helper_cell": list(cell), "solve_seconds": solve, "arrival": arrival}


def _answers():
    # x_c = (4, 2), an aisle cell of the default map; forklift_4 stands nearest but declines
    return [
        _answer("forklift_1", (0, 1), 9, 4, solve=0.30, arrival=2),
        _answer("forklift_2", (0, 9), 5, 5, solve=0.05, arrival=1),
        _answer("forklift_3", (14, 9), 6, 2, solve=0.20, arrival=0),
        _answer("forklift_4", (4, 1), can_help=False, arrival=3),
        _answer("forklift_5", (7, 3), 7, 1, solve=0.40, arrival=4),
    ]


def test_each_rule_picks_by_its_own_criterion(grid):
    xc = (4, 2)
    choices = strategies.choose_all(_answers(), xc, grid.distance)
    # optimal: least cost, ties by id: forklift_3 (8) and forklift_5 (8) -> forklift_3
    assert choices["optimal"].helper == "forklift_3" and choices["optimal"].cost == 8
    # H2 (paper): least recorded planning time among feasible offers, not arrival order
    assert choices["h2_solve"].helper == "forklift_2"
    assert choices["h2_arrival"].helper == "forklift_3"
    # H1 by path: forklift_1 at (0, 1) needs 5 steps, forklift_5 at (7, 3) 6 around the rack;
    # the declining forklift_4 is skipped by the paper's H1 and a failure for the strict one
    assert grid.distance((0, 1), xc) == 5 and grid.distance((7, 3), xc) == 6
    assert choices["h1_path"].helper == "forklift_1" and choices["h1_path"].cost == 13
    assert choices["h1_strict"].failed and choices["h1_strict"].helper is None
    assert strategies.nearest_declined(_answers(), xc, grid.distance)
    # straight-line metrics ignore the racks: forklift_5 is 4 (Manhattan) / 3.2 away
    assert choices["h1_manhattan"].helper == "forklift_5"
    assert choices["h1_euclid"].helper == "forklift_5"
    # coincidence: forklift_5 ties the optimum's cost but is not the optimal robot
    assert choices["h1_manhattan"].same_robot == 0.0
    assert choices["h1_manhattan"].equal_cost == 1.0
    assert choices["h1_path"].same_robot == 0.0 and choices["h1_path"].equal_cost == 0.0


def test_random_is_the_exact_expectation(grid):
    c = strategies.choose_all(_answers(), (4, 2), grid.distance)["random"]
    costs = [13, 10, 8, 8]
    assert c.cost == pytest.approx(sum(costs) / 4)
    assert c.same_robot == pytest.approx(0.25)
    assert c.equal_cost == pytest.approx(0.5)


def test_no_feasible_offer_means_no_choice(grid):
    c = strategies.choose_all([_answer("forklift_1", (0, 0), can_help=False)], (4, 2),
                              grid.distance)
    assert all(v.helper is None and v.cost is None and not v.failed for v in c.values())


def test_gain_formulas_and_ratio():
    pairs = [(10.0, 20.0), (10.0, 10.0)]
    assert stats.gain_h(pairs) == pytest.approx(5 / 15)
    assert stats.gain_o(pairs) == pytest.approx(5 / 10)
    assert stats.ratio(pairs) == pytest.approx((0.5 + 0.0) / 2)


def test_bootstrap_interval_contains_the_estimate_and_is_repeatable():
    values = [float(v) for v in range(1, 41)]
    a = stats.bootstrap(values, stats.mean, resamples=500)
    b = stats.bootstrap(values, stats.mean, resamples=500)
    assert a == b
    assert a.low < a.value < a.high
    assert a.value == pytest.approx(20.5)
    assert 15 < a.low and a.high < 26
    assert math.isnan(stats.bootstrap([], stats.mean).value)
    assert stats.percentile([1.0, 2.0, 3.0], 0.5) == 2.0


def _offer_for(grid: GridMap, spec: exp2.TrialSpec, helper: exp2.RobotSetup, drop) -> dict:
    """A recorded offer priced with the robots' planner and help task, drop site forced."""
    trial = grid.with_regions({k: [list(c) for c in v] for k, v in spec.regions().items()})
    xc = tuple(spec.help_site)
    req = (xc[0], xc[1] - 1)
    rules = planning.help_site(trial, xc, requester_cell=req)
    site = planning.HelpSite(rules.help_region, xc, rules.drop_region, drop,
                             rules.canonical_stl, req)
    res = plan(trial, helper.start, planning.planner_spec(helper.tasks),
               help_spec=site.canonical_stl, horizon=spec.horizon,
               extra_regions=planning.site_regions(site))
    assert res.status == "optimal"
    return {"helper": helper.robot_id, "can_help": True, "helper_cell": list(helper.start),
            "tau_help": res.tau_help, "tau_new": res.tau_new,
            "orig_makespan": res.orig_makespan, "new_makespan": res.makespan,
            "help_stl": site.canonical_stl, "plan": [list(c) for c in res.path],
            "help_regions": {k: [list(c) for c in v]
                             for k, v in planning.site_regions(site).items()}}


def test_execution_realises_the_offered_tau(grid):
    spec = exp2.generate_trial(grid, 3, horizon=80)
    helper = spec.helpers[0]
    trial = grid.with_regions({k: [list(c) for c in v] for k, v in spec.regions().items()})
    xc = tuple(spec.help_site)
    drop = planning.help_site(trial, xc, requester_cell=(xc[0], xc[1] - 1),
                              helper_cell=helper.start).drop_cell
    offer = _offer_for(grid, spec, helper, drop)
    realised = execute.execute_offer(grid, spec.to_dict(), offer)
    path = [tuple(c) for c in offer["plan"]]
    place = path.index(drop, path.index(xc))
    if drop in path[place + 1:] and any(c != drop for c in path[place:]):
        assert not realised.matches        # re-enters its own pallet: see the next test
    else:
        assert realised.matches, realised.problems
        assert realised.tau_help_world == offer["tau_help"]
        assert realised.tau_new_realised == offer["tau_new"]
        assert realised.passable is not None and realised.passable < offer["tau_help"]


def test_execution_catches_a_plan_through_the_dropped_pallet(grid):
    """An X_new that drives back onto its drop site after placing cannot be executed.

    Such plans came from the help task before it kept the helper off the drop site (#14);
    here one is made by hand: step off the drop site after placing and back onto it.
    """
    spec = exp2.generate_trial(grid, 3, horizon=80)
    helper = spec.helpers[0]
    trial = grid.with_regions({k: [list(c) for c in v] for k, v in spec.regions().items()})
    xc = tuple(spec.help_site)
    drop = planning.help_site(trial, xc, requester_cell=(xc[0], xc[1] - 1),
                              helper_cell=helper.start).drop_cell
    offer = _offer_for(grid, spec, helper, drop)
    path = [tuple(c) for c in offer["plan"]]
    placed = path.index(drop, path.index(xc))
    aside = next(n for n in trial.neighbors(drop) if n != xc)
    offer["plan"] = [list(c) for c in path[: placed + 1] + [aside, drop] + path[placed + 1:]]
    realised = execute.execute_offer(grid, spec.to_dict(), offer)
    assert realised.tau_help_world == offer["tau_help"]       # the help itself is done
    assert realised.helper_blocked_steps > 0                  # then it stalls at its pallet
    assert realised.tau_new_realised is None and not realised.matches
    assert any("tau_new" in p for p in realised.problems)


def test_adjacent_drop_is_the_nearest_cell_off_the_requesters_way(grid):
    xc = (4, 6)
    req = (4, 5)
    way = [(4, 5), (4, 6), (4, 7), (4, 8)]
    drop = pricing.adjacent_drop(grid, xc, req, way, helper_cell=(14, 9))
    assert drop is not None and drop not in way and drop != xc
    d = grid.distances_from(xc, [req])[drop]
    # nothing strictly nearer is allowed
    nearer = [c for c, dc in grid.distances_from(xc, [req]).items()
              if dc < d and c not in way and c != xc]
    assert nearer == []


def test_plain_pricing_records_feasible_offers_the_execution_confirms(grid):
    spec = exp2.generate_trial(grid, 2, horizon=80)
    record = pricing.price_trial(grid, spec, "adjacent")
    assert len(record["offers"]) == 6
    feasible = [o for o in record["offers"] if o["can_help"]]
    assert feasible and all(o["tau_help"] > 0 for o in feasible)
    assert all(o["solve_seconds"] > 0 for o in feasible)
    realised = execute.execute_trial(grid, record)
    assert set(realised) == {o["helper"] for o in feasible}
    for r in realised.values():
        assert r.tau_help_world == r.tau_help            # the pallet lands when offered


def test_pack_load_and_summary_round_trip(tmp_path, grid):
    spec = exp2.generate_trial(grid, 2, horizon=80)
    records = [pricing.price_trial(grid, spec, "adjacent")]
    path = tmp_path / "core_h80_adjacent.jsonl.gz"
    summarize.pack(records, path)
    first = path.read_bytes()
    summarize.pack(records, path)
    assert path.read_bytes() == first                 # deterministic bytes
    assert summarize.load_records(path) == json.loads(json.dumps(records))
    analysis = summarize.analyse(records, grid, resamples=50)
    assert analysis["trials"] == 1
    opt = analysis["rules"]["optimal"]["mean"]["value"]
    assert opt == min(o["tau_help"] + o["tau_new"] for o in records[0]["offers"]
                      if o["can_help"])
    text = summarize.markdown({"core_h80_adjacent": analysis})
    assert "paper: 26%" in text and "paper: 25%" in text
    assert summarize.main(["--records", str(tmp_path), "--resamples", "20"]) == 0
    assert (tmp_path / "summary.md").exists() and (tmp_path / "fig3_added_time.png").exists()


def test_atomic_write_and_resume_record(tmp_path):
    target = tmp_path / "trial_000001.json"
    write_atomic(target, json.dumps({"seed": 1, "spec": {"horizon": 80}}))
    assert [p.name for p in tmp_path.iterdir()] == ["trial_000001.json"]
    assert _recorded(target, 80) == {"seed": 1, "spec": {"horizon": 80}}
    assert _recorded(target, 50) is None                  # another horizon: run again
    write_atomic(target, json.dumps({"seed": 1, "error": "x"}))
    assert _recorded(target, 80) is None                  # failed trials are run again
    target.write_text("{cut off")
    assert _recorded(target, 80) is None


def test_fast_makespan_equals_the_monitors(grid):
    from stl_planner import monitor, parser
    from stl_planner.formula import conjoin

    spec = exp2.generate_trial(grid, 2, horizon=80)
    record = pricing.price_trial(grid, spec, "adjacent")
    compared = 0
    for offer in (o for o in record["offers"] if o["can_help"]):
        helper = next(h for h in spec.helpers if h.robot_id == offer["helper"])
        trial = execute.trial_grid(grid, record["spec"], offer["help_regions"])
        names = list(trial.regions)
        phi_help = parser.parse(offer["help_stl"], regions=names)
        phi_own = parser.parse(planning.planner_spec(helper.tasks), regions=names)
        path = [tuple(c) for c in offer["plan"]]
        # the plan, a stalled copy (waits before the pallet is placed) and a truncated one
        stalled = path[:3] + [path[2]] * 4 + path[3:]
        for trajectory in (path, stalled, path[: len(path) // 2]):
            for phi in (phi_help, phi_own, conjoin(phi_help, phi_own)):
                assert execute.makespan(phi, trajectory, trial) == monitor.makespan(
                    phi, trajectory, trial)
                compared += 1
    assert compared >= 9


def test_a_failed_atomic_write_leaves_neither_a_partial_file_nor_a_temporary(tmp_path,
                                                                             monkeypatch):
    import errno
    import os

    target = tmp_path / "trial_000002.json"

    def full(*_args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OSError, match="No space"):
        write_atomic(target, "{}")
    assert list(tmp_path.iterdir()) == []


def test_llm_components_reads_a_run_folder_and_a_committed_jsonl_gz(tmp_path):
    """The LLM component table compares with the committed template records directly."""
    import gzip
    import json

    from warehouse_experiments.exp2.llm_components import load_trials

    records = [{"seed": 3, "trial": "a"}, {"seed": 1, "trial": "b"},
               {"seed": 2, "trial": "c", "error": "TrialError: no award"}]
    folder = tmp_path / "run"
    folder.mkdir()
    for r in records:
        (folder / f"trial_{r['seed']:04d}.json").write_text(json.dumps(r))
    packed = tmp_path / "ros_h80.jsonl.gz"
    with gzip.open(packed, "wt") as f:
        f.write("".join(json.dumps(r) + "\n" for r in records))
    for source in (folder, packed):
        trials = load_trials(source)
        assert sorted(trials) == [1, 3]          # the failed trial is not a complete record
        assert trials[3]["trial"] == "a"
    assert load_trials(tmp_path / "missing.jsonl.gz") == {}
