"""Cost of signing and verifying fleet messages (``scripts/bench_auth``).

Per message type: the canonical encoding alone, ``Signer.sign`` (encoding + Ed25519 signature)
and ``Verifier.verify`` (all checks + encoding + Ed25519 verification), median over repeats of
``--n`` messages each, in microseconds of this thread's CPU time per message (CPU time, not wall
time, so that other processes on a shared machine do not inflate it).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Sequence

from rclpy.serialization import deserialize_message, serialize_message

from help_common import auth
from help_msgs.msg import GridCell, HelpOffer, Region, RobotState, WorldState


def robot_state(cells: int = 100, robot_id: str = "forklift_1") -> RobotState:
    return RobotState(robot_id=robot_id, robot_type="forklift",
                      capabilities="can navigate; can lift pallets", cell=GridCell(x=3, y=4),
                      status="executing", task_specs=["F(dock_east)", "F(shelf_a)"],
                      plan=[GridCell(x=i % 15, y=(i // 15) % 10) for i in range(cells)],
                      pick_steps=[10], place_steps=[40], plan_revision=3)


def help_offer(cells: int = 40) -> HelpOffer:
    return HelpOffer(request_id="mobile_1-3", helper_id="forklift_1", attempt=0, can_help=True,
                     offer_text="I can lift the pallet at (7, 4) and put it at (6, 5).",
                     capabilities_used=["lift pallets", "navigate"],
                     helper_cell=GridCell(x=0, y=8), distance_to_conflict=11,
                     help_stl="F(help_site & F(drop_site))",
                     help_regions=[Region(name="help_site", cells=[GridCell(x=7, y=4)]),
                                   Region(name="drop_site", cells=[GridCell(x=6, y=5)])],
                     stl_source="template", tau_help=14, tau_new=6, orig_makespan=20,
                     new_makespan=26, solve_seconds=0.07, plan_status=HelpOffer.PLAN_OPTIMAL,
                     plan=[GridCell(x=i % 15, y=8) for i in range(cells)])


def world_state(robots: int = 7, cells: int = 50) -> WorldState:
    return WorldState(step=12, map_name="warehouse_15x10", pallet_ids=["blocker"],
                      pallets=[GridCell(x=7, y=4)],
                      robots=[robot_state(cells, f"robot_{i}") for i in range(robots)])


def _per_message_us(action: Callable[[object], object], messages: list, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.thread_time()
        for msg in messages:
            action(msg)
        times.append((time.thread_time() - start) / len(messages) * 1e6)
    return statistics.median(times)


def bench(name: str, msg, n: int, repeats: int) -> dict[str, float]:
    topic = "/bench/topic"
    signer = auth.Signer("bench", auth.generate_key())
    data = serialize_message(msg)
    copies = [deserialize_message(data, type(msg)) for _ in range(n)]
    encode = _per_message_us(lambda m: auth.canonical_bytes(m, topic), copies, repeats)
    sign = _per_message_us(lambda m: signer.sign(m, topic), copies, repeats)
    verify_times = []
    for _ in range(repeats):
        for m in copies:                    # fresh counters, so that no check short-cuts
            signer.sign(m, topic)
        verifier = auth.Verifier(auth.registry_of([signer]))
        verify_times.append(_per_message_us(lambda m, v=verifier: v.verify(m, topic, "bench"),
                                            copies, 1))
        assert verifier.verify(copies[0], topic, "bench").reason == "replay"
    return {"message": name, "cdr_bytes": len(data), "encode_us": encode, "sign_us": sign,
            "verify_us": statistics.median(verify_times)}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_auth", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=500, help="messages per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    rows = [bench("RobotState, 100-cell plan", robot_state(100), args.n, args.repeats),
            bench("HelpOffer, 40-cell plan", help_offer(40), args.n, args.repeats),
            bench("WorldState, 7 robots x 50 cells", world_state(7, 50), args.n, args.repeats)]
    print("CPU µs per message (median of repeats)")
    print("| message | CDR bytes | encode µs | sign µs | verify µs | sign + verify µs |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['message']} | {r['cdr_bytes']} | {r['encode_us']:.0f} | {r['sign_us']:.0f} "
              f"| {r['verify_us']:.0f} | {r['sign_us'] + r['verify_us']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
