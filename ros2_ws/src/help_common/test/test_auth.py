"""help_common.auth and help_common.keystore: what a receiver accepts and what it drops."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("cryptography")

from help_common import auth  # noqa: E402
from help_common.keystore import Keystore, KeystoreError, fleet_key_ids  # noqa: E402
from help_msgs.msg import GridCell, HelpOffer, RobotState, WorldState  # noqa: E402

TOPIC = "/mobile_1/help/offers"


class FakeClock:
    """Wall clock in ns that the test moves by hand."""

    def __init__(self, start: int = 1_700_000_000 * 10**9) -> None:
        self.now = start

    def __call__(self) -> int:
        return self.now


@pytest.fixture
def clock():
    return FakeClock()


@pytest.fixture
def fleet(clock):
    signers = {i: auth.Signer(i, auth.generate_key(), 1, clock=clock)
               for i in ("forklift_1", "forklift_2", "mobile_1", auth.SIMULATOR_ID)}
    verifier = auth.Verifier(auth.registry_of(signers.values()), clock=clock, window=8)
    return signers, verifier


def offer(helper: str = "forklift_1", tau: int = 5) -> HelpOffer:
    return HelpOffer(request_id="mobile_1-1", helper_id=helper, can_help=True, tau_help=tau,
                     tau_new=2, plan=[GridCell(x=1, y=2), GridCell(x=2, y=2)])


def test_genuine_message_passes_once(fleet):
    signers, verifier = fleet
    msg = signers["forklift_1"].sign(offer(), TOPIC)
    assert len(bytes(msg.auth.signature)) == auth.SIGNATURE_BYTES
    assert verifier.verify(msg, TOPIC, "forklift_1").ok
    again = verifier.verify(msg, TOPIC, "forklift_1")
    assert (again.ok, again.reason) == (False, "replay")


@pytest.mark.parametrize("tamper", [
    lambda m: setattr(m, "tau_help", 1),
    lambda m: m.plan.append(GridCell(x=3, y=2)),
    lambda m: setattr(m.auth, "counter", m.auth.counter + 1),
    lambda m: setattr(m.auth, "stamp_ns", m.auth.stamp_ns + 1),
    lambda m: setattr(m.auth, "epoch", m.auth.epoch ^ 1),          # the epoch is signed too
    lambda m: setattr(m.header, "frame_id", "x"),
])
def test_tampered_field_is_rejected(fleet, tamper):
    signers, verifier = fleet
    msg = signers["forklift_1"].sign(offer(), TOPIC)
    tamper(msg)
    verdict = verifier.verify(msg, TOPIC, "forklift_1")
    assert (verdict.ok, verdict.reason) == (False, "bad_signature")


def test_genuine_message_on_another_topic_is_rejected(fleet):
    signers, verifier = fleet
    msg = signers["forklift_1"].sign(offer(), TOPIC)
    assert verifier.verify(msg, "/mobile_2/help/offers", "forklift_1").reason == "bad_signature"


def test_unsigned_and_wrong_signer_are_rejected(fleet):
    signers, verifier = fleet
    assert verifier.verify(offer(), TOPIC, "forklift_1").reason == "unsigned"
    # forklift_2 signs an offer that speaks for forklift_1
    msg = signers["forklift_2"].sign(offer("forklift_1"), TOPIC)
    assert verifier.verify(msg, TOPIC, "forklift_1").reason == "wrong_signer"
    # a signer that claims another id but holds a different key
    impostor = auth.Signer("forklift_1", auth.generate_key(), 1)
    forged = impostor.sign(offer(), TOPIC)
    forged.auth.stamp_ns = signers["forklift_1"]._clock()
    assert verifier.verify(forged, TOPIC, "forklift_1").reason == "bad_signature"


def test_unknown_key_and_version_are_rejected(fleet, clock):
    _, verifier = fleet
    stranger = auth.Signer("intruder", auth.generate_key(), 1, clock=clock)
    assert verifier.verify(stranger.sign(offer("intruder"), TOPIC), TOPIC, None
                           ).reason == "unknown_signer"
    other_version = auth.Signer("forklift_1", auth.generate_key(), 7, clock=clock)
    assert verifier.verify(other_version.sign(offer(), TOPIC), TOPIC, "forklift_1"
                           ).reason == "unknown_signer"


def test_timestamp_window(fleet, clock):
    signers, verifier = fleet
    old = signers["forklift_1"].sign(offer(), TOPIC)
    clock.now += int(31e9)
    assert verifier.verify(old, TOPIC, "forklift_1").reason == "stale"
    ahead = signers["forklift_1"].sign(offer(), TOPIC)
    clock.now -= int(10e9)
    assert verifier.verify(ahead, TOPIC, "forklift_1").reason == "future"


def test_reorder_within_window_is_accepted_and_beyond_it_is_not(fleet):
    signers, verifier = fleet
    s = signers["forklift_1"]
    msgs = [s.sign(offer(tau=i), TOPIC) for i in range(12)]
    assert verifier.verify(msgs[5], TOPIC, "forklift_1").ok
    assert verifier.verify(msgs[3], TOPIC, "forklift_1").ok       # late, unseen, in window
    assert verifier.verify(msgs[3], TOPIC, "forklift_1").reason == "replay"
    assert verifier.verify(msgs[11], TOPIC, "forklift_1").ok
    assert verifier.verify(msgs[4], TOPIC, "forklift_1").ok       # 11 - 8 < 4
    assert verifier.verify(msgs[2], TOPIC, "forklift_1").reason == "replay"   # out of window
    # counters are kept per (signer, topic): another topic has its own sequence
    other = s.sign(offer(), "/mobile_2/help/offers")
    assert verifier.verify(other, "/mobile_2/help/offers", "forklift_1").ok


def test_forged_message_does_not_advance_the_counter(fleet):
    signers, verifier = fleet
    genuine = signers["forklift_1"].sign(offer(), TOPIC)
    forged = signers["forklift_1"].sign(offer(), TOPIC)
    forged.auth.counter += 10**6
    forged.tau_help = 0
    assert verifier.verify(forged, TOPIC, "forklift_1").reason == "bad_signature"
    assert verifier.verify(genuine, TOPIC, "forklift_1").ok


def test_restarted_signer_continues_above_its_old_counters(fleet, clock):
    signers, verifier = fleet
    first = signers["forklift_1"]
    msgs = [first.sign(offer(), TOPIC) for _ in range(3)]
    clock.now += 1000
    restarted = auth.Signer("forklift_1", first._key, 1, clock=clock)
    new = restarted.sign(offer(), TOPIC)
    assert new.auth.counter > msgs[-1].auth.counter
    assert verifier.verify(msgs[-1], TOPIC, "forklift_1").ok
    assert verifier.verify(new, TOPIC, "forklift_1").ok


# ---------------------------------------------------------------------- epochs (issue #27)
def test_two_processes_with_one_id_never_lock_each_other_out(fleet, clock):
    """The red-team finding: the trial runner and a hand-typed signed Control both sign as
    "operator"; before epochs the later one's counters made the earlier one's 'replay'."""
    signers, verifier = fleet
    key = signers["forklift_1"]._key
    first = auth.Signer("forklift_1", key, 1, clock=clock)
    clock.now += 10**9
    second = auth.Signer("forklift_1", key, 1, clock=clock)       # counters far above first's
    assert first.epoch != second.epoch
    sent = []
    for i in range(6):
        for s in (second, first) if i % 2 else (first, second):
            msg = s.sign(offer(tau=i), TOPIC)
            assert msg.auth.epoch == s.epoch
            verdict = verifier.verify(msg, TOPIC, "forklift_1")
            assert verdict.ok, verdict
            sent.append(msg)
            clock.now += 1000
    for msg in sent:                                    # a replay of either is still refused
        verdict = verifier.verify(msg, TOPIC, "forklift_1")
        assert (verdict.ok, verdict.reason) == (False, "replay")
    assert sorted(verifier.epochs("forklift_1", TOPIC)) == sorted([first.epoch, second.epoch])


def test_same_counter_in_another_epoch_is_not_a_replay_but_a_copied_epoch_is(fleet, clock):
    signers, verifier = fleet
    key = signers["forklift_1"]._key
    a = auth.Signer("forklift_1", key, 1, clock=clock, epoch=1)
    b = auth.Signer("forklift_1", key, 1, clock=clock, epoch=2)
    ma, mb = a.sign(offer(), TOPIC), b.sign(offer(), TOPIC)
    assert ma.auth.counter == mb.auth.counter           # same clock: same first counter
    assert verifier.verify(ma, TOPIC, "forklift_1").ok
    assert verifier.verify(mb, TOPIC, "forklift_1").ok
    # an outsider cannot move a genuine message into a fresh epoch: the epoch is signed
    ma.auth.epoch = 3
    assert verifier.verify(ma, TOPIC, "forklift_1").reason == "bad_signature"
    assert 3 not in verifier.epochs("forklift_1", TOPIC)


def test_an_epoch_is_forgotten_once_its_messages_are_stale(fleet, clock):
    signers, verifier = fleet
    key = signers["forklift_1"]._key
    old = auth.Signer("forklift_1", key, 1, clock=clock)
    old_msg = old.sign(offer(), TOPIC)
    assert verifier.verify(old_msg, TOPIC, "forklift_1").ok
    clock.now += int(36e9)                              # past max_age_s + max_skew_s
    new = auth.Signer("forklift_1", key, 1, clock=clock)
    assert verifier.verify(new.sign(offer(), TOPIC), TOPIC, "forklift_1").ok
    assert verifier.epochs("forklift_1", TOPIC) == [new.epoch]    # the old epoch is gone ...
    assert verifier.verify(old_msg, TOPIC, "forklift_1").reason == "stale"   # ... and unneeded
    # a quiet epoch that comes back starts afresh (its old messages are stale)
    assert verifier.verify(old.sign(offer(), TOPIC), TOPIC, "forklift_1").ok


def test_epoch_cap_evicts_the_oldest_and_its_replays_stay_refused(clock):
    """MAX_EPOCHS: beyond the cap the epoch with the oldest newest message is evicted, and
    its timestamp becomes the slot's floor. Its messages are still inside the timestamp
    window, but none is newer than the floor: a replay is refused, not accepted again."""
    key = auth.generate_key()
    signers = [auth.Signer("operator", key, 1, clock=clock) for _ in range(4)]
    verifier = auth.Verifier(auth.registry_of(signers[:1]), clock=clock, max_epochs=3)
    early = signers[0].sign(offer("operator"), TOPIC)    # signed, not yet delivered
    clock.now += 1000
    first = []
    for s in signers:
        first.append(s.sign(offer("operator"), TOPIC))
        assert verifier.verify(first[-1], TOPIC, "operator").ok
        clock.now += 1000
    kept = verifier.epochs("operator", TOPIC)
    assert len(kept) == 3 and signers[0].epoch not in kept        # the oldest was evicted
    clock.now += int(5e9)                                          # well inside the window
    replay = verifier.verify(first[0], TOPIC, "operator")
    assert (replay.ok, replay.reason) == (False, "replay") and "evicted" in replay.detail
    # the evicted process itself goes on: its new messages are newer than the floor
    assert verifier.verify(signers[0].sign(offer("operator"), TOPIC), TOPIC, "operator").ok
    # the documented cost: its older message reordered around the eviction is lost
    assert verifier.verify(early, TOPIC, "operator").reason == "replay"
    assert len(verifier.epochs("operator", TOPIC)) == 3
    # a genuine new process whose clock is behind the floor waits until it passes it
    behind = auth.Signer("operator", key, 1, clock=lambda: clock.now - int(10e9))
    assert verifier.verify(behind.sign(offer("operator"), TOPIC), TOPIC, "operator"
                           ).reason == "replay"
    for msg in first[1:]:
        assert verifier.verify(msg, TOPIC, "operator").reason == "replay"


def test_forged_messages_neither_create_nor_evict_epochs(clock):
    key = auth.generate_key()
    genuine = auth.Signer("operator", key, 1, clock=clock)
    verifier = auth.Verifier(auth.registry_of([genuine]), clock=clock, max_epochs=2)
    assert verifier.verify(genuine.sign(offer("operator"), TOPIC), TOPIC, "operator").ok
    impostor_key = auth.generate_key()
    for _ in range(10):
        forged = auth.Signer("operator", impostor_key, 1, clock=clock).sign(
            offer("operator"), TOPIC)
        assert verifier.verify(forged, TOPIC, "operator").reason == "bad_signature"
    assert verifier.epochs("operator", TOPIC) == [genuine.epoch]
    assert verifier.verify(genuine.sign(offer("operator"), TOPIC), TOPIC, "operator").ok


def test_check_mode_takes_yaml_off_and_refuses_true():
    assert auth.check_mode(False) == "off"
    assert auth.check_mode(" Enforce ") == "enforce"
    with pytest.raises(ValueError, match="use enforce, warn, off"):
        auth.check_mode(True)
    with pytest.raises(ValueError, match="must be one of"):
        auth.check_mode("maybe")


def test_world_state_with_embedded_robot_states(fleet):
    signers, verifier = fleet
    world = WorldState(step=3, robots=[RobotState(robot_id="mobile_1",
                                                  plan=[GridCell(x=i, y=0) for i in range(9)])])
    signers[auth.SIMULATOR_ID].sign(world, "/world/state")
    world.robots[0].plan_revision = 2**32 - 1         # a take-over hidden in an embedded state
    assert verifier.verify(world, "/world/state", auth.SIMULATOR_ID).reason == "bad_signature"
    world.robots[0].plan_revision = 0
    assert verifier.verify(world, "/world/state", auth.SIMULATOR_ID).ok
    forged = signers["mobile_1"].sign(WorldState(step=4), "/world/state")
    assert verifier.verify(forged, "/world/state", auth.SIMULATOR_ID).reason == "wrong_signer"


# ---------------------------------------------------------------------- keystore
def test_keystore_create_modes_and_idempotence(tmp_path):
    root = tmp_path / "ks"
    store = Keystore.create(root, fleet_key_ids(["mobile_1", "forklift_1"]))
    assert oct(store.private_dir.stat().st_mode & 0o777) == "0o700"
    keys = sorted(store.private_dir.iterdir())
    assert keys and all(p.stat().st_mode & 0o777 == 0o600 for p in keys)
    ids = store.load_registry().ids()
    assert {"mobile_1", "mobile_1.detector", "warehouse_sim", "operator", "planner"} <= set(ids)
    before = store.registry_path.read_text()
    Keystore.create(root, ["mobile_1"])                 # nothing new: nothing rewritten
    assert store.registry_path.read_text() == before
    Keystore.create(root, ["forklift_2"])
    assert "forklift_2" in store.load_registry().ids()
    assert store.load_signer("mobile_1").key_version == 1


def test_keystore_refuses_readable_private_keys_and_writable_registry(tmp_path):
    store = Keystore.create(tmp_path / "ks", ["mobile_1"])
    key = store.private_dir / "mobile_1.v1.pem"
    key.chmod(0o640)
    with pytest.raises(KeystoreError, match="mode"):
        store.load_signer("mobile_1")
    key.chmod(0o600)
    store.private_dir.chmod(0o755)
    with pytest.raises(KeystoreError, match="mode"):
        store.load_signer("mobile_1")
    store.private_dir.chmod(0o700)
    store.registry_path.chmod(0o666)
    with pytest.raises(KeystoreError, match="mode"):
        store.load_registry()
    store.registry_path.chmod(0o644)
    assert store.load_signer("mobile_1").signer_id == "mobile_1"


@pytest.mark.parametrize("mode", [0o755, 0o777, 0o750, 0o701])
def test_keystore_folder_must_be_owner_only(tmp_path, mode):
    """Issue #27: a keystore folder that others can enter exposes every private key."""
    store = Keystore.create(tmp_path / "ks", ["mobile_1"])
    store.root.chmod(mode)
    for use in (lambda: store.load_signer("mobile_1"), store.load_registry, store.verifier,
                lambda: Keystore.create(store.root, ["mobile_2"])):
        with pytest.raises(KeystoreError) as err:
            use()
        text = str(err.value)
        assert f"{mode:04o}" in text and f"chmod 700 {store.root}" in text
    store.root.chmod(0o700)
    assert store.load_signer("mobile_1").signer_id == "mobile_1"


def test_keystore_view_holds_only_its_own_key_and_follows_rotation(tmp_path):
    store = Keystore.create(tmp_path / "ks", fleet_key_ids(["mobile_1"]))
    view = store.view("mobile_1")
    assert view.root == store.root / "views" / "mobile_1"
    for folder in (store.root / "views", view.root, view.private_dir):
        assert folder.stat().st_mode & 0o777 == 0o700
    assert [p.name for p in view.private_dir.iterdir()] == ["mobile_1.v1.pem"]
    assert (view.private_dir / "mobile_1.v1.pem").stat().st_mode & 0o777 == 0o600
    assert view.registry_path.is_symlink()
    assert set(view.load_registry().ids()) == set(store.load_registry().ids())
    assert view.load_signer("mobile_1").public_key.public_bytes_raw() == \
        store.load_signer("mobile_1").public_key.public_bytes_raw()
    for other in (auth.OPERATOR_ID, "mobile_1.detector", auth.SIMULATOR_ID):
        with pytest.raises(KeystoreError, match="no private key"):
            view.load_signer(other)
    assert store.view("mobile_1").root == view.root                # idempotent
    with pytest.raises(KeystoreError, match="view"):
        view.rotate("mobile_1")                                     # rotate in the main one
    verifier = view.verifier(reload_every_s=0.0)
    assert store.rotate("mobile_1") == 2
    new = view.load_signer("mobile_1")                # the view got the new key
    assert new.key_version == 2
    assert verifier.verify(new.sign(offer("mobile_1"), TOPIC), TOPIC, "mobile_1").ok
    store.retire("mobile_1", 1)
    assert [p.name for p in view.private_dir.iterdir()] == ["mobile_1.v2.pem"]
    os.utime(store.registry_path, ns=(0, store.registry_path.stat().st_mtime_ns + 10**9))
    old = auth.Signer("mobile_1", auth.generate_key(), 1)
    assert verifier.verify(old.sign(offer("mobile_1"), TOPIC), TOPIC, "mobile_1"
                           ).reason == "unknown_signer"
    # a stray key put into a view is removed when the view is brought up to date
    (view.private_dir / "operator.v1.pem").write_bytes(
        (store.private_dir / "operator.v1.pem").read_bytes())
    store.view("mobile_1")
    assert [p.name for p in view.private_dir.iterdir()] == ["mobile_1.v2.pem"]
    with pytest.raises(KeystoreError, match="no private key"):
        store.view("forklift_9")
    assert not (store.root / "views" / "forklift_9").exists()
    assert not [p for p in (store.root / "views").iterdir() if p.name.startswith(".")]


def test_keystore_rejects_bad_ids_and_foreign_keys(tmp_path):
    with pytest.raises(KeystoreError):
        Keystore.create(tmp_path / "ks", ["../etc"])
    store = Keystore.create(tmp_path / "ks", ["mobile_1", "mobile_2"])
    # a private key that is not the registry's: refused
    (store.private_dir / "mobile_1.v1.pem").write_bytes(
        (store.private_dir / "mobile_2.v1.pem").read_bytes())
    with pytest.raises(KeystoreError, match="does not match"):
        store.load_signer("mobile_1")


def test_key_rotation(tmp_path):
    store = Keystore.create(tmp_path / "ks", ["forklift_1"])
    old = store.load_signer("forklift_1")
    verifier = store.verifier(reload_every_s=0.0)
    assert verifier.verify(old.sign(offer(), TOPIC), TOPIC, "forklift_1").ok
    assert store.rotate("forklift_1") == 2
    # during the rotation both versions are valid: the old process until it restarts ...
    assert verifier.verify(old.sign(offer(), TOPIC), TOPIC, "forklift_1").ok
    new = store.load_signer("forklift_1")
    assert new.key_version == 2
    # ... then the restarted one on the new key (the verifier reloaded the registry)
    assert verifier.verify(new.sign(offer(), TOPIC), TOPIC, "forklift_1").ok
    store.retire("forklift_1", 1)
    # the registry file's mtime may not have moved on a coarse clock: bump it
    os.utime(store.registry_path, ns=(0, store.registry_path.stat().st_mtime_ns + 10**9))
    verdict = verifier.verify(old.sign(offer(), TOPIC), TOPIC, "forklift_1")
    assert verdict.reason == "unknown_signer"
    assert verifier.verify(new.sign(offer(), TOPIC), TOPIC, "forklift_1").ok
    assert not (store.private_dir / "forklift_1.v1.pem").exists()
    with pytest.raises(KeystoreError, match="only key"):
        store.retire("forklift_1", 2)


def test_cli_create_list_and_sign(tmp_path):
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text("robots:\n  - {id: mobile_1}\n  - {id: forklift_1}\n")
    ks = tmp_path / "ks"
    run = [sys.executable, "-m", "help_common.keystore"]
    out = subprocess.run(run + ["create", "--keystore", str(ks), "--fleet", str(fleet)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    listed = subprocess.run(run + ["list", "--keystore", str(ks)], capture_output=True,
                            text=True, timeout=60).stdout
    assert "forklift_1.detector: versions 1" in listed
    signed = subprocess.run(
        run + ["sign", "--keystore", str(ks), "/mobile_1/conflicts", "help_msgs/msg/Conflict",
               "{conflict_id: c1, robot_id: mobile_1, cell: {x: 7, y: 4}}"],
        capture_output=True, text=True, timeout=60)
    assert signed.returncode == 0, signed.stderr
    import yaml

    from help_common.secure_io import fill_message
    from help_msgs.msg import Conflict

    msg = fill_message(Conflict(), yaml.safe_load(signed.stdout))
    verifier = Keystore(ks).verifier()
    assert msg.auth.signer_id == "operator"
    assert verifier.verify(msg, "/mobile_1/conflicts", ("mobile_1.detector", "operator")).ok
    assert json.loads((ks / "registry.json").read_text())["format"].startswith("warehouse")


def test_canonical_bytes_survive_serialisation_and_repeat():
    """Why auth has its own encoding: rmw's CDR bytes of one message vary between calls
    (alignment padding is not initialised), the canonical bytes must not."""
    from rclpy.serialization import deserialize_message, serialize_message

    from help_msgs.msg import Region

    msg = offer()
    msg.help_regions = [Region(name="drop_site", cells=[GridCell(x=6, y=5)])]
    msg.solve_seconds, msg.capabilities_used = 0.1, ["lift pallets", "ä"]
    first = auth.canonical_bytes(msg, TOPIC)
    assert all(auth.canonical_bytes(msg, TOPIC) == first for _ in range(2000))
    copy = deserialize_message(serialize_message(msg), HelpOffer)
    assert auth.canonical_bytes(copy, TOPIC) == first
    copy.plan[1].y = 3
    assert auth.canonical_bytes(copy, TOPIC) != first


def test_drop_stats_rate_limit_and_bounded_senders():
    from help_common.secure_io import MAX_SENDERS, DropStats

    now = [0.0]
    stats = DropStats()
    verdict = auth.Verdict(False, "unsigned", "")
    assert stats.count(verdict, clock=lambda: now[0])          # first one from a sender: log
    assert not stats.count(verdict, clock=lambda: now[0])      # then counted only ...
    now[0] += 61.0
    assert stats.count(verdict, clock=lambda: now[0])          # ... until a minute has passed
    for i in range(3 * MAX_SENDERS):                           # forged signer ids
        stats.count(auth.Verdict(False, "unknown_signer", f"x{i}" * 50), clock=lambda: now[0])
    snap = stats.snapshot()
    assert len(snap["by_signer"]) <= MAX_SENDERS + 1 and "<other>" in snap["by_signer"]
    assert snap["dropped"] == 3 + 3 * MAX_SENDERS
    assert all(len(s) <= 80 for s in snap["by_signer"])
