"""An Experiment-2 trial record as an animated top-down GIF (plain Python + PIL, no rclpy).

A record (``results/exp2/trial_*.json``, one line of ``docs/results/exp2/*.jsonl.gz``) holds
the request (conflict cell), the offers (the awarded helper's plan and help regions) and the
``execution_trace``: per world step the helper's cell and status, the requester's cell and
whether the pallet is on the drop site. Frame 0 is the award (helper at its start, an arrow
from it to the conflict cell); frame k is world step k of the trace. The pallet stands on the
conflict cell until the helper reaches it, rides with the helper, and stands on the drop site
once the trace says so. Other robots are not in the trace and are not drawn.

Frames are palette images drawn with the fixed ``PALETTE`` (no quantisation), so a pixel's
colour says exactly what is there: a robot's centre pixel has its status colour.
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PIL import Image, ImageDraw

from warehouse_viz.scene import AWARD_RGB, PALLET_RGB, REQUEST_RGB, STATUS_RGB

Cell = tuple[int, int]
RGB8 = tuple[int, int, int]


def _rgb8(rgb: Sequence[float]) -> RGB8:
    return (round(rgb[0] * 255), round(rgb[1] * 255), round(rgb[2] * 255))


#: Name -> (palette index, colour). Statuses share the RViz hues (``scene.STATUS_RGB``).
COLOURS: dict[str, RGB8] = {
    "background": (255, 255, 255),
    "floor": (236, 236, 236),
    "grid": (205, 205, 205),
    "wall": (70, 70, 70),
    "text": (20, 20, 20),
    "pallet": _rgb8(PALLET_RGB),
    "conflict": _rgb8(REQUEST_RGB),
    "award": _rgb8(AWARD_RGB),
    "drop": (150, 110, 200),
    **{f"status_{s}": _rgb8(c) for s, c in STATUS_RGB.items()},
}
INDEX = {name: i for i, name in enumerate(COLOURS)}
PALETTE = [v for rgb in COLOURS.values() for v in rgb] + [0] * (768 - 3 * len(COLOURS))
HEADER_PX = 30


class TrialRecordError(ValueError):
    """The record lacks what a drawing needs (no award, no execution trace, ...)."""


@dataclass(frozen=True)
class Frame:
    """What one picture shows."""

    step: int
    helper: Cell
    helper_status: str
    requester: Cell
    requester_status: str
    pallet: Cell | None            # None while the helper carries it
    plan_left: tuple[Cell, ...]
    arrow: bool                    # the award arrow helper -> conflict cell (before the pick)


def _c(value: Any, what: str) -> Cell:
    try:
        x, y = value
        return (int(x), int(y))
    except (TypeError, ValueError):
        raise TrialRecordError(f"{what} is not a cell: {str(value)[:60]}") from None


def load_records(path: str | Path) -> list[dict[str, Any]]:
    """The records in a ``trial_*.json`` file, or every line of a ``.jsonl`` / ``.jsonl.gz``."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8") as handle:
        if path.suffix == ".json":
            return [json.load(handle)]
        return [json.loads(line) for line in handle if line.strip()]


def pick_record(records: list[dict[str, Any]], trial: str = "") -> dict[str, Any]:
    """The record of ``trial`` (e.g. ``trial_000001``), else the only one or the first with
    a trace."""
    if not trial and len(records) == 1:
        return records[0]
    for record in records:
        if (record.get("trial") == trial) if trial else record.get("execution_trace"):
            return record
    raise TrialRecordError(f"no record {trial!r}" if trial else "no record has a trace")


def frames_of(record: dict[str, Any]) -> list[Frame]:
    """The frames of a trial (see the module docstring)."""
    trace = record.get("execution_trace") or {}
    steps = trace.get("steps") or []
    helper_id = record.get("awarded")
    if not helper_id or not steps:
        error = str(record.get("error") or "failed or invalid trial")[:200]
        raise TrialRecordError(f"trial {record.get('trial')!r} has no award or no execution "
                               f"trace ({error})")
    offer = next((o for o in record.get("offers", []) if o.get("helper") == helper_id), {})
    plan = [_c(c, "a plan cell") for c in offer.get("plan", [])]
    conflict = _c(record["request"]["conflict_cell"], "conflict_cell")
    drop_cells = (offer.get("help_regions") or {}).get("drop_site") or [record.get("pallet_cell")]
    drop = _c(record.get("pallet_cell") or drop_cells[0], "the drop cell")
    helper = _c(trace.get("helper_start") or plan[0], "helper_start")
    requester = _c(trace.get("requester_start") or record.get("requester_cell"),
                   "requester_start")
    start_requester = requester
    pointer, picked = 0, False
    out = [Frame(0, helper, "helping", requester, "blocked", conflict, tuple(plan[1:]), True)]
    for entry in steps:
        helper = _c(entry["helper"], "helper")
        requester = _c(entry["requester"], "requester")
        for i in range(pointer, len(plan)):
            if plan[i] == helper:
                pointer = i
                break
        picked = picked or helper == conflict
        on_drop = bool(entry.get("pallet_on_drop"))
        pallet = drop if on_drop else (None if picked else conflict)
        status = str(entry.get("helper_status") or "executing")
        moved = picked or requester != start_requester
        out.append(Frame(int(entry.get("step", len(out))), helper,
                         "helping" if status == "executing" and not on_drop else status,
                         requester, "executing" if moved else "blocked", pallet,
                         tuple(plan[pointer + 1:]) if status != "idle" else (), not picked))
    return out


def _box(cell: Cell, px: int, inset: int = 0) -> tuple[int, int, int, int]:
    x0, y0 = cell[0] * px + inset, HEADER_PX + cell[1] * px + inset
    return (x0, y0, x0 + px - 1 - 2 * inset, y0 + px - 1 - 2 * inset)


def _mid(cell: Cell, px: int) -> tuple[int, int]:
    return (cell[0] * px + px // 2, HEADER_PX + cell[1] * px + px // 2)


def draw_frame(frame: Frame, gridmap: Any, record: dict[str, Any], px: int = 24
               ) -> Image.Image:
    """One palette image of ``frame``: map, drop site, conflict, plan, pallet, robots, text."""
    img = Image.new("P", (gridmap.width * px, HEADER_PX + gridmap.height * px),
                    INDEX["background"])
    img.putpalette(PALETTE)
    d = ImageDraw.Draw(img)
    for y in range(gridmap.height):
        for x in range(gridmap.width):
            free = gridmap.is_free((x, y))
            d.rectangle(_box((x, y), px), fill=INDEX["floor" if free else "wall"],
                        outline=INDEX["grid"])
    conflict = _c(record["request"]["conflict_cell"], "conflict_cell")
    d.rectangle(_box(conflict, px, 1), outline=INDEX["conflict"], width=2)
    if frame.pallet is not None:
        d.rectangle(_box(frame.pallet, px, 5), fill=INDEX["pallet"])
    helper_colour = INDEX.get(f"status_{frame.helper_status}", INDEX["status_executing"])
    if frame.plan_left:
        d.line([_mid(c, px) for c in (frame.helper, *frame.plan_left)], fill=helper_colour,
               width=2)
    if frame.arrow:
        d.line([_mid(frame.helper, px), _mid(conflict, px)], fill=INDEX["award"], width=3)
    for cell, status, letter in ((frame.requester, frame.requester_status, "R"),
                                 (frame.helper, frame.helper_status, "H")):
        colour = INDEX.get(f"status_{status}", INDEX["status_executing"])
        d.ellipse(_box(cell, px, 3), fill=colour)
        if frame.pallet is None and letter == "H":
            d.rectangle(_box(cell, px, 9), fill=INDEX["pallet"])      # carrying
        mx, my = _mid(cell, px)
        d.text((mx - px // 2 + 3, my - px // 2 + 1), letter, fill=INDEX["text"])
    requester = record.get("spec", {}).get("requester", {}).get("robot_id", "requester")
    helper = record.get("awarded", "helper")
    d.text((4, 3), f"{record.get('trial', '')}  step {frame.step}", fill=INDEX["text"])
    d.text((4, 16), f"H {helper} helps R {requester}: {frame.helper_status}",
           fill=INDEX["text"])
    return img


def render_trial(record: dict[str, Any], gridmap: Any, out: str | Path, px: int = 24,
                 frame_ms: int = 250) -> int:
    """Write the GIF of ``record`` to ``out``; returns the number of frames."""
    images = [draw_frame(f, gridmap, record, px) for f in frames_of(record)]
    durations = [frame_ms] * len(images)
    durations[0] = durations[-1] = max(frame_ms, 1500)      # pause on the award and the end
    images[0].save(out, save_all=True, append_images=images[1:], duration=durations, loop=0,
                   optimize=False)
    return len(images)


def cell_pixel(cell: Cell, px: int = 24) -> tuple[int, int]:
    """The pixel at the centre of ``cell`` (what a robot's disc covers)."""
    return _mid(cell, px)

