"""Fleet launcher: a planner, an optional simulator and N robots, each its own process.

``scripts/launch_fleet.sh FLEET.yaml`` runs ``python -m warehouse_bringup.fleet FLEET.yaml``.
The fleet file (see ``config/fleet_demo.yaml``)::

    planner: {enabled: true, parameters: {}}          # python -m stl_planner.planner_node
    simulator:                                        # python -m warehouse_sim.sim_node
      enabled: auto                                   # true | false | auto (= if importable)
      parameters: {step_period: 0.5}
      scenario: {pallets: [], events: []}             # inline scenario (robots: the fleet's)
    llm: {parameters: {memo_entries: 256}}            # llm_node's (when a robot uses llm)
    per_robot_nodes:                                  # started in every robot's namespace
      - {module: warehouse_sim.detector_node, name: conflict_detector, enabled: auto,
         parameters: {backend: opencv}}
    defaults: {strategy: optimal, llm_backend: template}   # parameters of every robot
    domain: 7                      # ROS_DOMAIN_ID (1-9 for fleets); --domain and an exported
                                   # ROS_DOMAIN_ID win over it (a warning says so)
    auth: enforce                                     # enforce | warn | off (README, Security)
    keystore: ~/keys/demo                             # default: ~/.local/state/warehouse_help/...
    robots:
      - {id: mobile_1, robot_type: mobile_picker, capabilities: "...", start_cell: [7, 0],
         tasks: ["F(shelf_d)"]}

Ctrl-C (or SIGTERM) stops the robots first, then the simulator and the planner: SIGINT, then
SIGTERM after ``--grace`` seconds, then SIGKILL. Before anything starts (``--dry-run`` too)
``fleet_check`` checks the whole file and lists every problem with its line and key (exit 2).
Plain Python (no rclpy), so the fleet file checks are unit-tested.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from help_agent.parameters import PARAMETERS
from help_common import names
from warehouse_bringup.supervisor import RestartPolicy, Supervisor

PLANNER_MODULE = "stl_planner.planner_node"
SIMULATOR_MODULE = "warehouse_sim.sim_node"
ROBOT_MODULE = "help_agent.robot_node"
LLM_MODULE = "help_agent.llm_node"


class FleetError(ValueError):
    """The fleet file cannot be used; the message says where and why."""


@dataclass(frozen=True)
class ProcessSpec:
    """One process of the fleet."""

    name: str
    argv: list[str]
    role: str                         # planner | simulator | robot | robot_node


@dataclass
class Fleet:
    robots: list[dict[str, Any]]
    planner: dict[str, Any] = field(default_factory=dict)
    simulator: dict[str, Any] = field(default_factory=dict)
    per_robot_nodes: list[dict[str, Any]] = field(default_factory=list)
    source: str = ""
    llm: dict[str, Any] = field(default_factory=dict)   # llm_node's section: {parameters: {}}
    domain: int | None = None         # None: the environment's ROS_DOMAIN_ID
    auth: str | None = None           # None: default_auth_mode()
    keystore: str = ""                # "": help_common.keystore.default_keystore_dir(name)


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def section_enabled(section: dict[str, Any], module: str, what: str) -> bool:
    value = section.get("enabled", "auto")
    if value == "auto":
        return _importable(module)
    if isinstance(value, bool):
        if value and not _importable(module):
            raise FleetError(f"{what} is enabled but {module} cannot be imported")
        return value
    raise FleetError(f"{what}.enabled must be true, false or auto, got {value!r}")


def load_fleet(path: str | Path) -> Fleet:
    """Read a fleet file and check everything it says (``fleet_check``: every problem at once,
    each with its line and key) before anything starts."""
    from warehouse_bringup import fleet_check

    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise FleetError(f"cannot read fleet file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise FleetError(f"{path}: not UTF-8 text") from None
    problems = fleet_check.check_fleet_text(text, str(path), base_dir=Path(path).parent)
    if problems:
        count = f"{len(problems)} problem{'s' if len(problems) > 1 else ''}"
        shown = [p.replace("\n", "\n    ") for p in problems]
        raise FleetError(f"{path}: {count}:\n  " + "\n  ".join(shown))
    return fleet_from_dict(yaml.safe_load(text), source=str(path))


def fleet_from_dict(data: Any, source: str = "<fleet>") -> Fleet:
    """Check a parsed fleet file: known keys, unique valid robot ids, known robot parameters."""
    if not isinstance(data, dict):
        raise FleetError(f"{source}: a fleet file is a mapping with a 'robots' list")
    unknown = set(data) - {"planner", "simulator", "llm", "per_robot_nodes", "defaults", "robots",
                           "map_file", *SECURITY_KEYS}
    if unknown:
        raise FleetError(f"{source}: unknown keys {sorted(unknown)}")
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, dict):
        raise FleetError(f"{source}: 'defaults' must be a mapping of robot parameters")
    if data.get("map_file"):
        defaults = {"map_file": data["map_file"], **defaults}
    robots_in = data.get("robots")
    if not isinstance(robots_in, list) or not robots_in:
        raise FleetError(f"{source}: 'robots' must be a non-empty list")
    robots: list[dict[str, Any]] = []
    seen: set[str] = set()
    for i, entry in enumerate(robots_in):
        if not isinstance(entry, dict) or "id" not in entry:
            raise FleetError(f"{source}: robots[{i}] needs an 'id'")
        robot_id = str(entry["id"])
        try:
            names.robot_topic(robot_id, names.STATE)
        except ValueError as exc:
            raise FleetError(f"{source}: robots[{i}]: {exc}") from None
        if robot_id in seen:
            raise FleetError(f"{source}: robot id {robot_id!r} appears twice")
        seen.add(robot_id)
        params = {**defaults, **{k: v for k, v in entry.items() if k != "id"}}
        bad = sorted(set(params) - set(PARAMETERS))
        if bad:
            raise FleetError(f"{source}: robot {robot_id}: unknown parameters {bad}; known: "
                             f"{', '.join(sorted(PARAMETERS))}")
        robots.append({"id": robot_id, **params})
    sections = {}
    for key in ("planner", "simulator", "llm"):
        section = data.get(key) or {}
        if not isinstance(section, dict):
            raise FleetError(f"{source}: '{key}' must be a mapping")
        if not isinstance(section.get("parameters") or {}, dict):
            raise FleetError(f"{source}: '{key}.parameters' must be a mapping")
        sections[key] = section
    extra = data.get("per_robot_nodes") or []
    if not isinstance(extra, list) or not all(isinstance(e, dict) and "module" in e
                                              for e in extra):
        raise FleetError(f"{source}: 'per_robot_nodes' must be a list of {{module: ...}}")
    fleet = Fleet(robots, sections["planner"], sections["simulator"], extra, source,
                  llm=sections["llm"])
    return _with_security(fleet, data, source)


# ---------------------------------------------------------------------- security (issue #12)
SECURITY_KEYS = ("domain", "auth", "keystore")


def _with_security(fleet: Fleet, data: dict[str, Any], source: str) -> Fleet:
    """Check and keep the fleet file's ``domain``, ``auth`` and ``keystore``."""
    from help_common import auth, domains

    try:
        if data.get("domain") is not None:
            fleet.domain = domains.check_domain(data["domain"])
        if data.get("auth") is not None:
            fleet.auth = auth.check_mode(data["auth"])
    except ValueError as exc:
        raise FleetError(f"{source}: {exc}") from None
    fleet.keystore = str(data.get("keystore") or "")
    return fleet


def default_auth_mode() -> str:
    """The fleet-wide default: every message must be signed by the id it speaks for."""
    return "enforce"


def keystore_folder(fleet: Fleet, keystore_dir: str | Path | None = None,
                    name: str | None = None) -> Path | None:
    """The keystore folder ``fleet`` uses (None with auth off); creates nothing."""
    from help_common import keystore as ks

    if (fleet.auth or default_auth_mode()) == "off":
        return None
    label = name or (Path(fleet.source).stem if fleet.source else "fleet")
    return Path(keystore_dir or fleet.keystore or ks.default_keystore_dir(label)).expanduser()


def resolve_domain(cli: int | None, environ: Mapping[str, str],
                   file_domain: int | None) -> tuple[int | None, str, str]:
    """The ROS domain, where it came from, and a warning ('' for none).

    ROS users' order: ``--domain`` > an exported ``ROS_DOMAIN_ID`` > the fleet file's
    ``domain``. The warning says when a lower one that differs is overridden (the issue #26
    finding: an exported 41 was silently replaced by the file's 7)."""
    from help_common.domains import check_domain

    exported = str(environ.get("ROS_DOMAIN_ID", "") or "").strip()
    if cli is not None:
        domain, origin = check_domain(cli), "--domain"
    elif exported:
        try:
            domain, origin = check_domain(exported), "$ROS_DOMAIN_ID"
        except ValueError as exc:
            raise FleetError(f"exported ROS_DOMAIN_ID={exported[:20]!r}: {exc}; unset it or "
                             "pass --domain") from None
    elif file_domain is not None:
        return file_domain, "the fleet file's domain", ""
    else:
        return None, "default (0)", ""
    lower = [(int(exported), "exported ROS_DOMAIN_ID")] if origin == "--domain" and \
        exported.isdigit() else []
    if file_domain is not None:
        lower.append((file_domain, "the fleet file's domain"))
    overridden = [f"{what} {value}" for value, what in lower if value != domain]
    warning = (f"WARNING: ROS domain {domain} from {origin} overrides "
               f"{' and '.join(overridden)}") if overridden else ""
    return domain, origin, warning


def security_env(fleet: Fleet, *, keystore_dir: str | Path | None = None,
                 name: str | None = None) -> dict[str, str]:
    """Environment of every process of ``fleet``: its auth mode and keystore (created with a
    key for every signer of the fleet when missing), localhost discovery, and its domain."""
    from help_common import keystore as ks

    mode = fleet.auth or default_auth_mode()
    env = {"HELP_AUTH_MODE": mode, "ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get(
        "ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")}
    if fleet.domain is not None:
        env["ROS_DOMAIN_ID"] = str(fleet.domain)
    folder = keystore_folder(fleet, keystore_dir, name)
    if folder is not None:
        try:
            store = ks.Keystore.create(folder, ks.fleet_key_ids(r["id"] for r in fleet.robots))
        except (ks.KeystoreError, OSError) as exc:
            raise FleetError(f"{fleet.source}: keystore {folder}: {exc}") from None
        env["HELP_KEYSTORE"] = str(store.root.resolve())
    return env


def view_id(spec: ProcessSpec) -> str | None:
    """The key id a fleet process signs as (None: it signs nothing, e.g. the llm_node):
    planner, warehouse_sim, the robot id, ``<robot>.detector`` for a per-robot node."""
    from help_common import auth

    if spec.role == "planner":
        return auth.PLANNER_ID
    if spec.role == "simulator":
        return auth.SIMULATOR_ID
    if spec.role == "robot":
        return spec.name
    if spec.role == "robot_node":
        return auth.detector_id(spec.name.split("/", 1)[0])
    return None


def with_keystore_views(specs: Sequence[ProcessSpec], keystore: str | Path | None
                        ) -> list[ProcessSpec]:
    """``specs`` with ``-p keystore:=<view>`` for every process that signs (issue #27): each
    gets a keystore view holding only its own private key (help_common.keystore,
    ``Keystore.view``), so the operator's and the other processes' keys stay in the main
    keystore. A parameter rather than $HELP_KEYSTORE, so that every launcher of ``spec.argv``
    (the supervisor, the trial runner, the fault bench's respawn) passes it. No keystore
    (auth off): ``specs`` unchanged."""
    if not keystore:
        return list(specs)
    from help_common import keystore as ks

    store = ks.Keystore(keystore)
    out = []
    for spec in specs:
        key_id = view_id(spec)
        if key_id is None or "--ros-args" not in spec.argv:
            out.append(spec)
            continue
        try:
            view = store.view(key_id)
        except (ks.KeystoreError, OSError) as exc:
            raise FleetError(f"keystore {store.root}: view for {spec.name}: {exc}") from None
        at = spec.argv.index("--ros-args") + 1
        argv = [*spec.argv[:at], "-p", f"keystore:={_ros_value(str(view.root))}",
                *spec.argv[at:]]
        out.append(ProcessSpec(spec.name, argv, spec.role))
    return out


def _ros_value(value: Any) -> str:
    """A parameter value as ``-p name:=value`` text (YAML flow style)."""
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix(
        "\n...").strip()


def _param_args(params: dict[str, Any]) -> list[str]:
    args: list[str] = []
    for key, value in params.items():
        if value is None or (isinstance(value, list) and not value):
            continue                               # an empty list has no ROS type; keep default
        args += ["-p", f"{key}:={_ros_value(value)}"]
    return args


def scenario_robots(fleet: Fleet) -> list[dict[str, Any]]:
    """The fleet's robots as simulator scenario entries (so they exist from step 0)."""
    return scenario_robots_of(fleet.robots)


def scenario_robots_of(robots: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Robot entries (``id`` and parameters) as simulator scenario entries."""
    out = []
    for robot in robots:
        entry: dict[str, Any] = {"id": robot["id"],
                                 "type": robot.get("robot_type", PARAMETERS["robot_type"][0]),
                                 "start": list(robot.get("start_cell",
                                                         PARAMETERS["start_cell"][0]))}
        entry["capabilities"] = robot.get("capabilities", PARAMETERS["capabilities"][0])
        out.append(entry)
    return out


def llm_node_process(fleet: Fleet, *, python: str = sys.executable) -> ProcessSpec | None:
    """The fleet's one shared ``llm_node`` when any robot uses ``llm_backend: llm`` (its
    model_path and llm_n_ctx come from the first such robot, the rest from the fleet file's
    ``llm.parameters``), else ``None``."""
    users = [r for r in fleet.robots
             if str(r.get("llm_backend", PARAMETERS["llm_backend"][0])).strip().lower() == "llm"]
    if not users:
        return None
    params: dict[str, Any] = {}
    if users[0].get("model_path"):
        params["model_path"] = str(users[0]["model_path"])
    if users[0].get("llm_n_ctx"):
        params["n_ctx"] = int(users[0]["llm_n_ctx"])
    params.update(fleet.llm.get("parameters") or {})
    return ProcessSpec("llm_node", [python, "-m", LLM_MODULE, "--ros-args", "-r",
                                    f"__ns:=/{names.LLM_NAMESPACE}", *_param_args(params)], "llm")


def processes(fleet: Fleet, *, python: str = sys.executable,
              scenario_dir: str | None = None,
              state_file: str | None = None, write_files: bool = True) -> list[ProcessSpec]:
    """Command lines of every process, in start order (planner, simulator, robots).

    ``write_files`` False (``--dry-run``): the scenario file is named but not written.

    ``state_file``: where the simulator saves its world (a restarted one continues from it),
    unless the fleet file sets the simulator's ``state_file`` parameter itself.
    """
    specs: list[ProcessSpec] = []
    if section_enabled(fleet.planner, PLANNER_MODULE, "planner"):
        specs.append(ProcessSpec("planner", [
            python, "-m", PLANNER_MODULE, "--ros-args", "-r",
            f"__ns:=/{names.PLANNER_NAMESPACE}", *_param_args(fleet.planner.get("parameters")
                                                               or {})], "planner"))
    llm = llm_node_process(fleet, python=python)
    if llm is not None:
        specs.append(llm)
    if section_enabled(fleet.simulator, SIMULATOR_MODULE, "simulator"):
        params = dict(fleet.simulator.get("parameters") or {})
        scenario = fleet.simulator.get("scenario")
        if scenario is not None:
            if not isinstance(scenario, dict):
                raise FleetError(f"{fleet.source}: simulator.scenario must be a mapping")
            scenario = {**scenario, "robots": scenario.get("robots") or scenario_robots(fleet)}
            folder = Path(scenario_dir or tempfile.gettempdir())
            target = folder / f"fleet_scenario_{os.getpid()}.yaml"
            if write_files:
                folder.mkdir(parents=True, exist_ok=True)
                target.write_text(yaml.safe_dump(scenario, sort_keys=False), encoding="utf-8")
            params["scenario_file"] = str(target)
        params.setdefault("robots", [r["id"] for r in fleet.robots])
        if state_file:
            params.setdefault("state_file", state_file)
        specs.append(ProcessSpec("simulator", [python, "-m", SIMULATOR_MODULE, "--ros-args",
                                               *_param_args(params)], "simulator"))
    for robot in fleet.robots:
        params = {k: v for k, v in robot.items() if k != "id"}
        if params.get("map_file") and not params.get("map_dir"):
            # robots read maps only below their read-only map_dir (issue #27): the fleet
            # file's own map folder is the one it means
            params["map_dir"] = str(Path(str(params["map_file"])).expanduser().resolve().parent)
        specs.append(ProcessSpec(robot["id"], [
            python, "-m", ROBOT_MODULE, "--ros-args", "-r", f"__ns:=/{robot['id']}",
            "-r", f"__node:={names.ROBOT_NODE_NAME}", *_param_args(params)], "robot"))
        for extra in fleet.per_robot_nodes:
            module = str(extra["module"])
            if not section_enabled(extra, module, f"per_robot_nodes {module}"):
                continue
            node_args = ["-r", f"__node:={extra['name']}"] if extra.get("name") else []
            extra_params = dict(extra.get("parameters") or {})
            specs.append(ProcessSpec(f"{robot['id']}/{module.rsplit('.', 1)[-1]}", [
                python, "-m", module, "--ros-args", "-r", f"__ns:=/{robot['id']}",
                *node_args, *_param_args(extra_params)], "robot_node"))
    return specs


def stop_processes(running: Sequence[tuple[ProcessSpec, subprocess.Popen]], *,
                   grace: float = 5.0) -> None:
    """Stop a fleet's processes: robots first, then the simulator and the planner; SIGINT,
    then SIGTERM after ``grace`` seconds, then SIGKILL."""
    rank = {"robot_node": 0, "robot": 1, "simulator": 2, "planner": 3}
    order = sorted(running, key=lambda sp: rank.get(sp[0].role, 0))
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 1.0)):
        alive = [p for _, p in order if p.poll() is None]
        if not alive:
            break
        for proc in alive:
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(p.poll() is None for p in alive):
            time.sleep(0.05)


def run(specs: Sequence[ProcessSpec], *, log_dir: Path | None = None, grace: float = 5.0,
        settle: float = 0.0, respawn: bool = True) -> int:
    """Start every process under supervision (crashed ones are restarted with back-off when
    ``respawn``), wait for Ctrl-C/SIGTERM, then stop them robots first."""
    stop = {"flag": False}

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    supervisor = Supervisor(specs, policy=RestartPolicy(enabled=respawn), log_dir=log_dir)
    fatal: dict[str, str] = {}
    try:
        for item in supervisor.items:
            if stop["flag"]:
                break
            supervisor.start(item)
            if item.spec.role in ("planner", "simulator") and settle:
                time.sleep(settle)
        while not stop["flag"]:
            time.sleep(0.2)
            supervisor.poll()
            fatal = supervisor.fatal()
            if fatal:
                # a configuration error (exit 2) does not heal by restarting: stop the fleet
                break
    finally:
        stop_processes(supervisor.running(), grace=grace)
        supervisor.close_logs()
        counts = {k: v for k, v in supervisor.restart_counts().items() if v}
        print(f"[fleet] stopped (restarts: {counts or 'none'})", flush=True)
    if fatal:
        for name, why in fatal.items():
            print(f"launch_fleet: {name} exited with a configuration error (exit code 2), so "
                  f"the fleet was stopped: {why}", file=sys.stderr, flush=True)
        return 2
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="launch_fleet.sh", description="Start a planner, a simulator and N robot nodes.",
        epilog="Exit status: 0 after Ctrl-C/SIGTERM; 2 for a bad fleet file, or when a process "
               "exited with status 2 (a configuration error such as a bad key or parameter: it "
               "is not restarted, the fleet is stopped and its last log line printed). The "
               "launcher's processes get SIGTERM when the launcher dies, even by SIGKILL. A "
               "restarted simulator continues from its last world state (state file in "
               "--log-dir or the temporary folder, removed when the launcher stops).")
    ap.add_argument("fleet", help="fleet YAML (see warehouse_bringup/config/fleet_demo.yaml)")
    ap.add_argument("--dry-run", action="store_true",
                    help="check the fleet file, print the domain, auth mode, keystore and the "
                         "commands, and exit; writes no file and creates no keystore")
    ap.add_argument("--log-dir", type=Path, default=None,
                    help="write each process's output to DIR/<name>.log (default: terminal)")
    ap.add_argument("--grace", type=float, default=5.0,
                    help="seconds each process gets to stop after SIGINT")
    ap.add_argument("--settle", type=float, default=1.0,
                    help="seconds to wait after starting the planner and the simulator")
    ap.add_argument("--no-respawn", action="store_true",
                    help="do not restart processes that exit (default: restart with back-off)")
    ap.add_argument("--domain", type=int, default=None,
                    help="ROS_DOMAIN_ID; precedence: --domain, then an exported "
                         "$ROS_DOMAIN_ID, then the fleet file's 'domain' (a differing one "
                         "that is overridden is warned about)")
    ap.add_argument("--auth", choices=("enforce", "warn", "off"), default=None,
                    help="authentication mode (default: the fleet file's 'auth', else enforce)")
    ap.add_argument("--keystore", default=None, help="keystore folder (created if missing)")
    args = ap.parse_args(argv)
    try:
        fleet = load_fleet(args.fleet)
        # one state file per launcher run: a fresh launch starts from the scenario, a
        # simulator restarted by the supervisor continues from its last world
        state_file = Path(args.log_dir or tempfile.gettempdir()) / f"sim_state_{os.getpid()}.json"
        specs = processes(fleet, scenario_dir=str(args.log_dir or tempfile.gettempdir()),
                          state_file=str(state_file), write_files=not args.dry_run)
        fleet.domain, origin, warning = resolve_domain(args.domain, os.environ, fleet.domain)
        fleet.auth = args.auth or fleet.auth
        env = {} if args.dry_run else security_env(fleet, keystore_dir=args.keystore)
        specs = with_keystore_views(specs, env.get("HELP_KEYSTORE"))
    except (FleetError, ValueError) as exc:
        print(f"launch_fleet: {exc}", file=sys.stderr)
        return 2
    if warning:
        print(f"launch_fleet: {warning}", file=sys.stderr, flush=True)
    if args.dry_run:
        folder = keystore_folder(fleet, args.keystore)
        shown = "0" if fleet.domain is None else str(fleet.domain)
        print(f"# ROS_DOMAIN_ID={shown} ({origin}), auth {fleet.auth or default_auth_mode()}, "
              f"keystore {folder or '-'}"
              f"{' (created at launch when missing)' if folder and not folder.exists() else ''}")
        for spec in specs:
            print(" ".join(shlex.quote(a) for a in spec.argv))
        return 0
    os.environ.update(env)
    os.environ.pop("HELP_KEYSTORE", None)     # each process gets its own view (-p keystore)
    print(f"[fleet] ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} ({origin}), auth "
          f"{env['HELP_AUTH_MODE']}, keystore {env.get('HELP_KEYSTORE', '-')}", flush=True)
    try:
        return run(specs, log_dir=args.log_dir, grace=args.grace, settle=args.settle,
                   respawn=not args.no_respawn)
    finally:
        state_file.unlink(missing_ok=True)
        if not args.log_dir:             # a scenario file in --log-dir stays with the logs
            (Path(tempfile.gettempdir()) / f"fleet_scenario_{os.getpid()}.yaml").unlink(
                missing_ok=True)


if __name__ == "__main__":
    sys.exit(main())
