"""Grid maps: the one map format of the project (YAML with ASCII rows and named regions).

Cells are ``(x, y)``: x = column from the left, y = row from the top (the first grid line is
y = 0). ``.`` is free, ``#`` a static obstacle. A robot moves one cell N/S/E/W per step or stays.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from .formula import At, Atom
from .grammar import is_identifier
from .parser import UnknownRegionError

Cell = tuple[int, int]
FREE, OBSTACLE = ".", "#"
MOVES: tuple[Cell, ...] = ((1, 0), (-1, 0), (0, 1), (0, -1))
DEFAULT_MAP_NAME = "warehouse_15x10.yaml"
PACKAGE = "stl_planner"


class MapError(ValueError):
    """A map file or region definition is invalid."""


def default_map_path() -> Path:
    """The shipped ``maps/warehouse_15x10.yaml`` (colcon install share dir, else source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        candidate = Path(get_package_share_directory(PACKAGE)) / "maps" / DEFAULT_MAP_NAME
        if candidate.is_file():
            return candidate
    except Exception:  # noqa: BLE001 - ament index missing or package not installed
        pass
    here = Path(__file__).resolve().parent
    for base in (here.parent, here.parent.parent):  # source tree, or site-packages neighbour
        candidate = base / "maps" / DEFAULT_MAP_NAME
        if candidate.is_file():
            return candidate
    env_root = os.environ.get("WAREHOUSE_HELP_ROOT")
    if env_root:
        candidate = Path(env_root) / "ros2_ws" / "src" / PACKAGE / "maps" / DEFAULT_MAP_NAME
        if candidate.is_file():
            return candidate
    raise MapError(f"cannot find the default map {DEFAULT_MAP_NAME}")


def _as_cell(value: Any, what: str) -> Cell:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        raise MapError(f"{what}: a cell must be a pair of integers [x, y], got {value!r}")
    return (value[0], value[1])


class GridMap:
    """An immutable occupancy grid with named regions and cached BFS distances."""

    __slots__ = ("name", "width", "height", "rows", "regions", "_free", "_dist_cache")

    def __init__(
        self,
        rows: Iterable[str],
        regions: Mapping[str, Iterable[Iterable[int]]] | None = None,
        name: str = "map",
    ):
        self.rows: tuple[str, ...] = tuple(rows)
        if not self.rows:
            raise MapError("grid has no rows")
        for y, row in enumerate(self.rows):
            if not isinstance(row, str):
                raise MapError(f"grid row {y} is not a string: {row!r}")
            bad = sorted({ch for ch in row if ch not in (FREE, OBSTACLE)})
            if bad:
                col = min(row.index(ch) for ch in bad)
                raise MapError(
                    f"grid row {y} column {col}: invalid character {row[col]!r} "
                    f"(use '{FREE}' for free and '{OBSTACLE}' for obstacle)"
                )
        width = len(self.rows[0])
        if width == 0:
            raise MapError("grid rows are empty")
        for y, row in enumerate(self.rows):
            if len(row) != width:
                raise MapError(
                    f"grid rows must all have the same length: row 0 has {width} cells, "
                    f"row {y} has {len(row)}"
                )
        self.name = str(name)
        self.width = width
        self.height = len(self.rows)
        self._free = frozenset(
            (x, y) for y, row in enumerate(self.rows) for x, ch in enumerate(row) if ch == FREE
        )
        self._dist_cache: dict[Cell, dict[Cell, int]] = {}
        checked: dict[str, frozenset[Cell]] = {}
        for rname, cells in (regions or {}).items():
            checked[rname] = self._check_region(rname, cells)
        self.regions: dict[str, frozenset[Cell]] = checked

    def _check_region(self, rname: Any, cells: Any) -> frozenset[Cell]:
        if not isinstance(rname, str) or not is_identifier(rname):
            raise MapError(
                f"region name {rname!r} is not a valid identifier ([a-z_][a-z0-9_]*, not a "
                "reserved word)"
            )
        if isinstance(cells, (list, tuple)) and len(cells) == 2 and all(
            isinstance(v, int) and not isinstance(v, bool) for v in cells
        ):
            cells = [cells]  # a single [x, y]
        if not isinstance(cells, (list, tuple, set, frozenset)) or not cells:
            raise MapError(f"region {rname!r} must be a non-empty list of [x, y] cells")
        out = set()
        for value in cells:
            cell = _as_cell(value, f"region {rname!r}")
            if not self.in_bounds(cell):
                raise MapError(
                    f"region {rname!r}: cell {list(cell)} is outside the "
                    f"{self.width}x{self.height} grid"
                )
            if cell not in self._free:
                raise MapError(f"region {rname!r}: cell {list(cell)} is an obstacle")
            out.add(cell)
        return frozenset(out)

    # -- construction ------------------------------------------------------------------------

    @classmethod
    def from_yaml_text(cls, text: str) -> GridMap:
        """Parse the map YAML format (``name``, ``grid`` rows, optional ``regions``)."""
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise MapError(f"map is not valid YAML: {err}") from None
        if not isinstance(data, dict):
            raise MapError("map YAML must be a mapping with a 'grid' key")
        grid = data.get("grid")
        if isinstance(grid, str):               # block string: grid: |
            grid = [line.strip() for line in grid.splitlines() if line.strip()]
        if not isinstance(grid, list) or not grid:
            raise MapError("map YAML needs 'grid': a non-empty list of row strings like "
                           "[\"..#..\", ...] or a block string (grid: |) with one row per line")
        regions = data.get("regions") or {}
        if not isinstance(regions, dict):
            raise MapError("map 'regions' must be a mapping name -> list of [x, y]")
        return cls(grid, regions, name=str(data.get("name", "map")))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> GridMap:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as err:
            raise MapError(f"cannot read map file {str(path)!r}: {err.strerror or err}") from None
        try:
            return cls.from_yaml_text(text)
        except MapError as err:
            raise MapError(f"{path}: {err}") from None

    def to_yaml_text(self) -> str:
        data = {
            "name": self.name,
            "grid": list(self.rows),
            "regions": {n: sorted([list(c) for c in cells]) for n, cells in self.regions.items()},
        }
        return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)

    def with_regions(self, extra: Mapping[str, Iterable[Iterable[int]]]) -> GridMap:
        """A copy with ``extra`` regions added (a name already defined is replaced)."""
        merged: dict[str, Any] = {n: sorted(c) for n, c in self.regions.items()}
        merged.update({n: list(c) for n, c in extra.items()})
        clone = GridMap(self.rows, merged, name=self.name)
        clone._dist_cache = self._dist_cache  # same grid, same distances
        return clone

    # -- queries -----------------------------------------------------------------------------

    def in_bounds(self, cell: Cell) -> bool:
        x, y = cell
        return 0 <= x < self.width and 0 <= y < self.height

    def is_free(self, cell: Cell) -> bool:
        return tuple(cell) in self._free

    def free_cells(self) -> list[Cell]:
        """Free cells in row-major order (y, then x)."""
        return sorted(self._free, key=lambda c: (c[1], c[0]))

    def neighbors(self, cell: Cell) -> list[Cell]:
        """Free 4-neighbours of ``cell`` (staying is always allowed in addition)."""
        x, y = cell
        return [(x + dx, y + dy) for dx, dy in MOVES if (x + dx, y + dy) in self._free]

    def distances_from(self, cell: Cell, blocked: Iterable[Cell] = ()) -> dict[Cell, int]:
        """BFS step distance from ``cell`` to every reachable free cell, never entering
        ``blocked`` (the one BFS of the project; cached when nothing is blocked)."""
        cell = tuple(cell)
        stop = {tuple(b) for b in blocked} - {cell}
        if not stop:
            cached = self._dist_cache.get(cell)
            if cached is not None:
                return cached
        dist = {cell: 0} if cell in self._free else {}
        queue = deque(dist)
        free = self._free
        while queue:
            cur = queue.popleft()
            d = dist[cur] + 1
            x, y = cur
            for dx, dy in MOVES:
                nxt = (x + dx, y + dy)
                if nxt in free and nxt not in dist and nxt not in stop:
                    dist[nxt] = d
                    queue.append(nxt)
        if not stop:
            self._dist_cache[cell] = dist
        return dist

    def distance(self, a: Cell, b: Cell) -> int | None:
        """Shortest number of steps from ``a`` to ``b``; None if unreachable or not free."""
        return self.distances_from(a).get(tuple(b))

    def region_cells(self, region: str | Atom | At) -> frozenset[Cell]:
        """Cells of a region name, an :class:`Atom` or an ``at(x,y)`` atom."""
        if isinstance(region, At):
            return frozenset({(region.x, region.y)})
        name = region.name if isinstance(region, Atom) else region
        try:
            return self.regions[name]
        except KeyError:
            raise UnknownRegionError(name, self.regions) from None

    def __repr__(self) -> str:
        return f"GridMap({self.name!r}, {self.width}x{self.height}, regions={sorted(self.regions)})"
