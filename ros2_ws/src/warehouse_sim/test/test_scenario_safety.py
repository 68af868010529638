"""Scenario YAML from outside (``scenario_yaml``, signed LOAD_SCENARIO) goes through the one
bounded loader of stl_planner.gridmap: an alias bomb is refused before it expands."""

from __future__ import annotations

import pytest

from warehouse_sim.scenario import Scenario, ScenarioError


def _bomb(levels: int) -> str:
    lines = ['a0: &a0 ["lol"]']
    lines += [f"a{n}: &a{n} [{', '.join([f'*a{n - 1}'] * 9)}]" for n in range(1, levels + 1)]
    return "\n".join([*lines, f"name: *a{levels}"]) + "\n"


@pytest.mark.parametrize("levels", [1, 8, 20])
def test_alias_bomb_scenario_is_refused_with_the_reason(levels: int) -> None:
    with pytest.raises(ScenarioError, match="anchors and aliases are not allowed"):
        Scenario.from_yaml_text(_bomb(levels), source="scenario_yaml")


def test_oversized_scenario_text_is_refused_before_parsing() -> None:
    with pytest.raises(ScenarioError, match="characters; the limit is"):
        Scenario.from_yaml_text("robots: []\n" + "#" * 300_000, source="scenario_yaml")


def test_plain_scenario_still_loads() -> None:
    scenario = Scenario.from_yaml_text("robots: []\n", source="scenario_yaml")
    assert scenario is not None
