"""Experiment 2's summary, regenerated from committed trial records by one command.

``scripts/summarize_trials`` reads every ``docs/results/exp2/<setup>.jsonl.gz`` (one trial
record per line, as the trial runner or ``exp2.pricing`` wrote them), re-decides every
selection rule on the recorded answers (``exp2.strategies``), executes every feasible offer in
the simulator core (``exp2.execute``), checks the ROS-path realised times of the awarded help,
and writes ``summary.md``, ``summary.json`` and ``fig3_added_time.png``.

``scripts/summarize_trials --pack results/exp2 --as ros_h80`` packs a results folder's
``trial_*.json`` into ``docs/results/exp2/ros_h80.jsonl.gz`` first.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import statistics
import sys
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from help_common.files import write_atomic
from stl_planner.gridmap import GridMap, default_map_path
from warehouse_experiments.exp2 import execute, stats, strategies

#: The set-ups, in the order of the report; the first one present is the headline.
SETUPS: dict[str, str] = {
    "ros_h80": "ROS fleet, H = 80, drop site by the robots' rules (headline)",
    "ros_h50": "ROS fleet, H = 50, drop site by the robots' rules",
    "core_h80_rules": "plain core, H = 80, drop site by the robots' rules",
    "core_h80_adjacent": "plain core, H = 80, paper's adjacent free cell x_adj",
    "core_h50_rules": "plain core, H = 50, drop site by the robots' rules",
    "core_h50_adjacent": "plain core, H = 50, paper's adjacent free cell x_adj",
}
DEFAULT_DIR = Path("docs/results/exp2")


# ------------------------------------------------------------------------------ records

def load_records(source: Path) -> list[dict]:
    """Trial records of a ``.jsonl.gz`` / ``.jsonl`` file or a folder's ``trial_*.json``."""
    if source.is_dir():
        records = [json.loads(p.read_text()) for p in sorted(source.glob("trial_*.json"))]
    elif source.suffix == ".jsonl":
        records = [json.loads(line) for line in source.read_text().splitlines() if line.strip()]
    else:
        with gzip.open(source, "rt") as f:
            records = [json.loads(line) for line in f if line.strip()]
    return sorted(records, key=lambda r: r["seed"])


def write_atomic_bytes(path: Path, data: bytes) -> None:
    write_atomic(path, data)


def pack(records: Sequence[Mapping], path: Path) -> None:
    """Records as gzip-compressed JSON lines (mtime 0, so equal records give equal bytes)."""
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
    write_atomic_bytes(path, gzip.compress(text.encode(), mtime=0))


# ------------------------------------------------------------------------------ analysis

def _executable(realised: Mapping[str, execute.Realised], helper: str) -> bool:
    r = realised.get(helper)
    return r is None or r.matches


def invalid_reason(record: Mapping) -> str:
    """Why a trial record must stay out of the figures ('' when it is valid).

    A record with an ``error`` failed to run or was marked invalid by the runner; one in
    which not every helper of its spec answered (offer or decline) would judge the rules on
    fewer offers than the trial had, a silent bias (issue #27), whoever wrote it.
    """
    if "error" in record:
        return str(record["error"])
    helpers = [h["robot_id"] for h in record.get("spec", {}).get("helpers", [])]
    answered = {o["helper"] for o in record.get("offers", [])}
    missing = [h for h in helpers if h not in answered]
    return f"invalid: no answer from {', '.join(missing)}" if missing else ""


def analyse(records: Sequence[Mapping], grid: GridMap, *, execute_offers: bool = True,
            resamples: int = stats.DEFAULT_RESAMPLES) -> dict[str, Any]:
    """Every figure of the report for one set-up (JSON-able); failed and invalid trials are
    counted and listed (``errors``, ``failed``), never part of a figure."""
    reasons = {id(r): invalid_reason(r) for r in records}
    good = [r for r in records if not reasons[id(r)]]
    answers = sum(len(r["offers"]) for r in good)
    declines = sum(1 for r in good for o in r["offers"] if not o["can_help"])
    with_offers = [r for r in good if any(o["can_help"] for o in r["offers"])]
    nearest_declined = sum(1 for r in with_offers if strategies.nearest_declined(
        r["offers"], tuple(r["spec"]["help_site"]), grid.distance))
    choices = [strategies.choose_all(r["offers"], tuple(r["spec"]["help_site"]), grid.distance)
               for r in with_offers]
    out: dict[str, Any] = {
        "trials": len(records), "errors": len(records) - len(good),
        "failed": [{"seed": r.get("seed"), "error": reasons[id(r)]} for r in records
                   if reasons[id(r)]],
        "trials_with_offers": len(with_offers), "answers": answers, "declines": declines,
        "nearest_declined": nearest_declined,
        "horizon": sorted({r["spec"]["horizon"] for r in good}),
        "solve_seconds": _solve_times(good),
        "rules": _rules(choices, resamples),
    }
    if execute_offers:
        realised = [execute.execute_trial(grid, r) for r in with_offers]
        out["execution"] = _execution(choices, realised)
        # extension: the rules once more, non-executable offers counted as declines
        filtered = []
        for r, real in zip(with_offers, realised, strict=True):
            offers = [dict(o, can_help=o["can_help"] and _executable(real, o["helper"]))
                      for o in r["offers"]]
            if any(o["can_help"] for o in offers):
                filtered.append(strategies.choose_all(offers, tuple(r["spec"]["help_site"]),
                                                      grid.distance))
        out["rules_executable_only"] = _rules(filtered, resamples)
        out["trials_with_executable_offers"] = len(filtered)
        # the picker's realised wait in the ROS trials against the steps until the pallet is
        # lifted off x_c in the core's execution of the same awarded offer
        waits = [(r["realised"]["requester_wait"], real[r["awarded"]].passable)
                 for r, real in zip(with_offers, realised, strict=True)
                 if r.get("realised") and r["awarded"] in real]
        if waits:
            out["requester_wait_vs_lift"] = {
                "trials": len(waits), "equal": sum(1 for a, b in waits if a == b),
                "differences": dict(Counter(str(a - b) for a, b in waits
                                            if a is not None and b is not None))}
    ros = [r.get("realised") for r in good if r.get("realised")]
    if ros:
        out["ros_awarded"] = {
            "executed": len(ros),
            "matches": sum(1 for x in ros if x["matches"]),
            "tau_help_equal": sum(1 for x in ros if x["tau_help_world"] == x["tau_help"]),
            "tau_new_equal": sum(1 for x in ros if x["tau_new_realised"] == x["tau_new"]),
            "requester_wait_minus_tau_help": dict(Counter(
                str(x["requester_wait"] - x["tau_help"]) for x in ros
                if x.get("requester_wait") is not None)),
            "mismatched_seeds": [r["seed"] for r in good
                                 if r.get("realised") and not r["realised"]["matches"]],
        }
    return out


def _solve_times(records: Sequence[Mapping]) -> dict[str, float]:
    times = sorted(o["solve_seconds"] for r in records for o in r["offers"] if o["can_help"])
    if not times:
        return {}
    return {"n": len(times), "median": statistics.median(times),
            "p95": stats.percentile(times, 0.95), "ties_with_another_offer": sum(
                1 for r in records for o in r["offers"] if o["can_help"] and sum(
                    1 for p in r["offers"] if p["can_help"]
                    and p["solve_seconds"] == o["solve_seconds"]) > 1)}


def _rules(choices: Sequence[Mapping[str, strategies.Choice]], resamples: int) -> dict:
    out = {}
    for rule in strategies.RULE_NAMES:
        ok = [c for c in choices if not c[rule].failed]
        pairs = [(c["optimal"].cost, c[rule].cost) for c in ok]
        boot = dict(resamples=resamples)
        coincide = [(c[rule].same_robot, c[rule].equal_cost) for c in choices]
        out[rule] = {
            "label": strategies.LABELS[rule],
            "paper_rule": rule in ("optimal", "h1_path", "h2_solve"),
            "n": len(ok), "failed": len(choices) - len(ok),
            "mean": stats.bootstrap([h for _, h in pairs], stats.mean, **boot).as_dict(),
            "median": statistics.median([h for _, h in pairs]) if pairs else math.nan,
            "gain_h": stats.bootstrap(pairs, stats.gain_h, **boot).as_dict(),
            "gain_o": stats.bootstrap(pairs, stats.gain_o, **boot).as_dict(),
            "ratio": stats.bootstrap(pairs, stats.ratio, **boot).as_dict(),
            "same_robot": stats.bootstrap(coincide, stats.mean_of(0), **boot).as_dict(),
            "equal_cost": stats.bootstrap(coincide, stats.mean_of(1), **boot).as_dict(),
            "values": [h for _, h in pairs],
        }
    return out


def _execution(choices: Sequence[Mapping[str, strategies.Choice]],
               realised: Sequence[Mapping[str, execute.Realised]]) -> dict:
    """Per rule: how many executed choices realised exactly the offered tau_help and tau_new."""
    out: dict[str, Any] = {}
    causes: Counter = Counter()
    for real in realised:
        for r in real.values():
            for p in r.problems:
                causes[p.split(":")[0]] += 1
    for rule in strategies.RULE_NAMES:
        executed = matched = 0
        for c, real in zip(choices, realised, strict=True):
            helpers = list(real) if rule == "random" else (
                [c[rule].helper] if c[rule].helper else [])
            for h in helpers:
                executed += 1
                matched += int(real[h].matches)
        out[rule] = {"executed": executed, "matches": matched}
    all_offers = [r for real in realised for r in real.values()]
    out["all_offers"] = {
        "executed": len(all_offers), "matches": sum(1 for r in all_offers if r.matches),
        "tau_help_world_equal": sum(1 for r in all_offers if r.tau_help_world == r.tau_help),
        "tau_help_monitor_equal": sum(1 for r in all_offers
                                      if r.tau_help_monitor == r.tau_help),
        "tau_new_equal": sum(1 for r in all_offers if r.tau_new_realised == r.tau_new),
        "helper_blocked": sum(1 for r in all_offers if r.helper_blocked_steps),
        "passable_before_tau_help": dict(Counter(
            str(r.tau_help - r.passable) for r in all_offers if r.passable is not None)),
        "problems": dict(causes),
    }
    return out


# ------------------------------------------------------------------------------ report

def _est(d: Mapping, percent: bool = False) -> str:
    return stats.Estimate(d["value"], d["low"], d["high"], d["n"]).fmt(percent=percent)


def rules_table(rules: Mapping[str, Mapping], names: Sequence[str], paper: bool) -> list[str]:
    head = ("| rule | n (failed) | mean added time [95% CI] | median | gain (h−o)/h | "
            "gain (h−o)/o | mean of per-trial (h−o)/h | same robot as optimal | "
            "equal cost to optimal |")
    rows = [head, "|" + "---|" * 9]
    for name in names:
        r = rules[name]
        gain = "—" if name == "optimal" else _est(r["gain_h"], True)
        if paper and name in strategies.PAPER_GAIN:
            gain += f" (paper: {strategies.PAPER_GAIN[name]:.0%})"
        coincide = "—" if name == "optimal" else _est(r["same_robot"], True)
        equal = "—" if name == "optimal" else _est(r["equal_cost"], True)
        if paper and name in strategies.PAPER_COINCIDENCE:
            equal += f" (paper: {strategies.PAPER_COINCIDENCE[name]:.0%})"
        rows.append(
            f"| {r['label']} | {r['n']} ({r['failed']}) | {_est(r['mean'])} | "
            f"{r['median']:.1f} | {gain} | "
            f"{'—' if name == 'optimal' else _est(r['gain_o'], True)} | "
            f"{'—' if name == 'optimal' else _est(r['ratio'], True)} | {coincide} | {equal} |")
    return rows


PAPER_RULES = ("optimal", "h1_path", "h2_solve")
EXTENSION_RULES = ("h1_manhattan", "h1_euclid", "h1_strict", "h2_arrival", "random")


def markdown(analyses: Mapping[str, Mapping]) -> str:
    """The whole report: headline set-up in full, then the sensitivity overview."""
    lines: list[str] = []
    for i, (setup, a) in enumerate(analyses.items()):
        title = SETUPS.get(setup, setup)
        if i and len(analyses) > 1:
            lines.append(f"\n#### {title}\n")
        else:
            lines.append(f"#### {title}\n")
        lines.append(
            f"{a['trials']} trials ({a['errors']} failed to run or invalid), "
            f"{a['trials_with_offers']} with "
            f"a feasible offer; {a['declines']} of {a['answers']} answers were declines; in "
            f"{a['nearest_declined']} trials the nearest forklift declined.\n")
        if a.get("stopped"):
            lines.append(f"**The run stopped early**: {a['stopped']}.\n")
        failed = a.get("failed") or []
        if failed:
            shown = "; ".join(f"seed {f['seed']}: {f['error']}" for f in failed[:10])
            more = f"; and {len(failed) - 10} more" if len(failed) > 10 else ""
            lines.append(f"Failed or invalid trials (left out of every figure): {shown}{more}.\n")
        lines.append("Paper's rules (paper's figures in brackets; the paper gives no "
                     "intervals and does not say which gain formula it uses):\n")
        lines += rules_table(a["rules"], PAPER_RULES, paper=True)
        lines.append("\nBaselines and variants (extensions, not in the paper):\n")
        lines += rules_table(a["rules"], EXTENSION_RULES, paper=False)
        ex = a.get("execution")
        if ex:
            allx = ex["all_offers"]
            lines.append(
                f"\nExecuted in the simulator core: {allx['executed']} feasible offers (every "
                f"rule's choice is one of them); realised = offered for {allx['matches']} "
                f"(tau_help by the world's pallet: {allx['tau_help_world_equal']}, by the "
                f"monitor: {allx['tau_help_monitor_equal']}; tau_new: "
                f"{allx['tau_new_equal']}); helper blocked on its own plan in "
                f"{allx['helper_blocked']}. Problems: {allx['problems'] or 'none'}.\n")
            lines.append("| rule | executed choices | realised = offered |")
            lines.append("|---|---|---|")
            for rule in strategies.RULE_NAMES:
                e = ex[rule]
                lines.append(f"| {strategies.LABELS[rule]} | {e['executed']} | {e['matches']} |")
            if a.get("rules_executable_only"):
                lines.append(
                    f"\nThe rules again with non-executable offers counted as declines "
                    f"(extension; {a['trials_with_executable_offers']} trials with an "
                    f"executable offer):\n")
                lines += rules_table(a["rules_executable_only"],
                                     PAPER_RULES + EXTENSION_RULES, paper=False)
        ros = a.get("ros_awarded")
        if ros:
            lines.append(
                f"\nROS path, awarded help executed by the real nodes: {ros['executed']} "
                f"trials, realised = offered in {ros['matches']} (tau_help: "
                f"{ros['tau_help_equal']}, tau_new: {ros['tau_new_equal']}); mismatched "
                f"seeds: {ros['mismatched_seeds'] or 'none'}. Picker's realised wait (steps "
                f"it stood after the award) minus tau_help: "
                f"{ros['requester_wait_minus_tau_help']}.")
        wait = a.get("requester_wait_vs_lift")
        if wait:
            lines.append(
                f"\nThe picker's realised wait (steps it stood before driving on) equals the "
                f"steps until the pallet is lifted off x_c in the core's execution of the same "
                f"offer in {wait['equal']} of {wait['trials']} trials (differences: "
                f"{wait['differences']}); it is shorter than tau_help, which also counts "
                f"carrying the pallet to the drop site.")
    if len(analyses) > 1:
        lines.append("\n#### Sensitivity overview (paper's rules)\n")
        lines.append("| set-up | trials with offer | declines / answers | optimal mean | "
                     "gain over H1 (h−o)/h | over H2 (h−o)/h | H1 equal cost | "
                     "H2 equal cost |")
        lines.append("|" + "---|" * 8)
        for setup, a in analyses.items():
            r = a["rules"]
            lines.append(
                f"| {SETUPS.get(setup, setup)} | {a['trials_with_offers']} | "
                f"{a['declines']} / {a['answers']} | {_est(r['optimal']['mean'])} | "
                f"{_est(r['h1_path']['gain_h'], True)} | {_est(r['h2_solve']['gain_h'], True)} "
                f"| {_est(r['h1_path']['equal_cost'], True)} | "
                f"{_est(r['h2_solve']['equal_cost'], True)} |")
    return "\n".join(lines)


def plot_added_time(analysis: Mapping, path: Path) -> None:
    """Fig. 3 of the paper: added time per rule (box) with the mean and its 95% interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in PAPER_RULES + EXTENSION_RULES if analysis["rules"][n]["values"]]
    data = [analysis["rules"][n]["values"] for n in names]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.boxplot(data, tick_labels=names, showmeans=False)
    for i, n in enumerate(names, start=1):
        m = analysis["rules"][n]["mean"]
        ax.errorbar([i + 0.25], [m["value"]], yerr=[[m["value"] - m["low"]],
                                                     [m["high"] - m["value"]]],
                    fmt="o", color="tab:red", capsize=3, markersize=4)
    ax.axvline(3.5, color="0.6", linestyle=":")
    ax.set_ylabel("added time tau_help + tau_new (steps)")
    ax.set_title(f"Experiment 2: {analysis['trials_with_offers']} trials "
                 "(red: mean, bootstrap 95% CI; right of the line: extensions)", fontsize=8)
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _strip(analysis: Mapping) -> dict:
    """The analysis without the per-trial value lists (those are in the records)."""
    out = dict(analysis)
    for key in ("rules", "rules_executable_only"):
        if key in out:
            out[key] = {k: {kk: vv for kk, vv in v.items() if kk != "values"}
                        for k, v in out[key].items()}
    return out


def _analyse_file(job: tuple[Path, bool, int]) -> dict[str, Any]:
    path, execute_offers, resamples = job
    analysis = analyse(load_records(path), GridMap.load(default_map_path()),
                       execute_offers=execute_offers, resamples=resamples)
    print(f"{path.name}: {analysis['trials']} trials", file=sys.stderr)
    return analysis


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="summarize_trials",
        description="Regenerate Experiment 2's summary from the committed trial records.")
    parser.add_argument("--records", type=Path, default=DEFAULT_DIR,
                        help="folder with <setup>.jsonl.gz (default docs/results/exp2)")
    parser.add_argument("--out", type=Path, default=None, help="default: --records")
    parser.add_argument("--pack", type=Path, default=None,
                        help="first pack this results folder's trial_*.json ...")
    parser.add_argument("--as", dest="as_name", default=None, help="... as <records>/NAME.jsonl.gz")
    parser.add_argument("--no-execute", action="store_true",
                        help="skip executing the offers in the simulator core")
    parser.add_argument("--resamples", type=int, default=stats.DEFAULT_RESAMPLES)
    parser.add_argument("--jobs", type=int, default=2, help="set-ups analysed in parallel")
    args = parser.parse_args(argv)
    out = args.out or args.records
    if args.pack is not None:
        if not args.as_name:
            parser.error("--pack needs --as NAME")
        records = load_records(args.pack)
        pack(records, args.records / f"{args.as_name}.jsonl.gz")
        print(f"packed {len(records)} records into {args.records / args.as_name}.jsonl.gz")
    files = {p.name.removesuffix(".jsonl.gz"): p for p in args.records.glob("*.jsonl.gz")}
    order = [s for s in SETUPS if s in files] + sorted(s for s in files if s not in SETUPS)
    if not order:
        print(f"summarize_trials: no *.jsonl.gz records in {args.records}", file=sys.stderr)
        return 1
    jobs = [(files[s], not args.no_execute, args.resamples) for s in order]
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.jobs) as pool:
            results = list(pool.map(_analyse_file, jobs))
    else:
        results = [_analyse_file(job) for job in jobs]
    analyses = dict(zip(order, results, strict=True))
    text = markdown(analyses)
    write_atomic_bytes(out / "summary.md", (text + "\n").encode())
    write_atomic_bytes(out / "summary.json", json.dumps(
        {k: _strip(v) for k, v in analyses.items()}, indent=1).encode())
    plot_added_time(analyses[order[0]], out / "fig3_added_time.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
