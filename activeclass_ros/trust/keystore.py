"""The keystore: one Ed25519 key pair per identity in a directory (docs/ros.md, "Security").

``DIR/NAME.key`` is the private key (PKCS#8 PEM, unencrypted, mode 0600: a node refuses a
group- or world-readable one), ``DIR/NAME.pub`` the public key (SubjectPublicKeyInfo PEM):
``openssl pkey -in NAME.key`` reads both.  A node signs with its own ``.key`` and verifies with
the ``.pub`` files, so a verifier needs only public keys and cannot forge another identity.
Files are written atomically and never overwritten (a key that exists is refused).
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

from cryptography.exceptions import UnsupportedAlgorithm
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

#: What ``activeclass keys init`` creates: the nodes' default identities (their node names) and
#: one sensor, the identity of a report source that is not the simulator.
STANDARD_IDENTITIES = ("simulator", "classifier", "recorder", "bag_player", "sensor")
PRIVATE_SUFFIX, PUBLIC_SUFFIX = ".key", ".pub"
#: An identity is a ROS node name: letters, digits and underscores, not starting with a digit.
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")


class KeystoreError(ValueError):
    """A keystore, key file or identity that cannot be used (one line: what and why)."""


def check_identity(name: str) -> str:
    if not _NAME.fullmatch(name):
        raise KeystoreError(f"identity {name!r}: use letters, digits and underscores (a ROS node name)")
    return name


def private_key_path(directory: Path | str, name: str) -> Path:
    return Path(directory) / f"{check_identity(name)}{PRIVATE_SUFFIX}"


def public_key_path(directory: Path | str, name: str) -> Path:
    return Path(directory) / f"{check_identity(name)}{PUBLIC_SUFFIX}"


def _write_new(path: Path, data: bytes, mode: int) -> None:
    """``data`` at ``path`` with ``mode``, atomically and only if ``path`` does not exist."""
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(temporary, mode)  # whatever the umask
        os.link(temporary, path)   # fails if path exists: never overwrites
    except FileExistsError:
        raise KeystoreError(f"{path} exists: a key is never overwritten (remove it first to replace it)") from None
    finally:
        temporary.unlink(missing_ok=True)


def add_identity(directory: Path | str, name: str) -> tuple[Path, Path]:
    """Create the key pair of ``name`` in ``directory`` (made, mode 0700, if missing); the two paths."""
    directory = Path(directory)
    private, public = private_key_path(directory, name), public_key_path(directory, name)
    for path in (private, public):
        if path.exists():
            raise KeystoreError(f"{path} exists: a key is never overwritten (remove it first to replace it)")
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    key = Ed25519PrivateKey.generate()
    _write_new(private, key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                          serialization.NoEncryption()), 0o600)
    _write_new(public, key.public_key().public_bytes(serialization.Encoding.PEM,
                                                     serialization.PublicFormat.SubjectPublicKeyInfo), 0o644)
    return private, public


def init_keystore(directory: Path | str, names: tuple[str, ...] = STANDARD_IDENTITIES) -> list[Path]:
    """A keystore with ``names``; refused, with nothing written, if any of their keys exists."""
    existing = [str(p) for name in names for p in (private_key_path(directory, name), public_key_path(directory, name))
                if p.exists()]
    if existing:
        raise KeystoreError(f"{', '.join(existing)} exist(s): a key is never overwritten "
                            "(activeclass keys add DIR NAME adds an identity)")
    return [path for name in names for path in add_identity(directory, name)]


def load_private_key(directory: Path | str, name: str) -> Ed25519PrivateKey:
    """The signing key of ``name``; refused when missing, unreadable or readable by group or others."""
    path = private_key_path(directory, name)
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        raise KeystoreError(f"no key of identity {name!r}: {err.strerror}: {path} "
                            f"(activeclass keys add {directory} {name})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeystoreError(f"{path} is readable by group or others (mode {stat.S_IMODE(mode):04o}): "
                            f"refused; chmod 600 {path}, and consider the key stolen")
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (OSError, ValueError, TypeError, UnsupportedAlgorithm) as err:
        raise KeystoreError(f"{path}: not an unencrypted PEM private key ({err})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise KeystoreError(f"{path}: not an Ed25519 key")
    return key


def load_public_keys(directory: Path | str) -> dict[str, Ed25519PublicKey]:
    """Identity -> public key of every ``*.pub`` in ``directory``; refused when there is none."""
    directory = Path(directory)
    if not directory.is_dir():
        raise KeystoreError(f"keystore {directory}: no such directory (activeclass keys init {directory})")
    keys: dict[str, Ed25519PublicKey] = {}
    for path in sorted(directory.glob(f"*{PUBLIC_SUFFIX}")):
        name = path.name[:-len(PUBLIC_SUFFIX)]
        if not _NAME.fullmatch(name):
            continue  # not a keystore entry (a backup, an editor's file)
        try:
            key = serialization.load_pem_public_key(path.read_bytes())
        except (OSError, ValueError, UnsupportedAlgorithm) as err:
            raise KeystoreError(f"{path}: not a PEM public key ({err})") from None
        if not isinstance(key, Ed25519PublicKey):
            raise KeystoreError(f"{path}: not an Ed25519 key")
        keys[name] = key
    if not keys:
        raise KeystoreError(f"keystore {directory}: no public keys (*.pub; activeclass keys init {directory})")
    return keys
