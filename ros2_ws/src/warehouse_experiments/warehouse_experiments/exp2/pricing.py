"""Sensitivity runs of Experiment 2 in the plain core (no ROS): every helper prices the help.

The ROS trial runner is the headline; this module re-prices the same seeded trials in-process,
with the same planner (``stl_planner.plan``) and the same help task as the robot nodes
(``help_agent.planning``), so that the horizon H and the drop site can be varied cheaply:

* ``rules``: the robots' drop site (``planning.help_site``: nearest cell that blocks no aisle,
  is on no known path and not in a named region);
* ``adjacent``: the paper's x_adj = argmin_x {D(x, x_c) | x in free cells} (Sec. IV-B), D the
  shortest-path distance from x_c; excluded are only x_c itself, the requester's cell and the
  rest of its way to its goal (a pallet put there would block it again), and cells from which
  the helper could not reach x_c first (``pnp`` picks before it places).

Differences from the ROS trials (so the rows are labelled "plain core"): the forklifts stand at
their start cells (in the ROS trials they made the first step of their plans before the
request), the picker stands in front of the pallet, and ``solve_seconds`` are measured here,
one helper after the other (no shared planner pool). Records have the trial runner's format.

``python -m warehouse_experiments.exp2.pricing --horizon 80 --drop adjacent --out FILE`` appends
one JSON line per trial to FILE and skips seeds already in it (resumable).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from help_agent import planning
from help_agent.reasoning import HelpSite
from stl_planner.gridmap import GridMap, default_map_path
from stl_planner.planner import plan
from warehouse_experiments.exp2 import core as exp2
from warehouse_experiments.exp2 import strategies

Cell = tuple[int, int]
DROP_RULES = ("rules", "adjacent")


def adjacent_drop(grid: GridMap, xc: Cell, requester_cell: Cell, requester_way: Sequence[Cell],
                  helper_cell: Cell) -> Cell | None:
    """The paper's x_adj (see the module docstring); ties by (y, x)."""
    excluded = {tuple(xc), tuple(requester_cell), *map(tuple, requester_way)}
    reach = grid.distances_from(tuple(xc), [tuple(requester_cell)])
    for _, y, x in sorted((d, c[1], c[0]) for c, d in reach.items() if c not in excluded):
        cell = (x, y)
        if cell == tuple(helper_cell):
            continue
        # pnp: the helper must reach x_c without entering the place region first
        if tuple(xc) in grid.distances_from(tuple(helper_cell), [cell, tuple(requester_cell)]):
            return cell
    return None


def price_trial(base: GridMap, spec: exp2.TrialSpec, drop_rule: str) -> dict:
    """One trial's answers, priced by every forklift as the robot nodes do."""
    grid = base.with_regions({k: [list(c) for c in v] for k, v in spec.regions().items()})
    xc = tuple(spec.help_site)
    requester_cell = (xc[0], xc[1] - 1)
    way = plan(grid, requester_cell, "F(picker_1_goal)", horizon=spec.horizon).path
    own_paths = {h.robot_id: plan(grid, h.start, planning.planner_spec(h.tasks),
                                  horizon=spec.horizon).path for h in spec.helpers}
    offers = []
    for arrival, helper in enumerate(spec.helpers):
        others = [p for rid, p in own_paths.items() if rid != helper.robot_id] + [way]
        occupied = [h.start for h in spec.helpers if h.robot_id != helper.robot_id]
        occupied += [requester_cell, xc]
        record = {"helper": helper.robot_id, "arrival": arrival, "attempt": 0,
                  "helper_cell": list(helper.start), "tau_help": 0, "tau_new": 0,
                  "orig_makespan": 0, "new_makespan": 0, "solve_seconds": 0.0,
                  "plan_status": 0, "help_stl": "", "stl_source": "template",
                  "help_regions": {}, "decline_reason": "", "offer_text": "", "plan": []}
        distance = grid.distance(helper.start, xc)
        record["distance_to_conflict"] = int(distance or 0)
        try:
            if drop_rule == "rules":
                site = planning.help_site(grid, xc, known_paths=others, occupied=occupied,
                                          requester_cell=requester_cell,
                                          helper_cell=helper.start)
            else:
                drop = adjacent_drop(grid, xc, requester_cell, way, helper.start)
                if drop is None:
                    raise ValueError("no adjacent free cell to set the pallet down")
                rules = planning.help_site(grid, xc, requester_cell=requester_cell)
                site = HelpSite(rules.help_region, xc, rules.drop_region, drop,
                                rules.canonical_stl, requester_cell)
        except ValueError as exc:
            offers.append(dict(record, can_help=False, decline_reason=str(exc)))
            continue
        result = plan(grid, helper.start, planning.planner_spec(helper.tasks),
                      help_spec=site.canonical_stl, horizon=spec.horizon,
                      extra_regions=planning.site_regions(site))
        record.update(help_stl=site.canonical_stl, solve_seconds=round(result.solve_seconds, 4),
                      help_regions={k: [list(c) for c in v]
                                    for k, v in planning.site_regions(site).items()})
        if result.status != "optimal":
            offers.append(dict(record, can_help=False,
                               decline_reason=f"plan {result.status}: {result.message}"))
            continue
        offers.append(dict(record, can_help=True, tau_help=int(result.tau_help),
                           tau_new=int(result.tau_new),
                           orig_makespan=int(result.orig_makespan),
                           new_makespan=int(result.makespan), plan_status=1,
                           plan=[list(c) for c in result.path]))
    rules = strategies.choose_all(offers, xc, base.distance)
    return {"trial": f"trial_{spec.seed:06d}", "seed": spec.seed, "map": spec.map_name,
            "setup": {"path": "plain core", "drop": drop_rule, "horizon": spec.horizon},
            "spec": spec.to_dict(), "offers": offers,
            "rules": {k: c.as_dict() for k, c in rules.items()}}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="exp2-pricing", description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--horizon", type=int, default=80)
    parser.add_argument("--drop", choices=DROP_RULES, default="rules")
    parser.add_argument("--out", type=Path, required=True, help="JSON lines file (appended)")
    args = parser.parse_args(argv)
    base = GridMap.load(default_map_path())
    done = set()
    if args.out.exists():
        for line in args.out.read_text().splitlines():
            try:
                done.add(json.loads(line)["seed"])
            except (ValueError, KeyError):
                continue     # a line cut off by an interrupted run is priced again
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for seed in range(args.seed, args.seed + args.trials):
        if seed in done:
            continue
        spec = exp2.generate_trial(base, seed, horizon=args.horizon)
        record = price_trial(base, spec, args.drop)
        try:
            with args.out.open("a") as out:
                out.write(json.dumps(record, sort_keys=True) + "\n")
        except OSError as exc:
            print(f"exp2-pricing: cannot append to {args.out}: {exc}; {len(done)} trials "
                  "recorded before", file=sys.stderr)
            return 1
        done.add(seed)
    print(f"{len(done)} trials in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
