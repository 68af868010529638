"""The LLM as a component of Experiment 2: are its decisions and STL right, not only fast?

Reads an Experiment-2 run with the LLM backend (``trial_*.json`` and the robots' event topics in
``bags/trial_*``) and, optionally, a template run on the same seeds, and reports

* need help?  the requester's decision vs. the capability ground truth (``TemplateReasoner``:
  what the conflict requires vs. what the robot's capabilities say). ``llm``: the model's
  decision was used (it agreed with the ground truth); ``llm-overruled``: the model contradicted
  the capabilities and was overruled; ``template-fallback``: no usable answer (timeout, error);
* can I help?  each helper's decision, counted the same way;
* offer -> STL: offers whose STL was accepted as generated (``llm``), replaced by the canonical
  task because it was invalid (``template``) or because its plan did not resolve the conflict
  (``template-fallback``); of the accepted ones, how many are the canonical task itself
  (same parsed formula) and how many of their plans also satisfy the canonical task (monitor);
* the strategies' mean added time and gains, beside the template run on the same seeds;
* LLM call times (total, queue wait in llm_node, time in the model).

    python -m warehouse_experiments.exp2.llm_components --llm results/exp2_llm \
        --template results/exp2 --out docs/results/llm
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from help_agent import reasoning


def load_trials(source: Path) -> dict[int, dict]:
    """Complete trial records (no ``error``) by seed, from a run folder's ``trial_*.json`` or
    a committed ``<setup>.jsonl.gz`` (``summarize.load_records``)."""
    from warehouse_experiments.exp2.summarize import load_records

    try:
        records = load_records(source)
    except (OSError, ValueError, KeyError):
        return {}
    return {int(r["seed"]): r for r in records if "error" not in r and "seed" in r}


def trial_events(folder: Path, trial: str) -> list[dict]:
    """The robots' JSON events recorded in the trial's bag ([] without a bag)."""
    bag_dir = folder / "bags" / trial
    if not bag_dir.is_dir():
        return []
    from ros2_lite import bag

    events = []
    for topic, type_name, _stamp, data in bag.iter_messages(bag_dir):
        if not topic.endswith("/help/events"):
            continue
        try:
            events.append(json.loads(bag.deserialize(data, type_name).data))
        except (ValueError, AttributeError):
            continue
    return events


def _truth_need(record: dict) -> bool:
    req = record["spec"]["requester"]
    conflict = reasoning.ConflictInfo("c", record["request"].get("conflict_description", ""),
                                      "pallet", tuple(record["request"]["conflict_cell"]))
    me = reasoning.RobotProfile(req["robot_id"], req["robot_type"], req["capabilities"],
                                tuple(req["start"]))
    return reasoning.TemplateReasoner().need_help(conflict, me).needed


def _truth_can(record: dict, helper: dict) -> bool:
    request = record["request"]
    info = reasoning.RequestInfo(request["request_id"], record["spec"]["requester"]["robot_id"],
                                 request.get("description", ""),
                                 request.get("conflict_description", ""),
                                 tuple(request["conflict_cell"]),
                                 tuple(request.get("required_capabilities", ())))
    me = reasoning.RobotProfile(helper["robot_id"], helper["robot_type"],
                                helper["capabilities"], tuple(helper["start"]))
    ok, _uses, _reason = reasoning._check_can(info, me)
    return ok


def _same_formula(a: str, b: str) -> bool:
    from stl_planner import parser

    try:
        return parser.parse(a) == parser.parse(b)
    except Exception:  # noqa: BLE001 - an unparsable text is simply not the same formula
        return False


def _plan_satisfies(offer: dict, canonical: str, record: dict) -> bool | None:
    """Whether the offer's plan also satisfies the canonical help task (None: cannot tell)."""
    from stl_planner import monitor, parser
    from stl_planner.gridmap import GridMap, default_map_path

    regions = {k: [tuple(c) for c in v] for k, v in offer.get("help_regions", {}).items()}
    if not offer.get("plan") or not regions:
        return None
    try:
        grid = GridMap.load(default_map_path()).with_regions(
            {k: [list(c) for c in v] for k, v in regions.items()})
        formula = parser.parse(canonical, regions=sorted(grid.regions))
        return monitor.satisfies(formula, [tuple(c) for c in offer["plan"]], grid)
    except Exception:  # noqa: BLE001 - reported as unknown, not as a failure
        return None


def _canonical_for(offer: dict) -> str:
    """The canonical help task for this offer's regions (as planning.help_site builds it)."""
    from help_agent import planning

    stl = f"pnp({planning.HELP_REGION}, {planning.DROP_REGION})"
    if planning.REQUESTER_REGION in offer.get("help_regions", {}):
        stl += f" & (~{planning.REQUESTER_REGION} U {planning.DROP_REGION})"
    return stl + f" & {planning.KEEP_OFF_DROP}"


def _summary(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    ordered = sorted(values)
    p95 = ordered[min(len(ordered) - 1, int(round(0.95 * (len(ordered) - 1))))]
    return {"n": len(ordered), "mean": round(statistics.fmean(ordered), 3),
            "median": round(statistics.median(ordered), 3), "p95": round(p95, 3)}


def components(folder: Path, trials: dict[int, dict]) -> dict[str, Any]:
    """Count the component outcomes over ``trials`` (see the module docstring)."""
    need = Counter()
    can = Counter()
    stl = Counter()
    calls: dict[str, list[float]] = {"seconds": [], "queue_seconds": [], "model_seconds": []}
    llm_errors = Counter()
    served_from = Counter()                  # llm_node's prefix_cache field: how each was served
    without_events = 0
    for record in trials.values():
        events = trial_events(folder, record["trial"])
        if not events:
            without_events += 1
        requester = record["spec"]["requester"]["robot_id"]
        truth = _truth_need(record)
        decisions = [e for e in events if e.get("event") == "need_help"
                     and e.get("robot") == requester]
        for e in decisions[:1]:
            source = e.get("source", "?")
            need[source] += 1
            need["match" if bool(e.get("needed")) == truth and source == "llm" else
                 "no_match_or_not_llm"] += 1
        helpers = {h["robot_id"]: h for h in record["spec"]["helpers"]}
        rid = record["request"]["request_id"]
        for e in events:
            if e.get("event") == "can_help" and e.get("request_id") == rid \
                    and e.get("robot") in helpers:
                source = e.get("source", "?")
                can[source] += 1
                truth_can = _truth_can(record, helpers[e["robot"]])
                can["truth_yes" if truth_can else "truth_no"] += 1
                if source == "llm" and bool(e.get("can_help")) == truth_can:
                    can["match"] += 1
            if e.get("event") == "llm":
                for key in calls:
                    if key in e:
                        calls[key].append(float(e[key]))
                served_from[str(e.get("prefix_cache", "")) or "not llm_node"] += 1
                if e.get("error"):
                    llm_errors[str(e["error"]).split(":")[0][:40]] += 1
        for offer in record["offers"]:
            if not offer.get("can_help"):
                continue
            source = offer.get("stl_source", "?")
            stl[source] += 1
            if source == "llm":
                canonical = _canonical_for(offer)
                if _same_formula(offer.get("help_stl", ""), canonical):
                    stl["llm_identical_to_canonical"] += 1
                sat = _plan_satisfies(offer, canonical, record)
                stl[{True: "llm_plan_satisfies_canonical", False: "llm_plan_violates_canonical",
                     None: "llm_plan_unknown"}[sat]] += 1
    return {"trials": len(trials), "trials_without_events": without_events,
            "need_help": dict(need), "can_help": dict(can), "offer_stl": dict(stl),
            "llm_call_seconds": {k: _summary(v) for k, v in calls.items()},
            "llm_served_from": dict(served_from),
            "llm_errors": dict(llm_errors)}


def strategies(trials: dict[int, dict], seeds: Iterable[int]) -> dict[str, Any]:
    from warehouse_experiments.exp2 import core as exp2

    chosen = [trials[s] for s in seeds if s in trials]
    if not chosen:
        return {}
    return vars(exp2.summarize(chosen))


def _pct(n: int, d: int) -> str:
    return f"{n}/{d} ({n / d:.0%})" if d else "0/0"


def markdown(comp: dict[str, Any], llm_s: dict, tpl_s: dict, seeds: int) -> str:
    need, can, stl = comp["need_help"], comp["can_help"], comp["offer_stl"]
    n_need = sum(need.get(k, 0) for k in ("llm", "llm-overruled", "template-fallback"))
    n_can = sum(can.get(k, 0) for k in ("llm", "llm-overruled", "template-fallback"))
    n_stl = sum(stl.get(k, 0) for k in ("llm", "template", "template-fallback"))
    accepted = stl.get("llm", 0)
    lines = [
        f"LLM component table over {comp['trials']} Experiment-2 trials with the LLM backend "
        f"({comp['trials_without_events']} without recorded events).",
        "",
        "| component | decisions | model's answer used and matching the capability ground "
        "truth | overruled by the capability check | no usable answer (template fallback) |",
        "|---|---|---|---|---|",
        f"| need help? (requester) | {n_need} | {_pct(need.get('match', 0), n_need)} | "
        f"{_pct(need.get('llm-overruled', 0), n_need)} | "
        f"{_pct(need.get('template-fallback', 0), n_need)} |",
        f"| can I help? (helpers) | {n_can} | {_pct(can.get('match', 0), n_can)} | "
        f"{_pct(can.get('llm-overruled', 0), n_can)} | "
        f"{_pct(can.get('template-fallback', 0), n_can)} |",
        "",
        "| offer -> STL | offers | share |",
        "|---|---|---|",
        f"| accepted as generated | {accepted} | {_pct(accepted, n_stl)} |",
        f"| invalid, replaced by the canonical task | {stl.get('template', 0)} | "
        f"{_pct(stl.get('template', 0), n_stl)} |",
        f"| planned, did not resolve the conflict, replaced | "
        f"{stl.get('template-fallback', 0)} | {_pct(stl.get('template-fallback', 0), n_stl)} |",
        f"| of the accepted: the canonical formula itself | "
        f"{stl.get('llm_identical_to_canonical', 0)} | "
        f"{_pct(stl.get('llm_identical_to_canonical', 0), accepted)} |",
        f"| of the accepted: plan also satisfies the canonical task | "
        f"{stl.get('llm_plan_satisfies_canonical', 0)} | "
        f"{_pct(stl.get('llm_plan_satisfies_canonical', 0), accepted)} |",
    ]
    if llm_s:
        lines += ["", f"Strategies on the same {seeds} seeds (mean added time in steps; gain "
                  "of `optimal` over the strategy):", "",
                  "| strategy | LLM run | template run |", "|---|---|---|"]
        for name, mean in llm_s["mean_added_time"].items():
            tpl_mean = tpl_s.get("mean_added_time", {}).get(name) if tpl_s else None
            gain = llm_s["gain_over"].get(name)
            tpl_gain = tpl_s.get("gain_over", {}).get(name) if tpl_s else None
            left = f"{mean:.2f}" + (f", gain {gain:.0%}" if gain is not None else "")
            right = "—" if tpl_mean is None else (
                f"{tpl_mean:.2f}" + (f", gain {tpl_gain:.0%}" if tpl_gain is not None else ""))
            lines.append(f"| {name} | {left} | {right} |")
    secs = comp["llm_call_seconds"]
    if secs["seconds"].get("n"):
        lines += ["", "LLM calls: " + ", ".join(
            f"{k.replace('_', ' ')} median {v['median']} s (p95 {v['p95']} s, n={v['n']})"
            for k, v in secs.items() if v.get("n"))]
    served = comp.get("llm_served_from") or {}
    if served:
        total = sum(served.values())
        lines += ["", "How llm_node served them: " + ", ".join(
            f"{k} {v}/{total}" for k, v in sorted(served.items(), key=lambda kv: -kv[1]))
            + " (memo: an identical greedy request, another helper's or an earlier trial's,"
            " was already answered)"]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="llm_components", description=__doc__.split("\n")[0])
    ap.add_argument("--llm", type=Path, required=True, help="Experiment-2 run with the LLM")
    ap.add_argument("--template", type=Path, default=None,
                    help="template run on the same seeds (for the strategy comparison): a "
                         "run folder or a committed .jsonl.gz")
    ap.add_argument("--out", type=Path, default=None, help="write components.{json,md} here")
    args = ap.parse_args(argv)
    llm_trials = load_trials(args.llm)
    if not llm_trials:
        print(f"llm_components: no complete trial records in {args.llm}", file=sys.stderr)
        return 1
    comp = components(args.llm, llm_trials)
    tpl_trials = load_trials(args.template) if args.template else {}
    seeds = sorted(s for s in llm_trials if not tpl_trials or s in tpl_trials)
    llm_s = strategies(llm_trials, seeds)
    tpl_s = strategies(tpl_trials, seeds) if tpl_trials else {}
    text = markdown(comp, llm_s, tpl_s, len(seeds))
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "components.json").write_text(json.dumps(
            {"components": comp, "strategies_llm": llm_s, "strategies_template": tpl_s,
             "seeds": seeds, "llm_run": str(args.llm),
             "template_run": str(args.template) if args.template else None}, indent=1))
        (args.out / "components.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
