"""help_common.secure_io over DDS in one process: enforce drops, warn delivers, both count."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("cryptography")

from std_msgs.msg import String  # noqa: E402

from help_common import auth, secure_io  # noqa: E402
from help_common.keystore import Keystore  # noqa: E402
from help_common.qos import PROTOCOL_QOS, STATE_QOS  # noqa: E402
from help_msgs.msg import HelpOffer  # noqa: E402
from warehouse_testing import matched, predicate, wait_for  # noqa: E402

pytestmark = pytest.mark.multiprocess


def test_enforce_drops_warn_delivers_and_both_count(ros_node, tmp_path):
    store = Keystore.create(tmp_path / "ks", ["forklift_1", "forklift_2"])
    node = ros_node.node
    got: dict[str, list[HelpOffer]] = {"enforce": [], "warn": []}
    stats = {mode: secure_io.DropStats() for mode in got}
    subs = {}
    for mode in got:
        ctx = secure_io.load_context(mode, str(store.root), None)
        subs[mode] = secure_io.make_verified_subscription(
            node, HelpOffer, f"/{mode}/help/offers", got[mode].append, PROTOCOL_QOS,
            ctx.verifier, mode=mode, stats=stats[mode])
    signer = store.load_signer("forklift_1")
    for mode in got:
        pub = secure_io.make_signed_publisher(node, HelpOffer, f"/{mode}/help/offers",
                                              PROTOCOL_QOS, signer)
        plain = node.create_publisher(HelpOffer, f"/{mode}/help/offers", PROTOCOL_QOS)
        wait_for(ros_node, matched(pub), matched(plain), timeout=30)
        pub.publish(HelpOffer(request_id="r1", helper_id="forklift_1"))   # genuine
        plain.publish(HelpOffer(request_id="r1", helper_id="forklift_2"))  # unsigned
        forged = store.load_signer("forklift_2").sign(
            HelpOffer(request_id="r1", helper_id="forklift_1"), f"/{mode}/help/offers")
        plain.publish(forged)                                             # wrong signer
    wait_for(ros_node, predicate("every message counted and delivered", lambda: all(
        s.accepted == 1 and s.total() == 2 for s in stats.values())
        and len(got["warn"]) == 3 and len(got["enforce"]) == 1,
        seen=lambda: str({m: s.snapshot() for m, s in stats.items()})), timeout=30)
    assert [m.helper_id for m in got["enforce"]] == ["forklift_1"]
    assert len(got["warn"]) == 3                       # warn delivers what it counted
    for s in stats.values():
        assert s.snapshot()["by_reason"] == {"unsigned": 1, "wrong_signer": 1}
    assert got["enforce"][0].auth.signer_id == "forklift_1"


def test_types_without_auth_pass_through_and_drop_stats_are_published(ros_node, tmp_path):
    store = Keystore.create(tmp_path / "ks", ["forklift_1"])
    node = ros_node.node
    pub = secure_io.make_signed_publisher(node, String, "/plain", 10,
                                          store.load_signer("forklift_1"))
    received: list[String] = []
    ctx = secure_io.load_context("enforce", str(store.root), None)
    secure_io.make_verified_subscription(node, String, "/plain", received.append, 10,
                                         ctx.verifier, mode="enforce")
    wait_for(ros_node, matched(pub), timeout=30)
    pub.publish(String(data="hello"))
    wait_for(ros_node, predicate("the plain message", lambda: received), timeout=30)
    stats = secure_io.DropStats()
    snapshots: list[dict] = []
    node.create_subscription(String, f"/{node.get_name()}/auth_drops",
                             lambda m: snapshots.append(json.loads(m.data)), STATE_QOS)
    secure_io.publish_drop_stats(node, stats, period_s=0.1)
    from help_common import auth

    stats.count(auth.Verdict(False, "replay", "forklift_1"))
    wait_for(ros_node, predicate("a published drop count", lambda: any(
        s["by_reason"].get("replay") == 1 for s in snapshots)), timeout=30)


@pytest.mark.parametrize("value, expected", [(False, "off"), ("enforce", "enforce")])
def test_auth_mode_parameter_takes_yaml_off_and_a_view(ros_node, tmp_path, value, expected):
    """``-p auth_mode:=off`` reaches the node as the boolean false (ROS's YAML): it means off,
    it must not kill the node with a parameter type error. With a keystore view the node signs
    as the view's id and verifies every registered signer."""
    import rclpy
    from rclpy.parameter import Parameter

    from help_common import auth

    store = Keystore.create(tmp_path / "ks", ["forklift_1", auth.OPERATOR_ID])
    view = store.view("forklift_1")
    node = rclpy.create_node("auth_param_test", context=ros_node.context, parameter_overrides=[
        Parameter("auth_mode", value=value), Parameter("keystore", value=str(view.root))])
    try:
        ctx = secure_io.auth_from_node(node, "forklift_1")
        assert ctx.mode == expected
        if expected == "off":
            assert ctx.signer is None
            return
        operator = store.load_signer(auth.OPERATOR_ID)
        msg = operator.sign(HelpOffer(request_id="r1", helper_id="operator"), "/t")
        assert ctx.verifier.verify(msg, "/t", auth.OPERATOR_ID).ok
        assert ctx.signer.signer_id == "forklift_1"
        other = rclpy.create_node("auth_param_test2", context=ros_node.context,
                                  parameter_overrides=[
                                      Parameter("auth_mode", value="enforce"),
                                      Parameter("keystore", value=str(view.root))])
        try:      # the view has no operator key: a node cannot be talked into signing as it
            with pytest.raises(SystemExit, match="no private key"):
                secure_io.auth_from_node(other, auth.OPERATOR_ID)
        finally:
            other.destroy_node()
    finally:
        node.destroy_node()


@pytest.mark.parametrize("mode", ["enforce", "warn", "off"])
def test_authorize_request_refuses_only_what_enforce_must(tmp_path, mode):
    """The one check of the simulator's and the robots' signed ~/control."""
    from help_msgs.srv import Control

    store = Keystore.create(tmp_path / "ks", ["forklift_1", auth.OPERATOR_ID])
    ctx = secure_io.load_context(mode, str(store.root), None)
    operator = store.load_signer(auth.OPERATOR_ID)
    robot = store.load_signer("forklift_1")
    service = "/forklift_1/help_agent/control"
    warnings: list[str] = []

    def ask(signer) -> str:
        request = Control.Request(command=Control.Request.RESET)
        if signer is not None:
            signer.sign(request, service)
        return secure_io.authorize_request(ctx, request, service, [auth.OPERATOR_ID],
                                           warnings.append)

    assert ask(operator) == ""
    for wrong in (robot, None):
        refusal = ask(wrong)
        assert refusal.startswith("not authorised") if mode == "enforce" else refusal == ""
    assert bool(warnings) == (mode != "off")
