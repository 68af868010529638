"""scripts/render_trial: an Experiment-2 trial record as an animated top-down GIF."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from warehouse_viz.trial_gif import TrialRecordError, load_records, pick_record, render_trial
from warehouse_viz.viz_node import load_map


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="render_trial",
        description="Turn a trial record (results/exp2/trial_*.json, or a line of "
                    "docs/results/exp2/*.jsonl.gz) into an animated GIF of the top-down grid: "
                    "the awarded helper (H) and its remaining plan, the requester (R), the "
                    "pallet, the conflict cell and the award arrow, one frame per world step.")
    parser.add_argument("record", help="trial_*.json, or a .jsonl / .jsonl.gz of records")
    parser.add_argument("--trial", default="",
                        help="which record of a .jsonl(.gz), e.g. trial_000001 "
                             "(default: the first with an execution trace)")
    parser.add_argument("--out", default="", help="GIF to write (default: TRIAL.gif here)")
    parser.add_argument("--map-file", default="", help="map YAML (default: the shipped map)")
    parser.add_argument("--cell-px", type=int, default=24, help="pixels per cell (default 24)")
    parser.add_argument("--frame-ms", type=int, default=250,
                        help="milliseconds per step (default 250)")
    args = parser.parse_args(argv)
    if not (8 <= args.cell_px <= 128 and 20 <= args.frame_ms <= 10_000):
        parser.error("--cell-px must be within [8, 128] and --frame-ms within [20, 10000]")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    gridmap = load_map(args.map_file)
    try:
        record = pick_record(load_records(args.record), args.trial)
        if record.get("map") and record["map"] != gridmap.name:
            print(f"render_trial: the trial ran map {record['map']!r}, drawing on "
                  f"{gridmap.name!r} (use --map-file)", file=sys.stderr)
        out = Path(args.out or f"{record.get('trial', 'trial')}.gif")
        count = render_trial(record, gridmap, out, args.cell_px, args.frame_ms)
    except (OSError, ValueError, KeyError) as err:       # TrialRecordError is a ValueError
        kind = "" if isinstance(err, TrialRecordError) else f"{type(err).__name__}: "
        print(f"render_trial: {args.record}: {kind}{err}", file=sys.stderr)
        return 1
    print(f"{out}: {count} frames ({record.get('trial')}, helper {record.get('awarded')})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
