"""Fault benchmark: Experiment-2 trials through the real nodes, each with one injected fault.

    scripts/bench_faults --trials 50 --seed 1 [--out results/faults] [--forklifts 6]

Per seeded trial one fault, drawn at random, hits a random protocol phase:

* ``helper_kill_before_commit``: SIGKILL a forklift right after it sent a feasible offer;
* ``helper_kill_after_commit``: SIGKILL the forklift right after its COMMITTED ack;
* ``requester_kill_restart``: SIGKILL the picker right after its request, restart it and give
  it its trial set-up again (as a fleet manager would after a respawn);
* ``planner_worker_kill``: SIGKILL one solver process of the planner while helpers plan;
* ``duplicating_relay``: every confirmation and ack of the trial is re-published twice, late;
* ``malformed_flood``: hundreds of malformed requests, offers, confirmations and acks.

Killed robots are restarted by the benchmark (the fleet launcher's supervision does the same
with ``scripts/launch_fleet.sh``) and re-configured for the trial. Per trial the record says
whether the conflict was cleared, which processes crashed on their own (not counting the killed
ones), the most helpers committed to the request at once, whether the requester is still blocked
at the end, and the recovery time (fault -> the next COMMITTED of a surviving helper; for faults
that hit no commitment, fault -> the first COMMITTED after it). Records are appended to
``faults.jsonl`` as they come (a rerun skips finished seeds); the table goes to ``summary.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FAULTS = ("helper_kill_before_commit", "helper_kill_after_commit", "requester_kill_restart",
          "planner_worker_kill", "duplicating_relay", "malformed_flood")
#: faults after which the conflict is expected to be cleared only by a helper other than the
#: one hit (the hit one is excluded while it restarts)
KILLS = {"helper_kill_before_commit", "helper_kill_after_commit", "requester_kill_restart",
         "planner_worker_kill"}


@dataclass
class FaultRecord:
    """What one trial with one fault produced."""

    seed: int
    fault: str
    injected: bool = False
    target: str = ""
    cleared: bool = False
    capable_helper_survived: bool = True
    crashed: list[str] = field(default_factory=list)
    max_committed: int = 0
    blocked_at_end: bool = False
    recovery_seconds: float | None = None
    error: str = ""
    seconds: float = 0.0


def _children(pid: int) -> list[int]:
    """Child pids of ``pid`` (from /proc; empty where it is not available)."""
    found: list[int] = []
    task_dir = Path(f"/proc/{pid}/task")
    try:
        for task in task_dir.iterdir():
            text = (task / "children").read_text().split()
            found += [int(t) for t in text]
    except OSError:
        return []
    return found


class FaultInjector:
    """Watches one trial's messages from the experiment's client thread and injects the fault."""

    def __init__(self, bench: FaultBench, fault: str, rng: random.Random) -> None:
        self.bench = bench
        self.fault = fault
        self.rng = rng
        self.record_target = ""
        self.injected_at: float | None = None
        self.killed: set[str] = set()
        self.max_committed = 0
        self.since = time.monotonic()     # messages of earlier trials are not this trial's
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    # -- watching ---------------------------------------------------------------------------

    def _committed_now(self) -> int:
        """Helpers whose state says they are committed to the picker's current request."""
        client = self.bench.client
        with client.lock:
            states = dict(client.states)
            requests = [m.request_id for t, m in client.requests
                        if t >= self.since and m.requester_id == self.bench.requester]
        if not requests:
            return 0
        rid = requests[-1]
        return sum(1 for robot, s in states.items()
                   if robot != self.bench.requester and robot not in self.killed
                   and s.busy and s.current_request_id == rid)

    def _trigger(self) -> tuple[str, Any] | None:
        """``(target, detail)`` once the fault's phase is reached."""
        from help_msgs.msg import HelpAck

        client = self.bench.client
        since = self.since
        with client.lock:
            requests = [m for t, m in client.requests
                        if t >= since and m.requester_id == self.bench.requester]
            mine = {m.request_id for m in requests}
            # only answers to this trial's request: a late duplicate of an earlier trial's
            # ack (a re-sent or relayed one) must not trigger the fault during the set-up
            offers = [m for t, m in client.offers
                      if t >= since and m.can_help and m.request_id in mine]
            commits = [a for t, a in client.acks
                       if t >= since and a.result == HelpAck.COMMITTED and a.request_id in mine]
        if self.fault == "helper_kill_before_commit" and offers:
            return offers[0].helper_id, None
        if self.fault == "helper_kill_after_commit" and commits:
            return commits[0].helper_id, None
        if self.fault in ("requester_kill_restart", "planner_worker_kill",
                          "duplicating_relay", "malformed_flood") and requests:
            return self.bench.requester, requests[0]
        return None

    def _run(self) -> None:
        while not self._stop.is_set():
            self.max_committed = max(self.max_committed, self._committed_now())
            if self.injected_at is None:
                hit = self._trigger()
                if hit is not None:
                    self.injected_at = time.monotonic()
                    self.record_target = hit[0]
                    try:
                        self._inject(hit[0])
                    except Exception as exc:  # noqa: BLE001 - report, do not kill the bench
                        self.bench.say(f"injecting {self.fault} failed: {exc}")
            self._stop.wait(0.02)

    # -- faults -----------------------------------------------------------------------------

    def _inject(self, target: str) -> None:
        if self.fault in ("helper_kill_before_commit", "helper_kill_after_commit"):
            self.killed.add(target)
            self.bench.kill(target)
            self.bench.restart_robot_later(target, delay=1.0)
        elif self.fault == "requester_kill_restart":
            self.killed.add(target)
            self.bench.kill(target)
            self.bench.restart_robot_later(target, delay=0.5)
        elif self.fault == "planner_worker_kill":
            workers = _children(self.bench.pid_of("planner"))
            if workers:
                os.kill(self.rng.choice(workers), signal.SIGKILL)
                self.record_target = f"planner worker ({len(workers)} workers)"
        elif self.fault == "duplicating_relay":
            self.bench.start_relay()
        elif self.fault == "malformed_flood":
            self.bench.flood(seconds=3.0)


class FaultBench:
    """Drives an Experiment-2 fleet (``exp2.trial_runner.Experiment``) through faulty trials."""

    def __init__(self, out_dir: Path, *, forklifts: int, bidding_window: float,
                 horizon: int, domain_id: int) -> None:
        from warehouse_experiments.exp2 import trial_runner as tr

        self.tr = tr
        self.out_dir = out_dir
        self.experiment = tr.Experiment(out_dir, n_forklifts=forklifts,
                                        bidding_window=bidding_window, horizon=horizon,
                                        record_bags=False, domain_id=domain_id,
                                        # one award wait covers a re-auction; after a
                                        # requester restart the bench drives on itself
                                        award_timeout=3 * bidding_window + 15.0,
                                        # steps at a robot's pace, not as fast as the
                                        # service answers: a killed robot's plan must not
                                        # finish before the simulator can tell it died
                                        step_pause=0.1)
        self.client = self.experiment.client
        self.requester = tr.REQUESTER
        # a restarted requester asks anew (a new request id): the runner's wait for the award
        # of its old request ends as soon as it is back, and the bench drives the trial on
        self._requester_back = threading.Event()
        self.experiment.abandon_award = self._requester_back.is_set
        self.bidding_window = bidding_window
        self._trial_params: dict[str, dict[str, Any]] = {}
        self._relay_on = False
        self._relay_subs: list[Any] = []
        self._timers: list[threading.Timer] = []
        self.killed_pids: set[int] = set()
        self._flood_pubs: list[tuple[type, Any]] = []
        self._make_fault_endpoints()

    def say(self, text: str) -> None:
        print(f"[bench_faults] {text}", flush=True)

    # -- processes --------------------------------------------------------------------------

    def _entry(self, name: str) -> int:
        for i, (spec, _proc) in enumerate(self.experiment.processes.running):
            if spec.name == name:
                return i
        raise KeyError(name)

    def pid_of(self, name: str) -> int:
        return self.experiment.processes.running[self._entry(name)][1].pid

    def kill(self, name: str) -> None:
        proc = self.experiment.processes.running[self._entry(name)][1]
        self.killed_pids.add(proc.pid)
        proc.kill()
        proc.wait(timeout=10)

    def restart_robot_later(self, name: str, delay: float) -> None:
        timer = threading.Timer(delay, self._restart_robot, args=(name,))
        timer.daemon = True
        self._timers.append(timer)
        timer.start()

    def _restart_robot(self, name: str) -> None:
        index = self._entry(name)
        spec, old = self.experiment.processes.running[index]
        log = open(self.out_dir / "logs" / f"{name}.log", "a")  # noqa: SIM115
        # the fleet's own environment: domain, auth mode and keystore (a respawned robot that
        # did not sign would be dropped by everyone)
        env = self.experiment.processes.env
        proc = subprocess.Popen(spec.argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)
        self.experiment.processes.running[index] = (spec, proc)
        # a respawned robot starts from its launch parameters: give it the trial set-up
        # again, from where it stands (the simulator's ground truth)
        params = dict(self._trial_params.get(name) or {})
        robot = self.experiment.world_robot(name)
        if params and robot is not None:
            params["start_cell"] = [int(robot.cell.x), int(robot.cell.y)]
        if params:
            deadline = time.monotonic() + 90       # a robot starts slowly on a loaded machine
            while time.monotonic() < deadline:
                try:
                    # short calls: until discovery drops the killed process, a call can go to
                    # its dead service and is never answered
                    self.client.set_params(name, call_timeout=3.0, **params)
                    break
                except (TimeoutError, RuntimeError):
                    time.sleep(0.5)
        if name == self.requester:
            self._requester_back.set()

    def crashed(self) -> list[str]:
        return [spec.name for spec, proc in self.experiment.processes.running
                if proc.poll() is not None and proc.pid not in self.killed_pids]

    # -- message faults ---------------------------------------------------------------------

    def _make_fault_endpoints(self) -> None:
        """Publishers and relay subscriptions, created once: entities must not be created or
        destroyed from the injector thread while the client's executor waits on them."""
        from help_common import names
        from help_common.qos import PROTOCOL_QOS
        from help_msgs.msg import HelpAck, HelpConfirmation, HelpOffer, HelpRequest

        node = self.client.node
        self._flood_pubs = [(HelpRequest, node.create_publisher(
            HelpRequest, names.HELP_REQUESTS, PROTOCOL_QOS))]
        for robot in self.experiment.robot_ids:
            for msg_type, topic in ((HelpOffer, names.OFFERS), (HelpAck, names.ACKS),
                                    (HelpConfirmation, names.CONFIRMATIONS)):
                full = names.robot_topic(robot, topic)
                pub = node.create_publisher(msg_type, full, PROTOCOL_QOS)
                self._flood_pubs.append((msg_type, pub))
                if msg_type is HelpOffer:
                    continue

                def relay(msg, pub=pub) -> None:
                    if not self._relay_on:
                        return
                    for delay in (0.2, 0.6):
                        t = threading.Timer(delay, pub.publish, args=(msg,))
                        t.daemon = True
                        t.start()

                self._relay_subs.append(node.create_subscription(msg_type, full, relay,
                                                                 PROTOCOL_QOS))

    def start_relay(self) -> None:
        """Re-publish every confirmation and ack twice, 0.2 s and 0.6 s late."""
        self._relay_on = True

    def stop_relay(self) -> None:
        self._relay_on = False

    def flood(self, seconds: float) -> None:
        """Malformed protocol messages on every robot's inboxes and the request broadcast."""
        from help_msgs.msg import HelpAck, HelpConfirmation, HelpOffer, HelpRequest

        pubs = self._flood_pubs
        bad_ids = ["x/y", "", "a" * 300, "../etc", "bad id", "9lives", "__x"]
        rng = random.Random(0)
        end = time.monotonic() + seconds
        sent = 0
        while time.monotonic() < end:
            for msg_type, pub in pubs:
                msg = msg_type()
                # bad ids everywhere, real ones only where they address a real inbox; request
                # ids never collide with genuine ones (the observer tells them apart)
                msg.request_id = rng.choice(bad_ids) + "-flood"
                if hasattr(msg, "requester_id"):
                    msg.requester_id = rng.choice(bad_ids)
                if hasattr(msg, "helper_id"):
                    msg.helper_id = rng.choice(bad_ids + list(self.experiment.robot_ids))
                if isinstance(msg, HelpOffer):
                    msg.can_help = True
                    msg.tau_help = rng.choice([-5, -2**31, 2**31 - 1])
                    msg.solve_seconds = math.nan
                if isinstance(msg, HelpConfirmation):
                    msg.decision = rng.choice([0, 7, 255])
                    msg.sequence = 2**32 - 1
                if isinstance(msg, HelpAck):
                    msg.result = rng.choice([0, 9, 255])
                if isinstance(msg, HelpRequest):
                    msg.conflict_cell.x = rng.choice([-1, 10**6])
                    msg.bidding_window = math.inf
                    msg.description = "z" * 5000
                pub.publish(msg)
                sent += 1
            time.sleep(0.01)
        self.say(f"flood: {sent} malformed messages in {seconds:g} s")

    # -- one trial --------------------------------------------------------------------------

    def run_trial(self, seed: int, fault: str) -> FaultRecord:
        from warehouse_experiments.exp2 import core as exp2

        record = FaultRecord(seed=seed, fault=fault)
        rng = random.Random(seed * 7919 + 13)
        spec = exp2.generate_trial(self.experiment.grid, seed, horizon=self.experiment.horizon)
        self._trial_params = {r.robot_id: {"map_file": str(self.out_dir / "maps" /
                                                           f"trial_{seed:06d}.yaml"),
                                           "start_cell": list(r.start), "tasks": list(r.tasks),
                                           "capabilities": r.capabilities,
                                           "robot_type": r.robot_type}
                              for r in [spec.requester, *spec.helpers]}
        self._requester_back.clear()
        injector = FaultInjector(self, fault, rng)
        started = time.monotonic()
        injector.start()
        cleared_at = None
        try:
            try:
                trial = self.experiment.run_trial(spec, ["optimal"])
                record.cleared = bool(trial.get("cleared"))
            except Exception as exc:  # noqa: BLE001 - a failed trial is a result, not a crash
                record.error = f"{type(exc).__name__}: {exc}"
            if record.cleared:
                cleared_at = time.monotonic()
            # Drive on until the conflict is cleared and the picker no longer blocked: after a
            # fault the award the runner waited for may be void (a killed winner, a restarted
            # picker asking anew), and the helper reports COMPLETED only at its drop site.
            done, why = self._drive_until_settled(spec)
            if done and not record.cleared:
                record.cleared, record.error, cleared_at = True, "", time.monotonic()
            elif not done and not record.error:
                record.error = why
        finally:
            injector.stop()
            self.stop_relay()
        record.injected = injector.injected_at is not None
        record.target = injector.record_target
        record.max_committed = injector.max_committed
        record.recovery_seconds = self._recovery(injector, cleared_at)
        state = self.client.states.get(self.requester)
        record.blocked_at_end = state is not None and state.status == "blocked"
        for timer in self._timers:
            timer.join(timeout=100)
        self._timers.clear()
        record.crashed = self.crashed()
        for name in record.crashed:          # keep the fleet whole for the next trial
            self._restart_robot(name)
        record.seconds = round(time.monotonic() - started, 2)
        return record

    def _drive_until_settled(self, spec) -> tuple[bool, str]:
        """Step the simulator, paced so that auctions run in wall time, until the pallet is off
        the help site, the picker is at its goal and not blocked; at most ``max_steps`` steps
        and a wall-clock budget of a few bidding windows beyond them."""
        exp = self.experiment
        goal = tuple(spec.requester.regions[f"{self.requester}_goal"][0])
        deadline = time.monotonic() + 4 * self.bidding_window + 0.25 * exp.max_steps
        steps = 0
        try:
            while True:
                picker = exp.world_robot(self.requester)
                moved = exp.pallet_cell("blocker") not in (None, tuple(spec.help_site))
                at_goal = picker is not None and (picker.cell.x, picker.cell.y) == goal
                state = self.client.states.get(self.requester)
                blocked = state is not None and state.status == "blocked"
                if moved and at_goal and not blocked:
                    return True, ""
                if steps >= exp.max_steps or time.monotonic() > deadline:
                    where = "at its goal" if at_goal else "not at its goal"
                    return False, (f"not settled after {steps} more steps: pallet "
                                   f"{'moved' if moved else 'in place'}, picker {where}"
                                   f"{', blocked' if blocked else ''}")
                exp.step_simulation()
                steps += 1
                time.sleep(0.1)
        except Exception as exc:  # noqa: BLE001 - a failed trial is a result
            return False, f"{type(exc).__name__}: {exc}"

    def _recovery(self, injector: FaultInjector, cleared_at: float | None) -> float | None:
        """Fault -> the first COMMITTED of a surviving helper after it, or -> the conflict
        cleared, whichever came first (None: neither happened)."""
        from help_msgs.msg import HelpAck

        if injector.injected_at is None:
            return None
        with self.client.lock:
            commits = [t for t, a in self.client.acks
                       if a.result == HelpAck.COMMITTED and t >= injector.injected_at
                       and a.helper_id not in injector.killed]
        moments = commits[:1] + ([cleared_at] if cleared_at is not None else [])
        return round(min(moments) - injector.injected_at, 3) if moments else None

    def close(self) -> None:
        self.experiment.close()


def summarize(records: Sequence[dict], bidding_window: float) -> str:
    """The benchmark's table (Markdown) and the targets it is held to."""
    eligible = [r for r in records if r["capable_helper_survived"] and r["injected"]]
    cleared = sum(r["cleared"] for r in eligible)
    crashed = sum(len(r["crashed"]) for r in records)
    doubles = sum(r["max_committed"] > 1 for r in records)
    blocked = sum(r["blocked_at_end"] for r in records)
    recoveries = [r["recovery_seconds"] for r in records if r["recovery_seconds"] is not None]
    median = statistics.median(recoveries) if recoveries else math.nan
    rows = [
        "| trials | faults injected | conflicts cleared | crashed processes | double commitments "
        "| requesters blocked at end | median recovery (s) |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        f"| {len(records)} | {sum(r['injected'] for r in records)} | {cleared}/{len(eligible)} "
        f"| {crashed} | {doubles} | {blocked} | {median:.2f} |",
        "",
        "| fault | trials | injected | cleared | median recovery (s) | errors |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for fault in FAULTS:
        mine = [r for r in records if r["fault"] == fault]
        if not mine:
            continue
        rec = [r["recovery_seconds"] for r in mine if r["recovery_seconds"] is not None]
        med = f"{statistics.median(rec):.2f}" if rec else "-"
        rows.append(f"| {fault} | {len(mine)} | {sum(r['injected'] for r in mine)} | "
                    f"{sum(r['cleared'] for r in mine)} | {med} | "
                    f"{sum(bool(r['error']) for r in mine)} |")
    target = 2 * bidding_window
    rows += ["", f"Targets: 100% cleared, 0 crashes, 0 double commitments, 0 blocked, median "
                 f"recovery <= 2 bidding windows ({target:g} s) + one re-plan."]
    return "\n".join(rows)


def _load(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue                       # a line cut by a crash: that trial runs again
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_faults", description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1, help="seed of the first trial")
    parser.add_argument("--out", type=Path, default=Path("results/faults"))
    parser.add_argument("--forklifts", type=int, default=6,
                        help="forklifts in the fleet (Experiment 2 uses 6)")
    parser.add_argument("--bidding-window", type=float, default=8.0,
                        help="seconds a request collects offers (as scripts/run_trials.sh)")
    parser.add_argument("--horizon", type=int, default=80)
    parser.add_argument("--domain", type=int, default=None,
                        help="ROS domain id of the benchmark's fleet (default: $ROS_DOMAIN_ID, "
                             "else 87)")
    parser.add_argument("--faults", default=",".join(FAULTS),
                        help=f"comma-separated subset of {', '.join(FAULTS)}")
    parser.add_argument("--summarize", action="store_true",
                        help="only print the table of the records in --out")
    args = parser.parse_args(argv)
    faults = [f for f in args.faults.split(",") if f]
    unknown = sorted(set(faults) - set(FAULTS))
    if unknown:
        parser.error(f"unknown faults {unknown}")
    def on_term(signum, frame) -> None:  # noqa: ARG001 - SIGTERM stops like Ctrl-C
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    log = out / "faults.jsonl"
    records = _load(log)
    if not args.summarize:
        done = {r["seed"] for r in records}
        todo = [s for s in range(args.seed, args.seed + args.trials) if s not in done]
        if todo:
            domain = args.domain if args.domain is not None else int(
                os.environ.get("ROS_DOMAIN_ID") or 87)
            print(f"[bench_faults] ROS domain {domain}; records in {log}", flush=True)
            bench = FaultBench(out, forklifts=args.forklifts, bidding_window=args.bidding_window,
                               horizon=args.horizon, domain_id=domain)
            try:
                for seed in todo:
                    fault = random.Random(seed).choice(faults)
                    record = bench.run_trial(seed, fault)
                    line = json.dumps(vars(record))
                    with log.open("a", encoding="utf-8") as fh:
                        fh.write(line + "\n")
                        fh.flush()
                        os.fsync(fh.fileno())
                    records.append(vars(record))
                    bench.say(f"seed {seed} {fault}: cleared={record.cleared} "
                              f"recovery={record.recovery_seconds} crashed={record.crashed} "
                              f"{record.error}")
            except KeyboardInterrupt:
                print("bench_faults: interrupted; the finished trials are kept", file=sys.stderr)
            finally:
                bench.close()
    wanted = set(range(args.seed, args.seed + args.trials))
    table = summarize([r for r in records if r["seed"] in wanted] or records,
                      args.bidding_window)
    tmp = out / "summary.md.tmp"
    tmp.write_text(table + "\n", encoding="utf-8")
    os.replace(tmp, out / "summary.md")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
