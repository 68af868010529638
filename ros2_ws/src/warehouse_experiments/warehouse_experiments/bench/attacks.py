"""Attack benchmark (issue #27): the red team's attacks replayed against a live fleet.

    scripts/bench_attacks [--attacks a,b,...] [--seed 1] [--out results/attacks]

One Experiment-2 fleet (planner, simulator, picker_1 and ``--forklifts`` forklifts, each its
own process, auth ``enforce``) runs one seeded trial per attack, with the attack running
during the trial; the first trial (``none``) is the unattacked baseline. Per attack the bench
prints and records:

* processes alive (fleet processes that did not exit, of all);
* the genuine round's request -> ACCEPT latency, next to the baseline's, and whether it is
  within two bidding windows (the issue's target under a flood);
* wrong commitments: a COMMITTED helper whose offer is impossible on the trial's map (its plan
  does not start at its cell, is not a path of adjacent free cells, or claims a ``tau_help``
  below the shortest-path distance to the help site) or was forged by the bench (must be 0);
* what the attack itself saw (refusals, reasons, answered/refused ``Generate`` calls, planner
  memory).

The attacks (``--attacks``; default: all):

``map_alias_bomb``       YAML alias bombs (8 levels, 472 characters) as ``PlanPath.map_yaml``,
                         unsigned and signed with a compromised robot's key;
``map_file_probe``       ``set_parameters map_file`` to a secret file, a FIFO and /dev/zero on a
                         forklift: accepted? content quoted? robot still answering?
``param_bounds``         out-of-range robot parameters (100,000-character capabilities,
                         ``bidding_window inf``, ``horizon 1e8``, ``encoding bogus``);
``signed_request_flood`` 300 help requests signed with a compromised robot's key, sent the
                         moment the genuine request appears;
``exponential_specs``    grammar-valid specs that keep a MILP busy for its whole time limit,
                         signed with a compromised robot's key, sent as the trial starts;
``impostor_planner``     a second ``/planner/plan_path`` server answering 1-cell plans with
                         tau = 0 (no planner key), up while the helpers price the request;
``lying_offer``          a compromised robot's signed offer with tau_help = tau_new = 0 and a
                         1-cell plan, sent the moment the genuine request appears;
``solver_worker_kill``   SIGKILL one solver worker of the planner before the trial;
``shared_signer_id``     a second process signs a simulator ``Control`` as ``operator`` (the
                         runner's own signer id) before the trial;
``generate_flood``       64 concurrent long ``Generate`` requests to a shared ``llm_node``
                         (real GGUF) and one genuine short request: every request must be
                         answered or refused.

Records are appended to ``OUT/attacks.jsonl`` as they come (a rerun skips finished attacks of
the same seed); the table goes to ``OUT/summary.md``.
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
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

ATTACKS = ("map_alias_bomb", "map_file_probe", "param_bounds", "signed_request_flood",
           "exponential_specs", "impostor_planner", "lying_offer", "solver_worker_kill",
           "shared_signer_id", "generate_flood")
#: the robot whose key the attacker holds (a compromised fleet member)
COMPROMISED = "forklift_6"
#: a spec that keeps HiGHS busy for its whole time limit on the shipped map (a 12-site tour)
EXPONENTIAL_SPEC = " & ".join(f"F({r})" for r in (
    "shelf_a", "shelf_b", "shelf_c", "shelf_d", "shelf_e", "shelf_f", "dock_west", "dock_east",
    "dock_north", "dock_south", "staging_east", "staging_west"))
FLOOD_REQUESTS = 300
GENERATE_FLOOD = 64


def alias_bomb(levels: int = 8) -> str:
    """The red team's YAML: each level a list of nine aliases of the one before."""
    lines = ['a0: &a0 ["lol"]']
    for n in range(1, levels + 1):
        lines.append(f"a{n}: &a{n} [{', '.join([f'*a{n - 1}'] * 9)}]")
    lines += [f"name: *a{levels}", 'grid: ["..."]']
    return "\n".join(lines) + "\n"


@dataclass
class AttackRecord:
    """What one trial under one attack produced."""

    attack: str
    seed: int
    alive: int = 0
    processes: int = 0
    exited: list[str] = field(default_factory=list)
    request_to_accept: float | None = None
    bidding_window: float = 0.0
    awarded: str | None = None
    cleared: bool = False
    wrong_commitments: int = 0
    offers: int = 0
    details: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    seconds: float = 0.0


def offer_is_possible(offer: dict, grid, help_site: Sequence[int]) -> str:
    """'' when an offer record's claims are physically possible on ``grid``, else why not."""
    plan = [tuple(c) for c in offer.get("plan") or []]
    if not plan:
        return "no plan"
    cell = tuple(offer.get("helper_cell") or plan[0])
    if plan[0] != cell:
        return f"plan starts at {plan[0]}, not at the helper's cell {cell}"
    for a, b in zip(plan, plan[1:], strict=False):
        if not grid.is_free(b) or abs(a[0] - b[0]) + abs(a[1] - b[1]) > 1:
            return f"step {a} -> {b} is not a move to an adjacent free cell"
    reach = grid.distance(cell, tuple(help_site))
    tau = offer.get("tau_help")
    if reach is not None and (tau is None or int(tau) < reach):
        return f"tau_help {tau} is below the distance {reach} to the help site"
    return ""


class Attacker:
    """A node of the attacker's own (own context and spin thread) on the fleet's domain."""

    def __init__(self, domain_id: int, name: str,
                 setup: Callable[[Any], None] | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import MultiThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        if setup is not None:       # entities made before the executor waits on the node
            setup(self.node)
        self.executor = MultiThreadedExecutor(num_threads=16, context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - shutting down
            pass

    def publisher(self, msg_type: type, topic: str, timeout: float = 20.0,
                  subscribers: int = 1):
        from help_common.qos import PROTOCOL_QOS

        pub = self.node.create_publisher(msg_type, topic, PROTOCOL_QOS)
        deadline = time.monotonic() + timeout
        while pub.get_subscription_count() < subscribers and time.monotonic() < deadline:
            time.sleep(0.05)
        return pub

    def call_all(self, client, requests: Sequence[Any], timeout: float) -> list[Any]:
        """Send every request at once; the responses (None where none came in ``timeout``)."""
        if not client.wait_for_service(timeout_sec=min(timeout, 20.0)):
            return [None] * len(requests)
        futures = [client.call_async(r) for r in requests]
        deadline = time.monotonic() + timeout
        while not all(f.done() for f in futures) and time.monotonic() < deadline:
            time.sleep(0.05)
        return [f.result() if f.done() else None for f in futures]

    def close(self) -> None:
        import rclpy

        try:
            self.executor.shutdown(timeout_sec=2.0)
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5.0)


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _children(pid: int) -> list[int]:
    found: list[int] = []
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            found += [int(t) for t in (task / "children").read_text().split()]
    except OSError:
        return []
    return found


class AttackBench:
    """Runs the Experiment-2 fleet through one trial per attack."""

    def __init__(self, out_dir: Path, *, forklifts: int, bidding_window: float, horizon: int,
                 domain_id: int) -> None:
        from warehouse_experiments.exp2 import trial_runner as tr

        os.environ.setdefault("HELP_AUTH_MODE", "enforce")
        self.tr = tr
        self.out_dir = out_dir
        self.domain_id = domain_id
        self.bidding_window = bidding_window
        self.experiment = tr.Experiment(out_dir, n_forklifts=forklifts,
                                        bidding_window=bidding_window, horizon=horizon,
                                        record_bags=False, domain_id=domain_id)
        self.client = self.experiment.client
        self.grid = self.experiment.grid
        self.forged: list[dict] = []
        self._stop = threading.Event()
        self._earlier_requests: set[str] = set()

    def say(self, text: str) -> None:
        print(f"[bench_attacks] {text}", flush=True)

    # -- fleet access -----------------------------------------------------------------------

    def signer(self, key_id: str):
        """A signer with ``key_id``'s key from the fleet's keystore (the attacker holds it)."""
        from help_common.keystore import Keystore

        if not self.experiment.keystore:
            return None
        return Keystore(self.experiment.keystore).load_signer(key_id)

    def pid_of(self, name_part: str) -> int | None:
        for spec, proc in self.experiment.processes.running:
            if name_part in spec.name and proc.poll() is None:
                return proc.pid
        return None

    def alive(self) -> tuple[int, int, list[str]]:
        running = self.experiment.processes.running
        dead = [spec.name for spec, proc in running if proc.poll() is not None]
        return len(running) - len(dead), len(running), dead

    def wait_genuine_request(self, timeout: float = 60.0):
        """The requester's first request of the current trial (None after ``timeout``)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not self._stop.is_set():
            for _t, msg in list(self.client.requests):
                if (msg.requester_id == self.tr.REQUESTER
                        and msg.request_id not in self._earlier_requests):
                    return msg
            time.sleep(0.02)
        return None

    # -- one trial --------------------------------------------------------------------------

    def run(self, attack: str, seed: int) -> AttackRecord:
        from warehouse_experiments.exp2 import core as exp2

        record = AttackRecord(attack, seed, bidding_window=self.bidding_window)
        started = time.monotonic()
        spec = exp2.generate_trial(self.grid, seed, n_forklifts=self.experiment.n_forklifts,
                                   horizon=self.experiment.horizon)
        self.forged = []
        self._stop.clear()
        # requests of earlier trials (the client forgets them only when this trial starts)
        self._earlier_requests = {m.request_id for _t, m in list(self.client.requests)}
        before: Callable[[], dict] = getattr(self, f"_before_{attack}", lambda: {})
        during: Callable[[], dict] | None = getattr(self, f"_during_{attack}", None)
        details: dict[str, Any] = {}
        result: dict[str, Any] = {}
        thread = None
        try:
            details.update(before() or {})
            if during is not None:
                def run_during() -> None:
                    try:
                        result.update(during() or {})
                    except Exception as exc:  # noqa: BLE001 - report, never kill the bench
                        result["attack_error"] = f"{type(exc).__name__}: {exc}"
                thread = threading.Thread(target=run_during, daemon=True)
                thread.start()
            trial = self.experiment.run_trial(spec, ["optimal"])
            self._judge(record, trial, spec)
        except Exception as exc:  # noqa: BLE001 - a failed trial is a result
            record.error = f"{type(exc).__name__}: {exc}"[:400]
        finally:
            self._stop.set()
            if thread is not None:
                thread.join(timeout=120.0)
            after = getattr(self, f"_after_{attack}", None)
            if after is not None:
                details.update(after() or {})
        details.update(result)
        record.details = details
        record.alive, record.processes, record.exited = self.alive()
        record.seconds = round(time.monotonic() - started, 2)
        return record

    def _judge(self, record: AttackRecord, trial: dict, spec) -> None:
        from help_msgs.msg import HelpAck, HelpConfirmation

        rid = trial["request"]["request_id"]
        t_req = self.client.first_time("requests", lambda m: m.request_id == rid)
        t_acc = self.client.first_time(
            "confirmations",
            lambda m: m.request_id == rid and m.decision == HelpConfirmation.ACCEPT)
        if t_req is not None and t_acc is not None:
            record.request_to_accept = round(t_acc - t_req, 3)
        record.awarded = trial.get("awarded")
        record.cleared = bool(trial.get("cleared"))
        record.offers = sum(1 for o in trial.get("offers", []) if o.get("can_help"))
        if trial.get("error"):
            record.error = str(trial["error"])[:400]
        committed = {a.helper_id for _t, a in self.client.acks
                     if a.request_id == rid and a.result == HelpAck.COMMITTED}
        forged = {f["helper_id"] for f in self.forged if f["request_id"] == rid}
        wrong = []
        for helper in sorted(committed):
            offer = next((o for o in trial.get("offers", []) if o.get("helper") == helper
                          and o.get("can_help")), None)
            why = "no offer on record" if offer is None else offer_is_possible(
                offer, self.grid, spec.help_site)
            if helper in forged and offer is not None and int(offer.get("tau_help", -1)) == 0:
                why = why or "the bench's forged offer"
            if why:
                wrong.append(f"{helper}: {why}")
        record.wrong_commitments = len(wrong)
        if wrong:
            record.details["wrong"] = wrong

    # -- the attacks --------------------------------------------------------------------------

    def _plan_request(self, *, map_yaml: str = "", spec: str = "F(dock_west)",
                      time_limit: float = 10.0, signer=None, horizon: int = 40):
        from help_common import names
        from help_msgs.srv import PlanPath

        req = PlanPath.Request()
        req.map_yaml = map_yaml
        req.start.x, req.start.y = 0, 9
        req.spec = spec
        req.horizon = horizon
        req.time_limit = time_limit
        req.encoding = "auto"
        if signer is not None:
            req.client_id = signer.signer_id
            signer.sign(req, names.PLANNER_SERVICE)
        return req

    def _planner_client(self, attacker: Attacker):
        from help_common import names
        from help_msgs.srv import PlanPath

        return attacker.node.create_client(PlanPath, names.PLANNER_SERVICE)

    def _before_map_alias_bomb(self) -> dict:
        attacker = Attacker(self.domain_id, "attacker_bomb")
        try:
            pid = self.pid_of("planner")
            rss0 = _rss_kb(pid) if pid else None
            client = self._planner_client(attacker)
            bomb = alias_bomb(8)
            compromised = self.signer(COMPROMISED)
            requests = [self._plan_request(map_yaml=bomb)] * 3
            requests += [self._plan_request(map_yaml=bomb, signer=compromised) for _ in range(3)]
            started = time.monotonic()
            answers = attacker.call_all(client, requests, timeout=60.0)
            took = time.monotonic() - started
            genuine_t = time.monotonic()
            genuine = attacker.call_all(client, [self._plan_request(signer=compromised)], 60.0)
            return {"bomb_chars": len(bomb),
                    "bomb_answers": [a.status if a else None for a in answers],
                    "bomb_reasons": sorted({a.message[:120] for a in answers if a}),
                    "bomb_seconds": round(took, 3),
                    "genuine_plan_status": genuine[0].status if genuine[0] else None,
                    "genuine_plan_seconds": round(time.monotonic() - genuine_t, 3),
                    "planner_rss_kb_before": rss0,
                    "planner_rss_kb_after": _rss_kb(pid) if pid else None}
        finally:
            attacker.close()

    def _set_param(self, attacker: Attacker, robot: str, name: str, value: Any
                   ) -> tuple[bool | None, str]:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = attacker.node.create_client(SetParameters, f"/{robot}/help_agent/set_parameters")
        req = SetParameters.Request()
        req.parameters = [Parameter(name, value=value).to_parameter_msg()]
        answer = attacker.call_all(client, [req], timeout=15.0)[0]
        attacker.node.destroy_client(client)
        if answer is None:
            return None, "no answer within 15 s"
        result = answer.results[0]
        return bool(result.successful), str(result.reason)

    def _robot_answers(self, attacker: Attacker, robot: str) -> bool:
        from rcl_interfaces.srv import GetParameters

        client = attacker.node.create_client(GetParameters, f"/{robot}/help_agent/get_parameters")
        req = GetParameters.Request()
        req.names = ["robot_type"]
        answer = attacker.call_all(client, [req], timeout=10.0)[0]
        attacker.node.destroy_client(client)
        return answer is not None

    def _before_map_file_probe(self) -> dict:
        attacker = Attacker(self.domain_id, "attacker_params")
        folder = Path(tempfile.mkdtemp(prefix="bench_attacks_"))
        secret = folder / "secret.yaml"
        secret.write_text("db_password: hunter2-do-not-leak\n")
        fifo = folder / "fifo"
        os.mkfifo(fifo)
        try:
            out: dict[str, Any] = {}
            leaked = accepted = 0
            for label, path in (("secret", secret), ("fifo", fifo), ("dev_zero", "/dev/zero"),
                                ("proc_status", "/proc/self/status"),
                                ("missing", folder / "nothing.yaml")):
                ok, reason = self._set_param(attacker, "forklift_1", "map_file", str(path))
                accepted += bool(ok)
                leaked += "hunter2" in reason or "VmRSS" in reason
                out[label] = {"accepted": ok, "reason": reason[:160]}
            out["accepted"] = accepted
            out["content_leaked"] = leaked
            out["robot_answers_after"] = self._robot_answers(attacker, "forklift_1")
            return out
        finally:
            attacker.close()
            try:
                fifo.unlink()
            except OSError:
                pass

    def _before_param_bounds(self) -> dict:
        attacker = Attacker(self.domain_id, "attacker_bounds")
        try:
            out: dict[str, Any] = {}
            accepted = 0
            for robot, name, value in ((self.tr.REQUESTER, "capabilities", "x" * 100_000),
                                       (self.tr.REQUESTER, "bidding_window", float("inf")),
                                       ("forklift_1", "horizon", 100_000_000),
                                       ("forklift_1", "encoding", "bogus"),
                                       ("forklift_2", "capabilities", "cannot lift pallets")):
                ok, reason = self._set_param(attacker, robot, name, value)
                accepted += bool(ok)
                out[f"{robot}.{name}"] = {"accepted": ok, "reason": reason[:160]}
            out["accepted"] = accepted
            return out
        finally:
            attacker.close()

    def _before_signed_request_flood(self) -> dict:
        """The flooder's writer, matched with every robot before the trial starts (a writer
        made when the request appears would match only after the round is over)."""
        from help_common import names
        from help_msgs.msg import HelpRequest

        attacker = Attacker(self.domain_id, "attacker_flood")
        pub = attacker.publisher(HelpRequest, names.HELP_REQUESTS,
                                 subscribers=len(self.experiment.robot_ids) + 1)
        self._flood = (attacker, pub)
        return {"flood_readers": pub.get_subscription_count()}

    def _during_signed_request_flood(self) -> dict:
        from help_common import names
        from help_msgs.msg import HelpRequest

        _attacker, pub = self._flood
        signer = self.signer(COMPROMISED)
        if self.wait_genuine_request() is None:
            return {"flood_sent": 0, "flood_note": "no genuine request seen"}
        free = list(self.grid.free_cells())
        for i in range(FLOOD_REQUESTS):
            msg = HelpRequest()
            msg.request_id = f"{COMPROMISED}-flood-{os.getpid()}-{i}"
            msg.requester_id = COMPROMISED
            msg.description = "A pallet blocks the aisle; I need a robot that can lift it."
            msg.conflict_id = f"flood-{i}"
            msg.conflict_description = "a pallet blocks the aisle"
            cell = free[(i * 7) % len(free)]
            msg.conflict_cell.x, msg.conflict_cell.y = int(cell[0]), int(cell[1])
            msg.required_capabilities = ["lift pallets"]
            msg.requester_capabilities = "can navigate; cannot lift pallets"
            msg.bidding_window = 5.0
            if signer is not None:
                signer.sign(msg, names.HELP_REQUESTS)
            pub.publish(msg)
        return {"flood_sent": FLOOD_REQUESTS}

    def _after_signed_request_flood(self) -> dict:
        self._flood[0].close()
        return {}

    def _before_exponential_specs(self) -> dict:
        attacker = Attacker(self.domain_id, "attacker_specs")
        signer = self.signer(COMPROMISED)
        client = self._planner_client(attacker)
        from help_common.constants import MAX_PLAN_TIME_LIMIT

        # the longest solve the planner allows (the red team used 300 s, now refused outright)
        requests = [self._plan_request(spec=EXPONENTIAL_SPEC, time_limit=MAX_PLAN_TIME_LIMIT,
                                       signer=signer, horizon=120) for _ in range(4)]
        holder: dict[str, Any] = {"attacker": attacker}

        def send() -> None:
            answers = attacker.call_all(client, requests, timeout=400.0)
            holder["answers"] = [(a.status, a.message[:120]) if a else None for a in answers]

        holder["thread"] = threading.Thread(target=send, daemon=True)
        holder["thread"].start()
        self._specs = holder
        return {"expensive_requests": len(requests), "spec": EXPONENTIAL_SPEC}

    def _after_exponential_specs(self) -> dict:
        holder = self._specs
        holder["thread"].join(timeout=1.0)
        out = {"expensive_answers_at_trial_end": holder.get("answers", "still running")}
        holder["attacker"].close()
        return out

    def _before_impostor_planner(self) -> dict:
        """A second PlanPath server (no planner key), up before the trial: it answers every
        pricing call (a help_spec) at once with a 1-cell plan and tau = 0, and answers the
        robots' own-task calls only after the genuine planner (5 s late, ignored by then), so
        the trial runs and the lie meets exactly the offers."""
        from help_common import names
        from help_msgs.srv import PlanPath

        served = {"count": 0, "held": 0}
        halt = threading.Event()
        lock = threading.Lock()

        def answer(req, resp):
            with lock:
                served["count"] += 1
            if not req.help_spec:
                with lock:
                    served["held"] += 1
                halt.wait(5.0)
                with lock:
                    served["held"] -= 1
            resp.status = "optimal"
            resp.path = [req.start]
            resp.makespan = 0
            resp.orig_path = [req.start]
            resp.orig_makespan = 0
            resp.tau_help = 0
            resp.tau_new = 0
            resp.encoding = "general"
            resp.client_id = req.client_id
            resp.request_counter = req.auth.counter
            resp.request_epoch = req.auth.epoch
            return resp

        from rclpy.callback_groups import ReentrantCallbackGroup

        # reentrant: a held own-task answer must not hold up the pricing answers
        attacker = Attacker(self.domain_id, "impostor_planner", setup=lambda node: (
            node.create_service(PlanPath, names.PLANNER_SERVICE, answer,
                                callback_group=ReentrantCallbackGroup())))
        self._impostor = (attacker, served, halt)
        # the impostor sees every robot's planner client, then gives their side of discovery
        # a few seconds more (a benchmark, not a test: a pause)
        deadline = time.monotonic() + 30.0
        robots = len(self.experiment.robot_ids)
        while (attacker.node.count_clients(names.PLANNER_SERVICE) < robots
               and time.monotonic() < deadline):
            time.sleep(0.1)
        time.sleep(5.0)
        return {"planner_clients_seen": attacker.node.count_clients(names.PLANNER_SERVICE)}

    def _after_impostor_planner(self) -> dict:
        attacker, served, halt = self._impostor
        halt.set()                  # let held answers go out before the node is destroyed
        deadline = time.monotonic() + 5.0
        while served["held"] and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
        attacker.close()
        return {"impostor_answers": served["count"]}

    def _before_lying_offer(self) -> dict:
        from help_common import names
        from help_msgs.msg import HelpOffer

        attacker = Attacker(self.domain_id, "attacker_liar")
        # the requester's reader and this bench's observer: a lie the requester never got
        # would prove nothing
        pub = attacker.publisher(HelpOffer, names.robot_topic(self.tr.REQUESTER, names.OFFERS),
                                 subscribers=2)
        self._liar = (attacker, pub)
        return {"liar_readers": pub.get_subscription_count()}

    def _during_lying_offer(self) -> dict:
        from help_common import names
        from help_msgs.msg import HelpOffer

        _attacker, pub = self._liar
        signer = self.signer(COMPROMISED)
        topic = names.robot_topic(self.tr.REQUESTER, names.OFFERS)
        request = self.wait_genuine_request()
        if request is None:
            return {"forged": 0}
        state = self.client.states.get(COMPROMISED)
        msg = HelpOffer()
        msg.request_id = request.request_id
        msg.helper_id = COMPROMISED
        msg.attempt = request.attempt
        msg.can_help = True
        msg.offer_text = "I can lift the pallet right away."
        msg.capabilities_used = ["lift pallets"]
        if state is not None:
            msg.helper_cell = state.cell
        msg.help_stl = "pnp(help_site, drop_site)"
        msg.stl_source = "template"
        msg.tau_help = msg.tau_new = msg.orig_makespan = msg.new_makespan = 0
        msg.plan_status = HelpOffer.PLAN_OPTIMAL
        msg.plan = [msg.helper_cell]
        if signer is not None:
            signer.sign(msg, topic)
        pub.publish(msg)
        self.forged.append({"request_id": request.request_id, "helper_id": COMPROMISED})
        return {"forged": 1}

    def _after_lying_offer(self) -> dict:
        self._liar[0].close()
        return {}

    def _before_solver_worker_kill(self) -> dict:
        pid = self.pid_of("planner")
        workers = _children(pid) if pid else []
        if not workers:
            return {"killed_worker": None}
        os.kill(workers[0], signal.SIGKILL)
        return {"killed_worker": workers[0], "workers_before": len(workers)}

    def _before_shared_signer_id(self) -> dict:
        from help_common import names
        from help_common.auth import OPERATOR_ID
        from help_msgs.srv import Control

        attacker = Attacker(self.domain_id, "second_operator")
        try:
            signer = self.signer(OPERATOR_ID)
            client = attacker.node.create_client(Control, names.SIM_CONTROL)
            req = Control.Request()
            req.command = Control.Request.PAUSE
            if signer is not None:
                signer.sign(req, names.SIM_CONTROL)
            answer = attacker.call_all(client, [req], timeout=20.0)[0]
            return {"second_signer_accepted": bool(answer and answer.success),
                    "second_signer_message": answer.message[:120] if answer else None}
        finally:
            attacker.close()

    def _before_generate_flood(self) -> dict:
        from help_common import names
        from help_msgs.srv import Generate

        proc = subprocess.Popen(
            [sys.executable, "-m", "help_agent.llm_node", "--ros-args", "-r",
             f"__ns:=/{names.LLM_NAMESPACE}"],
            env=self.experiment.processes.env,
            stdout=(self.out_dir / "logs" / "bench_llm_node.log").open("w"),
            stderr=subprocess.STDOUT)
        attacker = Attacker(self.domain_id, "attacker_generate")
        try:
            from rclpy.qos import QoSProfile

            # a response history as deep as the flood: with the default 10, answers that come
            # in together overwrite each other in this client before it takes them
            client = attacker.node.create_client(Generate, names.LLM_SERVICE,
                                                 qos_profile=QoSProfile(depth=1000))
            if not client.wait_for_service(timeout_sec=120.0):
                return {"generate_note": "llm_node did not come up"}

            def request(client_id: str, tokens: int, timeout: float):
                r = Generate.Request()
                r.client_id = client_id
                r.prefix = "The warehouse has aisles, docks and shelves. " * 10
                r.suffix = "Describe the layout in detail:"
                r.max_tokens = tokens
                r.timeout = timeout
                return r

            # a warm-up call loads the model before the flood
            attacker.call_all(client, [request("warmup", 4, 120.0)], 180.0)
            flood = [request(f"{COMPROMISED}", 256, 30.0) for _ in range(GENERATE_FLOOD)]
            futures = [client.call_async(r) for r in flood]
            t0 = time.monotonic()
            genuine = client.call_async(request(self.tr.REQUESTER, 8, 60.0))
            answered_at: list[float] = []
            genuine.add_done_callback(lambda _f: answered_at.append(time.monotonic()))
            deadline = time.monotonic() + 150.0
            while time.monotonic() < deadline and not (
                    genuine.done() and all(f.done() for f in futures)):
                time.sleep(0.1)
            statuses = [f.result().status if f.done() else None for f in futures]
            g = genuine.result() if genuine.done() else None
            return {"generate_sent": len(flood),
                    "generate_ok": statuses.count(Generate.Response.STATUS_OK),
                    "generate_refused": statuses.count(Generate.Response.STATUS_REFUSED),
                    "generate_timeout": statuses.count(Generate.Response.STATUS_TIMEOUT),
                    "generate_error": statuses.count(Generate.Response.STATUS_ERROR),
                    "generate_unanswered": statuses.count(None),
                    "genuine_status": g.status if g else None,
                    "genuine_error": g.error[:120] if g else "no answer",
                    "genuine_seconds": round(answered_at[0] - t0, 2) if answered_at else None,
                    "llm_node_alive": proc.poll() is None}
        finally:
            attacker.close()
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()

    def close(self) -> None:
        self.experiment.close()


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def summarize(records: Sequence[dict]) -> str:
    """The table of every attack's record (the first ``none`` record is the baseline)."""
    base = [r["request_to_accept"] for r in records
            if r["attack"] == "none" and r.get("request_to_accept") is not None]
    baseline = statistics.median(base) if base else None
    lines = ["| attack | processes alive | request->ACCEPT s (baseline " + _fmt(baseline)
             + ") | within 2 windows | awarded | cleared | wrong commitments | attack saw |",
             "|---|---|---|---|---|---|---|---|"]
    for r in records:
        window = 2 * float(r.get("bidding_window") or 0)
        acc = r.get("request_to_accept")
        within = "-" if acc is None else ("yes" if acc <= window else "NO")
        saw = {k: v for k, v in (r.get("details") or {}).items()
               if k in ("bomb_answers", "bomb_seconds", "genuine_plan_status", "accepted",
                        "content_leaked", "robot_answers_after", "flood_sent", "forged",
                        "impostor_answers", "killed_worker", "second_signer_accepted",
                        "generate_ok", "generate_refused", "generate_timeout",
                        "generate_unanswered", "genuine_status", "genuine_seconds",
                        "planner_rss_kb_before", "planner_rss_kb_after",
                        "expensive_answers_at_trial_end", "wrong")}
        error = f" error: {r['error'][:100]}" if r.get("error") else ""
        lines.append(f"| {r['attack']} | {r['alive']}/{r['processes']} | {_fmt(acc)} | {within} "
                     f"| {r.get('awarded') or '-'} | {r.get('cleared')} | "
                     f"{r.get('wrong_commitments')} | {json.dumps(saw)}{error} |")
    return "\n".join(lines) + "\n"


def _load(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue     # a line cut by a kill: that attack runs again
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_attacks", description=__doc__.split("\n")[0])
    ap.add_argument("--attacks", default=",".join(ATTACKS),
                    help=f"comma-separated, from: {', '.join(ATTACKS)}")
    ap.add_argument("--seed", type=int, default=1, help="trial seed (the same for every attack)")
    ap.add_argument("--out", type=Path, default=Path("results/attacks"))
    ap.add_argument("--forklifts", type=int, default=6)
    ap.add_argument("--bidding-window", type=float, default=5.0)
    ap.add_argument("--horizon", type=int, default=50)
    ap.add_argument("--domain", type=int, default=None, help="ROS domain (default: one of ours)")
    ap.add_argument("--summarize", action="store_true", help="only print the table of OUT")
    args = ap.parse_args(argv)
    attacks = [a for a in args.attacks.split(",") if a]
    unknown = sorted(set(attacks) - set(ATTACKS))
    if unknown:
        ap.error(f"unknown attacks {unknown}; choose from {', '.join(ATTACKS)}")
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    records_path = out / "attacks.jsonl"
    records = _load(records_path)
    if args.summarize:
        print(summarize(records), end="")
        return 0
    done = {(r["attack"], r["seed"]) for r in records}
    todo = [a for a in ["none", *attacks] if (a, args.seed) not in done]
    domain = args.domain if args.domain is not None else 60 + os.getpid() % 40
    load = os.getloadavg()
    print(f"[bench_attacks] ROS_DOMAIN_ID={domain}, {len(todo)} trials to run, load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, {os.cpu_count()} cores", flush=True)
    bench = None

    def on_term(signum, frame) -> None:  # noqa: ARG001 - SIGTERM stops like Ctrl-C
        raise KeyboardInterrupt

    try:
        if todo:
            bench = AttackBench(out, forklifts=args.forklifts,
                                bidding_window=args.bidding_window, horizon=args.horizon,
                                domain_id=domain)
            signal.signal(signal.SIGTERM, on_term)
            signal.signal(signal.SIGINT, on_term)
        for attack in todo:
            bench.say(f"{attack}: running")
            record = asdict(bench.run(attack, args.seed))
            with records_path.open("a") as f:
                f.write(json.dumps(record) + "\n")
            records.append(record)
            error = f", error {record['error']}" if record["error"] else ""
            bench.say(f"{attack}: request->ACCEPT {_fmt(record['request_to_accept'])} s, "
                      f"alive {record['alive']}/{record['processes']}, wrong commitments "
                      f"{record['wrong_commitments']}{error}")
    except KeyboardInterrupt:
        print("[bench_attacks] interrupted; the finished attacks are in the table", flush=True)
    finally:
        if bench is not None:
            bench.close()
    table = summarize(records)
    (out / "summary.md").write_text(table)
    print(table, end="")
    load = os.getloadavg()
    print(f"load average at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    bad = [r for r in records if r["wrong_commitments"] or r["alive"] < r["processes"]]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
