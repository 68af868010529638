"""Who should help? Every selection rule of Experiment 2, judged offline on recorded offers.

All rules see the same answers of a trial (offers and declines do not depend on the rule). Each
rule gives a :class:`Choice` per trial: the chosen helper, its added time
tau_help + tau_new (the paper's cost), whether the rule *failed* (chose nobody although a
feasible offer existed), and two coincidence indicators with the optimum: ``same_robot`` (the
chosen helper is the optimal one: argmin cost, ties by helper id) and ``equal_cost`` (its cost
equals the optimum; several helpers may tie). For ``random`` the cost and the indicators are
exact expectations over a uniform choice among the feasible offers.

The paper's rules (Choe et al., Sec. IV-B):

* ``optimal`` -- argmin_j tau_help_j + tau_new_j (eq. after (2)).
* ``h1_path`` -- H1 "choosing the forklift robot closest to the help site"; the paper does not
  name the distance, we take the shortest-path distance on the map (grid steps around racks).
* ``h2_solve`` -- H2 "the first forklift that returns a feasible solution (the robot whose
  Gurobi solver finishes first)": the feasible offer with the least recorded planning time
  ``solve_seconds`` (both MILP solves of the helper; all helpers start when the request
  arrives). Planning times depend on machine load, so H2 is evaluated on the *recorded* values:
  repeatable given the trial records, not across re-runs of the trials.

Baselines and variants beside them (extensions, not in the paper):

* ``h1_manhattan`` / ``h1_euclid`` -- H1 by Manhattan / Euclidean distance helper -> x_c.
* ``h1_strict`` -- H1 over *all* answers: when the nearest forklift (path distance) declined,
  the rule fails instead of silently taking the next one.
* ``h2_arrival`` -- the first feasible offer to *arrive* at the trial runner (message delivery
  and a shared planner pool decide it: close to random and not repeatable).
* ``random`` -- a uniformly random feasible helper (exact expectation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass

Cell = tuple[int, int]
DistanceFn = Callable[[Cell, Cell], "int | None"]


@dataclass(frozen=True)
class Rule:
    name: str
    label: str
    paper: bool          # one of the paper's three rules


RULES: tuple[Rule, ...] = (
    Rule("optimal", "optimal: argmin tau_help + tau_new (paper)", True),
    Rule("h1_path", "H1 closest, shortest-path distance (paper's H1)", True),
    Rule("h2_solve", "H2 first feasible by recorded planning time (paper's H2)", True),
    Rule("h1_manhattan", "H1 closest, Manhattan distance", False),
    Rule("h1_euclid", "H1 closest, Euclidean distance", False),
    Rule("h1_strict", "H1 closest over all answers, a decline = failure", False),
    Rule("h2_arrival", "first feasible offer to arrive (message order)", False),
    Rule("random", "random feasible helper (exact expectation)", False),
)
RULE_NAMES = tuple(r.name for r in RULES)
LABELS = {r.name: r.label for r in RULES}

#: The paper's reported figures (Choe et al., Sec. IV-B text and Fig. 3 caption, 100 trials):
#: "26% and 40% efficiency gains over H1 and H2"; "H1 coincided with the optimal solution in
#: 42% of trials while ... H2 was optimal in only 25% of trials".
PAPER_GAIN = {"h1_path": 0.26, "h2_solve": 0.40}
PAPER_COINCIDENCE = {"h1_path": 0.42, "h2_solve": 0.25}


@dataclass(frozen=True)
class Answer:
    """One recorded answer (offer or decline) as the rules need it."""

    helper: str
    can_help: bool
    cost: int
    cell: Cell
    solve_seconds: float
    arrival: int

    @classmethod
    def from_record(cls, record: Mapping) -> Answer:
        return cls(helper=str(record["helper"]), can_help=bool(record["can_help"]),
                   cost=int(record["tau_help"]) + int(record["tau_new"]),
                   cell=(int(record["helper_cell"][0]), int(record["helper_cell"][1])),
                   solve_seconds=float(record.get("solve_seconds", 0.0)),
                   arrival=int(record.get("arrival", 0)))


@dataclass(frozen=True)
class Choice:
    """One rule's choice in one trial."""

    helper: str | None
    cost: float | None
    failed: bool
    same_robot: float          # 1/0 (a probability for ``random``)
    equal_cost: float

    def as_dict(self) -> dict:
        return asdict(self)


def manhattan(a: Cell, b: Cell) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def euclid(a: Cell, b: Cell) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _nearest(answers: Sequence[Answer], xc: Cell, metric: Callable[[Cell, Cell], float | None]
             ) -> Answer | None:
    scored = []
    for a in answers:
        d = metric(a.cell, xc)
        if d is not None:
            scored.append((float(d), a.helper, a))
    return min(scored)[2] if scored else None


def optimal_answer(answers: Sequence[Answer]) -> Answer | None:
    feasible = [a for a in answers if a.can_help]
    return min(feasible, key=lambda a: (a.cost, a.helper)) if feasible else None


def choose(rule: str, answers: Sequence[Answer], xc: Cell, path_distance: DistanceFn
           ) -> Choice:
    """``rule``'s choice among ``answers`` to a help request at ``xc``."""
    feasible = [a for a in answers if a.can_help]
    best = optimal_answer(answers)
    if best is None:
        return Choice(None, None, False, math.nan, math.nan)

    def of(a: Answer | None, failed: bool = False) -> Choice:
        if a is None:
            return Choice(None, None, True, 0.0, 0.0)
        return Choice(a.helper, float(a.cost), failed, float(a.helper == best.helper),
                      float(a.cost == best.cost))

    if rule == "optimal":
        return of(best)
    if rule == "h1_path":
        return of(_nearest(feasible, xc, path_distance))
    if rule == "h1_manhattan":
        return of(_nearest(feasible, xc, manhattan))
    if rule == "h1_euclid":
        return of(_nearest(feasible, xc, euclid))
    if rule == "h1_strict":
        nearest = _nearest(answers, xc, path_distance)
        return of(nearest if nearest is not None and nearest.can_help else None)
    if rule == "h2_solve":
        return of(min(feasible, key=lambda a: (a.solve_seconds, a.arrival, a.helper)))
    if rule == "h2_arrival":
        return of(min(feasible, key=lambda a: (a.arrival, a.helper)))
    if rule == "random":
        n = len(feasible)
        return Choice(None, sum(a.cost for a in feasible) / n, False, 1.0 / n,
                      sum(1 for a in feasible if a.cost == best.cost) / n)
    raise ValueError(f"unknown rule {rule!r}; expected one of {', '.join(RULE_NAMES)}")


def choose_all(offer_records: Sequence[Mapping], xc: Cell, path_distance: DistanceFn,
               rules: Sequence[str] = RULE_NAMES) -> dict[str, Choice]:
    """Every rule's choice on a trial's recorded answers (``offer_record`` dicts)."""
    answers = [Answer.from_record(r) for r in offer_records]
    return {rule: choose(rule, answers, tuple(xc), path_distance) for rule in rules}


def nearest_declined(offer_records: Sequence[Mapping], xc: Cell, path_distance: DistanceFn
                     ) -> bool:
    """Whether the forklift nearest to ``xc`` (path distance, ties by id) declined."""
    answers = [Answer.from_record(r) for r in offer_records]
    nearest = _nearest(answers, tuple(xc), path_distance)
    return nearest is not None and not nearest.can_help
