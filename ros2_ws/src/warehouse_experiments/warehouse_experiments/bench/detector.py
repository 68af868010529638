"""Detector benchmark on generated scenes (run through ``scripts/bench_detector``).

Each scene: a robot at a random free cell with a random path (straight, sometimes one turn),
distractor pallets off its path (and sometimes on the path beyond camera range), other robots
around (never between the camera and a blocking pallet), and in half of the scenes a pallet on
a cell of the path within the camera's range and image. Ground truth "blocked" = that pallet,
if it is actually visible: scenes where racks, walls or another pallet hide it completely
(rendering it changes fewer than HIDDEN_PIXELS pixels) are counted apart as "hidden" and left
out of the scores. Prints blocked-vs-clear accuracy, precision, recall, cell-correct rate and
the per-frame times of rendering and detection.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from warehouse_sim.camera import CameraGeometry, cell_to_robot_frame, render_robot_view
from warehouse_sim.detector import OpenCVDetector
from warehouse_sim.scenario import load_gridmap
from warehouse_sim.world import Cell, World

MOVES: tuple[Cell, ...] = ((1, 0), (-1, 0), (0, 1), (0, -1))
HIDDEN_PIXELS = 40


@dataclass
class Scene:
    world: World
    truth: Cell | None          # blocking pallet cell, None when the way is clear
    hidden: bool = False        # the blocking pallet cannot be seen at all


def visible_path(geometry: CameraGeometry, start: Cell, heading: Cell, path: list[Cell]
                 ) -> list[Cell]:
    """Path cells the camera covers: up to the first one out of range or out of the image."""
    seen = []
    for cell in path:
        fwd, rgt = cell_to_robot_frame(start, heading, cell)
        px = geometry.floor_to_pixel(rgt, fwd)
        if not (1 <= fwd <= geometry.max_range) or px is None or not (
                0 <= px[0] < geometry.width and 0 <= px[1] < geometry.height):
            break
        seen.append(cell)
    return seen


def random_path(world: World, rng: random.Random, start: Cell) -> list[Cell]:
    """A straight run from ``start`` (length 2..9), turning once in about half of the paths."""
    options = [m for m in MOVES if world.is_static_free((start[0] + m[0], start[1] + m[1]))]
    if not options:
        return []
    heading = rng.choice(options)
    path = [start]
    turn_at = rng.randint(2, 5) if rng.random() < 0.5 else -1
    for i in range(rng.randint(2, 9)):
        if i == turn_at:
            side = [(-heading[1], heading[0]), (heading[1], -heading[0])]
            rng.shuffle(side)
            for cand in side:
                nxt = (path[-1][0] + cand[0], path[-1][1] + cand[1])
                if world.is_static_free(nxt):
                    heading = cand
                    break
        nxt = (path[-1][0] + heading[0], path[-1][1] + heading[1])
        if not world.is_static_free(nxt):
            break
        path.append(nxt)
    return path


def make_scene(gridmap, rng: random.Random, geometry: CameraGeometry) -> Scene:
    """One random scene; retries until the robot has a path with a visible cell."""
    while True:
        world = World(gridmap)
        start = rng.choice(list(gridmap.free_cells()))
        world.add_robot("me", start)
        path = random_path(world, rng, start)
        if len(path) < 2:
            continue
        world.set_plan("me", path, 1)
        robot = world.robots["me"]
        seen = visible_path(geometry, start, robot.heading(), path[1:])
        if seen:
            break
    truth = None
    if rng.random() < 0.5:
        truth = rng.choice(seen)
        world.add_pallet(truth)
    blocked_before = set(path[: path.index(truth) + 1]) if truth else set(path)
    near = [c for c in gridmap.free_cells()
            if abs(c[0] - start[0]) + abs(c[1] - start[1]) <= 7 and c not in path]
    rng.shuffle(near)
    for cell in near[: rng.randint(0, 4)]:
        world.add_pallet(cell)
    beyond = [c for c in path[1:] if c not in seen]
    if truth is None and beyond and rng.random() < 0.3:
        world.add_pallet(rng.choice(beyond))                      # on the path, out of sight
    spots = [c for c in gridmap.free_cells()
             if abs(c[0] - start[0]) + abs(c[1] - start[1]) <= 6
             and c not in blocked_before and world.pallet_at(c) is None and c != start]
    rng.shuffle(spots)
    for i, cell in enumerate(spots[: rng.randint(0, 3)]):
        world.add_robot(f"other_{i}", cell)
    hidden = False
    if truth is not None:
        with_it = render_robot_view(world, "me", geometry)
        pallet = world.pallet_at(truth)
        world.remove_pallet(pallet.pallet_id)
        without = render_robot_view(world, "me", geometry)
        world.add_pallet(truth, pallet.pallet_id)
        hidden = int(np.any(with_it != without, axis=2).sum()) < HIDDEN_PIXELS
    return Scene(world, truth, hidden)


def run(scenes: int, seed: int, noise: float, report_robots: bool = False) -> dict[str, float]:
    geometry = CameraGeometry()
    detector = OpenCVDetector(geometry, report_robots=report_robots)
    gridmap = load_gridmap()
    rng = random.Random(seed)
    np_rng = np.random.default_rng(seed)
    tp = fp = tn = fn = cell_ok = hidden = 0
    render_ms: list[float] = []
    detect_ms: list[float] = []
    for _ in range(scenes):
        scene = make_scene(gridmap, rng, geometry)
        robot = scene.world.robots["me"]
        t0 = time.perf_counter()
        image = render_robot_view(scene.world, "me", geometry, noise, np_rng)
        t1 = time.perf_counter()
        report = detector.detect(image, robot.cell, robot.heading(), robot.remaining_path())
        t2 = time.perf_counter()
        render_ms.append((t1 - t0) * 1e3)
        detect_ms.append((t2 - t1) * 1e3)
        if scene.hidden:
            hidden += 1
        elif scene.truth is not None and report is not None:
            tp += 1
            cell_ok += tuple(report.cell) == scene.truth
        elif scene.truth is not None:
            fn += 1
        elif report is not None:
            fp += 1
        else:
            tn += 1
    detect_ms.sort()
    scored = scenes - hidden
    return {
        "scenes": scenes, "hidden": hidden, "blocked": tp + fn, "clear": tn + fp,
        "accuracy": (tp + tn) / scored if scored else float("nan"),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "recall": tp / (tp + fn) if tp + fn else float("nan"),
        "cell_correct_of_detected": cell_ok / tp if tp else float("nan"),
        "cell_correct_of_blocked": cell_ok / (tp + fn) if tp + fn else float("nan"),
        "detect_ms_mean": statistics.fmean(detect_ms),
        "detect_ms_p95": detect_ms[int(0.95 * (len(detect_ms) - 1))],
        "render_ms_mean": statistics.fmean(render_ms),
        "tp": tp, "fp": fp, "tn": tn, "fn": fn,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=1000, help="scenes per noise level")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 8.0],
                        help="Gaussian pixel noise sigmas to test (0..255 scale)")
    args = parser.parse_args(argv)
    if args.scenes < 1:
        parser.error("--scenes must be >= 1")
    print(f"OpenCV conflict detector on generated scenes (seed {args.seed}, map warehouse_15x10)")
    header = (f"{'noise':>5} {'scenes':>6} {'hidden':>6} {'blocked':>7} {'accuracy':>8} "
              f"{'precision':>9} {'recall':>6} {'cell ok/det':>11} {'cell ok/blk':>11} "
              f"{'detect ms':>9} {'p95 ms':>6} {'render ms':>9}")
    print(header)
    for noise in args.noise:
        r = run(args.scenes, args.seed, noise)
        print(f"{noise:5.1f} {r['scenes']:6d} {r['hidden']:6d} {r['blocked']:7d} "
              f"{r['accuracy']:8.3f} "
              f"{r['precision']:9.3f} {r['recall']:6.3f} {r['cell_correct_of_detected']:11.3f} "
              f"{r['cell_correct_of_blocked']:11.3f} {r['detect_ms_mean']:9.2f} "
              f"{r['detect_ms_p95']:6.2f} {r['render_ms_mean']:9.2f}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
