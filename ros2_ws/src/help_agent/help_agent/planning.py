"""Planning glue of a robot: help sites, the canonical help task, pick/place steps, validation.

Plain Python on top of ``stl_planner`` (no rclpy), shared by the robot node, the tests and the
trial runner so that all of them derive the same help task from the same facts.

The canonical help task of a blocking object at x_c is ``pnp(help_site, drop_site)``:
``help_site`` = {x_c}; ``drop_site`` = the free cell nearest to x_c (shortest path, ties by
(y, x)) that lies on no known path, holds no robot or pallet, is not part of a named map region
(docks, shelves and staging areas stay usable), is neither inside nor at the mouth of a
one-cell-wide passage (so the dropped pallet does not block the next robot) and does not cut the
helper off from x_c (``pnp`` must reach the pick before the place region). When the
requester's cell is known the task also keeps the helper off it until the pallet is placed
(``~requester_site U drop_site``): the requester stands in front of the pallet and does not
move, so a path through it could never be executed. Once the pallet is down, the helper never
drives back onto the drop site (``~drop_site U (G(drop_site) | (drop_site U G(~drop_site)))``:
at most one stay there): the pallet it set down blocks that cell, and a plan through it would
stall in the simulator while its tau_new promised otherwise (found by Experiment 2's execution
check, issue #14).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from help_agent.reasoning import HelpSite
from stl_planner.formula import conjoin_texts

Cell = tuple[int, int]

HELP_REGION = "help_site"
DROP_REGION = "drop_site"
REQUESTER_REGION = "requester_site"
#: After setting the pallet down the helper stays off the drop site (see the module docstring).
KEEP_OFF_DROP = (f"(~{DROP_REGION} U (G({DROP_REGION}) | "
                 f"({DROP_REGION} U G(~{DROP_REGION}))))")


def task_spec(tasks: Sequence[str]) -> str:
    """One conjunction of the robot's task formulas ("" when it has none)."""
    return conjoin_texts(tasks)


def planner_spec(tasks: Sequence[str]) -> str:
    """The robot's own tasks as the planner's ``spec`` (``true`` when it has none)."""
    return task_spec(tasks) or "true"


def check_tasks(tasks: Sequence[str], regions: Iterable[str]) -> str:
    """'' when every task parses against the map's regions, else a readable reason."""
    from stl_planner import parser

    names = list(regions)
    for i, task in enumerate(tasks):
        if not task.strip():
            return f"task {i} is empty"
        try:
            parser.parse(task, regions=names)
        except ValueError as exc:
            return f"task {i} {task!r}: {exc}"
    return ""


def distances(grid, source: Cell, blocked: Iterable[Cell] = ()) -> dict[Cell, int]:
    """BFS step distances from ``source`` over free cells, never entering ``blocked``."""
    return dict(grid.distances_from(tuple(source), blocked))


def _narrow(grid, cell: Cell) -> bool:
    """A cell of a one-cell-wide passage (an aisle cell: at most two free neighbours)."""
    return len(grid.neighbors(cell)) <= 2


def choose_drop_site(grid, conflict_cell: Cell, *, avoid: Iterable[Cell] = (),
                     blocked: Iterable[Cell] = (), helper_cell: Cell | None = None
                     ) -> Cell | None:
    """Nearest good cell to set the blocking object down (see the module docstring).

    ``avoid``: cells the object must not be put on (paths, robots, pallets); ``blocked``: cells
    the carrier cannot pass (the requester). With ``helper_cell`` the helper must still reach
    x_c without crossing the drop site (``pnp`` forbids visiting the place region before the
    pick). Falls back to the nearest reachable cell when none passes the open-area rules, and
    to None when nothing is reachable.
    """
    xc = tuple(conflict_cell)
    stop = set(map(tuple, blocked))
    bad = set(map(tuple, avoid)) | stop | {xc}
    region_cells = set().union(*grid.regions.values()) if grid.regions else set()
    reach = distances(grid, xc, stop)
    candidates = sorted((d, c[1], c[0]) for c, d in reach.items() if c not in bad)

    def approachable(cell: Cell) -> bool:
        if helper_cell is None or tuple(helper_cell) == cell:
            return helper_cell is None
        return xc in distances(grid, tuple(helper_cell), stop | {cell})

    fallback = None
    for _, y, x in candidates:
        cell = (x, y)
        if not approachable(cell):
            continue
        if (cell not in region_cells and not _narrow(grid, cell)
                and not any(_narrow(grid, n) for n in grid.neighbors(cell))):
            return cell
        fallback = fallback or cell
    return fallback


def help_site(grid, conflict_cell: Cell, *, known_paths: Iterable[Sequence[Cell]] = (),
              occupied: Iterable[Cell] = (), requester_cell: Cell | None = None,
              helper_cell: Cell | None = None) -> HelpSite:
    """Regions and canonical STL of the help task for a blocking object at ``conflict_cell``.

    Raises ValueError when x_c is not a free cell or no drop site is reachable.
    """
    xc = (int(conflict_cell[0]), int(conflict_cell[1]))
    if not grid.is_free(xc):
        raise ValueError(f"conflict cell {list(xc)} is not a free cell of map {grid.name!r}")
    avoid: set[Cell] = {tuple(c) for path in known_paths for c in path}
    avoid |= {tuple(c) for c in occupied}
    blocked = [tuple(requester_cell)] if requester_cell is not None else []
    drop = choose_drop_site(grid, xc, avoid=avoid, blocked=blocked, helper_cell=helper_cell)
    if drop is None:
        raise ValueError(f"no free cell reachable from {list(xc)} to set the object down")
    stl = f"pnp({HELP_REGION}, {DROP_REGION})"
    if requester_cell is not None and tuple(requester_cell) != xc:
        stl += f" & (~{REQUESTER_REGION} U {DROP_REGION})"
    stl += f" & {KEEP_OFF_DROP}"
    return HelpSite(HELP_REGION, xc, DROP_REGION, drop, stl,
                    tuple(requester_cell) if requester_cell is not None else None)


def site_regions(site: HelpSite) -> dict[str, list[Cell]]:
    """The on-the-fly regions the help task refers to (PlanPath ``extra_regions``)."""
    regions = {site.help_region: [site.help_cell], site.drop_region: [site.drop_cell]}
    if site.requester_cell is not None:
        regions[REQUESTER_REGION] = [site.requester_cell]
    return regions


def carry_steps(path: Sequence[Cell], spec: str, regions: Mapping[str, Iterable[Cell]]
                ) -> tuple[list[int], list[int]]:
    """Plan indices where the robot lifts and sets down, for the ``pnp`` terms of ``spec``.

    Follows ``pnp``'s meaning (pick at the first visit of p, deliver to q before the next pick)
    greedily along the path; the simulator needs these indices to move pallets.
    """
    if not spec.strip():
        return [], []
    from stl_planner import formula as stl_formula
    from stl_planner import parser

    terms = stl_formula.pnp_terms(parser.parse(spec))
    cells = {name: {tuple(c) for c in cs} for name, cs in regions.items()}
    picks: list[int] = []
    places: list[int] = []
    todo = list(terms)
    carrying = None
    for t, cell in enumerate(map(tuple, path)):
        if carrying is None:
            for term in todo:
                if cell in cells.get(term.pick, ()):
                    carrying = term
                    picks.append(t)
                    break
        elif cell in cells.get(carrying.place, ()):
            places.append(t)
            todo.remove(carrying)
            carrying = None
    return picks, places


def help_done_step(path: Sequence[Cell], site: HelpSite) -> int | None:
    """Index at which the pallet is set down at the drop site (None if never)."""
    picked = False
    for t, cell in enumerate(map(tuple, path)):
        if not picked and cell == site.help_cell:
            picked = True
        elif picked and cell == site.drop_cell:
            return t
    return None


def validate_help_path(path: Sequence[Cell], site: HelpSite, grid) -> str:
    """'' when ``path`` resolves the conflict, else why not.

    Meaning check of an LLM help task: the planned path must reach x_c and satisfy the
    canonical help specification of this conflict under the stl_planner monitor.
    """
    from stl_planner import monitor, parser

    cells = [tuple(c) for c in path]
    if site.help_cell not in cells:
        return f"the plan never reaches the conflict cell {list(site.help_cell)}"
    extended = grid.with_regions(site_regions(site))
    formula = parser.parse(site.canonical_stl, regions=list(extended.regions))
    try:
        ok = monitor.satisfies(formula, cells, extended)
    except Exception as exc:  # noqa: BLE001 - a monitor failure means "not validated"
        return f"monitor could not check the canonical task: {exc}"
    return "" if ok else f"the plan does not satisfy the canonical task {site.canonical_stl}"
