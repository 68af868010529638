"""The cleaned navi dataset: conversion, repairs of malformed rows, lifting and sampling."""

from __future__ import annotations

import json
import re

import pytest

from help_agent.nl2tl import lift, rename_props
from warehouse_experiments.exp1 import dataset as ds


@pytest.fixture(scope="module")
def items():
    return ds.load_navi()


def test_dataset_counts_and_dedup(items):
    # 7500 rows, 395 exact duplicates -> 7105 distinct sentences, each with one formula
    assert len(items) == 7105
    assert len({i.sentence for i in items}) == 7105
    assert len({i.ltl for i in items}) == 6440


def test_every_formula_uses_grammar_identifiers(items):
    ident = re.compile(r"[a-z_][a-z0-9_]*")
    for item in items:
        assert 1 <= len(item.props) <= 2
        assert all(ident.fullmatch(p) for p in item.props)
        assert re.fullmatch(r"[a-z0-9_ ()&|~FGU\->]+", item.ltl), item.ltl


def test_conversion_of_a_known_row(items):
    first = items[0]
    assert first.sentence == "when possible acquire pear and repeatedly go to waste basket"
    assert first.ltl == "F(acquire_pear) & G(F(go_to_waste_basket))"
    assert first.props == ("acquire_pear", "go_to_waste_basket")
    assert ds.lifted_pair(first) == (
        "when possible prop_1 and repeatedly prop_2",
        "F(prop_1) & G(F(prop_2))",
    )


def test_malformed_rows_are_repaired(items):
    raw_rows = [
        json.loads(line)
        for line in (ds.default_data_dir() / "navi" / ds.NAVI_FILE).read_text().splitlines()
    ]
    malformed = {i for i, r in enumerate(raw_rows) if "prop_3" in r["propositions"]}
    assert len(malformed) == 26
    by_row = {item.row: item for item in items}
    repaired = [by_row[r] for r in malformed if r in by_row]
    assert repaired
    for item in repaired:
        assert "go_to_pear_bin" in item.props or any("pear_bin" in p for p in item.props)
        assert len(item.props) == 2
        sentence, formula = ds.lifted_pair(item)
        assert "prop_3" not in formula and "pear bin" not in sentence


def test_negation_and_verb_only_propositions(items):
    negated = next(i for i in items if i.sentence.startswith("do not let go pear or"))
    assert negated.ltl.startswith("~(let_go_pear) | F(")
    assert ds.identifier(["walk_v"]) == "walk"
    assert ds.identifier(["go_to_v", "house's_vicinity_n"]) == "go_to_houses_vicinity"
    with pytest.raises(ds.DatasetError):
        ds.identifier(["123_v"])


def test_all_items_lift_consistently(items):
    for item in items:
        sentence, formula = ds.lifted_pair(item)
        assert set(re.findall(r"prop_\d+", formula)) <= set(re.findall(r"prop_\d+", sentence))
        _, placeholders = lift(item.sentence, item.phrases)
        assert rename_props(formula, placeholders) == item.ltl


def test_lift_numbers_by_occurrence_and_prefers_longest_phrase():
    sentence, mapping = lift(
        "go to pear bin until go to pear, then go to pear bin",
        [("go to pear", "go_to_pear"), ("go to pear bin", "go_to_pear_bin")],
    )
    assert sentence == "prop_1 until prop_2, then prop_1"
    assert mapping == {"prop_1": "go_to_pear_bin", "prop_2": "go_to_pear"}
    assert rename_props("prop_1 U prop_10", {"prop_1": "x", "prop_10": "y"}) == "x U y"


def test_sampling_keeps_shots_out_of_evaluated_items(items):
    split = ds.sample_split(items, 50, 20, seed=3)
    assert len(split.evaluated) == 50 and len(split.shots) == 20
    evaluated = {i.sentence for i in split.evaluated}
    assert not evaluated & {i.sentence for i in split.shots}
    assert not evaluated & {i.sentence for i in split.pool}
    assert len(split.pool) == len(items) - 50
    again = ds.sample_split(items, 50, 20, seed=3)
    assert [i.row for i in again.evaluated] == [i.row for i in split.evaluated]
    other = ds.sample_split(items, 50, 20, seed=4)
    assert [i.row for i in other.evaluated] != [i.row for i in split.evaluated]
    with pytest.raises(ValueError):
        ds.sample_split(items, len(items), 1, seed=0)


def test_missing_file_is_a_readable_error(tmp_path):
    with pytest.raises(ds.DatasetError, match="not found"):
        ds.load_navi(tmp_path / "nope.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"id": 1, "sentence": ["x"]}\n')
    with pytest.raises(ds.DatasetError, match="row 0"):
        ds.load_navi(bad)
