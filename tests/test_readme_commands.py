"""Every command quoted in the README's bash code blocks is either run here or skipped for a
stated reason, and every script's ``--help`` is complete, quick and harmless.

How: the bash blocks of README.md are split into commands (backslash continuations joined,
comments dropped, leading ``VAR=value`` assignments kept as environment). Each command must
match one rule of :data:`RULES`: ``run`` (run as quoted, must exit 0), ``smoke`` (a node that
runs until stopped: it must still be alive after a few seconds and stop on SIGINT) or ``skip``
(with the reason). A command no rule matches fails, so a new README command must be classified.
For a skipped ``scripts/...`` command the options it uses must appear in the script's ``--help``.

The Docker files cannot be run here (no Docker engine); they are checked statically at the end,
and so is the claim that node scripts start inside the venv however they are launched.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SCRIPTS = ROOT / "scripts"
VENV_PYTHON = ROOT / ".venv" / "bin" / "python"
INSTALL = ROOT / "ros2_ws" / "install"


@dataclass(frozen=True)
class Rule:
    """How the README commands matching ``pattern`` (a regex on the command) are handled."""

    pattern: str
    kind: str  # "run" | "smoke" | "skip"
    reason: str = ""


LIVE = "needs a running fleet or a recorded bag; tests/test_cli_on_live_fleet.py covers the verbs"
SYSTEM_ROS = ("system ROS / Docker only (the PyPI wheels have no `ros2 run` or `launch`); "
              "test_node_scripts_start_outside_the_venv starts what `ros2 run` would")
LONG_NODE = "starts nodes that run until Ctrl-C; its options are checked against --help"
LONG_RUN = "a long run (minutes to hours); its options are checked against --help"

RULES: tuple[Rule, ...] = (
    Rule(r"^(source|\.) scripts/env\.sh$", "skip", "shell set-up: every command here runs in it"),
    Rule(r"^export ROS_DOMAIN_ID=\d+$", "skip", "shell set-up: the test leases its own domain"),
    Rule(r"^scripts/[\w.]+ (-h|--help)$", "run"),
    Rule(r"^scripts/launch_fleet\.sh \S+ --dry-run$", "run"),
    Rule(r"^stl-plan ", "run"),
    Rule(r"^ros2 interface show ", "run"),
    Rule(r"^python -m stl_planner\.planner_node --ros-args", "smoke"),
    Rule(r"^ros2_ws/install/stl_planner/lib/stl_planner/planner_node --ros-args", "smoke"),
    Rule(r"^ros2 (run|launch) ", "skip", SYSTEM_ROS),
    Rule(r"^ros2 (topic|node|service|param|bag) ", "skip", LIVE),
    Rule(r"^python -m help_common\.keystore ", "skip",
         "needs a fleet keystore and a live fleet; tests/test_security_fleet.py covers it"),
    Rule(r"^docker ", "skip", "no Docker engine here; see test_docker_* for the static checks"),
    Rule(r"^scripts/demo\.sh$", "skip",
         "the 3-trial demo (about a minute); tests/test_readme_commands.py runs its --help, "
         "the Exp2 tests run the trial runner"),
    Rule(r"^scripts/demo\.sh --trials 1 --no-bags$", "skip",
         "its flags by test_demo_* on stubbed trials; the real run by "
         "test_demo_one_trial_without_bags (WAREHOUSE_HELP_README_DEMO=1)"),
    Rule(r"^scripts/demo\.sh ", "skip", "multi-process trials (15-60 s); options checked"),
    Rule(r"^scripts/test\.sh", "skip", "the whole test suite, which this test is part of"),
    Rule(r"^scripts/launch_fleet\.sh ", "skip", LONG_NODE),
    Rule(r"^scripts/launch_robot\.sh ", "skip", LONG_NODE),
    Rule(r"^scripts/run_trials\.sh ", "skip", LONG_RUN),
    Rule(r"^scripts/replay_trial\.sh ", "skip", "needs a recorded bag (run_trials.sh first)"),
    Rule(r"^scripts/bench_\w+ ", "skip", LONG_RUN),
    Rule(r"^scripts/summarize_trials ", "skip", "needs a results folder of run_trials.sh"),
    Rule(r"^scripts/fleet_keys\.sh ", "skip", "writes a keystore; its options are checked"),
)


@dataclass(frozen=True)
class Command:
    """One README command: its words and the environment assignments before it."""

    words: tuple[str, ...]
    env: tuple[tuple[str, str], ...]

    @property
    def text(self) -> str:
        return shlex.join(self.words)


def readme_commands(text: str) -> list[Command]:
    """The commands of every ```bash block of ``text``."""
    commands: list[Command] = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M):
        pending = ""
        for line in re.sub(r"\\\n[ \t]*", " ", block).splitlines():
            pending = f"{pending}\n{line}" if pending else line
            try:
                words = shlex.split(pending, comments=True)
            except ValueError:  # a quoted argument goes on in the next line
                continue
            pending = ""
            env = []
            while words and re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", words[0]):
                key, _, value = words.pop(0).partition("=")
                env.append((key, value))
            if words:
                commands.append(Command(tuple(words), tuple(env)))
        assert not pending, f"README bash block with an unclosed quote: {pending!r}"
    return commands


def rule_for(command: Command) -> Rule | None:
    """The first rule matching ``command``."""
    return next((r for r in RULES if re.search(r.pattern, command.text)), None)


COMMANDS = readme_commands(README.read_text(encoding="utf-8"))


def _shell(words: list[str] | tuple[str, ...], env: dict[str, str],
           deactivate: bool = False) -> list[str]:
    """``words`` run by bash after ``source scripts/env.sh`` (and ``deactivate``)."""
    prologue = f"set +u; source {shlex.quote(str(SCRIPTS / 'env.sh'))} >/dev/null 2>&1 || exit 90;"
    if deactivate:  # what a shell with only ROS and the workspace sourced looks like
        venv_bin = shlex.quote(str(VENV_PYTHON.parent))
        prologue += (" deactivate || exit 91; PATH=$(printf %s \"$PATH\" | tr : '\\n' | "
                     f"grep -vxF {venv_bin} | paste -sd: -); export PATH;")
    return ["bash", "-c", prologue + ' exec "$@"', "bash", *words]


@pytest.fixture(scope="module")
def env(ros_env: dict[str, str]) -> dict[str, str]:
    """The environment of every command: this test's leased domain, no colours."""
    return dict(ros_env, NO_COLOR="1", PYTHONUNBUFFERED="1")


def test_readme_has_commands() -> None:
    assert len(COMMANDS) >= 20, [c.text for c in COMMANDS]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: c.text[:60])
def test_every_readme_command_is_classified(command: Command) -> None:
    rule = rule_for(command)
    assert rule is not None, (
        f"README command {command.text!r} matches no rule of tests/test_readme_commands.py: "
        "add a run/smoke rule, or a skip rule with the reason it cannot run here")
    assert rule.kind in ("run", "smoke") or rule.reason


RUN = [c for c in COMMANDS if (r := rule_for(c)) is not None and r.kind == "run"]
SMOKE = [c for c in COMMANDS if (r := rule_for(c)) is not None and r.kind == "smoke"]
SKIPPED_SCRIPTS = [c for c in COMMANDS if (r := rule_for(c)) is not None and r.kind == "skip"
                   and c.words[0].startswith("scripts/")]


@pytest.mark.parametrize("command", RUN, ids=lambda c: c.text[:60])
def test_run_readme_command(command: Command, env: dict[str, str]) -> None:
    run_env = dict(env, **{k: v for k, v in command.env if k != "ROS_DOMAIN_ID"})
    proc = subprocess.run(_shell(command.words, run_env), cwd=ROOT, env=run_env,
                          capture_output=True, text=True, timeout=90)
    assert proc.returncode == 0, f"{command.text}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    assert proc.stdout.strip(), f"{command.text} printed nothing"


def _smoke(words: list[str] | tuple[str, ...], env: dict[str, str], deactivate: bool = False,
           ready_s: float = 60.0) -> None:
    """Start a node, wait (at most ``ready_s`` s) until it logs that it is up, require it
    still alive then, and stop it with SIGINT."""
    proc = subprocess.Popen(_shell(words, env, deactivate), cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    lines: list[str] = []
    up = threading.Event()

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if "[INFO]" in line:              # rclpy is up and the node logged its start
                up.set()
        up.set()                              # end of output: the process exited

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        up.wait(ready_s)
        early = proc.poll()
        if early is None:
            os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    reader.join(timeout=10)
    out = "".join(lines)
    assert early is None, f"{shlex.join(words)} exited early ({early}):\n{out[-3000:]}"
    assert "[INFO]" in out, f"{shlex.join(words)} logged nothing in {ready_s} s:\n{out[-3000:]}"
    assert not re.search(r"ModuleNotFoundError|ImportError", out), out[-3000:]


@pytest.mark.parametrize("command", SMOKE, ids=lambda c: c.text[:60])
def test_smoke_readme_node_command(command: Command, env: dict[str, str]) -> None:
    # An installed node script runs as `ros2 run` starts it: venv not activated.
    _smoke(command.words, dict(env, **{k: v for k, v in command.env if k != "ROS_DOMAIN_ID"}),
           deactivate=command.words[0].startswith("ros2_ws/install/"))


def _help(script: str, env: dict[str, str]) -> tuple[subprocess.CompletedProcess, float]:
    start = time.monotonic()
    proc = subprocess.run([str(SCRIPTS / script), "--help"], cwd="/", env=env,
                          capture_output=True, text=True, timeout=60)
    return proc, time.monotonic() - start


#: Scripts whose arguments, --help included, go on to another program (so no usage check).
HELP_PASSES_ON: dict[str, str] = {}   # scripts whose --help would do more than print help


@pytest.mark.parametrize("command", SKIPPED_SCRIPTS, ids=lambda c: c.text[:60])
def test_options_of_skipped_script_commands_are_in_its_help(command: Command,
                                                            env: dict[str, str]) -> None:
    script = command.words[0].removeprefix("scripts/")
    options = {w.split("=", 1)[0] for w in command.words[1:] if w.startswith("--")}
    if not options:
        return
    assert script not in HELP_PASSES_ON, f"{script}: {HELP_PASSES_ON.get(script)}"
    proc, _ = _help(script, env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    missing = sorted(o for o in options if o not in proc.stdout)
    assert not missing, f"{script} --help does not mention {missing}"


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("WAREHOUSE_HELP_README_DEMO"),
                    reason="the real multi-process demo (15 s idle, minutes on a loaded machine); "
                           "WAREHOUSE_HELP_README_DEMO=1 runs it")
def test_demo_one_trial_without_bags(env: dict[str, str], tmp_path: Path) -> None:
    """The issue's acceptance check: `scripts/demo.sh --no-bags --trials 1` exits 0."""
    out = tmp_path / "demo"
    proc = subprocess.run([str(SCRIPTS / "demo.sh"), "--no-bags", "--trials", "1", "--out",
                           str(out)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=400)
    assert proc.returncode == 0, f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    assert (out / "summary.json").is_file() and (out / "trial_000001.json").is_file()
    assert not (out / "bags").exists()
    assert f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}" in proc.stdout


STUB_RUN_TRIALS = """#!/usr/bin/env bash
# stub: record the arguments, write what the trial runner would
printf '%s\\n' "$@" > "$STUB_LOG"
out=""; bags=1
while [ $# -gt 0 ]; do
  case "$1" in --out) out=$2; shift 2 ;; --no-bags) bags=0; shift ;; *) shift ;; esac
done
mkdir -p "$out"; echo '{}' > "$out/summary.json"
[ "$bags" = 0 ] || mkdir -p "$out/bags/trial_000001"
"""


@pytest.fixture
def demo_copy(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """demo.sh in a repository copy whose setup.sh, run_trials.sh and ros2 are stubs."""
    root = tmp_path / "repo"
    (root / "scripts").mkdir(parents=True)
    (tmp_path / "bin").mkdir()
    stubs = {root / "scripts" / "demo.sh": (SCRIPTS / "demo.sh").read_text(),
             root / "scripts" / "setup.sh": "#!/usr/bin/env bash\n",
             root / "scripts" / "env.sh": "",
             root / "scripts" / "run_trials.sh": STUB_RUN_TRIALS,
             tmp_path / "bin" / "ros2": "#!/usr/bin/env bash\necho \"stub ros2 $*\"\n"}
    for path, text in stubs.items():
        path.write_text(text)
        path.chmod(0o755)
    env = dict(os.environ, PATH=f"{tmp_path / 'bin'}:{os.environ['PATH']}",
               STUB_LOG=str(tmp_path / "run_trials.args"))
    return root, env


def _demo(root: Path, env: dict[str, str], *args: str, cwd: Path | None = None):
    return subprocess.run([str(root / "scripts" / "demo.sh"), *args], cwd=cwd or root, env=env,
                          capture_output=True, text=True, timeout=30)


def test_demo_no_bags_exits_0_and_passes_options_on(demo_copy) -> None:
    root, env = demo_copy
    proc = _demo(root, env, "--no-bags", "--trials", "1", "--horizon", "60")
    assert proc.returncode == 0, proc.stderr
    args = Path(env["STUB_LOG"]).read_text().split()
    assert args == ["--trials", "1", "--seed", "1", "--out", str(root / "results" / "demo"),
                    "--no-bags", "--horizon", "60"]
    assert "stub ros2" not in proc.stdout


def test_demo_out_is_taken_from_the_cwd_and_used_for_the_bag(demo_copy, tmp_path) -> None:
    root, env = demo_copy
    work = tmp_path / "work"
    work.mkdir()
    proc = _demo(root, env, "--out", "mine", "--trials=2", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert "--out\n" + str(work / "mine") + "\n" in Path(env["STUB_LOG"]).read_text()
    assert f"stub ros2 bag info {work / 'mine' / 'bags' / 'trial_000001'}" in proc.stdout


def test_demo_refuses_to_empty_a_foreign_folder(demo_copy, tmp_path) -> None:
    root, env = demo_copy
    foreign = tmp_path / "precious"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("x")
    proc = _demo(root, env, "--out", str(foreign))
    assert proc.returncode == 2 and "refusing" in proc.stderr
    assert (foreign / "keep.txt").is_file() and not Path(env["STUB_LOG"]).exists()


def _help_in_a_copy(script: str, env: dict[str, str], tmp: Path) -> float:
    """Run ``--help`` of a copy of scripts/ in an empty repository (HOME there too); require
    that it exits 0 and creates nothing. Returns the seconds it took."""
    root = tmp / "repo"
    (root / "home").mkdir(parents=True)
    for path in SCRIPTS.iterdir():
        (root / "scripts").mkdir(exist_ok=True)
        (root / "scripts" / path.name).write_bytes(path.read_bytes())
        (root / "scripts" / path.name).chmod(path.stat().st_mode)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    start = time.monotonic()
    proc = subprocess.run([str(root / "scripts" / script), "--help"], cwd=root,
                          env=dict(env, HOME=str(root / "home")), capture_output=True,
                          text=True, timeout=60)
    seconds = time.monotonic() - start
    assert proc.returncode == 0 or script not in MY_SCRIPTS, proc.stderr[-2000:]
    after = sorted(p.relative_to(root) for p in root.rglob("*"))
    assert after == before, f"{script} --help created {sorted(set(after) - set(before))}"
    return seconds


#: Scripts whose --help must be instantaneous (the issue's "under a second").
INSTANT = {"setup.sh", "demo.sh"}
#: Script -> the argparse module whose every option its --help must name.
#: (launch_fleet.sh, bench_planner and bench_detector append their program's own --help.)
WRAPS = {"run_trials.sh": "warehouse_experiments.exp2.trial_runner"}
MY_SCRIPTS = ["setup.sh", "demo.sh", "launch_fleet.sh", "launch_robot.sh", "run_trials.sh",
              "bench_planner", "bench_detector"]


@pytest.mark.parametrize("script", MY_SCRIPTS)
def test_script_help_is_complete_quick_and_harmless(script: str, env: dict[str, str],
                                                    tmp_path: Path) -> None:
    proc, _ = _help(script, env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "--help" in proc.stdout and f"scripts/{script}" in proc.stdout, proc.stdout
    seconds = _help_in_a_copy(script, env, tmp_path)
    assert seconds < (1.0 if script in INSTANT else 10.0), f"{script} --help took {seconds:.1f} s"
    if script in WRAPS:
        ref = subprocess.run(_shell(["python", "-m", WRAPS[script], "--help"], env), cwd=ROOT,
                             env=env, capture_output=True, text=True, timeout=60)
        assert ref.returncode == 0, ref.stderr[-2000:]
        options = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", ref.stdout)) - {"--help"}
        missing = sorted(o for o in options if o not in proc.stdout)
        assert not missing, f"scripts/{script} --help omits {missing}"


OTHER_SCRIPTS = sorted(p.name for p in SCRIPTS.iterdir() if p.is_file() and p.name != "env.sh"
                       and p.name not in HELP_PASSES_ON and p.name not in MY_SCRIPTS)


@pytest.mark.parametrize("script", OTHER_SCRIPTS)
def test_every_other_script_has_a_harmless_help(script: str, env: dict[str, str],
                                         tmp_path: Path) -> None:
    """The other scripts too: --help exits 0, prints its usage, creates nothing."""
    proc, seconds = _help(script, env)
    assert proc.returncode == 0, f"{script} --help: {proc.returncode}\n{proc.stderr[-2000:]}"
    assert proc.stdout.strip(), f"{script} --help printed nothing"
    assert seconds < 20, f"{script} --help took {seconds:.1f} s"
    _help_in_a_copy(script, env, tmp_path)


# --- nodes start inside the venv however they are launched ------------------------------------

NODE_SCRIPTS = {
    "stl_planner": ["planner_node"],
    "warehouse_sim": ["sim_node", "detector_node"],
    "help_agent": ["robot_node"],
}


def _node_script(package: str, name: str) -> Path:
    return INSTALL / package / "lib" / package / name


@pytest.mark.parametrize("package,name", [(p, n) for p, ns in NODE_SCRIPTS.items() for n in ns])
def test_node_script_shebang_is_the_venv_python(package: str, name: str) -> None:
    script = _node_script(package, name)
    assert script.is_file(), f"{script} missing: run scripts/setup.sh"
    assert script.read_text().splitlines()[0] == f"#!{VENV_PYTHON}"


def test_node_scripts_start_outside_the_venv(env: dict[str, str]) -> None:
    """What `ros2 run` does with a system ROS: exec the script, venv not activated; here the
    script's interpreter must import every node's dependencies."""
    imports = ("import pyomo, highspy, cv2, rclpy, stl_planner.planner_node, "
               "warehouse_sim.sim_node, warehouse_sim.detector_node, help_agent.robot_node")
    interpreter = _node_script("stl_planner", "planner_node").read_text().splitlines()[0][2:]
    proc = subprocess.run(_shell([interpreter, "-c", imports], env, deactivate=True), cwd="/",
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # test_smoke_readme_node_command starts the installed planner_node this way.
    assert any(c.words[0].startswith("ros2_ws/install/") for c in SMOKE)


# --- Docker files and shell scripts (static: no Docker engine here) ----------------------------

SHELL_FILES = [*(f"scripts/{name}" for name in MY_SCRIPTS), "scripts/env.sh",
               "docker/entrypoint.sh"]


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck not installed")
def test_shell_files_are_shellcheck_clean() -> None:
    proc = subprocess.run(["shellcheck", *SHELL_FILES], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout[-4000:]



def test_docker_compose_services() -> None:
    """Every service builds the local image (never pulls); every node service stops cleanly."""
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    packages = {p.name for p in (ROOT / "ros2_ws" / "src").iterdir() if p.is_dir()}
    nodes = 0
    for name, service in compose["services"].items():
        assert service.get("pull_policy") == "build", name
        assert service.get("build", {}).get("dockerfile") == "docker/Dockerfile", name
        command = service["command"]
        words = shlex.split(command) if isinstance(command, str) else list(command)
        if words[:2] == ["ros2", "run"] or words[0].startswith("scripts/"):
            nodes += 1
            assert service.get("init") is True, name
            assert service.get("stop_signal") == "SIGINT", name
        if words[:2] == ["ros2", "run"]:
            assert words[2] in packages, name
            assert _node_script(words[2], words[3]).is_file(), name
        elif words[0].startswith("scripts/"):
            assert (ROOT / words[0]).is_file(), name
        for word in words:
            for path in re.findall(r"/ws/(\S+\.yaml)", word):
                assert (ROOT / path).is_file(), f"{name}: {path}"
    assert nodes >= 4


def test_dockerfile_layers_and_context() -> None:
    lines = [ln.strip() for ln in (ROOT / "docker" / "Dockerfile").read_text().splitlines()]
    assert lines[0].startswith("# syntax=docker/dockerfile:")
    copies = [i for i, ln in enumerate(lines) if ln.startswith("COPY ")]
    deps = next(i for i, ln in enumerate(lines) if "setup.sh --deps-only" in ln)
    whole = next(i for i, ln in enumerate(lines) if re.match(r"COPY \. ", ln))
    assert deps < whole, "the dependency layer must come before the sources"
    for i in copies:
        if i < whole:
            for src in lines[i].split()[1:-1]:
                assert (ROOT / src).is_file(), src
    assert any("--mount=type=cache" in ln for ln in lines[:whole])
    ignored = set((ROOT / ".dockerignore").read_text().split())
    for path in (".git", ".venv", "results", "ros2_ws/build", "ros2_ws/install", "ros2_ws/log"):
        assert path in ignored, path
