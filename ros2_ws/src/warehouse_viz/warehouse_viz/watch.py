"""scripts/watch_fleet: the fleet from above in a terminal, redrawn in place from /world/state.

The frame itself is ``warehouse_viz.terminal.render_frame`` (plain, unit-tested); this module
only subscribes, validates and prints. ``--once`` prints the first world it gets and exits
(0), or says that none came within ``--timeout`` seconds (exit 1): for tests, CI and scripts.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from help_common import names, validation
from help_common.qos import WORLD_QOS
from warehouse_viz.scene import world_view
from warehouse_viz.terminal import CLEAR, render_frame
from warehouse_viz.viz_node import load_map


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="watch_fleet",
        description="A top-down view of the warehouse in the terminal (ANSI colours, redrawn "
                    "in place; works over ssh): robots by status, pallets, plans, who is "
                    "blocked and who is helping, from /world/state. Ctrl-C ends it.")
    parser.add_argument("--once", action="store_true",
                        help="print one frame and exit (1 if no world state came in time)")
    parser.add_argument("--timeout", type=float, default=15.0,
                        help="seconds --once waits for a world state (default 15)")
    parser.add_argument("--rate", type=float, default=4.0,
                        help="most redraws per second (default 4)")
    parser.add_argument("--map-file", default="",
                        help="map YAML the simulator runs (default: the shipped map)")
    parser.add_argument("--colour", choices=("auto", "always", "never"), default="auto",
                        help="ANSI colours: auto = when stdout is a terminal (default)")
    args = parser.parse_args(argv)
    if not (args.timeout > 0 and 0 < args.rate <= 50):
        parser.error("--timeout must be > 0 and --rate within (0, 50]")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    colour = args.colour == "always" or (args.colour == "auto" and sys.stdout.isatty()
                                         and os.environ.get("NO_COLOR") is None)
    gridmap = load_map(args.map_file)
    bounds = validation.Bounds(gridmap.width, gridmap.height)

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from help_msgs.msg import WorldState

    rclpy.init()
    node = rclpy.create_node("watch_fleet")
    latest: list[WorldState] = []
    dropped = [0]

    def on_world(msg: WorldState) -> None:
        if validation.check_world_state(msg, bounds):
            dropped[0] += 1
            return
        latest[:] = [msg]

    node.create_subscription(WorldState, names.WORLD_STATE, on_world, WORLD_QOS)
    period = 1.0 / args.rate
    deadline = time.monotonic() + args.timeout
    shown = None
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=period)
            if args.once:
                if latest:
                    print(render_frame(world_view(latest[0]), gridmap, colour), flush=True)
                    return 0
                if time.monotonic() > deadline:
                    print(f"watch_fleet: no valid {names.WORLD_STATE} within {args.timeout:g} s"
                          f" ({dropped[0]} invalid dropped); is the simulator running on "
                          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}?",
                          file=sys.stderr)
                    return 1
                continue
            if latest and latest[0] is not shown:
                shown = latest[0]
                frame = render_frame(world_view(shown), gridmap, colour)
                sys.stdout.write(CLEAR + frame + "\n")
                sys.stdout.flush()
            elif shown is None and time.monotonic() > deadline:
                deadline = float("inf")
                print(f"waiting for {names.WORLD_STATE} ...", flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
