"""scripts/render_trial on a committed Experiment-2 record: frames, colours, errors."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from PIL import Image

from stl_planner.gridmap import GridMap, default_map_path
from warehouse_viz import trial_gif
from warehouse_viz.render_trial import main as render_main

ROOT = Path(__file__).resolve().parents[4]
RECORDS = ROOT / "docs" / "results" / "exp2" / "ros_h50.jsonl.gz"


@pytest.fixture(scope="module")
def record() -> dict:
    return trial_gif.pick_record(trial_gif.load_records(RECORDS), "trial_000001")


def rgb_at(gif: Path, frame: int, xy: tuple[int, int]) -> tuple[int, int, int]:
    with Image.open(gif) as img:
        img.seek(frame)
        return img.convert("RGB").getpixel(xy)


def test_the_gif_has_one_frame_per_step_and_robots_in_their_status_colours(record, tmp_path):
    out = tmp_path / "t1.gif"
    assert render_main([str(RECORDS), "--trial", "trial_000001", "--out", str(out)]) == 0
    steps = record["execution_trace"]["steps"]
    with Image.open(out) as img:
        assert img.n_frames == len(steps) + 1
        assert img.size == (15 * 24, trial_gif.HEADER_PX + 10 * 24)
    helping = trial_gif.COLOURS["status_helping"]
    blocked = trial_gif.COLOURS["status_blocked"]
    # frame 0: the helper at its start (0, 8), the requester blocked at (4, 5)
    assert rgb_at(out, 0, trial_gif.cell_pixel((0, 8))) == helping
    assert rgb_at(out, 0, trial_gif.cell_pixel((4, 5))) == blocked
    # frame 3 is world step 3: the helper has moved to (3, 8), its start is floor again
    assert tuple(steps[2]["helper"]) == (3, 8)
    assert rgb_at(out, 3, trial_gif.cell_pixel((3, 8))) == helping
    # below the centre (off the plan's line) the start cell is floor again in frame 3
    x, y = trial_gif.cell_pixel((0, 8))
    assert rgb_at(out, 0, (x, y + 6)) == helping
    assert rgb_at(out, 3, (x, y + 6)) == trial_gif.COLOURS["floor"]
    # the pallet stands on the conflict cell before the pick and on the drop site at the end
    pallet = trial_gif.COLOURS["pallet"]
    def corner(cell):        # inside the pallet's square, off the plan line and the arrow
        x, y = trial_gif.cell_pixel(cell)
        return (x + 5, y - 5)

    assert rgb_at(out, 1, corner((4, 6))) == pallet
    assert rgb_at(out, len(steps), corner(tuple(record["pallet_cell"]))) == pallet
    assert rgb_at(out, len(steps), corner((4, 6))) == trial_gif.COLOURS["floor"]
    assert rgb_at(out, 0, trial_gif.cell_pixel((2, 3))) == trial_gif.COLOURS["wall"]


def test_frames_follow_the_trace_and_carry_the_pallet(record):
    frames = trial_gif.frames_of(record)
    assert frames[0].arrow and frames[0].pallet == (4, 6) and frames[0].plan_left
    carrying = [f for f in frames if f.pallet is None]
    assert carrying and all(not f.arrow for f in carrying)
    assert frames[-1].pallet == tuple(record["pallet_cell"])
    assert [f.step for f in frames[1:]] == [s["step"] for s in record["execution_trace"]["steps"]]


def test_a_record_without_a_trace_is_refused_with_a_message(tmp_path, capsys):
    bad = tmp_path / "trial_000009.json"
    bad.write_text(json.dumps({"trial": "trial_000009", "error": "invalid: no answer"}))
    assert render_main([str(bad), "--out", str(tmp_path / "x.gif")]) == 1
    assert "no award or no execution trace" in capsys.readouterr().err
    assert not (tmp_path / "x.gif").exists()
    broken = tmp_path / "trial_broken.json"
    broken.write_text("{not json")
    assert render_main([str(broken)]) == 1
    assert "JSONDecodeError" in capsys.readouterr().err


def test_the_script_renders_a_trial_json_and_has_help(record, tmp_path):
    single = tmp_path / "trial_000001.json"
    single.write_text(json.dumps(record))
    env = dict(os.environ)
    script = ROOT / "scripts" / "render_trial"
    done = subprocess.run([str(script), str(single), "--out", str(tmp_path / "a.gif")],
                          env=env, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert "42 frames" in done.stdout
    helped = subprocess.run([str(script), "--help"], env=env, capture_output=True, text=True,
                            timeout=120, check=False)
    assert helped.returncode == 0 and "--trial" in helped.stdout
    shipped = GridMap.load(default_map_path())
    assert trial_gif.draw_frame(trial_gif.frames_of(record)[0], shipped, record).mode == "P"
