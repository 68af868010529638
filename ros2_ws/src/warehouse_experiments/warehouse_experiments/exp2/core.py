"""Experiment 2 of the paper (Sec. IV-B) as plain, testable functions.

A trial: six forklifts (can lift pallets) at random free cells with two random pick-and-place
tasks each, and one mobile picker (cannot lift) whose way into a picking aisle is blocked by a
pallet at a random help site. The help task is ``pnp(help_site, drop_site)`` with the drop site
the nearest free cell where the pallet blocks nothing (chosen by the helpers, see
``help_agent.planning``). Every forklift
prices the help with its own plans (tau_help, tau_new); the strategies ``optimal``, ``closest``
and ``first`` are then judged on the *same* offers, since offers do not depend on the strategy.

This module generates trials, re-decides recorded offers under each strategy, summarises many
trials into the paper's figures and draws the paper's Fig. 2 and Fig. 3. It imports no rclpy;
``trial_runner`` runs the trials through the real nodes.
"""

from __future__ import annotations

import json
import math
import random
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from help_agent.protocol import Offer, select_offer
from help_common.capabilities import default_capabilities
from stl_planner.formula import conjoin_texts
from stl_planner.gridmap import GridMap

Cell = tuple[int, int]
STRATEGIES = ("optimal", "closest", "first")
# The paper's reported results (Choe et al., Sec. IV-B, 100 trials).
PAPER_GAIN_OVER = {"closest": 0.26, "first": 0.40}
PAPER_COINCIDENCE = {"closest": 0.42, "first": 0.25}



@dataclass
class RobotSetup:
    """One robot of a trial: where it starts and what it must do."""

    robot_id: str
    robot_type: str
    capabilities: str
    start: Cell
    tasks: list[str]
    regions: dict[str, list[Cell]] = field(default_factory=dict)

    @property
    def spec(self) -> str:
        """The robot's own tasks as one STL formula (conjunction)."""
        return conjoin_texts(self.tasks) or "true"


@dataclass
class TrialSpec:
    """Everything needed to run (and re-run) one trial."""

    seed: int
    map_name: str
    help_site: Cell
    requester: RobotSetup
    helpers: list[RobotSetup]
    horizon: int = 50

    def regions(self) -> dict[str, list[Cell]]:
        """Every robot's task regions (the trial's additions to the map)."""
        merged: dict[str, list[Cell]] = {}
        for robot in [self.requester, *self.helpers]:
            merged.update(robot.regions)
        return merged

    def to_dict(self) -> dict:
        return asdict(self)


def aisle_cells(grid: GridMap) -> list[Cell]:
    """Free cells with obstacles on both sides: the one-cell-wide picking aisles."""
    cells = []
    for x, y in grid.free_cells():
        left, right = (x - 1, y), (x + 1, y)
        if not grid.is_free(left) and not grid.is_free(right):
            cells.append((x, y))
    return sorted(cells)


def generate_trial(
    grid: GridMap,
    seed: int,
    *,
    n_forklifts: int = 6,
    tasks_per_robot: int = 2,
    horizon: int = 50,
) -> TrialSpec:
    """A random trial, fully determined by ``seed`` (the paper's set-up on our warehouse)."""
    rng = random.Random(seed)
    aisles = aisle_cells(grid)
    # The help site is an aisle cell with room for the picker to stand two cells before it.
    sites = [c for c in aisles if grid.is_free((c[0], c[1] - 2)) and grid.is_free((c[0], c[1] + 2))]
    help_site = rng.choice(sites)
    x, y = help_site
    requester_start = (x, y - 2)
    requester_goal = (x, y + 2)
    requester = RobotSetup(
        robot_id="picker_1",
        robot_type="mobile_picker",
        capabilities="can navigate; can pick items from shelves; cannot lift pallets",
        start=requester_start,
        tasks=["F(picker_1_goal)"],
        regions={"picker_1_goal": [requester_goal]},
    )
    reserved = {help_site, requester_start, requester_goal}
    free = [c for c in sorted(grid.free_cells()) if c not in reserved]
    starts = rng.sample(free, n_forklifts)
    helpers = []
    for index, start in enumerate(starts, start=1):
        robot_id = f"forklift_{index}"
        task_cells = rng.sample([c for c in free if c != start], 2 * tasks_per_robot)
        regions: dict[str, list[Cell]] = {}
        tasks = []
        for k in range(tasks_per_robot):
            pick, place = f"{robot_id}_pick_{k + 1}", f"{robot_id}_place_{k + 1}"
            regions[pick] = [task_cells[2 * k]]
            regions[place] = [task_cells[2 * k + 1]]
            tasks.append(f"pnp({pick}, {place})")
        helpers.append(
            RobotSetup(
                robot_id=robot_id,
                robot_type="forklift",
                capabilities=default_capabilities("forklift"),
                start=start,
                tasks=tasks,
                regions=regions,
            )
        )
    return TrialSpec(
        seed=seed,
        map_name=grid.name,
        help_site=help_site,
        requester=requester,
        helpers=helpers,
        horizon=horizon,
    )


@dataclass
class StrategyOutcome:
    """What one strategy picked in one trial."""

    strategy: str
    helper_id: str | None
    added_time: float | None          # tau_help + tau_new of the chosen offer
    coincides_with_optimal: bool


def evaluate_strategies(
    offers: Sequence[Offer],
    conflict_cell: Cell,
    grid: GridMap | None = None,
    strategies: Sequence[str] = STRATEGIES,
) -> dict[str, StrategyOutcome]:
    """Each strategy's choice on the same offers (``closest`` by shortest-path distance)."""
    distance = grid.distance if grid is not None else None
    best = select_offer(offers, "optimal", conflict_cell, distance=distance)
    outcomes = {}
    for strategy in strategies:
        chosen = select_offer(offers, strategy, conflict_cell, distance=distance)
        outcomes[strategy] = StrategyOutcome(
            strategy=strategy,
            helper_id=chosen.helper_id if chosen else None,
            added_time=float(chosen.cost) if chosen else None,
            coincides_with_optimal=bool(chosen and best and chosen.cost == best.cost),
        )
    return outcomes


@dataclass
class Summary:
    """The paper's figures over many trials."""

    trials: int
    trials_with_offers: int
    mean_added_time: dict[str, float]
    median_added_time: dict[str, float]
    gain_over: dict[str, float]           # (mean_h - mean_optimal) / mean_h
    coincidence: dict[str, float]         # share of trials where heuristic == optimum cost
    cleared: int                          # trials whose conflict the simulator saw cleared

    def table_markdown(self) -> str:
        """The summary beside the paper's numbers, as a Markdown table."""
        rows = [
            "| strategy | mean added time (steps) | median | gain of `optimal` over it "
            "(paper) | coincides with optimum (paper) |",
            "|---|---|---|---|---|",
        ]
        for strategy in self.mean_added_time:
            gain = self.gain_over.get(strategy)
            paper_gain = PAPER_GAIN_OVER.get(strategy)
            coincide = self.coincidence.get(strategy)
            paper_coincide = PAPER_COINCIDENCE.get(strategy)
            gain_text = "—" if gain is None else f"{gain:.0%} ({paper_gain:.0%})"
            coincide_text = (
                "—" if strategy == "optimal" else f"{coincide:.0%} ({paper_coincide:.0%})"
            )
            rows.append(
                f"| {strategy} | {self.mean_added_time[strategy]:.2f} | "
                f"{self.median_added_time[strategy]:.1f} | {gain_text} | {coincide_text} |"
            )
        rows.append(
            f"\n{self.trials} trials, {self.trials_with_offers} with at least one feasible offer, "
            f"{self.cleared} cleared in simulation."
        )
        return "\n".join(rows)


def summarize(results: Sequence[dict]) -> Summary:
    """Summary of trial result records (as written by the trial runner)."""
    with_offers = [r for r in results if r["strategies"]["optimal"]["added_time"] is not None]
    strategies = list(results[0]["strategies"]) if results else list(STRATEGIES)
    mean: dict[str, float] = {}
    median: dict[str, float] = {}
    for strategy in strategies:
        values = [r["strategies"][strategy]["added_time"] for r in with_offers]
        values = [v for v in values if v is not None]
        mean[strategy] = statistics.fmean(values) if values else math.nan
        median[strategy] = statistics.median(values) if values else math.nan
    gain = {
        s: (mean[s] - mean["optimal"]) / mean[s]
        for s in strategies
        if s != "optimal" and "optimal" in mean and mean[s] > 0
    }
    coincidence = {
        s: statistics.fmean(
            1.0 if r["strategies"][s]["coincides_with_optimal"] else 0.0 for r in with_offers
        )
        if with_offers
        else math.nan
        for s in strategies
        if s != "optimal"
    }
    return Summary(
        trials=len(results),
        trials_with_offers=len(with_offers),
        mean_added_time=mean,
        median_added_time=median,
        gain_over=gain,
        coincidence=coincidence,
        cleared=sum(1 for r in results if r.get("cleared")),
    )


def load_results(folder: Path) -> list[dict]:
    """Trial records (``trial_*.json``) of a results folder, in seed order."""
    records = [json.loads(p.read_text()) for p in sorted(folder.glob("trial_*.json"))]
    return sorted(records, key=lambda r: r["seed"])


def plot_added_time(results: Sequence[dict], path: Path) -> None:
    """Fig. 3 of the paper: box plot of added time (tau_help + tau_new) per strategy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strategies = list(results[0]["strategies"])
    data = [
        [r["strategies"][s]["added_time"] for r in results
         if r["strategies"][s]["added_time"] is not None]
        for s in strategies
    ]
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.boxplot(data, tick_labels=strategies, showmeans=True)
    ax.set_ylabel("added time tau_help + tau_new (steps)")
    ax.set_title(f"Experiment 2: {len(results)} trials")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_paths(
    grid: GridMap,
    original: Sequence[Cell],
    updated: Sequence[Cell],
    path: Path,
    *,
    help_site: Cell,
    drop_site: Cell,
    regions: dict[str, Sequence[Cell]] | None = None,
    title: str = "",
) -> None:
    """Fig. 2 of the paper: a helper's original and reconfigured path on the map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(grid.width * 0.5, grid.height * 0.5 + 0.6))
    for y in range(grid.height):
        for x in range(grid.width):
            if not grid.is_free((x, y)):
                ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, color="0.35"))
    for name, cells in (regions or {}).items():
        for cx, cy in cells:
            ax.text(cx, cy, name.split("_")[-2][0] + name[-1], ha="center", va="center",
                    fontsize=6, color="tab:purple")
    for cells, style, label in ((original, "--", "original"), (updated, "-", "with help")):
        if cells:
            xs = [c[0] + (0.08 if style == "-" else -0.08) for c in cells]
            ys = [c[1] + (0.08 if style == "-" else -0.08) for c in cells]
            ax.plot(xs, ys, style, marker=".", label=f"{label} ({len(cells) - 1} steps)")
    ax.plot(*help_site, "s", color="tab:brown", markersize=12, label="pallet (help site)")
    ax.plot(*drop_site, "x", color="tab:red", markersize=10, label="drop site")
    if original:
        ax.plot(*original[0], "o", color="black", label="start")
    ax.set_xlim(-0.5, grid.width - 0.5)
    ax.set_ylim(grid.height - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks(range(grid.width))
    ax.set_yticks(range(grid.height))
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3)
    ax.set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
