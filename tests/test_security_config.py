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


# ---------------------------------------------------------------------- issue #27
def test_unquoted_off_is_off_and_true_is_a_clear_error():
    import yaml

    data = yaml.safe_load("auth: off\nrobots: [{id: mobile_1}]\n")
    assert data["auth"] is False                      # what YAML makes of an unquoted off
    assert fleet_launch.fleet_from_dict(data).auth == "off"
    for text in ("auth: true", "auth: on", "auth: yes"):
        with pytest.raises(fleet_launch.FleetError, match="use enforce, warn, off"):
            fleet_launch.fleet_from_dict(yaml.safe_load(text + "\nrobots: [{id: mobile_1}]\n"))


def test_an_open_keystore_folder_is_refused_with_the_fix(tmp_path):
    fleet = fleet_launch.fleet_from_dict({"auth": "enforce", "robots": ROBOTS})
    open_dir = tmp_path / "open"
    open_dir.mkdir(mode=0o755)
    open_dir.chmod(0o755)
    with pytest.raises(fleet_launch.FleetError, match=f"0755.*chmod 700 {open_dir}"):
        fleet_launch.security_env(fleet, keystore_dir=open_dir)


def test_every_process_gets_a_view_with_only_its_own_key(tmp_path):
    """Each process of the fleet starts with ``-p keystore:=<its view>``: the simulator's
    holds warehouse_sim's key only, a robot's its own, a detector its robot's detector key;
    the operator's key is in no view."""
    from help_common import auth

    fleet = fleet_launch.fleet_from_dict({
        "auth": "enforce", "robots": ROBOTS, "planner": {"enabled": True},
        "simulator": {"enabled": True},
        "per_robot_nodes": [{"module": "warehouse_sim.detector_node",
                             "name": "conflict_detector", "enabled": True}]})
    env = fleet_launch.security_env(fleet, keystore_dir=tmp_path / "ks")
    specs = fleet_launch.processes(fleet, scenario_dir=str(tmp_path))
    viewed = fleet_launch.with_keystore_views(specs, env["HELP_KEYSTORE"])
    expected = {"planner": auth.PLANNER_ID, "simulator": auth.SIMULATOR_ID,
                "mobile_1": "mobile_1", "forklift_1": "forklift_1",
                "mobile_1/detector_node": "mobile_1.detector",
                "forklift_1/detector_node": "forklift_1.detector"}
    assert {s.name for s in viewed} == set(expected)
    main = Keystore(env["HELP_KEYSTORE"])
    for spec, before in zip(viewed, specs, strict=True):
        argv = spec.argv
        at = argv.index("--ros-args")
        assert argv[at + 1] == "-p" and argv[at + 2].startswith("keystore:=")
        assert argv[:at + 1] + argv[at + 3:] == before.argv          # nothing else changed
        view = Keystore(argv[at + 2].removeprefix("keystore:="))
        key_id = expected[spec.name]
        assert view.root.parent == main.root / "views"
        assert [p.name for p in view.private_dir.iterdir()] == [f"{key_id}.v1.pem"]
        assert stat.S_IMODE(view.root.stat().st_mode) == 0o700
        assert view.load_signer(key_id).signer_id == key_id
        assert set(view.load_registry().ids()) == set(main.load_registry().ids())
    assert main.load_signer(auth.OPERATOR_ID)          # the operator's key: main keystore only
    # auth off: no keystore, the command lines stay as they are
    assert fleet_launch.with_keystore_views(specs, None) == specs
