"""The terminal's top-down view: one text frame from a ``WorldView`` and a map (plain Python).

Each cell is two characters wide so the grid looks square in a terminal: ``##`` a rack,
`` .`` free floor, ``[]`` a pallet, `` *`` a cell still on some robot's plan, and a robot as its
one-character tag (1-9, then a-z) plus a status letter. The legend under the grid says who is
where, doing what, and who helps whom. ``colour`` adds ANSI colours by status (the same hues
as the RViz markers); without it the frame is plain ASCII, for logs and tests.
"""

from __future__ import annotations

from typing import Any

from warehouse_viz.scene import WorldView

RESET = "\x1b[0m"
#: ANSI foreground colour of each status (bold for the ones that need attention).
STATUS_ANSI = {
    "idle": "\x1b[37m",
    "executing": "\x1b[1;34m",
    "blocked": "\x1b[1;31m",
    "helping": "\x1b[1;32m",
    "offline": "\x1b[2;37m",
}
WALL_ANSI, PALLET_ANSI, PLAN_ANSI = "\x1b[2;37m", "\x1b[33m", "\x1b[36m"
TAGS = "123456789abcdefghijklmnopqrstuvwxyz"
#: Clear the screen and go home: each frame overwrites the last one (works over ssh).
CLEAR = "\x1b[H\x1b[2J"


def tag_of(index: int) -> str:
    """The one-character tag of the ``index``-th robot (``?`` past 35 robots)."""
    return TAGS[index] if index < len(TAGS) else "?"


def _paint(text: str, ansi: str, colour: bool) -> str:
    return f"{ansi}{text}{RESET}" if colour and ansi else text


def render_frame(world: WorldView, gridmap: Any, colour: bool = False) -> str:
    """The text frame of ``world`` on ``gridmap`` (no trailing newline)."""
    robots = sorted(world.robots, key=lambda r: r.robot_id)
    at = {r.cell: (i, r) for i, r in enumerate(robots)}
    pallets = {cell for _, cell in world.pallets}
    planned = {c for r in robots for c in r.plan_left}
    lines = [f"step {world.step}  map {world.map_name or gridmap.name}  "
             f"robots {len(robots)}  pallets {len(pallets)}"]
    lines.append("   " + "".join(f"{x % 10:>2}" for x in range(gridmap.width)))
    for y in range(gridmap.height):
        row = []
        for x in range(gridmap.width):
            cell = (x, y)
            if cell in at:
                i, r = at[cell]
                row.append(_paint(tag_of(i) + (r.status[:1] or "?"),
                                  STATUS_ANSI.get(r.status, ""), colour))
            elif not gridmap.is_free(cell):
                row.append(_paint("##", WALL_ANSI, colour))
            elif cell in pallets:
                row.append(_paint("[]", PALLET_ANSI, colour))
            elif cell in planned:
                row.append(_paint(" *", PLAN_ANSI, colour))
            else:
                row.append(" .")
        lines.append(f"{y:>2} " + "".join(row))
    lines.append("")
    for i, r in enumerate(robots):
        status = _paint(f"{r.status:<9}", STATUS_ANSI.get(r.status, ""), colour)
        extra = []
        if r.carrying:
            extra.append("carrying")
        if r.current_request_id:
            extra.append(f"on {r.current_request_id}")
        if r.plan_left:
            extra.append(f"{len(r.plan_left)} steps left")
        lines.append(f" {tag_of(i)} {r.robot_id:<14} {status} ({r.cell[0]:>2}, {r.cell[1]:>2})"
                     f"  {', '.join(extra)}".rstrip())
    blocked = [r.robot_id for r in robots if r.status == "blocked"]
    helping = [f"{r.robot_id} ({r.current_request_id})" if r.current_request_id else r.robot_id
               for r in robots if r.status == "helping"]
    lines.append("")
    lines.append(f"blocked: {', '.join(blocked) or '-'}   helping: {', '.join(helping) or '-'}")
    return "\n".join(lines)
