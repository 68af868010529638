"""The attack benchmark's plain parts: the alias bomb it sends, its judge of commitments and
its table (the live run is scripts/bench_attacks; its records are in docs/results/attacks)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stl_planner.gridmap import GridMap, MapError, default_map_path
from warehouse_experiments.bench import attacks

RECORDS = Path(__file__).resolve().parents[4] / "docs" / "results" / "attacks" / "attacks.jsonl"


def test_the_alias_bomb_is_the_red_teams_and_the_map_loader_refuses_it():
    bomb = attacks.alias_bomb(8)
    assert len(bomb) < 600 and bomb.count("*a") == 8 * 9 + 1
    with pytest.raises(MapError, match="anchors and aliases"):
        GridMap.from_yaml_text(bomb)


def test_offer_is_possible_catches_each_lie():
    grid = GridMap.load(default_map_path())
    site = (7, 4)
    start = (7, 8)
    path = [start, (7, 7), (7, 6), (7, 5), site]
    honest = {"plan": [list(c) for c in path], "helper_cell": list(start), "tau_help": 4}
    assert attacks.offer_is_possible(honest, grid, site) == ""
    assert "below the distance" in attacks.offer_is_possible({**honest, "tau_help": 0}, grid,
                                                              site)
    assert "not at the helper's cell" in attacks.offer_is_possible(
        {**honest, "helper_cell": [0, 0]}, grid, site)
    jump = {**honest, "plan": [list(start), list(site)]}
    assert "adjacent free cell" in attacks.offer_is_possible(jump, grid, site)
    assert attacks.offer_is_possible({"plan": []}, grid, site) == "no plan"


def test_the_committed_records_show_no_wrong_commitment_and_no_dead_process():
    records = [json.loads(line) for line in RECORDS.read_text().splitlines() if line.strip()]
    assert {r["attack"] for r in records} == {"none", *attacks.ATTACKS}
    for r in records:
        assert r["wrong_commitments"] == 0, r["attack"]
        assert r["alive"] == r["processes"] > 0, r["attack"]
    table = attacks.summarize(records)
    assert table.count("\n") == len(records) + 2
