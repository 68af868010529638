"""A robot checks what it is told: planner answers before it adopts or offers them, and the
offers of its peers before it awards one (issue #27 point 5). Plain Python, no rclpy.

Signatures say *who* answered; these checks say whether the answer can be *true*. A second
server under the planner's name, a buggy planner or a lying (but genuinely signed) robot must
not make a robot adopt a plan it cannot drive or award a help that cannot happen.

``check_plan``: a planner answer (``PlanPath`` semantics, see ``stl_planner.planner.plan``) is
consistent with the request the robot made:

* the path starts at the robot's cell, stays or moves to a 4-adjacent free cell each step
  (``stl_planner.monitor.path_problems`` on the map the robot holds), has at most
  ``max_steps`` steps and ends at its makespan (``len(path) - 1 == makespan``);
* the independent monitor confirms the makespan: T(spec; X) for an own plan, T(help & spec; X)
  for a help plan (the conjunction the planner solves), so the plan satisfies its spec;
* for a help plan: tau_help = T(help; X_new), the original plan X_orig (same start, valid)
  has orig_makespan = T(spec; X_orig), and tau_new = makespan - orig_makespan.

``check_offer``: an offer is consistent with what the requester knows of its sender: the
helper's cell matches where the world showed it since the request was made, tau_help is at
least the shortest path from there to the conflict cell, distance_to_conflict is not smaller
than the map allows, the offered plan (when sent) starts at the helper's cell, is a valid path
and reaches the conflict cell by tau_help, and the sender's own published capabilities grant
every ability the request requires (the same rule the helper applies to itself: an ability it
does not state is one it does not have).

Both return '' when the claim holds, else the first reason (short, never quoting big input);
neither raises.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from help_common.capabilities import CAPABILITY_PHRASES, parse_capabilities

Cell = tuple[int, int]

#: Longest plan a robot checks (and so adopts): ``stl_planner.planner.MAX_HORIZON``, the
#: longest horizon the planner solves (a 200-step help plan checks in about 0.3 s).
MAX_PLAN_STEPS = 200
#: Steps an offer's helper_cell may lie off the cells the world showed (a lost world update).
CELL_SLACK = 2
#: Prefix of every reason a failed planner answer is reported with.
PLAN_CHECK_PREFIX = "planner answer failed the plan check: "
#: Prefix of the decline reason a refused offer is recorded with.
OFFER_CHECK_PREFIX = "offer failed the requester's check: "


def _cells(path: Iterable[Any]) -> list[Cell]:
    return [(int(c[0]), int(c[1])) for c in path]


def _path_problem(path: Sequence[Cell], grid: Any, start: Cell, what: str) -> str:
    from stl_planner.monitor import path_problems

    problems = path_problems(path, grid, start)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        return f"{what}: {problems[0]}{more}"
    return ""


def check_plan(outcome: Any, grid: Any, start: Cell, spec: str, help_spec: str = "",
               regions: Mapping[str, Iterable[Iterable[int]]] | None = None, *,
               max_steps: int = MAX_PLAN_STEPS) -> str:
    """'' when the planner's ``outcome`` (path, makespan, orig_path, orig_makespan, tau_help,
    tau_new) is what the planner would have to answer for this request, else why not.

    ``spec``/``help_spec``/``regions`` are those of the request (``regions``: the extra regions
    sent with it); ``grid`` is the robot's own map.
    """
    try:
        return _check_plan(outcome, grid, tuple(start), spec, help_spec, regions or {},
                           max_steps)
    except Exception as exc:  # noqa: BLE001 - a checker failure must not kill the robot
        return f"the plan could not be checked ({type(exc).__name__}: {str(exc)[:120]})"


def _check_plan(outcome: Any, grid: Any, start: Cell, spec: str, help_spec: str,
                regions: Mapping[str, Iterable[Iterable[int]]], max_steps: int) -> str:
    from stl_planner import monitor
    from stl_planner.formula import conjoin
    from stl_planner.parser import parse

    path = _cells(outcome.path or [])
    if not path:
        return "the path is empty"
    if len(path) - 1 > max_steps:
        return f"the path has {len(path) - 1} steps (at most {max_steps} are checked)"
    problem = _path_problem(path, grid, start, "path")
    if problem:
        return problem
    claimed = int(outcome.makespan)
    if claimed != len(path) - 1:
        return f"makespan {claimed} but the path has {len(path) - 1} steps"
    full = grid.with_regions({n: list(c) for n, c in regions.items()}) if regions else grid
    phi_orig = parse(spec or "true", regions=full.regions)
    if not help_spec:
        actual = monitor.makespan(phi_orig, path, full)
        if actual != claimed:
            return ("the path does not satisfy the own tasks" if actual is None else
                    f"makespan {claimed} but the monitor finds {actual}")
        return ""
    phi_help = parse(help_spec, regions=full.regions)
    actual = monitor.makespan(conjoin(phi_help, phi_orig), path, full)
    if actual != claimed:
        return ("the path does not satisfy the help task and the own tasks" if actual is None
                else f"makespan {claimed} but the monitor finds {actual}")
    tau_help = monitor.makespan(phi_help, path, full)
    if tau_help != int(outcome.tau_help):
        return f"tau_help {int(outcome.tau_help)} but the monitor finds {tau_help}"
    orig = _cells(getattr(outcome, "orig_path", None) or [])
    if not orig:
        return "no original plan (orig_path) to check orig_makespan and tau_new against"
    if len(orig) - 1 > max_steps:
        return f"orig_path has {len(orig) - 1} steps (at most {max_steps} are checked)"
    problem = _path_problem(orig, grid, start, "orig_path")
    if problem:
        return problem
    orig_makespan = int(outcome.orig_makespan)
    if orig_makespan != len(orig) - 1:
        return f"orig_makespan {orig_makespan} but orig_path has {len(orig) - 1} steps"
    actual_orig = monitor.makespan(phi_orig, orig, full)
    if actual_orig != orig_makespan:
        return ("orig_path does not satisfy the own tasks" if actual_orig is None else
                f"orig_makespan {orig_makespan} but the monitor finds {actual_orig}")
    if int(outcome.tau_new) != claimed - orig_makespan:
        return (f"tau_new {int(outcome.tau_new)} but makespan - orig_makespan = "
                f"{claimed - orig_makespan}")
    return ""


def check_offer(offer: Any, grid: Any, conflict_cell: Cell, *,
                seen_cells: Sequence[Cell] = (), capabilities: str = "",
                required: Sequence[str] = (), slack: int = CELL_SLACK,
                max_steps: int = MAX_PLAN_STEPS) -> str:
    """'' when a can-help ``offer`` (help_common.types.Offer) agrees with what the requester
    knows of its sender, else why not (declines are not checked).

    ``seen_cells``: where the world showed the helper since the request was made (empty:
    unknown, the cell is not checked); ``capabilities``: the helper's own published
    capabilities ('' = unknown); ``required``: ability keys the request needs ("lift").
    The offered plan X_new is ``offer.plan`` (empty: none sent).
    """
    if not offer.can_help:
        return ""
    try:
        return _check_offer(offer, grid, tuple(conflict_cell), seen_cells, capabilities,
                            required, tuple(getattr(offer, "plan", ()) or ()), slack,
                            max_steps)
    except Exception as exc:  # noqa: BLE001 - a checker failure must not kill the robot
        return f"the offer could not be checked ({type(exc).__name__}: {str(exc)[:120]})"


def _check_offer(offer: Any, grid: Any, xc: Cell, seen_cells: Sequence[Cell],
                 capabilities: str, required: Sequence[str], plan: Sequence[Any],
                 slack: int, max_steps: int) -> str:
    if capabilities:
        abilities = parse_capabilities(capabilities)
        missing = [a for a in required if not abilities.get(a, False)]
        if missing:
            return (f"{offer.helper_id}'s own state says it cannot "
                    f"{' or '.join(CAPABILITY_PHRASES.get(a, a) for a in missing)} "
                    f"({capabilities[:80]!r})")
    if offer.helper_cell is None:
        return "the offer has no helper_cell"
    cell = (int(offer.helper_cell[0]), int(offer.helper_cell[1]))
    if not grid.is_free(cell):
        return f"helper_cell {list(cell)} is not a free cell of the map"
    if seen_cells:
        near = [d for d in (grid.distance(c, cell) for c in seen_cells) if d is not None]
        if not near or min(near) > slack:
            last = seen_cells[-1]
            return (f"helper_cell {list(cell)} is not where the world showed "
                    f"{offer.helper_id} since the request (last at {list(last)}, "
                    f"{min(near) if near else 'no'} steps away)")
    reach = grid.distance(cell, xc)
    if reach is None:
        return f"the conflict cell {list(xc)} cannot be reached from {list(cell)}"
    if int(offer.tau_help) < reach:
        return (f"tau_help {int(offer.tau_help)} is less than the {reach} steps from "
                f"{list(cell)} to the conflict cell {list(xc)}")
    claimed_distance = offer.distance_to_conflict
    if claimed_distance is not None and int(claimed_distance) < reach - slack:
        return (f"distance_to_conflict {int(claimed_distance)} but the map says {reach} "
                f"from {list(cell)}")
    if plan:
        return _check_offered_plan(_cells(plan), offer, grid, cell, xc, max_steps)
    return ""


def _check_offered_plan(plan: list[Cell], offer: Any, grid: Any, cell: Cell, xc: Cell,
                        max_steps: int) -> str:
    if len(plan) - 1 > max_steps:
        return f"the offered plan has {len(plan) - 1} steps (at most {max_steps})"
    problem = _path_problem(plan, grid, cell, "the offered plan")
    if problem:
        return problem
    last = len(plan) - 1
    if int(offer.tau_help) > last or int(offer.tau_new) > last:
        return (f"tau_help {int(offer.tau_help)} / tau_new {int(offer.tau_new)} exceed the "
                f"offered plan's {last} steps")
    if xc not in plan[: int(offer.tau_help) + 1]:
        return (f"the offered plan does not reach the conflict cell {list(xc)} by "
                f"tau_help = {int(offer.tau_help)}")
    return ""
