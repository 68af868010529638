"""STL abstract syntax tree: immutable, hashable nodes with canonical text.

Every node prints (``str(f)`` / ``f.to_text()``) as canonical text that
:func:`stl_planner.parser.parse` reads back to an equal tree. Operator precedence (tightest
first): ``~ F G`` (prefix) > ``U`` (left-assoc) > ``&`` > ``|`` > ``->`` (right-assoc).

This module also holds :func:`expand_pnp`, the one definition of ``pnp(p, q)`` that the monitor and
both MILP encodings share.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Union

# Precedence levels used by to_text (higher binds tighter).
_P_IMPLIES, _P_OR, _P_AND, _P_UNTIL, _P_PREFIX, _P_ATOM = range(6)


class _Node:
    """Shared printing behaviour of all formula nodes."""

    __slots__ = ()

    def to_text(self) -> str:
        return _text(self, _P_IMPLIES)

    def __str__(self) -> str:
        return self.to_text()


@dataclass(frozen=True, slots=True)
class Interval:
    """Integer time window ``[lo, hi]`` relative to the current step (``lo > hi`` is empty)."""

    lo: int
    hi: int

    def __post_init__(self) -> None:
        if isinstance(self.lo, bool) or isinstance(self.hi, bool):
            raise TypeError("interval bounds must be integers")
        if not isinstance(self.lo, int) or not isinstance(self.hi, int):
            raise TypeError("interval bounds must be integers")
        if self.lo < 0 or self.hi < 0:
            raise ValueError(f"interval bounds must be >= 0, got [{self.lo},{self.hi}]")

    @property
    def is_empty(self) -> bool:
        return self.lo > self.hi

    def __str__(self) -> str:
        return f"[{self.lo},{self.hi}]"


@dataclass(frozen=True, slots=True)
class Atom(_Node):
    """A named region: holds at t iff x(t) is one of the region's cells."""

    name: str


@dataclass(frozen=True, slots=True)
class At(_Node):
    """The single cell (x, y)."""

    x: int
    y: int


@dataclass(frozen=True, slots=True)
class Const(_Node):
    """``true`` or ``false``."""

    value: bool


@dataclass(frozen=True, slots=True)
class Not(_Node):
    child: Formula


@dataclass(frozen=True, slots=True)
class And(_Node):
    children: tuple[Formula, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "children", tuple(self.children))


@dataclass(frozen=True, slots=True)
class Or(_Node):
    children: tuple[Formula, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "children", tuple(self.children))


@dataclass(frozen=True, slots=True)
class Implies(_Node):
    left: Formula
    right: Formula


@dataclass(frozen=True, slots=True)
class Eventually(_Node):
    """``F[a,b](child)``; ``interval=None`` ranges over the rest of the observed prefix."""

    child: Formula
    interval: Interval | None = None


@dataclass(frozen=True, slots=True)
class Always(_Node):
    """``G[a,b](child)``; a bounded window must be fully observed."""

    child: Formula
    interval: Interval | None = None


@dataclass(frozen=True, slots=True)
class Until(_Node):
    """``left U[a,b] right``."""

    left: Formula
    right: Formula
    interval: Interval | None = None


@dataclass(frozen=True, slots=True)
class PickPlace(_Node):
    """``pnp(pick, place)``: pick at region ``pick``, then place at region ``place``."""

    pick: str
    place: str


Formula = Union[Atom, At, Const, Not, And, Or, Implies, Eventually, Always, Until, PickPlace]  # noqa: UP007


def _interval_text(interval: Interval | None) -> str:
    return "" if interval is None else str(interval)


def _wrap(text: str, own: int, ctx: int) -> str:
    return f"({text})" if own < ctx else text


def _text(f: Formula, ctx: int) -> str:
    """Canonical text of ``f`` printed in a context that needs precedence >= ``ctx``."""
    if isinstance(f, Atom):
        return f.name
    if isinstance(f, At):
        return f"at({f.x},{f.y})"
    if isinstance(f, Const):
        return "true" if f.value else "false"
    if isinstance(f, PickPlace):
        return f"pnp({f.pick}, {f.place})"
    if isinstance(f, Not):
        return "~" + _text(f.child, _P_PREFIX)
    if isinstance(f, (Eventually, Always)):
        op = "F" if isinstance(f, Eventually) else "G"
        return f"{op}{_interval_text(f.interval)}({_text(f.child, _P_IMPLIES)})"
    if isinstance(f, Until):
        # left-associative: the right operand must bind tighter than U
        body = (
            f"{_text(f.left, _P_UNTIL)} U{_interval_text(f.interval)} "
            f"{_text(f.right, _P_PREFIX)}"
        )
        return _wrap(body, _P_UNTIL, ctx)
    if isinstance(f, (And, Or)):
        if len(f.children) == 0:
            return "true" if isinstance(f, And) else "false"
        if len(f.children) == 1:
            return _text(f.children[0], ctx)
        level, sep = (_P_AND, " & ") if isinstance(f, And) else (_P_OR, " | ")
        # a nested node of the same kind as the first child stays flat when printed left-assoc;
        # print every child one level tighter so that the tree shape round-trips exactly
        parts = [_text(f.children[0], level + 1)] + [_text(c, level + 1) for c in f.children[1:]]
        return _wrap(sep.join(parts), level, ctx)
    if isinstance(f, Implies):
        body = f"{_text(f.left, _P_OR)} -> {_text(f.right, _P_IMPLIES)}"
        return _wrap(body, _P_IMPLIES, ctx)
    raise TypeError(f"not a formula node: {f!r}")


# ---------------------------------------------------------------------------------------------
# Traversal helpers


def children(f: Formula) -> tuple[Formula, ...]:
    """Direct sub-formulas of ``f``."""
    if isinstance(f, (Not, Eventually, Always)):
        return (f.child,)
    if isinstance(f, (And, Or)):
        return f.children
    if isinstance(f, (Implies, Until)):
        return (f.left, f.right)
    return ()


def walk(f: Formula) -> Iterator[Formula]:
    """All nodes of ``f``, pre-order."""
    stack = [f]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(reversed(children(node)))


def region_names(f: Formula) -> set[str]:
    """Region names that ``f`` mentions (atoms and both arguments of ``pnp``)."""
    names: set[str] = set()
    for node in walk(f):
        if isinstance(node, Atom):
            names.add(node.name)
        elif isinstance(node, PickPlace):
            names.update((node.pick, node.place))
    return names


def cells_mentioned(f: Formula) -> set[tuple[int, int]]:
    """Cells named by ``at(x,y)`` atoms of ``f``."""
    return {(n.x, n.y) for n in walk(f) if isinstance(n, At)}


def has_intervals(f: Formula) -> bool:
    """True when some temporal operator of ``f`` carries an explicit ``[a,b]`` window."""
    return any(
        isinstance(n, (Eventually, Always, Until)) and n.interval is not None for n in walk(f)
    )


def max_interval_bound(f: Formula) -> int:
    """Largest interval bound in ``f`` (0 without intervals)."""
    bounds = [
        n.interval.hi
        for n in walk(f)
        if isinstance(n, (Eventually, Always, Until)) and n.interval is not None
    ]
    return max(bounds, default=0)


def conjuncts(f: Formula) -> list[Formula]:
    """``f`` split at top-level ``&`` (nested conjunctions flattened)."""
    if isinstance(f, And):
        out: list[Formula] = []
        for c in f.children:
            out.extend(conjuncts(c))
        return out
    return [f]


def conjoin(*parts: Formula) -> Formula:
    """Conjunction of ``parts`` as ONE formula (flattened; a single part is returned as is)."""
    flat: list[Formula] = []
    for p in parts:
        flat.extend(conjuncts(p))
    if len(flat) == 1:
        return flat[0]
    return And(tuple(flat))


# ---------------------------------------------------------------------------------------------
# pick-and-place


def conjoin_texts(parts: Iterable[str]) -> str:
    """One conjunction of STL formula texts, each parenthesised ("" for none).

    The one way to join task formulas: a bare ``" & "`` would bind wrongly as soon as a part
    contains ``|`` or ``->``.
    """
    texts = [p.strip() for p in parts if p and p.strip()]
    if len(texts) <= 1:
        return texts[0] if texts else ""
    return " & ".join(f"({t})" for t in texts)


def pnp_terms(f: Formula) -> list[PickPlace]:
    """Distinct ``pnp(...)`` terms of ``f`` in order of first occurrence."""
    seen: dict[PickPlace, None] = {}
    for node in walk(f):
        if isinstance(node, PickPlace):
            seen.setdefault(node, None)
    return list(seen)


def pnp_definition(term: PickPlace, others: tuple[str, ...]) -> Formula:
    """The paper's phi1 & phi2 & phi3 for ``term`` with ``others`` the other tasks' pick regions.

    phi1 = ~q U p (reach p before q), phi2 = G(p -> (~others U q)) (after every visit of p deliver
    to q before touching another task's pick region), phi3 = F(q).
    """
    p, q = Atom(term.pick), Atom(term.place)
    if not others:
        not_others: Formula = Const(True)
    elif len(others) == 1:
        not_others = Not(Atom(others[0]))
    else:
        not_others = Not(Or(tuple(Atom(o) for o in others)))
    phi1 = Until(Not(q), p)
    phi2 = Always(Implies(p, Until(not_others, q)))
    phi3 = Eventually(q)
    return And((phi1, phi2, phi3))


def expand_pnp(f: Formula) -> Formula:
    """Replace every ``pnp(p, q)`` of ``f`` by its definition.

    ``others`` of a term = the pick regions of the *other* distinct pnp terms of the same formula
    (pass ``phi_help & phi_orig`` as one formula to expand an updated plan's spec). Identical
    terms are the same task and do not count as each other's ``others``.
    """
    terms = pnp_terms(f)
    if not terms:
        return f
    defs: dict[PickPlace, Formula] = {}
    for term in terms:
        others: list[str] = []
        for other in terms:
            if other != term and other.pick not in others:
                others.append(other.pick)
        defs[term] = pnp_definition(term, tuple(others))
    return _substitute(f, defs)


def _substitute(f: Formula, defs: dict[PickPlace, Formula]) -> Formula:
    if isinstance(f, PickPlace):
        return defs[f]
    if isinstance(f, Not):
        return Not(_substitute(f.child, defs))
    if isinstance(f, And):
        return And(tuple(_substitute(c, defs) for c in f.children))
    if isinstance(f, Or):
        return Or(tuple(_substitute(c, defs) for c in f.children))
    if isinstance(f, Implies):
        return Implies(_substitute(f.left, defs), _substitute(f.right, defs))
    if isinstance(f, Eventually):
        return Eventually(_substitute(f.child, defs), f.interval)
    if isinstance(f, Always):
        return Always(_substitute(f.child, defs), f.interval)
    if isinstance(f, Until):
        return Until(_substitute(f.left, defs), _substitute(f.right, defs), f.interval)
    return f
