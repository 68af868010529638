"""Signer epochs and keystore views over DDS (issue #27, points 8 and 9).

The simulator runs in auth mode enforce from its keystore *view* (``-p keystore:=`` the view
the fleet launcher gives it: the registry and warehouse_sim's key only, no $HELP_KEYSTORE).
Two processes sign ``~/control`` requests as "operator" -- this test process with two signers
and ``help-keys sign`` run twice as a separate process -- and the simulator takes them all in
any interleaving; a replay of any of them is still refused. Before epochs the first signer was
locked out as ``replay`` for good once a later one had signed.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("cryptography")

import yaml  # noqa: E402

from help_common import auth, names  # noqa: E402
from help_common.keystore import Keystore, fleet_key_ids  # noqa: E402
from help_common.qos import WORLD_QOS  # noqa: E402
from help_common.secure_io import fill_message  # noqa: E402
from help_msgs.msg import WorldState  # noqa: E402
from help_msgs.srv import Control  # noqa: E402
from warehouse_testing import ProcessGroup, TestNode, predicate, services, wait_for  # noqa: E402

pytestmark = pytest.mark.multiprocess

SCENARIO = """
name: epochs
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0]}
"""


def cli_signed_step(keystore: Keystore) -> Control.Request:
    """A STEP request signed as operator by another process (``help-keys sign``)."""
    out = subprocess.run(
        [sys.executable, "-m", "help_common.keystore", "sign", "--keystore", str(keystore.root),
         names.SIM_CONTROL, "help_msgs/srv/Control_Request",
         f"{{command: {Control.Request.STEP}}}"],
        capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return fill_message(Control.Request(), yaml.safe_load(out.stdout))


def test_two_operator_processes_interleave_and_replays_stay_refused(ros_env, ros_domain,
                                                                     tmp_path):
    keystore = Keystore.create(tmp_path / "keys", fleet_key_ids(["mobile_1"]))
    view = keystore.view(auth.SIMULATOR_ID)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(SCENARIO)
    env = {k: v for k, v in ros_env.items() if k != "HELP_KEYSTORE"}
    env["HELP_AUTH_MODE"] = "enforce"
    group = ProcessGroup(tmp_path / "logs", env)
    tn = TestNode(ros_domain, "epochs_test")
    worlds: list[WorldState] = []
    try:
        group.start("sim", [sys.executable, "-m", "warehouse_sim.sim_node", "--ros-args",
                            "-p", f"keystore:={view.root}", "-p", f"scenario_file:={scenario}",
                            "-p", "autostart:=false", "-p", "robot_timeout:=0.0"])
        tn.node.create_subscription(WorldState, names.WORLD_STATE, worlds.append, WORLD_QOS)
        control = tn.node.create_client(Control, names.SIM_CONTROL)
        procs = list(group)

        # the first call only once the simulator is fully discovered (its world state has
        # arrived, the client sees the server): a request sent while the reply path is still
        # being matched can go unanswered
        wait_for(tn, services(names.SIM_CONTROL),
                 predicate("the client sees the server", control.service_is_ready),
                 predicate("a world state", lambda: bool(worlds)),
                 timeout=90, processes=procs)

        def call(request: Control.Request) -> Control.Response:
            future = control.call_async(request)
            wait_for(tn, predicate(f"an answer of ~/control (epoch {request.auth.epoch:#x})",
                                   future.done), timeout=60, processes=procs)
            return future.result()

        first = keystore.load_signer(auth.OPERATOR_ID)     # oldest, lowest counters
        cli_a = cli_signed_step(keystore)                   # another process, same id
        second = keystore.load_signer(auth.OPERATOR_ID)
        assert len({first.epoch, second.epoch, cli_a.auth.epoch}) == 3
        assert cli_a.auth.signer_id == auth.OPERATOR_ID
        assert cli_a.auth.counter > first.next_counter()   # what used to lock `first` out

        def step(signer: auth.Signer) -> Control.Request:
            return signer.sign(Control.Request(command=Control.Request.STEP), names.SIM_CONTROL)

        accepted = []
        for request in (cli_a, step(first), step(second), step(first), cli_signed_step(keystore),
                        step(first), step(second)):
            response = call(request)
            assert response.success, (request.auth.epoch, response.message)
            accepted.append((request, int(response.message.split()[-1])))
        steps = [s for _, s in accepted]
        assert steps == list(range(steps[0], steps[0] + len(steps)))
        for request, _ in accepted[:3]:                     # replays of either process
            response = call(request)
            assert not response.success and "replay" in response.message, response.message
        wait_for(tn, predicate(f"world at step {steps[-1]}",
                               lambda: bool(worlds) and worlds[-1].step == steps[-1]),
                 timeout=60, processes=procs)
        assert worlds[-1].auth.signer_id == auth.SIMULATOR_ID   # it signs from its view
    finally:
        tn.close()
        group.stop()
    group.assert_healthy()
    log = group["sim"].log_text()
    assert f"keystore {view.root}" in log, log[-2000:]
