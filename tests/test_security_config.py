"""Fleet-file security settings (issue #12) without processes: domain, auth mode, keystore."""

from __future__ import annotations

import stat

import pytest

pytest.importorskip("cryptography")

from help_common import domains  # noqa: E402
from help_common.keystore import Keystore  # noqa: E402
from warehouse_bringup import fleet as fleet_launch  # noqa: E402

ROBOTS = [{"id": "mobile_1"}, {"id": "forklift_1"}]


def test_fleet_file_names_domain_and_auth_and_the_keystore_is_made(tmp_path):
    fleet = fleet_launch.fleet_from_dict({"domain": 7, "auth": "enforce", "robots": ROBOTS})
    assert (fleet.domain, fleet.auth) == (7, "enforce")
    env = fleet_launch.security_env(fleet, keystore_dir=tmp_path / "ks")
    assert env["ROS_DOMAIN_ID"] == "7" and env["HELP_AUTH_MODE"] == "enforce"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] in ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")
    store = Keystore(env["HELP_KEYSTORE"])
    assert {"mobile_1", "forklift_1", "mobile_1.detector", "forklift_1.detector",
            "warehouse_sim", "planner", "operator"} == set(store.load_registry().ids())
    assert stat.S_IMODE(store.private_dir.stat().st_mode) == 0o700
    before = store.registry_path.read_bytes()
    fleet_launch.security_env(fleet, keystore_dir=tmp_path / "ks")   # existing keys are kept
    assert store.registry_path.read_bytes() == before


@pytest.mark.parametrize("bad", [{"domain": 150}, {"domain": -1}, {"domain": "x"},
                                 {"auth": "maybe"}])
def test_bad_security_settings_are_refused(bad):
    with pytest.raises(fleet_launch.FleetError):
        fleet_launch.fleet_from_dict({**bad, "robots": ROBOTS})


def test_off_needs_no_keystore_and_the_demo_fleet_has_its_own_domain(tmp_path):
    fleet = fleet_launch.fleet_from_dict({"auth": "off", "robots": ROBOTS})
    env = fleet_launch.security_env(fleet, keystore_dir=tmp_path / "never")
    assert env["HELP_AUTH_MODE"] == "off" and "HELP_KEYSTORE" not in env
    assert not (tmp_path / "never").exists() and "ROS_DOMAIN_ID" not in env
    demo = fleet_launch.load_fleet(fleet_launch.Path(fleet_launch.__file__).resolve().parents[1]
                                   / "config" / "fleet_demo.yaml")
    assert demo.domain in domains.FLEETS


def test_domain_blocks_are_disjoint_and_safe():
    blocks = [domains.FLEETS, domains.REPLAY, domains.TRIALS, domains.TESTS]
    seen: set[int] = set()
    for block in blocks:
        assert not seen & set(block)
        seen |= set(block)
        assert 0 not in block and max(block) <= domains.SAFE_MAX
        assert domains.pick(block, 12345) in block
    assert domains.REPLAY_DEFAULT in domains.REPLAY and domains.FLEET_DEFAULT in domains.FLEETS
    with pytest.raises(ValueError):
        domains.check_domain(102)
