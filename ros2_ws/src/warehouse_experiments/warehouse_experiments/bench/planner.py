"""Experiment-2-sized planning benchmark (run it with ``scripts/bench_planner``).

Instances: the 15x10 warehouse, a robot at a random free cell with two pick-and-place tasks
(pick at two different shelves, place at two different docks/staging areas; resampled until
the robot's own plan is feasible), and a help task ``pnp(help_site, help_drop)``: the help
site is a random free cell outside every region (where a pallet blocks the way) and the drop
is its nearest free cell outside every region. H = 50.

For every instance and encoding it solves the original plan (eq. 4) and the updated plan
(eq. 5), checks every plan with the monitor and every optimum against the independent
exhaustive search (:mod:`stl_planner.exhaustive`), and reports median / p95 times
(model building + HiGHS, per plan).
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from dataclasses import dataclass, field

from stl_planner.encodings import Problem
from stl_planner.encodings.compact import solve_compact
from stl_planner.encodings.general import solve_general
from stl_planner.exhaustive import optimum
from stl_planner.formula import Formula, PickPlace, conjoin, expand_pnp
from stl_planner.gridmap import Cell, GridMap, default_map_path
from stl_planner.monitor import makespan, moves, satisfies

SHELVES = ("shelf_a", "shelf_b", "shelf_c", "shelf_d", "shelf_e", "shelf_f")
DROPS = ("dock_west", "dock_south", "dock_east", "dock_north", "staging_west", "staging_east")


@dataclass
class Instance:
    seed: int
    grid: GridMap
    start: Cell
    orig: Formula
    help: Formula
    site: Cell
    drop: Cell


def _nearest_free(grid: GridMap, cell: Cell, taken: set[Cell]) -> Cell:
    dist = grid.distances_from(cell)
    options = [c for c in dist if c != cell and c not in taken]
    return min(options, key=lambda c: (dist[c], c[1], c[0]))


def make_instance(seed: int, base: GridMap, horizon: int = 50) -> Instance:
    rng = random.Random(seed)
    region_cells = set().union(*base.regions.values())
    open_cells = [c for c in base.free_cells() if c not in region_cells]
    while True:
        site = rng.choice(open_cells)
        drop = _nearest_free(base, site, region_cells)
        grid = base.with_regions({"help_site": [list(site)], "help_drop": [list(drop)]})
        start = rng.choice([c for c in open_cells if c not in (site, drop)])
        p1, p2 = rng.sample(SHELVES, 2)
        q1, q2 = rng.sample(DROPS, 2)
        orig = conjoin(PickPlace(p1, q1), PickPlace(p2, q2))
        if optimum(grid, start, orig, horizon) is not None:
            return Instance(seed, grid, start, orig, PickPlace("help_site", "help_drop"),
                            site, drop)


@dataclass
class Record:
    encoding: str
    plan: str  # orig or updated
    seconds: float
    status: str
    objective: float | None
    exhaustive: int | None
    agrees: bool
    monitor_ok: bool
    note: str = ""


@dataclass
class Summary:
    records: list[Record] = field(default_factory=list)

    def times(self, encoding: str, plan: str) -> list[float]:
        return [r.seconds for r in self.records if r.encoding == encoding and r.plan == plan]


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    k = (len(ordered) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def _check(problem: Problem, res, spec: Formula, help_spec: Formula | None) -> bool:
    if not res.path:
        return True
    H = problem.horizon
    T = makespan(spec, res.path, problem.grid, H)
    total = T + moves(res.path, T) if T is not None else None
    if help_spec is not None and total is not None:
        th = makespan(help_spec, res.path, problem.grid, H)
        total = None if th is None else total + th
    return (satisfies(spec, res.path, problem.grid, H) and T == res.makespan
            and total == res.objective)


def run(instances: int, seed: int, encodings: list[str], horizon: int, time_limit: float,
        backend: str, verbose: bool, out=sys.stdout) -> Summary:
    base = GridMap.load(default_map_path())
    summary = Summary()
    solvers = {"compact": solve_compact, "general": solve_general}
    for i in range(instances):
        inst = make_instance(seed + i, base, horizon)
        phi_new = conjoin(inst.help, inst.orig)
        problems = {
            "orig": (Problem(inst.grid, inst.start, horizon, expand_pnp(inst.orig)),
                     inst.orig, None),
            "updated": (Problem(inst.grid, inst.start, horizon, expand_pnp(phi_new),
                                expand_pnp(inst.help)), phi_new, inst.help),
        }
        ex_orig = optimum(inst.grid, inst.start, inst.orig, horizon)
        ex_new = optimum(inst.grid, inst.start, inst.orig, horizon, help_spec=inst.help)
        exhaustive = {"orig": ex_orig.objective if ex_orig else None,
                      "updated": ex_new.objective if ex_new else None}
        for enc in encodings:
            for name, (problem, spec, help_spec) in problems.items():
                t0 = time.perf_counter()
                res = solvers[enc](problem, time_limit=time_limit, backend=backend)
                seconds = time.perf_counter() - t0
                ex = exhaustive[name]
                if res.status == "optimal":
                    agrees = ex is not None and abs(res.objective - ex) < 1e-6
                else:
                    agrees = res.status == "infeasible" and ex is None
                rec = Record(enc, name, seconds, res.status, res.objective, ex, agrees,
                             _check(problem, res, spec, help_spec), res.message)
                summary.records.append(rec)
                if verbose or not (rec.agrees and rec.monitor_ok):
                    flag = "" if rec.agrees and rec.monitor_ok else "  <-- MISMATCH"
                    print(f"  seed {inst.seed:4d} {enc:7s} {name:7s} {res.status:10s} "
                          f"obj={res.objective} exhaustive={ex} {seconds:7.3f} s "
                          f"start={inst.start} site={inst.site}{flag}", file=out)
    return summary


def report(summary: Summary, encodings: list[str], out=sys.stdout) -> bool:
    ok = True
    print("", file=out)
    print(f"{'encoding':8s} {'plan':8s} {'n':>4s} {'median s':>9s} {'p95 s':>8s} {'max s':>8s} "
          f"{'optimal':>7s} {'infeas':>6s} {'other':>5s} {'= exhaustive':>12s}  "
          f"{'median/p95 s (optimal only)'}", file=out)
    for enc in encodings:
        for plan in ("orig", "updated"):
            recs = [r for r in summary.records if r.encoding == enc and r.plan == plan]
            if not recs:
                continue
            times = [r.seconds for r in recs]
            agree = sum(r.agrees and r.monitor_ok for r in recs)
            n_opt = sum(r.status == "optimal" for r in recs)
            n_inf = sum(r.status == "infeasible" for r in recs)
            opt_times = [r.seconds for r in recs if r.status == "optimal"] or [float("nan")]
            opt_median, opt_p95 = statistics.median(opt_times), _percentile(opt_times, 0.95)
            print(f"{enc:8s} {plan:8s} {len(recs):4d} {statistics.median(times):9.3f} "
                  f"{_percentile(times, 0.95):8.3f} {max(times):8.3f} {n_opt:7d} {n_inf:6d} "
                  f"{len(recs) - n_opt - n_inf:5d} {agree:5d}/{len(recs):<3d} "
                  f"({100.0 * agree / len(recs):.0f}%)  {opt_median:.3f} / {opt_p95:.3f}",
                  file=out)
            ok &= agree == len(recs)
    return ok


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_planner", description=__doc__.split("\n")[0])
    p.add_argument("--instances", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--encodings", default="compact,general")
    p.add_argument("--horizon", type=int, default=50)
    p.add_argument("--time-limit", type=float, default=120.0, help="seconds per solve")
    p.add_argument("--backend", default="highspy", choices=["highspy", "appsi"])
    p.add_argument("-v", "--verbose", action="store_true", help="one line per solve")
    args = p.parse_args(argv)
    encodings = [e.strip() for e in args.encodings.split(",") if e.strip()]
    for e in encodings:
        if e not in ("compact", "general"):
            p.error(f"unknown encoding {e!r}")
    print(f"{args.instances} instances from seed {args.seed}, H = {args.horizon}, "
          f"backend {args.backend}, encodings {', '.join(encodings)}")
    summary = run(args.instances, args.seed, encodings, args.horizon, args.time_limit,
                  args.backend, args.verbose)
    ok = report(summary, encodings)
    print("all objectives equal the exhaustive optimum" if ok
          else "SOME RESULTS DISAGREE WITH THE EXHAUSTIVE SEARCH")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
