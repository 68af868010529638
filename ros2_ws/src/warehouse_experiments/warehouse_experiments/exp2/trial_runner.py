"""Experiment 2 through the real nodes: one fleet of processes, many seeded trials.

``scripts/run_trials.sh --trials 100 --seed S --strategies optimal,closest,first`` starts, each
as its own process, the planner node, the simulator (stepped by this runner, so every trial is
reproducible), the mobile picker's conflict detector, and seven robot nodes (``picker_1`` and
``forklift_1..6``). Per trial it

1. writes the trial's map (the warehouse plus the trial's task regions) and loads the trial's
   scenario into the simulator (robots at their start cells, the pallet on the help site);
2. reconfigures every robot through ``set_parameters`` (start cell, tasks, map), which resets
   it; each robot plans its own tasks through the planner and publishes the plan;
3. records the protocol, state and conflict topics into an MCAP bag, and steps the simulator
   once: the picker's camera sees the pallet, its detector reports the conflict, the picker asks
   for help, the forklifts price offers with their own plans, the picker awards one;
4. steps the simulator until the pallet has left the help site and the picker reached its goal
   (or a step limit), and writes the trial record: every offer, each strategy's choice on the
   same offers, and whether the conflict was cleared.

Robots pass through each other in these trials (``robot_collisions: false``), as in the
paper's grid world, where each robot plans alone; pallets block. The simulator executes the
plan of the helper the picker awarded (its strategy is ``optimal``); the other strategies are
judged on the same recorded offers, which do not depend on the strategy.

After the award the runner waits until the simulator adopted the helper's plan (world step a)
and steps until the pallet is down, the picker reached its goal and the helper finished its
plan, recording per step the helper's cell, the pallet and the picker (``execution_trace``):
``execute.ros_realised`` turns it into the realised tau_help and tau_new of the awarded help.

Records are written atomically (temporary file + ``os.replace``); a rerun with the same
``--out`` skips trials already recorded with the same horizon. An ``OSError`` (disk full, ...)
ends the run with a message saying what was written.

Honest records (issue #27): a trial is valid only if every forklift answered the request (an
offer or a decline) and no fleet process exited during it; otherwise its record carries an
``error`` (``invalid: ...``, with ``missing_answers``) and is left out of the figures, counted
and listed in the summary as failed or invalid, and run again by a rerun. A fleet process that
died is started again before the next trial (at most ``MAX_RESPAWNS`` times each); when that
fails the run stops. The exit status says which: 0 every trial valid, 3 the run finished but
some trials failed or are invalid, 1 the run stopped early (or nothing finished), 130 Ctrl-C.
Every fleet process gets SIGTERM when the runner dies, even by SIGKILL (a parent-death signal;
the processes are started from the main thread, whose exit the kernel watches). A bag left
without ``metadata.yaml`` by a killed run is removed at the start of the next one (its trial
has no record and is run again). The simulator saves its world to ``OUT/sim_state.json``, so
a simulator that died mid-trial comes back with the world it had.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from help_common import names
from help_common.capabilities import default_capabilities
from help_common.convert import cells_from_msgs, offer_from_record, offer_record
from help_common.files import write_atomic
from stl_planner.gridmap import GridMap, default_map_path
from warehouse_bringup import fleet as fleet_launch
from warehouse_bringup.supervisor import CONFIG_EXIT, die_with_parent, last_log_line
from warehouse_experiments.exp2 import core as exp2
from warehouse_experiments.exp2 import execute, strategies

REQUESTER = "picker_1"
#: Topics recorded into every trial's bag (plus each robot's inboxes, state and events).
FLEET_TOPICS = (names.HELP_REQUESTS, names.WORLD_STATE, names.CLOCK)
PER_ROBOT_TOPICS = (names.OFFERS, names.ACKS, names.CONFIRMATIONS, names.STATE, names.EVENTS)
#: Restarts of one fleet process in one run before the run stops (it keeps dying).
MAX_RESPAWNS = 3
#: Seconds an answer the requester had may still take to reach the runner after the award.
ANSWER_GRACE = 3.0
#: Exit status of a run that finished with some trials failed or invalid.
EXIT_SOME_INVALID = 3


class TrialError(RuntimeError):
    """A trial could not be carried out; the message says which step failed."""


class FleetDown(TrialError):
    """The fleet cannot be brought back (a process keeps dying): the run must stop."""


def fleet_spec(n_forklifts: int, *, llm_backend: str, bidding_window: float,
               horizon: int, map_file: str, llm_memo: int | None = None,
               state_file: str = "") -> dict[str, Any]:
    """The fleet file (warehouse_bringup.fleet format) of the experiment's processes."""
    robot_ids = [REQUESTER] + [f"forklift_{i}" for i in range(1, n_forklifts + 1)]
    robots = []
    for robot_id in robot_ids:
        picker = robot_id == REQUESTER
        robots.append({
            "id": robot_id,
            "robot_type": "mobile_picker" if picker else "forklift",
            "capabilities": default_capabilities("mobile_picker" if picker else "forklift"),
            "start_cell": [0, 0],
            "map_file": map_file,
        })
    return {
        "planner": {"enabled": True, "parameters": {"map_file": map_file,
                                                     "default_horizon": horizon}},
        "simulator": {
            "enabled": True,
            "parameters": {"autostart": False, "camera_robots": [REQUESTER],
                           "map_file": map_file,
                           **({"state_file": state_file} if state_file else {})},
        },
        "llm": {"parameters": {} if llm_memo is None else {"memo_entries": int(llm_memo)}},
        "per_robot_nodes": [],
        "defaults": {"strategy": "optimal", "llm_backend": llm_backend,
                     "bidding_window": bidding_window, "horizon": horizon,
                     # the per-trial maps are written next to map_file: robots read only there
                     "map_dir": os.path.dirname(os.path.abspath(map_file))},
        "robots": robots,
    }


class FleetProcesses:
    """The experiment's processes: started together, stopped together (SIGINT, then harder).

    Each gets a parent-death signal: they die with the runner even when it is SIGKILLed. The
    kernel sends it when the forking *thread* exits, so start and respawn them from the main
    thread (a process started from a short-lived thread would get SIGTERM when it ends).
    """

    def __init__(self, specs: Sequence[fleet_launch.ProcessSpec], log_dir: Path,
                 env: dict[str, str]) -> None:
        self.env = env                   # also for processes restarted later (bench_faults)
        self.running: list[tuple[fleet_launch.ProcessSpec, subprocess.Popen]] = []
        self.respawns: dict[str, int] = {}
        self._log_dir = log_dir
        log_dir.mkdir(parents=True, exist_ok=True)
        self._files = []
        for spec in specs:
            self.running.append((spec, self._start(spec, "w")))

    def _start(self, spec: fleet_launch.ProcessSpec, mode: str) -> subprocess.Popen:
        out = open(self._log_dir / f"{spec.name.replace('/', '.')}.log", mode)  # noqa: SIM115
        self._files.append(out)
        return subprocess.Popen(spec.argv, stdout=out, stderr=subprocess.STDOUT, env=self.env,
                                start_new_session=True, preexec_fn=die_with_parent())

    def dead(self) -> list[str]:
        """Names of processes that exited."""
        return [spec.name for spec, proc in self.running if proc.poll() is not None]

    def respawn(self, max_respawns: int = MAX_RESPAWNS) -> list[str]:
        """Start every exited process again (appending to its log); their names.

        Raises ``FleetDown`` for a process that exited with status 2 (its configuration is
        wrong: a restart cannot help) or was restarted ``max_respawns`` times already.
        """
        again = []
        for index, (spec, proc) in enumerate(self.running):
            code = proc.poll()
            if code is None:
                continue
            log = self._log_dir / f"{spec.name.replace('/', '.')}.log"
            if code == CONFIG_EXIT:
                raise FleetDown(f"{spec.name} exited with a configuration error (exit code 2): "
                                f"{last_log_line(log) or 'see its log'}")
            if self.respawns.get(spec.name, 0) >= max_respawns:
                raise FleetDown(f"{spec.name} exited (code {code}) again after "
                                f"{max_respawns} restarts: {last_log_line(log) or 'see logs/'}")
            self.respawns[spec.name] = self.respawns.get(spec.name, 0) + 1
            self.running[index] = (spec, self._start(spec, "a"))
            again.append(spec.name)
        return again

    def stop(self, grace: float = 5.0) -> None:
        fleet_launch.stop_processes(self.running, grace=grace)
        for f in self._files:
            f.close()


def trial_map_text(grid: GridMap, spec: exp2.TrialSpec) -> str:
    """The warehouse map plus the trial's task regions, in the stl_planner map format."""
    regions = {name: [list(c) for c in cells] for name, cells in spec.regions().items()}
    return grid.with_regions(regions).to_yaml_text()


def scenario_text(spec: exp2.TrialSpec, map_path: Path) -> str:
    """The simulator scenario of a trial: robots at their starts, the pallet on the help site."""
    robots = [{"id": r.robot_id, "type": r.robot_type, "capabilities": r.capabilities,
               "start": list(r.start)} for r in [spec.requester, *spec.helpers]]
    return yaml.safe_dump({
        "name": f"exp2_seed_{spec.seed}",
        "map": str(map_path),
        "robot_collisions": False,
        "robots": robots,
        "pallets": [{"id": "blocker", "cell": list(spec.help_site)}],
    }, sort_keys=False)


class Experiment:
    """Drives one running fleet through many trials (see the module docstring)."""

    def __init__(self, out_dir: Path, *, n_forklifts: int = 6, llm_backend: str = "template",
                 bidding_window: float = 5.0, horizon: int = 50, max_steps: int = 120,
                 record_bags: bool = True, domain_id: int | None = None,
                 step_pause: float = 0.01, award_timeout: float | None = None,
                 llm_memo: int | None = None) -> None:
        self.out_dir = out_dir = out_dir.resolve()   # the nodes run in other directories
        self.grid = GridMap.load(default_map_path())
        self.n_forklifts = n_forklifts
        self.horizon = horizon
        self.max_steps = max_steps
        self.record_bags = record_bags
        self.step_pause = step_pause
        # model calls are queued through one shared llm_node: give reasoning time to finish
        # (twice the robots' per-call deadline, $HELP_LLM_TIMEOUT, at least 120 s)
        self.llm_slack = 0.0 if llm_backend == "template" else max(
            120.0, 2.0 * float(os.environ.get("HELP_LLM_TIMEOUT", "60") or 60))
        #: how long a trial waits for its request's award (a COMMITTED ack or no offer)
        self.award_timeout = (award_timeout if award_timeout is not None
                              else 90.0 + 2 * self.llm_slack)
        #: when set and true, the award wait ends at once (TrialError): the fault benchmark
        #: sets it once a killed requester is back, whose old request no award can answer
        self.abandon_award: Callable[[], bool] | None = None
        self.domain_id = domain_id if domain_id is not None else int(
            os.environ.get("ROS_DOMAIN_ID", "0"))
        (out_dir / "maps").mkdir(parents=True, exist_ok=True)
        (out_dir / "logs").mkdir(parents=True, exist_ok=True)
        base_map = out_dir / "maps" / "base.yaml"
        write_atomic(base_map, self.grid.to_yaml_text())
        # a fresh run starts every simulator from the trial's scenario; a simulator restarted
        # within this run continues from its saved world
        self.state_file = out_dir / "sim_state.json"
        self.state_file.unlink(missing_ok=True)
        removed = remove_incomplete_bags(out_dir / "bags")
        if removed:
            print(f"run_trials: removed {len(removed)} incomplete bags of an interrupted run "
                  f"(no metadata.yaml; their trials have no record): {', '.join(removed)}",
                  file=sys.stderr)
        fleet = fleet_launch.fleet_from_dict(
            fleet_spec(n_forklifts, llm_backend=llm_backend, bidding_window=bidding_window,
                       horizon=horizon, map_file=str(base_map), llm_memo=llm_memo,
                       state_file=str(self.state_file)),
            "experiment2")
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id), PYTHONUNBUFFERED="1")
        # fleet security (issue #12): every process gets the auth mode and the keystore (made
        # once, in OUT/keys); the runner drives the simulator with the operator key
        fleet.auth = os.environ.get("HELP_AUTH_MODE") or None
        env.update(fleet_launch.security_env(fleet, keystore_dir=out_dir / "keys"))
        self.keystore = env.get("HELP_KEYSTORE", "") if env["HELP_AUTH_MODE"] != "off" else ""
        self.robot_ids = [r["id"] for r in fleet.robots]
        # issue #27: each process gets a keystore view with only its own key (-p keystore:=)
        self.processes = FleetProcesses(
            fleet_launch.with_keystore_views(
                fleet_launch.processes(fleet, python=sys.executable,
                                       scenario_dir=str(out_dir / "maps"))
                + [self._detector_spec()], self.keystore),
            out_dir / "logs", {k: v for k, v in env.items() if k != "HELP_KEYSTORE"})
        self.client = None
        try:
            self._connect()
        except BaseException:
            self.close()
            raise

    def _detector_spec(self) -> fleet_launch.ProcessSpec:
        return fleet_launch.ProcessSpec(
            f"{REQUESTER}/detector_node",
            [sys.executable, "-m", "warehouse_sim.detector_node", "--ros-args",
             "-r", f"__ns:=/{REQUESTER}", "-r", "__node:=conflict_detector",
             "-p", "backend:=opencv"], "robot_node")

    def _connect(self) -> None:
        from help_common.auth import OPERATOR_ID
        from help_common.keystore import Keystore
        from help_common.qos import STATE_QOS
        from help_msgs.msg import WorldState
        from help_msgs.srv import Control
        from warehouse_experiments.harness.fleet_client import FleetClient

        self._operator = Keystore(self.keystore).load_signer(OPERATOR_ID) if self.keystore \
            else None
        self.client = FleetClient(self.robot_ids, domain_id=self.domain_id,
                                  node_name="exp2_runner", signer=self._operator)
        node = self.client.node
        self.world: Any = None
        node.create_subscription(WorldState, names.WORLD_STATE, self._on_world, STATE_QOS)
        self._control = node.create_client(Control, names.SIM_CONTROL)
        # The trial's bag recorder subscribes, writes and stops in the client's executor
        # thread (one timer for the whole run): destroying its subscriptions from this thread
        # while the executor waits on them raised InvalidHandle in the spin thread.
        self._bag_lock = threading.Lock()
        self._bag: Any = None                     # (NodeRecorder, stopped Event | None)
        if self.record_bags:
            node.create_timer(0.2, self._bag_tick)
        deadline = time.monotonic() + 90.0
        for client in (self._control,):
            while not client.wait_for_service(timeout_sec=1.0):
                self._check_alive()
                if time.monotonic() > deadline:
                    raise TrialError(f"service {client.srv_name} did not come up")
        self.client.wait_for_robots(timeout=90.0)
        self._camera_seen = False

    def _bag_tick(self) -> None:
        """Executor thread: poll the current trial's recorder, or stop it when asked."""
        with self._bag_lock:
            if self._bag is None:
                return
            recorder, stopped = self._bag
            if stopped is None:
                recorder.poll()
                return
            self._bag = None
        recorder.stop()
        stopped.set()

    def _stop_bag(self, recorder) -> None:
        """Stop ``recorder`` in the executor thread and wait for it (10 s at most)."""
        stopped = threading.Event()
        with self._bag_lock:
            if self._bag is not None and self._bag[0] is recorder:
                self._bag = (recorder, stopped)
            else:
                stopped.set()
        if not stopped.wait(10.0):
            with self._bag_lock:
                self._bag = None
            recorder.stop()                      # the executor is gone: nothing waits on it

    def _on_world(self, msg) -> None:
        with self.client.lock:
            self.world = msg

    def _check_alive(self) -> None:
        dead = self.processes.dead()
        if dead:
            raise TrialError(f"fleet processes exited: {', '.join(dead)} (see logs/)")

    def recover(self, timeout: float = 90.0) -> list[str]:
        """Start exited fleet processes again and wait until they are back; their names.

        Call it between trials from the main thread (see ``FleetProcesses``). Raises
        ``FleetDown`` when a process cannot be brought back (see ``FleetProcesses.respawn``)
        or does not come back within ``timeout`` seconds.
        """
        stale = self._protocol_endpoints()     # a killed process's endpoints linger a while
        again = self.processes.respawn()
        if not again:
            return []
        with self.client.lock:
            for name in again:
                self.client.states.pop(name, None)   # wait for the new process's state
        if any(name not in self.robot_ids for name in again):
            self._camera_seen = False                # simulator or detector: check again
        try:
            if not self._control.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"service {self._control.srv_name} did not come back")
            self.client.wait_for_robots(timeout=timeout)
            for name in again:
                if name in self.robot_ids:
                    self._wait_peers_know(name, stale, timeout)
        except TimeoutError as exc:
            raise FleetDown(f"restarted {', '.join(again)}, but the fleet did not come back: "
                            f"{exc}") from None
        return again

    def _protocol_endpoints(self) -> dict[str, set[tuple[str, bytes]]]:
        """Namespace -> (kind, gid) of each writer to the requester's offer inbox and each
        reader of the request broadcast, in this client's view of the graph."""
        node = self.client.node
        found: dict[str, set[tuple[str, bytes]]] = {}
        for kind, infos in (
                ("offers", node.get_publishers_info_by_topic(
                    names.robot_topic(REQUESTER, names.OFFERS))),
                ("requests", node.get_subscriptions_info_by_topic(names.HELP_REQUESTS))):
            for info in infos:
                found.setdefault(info.node_namespace, set()).add((kind, bytes(info.endpoint_gid)))
        return found

    def _wait_peers_know(self, robot: str, stale: dict[str, set[tuple[str, bytes]]],
                         timeout: float) -> None:
        """Wait until the restarted ``robot`` has taken up the protocol with the requester.

        Why: the protocol topics are volatile; a request sent before the new process's reader
        matched the requester's writer never reaches it (a trial run at once after a respawn
        found the forklift silent, and was rightly judged invalid). A robot creates its writer
        to a peer's offer inbox when it sees that peer, and subscribes the request broadcast at
        start: both endpoints of the new process (gids the killed one did not have) in this
        client's view mean discovery went both ways; the robot's own "peers" event may go out
        before this client hears it.
        """
        namespace = f"/{robot}"
        old = stale.get(namespace, set())

        def taken_up() -> bool:
            new = self._protocol_endpoints().get(namespace, set()) - old
            return {kind for kind, _gid in new} == {"offers", "requests"}

        self.client.wait_for(taken_up, timeout,
                             f"{robot} to take up the protocol with {REQUESTER} after its restart")

    def close(self) -> None:
        try:
            if self.client is not None:
                self.client.close()
        finally:
            self.processes.stop()

    # ------------------------------------------------------------------ simulator

    def _sim_control(self, command: int, argument: str = ""):
        """The simulator's ~/control service, signed with the operator key when auth is on."""
        from help_msgs.srv import Control

        request = Control.Request(command=command, argument=argument)
        if self._operator is not None:
            self._operator.sign(request, names.SIM_CONTROL)
        return self.client.call(self._control, request, timeout=20.0)

    def _load_scenario(self, text: str) -> None:
        from help_msgs.srv import Control

        response = self._sim_control(Control.Request.LOAD_SCENARIO, text)
        if not response.success:
            raise TrialError(f"the simulator refused the scenario: {response.message}")

    def step_simulation(self) -> int:
        """Advance the simulator by one step (signed ~/control); returns the new step."""
        from help_msgs.srv import Control

        response = self._sim_control(Control.Request.STEP)
        if not response.success:
            raise TrialError(f"simulator step failed: {response.message}")
        if self.step_pause:
            time.sleep(self.step_pause)
        return int(response.message.split()[-1]) if response.message else 0

    def world_robot(self, robot_id: str):
        """``robot_id`` in the latest /world/state (help_msgs/RobotState), or None."""
        world = self.world
        if world is None:
            return None
        return next((r for r in world.robots if r.robot_id == robot_id), None)

    def pallet_cell(self, pallet_id: str) -> tuple[int, int] | None:
        """Cell of ``pallet_id`` in the latest /world/state, or None if it is not there."""
        world = self.world
        if world is None or pallet_id not in world.pallet_ids:
            return None
        cell = world.pallets[list(world.pallet_ids).index(pallet_id)]
        return (cell.x, cell.y)

    # ------------------------------------------------------------------ one trial

    def run_trial(self, spec: exp2.TrialSpec, strategies: Sequence[str]) -> dict[str, Any]:
        """Run one trial through the fleet and return its record (also written as JSON)."""
        self._check_alive()
        name = f"trial_{spec.seed:06d}"
        map_path = self.out_dir / "maps" / f"{name}.yaml"
        write_atomic(map_path, trial_map_text(self.grid, spec))
        self.client.clear()
        self._load_scenario(scenario_text(spec, map_path))
        if not self._camera_seen:
            # the simulator creates the camera topic with the first scenario's robots
            camera = names.robot_topic(REQUESTER, names.CAMERA_IMAGE)
            node = self.client.node
            self.client.wait_for(lambda: node.count_subscribers(camera) > 0
                                 and node.count_publishers(camera) > 0, 60.0,
                                 f"the simulator and the detector on {camera}")
            self._camera_seen = True
        robots = [spec.requester, *spec.helpers]
        # The map first (the tasks name regions only the trial's map has), then the robots'
        # trial set-up; each call resets the robot, which then plans and publishes its state.
        self._reconfigure({r.robot_id: {"map_file": str(map_path), "tasks": []} for r in robots},
                          need_plan=False)
        self._reconfigure({r.robot_id: {"start_cell": list(r.start), "tasks": list(r.tasks),
                                        "capabilities": r.capabilities,
                                        "robot_type": r.robot_type} for r in robots},
                          need_plan=True)
        started = time.monotonic()
        recorder = self._start_bag(name)
        try:
            record = self._protocol_and_execution(spec, strategies, name, started, recorder)
        finally:
            if recorder is not None:
                node_recorder, writer = recorder
                self._stop_bag(node_recorder)
                writer.close()
        write_atomic(self.out_dir / f"{name}.json", json.dumps(record, indent=1))
        return record

    def _reconfigure(self, values: dict[str, dict[str, Any]], *, need_plan: bool) -> None:
        """Reconfigure every robot, then wait until each published its reset state. With auth
        on, the client holds the operator key and sends a signed ~/control CONFIGURE (the only
        way in auth mode enforce); with auth off, set_parameters. A map_file must lie in the
        map_dir the fleet was started with (OUT/maps)."""
        since = time.monotonic()
        for robot_id, params in values.items():
            self.client.set_params(robot_id, **params)
        # 'ready': the robot has planned and adopted its own tasks after the reset
        self.client.wait_ready(list(values), since=since, timeout=60.0)
        if need_plan:
            # the requester must be on its way: its plan leads into the pallet
            self.client.wait_for(lambda: len(self.client.states[REQUESTER].plan) > 1, 10.0,
                                 f"{REQUESTER}'s own plan")

    def _start_bag(self, name: str):
        if not self.record_bags:
            return None
        from ros2_lite import bag
        from ros2_lite.bag_ros import NodeRecorder

        bag_dir = self.out_dir / "bags" / name
        if bag_dir.exists():
            import shutil
            shutil.rmtree(bag_dir)
        bag_dir.parent.mkdir(parents=True, exist_ok=True)
        writer = bag.BagRecorder(bag_dir, storage="mcap")
        topics = list(FLEET_TOPICS) + [names.robot_topic(REQUESTER, names.CONFLICTS)]
        topics += [names.robot_topic(r, t) for r in self.robot_ids for t in PER_ROBOT_TOPICS]
        node_recorder = NodeRecorder(self.client.node, writer, topics=topics,
                                     log=lambda _text: None)
        # subscribing, writing and stopping all happen in the client's executor thread
        with self._bag_lock:
            self._bag = (node_recorder, None)
        return node_recorder, writer

    def _protocol_and_execution(self, spec: exp2.TrialSpec, strategies: Sequence[str],
                                name: str, started: float, recorder) -> dict[str, Any]:
        from help_msgs.msg import HelpAck

        if recorder is not None:
            # the request is volatile: record only once the bag's reader of /help/requests is
            # matched with every robot (a fixed pause was too short on a loaded machine)
            node_recorder = recorder[0]

            # and so are the bag's readers of the picker's offers and acks with every forklift
            # (the robots make those writers when they see a peer; the bag polls the graph)
            helpers = len(self.robot_ids) - 1
            wanted = {names.HELP_REQUESTS: len(self.robot_ids),
                      names.robot_topic(REQUESTER, names.OFFERS): helpers,
                      names.robot_topic(REQUESTER, names.ACKS): helpers}

            def bag_listens() -> bool:
                return all(node_recorder.matched_publishers(topic) >= n
                           for topic, n in wanted.items())

            self.client.wait_for(bag_listens, 20.0,
                                 "the bag to subscribe the request, offer and ack topics")
        # A camera frame per step: the pallet comes into view on the first one. Should that
        # frame be lost (a loaded machine), a further step brings another; the picker stays
        # blocked in front of the pallet meanwhile.
        request = None
        for _ in range(5):
            self.step_simulation()
            try:
                request = self.client.request_of(REQUESTER, timeout=6.0 + self.llm_slack)
                break
            except TimeoutError:
                continue
        if request is None:
            raise TrialError(f"{REQUESTER} sent no help request after 5 camera frames")
        rid = request.request_id

        abandoned = object()

        def decided():
            committed = [a for _, a in self.client.acks if a.request_id == rid
                         and a.result == HelpAck.COMMITTED]
            if committed:
                return committed[0]
            failed = [e for e in self.client.events if e.get("robot") == REQUESTER
                      and e.get("event") == "no_feasible_offer"]
            if failed:
                return failed[0]
            return abandoned if self.abandon_award is not None and self.abandon_award() else None

        outcome = self.client.wait_for(decided, self.award_timeout, f"the award of {rid}")
        if outcome is abandoned:
            raise TrialError(f"the award wait for {rid} was abandoned")
        decided_at = time.monotonic()
        winner = outcome.helper_id if isinstance(outcome, HelpAck) else None
        missing = self._missing_answers(rid)
        died = self.processes.dead()
        offers = [offer_record(m, i) for i, m in enumerate(
            m for _, m in self.client.offers if m.request_id == rid)]
        # the simulator executes the awarded help (also in a trial that is invalid already:
        # the fault benchmark drives such trials to their end)
        trace = self._execute(spec, winner, offers) if winner is not None else None
        steps = trace["steps"][-1]["step"] if trace and trace["steps"] else 0
        cleared = bool(trace and trace["cleared"])
        picker = self.world_robot(REQUESTER)
        outcomes = exp2.evaluate_strategies([offer_from_record(r) for r in offers], spec.help_site,
                                            self.grid, strategies)
        record = {
            "trial": name,
            "seed": spec.seed,
            "map": spec.map_name,
            "spec": spec.to_dict(),
            "request": {"request_id": rid, "description": request.description,
                        "conflict_cell": [request.conflict_cell.x, request.conflict_cell.y],
                        "conflict_description": request.conflict_description,
                        "required_capabilities": list(request.required_capabilities)},
            "offers": offers,
            "awarded": winner,
            "strategies": {s: vars(o) for s, o in outcomes.items()},
            "rules": {k: c.as_dict() for k, c in strategies_of(offers, spec, self.grid).items()},
            "cleared": cleared,
            "pallet_cell": self.pallet_cell("blocker"),
            "requester_cell": [picker.cell.x, picker.cell.y] if picker else None,
            "execution_steps": steps,
            "execution_trace": trace,
            "protocol_seconds": round(decided_at - started, 3),
        }
        record["realised"] = execute.ros_realised(record, self.grid)
        died = sorted(set(died) | set(self.processes.dead()))
        if missing or died:
            # a trial with an absent robot would be judged on fewer offers: biased, not valid
            reasons = ([f"no answer from {', '.join(missing)}"] if missing else []) + (
                [f"fleet processes exited: {', '.join(died)}"] if died else [])
            record.update(error=f"invalid: {'; '.join(reasons)}", invalid=True,
                          missing_answers=missing, exited=died)
        return record

    def _missing_answers(self, rid: str) -> list[str]:
        """Forklifts without an answer (offer or decline) to ``rid``, after a short grace for
        answers still on their way to this runner."""
        helpers = {r for r in self.robot_ids if r != REQUESTER}

        def missing() -> list[str]:
            return sorted(helpers - set(self.client.answers(rid)))

        try:
            self.client.wait_for(lambda: not missing(), ANSWER_GRACE,
                                 f"every forklift's answer to {rid}")
        except TimeoutError:
            pass
        return missing()

    def _world_after(self, step: int, timeout: float = 10.0):
        """The world state of simulator step ``step`` (or later)."""
        return self.client.wait_for(
            lambda: self.world if self.world is not None and self.world.step >= step else None,
            timeout, f"the world state of step {step}")

    def _execute(self, spec: exp2.TrialSpec, winner: str, offers: list[dict]) -> dict[str, Any]:
        """Step the awarded help to its end; the per-step trace of helper, pallet and picker.

        Step 0 is the world step at which the simulator adopted the helper's help plan (the
        runner waits for it before stepping). Stops when the pallet is down, the picker is at
        its goal and the helper's plan is done, or after ``max_steps`` steps.
        """
        offer = next(o for o in offers if o["helper"] == winner and o["can_help"])
        plan = [tuple(c) for c in offer["plan"]]
        drop = tuple(offer["help_regions"]["drop_site"][0])

        def adopted():
            robot = self.world_robot(winner)
            if robot is None or int(robot.plan_step) != 0:
                return None
            cells = cells_from_msgs(robot.plan)
            return self.world if cells == plan else None

        world = self.client.wait_for(adopted, 20.0, f"the simulator adopting {winner}'s plan")
        adopted_step = int(world.step)
        helper = self.world_robot(winner)
        picker = self.world_robot(REQUESTER)
        trace: dict[str, Any] = {
            "adopted_step": adopted_step,
            "helper_start": [helper.cell.x, helper.cell.y],
            "requester_start": [picker.cell.x, picker.cell.y],
            "steps": [], "cleared": False,
        }
        goal = tuple(spec.requester.regions[f"{REQUESTER}_goal"][0])
        for _ in range(self.max_steps):
            step = self.step_simulation()
            world = self._world_after(step)
            helper = self.world_robot(winner)
            picker = self.world_robot(REQUESTER)
            pallet = self.pallet_cell("blocker")
            on_drop = pallet == drop and not helper.carrying
            trace["steps"].append({
                "step": int(world.step) - adopted_step,
                "helper": [helper.cell.x, helper.cell.y],
                "pallet_on_drop": bool(on_drop),
                "requester": [picker.cell.x, picker.cell.y],
                "helper_status": helper.status,
            })
            moved = pallet not in (None, tuple(spec.help_site))
            at_goal = (picker.cell.x, picker.cell.y) == goal
            trace["cleared"] = trace["cleared"] or (moved and at_goal)
            done = int(helper.plan_step) >= len(helper.plan) - 1
            if trace["cleared"] and done:
                break
        return trace


def strategies_of(offers: list[dict], spec: exp2.TrialSpec, grid: GridMap
                  ) -> dict[str, strategies.Choice]:
    """Every selection rule's choice on the trial's answers (see ``exp2.strategies``)."""
    return strategies.choose_all(offers, spec.help_site, grid.distance)


def remove_incomplete_bags(bags: Path) -> list[str]:
    """Remove the bags in ``bags`` without ``metadata.yaml`` (a run killed while recording
    leaves one, unreadable, for a trial that has no record); their names."""
    import shutil

    removed = []
    if not bags.is_dir():
        return removed
    for bag_dir in sorted(bags.iterdir()):
        if bag_dir.is_dir() and not (bag_dir / "metadata.yaml").is_file():
            shutil.rmtree(bag_dir, ignore_errors=True)
            removed.append(bag_dir.name)
    return removed


def write_summary(out_dir: Path, results: list[dict], grid: GridMap,
                  failed: Sequence[dict] = (), stopped: str = "") -> exp2.Summary:
    """summary.md, summary.json, fig3_added_time.png and fig2_paths.png in ``out_dir``.

    ``results`` are the valid records (the figures); ``failed`` the records of trials that
    failed or are invalid (counted and listed, never in the figures); ``stopped`` why the run
    stopped early, if it did.
    """
    from warehouse_experiments.exp2 import summarize

    results = [r for r in results if "error" not in r]
    summary = exp2.summarize(results)
    analysis = summarize.analyse([*results, *failed], grid, execute_offers=False)
    if stopped:
        analysis["stopped"] = stopped
    write_atomic(out_dir / "summary.md", summarize.markdown({"run": analysis}) + "\n")
    write_atomic(out_dir / "summary.json", json.dumps(analysis, indent=1))
    if results:
        summarize.plot_added_time(analysis, out_dir / "fig3_added_time.png")
        example = next((r for r in results if r["awarded"]), None)
        if example is not None:
            offer = next(o for o in example["offers"] if o["helper"] == example["awarded"])
            helper = next(h for h in example["spec"]["helpers"]
                          if h["robot_id"] == example["awarded"])
            from stl_planner.formula import conjoin_texts
            from stl_planner.planner import plan

            trial_grid = grid.with_regions({k: [list(c) for c in v]
                                            for k, v in helper["regions"].items()})
            original = plan(trial_grid, tuple(offer["helper_cell"]),
                            conjoin_texts(helper["tasks"]) or "true",
                            horizon=example["spec"]["horizon"])
            exp2.plot_paths(
                grid, [tuple(c) for c in original.path], [tuple(c) for c in offer["plan"]],
                out_dir / "fig2_paths.png",
                help_site=tuple(example["spec"]["help_site"]),
                drop_site=tuple(offer["help_regions"].get("drop_site", [[-1, -1]])[0]),
                regions=helper["regions"],
                title=(f"{example['trial']}: {example['awarded']} original vs. with help "
                       f"(tau_help={offer['tau_help']}, tau_new={offer['tau_new']})"),
            )
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="run_trials", description="Experiment 2 of the paper through the real ROS nodes.",
        epilog="Exit status: 0 every trial valid; 3 the run finished but some trials failed or "
               "are invalid (a robot did not answer, a fleet process exited; listed in "
               "summary.md, run again by a rerun); 1 the run stopped early (a fleet process "
               "could not be restarted) or no trial finished; 2 bad arguments; 130 "
               "interrupted.")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1, help="seed of the first trial")
    parser.add_argument("--strategies", default="optimal,closest,first")
    parser.add_argument("--out", type=Path, default=Path("results/exp2"))
    parser.add_argument("--llm-backend", default="template",
                        choices=("template", "llm", "llm-local"),
                        help="llm: one shared llm_node serves every robot; llm-local: a model "
                             "in each robot process")
    parser.add_argument("--bidding-window", type=float, default=8.0)
    parser.add_argument("--horizon", type=int, default=80,
                        help="planning horizon H (two random pnp jobs on this map can need "
                             "more than 50 steps)")
    parser.add_argument("--no-bags", action="store_true", help="do not record rosbags")
    parser.add_argument("--llm-memo", type=int, default=None, metavar="N",
                        help="llm_node's answer memo size (0 = every call served by the model; "
                             "default: the node's)")
    args = parser.parse_args(argv)
    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    unknown = [s for s in strategies if s not in exp2.STRATEGIES]
    if unknown:
        print(f"run_trials: unknown strategies {unknown}; choose from {exp2.STRATEGIES}",
              file=sys.stderr)
        return 2
    if "optimal" not in strategies:
        strategies.insert(0, "optimal")
    args.out.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    def on_term(signum, frame) -> None:  # noqa: ARG001
        raise KeyboardInterrupt  # stop the fleet and summarise, as on Ctrl-C

    signal.signal(signal.SIGTERM, on_term)
    grid = GridMap.load(default_map_path())
    interrupted = False
    results: list[dict] = []
    failed: list[dict] = []               # this run's failed or invalid trials
    stopped = ""                          # why the run stopped before its last trial
    written: list[str] = []
    experiment = None
    todo = []
    for seed in range(args.seed, args.seed + args.trials):
        done = _recorded(args.out / f"trial_{seed:06d}.json", args.horizon)
        if done is not None:
            results.append(done)
        else:
            todo.append(seed)
    if results:
        print(f"run_trials: {len(results)} trials already recorded in {args.out}, "
              f"{len(todo)} to run", file=sys.stderr)
    if not todo:                      # else the Experiment does it, as for every user of it
        removed = remove_incomplete_bags(args.out / "bags")
        if removed:
            print(f"run_trials: removed {len(removed)} incomplete bags of an interrupted run "
                  f"(no metadata.yaml; their trials have no record): {', '.join(removed)}",
                  file=sys.stderr)
    try:
        if todo:
            experiment = Experiment(args.out, llm_backend=args.llm_backend,
                                    bidding_window=args.bidding_window, horizon=args.horizon,
                                    max_steps=args.horizon + 40, record_bags=not args.no_bags,
                                    llm_memo=args.llm_memo)
        bar = tqdm(todo, desc="trials", unit="trial")
        for n, seed in enumerate(bar):
            spec = exp2.generate_trial(grid, seed, horizon=args.horizon)
            try:
                again = experiment.recover()
                if again:
                    tqdm.write(f"run_trials: restarted {', '.join(again)} (exited) before "
                               f"trial seed {seed}")
            except FleetDown as exc:
                stopped = f"{exc}; {len(todo) - n} trials not run"
                tqdm.write(f"run_trials: stopping: {stopped}")
                break
            try:
                record = experiment.run_trial(spec, strategies)
            except FleetDown as exc:
                stopped = f"{exc}; {len(todo) - n - 1} trials not run"
                record = {"trial": f"trial_{seed:06d}", "seed": seed, "error": str(exc)}
            except (TrialError, TimeoutError, ValueError) as exc:
                record = {"trial": f"trial_{seed:06d}", "seed": seed, "error": str(exc)}
            if "error" in record:
                if "spec" not in record:
                    write_atomic(args.out / f"trial_{seed:06d}.json",
                                 json.dumps(record, indent=1))
                failed.append(record)
                tqdm.write(f"trial seed {seed}: {record['error']}")
                if stopped:
                    break
                continue
            written.append(record["trial"])
            results.append(record)
            bar.set_postfix(cleared=sum(r["cleared"] for r in results))
    except KeyboardInterrupt:
        interrupted = True
        print("\nrun_trials: interrupted; summarising the finished trials", file=sys.stderr)
    except OSError as exc:
        print(f"run_trials: cannot write in {args.out}: {exc}\n"
              f"run_trials: {len(written)} new trial records were written completely this run "
              f"({', '.join(written[-3:]) or 'none'}{' ...' if len(written) > 3 else ''}); "
              f"{len(results)} complete records in all; a rerun resumes after them",
              file=sys.stderr)
        return 1
    except TrialError as exc:
        print(f"run_trials: {exc}", file=sys.stderr)
        return 1
    finally:
        if experiment is not None:
            experiment.close()
    if failed:
        print(f"run_trials: {len(failed)} trials failed or are invalid (not in the figures; a "
              f"rerun runs them again):", file=sys.stderr)
        for record in failed[:20]:
            print(f"  seed {record['seed']}: {record['error']}", file=sys.stderr)
    if stopped:
        print(f"run_trials: the run stopped early: {stopped}", file=sys.stderr)
    if not results:
        print("run_trials: no trial finished", file=sys.stderr)
        return 1
    results.sort(key=lambda r: r["seed"])
    try:
        write_summary(args.out, results, grid, failed=failed, stopped=stopped)
    except OSError as exc:
        print(f"run_trials: the {len(results)} trial records are complete, but the summary "
              f"could not be written: {exc}", file=sys.stderr)
        return 1
    print((args.out / "summary.md").read_text())
    print(f"\nresults: {args.out}/ (trial_*.json, summary.md, fig3_added_time.png, "
          f"fig2_paths.png{', bags/' if not args.no_bags else ''})")
    if interrupted:
        return 130
    if stopped:
        return 1
    return EXIT_SOME_INVALID if failed else 0


def _recorded(path: Path, horizon: int) -> dict | None:
    """A complete earlier record of this trial with the same horizon (None: run it)."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if "error" in record or record.get("spec", {}).get("horizon") != horizon:
        return None
    return record


if __name__ == "__main__":
    sys.exit(main())
