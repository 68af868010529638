"""Grid maps: the one map format of the project (YAML with ASCII rows and named regions).

Cells are ``(x, y)``: x = column from the left, y = row from the top (the first grid line is
y = 0). ``.`` is free, ``#`` a static obstacle. A robot moves one cell N/S/E/W per step or stays.

Map texts come from files and from the wire (PlanPath ``map_yaml``), so parsing is bounded
before anything is built (issue #27: a 472-character YAML alias bomb expanded to a billion
strings in the planner node): the text size is checked first, the YAML loader refuses anchors
and aliases and bounds the node count and nesting depth, ``name`` must be a short string and
the grid's dimensions are bounded. Error messages name the problem and never quote large
content. ``parse_cached`` parses one text once (a small LRU keyed by the text's sha256).
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict, deque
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

#: Bounds of one map text (a file or a PlanPath ``map_yaml``), checked while parsing.
MAX_MAP_CHARS = 200_000
MAX_YAML_NODES = 20_000       # scalars + lists + mappings (the shipped map has ~300)
MAX_YAML_DEPTH = 8            # map / regions / region / cell is 4 deep
MAX_NAME_CHARS = 64
MAX_SIDE = 1_000              # cells per row and rows per grid
MAX_CELLS = 100_000
MAP_CACHE_SIZE = 8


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


def _short(value: Any, limit: int = 40) -> str:
    """``repr(value)`` clipped: error messages never quote large (hostile) content."""
    if isinstance(value, (list, tuple, dict, set, frozenset)) and len(value) > 8:
        return f"<{type(value).__name__} of {len(value)} items>"
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _as_cell(value: Any, what: str) -> Cell:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        raise MapError(f"{what}: a cell must be a pair of integers [x, y], got {_short(value)}")
    return (value[0], value[1])


class _MapLoader(yaml.SafeLoader):
    """SafeLoader that refuses anchors and aliases and bounds node count and depth.

    Why: aliases are what makes an exponential "billion laughs" document from a few hundred
    characters; no map needs them. The checks run while the document is composed, before any
    Python object is built, so a hostile text costs at most ``MAX_YAML_NODES`` nodes."""

    def __init__(self, text: str, what: str = "map") -> None:
        super().__init__(text)
        self.what = what
        self.nodes = 0
        self.depth = 0

    def compose_node(self, parent, index):  # noqa: ANN001, ANN201 - PyYAML's signature
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise MapError(f"{self.what} YAML uses an alias (*{_short(event.anchor, 20)}) at line "
                           f"{event.start_mark.line + 1}: anchors and aliases are not allowed "
                           f"in {self.what}s")
        if getattr(event, "anchor", None) is not None:
            raise MapError(f"{self.what} YAML defines an anchor (&{_short(event.anchor, 20)}) at "
                           f"line {event.start_mark.line + 1}: anchors and aliases are not allowed "
                           f"in {self.what}s")
        self.nodes += 1
        if self.nodes > MAX_YAML_NODES:
            raise MapError(f"{self.what} YAML has more than {MAX_YAML_NODES} nodes")
        self.depth += 1
        try:
            if self.depth > MAX_YAML_DEPTH:
                raise MapError(f"{self.what} YAML is nested deeper than {MAX_YAML_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def load_map_yaml(text: Any, max_chars: int = MAX_MAP_CHARS, what: str = "map") -> Any:
    """The plain data of a map YAML text, parsed within the bounds above (MapError if not).

    Also the loader of other YAML that arrives from outside (scenarios): ``what`` names it."""
    if not isinstance(text, str):
        raise MapError(f"{what} text must be a string, got {type(text).__name__}")
    if len(text) > max_chars:
        raise MapError(f"{what} text has {len(text)} characters; the limit is {max_chars}")
    loader = _MapLoader(text, what)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or type(err).__name__
        raise MapError(f"{what} is not valid YAML: {str(problem)[:80]}{where}") from None
    except RecursionError:
        raise MapError(f"{what} YAML is nested too deeply") from None
    finally:
        loader.dispose()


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
        if len(self.rows) > MAX_SIDE:
            raise MapError(f"grid has {len(self.rows)} rows; the limit is {MAX_SIDE}")
        for y, row in enumerate(self.rows):
            if not isinstance(row, str):
                raise MapError(f"grid row {y} is not a string: {_short(row)}")
            if len(row) > MAX_SIDE:
                raise MapError(f"grid row {y} has {len(row)} cells; the limit is {MAX_SIDE}")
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
        if len(self.rows) * width > MAX_CELLS:
            raise MapError(f"grid of {width}x{len(self.rows)} cells exceeds the limit of "
                           f"{MAX_CELLS} cells")
        if not isinstance(name, str) or len(name) > MAX_NAME_CHARS:
            raise MapError(f"map 'name' must be a string of at most {MAX_NAME_CHARS} "
                           f"characters, got {_short(name)}")
        self.name = name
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
        if (not isinstance(rname, str) or len(rname) > MAX_NAME_CHARS
                or not is_identifier(rname)):
            raise MapError(
                f"region name {_short(rname)} is not a valid identifier ([a-z_][a-z0-9_]*, "
                f"at most {MAX_NAME_CHARS} characters, not a reserved word)"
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
    def from_yaml_text(cls, text: str, max_chars: int = MAX_MAP_CHARS) -> GridMap:
        """Parse the map YAML format (``name``, ``grid`` rows, optional ``regions``), bounded
        as the module docstring says (see ``parse_cached`` for repeated texts)."""
        data = load_map_yaml(text, max_chars)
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
        name = data.get("name", "map")
        if isinstance(name, (int, float)) and not isinstance(name, bool):
            name = str(name)             # "name: 7" is a fine name
        return cls(grid, regions, name=name)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> GridMap:
        try:
            size = Path(path).stat().st_size
            if size > 4 * MAX_MAP_CHARS:      # utf-8: at most 4 bytes per character
                raise MapError(f"cannot read map file {str(path)!r}: {size} bytes; the limit "
                               f"is {MAX_MAP_CHARS} characters")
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


class _ParseCache:
    """sha256 of a map text -> its GridMap or its MapError message (LRU, ``size`` entries).

    Why a hash: a request's text must not be kept alive by the cache (an ``lru_cache`` keyed by
    the text kept every hostile map in memory); a hash also makes the lookup cheap."""

    def __init__(self, size: int = MAP_CACHE_SIZE) -> None:
        self.size = size
        self._items: OrderedDict[str, GridMap | str] = OrderedDict()
        self._lock = threading.Lock()
        self.parses = 0           # texts actually parsed (diagnostics, tests)

    def get(self, text: str) -> GridMap:
        if not isinstance(text, str):
            raise MapError(f"map text must be a string, got {type(text).__name__}")
        if len(text) > MAX_MAP_CHARS:     # refused before hashing a huge text
            raise MapError(f"map text has {len(text)} characters; the limit is {MAX_MAP_CHARS}")
        key = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
        if hit is None:
            try:
                hit = GridMap.from_yaml_text(text)
            except MapError as err:
                hit = str(err)
            with self._lock:
                self.parses += 1
                self._items[key] = hit
                self._items.move_to_end(key)
                while len(self._items) > self.size:
                    self._items.popitem(last=False)
        if isinstance(hit, str):
            raise MapError(hit)
        return hit

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


_CACHE = _ParseCache()


def parse_cached(text: str) -> GridMap:
    """``GridMap.from_yaml_text(text)``, parsed once per distinct text (requests usually share
    one map). The GridMap is shared: treat it as immutable (it is, but for distance caches)."""
    return _CACHE.get(text)
