"""Hostile map texts (issue #27): an alias bomb and its relatives are refused while parsing,
with a reason that names the problem and quotes nothing large; parsed maps are cached by hash."""

from __future__ import annotations

import re

import pytest

from stl_planner import gridmap
from stl_planner.gridmap import GridMap, MapError, default_map_path, parse_cached
from stl_planner.solver_pool import check_request, grid_from_text, request_from_values


def alias_bomb(levels: int = 8, fanout: int = 9) -> str:
    """The red team's map: ``a0: &a0 ["lol"]``, then each level a list of ``fanout`` aliases
    of the one before, ``name`` the last one (fanout ** levels strings once expanded)."""
    lines = ['a0: &a0 ["lol"]']
    for n in range(1, levels + 1):
        lines.append(f"a{n}: &a{n} [" + ",".join([f"*a{n - 1}"] * fanout) + "]")
    lines += [f"name: *a{levels}", 'grid: ["..."]']
    return "\n".join(lines)


@pytest.mark.parametrize("levels", [8, 12, 20])
def test_alias_bombs_are_refused_before_they_expand(levels):
    text = alias_bomb(levels)
    assert len(text) < 2000
    with pytest.raises(MapError) as info:
        GridMap.from_yaml_text(text)
    message = str(info.value)
    assert "anchors and aliases are not allowed" in message
    assert len(message) < 200 and "lol" not in message
    # the planner's request check refuses it with the same reason, without a solve
    reason = check_request(request_from_values(map_yaml=text, spec="F(x)", horizon=10))
    assert reason.startswith("map_yaml: map YAML defines an anchor"), reason


@pytest.mark.parametrize("text, reason", [
    ('name: &n "x"\ngrid: ["..."]', "defines an anchor"),
    ('grid: &g ["..."]\nregions: {r: [[0, 0]]}', "defines an anchor"),
    ('base: &b {r: [[0, 0]]}\ngrid: ["..."]\nregions: *b', "defines an anchor"),
    ('grid: ["..."]\nregions: {<<: *nowhere}', "uses an alias"),
    ('grid: [' + "[" * 60 + "]" * 60 + "]", "nested deeper than"),
    ('grid: ["..."]\nx: [' + ",".join(["1"] * 30_000) + "]", "more than 20000 nodes"),
    ('name: [1, 2]\ngrid: ["..."]', "'name' must be a string"),
    ('name: {a: 1}\ngrid: ["..."]', "'name' must be a string"),
    ("name: " + "x" * 5000 + '\ngrid: ["..."]', "'name' must be a string of at most 64"),
    ('grid: ["' + "." * 5000 + '"]', "row 0 has 5000 cells; the limit is 1000"),
    ("grid: [" + ",".join(['"."'] * 1500) + "]", "grid has 1500 rows; the limit is 1000"),
    ("grid: [" + ",".join(['"' + "." * 400 + '"'] * 400) + "]",
     "grid of 400x400 cells exceeds the limit of 100000 cells"),
    ("grid: [" + "x" * 100 + ']\n"', "not valid YAML"),
    ('grid: ["..."]\nregions: {r: [' + ",".join(["[0, 0]"] * 9) + ", [0, [1, 2]]]}",
     "a cell must be a pair of integers"),
])
def test_hostile_maps_are_refused_with_a_short_clear_reason(text, reason):
    with pytest.raises(MapError) as info:
        GridMap.from_yaml_text(text)
    message = str(info.value)
    assert reason in message, message
    assert len(message) < 250, message          # names the problem, quotes nothing large


def test_size_is_checked_before_parsing():
    text = 'grid: ["..."]\n#' + "x" * gridmap.MAX_MAP_CHARS
    with pytest.raises(MapError, match=r"characters; the limit is 200000"):
        GridMap.from_yaml_text(text)
    with pytest.raises(MapError, match=r"characters; the limit is 200000"):
        parse_cached(text)
    with pytest.raises(MapError, match="must be a string"):
        GridMap.from_yaml_text(b"grid: ['...']")  # type: ignore[arg-type]


def test_the_map_file_loader_uses_the_same_rules(tmp_path):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(alias_bomb())
    with pytest.raises(MapError, match="anchors and aliases are not allowed"):
        GridMap.load(bomb)
    huge = tmp_path / "huge.yaml"
    huge.write_text("#" * (4 * gridmap.MAX_MAP_CHARS + 1))
    with pytest.raises(MapError, match="bytes; the limit"):
        GridMap.load(huge)


def test_genuine_maps_still_parse():
    grid = GridMap.load(default_map_path())
    assert GridMap.from_yaml_text(grid.to_yaml_text()).regions == grid.regions
    assert GridMap.from_yaml_text("name: 7\ngrid: |\n  ..\n  .#\n").name == "7"
    assert GridMap.from_yaml_text("grid: ['..']").name == "map"


def test_parse_cache_parses_a_text_once_and_keeps_only_hashes():
    cache = gridmap._ParseCache(size=3)             # noqa: SLF001 - the module's cache type
    texts = [f"name: m{i}\ngrid: ['...']" for i in range(5)]
    first = cache.get(texts[0])
    assert cache.get(texts[0]) is first and cache.parses == 1
    for text in texts[1:]:
        cache.get(text)
    assert cache.parses == 5
    keys = list(cache._items)                      # noqa: SLF001
    assert len(keys) == 3 and all(re.fullmatch(r"[0-9a-f]{64}", k) for k in keys)
    assert cache.get(texts[0]) is not first and cache.parses == 6   # evicted, parsed again
    # a refused text is remembered as its reason: a repeated bomb is not parsed again
    for _ in range(3):
        with pytest.raises(MapError, match="anchors and aliases"):
            cache.get(alias_bomb())
    assert cache.parses == 7


def test_the_pool_parses_through_the_hash_cache():
    text = GridMap.load(default_map_path()).to_yaml_text()
    assert grid_from_text(text) is parse_cached(text) is grid_from_text(text)
