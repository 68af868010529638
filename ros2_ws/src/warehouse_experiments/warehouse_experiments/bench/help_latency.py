"""Benchmark: request -> confirmation latency of the help protocol over DDS.

Starts a planner node, one requester and ``--helpers`` forklifts (each its own process, private
ROS_DOMAIN_ID), then per backend and round: reset every robot, report a pallet at x_c to the
requester, and time (on the client's clock, from message receipt)

* conflict -> request    (the requester's need-help reasoning),
* request  -> ACCEPT     (the request -> confirmation latency: offers reasoned, planned, ranked),
* request  -> COMMITTED  (the winner's acknowledgement).

It also reports the mean time per helper spent in reasoning (``llm`` events) and in the planner
(``planned`` events). With ``--backend llm`` one shared ``llm_node`` serves every robot; each
helper LLM call is then split into its wait in llm_node's queue and its time in the model, with
the prompt tokens it evaluated (the rest came from a cached prefix) and how many calls the node's
answer memo served (helpers of one kind ask the same question; ``--no-memo`` turns it off and
``--pickers K`` makes K helpers mobile pickers, a second kind). Each round uses another conflict
cell, so no measured round repeats the warm-up's questions. ``llm-local`` is the old
path: a model in every robot process. The issue-#13 targets (median request->ACCEPT <= 8 s,
p95 <= 12 s with the LLM; template as fast as before, 0.17 s) are printed with the result.
Run: ``scripts/bench_help_latency [--backend template|llm|llm-local|both] [--rounds 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from help_common import names
from help_common.capabilities import default_capabilities
from warehouse_bringup import fleet as fleet_file

X_C = (7, 4)
#: One conflict cell per round (round k uses ``CONFLICT_CELLS[k % 12]``): no round repeats an
#: earlier round's questions, so llm_node's answer memo cannot answer a measured round from the
#: warm-up; what it does answer is the same question asked by robots of one kind in one round.
CONFLICT_CELLS = [X_C, (7, 5), (7, 6), (7, 7), (4, 4), (4, 5), (4, 6), (4, 7), (10, 4), (10, 5),
                  (10, 6), (10, 7)]
REQUESTER = "mobile_1"
HELPER_CELLS = [(0, 9), (14, 9), (14, 0), (0, 0), (4, 8), (10, 1), (12, 8), (2, 1)]
HELPER_TASKS = ["F(dock_west)", "", "F(dock_north)", "", "F(staging_west)", "", "", ""]
#: Issue #13: request -> ACCEPT targets (seconds) per backend: (median, p95).
TARGETS = {"llm": (8.0, 12.0), "template": (0.17 * 1.5, None)}


def helper_kinds(helpers: int, pickers: int) -> list[tuple[str, str]]:
    """(robot id, robot type) of each helper: forklifts, then ``pickers`` mobile pickers."""
    forklifts = max(0, helpers - pickers)
    return ([(f"forklift_{i + 1}", "forklift") for i in range(forklifts)]
            + [(f"mobile_{i + 2}", "mobile_picker") for i in range(helpers - forklifts)])


def fleet_spec(helpers: int, horizon: int, llm_threads: int, pickers: int = 0) -> dict:
    robots = [{"id": REQUESTER, "robot_type": "mobile_picker", "start_cell": [7, 3],
               "capabilities": default_capabilities("mobile_picker")}]
    for i, (robot_id, kind) in enumerate(helper_kinds(helpers, pickers)):
        cell = HELPER_CELLS[i % len(HELPER_CELLS)]
        entry = {"id": robot_id, "robot_type": kind, "start_cell": list(cell),
                 "capabilities": default_capabilities(kind)}
        if HELPER_TASKS[i % len(HELPER_TASKS)]:
            entry["tasks"] = [HELPER_TASKS[i % len(HELPER_TASKS)]]
        robots.append(entry)
    return {"planner": {"enabled": True}, "simulator": {"enabled": False},
            "defaults": {"bidding_window": 300.0, "horizon": horizon, "max_attempts": 1,
                         "planner_timeout": 300.0, "plan_time_limit": 30.0,
                         "llm_threads": llm_threads},
            "robots": robots}


def _stats(values: Sequence[float]) -> str:
    if not values:
        return "n/a"
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return (f"{mean:7.2f} ± {sd:5.2f}  (median {statistics.median(values):.2f}, p95 "
            f"{_p95(values):.2f}, min {min(values):.2f}, max {max(values):.2f})")


def _p95(values: Sequence[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(0.95 * (len(ordered) - 1))))]


def target_lines(backend: str, accept: Sequence[float]) -> list[str]:
    """'met'/'NOT met' lines for the issue-#13 targets of ``backend``."""
    if backend not in TARGETS or not accept:
        return []
    median_max, p95_max = TARGETS[backend]
    median, p95 = statistics.median(accept), _p95(accept)
    lines = [f"  target median request->ACCEPT <= {median_max:.2f} s: {median:.2f} s "
             f"{'met' if median <= median_max else 'NOT met'}"]
    if p95_max is not None:
        lines.append(f"  target p95 request->ACCEPT <= {p95_max:.2f} s: {p95:.2f} s "
                     f"{'met' if p95 <= p95_max else 'NOT met'}")
    return lines


def run_round(client, helper_ids: list[str], conflict_id: str, timeout: float,
              cell: tuple[int, int] = X_C) -> dict:
    client.reset_all()              # returns once every robot reported 'ready'
    first_event = len(client.events)
    t0 = time.monotonic()
    client.raise_conflict(REQUESTER, conflict_id, cell)
    request = client.request_of(REQUESTER, timeout=timeout)
    rid = request.request_id
    ack = client.committed(rid, timeout=timeout)
    t_req = client.first_time("requests", lambda m: m.request_id == rid)
    t_acc = client.first_time("confirmations",
                              lambda m: m.request_id == rid and m.decision == 1)
    t_com = client.first_time("acks", lambda m: m.request_id == rid and m.result == 1)
    # with a queued model the slowest helpers answer long after the award
    client.wait_for(lambda: len(client.answers(rid)) == len(helper_ids), timeout,
                    "every answer")
    answers = client.answers(rid)
    llm_events = [e for e in list(client.events)[first_event:] if e.get("event") == "llm"
                  and e.get("robot") in helper_ids and "seconds" in e]
    llm = [e["seconds"] for e in llm_events]
    plan = [e["seconds"] for e in client.events
            if e.get("event") == "planned" and e.get("robot") in helper_ids
            and str(e.get("what", "")).startswith("offer")]
    sources = sorted({o.stl_source for o in answers.values() if o.can_help})
    return {"conflict_to_request": t_req - t0, "request_to_accept": t_acc - t_req,
            "request_to_committed": t_com - t_req, "winner": ack.helper_id,
            "offers": sum(o.can_help for o in answers.values()), "llm_seconds": llm,
            "llm_queue_seconds": [e["queue_seconds"] for e in llm_events
                                  if "queue_seconds" in e],
            "llm_model_seconds": [e["model_seconds"] for e in llm_events
                                  if "model_seconds" in e],
            "llm_prompt_eval_tokens": [e["prompt_eval_tokens"] for e in llm_events
                                       if "prompt_eval_tokens" in e],
            "llm_prompt_tokens": [e.get("prompt_tokens", 0) for e in llm_events
                                  if "prompt_eval_tokens" in e],
            "llm_memo_hits": sum(e.get("prefix_cache") == "memo" for e in llm_events),
            "conflict_cell": list(cell),
            "plan_seconds": plan, "stl_sources": sources}


def engine_round(helpers: int, *, threads: int, reference: bool) -> dict:
    """The model work of one help round, in-process through llm_node's core (no DDS, no robots).

    The requester's need-help call, then each helper's can-help and offer->STL calls, through
    one ``LlmService`` on one ``LlamaCppModel``, exactly as llm_node serves them (prefix states,
    greedy grammar fast path). Wall and CPU seconds per call: the sum of the helpers' calls is
    the model's share of request->ACCEPT; CPU seconds are what a machine of one's own would
    need. With ``reference``, the first can-help prompt is also decoded by llama-cpp-python's
    ``create_completion`` (the llm-local path) to compare.
    """
    from help_agent import nl2tl, planning, reasoning
    from help_agent.llm import LlamaCppModel
    from help_agent.llm_service import LlmService, Request
    from stl_planner.gridmap import GridMap, default_map_path

    grid = GridMap.load(default_map_path())
    model = LlamaCppModel(n_threads=threads or None)
    service = LlmService(model)
    picker = reasoning.RobotProfile(REQUESTER, "mobile_picker",
                                    default_capabilities("mobile_picker"), (7, 3))
    conflict = reasoning.ConflictInfo("c", "A pallet blocks the picking aisle", "pallet", X_C)
    site = planning.help_site(grid, X_C, requester_cell=(7, 3))
    need = reasoning.TemplateReasoner().need_help(conflict, picker)
    request = reasoning.RequestInfo("r", REQUESTER, need.description, conflict.description, X_C,
                                    need.required, picker.capabilities)
    calls: list[dict] = []

    def call(kind: str, robot: str, prefix: str, suffix: str, grammar: str, max_tokens: int,
             stop: tuple[str, ...]) -> str:
        wall, cpu = time.perf_counter(), time.process_time()
        result = service.submit(Request(robot, prefix, suffix, grammar, max_tokens, stop, 0.0, 0,
                                        3600.0)).wait(3700.0)
        calls.append({"kind": kind, "robot": robot, "status": result.status,
                      "wall_seconds": round(time.perf_counter() - wall, 3),
                      "cpu_seconds": round(time.process_time() - cpu, 3),
                      "prefix_cache": result.prefix_cache,
                      "prompt_tokens": result.prompt_tokens,
                      "prompt_eval_tokens": result.prompt_eval_tokens,
                      "completion_tokens": result.completion_tokens, "text": result.text})
        return result.text

    try:
        call("need_help", REQUESTER, reasoning.need_help_prefix(),
             reasoning.need_help_suffix(conflict, picker), reasoning.need_help_grammar(X_C), 64,
             ("\n\n",))
        regions = sorted(grid.regions)
        allowed = list(dict.fromkeys([*regions, site.help_region, site.drop_region]))
        for i in range(helpers):
            me = reasoning.RobotProfile(f"forklift_{i + 1}", "forklift",
                                        default_capabilities("forklift"),
                                        HELPER_CELLS[i % len(HELPER_CELLS)])
            call("can_help", me.robot_id, reasoning.can_help_prefix(),
                 reasoning.can_help_suffix(request, me), reasoning.can_help_grammar(), 64,
                 ("\n\n",))
            answer = reasoning.TemplateReasoner().can_help(request, me, distance=10, site=site)
            lifted, names_map = nl2tl.lift(reasoning.stl_query(answer, site),
                                           [(n, n) for n in allowed])
            call("offer_to_stl", me.robot_id, reasoning.stl_prefix(),
                 nl2tl.prompt_suffix(lifted, label="STL"),
                 nl2tl.answer_gbnf(reasoning.stl_grammar_for(list(names_map))),
                 reasoning.STL_MAX_TOKENS, ("\n",))
        out: dict = {"calls": calls, "threads": threads or os.cpu_count()}
        if reference:
            me = reasoning.RobotProfile("forklift_1", "forklift",
                                        default_capabilities("forklift"), HELPER_CELLS[0])
            prompt = reasoning.can_help_prompt(request, me)
            # twice: the second call finds the whole prompt in the KV cache, so it times only
            # the decoding, as the fast path's can-help calls that restored their prefix
            for _ in range(2):
                wall, cpu = time.perf_counter(), time.process_time()
                ref = model.generate(prompt, grammar=reasoning.can_help_grammar(),
                                     max_tokens=64, stop=("\n\n",), temperature=0.0, seed=0)
            out["create_completion_reference"] = {
                "wall_seconds": round(time.perf_counter() - wall, 3),
                "cpu_seconds": round(time.process_time() - cpu, 3),
                "completion_tokens": ref.completion_tokens, "text": ref.text,
                "same_text_as_fast_path": ref.text == next(
                    c["text"] for c in calls if c["kind"] == "can_help")}
        return out
    finally:
        service.close()


def print_engine(result: dict) -> None:
    calls = result["calls"]
    print(f"\nmodel work of one help round, in-process (llm_node's core), "
          f"{result['threads']} llama.cpp threads, {os.cpu_count()} CPU cores")
    print(f"  {'call':14s} {'robot':11s} {'wall s':>8s} {'CPU s':>7s} {'prefix':9s} "
          f"{'evaluated/prompt tok':>21s} {'out tok':>7s}")
    for c in calls:
        print(f"  {c['kind']:14s} {c['robot']:11s} {c['wall_seconds']:8.2f} "
              f"{c['cpu_seconds']:7.2f} {c['prefix_cache']:9s} "
              f"{c['prompt_eval_tokens']:>10d}/{c['prompt_tokens']:<10d} "
              f"{c['completion_tokens']:7d}")
    helpers = [c for c in calls if c["kind"] != "need_help"]
    wall = sum(c["wall_seconds"] for c in helpers)
    cpu = sum(c["cpu_seconds"] for c in helpers)
    print(f"  helpers' calls in all (the model's share of request->ACCEPT): {wall:.2f} s wall, "
          f"{cpu:.2f} CPU s (over {result['threads']} threads: >= {cpu / result['threads']:.2f} "
          f"s on an otherwise idle machine)")
    ref = result.get("create_completion_reference")
    if ref:
        print(f"  create_completion on the same can-help prompt: {ref['wall_seconds']:.2f} s wall, "
              f"{ref['cpu_seconds']:.2f} CPU s, {ref['completion_tokens']} tokens, same text: "
              f"{ref['same_text_as_fast_path']}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_help_latency", description=__doc__.split("\n")[0])
    ap.add_argument("--backend", choices=["template", "llm", "llm-local", "both"],
                    default="both", help="both = template and llm (the shared llm_node)")
    ap.add_argument("--helpers", type=int, default=6)
    ap.add_argument("--pickers", type=int, default=0,
                    help="how many of the helpers are mobile pickers (the rest are forklifts)")
    ap.add_argument("--no-memo", action="store_true",
                    help="llm_node answers every request with the model (memo_entries:=0)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--horizon", type=int, default=30)
    ap.add_argument("--llm-threads", type=int, default=1,
                    help="llama.cpp threads per robot for llm-local (robots reason in parallel)")
    ap.add_argument("--node-threads", type=int, default=0,
                    help="llama.cpp threads of the shared llm_node (0 = every core)")
    ap.add_argument("--timeout", type=float, default=600.0, help="per round (s)")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--engine-only", action="store_true",
                    help="only the model work of one round, in-process (no DDS, no robots)")
    ap.add_argument("--reference", action="store_true",
                    help="with --engine-only: also decode one prompt with create_completion")
    args = ap.parse_args(argv)
    if args.engine_only:
        result = engine_round(args.helpers, threads=args.node_threads,
                              reference=args.reference)
        print_engine(result)
        if args.json:
            args.json.write_text(json.dumps(result, indent=1))
        return 0 if all(c["status"] == 0 for c in result["calls"]) else 1
    backends = ["template", "llm"] if args.backend == "both" else [args.backend]

    from warehouse_experiments.harness.fleet_client import FleetClient


    spec = fleet_file.fleet_from_dict(fleet_spec(args.helpers, args.horizon, args.llm_threads,
                                                 args.pickers))
    domain = 1 + (os.getpid() + 37) % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    # measure the model's latency, however long: no robot gives up on a call first
    env.setdefault("HELP_LLM_TIMEOUT", str(args.timeout))
    logs = Path(tempfile.mkdtemp(prefix="bench_help_latency_"))
    procs = []
    specs = fleet_file.processes(spec)
    if "llm" in backends:       # robots switch to llm at run time: start the shared model now
        specs.append(fleet_file.ProcessSpec("llm_node", [
            sys.executable, "-m", "help_agent.llm_node", "--ros-args", "-r",
            f"__ns:=/{names.LLM_NAMESPACE}", "-p", f"n_threads:={args.node_threads}",
            "-p", f"memo_entries:={0 if args.no_memo else 256}"], "llm"))
    for p in specs:
        out = (logs / f"{p.name}.log").open("w")
        procs.append(subprocess.Popen(p.argv, env=env, stdout=out, stderr=subprocess.STDOUT))
    helper_ids = [r["id"] for r in spec.robots if r["id"] != REQUESTER]
    robots = [r["id"] for r in spec.robots]
    client = FleetClient(robots, domain_id=domain, node_name="bench_help_latency")

    def on_term(signum, frame) -> None:  # noqa: ARG001
        raise KeyboardInterrupt  # stop the fleet's processes on the way out, as on Ctrl-C

    # after rclpy.init (which installs its own handlers): SIGINT/SIGTERM clean up the fleet
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    results: dict[str, list[dict]] = {}
    try:
        client.wait_for_robots(timeout=120)
        for backend in backends:
            for robot in robots:
                client.set_params(robot, llm_backend=backend)
            fallbacks = [e for e in client.events if e.get("event") == "backend_fallback"]
            if fallbacks:
                print(f"{backend}: backend unavailable: {fallbacks[0].get('error')}")
                continue
            results[backend] = []
            for k in range(args.rounds + 1):          # round 0 warms caches, not reported
                try:
                    r = run_round(client, helper_ids, f"bench-{backend}-{k}", args.timeout,
                                  CONFLICT_CELLS[k % len(CONFLICT_CELLS)])
                except TimeoutError as exc:
                    print(f"{backend} round {k}: no result: {exc}", flush=True)
                    results.setdefault(f"{backend}_failed_rounds", []).append(
                        {"round": k, "error": str(exc)})
                    continue
                if k:
                    results[backend].append(r)
                print(f"{backend} round {k}{' (warm-up)' if not k else ''}: request->ACCEPT "
                      f"{r['request_to_accept']:.2f} s, winner {r['winner']}, "
                      f"{r['offers']} offers, STL {','.join(r['stl_sources'])}", flush=True)
    finally:
        client.close()
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(2)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    print(f"\nrequest -> confirmation latency, {args.helpers} helpers, horizon {args.horizon}, "
          f"{args.rounds} rounds (+1 warm-up), {os.cpu_count()} CPU cores; logs in {logs}")
    for backend, rounds in results.items():
        if backend.endswith("_failed_rounds") or not rounds:
            continue
        print(f"\n[{backend}]")
        for key in ("conflict_to_request", "request_to_accept", "request_to_committed"):
            print(f"  {key:22s} {_stats([r[key] for r in rounds])} s")
        llm = [s for r in rounds for s in r["llm_seconds"]]
        plan = [s for r in rounds for s in r["plan_seconds"]]
        print(f"  {'helper LLM call':22s} {_stats(llm)} s  ({len(llm)} calls)")
        queue = [s for r in rounds for s in r.get("llm_queue_seconds", [])]
        model = [s for r in rounds for s in r.get("llm_model_seconds", [])]
        if queue:
            print(f"  {'  of it llm_node queue':22s} {_stats(queue)} s")
            print(f"  {'  of it in the model':22s} {_stats(model)} s")
            evaluated = [s for r in rounds for s in r.get("llm_prompt_eval_tokens", [])]
            prompt = [s for r in rounds for s in r.get("llm_prompt_tokens", [])]
            print(f"  {'  prompt tokens':22s} {sum(evaluated)} evaluated of {sum(prompt)} "
                  f"(the rest from cached prefixes)")
            memo = sum(r.get("llm_memo_hits", 0) for r in rounds)
            print(f"  {'  memo answers':22s} {memo} of {len(llm)} calls (an identical greedy "
                  f"question of the same round, answered once)")
        print(f"  {'helper planner call':22s} {_stats(plan)} s  ({len(plan)} calls)")
        for line in target_lines(backend, [r["request_to_accept"] for r in rounds]):
            print(line)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0 if results else 1


if __name__ == "__main__":
    sys.exit(main())
