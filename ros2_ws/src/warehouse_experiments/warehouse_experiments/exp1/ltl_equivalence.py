"""LTL equivalence on infinite traces, decided with ``lbt`` plus an emptiness check in Python.

Why: the NL->LTL benchmark counts a translation as correct when it is logically equivalent to the
ground truth, as Spot's ``are_equivalent`` would decide. Spot is not installable here, so:
phi == psi  iff  L(phi & ~psi) and L(~phi & psi) are both empty. Each side is translated by
Debian's ``lbt`` (LTL -> generalised Büchi automaton, GPVW construction) in its own run (the
combined form once crashed lbt) and checked for emptiness here: a reachable, non-trivial
strongly connected component whose edges are satisfiable and that meets every acceptance set is
an accepting lasso.

A second, independent decision procedure, ``lasso_equivalent``, evaluates both formulas on every
ultimately periodic word u v^w (|u| + |v| <= max_len) over their propositions; it is a bounded
brute force used to cross-check the automaton route in tests.

Formulas are either stl_planner ASTs (``stl_planner.formula``) or this module's small tuple form
``Ltl`` (``("ap", name)``, ``("!", a)``, ``("&", a, b, ...)``, ``("|", ...)``, ``("i", a, b)``,
``("F", a)``, ``("G", a)``, ``("U", a, b)``, ``("t",)``, ``("f",)``); ``to_ltl`` converts.
"""

from __future__ import annotations

import functools
import itertools
import shutil
import subprocess
from typing import Any

import numpy as np

Ltl = tuple
LBT_TIMEOUT_S = 60.0


class LtlEquivalenceError(RuntimeError):
    """lbt is missing or failed, or a formula is not plain LTL."""


# ----------------------------------------------------------------------------------- conversion


def to_ltl(formula: Any) -> Ltl:
    """stl_planner AST (or ``Ltl`` tuple) -> ``Ltl``; rejects non-LTL nodes (intervals, At...)."""
    if isinstance(formula, tuple):
        return formula
    kind = type(formula).__name__
    if kind == "Atom":
        return ("ap", formula.name)
    if kind == "Const":
        return ("t",) if formula.value else ("f",)
    if kind == "Not":
        return ("!", to_ltl(formula.child))
    if kind in ("And", "Or"):
        children = tuple(to_ltl(c) for c in formula.children)
        if not children:
            return ("t",) if kind == "And" else ("f",)
        if len(children) == 1:
            return children[0]
        return ("&" if kind == "And" else "|", *children)
    if kind == "Implies":
        return ("i", to_ltl(formula.left), to_ltl(formula.right))
    if kind in ("Eventually", "Always", "Until"):
        if getattr(formula, "interval", None) is not None:
            raise LtlEquivalenceError(f"{kind} with a time interval is STL, not LTL")
        if kind == "Until":
            return ("U", to_ltl(formula.left), to_ltl(formula.right))
        return ("F" if kind == "Eventually" else "G", to_ltl(formula.child))
    raise LtlEquivalenceError(f"{kind} is not an LTL operator")


def props_of(ltl: Ltl) -> list[str]:
    """Atomic propositions in order of first appearance."""
    seen: dict[str, None] = {}

    def walk(node: Ltl) -> None:
        if node[0] == "ap":
            seen.setdefault(node[1], None)
        else:
            for child in node[1:]:
                walk(child)

    walk(ltl)
    return list(seen)


def rename(ltl: Ltl, mapping: dict[str, str]) -> Ltl:
    """Rename propositions (semantics-preserving when the map is injective)."""
    if ltl[0] == "ap":
        return ("ap", mapping[ltl[1]])
    if ltl[0] in ("t", "f"):
        return ltl
    return (ltl[0], *(rename(c, mapping) for c in ltl[1:]))


def canonical(*formulas: Ltl) -> tuple[Ltl, ...]:
    """Rename the propositions of the formulas jointly to p0, p1, ... by first appearance."""
    order: dict[str, None] = {}
    for f in formulas:
        for p in props_of(f):
            order.setdefault(p, None)
    mapping = {p: f"p{i}" for i, p in enumerate(order)}
    return tuple(rename(f, mapping) for f in formulas)


def to_lbt(ltl: Ltl) -> str:
    """Prefix notation lbt reads; propositions must already be named p<n> (see ``canonical``)."""
    op = ltl[0]
    if op == "ap":
        name = ltl[1]
        if not (name.startswith("p") and name[1:].isdigit()):
            raise LtlEquivalenceError(f"lbt needs propositions named p<n>, got {name!r}")
        return name
    if op in ("t", "f"):
        return op
    if op in ("!", "F", "G"):
        return f"{op} {to_lbt(ltl[1])}"
    if op in ("i", "U"):
        return f"{op} {to_lbt(ltl[1])} {to_lbt(ltl[2])}"
    if op in ("&", "|"):
        children = [to_lbt(c) for c in ltl[1:]]
        text = children[-1]
        for child in reversed(children[:-1]):
            text = f"{op} {child} {text}"
        return text
    raise LtlEquivalenceError(f"unknown LTL node {op!r}")


# ---------------------------------------------------------------------------- lbt + emptiness


def _lbt_binary() -> str:
    path = shutil.which("lbt")
    if path is None:
        raise LtlEquivalenceError(
            "lbt (LTL to Büchi translator) is not installed: sudo apt-get install lbt"
        )
    return path


def _parse_gate(tokens: list[str], pos: int) -> tuple[Any, int]:
    token = tokens[pos]
    if token in ("t", "f") or token.startswith("p"):
        return token, pos + 1
    if token == "!":
        child, pos = _parse_gate(tokens, pos + 1)
        return ("!", child), pos
    if token in ("&", "|"):
        left, pos = _parse_gate(tokens, pos + 1)
        right, pos = _parse_gate(tokens, pos)
        return (token, left, right), pos
    raise LtlEquivalenceError(f"unexpected gate token {token!r} in lbt output")


def _gate_props(gate: Any, out: set[str]) -> set[str]:
    if isinstance(gate, str):
        if gate.startswith("p"):
            out.add(gate)
    else:
        for child in gate[1:]:
            _gate_props(child, out)
    return out


def _gate_value(gate: Any, valuation: dict[str, bool]) -> bool:
    if isinstance(gate, str):
        return gate == "t" if gate in ("t", "f") else valuation[gate]
    if gate[0] == "!":
        return not _gate_value(gate[1], valuation)
    if gate[0] == "&":
        return _gate_value(gate[1], valuation) and _gate_value(gate[2], valuation)
    return _gate_value(gate[1], valuation) or _gate_value(gate[2], valuation)


def _gate_satisfiable(gate: Any) -> bool:
    names = sorted(_gate_props(gate, set()))
    return any(
        _gate_value(gate, dict(zip(names, bits, strict=True)))
        for bits in itertools.product((False, True), repeat=len(names))
    )


def parse_gba(text: str) -> tuple[int, dict[int, frozenset[int]], dict[int, list[int]], int]:
    """lbt output -> (initial state, acceptance sets per state, usable successors, #sets).

    Edges whose gate is unsatisfiable are dropped: no letter can take them.
    """
    tokens = text.split()
    if len(tokens) < 2:
        raise LtlEquivalenceError(f"lbt printed no automaton: {text!r}")
    n_states, n_sets = int(tokens[0]), int(tokens[1])
    pos = 2
    initial = -1
    acceptance: dict[int, frozenset[int]] = {}
    successors: dict[int, list[int]] = {}
    for _ in range(n_states):
        state = int(tokens[pos])
        is_initial = tokens[pos + 1] == "1"
        pos += 2
        sets = []
        while tokens[pos] != "-1":
            sets.append(int(tokens[pos]))
            pos += 1
        pos += 1
        edges = []
        while tokens[pos] != "-1":
            target = int(tokens[pos])
            gate, pos = _parse_gate(tokens, pos + 1)
            if _gate_satisfiable(gate):
                edges.append(target)
        pos += 1
        if is_initial:
            initial = state
        acceptance[state] = frozenset(sets)
        successors[state] = edges
    return initial, acceptance, successors, n_sets


def gba_is_empty(text: str) -> bool:
    """True when the generalised Büchi automaton in lbt's format accepts no infinite word."""
    initial, acceptance, successors, n_sets = parse_gba(text)
    if initial < 0:
        return True
    all_sets = frozenset().union(*acceptance.values()) if acceptance else frozenset()
    if len(all_sets) < n_sets:  # some acceptance set has no state: nothing can be accepted
        return True

    # Iterative Tarjan over the states reachable from the initial one.
    index: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    counter = 0
    work = [(initial, 0)]
    while work:
        state, child_pos = work.pop()
        if child_pos == 0:
            index[state] = low[state] = counter
            counter += 1
            stack.append(state)
            on_stack.add(state)
        children = successors.get(state, [])
        recursed = False
        for i in range(child_pos, len(children)):
            child = children[i]
            if child not in index:
                work.append((state, i + 1))
                work.append((child, 0))
                recursed = True
                break
            if child in on_stack:
                low[state] = min(low[state], index[child])
        if recursed:
            continue
        if low[state] == index[state]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == state:
                    break
            members = set(component)
            cyclic = len(component) > 1 or state in successors.get(state, [])
            if cyclic:
                covered = frozenset().union(*(acceptance[m] for m in members))
                if covered >= all_sets:
                    return False
        if work:
            parent = work[-1][0]
            low[parent] = min(low[parent], low[state])
    return True


@functools.lru_cache(maxsize=65536)
def _satisfiable_lbt(lbt_text: str) -> bool:
    try:
        result = subprocess.run(
            [_lbt_binary()],
            input=lbt_text + "\n",
            capture_output=True,
            text=True,
            timeout=LBT_TIMEOUT_S,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:
        raise LtlEquivalenceError(f"lbt timed out on {lbt_text!r}") from exc
    if result.returncode != 0:
        raise LtlEquivalenceError(
            f"lbt failed (exit {result.returncode}) on {lbt_text!r}: {result.stderr.strip()}"
        )
    return not gba_is_empty(result.stdout)


def satisfiable(formula: Any) -> bool:
    """Whether some infinite word satisfies the formula."""
    (ltl,) = canonical(to_ltl(formula))
    return _satisfiable_lbt(to_lbt(ltl))


@functools.lru_cache(maxsize=65536)
def _equivalent_canonical(a: Ltl, b: Ltl) -> bool:
    if a == b:
        return True
    if _satisfiable_lbt(to_lbt(("&", a, ("!", b)))):
        return False
    return not _satisfiable_lbt(to_lbt(("&", ("!", a), b)))


def equivalent(phi: Any, psi: Any) -> bool:
    """LTL equivalence on infinite traces (the semantics Spot's ``are_equivalent`` uses)."""
    a, b = canonical(to_ltl(phi), to_ltl(psi))
    return _equivalent_canonical(a, b)


# ---------------------------------------------------------------------------- lasso brute force


@functools.lru_cache(maxsize=64)
def _lasso_batches(n_props: int, max_len: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """All lasso words as (valuations[W, n, props], successor index[n]) batches."""
    batches = []
    letters = 1 << n_props
    for length in range(1, max_len + 1):
        words = np.array(list(itertools.product(range(letters), repeat=length)), dtype=np.int64)
        bits = ((words[:, :, None] >> np.arange(n_props)) & 1).astype(bool)
        for loop_start in range(length):
            successor = np.array([*range(1, length), loop_start], dtype=np.int64)
            batches.append((bits, successor))
    return batches


def _evaluate(
    ltl: Ltl, bits: np.ndarray, successor: np.ndarray, index: dict[str, int]
) -> np.ndarray:
    op = ltl[0]
    shape = bits.shape[:2]
    if op == "ap":
        return bits[:, :, index[ltl[1]]]
    if op == "t":
        return np.ones(shape, dtype=bool)
    if op == "f":
        return np.zeros(shape, dtype=bool)
    args = [_evaluate(c, bits, successor, index) for c in ltl[1:]]
    if op == "!":
        return ~args[0]
    if op == "&":
        return np.logical_and.reduce(args)
    if op == "|":
        return np.logical_or.reduce(args)
    if op == "i":
        return ~args[0] | args[1]
    steps = shape[1] + 1
    if op == "F":
        value = args[0].copy()
        for _ in range(steps):
            value = args[0] | value[:, successor]
        return value
    if op == "G":
        value = args[0].copy()
        for _ in range(steps):
            value = args[0] & value[:, successor]
        return value
    if op == "U":
        left, right = args
        value = right.copy()
        for _ in range(steps):
            value = right | (left & value[:, successor])
        return value
    raise LtlEquivalenceError(f"unknown LTL node {op!r}")


def lasso_signature(formula: Any, props: list[str], max_len: int = 4) -> np.ndarray:
    """Truth value at position 0 on every lasso word over ``props`` with |u|+|v| <= max_len."""
    ltl = to_ltl(formula)
    missing = set(props_of(ltl)) - set(props)
    if missing:
        raise ValueError(f"propositions {sorted(missing)} are not in the signature's list")
    index = {p: i for i, p in enumerate(props)}
    parts = [
        _evaluate(ltl, bits, successor, index)[:, 0]
        for bits, successor in _lasso_batches(len(props), max_len)
    ]
    return np.concatenate(parts)


def lasso_equivalent(phi: Any, psi: Any, max_len: int = 4) -> bool:
    """Bounded brute force: equal truth on all lasso words up to ``max_len`` letters."""
    a, b = canonical(to_ltl(phi), to_ltl(psi))
    props = sorted(set(props_of(a)) | set(props_of(b)))
    return bool(
        np.array_equal(lasso_signature(a, props, max_len), lasso_signature(b, props, max_len))
    )
