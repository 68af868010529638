"""Execute offered help in the simulator core and compare the realised times with the offer.

What an offer promises (paper Sec. III-C, eqs. 4-5 and the definitions after them): helper j
solves X_orig = argmin D(X) + T(phi_orig) and X_new = argmin D(X) + T(phi_new) + T(phi_help) with
phi_new = phi_help & phi_orig, and offers

* tau_help = T(phi_help; X_new): the first step k at which the help task holds on X_new(0..k)
  -- for ``pnp(help_site, drop_site)`` the step the pallet is set down at the drop site;
  the requester waits that long for its conflict to be resolved;
* tau_new = T(phi_new; X_new) - T(phi_orig; X_orig): how much later the helper finishes its own
  tasks because it helps.

What is measured here, with step 0 = the step the helper adopts the plan (the award):

* ``tau_help_world``: the world step at which the simulator sets the blocking pallet down on
  the drop site (physical pallet state, ``warehouse_sim.world``);
* ``tau_help_monitor``: T(phi_help) of the helper's *realised* trajectory (the cells the
  simulator moved it through), by the independent STL monitor;
* ``tau_new_realised``: T(phi_new; realised X_new) - T(phi_orig; realised X_orig), where
  X_orig is re-planned from the offer's start cell with the same planner and executed in a
  world of its own (the counterfactual "no help");
* ``passable``: how many steps the requester must stand before it can enter x_c (the pallet
  is lifted off the floor there in that step) -- fewer than tau_help, because the paper's
  tau_help also counts carrying the pallet to the drop site (an extension, not compared; in
  the ROS trials the picker drives on as soon as the cell is free, so its realised wait is
  this number).

The requester waits in front of the pallet as in the trials; robots pass through each other
(``robot_collisions=False``, as in the paper's grid world and the trials), so the other
forklifts cannot change the outcome and are left out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

from help_agent import planning
from stl_planner import monitor, parser
from stl_planner.formula import Formula, PickPlace, conjoin, conjuncts
from stl_planner.gridmap import GridMap
from stl_planner.planner import plan
from warehouse_sim.world import World

Cell = tuple[int, int]
PALLET = "blocker"


@dataclass
class Realised:
    """One executed offer: what was offered and what the simulator realised."""

    helper: str
    tau_help: int
    tau_new: int
    orig_makespan: int
    new_makespan: int
    tau_help_world: int | None
    tau_help_monitor: int | None
    new_makespan_realised: int | None
    orig_makespan_realised: int | None
    tau_new_realised: int | None
    passable: int | None
    helper_blocked_steps: int
    problems: list[str]

    @property
    def matches(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        d = asdict(self)
        d["matches"] = self.matches
        return d


def makespan(formula: Formula, trajectory: Sequence[Cell], grid: GridMap) -> int | None:
    """T(formula; trajectory) exactly as ``stl_planner.monitor.makespan``, but faster.

    A top-level ``pnp(p, q)`` conjunct cannot hold on X(0..k) before q is visited (``F(q)``,
    with no q before the first p), so the search for the smallest k starts at the latest such
    first visit instead of 0; every candidate k is still decided by the monitor.
    """
    cells = [tuple(c) for c in trajectory]
    lower = 0
    for term in conjuncts(formula):
        if not isinstance(term, PickPlace):
            continue
        picks, places = grid.region_cells(term.pick), grid.region_cells(term.place)
        first_pick = next((i for i, c in enumerate(cells) if c in picks), None)
        if first_pick is None:
            return None
        first_place = next((i for i in range(first_pick, len(cells)) if cells[i] in places),
                           None)
        if first_place is None:
            return None
        lower = max(lower, first_place)
    return next((k for k in range(lower, len(cells)) if monitor.holds(formula, cells, grid, 0, k)),
                None)


def trial_grid(base: GridMap, spec: Mapping, help_regions: Mapping[str, Sequence] | None = None
               ) -> GridMap:
    """The base map plus the trial's task regions (and an offer's help regions)."""
    regions: dict[str, list[list[int]]] = {}
    for robot in [spec["requester"], *spec["helpers"]]:
        for name, cells in robot["regions"].items():
            regions[name] = [list(c) for c in cells]
    for name, cells in (help_regions or {}).items():
        regions[name] = [list(c) for c in cells]
    return base.with_regions(regions)


def run_plan(grid: GridMap, start: Cell, path: Sequence[Cell], spec_text: str,
             *, pallet_at: Cell | None = None, requester_at: Cell | None = None,
             limit: int | None = None) -> tuple[list[Cell], list, World]:
    """Execute ``path`` for one lifting robot in a fresh world; its realised trajectory.

    Pick and place steps come from ``planning.carry_steps`` exactly as the robot node derives
    them. Steps until the plan is done (or ``limit`` steps, default twice the plan length).
    """
    world = World(grid, robot_collisions=False)
    if requester_at is not None:
        world.add_robot("requester", requester_at, "mobile_picker")
    world.add_robot("helper", start, "forklift")
    if pallet_at is not None:
        world.add_pallet(pallet_at, PALLET)
    picks, places = planning.carry_steps(path, spec_text, grid.regions)
    world.set_plan("helper", path, 1, picks, places)
    robot = world.robot("helper")
    trajectory = [robot.cell]
    events = []
    for _ in range(limit if limit is not None else 2 * len(path) + 2):
        if robot.next_target() is None:
            break
        events += world.step()
        trajectory.append(robot.cell)
    return trajectory, events, world


def execute_offer(base: GridMap, spec: Mapping, offer: Mapping) -> Realised:
    """Execute one recorded feasible offer of a trial and compare realised with offered."""
    helper = next(h for h in spec["helpers"] if h["robot_id"] == offer["helper"])
    help_regions = {k: [tuple(c) for c in v] for k, v in offer["help_regions"].items()}
    grid = trial_grid(base, spec, help_regions)
    start = (int(offer["helper_cell"][0]), int(offer["helper_cell"][1]))
    xc = tuple(help_regions[planning.HELP_REGION][0])
    drop = tuple(help_regions[planning.DROP_REGION][0])
    requester = help_regions.get(planning.REQUESTER_REGION)
    own = planning.task_spec(helper["tasks"])
    joint = f"({offer['help_stl']}) & ({own})" if own else offer["help_stl"]
    names = list(grid.regions)
    phi_help = parser.parse(offer["help_stl"], regions=names)
    phi_orig = parser.parse(planning.planner_spec(helper["tasks"]), regions=names)
    phi_new = conjoin(phi_help, phi_orig)
    x_new = [tuple(c) for c in offer["plan"]]
    problems: list[str] = []

    trajectory, events, world = run_plan(grid, start, x_new, joint, pallet_at=xc,
                                         requester_at=tuple(requester[0]) if requester else None)
    place = next((e.step for e in events if e.kind == "place" and e.pallet_id == PALLET
                  and e.cell == drop), None)
    lifted = next((e.step for e in events if e.kind == "pick" and e.pallet_id == PALLET), None)
    blocked = sum(1 for e in events if e.kind == "blocked" and e.robot_id == "helper")
    for e in events:
        if e.kind in ("pick_failed", "place_failed") and e.robot_id == "helper" and \
                e.cell in (xc, drop):
            problems.append(f"{e.kind} at {e.cell} (step {e.step})")
    help_monitor = makespan(phi_help, trajectory, grid)
    new_real = makespan(phi_new, trajectory, grid)

    original = plan(grid, start, planning.planner_spec(helper["tasks"]),
                    horizon=int(spec["horizon"]))
    orig_real = None
    if original.status != "optimal":
        problems.append(f"X_orig re-plan: {original.status} {original.message}")
    else:
        orig_traj, _, _ = run_plan(grid, start, [tuple(c) for c in original.path],
                                   planning.task_spec(helper["tasks"]))
        orig_real = makespan(phi_orig, orig_traj, grid)
    tau_new_real = (new_real - orig_real) if new_real is not None and orig_real is not None \
        else None

    offered = (int(offer["tau_help"]), int(offer["tau_new"]))
    checks = (("tau_help (world: pallet set down at the drop site)", place, offered[0]),
              ("tau_help (monitor on the realised trajectory)", help_monitor, offered[0]),
              ("T(phi_orig) realised", orig_real, int(offer["orig_makespan"])),
              ("T(phi_new) realised", new_real, int(offer["new_makespan"])),
              ("tau_new realised", tau_new_real, offered[1]))
    for what, got, want in checks:
        if got != want:
            problems.append(f"{what}: realised {got}, offered {want}")
    if world.pallets[PALLET].cell != drop or world.pallets[PALLET].carrier is not None:
        problems.append(f"the pallet ended at {world.pallets[PALLET].cell}, not on {drop}")
    return Realised(
        helper=str(offer["helper"]), tau_help=offered[0], tau_new=offered[1],
        orig_makespan=int(offer["orig_makespan"]), new_makespan=int(offer["new_makespan"]),
        tau_help_world=place, tau_help_monitor=help_monitor, new_makespan_realised=new_real,
        orig_makespan_realised=orig_real, tau_new_realised=tau_new_real,
        passable=lifted, helper_blocked_steps=blocked,
        problems=problems)


def execute_trial(base: GridMap, record: Mapping) -> dict[str, Realised]:
    """Execute every feasible offer of a trial record (a superset of every rule's choice)."""
    return {o["helper"]: execute_offer(base, record["spec"], o)
            for o in record.get("offers", []) if o["can_help"]}


def ros_realised(record: Mapping, base: GridMap) -> dict | None:
    """Realised tau of the awarded help from the trace the trial runner recorded (ROS path).

    ``record['execution_trace']``: ``adopted_step`` (world step at which the simulator adopted
    the helper's help plan) and per later world step the helper's cell, whether the pallet lies
    on the floor at the drop site, and the requester's cell.
    """
    trace = record.get("execution_trace")
    winner = record.get("awarded")
    if not trace or not winner:
        return None
    offer = next(o for o in record["offers"] if o["helper"] == winner and o["can_help"])
    help_regions = {k: [tuple(c) for c in v] for k, v in offer["help_regions"].items()}
    grid = trial_grid(base, record["spec"], help_regions)
    helper = next(h for h in record["spec"]["helpers"] if h["robot_id"] == winner)
    names = list(grid.regions)
    phi_help = parser.parse(offer["help_stl"], regions=names)
    phi_new = conjoin(phi_help, parser.parse(planning.planner_spec(helper["tasks"]),
                                             regions=names))
    steps = trace["steps"]
    trajectory = [tuple(trace["helper_start"])] + [tuple(s["helper"]) for s in steps]
    placed = next((i + 1 for i, s in enumerate(steps) if s["pallet_on_drop"]), None)
    start_req = tuple(trace["requester_start"])
    resumed = next((i for i, s in enumerate(steps) if tuple(s["requester"]) != start_req), None)
    new_real = makespan(phi_new, trajectory, grid)
    out = {
        "helper": winner,
        "tau_help": int(offer["tau_help"]), "tau_new": int(offer["tau_new"]),
        "tau_help_world": placed,
        "tau_help_monitor": makespan(phi_help, trajectory, grid),
        "new_makespan_realised": new_real,
        "tau_new_realised": None if new_real is None else new_real - int(offer["orig_makespan"]),
        "requester_wait": resumed,
    }
    out["matches"] = (out["tau_help_world"] == out["tau_help"]
                      and out["tau_help_monitor"] == out["tau_help"]
                      and out["tau_new_realised"] == out["tau_new"])
    return out
