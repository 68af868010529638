"""LTL equivalence: lbt + emptiness check, against known pairs and the lasso brute force."""

from __future__ import annotations

import shutil

import pytest

from warehouse_experiments.exp1 import ltl_equivalence as eq

pytestmark = pytest.mark.skipif(shutil.which("lbt") is None, reason="lbt is not installed")

A, B, C = ("ap", "a"), ("ap", "b"), ("ap", "c")
TRUE, FALSE = ("t",), ("f",)


def F(x):
    return ("F", x)


def G(x):
    return ("G", x)


def N(x):
    return ("!", x)


def U(x, y):
    return ("U", x, y)


def AND(*xs):
    return ("&", *xs)


def OR(*xs):
    return ("|", *xs)


def IMP(x, y):
    return ("i", x, y)


EQUIVALENT = [
    (F(OR(A, B)), OR(F(A), F(B))),  # F distributes over |
    (G(AND(A, B)), AND(G(A), G(B))),  # G distributes over &
    (F(F(A)), F(A)),
    (G(G(A)), G(A)),
    (F(G(F(A))), G(F(A))),  # GF absorbs an outer F
    (G(F(G(A))), F(G(A))),
    (N(F(A)), G(N(A))),  # duality
    (N(G(A)), F(N(A))),
    (U(A, B), AND(U(A, B), F(B))),  # strong until implies F b
    (U(TRUE, A), F(A)),
    (U(F(A), F(B)), F(B)),
    (U(A, U(A, B)), U(A, B)),
    (IMP(A, B), OR(N(A), B)),
    (IMP(F(A), F(B)), OR(G(N(A)), F(B))),
    (OR(G(A), F(N(A))), TRUE),  # tautology
    (AND(G(A), F(N(A))), FALSE),  # contradiction
    (OR(A, B, C), OR(C, OR(B, A))),  # n-ary, reordered
    (U(A, A), A),
    (AND(F(A), F(A)), F(A)),
]
NOT_EQUIVALENT = [
    (F(AND(A, B)), AND(F(A), F(B))),
    (G(OR(A, B)), OR(G(A), G(B))),
    (G(F(A)), F(A)),
    (F(G(A)), G(F(A))),
    (G(A), A),
    (F(A), A),
    (U(A, B), F(B)),
    (U(A, B), U(B, A)),
    (IMP(A, B), IMP(B, A)),
    (A, B),
    (A, N(A)),
    (AND(A, F(B)), AND(F(A), B)),
    (OR(A, G(N(B))), OR(A, N(F(N(B))))),
    (F(A), TRUE),
]


@pytest.mark.parametrize(("phi", "psi"), EQUIVALENT)
def test_known_equivalent_pairs(phi, psi):
    assert eq.equivalent(phi, psi)
    assert eq.equivalent(psi, phi)
    assert eq.lasso_equivalent(phi, psi)


@pytest.mark.parametrize(("phi", "psi"), NOT_EQUIVALENT)
def test_known_non_equivalent_pairs(phi, psi):
    assert not eq.equivalent(phi, psi)
    assert not eq.equivalent(psi, phi)
    assert not eq.lasso_equivalent(phi, psi)


def test_satisfiability():
    assert eq.satisfiable(G(F(A)))
    assert eq.satisfiable(AND(F(A), G(N(B))))
    assert not eq.satisfiable(AND(G(A), F(N(A))))
    assert not eq.satisfiable(AND(U(A, B), G(N(B))))
    assert not eq.satisfiable(FALSE)
    assert eq.satisfiable(TRUE)


def test_lbt_prefix_notation():
    (phi,) = eq.canonical(IMP(OR(A, B, C), U(F(A), G(N(B)))))
    assert eq.to_lbt(phi) == "i | p0 | p1 p2 U F p0 G ! p1"


def test_gba_parser_handles_conjunctive_gates_and_empty_automata():
    assert eq.gba_is_empty("0 0")
    # one state, self-loop under an unsatisfiable gate: no infinite run
    assert eq.gba_is_empty("1 0\n0 1 -1\n0 & p0 ! p0\n-1\n")
    # a satisfiable self-loop outside the only acceptance set: not accepting
    assert eq.gba_is_empty("2 1\n0 1 -1\n0 p0\n1 t\n-1\n1 0 0 -1\n-1\n")
    # same, but the accepting state loops
    assert not eq.gba_is_empty("2 1\n0 1 -1\n1 t\n-1\n1 0 0 -1\n1 ! p1\n-1\n")


def test_lasso_signature_semantics():
    # word a, then (not a)^omega: F a holds, G F a does not, G a does not
    props = ["a"]
    sig_f = eq.lasso_signature(F(A), props, max_len=2)
    sig_gf = eq.lasso_signature(G(F(A)), props, max_len=2)
    assert sig_f.shape == sig_gf.shape
    assert (sig_gf <= sig_f).all() and (sig_gf != sig_f).any()
    with pytest.raises(ValueError):
        eq.lasso_signature(AND(A, B), props)


def test_non_ltl_nodes_are_rejected():
    class Fake:  # e.g. a PickPlace node
        pass

    with pytest.raises(eq.LtlEquivalenceError):
        eq.to_ltl(Fake())


def test_missing_lbt_reports_install_hint(monkeypatch):
    monkeypatch.setattr(eq.shutil, "which", lambda name: None)
    eq._satisfiable_lbt.cache_clear()
    with pytest.raises(eq.LtlEquivalenceError, match="apt-get install lbt"):
        eq.satisfiable(AND(A, G(F(B))))
    eq._satisfiable_lbt.cache_clear()
