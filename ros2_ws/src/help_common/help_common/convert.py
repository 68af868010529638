"""Conversions between help_msgs messages and the plain types the cores work with."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from help_common.types import Cell, Offer
from help_msgs.msg import GridCell, HelpOffer, Region


def cell_to_msg(cell: Sequence[int]) -> GridCell:
    """``(x, y)`` -> ``GridCell``."""
    return GridCell(x=int(cell[0]), y=int(cell[1]))


def cell_from_msg(msg: GridCell) -> Cell:
    """``GridCell`` -> ``(x, y)``."""
    return (int(msg.x), int(msg.y))


def cells_to_msgs(cells: Iterable[Sequence[int]]) -> list[GridCell]:
    return [cell_to_msg(c) for c in cells]


def cells_from_msgs(msgs: Iterable[GridCell]) -> list[Cell]:
    return [cell_from_msg(m) for m in msgs]


def regions_to_msgs(regions: Mapping[str, Iterable[Sequence[int]]]) -> list[Region]:
    """``{name: [(x, y), ...]}`` -> ``[Region]`` (sorted by name, so messages are stable)."""
    return [Region(name=name, cells=cells_to_msgs(cells))
            for name, cells in sorted(regions.items())]


def regions_from_msgs(msgs: Iterable[Region]) -> dict[str, list[Cell]]:
    """``[Region]`` -> ``{name: [(x, y), ...]}``."""
    return {r.name: cells_from_msgs(r.cells) for r in msgs}


def offer_from_msg(msg: HelpOffer, *, arrival: int = 0, received_at: float = 0.0,
                   keep_payload: bool = True) -> Offer:
    """A received ``HelpOffer`` as the selection rules see it."""
    return Offer(helper_id=msg.helper_id, can_help=bool(msg.can_help),
                 tau_help=int(msg.tau_help), tau_new=int(msg.tau_new),
                 helper_cell=cell_from_msg(msg.helper_cell),
                 distance_to_conflict=int(msg.distance_to_conflict),
                 request_id=msg.request_id, arrival=arrival, received_at=received_at,
                 decline_reason=msg.decline_reason, attempt=int(msg.attempt),
                 solve_seconds=float(msg.solve_seconds),
                 plan=tuple(cells_from_msgs(msg.plan)),
                 payload=msg if keep_payload else None)


def offer_record(msg: HelpOffer, arrival: int) -> dict:
    """A ``HelpOffer`` as a JSON-able record (trial files, bags, observers)."""
    return {
        "helper": msg.helper_id, "can_help": bool(msg.can_help), "arrival": arrival,
        "attempt": int(msg.attempt),
        "helper_cell": list(cell_from_msg(msg.helper_cell)),
        "distance_to_conflict": int(msg.distance_to_conflict),
        "tau_help": int(msg.tau_help), "tau_new": int(msg.tau_new),
        "orig_makespan": int(msg.orig_makespan), "new_makespan": int(msg.new_makespan),
        "solve_seconds": round(float(msg.solve_seconds), 4), "plan_status": int(msg.plan_status),
        "help_stl": msg.help_stl, "stl_source": msg.stl_source,
        "help_regions": {k: [list(c) for c in v]
                         for k, v in regions_from_msgs(msg.help_regions).items()},
        "decline_reason": msg.decline_reason, "offer_text": msg.offer_text,
        "plan": [list(c) for c in cells_from_msgs(msg.plan)],
    }


def offer_from_record(record: Mapping) -> Offer:
    """A recorded offer (``offer_record``) as the selection rules see it."""
    return Offer(helper_id=record["helper"], can_help=bool(record["can_help"]),
                 tau_help=int(record["tau_help"]), tau_new=int(record["tau_new"]),
                 helper_cell=tuple(record["helper_cell"]),
                 distance_to_conflict=int(record["distance_to_conflict"]),
                 arrival=int(record.get("arrival", 0)), attempt=int(record.get("attempt", 0)),
                 solve_seconds=float(record.get("solve_seconds", 0.0)))
