"""Planner: hand-checked optima, bad input, both encodings vs brute force and exhaustive search."""

from __future__ import annotations

import json
import random
import time

import pytest

from stl_planner import planner as planner_module
from stl_planner.encodings import EncodingResult, Problem
from stl_planner.encodings.compact import solve_compact
from stl_planner.encodings.general import solve_general
from stl_planner.exhaustive import optimum
from stl_planner.formula import And, Atom, Eventually, conjoin, expand_pnp
from stl_planner.gridmap import GridMap, default_map_path
from stl_planner.monitor import makespan, moves, satisfies
from stl_planner.planner import plan
from warehouse_experiments.bench.planner import make_instance

WAREHOUSE = GridMap.load(default_map_path())
TWO_ROWS = GridMap([".......", "......."], {"h": [[4, 0]], "n": [[3, 0]], "g": [[6, 0]]})


@pytest.mark.parametrize("encoding", ["compact", "general"])
def test_help_detour_by_hand(encoding):
    """Corridor pair: the drop n lies between the robot and the pick h.

    Original: straight to g, T = 6. With help the robot must reach h without passing n first
    (row 1, 6 steps), drop at n (t = 7 = tau_help), then reach g without re-entering h
    (5 more steps): T_new = 12, objective 12 + 12 + 7 = 31, tau_new = 12 - 6 = 6.
    """
    r = plan(TWO_ROWS, (0, 0), "F(g)", help_spec="pnp(h, n)", horizon=20, encoding=encoding)
    assert r.status == "optimal", r.message
    assert (r.orig_makespan, r.makespan, r.moves, r.tau_help, r.tau_new, r.objective) == (
        6, 12, 12, 7, 6, 31.0)
    assert r.path[0] == (0, 0) and r.path[6] == (4, 0) and r.path[7] == (3, 0)
    assert len(r.orig_path) == 7
    assert r.encoding == encoding
    json.dumps(r.to_dict())


def test_help_on_the_way_costs_nothing(corridor):
    r = plan(corridor, (0, 0), "F(c6)", help_spec="pnp(c3, c4)", horizon=10)
    assert (r.status, r.objective, r.tau_help, r.tau_new, r.makespan) == (
        "optimal", 16.0, 4, 0, 6)


def test_warehouse_plan_is_checked_by_the_monitor():
    spec = "pnp(shelf_a, dock_west) & pnp(shelf_e, dock_east)"
    r = plan(WAREHOUSE, (13, 4), spec)
    assert r.status == "optimal" and r.encoding == "compact"
    f = planner_module.parse(spec, regions=WAREHOUSE.regions)
    T = makespan(f, r.path, WAREHOUSE, 50)
    assert T == r.makespan == len(r.path) - 1
    assert r.objective == T + moves(r.path, T)
    assert satisfies(f, r.path, WAREHOUSE, 50)


@pytest.mark.parametrize(
    "kwargs, status, fragment",
    [
        ({"spec": "F(nowhere)"}, "error", "unknown region 'nowhere'; known regions:"),
        ({"spec": "F(shelf_a"}, "error", "column 9"),
        ({"spec": "F(shelf_a)", "start": (2, 2)}, "error", "start [2, 2] is an obstacle"),
        ({"spec": "F(shelf_a)", "start": (40, 2)}, "error", "outside the 15x10 grid"),
        ({"spec": "F(shelf_a)", "start": "x"}, "error", "start must be a pair of integers"),
        ({"spec": "F(shelf_a)", "horizon": 3}, "infeasible", "within H = 3"),
        ({"spec": "F(shelf_a)", "horizon": -1}, "error", "horizon must be between"),
        ({"spec": "F(shelf_a)", "horizon": 2.5}, "error", "horizon must be an integer"),
        ({"spec": "F(shelf_a)", "time_limit": 0}, "error", "time limit must be a positive"),
        ({"spec": "F(shelf_a)", "encoding": "fast"}, "error", "unknown encoding 'fast'"),
        ({"spec": "F(shelf_a) & G(~shelf_a)"}, "infeasible", ""),
        ({"spec": "F(x)", "extra_regions": {"x": [[2, 2]]}}, "error", "is an obstacle"),
        ({"spec": "F(shelf_a)", "help_spec": "pnp(shelf_a"}, "error", "STL syntax error"),
        ({"spec": "F(dock_west)", "help_spec": "F[0,2](dock_east)"}, "infeasible",
         "help task cannot be added"),
        ({"spec": Eventually(Atom("ghost"))}, "error", "unknown region 'ghost'"),
    ],
)
def test_bad_input_is_a_readable_status(kwargs, status, fragment):
    kwargs = {"start": (13, 4), **kwargs}
    start = kwargs.pop("start")
    r = plan(WAREHOUSE, start, **kwargs)
    assert r.status == status
    assert fragment in r.message
    assert r.path == [] and r.objective is None


@pytest.mark.parametrize("encoding", ["compact", "general"])
def test_time_limit_gives_timeout(monkeypatch, encoding):
    """An injected slow solver (it uses up every limit it is given and ends as HiGHS does at
    its time limit, without a solution) makes the timeout deterministic: no race against
    the real HiGHS's speed."""
    from stl_planner.encodings import milp

    limits: list[float] = []

    def slow_highs(_model, time_limit, *_args, **_kwargs):
        limits.append(time_limit)
        time.sleep(time_limit)
        return milp.SolveOutcome("timeout", None, time_limit,
                                 f"time limit of {time_limit:g} s reached")

    monkeypatch.setattr(milp, "_solve_highspy", slow_highs)
    monkeypatch.setattr(milp, "_solve_appsi", slow_highs)
    inst = make_instance(9, WAREHOUSE)
    r = plan(inst.grid, inst.start, str(inst.orig), help_spec=str(inst.help),
             encoding=encoding, time_limit=0.2)
    assert r.status == "timeout", r.message
    assert r.path == [] and r.objective is None
    assert all(0 < limit <= 0.2 for limit in limits), limits   # the limit reaches HiGHS


def test_monitor_disagreement_is_reported_as_internal_error(monkeypatch):
    def broken(problem, **_kwargs):
        return EncodingResult("optimal", path=[problem.start], makespan=0, objective=0.0)

    monkeypatch.setattr(planner_module, "solve_compact", broken)
    r = plan(WAREHOUSE, (13, 4), "F(shelf_a)", encoding="compact")
    assert r.status == "error" and "internal error" in r.message
    assert "does not satisfy" in r.message


def _objective(res: EncodingResult):
    return res.objective if res.status == "optimal" else None


def test_encodings_agree_with_brute_force_on_random_formulas(tiny_grid, brute_force,
                                                             formula_generator):
    """Every operator, windows and negations; non-park-stable formulas included."""
    rng = random.Random(7)
    feasible = 0
    for case in range(45):
        spec = formula_generator(rng, 4, ["a", "b", "c"], windows=case % 3 != 0)
        start = rng.choice(tiny_grid.free_cells())
        help_spec = formula_generator(rng, 2, ["a", "b", "c"]) if case % 4 == 0 else None
        full = spec if help_spec is None else And((help_spec, spec))
        horizon = 5 if case % 2 else 4
        expected = brute_force(tiny_grid, start, full, horizon, help_spec)
        problem = Problem(tiny_grid, start, horizon, full, help_spec)
        got = {
            "compact": _objective(solve_compact(problem)),
            "general": _objective(solve_general(problem)),
            "general-unpruned": _objective(solve_general(problem, prune=False, witness=False)),
        }
        assert all(v == expected for v in got.values()), (case, str(full), start, expected,
                                                          got)
        feasible += expected is not None
    assert feasible >= 10  # the sample is not trivially infeasible


def test_pnp_encodings_agree_with_exhaustive_search():
    grid = GridMap(["....", ".#..", "...."], {"a": [[0, 0]], "b": [[3, 2]], "c": [[1, 2]],
                                              "d": [[3, 0]], "h": [[2, 1]], "n": [[2, 0]]})
    rng = random.Random(3)
    feasible = 0
    for case in range(16):
        start = rng.choice(grid.free_cells())
        p, q, r, s = rng.sample("abcd", 4)
        orig = planner_module.parse(f"pnp({p}, {q}) & pnp({r}, {s})" if case % 2 else
                                    f"pnp({p}, {q})")
        help_spec = planner_module.parse("pnp(h, n)") if case % 3 else None
        new = orig if help_spec is None else conjoin(help_spec, orig)
        problem = Problem(grid, start, 14, expand_pnp(new),
                          expand_pnp(help_spec) if help_spec is not None else None)
        ex = optimum(grid, start, orig, 14, help_spec=help_spec)
        expected = ex.objective if ex else None
        assert _objective(solve_compact(problem)) == expected, case
        assert _objective(solve_general(problem)) == expected, case
        assert _objective(solve_general(problem, prune=False)) == expected, case
        feasible += expected is not None
    assert feasible >= 5


@pytest.mark.parametrize("seed", [1, 4, 20])
def test_experiment2_instances_match_exhaustive_search(seed):
    inst = make_instance(seed, WAREHOUSE)
    for help_spec in (None, inst.help):
        ex = optimum(inst.grid, inst.start, inst.orig, 50, help_spec=help_spec)
        for encoding in ("compact", "general"):
            r = plan(inst.grid, inst.start, inst.orig, help_spec=help_spec, encoding=encoding)
            if ex is None:
                assert r.status == "infeasible"
            else:
                assert r.status == "optimal" and r.objective == ex.objective, (encoding, r)


def test_compact_refuses_what_it_cannot_represent():
    grid = GridMap(["." * 60] * 60, {"a": [[59, 59]]})
    r = plan(grid, (0, 0), "F[0,150](a)", horizon=200, encoding="compact", time_limit=5)
    assert r.status == "error"
    assert "outside the compact encoding's fragment" in r.message
