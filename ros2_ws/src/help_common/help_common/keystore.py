"""The fleet keystore: one Ed25519 key pair per signer and the public registry of them all.

Layout (``scripts/fleet_keys.sh FLEET.yaml`` creates it, the fleet launcher and the trial
runner do so for a fleet that has none)::

    KEYSTORE/                 0700
      registry.json           public keys: {"keys": {id: {version: base64 raw key}}}
      private/                0700
        <id>.v<version>.pem   0600, PKCS#8, one per key version the owner holds
      views/                  0700
        <id>/                 0700, the keystore *view* of the process that signs as <id>
          registry.json       symlink to ../../registry.json
          private/            0700
            <id>.v<n>.pem     0600, copies of <id>'s private keys, no other id's

The keystore folder, ``private/`` and every private key must be owner-only: a folder with any
group or other bit (0755, 0777, 0750) or a key file that others may read is refused with its
mode and the ``chmod`` that fixes it, and so is a file another user owns; the registry is
refused when others may write it. A key id is a robot id, ``<robot>.detector``,
``warehouse_sim``, ``planner`` or ``operator``.

Views (issue #27): every process of a fleet runs as the same user, so the fleet launcher gives
each one a view (:meth:`Keystore.view`) instead of the whole keystore: a keystore of its own
with the public registry and only its own id's private keys. A process that a bug or a bad
parameter talks into signing as another id then finds no key for it, and the operator's key
stays in the main keystore only. (It is no boundary against code running as that user, which
can read the main keystore as well.) A view's registry is a symlink to the main registry, so
verifiers in a view follow rotations (the symlink resolves to each newly written file, and
its mtime is the main file's); ``rotate`` and ``retire`` update the private keys of existing
views too.

Rotation: ``rotate ID`` adds version n+1 (the old one stays valid, so receivers that reload the
registry accept both while the fleet restarts onto the new key), ``retire ID VERSION`` removes
the old one. Verifiers made by :meth:`Keystore.verifier` reload the registry when it changes.

Command line: ``python -m help_common.keystore {create,list,rotate,retire,sign}`` (``sign``
prints a signed message as YAML for ``ros2 topic pub``, or publishes it with ``--publish``).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import re
import shutil
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import (
    Ed25519PrivateKey,
    Ed25519PublicKey,
)

from help_common import auth
from help_common.files import write_atomic

REGISTRY_FILE = "registry.json"
PRIVATE_DIR = "private"
VIEWS_DIR = "views"
FORMAT = "warehouse-help-keys/1"
_KEY_ID = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}(\.detector)?")
_KEY_FILE = re.compile(r"(?P<id>.+)\.v(?P<version>\d+)\.pem")


class KeystoreError(RuntimeError):
    """The keystore is missing, malformed or unsafe; the message says which file and why."""


def check_key_id(key_id: str) -> str:
    if not isinstance(key_id, str) or not _KEY_ID.fullmatch(key_id) or "__" in key_id:
        raise KeystoreError(f"not a valid key id: {key_id!r}")
    return key_id


def fleet_key_ids(robot_ids: Iterable[str]) -> list[str]:
    """Every signer of a fleet: each robot and its detector, the simulator, planner, operator."""
    ids = [auth.SIMULATOR_ID, auth.PLANNER_ID, auth.OPERATOR_ID]
    for robot in robot_ids:
        ids += [robot, auth.detector_id(robot)]
    return ids


def default_keystore_dir(name: str) -> Path:
    """``$XDG_STATE_HOME/warehouse_help/keystores/<name>`` (outside the source tree, so keys
    are never committed)."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "warehouse_help" / "keystores" / name


def _atomic_write(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` to ``path`` with ``mode`` from the first byte on, then rename over."""
    write_atomic(path, data, mode=mode, make_parents=False)


def _check_owner_only(path: Path, what: str, forbidden: int = 0o077) -> os.stat_result:
    try:
        st = path.stat()
    except FileNotFoundError:
        raise KeystoreError(f"{what} {path} does not exist") from None
    if st.st_uid != os.geteuid():
        raise KeystoreError(f"{what} {path} belongs to uid {st.st_uid}, not to this user")
    if st.st_mode & forbidden:
        who = "others may write it" if forbidden == 0o022 else "group or others may use it"
        fix = "644" if forbidden == 0o022 else "700" if stat.S_ISDIR(st.st_mode) else "600"
        raise KeystoreError(
            f"{what} {path} has mode {stat.filemode(st.st_mode)} "
            f"({stat.S_IMODE(st.st_mode):04o}): {who}; refusing it (chmod {fix} {path})")
    return st


def _public_b64(key: Ed25519PublicKey) -> str:
    raw = key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return base64.b64encode(raw).decode()


class Keystore:
    """A fleet keystore folder (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.registry_path = self.root / REGISTRY_FILE
        self.private_dir = self.root / PRIVATE_DIR
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ creating
    @classmethod
    def create(cls, root: str | Path, key_ids: Iterable[str]) -> Keystore:
        """Create the keystore or add the missing ids to it (existing keys are kept)."""
        store = cls(root)
        ids = [check_key_id(k) for k in key_ids]
        store.root.mkdir(mode=0o700, parents=True, exist_ok=True)
        _check_owner_only(store.root, "keystore folder")
        store.private_dir.mkdir(mode=0o700, exist_ok=True)
        _check_owner_only(store.private_dir, "private key folder")
        registry = store._read_registry_data() if store.registry_path.exists() else {}
        changed = False
        for key_id in ids:
            if registry.get(key_id):
                continue
            registry[key_id] = {"1": store._new_private(key_id, 1)}
            changed = True
        if changed or not store.registry_path.exists():
            store._write_registry_data(registry)
        return store

    def _new_private(self, key_id: str, version: int) -> str:
        key = auth.generate_key()
        pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
        _atomic_write(self.private_dir / f"{key_id}.v{version}.pem", pem, 0o600)
        return _public_b64(key.public_key())

    def rotate(self, key_id: str) -> int:
        """Add a new key version for ``key_id``; the old versions stay valid until retired."""
        check_key_id(key_id)
        with self._lock:
            registry = self._read_registry_data()
            versions = registry.get(key_id, {})
            version = max((int(v) for v in versions), default=0) + 1
            versions[str(version)] = self._new_private(key_id, version)
            registry[key_id] = versions
            self._write_registry_data(registry)
            self._sync_view(key_id)
        return version

    def retire(self, key_id: str, version: int) -> None:
        """Remove one key version from the registry and delete its private key."""
        check_key_id(key_id)
        with self._lock:
            registry = self._read_registry_data()
            versions = registry.get(key_id, {})
            if str(version) not in versions:
                raise KeystoreError(f"{key_id} has no key version {version}")
            if len(versions) == 1:
                raise KeystoreError(f"{key_id} v{version} is its only key; rotate first")
            del versions[str(version)]
            self._write_registry_data(registry)
            (self.private_dir / f"{key_id}.v{version}.pem").unlink(missing_ok=True)
            self._sync_view(key_id)

    # ------------------------------------------------------------------ registry
    def _read_registry_data(self) -> dict[str, dict[str, str]]:
        _check_owner_only(self.root, "keystore folder")
        _check_owner_only(self.registry_path, "key registry", forbidden=0o022)
        try:
            data = json.loads(self.registry_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise KeystoreError(f"cannot read {self.registry_path}: {exc}") from None
        keys = data.get("keys") if isinstance(data, dict) else None
        if data.get("format") != FORMAT or not isinstance(keys, dict):
            raise KeystoreError(f"{self.registry_path} is not a {FORMAT} registry")
        return {str(k): {str(v): str(b) for v, b in (vs or {}).items()}
                for k, vs in keys.items()}

    def _write_registry_data(self, registry: dict[str, dict[str, str]]) -> None:
        if self.registry_path.is_symlink():
            raise KeystoreError(f"{self.root} is a keystore view: create, rotate and retire "
                                f"keys in the main keystore (its views follow)")
        body = {"format": FORMAT, "keys": {k: registry[k] for k in sorted(registry)}}
        _atomic_write(self.registry_path, (json.dumps(body, indent=1) + "\n").encode(), 0o644)

    def load_registry(self) -> auth.Registry:
        registry = auth.Registry()
        for key_id, versions in self._read_registry_data().items():
            for version, b64 in versions.items():
                try:
                    raw = base64.b64decode(b64, validate=True)
                    registry.add(key_id, int(version), Ed25519PublicKey.from_public_bytes(raw))
                except ValueError as exc:
                    raise KeystoreError(
                        f"{self.registry_path}: key {key_id} v{version}: {exc}") from None
        return registry

    def verifier(self, *, reload_every_s: float = 1.0, **kwargs) -> auth.Verifier:
        """A Verifier on this registry that picks up rotations (checks the file's mtime at
        most every ``reload_every_s``; a registry that became unreadable keeps the old keys)."""
        registry = self.load_registry()
        state = {"checked": time.monotonic(), "mtime": self._mtime()}

        def refresh() -> None:
            now = time.monotonic()
            if now - state["checked"] < reload_every_s:
                return
            state["checked"] = now
            mtime = self._mtime()
            if mtime != state["mtime"]:
                try:
                    registry.replace(self.load_registry())
                    state["mtime"] = mtime
                except KeystoreError:
                    pass

        return auth.Verifier(registry, refresh=refresh, **kwargs)

    def _mtime(self) -> int:
        try:
            return self.registry_path.stat().st_mtime_ns
        except OSError:
            return -1

    # ------------------------------------------------------------------ private keys
    def versions(self, key_id: str) -> list[int]:
        """Key versions whose private key this keystore holds, oldest first."""
        check_key_id(key_id)
        found = []
        for path in self.private_dir.glob(f"{key_id}.v*.pem"):
            match = _KEY_FILE.fullmatch(path.name)
            if match and match.group("id") == key_id:
                found.append(int(match.group("version")))
        return sorted(found)

    def load_signer(self, key_id: str) -> auth.Signer:
        """A Signer with the newest key version of ``key_id`` that the registry lists."""
        _check_owner_only(self.private_dir, "private key folder")
        registry = self.load_registry()
        usable = [v for v in self.versions(key_id) if registry.key(key_id, v) is not None]
        if not usable:
            raise KeystoreError(f"no private key of {key_id!r} in {self.private_dir} that the "
                                f"registry lists (scripts/fleet_keys.sh creates them)")
        version = usable[-1]
        path = self.private_dir / f"{key_id}.v{version}.pem"
        _check_owner_only(path, "private key")
        try:
            key = serialization.load_pem_private_key(path.read_bytes(), password=None)
        except (OSError, ValueError, TypeError) as exc:
            raise KeystoreError(f"cannot load {path}: {exc}") from None
        if not isinstance(key, Ed25519PrivateKey):
            raise KeystoreError(f"{path} is not an Ed25519 key")
        if _public_b64(key.public_key()) != _public_b64(registry.key(key_id, version)):
            raise KeystoreError(f"{path} does not match the registry's {key_id} v{version}")
        return auth.Signer(key_id, key, version)

    # ------------------------------------------------------------------ views
    @property
    def views_dir(self) -> Path:
        return self.root / VIEWS_DIR

    def view_path(self, key_id: str) -> Path:
        return self.views_dir / check_key_id(key_id)

    def view(self, key_id: str) -> Keystore:
        """The view of ``key_id`` (module docstring), created or brought up to date: a
        keystore with the main registry (symlink) and only ``key_id``'s private keys.

        A new view is assembled in a temporary folder and renamed into place, so a process
        never finds half a view; an existing one is updated file by file (each atomically)."""
        check_key_id(key_id)
        _check_owner_only(self.root, "keystore folder")
        _check_owner_only(self.private_dir, "private key folder")
        with self._lock:
            if not self.versions(key_id):
                raise KeystoreError(f"no private key of {key_id!r} in {self.private_dir}")
            self.views_dir.mkdir(mode=0o700, exist_ok=True)
            _check_owner_only(self.views_dir, "keystore views folder")
            target = self.view_path(key_id)
            if not target.exists():
                tmp = Path(tempfile.mkdtemp(dir=self.views_dir, prefix=f".{key_id}."))
                try:
                    (tmp / PRIVATE_DIR).mkdir(mode=0o700)
                    os.symlink(Path("..") / ".." / REGISTRY_FILE, tmp / REGISTRY_FILE)
                    self._copy_keys(key_id, tmp / PRIVATE_DIR)
                    os.rename(tmp, target)
                except FileExistsError:
                    pass                                  # a concurrent launcher made it
                except OSError as exc:
                    if not target.exists():
                        raise KeystoreError(f"cannot create the view {target}: {exc}") from None
                finally:
                    shutil.rmtree(tmp, ignore_errors=True)
            else:
                self._sync_view(key_id)
        view = Keystore(target)
        _check_owner_only(view.root, "keystore view")
        _check_owner_only(view.private_dir, "private key folder")
        return view

    def _sync_view(self, key_id: str) -> None:
        """Bring an existing view's private keys in line with the main keystore's."""
        target = self.view_path(key_id)
        if not target.is_dir():
            return
        link = target / REGISTRY_FILE
        if not link.is_symlink():
            tmp = target / f".{REGISTRY_FILE}.link"
            tmp.unlink(missing_ok=True)
            os.symlink(Path("..") / ".." / REGISTRY_FILE, tmp)
            os.replace(tmp, link)
        (target / PRIVATE_DIR).mkdir(mode=0o700, exist_ok=True)
        self._copy_keys(key_id, target / PRIVATE_DIR)

    def _copy_keys(self, key_id: str, folder: Path) -> None:
        """Make ``folder`` hold exactly ``key_id``'s private keys of the main keystore."""
        wanted = {f"{key_id}.v{v}.pem" for v in self.versions(key_id)}
        for name in sorted(wanted):
            source = self.private_dir / name
            _check_owner_only(source, "private key")
            data = source.read_bytes()
            dest = folder / name
            if not dest.exists() or dest.read_bytes() != data:
                _atomic_write(dest, data, 0o600)
        for path in folder.iterdir():
            if path.name not in wanted and not path.name.startswith("."):
                path.unlink(missing_ok=True)


# ---------------------------------------------------------------------- command line
def _fleet_robot_ids(path: str) -> list[str]:
    import yaml

    data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    return [str(r["id"]) for r in data.get("robots") or [] if isinstance(r, dict) and "id" in r]


def _sign_command(args: argparse.Namespace) -> int:
    """Sign one message given as YAML and print it as YAML, or publish it."""
    import rclpy
    import yaml

    from help_common import secure_io

    store = Keystore(args.keystore)
    signer = store.load_signer(args.signer)
    try:
        msg_type = secure_io.message_type(args.type)
        msg = secure_io.fill_message(msg_type(), yaml.safe_load(args.values) or {})
    except (ValueError, TypeError, AttributeError, ImportError, yaml.YAMLError) as exc:
        print(f"help-keys sign: {exc}", file=sys.stderr)
        return 2
    if not args.publish:
        signer.sign(msg, args.topic)
        print(yaml.safe_dump(secure_io.message_to_dict(msg), default_flow_style=True,
                             width=100_000).strip())
        return 0
    rclpy.init()
    node = rclpy.create_node("signed_pub")
    try:
        qos = secure_io.qos_for_type(msg_type)
        pub = secure_io.make_signed_publisher(node, msg_type, args.topic, qos, signer)
        deadline = time.monotonic() + args.wait
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        pub.publish(msg)
        end = time.monotonic() + 1.0       # let reliable delivery finish before we go
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        print(f"published signed {args.type} on {pub.topic_name} as {signer.signer_id} "
              f"v{signer.key_version} ({pub.get_subscription_count()} subscribers)")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="help-keys", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    create = sub.add_parser("create", help="create a keystore or add missing ids")
    create.add_argument("--keystore", required=True)
    create.add_argument("--fleet", help="fleet YAML: its robots (and their detectors)")
    create.add_argument("--ids", nargs="*", default=[], help="further key ids")
    lst = sub.add_parser("list", help="the registry's ids and key versions")
    lst.add_argument("--keystore", required=True)
    rot = sub.add_parser("rotate", help="add a new key version for an id")
    rot.add_argument("--keystore", required=True)
    rot.add_argument("id")
    ret = sub.add_parser("retire", help="remove one key version of an id")
    ret.add_argument("--keystore", required=True)
    ret.add_argument("id")
    ret.add_argument("version", type=int)
    sign = sub.add_parser("sign", help="sign a message (YAML) for one topic")
    sign.add_argument("--keystore", required=True)
    sign.add_argument("--signer", default=auth.OPERATOR_ID)
    sign.add_argument("--publish", action="store_true", help="publish it instead of printing")
    sign.add_argument("--wait", type=float, default=5.0,
                      help="with --publish: seconds to wait for a subscriber")
    sign.add_argument("topic")
    sign.add_argument("type", help="e.g. help_msgs/msg/Conflict")
    sign.add_argument("values", help="the message's fields as YAML")
    args = ap.parse_args(argv)
    try:
        if args.command == "create":
            ids = fleet_key_ids(_fleet_robot_ids(args.fleet)) if args.fleet else []
            ids += args.ids
            if not ids:
                ap.error("create needs --fleet or --ids")
            store = Keystore.create(args.keystore, ids)
            print(f"keystore {store.root}: {len(store.load_registry().ids())} ids")
        elif args.command == "list":
            for key_id, versions in Keystore(args.keystore)._read_registry_data().items():
                print(f"{key_id}: versions {', '.join(sorted(versions, key=int))}")
        elif args.command == "rotate":
            print(f"{args.id}: new key version {Keystore(args.keystore).rotate(args.id)}")
        elif args.command == "retire":
            Keystore(args.keystore).retire(args.id, args.version)
            print(f"{args.id}: retired key version {args.version}")
        else:
            return _sign_command(args)
    except (KeystoreError, OSError) as exc:
        print(f"help-keys: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
